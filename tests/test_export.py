"""Tests of the ONNX / C export of the networks and the NN-MRC controller (sysid.export).

Every exported step is run here by the test itself (its own onnxruntime loop, the system C compiler on the
exported sources) and compared with the Python step it replaces: a network's one-step prediction
(``NARXRegressor.predict``) on a held-out record, and the closed-loop NN-MRC controller's own commands
(``sysid.control.ClosedLoop``) on an excitation the export's check did not use.

Bounds: float64 ONNX rel error <= 1e-12 and C max abs error <= 1e-9 (the specification; float64 rounding of
a 14-17-13-1 network gives ~1e-14, measured). float32: rel error <= 2x the rel error of a float32 numpy
evaluation of the same network on the same inputs (float32 rounding of inputs, weights and sums costs that
much whatever evaluates it; another summation order may differ by a small factor), and the test also
records whether the 1e-6 target was met.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sysid.export import export_controller, export_network
from sysid.export.__main__ import main as export_main
from sysid.export.check import find_cc

ROOT = Path(__file__).resolve().parents[1]
# the export is tested on a fixed network pair of the paper's layout (|v|, |f| lags; a reference of x, v lags), kept
# as test data: the networks of the earlier searched recipe for the Table 1 chain; the loop-trained pair of the
# committed reports (own-command and measured-force lags) is exported by test_c_exports_the_loop_trained_pair
INV = ROOT / "tests/data/export_pair/inverse"
REF = ROOT / "tests/data/export_pair/reference"
LOOP_INV = ROOT / "reports/nn-mrc-rotary_mr/inverse/model"
LOOP_REF = ROOT / "reports/nn-mrc-rotary_mr/reference/model"
# the rotary_mr test record: neither trained on nor used for early stopping or selection (inverse card)
HELD_OUT = ROOT / "datasets/rotary_mr/validation/random_2.parquet"
CC = find_cc()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc, clang or $CC) on this machine")


def _need_onnx():
    pytest.importorskip("onnx", reason="onnx not installed (pip install -e '.[export]')")
    return pytest.importorskip("onnxruntime", reason="onnxruntime not installed (pip install -e '.[export]')")


def _ort(path):
    ort = _need_onnx()
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def _compile(folder: Path, tmp: Path) -> Path:
    """Compile the exported folder exactly as documented; warnings flags must stay silent too."""
    srcs = sorted(str(p) for p in folder.glob("*.c"))
    exe = tmp / "harness_bin"
    r = subprocess.run([*CC.split(), "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", *srcs, "-lm", "-o",
                        str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "", f"the exported C source compiles with warnings:\n{r.stderr[:2000]}"
    return exe


def _harness(exe: Path, columns: dict[str, np.ndarray], args=()) -> np.ndarray:
    names = list(columns)
    text = ",".join(names) + "\n" + "\n".join(",".join(f"{v:.17g}" for v in row)
                                              for row in zip(*columns.values(), strict=True)) + "\n"
    r = subprocess.run([str(exe), *args], input=text, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return np.array([float(s) for s in r.stdout.split()])


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def inverse():
    from sysid.artefacts import load_network
    from sysid.data import read_table

    model, _ = load_network(INV)
    frame, _, _ = read_table(HELD_OUT)
    rec = {k: frame[k].to_numpy() for k in ("t", "x", "v", "f", "i")}
    pred = model.predict({k: rec[k] for k in ("v", "f")}, mode="one-step")
    return model, rec, pred


def _float32_floor(model, rec, pred) -> float:
    """Rel error of a plain numpy float32 evaluation of the network (independent of sysid.export)."""
    from sysid.models.lagged import lagged_matrix

    Phi, _, t = lagged_matrix(rec, model.lags, transforms=model.transforms, lag_step=model.lag_step)
    f32 = np.float32
    h = (Phi.astype(f32) - model.x_shift_.astype(f32)) * model.x_scale_.astype(f32)
    for li, (W, b) in enumerate(model.weights_):
        h = h @ W.T.astype(f32) + b.astype(f32)
        if li < len(model.weights_) - 1:
            h = np.tanh(h)
    y = np.clip(h[:, 0] / f32(model.y_scale_[0]) + f32(model.y_shift_[0]), *model.clip).astype(np.float64)
    return _rel(y, pred[t])


# ------------------------------------------------------------------------------ ONNX, one network
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_onnx_inverse_matches_one_step_prediction(inverse, tmp_path, dtype):
    model, rec, pred = inverse
    _need_onnx()
    import onnx

    card = export_network(INV, "onnx", tmp_path / "x", dtype=dtype, data=HELD_OUT)
    path = tmp_path / "x" / "sysid_inverse.onnx"
    m = onnx.load(str(path))
    assert m.opset_import[0].version >= 17
    assert [i.name for i in m.graph.input] == ["u", "state"]
    assert [o.name for o in m.graph.output] == ["y", "state_out"]
    sess = _ort(path)
    npdt = np.float32 if dtype == "float32" else np.float64
    U = np.column_stack([rec["v"], rec["f"]]).astype(npdt)
    state = np.zeros((2, 12), dtype=npdt)  # rows v, f; 12 = 6 lags x lag step 2
    y = np.empty(len(U))
    for k in range(len(U)):
        out, state = sess.run(None, {"u": U[k], "state": state})
        y[k] = out[0]
    ms = model.max_shift_
    err = _rel(y[ms:], pred[ms:])
    if dtype == "float64":
        assert err <= 1e-12
    else:
        floor = _float32_floor(model, rec, pred)
        assert err <= 2 * floor, (err, floor)
        print(f"float32 rel error {err:.3g} (numpy float32: {floor:.3g}; 1e-6 target met: {err <= 1e-6})")
    # the card records the same measurement (the export ran the same graph on the same record)
    assert card["checks"]["onnxruntime"]["rel_error"] == pytest.approx(err, rel=1e-6, abs=1e-18)
    assert card["checks"]["onnxruntime"]["passed"]


# ------------------------------------------------------------------------------ C, one network
@needs_cc
def test_c_inverse_matches_one_step_prediction_over_10000_steps(inverse, tmp_path):
    model, rec, pred = inverse
    out = tmp_path / "c"
    card = export_network(INV, "c", out, data=HELD_OUT)
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "export_card.json", "harness.c", "sysid_inverse.c",
                                                     "sysid_inverse.h"]
    exe = _compile(out, tmp_path)
    # extra columns, in another order: the harness picks v and f by name
    y = _harness(exe, {"i": rec["i"], "f": rec["f"], "t": rec["t"], "v": rec["v"]})
    ms = model.max_shift_
    assert y.size == pred.size and y.size - ms >= 10_000
    assert np.all(np.isnan(y[:ms])) and np.all(np.isfinite(y[ms:]))  # nan while the lags fill
    assert np.max(np.abs(y[ms:] - pred[ms:])) <= 1e-9
    # the export card: source hash recomputed here, interface and ranges
    files = {n: hashlib.sha256((INV / n).read_bytes()).hexdigest() for n in ("card.json", "config.json",
                                                                              "weights.npz")}
    digest = hashlib.sha256("".join(f"{n} {d}\n" for n, d in sorted(files.items())).encode()).hexdigest()
    on_disk = json.loads((out / "export_card.json").read_text())
    assert on_disk == json.loads(json.dumps(card))
    assert card["source"]["model"]["files"] == files and card["source"]["model"]["sha256"] == digest
    assert [(i["name"], i["unit"]) for i in card["inputs"]] == [("v", "m/s"), ("f", "N")]
    assert card["outputs"][0]["unit"] == "A" and card["output_clip"] == [0.0, 2.0]
    assert card["command_range"]["value"] == [0.0, 2.0] and card["sample_rate_hz"] > 0
    assert card["checks"]["c"]["passed"] and card["checks"]["c"]["n"] == pred.size - ms
    assert "sysid_inverse.h" in card["files"] and (out / "README.md").read_text().startswith("# Exported inverse")


# ------------------------------------------------------------------------------ output feedback (NARX)
@pytest.fixture(scope="module")
def narx_card(tmp_path_factory):
    """A small NARX with output feedback, trained here in about a second, saved as a network card."""
    from sysid._io import write_json
    from sysid.train import LMOptions, NARXRegressor

    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, 3000)
    y = np.zeros_like(u)
    for k in range(2, u.size):  # a stable nonlinear ARX system
        y[k] = 0.6 * y[k - 1] - 0.1 * y[k - 2] + np.tanh(u[k - 1]) + 0.05 * rng.standard_normal()
    model = NARXRegressor(inputs=["u"], output="y", lags={"u": [0, 1, 2], "y": [1, 2]}, hidden=(6,),
                          lm=LMOptions(epochs=30), seed=0).fit({"u": u[:2000], "y": y[:2000]})
    folder = tmp_path_factory.mktemp("narx")
    model.save(folder)
    write_json(folder / "card.json", {"model_type": "narx", "model_path": ".", "inputs": ["u"], "output": "y"})
    return folder, model, {"u": u[2000:], "y": y[2000:]}


@needs_cc
def test_c_narx_with_feedback_one_step_and_free_run(narx_card, tmp_path):
    folder, model, rec = narx_card
    export_network(folder, "c", tmp_path / "c", data=None, seed=1)
    exe = _compile(tmp_path / "c", tmp_path)
    for mode, args in (("one-step", ["--one-step"]), ("free-run", [])):
        pred = model.predict(rec, mode=mode)
        got = _harness(exe, {"u": rec["u"], "y": rec["y"]}, args)
        ok = np.isfinite(pred)
        assert np.array_equal(ok, np.isfinite(got))
        assert np.max(np.abs(got[ok] - pred[ok])) <= 1e-9, mode


def test_onnx_narx_with_feedback_one_step(narx_card, tmp_path):
    folder, model, rec = narx_card
    _need_onnx()
    card = export_network(folder, "onnx", tmp_path / "o")
    sess = _ort(tmp_path / "o" / "sysid_narx.onnx")
    assert card["state"]["rows"] == ["u", "y"]
    state = np.zeros((2, 2))
    y = np.empty(rec["u"].size)
    for k, uk in enumerate(rec["u"]):
        out, state = sess.run(None, {"u": np.array([uk]), "state": state})
        y[k] = out[0]
        assert state[1, 0] == out[0]  # free run: the graph feeds back its own prediction
        state[1, 0] = rec["y"][k]  # one-step: the measured output instead
    pred = model.predict(rec, mode="one-step")
    assert _rel(y[2:], pred[2:]) <= 1e-12


# ------------------------------------------------------------------------------ the NN-MRC controller
@pytest.fixture(scope="module")
def closed_loop():
    """A closed-loop NN-MRC run on an excitation (seed 7) that the export's own check (seed 0) did not use."""
    from sysid.artefacts import load_policy
    from sysid.control import NNMRC, ClosedLoop, kanai_tajimi

    inv, ref = load_policy(INV, role="inverse"), load_policy(REF, role="reference")
    g = json.loads((REF / "card.json").read_text())["closed_loop"]["validation"]["g"]
    ctl = NNMRC(g=g, reference_policy=ref, inverse_policy=inv, i_max=2.0)
    r = ClosedLoop().simulate(ctl, kanai_tajimi(10.0, seed=7), t_transient=0.0).response
    assert r.current.size == 10_001
    # the record exercises every branch of the step: saturation, the dissipativity gate, in between
    # (at least 1% of the 10,001 samples, 100 or more, in each; the committed networks saturate 2.9% of the time here)
    assert np.mean(r.current >= 2.0) > 0.01 and np.mean(r.force_des * r.damper_v < 0) > 0.05
    assert np.mean((r.current > 0) & (r.current < 2.0)) > 0.3
    return {"x": r.damper_x, "v": r.damper_v, "f_meas": r.force, "i": r.current, "f_des": r.force_des}, (ref, inv, g)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_onnx_nn_mrc_matches_closed_loop_step(closed_loop, tmp_path, dtype):
    rec, (ref, inv, g) = closed_loop
    _need_onnx()
    card = export_controller("nn_mrc", "onnx", tmp_path / "o", inverse=INV, reference=REF, dtype=dtype)
    assert card["controller"]["gain"] == g and card["controller"]["force_history"] == "measured"
    assert [i["name"] for i in card["inputs"]] == ["x", "v", "f_meas"]  # measured history: the force is an input
    sess = _ort(tmp_path / "o" / "sysid_nn_mrc.onnx")
    npdt = np.float32 if dtype == "float32" else np.float64
    U64 = np.column_stack([rec["x"], rec["v"], rec["f_meas"]])
    U = U64.astype(npdt)
    state = np.zeros((len(card["state"]["rows"]), card["state"]["depth"]), npdt)
    i_cmd, f_des = np.empty(len(U)), np.empty(len(U))
    for k in range(len(U)):
        i, fd, state = sess.run(None, {"u": U[k], "state": state})
        i_cmd[k], f_des[k] = i[0], fd[0]
    if dtype == "float64":
        assert _rel(i_cmd, rec["i"]) <= 1e-12 and _rel(f_des, rec["f_des"]) <= 1e-12
    else:
        from sysid.export.numpy_step import NumpyStep
        from sysid.export.spec import controller_step

        step = controller_step(ref, inv, gain=g, i_max=2.0, dt=1e-3, name="t")
        i64, _ = NumpyStep(step, "float64").run(U64)
        assert _rel(i64, rec["i"]) <= 1e-12  # the numpy step itself reproduces the closed loop
        i32, f32 = NumpyStep(step, "float32").run(U)
        assert _rel(i_cmd, rec["i"]) <= 2 * _rel(i32, rec["i"])
        assert _rel(f_des, rec["f_des"]) <= 2 * _rel(f32, rec["f_des"])
        assert np.max(np.abs(i_cmd - rec["i"])) < 1e-3  # 1 mA: far below what the current driver resolves


@needs_cc
def test_c_nn_mrc_matches_closed_loop_step(closed_loop, tmp_path):
    rec, _ = closed_loop
    out = tmp_path / "c"
    card = export_controller("nn_mrc", "c", out, inverse=INV, reference=REF)
    assert card["command_range"]["value"] == [0.0, 2.0] and card["sample_rate_hz"] == pytest.approx(1000.0)
    assert card["checks"]["c i_cmd"]["passed"]
    exe = _compile(out, tmp_path)
    # columns by name, the force under another name mapped with SIGNAL=COLUMN
    i_cmd = _harness(exe, {"force": rec["f_meas"], "v": rec["v"], "x": rec["x"]}, ["f_meas=force"])
    assert i_cmd.size == 10_001
    assert np.max(np.abs(i_cmd - rec["i"])) <= 1e-9


@needs_cc
def test_c_nn_mrc_desired_history_has_no_force_input(closed_loop, tmp_path):
    """Fed the desired force history, the controller needs no force sensor: x and v are its only inputs."""
    from sysid.control import NNMRC, ClosedLoop, kanai_tajimi, with_force_history

    _, (ref, inv, g) = closed_loop
    card = export_controller("nn_mrc", "c", tmp_path / "c", inverse=INV, reference=REF, force_history="desired")
    assert [i["name"] for i in card["inputs"]] == ["x", "v"] and card["controller"]["force_history"] == "desired"
    alt = with_force_history(inv, "desired")
    r = ClosedLoop().simulate(NNMRC(g=g, reference_policy=ref, inverse_policy=alt, i_max=2.0),
                              kanai_tajimi(10.0, seed=8), t_transient=0.0).response
    got = _harness(_compile(tmp_path / "c", tmp_path), {"x": r.damper_x, "v": r.damper_v})
    assert np.max(np.abs(got - r.current)) <= 1e-9


@needs_cc
def test_c_exports_the_loop_trained_pair(tmp_path):
    """The committed loop-trained pair, whose inverse network reads the measured force and its own last command,
    exported to C with its gain from the inverse card reproduces the closed loop's command sample for sample."""
    from sysid.artefacts import load_policy
    from sysid.control import NNMRC, ClosedLoop, kanai_tajimi

    inv, ref = load_policy(LOOP_INV, role="inverse"), load_policy(LOOP_REF, role="reference")
    g = json.loads((LOOP_INV / "card.json").read_text())["closed_loop"]["validation"]["g"]
    card = export_controller("nn_mrc", "c", tmp_path / "c", inverse=LOOP_INV, reference=LOOP_REF)
    assert card["controller"]["gain"] == g and card["controller"]["force_history"] == "measured"
    r = ClosedLoop().simulate(NNMRC(g=g, reference_policy=ref, inverse_policy=inv, i_max=2.0),
                              kanai_tajimi(10.0, seed=9), t_transient=0.0).response
    assert np.mean((r.current > 0) & (r.current < 2.0)) > 0.3  # the command moves inside its range
    got = _harness(_compile(tmp_path / "c", tmp_path), {"x": r.damper_x, "v": r.damper_v, "f_meas": r.force})
    assert np.max(np.abs(got - r.current)) <= 1e-9


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("args, message", [
    (["--model", str(ROOT / "reports/bouc-wen-rotary_mr"), "--format", "c"], "not a network card"),
    (["--model", str(INV), "--format", "xml"], "--format 'xml' is not supported"),
    (["--controller", "nn_mrc", "--reference", str(REF), "--format", "c"], "needs --inverse"),
    (["--controller", "lqr", "--inverse", str(INV), "--reference", str(REF), "--format", "c"], "--controller 'lqr'"),
    (["--model", str(INV / "nowhere"), "--format", "c"], "no such folder"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    rc = export_main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("error:") and message in err, err
    assert not out.exists()


def test_unknown_option_is_one_line_and_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        export_main(["--model", str(INV), "--format", "c", "--out", str(tmp_path / "o"), "--bogus"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1 and "unrecognized arguments" in err


def test_out_must_not_be_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    rc = export_main(["--model", str(REF), "--format", "c", "--out", str(tmp_path)])
    assert rc == 2 and "is not an export folder" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_failed_check_writes_nothing(tmp_path, monkeypatch):
    _need_onnx()
    from sysid._errors import SysidError
    from sysid.export import check

    monkeypatch.setitem(check.FLOAT64_BOUNDS, "onnx", ("rel_error", 0.0))  # float64 rounding is > 0: must fail
    with pytest.raises(SysidError, match="export check failed"):
        export_network(REF, "onnx", tmp_path / "o")
    assert not (tmp_path / "o").exists() and not any(tmp_path.iterdir())

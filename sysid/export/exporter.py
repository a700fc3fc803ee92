"""Export a network card or the NN-MRC controller to ONNX or C, check it against Python, write the card.

:func:`export_network` and :func:`export_controller` build the step (:mod:`sysid.export.spec`), write the
target files into a fresh folder, run the exported files on a check record against the Python step they
replace (:mod:`sysid.export.check`), and only then move the folder into place (atomically), with
``export_card.json`` and ``README.md``. A failed check writes nothing.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError, SysidError
from sysid._io import atomic_dir, command_line, environment_info, file_sha256, read_json, write_json, write_text
from sysid.export import check as chk
from sysid.export.card import CARD_FILE, readme_text, source_hashes
from sysid.export.numpy_step import NumpyStep
from sysid.export.spec import ControllerStep, NetworkStep, check_name, controller_step, feature_table, network_step

__all__ = ["CONTROLLERS", "DTYPES", "FORMATS", "export_controller", "export_network"]

FORMATS = ("onnx", "c")
DTYPES = ("float64", "float32")
CONTROLLERS = ("nn_mrc",)
NETWORK_TYPES = ("narx", "inverse", "reference")
#: samples of a synthetic check record beyond the largest lag (the C check compares 10,000 steps)
N_CHECK = 10_000
#: rate assumed when a card records none [Hz]: the closed loop's controller rate
DEFAULT_FS = 1000.0


def _check_choice(what: str, v: str, choices: tuple[str, ...]) -> str:
    if v not in choices:
        raise DataError(f"--{what} {v!r} is not supported; use one of: {', '.join(choices)}")
    return v


def _card(folder: Path, role: str) -> dict[str, Any]:
    p = folder / "card.json"
    if not folder.is_dir():
        raise DataError(f"{folder}: no such folder; point --{role} at a model folder written by python -m sysid.fit")
    if not p.is_file():
        raise DataError(f"{folder}: no card.json, so it is not a network card; point --{role} at a folder written by "
                        "python -m sysid.fit narx|inverse|reference|tune")
    try:
        card = read_json(p)
    except (OSError, ValueError) as exc:
        raise DataError(f"{p}: not readable JSON ({exc}); re-run the fit that wrote it") from None
    if not isinstance(card, dict):
        raise DataError(f"{p}: not a model card (a JSON object is expected)")
    return card


def _prepare_out(out: str | os.PathLike) -> Path:
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / CARD_FILE).is_file())):
        raise DataError(f"--out {out} exists and is not an export folder (no {CARD_FILE} in it); choose a new folder "
                        "(an existing export folder is replaced)")
    return out


def _versions() -> dict[str, str]:
    v = environment_info()
    for mod in ("onnx", "onnxruntime"):
        try:
            v[mod] = __import__(mod).__version__
        except ImportError:
            v[mod] = "not installed"
    return v


def _judge(result: dict[str, Any], target: str, dtype: str, reference: str,
           floor: dict[str, float] | None = None) -> dict[str, Any]:
    measure, bound, rule = chk.bound(target, dtype, None if floor is None else floor["rel_error"])
    result.update(reference=reference, measure=measure, bound=bound, rule=rule, passed=bool(result[measure] <= bound))
    if floor is not None:
        result["numpy_float32"] = floor
    return result


def _fail_if_failed(checks: Mapping[str, dict[str, Any]]) -> None:
    bad = [f"{k}: {c['measure']} = {c[c['measure']]:.3g} > {c['bound']:g}" for k, c in checks.items()
           if not c.get("skipped") and not c["passed"]]
    if bad:
        raise SysidError("export check failed (nothing written): " + "; ".join(bad))


def _write_files(tmp: Path, files: Mapping[str, str | bytes]) -> dict[str, str]:
    for name, content in files.items():
        p = tmp / name
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
    return {name: file_sha256(tmp / name) for name in files}


def _c_check(tmp: Path, text: str, args: list[str]) -> tuple[np.ndarray | None, str | None]:
    cc = chk.find_cc()
    if cc is None:
        return None, "no C compiler found (cc, gcc, clang or $CC); compile with cc -std=c99 -O2 *.c -lm yourself"
    return chk.run_c(tmp, text, args, cc), None


# ---------------------------------------------------------------------- networks
def _load_network(model_dir: Path) -> tuple[Any, dict[str, Any]]:
    from sysid.artefacts import load_network

    card = _card(model_dir, "model")
    mtype = card.get("model_type")
    if mtype not in NETWORK_TYPES:
        raise DataError(f"{model_dir / 'card.json'}: model_type {mtype!r} is not a network card "
                        f"({', '.join(NETWORK_TYPES)}); only networks can be exported")
    model, card = load_network(model_dir)
    return model, card


def _check_data(model: Any, data: str | os.PathLike | None, columns: Mapping[str, str] | None,
                seed: int) -> tuple[dict[str, np.ndarray], str]:
    fb = any(sp.signal == model.output for sp in model.regressors_)
    need = list(model.inputs) + ([model.output] if fb else [])
    if data is None:
        rec = chk.synthetic_record(model, N_CHECK + int(model.max_shift_), seed)
        desc = (f"synthetic (sysid.export.check.synthetic_record, seed {seed}: multisines over each signal's "
                f"training range), {N_CHECK + int(model.max_shift_)} samples")
        return {n: rec[n] for n in need}, desc
    from sysid.data import read_table

    frame, _, off = read_table(data)
    columns = dict(columns or {})
    rec = {}
    for n in need:
        col = columns.get(n, n)
        if col not in frame.columns:
            raise DataError(f"{data}: column '{col}' (signal '{n}' of the network) not found; the file has "
                            f"{', '.join(map(str, frame.columns))}; map it with --columns {n}=NAME")
        a = frame[col].to_numpy(dtype=np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            raise DataError(f"{data}: column '{col}' has NaN/inf (first at row {int(np.argmax(bad)) + off}); "
                            "pass a complete record")
        rec[n] = a
    if len(frame) <= int(model.max_shift_):
        raise DataError(f"{data}: {len(frame)} rows, not more than the network's largest lag ({model.max_shift_} "
                        "samples); pass a longer record")
    return rec, f"{data} ({len(frame)} samples)"


def _sample_rate(card: Mapping[str, Any], fs: float | None) -> tuple[float, str]:
    if fs is not None:
        if not (math.isfinite(float(fs)) and float(fs) > 0):
            raise DataError(f"--fs {fs!r}: the sample rate must be finite and positive [Hz]")
        return float(fs), "given with --fs"
    for key in ("fs", "fs_hz", "sample_rate_hz"):
        if isinstance(card.get(key), int | float):
            return float(card[key]), f"card.json '{key}'"
    return DEFAULT_FS, ("not recorded in the source card: assumed 1 kHz, the closed loop's controller rate, at which "
                        "sysid.control runs a network that states no sample interval (set it with --fs)")


def export_network(model_dir: str | os.PathLike, fmt: str, out: str | os.PathLike, *, dtype: str = "float64",
                   data: str | os.PathLike | None = None, columns: Mapping[str, str] | None = None,
                   name: str | None = None, fs: float | None = None, seed: int = 0) -> dict[str, Any]:
    """Export a network card (``narx``, ``inverse`` or ``reference``) and check it.

    Parameters
    ----------
    model_dir : path-like
        Folder with ``card.json`` written by ``python -m sysid.fit``.
    fmt : {"onnx", "c"}
    out : path-like
        Output folder (created; an earlier export folder there is replaced).
    dtype : {"float64", "float32"}
        Precision of the graph / the C ``real`` type.
    data : path-like, optional
        Held-out record (CSV/Parquet, columns named by signal) for the check; default a seeded synthetic
        record over the training range (:func:`sysid.export.check.synthetic_record`).
    columns : mapping, optional
        Signal -> column name of ``data``.
    name : str, optional
        C identifier prefix / graph name; default ``sysid_<model_type>``.
    fs : float, optional
        Sample rate the lags count [Hz], for the card (default: the card's, else 1 kHz, noted as assumed).
    seed : int
        Seed of the synthetic check record.

    Returns
    -------
    dict
        The export card (``export_card.json``): the model's hash, the files and the check's errors.
    """
    _check_choice("format", fmt, FORMATS)
    _check_choice("dtype", dtype, DTYPES)
    model_dir = Path(model_dir)
    model, card = _load_network(model_dir)
    name = check_name(name or f"sysid_{card['model_type']}")
    out = _prepare_out(out)
    step = network_step(model, name=name)
    rec, rec_desc = _check_data(model, data, columns, seed)
    ref = np.asarray(model.predict(dict(rec), mode="one-step"), dtype=np.float64)
    m = step.max_delay
    U = np.column_stack([rec[s] for s in step.inputs])
    y_meas = rec.get(step.output) if step.feedback else None
    src = {"model": {**source_hashes(model_dir), "model_type": card["model_type"]}}
    fs_hz, fs_src = _sample_rate(card, fs)
    py_ref = "NARXRegressor.predict(mode='one-step') (sysid.predict)"
    floor = None
    if dtype == "float32":
        floor = chk.error_stats(NumpyStep(step, "float32").run(U, y_meas)[m:], ref[m:])
    with atomic_dir(out) as tmp:
        checks: dict[str, dict[str, Any]] = {}
        if fmt == "onnx":
            from sysid.export.onnx_graph import build_network_graph

            graph = build_network_graph(step, dtype, meta={"sysid.source_sha256": src["model"]["sha256"]})
            files = _write_files(tmp, {f"{name}.onnx": graph.SerializeToString()})
            try:
                got = chk.onnx_network_run(tmp / f"{name}.onnx", step, U, y_meas, dtype=dtype)
            except DataError as exc:
                checks["onnxruntime"] = {"skipped": str(exc)}
            else:
                checks["onnxruntime"] = _judge(chk.error_stats(got[m:], ref[m:]), "onnx", dtype, py_ref, floor)
        else:
            from sysid.export.c_source import network_sources

            files = _write_files(tmp, network_sources(step, dtype))
            cols = {s: rec[s] for s in step.inputs} | ({step.output: y_meas} if step.feedback else {})
            got, why = _c_check(tmp, chk.csv_text(cols), ["--one-step"] if step.feedback else [])
            if got is None:
                checks["c"] = {"skipped": why}
            else:
                if got.size != ref.size or not np.array_equal(np.isnan(got), np.isnan(ref)):
                    raise SysidError(f"export check failed (nothing written): the C harness printed {got.size} rows, "
                                     f"nan on {int(np.isnan(got).sum())}; Python has {ref.size} rows, nan on "
                                     f"{int(np.isnan(ref).sum())}")
                checks["c"] = _judge(chk.error_stats(got[m:], ref[m:]), "c", dtype, py_ref, floor)
        _fail_if_failed(checks)
        units = step.units
        export_card = {
            "format": "sysid.export/1",
            "title": f"Exported {card['model_type']} network ({fmt.upper()}, {dtype})",
            "kind": "network", "target": fmt, "dtype": dtype, "name": name, "files": files,
            "source": src,
            "inputs": [{"index": k, "name": s, "unit": units.get(s, "?")} for k, s in enumerate(step.inputs)],
            "outputs": [{"name": "y" if fmt == "onnx" else step.output, "signal": step.output,
                         "unit": units.get(step.output, "?")}],
            "network": {"architecture": step.net.describe(), "n_weights": step.net.n_weights,
                        "activation": step.net.activation, "features": feature_table(step.net, step.rows),
                        "lags": {k: list(v) for k, v in (model.lags or {}).items()}, "lag_step": int(model.lag_step),
                        "transforms": dict(model.transforms or {}), "normalization": model.normalize,
                        "output_feedback": step.feedback},
            "sample_rate_hz": fs_hz, "sample_rate_source": fs_src,
            "command_range": _command_range(card, step),
            "output_clip": list(step.net.clip) if step.net.clip else None,
        }
        _write_card(tmp, export_card, step, fmt, dtype, rec_desc, checks)
    return export_card


def _command_range(card: Mapping[str, Any], step: NetworkStep) -> dict[str, Any]:
    if card.get("model_type") == "inverse" and step.net.clip:
        return {"value": list(step.net.clip), "unit": step.units.get(step.output, "?"),
                "note": "the inverse network's current command, clipped; in closed loop also 0 where the desired "
                        "force is not dissipative"}
    if card.get("model_type") == "reference":
        return {"value": None, "unit": step.units.get(step.output, "?"),
                "note": "not a command: the gain-normalised F+NS force; the controller multiplies it by g"}
    return {"value": list(step.net.clip) if step.net.clip else None, "unit": step.units.get(step.output, "?"),
            "note": "the output's clip" if step.net.clip else "unbounded (the network has no clip)"}


def _state_card(step: NetworkStep | ControllerStep, fmt: str) -> dict[str, Any]:
    if fmt == "onnx":
        desc = (f"input 'state' / output 'state_out' of shape ({len(step.rows)}, {step.depth}), rows "
                f"[{', '.join(step.rows)}], column j = sample t-1-j; start from zeros and feed state_out back")
    else:
        desc = (f"struct {step.name}_state: ring buffers of rows [{', '.join(step.rows)}]; "
                f"{step.name}_init() zeroes them")
    return {"rows": list(step.rows), "depth": step.depth, "max_delay_samples": step.max_delay, "description": desc}


def _usage(step: NetworkStep | ControllerStep, fmt: str, name: str, dtype: str) -> list[str]:
    net = isinstance(step, NetworkStep)
    if fmt == "onnx":
        outs = "y, state" if net else "i_cmd, f_des, state"
        lines = ["```python", "import numpy as np, onnxruntime as ort",
                 f'sess = ort.InferenceSession("{name}.onnx")',
                 f"state = np.zeros(({len(step.rows)}, {step.depth}), dtype=np.{dtype})",
                 f"# per sample: u = np.array([{', '.join(step.inputs)}], dtype=np.{dtype})",
                 f'{outs} = sess.run(None, {{"u": u, "state": state}})', "```"]
        if net and step.feedback:
            lines.append("For one-step prediction write the measured output into `state[-1, 0]` after each call.")
        return lines
    lines = ["```sh", "cc -std=c99 -O2 *.c -lm -o harness",
             f"./harness < record.csv   # columns {', '.join(step.inputs)}"
             + (f", {step.output}" if net and step.feedback else "") + "; one output line per row", "```",
             f"In a real-time task: `{name}_state s; {name}_init(&s);` once, then per sample "
             + (f"`y = {name}_step(&s, in);`" if net else f"`i = {name}_step(&s, in, &f_des);`")
             + f" with `in` = [{', '.join(step.inputs)}]."]
    return lines


# ---------------------------------------------------------------------- the NN-MRC controller
def _gain_default(ref_card: Mapping[str, Any], inv_card: Mapping[str, Any]) -> tuple[float | None, str]:
    for role, c in (("reference", ref_card), ("inverse", inv_card)):
        g = ((c.get("closed_loop") or {}).get("validation") or {}).get("g")
        if isinstance(g, int | float) and math.isfinite(g) and g > 0:
            return float(g), f"the {role} card's closed_loop.validation.g"
    return None, ""


def export_controller(controller: str, fmt: str, out: str | os.PathLike, *, inverse: str | os.PathLike | None,
                      reference: str | os.PathLike | None, dtype: str = "float64", gain: float | None = None,
                      i_min: float | None = None, i_max: float | None = None, force_history: str | None = None,
                      dt: float = 1e-3, duration: float = 10.0, seed: int = 0,
                      name: str | None = None) -> dict[str, Any]:
    """Export the NN-MRC controller (reference network -> ``g`` -> inverse network -> current) and check it.

    Parameters
    ----------
    controller : {"nn_mrc"}
    fmt : {"onnx", "c"}
    out : path-like
        Output folder.
    inverse, reference : path-like
        Network folders (``python -m sysid.fit inverse|reference|tune``).
    dtype : {"float64", "float32"}
    gain : float, optional
        ``g`` [N/m]; default the reference card's ``closed_loop.validation.g`` (else the inverse card's).
    i_min, i_max : float, optional
        Command range [A]: the "off" level (also the command where ``f_des`` is not dissipative) and the current
        limit; default the inverse card's clip (the command range of its training data), ``i_min`` else 0 A.
    force_history : {"desired", "measured"}, optional
        What the inverse network's past force lags read; default the inverse card's ``closed_loop.force_history``.
    dt : float
        Controller interval [s].
    duration : float
        Length of the closed-loop check simulation [s].
    seed : int
        Seed of the check simulation's excitation.
    name : str, optional
        C identifier prefix / graph name (default ``sysid_nn_mrc``).

    Returns
    -------
    dict
        The export card (``export_card.json``): both networks' hashes, the files, the closed-loop check.
    """
    from sysid.artefacts import load_policy
    from sysid.control import NNMRC, with_force_history

    _check_choice("controller", controller, CONTROLLERS)
    _check_choice("format", fmt, FORMATS)
    _check_choice("dtype", dtype, DTYPES)
    for role, p in (("inverse", inverse), ("reference", reference)):
        if p is None:
            raise DataError(f"--controller nn_mrc needs --{role} DIR (a {role} network folder written by "
                            f"python -m sysid.fit {role})")
    inv_dir, ref_dir = Path(inverse), Path(reference)
    inv_card, ref_card = _card(inv_dir, "inverse"), _card(ref_dir, "reference")
    for role, c, want in (("inverse", inv_card, "inverse"), ("reference", ref_card, "reference")):
        if c.get("model_type") != want:
            raise DataError(f"--{role} {inv_dir if role == 'inverse' else ref_dir}: card model_type is "
                            f"{c.get('model_type')!r}, not {want!r}; point --{role} at a {want} network folder")
    name = check_name(name or f"sysid_{controller}")
    out = _prepare_out(out)
    inv = load_policy(inv_dir, role="inverse")
    hist_src = "the inverse card's closed_loop.force_history"
    if force_history is not None:
        _check_choice("force-history", force_history, ("desired", "measured"))
        inv = with_force_history(inv, force_history)
        hist_src = "given with --force-history"
    ref = load_policy(ref_dir, role="reference")
    if gain is None:
        gain, gain_src = _gain_default(ref_card, inv_card)
        if gain is None:
            raise DataError(f"neither {ref_dir / 'card.json'} nor {inv_dir / 'card.json'} records the gain "
                            "(closed_loop.validation.g); give it with --gain G [N/m]")
    else:
        gain_src = "given with --gain"
    clip = inv_card.get("clip")
    card_range = (isinstance(clip, list) and len(clip) == 2 and all(isinstance(c, int | float) for c in clip))
    if i_min is None:
        i_min, imin_src = ((float(clip[0]), "the inverse card's clip") if card_range
                           else (0.0, "0 A, the MR damper's off level"))
    else:
        imin_src = "given with --i-min"
    if i_max is None:
        if not card_range:
            raise DataError(f"{inv_dir / 'card.json'} records no clip (the command range of its training data); "
                            "give the current limit with --i-max A")
        i_max, imax_src = float(clip[1]), "the inverse card's clip"
    else:
        imax_src = "given with --i-max"
    if not (math.isfinite(float(duration)) and float(duration) > 0):
        raise DataError(f"--duration {duration!r}: must be a positive number of seconds")
    step = controller_step(ref, inv, gain=gain, i_min=i_min, i_max=i_max, dt=dt, name=name)
    ctl = NNMRC(g=gain, reference_policy=ref, inverse_policy=inv, i_max=i_max)
    rec = chk.closed_loop_record(ctl, dt=dt, duration=duration, seed=seed, command_range=(i_min, i_max))
    U = np.column_stack([rec[s] for s in step.inputs])
    src = {"inverse": {**source_hashes(inv_dir), "model_type": "inverse"},
           "reference": {**source_hashes(ref_dir), "model_type": "reference"}}
    py_ref = "the closed-loop NN-MRC controller step (sysid.control.ClosedLoop)"
    floor_i = floor_f = None
    if dtype == "float32":
        i32, f32 = NumpyStep(step, "float32").run(U)
        floor_i, floor_f = chk.error_stats(i32, rec["i_cmd"]), chk.error_stats(f32, rec["f_des"])
    with atomic_dir(out) as tmp:
        checks: dict[str, dict[str, Any]] = {}
        if fmt == "onnx":
            from sysid.export.onnx_graph import build_controller_graph

            graph = build_controller_graph(step, dtype, meta={"sysid.inverse_sha256": src["inverse"]["sha256"],
                                                              "sysid.reference_sha256": src["reference"]["sha256"]})
            files = _write_files(tmp, {f"{name}.onnx": graph.SerializeToString()})
            try:
                i_got, fd_got = chk.onnx_controller_run(tmp / f"{name}.onnx", step, U, dtype=dtype)
            except DataError as exc:
                checks["onnxruntime i_cmd"] = {"skipped": str(exc)}
            else:
                checks["onnxruntime i_cmd"] = _judge(chk.error_stats(i_got, rec["i_cmd"]), "onnx", dtype, py_ref,
                                                     floor_i)
                checks["onnxruntime f_des"] = _judge(chk.error_stats(fd_got, rec["f_des"]), "onnx", dtype, py_ref,
                                                     floor_f)
        else:
            from sysid.export.c_source import controller_sources

            files = _write_files(tmp, controller_sources(step, dtype))
            got, why = _c_check(tmp, chk.csv_text({s: rec[s] for s in step.inputs}), [])
            if got is None:
                checks["c i_cmd"] = {"skipped": why}
            else:
                if got.size != rec["i_cmd"].size:
                    raise SysidError(f"export check failed (nothing written): the C harness printed {got.size} rows "
                                     f"for {rec['i_cmd'].size} samples")
                checks["c i_cmd"] = _judge(chk.error_stats(got, rec["i_cmd"]), "c", dtype, py_ref, floor_i)
        _fail_if_failed(checks)
        units = step.units
        export_card = {
            "format": "sysid.export/1",
            "title": f"Exported NN-MRC controller ({fmt.upper()}, {dtype})",
            "kind": "controller", "controller": {
                "type": controller, "gain": gain, "gain_unit": "N/m", "gain_source": gain_src,
                "i_min": i_min, "i_min_source": imin_src, "i_max": i_max, "i_max_source": imax_src,
                "force_history": step.force_history,
                "force_history_source": hist_src, "dt_s": dt,
                "law": "f_des = g * NN_ref(x, v lags); i = clip(NN_inv(|v|, |f| lags), inverse clip), then "
                       "min(max(i, i_min), i_max), and i = i_min where f_des * v < 0",
                "f1_hz": ref_card.get("f1_hz"),
                "reference": {"architecture": step.reference.describe(), "n_weights": step.reference.n_weights,
                              "features": feature_table(step.reference, step.rows)},
                "inverse": {"architecture": step.inverse.describe(), "n_weights": step.inverse.n_weights,
                            "features": feature_table(step.inverse, step.rows)},
            },
            "target": fmt, "dtype": dtype, "name": name, "files": files, "source": src,
            "inputs": [{"index": k, "name": s, "unit": units[s]} for k, s in enumerate(step.inputs)],
            "outputs": [{"name": "i_cmd", "unit": "A"}, {"name": "f_des", "unit": "N"}],
            "sign_convention": "damper force positive with the damper's extension rate (f v > 0 dissipates)",
            "sample_rate_hz": 1.0 / dt, "sample_rate_source": "the controller interval dt (--dt)",
            "command_range": {"value": [i_min, i_max], "unit": "A",
                              "note": "i_min where the desired force is not dissipative (opposes v)"},
            "output_clip": list(step.inverse.clip) if step.inverse.clip else None,
        }
        _write_card(tmp, export_card, step, fmt, dtype, rec["description"], checks)
    return export_card


def _write_card(folder: Path, card: dict[str, Any], step: NetworkStep | ControllerStep, fmt: str, dtype: str,
                record: str, checks: Any) -> None:
    """Complete ``card`` with what every export card ends with (state, usage, checks, provenance); write it
    and its README into ``folder``."""
    card.update({"state": _state_card(step, fmt), "usage": _usage(step, fmt, card["name"], dtype),
                 "check_record": record, "checks": checks, "command": command_line(), "versions": _versions()})
    write_json(folder / CARD_FILE, card)
    write_text(folder / "README.md", readme_text(card))

"""``python -m sysid.evaluate``: results layout, acceptance, report files and bad-input handling."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sysid.control import reference_frame
from sysid.control.standin import standin_inverse, standin_reference
from sysid.evaluate import CONTROLLER_KEYS, EvalConfig, evaluate, main
from sysid.evaluate._report import write_report

TINY = dict(quick=True, sweep_ratios=(0.9, 1.05, 1.15, 1.3), n_transient=20, n_measure=3, n_transient_mr_const=20,
            currents=(1.0,), clip_r=(3e-3,), random_duration=10.0, random_transient=2.0,
            intensity_levels=(0.15, 0.6), earthquake_pgas=(0.6,), n_stress_records=1, intensity_duration=10.0,
            earthquake_duration=8.0)


@pytest.fixture(scope="module")
def nets():
    return standin_inverse(seed=0), standin_reference(reference_frame().modal().omega0, seed=0)


@pytest.fixture(scope="module")
def report(nets, tmp_path_factory):
    out = tmp_path_factory.mktemp("closed-loop")
    res, responses = evaluate(*nets, config=EvalConfig(**TINY))
    res = write_report(res, responses, out)
    return res, out


def test_registry_entry_off_the_default_set_runs_on_request_and_changes_nothing_else(nets, report, monkeypatch):
    """An opt-in registry entry (here the Heaviside F+NS rule made opt-in) is left out by default, evaluated
    with ``include``, and leaves every other controller's results as they are; an unknown key is refused."""
    import dataclasses

    from sysid._errors import DataError
    from sysid.control import registry
    from sysid.control.registry import entries

    assert "heaviside_fns" in CONTROLLER_KEYS  # a baseline of the default set
    assert CONTROLLER_KEYS == tuple(e.key for e in entries(family="main"))
    monkeypatch.setattr(registry, "REGISTRY", tuple(dataclasses.replace(e, evaluated=False)
                                                    if e.key == "heaviside_fns" else e for e in registry.REGISTRY))
    others = tuple(k for k in CONTROLLER_KEYS if k != "heaviside_fns")
    assert tuple(e.key for e in entries(family="main")) == others
    res, _ = evaluate(*nets, config=EvalConfig(**TINY), include=("heaviside_fns",))
    assert set(res["harmonic"]) == set(CONTROLLER_KEYS)
    for group in ("harmonic", "sweep", "random"):
        assert res[group] == report[0][group]
    h = res["harmonic"]["heaviside_fns"]
    assert h["variant"] in ("g_formula", "g_exact") and h["x5"] < res["harmonic"]["passive_off"]["x5"]
    with pytest.raises(DataError, match="no controller"):
        entries(include=("no_such_controller",))


def test_results_layout(report):
    res, out = report
    for group in ("harmonic", "sweep", "random"):
        assert tuple(res[group]) == CONTROLLER_KEYS
    for c in CONTROLLER_KEYS:
        h = res["harmonic"][c]
        for k in ("x1", "x5", "a1", "a5", "x1_sqrt2rms", "x5_sqrt2rms", "damper", "variant", "variants"):
            assert k in h, (c, k)
        assert h["variant"] in h["variants"]
        assert "x5_peak" in res["sweep"][c]
        assert res["sweep"][c]["x5_peak"] >= max(res["sweep"][c]["x5"]) - 1e-12
        r = res["random"][c]  # the mean over the records (seeds 0-4), their spread and each record
        assert [e["seed"] for e in r["records"]] == [0, 1, 2, 3, 4] and r["n_records"] == 5
        v = np.array([e["x5_rms"] for e in r["records"]])
        assert r["x5_rms"] == pytest.approx(v.mean(), rel=1e-5) and r["x5_rms_std"] == pytest.approx(v.std(ddof=1),
                                                                                                    rel=1e-4)
    assert set(res["harmonic"]["passive_viscous"]["variants"]) == {"c_formula", "c_exact"}
    best = min(v["x5"] for v in res["harmonic"]["passive_viscous"]["variants"].values())
    assert res["harmonic"]["passive_viscous"]["x5"] == best
    assert res["calibration"]["c_opt_formula"] == pytest.approx(607, abs=1)
    p = res["protocol"]  # the plant, its command range, the frame and the controller rate are recorded
    assert p["plant"]["source"] == "table1" and p["command_range"] == [0.0, 2.0] and p["command_unit"] == "A"
    assert p["frame"]["kind"] == "reference" and p["controller_dt_s"] == 1e-3
    assert "pass" in res["reference_checks"]["passive_viscous"]  # the docs/method.md values apply here
    on = json.loads((out / "results.json").read_text())
    assert on["acceptance"]["criteria"] == res["acceptance"]["criteria"]
    assert res["pairs"]["n"] == 1 and res["pairs"]["rows"][0]["x5"] == res["harmonic"]["nn_mrc"]["x5"]


def test_nn_mrc_gain_is_chosen_on_the_validation_excitations(report):
    """g of NN-MRC is the variant of lower geometric-mean x5 over the validation excitations (recomputed from
    their recorded x5), which keep 5% in frequency away from every acceptance frequency."""
    res, _ = report
    v = res["protocol"]["validation"]
    assert v["min_distance_to_acceptance"] >= 0.05
    ch = v["chosen"]["nn_mrc"]
    gm = {vk: float(np.exp(np.mean(np.log(list(e["x5"].values()))))) for vk, e in ch["variants"].items()}
    assert len(next(iter(ch["variants"].values()))["x5"]) == len(v["harmonic_ratios"]) + len(v["random_seeds"])
    assert ch["chosen"] == min(gm, key=gm.get) == res["harmonic"]["nn_mrc"]["variant"]


def test_acceptance_is_computed(report):
    """The six criteria of docs/method.md section 7 that need no robustness study, rebuilt here from the
    controllers' responses (not from the criteria's own fields), with the passive viscous baseline checked against
    linear theory; the two robustness criteria are listed as not assessed."""
    res, _ = report
    H, S = res["harmonic"], res["sweep"]
    # the baseline: a linear damper's steady state is the linear frequency response of the frame (theory). After
    # 20 transient cycles the free response has decayed by exp(-zeta w1 t) < 1e-5 (zeta >= 0.1 with either c), so
    # the measured peak equals the amplitude to the integrator's 1e-6 and the response measure's sampling
    # (1 ms of a 0.9 s period: 1 - cos(w dt / 2) = 6e-6)
    fr, h = reference_frame(), res["protocol"]["harmonic"]
    om = h["omega_rad_s"]
    for variant in ("c_formula", "c_exact"):
        c = res["calibration"][variant.replace("c_", "c_opt_")]
        Z = fr.K() + 1j * om * (fr.C() + c * np.outer(fr.w, fr.w)) - om**2 * fr.M()
        X = np.linalg.solve(Z, -fr.M() @ np.ones(fr.n) * h["accel_amplitude_m_s2"])
        assert H["passive_viscous"]["variants"][variant]["x5"] == pytest.approx(abs(X[-1]), rel=1e-4), variant
    nn, nn_s = H["nn_mrc"]["x5"], S["nn_mrc"]["x5_peak"]
    visc = min(v["x5"] for v in H["passive_viscous"]["variants"].values())
    visc_s = min(v["x5_peak"] for v in S["passive_viscous"]["variants"].values())
    R = res["random"]
    nn_r = float(np.mean([e["x5_rms"] for e in R["nn_mrc"]["records"]]))
    best_r = min([v["x5_rms"] for k in ("passive_viscous", "passive_on") for v in R[k]["variants"].values()]
                 + [R["passive_off"]["x5_rms"]])
    visc_a5 = min(v["a5"] for v in H["passive_viscous"]["variants"].values())
    ex_s = S["exact_inverse_fns"]["x5_peak"]
    ex_r = float(np.mean([e["x5_rms"] for e in R["exact_inverse_fns"]["records"]]))
    expected = [  # (value, threshold, passes, what it tests): docs/method.md section 7, items 1-6 with 4b, 4c
        (nn, 0.85 * visc, nn <= 0.85 * visc, "controller"),
        (nn_s, 0.95 * visc_s, nn_s <= 0.95 * visc_s, "controller"),
        (nn_s, S["passive_on"]["x5_peak"], nn_s < S["passive_on"]["x5_peak"], "controller"),
        (nn, 1.10 * H["exact_inverse_fns"]["x5"], nn <= 1.10 * H["exact_inverse_fns"]["x5"], "realisation"),
        (nn_s, 1.10 * ex_s, nn_s <= 1.10 * ex_s, "realisation"),
        (nn_r, 1.10 * ex_r, nn_r <= 1.10 * ex_r, "realisation"),
        (nn_r, best_r, nn_r <= best_r, "controller"),
        (H["nn_mrc"]["a5"], visc_a5, H["nn_mrc"]["a5"] <= visc_a5, "controller"),
    ]
    acc = res["acceptance"]
    assert len(acc["criteria"]) == len(expected)
    for c, (value, threshold, passes, what) in zip(acc["criteria"], expected, strict=True):
        # the report rounds every number to 6 significant digits: 5e-6 relative each, 1e-5 for a product
        assert c["value"] == pytest.approx(value, rel=1e-5), c["name"]
        assert c["threshold"] == pytest.approx(threshold, rel=1e-5), c["name"]
        assert c["pass"] is bool(passes), c["name"]
        assert c["tests"] == what, c["name"]
    # a controller criterion the exact model inverse misses too is a limit of the device and law, counted apart
    ex_vals = {"harmonic_x5": H["exact_inverse_fns"]["x5"] <= 0.85 * visc, "harmonic_a5":
               H["exact_inverse_fns"]["a5"] <= visc_a5, "random_x5": ex_r <= best_r}
    for c in acc["criteria"]:
        if c["id"] in ex_vals:
            assert c["device_limit"] is (not ex_vals[c["id"]]), c["id"]
    vd = acc["verdict"]
    assert vd["realisation"]["of"] == 3
    assert vd["controller"]["of"] + len(vd["device_limits"]) == 5
    assert acc["all_pass"] == all(p for _, _, p, _ in expected)
    if not acc["all_pass"]:
        assert acc["why"], "a failed acceptance must say why"
    assert [c["id"] for c in acc["not_assessed"]] == ["robust_mismatch", "robust_realistic"]
    # reported beside the criteria: a1 with its ratio, the best constant current on the harmonic case
    rep = {r["id"]: r for r in acc["reported"]}
    assert rep["harmonic_a1"]["ratio"] == pytest.approx(H["nn_mrc"]["a1"] / min(
        v["a1"] for v in H["passive_viscous"]["variants"].values()), rel=1e-5)
    bc = min(H["passive_on"]["variants"].items(), key=lambda kv: kv[1]["x5"])
    assert res["harmonic_best_constant"]["variant"] == bc[0]
    assert rep["best_constant_harmonic"]["reference"] == bc[1]["x5"]


def test_acceptance_caveats_flag_a_pass_for_the_wrong_reason(report):
    """A verdict is flagged when the reference network does not follow the F+NS law on the NN-MRC trajectory or
    the response is not periodic (the criteria alone would still pass such a controller)."""
    import copy

    from sysid.evaluate import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD
    from sysid.evaluate import acceptance as _acceptance

    res, _ = report
    base = copy.deepcopy(res)
    base["diagnostics"]["reference_network"]["error_rel_rms"] = 0.5 * CAVEAT_REFERENCE_DEVIATION
    base["harmonic"]["nn_mrc"]["x5_spread"] = 0.0
    base["sweep"]["nn_mrc"]["max_spread"] = 0.5 * CAVEAT_SPREAD
    assert _acceptance(base)["caveats"] == []
    bad = copy.deepcopy(base)
    bad["diagnostics"]["reference_network"]["error_rel_rms"] = 1.47
    cav = _acceptance(bad)["caveats"]
    assert len(cav) == 1 and "147% RMS" in cav[0] and "does not realise the F+NS design" in cav[0]
    bad["sweep"]["nn_mrc"]["max_spread"] = 0.53
    cav = _acceptance(bad)["caveats"]
    assert len(cav) == 2 and "not periodic" in cav[1] and "53%" in cav[1]
    assert _acceptance(bad)["criteria"] == _acceptance(base)["criteria"]  # caveats never change the verdict
    assert "caveats" in res["acceptance"]


def test_report_files(report):
    res, out = report
    for f in ("results.json", "table.md", "README.md", "frequency_response.png", "loops_nn_mrc.png",
              "loops_mr_viscous.png", "time_history_nn_mrc.png", "current_nn_mrc.png"):
        assert (out / f).is_file(), f
    table = (out / "table.md").read_text()
    assert "0.0091" in table and "0.024" in table  # the paper's numbers beside ours
    readme = (out / "README.md").read_text()
    assert "stand-in" in readme  # the networks are named in the setup
    assert "seeds 0, 1, 2, 3, 4" in readme and "## Random excitation" in readme and "## Accelerations" in readme
    assert not list(out.glob(".*.tmp"))


@pytest.mark.e2e
def test_cli_runs_with_model_folders(nets, tmp_path, monkeypatch, capsys):
    """Two network pairs (paired in order); the README states the command with its seed, which reproduces the run."""
    inv, ref = nets
    for k in (1, 2):
        inv.save(tmp_path / f"inverse{k}")
        ref.save(tmp_path / f"reference{k}")
    monkeypatch.setattr(EvalConfig, "make", classmethod(lambda cls, quick=False, **kw: cls(**{**TINY, **kw})))
    rc = main(["--inverse", str(tmp_path / "inverse1"), str(tmp_path / "inverse2"), "--reference",
               str(tmp_path / "reference1"), str(tmp_path / "reference2"), "--out", str(tmp_path / "out"),
               "--seed", "3"])
    assert rc == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["protocol"]["random"]["seeds"] == [3, 4, 5, 6, 7]
    assert res["pairs"]["n"] == 2 and all(len(c["pairs"]) == 2 for c in res["acceptance"]["criteria"])
    assert res["pairs"]["rows"][0]["x5"] == res["pairs"]["rows"][1]["x5"]  # the same networks twice
    assert "acceptance" in capsys.readouterr().out
    cmd = res["meta"]["command"]
    assert cmd.startswith("python -m sysid.evaluate --seed 3 --inverse ") and f"{tmp_path}/reference2" in cmd
    assert f"`{cmd}`" in (tmp_path / "out" / "README.md").read_text()


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "no inverse model: run `python -m sysid.fit inverse"),
        (["--inverse", "{tmp}/nope", "--reference", "{tmp}/nope"], "does not exist"),
        (["--inverse", "{tmp}/empty", "--reference", "{tmp}/empty"], "holds no model file"),
        (["--inverse", "{tmp}/a", "{tmp}/b", "--reference", "{tmp}/a"], "2 --inverse but 1 --reference"),
        (["--seed", "99", "--inverse", "{tmp}/empty", "--reference", "{tmp}/empty"], "choose --seed outside"),
        (["--robustness", "--plant-card", "{tmp}/empty"], "no parameters.json"),
    ],
)
@pytest.mark.e2e
def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, args, message):
    (tmp_path / "empty").mkdir()
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = subprocess.run([sys.executable, "-m", "sysid.evaluate", *argv, "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and message in err
    assert not (tmp_path / "out").exists()


def test_controller_rate_is_the_networks_rate(nets):
    """A 3 kHz network runs the controller at 3 kHz; networks of two rates are refused; none stated: 1 kHz."""
    import dataclasses

    from sysid._errors import SysidError
    from sysid.evaluate import controller_dt

    inv, ref = nets
    fast = dataclasses.replace(ref, dt=1 / 3000)
    assert controller_dt(dataclasses.replace(inv, dt=None), fast) == 1 / 3000
    assert controller_dt(dataclasses.replace(inv, dt=None), dataclasses.replace(ref, dt=None)) == 1e-3
    with pytest.raises(SysidError, match="inverse network samples at 1000 Hz .* reference network at 3000 Hz"):
        controller_dt(inv, fast)


@pytest.mark.e2e
def test_cli_with_an_identified_spencer_damper_on_the_scaled_frame(nets, tmp_path, monkeypatch):
    """--damper CARD --frame scaled: the Spencer plant runs every controller and results.json records the frame,
    the card's hash and its command range, which sets the off/on levels (0 and 1 A here)."""
    import hashlib

    from test_plant import UTFSM_SPENCER, _card

    card = _card(tmp_path / "utfsm", "SpencerBoucWen", UTFSM_SPENCER, extra={"current_range": [0.0, 1.0]})
    inv, ref = nets
    inv.save(tmp_path / "inverse")
    ref.save(tmp_path / "reference")
    small = {**TINY, "sweep_ratios": (0.95, 1.05), "n_transient": 8, "n_measure": 2, "n_transient_mr_const": 8,
             "random_duration": 6.0, "random_transient": 1.0}
    monkeypatch.setattr(EvalConfig, "make", classmethod(lambda cls, quick=False, **kw: cls(**{**small, **kw})))
    assert main(["--inverse", str(tmp_path / "inverse"), "--reference", str(tmp_path / "reference"), "--damper",
                 str(card), "--frame", "scaled", "--out", str(tmp_path / "out")]) == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    p = res["protocol"]
    assert p["frame"]["kind"] == "scaled" and p["frame"]["scale"] > 10
    assert p["plant"]["model_class"] == "SpencerBoucWen"
    assert p["plant"]["card_sha256"] == hashlib.sha256((card / "parameters.json").read_bytes()).hexdigest()
    assert p["command_range"] == [0.0, 1.0]
    assert list(res["harmonic"]["passive_off"]["variants"]) == ["0A"]
    assert "i in {0, 1} A" in res["harmonic"]["clipped_optimal"]["description"]
    assert all(res["harmonic"][c]["damper"].get("current_max", 0.0) <= 1.0 for c in res["harmonic"])
    assert "pass" not in json.dumps(res["reference_checks"])  # docs/method.md values: not this case
    assert "Spencer (1997) Bouc-Wen model, command 0-1 A" in (tmp_path / "out" / "README.md").read_text()


def test_stress_cases_hold_the_benchmark_measures_and_a_linear_damper_is_linear(report):
    """The stress cases run every controller and the uncontrolled frame on the same records. Truth: the
    uncontrolled frame and the ideal viscous damper are linear, so on the same record scaled by 4 (0.15 and 0.6
    m/s^2 RMS, same seed) their responses scale by 4 and their J ratios are equal (to the results' rounding to 6
    significant digits: 5e-6 relative per number, 2e-5 for a ratio of ratios)."""
    res, out = report
    st = res["stress"]
    kinds = [c["kind"] for c in st["cases"]]
    assert kinds == ["random", "random", "earthquake"]
    assert set(st["controllers"]) == set(CONTROLLER_KEYS) - {"uncontrolled"}  # the reference of every J
    u = st["uncontrolled"]
    assert u[1]["drift_peak"] == pytest.approx(4 * u[0]["drift_peak"], rel=2e-5)
    assert u[1]["shear_rms"] == pytest.approx(4 * u[0]["shear_rms"], rel=2e-5)
    pv = st["controllers"]["passive_viscous"]
    for k in ("drift_peak", "acc_peak", "shear_peak", "drift_rms"):
        assert pv[1]["J"][k] == pytest.approx(pv[0]["J"][k], rel=2e-5)
        assert 0 < pv[0]["J"][k] < 1  # a damper reduces the bare frame's response
    # the MR damper is not linear: its J moves with intensity (near locked at the low level)
    nn = st["controllers"]["passive_off"]
    assert abs(nn[1]["J"]["drift_peak"] - nn[0]["J"]["drift_peak"]) > 1e-3
    assert "Across intensities" in (out / "table.md").read_text() and "stress.png" in res["figures"]


def test_cli_runs_a_users_ground_motion_and_refuses_a_malformed_one(nets, tmp_path, monkeypatch, capsys):
    """--ground-motion FILE.AT2 adds the record to the stress cases (scaled as asked); a malformed file is one line
    naming the file and its line, exit 2, and nothing is written."""
    import numpy as np

    inv, ref = nets
    inv.save(tmp_path / "inverse")
    ref.save(tmp_path / "reference")
    t = np.arange(1500) * 0.01
    ag = 0.05 * np.sin(2 * np.pi * 1.1 * t) * np.exp(-0.2 * t)  # [g]
    vals = "\n".join("  ".join(f"{v:.7E}" for v in ag[k:k + 5]) for k in range(0, ag.size, 5))
    at2 = tmp_path / "quake.AT2"
    at2.write_text("PEER NGA STRONG MOTION DATABASE RECORD\nTest event, test station, 000\n"
                   "ACCELERATION TIME SERIES IN UNITS OF G\nNPTS=  1500, DT=   .0100 SEC\n" + vals + "\n")
    monkeypatch.setattr(EvalConfig, "make", classmethod(lambda cls, quick=False, **kw: cls(**{**TINY, **kw})))
    base = ["--inverse", str(tmp_path / "inverse"), "--reference", str(tmp_path / "reference")]
    rc = main([*base, "--ground-motion", str(at2), "--gm-amplitude-scale", "2", "--out", str(tmp_path / "out")])
    assert rc == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    case = res["stress"]["cases"][-1]
    assert case["kind"] == "ground_motion" and case["level"] == pytest.approx(2 * 9.80665 * np.max(np.abs(ag)),
                                                                               rel=1e-6)
    assert "--ground-motion" in res["meta"]["command"] and "--gm-amplitude-scale 2" in res["meta"]["command"]
    bad = tmp_path / "bad.AT2"
    bad.write_text("PEER NGA STRONG MOTION DATABASE RECORD\nx\nACCELERATION TIME SERIES IN UNITS OF G\nnothing\n1 2\n")
    capsys.readouterr()
    rc = main([*base, "--ground-motion", str(bad), "--out", str(tmp_path / "out2")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "bad.AT2" in err and "line 4" in err
    assert not (tmp_path / "out2").exists()


def test_the_uncontrolled_frame_is_a_row_of_every_table_and_never_a_passive_candidate(report):
    """The bare frame is the first row of the harmonic, sweep, random and acceleration tables, with no damper
    force; it never stands as the best passive damper. Truth: its harmonic x5 and a5 are the steady amplitudes of
    its transfer function (tolerance 0.5%: it starts on its periodic orbit, no start-up left)."""
    res, out = report
    for group in ("harmonic", "sweep", "random"):
        assert next(iter(res[group])) == "uncontrolled"
    h = res["harmonic"]["uncontrolled"]
    assert h["damper"]["force_max"] == 0.0 and res["random"]["uncontrolled"]["damper"]["force_max"] == 0.0
    assert res["random_best_passive"]["controller"] != "uncontrolled"
    p = res["protocol"]["harmonic"]
    assert p["bare_frame_start"] == "periodic orbit"  # 0.5% damping of the first mode: no start from rest
    fr = reference_frame()
    a, om = p["accel_amplitude_m_s2"], p["omega_rad_s"]
    X = np.linalg.solve(fr.K() - om**2 * fr.M() + 1j * om * fr.C(), -fr.M() @ np.ones(fr.n) * a)
    assert h["x5"] == pytest.approx(abs(X[-1]), rel=5e-3)
    assert h["a5"] == pytest.approx(abs(a - om**2 * X[-1]), rel=5e-3)
    text = (out / "README.md").read_text()
    for title in ("## Random excitation", "## Accelerations", "## All controllers", "## Every variant"):
        section = text.split(title, 1)[1].split("\n## ", 1)[0]
        assert "| uncontrolled |" in section, title
        assert "force" in section.split("\n|---", 1)[0].split("\n| controller", 1)[1], title  # a peak-force column


def test_only_the_bare_frame_starts_on_its_periodic_orbit(nets):
    """The bare frame's harmonic runs start on its periodic orbit (with only the frame's own damping a start from
    rest needs hundreds of cycles); every damper starts from rest with the protocol's transient (the constant
    current has no law either, yet it is a damper: its longer transient, from rest)."""
    from sysid.control import Plant
    from sysid.control.calibration import calibrate
    from sysid.control.excitation import Harmonic
    from sysid.control.simulate import ClosedLoop
    from sysid.evaluate.families import build_families
    from sysid.evaluate.protocol import harmonic_start, passive_on_grid

    cfg = EvalConfig(**TINY)
    fr, plant = reference_frame(), Plant.table1()
    fam, diag, _ = build_families(calibrate(fr), fr, plant, [nets], cfg, passive_on_grid(plant, cfg))
    assert [k for k, f in {**fam, **diag}.items() if f.periodic_start] == ["uncontrolled"]
    assert fam["uncontrolled"].n_transient == cfg.n_transient
    assert fam["passive_on"].n_transient == fam["passive_off"].n_transient == cfg.n_transient_mr_const
    assert all(f.n_transient == cfg.n_transient for k, f in {**fam, **diag}.items()
               if k not in ("passive_on", "passive_off"))
    cl, h = ClosedLoop(fr, plant), Harmonic(0.5, 6.0)
    assert harmonic_start(cl, fam["uncontrolled"], h) == pytest.approx(cl.periodic_state(h))
    assert harmonic_start(cl, fam["passive_on"], h) is None

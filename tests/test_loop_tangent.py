"""Forward sensitivities through the NN-MRC loop (sysid.control.loop_tangent) and the Levenberg-Marquardt tuning on
the closed-loop response (sysid.design.loop_tuning, python -m sysid.fit tune-loop)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sysid.artefacts import load_policy
from sysid.control.calibration import calibrate
from sysid.control.controllers import NNMRC
from sysid.control.excitation import kanai_tajimi, sweep
from sysid.control.kernel_plant import damper_force
from sysid.control.loop_tangent import LoopTangent, TangentCase, damper_partials
from sysid.control.simulate import ClosedLoop
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen, spencer_rates, zdot

ROOT = Path(__file__).resolve().parents[1]
PAIR = ROOT / "tests/data/export_pair"


@pytest.fixture(scope="module")
def table1_loop():
    loop = ClosedLoop()
    ctl = NNMRC(g=float(calibrate(loop.frame).g_opt_formula),
                reference_policy=load_policy(PAIR / "reference", role="reference"),
                inverse_policy=load_policy(PAIR / "inverse", role="inverse"))
    return loop, ctl


def _rates(dkind, dpar, s):
    z, y, x, v, u = s
    if dkind == 1:
        yd, zd = spencer_rates(dpar, y, z, x, v, u)
    else:
        yd, zd = 0.0, zdot(z, v, dpar[7], dpar[8], dpar[9], dpar[10])
    return np.array([damper_force(dkind, dpar, z, y, x, v, u), zd, yd])


@pytest.mark.parametrize("model", [ClassicBoucWen.table1(), SpencerBoucWen.spencer1997()], ids=["classic", "spencer"])
def test_damper_partials_match_finite_differences(model):
    # central differences with steps 1e-6 of each coordinate's scale: truncation error ~1e-12 relative, so 1e-6
    # leaves room for rounding and still catches a wrong term (each term is O(1) of the largest partial)
    dkind = 1 if isinstance(model, SpencerBoucWen) else 0
    dpar = np.ascontiguousarray(model.to_vector(), dtype=float)
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = np.array([rng.uniform(-1, 1) * (0.01 if dkind else 1.0), rng.uniform(-5e-3, 5e-3),
                      rng.uniform(-0.01, 0.01), rng.uniform(-0.2, 0.2), rng.uniform(0.1, 1.5)])
        part = np.zeros((3, 5))
        damper_partials(dkind, dpar, *s, part)
        num = np.zeros((3, 5))
        for c in range(5):
            h = 1e-6 * max(abs(s[c]), 1e-3)
            e = np.zeros(5)
            e[c] = h
            num[:, c] = (_rates(dkind, dpar, s + e) - _rates(dkind, dpar, s - e)) / (2 * h)
        for r in range(3):
            scale = max(np.abs(num[r]).max(), 1e-12)
            np.testing.assert_allclose(part[r], num[r], rtol=0, atol=1e-6 * scale)


def test_the_tangent_run_reproduces_the_kernel(table1_loop):
    loop, ctl = table1_loop
    ex = sweep(loop.omega1, [1.037])[0]
    lt = LoopTangent(loop, ctl, every=1)
    run = lt.run(lt.theta0, [TangentCase(ex, 3 * ex.period, (0.0, 3 * ex.period), "h")])[0]
    ref = loop.simulate(ctl, ex, duration=3 * ex.period).response
    N = run.time.size
    # the same operations in the same order: equal to rounding (the forward values never see the tangent)
    np.testing.assert_allclose(run.x_top, ref.x[:N, -1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.command, ref.current[:N], rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.force, ref.force[:N], rtol=0, atol=1e-9)


@pytest.mark.parametrize("which", ["reference", "inverse"])
def test_the_loop_jacobian_matches_finite_differences(table1_loop, which):
    """Directional derivatives of the recorded top-floor displacement and command over 1 s of a harmonic and of
    a random record against central differences (step 1e-7 along a unit-variance direction).

    The loop is non-smooth (command clip, passivity switch) and its sensitivities grow along the run (over two
    periods of this pair the derivative reaches 19 m per unit weight and the quotient needs steps of 1e-9 to
    agree to 1e-6): over 1 s, steps 1e-7 to 1e-9 agree to 1e-6 relative (measured); the tolerance 1e-4 of the
    largest derivative leaves room for the quotient's truncation error and fails for a missing or wrong term
    (those differ at order 1)."""
    loop, ctl = table1_loop
    lt = LoopTangent(loop, ctl, every=1)
    ex = sweep(loop.omega1, [1.037])[0]
    rec = kanai_tajimi(2.0, loop.dt, seed=7, rms=0.3, fade=0.5)
    cases = [TangentCase(ex, 1.0, (0.0, 1.0), "h"), TangentCase(rec, 1.0, (0.0, 1.0), "r")]
    th = lt.theta0
    runs = lt.run(th, cases)
    a, b, c, _ = np.cumsum(lt.sizes)
    d = np.zeros(th.size)
    sl = slice(0, b) if which == "reference" else slice(b, None)
    d[sl] = np.random.default_rng(3).standard_normal(d[sl].size)
    eps = 1e-7
    plus = lt.run(th + eps * d, cases, jacobian=False)
    minus = lt.run(th - eps * d, cases, jacobian=False)
    for r, p, m in zip(runs, plus, minus, strict=True):
        for an, fp, fm in ((r.d_x_top @ d, p.x_top, m.x_top), (r.d_command @ d, p.command, m.command)):
            fd = (fp - fm) / (2 * eps)
            assert np.abs(an).max() > 0
            np.testing.assert_allclose(an, fd, rtol=0, atol=1e-4 * np.abs(an).max())


def test_a_horizon_longer_than_the_run_is_the_exact_derivative_and_a_short_one_restarts_it(table1_loop):
    loop, ctl = table1_loop
    lt = LoopTangent(loop, ctl, every=1)
    ex = sweep(loop.omega1, [0.937])[0]
    case = [TangentCase(ex, 1.0, (0.0, 1.0), "h")]
    exact = lt.run(lt.theta0, case)[0]
    long = lt.run(lt.theta0, case, horizon=5.0)[0]
    np.testing.assert_array_equal(exact.d_x_top, long.d_x_top)
    short = lt.run(lt.theta0, case, horizon=0.25)[0]
    k = 250  # the restart sample: the state's sensitivity starts from zero there
    assert np.abs(short.d_x_top[k]).max() == 0.0 and np.abs(exact.d_x_top[k]).max() > 0.0
    np.testing.assert_array_equal(short.d_x_top[:k], exact.d_x_top[:k])
    with pytest.raises(Exception, match="horizon"):
        lt.run(lt.theta0, case, horizon=0.0)


def test_split_and_theta_round_trip(table1_loop):
    loop, ctl = table1_loop
    lt = LoopTangent(loop, ctl)
    th = lt.theta0 + 0.01
    ref, inv = lt.split(th)
    lt2 = LoopTangent(loop, lt.controller_at(th))
    np.testing.assert_array_equal(lt2.theta0, th)
    assert ref.features == ctl.reference_policy.features and inv.features == ctl.inverse_policy.features
    with pytest.raises(Exception, match="weights"):
        lt.split(th[:-1])


def test_tuning_takes_only_steps_that_lower_the_loss_and_keeps_the_best_validation(table1_loop):
    from sysid.design.loop_tuning import LoopTuning, tuning_cases
    from sysid.design.validation import InverseValidation

    loop, ctl = table1_loop
    val = InverseValidation(loop.frame, loop.plant, seeds=(101,), random_duration=15.0, ratios=())
    cases = tuning_cases(loop.omega1, dt=loop.dt, ratios=(0.937,), accels=(1.3,), pga=None, random_rms=None)
    tu = LoopTuning(loop, val, ctl, cases=cases, max_iter=3)
    res = tu.fit()
    assert res.iterations, "no iteration ran"
    for row in res.iterations:
        if row["accepted"]:
            assert row["loss_new"] < row["loss"]
    scores = [res.initial["validation"]["score"]] + [r["validation_score"] for r in res.iterations if r["accepted"]]
    assert res.final["validation"]["score"] == pytest.approx(min(scores), rel=1e-12)
    # the kept controller's own loss is the recorded one (the residuals of the kept weights)
    r, _, _ = tu.residuals(LoopTangent(loop, res.controller).theta0, False)
    assert float(r @ r) == pytest.approx(res.final["loss"], rel=1e-12)
    assert res.controller.name == "nn_mrc_tuned"
    assert math.isfinite(res.law_deviation["before"]) and math.isfinite(res.law_deviation["after"])


def _nets(folder: Path, plant: dict | None = None, frame: dict | None = None) -> Path:
    """An nn-mrc-like folder holding the export pair, with a recipe card recording ``plant`` and ``frame``."""
    for role in ("inverse", "reference"):
        d = folder / role / "model"
        d.mkdir(parents=True)
        for f in (PAIR / role).iterdir():
            (d / f.name).write_bytes(f.read_bytes())
    if plant is not None:
        (folder / "card.json").write_text(json.dumps({"model_type": "nn_mrc_recipe", "plant": plant,
                                                      "frame": frame or {"kind": "reference"}}))
    return folder


def test_tune_loop_cli_writes_policy_folders_the_loop_reads(tmp_path):
    from sysid.control.plant import Plant
    from sysid.fit import main

    # the recipe card records the plant it was loop-trained for: here the one --damper gives (table1)
    nets = _nets(tmp_path / "nets", Plant.table1().to_dict())
    out = tmp_path / "tuned"
    assert main(["tune-loop", "--networks", str(nets), "--quick", "--quiet", "--out", str(out)]) == 0
    card = json.loads((out / "card.json").read_text())
    assert card["model_type"] == "nn_mrc_tuned" and card["tuning_excitations"] and "other_plant" not in card
    p = card["pairs"][0]
    assert p["validation_after"] <= p["validation_before"]
    assert p["iterations"] and "loss" in p["iterations"][0]
    inv = load_policy(out / "inverse" / "model", role="inverse")
    ref = load_policy(out / "reference" / "model", role="reference")
    loop = ClosedLoop()
    tuned = NNMRC(g=float(calibrate(loop.frame).g_opt_formula), reference_policy=ref, inverse_policy=inv)
    # the saved weights reproduce the kept pair's validation score (the card's) through the kernel
    from sysid.design.loop_tuning import ValidationScore
    from sysid.design.validation import InverseValidation

    val = InverseValidation(loop.frame, loop.plant, random_duration=20.0)
    score = ValidationScore(loop, val, g=tuned.g)(tuned)["score"]
    assert score == pytest.approx(p["validation_after"], rel=1e-9)


def test_tune_loop_cli_refuses_a_folder_without_pairs(tmp_path, capsys):
    from sysid.fit import main

    assert main(["tune-loop", "--networks", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no network pair" in err[0]


def test_tune_loop_refuses_a_plant_the_networks_were_not_trained_for_unless_asked(tmp_path, capsys):
    """The networks' recipe card records the plant and frame they were loop-trained for: tuning them for another
    one (a re-identified damper, the wrong --frame) is refused with one line that names what differs and the
    options that fix it; ``--other-plant`` tunes them on purpose and the card says for what."""
    from sysid.control.plant import Plant
    from sysid.fit import main

    other = Plant.table1().to_dict()
    other["parameters"] = {**other["parameters"], "gamma": 300.0}
    other["description"] = "a re-identified damper"
    nets = _nets(tmp_path / "nets", other)
    assert main(["tune-loop", "--networks", str(nets), "--quick", "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gamma" in err[0] and "--other-plant" in err[0] and "a re-identified damper" in err[0]
    assert not (tmp_path / "o").exists()
    # the right plant on the wrong frame
    nets2 = _nets(tmp_path / "nets2", Plant.table1().to_dict(), {"kind": "scaled", "scale": 2.0})
    assert main(["tune-loop", "--networks", str(nets2), "--quick", "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame is kind scaled" in err[0]
    # on purpose: it runs and the card records the difference
    out = tmp_path / "tuned"
    assert main(["tune-loop", "--networks", str(nets), "--quick", "--quiet", "--other-plant", "--out",
                 str(out)]) == 0
    card = json.loads((out / "card.json").read_text())
    assert "gamma" in card["other_plant"]
    assert "another plant" in (out / "model_card.md").read_text()
    # the tuned networks' cards record the plant and frame they were tuned for, and the evaluation checks them
    from sysid.evaluate import main as evaluate_main
    from sysid.evaluate._cli import _check_plants, build_parser

    pair = ["--inverse", str(out / "inverse" / "model"), "--reference", str(out / "reference" / "model")]
    assert evaluate_main([*pair, "--frame", "scaled", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame is kind reference, not scaled" in err[0] and "--other-plant" in err[0]
    card = json.loads((out / "inverse" / "model" / "card.json").read_text())
    card["plant"] = other
    (out / "inverse" / "model" / "card.json").write_text(json.dumps(card))
    assert evaluate_main([*pair, "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gamma" in err[0] and "--inverse" in err[0]
    assert not (tmp_path / "e").exists()
    args = build_parser().parse_args([*pair, "--other-plant", "--out", str(tmp_path / "e")])
    recorded = _check_plants(args, Plant.table1(), {"kind": "reference"})
    assert list(recorded) == [str(out / "inverse" / "model")] and "gamma" in recorded[str(out / "inverse" / "model")]

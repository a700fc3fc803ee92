"""Closed-loop validation of inverse models and the force history their past force lags read in the loop."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from sysid._errors import DataError
from sysid.artefacts import load_policy
from sysid.control import (
    ClosedLoop,
    ConstantCurrent,
    ExactInverseFNS,
    FNSNNInverse,
    calibrate,
    paper_harmonic,
    reference_frame,
    sweep,
    with_force_history,
)
from sysid.control.simulate import harmonic_scenario
from sysid.control.standin import standin_inverse, standin_reference
from sysid.design.validation import (
    VALIDATION_RATIOS,
    VALIDATION_SEEDS,
    InverseValidation,
    ReferenceValidation,
    law_deviation,
)


@pytest.fixture(scope="module")
def inv():
    return standin_inverse(seed=0)


@pytest.fixture(scope="module")
def validation():
    return InverseValidation(ratios=(0.9, 1.15), seeds=(101,), random_duration=15.0, n_transient=20, n_measure=3)


def test_force_history_maps_only_the_past_lags(inv):
    m = with_force_history(inv, "measured")
    for a, b in zip(inv.features, m.features, strict=True):
        if a.signal == "f":
            assert b.signal == ("f_meas" if a.shift >= 1 else "f")  # lag 0 is always the desired force
        else:
            assert b == a
    assert any(f.signal == "f_meas" for f in m.features)
    back = with_force_history(m, "desired")
    assert back.features == inv.features
    assert inv.features != m.features  # the input policy is unchanged
    with pytest.raises(DataError, match="force history must be one of"):
        with_force_history(inv, "estimated")


def test_force_history_changes_the_loop_only_through_the_past_lags(inv):
    cl = ClosedLoop(reference_frame())
    g = calibrate(cl.frame).g_opt_formula
    exc = paper_harmonic()
    m = with_force_history(inv, "measured")
    # zero the weights of the past force lags: both histories must then give the same response
    W0 = inv.layers[0][0].copy()
    past = [j for j, f in enumerate(inv.features) if f.signal == "f" and f.shift >= 1]
    W0[:, past] = 0.0
    blind = dataclasses.replace(inv, layers=[(W0, inv.layers[0][1]), *inv.layers[1:]])
    runs = [FNSNNInverse(g=g, inverse_policy=p) for p in (inv, m, blind, with_force_history(blind, "measured"))]
    x5 = [r.metrics()["x5"] for r in cl.run([harmonic_scenario(c, exc, n_transient=20, n_measure=3) for c in runs])]
    assert x5[2] == x5[3]  # the channel switch touches nothing but the past force lags
    assert abs(x5[0] - x5[1]) > 1e-6 * x5[0]  # and with them, the measured force really is fed


def test_validation_avoids_the_acceptance_frequencies_and_seeds():
    """Every validation harmonic is at least 5% in frequency from the harmonic acceptance case and from every sweep
    point of the full and the quick protocol; the validation seeds are not the evaluation's random seeds."""
    from sysid.evaluate import EvalConfig, acceptance_frequency_ratios

    ratio = paper_harmonic().omega / ClosedLoop(reference_frame()).omega1
    acc = acceptance_frequency_ratios()
    assert acc[0] == pytest.approx(ratio) and len(acc) >= 1 + 21  # 0.974 f1 and the sweep points (21 full, 13 quick)
    assert min(abs(v / a - 1.0) for v in VALIDATION_RATIOS for a in acc) >= 0.05
    for quick in (False, True):
        assert not set(EvalConfig.make(quick=quick).random_seeds()) & set(VALIDATION_SEEDS)


def test_validation_baseline_is_the_exact_inverse(validation):
    cl = validation.loop
    exc = sweep(cl.omega1, (0.9, 1.15))
    direct = [r.metrics()["x5"] for r in cl.run([harmonic_scenario(ExactInverseFNS(g=validation.g), e,
                                                                    n_transient=20, n_measure=3) for e in exc])]
    assert validation.baseline[:2] == pytest.approx(direct, rel=1e-12)
    assert validation.labels == ["harmonic 0.9 f1", "harmonic 1.15 f1", "random seed 101"]


def test_validation_ranks_a_trained_inverse_above_a_constant_current(validation, inv):
    """A trained inverse costs little against the exact inverse; 0 A (a passive-off damper) costs a lot.

    The score is the random record's ratio (the harmonics are reported, not scored). At resonance the 0 A damper
    gives about 150 mm against the exact inverse's 19 mm (docs/method.md section 6); over a short random record
    the gap is smaller (measured 1.42x against the stand-in's 1.10x), so the bounds are 1.3x and 0.2 above the
    trained network; off resonance the 0 A damper is worse still (2.5x at 0.9 f1), which the worst ratio, over
    every case, must show. The stand-in network is within 50% of the exact inverse everywhere.
    """
    good = validation.evaluate(inv)
    zero = validation.evaluate(with_force_history(inv, "desired"), i_max=1e-9)  # current clipped to ~0 A
    assert 0.5 < good["score"] < 1.5 and good["max_ratio"] < 1.5
    assert [c["scored"] for c in good["cases"]] == [False, False, True]
    assert good["score"] == pytest.approx(good["cases"][2]["ratio"], rel=1e-12)
    assert zero["score"] > max(1.3, good["score"] + 0.2)
    assert zero["max_ratio"] == pytest.approx(max(c["ratio"] for c in zero["cases"]), rel=1e-12)
    assert zero["max_ratio"] > 2.0
    assert good == validation.evaluate(inv)  # deterministic
    assert len(good["cases"]) == 3 and all(c["x5"] > 0 for c in good["cases"])
    # a 0 A current everywhere is the passive-off damper: same responses as ConstantCurrent(0)
    off = validation._x5(ConstantCurrent(current=0.0))
    assert np.allclose([c["x5"] for c in zero["cases"]], off, rtol=1e-3)


def test_validation_scores_the_harmonics_without_random_records():
    only_h = InverseValidation(ratios=(0.9, 1.15), seeds=(), n_transient=20, n_measure=3)
    assert only_h.scored.tolist() == [True, True]


def test_validation_refuses_bad_settings():
    with pytest.raises(DataError, match="at least one"):
        InverseValidation(ratios=(), seeds=())
    with pytest.raises(DataError, match="gain"):
        InverseValidation(gain="best")


def _tiny_tune(out, *extra):
    return [sys.executable, "-m", "sysid.fit", "tune", "inverse", "--dataset", "rotary_mr", "--damper", "table1",
            "--objective", "closed-loop", "--trials", "2", "--epochs", "4", "--stride", "64", "--seed", "3",
            "--quiet", "--out", str(out), *extra]


@pytest.mark.e2e
def test_closed_loop_search_writes_a_model_that_reproduces_its_trial(tmp_path):
    r = subprocess.run(_tiny_tune(tmp_path / "t"), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    card = json.loads((tmp_path / "t" / "model" / "card.json").read_text())
    s, cl = card["search"], card["closed_loop"]
    assert s["study"] == "inverse-closed-loop-rotary_mr"
    assert cl["force_history"] == s["best_params"]["force_history"]
    # the final model is retrained with the trial's seed and parameters: same closed-loop score
    assert cl["validation"]["score"] == pytest.approx(s["best_value"], rel=1e-9)
    pol = load_policy(tmp_path / "t" / "model", role="inverse")
    has_meas = any(f.signal == "f_meas" for f in pol.features)
    assert has_meas == (cl["force_history"] == "measured")
    md = (tmp_path / "t" / "model" / "model_card.md").read_text()
    assert "## Closed loop" in md and "exact inverse" in md


@pytest.mark.e2e
def test_closed_loop_objective_is_refused_for_other_searches(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sysid.fit", "tune", "narx", "--objective", "closed-loop",
                        "--trials", "1", "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=300)
    assert r.returncode != 0
    assert "applies to `tune inverse` and `tune reference`" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.e2e
def test_inverse_cli_records_the_force_history(tmp_path):
    out = tmp_path / "inv"
    r = subprocess.run([sys.executable, "-m", "sysid.fit", "inverse", "--dataset", "rotary_mr", "--epochs", "3",
                        "--stride", "64", "--force-history", "measured", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((out / "card.json").read_text())["closed_loop"] == {"force_history": "measured"}
    pol = load_policy(out, role="inverse")
    assert [f.shift for f in pol.features if f.signal == "f_meas"] and \
        [f.shift for f in pol.features if f.signal == "f"] == [0]


# ------------------------------------------------------------------------------------------------
# reference network in closed loop
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ref_validation():
    return ReferenceValidation(ratios=(1.05,), seeds=(101,), random_duration=15.0, n_transient=20, n_measure=3)


def test_law_deviation_of_the_ideal_law_is_zero(ref_validation):
    """The ideal F+NS law through the exact inverse (energy estimate) deviates from itself by rounding only."""
    cl = ref_validation.loop
    r = cl.run([harmonic_scenario(ExactInverseFNS(g=ref_validation.g), sweep(cl.omega1, (1.05,))[0],
                                  n_transient=20, n_measure=3, record=True)])[0]
    assert law_deviation(r, ref_validation.g, cl.omega1) < 1e-9
    with pytest.raises(DataError, match="recorded run"):
        law_deviation(cl.run([harmonic_scenario(ExactInverseFNS(g=ref_validation.g), sweep(cl.omega1, (1.05,))[0],
                                                n_transient=1, n_measure=1)])[0], ref_validation.g, cl.omega1)


def test_reference_validation_separates_a_good_network_from_a_wrong_one(ref_validation):
    """The stand-in network follows the law in the loop; the same network with its output sign flipped (a
    force that opposes dissipation, which the damper turns into 0 A) deviates by far more than the 50% caveat
    threshold of the evaluation."""
    from sysid.evaluate import CAVEAT_REFERENCE_DEVIATION

    ref = standin_reference(ref_validation.loop.omega1, seed=0)
    good = ref_validation.evaluate(ref)
    assert good["law_deviation"] < CAVEAT_REFERENCE_DEVIATION and good["spread"] < 0.05
    assert 0.8 < good["x5_ratio"] < 1.25
    (W, b) = ref.layers[-1]
    flipped = dataclasses.replace(ref, layers=[*ref.layers[:-1], (-W, -b)])
    bad = ref_validation.evaluate(flipped)
    assert bad["law_deviation"] > 2 * CAVEAT_REFERENCE_DEVIATION
    assert [c["excitation"] for c in bad["cases"]] == ["harmonic 1.05 f1", "random seed 101"]


@pytest.mark.e2e
def test_reference_cli_closed_loop_check(tmp_path):
    out = tmp_path / "ref"
    r = subprocess.run([sys.executable, "-m", "sysid.fit", "reference", "--epochs", "5", "--stride", "8",
                        "--closed-loop-check", "--quiet", "--out", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    v = json.loads((out / "card.json").read_text())["closed_loop"]["validation"]
    assert len(v["cases"]) == len(VALIDATION_RATIOS) + len(VALIDATION_SEEDS) and np.isfinite(v["law_deviation"])
    assert "## Closed loop" in (out / "model_card.md").read_text()


@pytest.mark.e2e
def test_closed_loop_reference_search_reproduces_its_trial(tmp_path):
    out = tmp_path / "rs"
    r = subprocess.run([sys.executable, "-m", "sysid.fit", "tune", "reference", "--objective", "closed-loop",
                        "--trials", "2", "--epochs", "4", "--stride", "16", "--seed", "2", "--quiet",
                        "--start-from-default", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    card = json.loads((out / "model" / "card.json").read_text())
    s, v = card["search"], card["closed_loop"]["validation"]
    assert s["study"] == "reference-closed-loop-reference-frame"
    assert v["law_deviation_mean"] == pytest.approx(s["best_value"], rel=1e-9)
    assert "force_history" not in s["best_params"]  # the reference search keeps the reference space
    import optuna

    from sysid.search.setups import DEFAULT_TRIALS

    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / "study.journal")))
    trials = storage.get_all_trials(storage.get_study_id_from_name(s["study"]))
    assert [t.number for t in trials] == [0, 1]  # the enqueued default counts against --trials
    assert trials[0].params == DEFAULT_TRIALS["reference"]
    assert trials[1].params != trials[0].params

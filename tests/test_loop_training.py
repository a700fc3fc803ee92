"""Loop-trained NN-MRC (sysid.design.loop_training): labels, the round logic, disjoint excitations, seeds."""

from pathlib import Path

import numpy as np
import pytest

from sysid._errors import SysidError
from sysid.control import reference_frame
from sysid.control.controllers import ExactInverseFNS
from sysid.control.excitation import sweep
from sysid.control.plant import Plant, load_plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario
from sysid.design.loop_training import (
    TRAINING_RATIOS,
    TRAINING_SEEDS,
    LoopTraining,
    inverse_labels,
    reference_labels,
    training_excitations,
)
from sysid.design.validation import VALIDATION_RATIOS, VALIDATION_SEEDS, InverseValidation

ROOT = Path(__file__).resolve().parents[1]


def _expert_run(plant):
    from sysid.control import calibrate
    from sysid.control.frames import resolve_frame

    frame = resolve_frame("reference" if plant.source == "table1" else "scaled", plant)[0]
    loop = ClosedLoop(frame, plant)
    g = float(calibrate(frame).g_opt_formula)
    exc = sweep(loop.omega1, [1.1])[0]
    r = loop.run([harmonic_scenario(ExactInverseFNS(g=g), exc, n_transient=3, n_measure=2, record=True)])[0]
    return loop, g, r.response


@pytest.mark.parametrize("plant", ["table1", "utfsm"])
def test_labels_are_the_expert_commands_and_the_law_it_tracks(plant):
    """Run the exact inverse tracking F+NS and relabel its own states: the inverse labels must be the commands it
    sent (same function, same state, same clip: to rounding) and the reference labels the force over the gain it
    asked for (the kernel's law and fns_law are one law). Classic Table 1 and the committed Spencer card."""
    p = Plant.table1() if plant == "table1" else load_plant(ROOT / "reports" / "bouc-wen-utfsm_mts")
    loop, g, R = _expert_run(p)
    lab = inverse_labels(loop, R)
    assert R.current.size > 1000 and np.ptp(R.current) > 0.1 * (p.on - p.off)  # the command moves
    np.testing.assert_allclose(lab, R.current, rtol=0, atol=1e-9 * p.on)
    np.testing.assert_allclose(g * reference_labels(R, loop.omega1), R.force_des, rtol=1e-12, atol=1e-12)


def test_training_excitations_are_disjoint_from_validation_and_evaluation():
    """No training harmonic is an acceptance case: every acceptance harmonic (the harmonic case, every sweep point)
    is at the paper's base acceleration and every training one at 0.7 or 1.3 times it; none is at the harmonic
    case's frequency or at a validation frequency. The training seeds are not the validation seeds, and the
    evaluation refuses them."""
    from sysid.control.excitation import PAPER_BASE_DISPLACEMENT, PAPER_OMEGA
    from sysid.evaluate.protocol import EvalConfig, acceptance_frequency_ratios

    harm, sampled = training_excitations(7.0, dt=1e-3)
    a0 = PAPER_OMEGA**2 * PAPER_BASE_DISPLACEMENT
    assert len(harm) == 2 * len(TRAINING_RATIOS)
    assert all(min(abs(e.amplitude / a0 - s) for s in (0.7, 1.3)) < 1e-12 for e in harm)
    for r in TRAINING_RATIOS:
        assert min(abs(r - u) for u in (acceptance_frequency_ratios()[0], *VALIDATION_RATIOS)) > 0.03, r
    assert not set(TRAINING_SEEDS) & set(VALIDATION_SEEDS)
    assert {e.seed for e in sampled} == set(TRAINING_SEEDS)
    with pytest.raises(SysidError, match="loop-trained networks' training records"):
        EvalConfig.make(quick=True, seed=200)  # seeds 200-204 hold 201


@pytest.fixture(scope="module")
def tiny():
    """A tiny recipe on Table 1: one aggregation round, a few epochs (the recipe's logic, not its accuracy)."""
    loop = ClosedLoop(reference_frame(), Plant.table1())
    val = InverseValidation(loop.frame, Plant.table1(), ratios=(0.7,), seeds=(101,), random_duration=10.0,
                            n_transient=5, n_measure=2)
    make = lambda: LoopTraining(loop, val, rounds=1, min_gain=0.0, epochs=8, stride=40, ref_stride=80,  # noqa: E731
                                n_transient=3, n_measure=2, n_synthetic=1, seed=3)
    return make, make().fit()


def test_rounds_aggregate_and_keep_the_best_round(tiny):
    _, res = tiny
    rows = res.rounds
    assert [r["round"] for r in rows] == [0, 1]
    assert rows[0]["states_from"].startswith("exact inverse") and rows[1]["states_from"] == "NN-MRC of round 0"
    # round 1 trains on everything round 0 had plus the states NN-MRC of round 0 met
    assert rows[1]["total_inv_samples"] == rows[0]["total_inv_samples"] + rows[1]["added_samples"]
    assert res.best_round == int(np.argmin([r["score"] for r in rows]))  # min_gain 0: strictly lower wins
    for r in rows:
        assert r["reference_training"]["stop_reason"] and r["inverse_training"]["stop_reason"]
        assert np.isfinite(r["law_deviation"]) and np.isfinite(r["force_tracking_error"])


def test_same_seed_same_networks(tiny):
    make, res = tiny
    again = make().fit()
    for a, b in ((res.reference, again.reference), (res.inverse, again.inverse)):
        for (Wa, ba), (Wb, bb) in zip(a.weights_, b.weights_, strict=True):
            np.testing.assert_array_equal(Wa, Wb)
            np.testing.assert_array_equal(ba, bb)
    assert [r["score"] for r in res.rounds] == [r["score"] for r in again.rounds]


def test_round_score_is_the_worse_of_validation_and_training_harmonics(tiny):
    """Each round's training-harmonic score is recomputed here from scratch (NN-MRC of the kept round and the
    exact inverse F+NS on the training harmonics, cycle-peak RMS of x5) and must equal the recorded one to
    rounding; the round score is the larger of it and the validation score."""
    make, res = tiny
    t = make()
    best = res.rounds[res.best_round]
    scs = lambda ctl: [harmonic_scenario(ctl, e, n_transient=t.n_transient, n_measure=t.n_measure)  # noqa: E731
                       for e in t.harm]
    g = t.gains[0]
    x_nn = np.array([r.metrics()["x5"] for r in t.loop.run(scs(t.nn_mrc(res.reference, res.inverse)(g)))])
    x_ex = np.array([r.metrics()["x5"] for r in t.loop.run(scs(ExactInverseFNS(g=g)))])
    assert len(t.harm) == 2 * len(TRAINING_RATIOS)
    np.testing.assert_allclose(best["band_score"], np.mean(x_nn / x_ex), rtol=1e-9)
    np.testing.assert_allclose(best["band_max_ratio"], np.max(x_nn / x_ex), rtol=1e-9)
    for r in res.rounds:
        assert r["score"] == max(r["validation_score"], r["band_score"])
        assert r["validation_score"] == r["validation"]["score"]


def test_validation_only_selection_scores_the_validation_records(tiny):
    make, _ = tiny
    t = make()
    t.select, t.rounds = "validation", 0
    rows = t.fit().rounds
    assert rows[0]["score"] == rows[0]["validation_score"] and np.isfinite(rows[0]["band_score"])
    with pytest.raises(SysidError, match="select must be"):
        LoopTraining(t.loop, t.validation, select="band")


def test_each_round_keeps_the_inverse_candidate_of_the_lowest_round_score(tiny):
    """Every round trains one inverse network per candidate seed and keeps the one of the lowest round score
    with the round's reference network; that candidate's score, from its own runs of the training harmonics,
    equals the round's score from the runs that gather the next round's states (the same scenarios: rtol 1e-12)."""
    make, res = tiny
    t = make()
    assert t.inverse_seeds() == [3, 1003, 2003]
    for r in res.rounds:
        cands = r["inverse_candidates"]
        assert [c["seed"] for c in cands] == t.inverse_seeds()
        chosen = [c for c in cands if c["chosen"]]
        assert len(chosen) == 1 and chosen[0]["score"] == min(c["score"] for c in cands)
        assert r["inverse_seed"] == chosen[0]["seed"]
        assert chosen[0]["validation_score"] == r["validation_score"]
        np.testing.assert_allclose(chosen[0]["score"], r["score"], rtol=1e-12)
        for c in cands:
            assert c["score"] == max(c["validation_score"], c["band_score"])


def test_one_inverse_candidate_is_the_runs_seed_and_none_is_refused(tiny):
    make, _ = tiny
    t = make()
    t.inverse_candidates, t.rounds = 1, 0
    rows = t.fit().rounds
    assert [c["seed"] for c in rows[0]["inverse_candidates"]] == [3] and rows[0]["inverse_seed"] == 3
    with pytest.raises(SysidError, match="at least one inverse network"):
        LoopTraining(t.loop, t.validation, inverse_candidates=0)

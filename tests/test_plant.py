"""The plant of the closed loop: Bouc-Wen cards as dampers, their command range in every controller."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from sysid._errors import DataError, SysidError
from sysid.control.calibration import calibrate
from sysid.control.controllers import ClippedOptimal, ConstantCurrent, ExactInverseFNS
from sysid.control.excitation import kanai_tajimi, paper_harmonic
from sysid.control.frames import scaled_frame
from sysid.control.plant import Plant, as_plant, load_plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario
from sysid.control.structure import reference_frame
from sysid.evaluate import EvalConfig, passive_on_grid
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

#: the joint Spencer fit of the UTFSM damper campaign (reports/bouc-wen-utfsm_mts, rounded): a realistic stiff
#: plant for the tests (n = 2, no current filter), not an expected value
UTFSM_SPENCER = dict(aa=123.3, ab=462.7, ac=-367.6, c0a=1060.0, c0b=7101.0, c1a=15160.0, c1b=107000.0, k0=0.0,
                     k1=1177.0, x0=-4.8e-4, gamma=18450.0, gamma_exp=-3.1, beta=0.0, beta_exp=-3.1, A=18450.0,
                     n=2.0, eta="inf")


def _card(folder, model_class: str, parameters: dict, *, mode: str = "joint", extra: dict | None = None):
    """A parameters.json as `python -m sysid.fit bouc-wen` writes it (the keys load_model and load_plant read)."""
    folder.mkdir(parents=True, exist_ok=True)
    d = {"format": "sysid.bouc-wen/1", "model_class": model_class, "mode": mode, **(extra or {})}
    if mode == "joint":
        d["parameters"] = parameters
    else:
        d["levels"] = [{"current": 0.0, "parameters": parameters}, {"current": 1.0, "parameters": parameters}]
    (folder / "parameters.json").write_text(json.dumps(d))
    return folder


@pytest.fixture(scope="module")
def spencer_card(tmp_path_factory):
    return _card(tmp_path_factory.mktemp("utfsm"), "SpencerBoucWen", UTFSM_SPENCER,
                 extra={"current_range": [0.0, 1.0]})


@pytest.fixture(scope="module")
def one_amp_card(tmp_path_factory):
    """The Table 1 model recorded with a 0-1 A training range."""
    return _card(tmp_path_factory.mktemp("t1_1A"), "ClassicBoucWen", ClassicBoucWen.table1().to_dict(),
                 extra={"current_range": [0.0, 1.0]})


def test_table1_and_cards_load_as_plants(spencer_card, tmp_path):
    t1 = load_plant("table1")
    assert t1.command_range == (0.0, 2.0) and t1.command_unit == "A" and t1.source == "table1"
    p = load_plant(spencer_card)
    assert isinstance(p.model, SpencerBoucWen) and not np.isfinite(p.model.eta)
    assert p.command_range == (0.0, 1.0) and p.command_unit == "A"  # no unit recorded: current
    assert p.card_sha256 == hashlib.sha256((spencer_card / "parameters.json").read_bytes()).hexdigest()
    rec = p.to_dict()
    assert rec["command_range"] == [0.0, 1.0] and rec["model_class"] == "SpencerBoucWen" and rec["card_sha256"]
    # the unit is read from the card when present (a voltage-commanded damper)
    v = load_plant(_card(tmp_path / "v", "SpencerBoucWen", SpencerBoucWen.spencer1997().to_dict(),
                         extra={"current_range": [0.0, 2.25], "command": "voltage"}))
    assert v.command_unit == "V" and v.label(0.5) == "0.5V"
    # a bare model: Table 1 is recognised, any other needs its range
    assert as_plant(ClassicBoucWen.table1()).command_range == (0.0, 2.0)
    assert as_plant(SpencerBoucWen.spencer1997(), (0.0, 2.0), "V").command_unit == "V"


@pytest.mark.parametrize("case, message", [
    ("per-current", "cannot be the closed-loop plant"),
    ("no-range", "no command range recorded"),
    ("bad-range", "need finite lo < hi"),
    ("bare-model", "has no command range"),
    ("missing", "does not exist"),
])
def test_bad_plants_are_refused_with_the_fix(tmp_path, case, message):
    par = ClassicBoucWen.table1().to_dict()
    with pytest.raises(SysidError, match=message):
        if case == "per-current":
            load_plant(_card(tmp_path / "pc", "SpencerBoucWen", UTFSM_SPENCER, mode="per-current"))
        elif case == "no-range":
            load_plant(_card(tmp_path / "nr", "ClassicBoucWen", par))
        elif case == "bad-range":
            load_plant(_card(tmp_path / "br", "ClassicBoucWen", par, extra={"current_range": [1.0, 1.0]}))
        elif case == "bare-model":
            ClosedLoop(reference_frame(), ClassicBoucWen(aa=5.0))
        else:
            load_plant(tmp_path / "nothing")


def test_command_range_reaches_the_controllers(one_amp_card):
    """A card with a 0-1 A range: the passive-on grid spans 0-1 A (8 levels of 1/8 A), clipped-optimal
    switches between 0 and 1 A, the exact inverse stays within 1 A, and a 1.5 A constant current is refused."""
    plant = load_plant(one_amp_card)
    assert passive_on_grid(plant, EvalConfig()) == tuple(k / 8 for k in range(1, 9))
    assert passive_on_grid(plant, EvalConfig.make(quick=True)) == tuple(k / 8 for k in range(2, 7))
    assert passive_on_grid(Plant.table1(), EvalConfig()) == (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
    frame = reference_frame()
    loop = ClosedLoop(frame, plant)
    g = calibrate(frame).g_opt_formula
    clip, exact = loop.run([
        harmonic_scenario(ClippedOptimal.lqr(frame, r=3e-3), paper_harmonic(), n_transient=3, n_measure=2,
                          record=True),
        harmonic_scenario(ExactInverseFNS(g=g), paper_harmonic(), n_transient=3, n_measure=2, record=True)])
    assert set(np.unique(clip.response.current)) == {0.0, 1.0}
    assert exact.response.current.max() == 1.0  # saturates at the top of the range, never above
    assert exact.stats["current_max"] == 1.0
    with pytest.raises(DataError, match=r"outside the plant's command range \[0, 1\]"):
        loop.run([harmonic_scenario(ConstantCurrent(current=1.5), paper_harmonic(), n_transient=1, n_measure=1)])
    with pytest.raises(DataError, match="i_max = 2 lies outside"):
        loop.run([harmonic_scenario(ExactInverseFNS(g=g, i_max=2.0), paper_harmonic(), n_transient=1, n_measure=1)])


def test_spencer_plant_loop_runs_and_the_exact_inverse_beats_passive_off(spencer_card):
    """The identified UTFSM Spencer damper on the frame sized for it: tracking the F+NS law through the exact
    (Spencer) inverse gives a far lower top-floor response than the damper left at 0 A. Measured: about 17 vs
    116 mm at the paper's resonant harmonic (on the reference case 19 vs 150 mm, docs/method.md section 6), so
    the bound asks for under half."""
    plant = load_plant(spencer_card)
    frame, _ = scaled_frame(plant)
    loop = ClosedLoop(frame, plant)
    g = calibrate(frame).g_opt_formula
    off, ex = loop.run([harmonic_scenario(ConstantCurrent(current=plant.off), paper_harmonic(), n_transient=40,
                                          n_measure=4),
                        harmonic_scenario(ExactInverseFNS(g=g), paper_harmonic(), n_transient=30, n_measure=4)])
    x_off, x_ex = off.metrics()["x5"], ex.metrics()["x5"]
    assert np.isfinite(x_ex) and x_ex < 0.5 * x_off
    assert 0.0 <= ex.stats["current_mean"] <= 1.0 and ex.stats["current_max"] <= 1.0
    # a random record runs too (sampled excitation, the Spencer state included)
    r = loop.simulate(ExactInverseFNS(g=g), kanai_tajimi(6.0, seed=4)).response
    assert np.all(np.isfinite(r.x)) and r.y is not None and np.ptp(r.y) > 0


def test_table1_as_a_card_reproduces_the_default_loop_bit_for_bit(tmp_path):
    """The default plant, Plant.table1() and the same model read from a card with its 0-2 A range give identical
    numbers (exact equality: the same arrays reach the same kernel)."""
    card = _card(tmp_path / "t1", "ClassicBoucWen", ClassicBoucWen.table1().to_dict(),
                 extra={"current_range": [0.0, 2.0]})
    frame = reference_frame()
    g = calibrate(frame).g_opt_formula
    scs = [harmonic_scenario(c, paper_harmonic(), n_transient=3, n_measure=2)
           for c in (ExactInverseFNS(g=g), ClippedOptimal.lqr(frame, r=3e-3), ConstantCurrent(current=1.0))]
    runs = [ClosedLoop(frame, d).run(scs) for d in (None, Plant.table1(), load_plant(card))]
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            np.testing.assert_array_equal(a.peaks, b.peaks)
            assert a.stats == b.stats

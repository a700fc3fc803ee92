"""Robustness of the closed loop: mismatch plants from a card's covariance, sensor noise, delay, driver, the study."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from sysid._errors import DataError
from sysid.control.calibration import calibrate
from sysid.control.controllers import (
    NNMRC,
    ClippedOptimal,
    ClippedOptimalKF,
    ConstantCurrent,
    Controller,
    DecentralisedBangBang,
    ExactInverseFNS,
    HeavisideFNS,
    IdealFNS,
    LyapunovControl,
    MaximumEnergyDissipation,
    ModulatedHomogeneousFriction,
    PassiveViscous,
)
from sysid.control.excitation import paper_harmonic
from sysid.control.imperfections import Imperfections
from sysid.control.kernel import normal_stream
from sysid.control.kernel_layout import LAW_VISCOUS, P_C, REAL_FORCE_ZOH
from sysid.control.mismatch import DriftFactors, card_covariance, draw_drift, drift_plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario
from sysid.control.standin import standin_inverse, standin_reference
from sysid.evaluate import EvalConfig, evaluate
from sysid.evaluate._report import write_report
from sysid.evaluate.robustness import CONTROLLERS, SCENARIOS, RobustnessConfig, run_robustness
from sysid.models.bouc_wen import ClassicBoucWen

#: the committed classic fit to the data Table 1 generated (the default covariance source of the Table 1 plant)
ROTARY = Path(__file__).resolve().parents[1] / "reports" / "bouc-wen-rotary_mr"


@dataclass(frozen=True, eq=False, kw_only=True)
class SampledViscous(Controller):
    """``f = c xdot`` as an ideal force sampled and held at the controller rate: a linear sampled-data loop."""

    c: float = 600.0
    name: str = "sampled_viscous"
    law: ClassVar[int] = LAW_VISCOUS
    realisation: ClassVar[int] = REAL_FORCE_ZOH

    def _fill(self, p):
        p[P_C] = self.c


@pytest.fixture(scope="module")
def loop():
    return ClosedLoop()


@pytest.fixture(scope="module")
def cal(loop):
    return calibrate(loop.frame)


@pytest.fixture(scope="module")
def nets(loop):
    return standin_inverse(seed=0), standin_reference(loop.omega1, seed=0)


@pytest.fixture(scope="module")
def controllers(cal, loop, nets):
    inv, ref = nets
    return {"nn_mrc": NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv),
            "exact_inverse_fns": ExactInverseFNS(g=cal.g_opt_formula),
            "clipped_optimal": ClippedOptimal.lqr(loop.frame, r=3e-3, weight="top"),
            "passive_on": ConstantCurrent(current=1.0, name="passive_on"),
            "passive_viscous": PassiveViscous(c=cal.c_opt_formula),
            "heaviside_fns": HeavisideFNS(g=cal.g_opt_formula),
            "clipped_optimal_kf": ClippedOptimalKF.design(loop.frame, r=3e-3, dt=loop.dt, weight="top"),
            "modulated_friction": ModulatedHomogeneousFriction(g=cal.g_opt_formula),
            "lyapunov": LyapunovControl.design(loop.frame),
            "decentralised_bang_bang": DecentralisedBangBang(c=cal.c_opt_formula),
            "max_energy_dissipation": MaximumEnergyDissipation(c=cal.c_opt_formula)}


def _same(a, b):
    """Two ScenarioResults are bit-identical (metrics, statistics and the recorded response)."""
    assert np.array_equal(a.peaks, b.peaks) and np.array_equal(a.rms, b.rms) and np.array_equal(a.maxabs, b.maxabs)
    assert a.stats == b.stats and np.array_equal(a.channel_rms, b.channel_rms)
    if a.response is not None:
        for f in ("x", "a", "force", "force_des", "current", "u", "z"):
            assert np.array_equal(getattr(a.response, f), getattr(b.response, f)), f


# ---------------------------------------------------------------------- plants
def test_card_covariance_draws_reproduce_the_cards_delta_method_errors():
    """Drawn in the fit parameterisation with the card's correlation matrix and AR(1)-inflated errors, the plants'
    simulator parameters spread as the card's own delta-method standard errors (model_parameters.stderr_autocorr,
    an independent computation from the same covariance): 4000 draws estimate a standard deviation to
    1/sqrt(2 * 4000) = 1.1%, so 5% is over 4 sigma."""
    cc = card_covariance(ROTARY)
    assert set(cc.stderr_kind.values()) == {"stderr_autocorr"} and len(cc.free) == 9
    plants, clipped = cc.draw(4000, np.random.default_rng(1))
    assert clipped == 0
    V = np.array([p.to_vector() for p in plants])
    card = json.loads((ROTARY / "card.json").read_text())["model_parameters"]
    for j, name in enumerate(ClassicBoucWen.param_names()):
        se = card[name]["stderr_autocorr"]
        if se is None:  # A and n are held: every draw keeps them
            assert np.all(V[:, j] == card[name]["value"]), name
            continue
        assert V[:, j].std(ddof=1) == pytest.approx(se, rel=0.05), name
        assert abs(V[:, j].mean() - card[name]["value"]) < 5 * se / math.sqrt(len(V)), name


def test_a_sampled_plant_is_the_nominal_when_the_covariance_is_zero(loop, controllers):
    """Zero covariance: every draw is the plant itself (the card's own model, or Table 1 solved into the card's
    parameterisation and mapped back: equal to the float round-off of the map, 1e-12), and a scenario whose plant
    is the loop's own model runs bit for bit as the nominal one."""
    cc = card_covariance(ROTARY)
    zero = dataclasses.replace(cc, cov=np.zeros_like(cc.cov))
    own, _ = zero.draw(3, np.random.default_rng(0))
    for p in own:
        np.testing.assert_allclose(p.to_vector(), cc.model.to_vector(), rtol=1e-12, atol=0)
    t1 = ClassicBoucWen.table1()
    around, _ = zero.draw(3, np.random.default_rng(0), around=t1)
    for p in around:
        np.testing.assert_allclose(p.to_vector(), t1.to_vector(), rtol=1e-10, atol=1e-12)
    exc = paper_harmonic()
    for key in ("exact_inverse_fns", "passive_on"):
        a, b = loop.run([harmonic_scenario(controllers[key], exc, n_transient=5, n_measure=2, record=True),
                         harmonic_scenario(controllers[key], exc, n_transient=5, n_measure=2, record=True,
                                           plant=ClassicBoucWen.table1())])
        _same(a, b)


def test_drift_scales_the_stated_terms():
    t1 = ClassicBoucWen.table1()
    d = drift_plant(t1, DriftFactors(1.2, 0.8, 0.5))
    assert (d.aa, d.ab, d.ac, d.ad) == pytest.approx((1.2 * t1.aa, 1.2 * t1.ab, 1.2 * t1.ac, 1.2 * t1.ad))
    assert (d.c0a, d.c0b, d.eta) == pytest.approx((0.8 * t1.c0a, 0.8 * t1.c0b, 50.0))
    assert (d.gamma, d.beta, d.A, d.n) == (t1.gamma, t1.beta, t1.A, t1.n)
    f = np.array([[x.yield_force, x.viscous, x.eta] for _, x in draw_drift(t1, 500, np.random.default_rng(0))])
    assert f[:, :2].min() >= 0.8 and f[:, :2].max() <= 1.2 and f[:, 2].min() >= 0.5 and f[:, 2].max() <= 2.0
    with pytest.raises(DataError, match="drift factor"):
        drift_plant(t1, DriftFactors(0.0, 1.0, 1.0))


def test_a_card_without_a_joint_covariance_is_refused(tmp_path):
    with pytest.raises(DataError, match="no parameters.json"):
        card_covariance(tmp_path)
    d = tmp_path / "pc"
    d.mkdir()
    (d / "parameters.json").write_text(json.dumps({"format": "sysid.bouc-wen/1", "mode": "per-current",
                                                   "model_class": "ClassicBoucWen"}))
    (d / "card.json").write_text("{}")
    with pytest.raises(DataError, match="per-current.*joint fit"):
        card_covariance(d)


# ---------------------------------------------------------------------- sensors, delay, driver
def test_zero_noise_delay_and_ideal_driver_reproduce_the_nominal_run_exactly(loop, controllers):
    exc = paper_harmonic()
    ctls = {**controllers, "ideal_fns": IdealFNS(g=5373.0)}
    nominal = loop.run([harmonic_scenario(c, exc, n_transient=5, n_measure=2, record=True) for c in ctls.values()])
    for c, nom in zip(ctls.values(), nominal, strict=True):
        for imp in (Imperfections(), Imperfections(delay=0, driver_hz=math.inf, seed=7),
                    Imperfections.relative(0.0, nom.channel_rms, seed=3)):
            _same(nom, loop.run([harmonic_scenario(c, exc, n_transient=5, n_measure=2, record=True,
                                                   imperfections=imp)])[0])
    # not vacuous: 1% noise, one sample of delay or a 20 Hz driver change the NN-MRC run
    nn = controllers["nn_mrc"]
    for imp in (Imperfections.relative(0.01, nominal[0].channel_rms, seed=3), Imperfections(delay=1),
                Imperfections(driver_hz=20.0)):
        r = loop.run([harmonic_scenario(nn, exc, n_transient=5, n_measure=2, imperfections=imp)])[0]
        assert not np.array_equal(r.peaks, nominal[0].peaks)


def test_a_three_sample_delay_degrades_a_sampled_viscous_force_as_linear_theory_predicts(loop, cal):
    """The viscous force held at the controller rate is a linear sampled-data loop: its force's fundamental is
    c i omega X sinc(omega dt / 2) e^{-i omega (d + 1/2) dt} for a delay of d samples (zero-order hold), so the
    steady state is the frame's frequency response with that complex damper. The simulation matches it to 1e-4
    (the held force's harmonics near 1/dt and the 1 ms sampling of the cycle peaks), and the theory predicts a 0.83%
    larger x5 for d = 3 at the harmonic case: 80 times that accuracy, hence the 0.5% threshold."""
    fr, exc, c, dt = loop.frame, paper_harmonic(), cal.c_opt_formula, loop.dt
    om = exc.omega

    def theory(d):
        keq = 1j * om * c * np.exp(-1j * om * (d + 0.5) * dt) * np.sinc(om * dt / 2 / np.pi)
        Z = fr.K() + 1j * om * fr.C() + keq * np.outer(fr.w, fr.w) - om**2 * fr.M()
        return abs(np.linalg.solve(Z, -fr.M() @ np.ones(fr.n) * exc.amplitude)[-1])

    r0, r3 = loop.run([harmonic_scenario(SampledViscous(c=c), exc, n_transient=20, n_measure=3, record=True,
                                         imperfections=Imperfections(delay=d)) for d in (0, 3)])
    x0, x3 = r0.metrics()["x5"], r3.metrics()["x5"]
    assert x0 == pytest.approx(theory(0), rel=1e-4) and x3 == pytest.approx(theory(3), rel=1e-4)
    assert theory(3) / theory(0) - 1 > 0.008
    assert x3 / x0 - 1 > 0.005
    # the mechanics: the force held over [t_k, t_k+1) is the one computed 3 samples earlier, none before
    R = r3.response
    np.testing.assert_array_equal(R.force[3:], R.force_des[:-3])
    assert np.all(R.force[:3] == 0.0)


def test_sensor_noise_is_white_gaussian_with_the_stated_deviation(loop):
    """The sampled viscous law reads the noisy velocity: (f_des / c - v_true) is the velocity noise. Over N samples
    the standard deviation is estimated to 1/sqrt(2N), the mean to 1/sqrt(N) of it and the lag-1
    autocorrelation of white noise is within 1/sqrt(N) of 0: 5 of each are the bounds. The kernel's stream is the
    module's normal_stream (same draws), whose kurtosis is 3 within 5 sqrt(96 / N)."""
    c, s = 600.0, 2e-3
    r = loop.run([harmonic_scenario(SampledViscous(c=c), paper_harmonic(), n_transient=2, n_measure=3, record=True,
                                    imperfections=Imperfections(noise_v=s, seed=11))])[0]
    R = r.response
    e = R.force_des / c - R.damper_v
    N = e.size
    assert e.std() == pytest.approx(s, rel=5 / math.sqrt(2 * N))
    assert abs(e.mean()) < 5 * s / math.sqrt(N)
    assert abs(np.corrcoef(e[1:], e[:-1])[0, 1]) < 5 / math.sqrt(N)
    draws = normal_stream(11, N, 3)  # the damper channels x, v, f of each sample, in layout order
    np.testing.assert_allclose(e, s * draws[:, 1], rtol=1e-9, atol=1e-15)
    z = normal_stream(5, 200_000).ravel()
    assert np.mean(z**4) == pytest.approx(3.0, abs=5 * math.sqrt(96 / z.size))


def test_the_kalman_filter_law_reads_noisy_accelerometers(loop, controllers):
    """The Kalman-filter clipped-optimal's noise channels are its sensors: with noise on the last ``n`` further
    channels only, its switching force is ``-K xhat`` of the stated observer fed the recorded accelerations plus
    exactly those draws of the stream (recomputed in numpy; equal to 1e-9 of the force scale), and its nominal
    channel RMS there is the floors' acceleration RMS over the window (the scale of a relative noise level; to
    1e-9, the same samples)."""
    kf = controllers["clipped_optimal_kf"]
    exc = paper_harmonic()
    n = loop.frame.n
    sc = harmonic_scenario(kf, exc, n_transient=5, n_measure=2, record=True)
    nom = loop.run([sc])[0]
    R0 = nom.response
    win = (R0.time >= sc.window[0] - 1e-9) & (R0.time < sc.window[1] - 1e-9)  # the kernel's window test
    np.testing.assert_allclose(nom.channel_rms[3 + n:], np.sqrt(np.mean(R0.a[win] ** 2, axis=0)), rtol=1e-9)
    s = 0.05 * nom.channel_rms[3 + n:]
    imp = Imperfections(noise_states=(0.0,) * n + tuple(s), seed=21)
    r = loop.run([harmonic_scenario(kf, exc, n_transient=5, n_measure=2, record=True, imperfections=imp)])[0]
    R = r.response
    assert not np.array_equal(r.peaks, nom.peaks)
    draws = normal_stream(21, R.time.size, 3 + 2 * n)[:, 3 + n:] * s
    m2, nu = 2 * n, n + 2
    Ao = kf.observer[: m2 * m2].reshape(m2, m2)
    Bo = kf.observer[m2 * m2:].reshape(m2, nu)
    xh = np.zeros(m2)
    fc = np.empty(R.time.size)
    for k in range(R.time.size):
        fc[k] = -kf.gain @ xh
        xh = Ao @ xh + Bo @ np.concatenate([[R.force[k]], R.a[k] + draws[k], [R.damper_x[k]]])
    assert np.max(np.abs(fc - R.force_des)) < 1e-9 * np.abs(R.force).max()


def test_the_driver_and_the_damper_filter_give_the_two_pole_step_response(loop):
    """A constant command i from rest through the driver lag (rate wd) and the damper's filter (rate eta) gives
    u(t) = i (1 - (eta e^{-wd t} - wd e^{-eta t}) / (eta - wd)), and i (1 - (1 + eta t) e^{-eta t}) when the
    rates are equal (the textbook solutions of two cascaded first-order lags)."""
    i = 1.5
    for hz, eta in ((20.0, 100.0), (100.0 / (2 * math.pi), 100.0)):
        plant = dataclasses.replace(ClassicBoucWen.table1(), eta=eta)
        lp = ClosedLoop(damper=plant, command_range=(0.0, 2.0))
        R = lp.run([harmonic_scenario(ConstantCurrent(current=i), paper_harmonic(), n_transient=0, n_measure=1,
                                      record=True, imperfections=Imperfections(driver_hz=hz))])[0].response
        wd, t = 2 * math.pi * hz, R.time[:300]
        want = (i * (1 - (1 + eta * t) * np.exp(-eta * t)) if abs(wd - eta) < 1e-9 * eta else
                i * (1 - (eta * np.exp(-wd * t) - wd * np.exp(-eta * t)) / (eta - wd)))
        np.testing.assert_allclose(R.u[:300], want, rtol=0, atol=1e-12)


def test_a_driver_is_the_damper_filter_it_stands_for_and_vanishes_at_high_bandwidth(loop, controllers):
    """Without a damper filter (eta = inf) a driver of rate wd is the only lag, so the loop must be, bit for bit,
    the ideal-driver loop of a damper whose filter has eta = wd (the same first-order lag, the same operations);
    with the damper's own filter the driver's effect vanishes as its bandwidth grows (a 1 MHz lag is 0.16 us,
    1.6e-4 of a controller sample, while a whole sample of delay moves x5 by under 1%: at most 2e-6 here) and
    shrinks about tenfold per decade (first order in 1 / wd)."""
    exc, hz = paper_harmonic(), 20.0
    ctls = [controllers[k] for k in ("nn_mrc", "exact_inverse_fns", "passive_on")]
    la = ClosedLoop(damper=dataclasses.replace(ClassicBoucWen.table1(), eta=math.inf), command_range=(0.0, 2.0))
    lb = ClosedLoop(damper=dataclasses.replace(ClassicBoucWen.table1(), eta=2 * math.pi * hz),
                    command_range=(0.0, 2.0))
    a = la.run([harmonic_scenario(c, exc, n_transient=10, n_measure=3, record=True,
                                  imperfections=Imperfections(driver_hz=hz)) for c in ctls])
    b = lb.run([harmonic_scenario(c, exc, n_transient=10, n_measure=3, record=True) for c in ctls])
    for x, y in zip(a, b, strict=True):
        _same(x, y)
    nn = controllers["nn_mrc"]
    nom = loop.run([harmonic_scenario(nn, exc, n_transient=20, n_measure=3)])[0].metrics()["x5"]
    dev = [abs(loop.run([harmonic_scenario(nn, exc, n_transient=20, n_measure=3,
                                           imperfections=Imperfections(driver_hz=f))])[0].metrics()["x5"] / nom - 1)
           for f in (1e4, 1e5, 1e6)]
    assert dev[2] < 1e-5 and dev[2] < dev[1] / 5 < dev[0] / 25


def test_imperfections_refuse_bad_settings():
    for kw, msg in (({"delay": -1}, "delay"), ({"delay": 1.5}, "delay"), ({"driver_hz": 0.0}, "driver_hz"),
                    ({"noise_v": -1e-3}, "noise_v"), ({"seed": 2**60}, "seed")):
        with pytest.raises(DataError, match=msg):
            Imperfections(**kw)


# ---------------------------------------------------------------------- the study
def test_the_study_is_reproducible_from_its_seed(loop, controllers):
    nt = {k: 5 for k in CONTROLLERS}
    cc = card_covariance(ROTARY)

    def run(seed):
        return run_robustness(loop, controllers, paper_harmonic(), n_transient=nt, n_measure=2, viscous_x5=0.0247,
                              covariance=cc, config=RobustnessConfig(n_plants=3, n_noise=2, seed=seed))

    (s1, x1, _), (s2, x2, _), (_, x3, _) = run(4), run(4), run(5)
    assert s1 == s2 and tuple(s1) == SCENARIOS and all(tuple(v) == CONTROLLERS for v in s1.values())
    for scen in SCENARIOS:
        for k in CONTROLLERS:
            np.testing.assert_array_equal(x1[scen][k]["x5"], x2[scen][k]["x5"])
    assert not np.array_equal(x1["drift"]["nn_mrc"]["x5"], x3["drift"]["nn_mrc"]["x5"])  # another seed, other draws
    assert s1["drift"]["nn_mrc"]["n"] == 3 and s1["noise_3pct"]["nn_mrc"]["n"] == 2
    assert s1["delay_2"]["nn_mrc"]["n"] == 1
    assert s1["noise_3pct"]["passive_on"]["n"] == 1  # a constant command reads no sensor: one run
    assert s1["mismatch"]["passive_viscous"] == {"n": 1, "p5": 1.0, "p50": 1.0, "p95": 1.0, "share_below_viscous": 0.0,
                                                 "share_at_or_below_085": 0.0, "n_diverged": 0}


@pytest.mark.e2e
def test_the_acceptance_reports_the_new_criteria(nets, tmp_path):
    """With the robustness study and two network pairs: the eight criteria in order, each recomputed here from the
    results (and the robustness shares and percentiles from the per-sample file), every pair judged."""
    tiny = dict(quick=True, sweep_ratios=(0.9, 1.1, 1.3), n_transient=20, n_measure=3, n_transient_mr_const=20,
                currents=(1.0, 2.0), clip_r=(3e-3,), random_duration=8.0, random_transient=2.0, robustness=True,
                n_plants=4, n_noise=2)
    inv, ref = nets
    res, responses = evaluate([inv, inv], [ref, ref], config=EvalConfig(**tiny))
    res = write_report(res, responses, tmp_path)
    acc = res["acceptance"]
    assert [c["id"] for c in acc["criteria"]] == ["harmonic_x5", "sweep_vs_viscous", "sweep_vs_passive_on",
                                                  "vs_exact_inverse", "sweep_vs_exact_inverse",
                                                  "random_vs_exact_inverse", "random_x5", "harmonic_a5",
                                                  "robust_mismatch", "robust_realistic"]
    assert acc["not_assessed"] == [] and acc["all_pass"] == all(c["pass"] for c in acc["criteria"])
    crit = {c["id"]: c for c in acc["criteria"]}
    H, R = res["harmonic"], res["random"]
    # random: the mean over the 5 records (seeds 0-4) against the best passive damper's mean, recomputed
    assert [r["seed"] for r in R["nn_mrc"]["records"]] == [0, 1, 2, 3, 4]
    nn_r = float(np.mean([r["x5_rms"] for r in R["nn_mrc"]["records"]]))
    passive = [v["x5_rms"] for k in ("passive_viscous", "passive_on") for v in R[k]["variants"].values()]
    best = min(passive + [R["passive_off"]["x5_rms"]])
    assert crit["random_x5"]["value"] == pytest.approx(nn_r, rel=1e-5)
    assert crit["random_x5"]["threshold"] == pytest.approx(best, rel=1e-5)
    assert crit["random_x5"]["pass"] is bool(nn_r <= best)
    visc_a5 = min(v["a5"] for v in H["passive_viscous"]["variants"].values())
    assert crit["harmonic_a5"]["pass"] is bool(H["nn_mrc"]["a5"] <= visc_a5)
    assert all(len(c["pairs"]) == 2 for c in acc["criteria"][:8])
    # the robustness criteria are judged against the exact inverse too (a limit of the device when it misses them)
    for cid in ("robust_mismatch", "robust_realistic"):
        assert crit[cid]["tests"] == "controller" and "exact_inverse" in crit[cid]
    # robustness: results.json layout, and the shares and percentiles from the per-sample file
    rob = res["robustness"]
    assert tuple(rob) == SCENARIOS and all(tuple(v) == CONTROLLERS for v in rob.values())
    for v in rob.values():
        for e in v.values():
            assert {"n", "p5", "p50", "p95", "share_below_viscous"} <= set(e)
    rows = list(csv.DictReader(open(tmp_path / "robustness_samples.csv")))
    for scen, key, cid in (("mismatch", "share_at_or_below_085", "robust_mismatch"),
                           ("realistic", "share_below_viscous", "robust_realistic")):
        r = np.array([float(x["ratio_to_viscous"]) for x in rows
                      if x["scenario"] == scen and x["controller"] == "nn_mrc"])
        assert r.size == 4
        share = float(np.mean(r <= 0.85)) if key == "share_at_or_below_085" else float(np.mean(r < 1.0))
        assert crit[cid]["value"] == pytest.approx(share) and crit[cid]["pass"] is (share >= 0.95)
        assert rob[scen]["nn_mrc"]["p50"] == pytest.approx(np.percentile(r, 50), rel=1e-5)
    assert "robustness.png" in res["figures"]
    readme = (tmp_path / "README.md").read_text()
    assert "seeds 0, 1, 2, 3, 4" in readme and "Robustness" in readme and "NN-MRC over the network pairs" in readme
    # without the study the two robustness criteria are listed as not assessed, not failed
    from sysid.evaluate import acceptance

    bare = {k: v for k, v in res.items() if k != "robustness"}
    a2 = acceptance(bare)
    assert [c["id"] for c in a2["not_assessed"]] == ["robust_mismatch", "robust_realistic"] and len(a2["criteria"]) == 8

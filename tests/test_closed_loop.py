"""Closed-loop simulation: physics checks against known truth, integrator accuracy, controllers, policies."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sysid._errors import DataError, SysidError
from sysid.artefacts import load_policy
from sysid.control.calibration import calibrate, mode1_eigenvalue
from sysid.control.controllers import (
    NNMRC,
    ClippedOptimal,
    ClippedOptimalKF,
    ConstantCurrent,
    DecentralisedBangBang,
    ExactInverseFNS,
    HeavisideFNS,
    IdealFNS,
    LyapunovControl,
    MaximumEnergyDissipation,
    ModulatedHomogeneousFriction,
    NoDamper,
    PassiveViscous,
    ViscousNNInverse,
)
from sysid.control.excitation import Harmonic, kanai_tajimi, paper_harmonic, sweep
from sysid.control.kernel import exact_inverse_current
from sysid.control.kernel_layout import DM_CLASSIC
from sysid.control.policy import MLPPolicy, policy_from_dict, policy_from_narx
from sysid.control.response import cycle_peak_rms
from sysid.control.simulate import ClosedLoop, Scenario, harmonic_scenario, random_scenario, simulate_solve_ivp
from sysid.control.standin import standin_inverse, standin_reference
from sysid.control.structure import reference_frame
from sysid.models.bouc_wen import ClassicBoucWen


@pytest.fixture(scope="module")
def frame():
    return reference_frame()


@pytest.fixture(scope="module")
def cal(frame):
    return calibrate(frame)


@pytest.fixture(scope="module")
def loop(frame):
    return ClosedLoop(frame)


@pytest.fixture(scope="module")
def nets(loop):
    """Stand-in networks (development fits; deterministic, cached per process)."""
    return standin_inverse(seed=0), standin_reference(loop.omega1, seed=0)


def _decay_ratio(t, y, omega_d):
    """Damping ratio from the log decrement of successive positive peaks of y."""
    k = np.flatnonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]) & (y[1:-1] > 0)) + 1
    pk = y[k]
    n = pk.size - 1
    delta = math.log(pk[0] / pk[-1]) / n
    return delta / math.sqrt(4 * math.pi**2 + delta**2)


# ---------------------------------------------------------------------- physics against known truth
def test_free_vibration_decays_at_structural_damping_ratio(frame, loop):
    u0 = frame.modal().u0
    s0 = np.concatenate([0.01 * u0 / u0[-1], np.zeros(frame.n)])  # mode 1, top floor at 10 mm
    sc = Scenario(NoDamper(), Harmonic(amplitude=0.0, omega=1.0), 30.0, (0.0, 30.0), 0.0, record=True,
                  initial=s0)
    R = loop.run([sc])[0].response
    zeta = _decay_ratio(R.time, R.x[:, -1], frame.modal().omega0)
    assert zeta == pytest.approx(frame.damping_ratio, rel=0.02)


def test_viscous_damper_adds_damping_with_the_right_sign(frame, cal, loop):
    u0 = frame.modal().u0
    s0 = np.concatenate([0.01 * u0 / u0[-1], np.zeros(frame.n)])
    sc = Scenario(PassiveViscous(c=cal.c_opt_exact), Harmonic(amplitude=0.0, omega=1.0), 12.0, (0.0, 12.0),
                  0.0, record=True, initial=s0)
    R = loop.run([sc])[0].response
    lam = mode1_eigenvalue(frame, 0.0, cal.c_opt_exact)
    # envelope decay rate of the top floor over cycles 2-6 vs -Re(lambda) of the damped mode 1
    sel = (R.time > 2.0) & (R.time < 6.0)
    zeta = _decay_ratio(R.time[sel], R.x[sel, -1], lam.imag)
    assert zeta > 10 * frame.damping_ratio
    assert zeta == pytest.approx(-lam.real / abs(lam), rel=0.10)
    # the damper dissipates: f xdot >= 0 at every sample
    assert np.all(R.force * R.damper_v >= -1e-12)


@pytest.mark.parametrize("ratio", [0.9, 1.0, 1.15])
def test_viscous_matches_linear_frequency_response(frame, cal, loop, ratio):
    om = ratio * loop.omega1
    exc = Harmonic(amplitude=0.392, omega=om, phase=0.3)
    c = cal.c_opt_exact
    m = loop.run([harmonic_scenario(PassiveViscous(c=c), exc, n_transient=40, n_measure=5)])[0].metrics()
    M, K, C, w = frame.M(), frame.K(), frame.C(), frame.w
    Z = K + 1j * om * (C + c * np.outer(w, w)) - om**2 * M
    X = np.linalg.solve(Z, -M @ np.ones(frame.n) * exc.amplitude)
    a_abs = -(om**2) * X + exc.amplitude
    assert m["x1"] == pytest.approx(abs(X[0]), rel=0.02)
    assert m["x5"] == pytest.approx(abs(X[-1]), rel=0.02)
    assert m["a5"] == pytest.approx(abs(a_abs[-1]), rel=0.02)
    # in fact far tighter than 2%
    assert m["x5"] == pytest.approx(abs(X[-1]), rel=1e-4)


def test_integrator_step_halving_converges(frame, cal):
    """Steady-state measures do not move when the RK4 substep is halved (0.5 -> 0.25 -> 0.125 ms)."""
    exc = paper_harmonic()
    for ctl in (ExactInverseFNS(g=cal.g_opt_formula), ConstantCurrent(current=2.0)):
        J = [ClosedLoop(frame, n_sub=n).run([harmonic_scenario(ctl, exc, n_transient=20, n_measure=4)])[0]
             .metrics()["x5"] for n in (2, 4, 8)]
        assert abs(J[1] - J[0]) / J[2] < 1e-6, ctl.name
        assert abs(J[2] - J[1]) / J[2] < 1e-6, ctl.name


@pytest.mark.parametrize("kind", ["mr_2A", "exact_fns"])
def test_kernel_matches_solve_ivp_reference(frame, loop, cal, kind):
    """Against a tight-tolerance solve_ivp solution of the same loop; the error falls as the step is halved."""
    ctl = ConstantCurrent(current=2.0) if kind == "mr_2A" else ExactInverseFNS(g=cal.g_opt_formula)
    exc = paper_harmonic()
    ref = simulate_solve_ivp(loop, ctl, exc, 1.5, rtol=1e-10, atol=1e-13)
    scale = np.abs(ref.x[:, -1]).max()
    err = []
    for n_sub in (1, 2, 4):
        got = ClosedLoop(frame, n_sub=n_sub).simulate(ctl, exc, duration=1.5).response
        err.append(np.abs(got.x[:, -1] - ref.x[:, -1]).max() / scale)
        if n_sub == 4:
            assert np.abs(got.force - ref.force).max() < 1e-3  # N, on forces of 10-40 N
    assert err[2] < 1e-5
    assert err[2] < err[1] < err[0]


# ---------------------------------------------------------------------- docs/method.md section 6 values
# The section quotes "about 25 / 14 / 19 / 27.5 / 150 mm": two significant figures (three for 27.5), so the
# quoted value holds to half a unit of its last digit, which is the tolerance here (2%, 3.6%, 2.6%, 0.18%, 3.3%;
# measured: -1.05%, +1.06%, +0.15%, -0.05%, +2.2%). The integrator adds under 1e-6 (step-halving test above).
@pytest.mark.parametrize(
    "name, make, expected_mm, half_unit_mm, n_transient",
    [
        ("passive_viscous c=607", lambda cal: PassiveViscous(c=cal.c_opt_formula), 25.0, 0.5, 30),
        ("ideal_fns", lambda cal: IdealFNS(g=cal.g_opt_formula), 14.0, 0.5, 30),
        ("exact_inverse_fns", lambda cal: ExactInverseFNS(g=cal.g_opt_formula), 19.0, 0.5, 30),
        ("passive_on 1 A", lambda cal: ConstantCurrent(current=1.0), 27.5, 0.05, 40),
        ("passive_off 0 A", lambda cal: ConstantCurrent(current=0.0), 150.0, 5.0, 80),
    ],
)
def test_reference_values(loop, cal, name, make, expected_mm, half_unit_mm, n_transient):
    """docs/method.md section 6, to the precision it is quoted with."""
    m = loop.run([harmonic_scenario(make(cal), paper_harmonic(), n_transient=n_transient, n_measure=5)])[0]
    assert abs(m.metrics()["x5"] * 1e3 - expected_mm) <= half_unit_mm, (name, m.metrics()["x5"])
    if name.startswith("passive_viscous"):
        # a linear damper: the steady state is the linear frequency response (theory; 1e-4 as in
        # test_viscous_matches_linear_frequency_response)
        fr, exc, c = loop.frame, paper_harmonic(), cal.c_opt_formula
        Z = fr.K() + 1j * exc.omega * (fr.C() + c * np.outer(fr.w, fr.w)) - exc.omega**2 * fr.M()
        X = np.linalg.solve(Z, -fr.M() @ np.ones(fr.n) * exc.amplitude)
        assert m.metrics()["x5"] == pytest.approx(abs(X[-1]), rel=1e-4)


# ---------------------------------------------------------------------- metrics
def test_cycle_peak_rms_of_a_sinusoid_is_its_amplitude():
    dt, om, Y = 1e-3, 6.98, 0.0123
    t = np.arange(0, 40.0, dt)
    y = Y * np.sin(om * t + 0.4)
    J = cycle_peak_rms(t, y, 2 * np.pi / om, t_start=5.0)
    assert J == pytest.approx(Y, rel=1e-5)


def test_kernel_metrics_equal_metrics_of_the_recorded_history(loop):
    exc = paper_harmonic()
    r = loop.run([harmonic_scenario(ConstantCurrent(current=0.8), exc, n_transient=20, n_measure=5,
                                    record=True)])[0]
    R = r.response
    J = cycle_peak_rms(R.time, R.x[:, -1], exc.period, r.scenario.window[0], n_cycles=5)
    assert r.metrics()["x5"] == pytest.approx(J, rel=1e-12)
    Ja = cycle_peak_rms(R.time, R.a[:, 0], exc.period, r.scenario.window[0], n_cycles=5)
    assert r.metrics()["a1"] == pytest.approx(Ja, rel=1e-12)


def test_absolute_acceleration_of_a_rigid_base_motion(loop):
    """At rest relative to the ground the absolute acceleration equals the ground acceleration."""
    exc = Harmonic(amplitude=0.5, omega=0.05)  # quasi-static: relative motion ~ a/omega1^2 tiny
    r = loop.run([Scenario(NoDamper(), exc, 20.0, (10.0, 20.0), 0.0, record=True)])[0].response
    assert np.abs(r.a[:, -1] - r.ag).max() < 0.02 * 0.5


# ---------------------------------------------------------------------- vectorisation
def test_vectorised_scenarios_equal_one_by_one(loop, cal, nets):
    inv, ref = nets
    exs = sweep(loop.omega1, n=13)
    scs = [
        harmonic_scenario(PassiveViscous(c=cal.c_opt_exact), exs[3], n_transient=20, n_measure=3),
        harmonic_scenario(ExactInverseFNS(g=cal.g_opt_exact), exs[7], n_transient=20, n_measure=3),
        harmonic_scenario(NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv), exs[5],
                          n_transient=20, n_measure=3),
        harmonic_scenario(ViscousNNInverse(c=cal.c_opt_formula, inverse_policy=inv), exs[9], n_transient=20,
                          n_measure=3),
        random_scenario(ClippedOptimal.lqr(loop.frame, r=3e-3), kanai_tajimi(12.0, seed=3), t_transient=2.0),
    ]
    together = loop.run(scs, threads=2)
    for sc, r in zip(scs, together, strict=True):
        alone = loop.run([sc], threads=1)[0]
        np.testing.assert_allclose(r.peaks, alone.peaks, rtol=1e-12, atol=0)
        np.testing.assert_allclose(r.rms, alone.rms, rtol=1e-12, atol=0)
        assert r.stats == alone.stats


def test_the_same_simulation_asked_twice_runs_once_and_gives_each_scenario_its_own_result(loop, cal, nets,
                                                                                         monkeypatch):
    """A pair that equals another (a loop-tuned pair whose tuning kept its loop-trained weights: equal weights in
    other objects, under another name) is simulated once; each scenario still gets its own result, equal to the
    one it gets alone, and its response only if it records one. Anything the kernel reads that differs (the
    weights, the noise seed) is simulated."""
    import dataclasses

    from sysid.control.imperfections import Imperfections
    from sysid.control.policy import policy_from_dict

    inv, ref = nets
    a = NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv)
    same = NNMRC(g=cal.g_opt_formula, name="nn_mrc_tuned", reference_policy=policy_from_dict(ref.to_dict()),
                 inverse_policy=policy_from_dict(inv.to_dict()))
    d = inv.to_dict()
    d["layers"][0][1][0] += 1e-3
    other = NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=policy_from_dict(d))
    h = sweep(loop.omega1, n=13)[6]
    noisy = Imperfections(noise_x=1e-4, seed=1)
    scs = [harmonic_scenario(a, h, n_transient=20, n_measure=3),
           harmonic_scenario(same, h, n_transient=20, n_measure=3, record=True, label="tuned"),
           harmonic_scenario(other, h, n_transient=20, n_measure=3),
           harmonic_scenario(a, h, n_transient=20, n_measure=3, imperfections=noisy),
           harmonic_scenario(same, h, n_transient=20, n_measure=3, imperfections=dataclasses.replace(noisy, seed=2))]
    calls = []
    run_group = ClosedLoop._run_group

    def counted(self, group, *args):
        calls.append(len(group))
        return run_group(self, group, *args)

    monkeypatch.setattr(ClosedLoop, "_run_group", counted)
    together = loop.run(scs, threads=1)
    assert sum(calls) == 4  # five scenarios, one of them the same simulation as another
    monkeypatch.setattr(ClosedLoop, "_run_group", run_group)
    for sc, r in zip(scs, together, strict=True):
        assert r.scenario is sc
        alone = loop.run([sc], threads=1)[0]
        np.testing.assert_array_equal(r.peaks, alone.peaks)
        np.testing.assert_array_equal(r.rms, alone.rms)
        assert r.stats == alone.stats
        assert (r.response is None) == (not sc.record)
    assert together[0].rms[-1] == together[1].rms[-1]
    assert together[2].rms[-1] != together[0].rms[-1] and together[3].rms[-1] != together[4].rms[-1]
    together[1].rms[:] = 0.0  # each result owns its arrays
    assert together[0].rms[-1] > 0


# ---------------------------------------------------------------------- controllers
def test_clipped_optimal_only_switches_on_when_dissipative_and_larger(loop):
    ctl = ClippedOptimal.lqr(loop.frame, r=3e-3)
    R = loop.simulate(ctl, kanai_tajimi(20.0, seed=1)).response
    on = R.current > 0
    assert set(np.unique(R.current)) <= {loop.plant.off, loop.plant.on}  # i_max unset: the plant's range
    assert on.any() and (~on).any()
    # i = i_max H((f_c - f) f): on only when the desired force has the damper force's sign and exceeds it
    assert np.all((R.force_des[on] - R.force[on]) * R.force[on] > 0)
    assert np.all(R.force_des[on] * R.force[on] > 0)


def test_heaviside_fns_switches_on_exactly_when_the_missing_force_has_the_damper_force_sign(loop, cal):
    """i = i_max H((f_des - f) f) with the F+NS f_des and no inverse; it damps the harmonic case against 0 A."""
    ctl = HeavisideFNS(g=cal.g_opt_formula)
    R = loop.simulate(ctl, kanai_tajimi(20.0, seed=1)).response
    on = (R.force_des - R.force) * R.force > 0
    assert on.any() and (~on).any()
    assert np.array_equal(R.current, np.where(on, loop.plant.on, loop.plant.off))
    exc = paper_harmonic()
    x5 = [r.metrics()["x5"] for r in loop.run([harmonic_scenario(c, exc, n_transient=50, n_measure=6)
                                               for c in (ctl, ConstantCurrent(current=loop.plant.off))])]
    assert x5[0] < 0.5 * x5[1]


def _baselines(loop, cal):
    """The semi-active baselines of the literature, by result key (one variant each)."""
    return {"lyapunov": LyapunovControl.design(loop.frame),
            "decentralised_bang_bang": DecentralisedBangBang(c=cal.c_opt_formula),
            "max_energy_dissipation": MaximumEnergyDissipation(c=cal.c_opt_formula),
            "modulated_friction": ModulatedHomogeneousFriction(g=cal.g_opt_formula)}


@pytest.fixture(scope="module")
def baseline_x5(loop, cal):
    """Harmonic-case x5 [m] of each baseline and of the passive-off damper (the off level), in one batch."""
    ctls = {**_baselines(loop, cal), "off": ConstantCurrent(current=loop.plant.off)}
    res = loop.run([harmonic_scenario(c, paper_harmonic(), n_transient=50, n_measure=6) for c in ctls.values()])
    return {k: r.metrics()["x5"] for k, r in zip(ctls, res, strict=True)}


def _on_exactly_when(loop, R, cond):
    """The recorded command is the on level exactly where ``cond`` holds, else the off level. The command
    recorded at sample k is the one computed from the measurements of sample k and held over [k, k+1), so the
    condition is checked on the same sample."""
    assert cond.any() and (~cond).any()
    assert np.array_equal(R.current, np.where(cond, loop.plant.on, loop.plant.off))


def test_lyapunov_switches_on_when_it_makes_dv_dt_most_negative(loop, cal, baseline_x5):
    """i = i_max H(-s^T P B f), A^T P + P A = -Q (Q the energy); P solved here by the Kronecker form."""
    fr = loop.frame
    ctl = _baselines(loop, cal)["lyapunov"]
    ss = fr.state_space()
    m = 2 * fr.n
    Q = 0.5 * np.block([[fr.K(), np.zeros((fr.n, fr.n))], [np.zeros((fr.n, fr.n)), fr.M()]])
    eye = np.eye(m)
    P = np.linalg.solve(np.kron(eye, ss.A.T) + np.kron(ss.A.T, eye), -Q.ravel()).reshape(m, m)
    np.testing.assert_allclose(ctl.gain, P @ ss.B_f, rtol=1e-8, atol=1e-9 * np.abs(P @ ss.B_f).max())
    R = loop.simulate(ctl, paper_harmonic(), n_transient=10, n_measure=4).response
    # the switching function -s^T P B with s = [x, xdot]; xdot by central differences of the recorded x
    xdot = np.gradient(R.x, R.time, axis=0)
    sw = -(np.hstack([R.x, xdot]) @ (P @ ss.B_f))
    inner = slice(1, -1)
    assert np.max(np.abs(R.force_des[inner] - sw[inner])) < 0.02 * np.abs(sw).max()
    _on_exactly_when(loop, R, R.force_des * R.force > 0)
    assert baseline_x5["lyapunov"] < 0.3 * baseline_x5["off"]


def test_decentralised_bang_bang_switches_on_the_absolute_velocity_of_floor_one(loop, cal, baseline_x5):
    """Damper between the ground and floor 1: i = i_max H(f (xdot_1 + xdot_g)), xdot_g integrated from ag."""
    ctl = _baselines(loop, cal)["decentralised_bang_bang"]
    R = loop.simulate(ctl, kanai_tajimi(20.0, seed=1)).response
    dt = R.time[1] - R.time[0]
    vg = np.concatenate([[0.0], np.cumsum(0.5 * dt * (R.ag[1:] + R.ag[:-1]))])
    v_abs = R.damper_v + vg
    np.testing.assert_allclose(R.force_des, ctl.c * v_abs, rtol=1e-9, atol=1e-9 * np.abs(ctl.c * v_abs).max())
    _on_exactly_when(loop, R, v_abs * R.force > 0)
    # the ground velocity matters: on a fair share of samples the rule differs from H(f xdot_d)
    assert np.mean((v_abs * R.force > 0) != (R.damper_v * R.force > 0)) > 0.05
    assert baseline_x5["decentralised_bang_bang"] < 0.3 * baseline_x5["off"]


def test_maximum_energy_dissipation_is_on_exactly_while_the_damper_dissipates(loop, cal, baseline_x5):
    """i = i_max H(f xdot_d); not trivially always on: off after the reversals, where f xdot_d < 0."""
    ctl = _baselines(loop, cal)["max_energy_dissipation"]
    R = loop.simulate(ctl, kanai_tajimi(20.0, seed=1)).response
    dissipating = R.force * R.damper_v > 0
    _on_exactly_when(loop, R, dissipating)
    assert 0.05 < np.mean(R.current == loop.plant.off) < 0.95
    assert baseline_x5["max_energy_dissipation"] < 0.3 * baseline_x5["off"]


def test_modulated_friction_remembers_the_displacement_at_the_last_reversal(loop, cal, baseline_x5):
    """f_des = g |x_d(t_r)| sgn(xdot_d), t_r the last velocity reversal; realised by i = i_max H((f_des - f) f)."""
    ctl = _baselines(loop, cal)["modulated_friction"]
    R = loop.simulate(ctl, paper_harmonic(), n_transient=10, n_measure=4).response
    sv = np.sign(R.damper_v)
    xrev = np.zeros_like(R.damper_x)
    last, mem = 0.0, 0.0
    for k, s in enumerate(sv):  # the memory, written independently of the kernel
        if s != 0.0 and s != last:
            mem = abs(R.damper_x[k]) if last != 0.0 else mem
            last = s
        xrev[k] = mem
    np.testing.assert_allclose(R.force_des, ctl.g * xrev * sv, rtol=1e-12, atol=0)
    # a reversal is a displacement extremum: the memory never exceeds the largest |x_d| so far, and the
    # largest memory of the last cycles is their peak |x_d| (within 1 %; the velocity also chatters while the
    # damper sticks, which refreshes the memory mid-stroke)
    assert np.all(xrev <= np.maximum.accumulate(np.abs(R.damper_x)) * (1 + 1e-12))
    last = R.time >= R.time[-1] - 2 * paper_harmonic().period
    assert xrev[last].max() == pytest.approx(np.abs(R.damper_x[last]).max(), rel=0.01)
    _on_exactly_when(loop, R, (R.force_des - R.force) * R.force > 0)
    assert baseline_x5["modulated_friction"] < 0.3 * baseline_x5["off"]


def test_fns_desired_force_is_always_dissipative(loop, cal):
    for amp in ("peak", "energy"):
        R = loop.simulate(IdealFNS(g=cal.g_opt_exact, amplitude=amp, stick_slip=False), paper_harmonic(),
                          n_transient=5, n_measure=3).response
        assert np.all(R.force_des * R.damper_v >= -1e-12)


def test_ideal_fns_friction_element_sticks_instead_of_chattering(loop, cal):
    """The ideal F+NS force with stick-slip: the friction share f + g x / 2 stays within the element's capacity
    (g/2) Ahat at every sample, changes sign twice per steady cycle (without stick-slip the held force flips at
    the sample rate around each reversal: measured 174 flips per cycle, a1 3.97 m/s^2 against 0.76), does no
    measurable negative work (the stick force acts at a velocity of ~0: measured 4e-6 of the dissipated energy),
    and leaves the law's effect on x5 nearly unchanged (measured 13.81 against 14.15 mm, 2.4%; 5% allowed)."""
    g, exc = cal.g_opt_formula, paper_harmonic()
    out = {}
    for ss in (False, True):
        r = loop.run([harmonic_scenario(IdealFNS(g=g, stick_slip=ss), exc, n_transient=30, n_measure=5,
                                        record=True)])[0]
        R = r.response
        last = R.time > R.time[-1] - 5 * exc.period
        share = R.force + 0.5 * g * R.damper_x
        cap = 0.5 * g * np.sqrt(R.damper_x**2 + (R.damper_v / loop.omega1) ** 2)
        flips = np.sum(np.diff(np.sign(share[last])) != 0) / 5
        power = R.force * R.damper_v
        out[ss] = dict(m=r.metrics(), flips=flips, over=float(np.max(np.abs(share) - cap * (1 + 1e-9))),
                       neg=float(-power[power < 0].sum() / power[power > 0].sum()))
    stick, free = out[True], out[False]
    assert stick["over"] <= 0.0 and free["over"] <= 0.0
    assert stick["flips"] <= 4 and free["flips"] > 50
    assert stick["neg"] < 1e-4
    assert stick["m"]["a1"] < free["m"]["a1"] / 3
    assert stick["m"]["x5"] == pytest.approx(free["m"]["x5"], rel=0.05)


def test_inverse_controllers_give_zero_current_when_fdes_not_dissipative(loop, cal, nets):
    inv, ref = nets
    for ctl in (NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv),
                ExactInverseFNS(g=cal.g_opt_formula)):
        R = loop.simulate(ctl, paper_harmonic(), n_transient=5, n_measure=3).response
        bad = R.force_des * R.damper_v < 0
        assert np.all(R.current[bad] == 0.0)
        assert np.all((R.current >= 0) & (R.current <= 2.0))


def test_exact_inverse_solves_the_force_equation():
    dm = ClassicBoucWen.table1()
    p = dm.to_vector()
    rng = np.random.default_rng(0)
    for _ in range(200):
        z = rng.uniform(0.2, 1.2)
        v = rng.uniform(0.0, 0.1)
        u = rng.uniform(0.0, 2.0)
        f = float(dm.alpha(u) * z + dm.c0(u) * v)
        got = exact_inverse_current(DM_CLASSIC, p, z, 0.0, 0.0, v, f, 0.0, 2.0)
        assert got == pytest.approx(u, abs=1e-9)
    # unattainable: below the 0 A force -> 0 A, above the 2 A force -> 2 A
    assert exact_inverse_current(DM_CLASSIC, p, 1.0, 0.0, 0.0, 0.05, 0.1, 0.0, 2.0) == 0.0
    assert exact_inverse_current(DM_CLASSIC, p, 1.0, 0.0, 0.0, 0.05, 500.0, 0.0, 2.0) == 2.0


def test_controller_validation(loop):
    with pytest.raises(DataError, match="positive"):
        PassiveViscous(c=-10.0)
    with pytest.raises(DataError, match="current"):
        ConstantCurrent(current=-1.0)
    with pytest.raises(DataError, match="MLPPolicy"):
        NNMRC(g=4000.0, reference_policy=None, inverse_policy=None)
    with pytest.raises(DataError, match="amplitude"):
        IdealFNS(g=4000.0, amplitude="max")
    with pytest.raises(DataError, match="gain has"):
        loop.run([harmonic_scenario(ClippedOptimal(gain=np.zeros(4)), paper_harmonic())])
    with pytest.raises(DataError, match="controller interval"):
        loop.run([random_scenario(ConstantCurrent(current=1.0), kanai_tajimi(10.0, dt=2e-3))])


# ---------------------------------------------------------------------- excitations
def test_excitations():
    exc = paper_harmonic()
    assert exc.amplitude == pytest.approx(6.98**2 * 8.05e-3)
    assert exc.amplitude == pytest.approx(0.392, abs=1e-3)
    assert exc.base_displacement == pytest.approx(8.05e-3)
    assert len(sweep(7.17)) >= 13
    with pytest.raises(DataError, match="13"):
        sweep(7.17, n=7)
    a = kanai_tajimi(30.0, seed=5, rms=0.2)
    b = kanai_tajimi(30.0, seed=5, rms=0.2)
    c = kanai_tajimi(30.0, seed=6, rms=0.2)
    np.testing.assert_array_equal(a.ag, b.ag)
    assert not np.array_equal(a.ag, c.ag)
    assert a.rms == pytest.approx(0.2)


# ---------------------------------------------------------------------- policies
def test_kernel_network_equals_numpy_network(loop, cal, nets):
    inv, ref = nets
    ctl = NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv)
    R = loop.simulate(ctl, paper_harmonic(), n_transient=5, n_measure=3).response
    f_ref = ref.evaluate(ref.lagged_features({"x": R.damper_x, "v": R.damper_v})) * ctl.g
    np.testing.assert_allclose(R.force_des, f_ref, rtol=1e-9, atol=1e-9)
    i_nn = inv.evaluate(inv.lagged_features({"v": R.damper_v, "f": R.force_des}))
    i_nn = np.where(R.force_des * R.damper_v < 0, 0.0, i_nn)
    np.testing.assert_allclose(R.current, i_nn, rtol=1e-9, atol=1e-12)


def _tiny_layers(rng, nf, h=4):
    return [(rng.normal(size=(h, nf)), rng.normal(size=h)), (rng.normal(size=(1, h)), rng.normal(size=1))]


def test_policy_formats_agree():
    rng = np.random.default_rng(1)
    layers = _tiny_layers(rng, 6)
    lo, hi = -rng.uniform(1, 2, 6), rng.uniform(1, 2, 6)
    a = MLPPolicy.from_lags(layers=layers, inputs=["v", "f"], lags={"v": [0, 1, 2], "f": [0, 1, 2]},
                            transforms={"v": "abs", "f": "abs"}, lag_step=2, x_min=lo, x_max=hi, y_min=0.0,
                            y_max=2.0, clip=(0.0, 2.0), output="i")
    # the numpy_weights() layout of sysid.train.NARXRegressor
    shift, scale = 0.5 * (lo + hi), 2.0 / (hi - lo)
    regs = [{"signal": s, "transform": "abs", "shift": 2 * k} for s in ("v", "f") for k in range(3)]
    c = policy_from_narx(type("M", (), {"numpy_weights": lambda self: {
        "layers": layers, "activation": "tanh", "x_shift": shift, "x_scale": scale, "y_shift": np.array([1.0]),
        "y_scale": np.array([1.0]), "clip": (0.0, 2.0), "regressors": regs, "lag_step": 2, "output": "i"}})())
    X = rng.normal(size=(50, 6))
    for p in (c, policy_from_dict(json.loads(json.dumps(a.to_dict())))):
        np.testing.assert_allclose(p.evaluate(X), a.evaluate(X), rtol=1e-12)
        assert [f.shift for f in p.features] == [0, 2, 4, 0, 2, 4]
    # an object without numpy_weights(), or a dict without features, is refused with the accepted layouts
    with pytest.raises(DataError, match="numpy_weights"):
        policy_from_narx(type("N", (), {"to_numpy": lambda self: {}})())
    with pytest.raises(DataError, match="lacks features"):
        policy_from_dict({"layers": layers, "inputs": ["v"], "lags": {"v": [0]}})


def test_policy_validation_errors():
    rng = np.random.default_rng(2)
    with pytest.raises(DataError, match="transpose"):
        MLPPolicy.from_lags(layers=[(rng.normal(size=(4, 2)), np.zeros(4)), (rng.normal(size=(4, 1)), np.zeros(4))],
                            inputs=["v"], lags={"v": [0, 1]})
    with pytest.raises(DataError, match="unknown input signal"):
        MLPPolicy.from_lags(layers=_tiny_layers(rng, 1), inputs=["temperature"], lags={"temperature": [0]})
    with pytest.raises(DataError, match="lag 0"):
        MLPPolicy.from_lags(layers=_tiny_layers(rng, 2), inputs=["v", "i"], lags={"v": [0], "i": [0]}, output="i")
    with pytest.raises(DataError, match="integer multiple"):
        p = MLPPolicy.from_lags(layers=_tiny_layers(rng, 1), inputs=["v"], lags={"v": [0]}, dt=1.5e-3)
        p.pack(1e-3, 4)


def test_narx_output_feedback_is_fed_back(loop):
    """A NARX inverse with its own past output as input: the kernel feeds the clipped command back."""
    rng = np.random.default_rng(3)
    pol = MLPPolicy.from_lags(layers=_tiny_layers(rng, 3), inputs=["v", "f", "i"],
                              lags={"v": [0], "f": [0], "i": [1]}, transforms={"v": "abs", "f": "abs"},
                              clip=(0.0, 2.0), output="i", x_min=[0, 0, 0], x_max=[0.1, 30, 2], y_min=0, y_max=2)
    R = loop.simulate(ViscousNNInverse(c=445.0, inverse_policy=pol), paper_harmonic(), n_transient=2,
                      n_measure=2).response
    i_prev = np.concatenate([[0.0], R.current[:-1]])
    expect = pol.evaluate(np.column_stack([np.abs(R.damper_v), np.abs(R.force_des), i_prev]))
    np.testing.assert_allclose(R.current, expect, rtol=1e-9, atol=1e-12)


def test_policy_save_and_load(tmp_path, nets):
    inv, _ = nets
    inv.save(tmp_path)
    back = load_policy(tmp_path, role="inverse")
    X = np.random.default_rng(0).uniform(0, 1, (20, inv.n_features))
    np.testing.assert_allclose(back.evaluate(X), inv.evaluate(X), rtol=1e-12)
    with pytest.raises(SysidError, match="does not exist"):
        load_policy(tmp_path / "missing", role="inverse")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SysidError, match="holds no model file"):
        load_policy(tmp_path / "empty", role="reference")


def test_policy_from_the_repository_narx_regressor(tmp_path):
    """The repository's NARXRegressor (numpy_weights layout, output feedback) converts exactly."""
    from sysid.train import LMOptions, NARXRegressor

    rng = np.random.default_rng(0)
    n = 1500
    rec = {"v": 0.05 * rng.normal(size=n), "f": 10 * rng.normal(size=n)}
    rec["i"] = np.clip(np.abs(rec["f"]) / 20 + np.abs(rec["v"]), 0, 2)
    m = NARXRegressor(inputs=["v", "f"], output="i", lags={"v": [0, 1, 2, 3], "f": [0, 1, 2, 3], "i": [1]},
                      transforms={"v": "abs", "f": "abs"}, hidden=(4,), lm=LMOptions(epochs=3), clip=(0.0, 2.0))
    m.fit([rec])
    pol = policy_from_narx(m, name="inverse")
    want = m.predict([rec], mode="one-step")
    want = want[0] if isinstance(want, list) else want
    got = pol.evaluate(pol.lagged_features(rec))
    ok = np.isfinite(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-12)
    m.save(tmp_path)
    back = load_policy(tmp_path, role="inverse")
    np.testing.assert_allclose(back.evaluate(pol.lagged_features(rec)), got, rtol=1e-12)


def test_kalman_clipped_optimal_runs_the_observer_it_states_and_estimates_the_state(loop):
    """Clipped-optimal with the Kalman filter (Dyke et al. 1996): the kernel's switching force is ``-K xhat``
    with ``xhat`` the stated discrete observer run on the recorded accelerations, damper displacement and force
    (recomputed here in numpy from the controller's own matrices: equal to 1e-9 of the force scale); in the
    steady harmonic state the estimate follows the true floor displacements (RMS error below 5% of the signal's:
    measured 0.4-0.6%) and the damper velocity (below 10%: measured 6%); the response stays near the full-state
    design's (within 10%: measured 2.1% above on x5, the price of estimating)."""
    exc = paper_harmonic()
    full = ClippedOptimal.lqr(loop.frame, r=2e-3, weight="top")
    kf = ClippedOptimalKF.design(loop.frame, r=2e-3, dt=loop.dt, weight="top")
    res = loop.run([harmonic_scenario(c, exc, n_transient=30, n_measure=5, record=True) for c in (full, kf)])
    R = res[1].response
    n = loop.frame.n
    m2, nu = 2 * n, n + 2
    Ao = kf.observer[: m2 * m2].reshape(m2, m2)
    Bo = kf.observer[m2 * m2:].reshape(m2, nu)
    xh = np.zeros(m2)
    est, fc = np.empty((R.time.size, m2)), np.empty(R.time.size)
    for k in range(R.time.size):
        est[k], fc[k] = xh, -kf.gain @ xh
        xh = Ao @ xh + Bo @ np.concatenate([[R.force[k]], R.a[k], [R.damper_x[k]]])
    scale = np.abs(R.force).max()
    assert np.max(np.abs(fc - R.force_des)) < 1e-9 * scale
    last = R.time > R.time[-1] - 5 * exc.period
    for tol, got, true in [(0.05, est[last, j], R.x[last, j]) for j in range(n)] + [(0.1, est[last, n],
                                                                                      R.damper_v[last])]:
        assert np.sqrt(np.mean((got - true) ** 2)) < tol * np.sqrt(np.mean(true**2))
    assert res[1].metrics()["x5"] == pytest.approx(res[0].metrics()["x5"], rel=0.10)
    with pytest.raises(DataError, match="design it for this frame"):
        kf.kernel_gain(n + 1, loop.dt)


@pytest.mark.parametrize("ratio", [0.8, 1.0, 1.2])
def test_bare_frame_matches_its_transfer_function(loop, ratio):
    """The uncontrolled row of the evaluation: the bare frame under harmonic ground acceleration reaches the
    steady amplitude of its transfer function, X = (K - w^2 M + i w C)^-1 (-M 1 a), and the absolute top-floor
    acceleration |a - w^2 X_5|. Tolerance 0.5%: 200 transient cycles leave no start-up (e^-25 at 2% damping);
    what remains is the integrator's and the 1 kHz excitation's phase error, which the resonance amplifies to
    0.17% at f1 (measured)."""
    fr = loop.frame
    a, om = 0.5, ratio * loop.omega1
    m = loop.run([harmonic_scenario(NoDamper(), Harmonic(a, om), n_transient=200, n_measure=5)])[0].metrics()
    X = np.linalg.solve(fr.K() - om**2 * fr.M() + 1j * om * fr.C(), -fr.M() @ np.ones(fr.n) * a)
    assert m["x1"] == pytest.approx(abs(X[0]), rel=5e-3)
    assert m["x5"] == pytest.approx(abs(X[-1]), rel=5e-3)
    assert m["a5"] == pytest.approx(abs(a - om**2 * X[-1]), rel=5e-3)
    assert m["damper"]["force_max"] == 0.0


@pytest.mark.parametrize("ratio", [0.8, 1.0, 1.4])
def test_bare_frame_started_on_its_periodic_orbit_has_no_start_up(loop, ratio):
    """``ClosedLoop.periodic_state`` puts the bare frame on its periodic orbit: from its first cycle on, every
    cycle peak of every floor is the steady one, which the run from rest reaches only after hundreds of cycles
    (the first mode has 0.5% damping). Truth: the run from rest after ``bare_frame_transient`` cycles (start-up
    left at most 1e-3 by construction) and the transfer function. Tolerances: cycle peaks flat to 5e-5 (measured
    at most 1e-5 over 0.8-1.4 f1: the integrator's orbit is not exactly the continuous one), the from-rest run
    within its 1e-3 start-up, the transfer function within 5e-3 (as above)."""
    from sysid.evaluate.families import bare_frame_transient

    fr = loop.frame
    h = Harmonic(0.5, ratio * loop.omega1, phase=0.3)
    s0 = loop.periodic_state(h)
    on, rest = loop.run([harmonic_scenario(NoDamper(), h, n_transient=0, n_measure=20, initial=s0),
                         harmonic_scenario(NoDamper(), h, n_transient=bare_frame_transient(fr), n_measure=5)])
    pk = on.peaks[: fr.n]
    assert pk.max(axis=1) / pk.min(axis=1) - 1 == pytest.approx(0, abs=5e-5)
    assert on.metrics()["x5"] == pytest.approx(rest.metrics()["x5"], rel=1e-3)
    X = np.linalg.solve(fr.K() - h.omega**2 * fr.M() + 1j * h.omega * fr.C(), -fr.M() @ np.ones(fr.n) * h.amplitude)
    assert on.metrics()["x5"] == pytest.approx(abs(X[-1]), rel=5e-3)
    # the returned state is the orbit at t = 0: x(0) = Im(X exp(i phase))
    assert s0[: fr.n] == pytest.approx((X * np.exp(1j * h.phase)).imag, rel=1e-9, abs=1e-15)
    with pytest.raises(DataError, match="Harmonic"):
        loop.periodic_state(kanai_tajimi(10.0, loop.dt, seed=1))

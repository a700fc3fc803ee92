"""The compiled closed-loop kernel: its F+NS law against the numpy definition, the damper plants it integrates."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.control.calibration import calibrate
from sysid.control.controllers import ConstantCurrent, ExactInverseFNS
from sysid.control.excitation import paper_harmonic
from sysid.control.kernel import exact_inverse_current
from sysid.control.kernel_layout import DM_SPENCER
from sysid.control.plant import Plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario, simulate_solve_ivp
from sysid.models.bouc_wen import SpencerBoucWen, spencer_force
from sysid.models.reference import (
    energy_amplitude,
    energy_amplitude_scalar,
    fns_force,
    fns_normalised,
    fns_normalised_scalar,
)


def test_fns_law_numba_equals_numpy_exactly():
    """The compiled scalar F+NS law and energy estimate evaluate the numpy expressions in the same order, so
    they agree bit for bit (exact equality, not a tolerance), zero velocities (sgn 0 = 0) included."""
    rng = np.random.default_rng(0)
    x = rng.normal(scale=0.01, size=2000)
    v = rng.normal(scale=0.1, size=2000)
    v[::50] = 0.0
    omega = 7.17
    ahat = energy_amplitude(x, v, omega)
    want = fns_normalised(x, v, ahat)
    got_a = np.array([energy_amplitude_scalar(a, b, omega) for a, b in zip(x, v, strict=True)])
    got = np.array([fns_normalised_scalar(a, b, c) for a, b, c in zip(x, v, got_a, strict=True)])
    np.testing.assert_array_equal(got_a, ahat)
    np.testing.assert_array_equal(got, want)
    # the energy estimate never lies below |x|, so the law is dissipative: f xdot >= 0
    assert np.all(ahat >= np.abs(x))
    assert np.all(fns_force(x, v, ahat, 4425.0) * v >= 0.0)


# ---------------------------------------------------------------------- the damper models in the kernel
def test_kernel_parameter_slots_match_the_models():
    """The kernel's named slots of the damper vectors are the models' to_vector() order."""
    from sysid.control import kernel_layout as K
    from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

    for cls, prefix in ((ClassicBoucWen, "BW_"), (SpencerBoucWen, "SP_")):
        for j, name in enumerate(cls.param_names()):
            assert getattr(K, prefix + name.upper()) == j, (cls.__name__, name)


@pytest.fixture(scope="module")
def spencer_loop():
    """Spencer et al. (1997)'s damper (current filter eta = 190 1/s, n = 2) on the reference frame scaled for it."""
    from sysid.control.frames import scaled_frame

    plant = Plant(SpencerBoucWen.spencer1997(), (0.0, 2.0), "V", source="spencer1997")
    frame, _ = scaled_frame(plant)
    return ClosedLoop(frame, plant), calibrate(frame)


@pytest.mark.parametrize("kind", ["constant_on", "exact_fns"])
def test_spencer_kernel_matches_solve_ivp(spencer_loop, kind):
    """The kernel's Spencer plant (z, the internal displacement y and the current filter) against a tight
    solve_ivp solution of the same loop whose right-hand side is written independently in numpy; the error
    falls as the substeps are halved.

    Tolerances: solve_ivp at rtol 1e-10 is accurate to about 1e-9 of the response, so the top-floor error
    of the default step (rk_h 0.25, measured 1e-7 to 1e-8 of the peak) is held to 1e-6 and the force error
    to 1e-4 of the peak force; halving must reduce the top-floor error."""
    loop, cal = spencer_loop
    ctl = ConstantCurrent(current=2.0) if kind == "constant_on" else ExactInverseFNS(g=cal.g_opt_formula)
    exc = paper_harmonic()
    ref = simulate_solve_ivp(loop, ctl, exc, 1.5, rtol=1e-10, atol=1e-13)
    assert np.ptp(ref.y) > 0 and np.ptp(ref.z) > 0  # the internal states do move
    scale = np.abs(ref.x[:, -1]).max()
    err = []
    for n_sub, rk_h in ((1, 1.0), (2, 0.5), (4, 0.25)):
        got = ClosedLoop(loop.frame, loop.plant, n_sub=n_sub, rk_h=rk_h).simulate(ctl, exc, duration=1.5).response
        err.append(np.abs(got.x[:, -1] - ref.x[:, -1]).max() / scale)
        if n_sub == 4:
            assert np.abs(got.force - ref.force).max() < 1e-4 * np.abs(ref.force).max()
            assert np.abs(got.y - ref.y).max() < 1e-6 * np.abs(ref.y).max()
    assert err[2] < 1e-6
    assert err[2] < err[1] < err[0]


def test_spencer_step_halving_converges(spencer_loop):
    """Steady-state x5 does not move when the substeps are halved twice (as for the classic model)."""
    loop, cal = spencer_loop
    exc = paper_harmonic()
    for ctl in (ExactInverseFNS(g=cal.g_opt_formula), ConstantCurrent(current=2.0)):
        J = [ClosedLoop(loop.frame, loop.plant, n_sub=n, rk_h=h).run([harmonic_scenario(ctl, exc, n_transient=20,
                                                                                        n_measure=4)])[0]
             .metrics()["x5"] for n, h in ((2, 0.5), (4, 0.25), (8, 0.125))]
        assert abs(J[1] - J[0]) / J[2] < 1e-5, ctl.name
        assert abs(J[2] - J[1]) / J[2] < 1e-5, ctl.name


def test_spencer_exact_inverse_solves_the_force_equation():
    """With the true internal state the exact inverse returns the current that produced the force."""
    m = SpencerBoucWen.spencer1997()
    p = m.to_vector()
    rng = np.random.default_rng(1)
    for _ in range(200):
        z, y = rng.uniform(-6e-3, 6e-3), rng.uniform(-0.01, 0.01)
        x, v, u = rng.uniform(-0.01, 0.01), rng.uniform(-0.1, 0.1), rng.uniform(0.0, 2.0)
        f = float(spencer_force(p, y, z, x, v, u))
        assert exact_inverse_current(DM_SPENCER, p, z, y, x, v, f, 0.0, 2.0) == pytest.approx(u, abs=1e-9)
    # unattainable forces go to the end of the range closer in force
    f0 = float(spencer_force(p, 0.0, 3e-3, 0.0, 0.05, 0.0))
    f2 = float(spencer_force(p, 0.0, 3e-3, 0.0, 0.05, 2.0))
    assert exact_inverse_current(DM_SPENCER, p, 3e-3, 0.0, 0.0, 0.05, f0 - 50.0, 0.0, 2.0) == 0.0
    assert exact_inverse_current(DM_SPENCER, p, 3e-3, 0.0, 0.0, 0.05, f2 + 50.0, 0.0, 2.0) == 2.0

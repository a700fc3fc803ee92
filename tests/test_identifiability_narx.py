"""NARX networks and the paper's two networks against known truth.

* A known polynomial NARX with equation noise: the one-step and free-run errors against held-out measurements
  must reach the floors the true system itself sets on the same data (theory: the one-step floor is the noise
  standard deviation; the free-run floor is the true noise-free response against the measurement).
* A known nonlinear oscillator (Duffing, integrated by ``solve_ivp``): free run against the noise-free truth on a
  held-out input, compared with the best linear ARX model on the same lags (an independent least-squares fit in
  the test), and one step against the error of the linearised two-lag (central-difference) predictor fed the
  same noisy lags.
* The inverse damper network (paper eq. 6) trained on a known damper (Table 1, no current filter) against the
  damper's exact inverse (the current that solves the force equation for the simulated state, by bisection in
  the test) on held-out motion of another family.
* The reference network against the F+NS law off its training grid: its equivalent complex stiffness (first
  harmonic) at off-grid amplitudes and frequencies, judged by the damping it would give the frame in place of
  the ideal law (the modal eigenvalue problem of :mod:`sysid.control`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from sysid.models.bouc_wen import ClassicBoucWen
from sysid.models.lagged import lagged_matrix
from sysid.train import LMOptions, NARXRegressor

pytestmark = pytest.mark.identifiability


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def nrmse(pred: np.ndarray, ref: np.ndarray) -> float:
    ok = np.isfinite(pred)
    return float(np.sqrt(np.mean((pred[ok] - ref[ok]) ** 2)) / np.std(ref[ok]))


# --------------------------------------------------------------------------------------------------
# known polynomial NARX
# --------------------------------------------------------------------------------------------------


def polynomial_narx(T: int, rng: np.random.Generator, sigma: float):
    """y(k) = -0.605 y(k-1) - 0.163 y(k-2)^2 + 0.588 u(k-1) - 0.240 u(k-2) + e(k), u ~ U(-1, 1), e ~ N(0, sigma^2).

    Returns the measured record and the noise-free response to the same input."""
    u, e = rng.uniform(-1, 1, T), sigma * rng.standard_normal(T)
    y, yc = np.zeros(T), np.zeros(T)
    for k in range(2, T):
        y[k] = -0.605 * y[k - 1] - 0.163 * y[k - 2] ** 2 + 0.588 * u[k - 1] - 0.240 * u[k - 2] + e[k]
        yc[k] = -0.605 * yc[k - 1] - 0.163 * yc[k - 2] ** 2 + 0.588 * u[k - 1] - 0.240 * u[k - 2]
    return {"u": u, "y": y}, yc


def test_polynomial_narx_reaches_the_true_systems_floors():
    """Both floors within 5% (the excess of a converged fit with P = 49 weights on N = 3,400 training rows is
    about P / N = 1.4% of the noise variance, i.e. 0.7% in NRMSE; measured 0.998 and 1.004 of the floors), and
    the free run against the noise-free truth within a quarter of the free-run floor (measured 0.10)."""
    rng = np.random.default_rng(0)
    sigma = 0.02
    train = [polynomial_narx(2000, rng, sigma)[0] for _ in range(2)]
    test, clean = polynomial_narx(3000, rng, sigma)
    m = NARXRegressor(inputs=["u"], output="y", lags={"u": [1, 2], "y": [1, 2]}, hidden=(8,), seed=0,
                      lm=LMOptions(epochs=200))
    m.fit(train)
    k0 = m.max_shift_
    floor_one = sigma / np.std(test["y"][k0:])
    floor_free = nrmse(np.where(np.arange(clean.size) >= k0, clean, np.nan), test["y"])
    assert nrmse(m.predict(test, mode="one-step"), test["y"]) <= 1.05 * floor_one
    free = m.predict(test, mode="free-run")
    assert nrmse(free, test["y"]) <= 1.05 * floor_free
    assert nrmse(free, clean) <= 0.25 * floor_free


# --------------------------------------------------------------------------------------------------
# known nonlinear oscillator
# --------------------------------------------------------------------------------------------------

DUFFING = {"omega0": 2 * math.pi * 1.0, "zeta": 0.05, "eps": 4e3}  # x'' + 2 zeta w0 x' + w0^2 x + eps x^3 = u
DT_DUFFING = 0.02


def duffing(T: float, rng: np.random.Generator, sigma_y: float):
    """Duffing oscillator driven by a random multisine (0.1-2 Hz, peak 15 m/s^2), sampled at 50 Hz with white
    measurement noise sigma_y [m]; integrated by solve_ivp (DOP853, rtol 1e-10). At the response's standard deviation
    (~0.11 m) the cubic term is ~1.3 times the linear spring: strongly nonlinear."""
    n = int(round(T / DT_DUFFING))
    t = np.arange(n) * DT_DUFFING
    f = np.sort(rng.uniform(0.1, 2.0, 20))
    ph = rng.uniform(0, 2 * np.pi, 20)
    scale = 15.0 / np.abs(np.sin(2 * np.pi * f[None, :] * t[:, None] + ph).sum(1)).max()
    w0, z0, eps = DUFFING["omega0"], DUFFING["zeta"], DUFFING["eps"]

    def rhs(tt, s):
        u = scale * np.sin(2 * np.pi * f * tt + ph).sum()
        return [s[1], u - 2 * z0 * w0 * s[1] - w0**2 * s[0] - eps * s[0] ** 3]

    x = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t).y[0]
    u = scale * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph).sum(1)
    return {"u": u, "y": x + rng.normal(0, sigma_y, n)}, x


def _linear_arx_free_run(train, test, lags: int) -> np.ndarray:
    """Best linear ARX (least squares, same lags, with a constant) simulated in free run."""
    spec = {"u": list(range(1, lags + 1)), "y": list(range(1, lags + 1))}
    rows = [lagged_matrix(r, spec, output="y", order=["u", "y"])[:2] for r in train]
    A = np.vstack([np.column_stack([P, np.ones(len(P))]) for P, _ in rows])
    coef = np.linalg.lstsq(A, np.concatenate([y for _, y in rows]), rcond=None)[0]
    y = np.full(test["u"].size, np.nan)
    y[:lags] = test["y"][:lags]
    for k in range(lags, y.size):
        phi = [test["u"][k - j] for j in range(1, lags + 1)] + [y[k - j] for j in range(1, lags + 1)] + [1.0]
        y[k] = float(np.dot(phi, coef))
    y[:lags] = np.nan
    return y


def test_nonlinear_oscillator_recovered_in_one_step_and_free_run():
    """Free run on a held-out input against the noise-free truth: at most 5% of the best linear ARX's error
    (a model that has captured the cubic spring; measured 1.9%: NRMSE 0.014 vs 0.77). One step against the
    held-out measurement: at most the error of the central-difference predictor of the lightly damped
    oscillator, ``y(k) = 2 cos(w0 dt) y(k-1) - y(k-2) + ...``, fed with the same noisy lags:
    ``sigma sqrt(1 + 4 cos^2(w0 dt) + 1)`` (measured 0.73 of it)."""
    rng = np.random.default_rng(1)
    sigma = 1e-4
    train = [duffing(60.0, rng, sigma)[0] for _ in range(2)]
    test, clean = duffing(40.0, rng, sigma)
    m = NARXRegressor(inputs=["u"], output="y", lags={"u": [1, 2, 3], "y": [1, 2, 3]}, hidden=(10,), seed=0,
                      lm=LMOptions(epochs=300))
    m.fit(train)
    lin = nrmse(_linear_arx_free_run(train, test, 3), clean)
    assert nrmse(m.predict(test, mode="free-run"), clean) <= 0.05 * lin
    c = math.cos(DUFFING["omega0"] * DT_DUFFING)
    floor = sigma * math.sqrt(1 + 4 * c**2 + 1) / np.std(test["y"][m.max_shift_:])
    assert nrmse(m.predict(test, mode="one-step"), test["y"]) <= floor


# --------------------------------------------------------------------------------------------------
# the inverse damper network against the exact inverse of a known damper
# --------------------------------------------------------------------------------------------------

DT = 1e-3


def _held_current(rng: np.random.Generator, n: int) -> np.ndarray:
    out: list[np.ndarray] = []
    while sum(h.size for h in out) < n:
        out.append(np.full(int(rng.uniform(20, 300)), rng.uniform(0.0, 2.0)))
    return np.concatenate(out)[:n]


def _sum_of_sines(rng: np.random.Generator, t: np.ndarray, n: int, band, amp) -> tuple[np.ndarray, np.ndarray]:
    x, v = np.zeros_like(t), np.zeros_like(t)
    for _ in range(n):
        f, a, ph = rng.uniform(*band), rng.uniform(*amp), rng.uniform(0, 2 * np.pi)
        x += a * np.sin(2 * np.pi * f * t + ph)
        v += a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + ph)
    return x, v


def exact_inverse(m: ClassicBoucWen, z: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The current u in [0, 2] A solving alpha(u) z + c0(u) v = f, by bisection (60 halvings: 2e-18 A); a force
    outside the damper's range at this state gives the nearer end (0 or 2 A), as a current limit would."""
    lo, hi = np.zeros_like(f), np.full_like(f, 2.0)

    def g(u):
        return m.alpha(u) * z + m.c0(u) * v - f

    no_root = g(lo) * g(hi) > 0
    end = np.where(np.abs(g(lo)) <= np.abs(g(hi)), 0.0, 2.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        left = g(mid) * g(lo) <= 0
        hi, lo = np.where(left, mid, hi), np.where(left, lo, mid)
    return np.where(no_root, end, 0.5 * (lo + hi))


def test_inverse_network_against_the_exact_inverse_on_held_out_motion():
    """Table 1 damper without current filter (u = i): trained on 40 s of random four-sine motion (0.5-2.5 Hz,
    1-4 mm each) with a random held current and force noise 0.2 N; tested on 20 s of 20-tone motion
    (0.3-2.5 Hz, another family) with the same noise.

    Where z is saturated in the direction of motion the force equation has one root in [0, 2] A, the exact
    inverse: it returns the commanded current to 1e-9 A from the noise-free force (checked), and reads z,
    which the network cannot see. The network (|xdot|, |f| at lags 0-3) must beat the best linear inverse on
    the same regressors (independent least squares in the test) both in the current it gives there and in the
    force that current makes the damper produce over the whole record (measured: 0.142 vs 0.202 A on 2,734
    saturated samples, force NRMSE 0.139 vs 0.167; the exact inverse fed the noisy force errs by 0.016 A)."""
    from sysid.networks.inverse import make_inverse_model

    m = ClassicBoucWen(**{**ClassicBoucWen.table1().to_dict(), "eta": np.inf})
    rng = np.random.default_rng(0)
    train = []
    for _ in range(4):
        t = np.arange(10000) * DT
        x, v = _sum_of_sines(rng, t, 4, (0.5, 2.5), (1e-3, 4e-3))
        i = _held_current(rng, t.size)
        train.append({"v": v, "f": m.force(DT, x, v, i) + rng.normal(0, 0.2, t.size), "i": i})
    net = make_inverse_model(hidden=(10,), seed=0, lm=LMOptions(epochs=300, max_fail=30), sample_stride=4)
    net.fit(train)

    spec = {"v": [0, 1, 2, 3], "f": [0, 1, 2, 3]}
    tf = {"v": "abs", "f": "abs"}
    rows = [lagged_matrix(r, spec, output="i", transforms=tf, order=["v", "f"])[:2] for r in train]
    coef = np.linalg.lstsq(np.vstack([np.column_stack([P, np.ones(len(P))]) for P, _ in rows]),
                           np.concatenate([y for _, y in rows]), rcond=None)[0]

    t = np.arange(20000) * DT
    x, v = _sum_of_sines(rng, t, 20, (0.3, 2.5), (0.5e-3, 1.2e-3))
    i = _held_current(rng, t.size)
    sim = m.simulate(DT, x, v, i)
    f_meas = sim.force + rng.normal(0, 0.2, t.size)
    rec = {"v": v, "f": f_meas, "i": i}
    i_nn = net.predict(rec, mode="one-step")
    P, _, rows_t = lagged_matrix(rec, spec, output="i", transforms=tf, order=["v", "f"])
    i_lin = np.full(t.size, np.nan)
    i_lin[rows_t] = np.column_stack([P, np.ones(len(P))]) @ coef

    sat = (np.abs(sim.z) > 0.99 * m.z_saturation()) & (np.sign(sim.z) == np.sign(v)) & np.isfinite(i_lin)
    assert sat.sum() > 2000  # enough samples where the inverse is a static map
    np.testing.assert_allclose(exact_inverse(m, sim.z[sat], v[sat], sim.force[sat]), i[sat], atol=1e-9)

    def rms(a):
        return float(np.sqrt(np.mean(a**2)))

    assert rms(i_nn[sat] - i[sat]) < rms(i_lin[sat] - i[sat])
    f_nn = m.force(DT, x, v, np.clip(np.nan_to_num(i_nn), 0.0, 2.0))
    f_lin = m.force(DT, x, v, np.clip(np.nan_to_num(i_lin), 0.0, 2.0))
    k = net.max_shift_
    assert nrmse(f_nn[k:], sim.force[k:]) < nrmse(f_lin[k:], sim.force[k:])


# --------------------------------------------------------------------------------------------------
# the reference network against the F+NS law, off its training grid
# --------------------------------------------------------------------------------------------------


def test_reference_network_realises_the_fns_law_off_its_grid():
    """Trained on the harmonic grid (1-10 mm x 0.8-1.4 f1, 42 records), lags spaced 10 ms. Its target is the law
    the loop realises (energy amplitude at f1), so at 12 points off the grid (1.7, 5.1, 9.1 mm x 0.85, 1.05, 1.25,
    1.35 f1) the network's first-harmonic complex stiffness F1 / X1 must be within 5% of the law's own F1 / X1 at
    that point (at f1 the law's H = -1/2 + 2i/pi, the describing function). Consequence, computed from the frame's
    mode-1 eigenvalue at the calibrated gain: the added damping ratio with the network's H within 8% of the one
    with the law's H (a 5% error in H moves it by at most 7.0%)."""
    from sysid.control import calibrate, damping_ratio, mode1_eigenvalue, reference_frame
    from sysid.networks.reference import fit_reference, reference_frequency_response

    frame = reference_frame()
    f1 = frame.modal().omega0 / (2 * np.pi)
    model, _, _ = fit_reference(f1, lag_step=10, hidden=(10, 10), seed=0, lm=LMOptions(epochs=100), sample_stride=4)
    cal = calibrate(frame)
    for a in (1.7e-3, 5.1e-3, 9.1e-3):
        for row in reference_frequency_response(model, f1, amplitude=a, ratios=(0.85, 1.05, 1.25, 1.35)):
            H = row["abs_H"] * np.exp(1j * np.radians(row["phase_deg"]))
            H_law = row["abs_H_law"] * np.exp(1j * np.radians(row["phase_law_deg"]))
            assert abs(H / H_law - 1) <= 0.05, (a, row)
            zeta = damping_ratio(mode1_eigenvalue(frame, cal.g_opt_exact * H, 0.0, structural_damping=False))
            zeta_law = damping_ratio(mode1_eigenvalue(frame, cal.g_opt_exact * H_law, 0.0, structural_damping=False))
            assert abs(zeta / zeta_law - 1) <= 0.08, (a, row, zeta, zeta_law)

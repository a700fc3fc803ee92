"""Bouc-Wen MR damper simulators: the paper's simplified (classic) model and the Spencer modified model.

Both models take the damper displacement ``x(t)`` [m], velocity ``xdot(t)`` [m/s] and commanded current
``i(t)`` [A] sampled at a uniform interval ``dt`` [s] and return the damper force [N] and the internal
states as a :class:`DamperResponse`.

Classic (simplified) model, the paper's eqs. (2)-(5)::

    f    = alpha(u) z + c0(u) xdot
    zdot = -gamma |xdot| z |z|^(n-1) - beta xdot |z|^n + A xdot
    alpha(u) = aa + ab u + ac u^2 + ad u^3,   c0(u) = c0a + c0b u
    udot = -eta (u - i)

Spencer et al. (1997) modified model, with the current dependence generalised so that both Spencer's
linear forms and the UTFSM thesis forms (quadratic alpha, exponential gamma = beta) are special cases::

    ydot = (alpha(u) z + k0 (x - y) + c0(u) xdot) / (c0(u) + c1(u))
    zdot = -gamma(u) |xdot - ydot| z |z|^(n-1) - beta(u) (xdot - ydot) |z|^n + A (xdot - ydot)
    f    = c1(u) ydot + k1 (x - x0)
    alpha(u) = aa + ab u + ac u^2,  c0(u) = c0a + c0b u,  c1(u) = c1a + c1b u
    gamma(u) = gamma exp(gamma_exp u),  beta(u) = beta exp(beta_exp u)
    udot = -eta (u - i)            (eta = inf: no filter, u = i)

Integration
-----------
Between two samples the inputs are interpolated linearly (x, xdot) and the commanded current is held
(zero-order hold, as a digital controller or test-machine command does). Each sample interval is
integrated with classical fourth-order Runge-Kutta using ``m`` equal substeps, where ``m`` is chosen per
interval from the local stiffness of the Bouc-Wen equation, ``lambda = eta + (beta + gamma) n |z|^(n-1)
|xdot| (+ A alpha / (c0 + c1) + k0 / (c0 + c1) for Spencer)``, so that ``lambda * h <= rk_h`` (default 0.25,
well inside RK4's stability limit of 2.78 and accurate to better than 0.1% of the force range at 1 kHz;
checked against ``solve_ivp`` in the tests). The kernels are compiled with numba; a batch of parameter
sets runs in parallel over the batch.

The scale symmetry
------------------
For the classic model, ``(A, beta, gamma, alpha)`` and ``(A/s, beta s^(n-1), gamma s^(n-1), alpha s)``
give the same force for every ``s > 0``: one of them must be fixed for identification (see
:mod:`sysid.identification`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numba as nb
import numpy as np

__all__ = [
    "ClassicBoucWen",
    "SpencerBoucWen",
    "DamperResponse",
    "simulate_batch",
    "simulate_reference",
    "spencer_coefficients",
    "spencer_force",
    "spencer_rates",
    "z_saturation",
    "zdot",
]

RK_H = 0.25  # max lambda*h per RK4 substep
MAX_SUB = 512


@dataclass
class DamperResponse:
    """Result of a damper simulation.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sample times [s].
    force : ndarray, shape (N,)
        Damper force [N].
    z : ndarray, shape (N,)
        Bouc-Wen evolutionary variable [-] (classic, n = 1) or [m] (Spencer convention).
    u : ndarray, shape (N,)
        Effective (filtered) current [A].
    y : ndarray or None
        Internal displacement of the Spencer model [m]; None for the classic model.
    x, v, i : ndarray, shape (N,)
        The inputs: displacement [m], velocity [m/s], commanded current [A].
    """

    time: np.ndarray
    force: np.ndarray
    z: np.ndarray
    u: np.ndarray
    y: np.ndarray | None
    x: np.ndarray
    v: np.ndarray
    i: np.ndarray

    @property
    def states(self) -> np.ndarray:
        """Internal states stacked as columns (z, u[, y])."""
        cols = [self.z, self.u] + ([self.y] if self.y is not None else [])
        return np.column_stack(cols)


# --------------------------------------------------------------------------------------------------
# numba kernels. Parameter vectors (float64):
#   classic: [aa, ab, ac, ad, c0a, c0b, eta, gamma, beta, A, n]
#   spencer: [aa, ab, ac, c0a, c0b, c1a, c1b, k0, k1, x0, gamma, gamma_exp, beta, beta_exp, A, n, eta]
# --------------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def zdot(z, vrel, gam, bet, A, n):
    """Bouc-Wen evolution ``zdot = -gamma |v| z |z|^(n-1) - beta v |z|^n + A v`` (compiled scalar function).

    Shared by both models (``v`` is the damper velocity of the classic model, the relative velocity
    ``xdot - ydot`` of the Spencer model) and by the closed-loop kernel (:mod:`sysid.control.kernel`).

    Parameters
    ----------
    z : float
        Evolutionary variable [-] (classic) or [m] (Spencer convention).
    vrel : float
        Velocity driving the hysteresis [m/s].
    gam, bet : float
        Shape parameters gamma, beta [1/(m [z]^(n-1))].
    A : float
        Stiffness parameter [[z]/m].
    n : float
        Exponent [-].

    Returns
    -------
    float
        ``zdot`` [[z]/s].
    """
    az = abs(z)
    if n == 1.0:
        return -gam * abs(vrel) * z - bet * vrel * az + A * vrel
    azn1 = az ** (n - 1.0)
    return -gam * abs(vrel) * z * azn1 - bet * vrel * azn1 * az + A * vrel


@nb.njit(cache=True)
def _classic_kernel(p, dt, x, v, cur, z0, u0, rk_h, force, zout, uout):
    aa, ab, ac, ad, c0a, c0b, eta, gam, bet, A, n = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10],
    )
    N = x.shape[0]
    z = z0
    u = u0
    nofilter = not (eta < np.inf)
    if nofilter:
        u = cur[0]
    for k in range(N):
        alpha = aa + u * (ab + u * (ac + u * ad))
        force[k] = alpha * z + (c0a + c0b * u) * v[k]
        zout[k] = z
        uout[k] = u
        if k == N - 1:
            break
        ik = cur[k]
        v0 = v[k]
        v1 = v[k + 1]
        vmax = max(abs(v0), abs(v1))
        # |z|^(n-1) bounded by its value at saturation (z never exceeds z_s once there)
        azn = max(abs(z), (A / (gam + bet)) ** (1.0 / n) if gam + bet > 0 else 0.0) ** (n - 1.0) if n != 1.0 else 1.0
        lam = (gam + bet) * n * azn * vmax + (0.0 if nofilter else eta)
        m = int(math.ceil(lam * dt / rk_h))
        if m < 1:
            m = 1
        if m > MAX_SUB:
            m = MAX_SUB
        h = dt / m
        dv = (v1 - v0) / m
        for s in range(m):
            va = v0 + dv * s
            vb = va + 0.5 * dv
            vc = va + dv
            k1 = zdot(z, va, gam, bet, A, n)
            k2 = zdot(z + 0.5 * h * k1, vb, gam, bet, A, n)
            k3 = zdot(z + 0.5 * h * k2, vb, gam, bet, A, n)
            k4 = zdot(z + h * k3, vc, gam, bet, A, n)
            z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if nofilter:
            u = cur[k + 1]
        else:
            # exact solution of the linear filter under zero-order-hold current
            u = ik + (u - ik) * math.exp(-eta * dt)
    return force


@nb.njit(cache=True, inline="always")
def spencer_coefficients(p, u):
    """Current-dependent coefficients ``(alpha, c0, c1, gamma, beta)`` of the Spencer model at ``u`` (compiled).

    ``p`` is :meth:`SpencerBoucWen.to_vector`; units as in :class:`SpencerBoucWen`.
    """
    alpha = p[0] + u * (p[1] + u * p[2])
    c0 = p[3] + p[4] * u
    c1 = p[5] + p[6] * u
    gam = p[10] * math.exp(p[11] * u)
    bet = p[12] * math.exp(p[13] * u)
    return alpha, c0, c1, gam, bet


@nb.njit(cache=True, inline="always")
def spencer_rates(p, y, z, xx, vv, u):
    """Spencer model state rates ``(ydot [m/s], zdot [[z]/s])`` at displacement ``xx``, velocity ``vv`` (compiled).

    Parameters
    ----------
    p : ndarray
        :meth:`SpencerBoucWen.to_vector`.
    y, z : float
        Internal displacement [m] and evolutionary variable [[z]].
    xx, vv : float
        Damper displacement [m] and velocity [m/s].
    u : float
        Effective current [A].
    """
    alpha, c0, c1, gam, bet = spencer_coefficients(p, u)
    yd = (alpha * z + p[7] * (xx - y) + c0 * vv) / (c0 + c1)
    return yd, zdot(z, vv - yd, gam, bet, p[14], p[15])


@nb.njit(cache=True, inline="always")
def spencer_force(p, y, z, xx, vv, u):
    """Spencer model force ``c1(u) ydot + k1 (x - x0)`` [N] (compiled; arguments as :func:`spencer_rates`)."""
    alpha, c0, c1, gam, bet = spencer_coefficients(p, u)
    yd = (alpha * z + p[7] * (xx - y) + c0 * vv) / (c0 + c1)
    return c1 * yd + p[8] * (xx - p[9])


@nb.njit(cache=True)
def _spencer_kernel(p, dt, x, v, cur, z0, u0, rk_h, force, zout, uout, yout):
    k0, k1, x0, A, n, eta = p[7], p[8], p[9], p[14], p[15], p[16]
    N = x.shape[0]
    z = z0
    y = x[0]  # internal displacement starts at the piston position (no initial spring force)
    nofilter = not (eta < np.inf)
    u = cur[0] if nofilter else u0
    for k in range(N):
        alpha, c0, c1, gam, bet = spencer_coefficients(p, u)
        yd = (alpha * z + k0 * (x[k] - y) + c0 * v[k]) / (c0 + c1)
        force[k] = c1 * yd + k1 * (x[k] - x0)
        zout[k] = z
        uout[k] = u
        yout[k] = y
        if k == N - 1:
            break
        ik = cur[k]
        xa0, xa1 = x[k], x[k + 1]
        v0, v1 = v[k], v[k + 1]
        azn = max(abs(z), (A / (gam + bet)) ** (1.0 / n) if gam + bet > 0 else 0.0) ** (n - 1.0) if n != 1.0 else 1.0
        vmax = max(abs(v0), abs(v1)) + abs(yd)
        lam = (gam + bet) * n * azn * vmax + (A * abs(alpha) + k0) / (c0 + c1)
        if not nofilter:
            lam += eta
        m = int(math.ceil(lam * dt / rk_h))
        if m < 1:
            m = 1
        if m > MAX_SUB:
            m = MAX_SUB
        h = dt / m
        dv = (v1 - v0) / m
        dx = (xa1 - xa0) / m
        du0 = u - ik
        for s in range(m):
            va = v0 + dv * s
            xa = xa0 + dx * s
            if nofilter:
                ua = ik
                ub = ik
                uc = ik
            else:
                ua = ik + du0 * math.exp(-eta * h * s)
                ub = ik + du0 * math.exp(-eta * h * (s + 0.5))
                uc = ik + du0 * math.exp(-eta * h * (s + 1.0))
            y1, z1 = spencer_rates(p, y, z, xa, va, ua)
            y2, z2 = spencer_rates(p, y + 0.5 * h * y1, z + 0.5 * h * z1, xa + 0.5 * dx, va + 0.5 * dv, ub)
            y3, z3 = spencer_rates(p, y + 0.5 * h * y2, z + 0.5 * h * z2, xa + 0.5 * dx, va + 0.5 * dv, ub)
            y4, z4 = spencer_rates(p, y + h * y3, z + h * z3, xa + dx, va + dv, uc)
            y = y + h / 6.0 * (y1 + 2.0 * y2 + 2.0 * y3 + y4)
            z = z + h / 6.0 * (z1 + 2.0 * z2 + 2.0 * z3 + z4)
        if nofilter:
            u = cur[k + 1]
        else:
            u = ik + du0 * math.exp(-eta * dt)
    return force


@nb.njit(cache=True, parallel=True)
def _batch(P, dt, x, v, cur, rk_h, out, spencer):
    """Force of each parameter row ``P[b]`` on one record: the classic kernel, or Spencer's if ``spencer``."""
    B = P.shape[0]
    N = x.shape[0]
    for b in nb.prange(B):
        zt = np.empty(N)
        ut = np.empty(N)
        ft = np.empty(N)
        if spencer:
            _spencer_kernel(P[b], dt, x, v, cur, 0.0, cur[0], rk_h, ft, zt, ut, np.empty(N))
        else:
            _classic_kernel(P[b], dt, x, v, cur, 0.0, cur[0], rk_h, ft, zt, ut)
        out[b, :] = ft
    return out


def _as_inputs(x, v, i) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.ascontiguousarray(x, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    i = np.ascontiguousarray(np.broadcast_to(np.asarray(i, dtype=np.float64), x.shape))
    if x.ndim != 1 or v.shape != x.shape:
        raise ValueError(f"x and v must be 1-D arrays of equal length; got shapes {x.shape} and {v.shape}")
    if x.size < 2:
        raise ValueError("need at least 2 samples to simulate")
    return x, v, i


# --------------------------------------------------------------------------------------------------
# model classes
# --------------------------------------------------------------------------------------------------


@dataclass
class _DamperModel:
    """Common behaviour of the damper models (parameter vectors, simulation)."""

    def to_vector(self) -> np.ndarray:
        """Parameters as a float64 vector in :attr:`param_names` order."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)

    @classmethod
    def param_names(cls) -> list[str]:
        """Names of the parameters in vector order."""
        return [f.name for f in fields(cls)]

    @classmethod
    def from_vector(cls, p: np.ndarray):
        """Build a model from a parameter vector in :meth:`param_names` order."""
        names = cls.param_names()
        p = np.asarray(p, dtype=float).ravel()
        if p.size != len(names):
            raise ValueError(f"{cls.__name__} takes {len(names)} parameters ({', '.join(names)}), got {p.size}")
        return cls(**{k: float(val) for k, val in zip(names, p, strict=True)})

    def to_dict(self) -> dict[str, float]:
        """Parameters as a plain dict."""
        return {k: float(v) for k, v in asdict(self).items()}

    def simulate(self, dt: float, x, v, i, *, rk_h: float = RK_H, t0: float = 0.0) -> DamperResponse:
        """Simulate the damper for sampled inputs.

        Parameters
        ----------
        dt : float
            Sample interval [s].
        x, v : array_like, shape (N,)
            Damper displacement [m] and velocity [m/s] at the samples.
        i : array_like or float
            Commanded current [A], held between samples.
        rk_h : float
            Largest stiffness-times-step product of an RK4 substep (smaller is more accurate).
        t0 : float
            Time of the first sample [s].

        Returns
        -------
        DamperResponse
        """
        x, v, i = _as_inputs(x, v, i)
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        return self._simulate(float(dt), x, v, i, rk_h, t0)

    def _simulate(self, dt, x, v, i, rk_h, t0):
        N = x.size
        f, z, u = np.empty(N), np.empty(N), np.empty(N)
        if isinstance(self, SpencerBoucWen):  # the internal displacement y is the Spencer model's extra state
            y = np.empty(N)
            _spencer_kernel(self.to_vector(), dt, x, v, i, 0.0, float(i[0]), rk_h, f, z, u, y)
        else:
            y = None
            _classic_kernel(self.to_vector(), dt, x, v, i, 0.0, float(i[0]), rk_h, f, z, u)
        return DamperResponse(t0 + dt * np.arange(N), f, z, u, y, x, v, i)

    def force(self, dt: float, x, v, i, **kw) -> np.ndarray:
        """Damper force [N] only; see :meth:`simulate`."""
        return self.simulate(dt, x, v, i, **kw).force


@dataclass
class ClassicBoucWen(_DamperModel):
    """The paper's simplified Bouc-Wen MR damper model (eqs. 2-5).

    Parameters
    ----------
    aa, ab, ac, ad : float
        Coefficients of alpha(u) = aa + ab u + ac u^2 + ad u^3 [N, N/A, N/A^2, N/A^3 per unit z].
    c0a, c0b : float
        Viscous coefficient c0(u) = c0a + c0b u [N s/m, N s/(m A)].
    eta : float
        Current filter rate [1/s]; ``inf`` disables the filter.
    gamma, beta : float
        Bouc-Wen shape parameters [1/m for n = 1].
    A : float
        Bouc-Wen stiffness parameter [-] (z per metre of stroke in the elastic range is A).
    n : float
        Bouc-Wen exponent [-].
    """

    aa: float = 4.038
# kept beside SpencerBoucWen's fields (duplicates): each model declares its parameters as dataclass
# fields, and their order is the parameter-vector order of its cards and of the kernel
    ab: float = 1.984
    ac: float = 7.901
    ad: float = -0.704
    c0a: float = 10.0
    c0b: float = 100.0
    eta: float = 100.0
    gamma: float = 410.0
    beta: float = 410.0
    A: float = 1000.0
    n: float = 1.0

    @classmethod
    def table1(cls) -> ClassicBoucWen:
        """The paper's Table 1 rotary damper (n = 1, SI units)."""
        return cls()

    def alpha(self, u):
        """alpha(u) [N per unit z] for effective current u [A]."""
        u = np.asarray(u, dtype=float)
        return self.aa + u * (self.ab + u * (self.ac + u * self.ad))

    def c0(self, u):
        """c0(u) [N s/m]."""
        return self.c0a + self.c0b * np.asarray(u, dtype=float)

    def z_saturation(self) -> float:
        """Saturation of z, (A / (beta + gamma))^(1/n)."""
        return z_saturation(self.A, self.beta, self.gamma, self.n)

    def yield_force(self, u) -> np.ndarray:
        """Hysteretic force capacity alpha(u) z_sat [N]."""
        return self.alpha(u) * self.z_saturation()



@dataclass
class SpencerBoucWen(_DamperModel):
    """Spencer et al. (1997) modified Bouc-Wen model with current-dependent coefficients (SI units).

    Parameters
    ----------
    aa, ab, ac : float
        alpha(u) = aa + ab u + ac u^2 [N/m] (z has units of m in this convention).
    c0a, c0b, c1a, c1b : float
        c0(u), c1(u) = a + b u [N s/m, N s/(m A)].
    k0, k1 : float
        Stiffnesses [N/m] (k1: accumulator).
    x0 : float
        Initial displacement of the accumulator spring [m].
    gamma, gamma_exp, beta, beta_exp : float
        gamma(u) = gamma exp(gamma_exp u) [1/m^n], same for beta.
    A : float
        Bouc-Wen parameter [-].
    n : float
        Bouc-Wen exponent [-].
    eta : float
        Current filter rate [1/s]; ``inf`` disables the filter (u = i).
    """

    aa: float = 140.0e2
    ab: float = 695.0e2
    ac: float = 0.0
    c0a: float = 21.0e2
    c0b: float = 3.50e2
    c1a: float = 283.0e2
    c1b: float = 2.95e2
    k0: float = 0.469e2
    k1: float = 0.05e2
    x0: float = 0.143
    gamma: float = 363.0e4
    gamma_exp: float = 0.0
    beta: float = 363.0e4
    beta_exp: float = 0.0
    A: float = 301.0
    n: float = 2.0
    eta: float = 190.0

    @classmethod
    def spencer1997(cls) -> SpencerBoucWen:
        """Spencer, Dyke, Sain & Carlson (1997) parameters of their small MR damper, in SI units.

        Their published values are per volt (u = voltage); here u is treated as the command variable.
        c0 = 21.0 + 3.50 u [N s/cm], c1 = 283 + 2.95 u [N s/cm], alpha = 140 + 695 u [N/cm],
        k0 = 0.469 N/cm, k1 = 0.05 N/cm, x0 = 14.3 cm, gamma = beta = 363 cm^-2, A = 301, n = 2, eta = 190.
        """
        return cls()

    @classmethod
    def from_thesis_vector(cls, p: np.ndarray) -> SpencerBoucWen:
        """Convert the UTFSM thesis 12-parameter fit (mm, mm/s, N units; A = 300, n = 2, beta = gamma,
        no current filter) to an SI :class:`SpencerBoucWen`.

        p1..p12: k0, k1 [N/mm], x0 [mm], alpha = p4 i^2 + p5 i + p6 [N/mm], gamma = beta = p7 exp(p8 i)
        [1/mm^2], c0 = p9 i + p10, c1 = p11 i + p12 [N s/mm].
        """
        p = np.asarray(p, dtype=float).ravel()
        if p.size != 12:
            raise ValueError(f"the thesis parameter vector has 12 entries, got {p.size}")
        s = 1000.0  # mm per m
        n = 2.0
        return cls(
            aa=p[5] * s, ab=p[4] * s, ac=p[3] * s, c0a=p[9] * s, c0b=p[8] * s, c1a=p[11] * s, c1b=p[10] * s,
            k0=p[0] * s, k1=p[1] * s, x0=p[2] / s, gamma=p[6] * s**n, gamma_exp=p[7], beta=p[6] * s**n,
            beta_exp=p[7], A=300.0, n=n, eta=np.inf,
        )



def z_saturation(A: float, beta: float, gamma: float, n: float = 1.0) -> float:
    """Saturated value of the Bouc-Wen variable, (A / (beta + gamma))^(1/n)."""
    return float((A / (beta + gamma)) ** (1.0 / n))


def simulate_batch(model: type[_DamperModel] | _DamperModel, P, dt: float, x, v, i,
                   *, rk_h: float = RK_H) -> np.ndarray:
    """Simulate many parameter sets on the same input, in parallel.

    Parameters
    ----------
    model : ClassicBoucWen or SpencerBoucWen (class or instance)
        Which model the rows of ``P`` parameterise.
    P : array_like, shape (B, n_params)
        Parameter vectors in ``model.param_names()`` order.
    dt : float
        Sample interval [s].
    x, v, i : array_like, shape (N,)
        Displacement [m], velocity [m/s], commanded current [A].

    Returns
    -------
    ndarray, shape (B, N)
        Force [N] for each parameter set.
    """
    cls = model if isinstance(model, type) else type(model)
    P = np.ascontiguousarray(np.atleast_2d(P), dtype=np.float64)
    if P.shape[1] != len(cls.param_names()):
        raise ValueError(f"P must have {len(cls.param_names())} columns for {cls.__name__}, got {P.shape[1]}")
    x, v, i = _as_inputs(x, v, i)
    out = np.empty((P.shape[0], x.size))
    if cls not in (ClassicBoucWen, SpencerBoucWen):
        raise TypeError(f"unknown damper model {cls!r}")
    return _batch(P, float(dt), x, v, i, rk_h, out, cls is SpencerBoucWen)


def simulate_reference(model: _DamperModel, dt: float, x, v, i, *, rtol: float = 1e-10,
                       atol: float = 1e-12, method: str = "DOP853") -> DamperResponse:
    """Tight-tolerance reference solution with :func:`scipy.integrate.solve_ivp` (slow; for checks).

    Uses the same input convention as :meth:`simulate`: x and xdot linear between samples, current held.
    Each sample interval is a separate ``solve_ivp`` call, so the kinks of the interpolated input fall on
    interval boundaries.
    """
    from scipy.integrate import solve_ivp

    x, v, i = _as_inputs(x, v, i)
    N = x.size
    spencer = isinstance(model, SpencerBoucWen)
    p = model.to_vector()
    f = np.empty(N)
    zs = np.empty(N)
    us = np.empty(N)
    ys = np.empty(N) if spencer else None
    if spencer:
        aa, ab, ac, c0a, c0b, c1a, c1b, k0, k1, x0, g0, gexp, b0, bexp, A, n, eta = p
    else:
        aa, ab, ac, ad, c0a, c0b, eta, gam, bet, A, n = p
    nofilter = not np.isfinite(eta)

    def coeffs(u):
        if spencer:
            return (aa + u * (ab + u * ac), c0a + c0b * u, c1a + c1b * u, g0 * np.exp(gexp * u),
                    b0 * np.exp(bexp * u))
        return aa + u * (ab + u * (ac + u * ad)), c0a + c0b * u

    def zd(z, vr, g, b):
        az = abs(z)
        return -g * abs(vr) * z * az ** (n - 1) - b * vr * az**n + A * vr

    state = [0.0, float(i[0])] + ([float(x[0])] if spencer else [])
    for k in range(N):
        z, u = state[0], state[1]
        if nofilter:
            u = i[k]
        if spencer:
            y = state[2]
            al, c0, c1, g, b = coeffs(u)
            yd = (al * z + k0 * (x[k] - y) + c0 * v[k]) / (c0 + c1)
            f[k] = c1 * yd + k1 * (x[k] - x0)
            ys[k] = y
        else:
            al, c0 = coeffs(u)
            f[k] = al * z + c0 * v[k]
        zs[k] = z
        us[k] = u
        if k == N - 1:
            break
        ik = i[k]
        xa, xb, va, vb = x[k], x[k + 1], v[k], v[k + 1]

        def rhs(t, s, ik=ik, xa=xa, xb=xb, va=va, vb=vb):
            th = t / dt
            vv = va + (vb - va) * th
            xx = xa + (xb - xa) * th
            uu = ik if nofilter else s[1]
            ud = 0.0 if nofilter else -eta * (s[1] - ik)
            if spencer:
                al, c0, c1, g, b = coeffs(uu)
                yd = (al * s[0] + k0 * (xx - s[2]) + c0 * vv) / (c0 + c1)
                return [zd(s[0], vv - yd, g, b), ud, yd]
            g, b = gam, bet
            return [zd(s[0], vv, g, b), ud]

        sol = solve_ivp(rhs, (0.0, dt), state, method=method, rtol=rtol, atol=atol)
        state = list(sol.y[:, -1])
    return DamperResponse(dt * np.arange(N), f, zs, us, ys, x, v, i)


PRESETS: dict[str, _DamperModel] = {
    "table1": ClassicBoucWen.table1(),
    "spencer1997": SpencerBoucWen.spencer1997(),
}

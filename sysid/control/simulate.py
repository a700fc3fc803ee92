"""Closed-loop simulation of a shear frame with an MR damper (or an ideal force) and a sampled controller.

Model
-----
The frame (:class:`~sysid.control.structure.ShearFrame`) in first-order form ``s' = A s + B_f f + B_g ag``
with ``s = [x, xdot]`` relative to the ground, the damper force ``f`` acting as ``-w f``, coupled to the
paper's Table 1 MR damper (:class:`~sysid.models.bouc_wen.ClassicBoucWen`)::

    f    = alpha(u) z + c0(u) xd              xd = w^T xdot (damper velocity)
    zdot = -gamma |xd| z |z|^(n-1) - beta xd |z|^n + A xd
    udot = -eta (u - i)

Timing
------
The controller samples the state every ``dt`` (1 ms, 1 kHz), computes the command (a current ``i`` or an
ideal force) and holds it until the next sample (zero-order hold, no computation delay). Between samples
the frame and ``z`` are integrated together by classical RK4 with ``n_sub`` equal substeps (default 4, i.e.
0.25 ms); the effective current ``u`` follows its filter exactly, ``u(t) = i + (u_k - i) e^{-eta (t-t_k)}``.
The stiffest rates are ``(beta + gamma)|xd|`` (about 60-100 1/s at 0.1 m/s), the pre-yield damper stiffness
``A alpha(u)`` on floor 1 (up to about 90 rad/s at 2 A) and the frame's top mode (50 rad/s), so
``lambda h <= 0.025`` at the default step, far inside RK4's stability limit; the tests check convergence
by step halving. Harmonic ground acceleration is evaluated exactly at the RK stages; a sampled record is
interpolated linearly between its samples.

Outputs at each sample ``t_k`` (after the command): relative floor displacements ``x_j``, absolute floor
accelerations ``a_j = xdd_j + ag``, and the damper's displacement, velocity, force ``f(t_k)``, desired
force, commanded and effective current and ``z``.

Scenarios
---------
A :class:`Scenario` is one controller under one excitation with a measurement window. :meth:`ClosedLoop.run`
simulates many in parallel (numba ``prange`` over scenarios) and accumulates the metrics inside the kernel
(per-cycle peaks, sums of squares, damper statistics), so long sweeps need no stored time histories;
scenarios with ``record=True`` also return their full response.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from sysid._errors import DataError
from sysid.control.controllers import (
    P_AMP,
    P_C,
    P_G,
    P_I,
    P_IMAX,
    P_LAGC,
    P_LAW,
    P_OMEGA,
    P_REAL,
    REAL_FORCE_CONT,
    REAL_FORCE_ZOH,
    REAL_MR_CLIPPED,
    REAL_MR_CONST,
    REAL_MR_EXACT,
    REAL_MR_NN,
    Controller,
)
from sysid.control.excitation import Excitation, Harmonic, SampledExcitation
from sysid.control.policy import (
    CH_F,
    CH_FMEAS,
    CH_SELF_INV,
    CH_SELF_REF,
    CH_V,
    CH_X,
    N_CHANNELS,
    MLPPolicy,
    PackedPolicy,
    _mlp_eval,
)
from sysid.control.structure import ShearFrame, reference_frame
from sysid.models.bouc_wen import ClassicBoucWen, _zdot

__all__ = [
    "ClosedLoop",
    "ClosedLoopResponse",
    "Scenario",
    "ScenarioResult",
    "harmonic_scenario",
    "random_scenario",
    "simulate_solve_ivp",
]

# controller-state slots
CS_PEAK, CS_AX1, CS_AX2, CS_FZ, CS_I, CS_FDES, CS_FMEAS, CS_LEN = 0, 1, 2, 3, 4, 5, 6, 8
# damper-statistics slots (window only)
(S_N, S_F2, S_FMAX, S_FD2, S_ERR2, S_I, S_IMAX, S_NSAT, S_NZERO, S_NNONDISS, S_NFLOOR, S_LAG2, S_U,
 S_ENERGY, S_XDMAX, S_VDMAX, S_NFNEG, S_I2) = range(18)
N_STATS = 18
# recorded channels after the 2n floor channels
R_XD, R_VD, R_F, R_FDES, R_I, R_U, R_Z, R_AG = range(8)
N_REC_EXTRA = 8

_LAW_REFNN = 3


# ====================================================================== numba kernels
@nb.njit(cache=True, inline="always")
def _alpha(dpar, u):
    return dpar[0] + u * (dpar[1] + u * (dpar[2] + u * dpar[3]))


@nb.njit(cache=True)
def _exact_u(z, v, fd, dpar, imax):
    """Effective current u in [0, imax] with alpha(u) z + c0(u) v closest to fd (smallest root first)."""
    aa, ab, ac, ad, c0a, c0b = dpar[0], dpar[1], dpar[2], dpar[3], dpar[4], dpar[5]
    c3, c2, c1, c0 = ad * z, ac * z, ab * z + c0b * v, aa * z + c0a * v - fd
    cand = np.empty(4)
    nc = 0
    cand[nc] = 0.0
    nc += 1
    # critical points of G(u) = c3 u^3 + c2 u^2 + c1 u + c0
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
    if abs(qa) > 1e-300:
        disc = qb * qb - 4.0 * qa * qc
        if disc > 0.0:
            sq = math.sqrt(disc)
            r1 = (-qb - sq) / (2.0 * qa)
            r2 = (-qb + sq) / (2.0 * qa)
            if r1 > r2:
                r1, r2 = r2, r1
            if 0.0 < r1 < imax:
                cand[nc] = r1
                nc += 1
            if 0.0 < r2 < imax:
                cand[nc] = r2
                nc += 1
    elif abs(qb) > 1e-300:
        r1 = -qc / qb
        if 0.0 < r1 < imax:
            cand[nc] = r1
            nc += 1
    cand[nc] = imax
    nc += 1
    best = 0.0
    bestg = math.inf
    for j in range(nc):
        u = cand[j]
        g = ((c3 * u + c2) * u + c1) * u + c0
        if abs(g) < bestg:
            bestg = abs(g)
            best = u
    for j in range(nc - 1):
        a = cand[j]
        b = cand[j + 1]
        ga = ((c3 * a + c2) * a + c1) * a + c0
        gb = ((c3 * b + c2) * b + c1) * b + c0
        if ga == 0.0:
            return a
        if ga * gb < 0.0:
            for _ in range(60):
                m = 0.5 * (a + b)
                gm = ((c3 * m + c2) * m + c1) * m + c0
                if ga * gm <= 0.0:
                    b = m
                else:
                    a = m
                    ga = gm
            return 0.5 * (a + b)
    return best


@nb.njit(cache=True)
def _control(k, dt, n, st, cs, hist, p, kg, w, dpar, inv, ref, ba, bb):
    """Controller at sample k: measure, update the amplitude estimate, compute f_des and the command."""
    H = hist.shape[1]
    slot = k % H
    xd = 0.0
    vd = 0.0
    for j in range(n):
        xd += w[j] * st[j]
        vd += w[j] * st[n + j]
    real = int(p[P_REAL])
    law = int(p[P_LAW])
    z = st[2 * n]
    u = st[2 * n + 1]
    if real >= REAL_MR_CONST:
        fm = _alpha(dpar, u) * z + (dpar[4] + dpar[5] * u) * vd
    elif real == REAL_FORCE_ZOH:
        fm = cs[CS_FZ]
    else:
        fm = p[P_C] * vd
    hist[CH_X, slot] = xd
    hist[CH_V, slot] = vd
    hist[CH_FMEAS, slot] = fm
    # amplitude estimate: CS_AX1 = peak |x| of the current half-cycle (since the last zero crossing of x),
    # CS_PEAK = peak of the previous half-cycle, CS_AX2 = sign of x at the last sample
    ax = abs(xd)
    sx = 1.0 if xd > 0.0 else (-1.0 if xd < 0.0 else 0.0)
    if sx != 0.0 and sx != cs[CS_AX2]:
        if cs[CS_AX2] != 0.0:
            cs[CS_PEAK] = cs[CS_AX1]
        cs[CS_AX1] = 0.0
        cs[CS_AX2] = sx
    if ax > cs[CS_AX1]:
        cs[CS_AX1] = ax
    # ---- desired force
    fd = 0.0
    if law == 1:  # viscous
        fd = p[P_C] * vd
    elif law == 2:  # F+NS
        if p[P_AMP] == 0.0:
            ahat = cs[CS_PEAK] if cs[CS_PEAK] > cs[CS_AX1] else cs[CS_AX1]
        else:
            om = p[P_OMEGA]
            ahat = math.sqrt(xd * xd + (vd / om) * (vd / om))
        sg = 1.0 if vd > 0.0 else (-1.0 if vd < 0.0 else 0.0)
        fd = 0.5 * p[P_G] * (ahat * sg - xd)
    elif law == 3:  # reference network
        y = _mlp_eval(ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6], ref[7], ref[8], hist, k, ba, bb)
        hist[CH_SELF_REF, slot] = y
        fd = p[P_G] * y
    elif law == 4:  # LQR
        for j in range(2 * n):
            fd -= kg[j] * st[j]
    hist[CH_F, slot] = fd
    # ---- realisation
    imax = p[P_IMAX]
    if real == REAL_FORCE_ZOH:
        cs[CS_FZ] = fd
    elif real == REAL_MR_CONST:
        cs[CS_I] = p[P_I]
    elif real == REAL_MR_NN:
        y = _mlp_eval(inv[0], inv[1], inv[2], inv[3], inv[4], inv[5], inv[6], inv[7], inv[8], hist, k, ba, bb)
        if y < 0.0:
            y = 0.0
        if y > imax:
            y = imax
        if fd * vd < 0.0:
            y = 0.0
        cs[CS_I] = y
        hist[CH_SELF_INV, slot] = y
    elif real == REAL_MR_EXACT:
        if fd * vd < 0.0:
            ut = 0.0
        else:
            ut = _exact_u(z, vd, fd, dpar, imax)
        if p[P_LAGC] != 0.0 and dpar[6] < np.inf:
            e = math.exp(-dpar[6] * dt)
            ut = (ut - u * e) / (1.0 - e)
        if ut < 0.0:
            ut = 0.0
        if ut > imax:
            ut = imax
        cs[CS_I] = ut
    elif real == REAL_MR_CLIPPED:
        cs[CS_I] = imax if (fd - fm) * fm > 0.0 else 0.0
    cs[CS_FDES] = fd
    if real == REAL_FORCE_ZOH:
        fm = fd
    cs[CS_FMEAS] = fm
    return xd, vd


@nb.njit(cache=True, inline="always")
def _ag(kind, exc, table, k, dt, tau):
    """Ground acceleration at t_k + tau (harmonic exactly, sampled records linearly)."""
    if kind == 0:
        return exc[1] * math.sin(exc[2] * (k * dt + tau) + exc[3])
    row = int(exc[1])
    N = table.shape[1]
    if k + 1 < N:
        return table[row, k] + (table[row, k + 1] - table[row, k]) * (tau / dt)
    if k < N:
        return table[row, k]
    return 0.0


@nb.njit(cache=True, inline="always")
def _deriv(n, y, mode, c, fz, u, ag, Bf, Bg, w, dpar, rp, ci, cv, out):
    vd = 0.0
    for j in range(n):
        vd += w[j] * y[n + j]
    if mode == REAL_FORCE_CONT:
        f = c * vd
        out[2 * n] = 0.0
    elif mode == REAL_FORCE_ZOH:
        f = fz
        out[2 * n] = 0.0
    else:
        z = y[2 * n]
        f = _alpha(dpar, u) * z + (dpar[4] + dpar[5] * u) * vd
        out[2 * n] = _zdot(z, vd, dpar[7], dpar[8], dpar[9], dpar[10])
    for i in range(n):
        out[i] = y[n + i]
        r = n + i
        acc = Bf[r] * f + Bg[r] * ag
        for q in range(rp[i], rp[i + 1]):
            acc += cv[q] * y[ci[q]]
        out[r] = acc


@nb.njit(cache=True)
def _integrate(k, dt, n_sub, n, st, cs, p, Bf, Bg, w, dpar, rp, ci, cv, kind, exc, table, work):
    """Advance the frame and z over [t_k, t_k + dt] by RK4 with n_sub substeps; u exactly."""
    mode = int(p[P_REAL])
    if mode > REAL_FORCE_ZOH:
        mode = REAL_MR_CONST
    c = p[P_C]
    fz = cs[CS_FZ]
    i_cmd = cs[CS_I]
    u0 = st[2 * n + 1]
    eta = dpar[6]
    filt = eta < np.inf
    h = dt / n_sub
    m = 2 * n + 1
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    du = u0 - i_cmd if filt else 0.0
    eh = math.exp(-eta * 0.5 * h) if filt else 0.0
    harmonic = kind == 0
    if harmonic:
        # rotate (sin, cos) of the excitation phase by half substeps instead of calling sin per stage
        amp = exc[1]
        th = exc[2] * k * dt + exc[3]
        sn = math.sin(th)
        cn = math.cos(th)
        dth = exc[2] * 0.5 * h
        cd = math.cos(dth)
        sd = math.sin(dth)
    ea = 1.0
    for s in range(n_sub):
        em = ea * eh
        eb = em * eh
        ua = i_cmd + du * ea
        um = i_cmd + du * em
        ub = i_cmd + du * eb
        ta = s * h
        if harmonic:
            ga = amp * sn
            sn1 = sn * cd + cn * sd
            cn1 = cn * cd - sn * sd
            gm = amp * sn1
            sn = sn1 * cd + cn1 * sd
            cn = cn1 * cd - sn1 * sd
            gb = amp * sn
        else:
            ga = _ag(kind, exc, table, k, dt, ta)
            gm = _ag(kind, exc, table, k, dt, ta + 0.5 * h)
            gb = _ag(kind, exc, table, k, dt, ta + h)
        _deriv(n, st, mode, c, fz, ua, ga, Bf, Bg, w, dpar, rp, ci, cv, k1)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k1[j]
        _deriv(n, tmp, mode, c, fz, um, gm, Bf, Bg, w, dpar, rp, ci, cv, k2)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k2[j]
        _deriv(n, tmp, mode, c, fz, um, gm, Bf, Bg, w, dpar, rp, ci, cv, k3)
        for j in range(m):
            tmp[j] = st[j] + h * k3[j]
        _deriv(n, tmp, mode, c, fz, ub, gb, Bf, Bg, w, dpar, rp, ci, cv, k4)
        for j in range(m):
            st[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        ea = eb
    st[2 * n + 1] = i_cmd + du * math.exp(-eta * dt) if filt else i_cmd


@nb.njit(cache=True)
def _scenario(n_steps, dt, n_sub, n, p, kg, s0, A, Bf, Bg, w, dpar, rp, ci, cv, inv, ref, H, wmax, kind, exc, table,
              win, peaks, sq, mx, stats, rec, dec, do_rec):
    st = np.zeros(2 * n + 2)
    for j in range(2 * n):
        st[j] = s0[j]
    cs = np.zeros(CS_LEN)
    hist = np.zeros((N_CHANNELS, H))
    work = np.zeros((5, 2 * n + 1))
    ba = np.zeros(wmax)
    bb = np.zeros(wmax)
    t0, t1, T = win[0], win[1], win[2]
    ncyc = peaks.shape[1]
    real = int(p[P_REAL])
    imax = p[P_IMAX]
    is_mr = real >= REAL_MR_CONST
    for k in range(n_steps + 1):
        xd, vd = _control(k, dt, n, st, cs, hist, p, kg, w, dpar, inv, ref, ba, bb)
        f = cs[CS_FMEAS]
        fd = cs[CS_FDES]
        tk = k * dt
        ag = _ag(kind, exc, table, k, dt, 0.0)
        inwin = tk >= t0 - 1e-9 and tk < t1 - 1e-9
        rk = -1
        if do_rec and k % dec == 0:
            rk = k // dec
            if rk >= rec.shape[1]:
                rk = -1
        if inwin or rk >= 0:
            if inwin and T > 0.0:
                cyc = int((tk - t0 + 1e-9) / T)
            else:
                cyc = -1
            for j in range(2 * n):
                if j < n:
                    y = st[j]
                else:
                    i = j  # acceleration row n + (j - n)
                    acc = Bf[i] * f + (Bg[i] + 1.0) * ag
                    for l in range(2 * n):
                        acc += A[i, l] * st[l]
                    y = acc
                if inwin:
                    sq[j] += y * y
                    ay = abs(y)
                    if ay > mx[j]:
                        mx[j] = ay
                    if 0 <= cyc < ncyc and ay > peaks[j, cyc]:
                        peaks[j, cyc] = ay
                if rk >= 0:
                    rec[j, rk] = y
            u = st[2 * n + 1]
            i_cmd = cs[CS_I] if is_mr else 0.0
            if inwin:
                stats[S_N] += 1.0
                stats[S_F2] += f * f
                if abs(f) > stats[S_FMAX]:
                    stats[S_FMAX] = abs(f)
                stats[S_FD2] += fd * fd
                stats[S_ERR2] += (f - fd) * (f - fd)
                stats[S_ENERGY] += f * vd * dt
                if abs(xd) > stats[S_XDMAX]:
                    stats[S_XDMAX] = abs(xd)
                if abs(vd) > stats[S_VDMAX]:
                    stats[S_VDMAX] = abs(vd)
                if f * vd < 0.0:
                    stats[S_NFNEG] += 1.0
                if fd * vd < 0.0:
                    stats[S_NNONDISS] += 1.0
                if is_mr:
                    stats[S_I] += i_cmd
                    stats[S_I2] += i_cmd * i_cmd
                    stats[S_U] += u
                    if i_cmd > stats[S_IMAX]:
                        stats[S_IMAX] = i_cmd
                    if i_cmd >= imax * (1.0 - 1e-9):
                        stats[S_NSAT] += 1.0
                    if i_cmd <= 1e-12:
                        stats[S_NZERO] += 1.0
                    stats[S_LAG2] += (i_cmd - u) * (i_cmd - u)
                    f0 = dpar[0] * st[2 * n] + dpar[4] * vd
                    if fd * vd >= 0.0 and abs(fd) < abs(f0):
                        stats[S_NFLOOR] += 1.0
            if rk >= 0:
                m = 2 * n
                rec[m + R_XD, rk] = xd
                rec[m + R_VD, rk] = vd
                rec[m + R_F, rk] = f
                rec[m + R_FDES, rk] = fd
                rec[m + R_I, rk] = i_cmd
                rec[m + R_U, rk] = u if is_mr else 0.0
                rec[m + R_Z, rk] = st[2 * n]
                rec[m + R_AG, rk] = ag
        if k == n_steps:
            break
        _integrate(k, dt, n_sub, n, st, cs, p, Bf, Bg, w, dpar, rp, ci, cv, kind, exc, table, work)


@nb.njit(cache=True, parallel=True)
def _batch(n_steps, dt, n_sub, n, P, KG, S0, A, Bf, Bg, w, dpar, rp, ci, cv, inv, ref, H, wmax, EXC, table, WIN,
           peaks, sq, mx, stats, rec, rec_idx, dec):
    B = P.shape[0]
    for b in nb.prange(B):
        ri = rec_idx[b]
        do_rec = ri >= 0
        r = rec[ri] if do_rec else rec[0]
        _scenario(n_steps[b], dt, n_sub, n, P[b], KG[b], S0[b], A, Bf, Bg, w, dpar, rp, ci, cv, inv, ref, H, wmax,
                  int(EXC[b, 0]), EXC[b], table, WIN[b], peaks[b], sq[b], mx[b], stats[b], r, dec, do_rec)


# ====================================================================== python API
@dataclass(frozen=True, eq=False)
class Scenario:
    """One controller under one excitation, with its measurement window.

    Parameters
    ----------
    controller : Controller
    excitation : Harmonic or SampledExcitation
    duration : float
        Simulated time [s] (from rest).
    window : (float, float)
        Measurement window ``[t0, t1)`` [s].
    period : float
        Cycle length for the per-cycle peaks [s]; 0 for none (random excitation).
    record : bool
        Return the full time history.
    label : str
        Free label (e.g. the sweep point).
    initial : array_like, shape (2n,), optional
        Initial relative floor displacements and velocities ``[x, xdot]`` [m, m/s]; default rest. The damper
        starts with ``z = 0`` and ``u`` equal to the first commanded current's filter state 0.
    """

    controller: Controller
    excitation: Excitation
    duration: float
    window: tuple[float, float]
    period: float = 0.0
    record: bool = False
    label: str = ""
    initial: np.ndarray | None = None


def harmonic_scenario(controller: Controller, excitation: Harmonic, *, n_transient: int = 40,
                      n_measure: int = 20, record: bool = False, label: str = "") -> Scenario:
    """Steady-state harmonic scenario: ``n_transient`` cycles from rest, then ``n_measure`` measured cycles.

    Parameters
    ----------
    controller : Controller
    excitation : Harmonic
    n_transient : int
        Cycles discarded as the transient (REFERENCE.md asks for at least 20).
    n_measure : int
        Measured cycles.
    record : bool
    label : str
    """
    if not isinstance(excitation, Harmonic):
        raise DataError(f"harmonic_scenario needs a Harmonic excitation, got {type(excitation).__name__}")
    if n_transient < 0 or n_measure < 1:
        raise DataError(f"n_transient = {n_transient}, n_measure = {n_measure}: need >= 0 and >= 1 cycles")
    T = excitation.period
    t1 = (n_transient + n_measure) * T
    return Scenario(controller, excitation, t1, (n_transient * T, t1), T, record, label or excitation.name)


def random_scenario(controller: Controller, excitation: SampledExcitation, *, t_transient: float = 5.0,
                    record: bool = False, label: str = "") -> Scenario:
    """Scenario over a whole sampled record, measured after ``t_transient`` [s]."""
    if not isinstance(excitation, SampledExcitation):
        raise DataError(f"random_scenario needs a SampledExcitation, got {type(excitation).__name__}")
    if not 0 <= t_transient < excitation.duration:
        raise DataError(f"t_transient = {t_transient} s must lie within the record ({excitation.duration:.1f} s)")
    return Scenario(controller, excitation, excitation.duration, (t_transient, excitation.duration + 1e-9), 0.0,
                    record, label or excitation.name)


@dataclass
class ClosedLoopResponse:
    """Time history of one closed-loop run, sampled at the controller rate (or decimated).

    Attributes
    ----------
    time : ndarray, shape (N,)
        [s].
    x : ndarray, shape (N, n)
        Relative floor displacements [m] (column 0 = floor 1).
    a : ndarray, shape (N, n)
        Absolute floor accelerations [m/s^2].
    damper_x, damper_v : ndarray, shape (N,)
        Damper displacement [m] and velocity [m/s].
    force, force_des : ndarray, shape (N,)
        Realised and desired damper force [N] (damper convention: positive with the damper velocity).
    current, u : ndarray, shape (N,)
        Commanded and effective current [A] (0 for ideal-force controllers).
    z : ndarray, shape (N,)
        Bouc-Wen variable [-].
    ag : ndarray, shape (N,)
        Ground acceleration [m/s^2].
    """

    time: np.ndarray
    x: np.ndarray
    a: np.ndarray
    damper_x: np.ndarray
    damper_v: np.ndarray
    force: np.ndarray
    force_des: np.ndarray
    current: np.ndarray
    u: np.ndarray
    z: np.ndarray
    ag: np.ndarray


@dataclass
class ScenarioResult:
    """Metrics (and optionally the response) of one scenario.

    Attributes
    ----------
    scenario : Scenario
    peaks : ndarray, shape (2n, n_cycles)
        Per-cycle peaks ``max |y|`` over each complete measured cycle: rows ``x_1..x_n`` [m] then
        ``a_1..a_n`` [m/s^2]; empty without a period.
    rms, maxabs : ndarray, shape (2n,)
        RMS and peak ``|y|`` of the same outputs over the window.
    stats : dict
        Damper statistics over the window (see :func:`sysid.control.metrics.damper_stats`).
    response : ClosedLoopResponse or None
    """

    scenario: Scenario
    peaks: np.ndarray
    rms: np.ndarray
    maxabs: np.ndarray
    stats: dict
    response: ClosedLoopResponse | None = None
    n_floors: int = field(default=5)

    def metrics(self) -> dict:
        """Response measures: see :func:`sysid.control.metrics.summarize`."""
        from sysid.control.metrics import summarize

        return summarize(self)


class ClosedLoop:
    """A frame, an MR damper and the controller timing: simulates :class:`Scenario` batches.

    Parameters
    ----------
    frame : ShearFrame, optional
        Default :func:`~sysid.control.structure.reference_frame`.
    damper : ClassicBoucWen, optional
        Default the paper's Table 1 damper.
    dt : float
        Controller interval [s] (default 1 ms).
    n_sub : int
        RK4 substeps per controller interval (default 4: 0.25 ms).
    """

    def __init__(self, frame: ShearFrame | None = None, damper: ClassicBoucWen | None = None, *,
                 dt: float = 1e-3, n_sub: int = 4) -> None:
        self.frame = reference_frame() if frame is None else frame
        self.damper = ClassicBoucWen.table1() if damper is None else damper
        if type(self.damper) is not ClassicBoucWen:
            raise DataError(
                f"the closed loop supports the classic Bouc-Wen damper (got {type(self.damper).__name__}); "
                f"use ClassicBoucWen.table1()"
            )
        if not (dt > 0 and math.isfinite(dt)):
            raise DataError(f"dt = {dt}: the controller interval must be positive [s]")
        if int(n_sub) < 1:
            raise DataError(f"n_sub = {n_sub}: need at least one RK4 substep per interval")
        self.dt = float(dt)
        self.n_sub = int(n_sub)
        ss = self.frame.state_space()
        n = self.frame.n
        if not (np.allclose(ss.A[:n, :n], 0) and np.allclose(ss.A[:n, n:], np.eye(n))):
            raise DataError("the frame's state matrix must have the [0, I] kinematic rows")
        self._A = np.ascontiguousarray(ss.A, dtype=np.float64)
        self._Bf = np.ascontiguousarray(ss.B_f, dtype=np.float64)
        self._Bg = np.ascontiguousarray(ss.B_g, dtype=np.float64)
        self._w = np.ascontiguousarray(ss.w, dtype=np.float64)
        self._dpar = np.ascontiguousarray(self.damper.to_vector(), dtype=np.float64)
        # sparse (CSR) acceleration rows n..2n-1 of A
        rows = self._A[n:]
        nz = [np.flatnonzero(r) for r in rows]
        self._rp = np.concatenate([[0], np.cumsum([z.size for z in nz])]).astype(np.int64)
        self._ci = np.concatenate(nz).astype(np.int64) if nz else np.zeros(0, np.int64)
        self._cv = np.concatenate([r[z] for r, z in zip(rows, nz, strict=True)]).astype(np.float64)
        self.omega1 = float(self.frame.modal().omega0)

    # ------------------------------------------------------------------ running
    def run(self, scenarios: Sequence[Scenario], *, threads: int | None = None,
            record_every: int = 1) -> list[ScenarioResult]:
        """Simulate scenarios in parallel.

        Parameters
        ----------
        scenarios : sequence of Scenario
            Scenarios whose controllers use different networks are run in separate kernel calls.
        threads : int, optional
            numba threads (default: numba's setting).
        record_every : int
            Decimation of recorded responses [samples].

        Returns
        -------
        list of ScenarioResult, in input order.
        """
        scenarios = list(scenarios)
        if not scenarios:
            return []
        # one kernel call per compatible set of networks (controllers without a network join any group)
        groups: list[dict] = []
        for idx, sc in enumerate(scenarios):
            if not isinstance(sc, Scenario):
                raise DataError(f"scenario {idx} is a {type(sc).__name__}; build it with harmonic_scenario()")
            ci, cr = sc.controller.inverse, sc.controller.reference
            for g in groups:
                if (ci is None or g["inv"] is None or g["inv"] is ci) and (cr is None or g["ref"] is None
                                                                              or g["ref"] is cr):
                    g["inv"] = g["inv"] if ci is None else ci
                    g["ref"] = g["ref"] if cr is None else cr
                    g["idx"].append(idx)
                    break
            else:
                groups.append({"inv": ci, "ref": cr, "idx": [idx]})
        out: list[ScenarioResult | None] = [None] * len(scenarios)
        old = nb.get_num_threads()
        old_chunk = nb.get_parallel_chunksize()
        try:
            if threads is not None:
                nb.set_num_threads(max(1, min(int(threads), nb.config.NUMBA_NUM_THREADS)))
            nb.set_parallel_chunksize(1)  # scenarios differ in cost: hand them out one at a time
            for g in groups:
                res = self._run_group([scenarios[i] for i in g["idx"]], record_every, g["inv"], g["ref"])
                for i, r in zip(g["idx"], res, strict=True):
                    out[i] = r
        finally:
            nb.set_num_threads(old)
            nb.set_parallel_chunksize(old_chunk)
        return out  # type: ignore[return-value]

    def simulate(self, controller: Controller, excitation: Excitation, *, duration: float | None = None,
                 n_transient: int = 40, n_measure: int = 20, t_transient: float = 5.0) -> ScenarioResult:
        """Simulate one controller with the response recorded.

        Harmonic excitations run ``n_transient + n_measure`` cycles unless ``duration`` [s] is given (then
        the window is the last ``n_measure`` complete cycles); sampled ones run the whole record.
        """
        if isinstance(excitation, Harmonic):
            if duration is None:
                sc = harmonic_scenario(controller, excitation, n_transient=n_transient, n_measure=n_measure,
                                       record=True)
            else:
                T = excitation.period
                nm = min(n_measure, int(duration / T))
                t1 = int(duration / T) * T
                sc = Scenario(controller, excitation, float(duration), (max(t1 - nm * T, 0.0), t1), T, True)
        else:
            sc = random_scenario(controller, excitation, t_transient=t_transient, record=True)
            if duration is not None:
                sc = Scenario(controller, excitation, float(duration), (t_transient, float(duration)), 0.0, True)
        return self.run([sc])[0]

    # ------------------------------------------------------------------ internals
    def _pack_policy(self, pol: MLPPolicy | None, self_channel: int) -> PackedPolicy:
        return PackedPolicy.empty() if pol is None else pol.pack(self.dt, self_channel)

    def _run_group(self, scs: list[Scenario], record_every: int, inverse: MLPPolicy | None,
                   reference: MLPPolicy | None) -> list[ScenarioResult]:
        n = self.frame.n
        dt = self.dt
        c0 = scs[0].controller
        inv = self._pack_policy(inverse, CH_SELF_INV)
        ref = self._pack_policy(reference, CH_SELF_REF)
        H = max(inv.max_delay, ref.max_delay) + 1
        wmax = int(max(inv.sizes.max(), ref.sizes.max()))
        B = len(scs)
        P = np.empty((B, len(c0.param_row(self.omega1))))
        KG = np.zeros((B, 2 * n))
        S0 = np.zeros((B, 2 * n))
        EXC = np.zeros((B, 4))
        WIN = np.zeros((B, 3))
        n_steps = np.empty(B, dtype=np.int64)
        tables = []
        ncyc = 1
        for b, sc in enumerate(scs):
            ctl = sc.controller
            P[b] = ctl.param_row(self.omega1)
            KG[b] = ctl.state_gain(n)
            if sc.initial is not None:
                s0 = np.asarray(sc.initial, dtype=float).ravel()
                if s0.size != 2 * n or not np.all(np.isfinite(s0)):
                    raise DataError(f"scenario {sc.label!r}: initial state needs {2 * n} finite values [x, xdot]")
                S0[b] = s0
            ex = sc.excitation
            if isinstance(ex, Harmonic):
                EXC[b] = (0.0, ex.amplitude, ex.omega, ex.phase)
            elif isinstance(ex, SampledExcitation):
                if abs(ex.dt - dt) > 1e-9 * dt:
                    raise DataError(
                        f"{ex.name}: sampled at dt = {ex.dt:g} s but the controller interval is {dt:g} s; "
                        f"generate the record at the controller rate"
                    )
                EXC[b] = (1.0, float(len(tables)), 0.0, 0.0)
                tables.append(ex.ag)
            else:
                raise DataError(f"unsupported excitation {type(ex).__name__}; use Harmonic or SampledExcitation")
            if not sc.duration > 0:
                raise DataError(f"scenario {sc.label!r}: duration = {sc.duration}; must be positive")
            n_steps[b] = int(round(sc.duration / dt))
            t0, t1 = sc.window
            WIN[b] = (t0, t1, sc.period)
            if sc.period > 0:
                ncyc = max(ncyc, int(math.ceil((t1 - t0) / sc.period + 1e-9)) + 1)
        if tables:
            L = max(t.size for t in tables)
            table = np.zeros((len(tables), L))
            for r, t in enumerate(tables):
                table[r, : t.size] = t
        else:
            table = np.zeros((1, 2))
        rec_idx = -np.ones(B, dtype=np.int64)
        rec_sc = [b for b, sc in enumerate(scs) if sc.record]
        dec = max(1, int(record_every))
        nrec = max((int(n_steps[b]) // dec + 1 for b in rec_sc), default=1)
        for r, b in enumerate(rec_sc):
            rec_idx[b] = r
        rec = np.zeros((max(len(rec_sc), 1), 2 * n + N_REC_EXTRA, nrec))
        peaks = np.zeros((B, 2 * n, ncyc))
        sq = np.zeros((B, 2 * n))
        mx = np.zeros((B, 2 * n))
        stats = np.zeros((B, N_STATS))
        _batch(n_steps, dt, self.n_sub, n, P, KG, S0, self._A, self._Bf, self._Bg, self._w, self._dpar,
               self._rp, self._ci, self._cv,
               inv.astuple(), ref.astuple(), H, wmax, EXC, table, WIN, peaks, sq, mx, stats, rec, rec_idx, dec)
        results = []
        for b, sc in enumerate(scs):
            st = stats[b]
            cnt = max(st[S_N], 1.0)
            if sc.period > 0:
                t0, t1 = sc.window
                nfull = int(math.floor((t1 - t0) / sc.period + 1e-6))
                pk = peaks[b, :, :nfull].copy()
            else:
                pk = np.zeros((2 * n, 0))
            resp = None
            if rec_idx[b] >= 0:
                r = rec[rec_idx[b]]
                N = int(n_steps[b]) // dec + 1
                r = r[:, :N]
                m = 2 * n
                resp = ClosedLoopResponse(
                    time=np.arange(N) * dt * dec, x=r[:n].T.copy(), a=r[n:m].T.copy(),
                    damper_x=r[m + R_XD].copy(), damper_v=r[m + R_VD].copy(), force=r[m + R_F].copy(),
                    force_des=r[m + R_FDES].copy(), current=r[m + R_I].copy(), u=r[m + R_U].copy(),
                    z=r[m + R_Z].copy(), ag=r[m + R_AG].copy(),
                )
            results.append(ScenarioResult(
                scenario=sc, peaks=pk, rms=np.sqrt(sq[b] / cnt), maxabs=mx[b].copy(),
                stats=_stats_dict(st, sc.controller, dt), response=resp, n_floors=n,
            ))
        return results


def _stats_dict(st: np.ndarray, ctl: Controller, dt: float) -> dict:
    cnt = max(st[S_N], 1.0)
    fd_rms = math.sqrt(st[S_FD2] / cnt)
    d = {
        "samples": int(st[S_N]),
        "force_rms": math.sqrt(st[S_F2] / cnt),
        "force_max": float(st[S_FMAX]),
        "force_des_rms": fd_rms,
        "tracking_error_rms": math.sqrt(st[S_ERR2] / cnt),
        "tracking_error_rel": math.sqrt(st[S_ERR2] / st[S_FD2]) if st[S_FD2] > 0 else None,
        "energy_dissipated": float(st[S_ENERGY]),
        "power_mean": float(st[S_ENERGY]) / (cnt * dt),
        "stroke_max": float(st[S_XDMAX]),
        "velocity_max": float(st[S_VDMAX]),
        "frac_force_nondissipative": st[S_NFNEG] / cnt,
        "frac_fdes_nondissipative": st[S_NNONDISS] / cnt,
    }
    if ctl.uses_damper:
        d.update({
            "current_mean": st[S_I] / cnt,
            "current_rms": math.sqrt(st[S_I2] / cnt),
            "current_max": float(st[S_IMAX]),
            "u_mean": st[S_U] / cnt,
            "frac_saturated": st[S_NSAT] / cnt,
            "frac_zero_current": st[S_NZERO] / cnt,
            "frac_below_0A_force": st[S_NFLOOR] / cnt,
            "current_lag_rms": math.sqrt(st[S_LAG2] / cnt),
        })
    return d


def default_threads() -> int:
    """numba threads to use: ``SYSID_THREADS`` or all configured."""
    env = os.environ.get("SYSID_THREADS")
    return int(env) if env else nb.config.NUMBA_NUM_THREADS


def simulate_solve_ivp(loop: ClosedLoop, controller: Controller, excitation: Excitation, duration: float, *,
                       rtol: float = 1e-9, atol: float = 1e-12, method: str = "DOP853",
                       initial=None) -> ClosedLoopResponse:
    """The same closed loop with :func:`scipy.integrate.solve_ivp` between the controller samples.

    The controller step is the compiled one of the kernel (same measurements, laws, networks and held
    command); only the integration of the frame, ``z`` and ``u`` (here an ODE) differs: one ``solve_ivp``
    call per controller interval at tight tolerances. Slow (for accuracy checks and as the benchmark peer).

    Parameters
    ----------
    loop : ClosedLoop
    controller : Controller
    excitation : Harmonic or SampledExcitation
    duration : float
        [s].
    rtol, atol : float
        ``solve_ivp`` tolerances.
    method : str
        ``solve_ivp`` method.
    initial : array_like, shape (2n,), optional
        Initial ``[x, xdot]``.

    Returns
    -------
    ClosedLoopResponse
    """
    from scipy.integrate import solve_ivp

    n = loop.frame.n
    dt = loop.dt
    N = int(round(duration / dt))
    inv = loop._pack_policy(controller.inverse, CH_SELF_INV)
    ref = loop._pack_policy(controller.reference, CH_SELF_REF)
    H = max(inv.max_delay, ref.max_delay) + 1
    wmax = int(max(inv.sizes.max(), ref.sizes.max()))
    p = controller.param_row(loop.omega1)
    kg = np.ascontiguousarray(controller.state_gain(n), dtype=float)
    st = np.zeros(2 * n + 2)
    if initial is not None:
        st[: 2 * n] = np.asarray(initial, dtype=float).ravel()
    cs = np.zeros(CS_LEN)
    hist = np.zeros((N_CHANNELS, H))
    ba, bb = np.zeros(wmax), np.zeros(wmax)
    A, Bf, Bg, w, dpar = loop._A, loop._Bf, loop._Bg, loop._w, loop._dpar
    real = int(p[P_REAL])
    is_mr = real >= REAL_MR_CONST
    aa, ab, ac, ad, c0a, c0b, eta, gam, bet, Abw, nexp = dpar
    if isinstance(excitation, Harmonic):
        def ag_of(t, k):
            return excitation.amplitude * math.sin(excitation.omega * t + excitation.phase)
    else:
        ag_tab = excitation.ag

        def ag_of(t, k):
            if k + 1 < ag_tab.size:
                return ag_tab[k] + (ag_tab[k + 1] - ag_tab[k]) * (t / dt - k)
            return ag_tab[k] if k < ag_tab.size else 0.0

    out = np.zeros((N + 1, 2 * n + N_REC_EXTRA))
    invt, reft = inv.astuple(), ref.astuple()
    for k in range(N + 1):
        xd, vd = _control(k, dt, n, st, cs, hist, p, kg, w, dpar, invt, reft, ba, bb)
        f = cs[CS_FMEAS]
        ag = ag_of(k * dt, k)
        s = st[: 2 * n]
        out[k, :n] = s[:n]
        out[k, n : 2 * n] = A[n:] @ s + Bf[n:] * f + (Bg[n:] + 1.0) * ag
        m = 2 * n
        out[k, m + R_XD], out[k, m + R_VD], out[k, m + R_F], out[k, m + R_FDES] = xd, vd, f, cs[CS_FDES]
        out[k, m + R_I] = cs[CS_I] if is_mr else 0.0
        out[k, m + R_U] = st[2 * n + 1] if is_mr else 0.0
        out[k, m + R_Z] = st[2 * n]
        out[k, m + R_AG] = ag
        if k == N:
            break
        i_cmd, fz, c = cs[CS_I], cs[CS_FZ], p[P_C]

        def rhs(t, y, k=k, i_cmd=i_cmd, fz=fz, c=c):
            vdy = w @ y[n : 2 * n]
            z, u = y[2 * n], y[2 * n + 1]
            dy = np.zeros_like(y)
            if real == REAL_FORCE_CONT:
                ff = c * vdy
            elif real == REAL_FORCE_ZOH:
                ff = fz
            else:
                ff = (aa + u * (ab + u * (ac + u * ad))) * z + (c0a + c0b * u) * vdy
                az = abs(z)
                dy[2 * n] = (-gam * abs(vdy) * z * az ** (nexp - 1.0) - bet * vdy * az**nexp + Abw * vdy)
                dy[2 * n + 1] = -eta * (u - i_cmd) if np.isfinite(eta) else 0.0
            dy[: 2 * n] = A @ y[: 2 * n] + Bf * ff + Bg * ag_of(t, k)
            return dy

        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), st.copy(), method=method, rtol=rtol, atol=atol)
        st[:] = sol.y[:, -1]
        if not np.isfinite(eta) and is_mr:
            st[2 * n + 1] = cs[CS_I]
    m = 2 * n
    return ClosedLoopResponse(
        time=np.arange(N + 1) * dt, x=out[:, :n].copy(), a=out[:, n:m].copy(), damper_x=out[:, m + R_XD].copy(),
        damper_v=out[:, m + R_VD].copy(), force=out[:, m + R_F].copy(), force_des=out[:, m + R_FDES].copy(),
        current=out[:, m + R_I].copy(), u=out[:, m + R_U].copy(), z=out[:, m + R_Z].copy(),
        ag=out[:, m + R_AG].copy(),
    )

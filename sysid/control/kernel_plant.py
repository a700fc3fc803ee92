"""The plant equations of the compiled closed-loop kernel: the damper models, their exact inverse, the
ground excitation and the RK4 integration of the frame between two controller samples.

Layouts and codes: :mod:`sysid.control.kernel_layout`; the controller step and the scenario loop:
:mod:`sysid.control.kernel`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sysid.control.kernel_layout import (
    BW_A,
    BW_AA,
    BW_AB,
    BW_AC,
    BW_AD,
    BW_BETA,
    BW_C0A,
    BW_C0B,
    BW_ETA,
    BW_GAMMA,
    BW_N,
    CS_FZ,
    CS_I,
    DM_SPENCER,
    EXC_HARMONIC,
    P_C,
    P_REAL,
    REAL_FORCE_CONT,
    REAL_FORCE_ZOH,
    REAL_MR_CONST,
    SP_A,
    SP_AA,
    SP_AB,
    SP_AC,
    SP_C0A,
    SP_C0B,
    SP_C1A,
    SP_C1B,
    SP_ETA,
    SP_K0,
    SP_K1,
    SP_N,
    SP_X0,
    SX_D,
    SX_U,
    SX_Y,
    SX_Z,
    X_AMP,
    X_OMEGA,
    X_PHASE,
    X_ROW,
)
from sysid.models.bouc_wen import MAX_SUB, spencer_coefficients, spencer_force, spencer_rates, zdot

__all__ = ["damper_eta", "damper_force", "exact_inverse_current"]


# ====================================================================== damper
@nb.njit(cache=True, inline="always")
def _alpha(dpar, u):
    return dpar[BW_AA] + u * (dpar[BW_AB] + u * (dpar[BW_AC] + u * dpar[BW_AD]))


@nb.njit(cache=True, inline="always")
def _mr_force(dpar, z, v, u):
    """Classic Bouc-Wen force ``alpha(u) z + c0(u) v`` [N]."""
    return _alpha(dpar, u) * z + (dpar[BW_C0A] + dpar[BW_C0B] * u) * v


@nb.njit(cache=True, inline="always")
def damper_force(dkind, dpar, z, y, x, v, u):
    """Damper force [N] of either model at state ``(z, y)``, displacement ``x``, velocity ``v``, current ``u``."""
    if dkind == DM_SPENCER:
        return spencer_force(dpar, y, z, x, v, u)
    return _mr_force(dpar, z, v, u)


@nb.njit(cache=True, inline="always")
def damper_eta(dkind, dpar):
    """Current-filter rate eta [1/s] (inf: no filter)."""
    if dkind == DM_SPENCER:
        return dpar[SP_ETA]
    return dpar[BW_ETA]


@nb.njit(cache=True, inline="always")
def _zsat_pow(z, A, gb, n):
    """``max(|z|, z_sat)^(n-1)``: the bound of ``|z|^(n-1)`` over the interval (z never passes z_sat once there)."""
    if n == 1.0:
        return 1.0
    zs = (A / gb) ** (1.0 / n) if gb > 0.0 else 0.0
    az = abs(z)
    return (az if az > zs else zs) ** (n - 1.0)


@nb.njit(cache=True)
def _damper_rate(dkind, dpar, z, y, x, v, u, kd):
    """Stiffest rate [1/s] of the damper at the state, for the substep choice.

    ``(gamma + beta) n max(|z|, z_s)^(n-1) |v_rel|`` of the hysteresis, for the Spencer model plus
    ``(A |alpha| + k0) / (c0 + c1)`` of the internal displacement (as in the damper simulator), plus the
    damper's viscous coefficient on the frame times ``kd = w^T M^-1 w`` [1/kg].
    """
    if dkind == DM_SPENCER:
        alpha, c0, c1, gam, bet = spencer_coefficients(dpar, u)
        A, n = dpar[SP_A], dpar[SP_N]
        yd = (alpha * z + dpar[SP_K0] * (x - y) + c0 * v) / (c0 + c1)
        lam = (gam + bet) * n * _zsat_pow(z, A, gam + bet, n) * (abs(v) + abs(yd))
        lam += (A * abs(alpha) + dpar[SP_K0]) / (c0 + c1)
        return lam + c0 * c1 / (c0 + c1) * kd
    gb = dpar[BW_GAMMA] + dpar[BW_BETA]
    n = dpar[BW_N]
    lam = gb * n * _zsat_pow(z, dpar[BW_A], gb, n) * abs(v)
    return lam + (dpar[BW_C0A] + dpar[BW_C0B] * u) * kd


@nb.njit(cache=True)
def _cubic_inverse(c3, c2, c1, c0, d0, d1, lo, hi):
    """u in [lo, hi] with ``G(u) = c3 u^3 + c2 u^2 + c1 u + c0 = 0`` (smallest root first).

    The roots are bracketed between the ends and the critical points of ``G`` and refined by bisection (60
    halvings); when none exists the candidate (an end or a critical point) of least ``|G(u)| / (d0 + d1 u)``
    (the force error when ``G`` is the force equation times the positive ``d0 + d1 u``) is returned.
    """
    cand = np.empty(4)
    nc = 0
    cand[nc] = lo
    nc += 1
    # critical points of G
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
    if abs(qa) > 1e-300:
        disc = qb * qb - 4.0 * qa * qc
        if disc > 0.0:
            sq = math.sqrt(disc)
            r1 = (-qb - sq) / (2.0 * qa)
            r2 = (-qb + sq) / (2.0 * qa)
            if r1 > r2:
                r1, r2 = r2, r1
            if lo < r1 < hi:
                cand[nc] = r1
                nc += 1
            if lo < r2 < hi:
                cand[nc] = r2
                nc += 1
    elif abs(qb) > 1e-300:
        r1 = -qc / qb
        if lo < r1 < hi:
            cand[nc] = r1
            nc += 1
    cand[nc] = hi
    nc += 1
    best = lo
    bestg = math.inf
    for j in range(nc):
        u = cand[j]
        g = abs(((c3 * u + c2) * u + c1) * u + c0) / (d0 + d1 * u)
        if g < bestg:
            bestg = g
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
def exact_inverse_current(dkind, dpar, z, y, x, v, fd, lo, hi):
    """Effective current u in [lo, hi] whose force at the damper's true state is closest to ``fd`` [N].

    Classic model: ``alpha(u) z + c0(u) v = fd`` is a cubic in ``u``. Spencer model: the force
    ``c1(u) (alpha(u) z + k0 (x - y) + c0(u) v) / (c0(u) + c1(u)) + k1 (x - x0)`` with the true ``y`` and ``z``
    (the hysteresis state does not depend on ``u`` at this instant, so gamma(u), beta(u) do not enter) is
    ``fd`` where the cubic ``c1(u) (alpha(u) z + k0 (x - y) + c0(u) v) - (fd - k1 (x - x0)) (c0(u) + c1(u))``
    vanishes (``c0 + c1 > 0``). Both are solved by :func:`_cubic_inverse`: the smallest root in the range, else
    the candidate of least force error.
    """
    if dkind == DM_SPENCER:
        aa, ab, ac = dpar[SP_AA], dpar[SP_AB], dpar[SP_AC]
        c0a, c0b, c1a, c1b = dpar[SP_C0A], dpar[SP_C0B], dpar[SP_C1A], dpar[SP_C1B]
        q0 = aa * z + dpar[SP_K0] * (x - y) + c0a * v
        q1 = ab * z + c0b * v
        q2 = ac * z
        F = fd - dpar[SP_K1] * (x - dpar[SP_X0])
        return _cubic_inverse(c1b * q2, c1a * q2 + c1b * q1, c1a * q1 + c1b * q0 - F * (c0b + c1b),
                              c1a * q0 - F * (c0a + c1a), c0a + c1a, c0b + c1b, lo, hi)
    aa, ab, ac, ad = dpar[BW_AA], dpar[BW_AB], dpar[BW_AC], dpar[BW_AD]
    c0a, c0b = dpar[BW_C0A], dpar[BW_C0B]
    return _cubic_inverse(ad * z, ac * z, ab * z + c0b * v, aa * z + c0a * v - fd, 1.0, 0.0, lo, hi)



# ====================================================================== plant
@nb.njit(cache=True, inline="always")
def _ag(kind, exc, table, k, dt, tau):
    """Ground acceleration at t_k + tau (harmonic exactly, sampled records linearly)."""
    if kind == EXC_HARMONIC:
        return exc[X_AMP] * math.sin(exc[X_OMEGA] * (k * dt + tau) + exc[X_PHASE])
    row = int(exc[X_ROW])
    N = table.shape[1]
    if k + 1 < N:
        return table[row, k] + (table[row, k + 1] - table[row, k]) * (tau / dt)
    if k < N:
        return table[row, k]
    return 0.0


@nb.njit(cache=True, inline="always")
def _deriv(n, y, mode, c, fz, u, ag, Bf, Bg, w, dkind, dpar, rp, ci, cv, out):
    vd = 0.0
    for j in range(n):
        vd += w[j] * y[n + j]
    iz = 2 * n + SX_Z
    if mode == REAL_FORCE_CONT:
        f = c * vd
        out[iz] = 0.0
    elif mode == REAL_FORCE_ZOH:
        f = fz
        out[iz] = 0.0
    elif dkind == DM_SPENCER:
        xd = 0.0
        for j in range(n):
            xd += w[j] * y[j]
        iy = 2 * n + SX_Y
        yd, zd = spencer_rates(dpar, y[iy], y[iz], xd, vd, u)
        f = spencer_force(dpar, y[iy], y[iz], xd, vd, u)
        out[iz] = zd
        out[iy] = yd
    else:
        z = y[iz]
        f = _mr_force(dpar, z, vd, u)
        out[iz] = zdot(z, vd, dpar[BW_GAMMA], dpar[BW_BETA], dpar[BW_A], dpar[BW_N])
    for i in range(n):
        out[i] = y[n + i]
        r = n + i
        acc = Bf[r] * f + Bg[r] * ag
        for q in range(rp[i], rp[i + 1]):
            acc += cv[q] * y[ci[q]]
        out[r] = acc


@nb.njit(cache=True, inline="always")
def _u_driver(t, i_cmd, u0, d0, eta, wd, filt):
    """Effective current ``t`` [s] into an interval: the held command ``i_cmd`` through the driver lag (rate
    ``wd``, output ``d0`` at the start) and the damper's filter (rate ``eta``, ``u0`` at the start; ``filt``
    False: no filter, ``u`` is the driver output), both first-order lags solved exactly."""
    ed = math.exp(-wd * t)
    if not filt:
        return i_cmd + (d0 - i_cmd) * ed
    ee = math.exp(-eta * t)
    if abs(eta - wd) > 1e-6 * (eta + wd):
        bc = eta * (d0 - i_cmd) / (eta - wd)
        return i_cmd + (u0 - i_cmd - bc) * ee + bc * ed
    return i_cmd + (u0 - i_cmd) * ee + eta * (d0 - i_cmd) * t * ee


@nb.njit(cache=True)
def _integrate(k, dt, n_sub, rk_h, kd, n, st, cs, p, Bf, Bg, w, dkind, dpar, rp, ci, cv, kind, exc, table, work, wd):
    """Advance the frame, z (and y) over [t_k, t_k + dt] by RK4 with adaptive substeps (module docstring); u
    (and the driver output) exactly. ``dpar`` is the plant's damper vector, ``wd`` the driver rate (inf: ideal)."""
    mode = int(p[P_REAL])
    if mode > REAL_FORCE_ZOH:
        mode = REAL_MR_CONST
    c = p[P_C]
    fz = cs[CS_FZ]
    i_cmd = cs[CS_I]
    iu = 2 * n + SX_U
    idv = 2 * n + SX_D
    u0 = st[iu]
    d0 = st[idv]
    eta = damper_eta(dkind, dpar)
    filt = eta < np.inf
    drv = wd < np.inf and mode == REAL_MR_CONST
    m_sub = n_sub
    if mode == REAL_MR_CONST:
        xd = 0.0
        vd = 0.0
        for j in range(n):
            xd += w[j] * st[j]
            vd += w[j] * st[n + j]
        z, yi = st[2 * n + SX_Z], st[2 * n + SX_Y]
        lam = _damper_rate(dkind, dpar, z, yi, xd, vd, u0, kd)
        lam_i = _damper_rate(dkind, dpar, z, yi, xd, vd, i_cmd, kd)
        if lam_i > lam:
            lam = lam_i
        if drv:
            lam_d = _damper_rate(dkind, dpar, z, yi, xd, vd, d0, kd)
            if lam_d > lam:
                lam = lam_d
        need = int(math.ceil(lam * dt / rk_h))
        if need > MAX_SUB:
            need = MAX_SUB
        if need > m_sub:
            m_sub = need
    h = dt / m_sub
    # RK4 states: the frame and z, and y for the Spencer model (u is advanced exactly)
    m = 2 * n + (2 if dkind == DM_SPENCER else 1)
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    du = u0 - i_cmd if filt else 0.0
    eh = math.exp(-eta * 0.5 * h) if filt else 0.0
    if drv:
        # u(t) = i + ca e^{-eta t} + cdr e^{-wd t} (+ ct t e^{-eta t} when eta = wd), as _u_driver
        ehd = math.exp(-wd * 0.5 * h)
        ead = 1.0
        ct = 0.0
        if not filt:
            ca, cdr = 0.0, d0 - i_cmd
        elif abs(eta - wd) > 1e-6 * (eta + wd):
            cdr = eta * (d0 - i_cmd) / (eta - wd)
            ca = u0 - i_cmd - cdr
        else:
            ca, cdr, ct = u0 - i_cmd, 0.0, eta * (d0 - i_cmd)
    harmonic = kind == EXC_HARMONIC
    if harmonic:
        # rotate (sin, cos) of the excitation phase by half substeps instead of calling sin per stage
        amp = exc[X_AMP]
        th = exc[X_OMEGA] * k * dt + exc[X_PHASE]
        sn = math.sin(th)
        cn = math.cos(th)
        dth = exc[X_OMEGA] * 0.5 * h
        cd = math.cos(dth)
        sd = math.sin(dth)
    ea = 1.0
    for s in range(m_sub):
        em = ea * eh
        eb = em * eh
        if drv:
            emd = ead * ehd
            ebd = emd * ehd
            ta_ = s * h
            ua = i_cmd + (ca + ct * ta_) * ea + cdr * ead
            um = i_cmd + (ca + ct * (ta_ + 0.5 * h)) * em + cdr * emd
            ub = i_cmd + (ca + ct * (ta_ + h)) * eb + cdr * ebd
            ead = ebd
        else:
            ua = i_cmd + du * ea
            um = i_cmd + du * em
            ub = i_cmd + du * eb
        ea = eb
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
        _deriv(n, st, mode, c, fz, ua, ga, Bf, Bg, w, dkind, dpar, rp, ci, cv, k1)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k1[j]
        _deriv(n, tmp, mode, c, fz, um, gm, Bf, Bg, w, dkind, dpar, rp, ci, cv, k2)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k2[j]
        _deriv(n, tmp, mode, c, fz, um, gm, Bf, Bg, w, dkind, dpar, rp, ci, cv, k3)
        for j in range(m):
            tmp[j] = st[j] + h * k3[j]
        _deriv(n, tmp, mode, c, fz, ub, gb, Bf, Bg, w, dkind, dpar, rp, ci, cv, k4)
        for j in range(m):
            st[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    if drv:
        st[iu] = _u_driver(dt, i_cmd, u0, d0, eta, wd, filt)
        st[idv] = i_cmd + (d0 - i_cmd) * math.exp(-wd * dt)
    else:
        st[iu] = i_cmd + du * math.exp(-eta * dt) if filt else i_cmd
        st[idv] = i_cmd



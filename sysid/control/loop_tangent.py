"""Forward sensitivities of the NN-MRC closed loop to the weights of its two networks.

The loop is the nominal one of :mod:`sysid.control.kernel` (no sensor noise, no computation delay, the ideal
current driver): at each controller sample the reference network gives ``f_des = g NN_ref(x, xdot lags)``,
the inverse network the command from its lags, clipped to the command range and set to the bottom of the
range where ``f_des`` is not dissipative; the command is held while RK4 advances the frame and the damper's
hysteretic state (``z``, and ``y`` of the Spencer model) and the current filter advances ``u`` exactly.

Along that trajectory this module carries the derivative of every state with respect to every weight and
bias of both networks, ``S = d state / d theta`` (forward sensitivities, one column per weight):

* through the networks by their exact gradient (back-propagation of the single output through the layers,
  then the chain rule through every lagged input: the damper's displacement and velocity, the desired and
  the measured force, and the networks' own past outputs);
* through the command clip and the passivity switch (derivative 0 where either is active, 1 else);
* through the current filter (``u`` after an interval is ``i + (u0 - i) e^{-eta dt}``, so
  ``du = (1 - e^{-eta dt}) di + e^{-eta dt} du0``);
* through each RK4 stage by the stage's Jacobian (the frame's matrices and the damper model's partial
  derivatives, :func:`damper_partials`), so that ``S`` is the exact derivative of the discrete map the kernel
  integrates (the number of substeps, chosen from the damper's stiffest rate, is held: a discrete choice).

The result is the Jacobian of the recorded top-floor displacement and command with respect to the weights,
what Levenberg-Marquardt through the loop needs (:mod:`sysid.design.loop_tuning`). Its forward values equal
the kernel's (:class:`~sysid.control.simulate.ClosedLoop`) to rounding; a test checks both against the kernel
and against finite differences.

The weight vector ``theta`` is ``[w_ref, b_ref, w_inv, b_inv]``: each network's weights row-major per layer
``(out, in)`` concatenated, then its biases, input layer first (the :class:`~sysid.control.kernel.PackedPolicy`
order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numba as nb
import numpy as np

from sysid._errors import DataError
from sysid.control.controllers import NNMRC
from sysid.control.excitation import Harmonic, SampledExcitation
from sysid.control.kernel_layout import (
    BW_A,
    BW_AA,
    BW_AB,
    BW_AC,
    BW_AD,
    BW_BETA,
    BW_C0A,
    BW_C0B,
    BW_GAMMA,
    BW_N,
    CH_F,
    CH_FMEAS,
    CH_SELF_INV,
    CH_SELF_REF,
    CH_V,
    CH_X,
    DM_SPENCER,
    EXC_HARMONIC,
    EXC_SAMPLED,
    M_ACT,
    M_HI,
    M_LO,
    M_OUT_ACT,
    M_YSCALE_INV,
    M_YSHIFT,
    N_CHANNELS,
    N_DAMPER_STATES,
    P_G,
    P_IMAX,
    P_IMIN,
    REAL_MR_CONST,
    SP_A,
    SP_AA,
    SP_AB,
    SP_AC,
    SP_BETA,
    SP_BETA_EXP,
    SP_C0A,
    SP_C0B,
    SP_C1A,
    SP_C1B,
    SP_GAMMA,
    SP_GAMMA_EXP,
    SP_K0,
    SP_K1,
    SP_N,
    SX_U,
    SX_Y,
    SX_Z,
    TR_ABS,
    TR_SGN,
    X_AMP,
    X_KIND,
    X_LEN,
    X_OMEGA,
    X_PHASE,
    X_ROW,
)
from sysid.control.kernel_plant import _ag, _damper_rate, _deriv, damper_eta, damper_force
from sysid.control.policy import MLPPolicy
from sysid.control.simulate import ClosedLoop
from sysid.models.activations import act_scalar
from sysid.models.bouc_wen import MAX_SUB

__all__ = ["LoopTangent", "TangentCase", "TangentRun", "damper_partials"]

#: recorded channels of a tangent run: the top floor's displacement relative to the ground [m], the applied
#: command [A or V] and the damper force [N]
OUT_X_TOP, OUT_I, OUT_F = 0, 1, 2
N_OUT = 3


# ====================================================================== damper partial derivatives
@nb.njit(cache=True, inline="always")
def _zdot_partials(z, vr, gam, bet, A, n):
    """``(dZ/dz, dZ/dvr, dZ/dgamma, dZ/dbeta)`` of ``Z = -gamma |vr| z |z|^(n-1) - beta vr |z|^n + A vr``."""
    az = abs(z)
    sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    sv = 1.0 if vr > 0.0 else (-1.0 if vr < 0.0 else 0.0)
    if n == 1.0:
        azn1 = 1.0
    elif az > 0.0:
        azn1 = az ** (n - 1.0)
    else:
        azn1 = 0.0
    azn = azn1 * az
    d_z = -gam * abs(vr) * n * azn1 - bet * vr * n * azn1 * sz
    d_v = -gam * sv * z * azn1 - bet * azn + A
    return d_z, d_v, -abs(vr) * z * azn1, -vr * azn


@nb.njit(cache=True)
def damper_partials(dkind, dpar, z, y, x, v, u, part):
    """Partial derivatives of the damper force, ``zdot`` and ``ydot`` at a state (compiled).

    ``part[r, c]``: rows force [N], ``zdot``, ``ydot`` [m/s] (0 for the classic model); columns ``z``, ``y``
    [m], ``x`` [m], ``v`` [m/s], ``u`` [A]: the derivative of row ``r`` with respect to column ``c`` at the
    damper's state ``(z, y)``, displacement ``x``, velocity ``v`` and effective current ``u``.
    """
    for r in range(3):
        for c in range(5):
            part[r, c] = 0.0
    if dkind == DM_SPENCER:
        aa, ab, ac = dpar[SP_AA], dpar[SP_AB], dpar[SP_AC]
        alpha = aa + u * (ab + u * ac)
        dalpha = ab + 2.0 * ac * u
        c0 = dpar[SP_C0A] + dpar[SP_C0B] * u
        c1 = dpar[SP_C1A] + dpar[SP_C1B] * u
        gam = dpar[SP_GAMMA] * math.exp(dpar[SP_GAMMA_EXP] * u)
        bet = dpar[SP_BETA] * math.exp(dpar[SP_BETA_EXP] * u)
        k0 = dpar[SP_K0]
        D = c0 + c1
        N = alpha * z + k0 * (x - y) + c0 * v
        yd = N / D
        yz, yy, yx, yv = alpha / D, -k0 / D, k0 / D, c0 / D
        yu = (dalpha * z + dpar[SP_C0B] * v) / D - N * (dpar[SP_C0B] + dpar[SP_C1B]) / (D * D)
        Zz, Zv, Zg, Zb = _zdot_partials(z, v - yd, gam, bet, dpar[SP_A], dpar[SP_N])
        part[0, 0] = c1 * yz
        part[0, 1] = c1 * yy
        part[0, 2] = c1 * yx + dpar[SP_K1]
        part[0, 3] = c1 * yv
        part[0, 4] = dpar[SP_C1B] * yd + c1 * yu
        part[1, 0] = Zz - Zv * yz
        part[1, 1] = -Zv * yy
        part[1, 2] = -Zv * yx
        part[1, 3] = Zv * (1.0 - yv)
        part[1, 4] = -Zv * yu + Zg * dpar[SP_GAMMA_EXP] * gam + Zb * dpar[SP_BETA_EXP] * bet
        part[2, 0] = yz
        part[2, 1] = yy
        part[2, 2] = yx
        part[2, 3] = yv
        part[2, 4] = yu
        return
    alpha = dpar[BW_AA] + u * (dpar[BW_AB] + u * (dpar[BW_AC] + u * dpar[BW_AD]))
    dalpha = dpar[BW_AB] + u * (2.0 * dpar[BW_AC] + 3.0 * u * dpar[BW_AD])
    Zz, Zv, _, _ = _zdot_partials(z, v, dpar[BW_GAMMA], dpar[BW_BETA], dpar[BW_A], dpar[BW_N])
    part[0, 0] = alpha
    part[0, 3] = dpar[BW_C0A] + dpar[BW_C0B] * u
    part[0, 4] = dalpha * z + dpar[BW_C0B] * v
    part[1, 0] = Zz
    part[1, 3] = Zv


# ====================================================================== network with its gradient
@nb.njit(cache=True, inline="always")
def _act_deriv(code, a):
    """``f'`` from the output ``a = f(z)`` (codes of :data:`sysid.models.activations.CODES`)."""
    if code == 0:
        return 1.0 - a * a
    if code == 1:
        return a * (1.0 - a)
    if code == 2:
        return 1.0 if a > 0.0 else 0.0
    return 1.0


@nb.njit(cache=True)
def _mlp_tangent(sizes, w, b, chan, delay, tabs, scale, shift, misc, hist, dH, k, acts, d1, d2, off_w, off_b,
                 dy, want):
    """The packed network's output at step ``k`` and, with ``want``, its derivative ``dy`` (length P) with
    respect to theta: its own weights at ``off_w`` / ``off_b`` and, through its lagged inputs, every weight the
    history ``dH`` (channels x H x P) depends on. ``dy`` is 0 where the output clip is active."""
    H = hist.shape[1]
    nf = sizes[0]
    for j in range(nf):
        kk = k - delay[j]
        val = hist[chan[j], kk % H] if kk >= 0 else 0.0
        if tabs[j] == TR_ABS:
            val = abs(val)
        elif tabs[j] == TR_SGN:
            val = 1.0 if val > 0.0 else (-1.0 if val < 0.0 else 0.0)
        acts[0, j] = val * scale[j] - shift[j]
    act, out_act = int(misc[M_ACT]), int(misc[M_OUT_ACT])
    nl = sizes.shape[0] - 1
    wo = 0
    bo = 0
    for li in range(nl):
        nin = sizes[li]
        nout = sizes[li + 1]
        code = act if li < nl - 1 else out_act
        for o in range(nout):
            s = b[bo + o]
            row = wo + o * nin
            for j in range(nin):
                s += w[row + j] * acts[li, j]
            acts[li + 1, o] = act_scalar(code, s)
        wo += nout * nin
        bo += nout
    y = acts[nl, 0] * misc[M_YSCALE_INV] + misc[M_YSHIFT]
    clipped = False
    if y < misc[M_LO]:
        y = misc[M_LO]
        clipped = True
    if y > misc[M_HI]:
        y = misc[M_HI]
        clipped = True
    if not want:
        return y
    P = dy.shape[0]
    for p in range(P):
        dy[p] = 0.0
    if clipped:
        return y
    # back-propagate the single output: d1 holds d y / d (pre-activation) of layer li's outputs
    d1[0] = misc[M_YSCALE_INV] * _act_deriv(out_act, acts[nl, 0])
    for li in range(nl - 1, -1, -1):
        nin = sizes[li]
        nout = sizes[li + 1]
        wo -= nout * nin
        bo -= nout
        for o in range(nout):
            dy[off_b + bo + o] = d1[o]
            row = wo + o * nin
            for j in range(nin):
                dy[off_w + row + j] = d1[o] * acts[li, j]
        for j in range(nin):
            s = 0.0
            for o in range(nout):
                s += w[wo + o * nin + j] * d1[o]
            d2[j] = s * (_act_deriv(act, acts[li, j]) if li > 0 else 1.0)
        for j in range(nin):
            d1[j] = d2[j]
    # d1 now holds d y / d (normalised input); the chain rule through the lagged inputs
    for j in range(nf):
        kk = k - delay[j]
        if kk < 0 or tabs[j] == TR_SGN:
            continue
        gj = d1[j] * scale[j]
        if tabs[j] == TR_ABS:
            raw = hist[chan[j], kk % H]
            gj *= 1.0 if raw > 0.0 else (-1.0 if raw < 0.0 else 0.0)
        if gj == 0.0:
            continue
        src = dH[chan[j], kk % H]
        for p in range(P):
            dy[p] += gj * src[p]
    return y


# ====================================================================== RK4 with the tangent
@nb.njit(cache=True)
def _deriv_tangent(n, m, y, dY, u, ca, cb, di, Su, Bf, w, dkind, dpar, rp, ci, cv, part, dxd, dvd, dout):
    """Tangent of the stage rates: ``dout = J_state dY + J_u du`` with ``du = ca di + cb Su`` (rows: the RK4
    states, columns: P)."""
    P = dY.shape[1]
    xd = 0.0
    vd = 0.0
    for j in range(n):
        xd += w[j] * y[j]
        vd += w[j] * y[n + j]
    iz = 2 * n + SX_Z
    iy = 2 * n + SX_Y
    damper_partials(dkind, dpar, y[iz], y[iy], xd, vd, u, part)
    for p in range(P):
        dxd[p] = 0.0
        dvd[p] = 0.0
    for j in range(n):
        wj = w[j]
        if wj != 0.0:
            for p in range(P):
                dxd[p] += wj * dY[j, p]
                dvd[p] += wj * dY[n + j, p]
    spencer = dkind == DM_SPENCER
    fz, fy, fx, fv, fu = part[0, 0], part[0, 1], part[0, 2], part[0, 3], part[0, 4]
    zz, zy, zx, zv, zu = part[1, 0], part[1, 1], part[1, 2], part[1, 3], part[1, 4]
    yz, yy, yx, yv, yu = part[2, 0], part[2, 1], part[2, 2], part[2, 3], part[2, 4]
    for p in range(P):
        du = ca * di[p] + cb * Su[p]
        dz = dY[iz, p]
        dyi = dY[iy, p] if spencer else 0.0
        # dxd is reused for the force's tangent once the z (and y) rows are done
        dout[iz, p] = zz * dz + zy * dyi + zx * dxd[p] + zv * dvd[p] + zu * du
        if spencer:
            dout[iy, p] = yz * dz + yy * dyi + yx * dxd[p] + yv * dvd[p] + yu * du
        dxd[p] = fz * dz + fy * dyi + fx * dxd[p] + fv * dvd[p] + fu * du
    for i in range(n):
        r = n + i
        bf = Bf[r]
        for p in range(P):
            dout[i, p] = dY[r, p]
            dout[r, p] = bf * dxd[p]
        for q in range(rp[i], rp[i + 1]):
            c = cv[q]
            src = ci[q]
            for p in range(P):
                dout[r, p] += c * dY[src, p]
    return m


@nb.njit(cache=True)
def _integrate_tangent(k, dt, n_sub, rk_h, kd, n, st, S, i_cmd, di, Bf, Bg, w, dkind, dpar, rp, ci, cv, kind, exc,
                       table, work, dwork, part, dxd, dvd, want):
    """:func:`sysid.control.kernel_plant._integrate` for the MR damper with the ideal driver, with the tangent
    ``S`` (states x P) advanced beside the state: the same substeps, stages and arithmetic."""
    iu = 2 * n + SX_U
    u0 = st[iu]
    eta = damper_eta(dkind, dpar)
    filt = eta < np.inf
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
    m_sub = n_sub
    need = int(math.ceil(lam * dt / rk_h))
    if need > MAX_SUB:
        need = MAX_SUB
    if need > m_sub:
        m_sub = need
    h = dt / m_sub
    m = 2 * n + (2 if dkind == DM_SPENCER else 1)
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    d1, d2, d3, d4, dtmp = dwork[0], dwork[1], dwork[2], dwork[3], dwork[4]
    P = S.shape[1]
    Su = S[iu]
    du = u0 - i_cmd if filt else 0.0
    eh = math.exp(-eta * 0.5 * h) if filt else 0.0
    harmonic = kind == EXC_HARMONIC
    if harmonic:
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
        ua = i_cmd + du * ea
        um = i_cmd + du * em
        ub = i_cmd + du * eb
        # du_stage = (1 - e) di + e du0 with the filter; di without
        if filt:
            ca_a, cb_a, ca_m, cb_m, ca_b, cb_b = 1.0 - ea, ea, 1.0 - em, em, 1.0 - eb, eb
        else:
            ca_a, cb_a, ca_m, cb_m, ca_b, cb_b = 1.0, 0.0, 1.0, 0.0, 1.0, 0.0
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
        _deriv(n, st, REAL_MR_CONST, 0.0, 0.0, ua, ga, Bf, Bg, w, dkind, dpar, rp, ci, cv, k1)
        if want:
            _deriv_tangent(n, m, st, S, ua, ca_a, cb_a, di, Su, Bf, w, dkind, dpar, rp, ci, cv, part, dxd, dvd, d1)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k1[j]
        if want:
            for j in range(m):
                for p in range(P):
                    dtmp[j, p] = S[j, p] + 0.5 * h * d1[j, p]
        _deriv(n, tmp, REAL_MR_CONST, 0.0, 0.0, um, gm, Bf, Bg, w, dkind, dpar, rp, ci, cv, k2)
        if want:
            _deriv_tangent(n, m, tmp, dtmp, um, ca_m, cb_m, di, Su, Bf, w, dkind, dpar, rp, ci, cv, part, dxd, dvd,
                           d2)
        for j in range(m):
            tmp[j] = st[j] + 0.5 * h * k2[j]
        if want:
            for j in range(m):
                for p in range(P):
                    dtmp[j, p] = S[j, p] + 0.5 * h * d2[j, p]
        _deriv(n, tmp, REAL_MR_CONST, 0.0, 0.0, um, gm, Bf, Bg, w, dkind, dpar, rp, ci, cv, k3)
        if want:
            _deriv_tangent(n, m, tmp, dtmp, um, ca_m, cb_m, di, Su, Bf, w, dkind, dpar, rp, ci, cv, part, dxd, dvd,
                           d3)
        for j in range(m):
            tmp[j] = st[j] + h * k3[j]
        if want:
            for j in range(m):
                for p in range(P):
                    dtmp[j, p] = S[j, p] + h * d3[j, p]
        _deriv(n, tmp, REAL_MR_CONST, 0.0, 0.0, ub, gb, Bf, Bg, w, dkind, dpar, rp, ci, cv, k4)
        if want:
            _deriv_tangent(n, m, tmp, dtmp, ub, ca_b, cb_b, di, Su, Bf, w, dkind, dpar, rp, ci, cv, part, dxd, dvd,
                           d4)
        for j in range(m):
            st[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        if want:
            for j in range(m):
                for p in range(P):
                    S[j, p] += h / 6.0 * (d1[j, p] + 2.0 * d2[j, p] + 2.0 * d3[j, p] + d4[j, p])
    if filt:
        e = math.exp(-eta * dt)
        st[iu] = i_cmd + du * e
        if want:
            for p in range(P):
                S[iu, p] = (1.0 - e) * di[p] + e * S[iu, p]
    else:
        st[iu] = i_cmd
        if want:
            for p in range(P):
                S[iu, p] = di[p]
    st[2 * n + 3] = i_cmd


# ====================================================================== one case
@nb.njit(cache=True)
def _tangent_case(n_steps, dt, n_sub, rk_h, n, g, imin, imax, s0, A, Bf, Bg, w, dkind, dpar, rp, ci, cv, ref, inv,
                  H, wmax, kind, exc, table, rec0, every, horizon, out, J, want):
    """Simulate one excitation; record ``out[:, r]`` (``OUT_*`` channels) and, with ``want``, ``J[:, r, :]`` at
    samples ``rec0 + r every``; ``horizon > 0`` restarts the sensitivities every ``horizon`` samples."""
    P = J.shape[2]
    nr = len(ref[1])
    nrb = len(ref[2])
    niw = len(inv[1])
    M = 2 * n + N_DAMPER_STATES
    st = np.zeros(M)
    S = np.zeros((M, P))
    kd = 0.0
    for j in range(2 * n):
        st[j] = s0[j]
    for j in range(n):
        if dkind == DM_SPENCER:
            st[2 * n + SX_Y] += w[j] * s0[j]
        kd -= w[j] * Bf[n + j]
    hist = np.zeros((N_CHANNELS, H))
    dH = np.zeros((N_CHANNELS, H, P))
    work = np.zeros((5, M))
    dwork = np.zeros((5, M, P))
    part = np.zeros((3, 5))
    acts = np.zeros((8, wmax))
    g1 = np.zeros(wmax)
    g2 = np.zeros(wmax)
    dxd = np.zeros(P)
    dvd = np.zeros(P)
    dft = np.zeros(P)
    dref = np.zeros(P)
    dinv = np.zeros(P)
    iz = 2 * n + SX_Z
    iy = 2 * n + SX_Y
    iu = 2 * n + SX_U
    nrec = out.shape[1]
    for k in range(n_steps + 1):
        slot = k % H
        if want and horizon > 0 and k > 0 and k % horizon == 0:
            S[:, :] = 0.0
            dH[:, :, :] = 0.0
        xd = 0.0
        vd = 0.0
        for j in range(n):
            xd += w[j] * st[j]
            vd += w[j] * st[n + j]
        ft = damper_force(dkind, dpar, st[iz], st[iy], xd, vd, st[iu])
        hist[CH_X, slot] = xd
        hist[CH_V, slot] = vd
        hist[CH_FMEAS, slot] = ft
        if want:
            damper_partials(dkind, dpar, st[iz], st[iy], xd, vd, st[iu], part)
            for p in range(P):
                dxd[p] = 0.0
                dvd[p] = 0.0
            for j in range(n):
                wj = w[j]
                if wj != 0.0:
                    for p in range(P):
                        dxd[p] += wj * S[j, p]
                        dvd[p] += wj * S[n + j, p]
            for p in range(P):
                dft[p] = (part[0, 0] * S[iz, p] + part[0, 1] * S[iy, p] + part[0, 2] * dxd[p]
                          + part[0, 3] * dvd[p] + part[0, 4] * S[iu, p])
                dH[CH_X, slot, p] = dxd[p]
                dH[CH_V, slot, p] = dvd[p]
                dH[CH_FMEAS, slot, p] = dft[p]
        # reference network: f_des = g y
        y = _mlp_tangent(ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6], ref[7], ref[8], hist, dH, k, acts,
                         g1, g2, 0, nr, dref, want)
        hist[CH_SELF_REF, slot] = y
        fd = g * y
        hist[CH_F, slot] = fd
        if want:
            for p in range(P):
                dH[CH_SELF_REF, slot, p] = dref[p]
                dH[CH_F, slot, p] = g * dref[p]
        # inverse network, the command range and the passivity switch
        c = _mlp_tangent(inv[0], inv[1], inv[2], inv[3], inv[4], inv[5], inv[6], inv[7], inv[8], hist, dH, k, acts,
                         g1, g2, nr + nrb, nr + nrb + niw, dinv, want)
        active = False
        if c < imin:
            c = imin
            active = True
        if c > imax:
            c = imax
            active = True
        if fd * vd < 0.0:
            c = imin
            active = True
        hist[CH_SELF_INV, slot] = c
        if want:
            if active:
                for p in range(P):
                    dinv[p] = 0.0
            for p in range(P):
                dH[CH_SELF_INV, slot, p] = dinv[p]
        if k >= rec0 and (k - rec0) % every == 0:
            r = (k - rec0) // every
            if r < nrec:
                out[OUT_X_TOP, r] = st[n - 1]
                out[OUT_I, r] = c
                out[OUT_F, r] = ft
                if want:
                    for p in range(P):
                        J[OUT_X_TOP, r, p] = S[n - 1, p]
                        J[OUT_I, r, p] = dinv[p]
                        J[OUT_F, r, p] = dft[p]
        if k == n_steps:
            break
        _integrate_tangent(k, dt, n_sub, rk_h, kd, n, st, S, c, dinv, Bf, Bg, w, dkind, dpar, rp, ci, cv, kind, exc,
                           table, work, dwork, part, dxd, dvd, want)


@nb.njit(cache=True, parallel=True)
def _tangent_batch(n_steps, dt, n_sub, rk_h, n, g, imin, imax, S0, A, Bf, Bg, w, dkind, dpar, rp, ci, cv, ref, inv,
                   H, wmax, EXC, table, REC0, every, horizon, OUT, J, want):
    for b in nb.prange(n_steps.shape[0]):
        _tangent_case(n_steps[b], dt, n_sub, rk_h, n, g, imin, imax, S0[b], A, Bf, Bg, w, dkind, dpar, rp, ci, cv,
                      ref, inv, H, wmax, int(EXC[b, X_KIND]), EXC[b], table, REC0[b], every, horizon[b], OUT[b],
                      J[b], want)


# ====================================================================== Python layer
@dataclass(frozen=True)
class TangentCase:
    """One excitation of a tangent run.

    Parameters
    ----------
    excitation : Harmonic or SampledExcitation
        The ground acceleration (a sampled one at the loop's controller interval).
    duration : float
        Simulated length [s] from rest.
    window : (float, float)
        The recorded interval ``[t0, t1)`` [s] (the residuals of a fit).
    label : str
        Name for cards and reports.
    """

    excitation: Harmonic | SampledExcitation
    duration: float
    window: tuple[float, float]
    label: str


@dataclass(frozen=True)
class TangentRun:
    """The recorded channels of one case and, when asked, their derivatives with respect to theta.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Recorded sample times [s].
    x_top : ndarray, shape (N,)
        Top-floor displacement relative to the ground [m].
    command : ndarray, shape (N,)
        Applied command [A or V].
    force : ndarray, shape (N,)
        Damper force [N].
    d_x_top, d_command, d_force : ndarray, shape (N, P), or None
        Their derivatives with respect to theta (units of the channel per unit weight).
    """

    time: np.ndarray
    x_top: np.ndarray
    command: np.ndarray
    force: np.ndarray
    d_x_top: np.ndarray | None
    d_command: np.ndarray | None
    d_force: np.ndarray | None


def _layers(flat_w: np.ndarray, flat_b: np.ndarray, template: MLPPolicy) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    wo = bo = 0
    for W, b in template.layers:
        nw, nb_ = W.size, b.size
        out.append((flat_w[wo:wo + nw].reshape(W.shape).copy(), flat_b[bo:bo + nb_].copy()))
        wo += nw
        bo += nb_
    return out


class LoopTangent:
    """The nominal NN-MRC loop of a :class:`~sysid.control.simulate.ClosedLoop` with the forward sensitivities
    of its recorded channels to the weights of both networks (module docstring).

    Parameters
    ----------
    loop : ClosedLoop
        The frame, the plant (its damper card is simulated and differentiated) and the controller interval.
    controller : NNMRC
        The NN-MRC controller whose networks (``reference_policy``, ``inverse_policy``), gain ``g`` [N/m] and
        current limit ``i_max`` the loop runs.
    every : int
        Recorded every ``every`` controller samples within a case's window.
    threads : int, optional
        numba threads (cases run in parallel).
    """

    def __init__(self, loop: ClosedLoop, controller: NNMRC, *, every: int = 10, threads: int | None = None) -> None:
        if not isinstance(controller, NNMRC):
            raise DataError(f"LoopTangent differentiates NN-MRC; got a {type(controller).__name__}")
        if controller.reference_policy is None or controller.inverse_policy is None:
            raise DataError("the NN-MRC controller needs both its reference and its inverse network")
        if int(every) < 1:
            raise DataError(f"every = {every}: record at least every controller sample (every >= 1)")
        self.loop = loop
        self.controller = controller
        self.every = int(every)
        self.threads = threads
        p = controller.param_row(loop.omega1, loop.plant.command_range)
        self.g, self.imin, self.imax = float(p[P_G]), float(p[P_IMIN]), float(p[P_IMAX])
        self._ref = controller.reference_policy.pack(loop.dt, CH_SELF_REF)
        self._inv = controller.inverse_policy.pack(loop.dt, CH_SELF_INV)
        self.sizes = (self._ref.w.size, self._ref.b.size, self._inv.w.size, self._inv.b.size)
        if len(self._ref.sizes) > 7 or len(self._inv.sizes) > 7:
            raise DataError("LoopTangent handles networks of at most six layers")

    @property
    def n_params(self) -> int:
        """Length of theta: every weight and bias of both networks."""
        return int(sum(self.sizes))

    @property
    def theta0(self) -> np.ndarray:
        """The controller's own weights as theta ``[w_ref, b_ref, w_inv, b_inv]``."""
        return np.concatenate([self._ref.w, self._ref.b, self._inv.w, self._inv.b])

    def split(self, theta: np.ndarray) -> tuple[MLPPolicy, MLPPolicy]:
        """The reference and the inverse policy with the weights ``theta`` (architecture, inputs and
        normalisation of the controller's own)."""
        theta = self._check(theta)
        a, b, c, _ = np.cumsum(self.sizes)
        ref = self.controller.reference_policy
        inv = self.controller.inverse_policy
        return (replace(ref, layers=_layers(theta[:a], theta[a:b], ref)),
                replace(inv, layers=_layers(theta[b:c], theta[c:], inv)))

    def controller_at(self, theta: np.ndarray, name: str | None = None) -> NNMRC:
        """The NN-MRC controller with the weights ``theta``."""
        ref, inv = self.split(theta)
        kw = {} if name is None else {"name": name}
        return replace(self.controller, reference_policy=ref, inverse_policy=inv, **kw)

    def _check(self, theta: np.ndarray) -> np.ndarray:
        theta = np.ascontiguousarray(theta, dtype=np.float64).ravel()
        if theta.size != self.n_params:
            raise DataError(f"theta has {theta.size} values; these networks have {self.n_params} weights")
        if not np.all(np.isfinite(theta)):
            raise DataError("theta contains NaN or inf weights")
        return theta

    def run(self, theta: np.ndarray, cases: Sequence[TangentCase], *, jacobian: bool = True,
            horizon: float | Sequence[float | None] | None = None) -> list[TangentRun]:
        """Simulate every case with the weights ``theta``; with ``jacobian`` carry the sensitivities.

        ``horizon`` [s], one for all cases or one per case: restart the sensitivities from zero every
        ``horizon`` seconds (truncated forward sensitivities: the derivative of each stretch's response with its
        starting state held, as truncated back-propagation through time does); None: the exact derivative of
        the whole run.

        Returns
        -------
        list of TangentRun, in case order.
        """
        theta = self._check(theta)
        loop = self.loop
        if not cases:
            return []
        a, b, c, _ = np.cumsum(self.sizes)
        ref = replace(self._ref, w=theta[:a].copy(), b=theta[a:b].copy()).astuple()
        inv = replace(self._inv, w=theta[b:c].copy(), b=theta[c:].copy()).astuple()
        H = max(self._ref.max_delay, self._inv.max_delay) + 1
        wmax = int(max(self._ref.sizes.max(), self._inv.sizes.max()))
        dt = loop.dt
        n = loop.frame.n
        B = len(cases)
        n_steps = np.empty(B, dtype=np.int64)
        rec0 = np.empty(B, dtype=np.int64)
        nrec = np.empty(B, dtype=np.int64)
        EXC = np.zeros((B, X_LEN))
        tables = []
        for i, cs in enumerate(cases):
            ex = cs.excitation
            if isinstance(ex, Harmonic):
                EXC[i, X_KIND], EXC[i, X_AMP], EXC[i, X_OMEGA], EXC[i, X_PHASE] = (
                    EXC_HARMONIC, ex.amplitude, ex.omega, ex.phase)
            elif isinstance(ex, SampledExcitation):
                if abs(ex.dt - dt) > 1e-9 * dt:
                    raise DataError(f"{ex.name}: sampled at dt = {ex.dt:g} s but the controller interval is {dt:g} s")
                EXC[i, X_KIND], EXC[i, X_ROW] = EXC_SAMPLED, float(len(tables))
                tables.append(ex.ag)
            else:
                raise DataError(f"unsupported excitation {type(ex).__name__}; use Harmonic or SampledExcitation")
            t0, t1 = cs.window
            if not (0 <= t0 < t1 <= cs.duration + 1e-9):
                raise DataError(f"case {cs.label!r}: window {cs.window} must lie within [0, {cs.duration}] s")
            n_steps[i] = int(round(cs.duration / dt))
            rec0[i] = int(math.ceil(t0 / dt - 1e-9))
            nrec[i] = max(1, (int(math.ceil(t1 / dt - 1e-9)) - rec0[i] + self.every - 1) // self.every)
        if tables:
            table = np.zeros((len(tables), max(t.size for t in tables)))
            for r, t in enumerate(tables):
                table[r, : t.size] = t
        else:
            table = np.zeros((1, 2))
        R = int(nrec.max())
        P = self.n_params if jacobian else 1
        OUT = np.zeros((B, N_OUT, R))
        J = np.zeros((B, N_OUT, R if jacobian else 1, P))
        S0 = np.zeros((B, 2 * n))
        hz = list(horizon) if isinstance(horizon, (list, tuple, np.ndarray)) else [horizon] * B
        if len(hz) != B:
            raise DataError(f"{len(hz)} sensitivity horizons for {B} cases; give one, or one per case")
        nh = np.zeros(B, dtype=np.int64)
        for i, h in enumerate(hz):
            if h is not None and not h > 0:
                raise DataError(f"horizon = {h} s: give a positive sensitivity horizon, or None for none")
            nh[i] = 0 if h is None else max(1, int(round(h / dt)))
        old = nb.get_num_threads()
        old_chunk = nb.get_parallel_chunksize()
        try:
            if self.threads is not None:
                nb.set_num_threads(max(1, min(int(self.threads), nb.config.NUMBA_NUM_THREADS)))
            nb.set_parallel_chunksize(1)
            _tangent_batch(n_steps, dt, loop.n_sub, loop.rk_h, n, self.g, self.imin, self.imax, S0, loop._A,
                           loop._Bf, loop._Bg, loop._w, int(loop.plant.kind), loop._dpar, loop._rp, loop._ci,
                           loop._cv, ref, inv, H, wmax, EXC, table, rec0, self.every, nh, OUT, J, bool(jacobian))
        finally:
            nb.set_num_threads(old)
            nb.set_parallel_chunksize(old_chunk)
        runs = []
        for i in range(B):
            N = int(nrec[i])
            t = (rec0[i] + self.every * np.arange(N)) * dt
            jac = [J[i, ch, :N].copy() if jacobian else None for ch in range(N_OUT)]
            runs.append(TangentRun(t, OUT[i, OUT_X_TOP, :N].copy(), OUT[i, OUT_I, :N].copy(),
                                   OUT[i, OUT_F, :N].copy(), *jac))
        return runs

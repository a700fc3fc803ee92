"""The compiled closed-loop kernel: the packed networks, the sensor noise, the controller step and the numba
scenario loop.

The Python layer builds plain float/int arrays in the layouts of :mod:`sysid.control.kernel_layout` (its
docstring is the reference of every code and slot) and hands them to :func:`run_batch`; nothing else crosses
the boundary. :mod:`sysid.control.controllers` fills the parameter rows, :mod:`sysid.control.policy` packs the
networks, :mod:`sysid.control.simulate` owns the scenarios and reads the outputs back. The plant equations
(damper models, exact inverse, excitation, RK4 integration) are in :mod:`sysid.control.kernel_plant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from sysid.control.kernel_layout import (
    AMP_PEAK,
    CH_F,
    CH_FMEAS,
    CH_SELF_INV,
    CH_SELF_REF,
    CH_V,
    CH_X,
    CS_AX1,
    CS_AX2,
    CS_FDES,
    CS_FMEAS,
    CS_FZ,
    CS_I,
    CS_LEN,
    CS_PEAK,
    CS_VG,
    CS_VSGN,
    CS_XREV,
    DM_SPENCER,
    IM_DELAY,
    IM_DRIVER,
    IM_SEED,
    LAW_ABS_VISCOUS,
    LAW_FNS,
    LAW_LQR,
    LAW_LQR_KF,
    LAW_MHF,
    LAW_REFNN,
    LAW_VISCOUS,
    M_ACT,
    M_HI,
    M_LEN,
    M_LO,
    M_OUT_ACT,
    M_YSCALE_INV,
    M_YSHIFT,
    MS_F,
    MS_STATE,
    MS_VD,
    MS_XD,
    N_CHANNELS,
    N_DAMPER_STATES,
    N_MS_FIXED,
    P_AMP,
    P_C,
    P_G,
    P_I,
    P_IMAX,
    P_IMIN,
    P_LAGC,
    P_LAW,
    P_OMEGA,
    P_REAL,
    P_STICK,
    R_AG,
    R_F,
    R_FDES,
    R_I,
    R_U,
    R_VD,
    R_XD,
    R_Y,
    R_Z,
    REAL_FORCE_CONT,
    REAL_FORCE_ZOH,
    REAL_MR_CLIPPED,
    REAL_MR_CONST,
    REAL_MR_EXACT,
    REAL_MR_NN,
    REAL_MR_SIGN,
    S_ENERGY,
    S_ERR2,
    S_F2,
    S_FD2,
    S_FMAX,
    S_I,
    S_I2,
    S_IMAX,
    S_LAG2,
    S_N,
    S_NFLOOR,
    S_NFNEG,
    S_NNONDISS,
    S_NSAT,
    S_NZERO,
    S_U,
    S_VDMAX,
    S_XDMAX,
    SX_U,
    SX_Y,
    SX_Z,
    TR_ABS,
    TR_SGN,
    W_PERIOD,
    W_T0,
    W_T1,
    X_KIND,
)
from sysid.control.kernel_plant import _ag, _integrate, damper_eta, damper_force, exact_inverse_current
from sysid.models.activations import CODES, act_scalar
from sysid.models.reference import energy_amplitude_scalar, fns_normalised_scalar

__all__ = [
    "PackedPolicy",
    "control_step",
    "damper_eta",
    "damper_force",
    "exact_inverse_current",
    "mlp_eval",
    "normal_stream",
    "run_batch",
]

# SplitMix64 (Steele, Lea & Flood 2014) constants of the sensor-noise stream
_SM_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_SM_M1 = np.uint64(0xBF58476D1CE4E5B9)
_SM_M2 = np.uint64(0x94D049BB133111EB)
_U30, _U27, _U31, _U11, _U1 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11), np.uint64(1)
_TWO_M53 = 2.0**-53

# ====================================================================== networks
@dataclass(frozen=True)
class PackedPolicy:
    """Flat arrays of an :class:`~sysid.control.policy.MLPPolicy` for the kernel (layout: `kernel_layout`)."""

    sizes: np.ndarray
    w: np.ndarray
    b: np.ndarray
    chan: np.ndarray
    delay: np.ndarray
    tabs: np.ndarray
    scale: np.ndarray
    shift: np.ndarray
    misc: np.ndarray

    @property
    def max_delay(self) -> int:
        """Largest feature delay [controller samples]."""
        return int(self.delay.max()) if self.delay.size else 0

    def astuple(self) -> tuple:
        """The arrays in kernel order."""
        return (self.sizes, self.w, self.b, self.chan, self.delay, self.tabs, self.scale, self.shift, self.misc)

    @staticmethod
    def empty() -> PackedPolicy:
        """A placeholder for controllers without this network (never evaluated)."""
        misc = np.zeros(M_LEN)
        misc[M_ACT] = misc[M_OUT_ACT] = CODES["identity"]
        misc[M_YSCALE_INV] = 1.0
        misc[M_LO], misc[M_HI] = -np.inf, np.inf
        return PackedPolicy(np.array([1, 1], dtype=np.int64), np.zeros(1), np.zeros(1),
                            np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                            np.ones(1), np.zeros(1), misc)


@nb.njit(cache=True)
def mlp_eval(sizes, w, b, chan, delay, tabs, scale, shift, misc, hist, k, buf_a, buf_b):
    """Evaluate a packed policy at step ``k`` from the ring-buffer history ``hist`` (channels x H)."""
    H = hist.shape[1]
    nf = sizes[0]
    for j in range(nf):
        kk = k - delay[j]
        val = hist[chan[j], kk % H] if kk >= 0 else 0.0
        if tabs[j] == TR_ABS:
            val = abs(val)
        elif tabs[j] == TR_SGN:
            val = 1.0 if val > 0.0 else (-1.0 if val < 0.0 else 0.0)
        buf_a[j] = val * scale[j] - shift[j]
    act, out_act = int(misc[M_ACT]), int(misc[M_OUT_ACT])
    nl = sizes.shape[0] - 1
    wo = 0
    bo = 0
    src = buf_a
    dst = buf_b
    for li in range(nl):
        nin = sizes[li]
        nout = sizes[li + 1]
        code = act if li < nl - 1 else out_act
        for o in range(nout):
            acc = b[bo + o]
            row = wo + o * nin
            for j in range(nin):
                acc += w[row + j] * src[j]
            dst[o] = act_scalar(code, acc)
        wo += nout * nin
        bo += nout
        tmp = src
        src = dst
        dst = tmp
    y = src[0] * misc[M_YSCALE_INV] + misc[M_YSHIFT]
    if y < misc[M_LO]:
        y = misc[M_LO]
    if y > misc[M_HI]:
        y = misc[M_HI]
    return y


# ====================================================================== sensor noise
@nb.njit(cache=True, inline="always")
def _splitmix64(state):
    """Next 64-bit output of the SplitMix64 generator whose state is ``state[0]`` (uint64, advanced in place)."""
    s = state[0] + _SM_GAMMA
    state[0] = s
    z = (s ^ (s >> _U30)) * _SM_M1
    z = (z ^ (z >> _U27)) * _SM_M2
    return z ^ (z >> _U31)


@nb.njit(cache=True, inline="always")
def _normal_pair(state):
    """Two independent standard normal draws (Box-Muller on two uniforms in (0, 1] of the 53 top bits)."""
    u1 = float((_splitmix64(state) >> _U11) + _U1) * _TWO_M53
    u2 = float((_splitmix64(state) >> _U11) + _U1) * _TWO_M53
    r = math.sqrt(-2.0 * math.log(u1))
    t = 2.0 * math.pi * u2
    return r * math.cos(t), r * math.sin(t)


@nb.njit(cache=True, inline="always")
def _fill_noise(state, nsd, meas, m):
    """Noise of the first ``m`` measured channels at one sample: ``nsd[c]`` times a normal draw, in pairs."""
    for c in range(0, m, 2):
        z0, z1 = _normal_pair(state)
        meas[c] = nsd[c] * z0
        if c + 1 < m:
            meas[c + 1] = nsd[c + 1] * z1


def normal_stream(seed: int, size: int, channels: int = 1) -> np.ndarray:
    """The first ``size`` samples of the unit sensor-noise stream of ``seed`` over ``channels`` channels (shape
    ``(size, channels)``; the kernel multiplies column ``c`` by the channel's standard deviation)."""
    state = np.array([seed], dtype=np.uint64)
    return _normal_draws(state, int(size), int(channels))


@nb.njit(cache=True)
def _normal_draws(state, size, channels):
    out = np.empty((size, channels))
    ones = np.ones(channels)
    for j in range(size):
        _fill_noise(state, ones, out[j], channels)
    return out


# ====================================================================== controller
@nb.njit(cache=True, inline="always")
def _stick_slip(n, st, w, A, Bf, Bg, ag, dt, vd, f_slip, f_ns, cap):
    """The force of an ideal friction element of capacity ``cap`` [N] beside the negative stiffness force
    ``f_ns`` [N], held over the next interval ``dt`` (zero-order hold).

    ``f_stop`` is the force that brings the damper's relative velocity ``vd`` to zero at the end of the
    interval (its acceleration ``a0 + b f`` taken constant over it: ``a0`` the frame's without the damper, ``b``
    the damper force's). The element sticks (force ``f_stop``) when its share ``f_stop - f_ns`` lies within
    ``+-cap``; else it slips at ``f_ns + cap sgn(f_stop - f_ns)``, which is ``f_slip`` (the law with
    ``sgn(xdot)``) whenever the velocity is too large to stop within the interval. Without it, a held friction
    force overshoots every reversal and chatters at the sample rate.
    """
    a0 = 0.0
    b = 0.0
    for j in range(n):
        i = n + j
        acc = Bg[i] * ag
        for m in range(2 * n):
            acc += A[i, m] * st[m]
        a0 += w[j] * acc
        b += w[j] * Bf[i]
    if b == 0.0:
        return f_slip
    f_stop = -(vd / dt + a0) / b
    fr = f_stop - f_ns
    if abs(fr) <= cap:
        return f_stop
    return f_ns + (cap if fr > 0.0 else -cap)


@nb.njit(cache=True, inline="always")
def _kalman_lqr(n, st, kg, A, Bf, Bg, ag, ft, xm, fm, kf, meas, noisy):
    """``f_c = -K xhat(k)`` and the observer step ``xhat(k+1) = Ao xhat(k) + Bo u(k)`` (gain row layout:
    :func:`~sysid.control.kernel_layout.kf_row_length`), ``u = [f_meas, a_1..a_n, x_d]``: the measured damper
    force, the floors' absolute accelerations (of the true state and force, plus with ``noisy`` the noise of the
    accelerometer channels ``MS_STATE + n + j``) and the measured damper displacement."""
    m2 = 2 * n
    nu = n + 2
    fc = 0.0
    for j in range(m2):
        fc -= kg[j] * kf[j]
    u = kf[2 * m2:2 * m2 + nu]
    u[0] = fm
    for j in range(n):
        i = n + j
        acc = Bf[i] * ft + (Bg[i] + 1.0) * ag
        for m in range(m2):
            acc += A[i, m] * st[m]
        if noisy:
            acc += meas[MS_STATE + n + j]
        u[1 + j] = acc
    u[n + 1] = xm
    oA = m2
    oB = m2 + m2 * m2
    for i in range(m2):
        v = 0.0
        for j in range(m2):
            v += kg[oA + i * m2 + j] * kf[j]
        for j in range(nu):
            v += kg[oB + i * nu + j] * u[j]
        kf[m2 + i] = v
    for i in range(m2):
        kf[i] = kf[m2 + i]
    return fc


@nb.njit(cache=True)
def control_step(k, dt, n, st, cs, hist, p, kg, w, dkind, dpar, inv, ref, ba, bb, dplant, meas, noisy, cbuf, delay,
                 A, Bf, Bg, ag, kf):
    """Controller at sample k: measure, update the amplitude estimate, compute f_des and the command.

    ``A``, ``Bf``, ``Bg`` are the frame's state-space rows and ``ag`` the ground acceleration at this sample: the
    stick-slip element of the ideal F+NS force (``P_STICK``) reads them to find the force that stops the damper,
    and the Kalman-filter law (``LAW_LQR_KF``) to form the accelerometers' readings; ``kf`` (length
    ``4n + n + 2``) holds that law's state estimate (first ``2n``) and scratch.

    ``dplant`` is the plant's damper vector (its force is the one measured), ``dpar`` the controller's model
    (solved by the exact inverse). With ``noisy`` the measured channels get the noise values ``meas`` (``MS_*``
    layout). With ``delay > 0`` the command computed now enters the ring buffer ``cbuf`` (length > delay) and
    the one computed ``delay`` samples ago is applied.

    Returns the true damper displacement and velocity ``(x_d, v_d)``; the desired force, the true force (of the
    plant, realised over the next interval for an ideal force) and the applied command are left in ``cs``
    (``CS_FDES``, ``CS_FMEAS``, ``CS_I`` / ``CS_FZ``).
    """
    H = hist.shape[1]
    slot = k % H
    xd = 0.0
    vd = 0.0
    ws = 0.0  # sum of w: 1 for a damper anchored to the ground, 0 between two floors
    for j in range(n):
        xd += w[j] * st[j]
        vd += w[j] * st[n + j]
        ws += w[j]
    real = int(p[P_REAL])
    law = int(p[P_LAW])
    z = st[2 * n + SX_Z]
    yi = st[2 * n + SX_Y]
    u = st[2 * n + SX_U]
    if real >= REAL_MR_CONST:
        ft = damper_force(dkind, dplant, z, yi, xd, vd, u)
    elif real == REAL_FORCE_ZOH:
        ft = cs[CS_FZ]
    else:
        ft = p[P_C] * vd
    if noisy:
        xm = xd + meas[MS_XD]
        vm = vd + meas[MS_VD]
        fm = ft + meas[MS_F]
    else:
        xm = xd
        vm = vd
        fm = ft
    hist[CH_X, slot] = xm
    hist[CH_V, slot] = vm
    hist[CH_FMEAS, slot] = fm
    # amplitude estimate: CS_AX1 = peak |x| of the current half-cycle (since the last zero crossing of x),
    # CS_PEAK = peak of the previous half-cycle, CS_AX2 = sign of x at the last sample
    ax = abs(xm)
    sx = 1.0 if xm > 0.0 else (-1.0 if xm < 0.0 else 0.0)
    if sx != 0.0 and sx != cs[CS_AX2]:
        if cs[CS_AX2] != 0.0:
            cs[CS_PEAK] = cs[CS_AX1]
        cs[CS_AX1] = 0.0
        cs[CS_AX2] = sx
    if ax > cs[CS_AX1]:
        cs[CS_AX1] = ax
    # ---- desired force
    fd = 0.0
    if law == LAW_VISCOUS:
        fd = p[P_C] * vm
    elif law == LAW_FNS:
        if p[P_AMP] == AMP_PEAK:
            ahat = cs[CS_PEAK] if cs[CS_PEAK] > cs[CS_AX1] else cs[CS_AX1]
        else:
            ahat = energy_amplitude_scalar(xm, vm, p[P_OMEGA])
        fd = p[P_G] * fns_normalised_scalar(xm, vm, ahat)
        if real == REAL_FORCE_ZOH and p[P_STICK] != 0.0 and delay == 0:
            fd = _stick_slip(n, st, w, A, Bf, Bg, ag, dt, vd, fd, -0.5 * p[P_G] * xm, 0.5 * p[P_G] * ahat)
    elif law == LAW_REFNN:
        y = mlp_eval(ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6], ref[7], ref[8], hist, k, ba, bb)
        hist[CH_SELF_REF, slot] = y
        fd = p[P_G] * y
    elif law == LAW_LQR:
        if noisy:
            for j in range(2 * n):
                fd -= kg[j] * (st[j] + meas[MS_STATE + j])
        else:
            for j in range(2 * n):
                fd -= kg[j] * st[j]
    elif law == LAW_LQR_KF:
        fd = _kalman_lqr(n, st, kg, A, Bf, Bg, ag, ft, xm, fm, kf, meas, noisy)
    elif law == LAW_ABS_VISCOUS:
        fd = p[P_C] * (vm + ws * cs[CS_VG])
    elif law == LAW_MHF:
        # memory: |x_d| at the last reversal of the measured velocity (the sign of xdot changes)
        sv = 1.0 if vm > 0.0 else (-1.0 if vm < 0.0 else 0.0)
        if sv != 0.0 and sv != cs[CS_VSGN]:
            if cs[CS_VSGN] != 0.0:
                cs[CS_XREV] = abs(xm)
            cs[CS_VSGN] = sv
        fd = p[P_G] * cs[CS_XREV] * sv
    hist[CH_F, slot] = fd
    # ---- realisation: the command computed at this sample
    imax = p[P_IMAX]
    imin = p[P_IMIN]
    cmd = 0.0
    if real == REAL_FORCE_ZOH:
        cmd = fd
    elif real == REAL_MR_CONST:
        cmd = p[P_I]
    elif real == REAL_MR_NN:
        y = mlp_eval(inv[0], inv[1], inv[2], inv[3], inv[4], inv[5], inv[6], inv[7], inv[8], hist, k, ba, bb)
        if y < imin:
            y = imin
        if y > imax:
            y = imax
        if fd * vm < 0.0:
            y = imin
        cmd = y
        hist[CH_SELF_INV, slot] = y
    elif real == REAL_MR_EXACT:
        if fd * vm < 0.0:
            ut = imin
        else:
            ut = exact_inverse_current(dkind, dpar, z, yi, xm, vm, fd, imin, imax)
        eta = damper_eta(dkind, dpar)
        if p[P_LAGC] != 0.0 and eta < np.inf:
            e = math.exp(-eta * dt)
            ut = (ut - u * e) / (1.0 - e)
        if ut < imin:
            ut = imin
        if ut > imax:
            ut = imax
        cmd = ut
    elif real == REAL_MR_CLIPPED:
        cmd = imax if (fd - fm) * fm > 0.0 else imin
    elif real == REAL_MR_SIGN:
        cmd = imax if fd * fm > 0.0 else imin
    # ---- computation delay: apply the command of sample k - delay
    if delay > 0 and real != REAL_FORCE_CONT:
        L = cbuf.shape[0]
        cbuf[k % L] = cmd
        if k >= delay:
            cmd = cbuf[(k - delay) % L]
        else:
            cmd = 0.0 if real == REAL_FORCE_ZOH else imin
    if real == REAL_FORCE_ZOH:
        cs[CS_FZ] = cmd
        ft = cmd
    elif real >= REAL_MR_CONST:
        cs[CS_I] = cmd
    cs[CS_FDES] = fd
    cs[CS_FMEAS] = ft
    return xd, vd


# ====================================================================== scenario loop
@nb.njit(cache=True, inline="always")
def _ground_velocity(cs, k, dt, ag_prev, ag):
    """Advance the ground velocity ``cs[CS_VG]`` [m/s] to sample ``k`` (trapezoid on the sampled ground
    accelerations ``ag_prev``, ``ag`` [m/s^2]; 0 at ``k = 0``: the ground starts at rest)."""
    if k > 0:
        cs[CS_VG] += 0.5 * dt * (ag_prev + ag)


@nb.njit(cache=True)
def _scenario(n_steps, dt, n_sub, rk_h, n, p, kg, s0, A, Bf, Bg, w, dkind, dpar, dplant, nsd, imp, rp, ci, cv, inv,
              ref, H, wmax, kind, exc, table, win, peaks, sq, mx, stats, msq, rec, dec, do_rec):
    st = np.zeros(2 * n + N_DAMPER_STATES)
    kd = 0.0
    for j in range(2 * n):
        st[j] = s0[j]
    for j in range(n):
        if dkind == DM_SPENCER:
            st[2 * n + SX_Y] += w[j] * s0[j]  # the internal displacement starts at the piston (no k0 force)
        kd -= w[j] * Bf[n + j]
    cs = np.zeros(CS_LEN)
    hist = np.zeros((N_CHANNELS, H))
    work = np.zeros((5, 2 * n + N_DAMPER_STATES))
    ba = np.zeros(wmax)
    bb = np.zeros(wmax)
    # imperfections: sensor noise, computation delay, driver lag
    nms = N_MS_FIXED + 2 * n
    noisy = False
    for c in range(nms):
        if nsd[c] > 0.0:
            noisy = True
    law = int(p[P_LAW])
    kf_law = law == LAW_LQR_KF
    nread = nms if law == LAW_LQR or kf_law else N_MS_FIXED  # the channels the law reads
    meas = np.zeros(nms)
    rng = np.empty(1, dtype=np.uint64)
    rng[0] = np.uint64(int(imp[IM_SEED]))
    delay = int(imp[IM_DELAY])
    cbuf = np.zeros(delay + 1)
    kf = np.zeros(5 * n + 2)
    wd = imp[IM_DRIVER]
    t0, t1, T = win[W_T0], win[W_T1], win[W_PERIOD]
    ncyc = peaks.shape[1]
    real = int(p[P_REAL])
    imax = p[P_IMAX]
    imin = p[P_IMIN]
    is_mr = real >= REAL_MR_CONST
    iz = 2 * n + SX_Z
    iy = 2 * n + SX_Y
    iu = 2 * n + SX_U
    ag_prev = 0.0
    for k in range(n_steps + 1):
        if noisy:
            _fill_noise(rng, nsd, meas, nread)
        ag = _ag(kind, exc, table, k, dt, 0.0)
        _ground_velocity(cs, k, dt, ag_prev, ag)
        ag_prev = ag
        xd, vd = control_step(k, dt, n, st, cs, hist, p, kg, w, dkind, dpar, inv, ref, ba, bb, dplant, meas, noisy,
                              cbuf, delay, A, Bf, Bg, ag, kf)
        f = cs[CS_FMEAS]
        fd = cs[CS_FDES]
        tk = k * dt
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
                    # the channel the law reads in this slot: a state, or for the Kalman-filter law an accelerometer
                    msq[MS_STATE + j] += y * y if kf_law and j >= n else st[j] * st[j]
                    ay = abs(y)
                    if ay > mx[j]:
                        mx[j] = ay
                    if 0 <= cyc < ncyc and ay > peaks[j, cyc]:
                        peaks[j, cyc] = ay
                if rk >= 0:
                    rec[j, rk] = y
            u = st[iu]
            i_cmd = cs[CS_I] if is_mr else 0.0
            if inwin:
                msq[MS_XD] += xd * xd
                msq[MS_VD] += vd * vd
                msq[MS_F] += f * f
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
                    if i_cmd <= imin + 1e-12:
                        stats[S_NZERO] += 1.0
                    stats[S_LAG2] += (i_cmd - u) * (i_cmd - u)
                    f0 = damper_force(dkind, dplant, st[iz], st[iy], xd, vd, imin)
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
                rec[m + R_Z, rk] = st[iz]
                rec[m + R_AG, rk] = ag
                rec[m + R_Y, rk] = st[iy]
        if k == n_steps:
            break
        _integrate(k, dt, n_sub, rk_h, kd, n, st, cs, p, Bf, Bg, w, dkind, dplant, rp, ci, cv, kind, exc, table, work,
                   wd)


@nb.njit(cache=True, parallel=True)
def run_batch(n_steps, dt, n_sub, rk_h, n, P, KG, S0, A, Bf, Bg, w, dkind, dpar, DP, NSD, IMP, rp, ci, cv, inv, ref, H,
              wmax, EXC, table, WIN, peaks, sq, mx, stats, MSQ, rec, rec_idx, dec):
    """Simulate scenario ``b`` of the batch with parameter row ``P[b]``, plant ``DP[b]``, sensor noise ``NSD[b]``
    and imperfections ``IMP[b]`` etc. (numba ``prange`` over ``b``); ``dpar`` is the controllers' damper model."""
    B = P.shape[0]
    for b in nb.prange(B):
        ri = rec_idx[b]
        do_rec = ri >= 0
        r = rec[ri] if do_rec else rec[0]
        _scenario(n_steps[b], dt, n_sub, rk_h, n, P[b], KG[b], S0[b], A, Bf, Bg, w, dkind, dpar, DP[b], NSD[b], IMP[b],
                  rp, ci, cv, inv, ref, H, wmax, int(EXC[b, X_KIND]), EXC[b], table, WIN[b], peaks[b], sq[b], mx[b],
                  stats[b], MSQ[b], r, dec, do_rec)

"""Codes and slot layouts of the compiled closed-loop kernel (:mod:`sysid.control.kernel`).

The Python layer builds plain float/int arrays in these layouts; nothing else crosses the boundary.
Every name below is a module constant (an ``int`` code or slot index), read by the ``@njit`` functions as a
compile-time global.

Codes
-----
Desired-force law (``LAW_*``, parameter slot ``P_LAW``):
    ``LAW_NONE`` no force, ``LAW_VISCOUS`` ``c xdot``, ``LAW_FNS`` the F+NS law
    ``(g/2)(Ahat sgn(xdot) - x)`` (:func:`sysid.models.reference.fns_normalised_scalar`), ``LAW_REFNN``
    ``g`` times the reference network, ``LAW_LQR`` ``-K s`` (an LQR gain, or the Lyapunov switching row
    ``K = B^T P``), ``LAW_ABS_VISCOUS`` ``c (xdot_d + (sum w) xdot_g)`` (the damper's velocity with the ground
    velocity ``CS_VG`` added when the damper is anchored to the ground: the absolute velocity of floor 1 for the
    reference frame), ``LAW_MHF`` ``g |x(t_r)| sgn(xdot)`` (modulated homogeneous friction, ``t_r`` the last
    velocity reversal, ``CS_XREV``), ``LAW_LQR_KF`` ``-K xhat`` with ``xhat`` the state estimated by a
    Kalman filter from the floors' absolute accelerations, the damper displacement and the measured damper force
    (the gain row ``kg``: :data:`kf_row_length`).
Realisation (``REAL_*``, slot ``P_REAL``):
    ``REAL_FORCE_CONT`` ideal force acting continuously (``c xdot``), ``REAL_FORCE_ZOH`` ideal force held
    between samples; the MR damper (every code ``>= REAL_MR_CONST``) at a constant current
    (``REAL_MR_CONST``), through the inverse network (``REAL_MR_NN``), the exact inverse
    (``REAL_MR_EXACT``), on/off clipped-optimal switching ``i_max H((f_des - f) f)`` (``REAL_MR_CLIPPED``) or
    on/off sign switching ``i_max H(f_des f)`` (``REAL_MR_SIGN``: Lyapunov, bang-bang, maximum energy
    dissipation; ``f_des`` is then a switching function with the units of a force, not a force to track).
Amplitude estimate of the F+NS law (``AMP_*``, slot ``P_AMP``):
    ``AMP_PEAK`` the last local peak of ``|x|`` (previous or current half-cycle), ``AMP_ENERGY``
    ``sqrt(x^2 + (xdot/omega)^2)`` (:func:`sysid.models.reference.energy_amplitude_scalar`).
Damper model (``DM_*``, the ``dkind`` argument): ``DM_CLASSIC`` the paper's simplified Bouc-Wen model,
``DM_SPENCER`` the Spencer et al. (1997) model with its internal displacement ``y``.
Excitation kind (``EXC_*``, slot ``X_KIND`` of the excitation row):
    ``EXC_HARMONIC`` ``a sin(omega t + phase)`` evaluated exactly, ``EXC_SAMPLED`` a row of the table of
    sampled records, linear between samples (0 after its end).
Activation of a packed network: the codes of :data:`sysid.models.activations.CODES` (name -> code),
evaluated by :func:`sysid.models.activations.act_scalar`. Input transform (``TR_*``): :data:`TRANSFORMS`
(name -> code).

Layouts
-------
Parameter row of a controller (``P_*``, length ``P_LEN``)::

    P_LAW    law code              P_REAL   realisation code
    P_C      viscous c [N s/m]     P_G      F+NS gain g [N/m]
    P_AMP    amplitude code        P_OMEGA  frequency of the energy estimate [rad/s]
    P_I      constant current [A]  P_IMAX   current limit: the top of the command range unless the controller
                                   sets a lower one (the "on" level of clipped-optimal) [A]
    P_LAGC   1: invert the current filter too (exact inverse), 0: not
    P_IMIN   bottom of the command range (the "off" level: no network output, no exact-inverse root and no
             clipped-optimal command goes below it) [A]
    P_STICK  1: the ideal F+NS force (``LAW_FNS`` held by ``REAL_FORCE_ZOH``) has stick-slip logic: its friction
             element, of capacity ``(g/2) Ahat``, holds the damper still whenever the force that stops the
             damper's relative velocity within the interval lies within it (:func:`~sysid.control.kernel.control_step`)

Currents are in the plant's command unit (A, or V for a voltage-commanded damper).

Damper parameter vector: the model's ``to_vector()``. Classic (``BW_*``):
``[aa, ab, ac, ad, c0a, c0b, eta, gamma, beta, A, n]``; Spencer (``SP_*``):
``[aa, ab, ac, c0a, c0b, c1a, c1b, k0, k1, x0, gamma, gamma_exp, beta, beta_exp, A, n, eta]``
(:class:`~sysid.models.bouc_wen.ClassicBoucWen`, :class:`~sysid.models.bouc_wen.SpencerBoucWen`).

Simulation state (length ``2n + N_DAMPER_STATES``): relative floor displacements ``x_1..x_n`` [m] and
velocities [m/s], then the damper states at ``2n + SX_Z`` (the Bouc-Wen ``z``), ``2n + SX_Y`` (the Spencer
model's internal displacement ``y`` [m]; unused, 0, for the classic model), ``2n + SX_U`` (the effective
current ``u``, advanced exactly by its first-order filter, not by the RK4 stages) and ``2n + SX_D`` (the current
driver's output ``i_d``: with a finite driver rate ``omega_d`` (``IM_DRIVER``) the command reaches the damper's
filter through ``i_d' = -omega_d (i_d - i)``, both lags advanced exactly; with the ideal driver ``i_d = i``).

Plant and model: the damper the frame carries (the *plant*: one parameter row per scenario, ``DP[b]``) may
differ from the controller's model of it (``dpar``: the model the exact inverse solves and whose eta its lag
compensation inverts). They are equal in the nominal loop; the mismatch study draws plants around the model.

Integration: between two controller samples the frame, ``z`` (and ``y``) are advanced by classical RK4 with
``max(n_sub, ceil(lambda dt / rk_h))`` equal substeps, ``lambda`` the damper's stiffest rate at the start of
the interval (:func:`_damper_rate`), so stiff identified dampers get the substeps they need while the
paper's Table 1 damper on the reference case keeps ``n_sub`` (its rate stays under ``n_sub rk_h / dt``).

Controller state (``CS_*``, length ``CS_LEN``)::

    CS_PEAK  peak |x| of the previous half-cycle [m]   CS_AX1  peak |x| of the current half-cycle [m]
    CS_AX2   sign of x at the last sample              CS_FZ   held ideal force [N]
    CS_I     held commanded current [A]                CS_FDES desired force at this sample [N]
    CS_FMEAS measured (realised) force at this sample [N]
    CS_VG    ground velocity [m/s]: the trapezoidal integral of the ground acceleration at the controller
             samples, from rest at t = 0 (updated by the scenario loop before each controller step)
    CS_XREV  |x_d| at the last reversal of the measured damper velocity [m] (0 before the first)
    CS_VSGN  sign of the measured damper velocity at the last sample (0 before the first nonzero one)

Measured channels (``MS_*``, length ``N_MS_FIXED + 2n``; the layout of the sensor-noise row ``NSD[b]`` and of
the channel sums of squares ``MSQ[b]``): ``MS_XD`` damper displacement [m], ``MS_VD`` damper velocity [m/s],
``MS_F`` damper force [N], then from ``MS_STATE`` the ``2n`` states ``x_1..x_n`` [m], ``xdot_1..xdot_n`` [m/s]
(read by a full-state law, ``LAW_LQR``); for the Kalman-filter law (``LAW_LQR_KF``) the last ``n`` of them are
the floors' absolute accelerations ``a_1..a_n`` [m/s^2] instead (its accelerometers; the first ``n`` unread).
``MSQ`` accumulates the squares of the *true* channels over the
window (the noise levels of the robustness study are fractions of their RMS).

Imperfection row of a scenario (``IM_*``, length ``IM_LEN``)::

    IM_DELAY   computation delay d [controller samples]: the command computed at sample k is applied from
               sample k + d (the off level, or no force, before sample d); 0: none
    IM_DRIVER  current-driver rate omega_d [1/s]: a first-order lag of the command before the damper's own
               current filter; inf: ideal driver
    IM_SEED    seed of the sensor noise (an integer below 2^53)

Sensor noise: white and Gaussian at the controller rate with the standard deviations of ``NSD[b]``; when any is
positive, every channel the law reads gets a draw at every sample, in layout order (the ``N_MS_FIXED`` damper
channels, and for a full-state or Kalman-filter law the ``2n`` further channels too), from a SplitMix64 stream
seeded by ``IM_SEED`` (:func:`_splitmix64`; Box-Muller normals in pairs, :func:`normal_stream`), so a seed gives
the same run whatever thread simulates the scenario. The controller reads the noisy channels (laws, networks, the
dissipativity test, the exact inverse's motion, clipped-optimal's force); the exact inverse keeps the damper's
true hysteretic state (an ideal observer); the plant, the statistics and the recorded outputs see the true values.
Zero noise, zero delay and the ideal driver run exactly the operations of the nominal loop.

Signal history (``CH_*`` rows, a ring buffer of ``H`` samples per row): damper displacement ``CH_X`` [m],
velocity ``CH_V`` [m/s], desired force ``CH_F`` [N], measured force ``CH_FMEAS`` [N], and the past outputs
of the inverse (``CH_SELF_INV``, the current [A]) and reference (``CH_SELF_REF``, ``f_ref / g`` [m]) networks.

Packed network (:class:`PackedPolicy`, the tuple ``(sizes, w, b, chan, delay, tabs, scale, shift, misc)``):
layer sizes ``[n_features, hidden..., 1]``; weights row-major per layer ``(out, in)`` concatenated; biases
concatenated; per feature its history row, delay [controller samples] and transform code; the input
normalisation ``val * scale - shift``; ``misc`` (``M_*``): hidden and output activation codes, ``1 / y_scale``,
``y_shift`` and the output clip ``[lo, hi]``.

Excitation row (``X_*``): ``X_KIND``, then for a harmonic ``X_AMP`` [m/s^2], ``X_OMEGA`` [rad/s], ``X_PHASE``
[rad]; for a sampled record ``X_ROW``, its row in the table (``X_ROW == X_AMP``: the slot is shared).
Window row (``W_*``): ``W_T0``, ``W_T1`` (measurement window ``[t0, t1)`` [s]) and ``W_PERIOD`` (cycle length
of the per-cycle peaks [s], 0 for none).

Damper statistics over the window (``S_*``, length ``N_STATS``; sums unless named max)::

    S_N       samples                S_F2    f^2                  S_FMAX   max |f|
    S_FD2     f_des^2                S_ERR2  (f - f_des)^2        S_I      i
    S_IMAX    max i                  S_NSAT  samples at i_max     S_NZERO  samples at the off level
    S_NNONDISS  f_des xdot < 0       S_NFLOOR  dissipative f_des below the off-command force
    S_LAG2    (i - u)^2              S_U     u                    S_ENERGY  f xdot dt [J]
    S_XDMAX   max |x_d|              S_VDMAX max |v_d|            S_NFNEG  f xdot < 0
    S_I2      i^2

Recorded channels (``R_*``) after the ``2n`` floor channels (``x_1..x_n``, then the absolute accelerations):
damper displacement, velocity, force, desired force, commanded current, effective current, ``z`` and the
ground acceleration and the Spencer internal displacement ``y``; ``N_REC_EXTRA`` of them.
"""

from __future__ import annotations

# ------------------------------------------------------------------ codes
LAW_NONE, LAW_VISCOUS, LAW_FNS, LAW_REFNN, LAW_LQR, LAW_ABS_VISCOUS, LAW_MHF, LAW_LQR_KF = 0, 1, 2, 3, 4, 5, 6, 7
(REAL_FORCE_CONT, REAL_FORCE_ZOH, REAL_MR_CONST, REAL_MR_NN, REAL_MR_EXACT, REAL_MR_CLIPPED,
 REAL_MR_SIGN) = 0, 1, 2, 3, 4, 5, 6
AMP_PEAK, AMP_ENERGY = 0, 1
EXC_HARMONIC, EXC_SAMPLED = 0, 1
DM_CLASSIC, DM_SPENCER = 0, 1
TR_NONE, TR_ABS, TR_SGN = 0, 1, 2
#: input transform name -> code
TRANSFORMS: dict[str | None, int] = {None: TR_NONE, "none": TR_NONE, "identity": TR_NONE, "abs": TR_ABS,
                                     "sgn": TR_SGN}

# ------------------------------------------------------------------ layouts
P_LAW, P_REAL, P_C, P_G, P_AMP, P_OMEGA, P_I, P_IMAX, P_LAGC, P_IMIN, P_STICK = range(11)
P_LEN = 11

BW_AA, BW_AB, BW_AC, BW_AD, BW_C0A, BW_C0B, BW_ETA, BW_GAMMA, BW_BETA, BW_A, BW_N = range(11)
(SP_AA, SP_AB, SP_AC, SP_C0A, SP_C0B, SP_C1A, SP_C1B, SP_K0, SP_K1, SP_X0, SP_GAMMA, SP_GAMMA_EXP, SP_BETA,
 SP_BETA_EXP, SP_A, SP_N, SP_ETA) = range(17)

SX_Z, SX_Y, SX_U, SX_D = 0, 1, 2, 3
N_DAMPER_STATES = 4

CS_PEAK, CS_AX1, CS_AX2, CS_FZ, CS_I, CS_FDES, CS_FMEAS, CS_VG, CS_XREV, CS_VSGN = range(10)
CS_LEN = 10

CH_X, CH_V, CH_F, CH_FMEAS, CH_SELF_INV, CH_SELF_REF = range(6)
N_CHANNELS = 6

M_ACT, M_OUT_ACT, M_YSCALE_INV, M_YSHIFT, M_LO, M_HI = range(6)
M_LEN = 6

X_KIND, X_AMP, X_OMEGA, X_PHASE = range(4)
X_ROW = X_AMP
X_LEN = 4

W_T0, W_T1, W_PERIOD = range(3)
W_LEN = 3

(S_N, S_F2, S_FMAX, S_FD2, S_ERR2, S_I, S_IMAX, S_NSAT, S_NZERO, S_NNONDISS, S_NFLOOR, S_LAG2, S_U,
 S_ENERGY, S_XDMAX, S_VDMAX, S_NFNEG, S_I2) = range(18)
N_STATS = 18

R_XD, R_VD, R_F, R_FDES, R_I, R_U, R_Z, R_AG, R_Y = range(9)
N_REC_EXTRA = 9

MS_XD, MS_VD, MS_F = range(3)
MS_STATE = 3
N_MS_FIXED = 3

IM_DELAY, IM_DRIVER, IM_SEED = range(3)
IM_LEN = 3



def kf_row_length(n: int) -> int:
    """Length of the gain row of ``LAW_LQR_KF`` for ``n`` floors: ``K`` (``2n``), then the observer's discrete
    transition ``Ao`` (``2n x 2n``, row-major) and input matrix ``Bo`` (``2n x (2 + n)``, row-major) on the held
    inputs ``[f, a_1..a_n, x_d]``: ``xhat(k+1) = Ao xhat(k) + Bo u(k)``."""
    return 2 * n + 4 * n * n + 2 * n * (n + 2)

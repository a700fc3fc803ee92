"""Closed-loop simulation of a shear frame with an MR damper (or an ideal force) and a sampled controller.

Model
-----
The frame (:class:`~sysid.control.structure.ShearFrame`) in first-order form ``s' = A s + B_f f + B_g ag``
with ``s = [x, xdot]`` relative to the ground, the damper force ``f`` acting as ``-w f``, coupled to an MR
damper (the plant, :class:`~sysid.control.plant.Plant`: by default the paper's Table 1 damper, or any joint
Bouc-Wen fit). The classic model (:class:`~sysid.models.bouc_wen.ClassicBoucWen`)::

    f    = alpha(u) z + c0(u) xd              xd = w^T xdot (damper velocity)
    zdot = -gamma |xd| z |z|^(n-1) - beta xd |z|^n + A xd
    udot = -eta (u - i)

or the Spencer et al. (1997) model (:class:`~sysid.models.bouc_wen.SpencerBoucWen`) with its internal
displacement ``y`` as a further state (``x_d = w^T x``)::

    ydot = (alpha(u) z + k0 (x_d - y) + c0(u) xd) / (c0(u) + c1(u))
    zdot = -gamma(u) |xd - ydot| z |z|^(n-1) - beta(u) (xd - ydot) |z|^n + A (xd - ydot)
    f    = c1(u) ydot + k1 (x_d - x0)

Timing
------
The controller samples the state every ``dt`` (default 1 ms, 1 kHz; the evaluation runs it at the networks' own
sample rate), computes the command (a current ``i`` or an ideal force) and holds it until the next sample
(zero-order hold, no computation delay; an :class:`~sysid.control.imperfections.Imperfections` on a scenario
adds sensor noise, a computation delay and a current-driver lag). Between samples the frame and the damper
states are integrated together by classical RK4 with ``max(n_sub, ceil(lambda dt / rk_h))`` equal substeps
(default ``n_sub = 4``, i.e. 0.25 ms, and ``rk_h = 0.25``), where ``lambda`` bounds the damper's stiffest rate
at the start of the interval (:mod:`sysid.control.kernel`); the effective current ``u`` follows its filter
exactly, ``u(t) = i + (u_k - i) e^{-eta (t-t_k)}``. For the Table 1 damper on the reference frame the stiffest
rates are ``(beta + gamma)|xd|`` (about 60-100 1/s at 0.1 m/s), the pre-yield damper stiffness ``A alpha(u)`` on
floor 1 (up to about 90 rad/s at 2 A) and the frame's top mode (50 rad/s), so ``n_sub`` governs and
``lambda h <= 0.025``, far inside RK4's stability limit. An identified Spencer model is far stiffer (its
``gamma`` of order 1e4 1/m^2 gives rates of thousands per second) and gets more substeps. The tests check
convergence by step halving and against ``solve_ivp``. Harmonic ground acceleration is evaluated exactly at the
RK stages; a sampled record is interpolated linearly between its samples.

Outputs at each sample ``t_k`` (after the command): relative floor displacements ``x_j``, absolute floor
accelerations ``a_j = xdd_j + ag``, and the damper's displacement, velocity, force ``f(t_k)``, desired
force, commanded and effective current, ``z`` and (Spencer) ``y``.

Scenarios
---------
A :class:`Scenario` is one controller under one excitation with a measurement window. :meth:`ClosedLoop.run`
simulates many in parallel (numba ``prange`` over scenarios) and accumulates the metrics inside the kernel
(per-cycle peaks, sums of squares, damper statistics), so long sweeps need no stored time histories;
scenarios with ``record=True`` also return their full response. A scenario may carry its own damper
(``plant``: the frame's damper differs from the controllers' model, which stays the loop's; the mismatch
study) and its :class:`~sysid.control.imperfections.Imperfections`. Scenarios of one call that ask for the same
simulation (every input the kernel reads equal: the controller's parameter row and gains, both networks' packed
weights, the damper, the imperfections, the initial state, the excitation, duration and window; a loop-tuned pair
whose tuning kept its loop-trained weights, under another name) are simulated once, and each gets its own copy
of the result.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from sysid._errors import DataError
from sysid.control import kernel_layout as KL
from sysid.control.controllers import Controller
from sysid.control.excitation import Excitation, Harmonic, SampledExcitation
from sysid.control.imperfections import Imperfections
from sysid.control.kernel import PackedPolicy, control_step, run_batch
from sysid.control.plant import Plant, as_plant
from sysid.control.policy import MLPPolicy
from sysid.control.structure import ShearFrame, reference_frame
from sysid.models.bouc_wen import RK_H, ClassicBoucWen, SpencerBoucWen

__all__ = [
    "ClosedLoop",
    "ClosedLoopResponse",
    "Scenario",
    "ScenarioResult",
    "harmonic_scenario",
    "random_scenario",
    "simulate_solve_ivp",
]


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
        starts with ``z = 0``, ``u = 0`` (its current filter's state; with no filter ``u`` follows the first
        command) and, for a Spencer plant, the internal displacement ``y`` at the damper's initial displacement.
    plant : ClassicBoucWen or SpencerBoucWen, optional
        The damper the frame carries in this scenario, of the loop's model class; default the loop's plant.
        The controllers keep the loop's model (the exact inverse solves it) and the command range.
    imperfections : Imperfections, optional
        Sensor noise, computation delay and driver lag; default none (the nominal loop).
    """

    controller: Controller
    excitation: Excitation
    duration: float
    window: tuple[float, float]
    period: float = 0.0
    record: bool = False
    label: str = ""
    initial: np.ndarray | None = None
    plant: ClassicBoucWen | SpencerBoucWen | None = None
    imperfections: Imperfections | None = None


def harmonic_scenario(controller: Controller, excitation: Harmonic, *, n_transient: int = 40,
                      n_measure: int = 20, record: bool = False, label: str = "",
                      plant: ClassicBoucWen | SpencerBoucWen | None = None,
                      imperfections: Imperfections | None = None,
                      initial: np.ndarray | None = None) -> Scenario:
    """Steady-state harmonic scenario: ``n_transient`` cycles from rest (or from ``initial``), then ``n_measure``
    measured cycles.

    Parameters
    ----------
    controller : Controller
    excitation : Harmonic
    n_transient : int
        Cycles discarded as the transient (docs/method.md section 6 asks for at least 20).
    n_measure : int
        Measured cycles.
    record : bool
    label : str
    plant, imperfections, initial
        See :class:`Scenario` (:meth:`ClosedLoop.periodic_state` gives the bare frame's periodic orbit).
    """
    if not isinstance(excitation, Harmonic):
        raise DataError(f"harmonic_scenario needs a Harmonic excitation, got {type(excitation).__name__}")
    if n_transient < 0 or n_measure < 1:
        raise DataError(f"n_transient = {n_transient}, n_measure = {n_measure}: need >= 0 and >= 1 cycles")
    T = excitation.period
    t1 = (n_transient + n_measure) * T
    return Scenario(controller, excitation, t1, (n_transient * T, t1), T, record, label or excitation.name,
                    initial=initial, plant=plant, imperfections=imperfections)


def random_scenario(controller: Controller, excitation: SampledExcitation, *, t_transient: float = 5.0,
                    record: bool = False, label: str = "", plant: ClassicBoucWen | SpencerBoucWen | None = None,
                    imperfections: Imperfections | None = None) -> Scenario:
    """Scenario over a whole sampled record, measured after ``t_transient`` [s] (``plant``, ``imperfections``:
    see :class:`Scenario`)."""
    if not isinstance(excitation, SampledExcitation):
        raise DataError(f"random_scenario needs a SampledExcitation, got {type(excitation).__name__}")
    if not 0 <= t_transient < excitation.duration:
        raise DataError(f"t_transient = {t_transient} s must lie within the record ({excitation.duration:.1f} s)")
    return Scenario(controller, excitation, excitation.duration, (t_transient, excitation.duration + 1e-9), 0.0,
                    record, label or excitation.name, plant=plant, imperfections=imperfections)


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
    y : ndarray, shape (N,) or None
        Internal displacement of a Spencer plant [m] (None for the classic model).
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
    y: np.ndarray | None = None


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
        Damper statistics over the window (see :func:`sysid.control.response.damper_stats`).
    response : ClosedLoopResponse or None
    n_floors : int
    command_unit : str
        The plant's command unit (A or V), for the description.
    channel_rms : ndarray, shape (3 + 2n,) or None
        RMS over the window of the true channels a controller can read (kernel ``MS_*`` layout): damper
        displacement [m], velocity [m/s] and force [N], then the floor displacements and velocities (for the
        Kalman-filter clipped-optimal, the floors' absolute accelerations [m/s^2] in place of the velocities);
        the scale of :meth:`~sysid.control.imperfections.Imperfections.relative` noise.
    """

    scenario: Scenario
    peaks: np.ndarray
    rms: np.ndarray
    maxabs: np.ndarray
    stats: dict
    response: ClosedLoopResponse | None = None
    n_floors: int = field(default=5)
    command_unit: str = "A"
    channel_rms: np.ndarray | None = None

    def metrics(self) -> dict:
        """Response measures: see :func:`sysid.control.response.summarize`."""
        from sysid.control.response import summarize

        return summarize(self)

    def copy_for(self, scenario: Scenario) -> ScenarioResult:
        """This result as the result of ``scenario``, a scenario with the same simulation (its own arrays; the
        response only if ``scenario`` records it)."""
        resp = None
        if scenario.record and self.response is not None:
            resp = ClosedLoopResponse(**{k: None if v is None else np.array(v, copy=True)
                                         for k, v in vars(self.response).items()})
        return ScenarioResult(scenario=scenario, peaks=self.peaks.copy(), rms=self.rms.copy(),
                              maxabs=self.maxabs.copy(), stats=copy.deepcopy(self.stats), response=resp,
                              n_floors=self.n_floors, command_unit=self.command_unit,
                              channel_rms=None if self.channel_rms is None else self.channel_rms.copy())


class ClosedLoop:
    """A frame, an MR damper (the plant) and the controller timing: simulates :class:`Scenario` batches.

    Parameters
    ----------
    frame : ShearFrame, optional
        Default :func:`~sysid.control.structure.reference_frame`.
    damper : Plant, ClassicBoucWen, SpencerBoucWen or str, optional
        The plant: default the paper's Table 1 damper (0-2 A); a :class:`~sysid.control.plant.Plant`; a model
        folder (:func:`~sysid.control.plant.load_plant`); or a bare model with ``command_range``.
    dt : float
        Controller interval [s] (default 1 ms).
    n_sub : int
        Least RK4 substeps per controller interval (default 4: 0.25 ms at 1 kHz).
    rk_h : float
        Largest ``lambda h`` of a substep for the damper's stiffest rate ``lambda`` (default 0.25, the damper
        simulator's); smaller is more accurate.
    command_range : (float, float), optional
        Command range of a bare damper model [A or V].
    command_unit : {"A", "V"}
        Unit of ``command_range``.
    """

    def __init__(self, frame: ShearFrame | None = None,
                 damper: Plant | ClassicBoucWen | SpencerBoucWen | str | None = None, *,
                 dt: float = 1e-3, n_sub: int = 4, rk_h: float = RK_H,
                 command_range: tuple[float, float] | None = None, command_unit: str = "A") -> None:
        self.frame = reference_frame() if frame is None else frame
        self.plant = as_plant(damper, command_range, command_unit)
        self.damper = self.plant.model
        if not (dt > 0 and math.isfinite(dt)):
            raise DataError(f"dt = {dt}: the controller interval must be positive [s]")
        if int(n_sub) < 1:
            raise DataError(f"n_sub = {n_sub}: need at least one RK4 substep per interval")
        if not (rk_h > 0 and math.isfinite(rk_h)):
            raise DataError(f"rk_h = {rk_h}: the largest lambda*h of a substep must be positive")
        self.dt = float(dt)
        self.n_sub = int(n_sub)
        self.rk_h = float(rk_h)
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
        for idx, sc in enumerate(scenarios):
            if not isinstance(sc, Scenario):
                raise DataError(f"scenario {idx} is a {type(sc).__name__}; build it with harmonic_scenario()")
        # the same simulation asked twice (a loop-tuned pair whose tuning kept its loop-trained weights, say) runs
        # once: every input the kernel reads is in the key
        rep = self._representatives(scenarios)
        # one kernel call per compatible set of networks (controllers without a network join any group)
        groups: list[dict] = []
        for idx, sc in enumerate(scenarios):
            if rep[idx] != idx:
                continue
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
        for idx, r in enumerate(rep):
            if r != idx:
                out[idx] = out[r].copy_for(scenarios[idx])  # type: ignore[union-attr]
        return out  # type: ignore[return-value]

    def _representatives(self, scenarios: list[Scenario]) -> list[int]:
        """For each scenario the index of the one simulated for it: the first with the same kernel inputs
        (controller parameter row and gains, both networks' packed weights, damper, imperfections, initial
        state, excitation, duration and window), preferring one that records its response."""
        n, dt, rng = self.frame.n, self.dt, self.plant.command_range
        memo: dict[int, bytes] = {}

        def digest(obj: object, make) -> bytes:
            if id(obj) not in memo:
                h = hashlib.sha256()
                for a in make():
                    h.update(np.ascontiguousarray(a).tobytes())
                memo[id(obj)] = h.digest()
            return memo[id(obj)]

        def net(pol: MLPPolicy | None, channel: int) -> bytes:
            if pol is None:
                return b""
            return digest(pol, lambda: [np.asarray(a) for a in self._pack_policy(pol, channel).astuple()])

        def excitation(ex: Excitation) -> object:
            if isinstance(ex, Harmonic):
                return ("harmonic", ex.amplitude, ex.omega, ex.phase)
            if isinstance(ex, SampledExcitation):
                return ("sampled", ex.dt, digest(ex, lambda: [np.asarray(ex.ag, dtype=float)]))
            return ("object", id(ex))

        groups: dict[tuple, list[int]] = {}
        rep = list(range(len(scenarios)))
        for idx, sc in enumerate(scenarios):
            c, imp = sc.controller, sc.imperfections
            if imp is not None and not isinstance(imp, Imperfections):
                continue  # refused with its message by the kernel call
            key = (type(c), c.param_row(self.omega1, rng).tobytes(), np.asarray(c.kernel_gain(n, dt)).tobytes(),
                   net(c.inverse, KL.CH_SELF_INV), net(c.reference, KL.CH_SELF_REF),
                   None if sc.plant is None else (type(sc.plant), sc.plant.to_vector().tobytes()),
                   None if imp is None else (imp.row().tobytes(), imp.noise_row(n).tobytes()),
                   None if sc.initial is None else np.asarray(sc.initial, dtype=float).tobytes(),
                   excitation(sc.excitation), float(sc.duration), tuple(map(float, sc.window)), float(sc.period))
            groups.setdefault(key, []).append(idx)
        for same in groups.values():
            j = next((k for k in same if scenarios[k].record), same[0])
            for k in same:
                rep[k] = j
        return rep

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

    def periodic_state(self, excitation: Harmonic) -> np.ndarray:
        """The bare frame's state at ``t = 0`` on its periodic orbit under ``excitation`` (no damper force).

        With ``ag = a sin(omega t + phase)`` and the frame's ``s' = A s + B_g ag``, the steady response is
        ``s(t) = Im(S exp(i omega t))`` with ``(i omega I - A) S = B_g a exp(i phase)``; the returned
        ``Im(S)`` [m, m/s], as :class:`Scenario` ``initial``, starts the frame without a start-up transient
        (what is left is the integrator's error, of order ``(omega h)^4`` relative).

        Parameters
        ----------
        excitation : Harmonic

        Returns
        -------
        numpy.ndarray, shape (2n,)
            Relative floor displacements and velocities ``[x, xdot]`` [m, m/s].
        """
        if not isinstance(excitation, Harmonic):
            raise DataError(f"periodic_state needs a Harmonic excitation, got {type(excitation).__name__}")
        a = float(excitation.amplitude) * np.exp(1j * float(excitation.phase))
        m = 1j * float(excitation.omega) * np.eye(self._A.shape[0]) - self._A
        return np.linalg.solve(m, self._Bg * a).imag.copy()

    # ------------------------------------------------------------------ internals
    def _pack_policy(self, pol: MLPPolicy | None, self_channel: int) -> PackedPolicy:
        return PackedPolicy.empty() if pol is None else pol.pack(self.dt, self_channel)

    def _run_group(self, scs: list[Scenario], record_every: int, inverse: MLPPolicy | None,
                   reference: MLPPolicy | None) -> list[ScenarioResult]:
        n = self.frame.n
        dt = self.dt
        c0 = scs[0].controller
        inv = self._pack_policy(inverse, KL.CH_SELF_INV)
        ref = self._pack_policy(reference, KL.CH_SELF_REF)
        H = max(inv.max_delay, ref.max_delay) + 1
        wmax = int(max(inv.sizes.max(), ref.sizes.max()))
        B = len(scs)
        rng = self.plant.command_range
        P = np.empty((B, len(c0.param_row(self.omega1, rng))))
        gains = [sc.controller.kernel_gain(n, dt) for sc in scs]
        KG = np.zeros((B, max(g.size for g in gains)))
        S0 = np.zeros((B, 2 * n))
        EXC = np.zeros((B, KL.X_LEN))
        WIN = np.zeros((B, KL.W_LEN))
        DP = np.empty((B, self._dpar.size))
        NSD = np.zeros((B, KL.N_MS_FIXED + 2 * n))
        IMP = Imperfections().row()[None, :].repeat(B, axis=0)
        n_steps = np.empty(B, dtype=np.int64)
        tables = []
        ncyc = 1
        for b, sc in enumerate(scs):
            ctl = sc.controller
            P[b] = ctl.param_row(self.omega1, rng)
            KG[b, : gains[b].size] = gains[b]
            if sc.plant is None:
                DP[b] = self._dpar
            else:
                if type(sc.plant) is not type(self.damper):
                    raise DataError(f"scenario {sc.label!r}: its plant is a {type(sc.plant).__name__} but the loop's "
                                    f"damper model is a {type(self.damper).__name__}; draw plants of the loop's class")
                DP[b] = sc.plant.to_vector()
            if sc.imperfections is not None:
                if not isinstance(sc.imperfections, Imperfections):
                    raise DataError(f"scenario {sc.label!r}: imperfections must be an Imperfections, got "
                                    f"{type(sc.imperfections).__name__}")
                NSD[b] = sc.imperfections.noise_row(n)
                IMP[b] = sc.imperfections.row()
            if sc.initial is not None:
                s0 = np.asarray(sc.initial, dtype=float).ravel()
                if s0.size != 2 * n or not np.all(np.isfinite(s0)):
                    raise DataError(f"scenario {sc.label!r}: initial state needs {2 * n} finite values [x, xdot]")
                S0[b] = s0
            ex = sc.excitation
            if isinstance(ex, Harmonic):
                EXC[b, KL.X_KIND], EXC[b, KL.X_AMP], EXC[b, KL.X_OMEGA], EXC[b, KL.X_PHASE] = (
                    KL.EXC_HARMONIC, ex.amplitude, ex.omega, ex.phase)
            elif isinstance(ex, SampledExcitation):
                if abs(ex.dt - dt) > 1e-9 * dt:
                    raise DataError(
                        f"{ex.name}: sampled at dt = {ex.dt:g} s but the controller interval is {dt:g} s; "
                        f"generate the record at the controller rate"
                    )
                EXC[b, KL.X_KIND], EXC[b, KL.X_ROW] = KL.EXC_SAMPLED, float(len(tables))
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
        rec = np.zeros((max(len(rec_sc), 1), 2 * n + KL.N_REC_EXTRA, nrec))
        peaks = np.zeros((B, 2 * n, ncyc))
        sq = np.zeros((B, 2 * n))
        mx = np.zeros((B, 2 * n))
        stats = np.zeros((B, KL.N_STATS))
        MSQ = np.zeros((B, KL.N_MS_FIXED + 2 * n))
        run_batch(n_steps, dt, self.n_sub, self.rk_h, n, P, KG, S0, self._A, self._Bf, self._Bg, self._w,
                  self.plant.kind, self._dpar, DP, NSD, IMP, self._rp, self._ci, self._cv,
                  inv.astuple(), ref.astuple(), H, wmax, EXC, table, WIN, peaks, sq, mx, stats, MSQ, rec, rec_idx, dec)
        results = []
        for b, sc in enumerate(scs):
            st = stats[b]
            cnt = max(st[KL.S_N], 1.0)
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
                    damper_x=r[m + KL.R_XD].copy(), damper_v=r[m + KL.R_VD].copy(), force=r[m + KL.R_F].copy(),
                    force_des=r[m + KL.R_FDES].copy(), current=r[m + KL.R_I].copy(), u=r[m + KL.R_U].copy(),
                    z=r[m + KL.R_Z].copy(), ag=r[m + KL.R_AG].copy(),
                    y=r[m + KL.R_Y].copy() if self.plant.kind == KL.DM_SPENCER else None,
                )
            results.append(ScenarioResult(
                scenario=sc, peaks=pk, rms=np.sqrt(sq[b] / cnt), maxabs=mx[b].copy(),
                stats=_stats_dict(st, sc.controller, dt), response=resp, n_floors=n,
                command_unit=self.plant.command_unit, channel_rms=np.sqrt(MSQ[b] / cnt),
            ))
        return results


def _stats_dict(st: np.ndarray, ctl: Controller, dt: float) -> dict:
    cnt = max(st[KL.S_N], 1.0)
    fd_rms = math.sqrt(st[KL.S_FD2] / cnt)
    d = {
        "samples": int(st[KL.S_N]),
        "force_rms": math.sqrt(st[KL.S_F2] / cnt),
        "force_max": float(st[KL.S_FMAX]),
        "force_des_rms": fd_rms,
        "tracking_error_rms": math.sqrt(st[KL.S_ERR2] / cnt),
        "tracking_error_rel": math.sqrt(st[KL.S_ERR2] / st[KL.S_FD2]) if st[KL.S_FD2] > 0 else None,
        "energy_dissipated": float(st[KL.S_ENERGY]),
        "power_mean": float(st[KL.S_ENERGY]) / (cnt * dt),
        "stroke_max": float(st[KL.S_XDMAX]),
        "velocity_max": float(st[KL.S_VDMAX]),
        "frac_force_nondissipative": st[KL.S_NFNEG] / cnt,
        "frac_fdes_nondissipative": st[KL.S_NNONDISS] / cnt,
    }
    if ctl.uses_damper:
        d.update({
            "current_mean": st[KL.S_I] / cnt,
            "current_rms": math.sqrt(st[KL.S_I2] / cnt),
            "current_max": float(st[KL.S_IMAX]),
            "u_mean": st[KL.S_U] / cnt,
            "frac_saturated": st[KL.S_NSAT] / cnt,
            "frac_zero_current": st[KL.S_NZERO] / cnt,
            "frac_below_0A_force": st[KL.S_NFLOOR] / cnt,
            "current_lag_rms": math.sqrt(st[KL.S_LAG2] / cnt),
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
    The nominal loop only: the loop's plant, ideal sensors, no delay, ideal driver.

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
    inv = loop._pack_policy(controller.inverse, KL.CH_SELF_INV)
    ref = loop._pack_policy(controller.reference, KL.CH_SELF_REF)
    H = max(inv.max_delay, ref.max_delay) + 1
    wmax = int(max(inv.sizes.max(), ref.sizes.max()))
    p = controller.param_row(loop.omega1, loop.plant.command_range)
    kg = np.ascontiguousarray(controller.kernel_gain(n, dt), dtype=float)
    st = np.zeros(2 * n + KL.N_DAMPER_STATES)
    if initial is not None:
        st[: 2 * n] = np.asarray(initial, dtype=float).ravel()
    cs = np.zeros(KL.CS_LEN)
    hist = np.zeros((KL.N_CHANNELS, H))
    ba, bb = np.zeros(wmax), np.zeros(wmax)
    meas, cbuf = np.zeros(KL.N_MS_FIXED + 2 * n), np.zeros(1)  # ideal sensors, no delay
    kf = np.zeros(5 * n + 2)
    m_ivp = 2 * n + KL.SX_D  # the frame and the damper states; the ideal driver has no state
    A, Bf, Bg, w, dpar = loop._A, loop._Bf, loop._Bg, loop._w, loop._dpar
    dkind = loop.plant.kind
    spencer = dkind == KL.DM_SPENCER
    iz, iy, iu = 2 * n + KL.SX_Z, 2 * n + KL.SX_Y, 2 * n + KL.SX_U
    if spencer:
        st[iy] = w @ st[:n]
    real = int(p[KL.P_REAL])
    is_mr = real >= KL.REAL_MR_CONST
    model = loop.damper
    eta = float(model.eta)
    if isinstance(excitation, Harmonic):
        def ag_of(t, k):
            return excitation.amplitude * math.sin(excitation.omega * t + excitation.phase)
    else:
        ag_tab = excitation.ag

        def ag_of(t, k):
            if k + 1 < ag_tab.size:
                return ag_tab[k] + (ag_tab[k + 1] - ag_tab[k]) * (t / dt - k)
            return ag_tab[k] if k < ag_tab.size else 0.0

    def zd(z, vr, g, b):
        az = abs(z)
        return -g * abs(vr) * z * az ** (model.n - 1.0) - b * vr * az**model.n + model.A * vr

    def damper(y, xdy, vdy):
        """Force and (zdot, ydot) of the plant in plain numpy (the kernel's equations written independently)."""
        z, u = y[iz], y[iu]
        if spencer:
            m = model
            al, c0, c1 = m.aa + u * (m.ab + u * m.ac), m.c0a + m.c0b * u, m.c1a + m.c1b * u
            ydot = (al * z + m.k0 * (xdy - y[iy]) + c0 * vdy) / (c0 + c1)
            g, b = m.gamma * math.exp(m.gamma_exp * u), m.beta * math.exp(m.beta_exp * u)
            return c1 * ydot + m.k1 * (xdy - m.x0), zd(z, vdy - ydot, g, b), ydot
        m = model
        f = (m.aa + u * (m.ab + u * (m.ac + u * m.ad))) * z + (m.c0a + m.c0b * u) * vdy
        return f, zd(z, vdy, m.gamma, m.beta), 0.0

    out = np.zeros((N + 1, 2 * n + KL.N_REC_EXTRA))
    invt, reft = inv.astuple(), ref.astuple()
    ag_prev = 0.0
    for k in range(N + 1):
        ag = ag_of(k * dt, k)
        if k > 0:  # the ground velocity a controller may read, as the kernel integrates it (trapezoid, from rest)
            cs[KL.CS_VG] += 0.5 * dt * (ag_prev + ag)
        ag_prev = ag
        xd, vd = control_step(k, dt, n, st, cs, hist, p, kg, w, dkind, dpar, invt, reft, ba, bb, dpar, meas, False,
                              cbuf, 0, A, Bf, Bg, ag, kf)
        f = cs[KL.CS_FMEAS]
        s = st[: 2 * n]
        out[k, :n] = s[:n]
        out[k, n : 2 * n] = A[n:] @ s + Bf[n:] * f + (Bg[n:] + 1.0) * ag
        m = 2 * n
        out[k, m + KL.R_XD], out[k, m + KL.R_VD], out[k, m + KL.R_F], out[k, m + KL.R_FDES] = xd, vd, f, cs[KL.CS_FDES]
        out[k, m + KL.R_I] = cs[KL.CS_I] if is_mr else 0.0
        out[k, m + KL.R_U] = st[iu] if is_mr else 0.0
        out[k, m + KL.R_Z] = st[iz]
        out[k, m + KL.R_AG] = ag
        out[k, m + KL.R_Y] = st[iy]
        if k == N:
            break
        i_cmd, fz, c = cs[KL.CS_I], cs[KL.CS_FZ], p[KL.P_C]

        def rhs(t, y, k=k, i_cmd=i_cmd, fz=fz, c=c):
            vdy = w @ y[n : 2 * n]
            dy = np.zeros_like(y)
            if real == KL.REAL_FORCE_CONT:
                ff = c * vdy
            elif real == KL.REAL_FORCE_ZOH:
                ff = fz
            else:
                ff, dy[iz], dy[iy] = damper(y, w @ y[:n], vdy)
                dy[iu] = -eta * (y[iu] - i_cmd) if np.isfinite(eta) else 0.0
            dy[: 2 * n] = A @ y[: 2 * n] + Bf * ff + Bg * ag_of(t, k)
            return dy

        if is_mr and not np.isfinite(eta):
            st[iu] = i_cmd
        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), st[:m_ivp].copy(), method=method, rtol=rtol, atol=atol)
        st[:m_ivp] = sol.y[:, -1]
    m = 2 * n
    return ClosedLoopResponse(
        time=np.arange(N + 1) * dt, x=out[:, :n].copy(), a=out[:, n:m].copy(), damper_x=out[:, m + KL.R_XD].copy(),
        damper_v=out[:, m + KL.R_VD].copy(), force=out[:, m + KL.R_F].copy(), force_des=out[:, m + KL.R_FDES].copy(),
        current=out[:, m + KL.R_I].copy(), u=out[:, m + KL.R_U].copy(), z=out[:, m + KL.R_Z].copy(),
        ag=out[:, m + KL.R_AG].copy(), y=out[:, m + KL.R_Y].copy() if spencer else None,
    )

"""Response measures of the closed loop (docs/method.md section 6, the paper's Table).

Per-cycle-peak RMS
    For each steady-state excitation cycle ``k`` (after a transient of at least 20 cycles)
    ``p_k = max |y(t)|`` over the cycle and ``J = sqrt(mean_k p_k^2)``. A pure sinusoid of amplitude ``Y``
    gives ``J = Y``. Applied to the relative displacements ``x1`` (the damper's floor) and ``x5`` (the top)
    [m] and the absolute accelerations ``a1``, ``a5`` [m/s^2]; ``*_sqrt2rms`` is ``sqrt(2)`` times the plain
    RMS over the window (equal to ``J`` for a sinusoid; lower when the response has spikes).
Steadiness
    ``*_spread = (max_k p_k - min_k p_k) / J`` over the measured cycles: near 0 in a steady state.
Random excitation
    RMS and peak of the same outputs over the record after a transient.
Damper
    Force and current statistics over the window: RMS / peak force, desired-force RMS, force-tracking error
    (RMS of ``f - f_des``, absolute and relative to the RMS of ``f_des``), dissipated energy, stroke,
    fraction of samples with the current saturated at ``i_max``, at the off level, with ``f_des`` not dissipative,
    with ``f_des`` below the damper's off-command force at its present state ("below the floor"), and the RMS of
    ``i - u`` (the current-filter lag).
Benchmark measures (:func:`response_measures`)
    From a recorded run, in the form of the ASCE structural control benchmarks:

    Ohtori, Christenson, Spencer and Dyke (2004) judge a control system by peak and RMS responses over *all*
    storeys and floors, each divided by the same measure of the uncontrolled structure under the same record
    (Jansen and Dyke 2000 compare semi-active strategies for MR dampers in the same form). From a recorded
    :class:`~sysid.control.simulate.ClosedLoopResponse` over a measurement window, :func:`response_measures` gives:

    =================  ============================================================================  ==========
    key                measure                                                                       unit
    =================  ============================================================================  ==========
    ``drift_peak``     max over storeys and time of the inter-storey drift ``|x_j - x_(j-1)|``        m
    ``drift_rms``      max over storeys of the drift's RMS                                           m
    ``acc_peak``       max over floors and time of the absolute floor acceleration                   m/s^2
    ``acc_rms``        max over floors of its RMS                                                    m/s^2
    ``shear_peak``     max over time of the base shear ``|sum_j m_j a_j|``                            N
    ``shear_rms``      its RMS                                                                       N
    ``drift_storey``   the storey (1-based) of ``drift_peak``                                         -
    ``force_peak``     peak damper force                                                             N
    ``stroke_peak``    peak damper displacement                                                      m
    ``velocity_peak``  peak damper velocity                                                          m/s
    ``command_peak``   peak command                                                                  A or V
    ``command_rate``   peak rate of the command                                                      A/s or V/s
    ``switch_rate``    crossings of the middle of the command range per second (chatter)             1/s
    ``command_hf``     share of the command's power (about its mean) above the driver's bandwidth    -
    =================  ============================================================================  ==========

    The storeys of the frames here have equal heights, so the ratio of drifts is the benchmark's ratio of
    inter-storey drift ratios (J1, J4). :func:`normalised` divides the structural measures by those of the
    uncontrolled frame (no damper) under the same record: ``J1 = drift_peak / drift_peak_uncontrolled`` and so on.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sysid._errors import DataError

__all__ = ["BENCHMARK_KEYS", "CAVEAT_REFERENCE_DEVIATION", "CAVEAT_SPREAD", "cycle_peak_rms", "cycle_peaks",
           "normalised", "response_measures", "response_names", "rms", "summarize"]

#: a reference network whose force departs from the ideal law by more than this relative RMS on the loop's own
#: trajectory does not realise the F+NS design (flagged by the evaluation and the reference card)
CAVEAT_REFERENCE_DEVIATION = 0.5
#: a per-cycle spread of the x5 peaks above this fraction of J means the response is not periodic
CAVEAT_SPREAD = 0.2


def cycle_peaks(t, y, period: float, t_start: float, n_cycles: int | None = None) -> np.ndarray:
    """Per-cycle peaks ``max |y|`` over complete cycles ``[t_start + k T, t_start + (k+1) T)``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s], uniformly spaced.
    y : array_like, shape (N,)
        Signal.
    period : float
        Cycle length ``T`` [s].
    t_start : float
        Start of the first measured cycle [s].
    n_cycles : int, optional
        Number of cycles; default all complete cycles in the record.

    Returns
    -------
    ndarray, shape (n_cycles,)
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise DataError(f"t and y must be 1-D of equal length, got {t.shape} and {y.shape}")
    if not period > 0:
        raise DataError(f"period = {period}: the cycle length must be positive [s]")
    dt = (t[-1] - t[0]) / max(t.size - 1, 1)
    avail = int(math.floor((t[-1] + dt - t_start) / period + 1e-6))
    if n_cycles is None:
        n_cycles = avail
    if n_cycles < 1 or n_cycles > avail:
        raise DataError(
            f"{n_cycles} cycles of {period:.4g} s from t = {t_start:.4g} s do not fit in the record "
            f"(ends at {t[-1]:.4g} s, {avail} complete cycles)"
        )
    sel = (t >= t_start - 1e-9) & (t < t_start + n_cycles * period - 1e-9)
    cyc = np.floor((t[sel] - t_start + 1e-9) / period).astype(int)
    out = np.zeros(n_cycles)
    np.maximum.at(out, cyc, np.abs(y[sel]))
    return out


def cycle_peak_rms(t, y, period: float, t_start: float, n_cycles: int | None = None) -> float:
    """``J = sqrt(mean_k p_k^2)`` of the per-cycle peaks (see :func:`cycle_peaks`)."""
    p = cycle_peaks(t, y, period, t_start, n_cycles)
    return float(np.sqrt(np.mean(p**2)))


def rms(y) -> float:
    """Root mean square of a signal."""
    y = np.asarray(y, dtype=float)
    return float(np.sqrt(np.mean(y**2)))


def response_names(n_floors: int) -> list[str]:
    """Output names in kernel order: ``x1..xn`` then ``a1..an``."""
    return [f"x{j + 1}" for j in range(n_floors)] + [f"a{j + 1}" for j in range(n_floors)]


def summarize(result, floors: tuple[int, ...] | None = None) -> dict:
    """Metrics dict of a :class:`~sysid.control.simulate.ScenarioResult`.

    Parameters
    ----------
    result : ScenarioResult
    floors : tuple of int, optional
        1-based floors to report (default the damper's floor 1 and the top floor).

    Returns
    -------
    dict
        For harmonic scenarios ``x1, x5, a1, a5`` (per-cycle-peak RMS ``J``), ``x1_sqrt2rms``, ...,
        ``x1_spread``, ...; for random ones ``x1_rms``, ``x1_max``, ...; always ``damper`` statistics,
        ``n_cycles`` and the controller's ``description``.
    """
    n = result.n_floors
    floors = (1, n) if floors is None else floors
    names = response_names(n)
    idx = [f - 1 for f in floors] + [n + f - 1 for f in floors]
    out: dict = {}
    has_cycles = result.peaks.shape[1] > 0
    for j in idx:
        nm = names[j]
        if has_cycles:
            p = result.peaks[j]
            J = float(np.sqrt(np.mean(p**2)))
            out[nm] = J
            out[f"{nm}_sqrt2rms"] = float(math.sqrt(2.0) * result.rms[j])
            out[f"{nm}_spread"] = float((p.max() - p.min()) / J) if J > 0 else 0.0
        else:
            out[f"{nm}_rms"] = float(result.rms[j])
            out[f"{nm}_max"] = float(result.maxabs[j])
    out["n_cycles"] = int(result.peaks.shape[1])
    out["damper"] = dict(result.stats)
    out["description"] = result.scenario.controller.describe(getattr(result, "command_unit", "A"))
    return out

#: the structural measures that are normalised by the uncontrolled frame, with the benchmark's names
BENCHMARK_KEYS = {"drift_peak": "J1 peak drift", "acc_peak": "J2 peak acceleration", "shear_peak": "J3 peak base shear",
                  "drift_rms": "J4 RMS drift", "acc_rms": "J5 RMS acceleration", "shear_rms": "J6 RMS base shear"}


def response_measures(resp: Any, masses: np.ndarray, *, t_from: float = 0.0,
                      command_range: tuple[float, float] | None = None, driver_hz: float = 20.0) -> dict[str, float]:
    """The measures of the module docstring over ``time >= t_from``.

    Parameters
    ----------
    resp : ClosedLoopResponse
        A recorded run (``x`` relative floor displacements [m], ``a`` absolute accelerations [m/s^2]).
    masses : ndarray, shape (n,)
        Floor masses [kg] (the base shear).
    t_from : float
        Start of the window [s].
    command_range : (lo, hi), optional
        The plant's command range (the chatter's mid level); default the command's own range.
    driver_hz : float
        Bandwidth of the coil driver [Hz]: the command's power above it is ``command_hf``.
    """
    keep = np.asarray(resp.time) >= t_from - 1e-12
    x = np.asarray(resp.x)[keep]
    a = np.asarray(resp.a)[keep]
    drift = np.diff(np.hstack([np.zeros((x.shape[0], 1)), x]), axis=1)
    shear = a @ np.asarray(masses, dtype=float)
    out: dict[str, float] = {
        "drift_peak": float(np.max(np.abs(drift))),
        "drift_rms": float(np.max(np.sqrt(np.mean(drift ** 2, axis=0)))),
        "drift_storey": int(np.argmax(np.max(np.abs(drift), axis=0)) + 1),
        "acc_peak": float(np.max(np.abs(a))),
        "acc_rms": float(np.max(np.sqrt(np.mean(a ** 2, axis=0)))),
        "shear_peak": float(np.max(np.abs(shear))),
        "shear_rms": float(np.sqrt(np.mean(shear ** 2))),
        "force_peak": float(np.max(np.abs(np.asarray(resp.force)[keep]))),
        "stroke_peak": float(np.max(np.abs(np.asarray(resp.damper_x)[keep]))),
        "velocity_peak": float(np.max(np.abs(np.asarray(resp.damper_v)[keep]))),
    }
    cmd = np.asarray(resp.current, dtype=float)[keep]
    t = np.asarray(resp.time, dtype=float)[keep]
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    out["command_peak"] = float(np.max(np.abs(cmd))) if cmd.size else 0.0
    out["command_rate"] = float(np.max(np.abs(np.diff(cmd))) / dt) if cmd.size > 1 else 0.0
    lo, hi = command_range if command_range is not None else (float(cmd.min()), float(cmd.max()))
    mid = 0.5 * (lo + hi)
    side = np.sign(cmd - mid)
    side = side[side != 0]
    duration = max(float(t[-1] - t[0]), dt) if t.size > 1 else 1.0
    out["switch_rate"] = float(np.count_nonzero(np.diff(side))) / duration if side.size > 1 else 0.0
    c = cmd - cmd.mean()
    p = np.abs(np.fft.rfft(c)) ** 2
    f = np.fft.rfftfreq(c.size, dt)
    tot = float(p[1:].sum())
    out["command_hf"] = float(p[f > driver_hz].sum() / tot) if tot > 0 else 0.0
    return out


def normalised(measures: dict[str, float], uncontrolled: dict[str, float]) -> dict[str, float]:
    """``J`` ratios: each structural measure over the uncontrolled frame's (keys of :data:`BENCHMARK_KEYS`)."""
    return {k: (measures[k] / uncontrolled[k] if uncontrolled.get(k) else float("nan")) for k in BENCHMARK_KEYS}

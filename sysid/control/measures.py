"""Benchmark response measures of a recorded closed-loop run, in the form of the ASCE structural control benchmarks.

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

from typing import Any

import numpy as np

__all__ = ["BENCHMARK_KEYS", "normalised", "response_measures"]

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

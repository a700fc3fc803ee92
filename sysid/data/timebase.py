"""The time base of a record: from the file's time column, from a given sample rate, or both checked.

Rules (:func:`time_base`), with ``q_k`` the printed resolution of the k-th time stamp
(:func:`sysid.data.resolution.print_quantum`: a stamp is off its true value by at most ``q_k / 2``):

1. No time column: ``t_k = k / sample_rate`` (or ``k * dt``); without either it is an error.
2. A time column and ``sample_rate``: the stamps must agree with ``t0 + k / sample_rate`` to within their
   rounding, ``|t_k - t0 - k / fs| <= q_k / 2`` for one offset ``t0`` (the intervals the stamps allow must
   intersect; stamps printed with significant digits round finer early in a record than late, and the fine ones
   pin ``t0``); the time is then rebuilt from the rate. A disagreement is an error naming the first row that no
   offset reconciles with the rows before it.
3. A time column alone, uniform to :data:`sysid.data.record.UNIFORM_RTOL`: kept as it is.
4. A time column alone whose steps scatter only by print rounding (4 decimals at 3004.8 Hz give steps of 0.0003
   and 0.0004 s): the step is estimated by a least-squares line through the stamps, each weighted by ``1 / q_k**2``
   (the median step would be 0.0003 s there: a third of the steps are 0.0004 s), every step must lie within the
   rounding of it,
   ``|dt_k - dt| <= (q_k + q_(k-1)) / 2``, and every stamp within ``q_k`` of the line (half for its rounding,
   half for the fitted line's own error); the time is rebuilt on that line and the estimated rate recorded.
   A one-sample gap moves a step by ``dt``, more than the rounding whenever ``q <= dt / 2``; coarser stamps
   cannot tell rounding from gaps and are refused (give the sample rate).

Rounded stamps that fail rule 4 (a gap, a jump, a drift) are errors naming the file and row. Everything
else (time running backwards, repeated stamps, unrounded stamps that are not uniform) is left to
:func:`sysid.data.record.validate_arrays`, which names the file and row and suggests the sample rate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.data.record import UNIFORM_RTOL
from sysid.data.resolution import print_quantum

__all__ = ["time_base"]

#: float slack of the rounding checks, relative to the largest time stamp (a few ulps of the arithmetic)
_EPS = 16 * np.finfo(float).eps

_FIX = "--columns t= --sample-rate HZ (the rows are then taken as evenly spaced and the stamps ignored)"


def _float_slack(t: np.ndarray) -> float:
    return _EPS * max(float(np.max(np.abs(t))), 1.0)


def _uniform(t: np.ndarray) -> bool:
    d = np.diff(t)
    if (d <= 0).any():
        return False
    dt = (t[-1] - t[0]) / (t.size - 1)
    return bool(np.max(np.abs(d - dt)) <= UNIFORM_RTOL * dt)


def _snap(t0: float, first: float, q0: float, slack: float) -> float:
    """The file's first stamp when it is the rounding of ``t0`` (keeps ``t[0] = 0.0`` exact), else ``t0``."""
    return first if abs(t0 - first) <= 0.5 * q0 + slack else t0


def time_base(
    n: int,
    t_file: np.ndarray | None,
    *,
    sample_rate: float | None = None,
    dt: float | None = None,
    scale: float = 1.0,
    source: str = "<input>",
    row_offset: int = 0,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Time [s] of a record of ``n`` samples, by the rules of the module docstring.

    Parameters
    ----------
    n : int
        Number of samples.
    t_file : ndarray or None
        The time column as read (file units, before conversion), or None when the file has none.
    sample_rate : float, optional
        Sample rate [Hz] given by the user.
    dt : float, optional
        Sample interval [s] for a file without a time column (same as ``sample_rate = 1 / dt``).
    scale : float
        Factor from the file's time unit to seconds.
    source : str
        File name for messages.
    row_offset : int
        Added to 0-based sample indices in messages (the file's line numbers).

    Returns
    -------
    t : ndarray
        Time [s]. When the file's stamps are not used as they are, ``t`` is rebuilt ``t0 + k / fs``.
    info : dict
        What was done, for ``record.meta``: ``time`` (``'file'``, ``'sample_rate'``, ``'rebuilt'``) and, when
        rebuilt, ``fs`` [Hz], ``time_quantum`` [s] and ``time_max_dev`` [s] (largest stamp deviation).

    Raises
    ------
    DataError
        Missing time base; a sample rate the stamps contradict; stamps too coarse for their step.
    """
    if sample_rate is not None:
        if not np.isfinite(sample_rate) or sample_rate <= 0:
            raise DataError(f"{source}: sample rate {sample_rate!r} Hz is not a positive number; give e.g. "
                            "--sample-rate 3004.8")
        if dt is not None and abs(dt * sample_rate - 1.0) > 1e-9:
            raise DataError(f"{source}: dt = {dt:.9g} s and sample_rate = {sample_rate:.9g} Hz disagree; give one")
    fs = sample_rate if sample_rate is not None else (1.0 / dt if dt is not None else None)
    k = np.arange(n, dtype=np.float64)
    if t_file is None:
        if fs is None:
            raise DataError(
                f"{source}: missing column 't' (time); map it with columns={{'t': NAME}} / --columns t=NAME, or "
                "give the sample rate (sample_rate=HZ / --sample-rate HZ) to number the rows"
            )
        how = "sample_rate" if sample_rate is not None else "dt"
        return k / fs, {"time": how, "fs": float(fs)}
    raw = np.asarray(t_file, dtype=np.float64)
    if not np.isfinite(raw).all() or n < 2:
        return raw * scale, {"time": "file"}  # validate_arrays reports it with the row
    t = raw * scale
    if sample_rate is None and _uniform(t):
        return t, {"time": "file"}
    q = print_quantum(raw) * scale
    slack = _float_slack(t)
    if sample_rate is not None:
        line = k / sample_rate
        r = t - line
        # every stamp says its true value lies within +-q_k/2 of it: the offsets t0 that all stamps allow are the
        # intersection of the intervals [r_k - q_k/2, r_k + q_k/2] (fine stamps pin t0 even where coarse ones,
        # printed with significant digits late in a record, are loose)
        half = 0.5 * q + slack
        lo_run = np.maximum.accumulate(r - half)
        hi_run = np.minimum.accumulate(r + half)
        if lo_run[-1] > hi_run[-1]:
            j = int(np.flatnonzero(lo_run > hi_run)[0])  # the first row no single offset reconciles with the rest
            raise DataError(
                f"{source}: the file's time disagrees with sample_rate = {sample_rate:.9g} Hz: at row "
                f"{j + row_offset} it says t = {raw[j]:.9g} (file units) where the rate gives "
                f"{(t[0] + k[j] / sample_rate) / scale:.9g}, more than the stamps' rounding "
                f"({q[j] / scale:.3g}) explains; the time column steps like {_ls_rate(t):.9g} Hz. Fix the rate, "
                f"drop --sample-rate to use the file's time, or ignore the stamps with {_FIX}"
            )
        t0 = 0.5 * (lo_run[-1] + hi_run[-1])
        t0 = _snap(t0, t[0], q[0], slack)
        return t0 + line, {"time": "sample_rate", "fs": float(sample_rate),
                           "time_quantum": float(q.max()), "time_max_dev": float(np.max(np.abs(r - t0)))}
    d = np.diff(t)
    if (d <= 0).any():
        return t, {"time": "file"}  # not increasing: validate_arrays names the row
    if q.max() <= 0:
        return t, {"time": "file"}  # unrounded stamps that are not uniform: a real defect, validate_arrays
    if q.max() > 0.5 * _ls_step(t):
        step = _ls_step(t)
        raise DataError(
            f"{source}: column 't' is printed to {q.max():.3g} s, too coarse for its step of about {step:.3g} s "
            f"({1 / step:.6g} Hz): rounding and missing samples cannot be told apart; write the time with more "
            f"decimals or give the sample rate (sample_rate=HZ / --sample-rate HZ)"
        )
    intercept, step = _ls_line(t, q)
    qstep = 0.5 * (q[1:] + q[:-1])
    bad = np.abs(d - step) - qstep > slack
    res = np.abs(t - (intercept + step * k))
    if bad.any():
        j = int(np.argmax(np.abs(d - step) - qstep))  # the largest misstep: a gap biases the line a little
        raise DataError(
            f"{source}: column 't' is not uniformly sampled: a gap or jump at row {j + 1 + row_offset}, a step of "
            f"{d[j]:.6g} s where the record steps {step:.6g} s ({1 / step:.6g} Hz) and the stamps' rounding "
            f"({q[j]:.3g} s) allows +-{qstep[j]:.3g} s; resample to a uniform grid or split the record at the gap, "
            f"or, if the rows are evenly spaced and only the stamps are wrong, give {_FIX}"
        )
    if (res - q > slack).any():
        j = int(np.argmax(res - q))
        raise DataError(
            f"{source}: column 't' is not uniformly sampled: it drifts off a uniform grid, row {j + row_offset} "
            f"is {res[j]:.3g} s from the "
            f"least-squares line (step {step:.6g} s, {1 / step:.6g} Hz), more than the stamps' rounding "
            f"({q[j]:.3g} s); resample to a uniform grid, or, if the rows are evenly spaced, give {_FIX}"
        )
    t0 = _snap(intercept, t[0], q[0], slack)
    return t0 + step * k, {"time": "rebuilt", "fs": float(1.0 / step), "time_quantum": float(q.max()),
                           "time_max_dev": float(res.max())}


def _ls_step(t: np.ndarray) -> float:
    """Least-squares slope of the stamps against the sample index [s per sample]."""
    k = np.arange(t.size, dtype=np.float64)
    kc = k - k.mean()
    return float(np.dot(kc, t - t.mean()) / np.dot(kc, kc))


def _ls_line(t: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """Intercept [s] and step [s per sample] of the line through the stamps, each weighted by its rounding.

    Weights ``1 / q_k**2``: stamps printed with significant digits round coarser as t grows (5 digits: 1e-7 s near
    0.001 s, 1e-3 s near 10 s), and an unweighted line would let the coarse late stamps move it by more than the
    fine early ones allow.
    """
    k = np.arange(t.size, dtype=np.float64)
    if (q == q[0]).all():  # fixed decimals: equal weights, the plain least-squares line
        step = _ls_step(t)
        return float(t.mean() - step * k.mean()), step
    w = 1.0 / np.maximum(q, q.max() * 1e-12) ** 2
    w = w / w.sum()
    km, tm = float(np.dot(w, k)), float(np.dot(w, t))
    kc = k - km
    step = float(np.dot(w * kc, t - tm) / np.dot(w * kc, kc))
    return tm - step * km, step


def _ls_rate(t: np.ndarray) -> float:
    """Sample rate [Hz] of the stamps (least-squares step)."""
    step = _ls_step(t)
    return 1.0 / step if step > 0 else float("nan")

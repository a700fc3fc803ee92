"""A user's ground-motion record: PEER NGA ``.AT2`` or a CSV ``t, ag``, read to SI with its scales.

Formats
    **PEER NGA .AT2**: four header lines (1: ``PEER NGA STRONG MOTION DATABASE RECORD``; 2: event, date,
    station, component; 3: ``ACCELERATION TIME SERIES IN UNITS OF G``; 4: ``NPTS=  5590, DT=   .0050 SEC``, or
    the older ``5590    0.0050    NPTS, DT``), then the values in g, several per line. ``NPTS`` must equal the
    number of values read. Line 3's unit is used (``G``, ``CM/S^2``, ``CM/S/S``, ``GAL``, ``M/S^2``); a file
    whose line 3 names none needs ``units={"ag": ...}``.

    **CSV**: two columns, time then acceleration, or named columns ``t``/``time`` and ``ag``/``acc``/``a``
    (any order, other columns ignored), separated by commas, semicolons or white space; lines starting with
    ``#`` are comments. Units come from the header (``ag [g]``, ``t (ms)``) or ``units={"t": ..., "ag": ...}``;
    the acceleration's unit is required, time defaults to s. The time must step uniformly within its printed
    rounding (``|dt_k - dt| <= q_k (1 + 1/(N-1)) + 1e-3 dt``, ``q_k`` the unit of the stamp's last printed
    digit, :func:`sysid.data.resolution.print_quantum`; the mean step is the record's ``dt``); a gap or jump is an
    error naming its line. A record that does not start at ``t = 0`` is taken from its first sample
    (``meta["t0"]`` keeps the offset).

Units (``ag``): ``m/s^2``, ``g`` (9.80665 m/s^2), ``cm/s^2`` (= ``gal``), ``mm/s^2``; (``t``): ``s``, ``ms``,
``min``.

Scales (similitude of a reduced-scale frame): ``dt_model = dt * time_scale`` (a 1:4 model with the time scale
0.5 plays a 200 Hz record at 400 Hz) and ``ag_model = ag * amplitude_scale``.

Every failure is one :class:`~sysid._errors.DataError` line naming the file, the line and the fix.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.data.record import UNIFORM_RTOL
from sysid.data.resolution import print_quantum
from sysid.data.units import UNITS

__all__ = ["ACCELERATION_UNITS", "G", "GroundMotion", "read_ground_motion"]

#: standard gravity [m/s^2]
G = 9.80665

#: acceleration unit -> factor to m/s^2 (looked up case-insensitively)
ACCELERATION_UNITS: dict[str, float] = {"m/s^2": 1.0, "m/s2": 1.0, "g": G, "cm/s^2": 1e-2, "cm/s2": 1e-2,
                                        "gal": 1e-2, "mm/s^2": 1e-3, "mm/s2": 1e-3}

#: line 3 of a PEER file ("... IN UNITS OF G") -> unit
_AT2_UNITS = {"G": "g", "CM/S^2": "cm/s^2", "CM/S/S": "cm/s^2", "CM/SEC/SEC": "cm/s^2", "CM/S2": "cm/s^2",
              "GAL": "cm/s^2", "M/S^2": "m/s^2", "M/S/S": "m/s^2", "M/S2": "m/s^2"}

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[Ee][-+]?\d+)?"
_NPTS_NEW = re.compile(rf"NPTS\s*=\s*(\d+)\s*[,;]?\s*DT\s*=\s*({_NUM})", re.IGNORECASE)
_NPTS_OLD = re.compile(rf"^\s*(\d+)\s+({_NUM})\s+NPTS\s*,\s*DT", re.IGNORECASE)
_GLUED = re.compile(r"(?<=[0-9.])(?=[-+])")
_NAMED_UNIT = re.compile(r"^\s*(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*$")
_T_NAMES = ("t", "time")
_AG_NAMES = ("ag", "acc", "a", "accel", "acceleration")


@dataclass(frozen=True, eq=False)
class GroundMotion:
    """A ground-acceleration record in SI, at the model's time scale.

    Parameters
    ----------
    name : str
        Label (default the file's stem).
    dt : float
        Sample interval [s], after ``time_scale``.
    ag : ndarray, shape (N,)
        Ground acceleration [m/s^2] at ``t = k dt``, after ``amplitude_scale`` (read-only).
    source : str
        The file read.
    meta : dict
        What was read: ``format`` (``'at2'``, ``'csv'``), ``dt_original`` [s], ``npts``, ``units``
        (``{'t': ..., 'ag': ...}`` as in the file), ``time_scale``, ``amplitude_scale``, ``pga`` [m/s^2] and
        ``pga_g`` [g] (after scaling); AT2: ``event`` (line 2); CSV: ``t0`` [s] and ``columns``.
    """

    name: str
    dt: float
    ag: np.ndarray
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.array(self.ag, dtype=np.float64).ravel()
        if a.size < 2 or not np.isfinite(a).all():
            raise DataError(f"{self.source or self.name}: ag needs at least 2 finite samples (got {a.size})")
        if not (math.isfinite(float(self.dt)) and float(self.dt) > 0):
            raise DataError(f"{self.source or self.name}: dt = {self.dt!r} s; must be positive")
        a.setflags(write=False)
        object.__setattr__(self, "ag", a)
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def npts(self) -> int:
        """Number of samples."""
        return int(self.ag.size)

    @property
    def duration(self) -> float:
        """``(N - 1) dt`` [s]."""
        return (self.ag.size - 1) * self.dt

    @property
    def time(self) -> np.ndarray:
        """``k dt`` [s]."""
        return np.arange(self.ag.size) * self.dt

    @property
    def pga(self) -> float:
        """Peak ground acceleration ``max |ag|`` [m/s^2]."""
        return float(np.max(np.abs(self.ag)))


def read_ground_motion(path: str | os.PathLike, *, fmt: str | None = None, units: dict[str, str] | None = None,
                       time_scale: float = 1.0, amplitude_scale: float = 1.0,
                       name: str | None = None) -> GroundMotion:
    """Read a ground-acceleration record (module docstring) to SI.

    Parameters
    ----------
    path : str or PathLike
        A PEER ``.AT2`` file or a CSV.
    fmt : {"at2", "csv"}, optional
        Default: ``.at2`` files (any case) and files whose first line names PEER are AT2, the rest CSV.
    units : dict, optional
        ``{"t": "s" | "ms" | "min", "ag": "m/s^2" | "g" | "cm/s^2" | "mm/s^2"}``; what the file says itself
        (AT2 line 3, a CSV header ``ag [g]``) must agree.
    time_scale : float
        Similitude time scale: ``dt_model = dt * time_scale`` [-], positive.
    amplitude_scale : float
        Factor on the acceleration [-], finite and non-zero (negative flips the polarity).
    name : str, optional
        Label; default the file's stem.

    Returns
    -------
    GroundMotion

    Raises
    ------
    DataError
        Missing or empty file, unknown format or unit, a header that is not PEER's, a non-number at a line,
        NPTS against the values read, a non-uniform or non-increasing time at a line.
    """
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise DataError(f"{src}: no such file; check the path")
    ts, amp = float(time_scale), float(amplitude_scale)
    if not (math.isfinite(ts) and ts > 0):
        raise DataError(f"{src}: time_scale = {time_scale!r}; must be a positive factor (dt_model = dt * time_scale)")
    if not (math.isfinite(amp) and amp != 0):
        raise DataError(f"{src}: amplitude_scale = {amplitude_scale!r}; must be a finite, non-zero factor")
    units = dict(units or {})
    bad = sorted(set(units) - {"t", "ag"})
    if bad:
        raise DataError(f"{src}: units for {bad}: only 't' (time) and 'ag' (acceleration) are known; "
                        "e.g. units={'t': 's', 'ag': 'g'}")
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise DataError(f"{src}: not a text file ({exc.reason} at byte {exc.start}); give a PEER .AT2 or a "
                        "CSV") from None
    if not any(s.strip() for s in lines):
        raise DataError(f"{src}: the file is empty; give a PEER .AT2 record or a CSV with columns t, ag")
    kind = _format(p, fmt, lines, src)
    if kind == "at2":
        values, dt_file, unit_ag, meta = _read_at2(lines, src, units.get("ag"))
        unit_t = "s"
    else:
        values, dt_file, unit_t, unit_ag, meta = _read_csv(lines, src, units)
    ag = values * _accel_factor(unit_ag, src, "") * amp
    pga = float(np.max(np.abs(ag)))
    meta.update(format=kind, dt_original=dt_file, npts=int(values.size), units={"t": unit_t, "ag": unit_ag},
                time_scale=ts, amplitude_scale=amp, pga=pga, pga_g=pga / G)
    return GroundMotion(name=name or p.stem, dt=dt_file * ts, ag=ag, source=src, meta=meta)


# ---------------------------------------------------------------------- helpers
def _format(p: Path, fmt: str | None, lines: list[str], src: str) -> str:
    if fmt is not None:
        f = fmt.lower().lstrip(".")
        if f not in ("at2", "csv"):
            raise DataError(f"{src}: format {fmt!r} is not known; use fmt='at2' (PEER NGA) or fmt='csv'")
        return f
    first = next(s for s in lines if s.strip())
    return "at2" if p.suffix.lower() == ".at2" or "PEER" in first.upper() else "csv"


def _accel_factor(unit: str, src: str, where: str) -> float:
    f = ACCELERATION_UNITS.get(unit.strip().lower())
    if f is None:
        raise DataError(f"{src}: {where}unknown acceleration unit '{unit}'; use one of "
                        f"{', '.join(ACCELERATION_UNITS)}")
    return f


def _time_factor(unit: str, src: str, where: str) -> float:
    f = UNITS["time"].get(unit.strip().lower())
    if f is None:
        raise DataError(f"{src}: {where}unknown time unit '{unit}'; use one of {', '.join(UNITS['time'])}")
    return f


def _agree(file_unit: str | None, given: str | None, what: str, src: str, where: str) -> str | None:
    """The file's unit and the one given agree (or one is missing): the unit to use."""
    if file_unit and given and file_unit.strip().lower() != given.strip().lower():
        raise DataError(f"{src}: {where}the file gives {what} in '{file_unit}' but units={{'{what}': '{given}'}}; "
                        "drop the units argument or fix the file")
    return file_unit or given


def _number(tok: str, src: str, lineno: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise DataError(f"{src}: line {lineno}: '{tok}' is not a number; {what}") from None
    if not math.isfinite(v):
        raise DataError(f"{src}: line {lineno}: '{tok}' is not finite; {what}")
    return v


def _read_at2(lines: list[str], src: str, unit_given: str | None) -> tuple[np.ndarray, float, str, dict]:
    if len(lines) < 4:
        raise DataError(f"{src}: line {len(lines)}: the file ends inside the 4-line PEER header (title, event, "
                        "units, NPTS/DT); is this a PEER .AT2 file?")
    m = re.search(r"UNITS\s+OF\s+(\S+)", lines[2], re.IGNORECASE)
    unit_file = _AT2_UNITS.get(m.group(1).upper().rstrip(".,")) if m else None
    if m and unit_file is None and unit_given is None:
        raise DataError(f"{src}: line 3: unknown unit '{m.group(1)}' ('UNITS OF G' expected); give "
                        "units={'ag': ...}")
    unit = _agree(unit_file, unit_given, "ag", src, "line 3: ")
    if unit is None:
        raise DataError(f"{src}: line 3: no 'UNITS OF ...' ('ACCELERATION TIME SERIES IN UNITS OF G' expected); "
                        "give units={'ag': 'g'} or fix the header")
    m = _NPTS_NEW.search(lines[3]) or _NPTS_OLD.search(lines[3])
    if m is None:
        raise DataError(f"{src}: line 4: no NPTS/DT header ('NPTS=  5590, DT= .0050 SEC' expected); is this a "
                        "PEER .AT2 file?")
    npts, dt = int(m.group(1)), float(m.group(2))
    if not (math.isfinite(dt) and dt > 0) or npts < 2:
        raise DataError(f"{src}: line 4: NPTS = {npts}, DT = {m.group(2)} s; need NPTS >= 2 and DT > 0")
    values: list[float] = []
    extra_at = None
    last = 4
    what = f"the values after the header are accelerations in {unit}"
    for lineno, line in enumerate(lines[4:], start=5):
        # fixed-width columns may run together at a minus sign ("-.1234E-02-.2345E-02"); split there only
        toks = [u for tok in line.replace(",", " ").split() for u in _GLUED.split(tok)]
        if not toks:
            continue
        last = lineno
        for tok in toks:
            values.append(_number(tok, src, lineno, what))
            if len(values) == npts + 1 and extra_at is None:
                extra_at = lineno
    if extra_at is not None:
        raise DataError(f"{src}: line {extra_at}: value {npts + 1} is beyond NPTS = {npts} of line 4 "
                        f"({len(values)} values in all); fix NPTS or remove the extra values")
    if len(values) < npts:
        raise DataError(f"{src}: line {last}: the file ends after {len(values)} values but line 4 says "
                        f"NPTS = {npts}; the file is truncated or NPTS is wrong")
    return np.asarray(values), dt, unit, {"event": lines[1].strip()}


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _split(line: str, sep: str | None) -> list[str]:
    return [s.strip() for s in line.split(sep)] if sep else line.split()


def _read_csv(lines: list[str], src: str,
              units: dict[str, str]) -> tuple[np.ndarray, float, str, str, dict]:
    body = [(k, s) for k, s in enumerate(lines, start=1) if s.strip() and not s.lstrip().startswith("#")]
    if not body:
        raise DataError(f"{src}: only comments, no data; give a CSV with columns t, ag")
    head_no, head = body[0]
    sep = "," if "," in head else (";" if ";" in head else None)
    toks = _split(head, sep)
    file_units: dict[str, str | None] = {"t": None, "ag": None}
    cols = (0, 1)
    names = ["", ""]
    if all(_is_number(s) for s in toks):
        rows = body
    else:
        rows = body[1:]
        parsed = []
        for tok in toks:
            mm = _NAMED_UNIT.match(tok)
            parsed.append((mm.group(1).lower(), mm.group(2)) if mm else (tok.strip().lower(), None))
        nm = [n for n, _ in parsed]
        it = next((i for i, n in enumerate(nm) if n in _T_NAMES), None)
        ia = next((i for i, n in enumerate(nm) if n in _AG_NAMES), None)
        if it is not None and ia is not None:
            cols = (it, ia)
        elif len(toks) < 2:
            raise DataError(f"{src}: line {head_no}: one column '{head.strip()}'; a ground-motion CSV needs time "
                            "and acceleration (t, ag)")
        file_units = {"t": parsed[cols[0]][1], "ag": parsed[cols[1]][1]}
        names = [toks[cols[0]], toks[cols[1]]]
    where = f"line {head_no}: " if any(file_units.values()) else ""
    unit_t = _agree(file_units["t"], units.get("t"), "t", src, where) or "s"
    unit_ag = _agree(file_units["ag"], units.get("ag"), "ag", src, where)
    ft = _time_factor(unit_t, src, f"line {head_no}: " if file_units["t"] else "units['t']: ")
    if unit_ag is None:
        raise DataError(f"{src}: the acceleration's unit is not given; name it in the header (e.g. 'ag [g]') or "
                        "pass units={'ag': 'g'} (or 'm/s^2', 'cm/s^2', 'mm/s^2')")
    _accel_factor(unit_ag, src, f"line {head_no}: " if file_units["ag"] else "units['ag']: ")
    if len(rows) < 2:
        raise DataError(f"{src}: {len(rows)} data row(s); a record needs at least 2 samples")
    need = max(cols) + 1
    t = np.empty(len(rows))
    a = np.empty(len(rows))
    what = f"columns {cols[0] + 1} and {cols[1] + 1} must be numbers (time, acceleration)"
    for j, (lineno, line) in enumerate(rows):
        vals = _split(line, sep)
        if len(vals) < need:
            raise DataError(f"{src}: line {lineno}: {len(vals)} value(s) where column {need} is needed; "
                            "fix or remove the line")
        t[j] = _number(vals[cols[0]], src, lineno, what)
        a[j] = _number(vals[cols[1]], src, lineno, what)
    step = _uniform_step(t, [k for k, _ in rows], src)
    meta = {"t0": float(t[0] * ft), "columns": names}
    return a, step * ft, unit_t, unit_ag, meta


def _uniform_step(t: np.ndarray, linenos: list[int], src: str) -> float:
    """The mean step of stamps that must be uniform within their printed rounding (module docstring) [file units].

    The bound ``q_k (1 + 1/(N-1))``: each of two neighbouring stamps is off by at most ``q/2``, and the mean
    step is off the true one by at most ``q/(N-1)``; ``1e-3 dt`` (:data:`~sysid.data.record.UNIFORM_RTOL`) and a
    few ulps admit unrounded stamps written with float error. Stamps printed to more than half their step
    (``0.00, 0.01, 0.02``) cannot tell rounding from a gap: they must lie on the grid of the mean step (to 1e-3 dt).
    """
    d = np.diff(t)
    if (d <= 0).any():
        j = int(np.flatnonzero(d <= 0)[0])
        raise DataError(f"{src}: line {linenos[j + 1]}: time {t[j + 1]:.9g} does not increase from {t[j]:.9g} "
                        f"(line {linenos[j]}); sort the rows or remove the repeated ones")
    n = t.size
    step = (t[-1] - t[0]) / (n - 1)
    qs = print_quantum(t)
    q = np.maximum(qs[1:], qs[:-1])  # the coarser rounding of the two stamps of each step
    coarse = q.max() > 0.5 * step  # stamps printed to about their own step: only exact grid steps are uniform
    slack = UNIFORM_RTOL * step + 16 * np.finfo(float).eps * max(abs(t[-1]), 1.0)
    tol = (0.0 if coarse else 1 + 1 / (n - 1)) * q + slack
    excess = np.abs(d - step) - tol
    if (excess > 0).any():
        j = int(np.argmax(excess))
        why = (f"the time is printed to {q.max():.3g}, too coarse to tell rounding from a gap: write it with more "
               "decimals, or " if coarse else "")
        raise DataError(f"{src}: line {linenos[j + 1]}: the time is not uniform: a step of {d[j]:.6g} where the "
                        f"record steps {step:.6g} (its rounding allows +-{tol[j]:.3g}): a "
                        f"gap or jump; {why}resample the record to a uniform step or split it at the gap")
    return float(step)

"""The damper test record: time, displacement, velocity, force and the command (a current or a voltage), in SI."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import array_sha256
from sysid.data.units import COMMAND_KINDS, SI

#: default tolerance on sampling uniformity: max |dt_k - dt| / dt
UNIFORM_RTOL = 1e-3
#: fewest samples a record may have
MIN_SAMPLES = 16

_TIME_FIX = "rebuild the time from the sample rate: --columns t= --sample-rate HZ (sample_rate=HZ)"


@dataclass
class DamperRecord:
    """One test-machine record, in SI units, uniformly sampled.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time [s], strictly increasing, uniform to :data:`UNIFORM_RTOL`.
    x : ndarray, shape (N,)
        Damper displacement [m].
    v : ndarray, shape (N,)
        Damper velocity [m/s] (measured, or derived from ``x``; see ``meta['velocity']``).
    f : ndarray, shape (N,)
        Damper force [N].
    i : ndarray, shape (N,)
        The damper command: a current [A] or, when ``meta['command'] == 'voltage'``, a voltage [V]
        (:attr:`command`, :attr:`command_unit`).
    name : str
        Short identifier (file stem by default).
    meta : dict
        Provenance and test conditions: ``source``, ``amplitude`` [m], ``frequency`` [Hz], ``current`` [A],
        ``excitation``, ``velocity`` (how v was obtained), ``command`` (``'current'`` or ``'voltage'``),
        original units, what the loader did (``time``, ``clipped``, ``saturation``), ...
    valid : ndarray of bool, shape (N,), optional
        Samples that may be scored (fitting residuals, metrics). ``None`` (default): all of them. The loader
        clears the samples of a saturated force or displacement channel and a guard band around them
        (:mod:`sysid.data.saturation`); the samples stay in the record, so simulations still run through them.
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    i: np.ndarray
    name: str = "record"
    meta: dict[str, Any] = field(default_factory=dict)
    valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        for k in ("t", "x", "v", "f", "i"):
            setattr(self, k, np.ascontiguousarray(getattr(self, k), dtype=np.float64))
        source = str(self.meta.get("source", self.name))
        if self.command not in COMMAND_KINDS:
            raise DataError(f"{source}: meta['command'] is '{self.command}'; it must be one of {COMMAND_KINDS}")
        validate_arrays(
            {"t": self.t, "x": self.x, "v": self.v, "f": self.f, "i": self.i}, source=source, command=self.command,
        )
        if self.valid is not None:
            valid = np.asarray(self.valid)
            if valid.shape != self.t.shape or valid.dtype != bool:
                raise DataError(f"{source}: the sample mask 'valid' must be a boolean array of {self.n} samples, "
                                f"got {valid.dtype} of shape {valid.shape}")
            self.valid = None if valid.all() else np.ascontiguousarray(valid)

    @property
    def command(self) -> str:
        """Kind of the command ``i``: ``'current'`` (values in A) or ``'voltage'`` (values in V)."""
        return str(self.meta.get("command", "current"))

    @property
    def command_unit(self) -> str:
        """SI unit of ``i``: ``'A'`` or ``'V'``."""
        return SI.get(self.command, "?")

    @property
    def valid_mask(self) -> np.ndarray:
        """Boolean array (N,): True where a sample may be scored (all True without a mask)."""
        return np.ones(self.n, dtype=bool) if self.valid is None else self.valid

    @property
    def weights(self) -> np.ndarray:
        """Sample weights (N,) for fitting and metrics: 1.0 where valid, 0.0 where masked."""
        return self.valid_mask.astype(np.float64)

    @property
    def n_valid(self) -> int:
        """Number of samples that may be scored."""
        return self.n if self.valid is None else int(np.count_nonzero(self.valid))

    def masked_indices(self) -> np.ndarray:
        """0-based indices of the masked (not scored) samples, ascending; empty without a mask."""
        return np.zeros(0, dtype=np.int64) if self.valid is None else np.flatnonzero(~self.valid)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample interval [s] (mean of the time steps)."""
        return float((self.t[-1] - self.t[0]) / (self.n - 1))

    @property
    def fs(self) -> float:
        """Sample rate [Hz]."""
        return 1.0 / self.dt

    @property
    def duration(self) -> float:
        """Record length [s]."""
        return float(self.t[-1] - self.t[0])

    def sha256(self) -> str:
        """Hash of the record's arrays (t, x, v, f, i), for model cards."""
        return array_sha256(self.t, self.x, self.v, self.f, self.i)

    def slice(self, start: int, stop: int, name: str | None = None) -> DamperRecord:
        """Contiguous block of samples ``[start, stop)`` as a new record."""
        meta = dict(self.meta, parent=self.name, block=[int(start), int(stop)])
        return replace(
            self, t=self.t[start:stop], x=self.x[start:stop], v=self.v[start:stop], f=self.f[start:stop],
            i=self.i[start:stop], name=name or f"{self.name}[{start}:{stop}]", meta=meta,
            valid=None if self.valid is None else self.valid[start:stop],
        )

    def to_frame(self):
        """The record as a :class:`pandas.DataFrame` with columns t, x, v, f, i (SI), and ``valid`` if masked."""
        import pandas as pd

        cols = {"t": self.t, "x": self.x, "v": self.v, "f": self.f, "i": self.i}
        if self.valid is not None:
            cols["valid"] = self.valid
        return pd.DataFrame(cols)

    def summary(self) -> dict[str, Any]:
        """Operating range: amplitude [m], peak velocity [m/s], peak force [N], command range ``i_min``,
        ``i_max`` [A or V, see ``command_unit``], masked sample count."""
        return {
            "amplitude": float(0.5 * np.ptp(self.x)),
            "v_peak": float(np.max(np.abs(self.v))),
            "f_peak": float(np.max(np.abs(self.f))),
            "i_min": float(self.i.min()),
            "i_max": float(self.i.max()),
            "frequency": float(self.meta.get("frequency", np.nan) or np.nan),
            "duration": self.duration,
            "fs": self.fs,
            "command": self.command,
            "command_unit": self.command_unit,
            "masked": self.n - self.n_valid,
        }


def validate_arrays(
    cols: dict[str, np.ndarray],
    *,
    source: str = "<input>",
    command: str = "current",
    uniform_rtol: float = UNIFORM_RTOL,
    min_samples: int = MIN_SAMPLES,
    row_offset: int = 0,
) -> None:
    """Check the columns of a record; raise :class:`DataError` naming file, column, row and fix.

    Rules: equal lengths; at least ``min_samples`` samples; finite values; time strictly increasing with
    no duplicates; uniform sampling within ``uniform_rtol``; a non-negative command (current or voltage: an MR
    damper's field does not depend on the sign of the coil current, and its drivers take 0 .. max).

    Parameters
    ----------
    cols : dict of str to ndarray
        Columns by field name; ``t`` is required.
    source : str
        File name used in messages.
    command : str
        ``'current'`` or ``'voltage'`` (either must be >= 0; the kind names the unit in the message).
    row_offset : int
        Added to 0-based sample indices in messages (e.g. 2 for a CSV with a header: file line numbers).
    """
    n = check_lengths(cols, source=source)
    if n < min_samples:
        raise DataError(
            f"{source}: only {n} samples; a record needs at least {min_samples} (check the file or the row range)"
        )
    for k, a in cols.items():
        a = np.asarray(a, dtype=np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = np.flatnonzero(bad)
            raise DataError(
                f"{source}: column '{k}' has {idx.size} NaN/inf values (first at row {idx[0] + row_offset}); "
                "drop or interpolate them"
            )
    t = np.asarray(cols["t"], dtype=np.float64)
    d = np.diff(t)
    if (d <= 0).any():
        k = int(np.flatnonzero(d <= 0)[0]) + 1
        what = "duplicate" if d[k - 1] == 0 else "decreasing"
        raise DataError(
            f"{source}: column 't' is not strictly increasing: {what} time {t[k]:.9g} s at row {k + row_offset}; "
            f"sort the rows and drop repeated samples, or, if the rows are evenly spaced and only the stamps are "
            f"wrong, {_TIME_FIX}"
        )
    dt = (t[-1] - t[0]) / (n - 1)
    dev = np.abs(d - dt) / dt
    if dev.max() > uniform_rtol:
        k = int(np.argmax(dev)) + 1
        raise DataError(
            f"{source}: column 't' is not uniformly sampled: step {d[k - 1]:.6g} s at row {k + row_offset} vs mean "
            f"{dt:.6g} s ({100 * dev.max():.2g}% off, tolerance {100 * uniform_rtol:.2g}%); resample to a uniform "
            f"grid or split the record at the gap, or, if the rows are evenly spaced and only the stamps are wrong, "
            f"{_TIME_FIX}"
        )
    if "i" in cols:
        i = np.asarray(cols["i"], dtype=np.float64)
        neg = np.flatnonzero(i < 0)
        if neg.size:
            unit = SI.get(command, "")
            raise DataError(
                f"{source}: column 'i' has {neg.size} negative {command} value{'s' * (neg.size > 1)} (min "
                f"{i.min():.6g} {unit}, first at row {neg[0] + row_offset}); an MR damper command is >= 0: check "
                f"the sign or the column "
                f"mapping, or, if it is noise around zero, clip it with clip={{'i': (0.0, None)}} / --clip i=0:"
            )


def check_lengths(cols: dict[str, np.ndarray], *, source: str = "<input>") -> int:
    """Common length of the columns; :class:`DataError` naming each column's length if they differ."""
    lengths = {k: np.asarray(v).shape[0] for k, v in cols.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"'{k}' {n}" for k, n in lengths.items())
        raise DataError(f"{source}: columns have different lengths ({desc}); give every column one value per sample")
    return next(iter(lengths.values()))


def derive_velocity(t: np.ndarray, x: np.ndarray, method: str = "central") -> np.ndarray:
    """Velocity [m/s] from displacement [m].

    Methods
    -------
    ``central`` (default)
        Second-order central differences inside, second-order one-sided differences at the ends
        (:func:`numpy.gradient` with ``edge_order=2``). Exact for quadratics; for a sinusoid of angular
        frequency w sampled at dt the relative error is about (w dt)^2 / 6.
    ``savgol``
        Savitzky-Golay derivative (cubic, 21-sample window): suppresses displacement-sensor noise at
        the price of a slight amplitude loss above ~fs/40.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if method == "central":
        return np.gradient(x, t, edge_order=2)
    if method == "savgol":
        from scipy.signal import savgol_filter

        dt = (t[-1] - t[0]) / (t.size - 1)
        w = min(21, t.size - (1 - t.size % 2))
        return savgol_filter(x, window_length=w, polyorder=min(3, w - 1), deriv=1, delta=dt)
    raise ValueError(f"unknown velocity method '{method}'; use 'central' or 'savgol'")


def velocity_check(r: DamperRecord) -> str:
    """What the record's velocity equals: a backward, central or forward difference of x, or neither.

    Parameters
    ----------
    r : DamperRecord
        The record; its ``v`` [m/s] is compared with the differences of ``x`` [m] over ``dt`` [s], away from
        the two samples at each end.

    Returns
    -------
    str
        ``"equals the central difference of x"`` (or backward / forward) where one matches to a relative 1e-6,
        else ``"an independent channel (N% from the central difference of x)"``.
    """
    x, v, dt = r.x, r.v, r.dt
    n = float(np.linalg.norm(v[2:-2])) or 1.0
    cands = {
        "backward difference of x (lags dt/2)": np.r_[np.nan, np.diff(x) / dt],
        "central difference of x": np.gradient(x, dt, edge_order=2),
        "forward difference of x (leads dt/2)": np.r_[np.diff(x) / dt, np.nan],
    }
    errs = {k: float(np.linalg.norm((v - c)[2:-2]) / n) for k, c in cands.items()}
    best = min(errs, key=errs.get)
    if errs[best] < 1e-6:
        return f"equals the {best}"
    return f"an independent channel ({100 * errs['central difference of x']:.2g}% from the central difference of x)"

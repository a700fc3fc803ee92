"""The damper test record: time, displacement, velocity, force and commanded current, in SI units."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import array_sha256

#: default tolerance on sampling uniformity: max |dt_k - dt| / dt
UNIFORM_RTOL = 1e-3
#: fewest samples a record may have
MIN_SAMPLES = 16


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
        Commanded current [A] (or voltage [V] when ``meta['command'] == 'voltage'``).
    name : str
        Short identifier (file stem by default).
    meta : dict
        Provenance and test conditions: ``source``, ``amplitude`` [m], ``frequency`` [Hz], ``current`` [A],
        ``excitation``, ``velocity`` (how v was obtained), original units, ...
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    i: np.ndarray
    name: str = "record"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for k in ("t", "x", "v", "f", "i"):
            setattr(self, k, np.ascontiguousarray(getattr(self, k), dtype=np.float64))
        validate_arrays(
            {"t": self.t, "x": self.x, "v": self.v, "f": self.f, "i": self.i},
            source=str(self.meta.get("source", self.name)),
            command=str(self.meta.get("command", "current")),
        )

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
        )

    def to_frame(self):
        """The record as a :class:`pandas.DataFrame` with columns t, x, v, f, i (SI)."""
        import pandas as pd

        return pd.DataFrame({"t": self.t, "x": self.x, "v": self.v, "f": self.f, "i": self.i})

    def summary(self) -> dict[str, float]:
        """Operating range: amplitude [m], peak velocity [m/s], peak force [N], current range [A]."""
        return {
            "amplitude": float(0.5 * np.ptp(self.x)),
            "v_peak": float(np.max(np.abs(self.v))),
            "f_peak": float(np.max(np.abs(self.f))),
            "i_min": float(self.i.min()),
            "i_max": float(self.i.max()),
            "frequency": float(self.meta.get("frequency", np.nan) or np.nan),
            "duration": self.duration,
            "fs": self.fs,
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
    no duplicates; uniform sampling within ``uniform_rtol``; non-negative current.

    Parameters
    ----------
    cols : dict of str to ndarray
        Columns by field name; ``t`` is required.
    source : str
        File name used in messages.
    command : str
        ``'current'`` (must be >= 0) or ``'voltage'``.
    row_offset : int
        Added to 0-based sample indices in messages (e.g. 2 for a CSV with a header: file line numbers).
    """
    lengths = {k: np.asarray(v).shape[0] for k, v in cols.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"'{k}' {n}" for k, n in lengths.items())
        raise DataError(f"{source}: columns have different lengths ({desc}); give every column one value per sample")
    n = next(iter(lengths.values()))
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
            "sort the rows and drop repeated samples"
        )
    dt = (t[-1] - t[0]) / (n - 1)
    dev = np.abs(d - dt) / dt
    if dev.max() > uniform_rtol:
        k = int(np.argmax(dev)) + 1
        raise DataError(
            f"{source}: column 't' is not uniformly sampled: step {d[k - 1]:.6g} s at row {k + row_offset} vs mean "
            f"{dt:.6g} s ({100 * dev.max():.2g}% off, tolerance {100 * uniform_rtol:.2g}%); resample to a uniform "
            "grid or split the record at the gap"
        )
    if "i" in cols and command == "current":
        i = np.asarray(cols["i"], dtype=np.float64)
        if (i < 0).any():
            k = int(np.flatnonzero(i < 0)[0])
            raise DataError(
                f"{source}: column 'i' has a negative current {i[k]:.6g} A at row {k + row_offset}; an MR damper "
                "current is >= 0 (check the sign or the column mapping)"
            )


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

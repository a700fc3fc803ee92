"""Prediction metrics of a damper model on one record, and their aggregation by test factor.

Per record (free-run force prediction ``fhat`` against measured ``f``):

``rmse`` [N]
    ``sqrt(mean((fhat - f)^2))``.
``nrmse`` [-]
    ``||f - fhat|| / ||f - mean(f)||`` (0: perfect, 1: no better than the mean force).
``fit_percent`` [%]
    ``100 (1 - nrmse)`` (MATLAB's ``compare`` figure).
``rmse_over_fmax`` [-]
    ``rmse / max|f|``, the UTFSM thesis's figure.
``peak_error`` [N], ``peak_error_rel`` [-]
    ``max|fhat| - max|f|`` and its ratio to ``max|f|``.
``energy_*``
    Dissipated energy. For periodic records (a ``frequency`` is given and the displacement has at least
    two upward crossings of its mean) the energy per cycle ``oint f dx`` [J] averaged over the complete
    cycles (the first skipped when there are three or more); otherwise the total ``int f xdot dt`` [J].
    ``energy_error_rel = (E_model - E_measured) / E_measured``.
``sse`` [N^2], ``sst`` [N^2]
    ``sum((fhat - f)^2)`` and ``sum((f - mean(f))^2)``, for pooling records (:func:`aggregate`).

Masked samples (``valid`` False: a saturated sensor and its guard band, see :mod:`sysid.data.saturation`) are
left out of every figure: sums and means run over the valid samples, the peak over them, the per-cycle energy
over the complete cycles that hold no masked sample (the total ``int f xdot dt`` over the intervals between two
valid samples when none is left); ``n`` counts the valid samples and ``n_masked`` the others.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from sysid._errors import DataError

__all__ = ["FACTORS", "aggregate", "by_factor", "cycle_bounds", "dissipated_energy", "record_metrics"]

#: test factors metrics are disaggregated by
FACTORS = ("amplitude", "frequency", "current")


def cycle_bounds(x: np.ndarray) -> np.ndarray:
    """Indices of the upward crossings of the mean displacement (with 5% hysteresis against noise)."""
    xc = x - np.mean(x)
    h = 0.05 * np.max(np.abs(xc)) if xc.size else 0.0
    out = []
    armed = False
    for k in np.flatnonzero((xc < -h) | (xc > 0)):
        if xc[k] < -h:
            armed = True
        elif armed and xc[k] > 0:
            out.append(k)
            armed = False
    return np.asarray(out, dtype=int)


def dissipated_energy(f: np.ndarray, x: np.ndarray, v: np.ndarray, dt: float, periodic: bool,
                      bounds: np.ndarray | None = None, valid: np.ndarray | None = None) -> tuple[float, str]:
    """Dissipated energy [J] and what it is (``'per cycle'`` or ``'total'``); see module docstring.

    ``valid`` (bool, optional) masks samples out: cycles holding one are skipped, and the total integrates
    only the intervals whose two ends are valid.
    """
    if periodic:
        b = cycle_bounds(x) if bounds is None else bounds
        if b.size >= 2:
            b = b[1:] if b.size >= 4 else b
            pairs = [(a, c) for a, c in zip(b[:-1], b[1:], strict=True) if valid is None or valid[a : c + 1].all()]
            if pairs:
                e = [float(np.sum(0.5 * (f[a + 1 : c + 1] + f[a:c]) * np.diff(x[a : c + 1]))) for a, c in pairs]
                return float(np.mean(e)), "per cycle"
    if valid is None:
        return float(np.trapezoid(f * v, dx=dt)), "total"
    g = f * v
    both = valid[1:] & valid[:-1]
    return float(np.sum(0.5 * (g[1:] + g[:-1])[both]) * dt), "total"


def record_metrics(f: np.ndarray, fhat: np.ndarray, x: np.ndarray, v: np.ndarray, dt: float,
                   frequency: float | None = None, valid: np.ndarray | None = None) -> dict[str, Any]:
    """Metrics of one free-run prediction (see the module docstring for definitions and units).

    Parameters
    ----------
    f, fhat : ndarray
        Measured and predicted force [N].
    x, v : ndarray
        Displacement [m] and velocity [m/s] (for the dissipated energy).
    dt : float
        Sample interval [s].
    frequency : float, optional
        Test frequency [Hz] of a periodic record (energy per cycle).
    valid : ndarray of bool, optional
        Samples to score (``record.valid``); None: all.
    """
    f = np.asarray(f, dtype=float)
    fhat = np.asarray(fhat, dtype=float)
    m = None if valid is None else np.asarray(valid, dtype=bool)
    if m is not None and m.all():
        m = None
    fs_, fh_ = (f, fhat) if m is None else (f[m], fhat[m])
    if fs_.size == 0:
        raise DataError("every sample of the record is masked (saturated sensor); nothing to score: drop the record")
    e = fh_ - fs_
    den = float(np.linalg.norm(fs_ - fs_.mean()))
    nrmse = float(np.linalg.norm(e) / den) if den > 0 else float("nan")
    fmax = float(np.max(np.abs(fs_)))
    pmod = float(np.max(np.abs(fh_)))
    periodic = frequency is not None and np.isfinite(frequency) and frequency > 0
    bounds = cycle_bounds(x) if periodic else None
    em, kind = dissipated_energy(f, x, v, dt, periodic, bounds, m)
    eh, _ = dissipated_energy(fhat, x, v, dt, kind == "per cycle", bounds, m)
    out = {
        "n": int(fs_.size),
        "rmse": float(np.sqrt(np.mean(e**2))),
        "nrmse": nrmse,
        "fit_percent": 100.0 * (1.0 - nrmse),
        "rmse_over_fmax": float(np.sqrt(np.mean(e**2)) / fmax) if fmax > 0 else float("nan"),
        "peak_measured": fmax,
        "peak_model": pmod,
        "peak_error": pmod - fmax,
        "peak_error_rel": float((pmod - fmax) / fmax) if fmax > 0 else float("nan"),
        "energy_kind": kind,
        "energy_measured": em,
        "energy_model": eh,
        "energy_error_rel": float((eh - em) / em) if em != 0 else float("nan"),
        "sse": float(np.sum(e**2)),
        "sst": den**2,
    }
    if m is not None:
        out["n_masked"] = int(f.size - fs_.size)
    return out


_MEAN_KEYS = ("rmse", "nrmse", "fit_percent", "rmse_over_fmax", "peak_error", "peak_error_rel", "energy_error_rel")


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean of the per-record metrics (each record counts once) plus the pooled RMSE and NRMSE.

    Rows need the per-record metrics and, for pooling, ``sse`` and ``sst`` (sums of squares).
    """
    out: dict[str, Any] = {"records": len(rows)}
    if not rows:
        return out
    for k in _MEAN_KEYS:
        vals = np.array([r[k] for r in rows if r.get(k) is not None and np.isfinite(r[k])], dtype=float)
        out[k] = float(vals.mean()) if vals.size else float("nan")
    out["nrmse_max"] = float(max(r["nrmse"] for r in rows))
    if all("sse" in r for r in rows):
        n = sum(r["n"] for r in rows)
        out["rmse_pooled"] = float(np.sqrt(sum(r["sse"] for r in rows) / n))
        sst = sum(r["sst"] for r in rows)
        out["nrmse_pooled"] = float(np.sqrt(sum(r["sse"] for r in rows) / sst)) if sst > 0 else float("nan")
    return out


_LEVEL_FORMATS = {"amplitude": lambda v: f"{1e3 * v:.3g} mm", "frequency": lambda v: f"{v:.3g} Hz"}


def _level(v: Any, factor: str, command_unit: str = "A") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    if isinstance(v, str):
        return v
    if factor == "current":
        return f"{float(v):.3g} {command_unit}"
    fmt = _LEVEL_FORMATS.get(factor)
    return f"{v}" if fmt is None else fmt(float(v))


def by_factor(rows: Iterable[dict[str, Any]], factors: Sequence[str] = FACTORS,
              command_unit: str = "A") -> dict[str, dict[str, Any]]:
    """Aggregate per-record metric rows by each test factor (rows carry ``amplitude``, ``frequency``,
    ``current`` as numbers, strings such as ``'random'``, or None); command levels are labelled in
    ``command_unit`` (``'A'`` or ``'V'``)."""
    rows = list(rows)
    out: dict[str, dict[str, Any]] = {}
    for fac in factors:
        groups: dict[str, list[dict[str, Any]]] = {}
        keys: dict[str, float] = {}
        for r in rows:
            lev = _level(r.get(fac), fac, command_unit)
            groups.setdefault(lev, []).append(r)
            val = r.get(fac)
            keys[lev] = float(val) if isinstance(val, int | float) and np.isfinite(val) else np.inf
        out[fac] = {lev: aggregate(groups[lev]) for lev in sorted(groups, key=lambda s: (keys[s], s))}
    return out

"""Reference controller network (paper section 3.2): the ideal F+NS damper force from motion histories.

The network maps ``x`` and ``xdot`` at ``k, k-d, ..., k-5d`` (``d = lag_step`` samples) to the
gain-normalised force ``f_ref / g = (Ahat sgn(xdot) - x) / 2`` [m]; in closed loop the output is multiplied
by the calibrated gain ``g`` [N/m]. It is trained on harmonic motion over a grid of amplitudes and
frequencies around the structure's first mode and verified on independent motion: off-grid amplitudes and
frequencies, and amplitude-modulated motion.

Design note: at 1 kHz six consecutive samples span 5 ms, under 1% of a period at 1.14 Hz, so with
``d = 1`` the network can infer the amplitude only through the frequency it was trained at. A larger
``lag_step`` lets the lags see the curvature of the motion (and so its frequency); it is a hyperparameter
of the search.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid.metrics import regression_metrics
from sysid.models.narx import NARXRegressor
from sysid.models.reference import harmonic_motion, modulated_motion

__all__ = ["training_motion", "random_harmonic", "verification_motion", "make_reference_model",
           "evaluate_reference"]


def training_motion(f1: float, *, amplitudes: Sequence[float] = (1e-3, 2.5e-3, 4e-3, 6e-3, 8e-3, 10e-3),
                    ratios: Sequence[float] = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4), fs: float = 1000.0,
                    cycles: float = 2.0) -> list[dict[str, Any]]:
    """Harmonic motion over an amplitude x frequency grid (frequencies ``ratios * f1`` [Hz])."""
    out = []
    for a in amplitudes:
        for r in ratios:
            d = harmonic_motion(a, r * f1, fs=fs, cycles=cycles, phase=0.0)
            d["name"] = f"A{a * 1e3:g}mm_f{r:g}f1"
            out.append(d)
    return out


def random_harmonic(f1: float, n: int, *, amplitude_range=(1e-3, 10e-3), ratio_range=(0.8, 1.4), cycles=1.0,
                    fs: float = 1000.0, seed: int = 0, prefix: str = "rand") -> list[dict[str, Any]]:
    """Harmonic records at ``n`` random (amplitude, frequency) points inside the given ranges (seeded)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = rng.uniform(*amplitude_range)
        r = rng.uniform(*ratio_range)
        d = harmonic_motion(a, r * f1, fs=fs, cycles=cycles, phase=rng.uniform(0, 2 * np.pi))
        d["name"] = f"{prefix}_A{a * 1e3:.2f}mm_f{r:.3f}f1"
        out.append(d)
    return out


def verification_motion(f1: float, *, fs: float = 1000.0, seed: int = 1) -> dict[str, list[dict[str, Any]]]:
    """Independent motion: off-grid amplitudes/frequencies (harmonic) and amplitude-modulated records."""
    rng = np.random.default_rng(seed)
    harm = []
    for a, r in [(1.7e-3, 0.85), (3.3e-3, 1.05), (5.1e-3, 1.15), (7.3e-3, 1.25), (9.1e-3, 0.95), (4.6e-3, 1.35)]:
        d = harmonic_motion(a, r * f1, fs=fs, cycles=3.0, phase=rng.uniform(0, 2 * np.pi))
        d["name"] = f"offgrid_A{a * 1e3:g}mm_f{r:g}f1"
        harm.append(d)
    mod = []
    for j, (a, r) in enumerate([(5e-3, 1.0), (6e-3, 1.2)]):
        d = modulated_motion(a, r * f1, mod_frequency=0.1 * f1, depth=0.5, fs=fs, duration=10.0, seed=seed + j)
        d["name"] = f"modulated_A{a * 1e3:g}mm_f{r:g}f1"
        mod.append(d)
    return {"off-grid harmonic": harm, "amplitude-modulated": mod}


def make_reference_model(*, lags: int = 5, lag_step: int = 1, hidden: Sequence[int] = (10, 10), seed: int = 0,
                         **lm: Any) -> NARXRegressor:
    """The reference network: ``x``, ``v`` at lags ``0..lags`` (spacing ``lag_step``) -> ``f_ref / g`` [m]."""
    return NARXRegressor(
        inputs=["x", "v"], output="f", lags={"x": list(range(lags + 1)), "v": list(range(lags + 1))},
        lag_step=lag_step, hidden=tuple(hidden), units={"x": "m", "v": "m/s", "f": "m (force / gain)"},
        seed=seed, **lm,
    )


def evaluate_reference(model: NARXRegressor, records: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], list]:
    """NRMSE of the normalised F+NS force over records (aggregate and per record)."""
    preds = model.predict([{k: r[k] for k in ("x", "v", "f")} for r in records], mode="one-step")
    preds = preds if isinstance(preds, list) else [preds]
    rows = []
    for r, p in zip(records, preds, strict=True):
        m = regression_metrics(r["f"], p)
        rows.append({"record": r.get("name", "?"), **m})
    agg = regression_metrics([r["f"] for r in records], preds)
    agg["mode"] = "one-step (no output feedback: inputs are the motion)"
    agg["unit"] = "m (force / gain)"
    return agg, rows

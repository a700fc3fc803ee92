"""Shared plumbing of the network commands: data loading, LM options, progress, cards and figures."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import read_json
from sysid.models.narx import NARXRegressor

__all__ = ["parse_lags", "parse_hidden", "load_series", "Progress", "network_card", "load_network",
           "predict_frame"]


def parse_lags(text: str) -> dict[str, list[int]]:
    """Parse ``u1=0:4,u2=0:4,y=1:4`` (inclusive ranges; ``a:b:step`` and single lags allowed)."""
    out: dict[str, list[int]] = {}
    if not text:
        raise DataError("--lags is required, e.g. --lags u=0:4,y=1:4")
    for part in text.split(","):
        if "=" not in part:
            raise DataError(f"--lags: '{part}' is not NAME=RANGE; write e.g. u=0:4 (inclusive) or u=2")
        name, rng = (s.strip() for s in part.split("=", 1))
        try:
            bits = [int(b) for b in rng.split(":")]
        except ValueError:
            raise DataError(f"--lags: '{rng}' for '{name}' is not an integer range like 0:4") from None
        if len(bits) == 1:
            lags = bits
        elif len(bits) in (2, 3):
            step = bits[2] if len(bits) == 3 else 1
            lags = list(range(bits[0], bits[1] + 1, step))
        else:
            raise DataError(f"--lags: '{rng}' for '{name}' has too many ':'")
        if not lags or min(lags) < 0:
            raise DataError(f"--lags: '{rng}' for '{name}' gives no non-negative lags")
        out.setdefault(name, []).extend(lags)
    return out


def parse_hidden(text: str | Sequence[int]) -> tuple[int, ...]:
    """Parse ``10,10`` into hidden-layer widths."""
    if not isinstance(text, str):
        return tuple(int(h) for h in text)
    try:
        h = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise DataError(f"--hidden: '{text}' is not a comma-separated list of widths like 10,10") from None
    if not h or min(h) < 1:
        raise DataError(f"--hidden: '{text}' needs at least one layer of width >= 1")
    return h


def load_series(paths: Sequence[str], names: Sequence[str], *, units: Mapping[str, str] | None = None,
                kinds: Mapping[str, str] | None = None) -> list[dict[str, np.ndarray]]:
    """Read CSV/Parquet/.mat time series and pick the named columns (one record per file).

    Raises :class:`DataError` naming the file, column and row for a missing column or a NaN/inf value.
    """
    from sysid.data import read_table
    from sysid.data.units import factor

    out = []
    for p in paths:
        df, _, off = read_table(p)
        rec: dict[str, np.ndarray] = {}
        for n in names:
            if n not in df.columns:
                raise DataError(f"{p}: column '{n}' not found; the file has columns {', '.join(map(str, df.columns))}"
                                " (choose --inputs/--output among them)")
            a = df[n].to_numpy(dtype=float)
            bad = ~np.isfinite(a)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise DataError(f"{p}: column '{n}' has {int(bad.sum())} NaN/inf values (first at row {k + off}); "
                                "drop or interpolate them")
            if units and n in units:
                a = a * factor(n, units[n], source=str(p), kind=(kinds or {}).get(n))
            rec[n] = a
        rec["name"] = Path(p).stem  # type: ignore[assignment]
        out.append(rec)
    return out


class Progress:
    """Per-epoch LM callback that prints a progress line every ``every`` epochs (to stderr)."""

    def __init__(self, label: str, every: int = 10, quiet: bool = False) -> None:
        self.label, self.every, self.quiet = label, every, quiet
        self.t0 = time.perf_counter()

    def __call__(self, s: Any) -> None:
        if self.quiet or s.epoch % self.every:
            return
        print(f"  [{self.label}] epoch {s.epoch:4d}  train mse {s.loss:.3e}  val mse {s.val_loss:.3e}  "
              f"mu {s.mu:.1e}  ({time.perf_counter() - self.t0:.1f} s)", file=sys.stderr, flush=True)


def network_card(model: NARXRegressor, model_type: str, metrics: dict[str, Any], *, extra: Mapping[str, Any],
                 provenance: dict[str, Any]) -> dict[str, Any]:
    """The machine-readable card of a network (schema shared with the Bouc-Wen cards)."""
    n_w = int(sum(W.size + b.size for W, b in model.weights_))
    res = model.result_
    params = {
        "n_weights": {"value": n_w, "stderr": None},
        "hidden": {"value": list(model.hidden) if not isinstance(model.hidden, int) else [model.hidden],
                   "stderr": None},
        "lag_step": {"value": int(model.lag_step), "stderr": None},
        "activation": {"value": model.activation, "stderr": None},
    }
    return {
        "model_type": model_type,
        "model_path": ".",
        "inputs": list(model.inputs),
        "output": model.output,
        "lags": {k: list(v) for k, v in (model.lags or {}).items()},
        "transforms": dict(model.transforms or {}),
        "units": dict(model.units or {}),
        "clip": list(model.clip) if model.clip is not None else None,
        "parameters": params,
        "training": {"stop_reason": res.stop_reason, "epochs": int(res.epochs), "best_epoch": int(res.best_epoch),
                     "best_loss": float(res.best_loss), "best_val_loss": float(res.best_val_loss),
                     "trainer": "Levenberg-Marquardt (sysid.train.lm, trainlm semantics)",
                     "mu0": float(model.mu), "regularization": model.regularization},
        "metrics": metrics,
        **extra,
        "provenance": provenance,
    }


def load_network(model_dir: str | Path) -> tuple[NARXRegressor, dict[str, Any]]:
    """Load a network folder written by ``python -m sysid.fit narx|inverse|reference|tune``."""
    model_dir = Path(model_dir)
    card_path = model_dir / "card.json"
    if not card_path.exists():
        raise DataError(f"{model_dir}: no card.json; point at a folder written by python -m sysid.fit")
    card = read_json(card_path)
    return NARXRegressor.load(model_dir / card.get("model_path", ".")), card


def predict_frame(model_dir: str | Path, frame, mode: str | None = None, source: str = "<frame>",
                  columns: Mapping[str, str] | None = None, units: Mapping[str, str] | None = None):
    """Run a saved network on a table; returns ``(output_name, values)`` (see :mod:`sysid.predict`).

    Input columns are read by signal name (``--columns`` maps a signal to another column name, ``--units``
    converts; e.g. an inverse model reads ``v`` [m/s] and ``f`` [N]). Free-run mode seeds the output
    feedback with the first measured lags, so it needs the output column too.
    """
    from sysid.data.units import factor

    model, card = load_network(model_dir)
    columns, units = dict(columns or {}), dict(units or {})
    fb = any(sp.signal == model.output for sp in model.regressors_)
    mode = mode or ("free-run" if fb else "one-step")
    need = list(model.inputs) + ([model.output] if fb else [])
    rec: dict[str, np.ndarray] = {}
    kinds = {"v": "velocity", "f": "force", "x": "length", "i": "current"} if card["model_type"] != "narx" else {}
    for n in need:
        col = columns.get(n, n)
        if col not in frame.columns:
            raise DataError(f"{source}: column '{col}' (signal '{n}' of the model) not found; the file has "
                            f"{', '.join(map(str, frame.columns))}; map it with --columns {n}=NAME")
        a = frame[col].to_numpy(dtype=float)
        if n in units:
            a = a * factor(n, units[n], source=source, kind=kinds.get(n, "length") if kinds else None)
        rec[n] = a
    return model.output, model.predict(rec, mode=mode)

"""``python -m sysid.fit narx``: an LM-trained NARX network on any time series or on damper records, with a card.

Generic series (``--data FILE...`` with any columns) or damper records (``--dataset NAME``, or ``--data`` when every
input and the output is a damper field ``x, v, f, i``; the data options of :mod:`sysid.data.options`). Lags count
samples, so every record must have the same sample interval: records of several rates are refused unless
``--resample DT`` decimates them to a common one. ``--loss simulation`` fine-tunes a model with output feedback on
its free-run error (:mod:`sysid.train.simulation`); the card then holds the one-step and free-run metrics before and
after the fine-tuning. ``--grey-box DIR`` models the residual of a Bouc-Wen card (``python -m sysid.fit bouc-wen``)
and predicts ``f = f_bouc_wen + residual``; ``--compare DIR`` scores a Bouc-Wen card on the same validation samples,
side by side.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._cli import add_stride_option
from sysid._errors import DataError
from sysid.data.options import DataOptions
from sysid.fit._networks import _check_epochs, _common, _lm_kwargs, _print_metrics
from sysid.networks.series import NARX_PLATEAU, train_narx

__all__ = ["add_parser", "run_narx", "train_narx"]

#: fields of a damper record that a NARX may read (``f_bw``: the Bouc-Wen force of ``--grey-box``)
DAMPER_FIELDS = ("x", "v", "f", "i")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the ``narx`` subcommand."""
    from sysid.data.options import add_data_options

    p = sub.add_parser("narx", help="NARX network on any CSV/Parquet time series or on damper records")
    add_data_options(p)
    p.add_argument("--inputs", required=True, help="input columns, e.g. u1,u2 (damper records: x,v,i)")
    p.add_argument("--output", required=True, help="output column, e.g. y (damper records: f)")
    p.add_argument("--lags", required=True, help="inclusive lag ranges, e.g. u1=0:4,u2=0:4,y=1:4 (y=.. = feedback)")
    p.add_argument("--transforms", default=None, help="per-signal transforms, e.g. u1=abs,u2=sgn")
    p.add_argument("--lag-step", type=int, default=1, help="lag spacing in samples (default 1)")
    p.add_argument("--output-clip", default=None, metavar="LO:HI",
                   help="bounds of the output (also applied to fed-back predictions); for generic series the "
                        "older spelling --clip LO:HI still works")
# argparse declarations of the NARX options: the same call shape as fit/_networks.py and
# data/options.py (duplicates), different options
    p.add_argument("--loss", default="one-step", choices=["one-step", "simulation", "free-run"],
                   help="one-step: series-parallel training only (default); simulation (= free-run): then "
                        "fine-tune on the windowed free-run error, early-stopped on the free-run validation error "
                        "(needs output lags)")
    p.add_argument("--window", type=int, default=200, help="--loss simulation: samples per seeded window (200)")
    p.add_argument("--sim-epochs", type=int, default=50, help="--loss simulation: LM epochs of the fine-tuning (50)")
    p.add_argument("--patience", type=int, default=None,
                   help="stop when the validation error has not improved by --tol (relative) in this many epochs "
                        "(default 20 with --loss one-step, 10 for the series-parallel stage before a fine-tuning; "
                        "0: off, MATLAB trainlm exactly)")
    p.add_argument("--tol", type=float, default=None,
                   help="relative improvement that --patience epochs must bring (default 3e-4 with --loss one-step, "
                        "1e-3 with simulation)")
    add_stride_option(p, 1)
    p.add_argument("--resample", default=None, metavar="DT",
                   help="damper records: decimate every record to this sample interval (e.g. 5ms, 0.005) when "
                        "their rates differ; lags count samples, so mixed rates are refused without it")
    p.add_argument("--grey-box", default=None, metavar="DIR",
                   help="damper records: model the residual of this Bouc-Wen card (python -m sysid.fit bouc-wen); "
                        "predictions are f_bouc_wen + residual; 'f_bw' may be one of --inputs")
    p.add_argument("--compare", default=None, metavar="DIR",
                   help="score this Bouc-Wen card on the same validation samples, side by side in the card")
    _common(p, "10")
    p.set_defaults(run=run_narx)


# ------------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------------
def _names(a: argparse.Namespace) -> tuple[list[str], str]:
    inputs = [s.strip() for s in str(a.inputs).split(",") if s.strip()]
    if not inputs:
        raise DataError("--inputs: give at least one input column, e.g. --inputs u1,u2")
    return inputs, str(a.output).strip()


def _is_damper(data: DataOptions, inputs: Sequence[str], output: str) -> bool:
    if data.dataset:
        return True
    names = set(inputs) | {output}
    return names <= {*DAMPER_FIELDS, "f_bw"} and output in DAMPER_FIELDS


def parse_interval(text: str) -> float:
    """``--resample``: a sample interval (``5ms``, ``0.005``, ``0.005s``, ``200Hz``) in seconds."""
    import re

    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(ms|s|hz|khz)?\s*", str(text), flags=re.IGNORECASE)
    try:
        v = float(m.group(1)) if m else float("nan")
    except ValueError:
        v = float("nan")
    if not (v > 0 and np.isfinite(v)):
        raise DataError(f"--resample: '{text}' is not a sample interval; write e.g. --resample 5ms (or 0.005, 200Hz)")
    unit = (m.group(2) or "s").lower()
    return {"ms": v * 1e-3, "s": v, "hz": 1.0 / v, "khz": 1e-3 / v}[unit]


def _decimate(rec: Any, q: int) -> Any:
    """A damper record decimated by ``q`` (anti-alias FIR, zero phase), valid samples eroded by the filter."""
    from dataclasses import replace

    from scipy import signal

    if q == 1:
        return rec
    if rec.n < 30 * q:
        raise DataError(f"record {rec.name}: {rec.n} samples are too few to decimate by {q}; drop it or resample less")
    cols = {k: signal.decimate(getattr(rec, k), q, ftype="fir", zero_phase=True) for k in ("x", "v", "f", "i")}
    t = rec.t[::q][: cols["x"].size]
    valid = None
    if rec.valid is not None:
        bad = ~np.asarray(rec.valid, dtype=bool)
        reach = np.convolve(bad.astype(float), np.ones(2 * 10 * q + 1), mode="same") > 0  # FIR reach 10 q
        valid = (~reach)[::q][: t.size]
    meta = dict(rec.meta, resampled=f"decimated by {q} (FIR anti-alias, zero phase) from {rec.dt * 1e3:.4g} ms")
    return replace(rec, t=t, **{k: v[: t.size] for k, v in cols.items()}, meta=meta, valid=valid)


def common_rate(train: Sequence[Any], val: Sequence[Any], resample: str | None) -> tuple[list, list, str | None]:
    """Damper records on one sample interval: unchanged when they share it, decimated to ``--resample``, else
    a :class:`DataError` listing the rates (lags count samples: mixed rates would mix time spans)."""
    recs = list(train) + list(val)
    dts = np.array([r.dt for r in recs])
    if resample is None:
        if np.all(np.abs(dts - dts[0]) <= 1e-6 * dts[0]):
            return list(train), list(val), None
        groups: dict[float, list[str]] = {}
        for r, dt in zip(recs, dts, strict=True):
            groups.setdefault(round(float(dt) * 1e3, 6), []).append(r.name)
        desc = "; ".join(f"{dt:g} ms: {len(n)} record(s) ({', '.join(n[:3])}{', ...' if len(n) > 3 else ''})"
                         for dt, n in sorted(groups.items()))
        raise DataError(f"the records have different sample intervals ({desc}); NARX lags count samples, so a lag "
                        f"would mean a different time in each. Pass --resample {max(groups):g}ms to decimate all to "
                        "the coarsest interval, or use records of one rate")
    dt = parse_interval(resample)
    out = []
    for r in recs:
        q = dt / r.dt
        if abs(q - round(q)) > 1e-3 * q or round(q) < 1:
            raise DataError(f"--resample {resample}: record {r.name} has a {r.dt * 1e3:.6g} ms interval, which does "
                            f"not divide {dt * 1e3:.6g} ms; choose an interval that is a whole multiple of every "
                            "record's")
        out.append(_decimate(r, int(round(q))))
    note = f"every record decimated to {dt * 1e3:g} ms (--resample {resample})"
    return out[: len(train)], out[len(train):], note


def _damper_series(records: Sequence[Any], grey: Any | None) -> list[dict[str, Any]]:
    """Damper records as series dicts (``x, v, f, i``, ``f_bw`` with a grey-box model, ``name``, ``dt``,
    ``command_unit``)."""
    from sysid.data.command import command_label

    out = []
    for r in records:
        d: dict[str, Any] = {k: np.asarray(getattr(r, k), dtype=float) for k in DAMPER_FIELDS}
        if grey is not None:
            d["f_bw"] = np.asarray(grey.force(r.dt, r.x, r.v, r.i), dtype=float)
        if r.valid is not None and not np.all(r.valid):
            d["valid"] = np.asarray(r.valid, dtype=bool)
        d["name"], d["dt"] = r.name, float(r.dt)
        d["command_unit"] = command_label([r])[1]
        out.append(d)
    return out


def load_data(a: argparse.Namespace, inputs: Sequence[str], output: str, grey: Any | None, *,
              data: DataOptions | None = None) -> tuple[list[dict], list[dict], str, str | None]:
    """Training and validation series of the command, the data source's name and a resampling note.

    ``data`` are the data options to read (default: the command's own, ``DataOptions.from_args(a)``); the
    other options (``--resample``, ``--grey-box``, ``--compare``) come from ``a``.
    """
    from sysid.data.options import records_from_args

    data = DataOptions.from_args(a) if data is None else data
    if _is_damper(data, inputs, output):
        train, val = records_from_args(data)
        train, val, note = common_rate(train, val, getattr(a, "resample", None))
        return _damper_series(train, grey), _damper_series(val, grey), data.dataset or "files", note
    given = [opt for attr, opt in (("dataset", "--dataset"), ("columns", "--columns"), ("units", "--units"),
                                   ("sample_rate", "--sample-rate"), ("current", "--current"), ("clip", "--clip"))
             if getattr(data, attr)]
    given += [opt for attr, opt in (("resample", "--resample"), ("grey_box", "--grey-box"), ("compare", "--compare"))
              if getattr(a, attr, None)]
    if given:
        raise DataError(f"{', '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to damper records (inputs and "
                        f"output among x, v, f, i); for generic series drop {'them' if len(given) > 1 else 'it'}")
    if not data.data:
        raise DataError("no training data: give --data FILE... (CSV/Parquet/.mat) or --dataset NAME")
    from sysid.data.series import load_series

    names = list(dict.fromkeys([*inputs, output]))
    train = load_series(data.data, names)
    val = load_series(data.validate, names) if data.validate else []
    return train, val, Path(data.data[0]).stem, None


def _parse_bounds(text: str | None, option: str) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        lo, hi = (float(s) for s in str(text).split(":"))
    except ValueError:
        raise DataError(f"{option}: '{text}' is not lo:hi") from None
    return lo, hi


# ------------------------------------------------------------------------------------------------
# narx
# ------------------------------------------------------------------------------------------------
class _Search:
    """The finished search as :func:`train_narx` reads it: ``summary`` and ``markdown(out)``."""

    def __init__(self, summary: dict[str, Any], markdown: Any) -> None:
        self.summary, self.markdown = summary, markdown


def run_narx(a: argparse.Namespace) -> int:
    """Train a NARX network and write its card (:func:`train_narx`)."""
    from sysid._cli import parse_lags, parse_mapping
    from sysid.train.narx import _loss_mode
    from sysid.train.simulation import SIMULATION_LM

    _check_epochs(a)
    inputs, output = _names(a)
    lags = parse_lags(a.lags)
    transforms = parse_mapping(getattr(a, "transforms", None), "transforms") or None
    clip = _parse_bounds(getattr(a, "output_clip", None), "--output-clip")
    data = DataOptions.from_args(a)
    if data.clip and "=" not in str(data.clip):  # the older --clip LO:HI: the output bounds
        if clip is not None:
            raise DataError("give the output bounds once: --output-clip LO:HI (not also --clip LO:HI)")
        clip = _parse_bounds(data.clip, "--clip")
        data = data.replace(clip=None)
    grey = None
    if getattr(a, "grey_box", None):
        from sysid.artefacts import load_bouc_wen

        grey = (load_bouc_wen(a.grey_box), str(a.grey_box))  # the model and its folder
        if output != "f":
            raise DataError(f"--grey-box adds a Bouc-Wen force model: the output must be f, not {output!r}")
    notes: list[str] = []
    train, val, source, note = load_data(a, inputs, output, grey[0] if grey else None, data=data)
    test: list[dict] = []
    if note:
        notes.append(note)
    net = _lm_kwargs(a, "narx")
    if getattr(a, "normalize", None):
        net["normalize"] = a.normalize
    loss = _loss_mode(getattr(a, "loss", "one-step"))
    patience, tol = getattr(a, "patience", None), getattr(a, "tol", None)
    p0, t0 = NARX_PLATEAU[loss]
    net["lm"] = net["lm"].replace(patience=(p0 if patience is None else patience) or None,
                                  tol=t0 if tol is None else tol)
    sim_lm = SIMULATION_LM.replace(epochs=getattr(a, "sim_epochs", 50), max_fail=a.max_fail)
    if patience is not None or tol is not None:  # given explicitly: both stages
        sim_lm = sim_lm.replace(patience=(sim_lm.patience if patience is None else patience) or None,
                                tol=sim_lm.tol if tol is None else tol)
    units = ({"x": "m", "v": "m/s", "f": "N", "i": train[0].get("command_unit", "A"), "f_bw": "N"}
             if train and "dt" in train[0] else None)
    if units:
        units = {k: u for k, u in units.items() if k in {*inputs, output}}
    search = getattr(a, "_search", None)
    if isinstance(search, dict):  # `tune narx`: {"summary": ..., "markdown": callable(out)}
        search = _Search(search["summary"], search["markdown"])
    damper = bool(train) and "dt" in train[0]
    card = train_narx(a.out, train, val, test, inputs=inputs, output=output, lags=lags, transforms=transforms,
                      lag_step=a.lag_step, clip=clip, units=units, seed=a.seed, stride=getattr(a, "stride", 1),
                      loss=getattr(a, "loss", "one-step"), window=getattr(a, "window", 200), simulation_lm=sim_lm,
                      net=net, grey_box=grey, compare=getattr(a, "compare", None), source=source, notes=notes,
                      search=search, early_stop="block" if damper else "end")
    _print_metrics(a.out, card["metrics"])
    for w in (card.get("early_stopping") or {}).get("warnings", []):
        print(f"warning: {w}")
    return 0

"""The generic NARX recipe: train a NARX network on time series or damper records and write its card.

``python -m sysid.fit narx`` and ``tune narx`` call :func:`train_narx`. Output-error fine-tuning, grey-box
models (a Bouc-Wen card plus a NARX on its residual) and a side-by-side comparison with a Bouc-Wen card are
described in :mod:`sysid.fit._narx` (the command) and :mod:`sysid.train.simulation`.
"""

from __future__ import annotations

import copy
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import atomic_dir, file_sha256
from sysid.report import md_table, provenance, write_card

#: plateau stop (patience, tol) of the series-parallel training of ``narx`` by ``--loss`` (``--patience`` / ``--tol``
#: override it), chosen on the Bouc-Wen oscillator benchmark (benchmarks/README.md): with one-step training only,
#: (20, 3e-4) keeps the free-run error within 1% of trainlm's max_fail stop; before an output-error fine-tuning the
#: series-parallel stage only gives the start, and (10, 1e-3) ends it 2-3x sooner. On the five damper networks of
#: the main job (inverse and reference, default and committed) neither fires before trainlm's own stop.
NARX_PLATEAU = {"one-step": (20, 3e-4), "simulation": (10, 1e-3)}


def _strip(recs: Sequence[dict], output: str, grey: bool) -> list[dict[str, np.ndarray]]:
    """Model inputs of series dicts: the arrays (no name, dt, valid); the residual as output with a grey box."""
    out = []
    for r in recs:
        d = {k: v for k, v in r.items() if k not in ("name", "dt", "valid", "command_unit")}
        if grey:
            d[output] = r[output] - r["f_bw"]
        out.append(d)
    return out


def _predict(model: Any, recs: Sequence[dict], output: str, mode: str, grey: bool) -> list[np.ndarray]:
    p = model.predict(_strip(recs, output, grey), mode=mode)
    p = p if isinstance(p, list) else [p]
    return [pi + r["f_bw"] if grey else pi for pi, r in zip(p, recs, strict=True)]


def _scored(recs: Sequence[dict], preds: Sequence[np.ndarray], output: str, m: int) -> tuple[list, list]:
    """Measured and predicted samples that are scored: from ``m`` on (complete regressors), valid samples."""
    ys, ps = [], []
    for r, p in zip(recs, preds, strict=True):
        ok = np.zeros(r[output].size, dtype=bool)
        ok[m:] = True
        if "valid" in r:
            ok &= r["valid"]
        ys.append(r[output][ok])
        ps.append(p[ok])
    return ys, ps


def _metrics(recs: Sequence[dict], preds: Sequence[np.ndarray], output: str, m: int) -> dict[str, Any]:
    from sysid.metrics import regression_metrics

    ys, ps = _scored(recs, preds, output, m)
    pooled = regression_metrics(list(ys), list(ps))
    per = [regression_metrics(y, p)["nrmse"] for y, p in zip(ys, ps, strict=True)]
    return {**pooled, "nrmse_pooled": pooled["nrmse"], "nrmse": float(np.mean(per)), "records": len(recs)}


def _slice(r: dict, i: int, j: int | None = None) -> dict:
    return {k: (v[i:j] if isinstance(v, np.ndarray) else v) for k, v in r.items()}


#: the folder inside a grey-box network's folder that holds its Bouc-Wen card's ``parameters.json``
GREY_BOX_DIR = "grey_box"

#: share of each damper record's predicted samples held out for early stopping, and in how many blocks
STOP_FRACTION, STOP_BLOCKS = 0.15, 3

#: an early-stopping block whose input RMS differs from the rest of its record by more than this factor is
#: reported (a shutdown at the end of a test, a pause, a saturated stretch: not the damper being fitted)
STOP_RMS_FACTOR = 2.0


def stop_blocks(records: Sequence[dict], fraction: float, m: int, n_blocks: int = STOP_BLOCKS,
                inputs: Sequence[str] = ()) -> tuple[list[dict], list[dict], dict[str, Any]]:
    """Early-stopping blocks spread over every record, the pieces left for fitting, and what was chosen.

    Each record's predicted samples (from ``m`` on) lose ``fraction`` of their count to ``n_blocks`` equal
    blocks centred at ``(j + 1/2) / n_blocks`` of the record, so that the blocks sample the whole test (its start,
    middle and end), not only its last stretch, which often holds the test's shutdown (command to zero, motion
    stopping). A block starts ``m`` samples (the largest lag) before its first predicted sample, so its
    regressors and its free-run seed are measured samples of the same record; a fitting piece after a block
    likewise starts ``m`` samples early (those samples are regressors only). Records too short to split stay
    whole.

    Returns
    -------
    fit, stop : list of dict
        Fitting pieces and early-stopping blocks (series dicts; blocks named ``NAME[a:b]``).
    info : dict
        ``rule``, ``blocks`` (record, first and last+1 predicted sample) and ``warnings``: blocks whose RMS of an
        input (``inputs``) differs from the rest of the record by more than :data:`STOP_RMS_FACTOR`.
    """
    fit, stop, blocks, warns = [], [], [], []
    for r in records:
        n = len(next(v for v in r.values() if isinstance(v, np.ndarray)))
        k = int(round(fraction * max(n - m, 0)))
        kb = k // max(n_blocks, 1)
        if kb < 1 or n - k <= (n_blocks + 1) * 2 * m:
            fit.append(r)
            continue
        span = n - m
        starts = [m + int(round((j + 0.5) * span / n_blocks - 0.5 * kb)) for j in range(n_blocks)]
        prev = 0
        rest = np.ones(n, dtype=bool)
        for a in starts:
            b = a + kb
            fit.append({**_slice(r, prev, a), "name": r["name"]} if prev == 0 else
                       {**_slice(r, prev - m, a), "name": f"{r['name']}[{prev}:{a}]"})
            stop.append({**_slice(r, a - m, b), "name": f"{r['name']}[{a}:{b}]"})
            blocks.append({"record": r["name"], "samples": [a, b]})
            rest[a:b] = False
            prev = b
        fit.append({**_slice(r, prev - m, None), "name": f"{r['name']}[{prev}:]"})
        for a in starts:
            for name in inputs:
                x = r.get(name)
                if not isinstance(x, np.ndarray):
                    continue
                blk = float(np.sqrt(np.mean(np.square(x[a:a + kb]))))
                oth = float(np.sqrt(np.mean(np.square(x[rest]))))
                if oth > 0 and not (1 / STOP_RMS_FACTOR <= blk / oth <= STOP_RMS_FACTOR):
                    warns.append(f"early-stopping block {r['name']}[{a}:{a + kb}]: RMS of {name} is "
                                 f"{blk / oth:.2g}x that of the rest of the record (a pause, a shutdown or a "
                                 "saturated stretch?); early stopping judges the fit partly on it")
    rule = (f"{fraction:.0%} of each record's predicted samples in {n_blocks} blocks spread over the record "
            "(centred at 1/6, 1/2, 5/6 for 3 blocks)")
    return fit, stop, {"rule": rule, "blocks": blocks, "warnings": warns}


def _with_weights(model: Any, weights: list) -> Any:
    m = copy.copy(model)
    m.weights_ = weights
    return m


def _compare(card_dir: str, recs: Sequence[dict], output: str, m: int) -> dict[str, Any]:
    """A Bouc-Wen card scored on the same samples as the network (free run, from sample ``m``)."""
    from sysid.identification.bouc_wen_card import BoucWenCard

    if output != "f":
        raise DataError(f"--compare scores a Bouc-Wen force model; the output must be f, not {output!r}")
    card = BoucWenCard.read(card_dir)
    bw = card.simulator()
    preds = [np.asarray(bw.force(r["dt"], r["x"], r["v"], r["i"]), dtype=float) for r in recs]
    own = (card.card.get("metrics") or {}).get("validation") or {}
    return {"model": str(card_dir), "metrics": _metrics(recs, preds, output, m),
            "card_validation_nrmse": own.get("nrmse"), "card_validation_nrmse_pooled": own.get("nrmse_pooled"),
            "per_record": [{"record": r["name"], **_metrics([r], [p], output, m)} for r, p in zip(recs, preds,
                                                                                             strict=True)]}


def train_narx(out: str | Path, train: Sequence[dict], val: Sequence[dict], test: Sequence[dict] = (), *,
               inputs: Sequence[str], output: str, lags: dict[str, list[int]], transforms: dict | None = None,
               lag_step: int = 1, clip: tuple[float, float] | None = None, units: dict[str, str] | None = None,
               seed: int = 0, stride: int = 1, loss: str = "one-step", window: int = 200,
               simulation_lm: Any = None, net: dict[str, Any] | None = None, grey_box: tuple[Any, str] | None = None,
               compare: str | None = None, source: str = "files", notes: Sequence[str] = (), search: Any = None,
               early_stop: str = "end", extra_sections: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
    """Train a NARX network on series dicts and write its folder (model, ``card.json``, ``model_card.md``).

    Parameters
    ----------
    out : path
        Output folder (written atomically).
    train, val, test : sequences of dict
        Records: column name -> 1-D array, plus ``name`` (and ``dt`` [s] for damper records, ``f_bw`` with a
        grey box, ``valid`` for scored samples). ``val`` and ``test`` are only scored (and compared);
        early stopping uses the training records (``early_stop``).
    inputs, output, lags, transforms, lag_step, clip, units, seed, stride, loss, window, simulation_lm
        As in :class:`sysid.models.lagged.NARXRegressor` (``stride`` = ``sample_stride``).
    net : dict, optional
        Further estimator keywords: ``hidden``, ``activation``, ``normalize``, ``device``, ``callback``,
        ``lm`` (an :class:`sysid.train.LMOptions` of the series-parallel stage).
    grey_box : (model, description), optional
        A Bouc-Wen force model: the network learns ``output - f_bw`` and predicts ``f_bw + residual``.
    compare : str, optional
        A Bouc-Wen card folder scored on the same validation (else training) samples.
    source, notes, search, extra_sections
        For the card: data source name, notes on the data (resampling...), the search that chose the
        parameters (``search.summary``, ``search.markdown(out)``), extra markdown sections.
    early_stop : {"end", "block"}
        ``"end"``: the estimator's ``val_fraction`` block at the end of the stacked training records (a
        generic series); ``"block"``: 15% of every training record in blocks spread over it (:func:`stop_blocks`;
        damper records: every test condition, and every part of each test, in the early-stopping set; the card
        lists the blocks and warns when a block's excitation differs from the rest of its record).

    Returns
    -------
    dict
        The card.
    """
    from sysid.networks.cards import HashedSeries, network_card, network_sections, series_figure
    from sysid.train.narx import NARXRegressor, _loss_mode

    net = dict(net or {})
    grey = grey_box is not None
    model = NARXRegressor(inputs=list(inputs), output=output, lags=lags, transforms=transforms, lag_step=lag_step,
                          clip=clip, units=units, seed=seed, sample_stride=stride, loss=loss, window=window,
                          simulation_lm=simulation_lm, **net)
    m0 = max(max(v) for v in lags.values()) * int(lag_step)
    stopping: dict[str, Any] | None = None
    if early_stop == "block":
        fit_recs, stop_recs, stopping = stop_blocks(train, STOP_FRACTION, m0, inputs=inputs)
    else:
        fit_recs, stop_recs = list(train), []
    model.fit(_strip(fit_recs, output, grey), validation=_strip(stop_recs, output, grey) if stop_recs else None)
    m = model.max_shift_
    fb = model._has_feedback()
    # without output lags the model reads no measured output: its predictions are a simulation (free run)
    modes = ["one-step", "free-run"] if fb else ["free-run"]
    tuned = _loss_mode(loss) == "simulation"
    # metrics[split] (final mode: free run with feedback), metrics[split_one-step]; with the fine-tuning also
    # the same keys + "_before" for the series-parallel weights
    stages = [("_before", _with_weights(model, model.weights_one_step_)), ("", model)] if tuned else [("", model)]
    metrics: dict[str, Any] = {}
    per_record = []
    splits = (("train", fit_recs if stop_recs else train), ("early_stop", stop_recs), ("validation", val),
              ("test", test))
    for split, recs in splits:
        if not recs:
            continue
        for suffix, mdl in stages:
            for mode in modes:
                preds = _predict(mdl, recs, output, mode, grey)
                key = (split if mode == modes[-1] else f"{split}_{mode}") + suffix
                metrics[key] = {**_metrics(recs, preds, output, m), "mode": mode,
                                **({"stage": "before fine-tuning" if suffix else "after fine-tuning"} if tuned else {})}
                if not suffix:
                    per_record += [{"split": split, "record": r["name"], "mode": mode,
                                    **_metrics([r], [p], output, m)} for r, p in zip(recs, preds, strict=True)]
    extra: dict[str, Any] = {"per_record": per_record, "dataset": source, "data_notes": list(notes),
                             "loss": _loss_mode(loss)}
    training = {"lm": model.lm_options_.to_dict()}
    if tuned:
        r1 = model.result_one_step_
        training.update(window=int(window), simulation_lm=model.simulation_lm_options_.to_dict(),
                        one_step_stage={"stop_reason": r1.stop_reason, "epochs": int(r1.epochs),
                                        "best_epoch": int(r1.best_epoch), "seconds": float(r1.elapsed_s)},
                        simulation_stage={"stop_reason": model.result_.stop_reason,
                                          "epochs": int(model.result_.epochs),
                                          "best_epoch": int(model.result_.best_epoch),
                                          "seconds": float(model.result_.elapsed_s)})
    extra["training_stages"] = training
    if stopping is not None:
        extra["early_stopping"] = stopping
    grey_dir = Path(grey_box[1]) if grey else None
    if grey:
        dts = sorted({round(float(r["dt"]), 12) for r in train if "dt" in r})
        extra["grey_box"] = {"bouc_wen": f"in `{grey_dir}`", "network_output": f"{output} - f_bw (residual)",
                             "bouc_wen_parameters": f"{GREY_BOX_DIR}/parameters.json",
                             "bouc_wen_sha256": file_sha256(grey_dir / "parameters.json"),
                             "sample_rate_hz": 1.0 / dts[0] if len(dts) == 1 else None}
    cmp = None
    if compare:
        cmp = _compare(compare, val or train, output, m)
        extra["compare"] = cmp
    if search is not None:
        extra["search"] = search.summary
    hashed = [HashedSeries({k: v for k, v in r.items() if k not in ("dt", "command_unit")})
              for r in [*train, *val, *test]]
    card = network_card(model, "narx", metrics, extra=extra, provenance=provenance(seed, hashed))
    with atomic_dir(out) as tmp:
        model.save(tmp)
        if grey:  # the Bouc-Wen card travels with the network: predict adds its force back (JSON only)
            (tmp / GREY_BOX_DIR).mkdir()
            shutil.copyfile(grey_dir / "parameters.json", tmp / GREY_BOX_DIR / "parameters.json")
        figs = []
        if val or train:
            r = (val or train)[0]
            p = _predict(model, [r], output, modes[-1], grey)[0]
            figs.append(series_figure(tmp / "prediction.png", r[output], p, output,
                                      f"{r['name']}: measured vs {modes[-1]} prediction"))
        sections = list(extra_sections)
        if tuned:
            sections.append(("Output-error fine-tuning", _tuning_md(metrics, training, modes)))
        if grey:
            sections.append(("Grey box", f"The network models the residual `{output} - f_bw` of the Bouc-Wen model "
                                         f"in `{grey_dir}` (sha256 {extra['grey_box']['bouc_wen_sha256'][:12]}..., "
                                         f"copied to `{GREY_BOX_DIR}/parameters.json`); predictions are "
                                         "`f_bw + residual` (`python -m sysid.predict` on this folder returns the "
                                         "whole force; the network alone gives the residual)."))
        if stopping is not None:
            blk = ", ".join(f"{b['record']} {b['samples'][0]}-{b['samples'][1]}" for b in stopping["blocks"][:12])
            more = len(stopping["blocks"]) - 12
            sections.append(("Early stopping", f"Held out for early stopping: {stopping['rule']}. Blocks (record, "
                             f"predicted samples): {blk}{f' and {more} more' if more > 0 else ''}."
                             + "".join(f"\n\n**Warning**: {w}." for w in stopping["warnings"])))
        if cmp is not None:
            sections.append(("Comparison with the Bouc-Wen card", _compare_md(metrics, cmp, bool(val))))
        if notes:
            sections.append(("Data", "\n".join(f"- {n}" for n in notes)))
        if search is not None:
            sections.append(("Hyperparameter search", search.markdown(tmp)))
        intended = (f"NARX model of `{output}` from {', '.join(f'`{s}`' for s in inputs)}"
                    + (" (grey box: Bouc-Wen + network residual)." if grey else "."))
        write_card(tmp, card, f"NARX model: {output} from {', '.join(inputs)}",
                   network_sections(model, card, figs, intended=intended, extra_sections=sections))
    return card


def _tuning_md(metrics: dict[str, Any], training: dict[str, Any], modes: list[str]) -> str:
    one, sim = training["one_step_stage"], training["simulation_stage"]
    rows = []
    for split in ("train", "early_stop", "validation", "test"):
        for mode in modes:
            key = split if mode == modes[-1] else f"{split}_{mode}"
            b, a = metrics.get(key + "_before"), metrics.get(key)
            if b and a:
                rows.append((split, mode, b["nrmse"], a["nrmse"], b["rmse"], a["rmse"]))
    return (f"Series-parallel stage: {one['epochs']} epochs ({one['stop_reason']}, best {one['best_epoch']}, "
            f"{one['seconds']:.1f} s). Output-error stage (windows of {training['window']} samples seeded with "
            f"measured outputs, LM on the free-run error, early stopping on the free-run validation error): "
            f"{sim['epochs']} epochs ({sim['stop_reason']}, best {sim['best_epoch']}, {sim['seconds']:.1f} s).\n\n"
            + md_table(["split", "mode", "NRMSE before", "NRMSE after", "RMSE before", "RMSE after"], rows))


def _compare_md(metrics: dict[str, Any], cmp: dict[str, Any], on_val: bool) -> str:
    split = "validation" if on_val else "train"
    me, bw = metrics[split], cmp["metrics"]
    rows = [("this network", me["mode"], me["nrmse"], me["nrmse_pooled"], me["rmse"]),
            (f"Bouc-Wen card `{cmp['model']}`", "free-run", bw["nrmse"], bw["nrmse_pooled"], bw["rmse"])]
    better = me["nrmse"] < bw["nrmse"]
    own = cmp.get("card_validation_nrmse")
    return (f"Both models scored on the same {split} samples (from the network's first complete regressor on; "
            "NRMSE = ||y - yhat|| / ||y - mean y||, mean over records and pooled). "
            + ("The network is ahead." if better else "**The Bouc-Wen model is ahead**: the network does not beat it.")
            + (f" The Bouc-Wen card's own validation NRMSE (its records as loaded for that fit) is {own:.4g}."
               if own is not None else "") + "\n\n"
            + md_table(["model", "mode", "NRMSE (mean)", "NRMSE (pooled)", "RMSE"], rows))



"""What each search tunes: the trial's fit and score, and how the best trial becomes a model folder.

``python -m sysid.fit tune KIND`` builds one :class:`SearchSetup` from its data and options, runs the study
(:mod:`sysid.search.study`) with the setup's ``fit`` and ``score``, and hands the best trial's parameters to
``setup.write_best``, which calls the same library recipe as the plain command
(:func:`sysid.networks.inverse.train_inverse`, :func:`sysid.networks.reference.train_reference`, the NARX
recipe) with a :class:`SearchInfo` for the card.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.models.activations import canonical
from sysid.report import md_table, save_figure
from sysid.search.objectives import hidden_from, options_from

__all__ = ["DEFAULT_TRIALS", "SearchInfo", "SearchSetup", "inverse_setup", "reference_setup", "search_markdown",
           "split_for_search"]

#: the plain commands' default networks as trial parameters (``--start-from-default``)
_NET_DEFAULT = {"activation": "tanh", "regularization": "none", "mu": 1e-3, "normalize": "minmax"}
DEFAULT_TRIALS: dict[str, dict[str, Any]] = {
    "reference": {"lags": 5, "lag_step": 1, "n_layers": 2, "width1": 10, "width2": 10, **_NET_DEFAULT},
    "inverse": {"lags": 3, "lag_step": 1, "n_layers": 1, "width1": 10, **_NET_DEFAULT},
}


@dataclass(frozen=True)
class SearchInfo:
    """The finished search, as the best model's card reports it."""

    summary: dict[str, Any]
    study: Any
    metric: str

    def markdown(self, out: Path) -> str:
        """The card's search section (figures written into ``out``)."""
        return search_markdown(self.study, self.summary, self.metric, out)


@dataclass(frozen=True)
class SearchSetup:
    """One search: the space, a trial's ``fit(params, *, callback, epochs, seed)`` and ``score(model)``
    (lower is better), the metric's name, the data source's name (for the study name), and
    ``write_best(params, info, out, *, seed, lm)`` that writes the best trial's model folder (``lm``: the
    command's ``epochs``, ``device`` and ``callback``)."""

    space: str
    fit: Callable[..., Any]
    score: Callable[[Any], float]
    metric: str
    source: str
    write_best: Callable[..., dict[str, Any]]


def _network(p: dict[str, Any], *, epochs: int, **kw: Any) -> dict[str, Any]:
    """Estimator keywords of a trial: its activation and normalisation, and its searched LM options with
    ``epochs`` as one :class:`~sysid.train.LMOptions` (``kw``: device, callback...)."""
    return {"activation": canonical(p["activation"]), "normalize": p["normalize"],
            "lm": options_from(p).replace(epochs=epochs), **kw}


def split_for_search(val: Sequence[Any], test: Sequence[Any] | None) -> tuple[list[Any], list[Any]]:
    """Search-validation and test records: ``test`` when given, else two thirds / one third of ``val`` (a
    single record is split in two blocks)."""
    from sysid.data import split_records

    if test:
        return list(val), list(test)
    if len(val) >= 2:
        k = max(1, len(val) * 2 // 3)
        return list(val[:k]), list(val[k:])
    if len(val) == 1:
        a, b = split_records(val, (0.5, 0.5), by="block")
        return list(a), list(b)
    raise DataError("the search needs independent validation records (--validate) to score trials")


def inverse_setup(train: Sequence[Any], val: Sequence[Any], test: Sequence[Any], *, source: str,
                  damper: Any | None = None, damper_desc: str | None = None, objective: str = "force-tracking",
                  stride: int = 4, plant: Any | None = None, frame: Any | None = None, synthetic: int = 0,
                  seed: int = 0) -> SearchSetup:
    """The inverse-model search: offline force tracking on ``val`` or the closed-loop score.

    ``objective="closed-loop"`` scores each trial by :class:`sysid.design.validation.InverseValidation` (the
    x5 ratio against the exact inverse) and also searches the force history the network reads in the loop,
    with ``plant`` (default ``damper`` over the records' command range) on ``frame``. ``synthetic > 0`` trains
    every trial on records simulated from ``damper`` plus the measured records whose command changes
    (:func:`sysid.networks.inverse.inverse_training_records`).
    """
    from sysid.networks.inverse import evaluate_inverse, fit_inverse, inverse_training_records, train_inverse

    measured = list(train)
    crange = (float(min(r.i.min() for r in measured)), float(max(r.i.max() for r in measured)))
    if synthetic:
        if damper is None:
            raise DataError("--synthetic needs the identified damper model to simulate: give --damper DIR")
        train = inverse_training_records(measured, damper, crange, n_synthetic=synthetic, seed=seed)
    closed_loop = objective == "closed-loop"
    if closed_loop:
        from sysid.design.validation import inverse_check, validation_loop

        validation, fs = validation_loop(train, frame=frame, plant=plant, damper=damper, command_range=crange)

    def fit(p: dict[str, Any], *, callback, epochs: int, seed: int):
        model, _, _ = fit_inverse(train, val, lags=p["lags"], lag_step=p["lag_step"], hidden=hidden_from(p),
                                  seed=seed, sample_stride=stride, **_network(p, epochs=epochs, callback=callback))
        model.force_history_ = p.get("force_history", "desired")
        return model

    def score(model) -> float:
        if closed_loop:
            from sysid.control import policy_from_narx, with_force_history

            pol = with_force_history(policy_from_narx(model, name="inverse", dt=1.0 / fs), model.force_history_)
            return float(validation.evaluate(pol, i_max=float(model.clip[1]))["score"])
        agg, _ = evaluate_inverse(model, val, damper)
        return float(agg["force_nrmse"] if damper is not None else agg["nrmse"])

    def write_best(p: dict[str, Any], info: SearchInfo, out: Path, *, seed: int, lm: dict[str, Any]):
        return train_inverse(out, measured, val, test, source=source, damper=damper, damper_desc=damper_desc,
                             synthetic=synthetic,
                             lags=p["lags"], lag_step=p["lag_step"], hidden=hidden_from(p), seed=seed,
                             stride=stride, force_history=p.get("force_history", "desired"),
                             closed_loop=inverse_check(frame, plant, damper) if closed_loop else None,
                             lm=_network(p, **lm), search=info)

    if closed_loop:
        metric = "closed-loop x5 ratio to the exact inverse (sysid.design.validation)"
    else:
        metric = "force-tracking NRMSE" if damper is not None else "current NRMSE"
    return SearchSetup("inverse_closed_loop" if closed_loop else "inverse", fit, score, metric, source, write_best)


def reference_setup(*, f1: float | None = None, objective: str = "offline", stride: int = 2,
                    seed: int = 0, fs: float = 1000.0, frame: Any | None = None,
                    plant: Any | None = None) -> SearchSetup:
    """The reference-network search: NRMSE on random harmonic points, or the closed-loop law deviation (the
    network realised by ``plant``'s exact inverse on ``frame``; default Table 1 on the reference frame), with
    motion sampled at ``fs`` [Hz]."""
    from sysid.networks.reference import evaluate_reference, fit_reference, random_harmonic, train_reference

    if f1 is None:
        from sysid.control import reference_frame

        f1 = float((frame if frame is not None else reference_frame()).modal().freq_hz[0])
        f1_given = None
    else:
        f1 = f1_given = float(f1)
    val = random_harmonic(f1, 8, seed=seed + 101, cycles=2.0, prefix="searchval", fs=fs)
    closed_loop = objective == "closed-loop"
    if closed_loop:
        from sysid.design.validation import ReferenceValidation

        validation = ReferenceValidation(frame, plant, dt=1.0 / fs)

    def fit(p: dict[str, Any], *, callback, epochs: int, seed: int):
        model, _, _ = fit_reference(f1, lags=p["lags"], lag_step=p["lag_step"], hidden=hidden_from(p), seed=seed,
                                    sample_stride=stride, fs=fs, **_network(p, epochs=epochs, callback=callback))
        return model

    def score(model) -> float:
        if closed_loop:
            from sysid.control import policy_from_narx

            pol = policy_from_narx(model, name="reference", dt=1.0 / fs)
            return float(validation.evaluate(pol)["law_deviation_mean"])
        return float(evaluate_reference(model, val)[0]["nrmse"])

    def write_best(p: dict[str, Any], info: SearchInfo, out: Path, *, seed: int, lm: dict[str, Any]):
        return train_reference(out, f1=f1_given, lags=p["lags"], lag_step=p["lag_step"], hidden=hidden_from(p),
                               seed=seed, stride=stride, closed_loop=validation if closed_loop else None,
                               lm=_network(p, **lm), search=info, search_validation=val, fs=fs, frame=frame)

    metric = ("closed-loop law deviation (mean over the validation excitations, sysid.design.validation)"
              if closed_loop else "NRMSE of f/g on random harmonic points")
    return SearchSetup("reference", fit, score, metric, "reference-frame", write_best)


def search_markdown(study: Any, summary: dict[str, Any], metric: str, out: Path) -> str:
    """The search section of a tuned model's card; writes the optimisation-history and parallel-coordinate
    figures into ``out`` and returns the markdown."""
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    figs = []
    if done:
        fig, ax = plt.subplots(figsize=(6, 3.2))
        xs = [t.number for t in done]
        ys = [t.value for t in done]
        ax.plot(xs, ys, "o", ms=4, label="complete trials")
        ax.plot(xs, np.minimum.accumulate(ys), "-", label="best so far")
        pr = [t for t in trials if t.state == TrialState.PRUNED]
        if pr:
            ax.plot([t.number for t in pr], [np.nanmax(ys)] * len(pr), "x", color="grey", label="pruned")
        ax.set_xlabel("trial")
        ax.set_ylabel(metric)
        ax.set_yscale("log")
        ax.legend(fontsize=8)
        ax.set_title("optimisation history")
        figs.append(save_figure(fig, out / "search_history.png"))
        names = sorted({k for t in done for k in t.params})
        num = [k for k in names if all(isinstance(t.params.get(k, 0), int | float) for t in done)]
        if num:
            fig, ax = plt.subplots(figsize=(1.2 * len(num) + 2, 3.2))
            vals = np.array([[float(t.params.get(k, np.nan)) for k in num] for t in done])
            lo, hi = np.nanmin(vals, 0), np.nanmax(vals, 0)
            z = (vals - lo) / np.where(hi > lo, hi - lo, 1)
            c = plt.cm.viridis_r((np.array(ys) - min(ys)) / (np.ptp(ys) or 1))
            for row, col in zip(z, c, strict=True):
                ax.plot(range(len(num)), row, color=col, alpha=0.7, lw=1)
            ax.set_xticks(range(len(num)), num, rotation=30, fontsize=8)
            ax.set_ylabel("scaled value")
            ax.set_title(f"parallel coordinates (dark = low {metric})", fontsize=9)
            figs.append(save_figure(fig, out / "search_parallel.png"))
    imp: dict[str, float] = {}
    if len(done) >= 4:
        try:
            import optuna

            imp = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.FanovaImportanceEvaluator(seed=0))
        except Exception as exc:  # importance needs variation in the parameters
            imp = {"(not computed)": float("nan")}
            summary["importance_error"] = str(exc)[:200]
    summary["param_importances"] = imp
    lines = [
        f"Study `{summary['study']}` on `{summary['storage']}`: {summary['n_trials']} trials "
        f"({summary['n_complete']} complete, {summary['n_pruned']} pruned, {summary['n_failed']} failed). "
        f"Objective: {metric} "
        + ("in closed loop on validation excitations (see Closed loop above)" if "closed-loop" in metric
           else "on the search-validation split") + " (lower is better); seeded TPE sampler.",
        "",
        f"Best trial {summary['best_trial']}: {metric} = {summary['best_value']:.4g}.",
        "",
        md_table(["parameter", "best value"], [(k, str(v)) for k, v in summary["best_params"].items()]),
        "",
    ]
    if imp:
        lines += ["Parameter importances (fANOVA):", "", md_table(["parameter", "importance"], imp.items()), ""]
    if summary["fail_reasons"]:
        lines += ["Failed trials:", ""] + [f"- trial {k}: {v}" for k, v in summary["fail_reasons"].items()] + [""]
    lines += [f"![{f}]({f})" for f in figs]
    return "\n".join(lines)

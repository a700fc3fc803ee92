"""Model cards of the networks: the machine-readable card, its markdown sections and figures.

Every network folder holds the model (``config.json`` + ``weights.npz``), ``card.json`` (this module's
:func:`network_card`: same schema as the Bouc-Wen cards) and ``model_card.md`` with figures.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sysid.report import md_table, save_figure
from sysid.train.narx import NARXRegressor

__all__ = ["HashedSeries", "closed_loop_md", "network_card", "network_sections",
           "operating_range", "reference_closed_loop_md", "reference_figures", "search_section", "series_figure",
           "tracking_md", "verdict_md"]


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
                     "trainer": trainer_text(model),
                     "mu0": float(model.lm_options_.mu), "regularization": model.lm_options_.regularization},
        "metrics": metrics,
        **extra,
        "provenance": provenance,
    }



def trainer_text(model) -> str:
    """How the network was trained, in words: MATLAB ``trainlm`` exactly, or with the plateau stop and the
    output-error fine-tuning where they were on."""
    opts = model.lm_options_
    extras = []
    if opts.patience:
        extras.append(f"plateau stop after {opts.patience} epochs without a {opts.tol:g} relative improvement")
    if getattr(model, "loss", "one-step") in ("simulation", "free-run"):
        extras.append("then output-error (free-run) fine-tuning")
    if not extras:
        return "Levenberg-Marquardt (sysid.train.lm, trainlm semantics)"
    return "Levenberg-Marquardt (sysid.train.lm: trainlm, " + "; ".join(extras) + ")"


def network_sections(model, card: dict[str, Any], figs: list[str], *, intended: str,
                     extra_sections: list[tuple[str, str]] | None = None) -> list[tuple[str, str]]:
    """The markdown sections of a network's model card (intended use, details, metrics, figures, caveats)."""
    tr = card["training"]
    lags = ", ".join(f"{k}: {v}" for k, v in card["lags"].items())
    tf = ", ".join(f"{k} -> {v}" for k, v in card["transforms"].items()) or "none"
    details = "\n".join([
        f"- Architecture: {model.n_features_in_} inputs -> hidden {card['parameters']['hidden']['value']} "
        f"({model.activation}) -> 1 linear output; {card['parameters']['n_weights']['value']} weights",
        f"- Regressors: lags {lags} (lag step {model.lag_step} samples); transforms {tf}",
        f"- Normalisation: {model.normalize} (stored with the model)",
        f"- Output: `{model.output}`" + (f", clipped to {list(model.clip)}" if model.clip is not None else ""),
        f"- Units: {card['units']}",
        f"- Training: {tr['trainer']}, mu0 = {tr['mu0']:g}, stop: {tr['stop_reason']} after {tr['epochs']} epochs "
        f"(best epoch {tr['best_epoch']}, train MSE {tr['best_loss']:.3e}, early-stop MSE {tr['best_val_loss']:.3e})",
    ])
    rows = [(k, m.get("mode", ""), m.get("rmse"), m.get("nrmse"), m.get("fit_percent")) for k, m in
            card["metrics"].items()]
    metrics_md = md_table(["split", "prediction mode", "RMSE", "NRMSE", "fit %"], rows)
    sections = [("Intended use", intended), ("Model details", details), ("Metrics", metrics_md)]
    sections += list(extra_sections or [])
    if figs:
        sections.append(("Figures", "\n\n".join(f"![{f}]({f})" for f in figs)))
    sections.append(("Caveats", "- A network is valid only inside the operating range of its training data "
                                "(see card.json); outside it, it extrapolates without warning.\n"
                                "- Metrics are one-step unless the mode column says free-run."))
    return sections



def search_section(search: Any, out: Path) -> list[tuple[str, str]]:
    """The "Hyperparameter search" section of a tuned model's card (with its figures), if it came from a search.

    ``search`` is ``None`` or an object with ``markdown(out) -> str`` (:class:`sysid.search.setups.SearchInfo`).
    """
    if search is None:
        return []
    return [("Hyperparameter search", search.markdown(out))]



def series_figure(path: Path, y, p, name: str, title: str) -> str:
    """Measured against predicted output over the first 5000 samples; returns the file name."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3))
    n = min(len(y), 5000)
    ax.plot(np.asarray(y)[:n], lw=0.8, label="measured")
    ax.plot(np.asarray(p)[:n], lw=0.8, label="model")
    ax.set_xlabel("sample")
    ax.set_ylabel(name)
    ax.set_title(title)
    ax.legend()
    return save_figure(fig, path)



class HashedSeries:
    """A dict record (signal name -> array) with a name and a sha256, for a card's provenance."""

    def __init__(self, rec: dict[str, Any]) -> None:
        self.name = str(rec.get("name", "record"))
        self._rec = rec

    def sha256(self) -> str:
        from sysid._io import array_sha256

        return array_sha256(*[np.asarray(v) for k, v in sorted(self._rec.items()) if k != "name"])



def operating_range(records) -> dict[str, float]:
    """Amplitude, velocity, force and command range of damper records (the card's ``operating_range``)."""
    return {"amplitude_max_m": float(max(0.5 * np.ptp(r.x) for r in records)),
            "velocity_max_m_s": float(max(np.abs(r.v).max() for r in records)),
            "force_max_N": float(max(np.abs(r.f).max() for r in records)),
            "current_min_A": float(min(r.i.min() for r in records)),
            "current_max_A": float(max(r.i.max() for r in records))}



def closed_loop_md(closed: dict[str, Any]) -> str:
    """The inverse card's "Closed loop" section: the force history and the closed-loop validation, if run."""
    h = closed["force_history"]
    text = ("In the loop, lag 0 of the force input is the desired force; the past lags read the "
            + ("**measured** damper force (the one-step inversion of the NARX model as it was trained; needs a "
               "force sensor)" if h == "measured" else "**desired** force (the paper's choice, docs/method.md "
                                                        "section 2)")
            + f" (`force_history: {h}`, applied by `sysid.artefacts.load_policy`).")
    v = closed.get("validation")
    if v is None:
        return text + " No closed-loop check was run (`--closed-loop-check`)."
    rows = [(c["excitation"], 1e3 * c["x5"], 1e3 * c["x5_exact_inverse"], c["ratio"], _scored(c)) for c in v["cases"]]
    return (text + "\n\nClosed-loop validation (`sysid.design.validation`): the reference frame with the MR "
            f"damper, the ideal F+NS law at g = {v['g']:.0f} N/m realised by this network vs by the exact "
            "Bouc-Wen inverse, on excitations that are not the acceptance cases of `sysid.evaluate`. "
            f"Score (mean ratio over {v.get('scored_on', 'the excitations')}): **{v['score']:.4g}**, worst "
            f"{v['max_ratio']:.4g}.{_SCORE_NOTE}\n\n"
            + md_table(["excitation", "x5 network [mm]", "x5 exact inverse [mm]", "ratio", "scored"], rows))


#: why the searches score the random validation records only (sysid.design.validation)
_SCORE_NOTE = (" The harmonics, outside the band the acceptance covers, are reported: they move the frame far less "
               "than the acceptance cases and rank networks poorly.")


def _scored(case: dict[str, Any]) -> str:
    return "yes" if case.get("scored", True) else "no"


def reference_closed_loop_md(v: dict[str, Any]) -> str:
    """The reference card's "Closed loop" section, with its verdict."""
    from sysid.control.response import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD

    rows = [(c["excitation"], 1e3 * c["x5"], 1e3 * c["x5_ideal_law"], c["ratio"], c["law_deviation"],
             "-" if c["spread"] is None else c["spread"], _scored(c)) for c in v["cases"]]
    ok = v["law_deviation"] <= CAVEAT_REFERENCE_DEVIATION and v["spread"] <= CAVEAT_SPREAD
    verdict = ("The network follows the law in the loop (deviation at most "
               f"{100 * CAVEAT_REFERENCE_DEVIATION:.0f}%, spread at most {100 * CAVEAT_SPREAD:.0f}%)." if ok else
               f"**Warning**: in the loop the network does not follow the F+NS law (largest deviation "
               f"{100 * v['law_deviation']:.0f}%, spread {100 * v['spread']:.0f}%; limits "
               f"{100 * CAVEAT_REFERENCE_DEVIATION:.0f}% and {100 * CAVEAT_SPREAD:.0f}%): an NN-MRC built on it "
               "realises another, unplanned controller. Retrain (another --seed, --lag-step) or search "
               "(`tune reference`).")
    return ("Closed-loop check (`sysid.design.validation.ReferenceValidation`): the reference frame with the MR "
            f"damper, g = {v['g']:.0f} N/m x this network realised by the exact Bouc-Wen inverse, against the ideal "
            "F+NS law through the same inverse, on excitations that are not the acceptance cases of "
            "`sysid.evaluate`. Law deviation: relative RMS of the network's force against (g/2)(Ahat sgn(xdot) - x) "
            f"on the loop's own trajectory; a search minimises its mean over {v.get('scored_on', 'the excitations')}."
            f"{_SCORE_NOTE} {verdict}\n\n"
            + md_table(["excitation", "x5 network [mm]", "x5 ideal law [mm]", "ratio", "law deviation",
                        "cycle spread", "scored"], rows))


def tracking_md(metrics: dict[str, Any], damper_desc: str | None) -> str:
    """The inverse card's "Force tracking" section."""
    if not damper_desc:
        return "No damper model given (`--damper`), so the force-tracking check was skipped."
    rows = [(k, m.get("force_rmse"), m.get("force_nrmse"), m.get("model_force_nrmse"), m.get("tracking_excess"),
             m.get("current_rmse_range"), m.get("saturated_share")) for k, m in metrics.items()]
    return (f"The predicted current drives the {damper_desc} on each record's measured motion; the resulting "
            "force is compared with the measured force. The same model driven by the measured current gives the "
            "model's own error (the floor that tracking through it can show); their ratio is the tracking excess "
            "(1: the network costs nothing beyond the model). The current error is given over the command range "
            "(it stays meaningful on constant-current records, where an NRMSE has no spread to divide by).\n\n"
            + md_table(["split", "force RMSE [N]", "force NRMSE", "model's own NRMSE", "tracking excess",
                        "current RMSE / range", "saturated share"], rows))


def verdict_md(verdict: dict[str, Any]) -> str:
    """The inverse card's "Verdict" section."""
    lines = [f"**{verdict['status']}**: " + "; ".join(verdict["reasons"]) + "."]
    lines += [f"- Warning: {w}." for w in verdict["warnings"]]
    return "\n".join(lines)

def reference_figures(out: Path, model, ver) -> list[str]:
    """Force loops on off-grid harmonics and a modulated record; returns the file names."""
    import matplotlib.pyplot as plt

    recs = ver["off-grid harmonic"][:4]
    fig, axes = plt.subplots(1, len(recs), figsize=(3.2 * len(recs), 3), squeeze=False)
    for ax, r in zip(axes[0], recs, strict=True):
        p = model.predict({k: r[k] for k in "xvf"}, mode="one-step")
        ax.plot(r["x"] * 1e3, r["f"] * 1e3, lw=1, label="ideal F+NS")
        ax.plot(r["x"] * 1e3, p * 1e3, lw=1, label="network")
        ax.set_title(r["name"], fontsize=8)
        ax.set_xlabel("x [mm]")
    axes[0, 0].set_ylabel("f / g [mm]")
    axes[0, 0].legend(fontsize=7)
    names = [save_figure(fig, out / "reference_loops.png")]
    r = ver["amplitude-modulated"][0]
    p = model.predict({k: r[k] for k in "xvf"}, mode="one-step")
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(r["t"], r["f"] * 1e3, lw=0.8, label="ideal F+NS")
    ax.plot(r["t"], p * 1e3, lw=0.8, label="network")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("f / g [mm]")
    ax.set_title(r["name"])
    ax.legend()
    names.append(save_figure(fig, out / "reference_modulated.png"))
    return names


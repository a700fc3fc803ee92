"""Model card of a Bouc-Wen fit: ``card.json`` content, markdown sections and figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid.data import DamperRecord
from sysid.data.record import velocity_check
from sysid.identification.bouc_wen_card import SIMULATOR_PARAMETER
from sysid.identification.estimator import BoucWenFitter, LevelFit, evaluate
from sysid.identification.scores import FACTORS, aggregate, by_factor
from sysid.report import fmt, md_table, save_figure

__all__ = ["build_card"]

EQUATIONS = {
    "classic": """    f    = alpha(u) z + c0(u) xdot
    zdot = -gamma |xdot| z |z|^(n-1) - beta xdot |z|^n + A xdot
    alpha(u) = aa + ab u + ac u^2 + ad u^3,   c0(u) = c0a + c0b u
    udot = -eta (u - i)              (eta = inf: u = i)""",
    "spencer": """    ydot = (alpha(u) z + k0 (x - y) + c0(u) xdot) / (c0(u) + c1(u))
    zdot = -gamma(u) |xdot - ydot| z |z|^(n-1) - beta(u) (xdot - ydot) |z|^n + A (xdot - ydot)
    f    = c1(u) ydot + k1 (x - x0)
    alpha(u) = aa + ab u + ac u^2,  c0(u) = c0a + c0b u,  c1(u) = c1a + c1b u
    gamma(u) = gamma exp(gamma_exp u),  beta(u) = beta exp(beta_exp u)
    udot = -eta (u - i)              (eta = inf: u = i)""",
}

NORMALISED = {
    "classic": ("Fit parameters (normalised form): `Fy@u` = alpha(u) z_s, the yield force [N] at the current nodes "
                "(alpha(u) is the cubic through them); `c0@u` [N s/m] the viscous coefficient at the nodes; "
                "`kz` = A / z_s [1/m], the inverse pre-yield displacement; `q` = (gamma - beta) / (gamma + beta); "
                "`eta`, `n`. z_s = (A / (beta + gamma))^(1/n)."),
    "spencer": ("Fit parameters (normalised form, z scaled so that z_s(0) = 1): `Fy@u` = alpha(u) z_s(u) [N], the "
                "hysteretic force scale at the current nodes; `c0@u`, `c1@u` [N s/m]; `k0`, `k1` [N/m]; "
                "`F0` = -k1 x0 [N] (force offset); `kz` = A / z_s(0) [1/m]; `q` = (gamma - beta) / (gamma + beta); "
                "`e` [1/A] with gamma(u), beta(u) proportional to exp(e u); `eta`, `n`."),
}


# --------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------


def _pm(v: Any, s: Any) -> str:
    return f"{fmt(v)} ± {fmt(s)}" if s is not None else fmt(v)


def _strip(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "fhat"} for r in rows]


def _fit_block(lf: LevelFit) -> dict[str, Any]:
    u = lf.uncertainty
    res = dict(lf.result)
    res["correlations"] = [[a, b, c] for a, b, c in u.strongest(k=12, threshold=0.5)]
    res["correlation_matrix"] = {"names": u.names, "matrix": u.corr}
    return res


def _cu(fitter: BoucWenFitter) -> str:
    """The unit of the fit's command (``'A'``, or ``'V'`` for a voltage driver)."""
    return getattr(fitter, "command_unit_", "A")


def _flat_parameters(fitter: BoucWenFitter, which: str = "parameters") -> dict[str, dict[str, Any]]:
    """Every level's ``parameters`` (the fitted ones, plus the simulator's fixed ones) or ``model_parameters``
    in one table, a level's names tagged with its current (``alpha[0.5A]``) in a per-current fit."""
    out: dict[str, dict[str, Any]] = {}
    for lf in fitter.fits_:
        tag = "" if lf.current is None else f"[{lf.current:.4g}{_cu(fitter)}]"
        for name, d in getattr(lf, which).items():
            out[name + tag] = d
        if which != "parameters":
            continue
        for name, (val, why) in lf.parameterisation.fixed_model.items():
            out[name + tag] = {"value": val, "stderr": None, "min": val, "max": val, "vary": False, "unit": "-",
                               "description": SIMULATOR_PARAMETER, "note": why}
    return out


def _metric_table(splits: dict[str, dict[str, Any]]) -> str:
    head = ["split", "records", "RMSE [N]", "NRMSE", "fit %", "RMSE/max|F|", "peak err [N]", "peak err",
            "energy err", "NRMSE pooled"]
    rows = []
    for name, m in splits.items():
        if not m.get("records"):
            continue
        rows.append([name, m["records"], m["rmse"], m["nrmse"], m["fit_percent"], m["rmse_over_fmax"],
                     m["peak_error"], _pct(m["peak_error_rel"]), _pct(m["energy_error_rel"]), m.get("nrmse_pooled")])
    return md_table(head, rows)


def _pct(x: Any) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:+.1f}%"


def _factor_tables(fac: dict[str, dict[str, Any]]) -> str:
    parts = []
    for f in FACTORS:
        if f not in fac:
            continue
        rows = [[lev, m["records"], m["rmse"], m["nrmse"], m["fit_percent"], _pct(m["peak_error_rel"]),
                 _pct(m["energy_error_rel"])] for lev, m in fac[f].items()]
        parts.append(f"By {f}:\n\n" + md_table([f, "records", "RMSE [N]", "NRMSE", "fit %", "peak err",
                                               "energy err"], rows))
    return "\n\n".join(parts)


def _record_table(rows: list[dict[str, Any]], ref: dict[str, list[dict[str, Any]]] | None = None) -> str:
    head = ["record", "amplitude [mm]", "freq [Hz]", "current [A]", "RMSE [N]", "NRMSE", "fit %", "RMSE/max|F|",
            "peak err", "energy err", "energy"]
    refrows = {}
    for label, rr in (ref or {}).items():
        head.append(f"NRMSE {label}")
        refrows[label] = {r["record"]: r for r in rr}
    out = []
    for r in rows:
        if "skipped" in r:
            out.append([r["record"], 1e3 * r["amplitude"], r["frequency"], r["current"], "skipped: " + r["skipped"]]
                       + ["-"] * (len(head) - 5))
            continue
        line = [r["record"], 1e3 * r["amplitude"], r["frequency"], r["current"], r["rmse"], r["nrmse"],
                r["fit_percent"], r["rmse_over_fmax"], _pct(r["peak_error_rel"]), _pct(r["energy_error_rel"]),
                r["energy_kind"]]
        for label in refrows:
            line.append(refrows[label].get(r["record"], {}).get("nrmse"))
        out.append(line)
    return md_table(head, out)


def _representative(records: Sequence[DamperRecord], k: int = 6) -> list[DamperRecord]:
    cand = [r for r in records if np.ptp(r.i) <= 1e-9] or list(records)
    cand = sorted(cand, key=lambda r: (float(r.i[0]), 0.5 * np.ptp(r.x), r.name))
    if len(cand) <= k:
        return cand
    idx = np.unique(np.round(np.linspace(0, len(cand) - 1, k)).astype(int))
    return [cand[j] for j in idx]


# --------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------


def _stride(n: int, most: int = 8000) -> int:
    """Plot every k-th sample so that a line has at most ``most`` points (figure size, not accuracy)."""
    return max(1, int(np.ceil(n / most)))


def _fig_loops(out: Path, recs, preds, name="loops.png") -> str:
    import matplotlib.pyplot as plt

    n = len(recs)
    fig, ax = plt.subplots(n, 2, figsize=(10, 2.6 * n), squeeze=False)
    for k, (r, fh) in enumerate(zip(recs, preds, strict=True)):
        s = slice(None, None, _stride(r.n))
        ax[k, 0].plot(1e3 * r.x[s], r.f[s], lw=0.6, color="k", label="measured")
        ax[k, 0].plot(1e3 * r.x[s], fh[s], lw=0.8, color="C1", label="model")
        ax[k, 1].plot(r.v[s], r.f[s], lw=0.6, color="k")
        ax[k, 1].plot(r.v[s], fh[s], lw=0.8, color="C1")
        ax[k, 0].set_ylabel(f"{r.name}\nforce [N]", fontsize=8)
        ax[k, 0].grid(alpha=0.3)
        ax[k, 1].grid(alpha=0.3)
    ax[-1, 0].set_xlabel("displacement [mm]")
    ax[-1, 1].set_xlabel("velocity [m/s]")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title("force - displacement")
    ax[0, 1].set_title("force - velocity")
    fig.tight_layout()
    return save_figure(fig, out / name)


def _fig_timeseries(out: Path, r: DamperRecord, fh: np.ndarray, refs: dict[str, np.ndarray]) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(11, 8))
    colors = {lab: f"C{k + 2}" for k, lab in enumerate(refs)}
    s = slice(None, None, _stride(r.n, 12000))
    ax[0].plot(r.t[s], r.f[s], lw=0.5, color="k", label="measured")
    ax[0].plot(r.t[s], fh[s], lw=0.5, color="C1", label="model")
    for lab, f in refs.items():
        ax[0].plot(r.t[s], f[s], lw=0.5, label=lab, alpha=0.8, color=colors[lab])
    ax[0].set_ylabel("force [N]")
    ax[0].legend(fontsize=8, loc="upper right")
    ax[0].set_title(f"validation record {r.name} (free-run prediction)")
    # zoom on the 10% of the record around the largest force (every sample)
    k = int(np.argmax(np.abs(r.f)))
    w = max(int(0.05 * r.n), 50)
    sl = slice(max(0, k - w), min(r.n, k + w))
    ax[1].plot(r.t[sl], r.f[sl], lw=0.8, color="k", label="measured")
    ax[1].plot(r.t[sl], fh[sl], lw=0.8, color="C1", label="model")
    for lab, f in refs.items():
        ax[1].plot(r.t[sl], f[sl], lw=0.8, label=lab, alpha=0.8, color=colors[lab])
    ax[1].set_ylabel("force [N] (zoom)")
    ax[2].plot(r.t[s], (fh - r.f)[s], lw=0.4, color="C1", label="model - measured")
    for lab, f in refs.items():
        ax[2].plot(r.t[s], (f - r.f)[s], lw=0.4, label=f"{lab} - measured", alpha=0.7, color=colors[lab])
    ax[2].set_ylabel("residual [N]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=8, loc="upper right")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, out / "validation_timeseries.png")


def _fig_residuals(out: Path, recs, preds) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for r, fh in zip(recs, preds, strict=True):
        e = (fh - r.f) / np.std(r.f)
        s = slice(None, None, _stride(r.n, 4000))
        ax[0].plot(r.v[s], e[s], ",", alpha=0.5)
        ax[1].hist(e, bins=80, histtype="step", density=True)
    ax[0].set_xlabel("velocity [m/s]")
    ax[0].set_ylabel("residual / std(f) [-]")
    ax[0].set_title("training residuals against velocity")
    ax[1].set_xlabel("residual / std(f) [-]")
    ax[1].set_title("distribution per training record")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, out / "residuals.png")


def _yield_curve(model, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hysteretic force capacity alpha(u) z_s(u) [N] and the viscous coefficient c0(u) [N s/m] of a model."""
    from sysid.models.bouc_wen import SpencerBoucWen

    u = np.asarray(u, dtype=float)
    if isinstance(model, SpencerBoucWen):
        al = model.aa + u * (model.ab + u * model.ac)
        bg = model.gamma * np.exp(model.gamma_exp * u) + model.beta * np.exp(model.beta_exp * u)
        zs = (model.A / bg) ** (1 / model.n)
        return al * zs, model.c0a + model.c0b * u
    return model.yield_force(u), model.c0(u)


def _fig_current(out: Path, fitter: BoucWenFitter, refs: dict[str, Any], xlabel: str = "current [A]") -> str:
    import matplotlib.pyplot as plt

    lo, hi = fitter.train_range_["current"]
    u = np.linspace(lo, hi, 101)
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    if fitter.mode == "joint":
        fy, c0 = _yield_curve(fitter.model_, u)
        ax[0].plot(u, fy, label="fit")
        ax[1].plot(u, c0, label="fit")
    else:
        pts = [(lf.current, *_yield_curve(lf.model, np.array([lf.current]))) for lf in fitter.fits_]
        ax[0].plot([p[0] for p in pts], [p[1][0] for p in pts], "o-", label="per-current fits")
        ax[1].plot([p[0] for p in pts], [p[2][0] for p in pts], "o-", label="per-current fits")
    for lab, m in refs.items():
        if hasattr(m, "A"):
            fy, c0 = _yield_curve(m, u)
            ax[0].plot(u, fy, "--", label=lab)
            ax[1].plot(u, c0, "--", label=lab)
    ax[0].set_ylabel("alpha(u) z_s(u) [N]")
    ax[1].set_ylabel("c0(u) [N s/m]")
    for a in ax:
        a.set_xlabel(xlabel)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    ax[0].set_title("hysteretic force capacity")
    ax[1].set_title("viscous coefficient c0")
    fig.tight_layout()
    return save_figure(fig, out / "current_dependence.png")


# --------------------------------------------------------------------------------------------------
# the card
# --------------------------------------------------------------------------------------------------


def _figures(out: Path, fitter: BoucWenFitter, train, validation, used_train, rows, ref_rows,
             references) -> tuple[dict[str, str], str, str]:
    """The card's figures (loops, validation time series and loops, residuals, current dependence) and the
    command's label and unit."""
    figs = {}
    rep = _representative(used_train)
    pmap = {r["record"]: r.get("fhat") for r in rows["train"]}
    figs["loops"] = _fig_loops(out, rep, [pmap[r.name] for r in rep])
    vok = [r for r, row in zip(validation, rows["validation"], strict=True) if "skipped" not in row]
    if vok:
        vrep = vok[len(vok) // 2]
        vmap = {r["record"]: r.get("fhat") for r in rows["validation"]}
        figs["validation"] = _fig_timeseries(out, vrep, vmap[vrep.name],
                                             {lab: {r["record"]: r.get("fhat") for r in rr["validation"]}[vrep.name]
                                              for lab, rr in ref_rows.items()})
        vrep_loops = _representative(vok, 3)
        figs["validation_loops"] = _fig_loops(out, vrep_loops, [vmap[r.name] for r in vrep_loops],
                                              name="validation_loops.png")
    figs["residuals"] = _fig_residuals(out, rep, [pmap[r.name] for r in rep])
    from sysid.data.command import command_label

    clabel, cunit = command_label(list(train) + list(validation))
    figs["current"] = _fig_current(out, fitter, references, xlabel="current [A]" if cunit == "A" else clabel)
    return figs, clabel, cunit


def _metrics_md(metrics: dict[str, Any], ref_rows: dict[str, Any]) -> str:
    """The Metrics section: ours and the reference models', with the definitions."""
    def ok(rr):
        return [r for r in rr if "skipped" not in r]

    mt = {f"{s} (ours)": m for s, m in metrics.items()}
    for lab, d in ref_rows.items():
        for s, rr in d.items():
            mt[f"{s} ({lab})"] = aggregate(ok(rr))
    body = ("Free-run force prediction (the model is simulated from the measured motion and current, never "
            "reset to measured force). NRMSE = ||f - fhat|| / ||f - mean f||, fit % = 100 (1 - NRMSE); split "
            "figures are means over records (each record counts once); NRMSE pooled pools all samples. Peak "
            "error: (max|fhat| - max|f|) / max|f|; energy error: dissipated energy per cycle (periodic records) or "
            "in total (others), model vs measured.\n\n" + _metric_table(mt))
    return body


def _figures_md(figs: dict[str, str]) -> str:
    """The Figures section: each figure with its caption."""
    fig_md = [f"![hysteresis loops]({figs['loops']})",
              "Measured (black) vs model (orange) loops, force-displacement and force-velocity, for representative "
              "training records (spanning current and amplitude)."]
    if "validation" in figs:
        fig_md += [f"![validation time series]({figs['validation']})",
                   "Free-run prediction of a validation record: whole record, zoom on the largest force, residual.",
                   f"![validation loops]({figs['validation_loops']})", "Validation loops."]
    fig_md += [f"![residuals]({figs['residuals']})",
               "Training residuals (normalised by the record's force standard deviation) against velocity and "
               "their distribution.",
               f"![current dependence]({figs['current']})",
               "Current dependence: hysteretic force capacity alpha(u) z_s(u) and viscous coefficient c0(u)."]
    return "\n\n".join(fig_md)


def _evaluate_records(fitter: BoucWenFitter, train, validation, references) -> tuple[list, dict, dict]:
    """Per-record metric rows of the fit (training, validation, records left out) and of the reference models."""
    def ours(r):
        return fitter.model_.force(r.dt, r.x, r.v, r.i)

    used_train = [r for r in train if r.name not in fitter.excluded_]
    rows = {"train": evaluate(ours, used_train, keep=True), "validation": evaluate(ours, validation, keep=True)}
    left_out = [r for r in train if r.name in fitter.excluded_]
    if left_out:
        rows["excluded"] = evaluate(ours, left_out, keep=True)
    ref_rows: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for lab, m in references.items():
        def fn(r, m=m):
            return m.force(r.dt, r.x, r.v, r.i)

        ref_rows[lab] = {"train": evaluate(fn, used_train, keep=True),
                         "validation": evaluate(fn, validation, keep=True)}
    return used_train, rows, ref_rows


def build_card(out_dir: str | Path, fitter: BoucWenFitter, train: Sequence[DamperRecord],
               validation: Sequence[DamperRecord], *, references: dict[str, Any] | None = None,
               reference_notes: dict[str, str] | None = None, truth: Any = None,
               dataset: str | None = None, provenance: dict[str, Any] | None = None,
               extra_caveats: Sequence[str] = ()) -> tuple[dict[str, Any], str, list[tuple[str, str]]]:
    """Evaluate a fitted :class:`BoucWenFitter` and assemble its model card (figures go into ``out_dir``).

    Parameters
    ----------
    out_dir : path
        Folder for the figures (PNG).
    fitter : BoucWenFitter
        A fitted estimator.
    train, validation : sequence of DamperRecord
        Training records (the fit used those not in ``fitter.excluded_``) and independent records.
    references : dict, optional
        Label -> simulator (anything with ``force(dt, x, v, i)``) evaluated beside ours, e.g. a published fit.
    truth : ClassicBoucWen or SpencerBoucWen, optional
        The true model of synthetic data: recovered-vs-true table and the noise floor.
    dataset : str, optional
        Name of the bundled dataset, for the title.

    Returns
    -------
    card, title, sections
        Arguments of :func:`sysid.report.write_card`.
    """
    out = Path(out_dir)
    references = dict(references or {})
    reference_notes = dict(reference_notes or {})
    if truth is not None:
        references.setdefault("true model", truth)
    model_name = fitter.model

    used_train, rows, ref_rows = _evaluate_records(fitter, train, validation, references)

    def ok(rr):
        return [r for r in rr if "skipped" not in r]

    metrics = {s: aggregate(ok(rr)) for s, rr in rows.items()}
    factors = {s: by_factor(ok(rr), command_unit=_cu(fitter)) for s, rr in rows.items() if ok(rr)}

    figs, clabel, cunit = _figures(out, fitter, train, validation, used_train, rows, ref_rows, references)

    # ---- card.json
    rng = fitter.train_range_
    card: dict[str, Any] = {
        "model_type": fitter.model_type,
        "model_class": type(fitter.fits_[0].model).__name__,
        "mode": fitter.mode,
        "dataset": dataset,
        "estimator": {k: v for k, v in fitter.get_params().items()},
        "parameters": _flat_parameters(fitter),
        "model_parameters": _flat_parameters(fitter, "model_parameters"),
        "fit": {("joint" if lf.current is None else f"{lf.current:.4g} {cunit}"): _fit_block(lf)
                for lf in fitter.fits_},
        "identifiability": {
            "fixed": {k: v["note"] for k, v in _flat_parameters(fitter).items() if not v["vary"]},
            "warnings": [w for lf in fitter.fits_ for w in lf.result["warnings"]],
        },
        "converged": fitter.converged_,
        "fit_seconds": fitter.fit_seconds_,
        "operating_range": rng,
        "excluded_records": fitter.excluded_,
        "metrics": metrics,
        "metrics_by_factor": factors,
        "records": {s: _strip(rr) for s, rr in rows.items()},
        "data_rules": data_rules(list(train) + list(validation)),
        "figures": figs,
    }
    if ref_rows:
        card["references"] = {
            lab: {"note": reference_notes.get(lab, ""),
                  "metrics": {s: aggregate(ok(rr)) for s, rr in d.items()},
                  "records": {s: _strip(rr) for s, rr in d.items()},
                  "parameters": references[lab].to_dict() if hasattr(references[lab], "to_dict") else None}
            for lab, d in ref_rows.items()
        }
    if truth is not None and fitter.mode == "joint":
        card["truth"] = _truth_block(fitter, truth)
    if provenance is not None:
        card["provenance"] = provenance

    # ---- markdown
    title = (f"Bouc-Wen MR damper model: {'Spencer' if model_name == 'spencer' else 'classic (simplified)'}, "
             f"{fitter.mode} fit" + (f" on `{dataset}`" if dataset else ""))
    sections: list[tuple[str, str]] = []
    sections.append(("Model details", _details_md(fitter)))
    sections.append(("Intended use and operating range", _range_md(fitter, rng)))
    sections.append(("Parameters", _parameters_md(fitter)))
    sections.append(("Identifiability and correlations", _ident_md(fitter)))
    sections.append(("Fit statistics", _stats_md(fitter)))
    sections.append(("Training and evaluation data", _data_md(fitter, train, validation, dataset)))
    sections.append(("Metrics", _metrics_md(metrics, ref_rows)))
    if ref_rows:
        body = _reference_md(rows, ref_rows, reference_notes)
        from sysid.models.bouc_wen import SpencerBoucWen

        for lab, m in references.items():
            if fitter.mode == "joint" and isinstance(m, SpencerBoucWen) and isinstance(fitter.model_, SpencerBoucWen):
                body += (f"\n\nOur joint model in the convention of {lab} (z rescaled so that A = {m.A:g}; the "
                         "force is unchanged):\n\n" + convention_table(fitter.model_, m, m.A))
        sections.append(("Comparison with reference models", body))
    if truth is not None and fitter.mode == "joint":
        sections.append(("Recovered vs true parameters", _truth_md(card["truth"])))
    for s in ("validation", "train"):
        if s in factors:
            sections.append((f"Metrics by factor: {s}", _factor_tables(factors[s])))
    sections.append(("Validation records", _record_table(rows["validation"], {lab: d["validation"]
                                                                              for lab, d in ref_rows.items()})))
    sections.append(("Training records", _record_table(rows["train"])))
    sections.append(("Figures", _figures_md(figs)))
    sections.append(("Caveats", _caveats_md(fitter, metrics, ref_rows, rows, extra_caveats)))
    if cunit != "A":  # a voltage-commanded damper: say so in every table (the parameters' names keep "u")
        sections = [(t, b.replace("current [A]", clabel)) for t, b in sections]
    return card, title, sections


def _details_md(fitter: BoucWenFitter) -> str:
    lf = fitter.fits_[0]
    par = lf.parameterisation
    lines = [f"- Model: `{type(lf.model).__name__}` ({fitter.model_type}), mode **{fitter.mode}**"
             + (" (one constant-current model per level; other currents by linear interpolation of the scale-free "
                "parameters, nearest level outside; constant-current records only)" if fitter.mode == "per-current"
                else " (one current-dependent model over all records)"),
             "- Equation:", "", "```", EQUATIONS[fitter.model], "```", ""]
    if par.form == "normalised":
        lines.append("- " + NORMALISED[fitter.model])
        if fitter.model == "classic":
            lines.append("- Scale symmetry: (A, beta, gamma, alpha) and (A/s, beta s^(n-1), gamma s^(n-1), alpha s) "
                         "give the same force for every s > 0, so only alpha z_s and A / z_s are identifiable. The "
                         "fit estimates those (`Fy`, `kz`) and the simulator is rebuilt with **A fixed at 1000** "
                         "(the paper's value; a convention, not an estimate).")
        else:
            lines.append("- Scale symmetry: (A, beta, gamma, alpha) and (A/s, beta s^(n-1), gamma s^(n-1), alpha s) "
                         "give the same force for every s > 0. The fit estimates the scale-free combinations and "
                         "the simulator is stored with **z normalised so that z_s(0) = 1** (A = beta + gamma = kz "
                         "at u = 0; z dimensionless). In the thesis convention (A = 300, z in m) the integrator "
                         "needs ~17x more substeps for the same force.")
        lines.append("- Current polynomials are parameterised by their values at Chebyshev-Lobatto nodes over the "
                     "training current range (monomial coefficients are ~0.99 correlated for any data); the "
                     "simulator's monomial coefficients follow by a fixed linear map, their standard errors by the "
                     "delta method.")
    else:
        lines.append("- Raw parameterisation: the simulator's own parameters (demonstration of the redundancy).")
    lines += [
        "- Estimation: output error on force. Residual of record r divided by sqrt(N_r) std(f_r), so the cost "
        "(0.5 sum of squares) is half the sum of the records' squared NRMSEs and every record counts equally.",
        f"- Global stage: differential evolution (scipy, vectorized, seed {fitter.seed}) on the first "
        f"{fitter.global_cycles:g} cycles (at most {fitter.global_seconds:g} s) of each record, decimated to "
        f"~{fitter.global_points_per_cycle} samples per cycle but never beyond a 5 ms interval, integrator "
        f"rk_h = {fitter.rk_h_global:g}; every generation is one parallel batch of all (member, record) pairs. "
        "The refinement starts from the best, on the whole records, of the "
        f"{fitter.n_starts} best final members and the data-driven start.",
        f"- Local stage: scipy least_squares (trf, bounded) on "
        f"{'the whole records' if fitter.local_cycles is None else f'the first {fitter.local_cycles:g} cycles'}, "
        f"rk_h = {fitter.rk_h:g}, forward-difference Jacobian with all perturbed sets simulated in one batch.",
        "- Starting values and bounds from the loops: yield force and viscous slope from a linear fit of "
        "f ~ Fy(u) sgn(xdot) + c(u) xdot + k x + f0 to the high-velocity samples (|xdot| >= 0.5 max|xdot|), then "
        "again to the samples at least 3 / kz past a reversal (z saturated); kz from the displacement travelled "
        "after each reversal until the hysteretic force changes sign (its trend with current starts the Spencer "
        "exponent e). Global-search box around the start: node values within a factor 3, kz and c1 within a factor "
        "5, e within +-2 / (current range); the hard bounds of the refinement are wider (table below).",
        "- Uncertainty: covariance from the Jacobian at the optimum, sandwich form accounting for the per-record "
        "weights (cov = H^-1 (sum_r s2_r J_r^T J_r) H^-1, H = J^T J; reduces to s^2 (J^T J)^-1 for equal noise); "
        "`stderr (AR1)` inflates each record's variance by (1 + rho) / (1 - rho) of its residual autocorrelation.",
    ]
    return "\n".join(lines)


def _range_md(fitter: BoucWenFitter, rng: dict[str, Any]) -> str:
    fr = rng["frequency"]
    word = "current" if _cu(fitter) in ("A", "mA") else "voltage"

    def span(key: str, scale: float = 1.0, unit: str = "") -> str:
        lo, hi = rng[key]
        return f"{scale * lo:.3g} - {scale * hi:.3g} {unit}".rstrip()

    if rng.get("periodic_records", rng["records"]) == rng["records"]:  # harmonic tests: amplitude and frequency
        motion = [["amplitude", span("amplitude", 1e3, "mm")], ["frequency", span("frequency", 1, "Hz")],
                  ["peak velocity", span("velocity_peak", 1, "m/s")]]
    else:  # random or transient motion: stroke and velocity statistics and the band of the velocity's power
        n_per = rng["periodic_records"]
        motion = [["stroke (half peak-to-peak)", span("stroke_peak", 1e3, "mm")],
                  ["stroke RMS", span("stroke_rms", 1e3, "mm")],
                  ["frequency", (f"{n_per} periodic record(s) at {fr[0]:.3g} - {fr[1]:.3g} Hz; " if fr else
                                 "no periodic record; ")
                   + f"90% of the velocity power in {span('velocity_band', 1, 'Hz')} (median "
                     f"{span('velocity_median_frequency', 1, 'Hz')})"],
                  ["peak velocity", span("velocity_peak", 1, "m/s")],
                  ["RMS velocity", span("velocity_rms", 1, "m/s")]]
    rows = [
        *motion,
        [word, f"{rng['current'][0]:.3g} - {rng['current'][1]:.3g} {_cu(fitter)}"],
        ["peak force", f"{rng['force_peak']:.4g} N"],
        ["sample interval", ", ".join(f"{1e3 * d:g} ms" for d in rng["dt"])],
        ["records", f"{rng['records']} ({rng['variable_current_records']} with variable {word})"],
    ]
    return (f"Force prediction of this damper from its displacement, velocity and commanded {word}, e.g. for "
            "controller design and closed-loop simulation, inside the operating range of the training data:\n\n"
            + md_table(["quantity", "training range"], rows)
            + f"\n\nOutside this range ({word}s, velocities, amplitudes) the model extrapolates: the {word} "
              f"polynomials in particular are not constrained beyond the training {word}s.")


def _param_rows(lf: LevelFit, command_unit: str = "A") -> list[list[Any]]:
    from sysid.identification.estimator import in_command_unit

    rows = []
    for p in lf.parameterisation.params:
        note = p.reason if not p.vary else p.stderr_note
        rows.append([f"`{p.name}`", in_command_unit(p.unit, command_unit), fmt(p.value, 6), fmt(p.stderr, 3),
                     fmt(p.stderr_ac, 3), fmt(p.min), fmt(p.max), "yes" if p.vary else "no", note])
    for name, (val, why) in lf.parameterisation.fixed_model.items():
        rows.append([f"`{name}`", "-", fmt(val, 6), "-", "-", "-", "-", "no", why])
    return rows


def _model_rows(lf: LevelFit, command_unit: str = "A") -> list[list[Any]]:
    from sysid.identification.estimator import _model_units

    units = _model_units(type(lf.model), command_unit)
    return [[f"`{k}`", units.get(k, ""), fmt(d["value"], 6), fmt(d["stderr"], 3), fmt(d["stderr_autocorr"], 3),
             "derived" if d["vary"] else "held", d["note"]] for k, d in lf.model_parameters.items()]


def _parameters_md(fitter: BoucWenFitter) -> str:
    head = ["parameter", "unit", "value", "stderr", "stderr (AR1)", "min", "max", "vary", "note"]
    mhead = ["parameter", "unit", "value", "stderr", "stderr (AR1)", "", "note"]
    parts = []
    cu = getattr(fitter, "command_unit_", "A")
    for lf in fitter.fits_:
        tag = "" if lf.current is None else f" at {lf.current:.4g} {cu}"
        parts.append(f"Fit parameters{tag} (value, standard error, bounds):\n\n"
                     + md_table(head, _param_rows(lf, cu)))
        parts.append(f"Simulator parameters{tag} (`parameters.json`; standard errors by the delta method):\n\n"
                     + md_table(mhead, _model_rows(lf, cu)))
        noise = lf.result.get("input_noise")
        if noise:
            sig = list(noise["sigma_v_m_s"].values())
            head_txt = (f"Velocity noise (errors in variables): estimated {1e3 * min(sig):.3g}-{1e3 * max(sig):.3g} "
                        f"mm/s on the measured velocity of {len(sig)} records. Output error treats the velocity as "
                        "exact, which biases the estimate and hides part of its scatter; ")
            held = noise.get("held_at_bound") or []
            held_txt = (f" Parameters the fit left at a bound ({', '.join(f'`{n}`' for n in held)}) are not "
                        "corrected (the bias of a constrained estimate is not extrapolated)." if held else "")
            if noise.get("applied", True):
                parts.append(head_txt + "the values above are "
                             f"corrected by simulation-extrapolation ({noise['n_pairs']} antithetic noise pairs) and "
                             "their standard errors include the input-noise and Monte Carlo terms (card.json keeps "
                             "the residual-only one as `stderr_output`)." + held_txt
                             + " `--input-noise none` turns this off.")
            else:
                parts.append(head_txt + "the simulation-extrapolation correction was computed but **not applied**: "
                             f"{noise['reason']}. The values and standard errors above are the uncorrected ones "
                             "(they may be biased by the velocity noise and their standard errors too small).")
    return "\n\n".join(parts)


def _ident_md(fitter: BoucWenFitter) -> str:
    parts = []
    for lf in fitter.fits_:
        tag = "Joint fit" if lf.current is None else f"{lf.current:.4g} {_cu(fitter)}"
        strong = lf.uncertainty.strongest(k=8, threshold=0.5)
        fixed = [f"`{p.name}`: {p.reason}" for p in lf.parameterisation.params if not p.vary]
        fixed += [f"`{k}`: {why}" for k, (_, why) in lf.parameterisation.fixed_model.items()]
        txt = [f"**{tag}** - condition number of the scaled J^T J: {fmt(lf.result['condition_number'])}."]
        txt.append("Held parameters: " + ("; ".join(fixed) if fixed else "none") + ".")
        bounds = [f"`{k}` {v}" for k, v in lf.uncertainty.notes.items()]
        if bounds:
            txt.append("No standard error: " + "; ".join(bounds) + ".")
        if strong:
            crow = [[f"`{a}`", f"`{b}`", f"{c:+.3f}"] for a, b, c in strong]
            txt.append("Strongest correlations:\n\n" + md_table(["parameter", "parameter", "correlation"], crow))
        else:
            txt.append("No correlation above 0.5.")
        if lf.result["warnings"]:
            txt.append("**IdentifiabilityWarning**: " + "; ".join(lf.result["warnings"]) + ".")
        parts.append("\n\n".join(txt))
    return "\n\n".join(parts)


def _stats_md(fitter: BoucWenFitter) -> str:
    rows = []
    for lf in fitter.fits_:
        r = lf.result
        g = r["global"]
        gl = ("skipped" if g.get("skipped") else
              f"{g['nit']} gen. x {g['population_size']}, {g['seconds']:.0f} s; refinement from the {g['start']}")
        rows.append(["joint" if lf.current is None else f"{lf.current:.4g} {_cu(fitter)}", r["n_samples"], r["n_free"],
                     r["start_cost"], gl, r["refinement_start_cost"], r["cost"], r["nfev"], r["njev"],
                     r["simulations"], r["optimality"], r["condition_number"], f"{r['seconds']:.1f}",
                     ("converged: " if r["success"] else "NOT converged: ") + r["message"]])
    return (md_table(["fit", "samples", "free", "data-driven start cost", "global stage", "refinement start cost",
                      "final cost", "nfev", "njev", "simulations", "optimality", "condition", "time [s]", "message"],
                     rows)
            + f"\n\nTotal fit time {fitter.fit_seconds_:.1f} s. Cost = 0.5 sum over records of NRMSE_r^2 on the "
              "scored samples of the whole records. The global stage scores shortened records, so the refinement "
              "starts from whichever of its best members and the data-driven start has the lowest full cost. "
              "nfev: residual evaluations, njev: Jacobians (each one batch of `free` simulations).")


def _data_md(fitter, train, validation, dataset) -> str:
    lines = [f"- Training: {len(fitter.train_records_)} records" + (f" of dataset `{dataset}`" if dataset else "")
             + "; validation (not used for fitting): " + f"{len(validation)} records."]
    if fitter.excluded_:
        lines.append("- Not used for fitting: " + "; ".join(f"`{k}` ({v})" for k, v in fitter.excluded_.items()))
    vel: dict[str, list[str]] = {}
    for r in list(train) + list(validation):
        key = f"{r.meta.get('velocity', '?')} (it {velocity_check(r)})"
        if "file_velocity" in r.meta:
            key += f"; the file's velocity: {r.meta['file_velocity']}"
        vel.setdefault(key, []).append(r.name)
    lines.append("- Velocity used (and what it equals, checked against the displacement):")
    for k, names in vel.items():
        lines.append(f"  - {k}: {len(names)} records ({', '.join(names[:4])}{', ...' if len(names) > 4 else ''})")
    lines += _data_rules_md(list(train) + list(validation))
    lines.append("- Record hashes (SHA-256 of the SI arrays) are listed under Reproduction and in card.json.")
    return "\n".join(lines)


def data_rules(records: Sequence[DamperRecord]) -> dict[str, Any]:
    """What the loader did to each record (card.json ``data_rules``): the command's kind and unit, the time base
    (from the file, rebuilt from the sample rate, or rebuilt over print rounding), clipped samples per field, and
    saturated (flat-topped) segments with the samples masked out of fitting and metrics."""
    from sysid.data.command import command_label

    out: dict[str, Any] = {"command": command_label(records)[0] if records else None, "records": {}}
    for r in records:
        e = {k: r.meta[k] for k in ("time_base", "clipped", "saturation", "masked") if r.meta.get(k)}
        if e:
            out["records"][r.name] = e
    return out


def _data_rules_md(records: Sequence[DamperRecord]) -> list[str]:
    if not records:
        return []
    d = data_rules(records)
    lines = [f"- Command: {d['command']}."]
    rebuilt = {n: e["time_base"] for n, e in d["records"].items()
               if "time_base" in e and e["time_base"].get("time") not in (None, "file")}
    if rebuilt:
        kinds = sorted({str(tb.get("time")) for tb in rebuilt.values()})
        lines.append(f"- Time rebuilt on a uniform grid ({', '.join(kinds)}) for {len(rebuilt)} records; the rates "
                     "are in card.json `data_rules`.")
    for n, e in d["records"].items():
        for fld, c in (e.get("clipped") or {}).items():
            lines.append(f"- `{n}`: field `{fld}` clipped to [{c.get('low')}, {c.get('high')}] {c.get('unit', '')}: "
                         f"{c.get('below', 0)} samples below, {c.get('above', 0)} above")
        for sat in e.get("saturation") or []:
            lines.append(f"- `{n}`: saturated `{sat['field']}` ({sat['side']} at {sat['level']:.6g}) rows "
                         f"{sat['rows'][0]}-{sat['rows'][1]}"
                         + (f"; {e['masked']['samples']} samples masked out of fitting and metrics (guard "
                            f"{e['masked']['guard']} samples)" if e.get("masked") else "; kept (--on-saturation "
                                                                                        "ignore)"))
    return lines


def _reference_md(rows, ref_rows, notes) -> str:
    parts = []
    for lab in ref_rows:
        if notes.get(lab):
            parts.append(f"**{lab}**: {notes[lab]}")
    ours = {r["record"]: r for r in rows["validation"] if "skipped" not in r}
    labs = list(ref_rows)
    rivals = [lab for lab in labs if lab != "true model"]
    head = (["validation record", "current [A]", "NRMSE ours"] + [f"NRMSE {lab}" for lab in labs]
            + [f"ours / {lab}" for lab in labs] + ["RMSE/max|F| ours"] + [f"RMSE/max|F| {lab}" for lab in labs]
            + (["ours no worse?"] if rivals else []))
    out = []
    for name, r in ours.items():
        rr = {lab: {x["record"]: x for x in ref_rows[lab]["validation"]}.get(name, {}) for lab in labs}
        line = ([name, r["current"], r["nrmse"]] + [rr[lab].get("nrmse") for lab in labs]
                + [r["nrmse"] / rr[lab]["nrmse"] if rr[lab].get("nrmse") else None for lab in labs]
                + [r["rmse_over_fmax"]] + [rr[lab].get("rmse_over_fmax") for lab in labs])
        if rivals:
            better = all(r["nrmse"] <= rr[lab].get("nrmse", np.inf) for lab in rivals)
            line.append("yes" if better else "**no**")
        out.append(line)
    parts.append(md_table(head, out))
    if "true model" in labs:
        parts.append("`ours / true model` is the validation NRMSE relative to the noise floor (1 = as good as the "
                     "true parameters).")
    # training records the references trade away (where they are much worse than ours)
    tr_ours = {r["record"]: r for r in rows["train"] if "skipped" not in r}
    for lab, d in ref_rows.items():
        if lab == "true model":
            continue
        tr = {r["record"]: r for r in d["train"] if "skipped" not in r}
        common = [k for k in tr_ours if k in tr]
        if not common:
            continue
        rows_t = sorted(([k, tr_ours[k]["current"], tr_ours[k]["nrmse"], tr[k]["nrmse"],
                          tr[k]["nrmse"] / tr_ours[k]["nrmse"]] for k in common), key=lambda t: -t[4])
        parts.append(f"Training records where {lab} differs most from ours (NRMSE ratio {lab} / ours; ours is "
                     "fitted with every record weighted equally):\n\n"
                     + md_table(["training record", "current [A]", "NRMSE ours", f"NRMSE {lab}", "ratio"],
                                rows_t if len(rows_t) <= 9 else rows_t[:6] + [["...", "", "", "", ""]] + rows_t[-3:]))
    return "\n\n".join(parts)


def convention_table(ours, ref, a_ref: float) -> str:
    """Our Spencer joint model rescaled to the reference's convention for A (e.g. the thesis's A = 300, z in m)
    beside the reference's parameters (equal force; see :func:`~sysid.identification.parameterisation.rescale_z`)."""
    from sysid.identification.parameterisation import rescale_z

    mine = rescale_z(ours, a_ref / ours.A).to_dict()
    theirs = ref.to_dict()
    return md_table(["parameter", "ours (same convention)", "reference"], [[f"`{k}`", mine[k], theirs[k]]
                                                                            for k in mine])


def _truth_block(fitter: BoucWenFitter, truth) -> dict[str, Any]:
    m = fitter.model_
    u = np.linspace(*fitter.train_range_["current"], 41)
    fy, c0 = _yield_curve(m, u)
    fyt, c0t = _yield_curve(truth, u)
    out = {
        "true_parameters": truth.to_dict(),
        "recovered_parameters": m.to_dict(),
        "recovered_stderr": {k: v["stderr"] for k, v in fitter.model_parameters_.items()},
        "yield_force_max_rel_error": float(np.max(np.abs(fy / fyt - 1))),
        "c0_max_rel_error": float(np.max(np.abs(c0 / c0t - 1))),
    }
    return out


def _truth_md(t: dict[str, Any]) -> str:
    rows = []
    for k, tv in t["true_parameters"].items():
        rv = t["recovered_parameters"][k]
        se = t["recovered_stderr"].get(k)
        rel = (rv - tv) / tv if tv not in (0,) and np.isfinite(tv) and np.isfinite(rv) else None
        rows.append([f"`{k}`", fmt(tv, 6), fmt(rv, 6), fmt(se, 3), _pct(rel) if rel is not None else "-",
                     f"{(rv - tv) / se:+.2f}" if se else "-"])
    return (md_table(["parameter", "true", "recovered", "stderr", "error", "error / stderr"], rows)
            + "\n\n`A` is not an estimate (the scale convention, equal to the true value by construction); "
              "`n` is held at its true value."
            + f"\n\nOver the training current range the recovered yield-force curve alpha(u) z_s is within "
              f"{100 * t['yield_force_max_rel_error']:.3g}% of the true one and c0(u) within "
              f"{100 * t['c0_max_rel_error']:.3g}%. The `true model` columns of the metrics are the noise floor: "
              "the true parameters simulated from the noisy measured motion against the noisy measured force.")


def _caveats_md(fitter, metrics, ref_rows, rows, extra) -> str:
    c = list(extra)
    c.append("Standard errors assume the residuals are noise; for real dampers they are dominated by model error "
             "(autocorrelated), so the white-noise `stderr` is optimistic; `stderr (AR1)` is the more honest figure "
             "and still a lower bound for systematic misfit.")
    if fitter.mode == "joint":
        c.append("The current dependence is polynomial in u over the training current range; it is not constrained "
                 "outside it.")
    for lf in fitter.fits_:
        for p in lf.parameterisation.params:
            if p.name == "eta" and not p.vary:
                c.append("eta (current filter): " + p.reason + ".")
                break
        else:
            continue
        break
    bad = [lf for lf in fitter.fits_ if lf.result["warnings"]]
    if bad:
        c.append("Identifiability warnings were raised (see above): the correlated parameters are individually "
                 "uncertain even where the force prediction is good.")
    for lab, d in ref_rows.items():
        ours = {r["record"]: r for r in rows["validation"] if "skipped" not in r}
        worse = [r for r in d["validation"] if "skipped" not in r and r["record"] in ours
                 and ours[r["record"]]["nrmse"] > r["nrmse"]]
        if lab == "true model":
            ratios = [ours[r["record"]]["nrmse"] / r["nrmse"] for r in d["validation"]
                      if "skipped" not in r and r["record"] in ours]
            if ratios:
                c.append(f"Validation NRMSE is {min(ratios):.4f}-{max(ratios):.4f} times the noise floor (the true "
                         "model's NRMSE on the same noisy records).")
            continue
        if worse:
            tr_o = {r["record"]: r for r in rows["train"] if "skipped" not in r}
            tr_r = {r["record"]: r for r in d["train"] if "skipped" not in r and r["record"] in tr_o}
            traded = sorted(tr_r, key=lambda k: -tr_r[k]["nrmse"] / tr_o[k]["nrmse"])[:5]
            why = ""
            if traded and tr_r[traded[0]]["nrmse"] > 1.3 * tr_o[traded[0]]["nrmse"]:
                why = (f" Where {lab} is worse on training data it is much worse: "
                       + ", ".join(f"`{k}` {tr_r[k]['nrmse']:.3f} vs ours {tr_o[k]['nrmse']:.3f}" for k in traded)
                       + f" (training mean {lab} {np.mean([r['nrmse'] for r in tr_r.values()]):.4f}, ours "
                       f"{np.mean([tr_o[k]['nrmse'] for k in tr_r]):.4f}). Our criterion weights every training "
                       "record equally, so it also fits those loops, which the reference fits poorly; on this "
                       "validation record the reference's trade-off pays off.")
            c.append(f"Goal missed against {lab}: our validation NRMSE is higher on "
                     + ", ".join(f"`{r['record']}` ({ours[r['record']]['nrmse']:.4f} vs {r['nrmse']:.4f})"
                                 for r in worse) + "." + why)
        elif d["validation"]:
            c.append(f"Our validation NRMSE is no worse than {lab} on every validation record.")
    if any("skipped" in r for r in rows["validation"]):
        c.append("Some validation records could not be predicted by this model (see the validation table).")
    return "\n".join(f"- {x}" for x in c)

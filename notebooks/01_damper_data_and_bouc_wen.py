# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 1. Damper data and Bouc-Wen identification
#
# Two bundled test campaigns (`rotary_mr`: synthetic rotary MR damper generated with the paper's Table 1
# parameters; `utfsm_mts`: the UTFSM MTS test-machine campaign) and the Bouc-Wen models that
# `python -m sysid.fit pipeline` identified from them. Nothing is fitted here: the notebook reads the
# pipeline's reports folder (`SYSID_REPORTS`, default `../reports`) and re-simulates the stored models on
# the validation records.

# %%
import json

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from sysid.datasets import load_dataset
from sysid.identification.estimator import load_model
from sysid.metrics import regression_metrics
from sysid.report import find_reports

REPORTS = find_reports()
FITS = {d: REPORTS / d for d in ("bouc-wen-rotary_mr", "bouc-wen-utfsm_mts")}
missing = [str(p) for p in FITS.values() if not (p / "card.json").exists()]
assert not missing, f"reports folder {REPORTS} lacks {missing}: run the pipeline first"
# the per-current fit of the real damper is descriptive and only the full main job writes it (not --quick)
if (REPORTS / "bouc-wen-utfsm_mts-per-current" / "card.json").exists():
    FITS["bouc-wen-utfsm_mts-per-current"] = REPORTS / "bouc-wen-utfsm_mts-per-current"
else:
    print("no bouc-wen-utfsm_mts-per-current in this reports folder (the quick main job skips it)")
cards = {d: json.loads((p / "card.json").read_text()) for d, p in FITS.items()}
data = {name: load_dataset(name) for name in ("rotary_mr", "utfsm_mts")}
print("reports:", REPORTS)
for name, d in data.items():
    print(f"{name}: " + ", ".join(f"{len(v)} {k}" for k, v in d.items()) + " records")


# %% [markdown]
# ## Test data: loops and operating range
#
# For each campaign, the harmonic test condition (amplitude, frequency) run at the most current levels:
# force-displacement and force-velocity loops over two cycles from the middle of each record; then the
# operating range, the peak velocity and force of every record (training and validation) with its current.

# %%
def loop_set(records, most=5):
    """Harmonic records of one (amplitude, frequency) at the most constant-current levels, sorted by current."""
    groups = {}
    for r in records:
        f, i = r.meta.get("frequency"), r.meta.get("current")
        if isinstance(f, int | float) and isinstance(i, int | float):
            groups.setdefault((round(r.meta["amplitude"], 4), f), []).append(r)
    key = max(groups, key=lambda k: (len({r.meta["current"] for r in groups[k]}), k))
    recs = sorted(groups[key], key=lambda r: r.meta["current"])
    idx = np.unique(np.linspace(0, len(recs) - 1, min(most, len(recs))).round().astype(int))
    return key, [recs[j] for j in idx]


fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
for row, (name, d) in zip(axes, data.items(), strict=True):
    (amp, freq), recs = loop_set(d["train"])
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(recs)))
    for r, c in zip(recs, colours, strict=True):
        half = int(round(1.0 / freq / r.dt))
        mid = slice(max(r.n // 2 - half, 0), r.n // 2 + half)
        row[0].plot(r.x[mid] * 1e3, r.f[mid], color=c, lw=1, label=f"{r.meta['current']:g} A")
        row[1].plot(r.v[mid] * 1e3, r.f[mid], color=c, lw=1)
    row[0].set(title=f"{name}: {amp * 1e3:g} mm, {freq:g} Hz", xlabel="x [mm]", ylabel="force [N]")
    row[1].set(title=f"{name}: force-velocity", xlabel="v [mm/s]", ylabel="force [N]")
    row[0].legend(title="current", fontsize=8)
    for split, marker in (("train", "o"), ("validation", "^")):
        rs = d.get(split, [])
        sc = row[2].scatter([np.abs(r.v).max() * 1e3 for r in rs], [np.abs(r.f).max() for r in rs],
                            c=[r.i.mean() for r in rs], cmap="viridis", vmin=0, vmax=max(r.i.max() for r in rs),
                            marker=marker, s=40, alpha=0.75, edgecolors="k", linewidths=0.3,
                            label=f"{split} ({len(rs)})")
    fig.colorbar(sc, ax=row[2], label="mean current [A]")
    row[2].set(title=f"{name}: operating range (one point per record)", xlabel="peak |v| [mm/s]",
               ylabel="peak |force| [N]")
    row[2].legend(fontsize=8)
    rng = next(c["operating_range"] for c in cards.values() if c["dataset"] == name)
    print(f"{name} training range (card): amplitude {rng['amplitude'][0] * 1e3:g}-{rng['amplitude'][1] * 1e3:.3g} mm, "
          f"frequency {rng['frequency'][0]:g}-{rng['frequency'][1]:g} Hz, peak velocity "
          f"{rng['velocity_peak'][1] * 1e3:.0f} mm/s, peak force {rng['force_peak']:.0f} N, current "
          f"{rng['current'][0]:g}-{rng['current'][1]:g} A, {rng['records']} records")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Bouc-Wen validation
#
# Each stored model (`load_model`) is simulated on the campaign's validation records and compared with the
# measured force: a time window and the force-displacement loop of one record, with the NRMSE recomputed
# here next to the one in `card.json`.

# %%
fig, axes = plt.subplots(len(FITS), 2, figsize=(15, 4 * len(FITS)), gridspec_kw={"width_ratios": [2, 1]})
recomputed = {}
for ax, (stage, path) in zip(axes, FITS.items(), strict=True):
    card, model = cards[stage], load_model(path)
    recs = data[card["dataset"]]["validation"]
    preds = [model.force(r.dt, r.x, r.v, r.i) for r in recs]
    recomputed[stage] = np.mean([regression_metrics(r.f, p)["nrmse"] for r, p in zip(recs, preds, strict=True)])
    r, p = recs[-1], preds[-1]
    w = slice(r.n // 3, r.n // 3 + int(round(6.0 / r.dt)))
    ax[0].plot(r.t[w], r.f[w], "k", lw=1, label="measured")
    ax[0].plot(r.t[w], p[w], "C1", lw=1, label=f"{card['model_type']} ({card['mode']})")
    ax[0].set(title=f"{stage}: {r.name} ({len(recs)} validation records, NRMSE {recomputed[stage]:.3g})",
              xlabel="t [s]", ylabel="force [N]")
    ax[0].legend(loc="upper right")
    ax[1].plot(r.x[w] * 1e3, r.f[w], "k", lw=0.8, label="measured")
    ax[1].plot(r.x[w] * 1e3, p[w], "C1", lw=0.8, alpha=0.8, label="model")
    ax[1].set(title=f"{r.name}: loop over the same window", xlabel="x [mm]", ylabel="force [N]")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Metrics from the cards, and the reference models they carry
#
# `references` holds the comparison the card was written with: the true parameters for the synthetic
# `rotary_mr` data, the UTFSM thesis's own Spencer fit for `utfsm_mts`.

# %%
rows = []
for stage, card in cards.items():
    for label, src in [("ours", card["metrics"])] + [(k, v["metrics"]) for k, v in card.get("references", {}).items()]:
        for split in ("train", "validation"):
            m = src.get(split)
            if m:
                rows.append({"stage": stage, "model": label, "split": split, "records": m.get("records"),
                             "rmse [N]": m["rmse"], "nrmse": m["nrmse"], "fit %": m["fit_percent"]})
table = pd.DataFrame(rows).set_index(["stage", "model", "split"])
display(table.style.format({"rmse [N]": "{:.3g}", "nrmse": "{:.4f}", "fit %": "{:.2f}"}))
for stage, card in cards.items():
    print(f"{stage}: validation NRMSE recomputed {recomputed[stage]:.4f}, "
          f"card {card['metrics']['validation']['nrmse']:.4f}")

thesis = {s: c["references"]["thesis"] for s, c in cards.items() if "thesis" in c.get("references", {})}
if thesis:
    fig, axes = plt.subplots(1, len(thesis), figsize=(7 * len(thesis), 4), squeeze=False)
    for ax, (stage, ref) in zip(axes[0], thesis.items(), strict=True):
        ours = {r["record"]: r["nrmse"] for r in cards[stage]["records"]["validation"]}
        theirs = {r["record"]: r["nrmse"] for r in ref["records"]["validation"]}
        names = [n for n in ours if n in theirs]
        pos = np.arange(len(names))
        ax.bar(pos - 0.2, [ours[n] for n in names], 0.4, label="ours")
        ax.bar(pos + 0.2, [theirs[n] for n in names], 0.4, label="thesis (Quiroz 2022)")
        ax.set_xticks(pos, names, rotation=20, fontsize=8)
        ax.set(title=f"{stage}: validation NRMSE per record", ylabel="NRMSE")
        ax.legend()
    fig.tight_layout()
    plt.show()
else:
    print("no thesis comparison in these cards")

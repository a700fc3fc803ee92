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
# # 2. Inverse MR-damper network
#
# The loop-trained inverse network of the pipeline (`nn-mrc-rotary_mr/inverse/model`): the command the exact
# inverse of the Table 1 damper gives for a desired force, learned at the states the closed loop visits, from the
# velocity, the desired force, the last measured force and its own last command (Levenberg-Marquardt). Checked
# here off the loop, on the independent `rotary_mr` validation records (random motion, random current): asked for
# the force the damper really produced, it should return the current that produced it; and force tracking, i.e.
# the predicted current driving the paper's Table 1 damper (`ClassicBoucWen.table1()`) on the measured motion.

# %%
import shutil
import tempfile
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from sysid.artefacts import load_network
from sysid.datasets import load_dataset
from sysid.metrics import regression_metrics
from sysid.models.bouc_wen import ClassicBoucWen
from sysid.report import find_reports

REPORTS = find_reports()
MODEL_DIR = REPORTS / "nn-mrc-rotary_mr" / "inverse" / "model"
assert (MODEL_DIR / "card.json").exists(), f"{MODEL_DIR}: no inverse network; run the pipeline first"
net, card = load_network(MODEL_DIR)
records = load_dataset("rotary_mr", split="validation")["validation"]
damper = ClassicBoucWen.table1()
print("reports:", REPORTS)
print(f"network: {card['parameters']['hidden']['value']} hidden, lag_step {card['parameters']['lag_step']['value']}, "
      f"lags {card['lags']}, output clipped to {card['clip']} A")

# %% [markdown]
# ## Predicted vs commanded current, and force tracking through the Table 1 damper

# %%
# which card split each record was scored in: with a search, 'validation' chose the architecture, 'test' did not
split_of = {row["record"]: split for split, rs in card.get("per_record", {}).items() for row in rs}
# off the loop the desired force is the force the damper produced, and the last command the commanded current
signals = {"v": "v", "f": "f", "f_meas": "f", "x": "x", "i": "i"}
preds = net.predict([{k: getattr(r, signals[k]) for k in [*net.inputs, net.output]} for r in records],
                    mode="one-step")
preds = preds if isinstance(preds, list) else [preds]
rows = []
fig, axes = plt.subplots(len(records), 2, figsize=(15, 3.2 * len(records)), squeeze=False,
                         gridspec_kw={"width_ratios": [1, 1]})
for ax, r, p in zip(axes, records, preds, strict=True):
    i_hat = np.where(np.isfinite(p), p, 0.0)
    f_track = damper.force(r.dt, r.x, r.v, i_hat)
    mi, mf = regression_metrics(r.i, p), regression_metrics(r.f, f_track)
    rows.append({"record": r.name, "card split": split_of.get(r.name, "-"), "current rmse [A]": mi["rmse"],
                 "current nrmse": mi["nrmse"],
                 "force rmse [N]": mf["rmse"], "force nrmse": mf["nrmse"], "force fit %": mf["fit_percent"]})
    w = slice(r.n // 2, r.n // 2 + int(round(5.0 / r.dt)))
    ax[0].plot(r.t[w], r.i[w], "k", lw=1, label="commanded")
    ax[0].plot(r.t[w], p[w], "C0", lw=1, label="inverse network")
    ax[0].set(title=f"{r.name} ({split_of.get(r.name, '?')}): current (NRMSE {mi['nrmse']:.3f})", xlabel="t [s]",
              ylabel="i [A]")
    ax[1].plot(r.t[w], r.f[w], "k", lw=1, label="measured")
    ax[1].plot(r.t[w], f_track[w], "C1", lw=1, label="Table 1 damper driven by predicted current")
    ax[1].set(title=f"{r.name}: force tracking (NRMSE {mf['nrmse']:.3f})", xlabel="t [s]", ylabel="force [N]")
axes[0, 0].legend(loc="upper right")
axes[0, 1].legend(loc="upper right")
fig.tight_layout()
plt.show()

display(pd.DataFrame(rows).set_index("record").style.format("{:.4g}", subset=list(rows[0])[2:]))
splits = pd.DataFrame({s: {k: m.get(k) for k in ("rmse", "nrmse", "force_rmse", "force_nrmse")}
                       for s, m in card["metrics"].items()}).T
print(f"card metrics ({card.get('force_tracking_damper')} damper for force tracking):")
display(splits.style.format("{:.4g}"))

# %% [markdown]
# ## Architecture search
#
# The `search` block of the card, and the trials of the optuna study (the journal next to the model is copied
# to a temporary folder first, so the reports folder is only read).

# %%
search = card.get("search")
if not search:
    print("this network was not tuned (no 'search' block in card.json)")
else:
    summary = {k: search[k] for k in ("study", "n_trials", "n_complete", "n_pruned", "n_failed", "best_trial",
                                      "best_value") if k in search}
    display(pd.DataFrame({"value": {**summary, **{f"best: {k}": v for k, v in search["best_params"].items()}}}))
    journal = MODEL_DIR.parent / Path(search.get("storage", "journal:study.journal").split(":", 1)[-1]).name
    if str(search.get("storage", "")).startswith("journal:") and journal.exists():
        with warnings.catch_warnings():  # optuna imports tqdm.auto, which warns without ipywidgets
            warnings.simplefilter("ignore")
            import optuna
            from optuna.storages.journal import JournalFileBackend

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copy(journal, Path(tmp) / "study.journal")
            study = optuna.load_study(study_name=search["study"], storage=optuna.storages.JournalStorage(
                JournalFileBackend(str(Path(tmp) / "study.journal"))))
            trials = [t for t in study.trials if t.value is not None]
            metric = study.user_attrs.get("metric", "objective")
        num = np.array([t.number for t in trials])
        val = np.array([t.value for t in trials])
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(num, val, "o", label="trial")
        ax.step(num, np.minimum.accumulate(val), where="post", color="C3", label="best so far")
        ax.set(xlabel="trial", ylabel=str(metric),
               title=f"study {search['study']}: {len(trials)} finished trials")
        ax.legend()
        plt.show()
        display(pd.DataFrame([{"trial": t.number, "value": t.value, **t.params} for t in trials]).set_index("trial"))
    else:
        print(f"study storage {search.get('storage')!r} not readable from here; summary only")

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
# # 3. Reference controller: the F+NS network
#
# The reference network (`reference/model/`) maps the damper motion (`x`, `v` histories) to the gain-normalised
# ideal friction + negative-stiffness force `f_ref / g = (Ahat sgn(v) - x) / 2` [m]. Here it is run on
# harmonic motion (`sysid.models.reference.harmonic_motion`) at several amplitudes and frequencies around the
# frame's first mode `f1` and compared with the ideal law; then the frequency-response rows of its card
# (equivalent linear `H` against the ideal `H = -1/2 + 2i/pi`).

# %%

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from sysid.artefacts import load_network
from sysid.metrics import regression_metrics
from sysid.models.reference import H_FNS, fns_law, harmonic_motion
from sysid.report import find_reports

REPORTS = find_reports()
REF = REPORTS / "nn-mrc-rotary_mr" / "reference" / "model"  # loop-trained (python -m sysid.fit nn-mrc)
assert (REF / "card.json").exists(), f"{REF}: no reference network; run the pipeline first"
net, card = load_network(REF)
f1 = card["f1_hz"]
FS = 1000.0  # the network's sample rate: training_motion's default and the closed loop's 1 ms controller step
print("reports:", REPORTS)
print(f"f1 = {f1:.4f} Hz ({card.get('f1_source', '')}); target: {card.get('target', '')}")

# %% [markdown]
# ## Network vs ideal F+NS loops
#
# Three cycles of each harmonic motion; the loops show the last cycle (the first samples have no full lag
# history).

# %%
amplitudes = [2.5e-3, 6e-3, 10e-3]
ratios = [0.8, 1.0, 1.4]
fig, axes = plt.subplots(len(amplitudes), len(ratios), figsize=(13, 10), sharex="row", sharey="row")
rows = []
for ax_row, a in zip(axes, amplitudes, strict=True):
    motions = [harmonic_motion(a, r * f1, fs=FS, cycles=3.0) for r in ratios]
    for m in motions:  # the law the network learns and the loop realises: the energy amplitude at f1
        m["f"] = fns_law(m["x"], m["v"], 2 * np.pi * f1)
    preds = net.predict([{k: m[k] for k in ("x", "v")} for m in motions], mode="one-step")
    for ax, r, m, p in zip(ax_row, ratios, motions, preds, strict=True):
        last = slice(-int(round(FS / (r * f1))), None)
        err = regression_metrics(m["f"][last], p[last])
        rows.append({"amplitude [mm]": a * 1e3, "f / f1": r, "nrmse (last cycle)": err["nrmse"]})
        ax.plot(m["x"][last] * 1e3, m["f"][last] * 1e3, "k", lw=1.2, label="ideal F+NS")
        ax.plot(m["x"][last] * 1e3, p[last] * 1e3, "C0", lw=1.2, label="network")
        ax.set_title(f"A = {a * 1e3:g} mm, f = {r:g} f1: NRMSE {err['nrmse']:.3f}", fontsize=10)
        ax.grid(alpha=0.3)
for ax in axes[-1]:
    ax.set_xlabel("x [mm]")
for ax in axes[:, 0]:
    ax.set_ylabel("f / g [mm]")
axes[0, 0].legend()
fig.tight_layout()
plt.show()
display(pd.DataFrame(rows).pivot(index="amplitude [mm]", columns="f / f1", values="nrmse (last cycle)")
        .style.format("{:.3f}"))

# %% [markdown]
# ## Frequency response (card rows)

# %%
fr = pd.DataFrame(card["frequency_response"])
display(fr.style.format("{:.4g}"))
fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 3.8))
a1.plot(fr["ratio"], fr["abs_H"], "o-", label="network")
a1.plot(fr["ratio"], fr["abs_H_law"], "s:", color="k", label="law (energy amplitude at f1)")
a1.axhline(abs(H_FNS), color="k", ls="--", label=f"ideal |H| = {abs(H_FNS):.4f}")
a1.set(xlabel="f / f1", ylabel="|H|", title="equivalent linear gain")
a2.plot(fr["ratio"], fr["phase_deg"], "o-", label="network")
a2.plot(fr["ratio"], fr["phase_law_deg"], "s:", color="k", label="law")
a2.axhline(np.degrees(np.angle(H_FNS)), color="k", ls="--", label=f"ideal {np.degrees(np.angle(H_FNS)):.2f} deg")
a2.set(xlabel="f / f1", ylabel="phase [deg]", title="phase")
for ax in (a1, a2):
    ax.legend()
    ax.grid(alpha=0.3)
fig.tight_layout()
plt.show()
metrics = pd.DataFrame({k: {"nrmse": v["nrmse"], "rmse [m]": v["rmse"]} for k, v in card["metrics"].items()}).T
display(metrics.style.format("{:.4g}"))

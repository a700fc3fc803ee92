"""Tables and figures of the closed-loop evaluation (generated; never edit the outputs by hand)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sysid._io import write_json, write_text
from sysid.control.registry import labels
from sysid.evaluate.acceptance import REFERENCE_NETWORK, SUBJECTS, TUNED
from sysid.report import fmt, md_table, save_figure

#: result key -> figure label, from the registry
LABELS = labels()


def _mm(v):
    return None if v is None else 1e3 * v


def paper_table(res: dict) -> str:
    """The paper's Table with our numbers beside it (and the loop-tuned NN-MRC's, which the paper has not)."""
    H = res["harmonic"]
    paper = res["paper"]
    tuned = TUNED in H
    rows = []
    units = {"x1": "m", "x5": "m", "a1": "m/s^2", "a5": "m/s^2"}
    for k in ("x1", "x5", "a1", "a5"):
        row = [f"RMS({k}^max) [{units[k]}]"]
        for c in ("passive_viscous", "mr_viscous", "nn_mrc"):
            row += [paper[c][k], H[c][k]]
        rows.append(row + ([H[TUNED][k]] if tuned else []))
    head = (["measure", "passive viscous: paper", "ours", "viscous with MR: paper", "ours", "NN-MRC: paper", "ours"]
            + ([f"{LABELS[TUNED]}: ours"] if tuned else []))
    return md_table(head, rows, digits=3)


def all_table(res: dict) -> str:
    """Every controller: harmonic case, sweep peak, random RMS (mean over the records), damper statistics."""
    H, S, R = res["harmonic"], res["sweep"], res["random"]
    rows = []
    for c in H:
        h, s, r = H[c], S[c], R[c]
        d = h["damper"]
        rows.append([
            c, h["variant"], _mm(h["x1"]), _mm(h["x5"]), h["a1"], h["a5"], _mm(s["x5_peak"]), s["x5_peak_ratio"],
            _mm(r["x5_rms"]), _mm(r.get("x5_rms_std")), r["a5_rms"], d["force_max"], d.get("current_mean"),
            None if "frac_saturated" not in d else 100 * d["frac_saturated"],
            None if d.get("tracking_error_rel") is None else 100 * d["tracking_error_rel"],
            h["x5_spread"],
        ])
    head = ["controller", "variant", "x1 [mm]", "x5 [mm]", "a1 [m/s2]", "a5 [m/s2]", "sweep x5 peak [mm]",
            "at f/f1", "random x5 RMS [mm]", "(std)", "random a5 RMS [m/s2]", "harmonic peak force [N]", "i mean [A]",
            "i at max [%]", "tracking err [%]", "x5 spread"]
    return md_table(head, rows, digits=3)


def random_table(res: dict) -> str:
    """The random case per controller: mean and standard deviation over the records, and each record's x5."""
    R = res["random"]
    seeds = res["protocol"]["random"].get("seeds", [res["protocol"]["random"]["seed"]])
    rows = []
    for c, r in R.items():
        recs = r.get("records") or []
        rows.append([c, r["variant"], _mm(r["x5_rms"]), _mm(r.get("x5_rms_std")), r["a1_rms"], r["a5_rms"],
                     r["damper"]["force_max"], ", ".join(fmt(1e3 * e["x5_rms"], 3) for e in recs)])
    head = ["controller", "variant", "x5 RMS [mm]", "std [mm]", "a1 RMS [m/s2]", "a5 RMS [m/s2]",
            "peak force [N] (mean of records)", f"x5 RMS per record [mm] (seeds {', '.join(map(str, seeds))})"]
    return md_table(head, rows, digits=3)


def acceleration_table(res: dict) -> str:
    """a1 and a5 of every controller beside x5, with their ratio to the best passive viscous damper."""
    H, R = res["harmonic"], res["random"]
    pv = H["passive_viscous"]["variants"]
    va1, va5 = min(v["a1"] for v in pv.values()), min(v["a5"] for v in pv.values())
    ra1, ra5 = R["passive_viscous"]["a1_rms"], R["passive_viscous"]["a5_rms"]
    rows = [[c, H[c]["a1"], H[c]["a1"] / va1, H[c]["a5"], H[c]["a5"] / va5, R[c]["a1_rms"], R[c]["a1_rms"] / ra1,
             R[c]["a5_rms"], R[c]["a5_rms"] / ra5, H[c]["damper"]["force_max"], R[c]["damper"]["force_max"]]
            for c in H]
    paper = res["paper"]
    rows.append(["paper's NN-MRC (its frame)", paper["nn_mrc"]["a1"],
                 paper["nn_mrc"]["a1"] / paper["passive_viscous"]["a1"], paper["nn_mrc"]["a5"],
                 paper["nn_mrc"]["a5"] / paper["passive_viscous"]["a5"], None, None, None, None, None, None])
    head = ["controller", "harmonic a1 [m/s2]", "/ viscous", "harmonic a5 [m/s2]", "/ viscous", "random a1 RMS",
            "/ viscous", "random a5 RMS", "/ viscous", "harmonic peak force [N]", "random peak force [N]"]
    return md_table(head, rows, digits=3)


def _value(v, unit: str):
    if v is None:
        return None
    return 1e3 * v if unit == "m" else (100 * v if unit == "share" else v)


_UNIT = {"m": "mm", "m/s^2": "m/s^2", "share": "%", "-": "-"}


def variants_table(res: dict) -> str:
    """Every variant's harmonic x5 and sweep peak."""
    rows = []
    for group in ("harmonic",):
        for c, e in res[group].items():
            for vk, v in e["variants"].items():
                sp = res["sweep"][c]["variants"][vk]
                rows.append([c, vk, "yes" if vk == e["variant"] else "", _mm(v["x5"]), _mm(sp["x5_peak"]),
                             sp["x5_peak_ratio"], sp["max_spread"], v.get("force_max"), v.get("description", "")])
    for c, e in res["diagnostics"].items():
        if "harmonic" not in e:
            continue
        for vk, v in e["harmonic"]["variants"].items():
            sp = e["sweep"]["variants"][vk]
            rows.append([c, vk, "diag", _mm(v["x5"]), _mm(sp["x5_peak"]), sp["x5_peak_ratio"], sp["max_spread"],
                         v.get("force_max"), v.get("description", "")])
    head = ["controller", "variant", "headline", "harmonic x5 [mm]", "sweep x5 peak [mm]", "at f/f1",
            "max x5 spread", "harmonic peak force [N]", "description"]
    return md_table(head, rows, digits=3)


def acceptance_table(res: dict, block: str = "acceptance") -> str:
    """Pass/fail of the acceptance criteria of ``res[block]`` (``"acceptance"``: NN-MRC's; ``"acceptance_tuned"``:
    the loop-tuned networks'), with the passes over the network pairs when there are several."""
    acc = res[block]
    multi = any("pairs" in c for c in acc["criteria"])
    rows = []
    for k, c in enumerate(acc["criteria"], 1):
        u = c.get("unit", "m")
        e = c.get("exact_inverse")
        what = c.get("tests", "")
        if c.get("device_limit"):
            what += ": limit of the device and law"
        row = [k, c["name"], what, _value(c["value"], u), _value(c["threshold"], u), _UNIT.get(u, u), c["ratio"],
               _value(e["value"], u) if e else "-", "PASS" if c["pass"] else "FAIL"]
        if multi:
            p = c.get("pairs")
            row.append(f"{sum(x['pass'] for x in p)}/{len(p)}" if p else "-")
        rows.append(row)
    for c in acc.get("not_assessed", []):
        rows.append(["-", c["name"], "", None, None, "", None, "-", f"not assessed ({c['how']})"]
                    + (["-"] if multi else []))
    head = (["#", "criterion", "tests", "value", "threshold", "unit", "ratio", "exact inverse", "result"]
            + (["pairs passing"] if multi else []))
    return md_table(head, rows, digits=3)


def reported_table(res: dict, block: str = "acceptance") -> str:
    """Numbers reported beside the criteria of ``res[block]``, with the reason they carry none."""
    rows = []
    for r in res[block].get("reported", []):
        u = r.get("unit", "-")
        val = fmt(_value(r["value"], u), 3) + (f" +- {fmt(_value(r['std'], u), 2)}" if r.get("std") is not None
                                               else "")
        rows.append([r["name"], val, _UNIT.get(u, u), _value(r.get("reference"), u), r.get("ratio"),
                     r.get("paper_ratio"), r.get("note", "")])
    return md_table(["quantity", "value", "unit", "reference", "ratio", "paper's ratio", "why no criterion"], rows,
                    digits=3)


def pairs_table(res: dict, block: str = "pairs") -> str:
    """NN-MRC with every network pair, and the spread (``block="pairs_tuned"``: the loop-tuned NN-MRC with every
    loop-tuned pair)."""
    P = res[block]
    rows = [[r["pair"], r["variant"], _mm(r["x5"]), r["a1"], r["a5"], _mm(r["sweep_x5_peak"]),
             _mm(r["random_x5_rms"]), r.get("force_max"), r["inverse"][:60], r["reference"][:60]] for r in P["rows"]]
    sp = P["spread"]
    rows.append(["mean +- std", "", f"{fmt(1e3 * sp['x5']['mean'], 3)} +- {fmt(1e3 * sp['x5']['std'], 2)}",
                 f"{fmt(sp['a1']['mean'], 3)} +- {fmt(sp['a1']['std'], 2)}",
                 f"{fmt(sp['a5']['mean'], 3)} +- {fmt(sp['a5']['std'], 2)}",
                 f"{fmt(1e3 * sp['sweep_x5_peak']['mean'], 3)} +- {fmt(1e3 * sp['sweep_x5_peak']['std'], 2)}",
                 f"{fmt(1e3 * sp['random_x5_rms']['mean'], 3)} +- {fmt(1e3 * sp['random_x5_rms']['std'], 2)}", "", "",
                 ""])
    head = ["pair", "g", "harmonic x5 [mm]", "a1 [m/s2]", "a5 [m/s2]", "sweep x5 peak [mm]", "random x5 RMS [mm]",
            "harmonic peak force [N]", "inverse", "reference"]
    return md_table(head, rows, digits=3)


def robustness_table(res: dict) -> str:
    """Per scenario and controller: the median of x5 / nominal viscous, its 5-95% range and the share below 1."""
    rob = res["robustness"]
    ctls = list(next(iter(rob.values())))
    rows = []
    for scen, d in rob.items():
        row = [scen, d[ctls[0]]["n"]]
        for c in ctls:
            e = d[c]
            row.append(f"{e['p50']:.3f} [{e['p5']:.3f}, {e['p95']:.3f}] {100 * e['share_below_viscous']:.0f}%")
        rows.append(row)
    return md_table(["scenario", "n"] + ctls, rows, digits=3)


def stress_table(res: dict) -> str:
    """Controllers (and the uncontrolled frame) over the stress cases: J1 (peak drift) and J2 (peak acceleration)
    over the uncontrolled frame's, the peak damper force, and a mark where the damper left its card's envelope."""
    st = res["stress"]
    cases = st["cases"]
    head = ["controller"] + [f"{c['label']}: J1 / J2 / peak force [N]" for c in cases]
    unc = ["uncontrolled frame (no damper)"] + [f"peak drift {1e3 * u['drift_peak']:.3g} mm / peak acc "
                                                f"{u['acc_peak']:.3g} m/s2 / -" for u in st["uncontrolled"]]
    rows = [unc]
    for k, per in st["controllers"].items():
        row = [k]
        for e in per:
            mark = " (extrapolated)" if e.get("extrapolated") else ""
            row.append(f"{e['J']['drift_peak']:.3f} / {e['J']['acc_peak']:.3f} / {e['force_peak']:.3g}{mark}")
        rows.append(row)
    return md_table(head, rows, digits=3)


def stress_chatter_table(res: dict) -> str:
    """The command of every controller over the stress cases: peak, peak rate, mid-range crossings per second and
    the share of its power above the driver's bandwidth (worst case over the cases)."""
    st = res["stress"]
    rows = []
    for k, per in st["controllers"].items():
        rows.append([k, max(e["command_peak"] for e in per), max(e["command_rate"] for e in per),
                     max(e["switch_rate"] for e in per), max(e["command_hf"] for e in per),
                     max(e["stroke_peak"] for e in per) * 1e3, max(e["velocity_peak"] for e in per),
                     "; ".join(sorted({o for e in per for o in e.get("extrapolated", [])})) or "-"])
    unit = res["protocol"].get("command_unit", "A")
    return md_table(["controller", f"command peak [{unit}]", f"peak rate [{unit}/s]", "crossings [1/s]",
                     f"power above {st['protocol']['driver_hz']:g} Hz", "peak stroke [mm]",
                     "peak velocity [m/s]", "outside the card's envelope"], rows, digits=3)


def reference_table(res: dict) -> str:
    """docs/method.md section 6 sanity checks."""
    rows = []
    for k, v in res["reference_checks"].items():
        if not isinstance(v, dict):
            continue
        rows.append([k, _mm(v["x5"]), _mm(v["reference"]), 100 * v["rel_diff"], "ok" if v["pass"] else "OFF"])
    return md_table(["case", "x5 ours [mm]", "x5 docs/method.md [mm]", "difference [%]", "within 15%"], rows, digits=3)


def _no_caveat_line(res: dict, key: str = "nn_mrc") -> str:
    """What "no caveat" means for controller ``key``, with the numbers: each measure below its threshold, none of
    them zero."""
    from sysid.design.validation import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD

    dev = (res.get("diagnostics", {}).get(REFERENCE_NETWORK[key]) or {}).get("error_rel_rms")
    h_spread = res["harmonic"][key].get("x5_spread", 0.0)
    s_spread = res["sweep"][key].get("max_spread", 0.0)
    dev_txt = (f"the reference network's force differs from the ideal F+NS law by {100 * dev:.0f}% RMS on the "
               f"{SUBJECTS[key][1]} trajectory" if dev is not None else "no reference-network deviation measured")
    return (f"Caveats: none above their thresholds: {dev_txt} (a caveat above "
            f"{100 * CAVEAT_REFERENCE_DEVIATION:.0f}%); "
            f"the per-cycle x5 peaks spread by {100 * h_spread:.0f}% of J in the harmonic case and by up to "
            f"{100 * s_spread:.0f}% over the sweep (a caveat above {100 * CAVEAT_SPREAD:.0f}%).")


def _verdict_line(acc: dict) -> str:
    """The verdict of an acceptance block: the passes, what they test, the limits of the device and law."""
    n_ok, n_all = sum(c["pass"] for c in acc["criteria"]), len(acc["criteria"])
    verdict = (f"**{'All' if acc['all_pass'] else 'NOT all'} assessed criteria pass** ({n_ok} of {n_all})"
               + (f"; {len(acc['not_assessed'])} not assessed" if acc.get("not_assessed") else "") + ".")
    vd = acc.get("verdict")
    if vd:
        lim = vd["device_limits"]
        verdict += (f" What they test: the networks against the model-based controller they approximate (the exact "
                    f"model inverse tracking the same law), {vd['realisation']['pass']} of {vd['realisation']['of']}; "
                    f"the controller against what a user would install instead, where the device and law can meet "
                    f"the criterion, {vd['controller']['pass']} of {vd['controller']['of']}."
                    + (" **Limits of the device and law** (the exact model inverse misses them too, so no network "
                       "can meet them with this damper and law): "
                       + "; ".join(f"{d['name']} (exact inverse {fmt(_value(d['exact_inverse'], d['unit']), 3)} "
                                  f"{_UNIT.get(d['unit'], d['unit'])})" for d in lim)
                       + "." if lim else ""))
    return verdict


def _acceptance_parts(res: dict, block: str, key: str) -> list[str]:
    """The verdict, the criteria, the numbers reported beside them, the diagnosis and the caveats of the
    acceptance ``res[block]`` of controller ``key`` (lines of markdown, after the section title)."""
    acc = res[block]
    name = SUBJECTS[key][1]
    parts = [_verdict_line(acc), "", acceptance_table(res, block), "",
             f"Ratios: {name} over the reference of the criterion (for the robustness criteria: the 95th percentile "
             "of x5 over the nominal viscous damper's). Reported beside the criteria:", "", reported_table(res, block),
             ""]
    if acc["why"]:
        parts += [f"Why the {name} misses:", ""] + [f"- {w}" for w in acc["why"]] + [""]
    else:
        parts += ["Diagnosis (all criteria pass):", ""] + [f"- {w}" for w in acc["diagnosis"]] + [""]
    caveats = acc.get("caveats") or []
    parts += (["**Caveats** (the verdict above may not be trustworthy):", ""] + [f"- {w}" for w in caveats] + [""]
              if caveats else [_no_caveat_line(res, key), ""])
    return parts


def tables_body(res: dict) -> str:
    """Markdown of the paper-style, acceptance, random, acceleration, pair, robustness and all-controller tables
    (with the loop-tuned networks' acceptance and pairs apart, where they ran)."""
    parts = ["## The paper's table beside ours (harmonic case)", "",
              "RMS over the steady-state cycles of each cycle's peak (the paper's 'mm' in the x1 row is a typo "
              "for m). Paper numbers are for its own, unpublished frame.", "", paper_table(res), "",
              "## Acceptance (NN-MRC)", "", *_acceptance_parts(res, "acceptance", "nn_mrc")]
    if res.get("acceptance_tuned"):
        parts += [f"## Acceptance of the loop-tuned networks ({TUNED})", "",
                  f"The same criteria, against the same references, for {TUNED}: NN-MRC with the loop-tuned "
                  f"network pair{'s' if res.get('pairs_tuned', {}).get('n', 1) > 1 else ''}, at NN-MRC's g. "
                  "NN-MRC's acceptance above does not count them.", "",
                  *_acceptance_parts(res, "acceptance_tuned", TUNED)]
    rp = res["protocol"]["random"]
    parts += ["## Random excitation", "",
              f"{rp.get('n_records', 1)} Kanai-Tajimi records of {rp['duration_s']:g} s (seeds "
              f"{', '.join(map(str, rp.get('seeds', [rp['seed']])))}), RMS after {rp['transient_s']:g} s; mean over "
              f"the records and the sample standard deviation. Best passive damper: "
              f"{res['random_best_passive']['controller']} {res['random_best_passive']['variant']} "
              f"({fmt(1e3 * res['random_best_passive']['x5_rms'], 3)} mm).", "", random_table(res), "",
              "## Accelerations", "", acceleration_table(res), ""]
    if res.get("pairs", {}).get("n", 1) > 1:
        parts += ["## NN-MRC over the network pairs", "", pairs_table(res), ""]
    if res.get("pairs_tuned") and max(res["pairs_tuned"]["n"], res.get("pairs", {}).get("n", 1)) > 1:
        parts += ["## NN-MRC with the loop-tuned networks, over the tuned pairs", "", pairs_table(res, "pairs_tuned"),
                  ""]
    if res.get("robustness"):
        parts += ["## Robustness (harmonic case)", "",
                  "Median of x5 / nominal best passive viscous x5, [5th, 95th percentile], and the share of samples "
                  "below 1 (better than the nominal viscous damper); the scenarios are defined under Setup.", "",
                  robustness_table(res), ""]
    if res.get("stress"):
        env = res["stress"].get("envelope")
        parts += ["## Across intensities and earthquake-like records (benchmark measures)", "",
                  "J1: peak inter-storey drift over all storeys, J2: peak absolute floor acceleration over all floors, "
                  "each over the uncontrolled frame's under the same records (the form of the ASCE structural "
                  "control benchmarks; below 1 is better). Random: Kanai-Tajimi records at each RMS level; "
                  "earthquake-like: filtered noise under a time envelope at each peak ground acceleration; "
                  "own records: `--ground-motion`. Per case the mean over its records. RMS measures (J4-J6), base "
                  "shear and the per-case damper statistics are in `results.json` (`stress`). Every J of a column "
                  "shares the uncontrolled frame's response as its denominator: on short stationary records a "
                  "frame whose first mode has little damping of its own responds with much scatter from record to "
                  "record (its RMS over 120 s of the reference frame, 0.5% damped, lay at 0.67-1.14 of its "
                  "stationary value on four records, `docs/experiments/bare_frame_scatter.py`), so compare "
                  "controllers within a column; the earthquake-like "
                  "records start from rest by nature.", "",
                  stress_table(res), "",
                  ("The damper's envelope in its card's training data: stroke "
                   f"{fmt(1e3 * env['stroke_m'], 3) if env.get('stroke_m') else '-'} mm, velocity "
                   f"{fmt(env['velocity_m_s'], 3) if env.get('velocity_m_s') else '-'} m/s, force "
                   f"{fmt(env['force_n'], 4) if env.get('force_n') else '-'} N; a result marked extrapolated drove "
                   "the damper beyond it (more than 1%), where the model is not known to hold."
                   if env else "The plant has no identification card (the paper's Table 1 damper): no envelope "
                               "to check."), "",
                  "The command over the stress cases (worst case), the chatter a coil driver must follow:", "",
                  stress_chatter_table(res), ""]
    ud = res.get("unidentified_dynamics")
    if ud:
        rows = [[k, *[1e3 * v for v in x], 100 * ud["spread"][k]] for k, x in ud["harmonic_x5"].items()]
        parts += ["## What the damper's card could not identify: the current filter", "",
                  f"The card holds the current filter at none ({ud['note'].rstrip('.')}). The controllers keep the "
                  "card's model; the damper in the loop gets each filter rate below. The spread says how much the "
                  "numbers above rest on an instant coil.", "",
                  md_table(["controller", *[f"harmonic x5 [mm], eta = {e:g} 1/s" for e in ud["values_1_s"]],
                            "spread [%]"], rows, digits=3), ""]
    parts += ["## All controllers", "", all_table(res), ""]
    return "\n".join(parts)


def write_tables(res: dict, out: Path) -> str:
    """Write ``table.md``; returns its text."""
    parts = ["# Closed-loop evaluation: tables", ""]
    text = "\n".join(parts) + "\n" + tables_body(res)
    write_text(out / "table.md", text)
    return text


# ---------------------------------------------------------------------- figures
def _last_cycles(r, n_cycles: float):
    R = r.response
    T = r.scenario.period
    t_end = R.time[-1]
    return R.time >= t_end - n_cycles * T


def _headline_run(responses: dict, ctl: str):
    """The harmonic-case run of ``ctl``'s headline variant, or None where it was not run."""
    return responses["harmonic"].get(f"{ctl}/{responses['headline'].get(ctl)}")


def _headline_cycles(responses: dict, ctl: str, n_cycles: float):
    """``(response, mask of its last n_cycles)`` of ``ctl``'s headline harmonic run, or None."""
    r = _headline_run(responses, ctl)
    return None if r is None else (r.response, _last_cycles(r, n_cycles))


def fig_time_history(responses: dict, ctl: str, out: Path) -> str | None:
    r = _headline_run(responses, ctl)
    if r is None:
        return None
    import matplotlib.pyplot as plt

    R = r.response
    ref = _headline_run(responses, "passive_viscous")
    P = None if ref is None else ref.response
    last = _last_cycles(r, 4)
    fig, ax = plt.subplots(2, 2, figsize=(12, 5.5), sharey="row", gridspec_kw={"width_ratios": [2, 1]})
    for row, (j, nm) in enumerate(((0, "damper (floor 1) x1"), (-1, "top floor x5"))):
        for col, sel in enumerate((slice(None), last)):
            a = ax[row, col]
            if P is not None:
                a.plot(P.time[sel], 1e3 * P.x[sel, j], color="0.6", lw=0.9, ls="--", label="passive viscous")
            a.plot(R.time[sel], 1e3 * R.x[sel, j], lw=0.9, label=LABELS.get(ctl, ctl))
            a.grid(alpha=0.3)
            if col == 0:
                a.set_ylabel(f"{nm} [mm]")
                a.axvline(r.scenario.window[0], color="k", ls=":", lw=0.8)
        ax[row, 1].legend(loc="upper right", fontsize=7)
    ax[1, 0].set_xlabel("time [s] (dotted: start of the measured cycles)")
    ax[1, 1].set_xlabel("time [s], last four cycles")
    fig.suptitle(f"Time history, harmonic case: {LABELS.get(ctl, ctl)}")
    return save_figure(fig, out / f"time_history_{ctl}.png")


def _headline_figure(responses: dict, ctl: str, out: Path, n_cycles: float, draw, name: str) -> str | None:
    """``draw(response, last-cycles mask, label)`` on ``ctl``'s headline harmonic run, saved as
    ``<name>_<ctl>.png``; None where that run is missing."""
    run = _headline_cycles(responses, ctl, n_cycles)
    if run is None:
        return None
    return save_figure(draw(*run, LABELS.get(ctl, ctl)), out / f"{name}_{ctl}.png")


def _draw_loops(R, s, label: str):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for a, xv, xl in ((ax[0], 1e3 * R.damper_x[s], "damper displacement [mm]"),
                      (ax[1], 1e3 * R.damper_v[s], "damper velocity [mm/s]")):
        a.plot(xv, R.force_des[s], lw=0.9, ls="--", label="desired")
        a.plot(xv, R.force[s], lw=1.0, label="realised")
        a.set_xlabel(xl)
        a.set_ylabel("damper force [N]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    ax[1].set_ylabel("")  # one force axis, on the left panel
    fig.suptitle(f"Force loops, last two cycles: {label}")
    fig.tight_layout()
    return fig


def _draw_current(R, s, label: str):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(R.time[s], R.current[s], lw=0.8, label="commanded i")
    ax.plot(R.time[s], R.u[s], lw=1.0, label="effective u (filtered)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("current [A]")
    ax.set_title(f"Current, last three cycles: {label}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_loops(responses: dict, ctl: str, out: Path) -> str | None:
    """Desired and realised damper force over the last two cycles of ``ctl``'s headline harmonic run."""
    return _headline_figure(responses, ctl, out, 2, _draw_loops, "loops")


def fig_current(responses: dict, ctl: str, out: Path) -> str | None:
    """Commanded and effective current over the last three cycles of ``ctl``'s headline harmonic run."""
    return _headline_figure(responses, ctl, out, 3, _draw_current, "current")


def fig_frequency_response(res: dict, responses: dict, out: Path) -> str:
    import matplotlib.pyplot as plt

    ratios = responses["ratios"]
    hl = responses["headline"]
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    for c in res["harmonic"]:
        cur = responses["curves"][f"{c}/{hl[c]}"]
        ax[0].plot(ratios, 1e3 * cur["x5"], marker="o", ms=3, lw=1.1, label=f"{LABELS.get(c, c)} ({hl[c]})")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("excitation frequency / f1")
    ax[0].set_ylabel("x5: RMS of per-cycle peaks [mm]")
    ax[0].set_title("Frequency response, constant base-acceleration amplitude")
    ax[0].grid(alpha=0.3, which="both")
    ax[0].legend(fontsize=7)
    grid = responses["passive_on_grid"]
    unit = responses.get("command_unit", "A")
    cur = [float(k[: -len(unit)]) for k in grid]
    ax[1].plot(cur, [1e3 * v for v in grid.values()], marker="o")
    ax[1].set_xlabel(f"passive-on command [{unit}]")
    ax[1].set_ylabel("sweep peak x5 [mm]")
    ax[1].set_title("Passive-on tuning")
    ax[1].grid(alpha=0.3)
    return save_figure(fig, out / "frequency_response.png")


def fig_robustness(res: dict, responses: dict, out: Path) -> str | None:
    """One box/strip plot per scenario: x5 / nominal viscous of each controller's samples."""
    samples = responses.get("robustness")
    if not samples:
        return None
    import matplotlib.pyplot as plt

    scen = list(samples)
    ctls = list(samples[scen[0]])
    fig, axs = plt.subplots(2, (len(scen) + 1) // 2, figsize=(15, 7), sharey=True, sharex=True)
    rng = np.random.default_rng(0)  # jitter of the strip plot only
    for ax, s in zip(axs.ravel(), scen, strict=False):
        data = [np.asarray(samples[s][c]["ratio"], dtype=float) for c in ctls]
        ax.boxplot(data, whis=(5, 95), showfliers=False, widths=0.6)
        for j, d in enumerate(data, 1):
            ax.plot(j + rng.uniform(-0.18, 0.18, d.size), d, ".", ms=2.5, alpha=0.5)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.axhline(0.85, color="0.5", lw=0.8, ls=":")
        ax.set_title(s, fontsize=9)
        ax.set_xticks(range(1, len(ctls) + 1), [c.replace("_", " ") for c in ctls], rotation=60, fontsize=7)
        ax.grid(alpha=0.3, axis="y")
        ax.label_outer()  # tick labels on the bottom row only
    for ax in axs.ravel()[len(scen):]:
        ax.axis("off")
    for ax in axs[:, 0]:
        ax.set_ylabel("x5 / nominal viscous x5")
    fig.suptitle("Robustness, harmonic case (box: 5-95% and quartiles; dashed: the nominal viscous damper; dotted: "
                 "0.85)")
    return save_figure(fig, out / "robustness.png")


def fig_stress(res: dict, out: Path) -> str | None:
    """J1 and J2 of every controller over the stress cases (the uncontrolled frame is 1)."""
    st = res.get("stress")
    if not st or not st["cases"]:
        return None
    import matplotlib.pyplot as plt

    labels = [c["label"].replace(" m/s^2", "").replace("earthquake-like ", "EQ ").replace(" RMS", "")
              for c in st["cases"]]
    fig, axs = plt.subplots(1, 2, figsize=(13, 4.5), sharex=True)
    xs = np.arange(len(labels))
    for k, per in st["controllers"].items():
        style = {"nn_mrc": "o-", TUNED: "s-"}.get(k, ".--")
        for ax, key in zip(axs, ("drift_peak", "acc_peak"), strict=True):
            ax.plot(xs, [e["J"][key] for e in per], style, lw=2.2 if k in ("nn_mrc", TUNED) else 1, label=k)
    for ax, t in zip(axs, ("J1: peak drift / uncontrolled", "J2: peak acceleration / uncontrolled"), strict=True):
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_title(t)
        ax.set_xticks(xs, labels, rotation=30, ha="right", fontsize=8)
        ax.grid(alpha=0.3)
    axs[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save_figure(fig, out / "stress.png")


def write_robustness_samples(responses: dict, out: Path) -> str | None:
    """``robustness_samples.csv``: one row per sample (scenario, controller, label, x5 [m], ratio)."""
    samples = responses.get("robustness")
    if not samples:
        return None
    lines = ["scenario,controller,sample,x5_m,ratio_to_viscous"]
    for s, d in samples.items():
        for c, e in d.items():
            for lab, x, r in zip(e["labels"], e["x5"], e["ratio"], strict=True):
                lines.append(f"{s},{c},\"{lab}\",{x:.6g},{r:.6g}")
    write_text(out / "robustness_samples.csv", "\n".join(lines) + "\n")
    return "robustness_samples.csv"


def write_report(res: dict, responses: dict, out: str | Path) -> dict[str, Any]:
    """Write ``results.json``, ``table.md``, ``README.md`` and the figures into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[str] = []
    for ctl in ("nn_mrc", TUNED, "mr_viscous"):
        for fn in (fig_time_history, fig_loops, fig_current):
            f = fn(responses, ctl, out)
            if f:
                figs.append(f)
    for ctl in ("exact_inverse_fns", "ideal_fns"):
        f = fig_loops(responses, ctl, out)
        if f:
            figs.append(f)
    figs.append(fig_frequency_response(res, responses, out))
    for f in (fig_robustness(res, responses, out), fig_stress(res, out)):
        if f:
            figs.append(f)
    write_robustness_samples(responses, out)
    res = dict(res)
    res["figures"] = figs
    write_json(out / "results.json", res)
    write_tables(res, out)
    write_text(out / "README.md", _readme(res, figs))
    return res


def _frame_line(fr: dict, info: dict) -> str:
    """One sentence on the frame and how it was chosen."""
    m, k = fr["masses_kg"], fr["stiffnesses_N_m"]
    same = len(set(m)) == 1 and len(set(k)) == 1
    size = (f"{len(m)} storeys, {m[0]:g} kg floors, {k[0]:g} N/m storeys" if same else
            f"{len(m)} storeys, masses {', '.join(f'{v:g}' for v in m)} kg, stiffnesses "
            f"{', '.join(f'{v:g}' for v in k)} N/m")
    storey = fr["damper_storey"]
    where = "ground and floor 1" if storey == 1 else f"floors {storey - 1} and {storey}"
    how = {"reference": "the reference case (docs/method.md section 5)",
           "scaled": (f"the reference frame with masses and stiffnesses x {info.get('scale', float('nan')):.4g} (same "
                      f"frequencies and damping ratios), sized for the damper: at the reference case's stroke the "
                      f"optimal viscous force is {100 * info.get('force_fraction', float('nan')):.0f}% of the damper's "
                      f"full-command force, as it is of Table 1's on the reference frame; the base excitation stays "
                      f"the paper's"),
           "file": f"read from {info.get('path')}"}.get(info.get("kind"), "given")
    return (f"{size}, {100 * fr['damping_ratio']:g}% {fr.get('damping', 'stiffness')}-proportional damping; damper "
            f"between {where}; {how}.")


def _plant_line(p: dict) -> str:
    """One sentence on the plant."""
    pl = p.get("plant")
    if not pl:
        return "the paper's Table 1 classic Bouc-Wen model, 0-2 A, current filter eta = 100 1/s."
    sha = f" (parameters.json sha256 {pl['card_sha256'][:12]})" if pl.get("card_sha256") else ""
    return f"{pl['description']}{sha}; every command level comes from this range."


def _validation_lines(p: dict) -> list[str]:
    v = p.get("validation")
    if not v:
        return []
    ch = "; ".join(f"{k}: {e['chosen']} (geometric mean x5 "
                   + ", ".join(f"{vk} {1e3 * ve['geomean_x5']:.3f} mm" for vk, ve in e["variants"].items()) + ")"
                   for k, e in v["chosen"].items())
    return [f"- Validation excitations (NN-MRC's gain g is chosen on them, never on an acceptance case): harmonics at "
            f"{', '.join(f'{r:g}' for r in v['harmonic_ratios'])} f1 ({v['accel_amplitude_m_s2']:.3f} m/s^2; at least "
            f"{100 * v['min_distance_to_acceptance']:.1f}% in frequency from the harmonic case and every sweep point "
            f"of both protocols) and random records of {v['random_duration_s']:g} s with seeds "
            f"{', '.join(map(str, v['random_seeds']))} (the searches' validation); {ch}."]


def _robustness_lines(p: dict) -> list[str]:
    r = p.get("robustness")
    if not r:
        return []
    cv = r["covariance"]
    sc = r["scenarios"]
    cfg = r["config"]
    return [f"- Robustness (harmonic case; networks, gains and the controllers' damper model fixed at the nominal "
            f"ones, the exact inverse solving that model with the plant's own hysteretic state; seed {cfg['seed']}; "
            f"{r['n_scenarios']} runs in {r['seconds']:.1f} s, every sample in robustness_samples.csv):",
            f"  - covariance of the `mismatch` and `realistic` plants: {cv['description']} "
            f"({r['mismatch_draws_clipped']} of {cfg['n_plants']} mismatch draws clipped to the card's bounds);",
            *(f"  - `{k}`: {v};" for k, v in sc.items()),
            "  - sensor noise is white at the controller rate on x, v and the measured force (and on every state the "
            "full-state laws read, clipped-optimal's and Lyapunov control's, and on every floor accelerometer of the "
            "Kalman-filter clipped-optimal), a fraction of each channel's RMS in the controller's own nominal run."]


def _readme(res: dict, figs: list[str]) -> str:
    m = res["meta"]
    p = res["protocol"]
    cal = res["calibration"]
    t = m["timings_s"]
    cmd = m.get("command")
    lines = [
        "# Closed-loop evaluation of the semi-active controllers",
        "",
        (f"Generated by `{cmd}`; do not edit by hand (rerun the command: the seeds below are in it)." if cmd else
         "Generated by `sysid.evaluate.evaluate` (Python); do not edit by hand."),
        "",
    ]
    lines += [
        "## Setup",
        "",
        f"- Frame: {_frame_line(cal['frame'], p.get('frame', {}))} f1 = {fmt(cal['f0_hz'])} Hz, "
        f"f_inf = {fmt(cal['f_inf_hz'])} Hz.",
        f"- Calibration: c = {fmt(cal['c_opt_formula'])} (formula) / {fmt(cal['c_opt_exact'])} (exact) N s/m; "
        f"g = {fmt(cal['g_opt_formula'])} (formula) / {fmt(cal['g_opt_exact'])} (exact) N/m.",
        f"- Damper (plant): {_plant_line(p)}",
        f"- Controller: {1e3 * p['controller_dt_s']:g} ms sampling ({1 / p['controller_dt_s']:g} Hz, the networks' "
        f"rate), zero-order hold; frame and damper integrated by RK4 with at least "
        f"{p['rk4_substeps']} substeps per sample (more where the damper is stiff).",
        f"- Harmonic case: base displacement {1e3 * p['harmonic']['base_displacement_m']:.2f} mm at "
        f"{p['harmonic']['omega_rad_s']:g} rad/s ({p['harmonic']['frequency_ratio']:.3f} f1, "
        f"{p['harmonic']['accel_amplitude_m_s2']:.3f} m/s^2); {p['harmonic']['n_transient']} transient cycles "
        f"({p['harmonic']['n_transient_mr_const']} for the constant-current MR cases"
        + ("; the uncontrolled frame, whose first mode has only the frame's own damping, starts on its periodic "
           "orbit, from its transfer function" if p["harmonic"].get("bare_frame_start") else "") + "), then "
        f"{p['harmonic']['n_measure']} measured cycles: J = sqrt(mean_k p_k^2), p_k the cycle peak.",
        f"- Sweep: {len(p['sweep']['ratios'])} frequencies over {p['sweep']['ratios'][0]:.2f}-"
        f"{p['sweep']['ratios'][-1]:.2f} f1 at the constant base-acceleration amplitude "
        f"{p['sweep']['accel_amplitude_m_s2']:.3f} m/s^2; the figure of merit is the peak of x5 over frequency.",
        f"- Random: {p['random']['model']}, omega_g = {p['random']['omega_g_rad_s']} rad/s, zeta_g = "
        f"{p['random']['zeta_g']}, RMS {p['random']['rms_m_s2']} m/s^2, {p['random'].get('n_records', 1)} records of "
        f"{p['random']['duration_s']:g} s, seeds {', '.join(map(str, p['random'].get('seeds', [p['random']['seed']])))}"
        f" (--seed {p['random']['seed']}); RMS after {p['random']['transient_s']:g} s, mean over the records.",
        *_validation_lines(p),
        *_robustness_lines(p),
        f"- F+NS amplitude estimate: `{p['amplitude_estimate']}` (sqrt(x^2 + (xdot/omega1)^2)).",
        f"- Networks: {m['inverse']}; {m['reference']}.",
        *([f"- Loop-tuned networks ({TUNED}): {m['tuned_inverse']}; {m['tuned_reference']}."]
          if "tuned_inverse" in m else []),
        "- Variant selection: " + "; ".join(f"{k}: {v}" for k, v in p["selection"].items()) + ".",
        f"- Run time: harmonic {t['harmonic_s']:.1f} s, sweep {t['sweep_s']:.1f} s, validation "
        f"{t.get('validation_s', 0):.1f} s, random {t['random_s']:.1f} s"
        + (f", robustness {t['robustness_s']:.1f} s" if "robustness_s" in t else "")
        + (f", total {t['total_s']:.1f} s" if "total_s" in t else "") + ".",
        "",
        tables_body(res),
        "",
        "## Every variant",
        "",
        variants_table(res),
        "",
        "## Sanity checks against docs/method.md section 6",
        "",
        *([reference_table(res), ""] if len(res["reference_checks"]) > 1 else []),
        res["reference_checks"]["note"] + ".",
        "",
        "## Figures",
        "",
    ]
    for f in figs:
        lines += [f"![{f}]({f})", ""]
    ref = res["diagnostics"].get("reference_network", {})
    lines += [
        "## Notes",
        "",
        "- Sign convention: the damper force is positive with the damper's extension rate (f xdot > 0 "
        "dissipates) and acts on floor 1 as -f.",
        "- The ideal F+NS law sticks at each reversal (the set-valued friction force); sampled at 1 kHz the "
        "sticking shows as chatter of sgn(xdot), which inflates a1 of `ideal_fns`. With the last-peak amplitude "
        "estimate the chatter also corrupts the estimate and the ideal response becomes irregular, which is why "
        "the protocol uses the energy estimate.",
        "- The paper's \"24 N force limit at zero current\" is not reproducible with Table 1 (0 A gives 5-9 N); "
        "see docs/method.md section 1.",
    ]
    if ref:
        lines.append(f"- Reference network vs the ideal F+NS law on the NN-MRC trajectory: "
                     f"{100 * ref['error_rel_rms']:.0f}% RMS difference.")
    if res.get("robustness"):
        lines.append("- Robustness: the `mismatch` spread is only as wide as the plant card's standard errors (listed "
                     "under Setup); a fit to records of a damper the model describes exactly, as the synthetic Table 1 "
                     "campaign, has errors of hundredths to tenths of a percent (the near-zero loop shape q aside), "
                     "so `drift` (a stated +-20% on the yield force "
                     "and the viscous terms, eta halved to doubled) is the scenario that stands for a real damper "
                     "differing from its model. Delay, noise and driver act on the controller alone; the ideal "
                     "passive viscous damper has no sensor, command or MR damper and is not affected.")
    return "\n".join(lines) + "\n"

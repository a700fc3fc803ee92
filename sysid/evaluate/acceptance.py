"""The acceptance of NN-MRC (docs/method.md section 7): criteria, the numbers reported beside them, the diagnosis.

Criteria (each passes for every network pair when several are evaluated):

1. harmonic case, x5: NN-MRC at or below 0.85 x the best passive viscous damper;
2. sweep, peak of x5: at or below 0.95 x the best passive viscous peak;
3. sweep, peak of x5: below the best passive-on peak;
4. harmonic case, x5: not more than 10% above the MR damper driven by the exact model inverse, and the same for
   4b the sweep peak of x5 and 4c the random x5 RMS;
5. random case, x5 RMS (mean over the records): not above the best passive damper's (any viscous calibration,
   any constant current, the off level);
6. harmonic case, a5: not above the best passive viscous damper's (the paper reports NN-MRC 13% below);
7. robustness, ``mismatch``: x5 at or below 0.85 x the nominal viscous damper in at least 95% of the plants;
8. robustness, ``realistic``: x5 below the nominal viscous damper in at least 95% of the samples.

7 and 8 need the robustness study (``--robustness``); without it they are listed as not assessed.

Each criterion says what it tests (``tests``): 4, 4b and 4c the *realisation* (the networks against the
model-based controller they approximate, per pair), the others the *controller* against what a user would
install instead. A controller criterion that the exact model inverse misses too (``device_limit``, with its value
under ``exact_inverse``) is a limit of the device and the law, not of the networks: ``verdict`` counts the
realisation criteria, the controller criteria the device and law can meet, and lists the device limits apart.
``all_pass`` stays strict: every criterion. Reported
without a criterion, with the reason: a1 (harmonic and random; :data:`ACCELERATION_NOTE`), random a5, the
constant current best on the harmonic case, NN-MRC over the exact inverse per random record (mean and spread),
and the spread over the network pairs.

The same criteria judge the loop-tuned NN-MRC (result key :data:`TUNED`, ``acceptance(res, controller=TUNED)``,
``results["acceptance_tuned"]``), each for every loop-tuned pair (``results["pairs_tuned"]``), against the same
references; the diagnosis lines that read the diagnostics of the networks evaluated (the error split through
``fns_nn_inverse``, ``reference_exact_inverse``, ``nn_mrc_other_history``) are NN-MRC's only, the tuned
networks' are set against NN-MRC's instead. NN-MRC's own acceptance never reads the tuned controller.
"""

from __future__ import annotations

from typing import Any

from sysid._errors import SysidError
from sysid.design.validation import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD

__all__ = ["ACCELERATION_NOTE", "PAPER_TABLE", "REALISATION", "REFERENCE_NETWORK", "SUBJECTS", "TUNED", "acceptance"]

#: result key of NN-MRC with the loop-tuned networks (its registry entry, :mod:`sysid.control.registry`)
TUNED = "nn_mrc_tuned"

#: the controllers the acceptance judges: result key -> (its per-pair block of the results, its name in the lines)
SUBJECTS = {"nn_mrc": ("pairs", "NN-MRC"), TUNED: ("pairs_tuned", "NN-MRC (loop-tuned)")}

#: result key -> the ``diagnostics`` key of its reference network's deviation from the F+NS law
REFERENCE_NETWORK = {"nn_mrc": "reference_network", TUNED: "reference_network_tuned"}

#: the criteria that test the networks against the model-based controller they approximate (the MR damper driven
#: by the exact Bouc-Wen inverse tracking the same F+NS law); the others test the controller against what a user
#: would install instead
REALISATION = ("vs_exact_inverse", "sweep_vs_exact_inverse", "random_vs_exact_inverse")

#: the paper's Table (its "mm" in the x1 row is a typo for m)
PAPER_TABLE = {
    "passive_viscous": {"x1": 0.0091, "x5": 0.036, "a1": 0.64, "a5": 2.02},
    "mr_viscous": {"x1": 0.0066, "x5": 0.030, "a1": 0.81, "a5": 1.81},
    "nn_mrc": {"x1": 0.0044, "x5": 0.024, "a1": 0.80, "a5": 1.76},
}

#: why a1 is reported without a criterion and a5 has one (docs/method.md section 7)
ACCELERATION_NOTE = (
    "a1 is reported only: floor 1 carries the damper, whose force a semi-active realisation switches at every "
    "velocity reversal (the friction part of F+NS, on/off currents); the F+NS design (docs/method.md sections 3-4) "
    "targets the damping of the displacement and does not constrain these force steps, and the paper itself "
    "reports NN-MRC's a1 25% above the passive viscous damper's. a5, the top-floor acceleration occupants feel, "
    "has a criterion: the paper reports NN-MRC 13% below the passive viscous damper there.")


def _crit(cid: str, name: str, value: float, threshold: float, passes: bool, ratio: float, unit: str,
          pairs: list | None = None, **extra: Any) -> dict:
    c = {"id": cid, "name": name, "value": value, "threshold": threshold, "ratio": ratio, "unit": unit,
         "pass": bool(passes)}
    if pairs is not None:
        c["pairs"] = pairs
    c.update(extra)
    return c


_REF_KEYS = ("H", "S", "R", "dg", "visc", "visc_s", "visc_a5", "visc_a1", "on_s", "ex", "bp", "best_r", "n_rec")


def _references(res: dict, key: str = "nn_mrc") -> dict:
    """The results the criteria read and the references they are judged against (best passive dampers, the
    exact inverse, the number of random records)."""
    H, S, R = res["harmonic"], res["sweep"], res["random"]
    dg = res["diagnostics"]
    visc = min(v["x5"] for v in H["passive_viscous"]["variants"].values())
    visc_s = min(v["x5_peak"] for v in S["passive_viscous"]["variants"].values())
    visc_a5 = min(v["a5"] for v in H["passive_viscous"]["variants"].values())
    visc_a1 = min(v["a1"] for v in H["passive_viscous"]["variants"].values())
    on_s = S["passive_on"]["x5_peak"]
    ex = H["exact_inverse_fns"]["x5"]
    bp = res.get("random_best_passive") or {"controller": "passive_viscous", "variant": R["passive_viscous"]["variant"],
                                            "x5_rms": R["passive_viscous"]["x5_rms"]}
    best_r = bp["x5_rms"]
    n_rec = R[key].get("n_records", 1)
    return dict(zip(_REF_KEYS, (H, S, R, dg, visc, visc_s, visc_a5, visc_a1, on_s, ex, bp, best_r, n_rec),
                    strict=True))


def _main_criteria(res: dict, ref: dict, key: str = "nn_mrc") -> list[dict]:
    """Criteria 1-6 (with 4b, 4c) of controller ``key`` for every network pair, each with what it tests and, for
    a controller criterion, the exact inverse on the same check."""
    H, S, R, dg, visc, visc_s, visc_a5, visc_a1, on_s, ex, bp, best_r, n_rec = (ref[k] for k in _REF_KEYS)
    # pair 1 from the headline entries (so the criteria follow them), further pairs from their rows
    rows = [{"x5": H[key]["x5"], "a5": H[key]["a5"], "sweep_x5_peak": S[key]["x5_peak"],
             "random_x5_rms": R[key]["x5_rms"]}]
    # the model-based controller the networks approximate, on the same checks: where it fails a controller
    # criterion too, the shortfall is the device's and the law's, not the networks'
    exact = {"x5": ex, "a5": H["exact_inverse_fns"]["a5"], "sweep_x5_peak": S["exact_inverse_fns"]["x5_peak"],
             "random_x5_rms": R["exact_inverse_fns"]["x5_rms"]}
    ex_s, ex_r = exact["sweep_x5_peak"], exact["random_x5_rms"]
    rows += [r for r in (res.get(SUBJECTS[key][0]) or {}).get("rows", [])[1:]]
    checks = [
        ("harmonic_x5", f"harmonic x5: {key} <= 0.85 x best passive viscous", "x5", 0.85 * visc, visc,
         lambda v: v <= 0.85 * visc, "m"),
        ("sweep_vs_viscous", f"sweep peak x5: {key} <= 0.95 x best passive viscous peak", "sweep_x5_peak",
         0.95 * visc_s, visc_s, lambda v: v <= 0.95 * visc_s, "m"),
        ("sweep_vs_passive_on", f"sweep peak x5: {key} < best passive-on peak", "sweep_x5_peak", on_s, on_s,
         lambda v: v < on_s, "m"),
        ("vs_exact_inverse", f"harmonic x5: {key} within 10% of exact_inverse_fns (not more than 10% above)", "x5",
         1.10 * ex, ex, lambda v: v <= 1.10 * ex, "m"),
        ("sweep_vs_exact_inverse", f"sweep peak x5: {key} within 10% of exact_inverse_fns", "sweep_x5_peak",
         1.10 * ex_s, ex_s, lambda v: v <= 1.10 * ex_s, "m"),
        ("random_vs_exact_inverse", f"random x5 RMS, mean of {n_rec} records: {key} within 10% of "
                                    "exact_inverse_fns", "random_x5_rms", 1.10 * ex_r, ex_r,
         lambda v: v <= 1.10 * ex_r, "m"),
        ("random_x5", f"random x5 RMS, mean of {n_rec} records: {key} <= best passive damper "
                      f"({bp['controller']} {bp['variant']})", "random_x5_rms", best_r, best_r,
         lambda v: v <= best_r, "m"),
        ("harmonic_a5", f"harmonic a5: {key} <= best passive viscous a5", "a5", visc_a5, visc_a5,
         lambda v: v <= visc_a5, "m/s^2"),
    ]
    crit = []
    for cid, name, key, thr, base, ok, unit in checks:
        vals = [r[key] for r in rows]
        passes = [bool(ok(v)) for v in vals]
        extra: dict[str, Any] = {"tests": "realisation" if cid in REALISATION else "controller"}
        if cid not in REALISATION:
            e_ok = bool(ok(exact[key]))
            extra.update(exact_inverse={"value": exact[key], "pass": e_ok}, device_limit=not e_ok)
        crit.append(_crit(cid, name, vals[0], thr, all(passes), vals[0] / base, unit,
                          [{"pair": k + 1, "value": v, "pass": p} for k, (v, p) in enumerate(zip(vals, passes,
                                                                                                  strict=True))]
                          if len(rows) > 1 else None, **extra))
    return crit


def _robust_criteria(res: dict, key: str = "nn_mrc") -> tuple[list[dict], list[dict]]:
    """Criteria 7 and 8 of controller ``key`` from the robustness study, or their listing as not assessed."""
    crit: list[dict] = []
    not_assessed = []
    rob = res.get("robustness")
    rob_names = {"robust_mismatch": f"mismatch: {key} harmonic x5 <= 0.85 x nominal viscous in >= 95% of the plants",
                 "robust_realistic": f"realistic: {key} harmonic x5 < nominal viscous in >= 95% of the samples"}
    if rob and key in rob["mismatch"]:
        mm, rr = rob["mismatch"][key], rob["realistic"][key]

        def vs_exact(scen: str, key: str, ok) -> dict[str, Any]:
            e = rob[scen].get("exact_inverse_fns")
            if e is None:
                return {"tests": "controller"}
            return {"tests": "controller", "exact_inverse": {"value": e[key], "pass": bool(ok(e[key]))},
                    "device_limit": not ok(e[key])}

        crit.append(_crit("robust_mismatch", f"{rob_names['robust_mismatch']} ({mm['n']} plants)",
                          mm["share_at_or_below_085"], 0.95, mm["share_at_or_below_085"] >= 0.95, mm["p95"], "share",
                          p5=mm["p5"], p50=mm["p50"], p95=mm["p95"],
                          **vs_exact("mismatch", "share_at_or_below_085", lambda v: v >= 0.95)))
        crit.append(_crit("robust_realistic", f"{rob_names['robust_realistic']} ({rr['n']} samples)",
                          rr["share_below_viscous"], 0.95, rr["share_below_viscous"] >= 0.95, rr["p95"], "share",
                          p5=rr["p5"], p50=rr["p50"], p95=rr["p95"],
                          **vs_exact("realistic", "share_below_viscous", lambda v: v >= 0.95)))
    else:
        not_assessed = [{"id": k, "name": v, "how": "run python -m sysid.evaluate with --robustness"}
                        for k, v in rob_names.items()]
    return crit, not_assessed


def _reported(res: dict, ref: dict, key: str = "nn_mrc") -> list[dict]:
    """The numbers of controller ``key`` reported beside the criteria, each with the reason it has no
    criterion."""
    H, S, R, dg, visc, visc_s, visc_a5, visc_a1, on_s, ex, bp, best_r, n_rec = (ref[k] for k in _REF_KEYS)
    # ---- reported beside the criteria (no pass/fail; the reason is stated)
    nn_h, nn_r = H[key], R[key]
    pairs_key, name = SUBJECTS[key]
    pv_r = R["passive_viscous"]
    bc = res.get("harmonic_best_constant")
    reported = [
        {"id": "harmonic_a1", "name": f"harmonic a1: {key} vs best passive viscous", "value": nn_h["a1"],
         "reference": visc_a1, "ratio": nn_h["a1"] / visc_a1, "unit": "m/s^2",
         "paper_ratio": PAPER_TABLE["nn_mrc"]["a1"] / PAPER_TABLE["passive_viscous"]["a1"],
         "note": ACCELERATION_NOTE},
        {"id": "random_a1", "name": f"random a1 RMS (mean of {n_rec} records): {key} vs passive viscous",
         "value": nn_r["a1_rms"], "reference": pv_r["a1_rms"], "ratio": nn_r["a1_rms"] / pv_r["a1_rms"],
         "unit": "m/s^2", "note": "reported only (as harmonic a1)"},
        {"id": "random_a5", "name": f"random a5 RMS (mean of {n_rec} records): {key} vs passive viscous",
         "value": nn_r["a5_rms"], "reference": pv_r["a5_rms"], "ratio": nn_r["a5_rms"] / pv_r["a5_rms"],
         "unit": "m/s^2", "note": "reported only: the a5 criterion is on the harmonic case, the paper's"},
    ]
    if bc is not None:
        reported.append({
            "id": "best_constant_harmonic",
            "name": f"harmonic x5: {key} vs the best constant current ({bc['variant']})",
            "value": nn_h["x5"], "reference": bc["x5"], "ratio": nn_h["x5"] / bc["x5"], "unit": "m",
            "note": (f"a single frequency favours a stiff, detuned damper (docs/method.md section 6): the constant "
                     f"current best on the harmonic case ({bc['variant']}) has a sweep peak of "
                     f"{1e3 * bc['sweep_x5_peak']:.1f} mm against {name}'s {1e3 * S[key]['x5_peak']:.1f} mm and "
                     f"a random x5 RMS of {1e3 * bc['random_x5_rms']:.2f} mm; passive-on is judged on the sweep "
                     f"peak, where it is tuned")})
    vx = nn_r.get("vs_exact_inverse")
    if vx:
        reported.append({"id": "random_vs_exact_inverse",
                         "name": f"random x5 RMS: {key} / exact_inverse_fns, per record (mean +- std of {n_rec})",
                         "value": vx["ratio_mean"], "std": vx["ratio_std"], "unit": "-",
                         "note": "the networks' cost on broadband excitation, with its spread over the records"})
    pr = res.get(pairs_key) or {}
    if pr.get("n", 1) > 1:
        sp = pr["spread"]["x5"]
        reported.append({"id": "pairs_x5", "name": f"harmonic x5 of {key} over the {pr['n']} network pairs",
                         "value": sp["mean"], "std": sp["std"], "min": sp["min"], "max": sp["max"], "unit": "m",
                         "note": "networks trained with different seeds; every criterion must pass for every pair"})
    return reported


def _diagnosis(res: dict, ref: dict, key: str = "nn_mrc") -> list[str]:
    """The error split and the other reasons of controller ``key``, always computed: the why of a failed
    criterion."""
    H, S, R, dg, visc, visc_s, visc_a5, visc_a1, on_s, ex, bp, best_r, n_rec = (ref[k] for k in _REF_KEYS)
    name = SUBJECTS[key][1]
    nn_h, nn_r = H[key], R[key]
    rob = res.get("robustness")
    # ---- the diagnosis is always computed; it is the "why" when a criterion fails
    why = []
    d = nn_h["damper"]
    refnet = dg.get(REFERENCE_NETWORK[key], {}).get("error_rel_rms")
    nn = nn_h["x5"]
    on_trajectory = (f"; the reference network's force differs from the ideal law by {100 * refnet:.0f}% RMS on the "
                     f"{name} trajectory" if refnet is not None else "")
    why.append(
        f"force tracking: RMS(f - f_des) = {100 * (d.get('tracking_error_rel') or 0):.0f}% of RMS(f_des); "
        f"current saturated at i_max {100 * d.get('frac_saturated', 0):.0f}% of the time, zero "
        f"{100 * d.get('frac_zero_current', 0):.0f}%; f_des below the damper's off-command force "
        f"{100 * d.get('frac_below_0A_force', 0):.0f}%; f_des not dissipative "
        f"{100 * d.get('frac_fdes_nondissipative', 0):.0f}%; current-filter lag RMS(i - u) = "
        f"{d.get('current_lag_rms', 0):.2f} A")
    if key == "nn_mrc":  # the diagnostics of the networks evaluated (fns_nn_inverse, ...) are NN-MRC's
        fni = dg["fns_nn_inverse"]["harmonic"]["x5"]
        why.append(
            f"error split: exact inverse + ideal F+NS law x5 = {1e3 * ex:.2f} mm; inverse network + ideal law "
            f"(fns_nn_inverse) = {1e3 * fni:.2f} mm (inverse-network effect {100 * (fni / ex - 1):+.0f}%); "
            f"inverse network + reference network (nn_mrc) = {1e3 * nn:.2f} mm (reference-network effect "
            f"{100 * (nn / fni - 1):+.0f}%)" + on_trajectory)
        if "reference_exact_inverse" in dg:
            rx = dg["reference_exact_inverse"]["harmonic"]["x5"]
            why.append(f"the other path: reference network + exact inverse (reference_exact_inverse) x5 = "
                       f"{1e3 * rx:.2f} mm (reference-network effect {100 * (rx / ex - 1):+.0f}% against the ideal "
                       f"law)")
        if "nn_mrc_other_history" in dg:
            o = dg["nn_mrc_other_history"]["harmonic"]
            headline = "desired" if dg["nn_mrc_other_history"].get("force_history") == "measured" else "measured"
            why.append(f"force history: the inverse network reads the {headline} force history "
                       f"(chosen by its search, not by this evaluation); fed the other one, NN-MRC gives x5 = "
                       f"{1e3 * o['x5']:.2f} mm")
    else:  # the tuned networks against the exact inverse and the networks evaluated
        base = H["nn_mrc"]["x5"]
        why.append(
            f"error split: exact inverse + ideal F+NS law x5 = {1e3 * ex:.2f} mm; NN-MRC with the networks "
            f"evaluated (nn_mrc) = {1e3 * base:.2f} mm; with the loop-tuned networks ({key}) = {1e3 * nn:.2f} mm "
            f"(networks' effect {100 * (nn / ex - 1):+.0f}% against the exact inverse, the tuning's "
            f"{100 * (nn / base - 1):+.0f}% against nn_mrc)" + on_trajectory)
    ir, er = R["ideal_fns"]["x5_rms"], R["exact_inverse_fns"]["x5_rms"]
    why.append(f"random case (mean of {n_rec} records): ideal F+NS force x5 RMS = {1e3 * ir:.2f} mm, MR + exact "
               f"inverse = {1e3 * er:.2f} mm, {name} = {1e3 * nn_r['x5_rms']:.2f} +- "
               f"{1e3 * nn_r.get('x5_rms_std', 0):.2f} mm, best passive ({bp['controller']} {bp['variant']}) = "
               f"{1e3 * best_r:.2f} mm: the law itself {'beats' if ir <= best_r else 'does not beat'} the best "
               f"passive damper as an ideal force; realised by the MR damper through the exact model inverse it "
               f"{'keeps' if er <= best_r else 'loses'} that (the damper's limits: the off-command force floor, "
               f"saturation, the current filter), and the networks add "
               f"{100 * (nn_r['x5_rms'] / er - 1):+.0f}% on top")
    ia5, ea5 = H["ideal_fns"]["a5"], H["exact_inverse_fns"]["a5"]
    why.append(f"harmonic a5: ideal F+NS force {ia5:.3g} m/s^2, MR + exact inverse {ea5:.3g}, {name} "
               f"{nn_h['a5']:.3g}, best passive viscous {visc_a5:.3g}: the F+NS law "
               f"{'lowers' if ia5 <= visc_a5 else 'raises'} the top-floor acceleration as an ideal force; the MR "
               f"realisation's force steps at the reversals {'keep it' if ea5 <= visc_a5 else 'raise it'} "
               f"({100 * (ea5 / visc_a5 - 1):+.0f}% against viscous with the exact inverse)")
    if rob and key in rob["mismatch"]:
        worst = max((s for s in rob if key in rob[s]), key=lambda s: rob[s][key]["p95"])
        why.append(f"robustness: {name} x5 / nominal viscous, 5-95% range, mismatch "
                   f"{rob['mismatch'][key]['p5']:.3f}-{rob['mismatch'][key]['p95']:.3f}, realistic "
                   f"{rob['realistic'][key]['p5']:.3f}-{rob['realistic'][key]['p95']:.3f}; the scenario "
                   f"that costs most: {worst} (95th percentile {rob[worst][key]['p95']:.3f})")
    if H[key].get("x5_spread", 0) > 0.05:
        why.append(f"in the harmonic case the {name} response is not periodic: per-cycle peaks of x5 spread by "
                   f"{100 * H[key]['x5_spread']:.0f}% of J")
    if S[key].get("max_spread", 0) > 0.05:
        why.append(f"over the sweep the {name} response is not periodic at some frequencies (largest spread of the "
                   f"per-cycle x5 peaks {100 * S[key]['max_spread']:.0f}% of J)")
    return why


def _caveats(res: dict, ref: dict, key: str = "nn_mrc") -> list[str]:
    """Where a pass of controller ``key`` may be for the wrong reason (a reference network off the law, a
    response that is not periodic): said next to the verdict, never changing it."""
    H, S, dg = ref["H"], ref["S"], ref["dg"]
    name = SUBJECTS[key][1]
    refnet = dg.get(REFERENCE_NETWORK[key], {}).get("error_rel_rms")
    # caveats: the criteria can pass for the wrong reason (a reference network that does not realise the F+NS
    # law, an erratic response); say so next to the verdict
    caveats = []
    if refnet is not None and refnet > CAVEAT_REFERENCE_DEVIATION:
        caveats.append(f"the reference network's force differs from the ideal F+NS law by {100 * refnet:.0f}% RMS on "
                       f"the {name} trajectory (> {100 * CAVEAT_REFERENCE_DEVIATION:.0f}%): this {name} does not "
                       "realise the F+NS design, so its numbers are those of another, unplanned controller")
    spread = max(H[key].get("x5_spread", 0), S[key].get("max_spread", 0))
    if spread > CAVEAT_SPREAD:
        caveats.append(f"the {name} response is not periodic (per-cycle x5 peaks spread by up to {100 * spread:.0f}% "
                       f"of J, > {100 * CAVEAT_SPREAD:.0f}%): the cycle-peak measures depend on the window")
    return caveats


def _verdict(crit: list[dict]) -> dict:
    """The criteria counted by what they test, the limits of the device and law apart."""
    real = [c for c in crit if c["tests"] == "realisation"]
    ctrl = [c for c in crit if c["tests"] == "controller" and not c.get("device_limit")]
    limits = [c for c in crit if c.get("device_limit")]
    return {"realisation": {"pass": sum(c["pass"] for c in real), "of": len(real)},
            "controller": {"pass": sum(c["pass"] for c in ctrl), "of": len(ctrl)},
            "device_limits": [{"id": c["id"], "name": c["name"], "pass": c["pass"],
                               "exact_inverse": c["exact_inverse"]["value"], "threshold": c["threshold"],
                               "unit": c["unit"]} for c in limits]}


def acceptance(res: dict, controller: str = "nn_mrc") -> dict:
    """The criteria of docs/method.md section 7 on a results dict, the numbers reported beside them, the diagnosis
    and the caveats (module docstring).

    Parameters
    ----------
    res : dict
        The results of :func:`sysid.evaluate.evaluate` (``harmonic``, ``sweep``, ``random``, ``diagnostics``,
        and where present ``random_best_passive``, ``harmonic_best_constant``, ``pairs``, ``robustness``).
    controller : {"nn_mrc", "nn_mrc_tuned"}
        The controller judged (a key of :data:`SUBJECTS`): NN-MRC, or NN-MRC with the loop-tuned networks
        (:data:`TUNED`; its pairs from ``res["pairs_tuned"]``).

    Returns
    -------
    dict
        ``criteria`` (assessed: ``id``, ``name``, ``value``, ``threshold``, ``ratio``, ``unit``, ``pass`` and, with
        several network pairs, ``pairs``), ``all_pass``, ``n_pass``, ``not_assessed``, ``reported``, ``why`` (the
        diagnosis when a criterion fails), ``diagnosis``, ``caveats`` and ``references``.
    """
    key = controller
    if key not in SUBJECTS:
        raise SysidError(f"acceptance of {key!r}: the criteria judge {', '.join(SUBJECTS)}")
    ref = _references(res, key)
    rob_crit, not_assessed = _robust_criteria(res, key)
    crit = _main_criteria(res, ref, key) + rob_crit
    why = _diagnosis(res, ref, key)
    all_pass = bool(all(c["pass"] for c in crit))
    return {"criteria": crit, "all_pass": all_pass, "n_pass": sum(c["pass"] for c in crit), "verdict": _verdict(crit),
            "not_assessed": not_assessed, "reported": _reported(res, ref, key), "why": [] if all_pass else why,
            "diagnosis": why, "caveats": _caveats(res, ref, key),
            "references": {"viscous_harmonic_x5": ref["visc"], "viscous_sweep_peak": ref["visc_s"],
                           "viscous_harmonic_a5": ref["visc_a5"], "passive_on_sweep_peak": ref["on_s"],
                           "exact_inverse_fns_harmonic_x5": ref["ex"], "best_passive_random_x5_rms": ref["best_r"]}}

"""The summary of an evaluation: the cases' results per controller family, the comparisons the acceptance
reads, the reference-case checks and the protocol record of ``results.json``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.control import controllers
from sysid.control.calibration import Calibration
from sysid.control.excitation import Harmonic
from sysid.control.plant import Plant
from sysid.control.policy import MLPPolicy
from sysid.control.simulate import ClosedLoop, ScenarioResult
from sysid.control.structure import ShearFrame, reference_frame
from sysid.design.validation import VALIDATION_RATIOS, VALIDATION_SEEDS, law_forces
from sysid.evaluate.acceptance import REFERENCE_NETWORK, TUNED
from sysid.evaluate.families import Family
from sysid.evaluate.protocol import VALIDATION_DURATION, EvalConfig, acceptance_frequency_ratios
from sysid.models.bouc_wen import ClassicBoucWen

__all__ = ["REFERENCE_TOL", "REFERENCE_X5", "Runs", "calibration_record", "case_results", "comparisons",
           "is_reference_case", "pair_keys", "pairs_summary", "protocol_record", "random_entry", "reference_checks",
           "responses", "round_floats"]

#: top-floor x5 [m] a careful simulation of the reference case gives (docs/method.md section 6)
REFERENCE_X5 = {
    "passive_viscous": 0.025,
    "ideal_fns": 0.014,
    "exact_inverse_fns": 0.019,
    "passive_on_1A": 0.0275,
    "passive_off": 0.150,
}
REFERENCE_TOL = 0.15


@dataclass
class Runs:
    """The results of the cases, per ``(family, variant)``: harmonic results, sweep curves (over ``ratios``,
    ``omega / omega1``), the random records' results and their summary (:func:`random_entry`)."""

    harm: dict[tuple[str, str], ScenarioResult]
    curves: dict[tuple[str, str], dict[str, np.ndarray]]
    ratios: np.ndarray
    rlist: dict[tuple[str, str], list[ScenarioResult]]
    rent: dict[tuple[str, str], dict]
    omega1: float

    def hx5(self, fk: str, vk: str) -> float:
        """Harmonic-case ``x5`` [m]."""
        return self.harm[(fk, vk)].metrics()["x5"]

    def speak(self, fk: str, vk: str) -> float:
        """Sweep-peak ``x5`` [m]."""
        return float(self.curves[(fk, vk)]["x5"].max())


def _harm_entry(runs: Runs, fk: str, f: Family) -> dict:
    out = dict(runs.harm[(fk, f.headline)].metrics())
    out["variant"] = f.headline
    out["variants"] = {vk: _brief(runs.harm[(fk, vk)].metrics()) for vk in f.variants}
    return out


def _sweep_entry(runs: Runs, fk: str, f: Family) -> dict:
    out = _sweep_summary(runs.curves[(fk, f.headline)], runs.ratios, runs.omega1)
    out["variant"] = f.headline
    out["variants"] = {vk: _sweep_summary(runs.curves[(fk, vk)], runs.ratios, runs.omega1, short=True)
                       for vk in f.variants}
    return out


def _random_case(runs: Runs, fk: str, f: Family) -> dict:
    out = dict(runs.rent[(fk, f.headline)])
    out["variant"] = f.headline
    if f.entry.random_variants:
        out["variants"] = {vk: {k: runs.rent[(fk, vk)][k] for k in ("x5_rms", "x5_rms_std", "a1_rms", "a5_rms")}
                           for vk in f.variants}
    return out


def case_results(runs: Runs, fam: dict[str, Family], diag: dict[str, Family]) -> dict[str, Any]:
    """``harmonic``, ``sweep``, ``random`` of the main families and ``diagnostics`` of the others."""
    return {
        "harmonic": {fk: _harm_entry(runs, fk, f) for fk, f in fam.items()},
        "sweep": {fk: _sweep_entry(runs, fk, f) for fk, f in fam.items()},
        "random": {fk: _random_case(runs, fk, f) for fk, f in fam.items()},
        "diagnostics": {
            fk: {"harmonic": _harm_entry(runs, fk, f), "sweep": _sweep_entry(runs, fk, f),
                 "random": _random_case(runs, fk, f), **f.info}
            for fk, f in diag.items()
        },
    }


def comparisons(results: dict[str, Any], runs: Runs, fam: dict[str, Family]) -> None:
    """Add the comparisons the acceptance and the report read: the best passive damper on the random case, NN-MRC
    against the exact inverse per record, the constant current best on the harmonic case and the reference
    network's deviation from the law on the NN-MRC trajectory; the same for the loop-tuned NN-MRC where it ran
    (``random.nn_mrc_tuned.vs_exact_inverse``, ``diagnostics.reference_network_tuned``)."""
    rent = runs.rent
    # the best passive damper on the random case (any calibration, any constant current, off)
    cands = [(fk, vk) for fk in ("passive_viscous", "passive_on", "passive_off") for vk in fam[fk].variants]
    bfk, bvk = min(cands, key=lambda kv: rent[kv]["x5_rms"])
    results["random_best_passive"] = {"controller": bfk, "variant": bvk, **{
        k: rent[(bfk, bvk)][k] for k in ("x5_rms", "x5_rms_std", "a1_rms", "a5_rms")}}
    ex_r = [r.metrics()["x5_rms"] for r in runs.rlist[("exact_inverse_fns", fam["exact_inverse_fns"].headline)]]
    nn_keys = [k for k in ("nn_mrc", TUNED) if k in fam]
    for key in nn_keys:
        nn_r = [r.metrics()["x5_rms"] for r in runs.rlist[(key, fam[key].headline)]]
        q = np.array(nn_r) / np.array(ex_r)
        results["random"][key]["vs_exact_inverse"] = {
            "ratio_mean": float(q.mean()), "ratio_std": float(q.std(ddof=1)) if q.size > 1 else 0.0,
            "ratios": q.tolist(), "note": f"per record x5 RMS of {key} / exact_inverse_fns (paired on the same record)"}
    # the constant current best on the harmonic case (beside passive-on, tuned on the sweep peak)
    bc = min(fam["passive_on"].variants, key=lambda v: runs.hx5("passive_on", v))
    mb = runs.harm[("passive_on", bc)].metrics()
    results["harmonic_best_constant"] = {"variant": bc, "x5": mb["x5"], "a1": mb["a1"], "a5": mb["a5"],
                                         "sweep_x5_peak": runs.speak("passive_on", bc),
                                         "random_x5_rms": rent[("passive_on", bc)]["x5_rms"]}
    for key in nn_keys:
        nn = fam[key]
        results["diagnostics"][REFERENCE_NETWORK[key]] = _reference_net_check(
            runs.harm[(key, nn.headline)], nn.variants[nn.headline], runs.omega1, key)


def protocol_record(cfg: EvalConfig, cl: ClosedLoop, plant: Plant, frame_info: dict, exc: Harmonic,
                    sweep_amplitude: float, runs: Runs, seeds: Sequence[int], selection_validation: dict,
                    fam: dict[str, Family]) -> dict[str, Any]:
    """``results["protocol"]``: the cases, the validation of the gain choice, the loop and the selection rules."""
    ratios = runs.ratios
    rules = sorted((f.entry for f in fam.values() if f.rule.selection is not None), key=lambda e: e.selection_rank)
    return {
        "harmonic": {"base_displacement_m": exc.base_displacement, "omega_rad_s": exc.omega,
                     "accel_amplitude_m_s2": exc.amplitude, "frequency_ratio": exc.omega / cl.omega1,
                     "n_transient": cfg.n_transient, "n_transient_mr_const": cfg.n_transient_mr_const,
                     "n_measure": cfg.n_measure,
                     "bare_frame_start": "periodic orbit" if any(f.periodic_start for f in fam.values())
                     else None},
        "sweep": {"ratios": ratios.tolist(), "freq_hz": (ratios * cl.omega1 / (2 * np.pi)).tolist(),
                  "amplitude": "constant base acceleration", "accel_amplitude_m_s2": sweep_amplitude},
        "random": {"model": "Kanai-Tajimi filtered white noise", "omega_g_rad_s": 15.6, "zeta_g": 0.6,
                   "rms_m_s2": cfg.random_rms, "duration_s": cfg.random_duration,
                   "transient_s": cfg.random_transient, "seed": cfg.seed, "seeds": list(seeds),
                   "n_records": len(seeds), "measure": "mean over the records (std: sample standard deviation)"},
        "validation": {"harmonic_ratios": list(VALIDATION_RATIOS), "random_seeds": list(VALIDATION_SEEDS),
                       "random_duration_s": VALIDATION_DURATION, "accel_amplitude_m_s2": exc.amplitude,
                       "score": "geometric mean over the validation excitations of x5 (cycle-peak RMS for "
                                "harmonics, RMS for random records)",
                       "chosen": selection_validation,
                       "min_distance_to_acceptance": _min_distance(VALIDATION_RATIOS, exc.omega / cl.omega1,
                                                                   ratios)},
        "controller_dt_s": cl.dt, "controller_rate_hz": 1.0 / cl.dt, "rk4_substeps": cl.n_sub, "rk4_rk_h": cl.rk_h,
        "damper": cl.damper.to_dict(), "plant": plant.to_dict(), "command_range": list(plant.command_range),
        "command_unit": plant.command_unit, "frame": frame_info,
        "amplitude_estimate": cfg.amplitude,
        "selection": {e.key: e.headline.selection.format(clip_weight=cfg.clip_weight) for e in rules},
    }


def responses(runs: Runs, fam: dict[str, Family], diag: dict[str, Family], plant: Plant,
              robust_samples: dict | None) -> dict[str, Any]:
    """What the figures draw (not serialised): recorded harmonic responses, sweep curves, tuning grids and the
    robustness samples."""
    return {
        "harmonic": {f"{fk}/{vk}": r for (fk, vk), r in runs.harm.items() if r.response is not None},
        "headline": {fk: f.headline for fk, f in {**fam, **diag}.items()},
        "curves": {f"{fk}/{vk}": c for (fk, vk), c in runs.curves.items() if fk in fam or fk in diag},
        "ratios": runs.ratios,
        "passive_on_grid": {vk: runs.speak("passive_on", vk) for vk in fam["passive_on"].variants},
        "command_unit": plant.command_unit,
        "clipped_grid": {vk: runs.speak("clipped_optimal", vk) for vk in fam["clipped_optimal"].variants},
        "omega1": runs.omega1,
        "g": fam["nn_mrc"].variants[fam["nn_mrc"].headline].g,
        "robustness": robust_samples,
    }


def round_floats(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: round_floats(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [round_floats(v) for v in d]
    if isinstance(d, np.ndarray):
        return round_floats(d.tolist())
    if isinstance(d, float | np.floating):
        return float(f"{float(d):.6g}") if math.isfinite(d) else None
    return d



_RANDOM_KEYS = ("x1_rms", "x5_rms", "a1_rms", "a5_rms", "x1_max", "x5_max", "a1_max", "a5_max")


def random_entry(rs: list[ScenarioResult], seeds: Sequence[int]) -> dict:
    """Mean over the records of each measure, its sample standard deviation and the per-record values."""
    ms = [r.metrics() for r in rs]
    out: dict[str, Any] = {}
    for k in _RANDOM_KEYS:
        v = np.array([m[k] for m in ms], dtype=float)
        out[k] = float(v.mean())
        if k.endswith("_rms"):
            out[f"{k}_std"] = float(v.std(ddof=1)) if v.size > 1 else 0.0
    out["n_records"] = len(ms)
    out["records"] = [{"seed": int(s), **{k: m[k] for k in ("x1_rms", "x5_rms", "a1_rms", "a5_rms")}}
                      for s, m in zip(seeds, ms, strict=True)]
    dm = {}
    for k, v in ms[0]["damper"].items():
        vals = [m["damper"].get(k) for m in ms]
        dm[k] = float(np.mean(vals)) if all(isinstance(x, int | float) and x is not None for x in vals) else v
    out["damper"] = dm
    out["description"] = ms[0]["description"]
    return out



def _min_distance(vr: Sequence[float], h: float, sweep_ratios: np.ndarray) -> float:
    """Smallest relative distance |r_v / r_a - 1| of the validation ratios to the acceptance frequencies: this
    run's harmonic case and sweep, and those of both protocols on the reference frame."""
    acc = np.array([h, *np.asarray(sweep_ratios, dtype=float), *acceptance_frequency_ratios()])
    return float(min(abs(v / a - 1.0) for v in vr for a in acc))


def pair_keys(families: dict[str, Family], key: str) -> list[str]:
    """The families of registry entry ``key`` in this run, one per network pair, pair 1 first (``key``,
    ``{key}_pair2``, ...)."""
    return sorted((k for k, f in families.items() if f.entry.key == key), key=lambda k: families[k].pair)


def pairs_summary(pairs: Sequence[tuple[MLPPolicy, MLPPolicy]], keys: Sequence[str], families: dict[str, Family],
                  runs: Runs) -> dict:
    """NN-MRC (or the loop-tuned NN-MRC) with every network pair: its headline numbers and their spread."""
    rows = []
    rent = runs.rent
    for k, (fk, (inv, ref)) in enumerate(zip(keys, pairs, strict=True)):
        vk = families[fk].headline
        m = runs.harm[(fk, vk)].metrics()
        rows.append({"pair": k + 1, "inverse": inv.describe(), "reference": ref.describe(), "variant": vk,
                     "x1": m["x1"], "x5": m["x5"], "a1": m["a1"], "a5": m["a5"], "x5_spread": m["x5_spread"],
                     "force_max": m["damper"]["force_max"],
                     "sweep_x5_peak": runs.speak(fk, vk), "random_x5_rms": rent[(fk, vk)]["x5_rms"],
                     "random_x5_rms_std": rent[(fk, vk)]["x5_rms_std"], "random_a5_rms": rent[(fk, vk)]["a5_rms"]})
    spread = {}
    for key in ("x5", "a1", "a5", "sweep_x5_peak", "random_x5_rms"):
        v = np.array([r[key] for r in rows], dtype=float)
        spread[key] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
                       "min": float(v.min()), "max": float(v.max())}
    return {"n": len(rows), "rows": rows, "spread": spread}


def _brief(m: dict) -> dict:
    out = {k: v for k, v in m.items() if k != "damper" and k != "description"}
    d = m.get("damper", {})
    for k in ("force_max", "force_rms", "tracking_error_rel", "current_mean", "frac_saturated"):
        if k in d:
            out[k] = d[k]
    out["description"] = m.get("description")
    return out



def _sweep_summary(c: dict[str, np.ndarray], ratios: np.ndarray, omega1: float, short: bool = False) -> dict:
    j = int(np.argmax(c["x5"]))
    out = {
        "x5_peak": float(c["x5"][j]),
        "x5_peak_ratio": float(ratios[j]),
        "x5_peak_freq_hz": float(ratios[j] * omega1 / (2 * np.pi)),
        "x1_peak": float(c["x1"].max()),
        "a1_peak": float(c["a1"].max()),
        "a5_peak": float(c["a5"].max()),
        "max_spread": float(c["spread"].max()),
    }
    if not short:
        out.update({k: c[k].tolist() for k in ("x1", "x5", "a1", "a5")})
    else:
        out["x5"] = c["x5"].tolist()
    return out


def calibration_record(cal: Calibration, cl: ClosedLoop) -> dict:
    return {
        "omega0_rad_s": cal.omega0, "omega_inf_rad_s": cal.omega_inf, "f0_hz": cal.f0_hz,
        "f_inf_hz": cal.f_inf_hz, "kappa_per_kg": cal.kappa,
        "c_opt_formula": cal.c_opt_formula, "c_opt_exact": cal.c_opt_exact,
        "g_opt_formula": cal.g_opt_formula, "g_opt_exact": cal.g_opt_exact,
        "zeta_viscous_exact": cal.viscous.zeta_exact, "zeta_fns_exact": cal.fns.zeta_exact,
        "zeta_eq_fns_exact": cal.fns.zeta_eq_exact,
        "frame": {"masses_kg": cl.frame.masses.tolist(), "stiffnesses_N_m": cl.frame.stiffnesses.tolist(),
                  "damping_ratio": cl.frame.damping_ratio, "damping": cl.frame.damping,
                  "damper_storey": cl.frame.damper_storey},
    }


def _reference_net_check(r: ScenarioResult, ctl: controllers.NNMRC, omega1: float, key: str = "nn_mrc") -> dict:
    """Reference-network force vs the ideal F+NS law on the own trajectory (measured window) of ``ctl``, the
    controller of result key ``key``."""
    if r.response is None:
        return {}
    net, ideal = law_forces(r, ctl.g, omega1)
    ideal_rms = float(np.sqrt(np.mean(ideal**2)))
    err = float(np.sqrt(np.mean((net - ideal) ** 2)) / max(ideal_rms, 1e-12))
    return {"error_rel_rms": err, "ideal_force_rms": ideal_rms, "network_force_rms": float(np.sqrt(np.mean(net**2))),
            "note": "reference network output x g vs (g/2)(Ahat sgn(v) - x), Ahat = sqrt(x^2 + (v/omega1)^2), "
                    + ("on the NN-MRC harmonic trajectory" if key == "nn_mrc" else f"on the {key} harmonic trajectory")}


def is_reference_case(plant: Plant, frame: ShearFrame) -> bool:
    """Whether the docs/method.md section 6 values apply: the Table 1 damper on the reference frame."""
    ref = reference_frame()
    return (plant.source == "table1" and plant.model.to_dict() == ClassicBoucWen.table1().to_dict()
            and plant.command_range == Plant.table1().command_range and frame.n == ref.n
            and np.array_equal(frame.masses, ref.masses) and np.array_equal(frame.stiffnesses, ref.stiffnesses)
            and frame.damping_ratio == ref.damping_ratio and frame.damping == ref.damping
            and frame.damper_storey == ref.damper_storey)


def reference_checks(res: dict) -> dict:
    H = res["harmonic"]
    vals = {
        "passive_viscous": H["passive_viscous"]["variants"]["c_formula"]["x5"],
        "ideal_fns": H["ideal_fns"]["variants"]["g_formula"]["x5"],
        "exact_inverse_fns": H["exact_inverse_fns"]["variants"]["g_formula"]["x5"],
        "passive_off": H["passive_off"]["x5"],
    }
    on = H["passive_on"]["variants"].get("1A")
    if on is not None:
        vals["passive_on_1A"] = on["x5"]
    out = {}
    for k, v in vals.items():
        ref = REFERENCE_X5[k]
        out[k] = {"x5": v, "reference": ref, "rel_diff": v / ref - 1.0, "tolerance": REFERENCE_TOL,
                  "pass": bool(abs(v / ref - 1.0) <= REFERENCE_TOL)}
    out["note"] = ("docs/method.md section 6 values (formula gains c = 607 N s/m, g = 5373 N/m; energy amplitude "
                   "estimate), compared with a 15% tolerance")
    return out



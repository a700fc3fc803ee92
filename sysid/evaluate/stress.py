"""The stress cases of the evaluation: random excitation at several intensities, earthquake-like records at
several peak ground accelerations, and the user's own ground-motion files, judged by benchmark measures.

The acceptance cases (the harmonic case, the sweep, the random records at one mild level) say how well the
networks realise the law; a structural-control reviewer also asks how the controller does against what a user
would install instead across intensities (at 0.15 m/s^2 RMS the damper's stroke stays near its pre-yield zone
and the damper is nearly locked whatever the controller does) and under transient, non-stationary motion. Each
case runs the headline variant of every controller of the run and the uncontrolled frame (no damper) on the
same records; :mod:`sysid.control.response` gives peak and RMS drift over all storeys, floor accelerations over
all floors, base shear, the damper's force, stroke and velocity and the command's peak, rate and chatter, and
the structural measures normalised by the uncontrolled frame (``J1`` ... ``J6``).

Every result says whether the damper was driven outside the envelope its card was identified on (stroke,
velocity, force): such a number is marked ``extrapolated`` (the model is not known to hold there).

The records have their own seeds (``seed + 1000 + k`` for the random levels, ``seed + 2000 + k`` for the
earthquake-like records), disjoint from the acceptance's random records and the searches' validation records.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.control.controllers import NoDamper
from sysid.control.excitation import SampledExcitation, earthquake_suite, kanai_tajimi, to_excitation
from sysid.control.response import BENCHMARK_KEYS, normalised, response_measures
from sysid.control.simulate import ClosedLoop, random_scenario

__all__ = ["ETA_RANGE", "StressCase", "envelope_of", "run_stress", "run_unidentified", "stress_cases"]

#: current-filter rates [1/s] a card that could not identify its filter is also run with (a coil driver with a
#: time constant of 33 ms down to 3 ms; the paper's Table 1 damper has 100 1/s)
ETA_RANGE = (30.0, 100.0, 300.0)

#: extra seed offsets of the stress records (disjoint from the acceptance's seed..seed+n-1 and 101-104)
RANDOM_SEED_OFFSET, EARTHQUAKE_SEED_OFFSET = 1000, 2000
#: a peak counts as outside the card's envelope when it exceeds the largest value in the training data by this
#: share (1%: the card's own rounding and the loop's sampling are far below it)
ENVELOPE_TOL = 0.01


@dataclass(frozen=True)
class StressCase:
    """One stress case: its kind (``random``, ``earthquake``, ``ground_motion``), label, level and records."""

    kind: str
    label: str
    level: float | None
    records: tuple[SampledExcitation, ...]
    t_from: float = 0.0


def stress_cases(cl: ClosedLoop, cfg: Any, ground_motions: Sequence[Any] = ()) -> list[StressCase]:
    """The stress cases of a protocol (``cfg``: :class:`~sysid.evaluate.protocol.EvalConfig`)."""
    out: list[StressCase] = []
    seeds = [int(cfg.seed) + RANDOM_SEED_OFFSET + k for k in range(int(cfg.n_stress_records))]
    for lev in cfg.intensity_levels:
        recs = tuple(kanai_tajimi(cfg.intensity_duration, cl.dt, seed=s, rms=float(lev)) for s in seeds)
        out.append(StressCase("random", f"random {lev:g} m/s^2 RMS", float(lev), recs, cfg.random_transient))
    eq_seeds = [int(cfg.seed) + EARTHQUAKE_SEED_OFFSET + k for k in range(int(cfg.n_stress_records))]
    for pga in cfg.earthquake_pgas:
        recs = tuple(earthquake_suite(cl.omega1, [float(pga)], eq_seeds, duration=cfg.earthquake_duration, dt=cl.dt))
        out.append(StressCase("earthquake", f"earthquake-like PGA {pga:g} m/s^2", float(pga), recs))
    for gm in ground_motions:
        exc = to_excitation(gm, cl.dt, tail=cfg.ground_motion_tail)
        out.append(StressCase("ground_motion", f"{gm.name} (PGA {float(np.max(np.abs(gm.ag))):.3g} m/s^2)",
                              float(np.max(np.abs(gm.ag))), (exc,)))
    return out


def envelope_of(plant: Any) -> dict[str, Any] | None:
    """The operating envelope of the plant's card (None for the paper's Table 1 damper, which has no card)."""
    if plant.source == "table1":
        return None
    from sysid.identification.bouc_wen_card import BoucWenCard

    try:
        return BoucWenCard.read(plant.source).envelope()
    except Exception:  # a bare model handed in from Python: no card, no envelope
        return None


def _outside(m: dict[str, float], env: dict[str, Any] | None) -> list[str]:
    if not env:
        return []
    out = []
    for key, ek in (("stroke_peak", "stroke_m"), ("velocity_peak", "velocity_m_s"), ("force_peak", "force_n")):
        lim = env.get(ek)
        if lim and m[key] > (1.0 + ENVELOPE_TOL) * lim:
            out.append(f"{key.split('_')[0]} {m[key]:.3g} > {lim:.3g}")
    return out


def _mean(ms: list[dict[str, float]]) -> dict[str, float]:
    keys = [k for k in ms[0] if k != "drift_storey"]
    out = {k: float(np.mean([m[k] for m in ms])) for k in keys}
    out["drift_storey"] = int(max(set(m["drift_storey"] for m in ms), key=[m["drift_storey"] for m in ms].count))
    return out


def run_stress(cl: ClosedLoop, families: dict[str, Any], cases: Sequence[StressCase], cfg: Any,
               timings: dict[str, float], say: Callable[[str], None]) -> dict[str, Any]:
    """Run the stress cases for the headline of every family and the uncontrolled frame.

    Returns
    -------
    dict
        ``results["stress"]``: ``cases`` (kind, label, level, records), ``uncontrolled`` (measures per case,
        the mean over its records), ``controllers`` (key -> per case: the measures, their ``J`` ratios and the
        quantities ``extrapolated`` beyond the card's envelope), ``protocol`` and ``measures`` (the keys).
    """
    t0 = time.perf_counter()
    heads = {k: f.variants[f.headline] for k, f in families.items() if f.entry.cls is not NoDamper}
    ctls = {"uncontrolled": NoDamper(), **heads}
    env = envelope_of(cl.plant)
    rng = cl.plant.command_range
    masses = np.asarray(cl.frame.masses, dtype=float)
    per: dict[str, list[dict[str, Any]]] = {k: [] for k in ctls}
    for case in cases:
        acc: dict[str, list[dict[str, float]]] = {k: [] for k in ctls}
        for rec in case.records:  # one record at a time: the recorded responses are dropped after their measures
            scs = [random_scenario(c, rec, t_transient=case.t_from, record=True) for c in ctls.values()]
            for k, r in zip(ctls, cl.run(scs, threads=cfg.threads), strict=True):
                acc[k].append(response_measures(r.response, masses, t_from=case.t_from, command_range=rng,
                                                driver_hz=cfg.driver_hz))
        unc = _mean(acc["uncontrolled"])
        for k in ctls:
            m = _mean(acc[k])
            ex = sorted({o for mm in acc[k] for o in _outside(mm, env)}) if k != "uncontrolled" else []
            per[k].append({**m, "J": normalised(m, unc), "extrapolated": ex})
    timings["stress_s"] = time.perf_counter() - t0
    n = sum(len(c.records) for c in cases)
    say(f"stress cases: {len(cases)} cases, {n} records x {len(ctls)} controllers in {timings['stress_s']:.1f} s")
    return {
        "cases": [{"kind": c.kind, "label": c.label, "level": c.level, "records": [r.name for r in c.records]}
                  for c in cases],
        "uncontrolled": per.pop("uncontrolled"),
        "controllers": per,
        "envelope": env,
        "measures": {**BENCHMARK_KEYS, "force_peak": "peak damper force [N]", "stroke_peak": "peak stroke [m]",
                     "command_rate": "peak command rate [unit/s]", "switch_rate": "mid-range crossings [1/s]",
                     "command_hf": f"command power above {cfg.driver_hz:g} Hz [-]"},
        "protocol": {"intensity_levels": list(cfg.intensity_levels), "earthquake_pgas": list(cfg.earthquake_pgas),
                     "records_per_level": int(cfg.n_stress_records), "intensity_duration_s": cfg.intensity_duration,
                     "earthquake_duration_s": cfg.earthquake_duration,
                     "seeds": {"random": int(cfg.seed) + RANDOM_SEED_OFFSET,
                               "earthquake": int(cfg.seed) + EARTHQUAKE_SEED_OFFSET},
                     "envelope_tolerance": ENVELOPE_TOL, "driver_hz": float(cfg.driver_hz)},
    }


def run_unidentified(cl: ClosedLoop, families: dict[str, Any], exc: Any, cfg: Any, timings: dict[str, float],
                     say: Callable[[str], None]) -> dict[str, Any] | None:
    """The harmonic case with the plant's unidentified current filter set over :data:`ETA_RANGE`.

    A card identified on constant-current records only cannot see the filter between the command and the
    damper's field (it holds ``eta`` at infinity: an instant coil). The controllers keep the card's model; the
    damper in the loop gets each ``eta`` of the range, and the spread of each controller's ``x5`` says how much
    the verdict rests on that assumption. None when the plant's card identified its filter (or has no card).
    """
    from dataclasses import replace

    from sysid.control.simulate import harmonic_scenario
    from sysid.identification.bouc_wen_card import BoucWenCard

    if cl.plant.source == "table1":
        return None
    try:
        card = BoucWenCard.read(cl.plant.source)
    except Exception:  # a bare model from Python: nothing known about its filter
        return None
    if not card.unidentified_filter:
        return None
    t0 = time.perf_counter()
    heads = {k: f.variants[f.headline] for k, f in families.items() if f.entry.cls is not NoDamper}
    plants = [replace(cl.plant.model, eta=float(e)) for e in ETA_RANGE]
    scs, keys = [], []
    for k, c in heads.items():
        n_tr = max(families[k].n_transient, 20)
        for j, p in enumerate(plants):
            scs.append(harmonic_scenario(c, exc, n_transient=n_tr, n_measure=cfg.n_measure, plant=p))
            keys.append((k, j))
    x5: dict[str, list[float]] = {k: [0.0] * len(plants) for k in heads}
    for (k, j), r in zip(keys, cl.run(scs, threads=cfg.threads), strict=True):
        x5[k][j] = float(r.metrics()["x5"])
    timings["unidentified_s"] = time.perf_counter() - t0
    say(f"unidentified current filter: {len(scs)} scenarios in {timings['unidentified_s']:.1f} s")
    return {"parameter": "eta", "values_1_s": list(ETA_RANGE), "note": card.card["parameters"]["eta"].get("note", ""),
            "harmonic_x5": x5,
            "spread": {k: (max(v) / min(v) - 1.0) if min(v) > 0 else float("nan") for k, v in x5.items()}}

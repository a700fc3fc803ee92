"""The evaluation protocol: its settings, its inputs (networks, controller rate, plant covariance) and the cases
it runs (harmonic case, frequency sweep, validation excitations of the gain choice, random records; docs/method.md
section 6), each over every variant of every controller family.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError, SysidError
from sysid.artefacts import load_policy
from sysid.control.excitation import Harmonic, kanai_tajimi, sweep
from sysid.control.plant import Plant
from sysid.control.policy import MLPPolicy
from sysid.control.simulate import ClosedLoop, ScenarioResult, harmonic_scenario, random_scenario
from sysid.control.structure import reference_frame
from sysid.design.validation import VALIDATION_RATIOS, VALIDATION_SEEDS
from sysid.evaluate.families import Family

__all__ = ["DEFAULT_DT", "DEFAULT_PLANT_CARD", "VALIDATION_DURATION", "EvalConfig", "acceptance_frequency_ratios",
           "as_pairs", "as_tuned_pairs", "controller_dt", "geomean", "load_models", "pairs_dt", "passive_on_grid",
           "plant_covariance", "resolve_plant_card", "run_harmonic", "run_random", "run_sweep", "run_validation"]

#: controller interval [s] when neither network states its sample interval (the paper's 1 kHz)
DEFAULT_DT = 1e-3

#: length of the validation records of the g choice [s] (as the searches' validation, InverseValidation)
VALIDATION_DURATION = 40.0

#: the covariance source of the Table 1 plant: the classic fit to the data Table 1 generated
DEFAULT_PLANT_CARD = "reports/bouc-wen-rotary_mr"

@dataclass(frozen=True)
class EvalConfig:
    """Protocol settings.

    Parameters
    ----------
    quick : bool
        Shorter protocol (13 sweep points, fewer cycles, smaller tuning grids, 40 s random records, 50 plants in
        the robustness study).
    seed : int
        Seed of the random records (``seed .. seed + n_random - 1``; they must avoid the search validation's
        seeds, :data:`~sysid.design.validation.VALIDATION_SEEDS`) and of the robustness study.
    n_random : int
        Random records (>= 5 for the acceptance's mean and spread).
    n_sweep : int
        Sweep frequencies over 0.8-1.4 f1 (>= 13).
    sweep_ratios : tuple of float, optional
        Explicit sweep frequency ratios overriding ``n_sweep`` (e.g. a coarse grid for tests).
    n_transient, n_measure : int
        Harmonic transient and measured cycles (transient >= 20).
    n_transient_mr_const : int
        Transient cycles of the constant-current MR cases (lightly damped near their locked resonance).
    currents : tuple of float, optional
        Passive-on tuning grid [A or V] overriding the plant's: by default the 8 levels of
        :meth:`~sysid.control.plant.Plant.passive_on_levels` (1/8 to 8/8 of the command range; 0.25-2 A for
        Table 1), the quick protocol its levels 2/8 to 6/8.
    clip_r : tuple of float
        Clipped-optimal LQR weights tried, stated for the reference frame (on a frame of other total mass they
        are divided by the mass ratio, which keeps the design of a scaled frame; variants keep these keys).
    clip_weight : str
        LQR state weighting (``"top"`` or ``"energy"``, see :meth:`ClippedOptimal.lqr`).
    random_duration : float
        Random record length [s].
    random_rms : float
        RMS of the random ground acceleration [m/s^2].
    random_transient : float
        Start of the random-excitation measurement window [s].
    amplitude : str
        F+NS amplitude estimate of the headline controllers.
    robustness : bool
        Run the robustness study (:mod:`sysid.evaluate.robustness`).
    n_plants, n_noise : int, optional
        Plants and noise seeds of the robustness study (default 200 and 20; quick 50 and 10).
    driver_hz : float
        Corner frequency of the current driver of the robustness study [Hz] (also the bandwidth above which
        the stress cases count a command's power as chatter).
    stress : bool
        Run the stress cases (:mod:`sysid.evaluate.stress`): random excitation at ``intensity_levels`` [m/s^2
        RMS] for ``intensity_duration`` [s], earthquake-like records at ``earthquake_pgas`` [m/s^2] for
        ``earthquake_duration`` [s], ``n_stress_records`` records each, and the user's ground motions (with
        ``ground_motion_tail`` [s] of free vibration after each).
    threads : int, optional
        numba threads.
    """

    quick: bool = False
    seed: int = 0
    n_random: int = 5
    n_sweep: int = 21
    sweep_ratios: tuple[float, ...] | None = None
    n_transient: int = 40
    n_measure: int = 10
    n_transient_mr_const: int = 80
    currents: tuple[float, ...] | None = None
    clip_r: tuple[float, ...] = (1e-3, 2e-3, 3e-3, 5e-3, 1e-2)
    clip_weight: str = "top"
    random_duration: float = 120.0
    random_rms: float = 0.15
    random_transient: float = 5.0
    amplitude: str = "energy"
    robustness: bool = False
    n_plants: int | None = None
    n_noise: int | None = None
    driver_hz: float = 20.0
    threads: int | None = None
    stress: bool = True
    intensity_levels: tuple[float, ...] = (0.15, 0.3, 0.6)
    earthquake_pgas: tuple[float, ...] = (0.3, 0.6, 1.2)
    n_stress_records: int = 2
    intensity_duration: float = 60.0
    earthquake_duration: float = 30.0
    ground_motion_tail: float = 5.0

    def __post_init__(self) -> None:
        if int(self.n_random) < 1:
            raise SysidError(f"n_random = {self.n_random}: the random case needs at least one record (5 for the "
                             f"acceptance's mean and spread)")
        seeds = self.random_seeds()
        from sysid.design.loop_training import TRAINING_SEEDS

        trained = sorted(set(seeds) & set(TRAINING_SEEDS))
        if trained:
            raise SysidError(
                f"random seeds {seeds[0]}..{seeds[-1]} include {', '.join(map(str, trained))}, a seed of the "
                f"loop-trained networks' training records ({', '.join(map(str, TRAINING_SEEDS))}): the acceptance "
                "must not be measured on them; choose another --seed")
        clash = sorted(set(seeds) & set(VALIDATION_SEEDS))
        if clash:
            raise SysidError(
                f"random seeds {seeds[0]}..{seeds[-1]} include {', '.join(map(str, clash))}, a seed of the searches' "
                f"validation records ({', '.join(map(str, VALIDATION_SEEDS))}): the acceptance must not be measured "
                f"on them; choose --seed outside {min(VALIDATION_SEEDS) - len(seeds) + 1}..{max(VALIDATION_SEEDS)}")

    @classmethod
    def make(cls, quick: bool = False, **kw: Any) -> EvalConfig:
        """Full or quick defaults, with overrides."""
        if quick:
            base = dict(quick=True, n_sweep=13, n_transient=25, n_measure=6, n_transient_mr_const=50,
                        clip_r=(2e-3, 3e-3, 5e-3), random_duration=40.0, n_stress_records=1,
                        intensity_duration=20.0, earthquake_duration=15.0)
            base.update(kw)
            return cls(**base)
        return cls(**kw)

    def random_seeds(self) -> tuple[int, ...]:
        """Seeds of the random records: ``seed, seed + 1, ..., seed + n_random - 1``."""
        return tuple(int(self.seed) + k for k in range(int(self.n_random)))

    def robustness_config(self):
        """The :class:`~sysid.evaluate.robustness.RobustnessConfig` of this protocol."""
        from sysid.evaluate.robustness import RobustnessConfig

        kw: dict[str, Any] = {"seed": int(self.seed), "driver_hz": float(self.driver_hz)}
        if self.n_plants is not None:
            kw["n_plants"] = int(self.n_plants)
        if self.n_noise is not None:
            kw["n_noise"] = int(self.n_noise)
        return RobustnessConfig.make(quick=self.quick, **kw)


def acceptance_frequency_ratios() -> tuple[float, ...]:
    """Every frequency ratio ``omega / omega1`` an acceptance case uses: the harmonic case's (0.974) and the
    sweep points of the full and the quick protocol. Search validation frequencies keep 5% away from all."""
    from sysid.control.excitation import PAPER_OMEGA

    h = PAPER_OMEGA / float(reference_frame().modal().omega0)
    pts = set()
    for q in (False, True):
        cfg = EvalConfig.make(quick=q)
        pts.update(float(r) for r in np.linspace(0.8, 1.4, cfg.n_sweep))
    return (h, *sorted(pts))


def load_models(inverse: str | Path | None, reference: str | Path | None) -> tuple[MLPPolicy, MLPPolicy]:
    """Load the inverse and reference networks from model folders.

    Raises
    ------
    SysidError
        When a folder is not given or holds no loadable network, with the command that writes it.
    """
    if inverse is None:
        raise SysidError("no inverse model: run `python -m sysid.fit inverse ...` or pass --inverse DIR")
    if reference is None:
        raise SysidError("no reference model: run `python -m sysid.fit reference ...` or pass --reference DIR")
    return load_policy(inverse, role="inverse"), load_policy(reference, role="reference")


def controller_dt(inverse: MLPPolicy, reference: MLPPolicy) -> float:
    """The controller interval [s]: the networks' sample interval (a 3 kHz network runs at 3 kHz).

    ``DEFAULT_DT`` (1 ms) when neither network states one; one that does sets it.

    Raises
    ------
    SysidError
        When the two networks were trained at different sample rates.
    """
    dts = {role: float(p.dt) for role, p in (("inverse", inverse), ("reference", reference)) if p.dt is not None}
    if not dts:
        return DEFAULT_DT
    if len(dts) == 2 and abs(dts["inverse"] - dts["reference"]) > 1e-9 * dts["inverse"]:
        raise SysidError(
            f"the inverse network samples at {1 / dts['inverse']:g} Hz (dt = {dts['inverse']:g} s) but the reference "
            f"network at {1 / dts['reference']:g} Hz (dt = {dts['reference']:g} s); the controller runs at one "
            f"rate: retrain one network at the other's sample rate"
        )
    return next(iter(dts.values()))


def resolve_plant_card(plant: Plant, plant_card: str | Path | None = None,
                       out: str | Path | None = None) -> str | Path | None:
    """The plant card the mismatch study draws from, as a folder (None: the plant's own card, or none found).

    ``plant_card`` when given; else, for the paper's Table 1 damper, :data:`DEFAULT_PLANT_CARD` (the classic
    fit to the data Table 1 generated) in the working directory, else beside the output folder ``out``
    (``reports/closed-loop`` -> ``reports/bouc-wen-rotary_mr``), the first that holds a ``card.json``.
    """
    if plant_card is not None or plant.source != "table1":
        return plant_card
    cands = [Path(DEFAULT_PLANT_CARD)]
    if out is not None:
        cands.append(Path(out).parent / Path(DEFAULT_PLANT_CARD).name)
    return next((c for c in cands if (c / "card.json").is_file()), None)


def plant_covariance(plant: Plant, plant_card: str | Path | None = None):
    """The covariance source of the mismatch study (:func:`sysid.control.mismatch.card_covariance`).

    ``plant_card`` when given; else the plant's own card folder; for the paper's Table 1 damper
    :data:`DEFAULT_PLANT_CARD` (the classic fit to the data Table 1 generated) in the working directory
    (:func:`resolve_plant_card` also looks beside the output folder).

    Raises
    ------
    DataError
        When no card is found, with the fix.
    """
    from sysid.control.mismatch import card_covariance

    if plant_card is not None:
        return card_covariance(plant_card)
    if plant.source != "table1" and Path(plant.source).is_dir():
        return card_covariance(plant.source)
    if plant.source == "table1":
        card = resolve_plant_card(plant)
        if card is not None:
            return card_covariance(card)
        raise DataError(f"--robustness with the Table 1 plant draws from the covariance of {DEFAULT_PLANT_CARD} "
                        f"(the classic fit to the data Table 1 generated), which is not here; write it with "
                        f"`python -m sysid.fit pipeline` or pass --plant-card DIR (a joint Bouc-Wen card)")
    raise DataError(f"--robustness needs the covariance of the plant {plant.source!r}: pass --plant-card DIR "
                    f"(a joint Bouc-Wen card written by `python -m sysid.fit bouc-wen`)")



def passive_on_grid(plant: Plant, cfg: EvalConfig) -> tuple[float, ...]:
    """The passive-on tuning levels: ``cfg.currents``, else the plant's 8 levels (the quick protocol 2/8-6/8)."""
    if cfg.currents is not None:
        return tuple(float(i) for i in cfg.currents)
    levels = plant.passive_on_levels()
    return levels[1:6] if cfg.quick else levels



def as_pairs(inverse: MLPPolicy | Sequence[MLPPolicy],
              reference: MLPPolicy | Sequence[MLPPolicy]) -> list[tuple[MLPPolicy, MLPPolicy]]:
    inv = [inverse] if isinstance(inverse, MLPPolicy) else list(inverse)
    ref = [reference] if isinstance(reference, MLPPolicy) else list(reference)
    if not inv or len(inv) != len(ref):
        raise SysidError(f"{len(inv)} inverse and {len(ref)} reference networks: give them in pairs, paired in order "
                         f"(--inverse A B --reference A' B')")
    return list(zip(inv, ref, strict=True))


def as_tuned_pairs(tuned_pairs: Sequence[tuple[MLPPolicy, MLPPolicy]] | None) -> list[tuple[MLPPolicy, MLPPolicy]]:
    """The loop-tuned network pairs as a list of ``(inverse, reference)`` (None: none).

    Raises
    ------
    SysidError
        When an item is not a pair of networks (:class:`MLPPolicy`), with its place.
    """
    out = []
    for k, p in enumerate(tuned_pairs or (), 1):
        if not (isinstance(p, tuple | list) and len(p) == 2 and all(isinstance(n, MLPPolicy) for n in p)):
            raise SysidError(f"tuned pair {k} is a {type(p).__name__}, not a pair (inverse, reference) of networks "
                             f"(load them with sysid.evaluate.load_models(inverse_dir, reference_dir))")
        out.append((p[0], p[1]))
    return out


def geomean(v) -> float:
    v = np.asarray(v, dtype=float)
    return float(np.exp(np.mean(np.log(v)))) if np.all(np.isfinite(v)) and np.all(v > 0) else math.inf




def pairs_dt(pairs: Sequence[tuple[MLPPolicy, MLPPolicy]]) -> float:
    """The controller interval [s] of every network pair (:func:`controller_dt`).

    Raises
    ------
    SysidError
        When the pairs sample at different rates.
    """
    dts = {controller_dt(i, r) for i, r in pairs}
    if max(dts) - min(dts) > 1e-9 * max(dts):
        raise SysidError(f"the network pairs sample at different rates ({', '.join(f'{1 / d:g} Hz' for d in dts)}); "
                         f"the controller runs at one rate: give pairs trained at the same sample rate")
    return dts.pop()


# ---------------------------------------------------------------------- the cases run
Log = Callable[[str], None]


def harmonic_start(cl: ClosedLoop, f: Family, exc: Harmonic) -> np.ndarray | None:
    """The initial state of family ``f``'s harmonic runs: the bare frame's periodic orbit where the family asks
    for it (:attr:`Family.periodic_start`), else rest (``None``)."""
    return cl.periodic_state(exc) if f.periodic_start else None


def run_harmonic(cl: ClosedLoop, families: dict[str, Family], exc: Harmonic, cfg: EvalConfig,
                 timings: dict[str, float], say: Log) -> dict[tuple[str, str], ScenarioResult]:
    """The harmonic case for every variant: ``(family, variant) -> result`` (responses kept where recorded)."""
    t0 = time.perf_counter()
    scs, keys = [], []
    for fk, f in families.items():
        for vk, c in f.variants.items():
            scs.append(harmonic_scenario(c, exc, n_transient=max(f.n_transient, 20), n_measure=cfg.n_measure,
                                         record=f.record, initial=harmonic_start(cl, f, exc)))
            keys.append((fk, vk))
    res = cl.run(scs, threads=cfg.threads)
    harm = dict(zip(keys, res, strict=True))
    timings["harmonic_s"] = time.perf_counter() - t0
    say(f"harmonic case: {len(scs)} scenarios in {timings['harmonic_s']:.1f} s")
    return harm


def run_sweep(cl: ClosedLoop, families: dict[str, Family], cfg: EvalConfig, timings: dict[str, float],
              say: Log) -> tuple[list[Harmonic], np.ndarray, dict[tuple[str, str], dict[str, np.ndarray]]]:
    """The frequency sweep: its excitations, their ratios ``omega / omega1`` and per variant the curves of
    ``x1, x5`` [m], ``a1, a5`` [m/s^2] and the ``x5`` spread over the frequencies."""
    t0 = time.perf_counter()
    exs = sweep(cl.omega1, cfg.sweep_ratios, n=cfg.n_sweep)
    ratios = np.array([e.omega / cl.omega1 for e in exs])
    scs, keys = [], []
    for fk, f in families.items():
        for vk, c in f.variants.items():
            for j, e in enumerate(exs):
                scs.append(harmonic_scenario(c, e, n_transient=max(f.n_transient, 20), n_measure=cfg.n_measure,
                                             initial=harmonic_start(cl, f, e)))
                keys.append((fk, vk, j))
    res = cl.run(scs, threads=cfg.threads)
    curves: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for (fk, vk, j), r in zip(keys, res, strict=True):
        m = r.metrics()
        cur = curves.setdefault((fk, vk), {k: np.zeros(len(exs)) for k in ("x1", "x5", "a1", "a5", "spread")})
        for k in ("x1", "x5", "a1", "a5"):
            cur[k][j] = m[k]
        cur["spread"][j] = m["x5_spread"]
    timings["sweep_s"] = time.perf_counter() - t0
    say(f"sweep: {len(scs)} scenarios ({len(exs)} frequencies) in {timings['sweep_s']:.1f} s")
    return exs, ratios, curves


def run_validation(cl: ClosedLoop, families: dict[str, Family], exc: Harmonic, cfg: EvalConfig,
                   timings: dict[str, float], say: Log) -> dict[str, dict]:
    """The validation excitations of the families chosen on them (never an acceptance case): sets their headline
    to the variant of the lowest geometric mean of ``x5`` and returns the record of the choice."""
    t0 = time.perf_counter()
    keys_v = [fk for fk, f in families.items() if f.rule.rule == "validation"]
    vexc: list[tuple[str, Any]] = [(f"harmonic {r:g} f1", Harmonic(amplitude=exc.amplitude, omega=r * cl.omega1,
                                                                   phase=math.pi, name=f"validation_{r:g}"))
                                   for r in VALIDATION_RATIOS]
    vexc += [(f"random seed {s}", kanai_tajimi(VALIDATION_DURATION, cl.dt, seed=s, rms=cfg.random_rms))
             for s in VALIDATION_SEEDS]
    scs, keys = [], []
    for fk in keys_v:
        for vk, c in families[fk].variants.items():
            for lab, e in vexc:
                scs.append(harmonic_scenario(c, e, n_transient=cfg.n_transient, n_measure=cfg.n_measure)
                           if isinstance(e, Harmonic) else random_scenario(c, e, t_transient=cfg.random_transient))
                keys.append((fk, vk, lab))
    vres: dict[str, dict[str, dict[str, float]]] = {}
    for (fk, vk, lab), r in zip(keys, cl.run(scs, threads=cfg.threads), strict=True):
        m = r.metrics()
        vres.setdefault(fk, {}).setdefault(vk, {})[lab] = m["x5"] if "x5" in m else m["x5_rms"]
    chosen = {}
    for fk in keys_v:
        score = {vk: geomean(list(v.values())) for vk, v in vres[fk].items()}
        families[fk].headline = min(score, key=lambda v: score[v])
        chosen[fk] = {"chosen": families[fk].headline,
                      "variants": {vk: {"x5": v, "geomean_x5": score[vk]} for vk, v in vres[fk].items()}}
    timings["validation_s"] = time.perf_counter() - t0
    say(f"validation (g of NN-MRC): {len(scs)} scenarios in {timings['validation_s']:.1f} s")
    return chosen


def run_random(cl: ClosedLoop, families: dict[str, Family], seeds: Sequence[int], cfg: EvalConfig,
               timings: dict[str, float], say: Log) -> dict[tuple[str, str], list[ScenarioResult]]:
    """The random records (seeds ``seeds``): the headline of every family, every variant of those that ask."""
    t0 = time.perf_counter()
    recs = [kanai_tajimi(cfg.random_duration, cl.dt, seed=s, rms=cfg.random_rms) for s in seeds]
    scs, keys = [], []
    for fk, f in families.items():
        vks = list(f.variants) if f.entry.random_variants else [f.headline]
        for vk in vks:
            for j, rexc in enumerate(recs):
                scs.append(random_scenario(f.variants[vk], rexc, t_transient=cfg.random_transient))
                keys.append((fk, vk, j))
    rlist: dict[tuple[str, str], list[ScenarioResult]] = {}
    for (fk, vk, _j), r in zip(keys, cl.run(scs, threads=cfg.threads), strict=True):
        rlist.setdefault((fk, vk), []).append(r)
    timings["random_s"] = time.perf_counter() - t0
    say(f"random: {len(scs)} scenarios ({len(recs)} records of {cfg.random_duration:g} s) in "
        f"{timings['random_s']:.1f} s")
    return rlist

"""Closed-loop evaluation of the semi-active controllers (``python -m sysid.evaluate``).

Runs the protocol of docs/method.md section 6 and writes ``results.json``, ``table.md``, ``README.md`` and
figures. By default on the reference frame with the paper's Table 1 MR damper; ``--damper DIR`` puts any joint
Bouc-Wen fit (classic or Spencer, ``python -m sysid.fit bouc-wen``) in the loop as the plant, with its command
range (:mod:`sysid.control.plant`), and ``--frame reference|scaled|FILE`` chooses the frame
(:mod:`sysid.control.frames`; ``scaled`` sizes the reference frame for the damper). The controllers run at the
networks' sample rate (1 kHz when the networks state none; all networks must agree).

Controllers (result keys)
-------------------------
``passive_viscous``     ideal viscous damper, both calibrated ``c`` (formula, exact); headline: lower
                        harmonic ``x5``
``passive_off``         MR damper at the bottom of the command range (0 A)
``passive_on``          MR damper at a constant current, tuned by a grid over current for the lowest
                        sweep-peak ``x5`` (8 levels over the command range, :meth:`Plant.passive_on_levels`); the
                        level best on the harmonic case is reported beside it
``mr_viscous``          MR damper + inverse network tracking ``c xdot`` (the headline viscous ``c``)
``nn_mrc``              reference network -> inverse network -> MR damper; ``g`` (formula or exact) chosen on the
                        validation excitations (:data:`~sysid.design.validation.VALIDATION_RATIOS` and
                        ``VALIDATION_SEEDS``, never the acceptance cases): the lower geometric mean of ``x5``
``ideal_fns``           ideal F+NS force, both calibrated ``g``; headline: lower harmonic ``x5``
``exact_inverse_fns``   MR damper + exact Bouc-Wen inverse tracking F+NS, both ``g``; headline: lower
                        harmonic ``x5``
``clipped_optimal``     Dyke et al. (1996) clipped-optimal control, LQR weight ``r`` tuned by a grid for the
                        lowest sweep-peak ``x5``

Every controller's variants are reported under ``variants``; the F+NS amplitude estimate is
``sqrt(x^2 + (xdot/omega1)^2)`` (``"energy"``, docs/method.md section 3), with the last-peak estimate as a
diagnostic variant of ``exact_inverse_fns``. Diagnostics that separate the sources of error:
``exact_inverse_viscous`` (the viscous force through the exact inverse), ``fns_nn_inverse`` (the ideal
F+NS law through the inverse network), ``reference_exact_inverse`` (the reference network's force through the
exact inverse) and ``nn_mrc_other_history`` (NN-MRC with the inverse network's past
force lags fed the other force history, desired or measured; see :func:`sysid.control.with_force_history`).

The random case runs on ``n_random`` Kanai-Tajimi records (seeds ``seed, seed + 1, ...``; each measure is the
mean over the records, with its standard deviation and the per-record values). Several network pairs
(networks trained with different seeds, ``--inverse DIR [DIR ...] --reference DIR [DIR ...]``, paired in order)
give NN-MRC once per pair: the tables use the first pair, ``pairs`` holds every pair and the spread, and a
criterion passes when every pair passes it. ``--robustness`` adds the study of
:mod:`sysid.evaluate.robustness` (plant mismatch, drift, sensor noise, delay, driver).

Use :func:`evaluate` from Python or the CLI::

    python -m sysid.evaluate --inverse models/inverse --reference models/reference --out reports/closed-loop
    python -m sysid.evaluate ... --damper reports/bouc-wen-utfsm_mts --frame scaled
    python -m sysid.evaluate --inverse a/inv b/inv --reference a/ref b/ref --robustness --out reports/closed-loop
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError, SysidError
from sysid.artefacts import load_policy
from sysid.control import controllers
from sysid.control.calibration import Calibration, calibrate
from sysid.control.excitation import Harmonic, kanai_tajimi, sweep
from sysid.control.frames import harmonic_case, resolve_frame
from sysid.control.plant import Plant, as_plant
from sysid.control.policy import MLPPolicy, policy_force_history, with_force_history
from sysid.control.simulate import ClosedLoop, ScenarioResult, harmonic_scenario, random_scenario
from sysid.control.structure import ShearFrame, reference_frame
from sysid.design.validation import (
    CAVEAT_REFERENCE_DEVIATION,
    CAVEAT_SPREAD,
    VALIDATION_RATIOS,
    VALIDATION_SEEDS,
    law_forces,
)
from sysid.evaluate.acceptance import ACCELERATION_NOTE, PAPER_TABLE, acceptance
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = [
    "ACCELERATION_NOTE",
    "CAVEAT_REFERENCE_DEVIATION",
    "CAVEAT_SPREAD",
    "CONTROLLER_KEYS",
    "DEFAULT_PLANT_CARD",
    "PAPER_TABLE",
    "REFERENCE_X5",
    "EvalConfig",
    "acceptance",
    "acceptance_frequency_ratios",
    "controller_dt",
    "evaluate",
    "load_models",
    "main",
    "plant_covariance",
]

#: result keys of the controllers, in report order
CONTROLLER_KEYS = ("passive_viscous", "passive_off", "passive_on", "mr_viscous", "nn_mrc", "ideal_fns",
                   "exact_inverse_fns", "clipped_optimal")

#: top-floor x5 [m] a careful simulation of the reference case gives (docs/method.md section 6)
REFERENCE_X5 = {
    "passive_viscous": 0.025,
    "ideal_fns": 0.014,
    "exact_inverse_fns": 0.019,
    "passive_on_1A": 0.0275,
    "passive_off": 0.150,
}
REFERENCE_TOL = 0.15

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
        Corner frequency of the current driver of the robustness study [Hz].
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

    def __post_init__(self) -> None:
        if int(self.n_random) < 1:
            raise SysidError(f"n_random = {self.n_random}: the random case needs at least one record (5 for the "
                             f"acceptance's mean and spread)")
        seeds = self.random_seeds()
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
                        clip_r=(2e-3, 3e-3, 5e-3), random_duration=40.0)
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


def plant_covariance(plant: Plant, plant_card: str | Path | None = None):
    """The covariance source of the mismatch study (:func:`sysid.control.mismatch.card_covariance`).

    ``plant_card`` when given; else the plant's own card folder; for the paper's Table 1 damper
    :data:`DEFAULT_PLANT_CARD` (the classic fit to the data Table 1 generated), looked up in the working
    directory and then in the repository this package lives in.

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
        for cand in (Path(DEFAULT_PLANT_CARD), Path(__file__).resolve().parents[2] / DEFAULT_PLANT_CARD):
            if (cand / "card.json").is_file():
                return card_covariance(cand)
        raise DataError(f"--robustness with the Table 1 plant draws from the covariance of {DEFAULT_PLANT_CARD} "
                        f"(the classic fit to the data Table 1 generated), which is not here; write it with "
                        f"`python -m sysid.fit pipeline` or pass --plant-card DIR (a joint Bouc-Wen card)")
    raise DataError(f"--robustness needs the covariance of the plant {plant.source!r}: pass --plant-card DIR "
                    f"(a joint Bouc-Wen card written by `python -m sysid.fit bouc-wen`)")


# ---------------------------------------------------------------------- controller sets
@dataclass
class _Family:
    key: str
    variants: dict[str, controllers.Controller]
    n_transient: int
    headline: str | None = None  # chosen later
    info: dict = field(default_factory=dict)


def passive_on_grid(plant: Plant, cfg: EvalConfig) -> tuple[float, ...]:
    """The passive-on tuning levels: ``cfg.currents``, else the plant's 8 levels (the quick protocol 2/8-6/8)."""
    if cfg.currents is not None:
        return tuple(float(i) for i in cfg.currents)
    levels = plant.passive_on_levels()
    return levels[1:6] if cfg.quick else levels


def _nn_family(key: str, cal: Calibration, inverse: MLPPolicy, reference: MLPPolicy, nt: int) -> _Family:
    return _Family(key, {
        "g_formula": controllers.NNMRC(g=cal.g_opt_formula, reference_policy=reference, inverse_policy=inverse),
        "g_exact": controllers.NNMRC(g=cal.g_opt_exact, reference_policy=reference, inverse_policy=inverse)}, nt)


def _families(cal: Calibration, frame: ShearFrame, inverse: MLPPolicy, reference: MLPPolicy,
              cfg: EvalConfig, plant: Plant) -> tuple[dict[str, _Family], dict[str, _Family]]:
    cf, ce = cal.c_opt_formula, cal.c_opt_exact
    gf, ge = cal.g_opt_formula, cal.g_opt_exact
    amp = cfg.amplitude
    nt, ntc = cfg.n_transient, cfg.n_transient_mr_const
    # the LQR weights are stated for the reference frame: a frame of s times its mass (and stiffness) has s times
    # the state cost and s^2 times the force cost for the same motion, so r / s gives it the same design
    r_scale = float(reference_frame().masses.sum() / frame.masses.sum())
    fam = {
        "passive_viscous": _Family("passive_viscous", {
            "c_formula": controllers.PassiveViscous(c=cf), "c_exact": controllers.PassiveViscous(c=ce)}, nt),
        "passive_off": _Family("passive_off", {
            plant.label(plant.off): controllers.ConstantCurrent(current=plant.off)}, ntc),
        "passive_on": _Family("passive_on", {
            plant.label(i): controllers.ConstantCurrent(current=i, name="passive_on")
            for i in passive_on_grid(plant, cfg)}, ntc),
        "mr_viscous": _Family("mr_viscous", {
            "c_formula": controllers.ViscousNNInverse(c=cf, inverse_policy=inverse),
            "c_exact": controllers.ViscousNNInverse(c=ce, inverse_policy=inverse)}, nt),
        "nn_mrc": _nn_family("nn_mrc", cal, inverse, reference, nt),
        "ideal_fns": _Family("ideal_fns", {
            "g_formula": controllers.IdealFNS(g=gf, amplitude=amp),
            "g_exact": controllers.IdealFNS(g=ge, amplitude=amp)}, nt),
        "exact_inverse_fns": _Family("exact_inverse_fns", {
            "g_formula": controllers.ExactInverseFNS(g=gf, amplitude=amp),
            "g_exact": controllers.ExactInverseFNS(g=ge, amplitude=amp),
            "g_formula_peak": controllers.ExactInverseFNS(g=gf, amplitude="peak")}, nt),
        "clipped_optimal": _Family("clipped_optimal", {
            f"r={r:g}": controllers.ClippedOptimal.lqr(frame, r=r * r_scale, weight=cfg.clip_weight, i_max=plant.on,
                                           i_min=plant.off)
            for r in cfg.clip_r}, nt),
    }
    diag = {
        "exact_inverse_viscous": _Family("exact_inverse_viscous", {
            "c_formula": controllers.ExactInverseViscous(c=cf)}, nt),
        "fns_nn_inverse": _Family("fns_nn_inverse", {
            "g_formula": controllers.FNSNNInverse(g=gf, amplitude=amp, inverse_policy=inverse),
            "g_exact": controllers.FNSNNInverse(g=ge, amplitude=amp, inverse_policy=inverse)}, nt),
    }
    diag["reference_exact_inverse"] = _Family("reference_exact_inverse", {
        "g_formula": controllers.ReferenceNNExactInverse(g=gf, reference_policy=reference),
        "g_exact": controllers.ReferenceNNExactInverse(g=ge, reference_policy=reference)}, nt)
    hist = policy_force_history(inverse)
    if hist is not None:  # the same networks with the inverse fed the other force history
        other = "desired" if hist == "measured" else "measured"
        alt = with_force_history(inverse, other)
        diag["nn_mrc_other_history"] = _Family("nn_mrc_other_history", {
            f"g_formula_{other}": controllers.NNMRC(g=gf, reference_policy=reference, inverse_policy=alt,
                                        name="nn_mrc_other_history"),
            f"g_exact_{other}": controllers.NNMRC(g=ge, reference_policy=reference, inverse_policy=alt,
                                      name="nn_mrc_other_history")}, nt, info={"force_history": other})
    return fam, diag


_RECORD = {"passive_viscous", "mr_viscous", "nn_mrc", "exact_inverse_fns", "ideal_fns"}


def _round(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _round(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_round(v) for v in d]
    if isinstance(d, np.ndarray):
        return _round(d.tolist())
    if isinstance(d, float | np.floating):
        return float(f"{float(d):.6g}") if math.isfinite(d) else None
    return d


def _as_pairs(inverse: MLPPolicy | Sequence[MLPPolicy],
              reference: MLPPolicy | Sequence[MLPPolicy]) -> list[tuple[MLPPolicy, MLPPolicy]]:
    inv = [inverse] if isinstance(inverse, MLPPolicy) else list(inverse)
    ref = [reference] if isinstance(reference, MLPPolicy) else list(reference)
    if not inv or len(inv) != len(ref):
        raise SysidError(f"{len(inv)} inverse and {len(ref)} reference networks: give them in pairs, paired in order "
                         f"(--inverse A B --reference A' B')")
    return list(zip(inv, ref, strict=True))


def _geomean(v) -> float:
    v = np.asarray(v, dtype=float)
    return float(np.exp(np.mean(np.log(v)))) if np.all(np.isfinite(v)) and np.all(v > 0) else math.inf


_RANDOM_KEYS = ("x1_rms", "x5_rms", "a1_rms", "a5_rms", "x1_max", "x5_max", "a1_max", "a5_max")


def _random_entry(rs: list[ScenarioResult], seeds: Sequence[int]) -> dict:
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


# ---------------------------------------------------------------------- evaluation
def evaluate(inverse: MLPPolicy | Sequence[MLPPolicy], reference: MLPPolicy | Sequence[MLPPolicy], *,
             config: EvalConfig | None = None, frame: ShearFrame | str | None = None,
             damper: Plant | ClassicBoucWen | SpencerBoucWen | str | None = None,
             plant_card: str | Path | None = None,
             log: Callable[[str], None] | None = None) -> tuple[dict, dict]:
    """Run the closed-loop protocol.

    Parameters
    ----------
    inverse, reference : MLPPolicy or sequence of MLPPolicy
        The inverse damper network(s) (``|xdot|, |f_des|`` lags -> current) and the F+NS reference network(s)
        (``x, xdot`` lags -> ``f_ref / g``), paired in order (networks trained with different seeds); the first
        pair is the headline. The controllers run at their sample rate (:func:`controller_dt`).
    config : EvalConfig, optional
    frame : ShearFrame or {"reference", "scaled"} or path, optional
        Default the reference frame; see :func:`sysid.control.frames.resolve_frame`.
    damper : Plant, ClassicBoucWen, SpencerBoucWen, "table1" or path, optional
        The plant; default Table 1 (0-2 A); a folder is read by :func:`sysid.control.plant.load_plant`.
    plant_card : path, optional
        Covariance source of the robustness study (:func:`plant_covariance`).
    log : callable, optional
        Progress messages.

    Returns
    -------
    results : dict
        The ``results.json`` content.
    responses : dict
        Recorded harmonic responses, sweep curves and robustness samples for the figures (not serialised).
    """
    cfg = config or EvalConfig()
    say = log or (lambda s: None)
    pairs = _as_pairs(inverse, reference)
    seeds = cfg.random_seeds()
    dts = {controller_dt(i, r) for i, r in pairs}
    if max(dts) - min(dts) > 1e-9 * max(dts):
        raise SysidError(f"the network pairs sample at different rates ({', '.join(f'{1 / d:g} Hz' for d in dts)}); "
                         f"the controller runs at one rate: give pairs trained at the same sample rate")
    plant = as_plant(damper)
    frame, frame_info = resolve_frame(frame, plant)
    covariance = plant_covariance(plant, plant_card) if cfg.robustness else None
    inverse0, reference0 = pairs[0]
    cl = ClosedLoop(frame, plant, dt=dts.pop())
    cal = calibrate(frame)
    fam, diag = _families(cal, frame, inverse0, reference0, cfg, plant)
    pairfam = {f"nn_mrc_pair{k + 1}": _nn_family(f"nn_mrc_pair{k + 1}", cal, inv, ref, cfg.n_transient)
               for k, (inv, ref) in enumerate(pairs) if k > 0}
    nn_keys = ["nn_mrc", *pairfam]
    timings: dict[str, float] = {}
    allf = {**fam, **diag, **pairfam}

    # ---- harmonic case
    t0 = time.perf_counter()
    exc = harmonic_case(frame, frame_info)
    scs, keys = [], []
    for fk, f in allf.items():
        for vk, c in f.variants.items():
            scs.append(harmonic_scenario(c, exc, n_transient=max(f.n_transient, 20), n_measure=cfg.n_measure,
                                         record=fk in _RECORD))
            keys.append((fk, vk))
    res = cl.run(scs, threads=cfg.threads)
    harm: dict[tuple[str, str], ScenarioResult] = dict(zip(keys, res, strict=True))
    timings["harmonic_s"] = time.perf_counter() - t0
    say(f"harmonic case: {len(scs)} scenarios in {timings['harmonic_s']:.1f} s")

    # ---- sweep
    t0 = time.perf_counter()
    exs = sweep(cl.omega1, cfg.sweep_ratios, n=cfg.n_sweep)
    ratios = np.array([e.omega / cl.omega1 for e in exs])
    scs, keys = [], []
    for fk, f in allf.items():
        for vk, c in f.variants.items():
            for j, e in enumerate(exs):
                scs.append(harmonic_scenario(c, e, n_transient=max(f.n_transient, 20), n_measure=cfg.n_measure))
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

    # ---- validation excitations: NN-MRC's gain is chosen on them (never on an acceptance case)
    t0 = time.perf_counter()
    vexc: list[tuple[str, Any]] = [(f"harmonic {r:g} f1", Harmonic(amplitude=exc.amplitude, omega=r * cl.omega1,
                                                                   phase=math.pi, name=f"validation_{r:g}"))
                                   for r in VALIDATION_RATIOS]
    vexc += [(f"random seed {s}", kanai_tajimi(VALIDATION_DURATION, cl.dt, seed=s, rms=cfg.random_rms))
             for s in VALIDATION_SEEDS]
    scs, keys = [], []
    for fk in nn_keys:
        for vk, c in allf[fk].variants.items():
            for lab, e in vexc:
                scs.append(harmonic_scenario(c, e, n_transient=cfg.n_transient, n_measure=cfg.n_measure)
                           if isinstance(e, Harmonic) else random_scenario(c, e, t_transient=cfg.random_transient))
                keys.append((fk, vk, lab))
    vres: dict[str, dict[str, dict[str, float]]] = {}
    for (fk, vk, lab), r in zip(keys, cl.run(scs, threads=cfg.threads), strict=True):
        m = r.metrics()
        vres.setdefault(fk, {}).setdefault(vk, {})[lab] = m["x5"] if "x5" in m else m["x5_rms"]
    selection_validation = {}
    for fk in nn_keys:
        score = {vk: _geomean(list(v.values())) for vk, v in vres[fk].items()}
        allf[fk].headline = min(score, key=lambda v: score[v])
        selection_validation[fk] = {"chosen": allf[fk].headline,
                                    "variants": {vk: {"x5": v, "geomean_x5": score[vk]} for vk, v in vres[fk].items()}}
    timings["validation_s"] = time.perf_counter() - t0
    say(f"validation (g of NN-MRC): {len(scs)} scenarios in {timings['validation_s']:.1f} s")

    # ---- headline choices
    def hx5(fk, vk):
        return harm[(fk, vk)].metrics()["x5"]

    def speak(fk, vk):
        return float(curves[(fk, vk)]["x5"].max())

    fam["passive_viscous"].headline = min(fam["passive_viscous"].variants, key=lambda v: hx5("passive_viscous", v))
    c_key = fam["passive_viscous"].headline
    fam["passive_off"].headline = plant.label(plant.off)
    fam["passive_on"].headline = min(fam["passive_on"].variants, key=lambda v: speak("passive_on", v))
    fam["mr_viscous"].headline = c_key
    fam["ideal_fns"].headline = min(("g_formula", "g_exact"), key=lambda v: hx5("ideal_fns", v))
    fam["exact_inverse_fns"].headline = min(("g_formula", "g_exact"), key=lambda v: hx5("exact_inverse_fns", v))
    fam["clipped_optimal"].headline = min(fam["clipped_optimal"].variants, key=lambda v: speak("clipped_optimal", v))
    diag["exact_inverse_viscous"].headline = "c_formula"
    diag["fns_nn_inverse"].headline = fam["nn_mrc"].headline
    diag["reference_exact_inverse"].headline = fam["nn_mrc"].headline
    if "nn_mrc_other_history" in diag:
        o = diag["nn_mrc_other_history"]
        o.headline = f"{fam['nn_mrc'].headline}_{o.info['force_history']}"

    # ---- random records
    t0 = time.perf_counter()
    recs = [kanai_tajimi(cfg.random_duration, cl.dt, seed=s, rms=cfg.random_rms) for s in seeds]
    scs, keys = [], []
    for fk, f in allf.items():
        vks = list(f.variants) if fk in ("passive_viscous", "passive_on") else [f.headline]
        for vk in vks:
            for j, rexc in enumerate(recs):
                scs.append(random_scenario(f.variants[vk], rexc, t_transient=cfg.random_transient))
                keys.append((fk, vk, j))
    rlist: dict[tuple[str, str], list[ScenarioResult]] = {}
    for (fk, vk, _j), r in zip(keys, cl.run(scs, threads=cfg.threads), strict=True):
        rlist.setdefault((fk, vk), []).append(r)
    rent = {k: _random_entry(v, seeds) for k, v in rlist.items()}
    timings["random_s"] = time.perf_counter() - t0
    say(f"random: {len(scs)} scenarios ({len(recs)} records of {cfg.random_duration:g} s) in "
        f"{timings['random_s']:.1f} s")

    # ---- assemble
    def harm_entry(fk, f):
        out = dict(harm[(fk, f.headline)].metrics())
        out["variant"] = f.headline
        out["variants"] = {vk: _brief(harm[(fk, vk)].metrics()) for vk in f.variants}
        return out

    def sweep_entry(fk, f):
        out = _sweep_summary(curves[(fk, f.headline)], ratios, cl.omega1)
        out["variant"] = f.headline
        out["variants"] = {vk: _sweep_summary(curves[(fk, vk)], ratios, cl.omega1, short=True) for vk in f.variants}
        return out

    def random_entry(fk, f):
        out = dict(rent[(fk, f.headline)])
        out["variant"] = f.headline
        if fk in ("passive_viscous", "passive_on"):
            out["variants"] = {vk: {k: rent[(fk, vk)][k] for k in ("x5_rms", "x5_rms_std", "a1_rms", "a5_rms")}
                               for vk in f.variants}
        return out

    results: dict[str, Any] = {
        "harmonic": {fk: harm_entry(fk, f) for fk, f in fam.items()},
        "sweep": {fk: sweep_entry(fk, f) for fk, f in fam.items()},
        "random": {fk: random_entry(fk, f) for fk, f in fam.items()},
        "diagnostics": {
            fk: {"harmonic": harm_entry(fk, f), "sweep": sweep_entry(fk, f), "random": random_entry(fk, f), **f.info}
            for fk, f in diag.items()
        },
    }
    # the best passive damper on the random case (any calibration, any constant current, off)
    cands = [(fk, vk) for fk in ("passive_viscous", "passive_on", "passive_off") for vk in fam[fk].variants]
    bfk, bvk = min(cands, key=lambda kv: rent[kv]["x5_rms"])
    results["random_best_passive"] = {"controller": bfk, "variant": bvk, **{
        k: rent[(bfk, bvk)][k] for k in ("x5_rms", "x5_rms_std", "a1_rms", "a5_rms")}}
    ex_r = [r.metrics()["x5_rms"] for r in rlist[("exact_inverse_fns", fam["exact_inverse_fns"].headline)]]
    nn_r = [r.metrics()["x5_rms"] for r in rlist[("nn_mrc", fam["nn_mrc"].headline)]]
    q = np.array(nn_r) / np.array(ex_r)
    results["random"]["nn_mrc"]["vs_exact_inverse"] = {
        "ratio_mean": float(q.mean()), "ratio_std": float(q.std(ddof=1)) if q.size > 1 else 0.0,
        "ratios": q.tolist(), "note": "per record x5 RMS of nn_mrc / exact_inverse_fns (paired on the same record)"}
    # the constant current best on the harmonic case (beside passive-on, tuned on the sweep peak)
    bc = min(fam["passive_on"].variants, key=lambda v: hx5("passive_on", v))
    mb = harm[("passive_on", bc)].metrics()
    results["harmonic_best_constant"] = {"variant": bc, "x5": mb["x5"], "a1": mb["a1"], "a5": mb["a5"],
                                         "sweep_x5_peak": speak("passive_on", bc),
                                         "random_x5_rms": rent[("passive_on", bc)]["x5_rms"]}
    results["diagnostics"]["reference_network"] = _reference_net_check(harm[("nn_mrc", fam["nn_mrc"].headline)],
                                                                       fam["nn_mrc"].variants[fam["nn_mrc"].headline],
                                                                       cl.omega1)
    results["pairs"] = _pairs_summary(pairs, nn_keys, allf, harm, curves, rent, results, speak)
    results["calibration"] = _calibration_dict(cal, cl)
    rob_protocol = None
    robust_samples = None
    if cfg.robustness:
        from sysid.evaluate.robustness import run_robustness

        t0 = time.perf_counter()
        heads = {k: fam[k].variants[fam[k].headline] for k in ("nn_mrc", "exact_inverse_fns", "clipped_optimal",
                                                               "passive_on", "passive_viscous")}
        ntr = {k: max(fam[k].n_transient, 20) for k in heads}
        visc = min(v["x5"] for v in results["harmonic"]["passive_viscous"]["variants"].values())
        summary, robust_samples, rob_protocol = run_robustness(
            cl, heads, exc, n_transient=ntr, n_measure=cfg.n_measure, viscous_x5=visc, covariance=covariance,
            config=cfg.robustness_config(), threads=cfg.threads, log=say)
        rob_protocol["variants"] = {k: fam[k].headline for k in heads}
        results["robustness"] = summary
        timings["robustness_s"] = time.perf_counter() - t0
    results["acceptance"] = acceptance(results)
    results["reference_checks"] = (_reference_checks(results) if _is_reference_case(plant, frame) else
                                   {"note": "docs/method.md section 6 values apply to the Table 1 damper on the "
                                            "reference frame only; not applicable to this plant and frame"})
    results["paper"] = PAPER_TABLE
    results["protocol"] = {
        "harmonic": {"base_displacement_m": exc.base_displacement, "omega_rad_s": exc.omega,
                     "accel_amplitude_m_s2": exc.amplitude, "frequency_ratio": exc.omega / cl.omega1,
                     "n_transient": cfg.n_transient, "n_transient_mr_const": cfg.n_transient_mr_const,
                     "n_measure": cfg.n_measure},
        "sweep": {"ratios": ratios.tolist(), "freq_hz": (ratios * cl.omega1 / (2 * np.pi)).tolist(),
                  "amplitude": "constant base acceleration", "accel_amplitude_m_s2": exs[0].amplitude},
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
        "selection": {
            "passive_viscous": "lower harmonic x5 of c_formula / c_exact",
            "passive_on": "lowest sweep-peak x5 over the current grid",
            "mr_viscous": "the c of passive_viscous",
            "ideal_fns": "lower harmonic x5 of g_formula / g_exact",
            "exact_inverse_fns": "lower harmonic x5 of g_formula / g_exact (energy amplitude estimate)",
            "nn_mrc": "lower geometric mean of x5 over the validation excitations, g_formula / g_exact",
            "clipped_optimal": f"lowest sweep-peak x5 over the LQR weights ({cfg.clip_weight} weighting)",
        },
    }
    if rob_protocol is not None:
        results["protocol"]["robustness"] = rob_protocol
    results["meta"] = {
        "config": asdict(cfg),
        "inverse": inverse0.describe(),
        "reference": reference0.describe(),
        "timings_s": timings,
    }
    responses = {
        "harmonic": {f"{fk}/{vk}": r for (fk, vk), r in harm.items() if r.response is not None},
        "headline": {fk: f.headline for fk, f in {**fam, **diag}.items()},
        "curves": {f"{fk}/{vk}": c for (fk, vk), c in curves.items() if fk in fam or fk in diag},
        "ratios": ratios,
        "passive_on_grid": {vk: speak("passive_on", vk) for vk in fam["passive_on"].variants},
        "command_unit": plant.command_unit,
        "clipped_grid": {vk: speak("clipped_optimal", vk) for vk in fam["clipped_optimal"].variants},
        "omega1": cl.omega1,
        "g": fam["nn_mrc"].variants[fam["nn_mrc"].headline].g,
        "robustness": robust_samples,
    }
    return _round(results), responses


def _min_distance(vr: Sequence[float], h: float, sweep_ratios: np.ndarray) -> float:
    """Smallest relative distance |r_v / r_a - 1| of the validation ratios to the acceptance frequencies: this
    run's harmonic case and sweep, and those of both protocols on the reference frame."""
    acc = np.array([h, *np.asarray(sweep_ratios, dtype=float), *acceptance_frequency_ratios()])
    return float(min(abs(v / a - 1.0) for v in vr for a in acc))


def _pairs_summary(pairs, nn_keys, allf, harm, curves, rent, results, speak) -> dict:
    """NN-MRC with every network pair: its headline numbers and their spread."""
    rows = []
    for k, (fk, (inv, ref)) in enumerate(zip(nn_keys, pairs, strict=True)):
        vk = allf[fk].headline
        m = harm[(fk, vk)].metrics()
        rows.append({"pair": k + 1, "inverse": inv.describe(), "reference": ref.describe(), "variant": vk,
                     "x1": m["x1"], "x5": m["x5"], "a1": m["a1"], "a5": m["a5"], "x5_spread": m["x5_spread"],
                     "sweep_x5_peak": speak(fk, vk), "random_x5_rms": rent[(fk, vk)]["x5_rms"],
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


def _calibration_dict(cal: Calibration, cl: ClosedLoop) -> dict:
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


def _reference_net_check(r: ScenarioResult, ctl: controllers.NNMRC, omega1: float) -> dict:
    """Reference-network force vs the ideal F+NS law on the NN-MRC's own trajectory (measured window)."""
    if r.response is None:
        return {}
    net, ideal = law_forces(r, ctl.g, omega1)
    ideal_rms = float(np.sqrt(np.mean(ideal**2)))
    err = float(np.sqrt(np.mean((net - ideal) ** 2)) / max(ideal_rms, 1e-12))
    return {"error_rel_rms": err, "ideal_force_rms": ideal_rms, "network_force_rms": float(np.sqrt(np.mean(net**2))),
            "note": "reference network output x g vs (g/2)(Ahat sgn(v) - x), Ahat = sqrt(x^2 + (v/omega1)^2), "
                    "on the NN-MRC harmonic trajectory"}


def _is_reference_case(plant: Plant, frame: ShearFrame) -> bool:
    """Whether the docs/method.md section 6 values apply: the Table 1 damper on the reference frame."""
    ref = reference_frame()
    return (plant.source == "table1" and plant.model.to_dict() == ClassicBoucWen.table1().to_dict()
            and plant.command_range == Plant.table1().command_range and frame.n == ref.n
            and np.array_equal(frame.masses, ref.masses) and np.array_equal(frame.stiffnesses, ref.stiffnesses)
            and frame.damping_ratio == ref.damping_ratio and frame.damping == ref.damping
            and frame.damper_storey == ref.damper_storey)


def _reference_checks(res: dict) -> dict:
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


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see :mod:`sysid.evaluate.__main__`)."""
    from sysid.evaluate._cli import main as _main

    return _main(argv)

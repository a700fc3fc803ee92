"""The robustness study of ``python -m sysid.evaluate --robustness``: each controller, networks fixed, against
plants and loops it was not built for (docs/method.md section 6).

Measure: the harmonic case's top-floor ``x5`` (cycle-peak RMS ``J``) of each sample divided by the nominal
best passive viscous damper's (the acceptance's reference). Per scenario and controller the study reports the
number of samples ``n``, the 5th, 50th and 95th percentiles of the ratio and the share of samples below 1
(``share_below_viscous``) and at or below 0.85 (``share_at_or_below_085``).

Scenarios (:data:`SCENARIOS`; every controller sees the same plants and noise draws):

``mismatch``
    ``n_plants`` plants drawn from the plant card's parameter covariance
    (:class:`~sysid.control.mismatch.CardCovariance`; for the paper's Table 1 damper the covariance of the
    classic fit to the data Table 1 generated, ``reports/bouc-wen-rotary_mr``, or ``--plant-card DIR``).
``drift``
    ``n_plants`` plants with the yield force and the viscous terms scaled by independent factors uniform in
    0.8-1.2 and eta by ``2^U(-1, 1)`` (:func:`~sysid.control.mismatch.draw_drift`).
``noise_1pct``, ``noise_3pct``, ``noise_5pct``
    ``n_noise`` seeds of white sensor noise of 1, 3, 5% of each measured channel's RMS in the controller's own
    nominal run (:class:`~sysid.control.imperfections.Imperfections`); a controller that reads no sensor
    (passive-on's constant current) gets one run.
``delay_1``, ``delay_2``, ``delay_3``
    The command applied 1, 2, 3 controller samples after it was computed (deterministic: one run).
``driver``
    A first-order current driver of corner ``driver_hz`` before the damper's own filter (one run).
``realistic``
    All at once: ``n_plants`` samples, each a mismatch plant (its own draws), 2% sensor noise (its own seed),
    a 1-sample delay and the driver.

The controllers studied are :data:`CONTROLLERS` and, in an evaluation with loop-tuned networks, NN-MRC with them
(``nn_mrc_tuned``, right after NN-MRC; :func:`studied`).

The ideal passive viscous damper has no sensor, command or MR damper: it is not affected (one sample, ratio 1).
The controllers keep the nominal model: the exact inverse solves the identified model (with the plant's true
hysteretic state), the networks and gains are those of the nominal evaluation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.control.controllers import Controller
from sysid.control.excitation import Harmonic
from sysid.control.imperfections import Imperfections
from sysid.control.mismatch import CardCovariance, draw_drift
from sysid.control.registry import entries
from sysid.control.simulate import ClosedLoop, harmonic_scenario

__all__ = ["CONTROLLERS", "SCENARIOS", "RobustnessConfig", "RobustnessPlan", "plan_robustness", "run_robustness",
           "studied", "summarise"]

#: scenario keys, in report order
SCENARIOS = ("mismatch", "drift", "noise_1pct", "noise_3pct", "noise_5pct", "delay_1", "delay_2", "delay_3", "driver",
             "realistic")
#: controllers of the study (result keys of the evaluation): the registry's entries with a place in it, in order
CONTROLLERS = tuple(e.key for e in sorted((e for e in entries() if e.robustness is not None),
                                          key=lambda e: e.robustness))
#: the same with the entries realised with the loop-tuned networks (studied when a run has them)
_WITH_TUNED = tuple(e.key for e in sorted((e for e in entries(tuned=True) if e.robustness is not None),
                                          key=lambda e: e.robustness))


def studied(controllers: Iterable[str]) -> tuple[str, ...]:
    """The controllers of the study for the result keys ``controllers`` of a run: every one of
    :data:`CONTROLLERS`, and those realised with the loop-tuned networks that are in ``controllers``, in the
    study's order."""
    have = set(controllers)
    return tuple(k for k in _WITH_TUNED if k in CONTROLLERS or k in have)
_NOISE = {"noise_1pct": 0.01, "noise_3pct": 0.03, "noise_5pct": 0.05}
_DELAY = {"delay_1": 1, "delay_2": 2, "delay_3": 3}


@dataclass(frozen=True)
class RobustnessConfig:
    """Settings of the study (module docstring).

    Parameters
    ----------
    n_plants : int
        Plants of ``mismatch``, ``drift`` and samples of ``realistic`` (200 in the full run, 50 quick).
    n_noise : int
        Noise seeds of each noise level.
    driver_hz : float
        Corner frequency of the current driver [Hz] of ``driver`` and ``realistic``.
    drift_yield, drift_viscous : float
        Half-widths of the uniform drift factors of the yield force and the viscous terms [-].
    drift_eta : float
        Largest factor on eta (``eta x drift_eta^U(-1, 1)``).
    realistic_noise : float
        Sensor noise of ``realistic`` [fraction of each channel's nominal RMS].
    realistic_delay : int
        Computation delay of ``realistic`` [controller samples].
    seed : int
        Seed of every draw (plants, noise).
    """

    n_plants: int = 200
    n_noise: int = 20
    driver_hz: float = 20.0
    drift_yield: float = 0.2
    drift_viscous: float = 0.2
    drift_eta: float = 2.0
    realistic_noise: float = 0.02
    realistic_delay: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.n_plants) < 1 or int(self.n_noise) < 1:
            raise DataError(f"robustness: n_plants = {self.n_plants}, n_noise = {self.n_noise}; need at least 1 each")
        if not (self.driver_hz > 0):
            raise DataError(f"robustness: driver_hz = {self.driver_hz}; the driver's corner frequency must be > 0 Hz")

    @classmethod
    def make(cls, quick: bool = False, **kw: Any) -> RobustnessConfig:
        """Full (200 plants, 20 noise seeds) or quick (50, 10) defaults, with overrides."""
        base: dict[str, Any] = dict(n_plants=50, n_noise=10) if quick else {}
        base.update(kw)
        return cls(**base)


def summarise(ratios: np.ndarray) -> dict[str, Any]:
    """``n``, 5/50/95th percentiles (linear interpolation) and the shares below 1 and at or below 0.85."""
    r = np.asarray(ratios, dtype=float)
    ok = np.isfinite(r)
    if not ok.all():  # a diverging loop counts as a failure, not as a missing sample
        r = np.where(ok, r, np.inf)
    p5, p50, p95 = (float(np.percentile(r, q)) if np.isfinite(r).all() else float(np.nanpercentile(
        np.where(np.isfinite(r), r, np.nan), q)) for q in (5, 50, 95))
    return {"n": int(r.size), "p5": p5, "p50": p50, "p95": p95, "share_below_viscous": float(np.mean(r < 1.0)),
            "share_at_or_below_085": float(np.mean(r <= 0.85)), "n_diverged": int((~ok).sum())}


def _unaffected(controller: Controller) -> bool:
    """An ideal passive device (no sensor, no command, no MR damper): nothing the study varies reaches it."""
    return not controller.uses_damper and not controller.reads_sensors


def _seeds(rng: np.random.Generator, n: int) -> list[int]:
    return [int(s) for s in rng.integers(0, 2**53, size=n)]


@dataclass
class RobustnessPlan:
    """The scenarios of a study and what each one is (:func:`plan_robustness`).

    Attributes
    ----------
    scenarios : list of Scenario
        One per (scenario key, sample, simulated controller), ready for :meth:`ClosedLoop.run`.
    keys : list of (str, str, str)
        ``(scenario, controller, sample label)`` of each.
    nominal : dict
        Controller key -> its nominal ScenarioResult (the channel RMS of its noise).
    clipped : dict
        Draws clipped to the card's bounds, per plant set.
    """

    scenarios: list
    keys: list
    nominal: dict
    clipped: dict


def plan_robustness(loop: ClosedLoop, controllers: dict[str, Controller], excitation: Harmonic, *,
                    n_transient: dict[str, int], n_measure: int, covariance: CardCovariance,
                    config: RobustnessConfig | None = None, threads: int | None = None) -> RobustnessPlan:
    """Draw the plants and noise seeds and build every scenario of the study (parameters: :func:`run_robustness`).

    Runs the controllers' nominal harmonic cases (their channel RMS scales the sensor noise).
    """
    cfg = config or RobustnessConfig()
    missing = [k for k in CONTROLLERS if k not in controllers]
    if missing:
        raise DataError(f"robustness: no controller for {', '.join(missing)}")
    model = loop.damper
    sim = [k for k in studied(controllers) if not _unaffected(controllers[k])]
    ss = np.random.SeedSequence(int(cfg.seed))
    r_mis, r_drift, r_noise, r_real_pl, r_real_noise = (np.random.default_rng(s) for s in ss.spawn(5))
    n = int(cfg.n_plants)
    mis_plants, mis_clipped = covariance.draw(n, r_mis, around=model)
    drift = draw_drift(model, n, r_drift, yield_range=cfg.drift_yield, viscous_range=cfg.drift_viscous,
                       eta_factor=cfg.drift_eta)
    real_plants, real_clipped = covariance.draw(n, r_real_pl, around=model)
    noise_seeds = {s: _seeds(r_noise, int(cfg.n_noise)) for s in _NOISE}
    real_seeds = _seeds(r_real_noise, n)

    def hs(key, **kw):
        return harmonic_scenario(controllers[key], excitation, n_transient=n_transient[key], n_measure=n_measure,
                                 **kw)

    # the nominal runs (their channel RMS scales the noise)
    nominal = dict(zip(sim, loop.run([hs(k) for k in sim], threads=threads), strict=True))
    rms = {k: r.channel_rms for k, r in nominal.items()}
    keys: list[tuple[str, str, str]] = []
    scs = []

    def add(scen, label, key, **kw):
        keys.append((scen, key, label))
        scs.append(hs(key, **kw))

    for k in sim:
        for j, p in enumerate(mis_plants):
            add("mismatch", f"draw {j}", k, plant=p)
        for p, f in drift:
            add("drift", f"yield x{f.yield_force:.3f}, viscous x{f.viscous:.3f}, eta x{f.eta:.3f}", k, plant=p)
        for scen, level in _NOISE.items():
            # a controller that reads no sensor (a constant command) gets one run: the noise cannot reach it
            for sd in noise_seeds[scen] if controllers[k].reads_sensors else noise_seeds[scen][:1]:
                add(scen, f"seed {sd}" if controllers[k].reads_sensors else f"seed {sd} (reads no sensor: one run)",
                    k, imperfections=Imperfections.relative(level, rms[k], seed=sd))
        for scen, d in _DELAY.items():
            add(scen, f"{d} samples", k, imperfections=Imperfections(delay=d))
        add("driver", f"{cfg.driver_hz:g} Hz", k, imperfections=Imperfections(driver_hz=cfg.driver_hz))
        for j, (p, sd) in enumerate(zip(real_plants, real_seeds, strict=True)):
            add("realistic", f"draw {j}, seed {sd}", k, plant=p,
                imperfections=Imperfections.relative(cfg.realistic_noise, rms[k], delay=cfg.realistic_delay,
                                                     driver_hz=cfg.driver_hz, seed=sd))
    return RobustnessPlan(scs, keys, nominal, {"mismatch": mis_clipped, "realistic": real_clipped})


def run_robustness(loop: ClosedLoop, controllers: dict[str, Controller], excitation: Harmonic, *,
                   n_transient: dict[str, int], n_measure: int, viscous_x5: float, covariance: CardCovariance,
                   config: RobustnessConfig | None = None, threads: int | None = None,
                   log: Callable[[str], None] | None = None) -> tuple[dict, dict, dict]:
    """Run the study on the harmonic case.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal loop (frame, plant = the controllers' model, controller rate).
    controllers : dict
        Result key -> the headline controller of the evaluation (every key of :data:`CONTROLLERS`; a studied
        entry of the loop-tuned networks, ``nn_mrc_tuned``, is studied too when present: :func:`studied`).
    excitation : Harmonic
        The harmonic case.
    n_transient : dict
        Transient cycles per controller key; ``n_measure`` measured cycles.
    viscous_x5 : float
        Nominal best passive viscous x5 [m] (the ratio's denominator).
    covariance : CardCovariance
        Source of the ``mismatch`` and ``realistic`` plants.
    config : RobustnessConfig, optional
    threads : int, optional
        numba threads (the kernel's prange over the scenarios).
    log : callable, optional

    Returns
    -------
    summary : dict
        ``summary[scenario][controller] = {"n", "p5", "p50", "p95", "share_below_viscous", ...}``.
    samples : dict
        ``samples[scenario][controller]``: per-sample ``x5`` [m] and ``ratio`` arrays and the sample labels.
    protocol : dict
        The settings, the covariance source, the nominal runs and the timing.
    """
    cfg = config or RobustnessConfig()
    say = log or (lambda s: None)
    t_start = time.perf_counter()
    plan = plan_robustness(loop, controllers, excitation, n_transient=n_transient, n_measure=n_measure,
                           covariance=covariance, config=cfg, threads=threads)
    scs, nominal = plan.scenarios, plan.nominal
    rms = {k: r.channel_rms for k, r in nominal.items()}
    n = int(cfg.n_plants)
    t0 = time.perf_counter()
    res = loop.run(scs, threads=threads)
    t_sim = time.perf_counter() - t0
    say(f"robustness: {len(scs)} scenarios ({sum(s.duration for s in scs):.0f} s simulated) in {t_sim:.1f} s")
    keys = studied(controllers)
    x5: dict[str, dict[str, list]] = {s: {k: [] for k in keys} for s in SCENARIOS}
    labels: dict[str, dict[str, list]] = {s: {k: [] for k in keys} for s in SCENARIOS}
    for (scen, key, lab), r in zip(plan.keys, res, strict=True):
        x5[scen][key].append(r.metrics()["x5"])
        labels[scen][key].append(lab)
    summary: dict[str, dict[str, Any]] = {}
    samples: dict[str, dict[str, Any]] = {}
    for scen in SCENARIOS:
        summary[scen], samples[scen] = {}, {}
        for k in keys:
            if _unaffected(controllers[k]):
                xs = np.array([viscous_x5])
                labs = ["not affected (ideal passive device)"]
            else:
                xs = np.array(x5[scen][k], dtype=float)
                labs = labels[scen][k]
            ratio = xs / viscous_x5
            summary[scen][k] = summarise(ratio)
            samples[scen][k] = {"x5": xs, "ratio": ratio, "labels": labs}
    protocol = {
        "config": asdict(cfg),
        "measure": "harmonic-case x5 (cycle-peak RMS) / nominal best passive viscous x5",
        "viscous_x5_m": viscous_x5,
        "covariance": covariance.to_dict(),
        "mismatch_draws_clipped": plan.clipped["mismatch"],
        "realistic_draws_clipped": plan.clipped["realistic"],
        "scenarios": {
            "mismatch": f"{n} plants drawn from the card's fit-parameter covariance",
            "drift": (f"{n} plants: yield force x U({1 - cfg.drift_yield:g}, {1 + cfg.drift_yield:g}), viscous terms x "
                      f"U({1 - cfg.drift_viscous:g}, {1 + cfg.drift_viscous:g}), eta x {cfg.drift_eta:g}^U(-1, 1)"),
            **{s: f"{cfg.n_noise} seeds of white sensor noise, {100 * v:g}% of each channel's nominal RMS"
               for s, v in _NOISE.items()},
            **{s: f"the command applied {d} controller sample(s) late" for s, d in _DELAY.items()},
            "driver": f"first-order current driver, corner {cfg.driver_hz:g} Hz "
                      f"(time constant {1e3 / (2 * math.pi * cfg.driver_hz):.1f} ms)",
            "realistic": (f"{n} samples: a mismatch plant, {100 * cfg.realistic_noise:g}% sensor noise, "
                          f"{cfg.realistic_delay}-sample delay, {cfg.driver_hz:g} Hz driver"),
        },
        "nominal_x5_m": {k: r.metrics()["x5"] for k, r in nominal.items()},
        "nominal_channel_rms": {k: {"x_m": float(v[0]), "v_m_s": float(v[1]), "f_N": float(v[2])}
                                for k, v in rms.items()},
        "n_scenarios": len(scs),
        "seconds": time.perf_counter() - t_start,
        "simulation_seconds": t_sim,
    }
    return summary, samples, protocol

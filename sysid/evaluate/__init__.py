"""Closed-loop evaluation of the semi-active controllers (``python -m sysid.evaluate``).

Runs the protocol of docs/method.md section 6 and writes ``results.json``, ``table.md``, ``README.md`` and
figures. By default on the reference frame with the paper's Table 1 MR damper; ``--damper DIR`` puts any joint
Bouc-Wen fit (classic or Spencer, ``python -m sysid.fit bouc-wen``) in the loop as the plant, with its command
range (:mod:`sysid.control.plant`), and ``--frame reference|scaled|FILE`` chooses the frame
(:mod:`sysid.control.frames`; ``scaled`` sizes the reference frame for the damper). The controllers run at the
networks' sample rate (1 kHz when the networks state none; all networks must agree).

Controllers (result keys; every one is an entry of :data:`sysid.control.registry.REGISTRY`, which gives its
variants, its headline rule and its place in the report and the robustness study)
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
``nn_mrc_tuned``        NN-MRC with the loop-tuned networks (only when they are given, below); the ``g`` of
                        ``nn_mrc``
``ideal_fns``           ideal F+NS force, both calibrated ``g``; headline: lower harmonic ``x5``
``exact_inverse_fns``   MR damper + exact Bouc-Wen inverse tracking F+NS, both ``g``; headline: lower
                        harmonic ``x5``
``clipped_optimal``     Dyke et al. (1996) clipped-optimal control, LQR weight ``r`` tuned by a grid for the
                        lowest sweep-peak ``x5``
``lyapunov``            Lyapunov on/off control (Leitmann 1994), ``i = i_max H(-s^T P B f)``, ``A^T P + P A = -Q``
                        with ``Q`` the frame's energy; one design
``decentralised_bang_bang``  McClamroch & Gavin (1995): on when ``f`` has the sign of the damper's absolute
                        velocity (floor 1 plus the ground for the reference frame); no tuning
``max_energy_dissipation``  Jansen & Dyke (2000): on while the damper dissipates, ``H(f xdot_d)``; no tuning
``modulated_friction``  Inaudi (1997) modulated homogeneous friction ``g |x_d(t_r)| sgn(xdot_d)`` by the Heaviside
                        rule; ``g`` the F+NS gains and their halves, headline: lowest sweep-peak ``x5``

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

Loop-tuned networks (the NN-MRC pairs fine-tuned on the closed-loop response, the same architecture;
``--tuned-inverse DIR [DIR ...] --tuned-reference DIR [DIR ...]``, paired in order; ``tuned_pairs`` here) add
``nn_mrc_tuned``: the NN-MRC controller with the tuned pair, at the ``g`` NN-MRC chose (of the same pair), in
every table, figure, stress case and robustness scenario NN-MRC is in, with ``nn_mrc_tuned_pair{k}`` and
``pairs_tuned`` for further tuned pairs. The acceptance criteria are evaluated for it too and reported apart
(``acceptance_tuned``); NN-MRC's ``acceptance`` is the same with and without them. Without tuned networks
nothing of it is run or written.

The package: :mod:`~sysid.evaluate.protocol` (settings, inputs and the cases run),
:mod:`~sysid.evaluate.families` (the registry's entries in this run and their headline rules),
:mod:`~sysid.evaluate.summary` (``results.json``), :mod:`~sysid.evaluate.acceptance`,
:mod:`~sysid.evaluate.robustness` and the report. A registry entry off the default set (``evaluated=False``;
every entry of the bundled registry is in it, ``nn_mrc_tuned`` when tuned networks are given) is run with
``include=(key,)`` / ``--include KEY``.

Use :func:`evaluate` from Python or the CLI::

    python -m sysid.evaluate --inverse models/inverse --reference models/reference --out reports/closed-loop
    python -m sysid.evaluate ... --damper reports/bouc-wen-utfsm_mts --frame scaled
    python -m sysid.evaluate --inverse a/inv b/inv --reference a/ref b/ref --robustness --out reports/closed-loop
    python -m sysid.evaluate --inverse a/inv --reference a/ref --tuned-inverse t/inverse/model \
        --tuned-reference t/reference/model --out reports/closed-loop
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from sysid.control.calibration import calibrate
from sysid.control.frames import harmonic_case, resolve_frame
from sysid.control.plant import Plant, as_plant
from sysid.control.policy import MLPPolicy
from sysid.control.registry import entries
from sysid.control.simulate import ClosedLoop
from sysid.control.structure import ShearFrame
from sysid.design.validation import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD
from sysid.evaluate.acceptance import ACCELERATION_NOTE, PAPER_TABLE, TUNED, acceptance
from sysid.evaluate.families import build_families, choose_headlines
from sysid.evaluate.protocol import (
    DEFAULT_PLANT_CARD,
    EvalConfig,
    acceptance_frequency_ratios,
    as_pairs,
    as_tuned_pairs,
    controller_dt,
    load_models,
    pairs_dt,
    passive_on_grid,
    plant_covariance,
    resolve_plant_card,
    run_harmonic,
    run_random,
    run_sweep,
    run_validation,
)
from sysid.evaluate.stress import run_stress, run_unidentified, stress_cases
from sysid.evaluate.summary import (
    REFERENCE_X5,
    Runs,
    calibration_record,
    case_results,
    comparisons,
    is_reference_case,
    pair_keys,
    pairs_summary,
    protocol_record,
    random_entry,
    reference_checks,
    responses,
    round_floats,
)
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
    "passive_on_grid",
    "plant_covariance",
    "resolve_plant_card",
]

#: result keys of the controllers of the default protocol, in report order (the registry's main entries)
CONTROLLER_KEYS = tuple(e.key for e in entries(family="main"))


def evaluate(inverse: MLPPolicy | Sequence[MLPPolicy], reference: MLPPolicy | Sequence[MLPPolicy], *,
             config: EvalConfig | None = None, frame: ShearFrame | str | None = None,
             damper: Plant | ClassicBoucWen | SpencerBoucWen | str | None = None,
             plant_card: str | Path | None = None, include: Sequence[str] = (),
             ground_motions: Sequence[Any] = (),
             tuned_pairs: Sequence[tuple[MLPPolicy, MLPPolicy]] | None = None,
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
    include : sequence of str
        Registry entries off the default set (``evaluated=False``) to run too.
    ground_motions : sequence of GroundMotion
        Recorded ground motions (:func:`sysid.data.ground_motion.read_ground_motion`) added to the stress cases.
    tuned_pairs : sequence of (MLPPolicy, MLPPolicy), optional
        Loop-tuned network pairs, ``(inverse, reference)`` each (as :func:`load_models` returns them), paired in
        order: ``nn_mrc_tuned`` (the NN-MRC controller with the first, at NN-MRC's ``g`` and ``i_max``) beside
        NN-MRC, ``nn_mrc_tuned_pair{k}`` and ``results["pairs_tuned"]`` for the others, and the acceptance
        criteria for it under ``results["acceptance_tuned"]``. They must sample at the rate of ``inverse`` and
        ``reference``. None or empty: none (the results are those of a run without them).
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
    pairs = as_pairs(inverse, reference)
    tuned = as_tuned_pairs(tuned_pairs)
    seeds = cfg.random_seeds()
    dt = pairs_dt(pairs + tuned)
    plant = as_plant(damper)
    frame, frame_info = resolve_frame(frame, plant)
    covariance = plant_covariance(plant, plant_card) if cfg.robustness else None
    cl = ClosedLoop(frame, plant, dt=dt)
    cal = calibrate(frame)
    fam, diag, pairfam = build_families(cal, frame, plant, pairs, cfg, passive_on_grid(plant, cfg), include, dt=dt,
                                        tuned_pairs=tuned)
    allf = {**fam, **diag, **pairfam}
    timings: dict[str, float] = {}
    exc = harmonic_case(frame, frame_info)
    harm = run_harmonic(cl, allf, exc, cfg, timings, say)
    exs, ratios, curves = run_sweep(cl, allf, cfg, timings, say)
    # the validation excitations choose NN-MRC's gain (never an acceptance case), then every other headline
    selection_validation = run_validation(cl, allf, exc, cfg, timings, say)
    runs = Runs(harm, curves, ratios, {}, {}, cl.omega1)
    choose_headlines(allf, runs.hx5, runs.speak)
    runs.rlist = run_random(cl, allf, seeds, cfg, timings, say)
    runs.rent = {k: random_entry(v, seeds) for k, v in runs.rlist.items()}
    stress = (run_stress(cl, fam, stress_cases(cl, cfg, ground_motions), cfg, timings, say)
              if cfg.stress or ground_motions else None)

    results = case_results(runs, fam, diag)
    comparisons(results, runs, fam)
    results["pairs"] = pairs_summary(pairs, pair_keys(allf, "nn_mrc"), allf, runs)
    if TUNED in fam:
        results["pairs_tuned"] = pairs_summary(tuned, pair_keys(allf, TUNED), allf, runs)
    results["calibration"] = calibration_record(cal, cl)
    rob_protocol, robust_samples = (_robustness(results, cl, fam, exc, cfg, covariance, timings, say)
                                    if cfg.robustness else (None, None))
    if stress is not None:
        results["stress"] = stress
    unident = run_unidentified(cl, fam, exc, cfg, timings, say)
    if unident is not None:
        results["unidentified_dynamics"] = unident
    results["acceptance"] = acceptance(results)
    if TUNED in fam:
        results["acceptance_tuned"] = acceptance(results, controller=TUNED)
    results["reference_checks"] = (reference_checks(results) if is_reference_case(plant, frame) else
                                   {"note": "docs/method.md section 6 values apply to the Table 1 damper on the "
                                            "reference frame only; not applicable to this plant and frame"})
    results["paper"] = PAPER_TABLE
    results["protocol"] = protocol_record(cfg, cl, plant, frame_info, exc, exs[0].amplitude, runs, seeds,
                                          selection_validation, fam)
    if rob_protocol is not None:
        results["protocol"]["robustness"] = rob_protocol
    results["meta"] = {
        "config": asdict(cfg),
        "inverse": pairs[0][0].describe(),
        "reference": pairs[0][1].describe(),
        **({"tuned_inverse": tuned[0][0].describe(), "tuned_reference": tuned[0][1].describe()} if tuned else {}),
        "timings_s": timings,
    }
    return round_floats(results), responses(runs, fam, diag, plant, robust_samples)


def _robustness(results: dict[str, Any], cl: ClosedLoop, fam: dict, exc, cfg: EvalConfig, covariance,
                timings: dict[str, float], say: Callable[[str], None]) -> tuple[dict, dict]:
    """Run the robustness study on the headline controllers of the registry's studied entries; adds
    ``results["robustness"]`` and returns the study's protocol record and samples."""
    from sysid.evaluate.robustness import run_robustness, studied

    t0 = time.perf_counter()
    heads = {k: fam[k].variants[fam[k].headline] for k in studied(fam)}
    ntr = {k: max(fam[k].n_transient, 20) for k in heads}
    visc = min(v["x5"] for v in results["harmonic"]["passive_viscous"]["variants"].values())
    summary, samples, protocol = run_robustness(
        cl, heads, exc, n_transient=ntr, n_measure=cfg.n_measure, viscous_x5=visc, covariance=covariance,
        config=cfg.robustness_config(), threads=cfg.threads, log=say)
    protocol["variants"] = {k: fam[k].headline for k in heads}
    results["robustness"] = summary
    timings["robustness_s"] = time.perf_counter() - t0
    return protocol, samples


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see :mod:`sysid.evaluate.__main__`)."""
    from sysid.evaluate._cli import main as _main

    return _main(argv)

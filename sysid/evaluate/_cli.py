"""``python -m sysid.evaluate``: closed-loop evaluation of the controllers; thin CLI over :func:`evaluate`."""

from __future__ import annotations

import argparse
import shlex
import time
from typing import Any

from sysid._cli import add_frame_option, run_main


def build_parser() -> argparse.ArgumentParser:
    """The argument parser."""
    ap = argparse.ArgumentParser(
        prog="python -m sysid.evaluate",
        description="Closed-loop evaluation of the semi-active controllers (docs/method.md section 6); writes "
                    "results.json, table.md, README.md and figures.",
    )
    ap.add_argument("--inverse", metavar="DIR", nargs="+",
                    help="inverse damper model folder(s) (python -m sysid.fit inverse); several: networks trained "
                         "with different seeds, paired in order with --reference (the first pair is the headline)")
    ap.add_argument("--reference", metavar="DIR", nargs="+",
                    help="F+NS reference model folder(s) (python -m sysid.fit reference), as many as --inverse")
    ap.add_argument("--tuned-inverse", metavar="DIR", nargs="+", default=[],
                    help="loop-tuned inverse network folder(s) (the inverse networks of NN-MRC fine-tuned on the "
                         "closed-loop response, a policy.json or network folder), paired in order with "
                         "--tuned-reference: adds nn_mrc_tuned, NN-MRC with the tuned pair at NN-MRC's g, to every "
                         "table, figure and robustness scenario, with its acceptance reported apart")
    ap.add_argument("--tuned-reference", metavar="DIR", nargs="+", default=[],
                    help="loop-tuned reference network folder(s), as many as --tuned-inverse")
    ap.add_argument("--damper", default="table1", metavar="DIR|table1",
                    help="the plant: a joint Bouc-Wen fit (python -m sysid.fit bouc-wen; classic or Spencer) whose "
                         "command range sets every current level, or table1 (the paper's damper, 0-2 A; default)")
    add_frame_option(ap, "the frame")
    ap.add_argument("--other-plant", action="store_true",
                    help="evaluate networks loop-trained (or tuned) for another plant or frame than --damper and "
                         "--frame, on purpose (refused otherwise; results.json records the difference)")
    ap.add_argument("--out", default="reports/closed-loop", metavar="DIR", help="output folder")
    ap.add_argument("--quick", action="store_true", help="shorter protocol (13 sweep points, fewer cycles)")
    ap.add_argument("--seed", type=int, default=None,
                    help="seed of the random records (seeds SEED..SEED+4) and of the robustness study (default 0)")
    ap.add_argument("--robustness", action="store_true",
                    help="add the robustness study: plants drawn from the plant card's covariance and a stated drift, "
                         "sensor noise, computation delay, a current driver, and all at once (200 plants; 50 with "
                         "--quick)")
    ap.add_argument("--plant-card", metavar="DIR", default=None,
                    help="Bouc-Wen card whose parameter covariance the mismatch plants are drawn from (default: the "
                         "plant's own card; for table1 reports/bouc-wen-rotary_mr, the fit to data Table 1 generated, "
                         "in the working directory or beside --out)")
    ap.add_argument("--include", metavar="KEY", nargs="+", default=[],
                    help="controllers of the registry outside the default set to evaluate too (an entry with "
                         "evaluated=False; the bundled registry evaluates every entry by default, nn_mrc_tuned with "
                         "--tuned-inverse/--tuned-reference)")
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    gm = ap.add_argument_group("your ground motions (added to the stress cases)")
    gm.add_argument("--ground-motion", metavar="FILE", action="append", default=[],
                    help="a recorded ground acceleration: PEER NGA .AT2 or CSV (time, acceleration); repeatable")
    gm.add_argument("--gm-units", metavar="t=s,ag=g", default=None,
                    help="units of a CSV ground motion's columns (t: s or ms; ag: m/s^2, g, cm/s^2, mm/s^2)")
    gm.add_argument("--gm-time-scale", type=float, default=1.0,
                    help="time scale of a reduced-scale frame: dt_model = dt x this (e.g. 0.5 for a 1:4 model)")
    gm.add_argument("--gm-amplitude-scale", type=float, default=1.0, help="factor on the ground acceleration")
    ap.add_argument("--no-stress", action="store_true",
                    help="skip the stress cases (random intensities, earthquake-like records)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 with one line on stderr for a user mistake)."""
    args = build_parser().parse_args(argv)
    return run_main(lambda: _run(args))


def _command(args: argparse.Namespace, seed: int) -> str:
    """The command line that reproduces this run, with its seed stated."""
    parts = ["python -m sysid.evaluate", *(["--quick"] if args.quick else []), "--seed", str(seed)]
    if args.robustness:
        parts.append("--robustness")
    if args.plant_card:
        parts += ["--plant-card", args.plant_card]
    if args.include:
        parts += ["--include", *args.include]
    if args.damper != "table1":
        parts += ["--damper", args.damper]
    if args.frame != "reference":
        parts += ["--frame", args.frame]
    for f in args.ground_motion:
        parts += ["--ground-motion", f]
    if args.ground_motion and args.gm_units:
        parts += ["--gm-units", args.gm_units]
    for flag, v in (("--gm-time-scale", args.gm_time_scale), ("--gm-amplitude-scale", args.gm_amplitude_scale)):
        if args.ground_motion and v != 1.0:
            parts += [flag, f"{v:g}"]
    if args.no_stress:
        parts.append("--no-stress")
    if args.other_plant:
        parts.append("--other-plant")
    parts += ["--inverse", *(args.inverse or []), "--reference", *(args.reference or [])]
    if args.tuned_inverse or args.tuned_reference:
        parts += ["--tuned-inverse", *args.tuned_inverse, "--tuned-reference", *args.tuned_reference]
    parts += ["--out", args.out]
    return " ".join(shlex.quote(p) if i else p for i, p in enumerate(parts))


def _check_plants(args: argparse.Namespace, plant: Any, frame_desc: dict[str, Any]) -> dict[str, str]:
    """The network folders whose cards record another plant or frame than this run's (refused without
    ``--other-plant``; with it, what differs for each, as results.json records it)."""
    from sysid._errors import SysidError
    from sysid.control.frames import loop_hint, loop_mismatch
    from sysid.formats import card_of

    other = {}
    for opt, dirs in (("--inverse", args.inverse), ("--reference", args.reference),
                      ("--tuned-inverse", args.tuned_inverse), ("--tuned-reference", args.tuned_reference)):
        for d in dirs or []:
            card = card_of(d)
            text = loop_mismatch(card, plant, frame_desc)
            if text is None:
                continue
            if not args.other_plant:
                raise SysidError(
                    f"{opt} {d}: built for another loop than --damper {args.damper} --frame {args.frame}: {text}; "
                    f"pass {loop_hint(card)}, or --other-plant to evaluate it on this plant on purpose")
            other[d] = text
    return other


def _ground_motions(args: argparse.Namespace) -> list:
    """The --ground-motion files, read and checked before anything runs."""
    if not args.ground_motion:
        return []
    from sysid._cli import parse_mapping
    from sysid.data.ground_motion import read_ground_motion

    units = parse_mapping(args.gm_units, "gm-units") or None
    return [read_ground_motion(p, units=units, time_scale=args.gm_time_scale,
                               amplitude_scale=args.gm_amplitude_scale) for p in args.ground_motion]


def _run(args: argparse.Namespace) -> int:
    from sysid._errors import SysidError
    from sysid.control.frames import resolve_frame
    from sysid.control.plant import load_plant
    from sysid.evaluate import EvalConfig, evaluate, load_models, plant_covariance, resolve_plant_card
    from sysid.evaluate._report import write_report

    t0 = time.perf_counter()
    kw = {} if args.seed is None else {"seed": args.seed}
    cfg = EvalConfig.make(quick=args.quick, threads=args.threads, robustness=args.robustness,
                          stress=not args.no_stress, **kw)
    gms = _ground_motions(args)
    inv_dirs, ref_dirs = args.inverse or [None], args.reference or [None]
    if len(inv_dirs) != len(ref_dirs):
        raise SysidError(f"{len(inv_dirs)} --inverse but {len(ref_dirs)} --reference folders: give one reference "
                         f"network per inverse network, paired in order")
    if len(args.tuned_inverse) != len(args.tuned_reference):
        raise SysidError(f"{len(args.tuned_inverse)} --tuned-inverse but {len(args.tuned_reference)} "
                         f"--tuned-reference folders: give one loop-tuned reference network per loop-tuned inverse "
                         f"network, paired in order")
    plant = load_plant(args.damper)
    _, frame_desc = resolve_frame(args.frame, plant)  # refuse a bad --damper or --frame before the networks
    other = _check_plants(args, plant, frame_desc)
    card = resolve_plant_card(plant, args.plant_card, out=args.out)
    if args.robustness:
        plant_covariance(plant, card)  # and a missing covariance
    pairs = [load_models(i, r) for i, r in zip(inv_dirs, ref_dirs, strict=True)]
    tuned = [load_models(i, r) for i, r in zip(args.tuned_inverse, args.tuned_reference, strict=True)]
    res, responses = evaluate([p[0] for p in pairs], [p[1] for p in pairs], config=cfg, damper=plant,
                              frame=args.frame, plant_card=card, include=args.include,
                              ground_motions=gms, tuned_pairs=tuned, log=print)
    res["meta"]["timings_s"]["total_s"] = time.perf_counter() - t0
    res["meta"]["command"] = _command(args, cfg.seed)
    if other:
        res["meta"]["other_plant"] = other
    res = write_report(res, responses, args.out)
    H = res["harmonic"]
    print("harmonic x5 [mm]: " + ", ".join(f"{k} {1e3 * v['x5']:.2f}" for k, v in H.items()))
    print("sweep peak x5 [mm]: " + ", ".join(f"{k} {1e3 * v['x5_peak']:.2f}" for k, v in res["sweep"].items()))
    for block, what in (("acceptance", "acceptance"), ("acceptance_tuned", "acceptance of the loop-tuned networks")):
        acc = res.get(block)
        if acc is None:
            continue
        print(f"{what}: {'all pass' if acc['all_pass'] else 'FAIL'} "
              f"({sum(c['pass'] for c in acc['criteria'])}/{len(acc['criteria'])})"
              + (f"; {len(acc['not_assessed'])} not assessed (--robustness)" if acc.get("not_assessed") else "")
              + (f"; {len(acc['caveats'])} caveat(s), see table.md" if acc.get("caveats") else ""))
        for c in acc["criteria"]:
            if not c["pass"]:
                print(f"  FAIL: {c['name']}")
    print(f"wrote {args.out}/results.json, table.md, README.md and {len(res['figures'])} figures "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0

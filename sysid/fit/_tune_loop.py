"""``python -m sysid.fit tune-loop``: NN-MRC's loop-trained networks fine-tuned by Levenberg-Marquardt on the
closed-loop response (:mod:`sysid.design.loop_tuning`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from sysid._cli import add_frame_option
from sysid._errors import DataError

#: the pair folders of an nn-mrc folder, in order
PAIR_NAMES = ("model", "model-seed1", "model-seed2", "model-seed3", "model-seed4")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``tune-loop``."""
    p = sub.add_parser(
        "tune-loop", help="NN-MRC's networks fine-tuned by Levenberg-Marquardt on the structure's response",
        description="Fine-tunes the two networks of each loop-trained NN-MRC pair (python -m sysid.fit nn-mrc) by "
                    "Levenberg-Marquardt on the closed-loop response: residuals are the top-floor displacement on "
                    "tuning excitations of their own (harmonics inside the band at their own amplitudes, never a "
                    "validation or an acceptance case) relative to the exact inverse F+NS, plus a "
                    "small penalty on the command's increments; the Jacobian comes from forward sensitivities "
                    "through the loop, restarted every --horizon periods; early stopping on the validation loop score. "
                    "Writes OUT/inverse/model*, "
                    "OUT/reference/model* (policy folders the evaluation takes with --tuned-inverse and "
                    "--tuned-reference) and a card.")
    p.add_argument("--networks", required=True, metavar="DIR",
                   help="an nn-mrc folder (python -m sysid.fit nn-mrc): every pair in it is tuned")
    p.add_argument("--damper", default="table1", metavar="DIR|table1",
                   help="the plant card the networks were trained for (default table1); it must be the plant and "
                        "--frame the frame the nn-mrc card records, else the command refuses (see --other-plant)")
    add_frame_option(p, "the frame the controller is for")
    p.add_argument("--other-plant", action="store_true",
                   help="tune for a plant or frame other than the one the networks were loop-trained for, on "
                        "purpose (the card records both)")
    p.add_argument("--max-iter", type=int, default=10, help="Levenberg-Marquardt iterations at most (default 10)")
    p.add_argument("--patience", type=int, default=3,
                   help="accepted steps without a lower validation score before stopping (default 3)")
    p.add_argument("--chatter", type=float, default=0.05,
                   help="weight of the command-increment penalty (default 0.05; 0: none)")
    p.add_argument("--horizon", type=float, default=2.0, metavar="PERIODS",
                   help="the sensitivities restart every PERIODS periods of the frame's first mode (default 2; 0: "
                        "never, the exact derivative of the whole run, which grows without bound on long runs)")
    p.add_argument("--fs", type=float, default=None, metavar="HZ",
                   help="controller rate (default: the networks' own rate, else 1000 Hz)")
    p.add_argument("--seed", type=int, default=0,
                   help="recorded in the card (the tuning is deterministic: the same inputs give the same weights)")
    p.add_argument("--quick", action="store_true",
                   help="the first pair only, two iterations on two harmonics (for tests and a first look)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")
    p.set_defaults(run=run)


def _pairs(folder: Path) -> list[str]:
    names = [n for n in PAIR_NAMES if (folder / "inverse" / n).is_dir() and (folder / "reference" / n).is_dir()]
    if not names:
        raise DataError(f"{folder}: no network pair (inverse/model and reference/model); pass the folder written "
                        f"by python -m sysid.fit nn-mrc")
    return names


def _check_plant(src: Path, first: str, plant: Any, frame_desc: dict[str, Any], a: argparse.Namespace) -> str | None:
    """Refuse (or, with ``--other-plant``, describe) a plant or frame other than the networks' own."""
    from sysid._io import read_json
    from sysid.artefacts import card_of
    from sysid.control.frames import loop_hint, loop_mismatch

    card = read_json(src / "card.json") if (src / "card.json").is_file() else card_of(src / "inverse" / first)
    text = loop_mismatch(card, plant, frame_desc)
    if text is None:
        return None
    if not a.other_plant:
        raise DataError(f"--damper {a.damper} --frame {a.frame or 'reference'}: not what {src} was loop-trained for: "
                        f"{text}; pass {loop_hint(card)}, or --other-plant to tune them for this plant on purpose")
    return text


def run(a: argparse.Namespace) -> int:
    """Tune every pair of ``--networks`` and write the tuned folders and the card."""
    from sysid.artefacts import card_of, load_policy
    from sysid.control.calibration import calibrate
    from sysid.control.controllers import NNMRC
    from sysid.control.frames import resolve_frame
    from sysid.control.plant import load_plant
    from sysid.control.simulate import ClosedLoop
    from sysid.design.loop_tuning import LoopTuning, tuning_cases
    from sysid.design.validation import InverseValidation
    from sysid.networks.tuned import write_tuned

    if a.max_iter < 0 or a.patience < 1:
        raise DataError("--max-iter must be >= 0 and --patience >= 1")
    if not (a.horizon >= 0 and math.isfinite(a.horizon)):
        raise DataError(f"--horizon {a.horizon}: give a number of periods >= 0 (0: the whole run)")
    src = Path(a.networks)
    if not src.is_dir():
        raise DataError(f"--networks {src}: no such folder; pass the folder written by python -m sysid.fit nn-mrc")
    names = _pairs(src)
    if a.quick:
        names = names[:1]
    plant = load_plant(a.damper)
    frame, frame_desc = resolve_frame(a.frame, plant)
    other = _check_plant(src, names[0], plant, frame_desc, a)
    fs = a.fs or card_of(src / "inverse" / names[0]).get("fs_hz") or 1000.0
    dt = 1.0 / float(fs)
    loop = ClosedLoop(frame, plant, dt=dt)
    val = InverseValidation(frame, plant, dt=dt, **({"random_duration": 20.0} if a.quick else {}))
    g = float(calibrate(frame).g_opt_formula)
    cases = tuning_cases(loop.omega1, dt=dt, ratios=(0.937, 1.163), accels=(1.3,)) if a.quick else None
    horizon = None if a.horizon == 0 else a.horizon

    def say(s: str) -> None:
        if not a.quiet:
            print(s, file=sys.stderr, flush=True)

    results: list[tuple[str, Any, Any]] = []
    for nm in names:
        say(f"pair {nm}:")
        ctl = NNMRC(g=g, reference_policy=load_policy(src / "reference" / nm, role="reference"),
                    inverse_policy=load_policy(src / "inverse" / nm, role="inverse"))
        tuning = LoopTuning(loop, val, ctl, cases=cases, chatter=a.chatter, harmonic_horizon=horizon,
                            max_iter=2 if a.quick else a.max_iter, patience=a.patience, say=say)
        results.append((nm, tuning, tuning.fit()))
    card = write_tuned(a.out, results, source=str(src), seed=a.seed, plant_desc=plant.to_dict(),
                       frame_desc=frame_desc, fs_hz=float(fs), other_plant=other)
    print(f"wrote {a.out}: " + "; ".join(
        f"{p['pair']} validation {p['validation_before']:.4f} -> {p['validation_after']:.4f} "
        f"(iteration {p['kept_iteration']}, {p['stop_reason']})" for p in card["pairs"]))
    return 0

"""``python -m sysid.fit nn-mrc``: NN-MRC's two networks trained on the states the loop visits (DAgger)."""

from __future__ import annotations

import argparse
import sys

from sysid._cli import add_frame_option, parse_floats
from sysid._errors import DataError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``nn-mrc``."""
    p = sub.add_parser(
        "nn-mrc", help="loop-trained NN-MRC: inverse and reference networks trained on the closed loop's own states",
        description="Trains NN-MRC's inverse and reference networks for a damper card on a frame by data "
                    "aggregation: round 0 on the states of the exact model inverse tracking the F+NS law, then rounds "
                    "on the states NN-MRC itself visits on training excitations (their own harmonics, random and "
                    "earthquake-like records), labelled by the F+NS law and the exact inverse of the card, while the "
                    "round's loop score improves (the worse of the validation records' and the training harmonics' "
                    "x5 against the exact inverse). Writes OUT/inverse/model*, OUT/reference/model* and a card.")
    p.add_argument("--damper", default="table1", metavar="DIR|table1",
                   help="the plant card: a Bouc-Wen folder (python -m sysid.fit bouc-wen) or table1 (default)")
    add_frame_option(p, "the frame the controller is for")
    p.add_argument("--seeds", default="0", help="one network pair per seed, comma-separated (default 0)")
    p.add_argument("--rounds", type=int, default=2, help="aggregation rounds after round 0 (default 2)")
    p.add_argument("--epochs", type=int, default=300, help="LM epoch cap per training (default 300)")
    p.add_argument("--stride", type=int, default=10,
                   help="inverse network: train on every k-th regressor row (default 10; the reference network: 4k)")
    p.add_argument("--inverse-candidates", type=int, default=3, metavar="N",
                   help="inverse networks trained per round from different initialisations; the one of the lowest "
                        "loop score with the round's reference network is kept (default 3; --quick: 1)")
    p.add_argument("--fs", type=float, default=None, metavar="HZ",
                   help="controller rate (default: 1000 Hz, or the rate of a card that records its data's rate)")
    p.add_argument("--quick", action="store_true",
                   help="small budgets: one round, 60 epochs, stride 20, one inverse candidate, four training "
                        "harmonics, two records")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no per-round progress lines")
    p.set_defaults(run=run)


def run(a: argparse.Namespace) -> int:
    """Loop-train the pairs and write their folders (:func:`sysid.networks.nn_mrc.train_nn_mrc`)."""
    from sysid.control.frames import resolve_frame
    from sysid.control.plant import load_plant
    from sysid.control.simulate import ClosedLoop
    from sysid.design.loop_training import LoopTraining
    from sysid.design.validation import InverseValidation
    from sysid.networks.nn_mrc import train_nn_mrc

    seeds = [int(s) for s in parse_floats(a.seeds, "seeds")]
    if not seeds or len(set(seeds)) != len(seeds) or seeds != parse_floats(a.seeds, "seeds"):
        raise DataError(f"--seeds {a.seeds!r}: give distinct integer seeds, e.g. 0,1,2")
    if a.rounds < 0 or a.epochs < 1 or a.stride < 1 or a.inverse_candidates < 1:
        raise DataError("--rounds must be >= 0, --epochs, --stride and --inverse-candidates >= 1")
    rounds, epochs, stride = (1, 60, 20) if a.quick else (a.rounds, a.epochs, a.stride)
    n_inv = 1 if a.quick else a.inverse_candidates
    ref_stride = 4 * stride
    plant = load_plant(a.damper)
    frame, frame_desc = resolve_frame(a.frame, plant)
    dt = 1.0 / (a.fs or 1000.0)
    loop = ClosedLoop(frame, plant, dt=dt)
    val = InverseValidation(frame, plant, dt=dt, **({"random_duration": 20.0} if a.quick else {}))

    def say(s: str) -> None:
        if not a.quiet:
            print(s, file=sys.stderr, flush=True)

    def training(seed: int) -> LoopTraining:
        say(f"seed {seed}:")
        # the quick run: two harmonic frequencies (both amplitudes), one random and one earthquake-like record
        small = {"ratios": (0.937, 1.163), "random_rms": (0.3,), "pgas": (1.0,)} if a.quick else {}
        return LoopTraining(loop, val, rounds=rounds, epochs=epochs, stride=stride, ref_stride=ref_stride, seed=seed,
                            inverse_candidates=n_inv, say=say, **small)

    card = train_nn_mrc(a.out, training, seeds, plant_desc=plant.to_dict(), frame_desc=frame_desc)
    print(f"wrote {a.out}: " + "; ".join(f"seed {p['seed']} validation {p['validation_score']:.4f} "
                                         f"(round {p['best_round']})" for p in card["pairs"]))
    return 0

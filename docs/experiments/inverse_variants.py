"""Which inverse network does loop training want? (the numbers of docs/method.md, section 3a, "What the inverse
network costs").

``python docs/experiments/inverse_variants.py [--damper table1|DIR] [--seeds 0,1,2,3] [--variants base,h20,...]``

Round 0 of the loop-trained recipe (the networks trained on the exact inverse F+NS's states, one inverse
network per seed, no aggregation round) with each variant of the inverse network, every other setting the
recipe's default; per seed the validation score (mean x5 ratio to the exact inverse F+NS over the validation
random records) and the training-harmonic score (the same ratio over the training harmonics), their means over
the seeds and the worst seed. Variants:

- ``base``: the recipe's network (``v`` lags 0, 1; desired force ``f`` lag 0; measured force ``f_meas`` lag 1;
  its own command ``i`` lag 1; 10 hidden units);
- ``h20``: 20 hidden units;
- ``fdes``: the past force lag reads the desired force (``f`` lags 0, 1, no ``f_meas``);
- ``nof``: no past force at all (``f`` lag 0 only);
- ``stride3``: every third regressor row instead of every tenth.

About 3 minutes per variant on 2 cores for four seeds (``stride3`` about 6). Nothing is written.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sysid.control.frames import resolve_frame
from sysid.control.plant import load_plant
from sysid.control.simulate import ClosedLoop
from sysid.design.loop_training import LoopTraining
from sysid.design.validation import InverseValidation

VARIANTS = {
    "base": {},
    "h20": {"inv_hidden": (20,)},
    "fdes": {"inv_lags": {"v": [0, 1], "f": [0, 1], "i": [1]}},
    "nof": {"inv_lags": {"v": [0, 1], "f": [0], "i": [1]}},
    "stride3": {"stride": 3},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--damper", default="table1")
    ap.add_argument("--frame", default=None, help="default: reference for table1, scaled for a card")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    a = ap.parse_args()
    plant = load_plant(a.damper)
    frame, _ = resolve_frame(a.frame or ("reference" if a.damper == "table1" else "scaled"), plant)
    loop = ClosedLoop(frame, plant, dt=1e-3)
    val = InverseValidation(frame, plant, dt=1e-3)
    seeds = [int(s) for s in a.seeds.split(",")]
    print("| variant | validation score per seed | mean | worst | training-harmonic score per seed | mean | s |")
    print("|---|---|---|---|---|---|---|")
    for name in a.variants.split(","):
        t0 = time.perf_counter()
        vs, bs = [], []
        for s in seeds:
            row = LoopTraining(loop, val, rounds=0, inverse_candidates=1, seed=s, **VARIANTS[name]).fit().rounds[0]
            vs.append(row["validation_score"])
            bs.append(row["band_score"] if row["band_score"] is not None else float("nan"))
        print(f"| {name} | {', '.join(f'{v:.4f}' for v in vs)} | {np.mean(vs):.4f} | {max(vs):.4f} | "
              f"{', '.join(f'{b:.4f}' for b in bs)} | {np.nanmean(bs):.4f} | {time.perf_counter() - t0:.0f} |",
              flush=True)


if __name__ == "__main__":
    main()

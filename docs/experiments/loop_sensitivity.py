"""How repeatable is round 0 of the loop-trained recipe? (the numbers of docs/method.md, section 3a).

``python docs/experiments/loop_sensitivity.py [--card reports/bouc-wen-utfsm_mts] [--frame scaled]``

1. **The expert's data.** Plant A is the card, plant B the same card with one parameter multiplied by
   ``1 + 1e-11`` (what two machines' Bouc-Wen fits differ by). Round 0's data (the exact inverse F+NS on the
   training excitations, labelled) are gathered on each, and both networks trained on each with seed 0: the
   share of labels that differ by more than 0.1% of their scale, each pair's validation score, and the score with
   the networks swapped between A and B (which network carries the difference).
2. **The inverse network's seeds.** On plant A's data, with A's reference network, the inverse network trained
   with each of ``--seeds``: its validation score, its training-harmonic score, the round score (the larger,
   which picks the round's inverse candidate) and its training loss.
3. **Averaging instead of choosing.** The first and the last three of those inverse networks averaged into one
   (a single wider network: their hidden layers side by side, the output weights divided by three; the same
   data give them the same input scaling): its round score beside the best of its three members'.

About 7 minutes on 2 cores for the UTFSM card. Nothing is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from sysid.control.controllers import ExactInverseFNS
from sysid.control.frames import resolve_frame
from sysid.control.plant import load_plant
from sysid.control.simulate import ClosedLoop
from sysid.design.loop_training import LoopTraining
from sysid.design.validation import InverseValidation


def round0(plant, frame_spec: str, seed: int = 0):
    """Round 0 on ``plant``: (LoopTraining, the expert's gathered reference and inverse data, the coverage data
    added to them, ref, inv)."""
    frame, _ = resolve_frame(frame_spec, plant)
    loop = ClosedLoop(frame, plant, dt=1e-3)
    lt = LoopTraining(loop, InverseValidation(frame, plant, dt=1e-3), rounds=0, seed=seed)
    ref_d, inv_d, stats = lt._gather(lambda g: ExactInverseFNS(g=g))
    lt._expert_x5 = stats["harmonic_x5"]
    lt._stroke = max(float(np.abs(d["x"]).max()) for d in ref_d)
    lt._velocity = max(float(np.abs(d["v"]).max()) for d in ref_d)
    br, bi = lt._base()
    ref, inv = lt._train(br + ref_d, bi + inv_d)
    return lt, ref_d, inv_d, (br, bi), ref, inv


def changed_share(a: list[dict], b: list[dict], tol: float = 1e-3) -> float:
    """Share of samples whose value differs by more than ``tol`` of the field's largest magnitude."""
    big = n = 0
    for da, db in zip(a, b, strict=True):
        for f in da:
            xa, xb = np.asarray(da[f], float), np.asarray(db[f], float)
            d = np.abs(xa - xb) / (np.abs(xa).max() + 1e-300)
            big += int((d > tol).sum())
            n += d.size
    return big / max(n, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--card", default="reports/bouc-wen-utfsm_mts")
    ap.add_argument("--frame", default="scaled")
    ap.add_argument("--parameter", default=None, help="the parameter to perturb (default: c0a, else the model's first)")
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    a = ap.parse_args()
    A = load_plant(a.card)
    name = a.parameter or ("c0a" if hasattr(A.model, "c0a") else dataclasses.fields(A.model)[0].name)
    B = dataclasses.replace(A, model=dataclasses.replace(A.model, **{name: getattr(A.model, name) * (1 + 1e-11)}))
    runs = {}
    for tag, plant in (("A", A), ("B", B)):
        t0 = time.perf_counter()
        runs[tag] = round0(plant, a.frame)
        lt, _, _, _, ref, inv = runs[tag]
        score = lt.validation.evaluate_pair(*lt.policies(ref, inv))["score"]
        print(f"plant {tag}: round-0 validation score {score:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    (lt, ra, ia, (_, bi), ref_a, inv_a), (_, rb, ib, _, ref_b, inv_b) = runs["A"], runs["B"]
    print(f"{name} x (1 + 1e-11): reference labels changed (> 0.1%): {100 * changed_share(ra, rb):.1f}%, inverse "
          f"labels {100 * changed_share(ia, ib):.1f}%")
    for label, ref, inv in (("A reference + B inverse", ref_a, inv_b), ("B reference + A inverse", ref_b, inv_a)):
        print(f"{label} on plant A: validation {lt.validation.evaluate_pair(*lt.policies(ref, inv))['score']:.4f}")
    pols, scores = [], []
    for s in (int(x) for x in a.seeds.split(",")):
        inv = lt._train_inverse(bi + ia, s)
        pr, pi = lt.policies(ref_a, inv)
        v = lt.validation.evaluate_pair(pr, pi)
        score, band, _ = lt._score(v, lt._harmonic_x5(lt.nn_mrc(ref_a, inv)))
        r = inv.result_.summary()
        pols.append(pi)
        scores.append(score)
        print(f"inverse seed {s}: validation {v['score']:.4f} (worst {v['max_ratio']:.4f}), training harmonics "
              f"{band:.4f}, round score {score:.4f}; training loss {r['final_loss']:.4g}, stopped by "
              f"{r['stop_reason']} after {r['epochs']} epochs", flush=True)
    if len(pols) >= 6:
        pr = lt.policies(ref_a, inv)[0]
        for grp in ((0, 1, 2), (len(pols) - 3, len(pols) - 2, len(pols) - 1)):
            pi = averaged([pols[j] for j in grp])
            v = lt.validation.evaluate_pair(pr, pi)
            from sysid.control.controllers import NNMRC

            x5 = lt._harmonic_x5(lambda g, pi=pi: NNMRC(g=g, reference_policy=pr, inverse_policy=pi))
            score, _, _ = lt._score(v, x5)
            print(f"inverse seeds {', '.join(a.seeds.split(',')[j] for j in grp)} averaged: round score "
                  f"{score:.4f} (best member {min(scores[j] for j in grp):.4f})", flush=True)


def averaged(pols: list) -> object:
    """One network that outputs the mean of one-hidden-layer networks with the same inputs and scaling."""
    p0 = pols[0]
    for p in pols[1:]:
        if not (np.allclose(p.x_shift, p0.x_shift) and np.allclose(p.x_scale, p0.x_scale)
                and p.y_shift == p0.y_shift and p.y_scale == p0.y_scale and len(p.layers) == 2):
            raise ValueError("averaging needs one hidden layer and the same input and output scaling")
    w1 = np.vstack([np.asarray(p.layers[0][0]) for p in pols])
    b1 = np.concatenate([np.asarray(p.layers[0][1]) for p in pols])
    w2 = np.hstack([np.asarray(p.layers[1][0]) for p in pols]) / len(pols)
    b2 = np.mean([np.asarray(p.layers[1][1]) for p in pols], axis=0)
    return dataclasses.replace(p0, layers=[(w1, b1), (w2, b2)])


if __name__ == "__main__":
    main()

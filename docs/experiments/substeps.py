"""How many RK4 substeps per controller interval does the closed loop need?

``python docs/experiments/substeps.py [--reports reports] [--substeps 1,2,4,8]``

The loop integrates the frame and the damper between controller samples by RK4 with
``max(n_sub, ceil(lambda dt / rk_h))`` substeps (:mod:`sysid.control.simulate`): ``n_sub`` (default 4) is a floor,
``lambda`` the damper's stiffest rate, so a stiff damper gets more substeps whatever ``n_sub`` is. This runs every
controller variant of the evaluation (the quick protocol's grids, the committed first network pair and its tuned
version) of both bundled chains -- the Table 1 damper on the reference frame and the identified UTFSM Spencer card
on the frame sized for it -- on the harmonic case, three sweep frequencies (0.8, 1.0, 1.4 f1) and one 40 s
Kanai-Tajimi record (seed 900, not an acceptance seed), for each ``n_sub`` of ``--substeps``, and prints per chain
the wall time of each ``n_sub`` and, per controller, the largest relative change of x5 (cycle-peak RMS; RMS for
the record) against the finest ``n_sub``. About two minutes on 2 cores; nothing is written.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sysid.artefacts import load_policy
from sysid.control.calibration import calibrate
from sysid.control.excitation import Harmonic, kanai_tajimi
from sysid.control.frames import harmonic_case, resolve_frame
from sysid.control.plant import as_plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario, random_scenario
from sysid.evaluate.families import build_families
from sysid.evaluate.protocol import EvalConfig, harmonic_start, passive_on_grid


def _chain(reports: Path, damper: str, frame: str | None, nets: str, tuned: str):
    pair = (load_policy(reports / nets / "inverse" / "model", role="inverse"),
            load_policy(reports / nets / "reference" / "model", role="reference"))
    tpair = (load_policy(reports / tuned / "inverse" / "model", role="inverse"),
             load_policy(reports / tuned / "reference" / "model", role="reference"))
    plant = as_plant(damper)
    fr, info = resolve_frame(frame, plant)
    return plant, fr, info, pair, tpair


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reports", default="reports", help="the committed reports folder")
    ap.add_argument("--substeps", default="1,2,4,8", help="n_sub values, comma-separated (the last is the truth)")
    args = ap.parse_args()
    subs = [int(s) for s in args.substeps.split(",")]
    rep = Path(args.reports)
    chains = {
        "Table 1 damper, reference frame": ("table1", None, "nn-mrc-rotary_mr", "tune-loop-rotary_mr"),
        "UTFSM Spencer card, scaled frame": (str(rep / "bouc-wen-utfsm_mts"), "scaled", "nn-mrc-utfsm_mts",
                                             "tune-loop-utfsm_mts"),
    }
    cfg = EvalConfig.make(quick=True)
    for title, (damper, frame, nets, tuned) in chains.items():
        plant, fr, info, pair, tpair = _chain(rep, damper, frame, nets, tuned)
        dt = pair[0].dt
        fam, diag, _ = build_families(calibrate(fr), fr, plant, [pair], cfg, passive_on_grid(plant, cfg), dt=dt,
                                      tuned_pairs=[tpair])
        exc = harmonic_case(fr, info)
        om1 = float(fr.modal().omega0)
        harmonics = [exc] + [Harmonic(exc.amplitude, r * om1, phase=exc.phase, name=f"{r} f1") for r in (0.8, 1.0, 1.4)]
        rec = kanai_tajimi(40.0, dt, seed=900, rms=cfg.random_rms)
        x5: dict[int, dict[str, np.ndarray]] = {}
        print(f"\n{title} ({len(fam) + len(diag)} controllers)")
        for ns in subs:
            cl = ClosedLoop(fr, plant, dt=dt, n_sub=ns)
            scs, keys = [], []
            for fk, f in {**fam, **diag}.items():
                for vk, c in f.variants.items():
                    for h in harmonics:
                        scs.append(harmonic_scenario(c, h, n_transient=max(f.n_transient, 20), n_measure=cfg.n_measure,
                                                     initial=harmonic_start(cl, f, h)))
                        keys.append(f"{fk}/{vk}")
                    scs.append(random_scenario(c, rec, t_transient=cfg.random_transient))
                    keys.append(f"{fk}/{vk}")
            t0 = time.perf_counter()
            res = cl.run(scs)
            wall = time.perf_counter() - t0
            by: dict[str, list[float]] = {}
            for k, r in zip(keys, res, strict=True):
                m = r.metrics()
                by.setdefault(k, []).append(float(m["x5"] if r.scenario.period > 0 else m["x5_rms"]))
            x5[ns] = {k: np.array(v) for k, v in by.items()}
            print(f"  n_sub {ns}: {len(scs)} scenarios in {wall:.1f} s")
        truth = x5[subs[-1]]
        print(f"  largest relative change of x5 against n_sub {subs[-1]}:")
        print("  " + f"{'controller':44s}" + "".join(f"{f'n_sub {ns}':>12s}" for ns in subs[:-1]))
        for k in truth:
            d = [float(np.max(np.abs(x5[ns][k] / truth[k] - 1.0))) for ns in subs[:-1]]
            print("  " + f"{k:44s}" + "".join(f"{v:12.2e}" for v in d))


if __name__ == "__main__":
    main()

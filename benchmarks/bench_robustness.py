"""Benchmark: the robustness study of ``python -m sysid.evaluate --robustness`` (sysid.evaluate.robustness).

Measured, in one process, on the harmonic case of the reference frame with the Table 1 plant:

* the whole study (every scenario x sample x controller: mismatch and drift plants, sensor noise, delays, driver,
  realistic; full: 200 plants and 20 noise seeds, ``--quick``: 50 and 10) as ``run_robustness`` runs it: one
  batch through the compiled kernel, whose numba ``prange`` spreads the scenarios over all threads;
* the peer: the same scenarios one kernel call each (one plant at a time, so one thread), on a subsample of
  every ``k``-th scenario (k = 8 full, 4 quick: all scenario kinds stay in it), extrapolated to the whole
  study by the scenario count; its x5 values are checked equal to the batch's.

The networks are the committed ones (``reports/nn-mrc-rotary_mr/inverse/model``,
``reports/nn-mrc-rotary_mr/reference/model``) when
present, else the stand-ins of :mod:`sysid.control.standin` (the time depends on the networks' size; the line says
which). The controllers are the evaluation's headline ones for the committed networks (formula gains,
clipped-optimal r = 2e-3, passive-on 1 A). BLAS threads are pinned to 1; numba uses all its threads. Run::

    python benchmarks/bench_robustness.py           # full study (about 2-5 minutes on 2 cores)
    python benchmarks/bench_robustness.py --quick   # quick study

The last output line is one JSON object.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from sysid.control.calibration import calibrate  # noqa: E402
from sysid.control.controllers import NNMRC, ClippedOptimal, ConstantCurrent, ExactInverseFNS, PassiveViscous  # noqa: E402
from sysid.control.excitation import paper_harmonic  # noqa: E402
from sysid.control.mismatch import card_covariance  # noqa: E402
from sysid.control.simulate import ClosedLoop, harmonic_scenario  # noqa: E402
from sysid.evaluate import EvalConfig  # noqa: E402
from sysid.evaluate.robustness import plan_robustness, run_robustness  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def networks(omega1: float):
    """The committed networks, else the test stand-ins; and a label saying which."""
    inv_dir = ROOT / "reports/nn-mrc-rotary_mr/inverse/model"
    ref_dir = ROOT / "reports/nn-mrc-rotary_mr/reference/model"
    if (inv_dir / "config.json").is_file() and (ref_dir / "config.json").is_file():
        from sysid.evaluate import load_models

        inv, ref = load_models(inv_dir, ref_dir)
        return inv, ref, "committed networks"
    from sysid.control.standin import standin_inverse, standin_reference

    return standin_inverse(seed=0), standin_reference(omega1, seed=0), "stand-in networks (sysid.control.standin)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick study (50 plants, 10 noise seeds)")
    ap.add_argument("--every", type=int, default=None, help="peer subsample: every k-th scenario (default 8, quick 4)")
    a = ap.parse_args(argv)
    every = a.every or (4 if a.quick else 8)
    cfg = EvalConfig.make(quick=a.quick, robustness=True)
    rcfg = cfg.robustness_config()
    loop = ClosedLoop()
    cal = calibrate(loop.frame)
    inv, ref, which = networks(loop.omega1)
    exc = paper_harmonic()
    ctls = {"nn_mrc": NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv),
            "exact_inverse_fns": ExactInverseFNS(g=cal.g_opt_formula),
            "clipped_optimal": ClippedOptimal.lqr(loop.frame, r=2e-3, weight="top"),
            "passive_on": ConstantCurrent(current=1.0, name="passive_on"),
            "passive_viscous": PassiveViscous(c=cal.c_opt_formula)}
    nt = {k: cfg.n_transient for k in ctls}
    nt["passive_on"] = cfg.n_transient_mr_const
    cov = card_covariance(ROOT / "reports/bouc-wen-rotary_mr")
    threads = nb.config.NUMBA_NUM_THREADS
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# machine: {os.cpu_count()} cpus ({platform.processor() or platform.machine()}), numba {nb.__version__} "
          f"({threads} threads), numpy {np.__version__}; load average {load:.2f} at the start")
    print(f"# {which}: {inv.describe()[:70]}...; {'quick' if a.quick else 'full'} study, {rcfg.n_plants} plants, "
          f"{rcfg.n_noise} noise seeds")
    loop.run([harmonic_scenario(c, exc, n_transient=2, n_measure=1) for c in ctls.values()])  # compile / cache load
    visc = loop.run([harmonic_scenario(ctls["passive_viscous"], exc, n_transient=cfg.n_transient,
                                       n_measure=cfg.n_measure)])[0].metrics()["x5"]
    t = time.perf_counter()
    summary, samples, proto = run_robustness(loop, ctls, exc, n_transient=nt, n_measure=cfg.n_measure,
                                             viscous_x5=visc, covariance=cov, config=rcfg, threads=threads)
    ours = time.perf_counter() - t
    n = proto["n_scenarios"]
    print(f"study: {n} scenarios ({proto['simulation_seconds']:.1f} s in the kernel) in {ours:.1f} s on {threads} "
          f"threads")
    # the peer: the same plan, one scenario per kernel call (one plant at a time), every k-th scenario
    plan = plan_robustness(loop, ctls, exc, n_transient=nt, n_measure=cfg.n_measure, covariance=cov, config=rcfg)
    sub = list(range(0, len(plan.scenarios), every))
    t = time.perf_counter()
    peer_x5 = [loop.run([plan.scenarios[i]], threads=threads)[0].metrics()["x5"] for i in sub]
    t_sub = time.perf_counter() - t
    peer = t_sub * len(plan.scenarios) / len(sub)
    batch = loop.run([plan.scenarios[i] for i in sub], threads=threads)
    same = all(p == b.metrics()["x5"] for p, b in zip(peer_x5, batch, strict=True))
    print(f"peer: {len(sub)} of {len(plan.scenarios)} scenarios one at a time in {t_sub:.1f} s -> {peer:.1f} s for "
          f"the study (extrapolated); x5 identical to the batch: {same}")
    nn = summary["mismatch"]["nn_mrc"]
    print(f"nn_mrc mismatch p50 {nn['p50']:.4f}, realistic p50 {summary['realistic']['nn_mrc']['p50']:.4f}")
    out = {
        "benchmark": "robustness",
        "metric": "study_seconds",
        "value": round(ours, 1),
        "unit": "s",
        "peer": f"the same scenarios, one kernel call each (every {every}th scenario, extrapolated)",
        "peer_value": round(peer, 1),
        "ratio": round(peer / ours, 2),
        "n_scenarios": n,
        "threads": threads,
        "study": "quick" if a.quick else "full",
        "networks": which,
        "load_average_start": round(load, 2),
        "peer_identical": same,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: closed-loop simulation speed (frame + Table 1 MR damper + NN-MRC at 1 kHz).

Measured, in one process:

* one NN-MRC run of 60 s simulated time (harmonic case, 2 x 10 tanh reference and inverse networks, RK4 with
  4 substeps of 0.25 ms), numba pinned to 1 thread: best of ``--repeats`` -> real-time factor;
* the same closed loop with :func:`scipy.integrate.solve_ivp` (DOP853, rtol 1e-8) between the controller
  samples (``sysid.control.simulate.simulate_solve_ivp``; the compiled controller step is shared, only the
  integration differs) over a shorter span -> its real-time factor (the peer);
* a batch of scenarios (sweep points x controllers) on 1 thread and on all threads (numba prange);
* the full evaluation protocol (``sysid.evaluate.evaluate``; ``--quick``: the quick protocol) on all threads,
  stand-in networks, figures not drawn.

The networks are the development stand-ins of :mod:`sysid.control.standin` (the time depends only on their
size). Run::

    python benchmarks/bench_closed_loop.py           # full protocol timing included
    python benchmarks/bench_closed_loop.py --quick   # quick protocol, shorter peer run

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

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from sysid.control.calibration import calibrate  # noqa: E402
from sysid.control.controllers import NNMRC, ExactInverseFNS, PassiveViscous  # noqa: E402
from sysid.control.excitation import paper_harmonic, sweep  # noqa: E402
from sysid.control.simulate import ClosedLoop, Scenario, harmonic_scenario, simulate_solve_ivp  # noqa: E402
from sysid.control.standin import standin_inverse, standin_reference  # noqa: E402
from sysid.control.structure import reference_frame  # noqa: E402
from sysid.evaluate import EvalConfig, evaluate  # noqa: E402


def best_time(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls [s]."""
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="quick protocol, 1 s peer run")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the 60 s run (best is reported)")
    ap.add_argument("--peer-seconds", type=float, default=None, help="simulated span of the solve_ivp run [s]")
    ap.add_argument("--no-protocol", action="store_true", help="skip the evaluation-protocol timing")
    a = ap.parse_args(argv)
    peer_T = a.peer_seconds or (1.0 if a.quick else 3.0)

    frame = reference_frame()
    cal = calibrate(frame)
    loop = ClosedLoop(frame)
    inv, ref = standin_inverse(seed=0), standin_reference(loop.omega1, seed=0)
    exc = paper_harmonic()
    ctl = NNMRC(g=cal.g_opt_formula, reference_policy=ref, inverse_policy=inv)
    sc = Scenario(ctl, exc, 60.0, (30.0, 60.0), exc.period)
    n_threads = nb.config.NUMBA_NUM_THREADS
    print(f"# machine: {os.cpu_count()} cpus ({platform.processor() or platform.machine()}), numba {nb.__version__},"
          f" numpy {np.__version__}; controller 1 kHz, RK4 {loop.n_sub} substeps")
    print(f"# networks: {inv.describe()}")
    print(f"#           {ref.describe()}")

    t = time.perf_counter()
    loop.run([sc], threads=1)  # compile / load the cache
    print(f"first call (compile or cache load) {time.perf_counter() - t:.2f} s")
    t1 = best_time(lambda: loop.run([sc], threads=1), a.repeats)
    rt = 60.0 / t1
    print(f"nn_mrc 60 s, 1 thread: {t1 * 1e3:.1f} ms (best of {a.repeats}) -> {rt:.0f}x real time")

    t = time.perf_counter()
    simulate_solve_ivp(loop, ctl, exc, peer_T, rtol=1e-8, atol=1e-11)
    tp = time.perf_counter() - t
    rt_peer = peer_T / tp
    print(f"solve_ivp peer (DOP853, rtol 1e-8), {peer_T:g} s simulated: {tp:.2f} s -> {rt_peer:.2f}x real time")
    print(f"ratio: {rt / rt_peer:.0f}x")

    # batch: 13 sweep points x 4 controllers, 30 cycles each
    exs = sweep(loop.omega1, n=13)
    ctls = [PassiveViscous(c=cal.c_opt_formula), ExactInverseFNS(g=cal.g_opt_formula), ctl,
            NNMRC(g=cal.g_opt_exact, reference_policy=ref, inverse_policy=inv)]
    scs = [harmonic_scenario(c, e, n_transient=20, n_measure=10) for c in ctls for e in exs]
    sim_s = sum(s.duration for s in scs)
    tb1 = best_time(lambda: loop.run(scs, threads=1), 1)
    tbn = best_time(lambda: loop.run(scs, threads=n_threads), 1)
    print(f"batch {len(scs)} scenarios ({sim_s:.0f} s simulated): 1 thread {tb1:.2f} s ({sim_s / tb1:.0f}x real "
          f"time), {n_threads} threads {tbn:.2f} s ({sim_s / tbn:.0f}x), speed-up {tb1 / tbn:.2f}")

    protocol_s = None
    if not a.no_protocol:
        cfg = EvalConfig.make(quick=a.quick)
        t = time.perf_counter()
        evaluate(inv, ref, config=cfg)
        protocol_s = time.perf_counter() - t
        print(f"evaluation protocol ({'quick' if a.quick else 'full'}, {n_threads} threads, no figures): "
              f"{protocol_s:.1f} s (target < 120 s for the full protocol)")

    out = {
        "benchmark": "closed_loop",
        "metric": "nn_mrc_60s_realtime_factor",
        "value": round(rt, 1),
        "unit": "x real time",
        "peer": "scipy.integrate.solve_ivp (same closed loop)",
        "peer_value": round(rt_peer, 3),
        "ratio": round(rt / rt_peer, 1),
        "nn_mrc_60s_seconds": round(t1, 4),
        "batch_speedup": round(tb1 / tbn, 2),
        "protocol_seconds": None if protocol_s is None else round(protocol_s, 1),
        "protocol": "quick" if a.quick else "full",
        "threads": n_threads,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Bouc-Wen simulator throughput: one parameter set (100k samples) and a batch of 256 sets, vs solve_ivp.

Usage: ``python benchmarks/bench_simulator.py [--quick] [--threads N]``

The peer is :func:`scipy.integrate.solve_ivp` (RK45, rtol 1e-6, atol 1e-9, max_step = dt, inputs
interpolated with ``np.interp``) on the same input, the way a user would integrate the model without sysid.
Its throughput is measured on a shorter slice of the same signal (it is ~1000x slower) and reported in
samples/s. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

ap = argparse.ArgumentParser()
ap.add_argument("--quick", action="store_true")
ap.add_argument("--threads", type=int, default=1, help="numba threads for the batch (default 1)")
args = ap.parse_args()
for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[v] = "1"
os.environ["NUMBA_NUM_THREADS"] = str(args.threads)

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from sysid.models.bouc_wen import ClassicBoucWen, simulate_batch  # noqa: E402

DT = 1e-3
N = 100_000
B = 256
REPS = 3 if args.quick else 7
N_PEER = 2_000 if args.quick else 10_000

rng = np.random.default_rng(0)
t = np.arange(N) * DT
# band-limited random stroke (0.2-3 Hz, ~10 mm) and a random current, like the validation records
freqs = rng.uniform(0.2, 3.0, 30)
ph = rng.uniform(0, 2 * np.pi, 30)
x = (np.sin(2 * np.pi * freqs * t[:, None] + ph) / np.sqrt(freqs)).sum(1)
v = (2 * np.pi * freqs * np.cos(2 * np.pi * freqs * t[:, None] + ph) / np.sqrt(freqs)).sum(1)
s = 10e-3 / np.abs(x).max()
x, v = x * s, v * s
i = np.repeat(rng.uniform(0, 2, N // 200 + 1), 200)[:N]
model = ClassicBoucWen.table1()
P = np.tile(model.to_vector(), (B, 1))
P[:, :4] *= rng.uniform(0.8, 1.2, (B, 1))


def timed(fn, reps):
    fn()  # warm-up (JIT compile)
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


t_one = timed(lambda: model.force(DT, x, v, i), REPS)
t_batch = timed(lambda: simulate_batch(ClassicBoucWen, P, DT, x, v, i), max(3, REPS // 2))

xs, vs, is_ = x[:N_PEER], v[:N_PEER], i[:N_PEER]
ts = t[:N_PEER]
p = model


def rhs(tt, y):
    vv = np.interp(tt, ts, vs)
    u_cmd = is_[min(int(tt / DT), N_PEER - 1)]
    z, u = y
    zd = -p.gamma * abs(vv) * z - p.beta * vv * abs(z) + p.A * vv
    return [zd, -p.eta * (u - u_cmd)]


def peer():
    sol = solve_ivp(rhs, (0, ts[-1]), [0.0, is_[0]], t_eval=ts, method="RK45", rtol=1e-6, atol=1e-9, max_step=DT)
    z, u = sol.y
    return model.alpha(u) * z + model.c0(u) * vs


t0 = time.perf_counter()
f_peer = peer()
t_peer = time.perf_counter() - t0
f_ours = model.force(DT, xs, vs, is_)
agree = float(np.max(np.abs(f_peer - f_ours)) / np.ptp(f_ours))

one_rate = N / t_one
batch_rate = B * N / t_batch
peer_rate = N_PEER / t_peer
print(f"machine: {os.cpu_count()} cpus, numba threads {args.threads}; numpy {np.__version__}")
print(f"one set:   {N} samples in {t_one * 1e3:.2f} ms (median of {REPS}) -> {one_rate / 1e6:.2f} M samples/s")
print(f"batch:     {B} x {N} in {t_batch:.3f} s -> {batch_rate / 1e6:.2f} M set-samples/s")
print(f"solve_ivp: {N_PEER} samples in {t_peer:.2f} s -> {peer_rate / 1e3:.2f} k samples/s "
      f"(max force difference {100 * agree:.3f}% of range)")
print(f"ratio one-set vs solve_ivp: {one_rate / peer_rate:.0f}x; batch vs solve_ivp: {batch_rate / peer_rate:.0f}x")
print(json.dumps({"benchmark": "bouc_wen_simulator", "metric": "single_set_throughput", "value": round(one_rate),
                  "unit": "samples/s", "peer": "scipy.integrate.solve_ivp (RK45)", "peer_value": round(peer_rate),
                  "ratio": round(one_rate / peer_rate, 1), "batch_set_samples_per_s": round(batch_rate)}))
sys.exit(0)

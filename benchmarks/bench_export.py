"""Time per NN-MRC controller step: exported C, onnxruntime, numpy and torch.

Usage: ``python benchmarks/bench_export.py [--quick]``

The controller is the committed NN-MRC (``reports/nn-mrc-rotary_mr/reference/model`` +
``reports/nn-mrc-rotary_mr/inverse/model``,
g from the cards), exported with ``sysid.export`` (C double and ONNX float64; the export's own checks run).
The inputs are the damper motion and force of a 10 s closed-loop simulation (10,001 controller samples),
replayed through each implementation, which must reproduce the closed loop's commands:

* C: the exported source, compiled by this script with ``cc -std=c99 -O2`` together with a small driver
  that times whole passes over the record with ``clock_gettime`` (median pass / samples);
* onnxruntime: one ``session.run`` per step (1 thread), the state fed back from Python (the peer);
* numpy: :class:`sysid.export.numpy_step.NumpyStep` (float64), one call per step;
* torch: the same step with torch tensors (float64, 1 thread, inference mode), one call per step.

Threads are pinned to 1. The last line is one JSON object; ``ratio`` = onnxruntime time / C time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("--quick", action="store_true")
args = ap.parse_args()
for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[v] = "1"

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
import torch  # noqa: E402

from sysid.export import export_controller  # noqa: E402
from sysid.export.check import closed_loop_record, find_cc  # noqa: E402
from sysid.export.numpy_step import NumpyStep  # noqa: E402

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
INV, REF = ROOT / "reports/nn-mrc-rotary_mr/inverse/model", ROOT / "reports/nn-mrc-rotary_mr/reference/model"
C_PASSES = 20 if args.quick else 200
PY_STEPS = 2_000 if args.quick else 10_001
REPS = 3 if args.quick else 5

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "sysid_nn_mrc.h"
#define NMAX 20000
static sysid_nn_mrc_real U[NMAX][SYSID_NN_MRC_N_INPUTS];
static double secs(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static int cmp(const void *a, const void *b) { double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y); }
int main(int argc, char **argv)
{
    int n = 0, k, p, passes = atoi(argv[1]);
    static double t[10000];
    double sum = 0.0, first = 0.0;
    sysid_nn_mrc_state s;
    while (n < NMAX && scanf("%lf %lf %lf", &U[n][0], &U[n][1], &U[n][2]) == 3) ++n;
    for (p = 0; p < passes; ++p) {
        double t0;
        sysid_nn_mrc_init(&s);
        t0 = secs();
        for (k = 0; k < n; ++k) sum += sysid_nn_mrc_step(&s, U[k], 0);
        t[p] = secs() - t0;
        if (p == 0) first = sum;
    }
    qsort(t, passes, sizeof t[0], cmp);
    printf("%d %.17g %.17g %.17g\n", n, t[passes / 2] / n, first, t[0] / n);
    return sum == 0.0; /* keeps the loop */
}
"""


def ort_session(path: Path) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


class TorchStep:
    """The exported NN-MRC step with torch tensors (folded weights, ring buffers), float64."""

    def __init__(self, step) -> None:
        def net(n):
            layers, folded = n.folded()
            assert folded
            return {"layers": [(torch.tensor(W), torch.tensor(b)) for W, b in layers],
                    "rows": torch.tensor([f.row for f in n.features]),
                    "delays": torch.tensor([f.delay for f in n.features]),
                    "abs": torch.tensor([f.transform == "abs" for f in n.features]),
                    "act": {"tanh": torch.tanh, "logistic": torch.sigmoid}[n.activation],
                    "clip": n.clip}

        self.ref, self.inv = net(step.reference), net(step.inverse)
        self.H = step.max_delay + 1
        self.buf = torch.zeros(len(step.rows), self.H, dtype=torch.float64)
        self.pos = 0
        self.in_rows = [(k, step.row(s)) for k, s in enumerate(step.inputs) if step.row(s) is not None]
        self.r_fdes, self.v_at, self.g, self.i_max = step.row("f_des"), step.inputs.index("v"), step.gain, step.i_max
        assert step.row("i_cmd") is None and step.row("f_ref") is None

    def _eval(self, n, pos):
        phi = self.buf[n["rows"], (pos - n["delays"]) % self.H]
        phi = torch.where(n["abs"], phi.abs(), phi)
        h = phi
        for li, (W, b) in enumerate(n["layers"]):
            h = torch.addmv(b, W, h)
            if li < len(n["layers"]) - 1:
                h = n["act"](h)
        if n["clip"] is not None:
            h = h.clamp(*n["clip"])
        return h

    def step(self, u: torch.Tensor) -> float:
        pos = self.pos
        for k, r in self.in_rows:
            self.buf[r, pos] = u[k]
        fd = self.g * self._eval(self.ref, pos)
        self.buf[self.r_fdes, pos] = fd[0]
        i = self._eval(self.inv, pos).clamp(0.0, self.i_max)
        if float(fd[0]) * float(u[self.v_at]) < 0.0:
            i = torch.zeros(1, dtype=torch.float64)
        self.pos = (pos + 1) % self.H
        return float(i[0])


def per_step(fn, n: int) -> float:
    """Median over REPS of the time per call of fn(k) for k < n [s]."""
    out = []
    for _ in range(REPS):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        out.append((time.perf_counter() - t0) / n)
    return statistics.median(out)


def main() -> None:
    from sysid.artefacts import load_policy
    from sysid.control import NNMRC

    cc = find_cc()
    if cc is None:
        sys.exit("bench_export needs a C compiler (cc, gcc or clang)")
    work = Path(tempfile.mkdtemp(prefix="sysid-bench-export-"))
    card_c = export_controller("nn_mrc", "c", work / "c", inverse=INV, reference=REF)
    export_controller("nn_mrc", "onnx", work / "onnx", inverse=INV, reference=REF)
    print(f"exported: C check {card_c['checks']['c i_cmd']['max_abs_error']:.2g} A max abs error vs the closed loop")
    inv, ref = load_policy(INV, role="inverse"), load_policy(REF, role="reference")
    g, i_max = card_c["controller"]["gain"], card_c["controller"]["i_max"]
    rec = closed_loop_record(NNMRC(g=g, reference_policy=ref, inverse_policy=inv, i_max=i_max))
    from sysid.export.spec import controller_step

    step = controller_step(ref, inv, gain=g, i_max=i_max, dt=1e-3, name="sysid_nn_mrc")
    U = np.column_stack([rec[s] for s in step.inputs])
    N = U.shape[0]

    # ---- C
    (work / "c" / "driver.c").write_text(DRIVER)
    exe = work / "driver"
    subprocess.run([*cc.split(), "-std=c99", "-O2", "driver.c", "sysid_nn_mrc.c", "-lm", "-o", str(exe)],
                   cwd=work / "c", check=True)
    text = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in U) + "\n"
    c_runs, c_best = [], []
    for _ in range(REPS):
        r = subprocess.run([str(exe), str(C_PASSES)], input=text, capture_output=True, text=True)
        n_read, t_step, csum, t_min = r.stdout.split()
        c_runs.append(float(t_step))
        c_best.append(float(t_min))
    assert int(n_read) == N and abs(float(csum) - rec["i_cmd"].sum()) < 1e-9 * N, "C driver disagrees"
    t_c, t_c_min = statistics.median(c_runs), min(c_best)

    # ---- onnxruntime (per call)
    sess = ort_session(work / "onnx" / "sysid_nn_mrc.onnx")
    n_py = min(PY_STEPS, N)
    state = [np.zeros((len(step.rows), step.depth))]
    got = np.empty(n_py)

    def ort_step(k):
        i, _, state[0] = sess.run(None, {"u": U[k], "state": state[0] if k else np.zeros_like(state[0])})
        got[k] = i[0]

    t_ort = per_step(ort_step, n_py)
    assert np.max(np.abs(got - rec["i_cmd"][:n_py])) < 1e-9, "onnxruntime disagrees"

    # ---- numpy
    ns = NumpyStep(step, "float64")

    def np_step(k):
        if k == 0:
            ns.reset()
        got[k] = ns.step(U[k])[0]

    t_np = per_step(np_step, n_py)
    assert np.max(np.abs(got - rec["i_cmd"][:n_py])) < 1e-9, "numpy step disagrees"

    # ---- torch
    Ut = torch.tensor(U)
    ts = [TorchStep(step)]

    def torch_step(k):
        if k == 0:
            ts[0] = TorchStep(step)
        got[k] = ts[0].step(Ut[k])

    with torch.inference_mode():
        t_torch = per_step(torch_step, n_py)
    assert np.max(np.abs(got - rec["i_cmd"][:n_py])) < 1e-9, "torch step disagrees"

    us = 1e6
    print(f"NN-MRC step ({step.reference.describe().split(',')[0]} + {step.inverse.describe().split(',')[0]}), "
          f"{N} samples of closed-loop motion")
    print(f"  C (cc -std=c99 -O2, double) : {t_c * us:8.3f} us/step  (median of {REPS} x {C_PASSES} passes; "
          f"fastest pass {t_c_min * us:.3f})")
    print(f"  onnxruntime per call        : {t_ort * us:8.3f} us/step  ({t_ort / t_c:.1f}x C)")
    print(f"  numpy                       : {t_np * us:8.3f} us/step  ({t_np / t_c:.1f}x C)")
    print(f"  torch                       : {t_torch * us:8.3f} us/step  ({t_torch / t_c:.1f}x C)")
    print(f"  versions: onnxruntime {ort.__version__}, numpy {np.__version__}, torch {torch.__version__}, "
          f"cc {subprocess.run([*cc.split(), '--version'], capture_output=True, text=True).stdout.splitlines()[0]}")
    print(json.dumps({"benchmark": "export", "metric": "NN-MRC controller step, exported C (double)",
                      "value": round(t_c * us, 4), "unit": "us", "peer": "onnxruntime per-call session.run",
                      "peer_value": round(t_ort * us, 3), "ratio": round(t_ort / t_c, 1),
                      "c_fastest_pass_us": round(t_c_min * us, 4), "numpy_us": round(t_np * us, 3),
                      "torch_us": round(t_torch * us, 3)}))


if __name__ == "__main__":
    main()

"""Benchmark: Levenberg-Marquardt training of an 8-10-10-1 tanh MLP (211 parameters).

Data: ``y = sin(x1) + 0.5 x2 x3 + tanh(x4 - x5) + N(0, 0.01^2)``, ``x ~ U(-1, 1)^8``; 20,000
training, 5,000 validation and 50,000 test samples (the noise floor of the test MSE is 1e-4).

Compared in the same process, single-threaded, float64, same initial weights per seed:

* ``sysid.train.train_lm`` (ours, trainlm defaults, validation early stopping);
* ``torch-levenberg-marquardt`` (PyPI, ``LevenbergMarquardtModule`` defaults, full batch);
* ``scipy.optimize.least_squares(method="lm")`` (MINPACK) with an analytic Jacobian;
* Adam (``torch.optim.Adam``, lr 3e-3, mini-batches of 256).

Metrics: wall time from the start of training to a training MSE <= 1e-3 (best of ``--repeats``
runs stopped at the target: ours with ``goal=1e-3``, the peer's loop broken at the first step
with loss <= 1e-3; median over seeds), the test MSE reached
by a full run, and (ours) the peak resident memory of a child process that trains on
1,000,000 samples.

Run::

    python benchmarks/bench_lm.py            # 3 seeds, memory check on 1e6 samples
    python benchmarks/bench_lm.py --quick    # 1 seed, shorter peer runs, memory on 2e5

The last output line is one JSON object (see ``main``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from sysid.train import normal_equations, train_lm  # noqa: E402

TARGET = 1e-3
SIZES = (8, 10, 10, 1)


def make_data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (n, 8) and targets (n, 1) of the benchmark function with N(0, 0.01^2) noise."""
    X = rng.uniform(-1.0, 1.0, size=(n, 8))
    y = np.sin(X[:, 0]) + 0.5 * X[:, 1] * X[:, 2] + np.tanh(X[:, 3] - X[:, 4]) + rng.normal(0.0, 0.01, n)
    return X, y[:, None]


def make_net(seed: int) -> torch.nn.Sequential:
    """8-10-10-1 tanh MLP with PyTorch's default initialisation under ``torch.manual_seed(seed)``."""
    torch.manual_seed(seed)
    return torch.nn.Sequential(
        torch.nn.Linear(8, 10),
        torch.nn.Tanh(),
        torch.nn.Linear(10, 10),
        torch.nn.Tanh(),
        torch.nn.Linear(10, 1),
    ).double()


def test_mse(net: torch.nn.Module, X: torch.Tensor, y: torch.Tensor) -> float:
    with torch.no_grad():
        return float(((net(X) - y) ** 2).mean())


# ------------------------------------------------------------------------------------ ours
def run_ours(seed: int, data: dict, epochs: int, stop_at_target: bool = False) -> dict:
    """Full training (time to target read by the callback), or, with ``stop_at_target``, training
    with ``goal=TARGET`` (trainlm's performance goal) timed as a whole call."""
    net = make_net(seed)
    hit: list[float] = []
    t0 = time.perf_counter()

    def cb(state) -> None:
        if not hit and state.loss <= TARGET:
            hit.append(time.perf_counter() - t0)

    goal = TARGET if stop_at_target else 0.0
    res = train_lm(net, data["X"], data["y"], data["Xv"], data["yv"], epochs=epochs, goal=goal, callback=cb)
    total = time.perf_counter() - t0
    if stop_at_target:
        hit = [total] if res.stop_reason == "goal" else []
    return {
        "time_to_target_s": hit[0] if hit else None,
        "train_s": total,
        "epochs": res.epochs,
        "stop_reason": res.stop_reason,
        "test_mse": test_mse(net, data["Xt"], data["yt"]),
    }


# ------------------------------------------------------------------------------------ peer
def run_peer(seed: int, data: dict, epochs: int, stop_at_target: bool = False) -> dict:
    import torch_levenberg_marquardt as tlm

    net = make_net(seed)
    X, y = data["X"], data["y"]
    hit: list[float] = []
    t0 = time.perf_counter()
    module = tlm.training.LevenbergMarquardtModule(net)
    ep = 0
    stop = False
    while ep < epochs and not stop:
        ep += 1
        _, loss, stop, _ = module.training_step(X, y)
        if not hit and float(loss) <= TARGET:
            hit.append(time.perf_counter() - t0)
            if stop_at_target:
                break
    total = time.perf_counter() - t0
    return {
        "time_to_target_s": hit[0] if hit else None,
        "train_s": total,
        "epochs": ep,
        "stop_reason": "damping_max" if stop else "epochs",
        "test_mse": test_mse(net, data["Xt"], data["yt"]),
    }


# ------------------------------------------------------------------------------------ scipy
def _unpack(p: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    out, o = [], 0
    for i in range(len(SIZES) - 1):
        n_in, n_out = SIZES[i], SIZES[i + 1]
        W = p[o : o + n_in * n_out].reshape(n_out, n_in)
        o += n_in * n_out
        b = p[o : o + n_out]
        o += n_out
        out.append((W, b))
    return out


def _forward(p: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    acts = [X]
    a = X
    layers = _unpack(p)
    for i, (W, b) in enumerate(layers):
        z = a @ W.T + b
        a = np.tanh(z) if i < len(layers) - 1 else z
        acts.append(a)
    return a[:, 0], acts


def _jacobian(p: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Analytic Jacobian d(output)/d(params), shape (n, P), Fortran order (as MINPACK wants)."""
    _, acts = _forward(p, X)
    layers = _unpack(p)
    n = X.shape[0]
    J = np.empty((n, p.size), order="F")
    offs, o = [], 0
    for W, b in layers:
        offs.append(o)
        o += W.size + b.size
    delta = np.ones((n, 1))
    for li in range(len(layers) - 1, -1, -1):
        W, b = layers[li]
        n_out, n_in = W.shape
        o = offs[li]
        J[:, o : o + n_out * n_in] = (delta[:, :, None] * acts[li][:, None, :]).reshape(n, -1)
        J[:, o + n_out * n_in : o + n_out * n_in + n_out] = delta
        if li > 0:
            delta = (delta @ W) * (1.0 - acts[li] ** 2)
    return J


def run_scipy(seed: int, data: dict, max_nfev: int) -> dict:
    from scipy.optimize import least_squares

    net = make_net(seed)
    p0 = torch.cat([q.detach().reshape(-1) for q in net.parameters()]).numpy().copy()
    X, y = data["X"].numpy(), data["y"].numpy()[:, 0]
    hit: list[float] = []
    t0 = time.perf_counter()

    def fun(p: np.ndarray) -> np.ndarray:
        r = _forward(p, X)[0] - y
        if not hit and float(r @ r) / r.size <= TARGET:
            hit.append(time.perf_counter() - t0)
        return r

    res = least_squares(fun, p0, jac=lambda p: _jacobian(p, X), method="lm", max_nfev=max_nfev)
    total = time.perf_counter() - t0
    pt = res.x
    r = _forward(pt, data["Xt"].numpy())[0] - data["yt"].numpy()[:, 0]
    return {
        "time_to_target_s": hit[0] if hit else None,
        "train_s": total,
        "epochs": int(res.njev),
        "stop_reason": f"status {res.status}",
        "test_mse": float(r @ r) / r.size,
    }


# ------------------------------------------------------------------------------------ adam
def run_adam(seed: int, data: dict, time_cap_s: float) -> dict:
    net = make_net(seed)
    X, y = data["X"], data["y"]
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(seed)
    hit: list[float] = []
    t0 = time.perf_counter()
    ep = 0
    while time.perf_counter() - t0 < time_cap_s:
        ep += 1
        perm = torch.randperm(X.shape[0], generator=gen)
        for i in range(0, X.shape[0], 256):
            idx = perm[i : i + 256]
            opt.zero_grad()
            loss = ((net(X[idx]) - y[idx]) ** 2).mean()
            loss.backward()
            opt.step()
        if not hit and test_mse(net, X, y) <= TARGET:
            hit.append(time.perf_counter() - t0)
    return {
        "time_to_target_s": hit[0] if hit else None,
        "train_s": time.perf_counter() - t0,
        "epochs": ep,
        "stop_reason": f"time cap {time_cap_s:.0f} s",
        "test_mse": test_mse(net, data["Xt"], data["yt"]),
    }


# ------------------------------------------------------------------------------------ memory
def _vm_hwm_mib() -> float:
    """Peak resident set size of this process (MiB).

    Read from ``/proc/self/status`` (``VmHWM``), which belongs to this process image only;
    ``getrusage().ru_maxrss`` of a child started by fork + exec also counts the parent's
    pages from before the exec. Falls back to ``ru_maxrss`` where /proc is missing.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def memory_child(n: int, epochs: int) -> None:
    """Train on ``n`` samples for a few epochs in this process; print peak RSS as JSON."""
    rng = np.random.default_rng(123)
    X, y = make_data(n, rng)
    Xt, yt = torch.from_numpy(X), torch.from_numpy(y)
    del X, y
    net = make_net(0)
    base = _vm_hwm_mib()
    t0 = time.perf_counter()
    res = train_lm(net, Xt, yt, epochs=epochs, max_fail=None)
    el = time.perf_counter() - t0
    peak = _vm_hwm_mib()
    print(
        json.dumps(
            {
                "n": n,
                "epochs": res.epochs,
                "peak_rss_mib": peak,
                "rss_before_training_mib": base,
                "train_s": el,
                "s_per_epoch": el / max(res.epochs, 1),
            }
        )
    )


def measure_memory(n: int, epochs: int) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child", str(n), "--memory-epochs", str(epochs)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ},
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------ main
def _fmt(v: float | None, spec: str) -> str:
    return "not reached" if v is None else format(v, spec)


def _median(vals: list[float | None]) -> float | None:
    got = [v for v in vals if v is not None]
    if len(got) < len(vals) or not got:
        return None
    return statistics.median(got)


def _report(results: dict, who: str, seed: int, r: dict, steps: str = "epochs", timed: bool = True) -> None:
    """Keep one run's result and print its line."""
    results[who].append(r)
    took = f" in {r['train_s']:.2f} s" if timed else ""
    print(f"{who:<6} seed {seed}: time to MSE 1e-3 {_fmt(r['time_to_target_s'], '.3f')} s, "
          f"test MSE {r['test_mse']:.4e}, {r['epochs']} {steps} ({r['stop_reason']}){took}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed, shorter peer runs, smaller memory check")
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds (default 3, 1 with --quick)")
    ap.add_argument(
        "--repeats", type=int, default=None, help="timed runs per seed, best taken (default 3, 1 with --quick)"
    )
    ap.add_argument("--no-peer", action="store_true", help="skip torch-levenberg-marquardt")
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--no-adam", action="store_true")
    ap.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--memory-epochs", type=int, default=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child is not None:
        memory_child(args.memory_child, args.memory_epochs)
        return 0

    n_seeds = args.seeds or (1 if args.quick else 3)
    seeds = list(range(n_seeds))
    rng = np.random.default_rng(2024)
    X, y = make_data(20_000, rng)
    Xv, yv = make_data(5_000, rng)
    Xt, yt = make_data(50_000, rng)
    data = {k: torch.from_numpy(v) for k, v in dict(X=X, y=y, Xv=Xv, yv=yv, Xt=Xt, yt=yt).items()}

    try:
        import torch_levenberg_marquardt as tlm

        peer_version = tlm.__version__
    except Exception as exc:  # noqa: BLE001
        peer_version = None
        print(
            f"# torch-levenberg-marquardt not importable ({exc}); skipping it "
            "(pip install torch-levenberg-marquardt==1.2.3)"
        )
    if args.no_peer:
        peer_version = None

    import scipy

    print(
        f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, 1 thread; "
        f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, torch-levenberg-marquardt {peer_version}"
    )
    print(f"# seeds {seeds}; train 20000 / val 5000 / test 50000; noise variance 1e-4; target train MSE {TARGET}")

    results: dict[str, list[dict]] = {"ours": [], "peer": [], "scipy": [], "adam": []}
    peer_epochs = 40 if args.quick else 150
    repeats = args.repeats or (1 if args.quick else 3)

    def best_time(fn, s: int) -> float | None:
        """Best of ``repeats`` runs stopped at the target (the machine may be shared)."""
        ts = [fn(s, data, epochs=1000, stop_at_target=True)["time_to_target_s"] for _ in range(repeats)]
        return None if any(t is None for t in ts) else min(ts)

    for s in seeds:
        r = run_ours(s, data, epochs=1000)
        r["time_to_target_s"] = best_time(run_ours, s)
        _report(results, "ours", s, r)
        if peer_version is not None:
            r = run_peer(s, data, epochs=peer_epochs)
            r["time_to_target_s"] = best_time(run_peer, s)
            _report(results, "peer", s, r)
        if not args.no_scipy:
            _report(results, "scipy", s, run_scipy(s, data, max_nfev=30 if args.quick else 120), "jacobians")
        if not args.no_adam:
            _report(results, "adam", s, run_adam(s, data, time_cap_s=15.0 if args.quick else 30.0), timed=False)

    med = {k: _median([r["time_to_target_s"] for r in v]) for k, v in results.items() if v}
    ours = med["ours"]
    worst_test = max(r["test_mse"] for r in results["ours"])
    print(
        f"summary ours: median time to MSE 1e-3 {_fmt(ours, '.3f')} s; worst test MSE {worst_test:.4e} "
        f"(target <= 1.05e-4: {'met' if worst_test <= 1.05e-4 else 'NOT met'})"
    )
    for k in ("peer", "scipy", "adam"):
        if k in med:
            ratio = (med[k] / ours) if (med[k] is not None and ours) else None
            print(
                f"summary {k}: median time to MSE 1e-3 {_fmt(med[k], '.3f')} s; ratio {k}/ours "
                f"{_fmt(ratio, '.2f')}; worst test MSE {max(r['test_mse'] for r in results[k]):.4e}"
            )

    # cost of one epoch's normal equations by Jacobian method (ours)
    net = make_net(0)
    ne = {}
    for jac in ("mlp", "vmap"):
        ts = []
        for _ in range(1 if args.quick else 3):
            t0 = time.perf_counter()
            normal_equations(net, data["X"], data["y"], jacobian=jac)
            ts.append(time.perf_counter() - t0)
        ne[jac] = min(ts)
    print(
        f"normal equations J^T J, J^T r (20000 x 211): hand-written MLP backprop + syrk {ne['mlp'] * 1e3:.1f} ms, "
        f"torch.func vmap(jacrev) {ne['vmap'] * 1e3:.1f} ms"
    )

    n_mem = 200_000 if args.quick else 1_000_000
    mem = measure_memory(n_mem, epochs=2 if args.quick else 3)
    print(
        f"memory ours: {mem['n']} samples, peak RSS {mem['peak_rss_mib']:.0f} MiB "
        f"({mem['rss_before_training_mib']:.0f} MiB before training), "
        f"{mem['s_per_epoch']:.2f} s/epoch (target < 1536 MiB for 1e6 samples: "
        f"{'met' if mem['peak_rss_mib'] < 1536 else 'NOT met'})"
    )

    peer_med = med.get("peer")
    out = {
        "benchmark": "lm_mlp",
        "metric": "time_to_mse_1e-3",
        "value": ours,
        "unit": "s",
        "peer": "torch-levenberg-marquardt",
        "peer_value": peer_med,
        "ratio": (peer_med / ours) if (peer_med is not None and ours) else None,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

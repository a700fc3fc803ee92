"""Benchmark: NARX on the Bouc-Wen hysteretic oscillator (Noel & Schoukens' benchmark problem), free run.

The system (Noel & Schoukens, "Hysteretic benchmark with a dynamic nonlinearity", 2016)::

    m_L y'' + c_L y' + k_L y + z = u,    z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

with m_L = 2 kg, c_L = 10 N s/m, k_L = 5e4 N/m, alpha = 5e4 N/m, beta = 1e3 m^-1, gamma = 0.8, delta = -1.1,
nu = 1; input force u [N], output displacement y [m], sampled at 750 Hz. Data as the benchmark's example
integration script builds them: a random-phase multisine (every line of an 8192-sample period in 5-150 Hz, RMS
50 N) defined on the 15 kHz integration grid, integrated from rest at 15 kHz (here RK4 with the input at the half
steps; halving the step changes y by 1.3e-8 m RMS), decimated to 750 Hz by FIR filters in the factors 2, 2, 5,
one extra period simulated and dropped against the filter's edge effect. Training: 5 periods (40,960 samples,
the first period holds the transient from rest) with white Gaussian output noise of RMS 8e-3 mm (the benchmark's
0-375 Hz band-limited noise). Tests, noise-free: a multisine of another phase realisation (the steady-state
period after one transient period, 8192 samples) and a swept sine (40 N, 20 -> 50 Hz linear over 153,000
samples, from rest). Metric: free-run RMSE [m] of the test outputs, the network seeded with the first 10
measured samples.

Network (the same for every method): lags u(t..t-10), y(t-1..t-10) -> 16 -> 16 -> 1, tanh, 641 weights,
Nguyen-Widrow initial weights from seed 0, inputs/targets mapped to [-1, 1]; the last 15% of the training rows
are the validation block.

* ours, series-parallel: ``NARXRegressor`` as ``python -m sysid.fit narx --inputs u --output y --lags
  u=0:10,y=1:10 --hidden 16,16`` trains it: LM with the plateau stop of ``narx`` (``patience=20, tol=3e-4``);
* ours, output-error: ``... --loss simulation``: a series-parallel stage with ``patience=10, tol=1e-3``, then LM
  on the free-run error over 200-sample windows seeded with measured outputs, early stopping on the free-run
  validation error (``SIMULATION_LM``: 50 epochs at most, damping factors 3 and 1/3);
* peer: ``torch-levenberg-marquardt`` (``LevenbergMarquardtModule`` defaults, full batch) on the same
  normalised regressors and initial weights, series-parallel (it has no free-run training), for as many epochs
  as the series-parallel stage of our output-error fit ran, best validation epoch kept; compared with that stage
  at equal epochs.

Run::

    python benchmarks/bench_narx.py            # all three
    python benchmarks/bench_narx.py --quick    # 20 + 5 epochs, no peer: a smoke test (numbers not comparable)

The last output line is one JSON object (see ``main``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from scipy import signal  # noqa: E402

torch.set_num_threads(1)

from sysid.models.lagged import _build_phi  # noqa: E402
from sysid.networks.series import NARX_PLATEAU  # noqa: E402
from sysid.train import (  # noqa: E402
    LMOptions,
    NARXRegressor,
    block_split,
)
from sysid.train.simulation import SIMULATION_LM  # noqa: E402

FS = 750.0  # working sampling frequency [Hz]
UPSAMP = 20  # integration at 15 kHz
N_PERIOD = 8192
NOISE_RMS = 8e-6  # [m]
PARAMS = (2.0, 10.0, 5e4, 5e4, 1e3, 0.8, -1.1, 1.0)  # m_L, c_L, k_L, alpha, beta, gamma, delta, nu
LAGS = {"u": list(range(11)), "y": list(range(1, 11))}
HIDDEN = (16, 16)


# ------------------------------------------------------------------------------------------------ the system
@nb.njit(cache=True)
def _rhs(y, v, z, u, m, c, k, alpha, beta, gamma, delta, nu):
    az = abs(z)
    return v, (u - k * y - c * v - z) / m, alpha * v - beta * (gamma * abs(v) * az ** (nu - 1.0) * z
                                                                + delta * v * az ** nu)


@nb.njit(cache=True)
def _rk4(u2, h, m, c, k, alpha, beta, gamma, delta, nu):
    """RK4 from rest; ``u2`` holds the input at every half step (2n + 1 values -> n steps, n + 1 outputs)."""
    n = (u2.size - 1) // 2
    out = np.zeros(n + 1)
    y = v = z = 0.0
    for i in range(n):
        u0, um, u1 = u2[2 * i], u2[2 * i + 1], u2[2 * i + 2]
        a1, b1, c1 = _rhs(y, v, z, u0, m, c, k, alpha, beta, gamma, delta, nu)
        a2, b2, c2 = _rhs(y + 0.5 * h * a1, v + 0.5 * h * b1, z + 0.5 * h * c1, um, m, c, k, alpha, beta, gamma,
                          delta, nu)
        a3, b3, c3 = _rhs(y + 0.5 * h * a2, v + 0.5 * h * b2, z + 0.5 * h * c2, um, m, c, k, alpha, beta, gamma,
                          delta, nu)
        a4, b4, c4 = _rhs(y + h * a3, v + h * b3, z + h * c3, u1, m, c, k, alpha, beta, gamma, delta, nu)
        y += h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        v += h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        z += h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4)
        out[i + 1] = y
    return out


def _to_750(u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integrate at 15 kHz from the half-step input, decimate y (FIR, 2-2-5), downsample u."""
    y = _rk4(np.r_[u2, u2[-1]], 1.0 / (FS * UPSAMP), *PARAMS)[:-1]
    for q in (2, 2, 5):
        y = signal.decimate(y, q, ftype="fir")
    return u2[::2][::UPSAMP], y


def multisine(rng: np.random.Generator, periods: int, rms: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """``periods`` periods of a random-phase 5-150 Hz multisine from rest (plus one dropped), at 750 Hz."""
    nint = N_PERIOD * UPSAMP
    fres = FS * UPSAMP / nint
    lines = np.arange(1, int(np.ceil(150.0 / fres)) + 1)
    lines = lines[lines >= np.floor(5.0 / fres)]
    U = np.zeros(nint + 1, complex)  # rfft of a 2 * nint grid: the half steps of the 15 kHz integration
    U[lines] = np.exp(2j * np.pi * rng.uniform(size=lines.size))
    u = np.fft.irfft(U, 2 * nint)
    u2 = np.tile(rms * u / np.std(u), periods + 1)
    u, y = _to_750(u2)
    n = periods * N_PERIOD
    return u[:n], y[:n]


def sweep(n: int = 153_000, amp: float = 40.0, f0: float = 20.0, f1: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Linear swept sine from rest, ``n`` samples at 750 Hz (plus 1024 dropped against the filter edge)."""
    m = n + 1024
    t2 = np.arange(2 * m * UPSAMP) / (2 * FS * UPSAMP)
    T = n / FS
    u, y = _to_750(amp * np.sin(2 * np.pi * (f0 * t2 + 0.5 * (f1 - f0) / T * t2 ** 2)))
    return u[:n], y[:n]


def make_data(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    u, y = multisine(rng, 5)
    y = y + NOISE_RMS * rng.standard_normal(y.size)
    ut, yt = multisine(rng, 2)
    us, ys = sweep()
    return {"u": u, "y": y, "ut": ut[N_PERIOD:], "yt": yt[N_PERIOD:], "us": us, "ys": ys}


def free_run_rmse(model: NARXRegressor, u: np.ndarray, y: np.ndarray) -> float:
    p = model.predict({"u": u, "y": y}, mode="free-run")
    ok = np.isfinite(p)
    return float(np.sqrt(np.mean((p[ok] - y[ok]) ** 2)))


# ------------------------------------------------------------------------------------------------ methods
def run_ours_sp(d: dict, epochs: int) -> dict:
    p, tol = NARX_PLATEAU["one-step"]
    m = NARXRegressor(inputs=["u"], output="y", lags=LAGS, hidden=HIDDEN, seed=0,
                      lm=LMOptions(epochs=epochs, patience=p, tol=tol))
    m.fit({"u": d["u"], "y": d["y"]})
    r = m.result_
    return {"time_s": r.elapsed_s, "epochs": r.epochs, "stop": r.stop_reason,
            "test_rmse": free_run_rmse(m, d["ut"], d["yt"]), "sweep_rmse": free_run_rmse(m, d["us"], d["ys"])}


def run_ours(d: dict, epochs: int, sim_epochs: int) -> dict:
    p, tol = NARX_PLATEAU["simulation"]
    m = NARXRegressor(inputs=["u"], output="y", lags=LAGS, hidden=HIDDEN, seed=0,
                      lm=LMOptions(epochs=epochs, patience=p, tol=tol), loss="simulation", window=200,
                      simulation_lm=SIMULATION_LM.replace(epochs=sim_epochs))
    t0 = time.perf_counter()
    m.fit({"u": d["u"], "y": d["y"]})
    total = time.perf_counter() - t0
    sp = copy.copy(m)
    sp.weights_ = m.weights_one_step_
    r1, r2 = m.result_one_step_, m.result_
    return {
        "stage1": {"time_s": r1.elapsed_s, "epochs": r1.epochs, "stop": r1.stop_reason,
               "test_rmse": free_run_rmse(sp, d["ut"], d["yt"]), "sweep_rmse": free_run_rmse(sp, d["us"], d["ys"])},
        "oe": {"time_s": total, "stage_s": r2.elapsed_s, "epochs": r2.epochs, "stop": r2.stop_reason,
               "best_epoch": r2.best_epoch, "test_rmse": free_run_rmse(m, d["ut"], d["yt"]),
               "sweep_rmse": free_run_rmse(m, d["us"], d["ys"])},
        "model": m,
    }


def run_peer(d: dict, template: NARXRegressor, epochs: int) -> dict:
    """torch-levenberg-marquardt on our normalised regressors, from our initial weights, best validation epoch."""
    import torch_levenberg_marquardt as tlm

    m = template
    Phi = _build_phi({"u": d["u"], "y": d["y"]}, m.regressors_, d["y"].size, m.max_shift_)
    Y = d["y"][m.max_shift_:, None]
    tr, va = block_split(Phi.shape[0], (0.85, 0.15))
    Z = torch.from_numpy((Phi - m.x_shift_) * m.x_scale_)
    T = torch.from_numpy((Y - m.y_shift_) * m.y_scale_)
    init = NARXRegressor(inputs=["u"], output="y", lags=LAGS, hidden=HIDDEN, seed=0)
    init._check_lm_params()
    layers = init._init_layers([Phi.shape[1], *HIDDEN, 1])
    net = torch.nn.Sequential(torch.nn.Linear(21, 16), torch.nn.Tanh(), torch.nn.Linear(16, 16), torch.nn.Tanh(),
                              torch.nn.Linear(16, 1)).double()
    with torch.no_grad():
        for lin, (W, b) in zip([net[0], net[2], net[4]], layers, strict=True):
            lin.weight.copy_(torch.from_numpy(W))
            lin.bias.copy_(torch.from_numpy(b))
    module = tlm.training.LevenbergMarquardtModule(net)
    best, best_state, best_ep = np.inf, None, 0
    t0 = time.perf_counter()
    ep = 0
    stop = False
    while ep < epochs and not stop:
        ep += 1
        _, _, stop, _ = module.training_step(Z[tr], T[tr])
        with torch.no_grad():
            v = float(((net(Z[va]) - T[va]) ** 2).mean())
        if v < best:
            best, best_ep = v, ep
            best_state = [p.detach().clone() for p in net.parameters()]
    elapsed = time.perf_counter() - t0
    with torch.no_grad():
        for p, q in zip(net.parameters(), best_state, strict=True):
            p.copy_(q)
    peer = copy.copy(m)
    peer.weights_ = [(net[i].weight.detach().numpy().copy(), net[i].bias.detach().numpy().copy()) for i in (0, 2, 4)]
    return {"time_s": elapsed, "epochs": ep, "best_epoch": best_ep, "stop": "damping_max" if stop else "epochs",
            "test_rmse": free_run_rmse(peer, d["ut"], d["yt"]), "sweep_rmse": free_run_rmse(peer, d["us"], d["ys"])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 + 5 epochs and no peer: a smoke test")
    ap.add_argument("--no-peer", action="store_true", help="skip torch-levenberg-marquardt")
    args = ap.parse_args(argv)
    try:
        import torch_levenberg_marquardt as tlm

        peer_version = tlm.__version__
    except Exception as exc:  # noqa: BLE001
        peer_version = None
        print(f"# torch-levenberg-marquardt not importable ({exc}); skipping the peer "
              "(pip install torch-levenberg-marquardt==1.2.3)")
    if args.no_peer or args.quick:
        peer_version = None
    import scipy

    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, 1 thread, load average "
          f"{os.getloadavg()[0]:.1f}; python {platform.python_version()}, torch {torch.__version__}, numpy "
          f"{np.__version__}, scipy {scipy.__version__}, torch-levenberg-marquardt {peer_version}")
    t0 = time.perf_counter()
    d = make_data(0)
    print(f"# data: train {d['y'].size} samples (noise RMS {NOISE_RMS:g} m), test multisine {d['yt'].size}, sweep "
          f"{d['ys'].size}; generated in {time.perf_counter() - t0:.1f} s")
    sp = run_ours_sp(d, epochs=20 if args.quick else 1000)
    print(f"ours series-parallel: {sp['epochs']} epochs ({sp['stop']}) in {sp['time_s']:.1f} s; free-run RMSE "
          f"multisine {sp['test_rmse']:.3e} m, sweep {sp['sweep_rmse']:.3e} m (targets <= 1.3e-05 m, <= 145 s)")
    ours = run_ours(d, epochs=20 if args.quick else 1000, sim_epochs=5 if args.quick else 50)
    st, oe = ours["stage1"], ours["oe"]
    print(f"ours output-error: series-parallel stage {st['epochs']} epochs ({st['stop']}) in {st['time_s']:.1f} s "
          f"(free-run multisine {st['test_rmse']:.3e} m), then {oe['epochs']} epochs ({oe['stop']}, best "
          f"{oe['best_epoch']}) in {oe['stage_s']:.1f} s; whole fit {oe['time_s']:.1f} s; free-run RMSE multisine "
          f"{oe['test_rmse']:.3e} m, sweep {oe['sweep_rmse']:.3e} m (targets <= 9e-06 m, <= 145 s)")
    peer = None
    if peer_version is not None:
        peer = run_peer(d, ours["model"], epochs=st["epochs"])
        print(f"peer (torch-levenberg-marquardt {peer_version}, series-parallel): {peer['epochs']} epochs "
              f"({peer['stop']}, best {peer['best_epoch']}) in {peer['time_s']:.1f} s; free-run RMSE multisine "
              f"{peer['test_rmse']:.3e} m, sweep {peer['sweep_rmse']:.3e} m; ours at the same epochs "
              f"{st['time_s']:.1f} s, {st['test_rmse']:.3e} m (time ratio {peer['time_s'] / st['time_s']:.2f})")
    print("# details: " + json.dumps({"series_parallel": sp, "output_error": {"stage1": st, **oe}, "peer": peer}))
    result = {
        "benchmark": "narx_bouc_wen",
        "metric": "free-run RMSE, multisine test, output-error fit",
        "value": oe["test_rmse"],
        "unit": "m",
        "peer": f"torch-levenberg-marquardt {peer_version} (series-parallel)" if peer else None,
        "peer_value": peer["test_rmse"] if peer else None,
        "ratio": (peer["test_rmse"] / oe["test_rmse"]) if peer else None,
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

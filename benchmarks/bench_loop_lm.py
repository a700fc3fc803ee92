"""Benchmark: the Jacobian of one Levenberg-Marquardt iteration through the NN-MRC closed loop.

The loop: the reference 5-storey frame, the paper's Table 1 classic Bouc-Wen MR damper, NN-MRC with the test
networks of ``tests/data/export_pair`` (reference 12-5-4-1, inverse 14-13-15-1: P = 515 weights), controller
at 1 kHz, RK4 with 4 substeps, the nominal loop (no noise, no delay, the ideal driver). One case: the harmonic
sweep point at 1.037 omega1 from rest, the top-floor displacement recorded every 10 controller samples. The
measure is the wall time of the full Jacobian ``d x_top / d theta`` (N x P) of that case.

Compared in the same process, single-threaded, float64:

* ours: ``sysid.control.loop_tangent.LoopTangent.run(..., jacobian=True)`` (forward sensitivities carried in
  the compiled kernel), numba pinned to 1 thread, compiled (or loaded from the cache) before timing;
* peer: the same nominal loop written in torch (eager, CPU, float64, 1 thread) following the kernel's
  arithmetic (the substep count chosen as the kernel chooses it, RK4 stages with the exact current filter, the
  harmonic ground acceleration at the stage times, both networks from ring-buffer lags, the command clip and
  the passivity switch), differentiated by torch autograd: reverse mode
  (``torch.autograd.functional.jacobian(..., vectorize=True)``) and forward mode (``torch.func.jacfwd``) are
  both run on a short case (0.05 s) and the faster is the peer (reverse; forward mode is about 12x slower
  there: functorch's batched forward AD costs hundreds of microseconds per 0-dim operation, and the loop is
  mostly those).

The peer's forward ``x_top`` and both of its Jacobians are checked against ours on the short case, and the
peer's on the timed case, to 1e-10 m and 1e-8 of the largest Jacobian entry; the script fails (exit 1) if they
differ. Times: median of ``--repeats`` for ours (5; ``--quick`` 3) and ``--peer-repeats`` (3) for the peer, on a
1 s case (N = 100 outputs; ``--quick`` 0.4 s). The peer's reverse-mode cost grows with the square of the case
length (N grows with it), hence 1 s rather than the 2 s of a loop-tuning case (``--seconds 2`` runs that; a
peer run then takes minutes).

Run::

    python benchmarks/bench_loop_lm.py            # 1 s case, 5 / 3 repeats (~2-3 min)
    python benchmarks/bench_loop_lm.py --quick    # 0.4 s case, 3 / 3 repeats (< 1 min)

The last output line is one JSON object (see ``main``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from sysid.artefacts import load_policy  # noqa: E402
from sysid.control.calibration import calibrate  # noqa: E402
from sysid.control.controllers import NNMRC  # noqa: E402
from sysid.control.excitation import Harmonic, sweep  # noqa: E402
from sysid.control.kernel_layout import (  # noqa: E402
    BW_A,
    BW_AA,
    BW_AB,
    BW_AC,
    BW_AD,
    BW_BETA,
    BW_C0A,
    BW_C0B,
    BW_ETA,
    BW_GAMMA,
    BW_N,
    CH_F,
    CH_FMEAS,
    CH_SELF_INV,
    CH_SELF_REF,
    CH_V,
    CH_X,
    DM_CLASSIC,
    M_ACT,
    M_HI,
    M_LO,
    M_OUT_ACT,
    M_YSCALE_INV,
    M_YSHIFT,
    N_CHANNELS,
    TR_ABS,
    TR_SGN,
)
from sysid.control.loop_tangent import LoopTangent, TangentCase  # noqa: E402
from sysid.control.simulate import ClosedLoop  # noqa: E402
from sysid.models.bouc_wen import MAX_SUB  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAIR = ROOT / "tests" / "data" / "export_pair"
EVERY = 10
CHECK_SECONDS = 0.05  # both torch modes (forward mode is slow)
TOL_X = 1e-10  # m
TOL_J = 1e-8  # relative to the largest |entry| of our Jacobian


# ------------------------------------------------------------------------------------ the peer: torch
class _Net:
    """One packed network (:class:`~sysid.control.kernel.PackedPolicy`) evaluated in torch, its weights taken
    as views of theta."""

    def __init__(self, packed, w_off: int, b_off: int) -> None:
        self.sizes = [int(s) for s in packed.sizes]
        self.chan = [int(c) for c in packed.chan]
        self.delay = [int(d) for d in packed.delay]
        tabs = np.asarray(packed.tabs)
        self.abs_mask = torch.from_numpy(tabs == TR_ABS) if np.any(tabs == TR_ABS) else None
        self.sgn_mask = torch.from_numpy(tabs == TR_SGN) if np.any(tabs == TR_SGN) else None
        self.scale = torch.from_numpy(np.array(packed.scale, dtype=np.float64))
        self.shift = torch.from_numpy(np.array(packed.shift, dtype=np.float64))
        m = packed.misc
        self.act, self.out_act = int(m[M_ACT]), int(m[M_OUT_ACT])
        self.yscale_inv, self.yshift = float(m[M_YSCALE_INV]), float(m[M_YSHIFT])
        self.lo, self.hi = float(m[M_LO]), float(m[M_HI])
        self.w_off, self.b_off = w_off, b_off

    def layers(self, theta: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``(W (out, in), b (out,))`` per layer, views of theta (row-major per layer, as the kernel)."""
        out = []
        wo, bo = self.w_off, self.b_off
        for nin, nout in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            out.append((theta[wo:wo + nout * nin].view(nout, nin), theta[bo:bo + nout]))
            wo += nout * nin
            bo += nout
        return out

    @staticmethod
    def _act(code: int, a: torch.Tensor) -> torch.Tensor:
        if code == 0:
            return torch.tanh(a)
        if code == 1:
            return torch.sigmoid(a)
        if code == 2:
            return torch.relu(a)
        return a

    def __call__(self, layers, hist, k: int, H: int, zero: torch.Tensor) -> torch.Tensor:
        """The network's clipped output at step ``k`` from the ring-buffer history (as ``mlp_eval``)."""
        vals = []
        for c, d in zip(self.chan, self.delay, strict=True):
            kk = k - d
            vals.append(hist[c][kk % H] if kk >= 0 else zero)
        v = torch.stack(vals)
        if self.abs_mask is not None:
            v = torch.where(self.abs_mask, v.abs(), v)
        if self.sgn_mask is not None:
            v = torch.where(self.sgn_mask, torch.sign(v), v)
        a = v * self.scale - self.shift
        nl = len(layers)
        for li, (W, b) in enumerate(layers):
            a = self._act(self.act if li < nl - 1 else self.out_act, torch.addmv(b, W, a))
        y = a[0] * self.yscale_inv + self.yshift
        if math.isfinite(self.lo) or math.isfinite(self.hi):
            y = torch.clamp(y, None if not math.isfinite(self.lo) else self.lo,
                            None if not math.isfinite(self.hi) else self.hi)
        return y


class TorchLoop:
    """The nominal NN-MRC loop of :class:`LoopTangent` in eager torch (classic Bouc-Wen damper only), written
    after ``sysid.control.kernel`` (``control_step``, LAW_REFNN + REAL_MR_NN) and
    ``sysid.control.kernel_plant`` (``_integrate``, ``_deriv``, ``_mr_force``, ``zdot``, ``_damper_rate``)."""

    def __init__(self, loop: ClosedLoop, lt: LoopTangent) -> None:
        if int(loop.plant.kind) != DM_CLASSIC:
            raise SystemExit(f"bench_loop_lm: the torch peer implements the classic Bouc-Wen damper only; the "
                             f"loop's plant is {loop.plant.describe()}")
        self.n = n = loop.frame.n
        self.dt, self.n_sub, self.rk_h = loop.dt, loop.n_sub, loop.rk_h
        d = [float(v) for v in loop._dpar]
        self.aa, self.ab, self.ac, self.ad = d[BW_AA], d[BW_AB], d[BW_AC], d[BW_AD]
        self.c0a, self.c0b = d[BW_C0A], d[BW_C0B]
        self.eta, self.gam, self.bet, self.A, self.nexp = d[BW_ETA], d[BW_GAMMA], d[BW_BETA], d[BW_A], d[BW_N]
        self.filt = self.eta < math.inf
        w = [float(v) for v in loop._w]
        Bf = [float(v) for v in loop._Bf]
        kd = 0.0
        for j in range(n):
            kd -= w[j] * Bf[n + j]
        self.kd = kd
        self.Amat = torch.from_numpy(np.array(loop._A, dtype=np.float64))
        self.Bf = torch.from_numpy(np.array(loop._Bf, dtype=np.float64))
        self.Bg = torch.from_numpy(np.array(loop._Bg, dtype=np.float64))
        self.wx = torch.from_numpy(np.concatenate([loop._w, np.zeros(n)]))
        self.wv = torch.from_numpy(np.concatenate([np.zeros(n), loop._w]))
        self.g, self.imin, self.imax = lt.g, lt.imin, lt.imax
        a, b, c, _ = np.cumsum(lt.sizes)
        self.ref = _Net(lt._ref, 0, int(a))
        self.inv = _Net(lt._inv, int(b), int(c))
        self.H = max(max(self.ref.delay), max(self.inv.delay)) + 1
        self.zero = torch.zeros((), dtype=torch.float64)
        self.one = torch.ones((), dtype=torch.float64)
        self.imin_t = torch.tensor(self.imin, dtype=torch.float64)

    # ---------------------------------------------------------------- plant
    def _rate(self, z: float, v: float, u: float) -> float:
        """``_damper_rate`` of the classic model (floats)."""
        gb = self.gam + self.bet
        n = self.nexp
        if n == 1.0:
            zp = 1.0
        else:
            zs = (self.A / gb) ** (1.0 / n) if gb > 0.0 else 0.0
            az = abs(z)
            zp = (az if az > zs else zs) ** (n - 1.0)
        return gb * n * zp * abs(v) + (self.c0a + self.c0b * u) * self.kd

    def m_sub(self, z: float, v: float, u0: float, i_cmd: float) -> int:
        """The kernel's substep count for the interval (the stiffest damper rate at ``u0`` and at the command)."""
        lam = max(self._rate(z, v, u0), self._rate(z, v, i_cmd))
        need = min(int(math.ceil(lam * self.dt / self.rk_h)), MAX_SUB)
        return max(self.n_sub, need)

    def _coef(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(alpha(u), c0(u))`` of the classic model."""
        return self.aa + u * (self.ab + u * (self.ac + u * self.ad)), self.c0a + self.c0b * u

    def _deriv(self, X: torch.Tensor, z: torch.Tensor, coef, ag: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Stage rates of the frame state and z (``_deriv`` with REAL_MR_CONST, classic damper)."""
        alpha, c0 = coef
        vd = torch.dot(self.wv, X)
        f = alpha * z + c0 * vd
        av = vd.abs()
        if self.nexp == 1.0:
            zd = -self.gam * av * z - self.bet * vd * z.abs() + self.A * vd
        else:
            # |z|^(n-1), 0 at z = 0 with a zero derivative there (as damper_partials), no NaN gradient
            az = z.abs()
            pos = az > 0.0
            azn1 = torch.where(pos, torch.where(pos, az, self.one) ** (self.nexp - 1.0), self.zero)
            zd = -self.gam * av * z * azn1 - self.bet * vd * azn1 * az + self.A * vd
        Xd = torch.addmv(self.Bf * f + self.Bg * ag, self.Amat, X)
        return Xd, zd

    def _integrate(self, k: int, X, z, u0, c, exc: Harmonic, m_sub: int):
        """One controller interval: RK4 over ``m_sub`` substeps with the exact current filter (``_integrate``)."""
        dt = self.dt
        h = dt / m_sub
        if self.filt:
            du = u0 - c
            eh = math.exp(-self.eta * 0.5 * h)
        amp = exc.amplitude
        th = exc.omega * k * dt + exc.phase
        sn, cn = math.sin(th), math.cos(th)
        dth = exc.omega * 0.5 * h
        cd, sd = math.cos(dth), math.sin(dth)
        if self.filt:
            ea = 1.0
            coef_a = self._coef(c + du * ea)
        else:
            coef_a = coef_m = coef_b = self._coef(c)
        hh, h6 = 0.5 * h, h / 6.0
        for _ in range(m_sub):
            if self.filt:
                em = ea * eh
                eb = em * eh
                coef_m = self._coef(c + du * em)
                coef_b = self._coef(c + du * eb)
                ea = eb
            ga = amp * sn
            sn1 = sn * cd + cn * sd
            cn1 = cn * cd - sn * sd
            gm = amp * sn1
            sn = sn1 * cd + cn1 * sd
            cn = cn1 * cd - sn1 * sd
            gb = amp * sn
            k1X, k1z = self._deriv(X, z, coef_a, ga)
            k2X, k2z = self._deriv(X + hh * k1X, z + hh * k1z, coef_m, gm)
            k3X, k3z = self._deriv(X + hh * k2X, z + hh * k2z, coef_m, gm)
            k4X, k4z = self._deriv(X + h * k3X, z + h * k3z, coef_b, gb)
            X = X + h6 * (k1X + 2.0 * k2X + 2.0 * k3X + k4X)
            z = z + h6 * (k1z + 2.0 * k2z + 2.0 * k3z + k4z)
            coef_a = coef_b
        u = c + du * math.exp(-self.eta * dt) if self.filt else c
        return X, z, u

    # ---------------------------------------------------------------- the loop
    def simulate(self, theta: torch.Tensor, case: TangentCase, msub: list[int] | None = None,
                 record: list[int] | None = None) -> torch.Tensor:
        """``x_top`` at the recorded samples of ``case`` (as ``LoopTangent.run``). ``msub``: the substep count
        of every interval (None: chosen here from the state, which needs float values and so plain autograd;
        ``record`` then receives them)."""
        exc = case.excitation
        if not isinstance(exc, Harmonic):
            raise SystemExit(f"bench_loop_lm: the torch peer implements harmonic excitations only, got "
                             f"{type(exc).__name__}")
        dt, n, H = self.dt, self.n, self.H
        n_steps = int(round(case.duration / dt))
        t0, t1 = case.window
        rec0 = int(math.ceil(t0 / dt - 1e-9))
        nrec = max(1, (int(math.ceil(t1 / dt - 1e-9)) - rec0 + EVERY - 1) // EVERY)
        ref_l, inv_l = self.ref.layers(theta), self.inv.layers(theta)
        X = torch.zeros(2 * n, dtype=torch.float64)
        z = self.zero
        u = self.zero
        hist: list[list] = [[None] * H for _ in range(N_CHANNELS)]
        out = []
        for k in range(n_steps + 1):
            slot = k % H
            xd = torch.dot(self.wx, X)
            vd = torch.dot(self.wv, X)
            alpha, c0 = self._coef(u)
            hist[CH_X][slot] = xd
            hist[CH_V][slot] = vd
            hist[CH_FMEAS][slot] = alpha * z + c0 * vd
            y = self.ref(ref_l, hist, k, H, self.zero)
            hist[CH_SELF_REF][slot] = y
            fd = self.g * y
            hist[CH_F][slot] = fd
            c = torch.clamp(self.inv(inv_l, hist, k, H, self.zero), self.imin, self.imax)
            c = torch.where(fd * vd < 0.0, self.imin_t, c)
            hist[CH_SELF_INV][slot] = c
            if k >= rec0 and (k - rec0) % EVERY == 0 and (k - rec0) // EVERY < nrec:
                out.append(X[n - 1])
            if k == n_steps:
                break
            if msub is None:
                m = self.m_sub(z.item(), vd.item(), u.item(), c.item())
                if record is not None:
                    record.append(m)
            else:
                m = msub[k]
            X, z, u = self._integrate(k, X, z, u, c, exc, m)
        return torch.stack(out)

    def jacobian(self, theta: np.ndarray, case: TangentCase, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """``(x_top (N,), d x_top / d theta (N, P))`` by torch autograd: ``mode`` "reverse"
        (``torch.autograd.functional.jacobian``, vectorised) or "forward" (``torch.func.jacfwd``; the substep
        counts come from a no-grad pass first, as vmap cannot read values)."""
        th = torch.from_numpy(np.array(theta, dtype=np.float64))
        if mode == "reverse":
            keep: list[torch.Tensor] = []

            def f(t: torch.Tensor) -> torch.Tensor:
                x = self.simulate(t, case)
                keep.append(x.detach())
                return x

            J = torch.autograd.functional.jacobian(f, th, vectorize=True)
            return keep[-1].numpy(), J.numpy()
        if mode == "forward":
            msub: list[int] = []
            with torch.no_grad():
                self.simulate(th, case, record=msub)

            def g(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
                x = self.simulate(t, case, msub=msub)
                return x, x

            J, x = torch.func.jacfwd(g, has_aux=True)(th)
            return x.numpy(), J.numpy()
        raise ValueError(mode)


# ------------------------------------------------------------------------------------ main
def _machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine()


def _timed(fn, repeats: int) -> tuple[float, list[float], object]:
    """Median wall time of ``repeats`` calls [s], the times, and the last result."""
    ts = []
    res = None
    for _ in range(repeats):
        t = time.perf_counter()
        res = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), ts, res


def _errors(x_ours, J_ours, x_peer, J_peer) -> tuple[float, float]:
    """Largest |x| difference [m] and largest |J| difference relative to our largest |J| entry."""
    if x_ours.shape != x_peer.shape or J_ours.shape != J_peer.shape:
        return math.inf, math.inf
    ex = float(np.max(np.abs(x_ours - x_peer)))
    ej = float(np.max(np.abs(J_ours - J_peer)) / np.max(np.abs(J_ours)))
    return ex, ej


def _check(label: str, ours, x_p: np.ndarray, J_p: np.ndarray) -> bool:
    """Print the peer's agreement with ours; True when within the tolerances."""
    ex_, ej_ = _errors(ours.x_top, ours.d_x_top, x_p, J_p)
    good = ex_ <= TOL_X and ej_ <= TOL_J
    print(f"check {label}: max |x_top diff| {ex_:.2e} m (tol {TOL_X:g}), max |J diff| / max |J| {ej_:.2e} "
          f"(tol {TOL_J:g}): {'ok' if good else 'FAIL'}")
    return good


def _fail() -> int:
    print("bench_loop_lm: FAIL: the torch loop does not reproduce LoopTangent's x_top or its Jacobian",
          file=sys.stderr)
    return 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="0.4 s case, 3 repeats")
    ap.add_argument("--seconds", type=float, default=None,
                    help="simulated length of the timed case (default 1, 0.4 with --quick) [s]")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed runs of ours, median taken (default 5, 3 with --quick)")
    ap.add_argument("--peer-repeats", type=int, default=3, help="timed runs of the peer, median taken (default 3)")
    a = ap.parse_args(argv)
    T = a.seconds or (0.4 if a.quick else 1.0)
    repeats = a.repeats or (3 if a.quick else 5)
    nb.set_num_threads(1)

    loop = ClosedLoop()
    ctl = NNMRC(g=float(calibrate(loop.frame).g_opt_formula),
                reference_policy=load_policy(PAIR / "reference", role="reference"),
                inverse_policy=load_policy(PAIR / "inverse", role="inverse"))
    lt = LoopTangent(loop, ctl, every=EVERY, threads=1)
    theta = lt.theta0
    ex = sweep(loop.omega1, [1.037])[0]
    case = TangentCase(ex, T, (0.0, T), "timed")
    short = TangentCase(ex, CHECK_SECONDS, (0.0, CHECK_SECONDS), "check")
    tiny = TangentCase(ex, 0.005, (0.0, 0.005), "warm-up")
    peer = TorchLoop(loop, lt)

    print(f"# machine: {_machine()}, {os.cpu_count()} cpus, 1 thread; python {platform.python_version()}, "
          f"numpy {np.__version__}, numba {nb.__version__}, torch {torch.__version__}")
    print(f"# loop: {loop.frame.n}-storey frame, classic Bouc-Wen damper (Table 1), NN-MRC "
          f"{'-'.join(map(str, lt._ref.sizes))} reference + {'-'.join(map(str, lt._inv.sizes))} inverse, "
          f"P = {lt.n_params}; dt {loop.dt * 1e3:g} ms, RK4 {loop.n_sub} substeps; {ex.name}, from rest")

    t = time.perf_counter()
    lt.run(theta, [short], jacobian=True)  # compile or load the numba cache
    print(f"ours: first call (compile or cache load) {time.perf_counter() - t:.2f} s")
    for mode in ("reverse", "forward"):  # torch's first-use imports and dispatch caches
        peer.jacobian(theta, tiny, mode)

    # ---- both torch modes on the short case: agreement with ours, and which is faster
    ours_s = lt.run(theta, [short], jacobian=True)[0]
    trial = {}
    ok = True
    for mode in ("reverse", "forward"):
        t = time.perf_counter()
        x_p, J_p = peer.jacobian(theta, short, mode)
        trial[mode] = time.perf_counter() - t
        ok &= _check(f"{short.duration:g} s (N = {ours_s.x_top.size}), torch {mode} ({trial[mode]:.2f} s)",
                     ours_s, x_p, J_p)
    if not ok:
        return _fail()
    mode = min(trial, key=trial.get)
    print(f"torch modes on the {short.duration:g} s case: reverse {trial['reverse']:.2f} s, forward "
          f"{trial['forward']:.2f} s -> peer: {mode} mode")

    # ---- ours on the timed case
    med, ts, run = _timed(lambda: lt.run(theta, [case], jacobian=True)[0], repeats)
    N, P = run.d_x_top.shape
    print(f"case: {T:g} s simulated ({int(round(T / loop.dt))} controller samples) from rest, recorded every "
          f"{EVERY}: N = {N}, P = {P}")
    print(f"ours: LoopTangent.run(jacobian=True), 1 thread: median {med:.4f} s of {repeats} "
          f"({', '.join(f'{v:.4f}' for v in ts)})")

    # ---- the peer on the timed case (its last result checked too)
    med_p, ts_p, (x_p, J_p) = _timed(lambda: peer.jacobian(theta, case, mode), max(1, a.peer_repeats))
    if not _check(f"{T:g} s (N = {N}), torch {mode}", run, x_p, J_p):
        return _fail()
    label = ("forward, torch.func.jacfwd" if mode == "forward"
             else "reverse, torch.autograd.functional.jacobian(vectorize=True)")
    print(f"peer: torch autograd ({label}), 1 thread: median {med_p:.3f} s of {len(ts_p)} "
          f"({', '.join(f'{v:.3f}' for v in ts_p)})")
    print(f"ratio peer / ours: {med_p / med:.1f}x")

    out = {
        "benchmark": "loop_lm",
        "metric": "jacobian_seconds",
        "value": round(med, 5),
        "unit": "s",
        "peer": f"torch {torch.__version__} autograd ({mode})",
        "peer_value": round(med_p, 4),
        "ratio": round(med_p / med, 2),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

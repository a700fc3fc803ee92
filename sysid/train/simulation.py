"""Output-error (simulation) training of a network with output feedback, by Levenberg-Marquardt.

A NARX network ``o(t) = net(z(t))`` reads some of its inputs from its own past output::

    z_j(t) = (T_j(y(t - s_j)) - x_shift_j) * x_scale_j      for the feedback columns j,
    y(t)   = clip(o(t) / y_scale + y_shift)

(``T_j`` the identity, ``abs`` or ``sgn``; the other columns are exogenous regressors). Series-parallel
training fits ``o`` with the *measured* ``y`` in the feedback columns; in use the network is run in free run
(simulation), where errors feed back. :func:`train_lm_simulation` minimises the free-run error itself.

Truncated simulation error over seeded windows
----------------------------------------------
Each record is cut into consecutive windows of ``window`` predicted samples. A window is seeded with the
*measured* output before its first sample (the NARX state is made of past outputs, which are measured, so
every window starts from the true state) and simulated in free run to its end; the residuals are the
simulated minus the measured outputs, in normalised units (``(y_sim - y) * y_scale``). Windows never
straddle record boundaries; the last window of a record is shorter (padded and masked).

This is multiple shooting where each shooting node's initial state is read from the data instead of being
estimated, so there are no extra parameters and no continuity constraints. Compared with a single
simulation of each record it keeps the error growth of a poor initial model bounded (LM stays
well-conditioned even when the series-parallel start drifts in free run), and all windows advance in
parallel, so an epoch costs about one series-parallel epoch (the ``syrk`` of ``J^T J``) plus ``window``
vectorised time steps. The window length matters little for the result: on the Bouc-Wen oscillator
benchmark (``benchmarks/bench_narx.py``; a 36 Hz mode with 1.1% damping, decay time 300 samples) windows of
100, 200, 1000 and 3000 samples gave free-run test errors within 4% of each other after 12 epochs, and 200
is the cheapest per epoch (longer windows mean more sequential steps, shorter ones more ``syrk`` calls).

The Jacobian is exact within each window (forward sensitivities; seeds are data, so their sensitivity is
zero)::

    S(t) = d o(t) / d w = d net / d w |_z(t)  +  sum_j (d net / d z_j) x_scale_j T_j'(y(t - s_j)) / y_scale S(t - s_j)

with ``S = 0`` where the output is clipped. The direct term is the hand-written per-layer backward pass of
:mod:`sysid.train.problems`; ``J^T J`` is accumulated by BLAS ``syrk`` as for series-parallel training.

Memory: ``O(P^2)`` for the normal equations, and ``O((max_shift + K) * B * P)`` for the sensitivities of the
``B`` windows advanced together (``B <= batch``): the last ``max_shift`` steps are the recursion's history and
the ``K = max(max_shift, chunk / B)`` newest steps wait for one ``syrk`` update; plus the training regressors
(``N x n_inputs``). For the 641-weight 21-16-16-1 network on 40,960 samples with 200-sample windows (175
windows together): 3.3 MB + 18 MB + 7 MB.

Early stopping uses the free-run error of the validation records, each simulated whole from its first
``max_shift`` measured samples (a compiled kernel, :func:`_free_run_sse`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numba as nb
import numpy as np
import torch
from torch import nn

from sysid._errors import DataError, FitError
from sysid.models.activations import act_scalar, code
from sysid.models.activations import act_torch_ as _act_fwd
from sysid.models.activations import deriv_from_output as _act_deriv
from sysid.train._runtime import _resolve, _threads
from sysid.train.linalg import _Gram
from sysid.train.options import LMOptions
from sysid.train.problems import _parse_mlp, _Problem, layer_slices
from sysid.train.result import LMResult, LMState

__all__ = ["SIMULATION_LM", "Feedback", "SimulationRecord", "train_lm_simulation"]

_TF = {None: 0, "abs": 1, "sgn": 2}

#: Default options of the output-error stage of :class:`sysid.train.NARXRegressor`
#: (``loss="simulation"``). Damping factors 3 and 1/3 instead of trainlm's 10 and 0.1: on the Bouc-Wen oscillator
#: the accepted damping settles near 2 (trainlm's factors alternate between a rejected 1 and an accepted 10),
#: and the finer factors reach a 6% lower free-run error in 40 epochs, 25% faster (``benchmarks/README.md``).
SIMULATION_LM = LMOptions(epochs=50, mu_dec=1.0 / 3.0, mu_inc=3.0, max_fail=6, patience=10, tol=1e-3)


@dataclass(frozen=True)
class Feedback:
    """Which network inputs read the network's own past output, and the output's scaling.

    Attributes
    ----------
    columns : tuple of int
        Network input columns fed by the output.
    shifts : tuple of int
        Their lags in samples (>= 1).
    transforms : tuple of {None, "abs", "sgn"}
        Transform applied to the fed-back output (physical units) before normalisation.
    x_shift, x_scale : tuple of float
        Normalisation of those columns: ``z = (T(y) - x_shift) * x_scale``.
    y_shift, y_scale : float
        Output normalisation: ``y = o / y_scale + y_shift`` (``o`` the network's output).
    clip : (float, float) or None
        Bounds of ``y`` (physical units), applied before the value is fed back.
    """

    columns: tuple[int, ...]
    shifts: tuple[int, ...]
    transforms: tuple[str | None, ...]
    x_shift: tuple[float, ...]
    x_scale: tuple[float, ...]
    y_shift: float
    y_scale: float
    clip: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        n = len(self.columns)
        if n == 0:
            raise FitError("simulation training needs output feedback: Feedback.columns is empty; an input-only "
                           "model has no free-run error different from its one-step error")
        for name in ("shifts", "transforms", "x_shift", "x_scale"):
            if len(getattr(self, name)) != n:
                raise FitError(f"Feedback.{name} has {len(getattr(self, name))} entries for {n} columns")
        if min(self.shifts) < 1:
            raise FitError(f"Feedback.shifts must be >= 1 (lag 0 is the value being predicted), got {self.shifts}")
        for tf in self.transforms:
            if tf not in _TF:
                raise FitError(f"Feedback transform {tf!r} is not supported; use None, 'abs' or 'sgn'")
        if not self.y_scale or not math.isfinite(self.y_scale):
            raise FitError(f"Feedback.y_scale must be finite and non-zero, got {self.y_scale}")

    @property
    def max_shift(self) -> int:
        """Largest feedback lag in samples (the seed length of a window)."""
        return int(max(self.shifts))


@dataclass(frozen=True)
class SimulationRecord:
    """One record for simulation training.

    Attributes
    ----------
    Z : numpy.ndarray, shape (n, n_inputs)
        Normalised network inputs for samples ``t = T - n .. T - 1`` of the record; the feedback columns
        are ignored (they are computed from the simulated output).
    y : numpy.ndarray, shape (T,)
        Measured output in physical units: ``y[:T - n]`` seeds the simulation, ``y[T - n:]`` are the targets.
        ``T - n`` must be at least :attr:`Feedback.max_shift`.
    """

    Z: np.ndarray
    y: np.ndarray

    @property
    def offset(self) -> int:
        """Index of the first predicted sample."""
        return int(self.y.shape[0] - self.Z.shape[0])


# --------------------------------------------------------------------------------------------
# Compiled free run (validation error and predictions)
# --------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def _free_run(p, sizes, acts, Z, y, m0, cols, shifts, tf, xs, xsc, ys, yshift, lo, hi, has_clip, out):
    """Free run of a flat-parameter MLP from the seeds ``y[:m0]``; writes ``out[m0:]``, returns the SSE.

    The SSE is of the normalised residual ``(y_sim - y) * ys`` over ``t >= m0``.
    """
    L = sizes.size - 1
    wmax = 0
    for i in range(sizes.size):
        if sizes[i] > wmax:
            wmax = sizes[i]
    a = np.empty(wmax)
    nxt = np.empty(wmax)
    n = Z.shape[0]
    n_in = sizes[0]
    nfb = cols.size
    for t in range(m0):
        out[t] = y[t]
    sse = 0.0
    for k in range(n):
        t = m0 + k
        for i in range(n_in):
            a[i] = Z[k, i]
        for j in range(nfb):
            v = out[t - shifts[j]]
            if tf[j] == 1:
                v = abs(v)
            elif tf[j] == 2:
                v = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
            a[cols[j]] = (v - xs[j]) * xsc[j]
        o = 0
        for layer in range(L):
            n_i = sizes[layer]
            n_o = sizes[layer + 1]
            b0 = o + n_i * n_o
            for r in range(n_o):
                s = p[b0 + r]
                base = o + r * n_i
                for c in range(n_i):
                    s += p[base + c] * a[c]
                nxt[r] = act_scalar(acts[layer], s)
            for r in range(n_o):
                a[r] = nxt[r]
            o = b0 + n_o
        val = a[0] / ys + yshift
        if has_clip:
            if val < lo:
                val = lo
            elif val > hi:
                val = hi
        out[t] = val
        e = (val - y[t]) * ys
        sse += e * e
    return sse


# --------------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------------
class _SimulationProblem(_Problem):
    """Windowed simulation error of an MLP with output feedback (see the module docstring)."""

    def __init__(
        self,
        model: nn.Module,
        records: Sequence[SimulationRecord],
        feedback: Feedback,
        window: int,
        val_records: Sequence[SimulationRecord] | None,
        chunk_size: int | None,
        batch: int | None,
    ) -> None:
        mlp = _parse_mlp(model)
        if mlp is None:
            raise FitError(
                "simulation training needs an nn.Sequential of nn.Linear and Tanh/Sigmoid/ReLU/Identity layers"
            )
        if mlp[-1][0].out_features != 1:
            raise FitError(f"simulation training needs a network with one output, got {mlp[-1][0].out_features}")
        if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
            raise FitError(f"window must be an integer >= 1 (predicted samples per window), got {window!r}")
        self.model = model
        self.mlp = mlp
        self.params = [p for p in model.parameters()]
        self.shapes = [p.shape for p in self.params]
        self.sizes = [p.numel() for p in self.params]
        self.n_params = sum(self.sizes)
        self.dtype = self.params[0].dtype
        self.device = self.params[0].device
        self.layer_slices = layer_slices(mlp)
        self.fb = feedback
        n_in = mlp[0][0].in_features
        if max(feedback.columns) >= n_in or min(feedback.columns) < 0:
            raise FitError(f"Feedback.columns {feedback.columns} outside the network's {n_in} inputs")
        self.window = int(window)
        m = feedback.max_shift
        self._check_records(records, n_in, m, "records")
        if val_records:
            self._check_records(val_records, n_in, m, "validation records")
        # ---- windows
        Zs, seeds, targets, masks = [], [], [], []
        H = self.window
        for rec in records:
            n, m0 = rec.Z.shape[0], rec.offset
            for k in range(0, n, H):
                h = min(H, n - k)
                Zw = np.zeros((H, n_in))
                Zw[:h] = rec.Z[k : k + h]
                tw = np.zeros(H)
                tw[:h] = (rec.y[m0 + k : m0 + k + h] - feedback.y_shift) * feedback.y_scale
                mw = np.zeros(H)
                mw[:h] = 1.0
                Zs.append(Zw)
                seeds.append(rec.y[m0 + k - m : m0 + k])
                targets.append(tw)
                masks.append(mw)
        if not Zs:
            raise DataError("simulation training: no samples to predict; pass longer records")
        kw = {"dtype": self.dtype, "device": self.device}
        self.Zw = torch.tensor(np.stack(Zs), **kw)  # (B, H, n_in)
        self.seed = torch.tensor(np.stack(seeds), **kw)  # (B, m) physical
        self.target = torch.tensor(np.stack(targets), **kw)  # (B, H) normalised
        self.mask = torch.tensor(np.stack(masks), **kw)
        self.n_windows = self.Zw.shape[0]
        self.n_residuals = int(self.mask.sum())
        self.chunk = int(chunk_size) if chunk_size else max(256, (1 << 20) // (self.n_params + 1))
        if batch is None:  # sensitivity history <= 64 MiB
            batch = max(1, (8 << 20) // max(1, m * self.n_params))
        self.batch = int(batch)
        self.cols = torch.tensor(feedback.columns, dtype=torch.long, device=self.device)
        self.shifts = list(feedback.shifts)
        self.idx0 = torch.tensor([m - s for s in feedback.shifts], dtype=torch.long, device=self.device)
        self.xs = torch.tensor(feedback.x_shift, **kw)
        self.xsc = torch.tensor(feedback.x_scale, **kw)
        tfc = [_TF[t] for t in feedback.transforms]
        self.abs_m = torch.tensor([c == 1 for c in tfc], device=self.device)
        self.sgn_m = torch.tensor([c == 2 for c in tfc], device=self.device)
        self.any_abs, self.any_sgn = bool(self.abs_m.any()), bool(self.sgn_m.any())
        self.ys, self.yshift = float(feedback.y_scale), float(feedback.y_shift)
        self.clip = feedback.clip
        # ---- validation (compiled free run on numpy arrays)
        self.has_val = bool(val_records)
        self.val = [(np.ascontiguousarray(r.Z, dtype=np.float64), np.ascontiguousarray(r.y, dtype=np.float64),
                     r.offset) for r in (val_records or [])]
        self.n_val = sum(r.Z.shape[0] for r in (val_records or []))
        self._k_sizes = np.array([mlp[0][0].in_features] + [lin.out_features for lin, _ in mlp], dtype=np.int64)
        self._k_acts = np.array([code(a) for _, a in mlp], dtype=np.int64)
        self._k_fb = (np.array(feedback.columns, dtype=np.int64), np.array(feedback.shifts, dtype=np.int64),
                      np.array(tfc, dtype=np.int64), np.array(feedback.x_shift, dtype=np.float64),
                      np.array(feedback.x_scale, dtype=np.float64))

    @staticmethod
    def _check_records(records: Sequence[SimulationRecord], n_in: int, m: int, what: str) -> None:
        for i, r in enumerate(records):
            if r.Z.ndim != 2 or r.Z.shape[1] != n_in:
                raise DataError(f"{what}[{i}]: Z must have shape (n, {n_in}), got {r.Z.shape}")
            if r.y.ndim != 1 or r.offset < m:
                raise DataError(
                    f"{what}[{i}]: y must be 1-D with at least {m} seed samples before the {r.Z.shape[0]} "
                    f"predicted ones (got {r.y.shape})"
                )
            if not (np.isfinite(r.Z).all() and np.isfinite(r.y).all()):
                raise DataError(f"{what}[{i}] contains NaN or inf; interpolate or split the record there")

    # ---- parameter handling
    def flat(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self.params])

    def write_back(self, p: torch.Tensor) -> None:
        with torch.no_grad():
            for dst, src in zip(self.params, torch.split(p.to(self.device, self.dtype), self.sizes), strict=True):
                dst.copy_(src.view(dst.shape))

    def _weights(self, p: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        out = []
        for (lin, _), (o0, o1, o2) in zip(self.mlp, self.layer_slices, strict=True):
            W = p[o0:o1].view(lin.out_features, lin.in_features)
            out.append((W, p[o1:o2] if o2 > o1 else None))
        return out

    # ---- the windowed simulation
    def _simulate(self, p: torch.Tensor, acc: _Gram | None, collect: list | None = None) -> torch.Tensor:
        """SSE of the windows at ``p``; with ``acc`` also accumulate ``[J | r]^T [J | r]``.

        Sensitivities live in ``buf`` (m + K, windows, P + 1), time first: the ``m`` steps before a step
        are its history (zeros before a window's first sample: seeds are data), ``[t, b, P]`` holds the
        residual. Every ``K`` steps the ``K * windows`` rows go to ``syrk`` in one call and the last ``m``
        steps move to the front.
        """
        wb = self._weights(p)
        L = len(wb)
        P = self.n_params
        m = self.fb.max_shift
        H = self.window
        kw = {"dtype": self.dtype, "device": self.device}
        sse = torch.zeros((), **kw)
        for w0 in range(0, self.n_windows, self.batch):
            Z = self.Zw[w0 : w0 + self.batch]
            B = Z.shape[0]
            target = self.target[w0 : w0 + B]
            mask = self.mask[w0 : w0 + B]
            Y = torch.empty(B, m + H, **kw)
            Y[:, :m] = self.seed[w0 : w0 + B]
            if acc is not None:
                K = min(H, max(m, self.chunk // B))
                buf = torch.zeros(m + K, B, P + 1, **kw)
                coef_full = torch.zeros(B, 1, m, **kw)
                k = 0  # rows of the current block
            for t in range(H):
                z = Z[:, t, :].clone()
                v = Y[:, self.idx0 + t]  # (B, n_fb) physical, fed-back outputs
                tv = v
                if self.any_abs:
                    tv = torch.where(self.abs_m, v.abs(), tv)
                if self.any_sgn:
                    tv = torch.where(self.sgn_m, v.sign(), tv)
                z[:, self.cols] = (tv - self.xs) * self.xsc
                a = z
                acts = [z]
                for (W, b), (_, act) in zip(wb, self.mlp, strict=True):
                    a = torch.addmm(b, a, W.T) if b is not None else a @ W.T
                    a = _act_fwd(a, act)
                    acts.append(a)
                o = a[:, 0]
                yh = o / self.ys + self.yshift
                if self.clip is not None:
                    yc = yh.clamp(self.clip[0], self.clip[1])
                    inside = (yh >= self.clip[0]) & (yh <= self.clip[1])
                    on = (yc - self.yshift) * self.ys
                else:
                    yc, on = yh, o
                Y[:, m + t] = yc
                r = (on - target[:, t]) * mask[:, t]
                sse = sse + torch.dot(r, r)
                if collect is not None:
                    collect.append((w0, t, r.clone()))
                if acc is None:
                    continue
                row = buf[m + k, :, :P]  # (B, P) view: S(t) of every window
                # direct term: one reverse pass per sample (single output), parameter order of the module
                delta = torch.ones(B, 1, **kw)
                d = _act_deriv(acts[L], self.mlp[L - 1][1])
                if d is not None:
                    delta = delta * d
                for li in range(L - 1, -1, -1):
                    W, b = wb[li]
                    o0, o1, o2 = self.layer_slices[li]
                    out_f, in_f = W.shape
                    torch.mul(delta.unsqueeze(2), acts[li].unsqueeze(1), out=row[:, o0:o1].view(B, out_f, in_f))
                    if o2 > o1:
                        row[:, o1:o2] = delta
                    delta = delta @ W
                    if li > 0:
                        d = _act_deriv(acts[li], self.mlp[li - 1][1])
                        if d is not None:
                            delta = delta * d
                # recursion through the fed-back outputs: S(t) += sum_j c_j S(t - s_j), one batched product
                coef = delta[:, self.cols] * self.xsc / self.ys
                if self.any_abs:
                    coef = torch.where(self.abs_m, coef * v.sign(), coef)
                if self.any_sgn:
                    coef = torch.where(self.sgn_m, torch.zeros_like(coef), coef)
                coef_full[:, 0, self.idx0] = coef
                row.unsqueeze(1).baddbmm_(coef_full, buf[k : k + m, :, :P].transpose(0, 1))
                if self.clip is not None:
                    row.mul_(inside.unsqueeze(1).to(self.dtype))
                row.mul_(mask[:, t : t + 1])
                buf[m + k, :, P] = r
                k += 1
                if k == K or t == H - 1:
                    acc.add_aug(buf[m : m + k].reshape(k * B, P + 1))
                    buf[:m] = buf[k : k + m].clone()
                    k = 0
        return sse

    # ---- problem API
    def normal_equations(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        acc = _Gram(self.n_params, self.dtype, self.device)
        with torch.no_grad():
            self._simulate(p, acc)
        return acc.result()

    def sse(self, p: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            s = self._simulate(p, None)
        return s if bool(torch.isfinite(s)) else torch.tensor(math.inf, dtype=self.dtype)

    def gradient(self, p: torch.Tensor) -> torch.Tensor:
        return self.normal_equations(p)[1]

    def residuals(self, p: torch.Tensor) -> torch.Tensor:
        """All residuals, shape (n_windows, window), zero at padded samples (for checks; not used by LM)."""
        out = torch.zeros(self.n_windows, self.window, dtype=self.dtype, device=self.device)
        got: list = []
        with torch.no_grad():
            self._simulate(p, None, got)
        for w0, t, r in got:
            out[w0 : w0 + r.shape[0], t] = r
        return out

    def free_run(self, p: torch.Tensor, records: Sequence[tuple[np.ndarray, np.ndarray, int]]) -> tuple[float, int]:
        """SSE (normalised units) and count of the whole-record free run of ``records``."""
        pn = p.detach().cpu().double().numpy()
        cols, shifts, tf, xs, xsc = self._k_fb
        lo, hi = self.clip if self.clip is not None else (0.0, 0.0)
        total, n = 0.0, 0
        for Z, y, m0 in records:
            out = np.empty_like(y)
            total += _free_run(pn, self._k_sizes, self._k_acts, Z, y, m0, cols, shifts, tf, xs, xsc, self.ys,
                               self.yshift, float(lo), float(hi), self.clip is not None, out)
            n += Z.shape[0]
        return (total if math.isfinite(total) else math.inf), n

    def val_sse(self, p: torch.Tensor) -> tuple[torch.Tensor, int]:
        s, n = self.free_run(p, self.val)
        return torch.tensor(s, dtype=self.dtype), n


# --------------------------------------------------------------------------------------------
# Public entry point
# --------------------------------------------------------------------------------------------
def train_lm_simulation(
    model: nn.Module,
    records: Sequence[SimulationRecord],
    feedback: Feedback,
    *,
    window: int = 1000,
    validation: Sequence[SimulationRecord] | None = None,
    options: LMOptions | None = None,
    chunk_size: int | None = None,
    batch: int | None = None,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = torch.float64,
    callback: Callable[[LMState], bool | None] | None = None,
    num_threads: int | Literal["auto"] | None = "auto",
    **lm: Any,
) -> LMResult:
    """Train ``model`` by Levenberg-Marquardt on the windowed free-run (simulation) error.

    Parameters
    ----------
    model : torch.nn.Sequential
        MLP of ``nn.Linear`` and elementwise activations with one output; converted to ``dtype`` and moved to
        ``device`` in place, and left holding the returned weights (best validation epoch).
    records : sequence of SimulationRecord
        Training records (normalised regressors, measured outputs).
    feedback : Feedback
        The feedback columns, their lags and transforms, and the output scaling.
    window : int, default 1000
        Predicted samples per seeded window (see the module docstring).
    validation : sequence of SimulationRecord, optional
        Records whose whole free-run error drives early stopping (``max_fail``, ``patience``).
    options, **lm
        :class:`sysid.train.LMOptions` and field overrides, as in :func:`sysid.train.train_lm`. ``loss`` and
        ``val_loss`` in the result are mean squared *normalised* errors: windowed simulation error on the
        training records, whole free run on the validation records.
    chunk_size : int, optional
        Jacobian rows per ``syrk`` update (default ``2**20 / (P + 1)``).
    batch : int, optional
        Windows simulated together (default: as many as fit an 8 Mi-entry sensitivity history).
    device, dtype, callback, num_threads
        As in :func:`sysid.train.train_lm`.

    Returns
    -------
    LMResult
    """
    from sysid.train.lm import _lm_loop, _options

    opts = _options(options, lm, "train_lm_simulation")
    p_any = next(iter(model.parameters()), None)
    if p_any is None:
        raise FitError("train_lm_simulation: the model has no parameters")
    dev, dt = _resolve(device, dtype, p_any)
    model.to(device=dev, dtype=dt)
    prob = _SimulationProblem(model, records, feedback, int(window), validation, chunk_size, batch)
    with _threads(num_threads if dev.type == "cpu" else None, prob.n_residuals, prob.n_params):
        res = _lm_loop(prob, prob.flat(), opts, callback)
    prob.write_back(res.params)
    return res

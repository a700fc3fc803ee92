"""Levenberg-Marquardt training with MATLAB ``trainlm`` / ``trainbr`` semantics.

Two entry points share one algorithm:

* :func:`train_lm` fits the parameters of a :class:`torch.nn.Module` to targets ``y`` (the
  residual is ``model(X) - y``), with validation early stopping like ``trainlm``.
* :func:`levenberg_marquardt` fits a plain parameter tensor to an arbitrary residual function
  (Bouc-Wen parameters, calibration curves ...).

The objective
-------------
The trainer minimises the *sum* of squared residuals, as in Hagan & Menhaj (1994) and MATLAB's
``trainlm``::

    F(w) = beta * E_D(w) + alpha * E_W(w),   E_D = sum_i r_i(w)^2,   E_W = sum_j w_j^2

with ``beta = 1, alpha = 0`` for plain LM, ``beta = 1, alpha = l2`` for weight decay and MacKay's
evidence updates of ``alpha``, ``beta`` for ``regularization="bayes"`` (``trainbr``). Each epoch
solves the damped normal equations::

    (beta * J^T J + alpha * I + mu * D) dw = -(beta * J^T r + alpha * w)

with ``D = I`` (default, like ``trainlm``) or ``D = diag(beta * J^T J)`` (Marquardt scaling). A
step is accepted if ``F`` decreases; then ``mu *= mu_dec``, otherwise ``mu *= mu_inc`` and the
step is retried until ``mu > mu_max``.

Relation of ``mu`` to other packages
------------------------------------
``J^T J`` here is **not** divided by the number of residuals ``N``. A package that minimises the
mean loss (``mean(r^2)``; e.g. ``torch-levenberg-marquardt`` normalises ``J^T J`` and ``J^T r``
by ``1/N``) solves ``(J^T J / N + mu' I) dw = -J^T r / N``, which is the same step when
``mu' = mu / N``. Our default ``mu = 1e-3`` on 20,000 samples therefore equals ``mu' = 5e-8``
there, and their default ``mu' = 1e-3`` equals our ``mu = 20``. Because the damping adapts by
factors of 10, the two only differ in the first few epochs.

Reported quantities
-------------------
``loss`` and ``val_loss`` are mean squared errors (MSE, in squared target units), the quantity
``goal`` is compared with. ``grad_norm`` is ``||grad F|| / N`` (for plain LM the gradient of
the training MSE, ``||2 J^T r|| / N``), the quantity ``min_grad`` is compared with.

Jacobians
---------
For :class:`torch.nn.Sequential` stacks of :class:`torch.nn.Linear` and elementwise activations
(``Tanh``, ``Sigmoid``, ``ReLU``, ``Identity``) the Jacobian is formed by a hand-written
backward pass per layer, in parameter-major layout, and ``J^T J`` is accumulated with a
symmetric rank-k update (BLAS ``syrk``) on CPU; this is 4-5x faster than
``torch.func.vmap(jacrev)`` for small networks. Other modules use
``torch.func.vmap(torch.func.jacrev(...))`` over samples. Either way the normal equations are
accumulated over row chunks of ``chunk_size`` samples, so memory stays ``O(P^2 + chunk * P)``.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from sysid._errors import DataError, FitError

__all__ = [
    "LMResult",
    "LMState",
    "SMALL_PROBLEM_FLOPS",
    "block_split",
    "levenberg_marquardt",
    "normal_equations",
    "train_lm",
]

#: Lower floor of ``mu`` after successful steps (as in MATLAB ``trainlm``).
MU_MIN = 1e-20

Regularization = Literal["l2", "bayes"] | None
JacobianMode = Literal["auto", "mlp", "vmap", "jacfwd", "jacrev"]

_STOP_REASONS = ("goal", "min_grad", "mu_max", "max_fail", "epochs", "callback")


# --------------------------------------------------------------------------------------------
# Public result types
# --------------------------------------------------------------------------------------------
@dataclass
class LMState:
    """What the per-epoch callback sees.

    Attributes
    ----------
    epoch : int
        Epoch just finished (0 is the initial evaluation before any step).
    mu : float
        Damping after this epoch's step.
    loss : float
        Training MSE (squared target units).
    val_loss : float
        Validation MSE, ``nan`` without validation data.
    grad_norm : float
        ``||grad F|| / N`` at the current weights.
    perf : float
        Current objective ``F = beta * SSE + alpha * ||w||^2``.
    best_epoch : int
        Epoch of the best validation loss so far (or the current epoch without validation).
    best_val_loss : float
        Best validation MSE so far.
    val_fail : int
        Consecutive epochs in which the validation loss rose.
    alpha, beta, gamma : float
        Regularisation weights and effective number of parameters (``gamma = P`` unless
        ``regularization="bayes"``).
    elapsed_s : float
        Wall time since the start of training, s.
    params : torch.Tensor
        The current flat parameter vector (do not modify).
    """

    epoch: int
    mu: float
    loss: float
    val_loss: float
    grad_norm: float
    perf: float
    best_epoch: int
    best_val_loss: float
    val_fail: int
    alpha: float
    beta: float
    gamma: float
    elapsed_s: float
    params: torch.Tensor = field(repr=False)


@dataclass
class LMResult:
    """Outcome of a Levenberg-Marquardt fit.

    Attributes
    ----------
    params : torch.Tensor
        Returned flat parameter vector: the best-validation weights when validation data was
        given, otherwise the final weights (on CPU).
    final_params : torch.Tensor
        Weights at the last epoch (on CPU).
    stop_reason : str
        One of ``"goal"``, ``"min_grad"``, ``"mu_max"``, ``"max_fail"``, ``"epochs"``,
        ``"callback"``.
    epochs : int
        Number of epochs run.
    best_epoch : int
        Epoch whose weights are returned.
    final_loss, final_val_loss : float
        Training / validation MSE at the last epoch.
    best_loss, best_val_loss : float
        Training / validation MSE at ``best_epoch``.
    mu : float
        Final damping.
    alpha, beta, gamma : float
        Final regularisation weights and effective number of parameters.
    n_params, n_residuals : int
        ``P`` and ``N``.
    n_solve_fallbacks : int
        Number of damped systems where Cholesky failed and least squares was used.
    elapsed_s : float
        Training wall time, s.
    history : dict of str to list of float
        Per epoch (0 = initial): ``epoch, mu, loss, val_loss, grad_norm, perf, alpha, beta,
        gamma, time_s``.
    """

    params: torch.Tensor
    final_params: torch.Tensor
    stop_reason: str
    epochs: int
    best_epoch: int
    final_loss: float
    final_val_loss: float
    best_loss: float
    best_val_loss: float
    mu: float
    alpha: float
    beta: float
    gamma: float
    n_params: int
    n_residuals: int
    n_solve_fallbacks: int
    elapsed_s: float
    history: dict[str, list[float]]

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no tensors, no history)."""
        out = {
            k: getattr(self, k)
            for k in (
                "stop_reason",
                "epochs",
                "best_epoch",
                "final_loss",
                "final_val_loss",
                "best_loss",
                "best_val_loss",
                "mu",
                "alpha",
                "beta",
                "gamma",
                "n_params",
                "n_residuals",
                "n_solve_fallbacks",
                "elapsed_s",
            )
        }
        return out


# --------------------------------------------------------------------------------------------
# Data split
# --------------------------------------------------------------------------------------------
def block_split(n: int, fractions: Sequence[float] = (0.7, 0.15, 0.15)) -> tuple[np.ndarray, ...]:
    """Split ``range(n)`` into contiguous, unshuffled index blocks.

    Time series must not be shuffled before splitting (neighbouring samples are correlated,
    so a shuffled validation set leaks the training data). This is MATLAB's ``divideblock``.

    Parameters
    ----------
    n : int
        Number of samples.
    fractions : sequence of float
        Fraction of each block, in order (e.g. train, validation, test). Must be >= 0 and sum
        to 1 (within 1e-9).

    Returns
    -------
    tuple of numpy.ndarray
        One ``int64`` index array per fraction; together they cover ``0..n-1`` in order. Block
        boundaries are ``round(n * cumsum(fractions))``.
    """
    n = int(n)
    if n < 0:
        raise DataError(f"block_split: n must be >= 0, got {n}")
    fr = np.asarray(list(fractions), dtype=float)
    if fr.ndim != 1 or fr.size == 0 or np.any(fr < 0) or abs(fr.sum() - 1.0) > 1e-9:
        raise DataError(
            f"block_split: fractions must be non-negative and sum to 1, got {list(fractions)}; "
            "e.g. use (0.7, 0.15, 0.15)"
        )
    edges = np.rint(np.concatenate([[0.0], np.cumsum(fr)]) * n).astype(np.int64)
    edges[-1] = n
    return tuple(np.arange(edges[i], edges[i + 1], dtype=np.int64) for i in range(fr.size))


# --------------------------------------------------------------------------------------------
# Linear algebra helpers
# --------------------------------------------------------------------------------------------
try:  # BLAS syrk halves the flops of J^T J on CPU
    from scipy.linalg import blas as _blas

    _SYRK = {torch.float64: _blas.dsyrk, torch.float32: _blas.ssyrk}
except Exception:  # pragma: no cover - scipy is a dependency
    _SYRK = {}


class _Gram:
    """Accumulator of ``J^T J``, ``J^T r`` and ``r^T r`` over chunks of Jacobian rows.

    Rows are added as the augmented, parameter-major block ``[J | r]^T`` of shape (P + 1, n),
    so one symmetric rank-k update (BLAS ``syrk`` on CPU, ``addmm`` elsewhere) gives all three.
    """

    def __init__(self, n_params: int, dtype: torch.dtype, device: torch.device) -> None:
        self.p = n_params
        self.dtype = dtype
        self.device = device
        self.use_syrk = device.type == "cpu" and dtype in _SYRK
        q = n_params + 1
        if self.use_syrk:
            np_dt = np.float64 if dtype == torch.float64 else np.float32
            self._g_np = np.zeros((q, q), dtype=np_dt, order="F")
        else:
            self.G = torch.zeros(q, q, dtype=dtype, device=device)

    def add_aug_t(self, A: torch.Tensor) -> None:
        """Add rows given as the augmented block ``A = [J | r]^T`` of shape (P + 1, n), C-contiguous."""
        if self.use_syrk:
            a = A.numpy().T  # (n, P + 1), Fortran-ordered: no copy
            _SYRK[self.dtype](1.0, a, beta=1.0, c=self._g_np, trans=1, lower=0, overwrite_c=1)
        else:
            self.G.addmm_(A, A.T)

    def add_rows(self, J: torch.Tensor, r: torch.Tensor) -> None:
        """Add rows given as ``J`` of shape (n, P) and residuals ``r`` (n,)."""
        A = torch.empty(self.p + 1, J.shape[0], dtype=self.dtype, device=self.device)
        A[: self.p].copy_(J.T)
        A[self.p].copy_(r)
        self.add_aug_t(A)

    def result(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.use_syrk:  # syrk fills the upper triangle only
            G = torch.from_numpy(np.ascontiguousarray(self._g_np))
            G = torch.triu(G) + torch.triu(G, 1).T
        else:
            G = self.G
        p = self.p
        return G[:p, :p].contiguous(), G[:p, p].clone(), G[p, p].clone()


def _solve_spd(A: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, bool]:
    """Solve ``A x = b`` for symmetric ``A``: Cholesky, least squares if it is not positive definite.

    Returns ``(x, used_fallback)``.
    """
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) == 0:
        return torch.cholesky_solve(b.unsqueeze(1), L).squeeze(1), False
    if A.device.type == "cpu":
        x = torch.linalg.lstsq(A, b.unsqueeze(1), driver="gelsd").solution.squeeze(1)
    else:
        x = torch.linalg.pinv(A, hermitian=True) @ b
    return x, True


def _trace_inv_spd(A: torch.Tensor) -> float:
    """``trace(A^-1)`` of a symmetric positive-definite matrix (pseudo-inverse if it is not)."""
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) != 0:
        return float(torch.trace(torch.linalg.pinv(A, hermitian=True)))
    eye = torch.eye(A.shape[0], dtype=A.dtype, device=A.device)
    Linv = torch.linalg.solve_triangular(L, eye, upper=False)
    return float((Linv * Linv).sum())


#: Below this many multiply-adds per epoch (N * P^2) training runs single-threaded by default:
#: for small problems thread start-up and spin-waiting cost more than they gain, and on a busy
#: machine the spinning threads slow the fit down by 5-50x.
SMALL_PROBLEM_FLOPS = 1e8


@contextlib.contextmanager
def _threads(num_threads: int | str | None, n_residuals: int, n_params: int):
    """Temporarily limit torch's and BLAS's thread pools (restored on exit)."""
    if num_threads == "auto":
        num_threads = 1 if n_residuals * float(n_params) ** 2 < SMALL_PROBLEM_FLOPS else None
    if num_threads is None:
        yield
        return
    if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
        raise FitError(f"num_threads must be 'auto', None or an integer >= 1, got {num_threads!r}")
    from threadpoolctl import threadpool_limits  # a dependency of scikit-learn

    old = torch.get_num_threads()
    torch.set_num_threads(num_threads)
    try:
        with threadpool_limits(limits=num_threads, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(old)


@contextlib.contextmanager
def _quiet_forward_ad():
    """Silence torch's own deprecation warning on the first forward-mode AD call (torch 2.10+)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=DeprecationWarning)
        yield


# --------------------------------------------------------------------------------------------
# Problems: what the LM loop needs from a model / residual function
# --------------------------------------------------------------------------------------------
class _Problem:
    n_params: int
    n_residuals: int
    has_val: bool

    def normal_equations(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def sse(self, p: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def gradient(self, p: torch.Tensor) -> torch.Tensor:
        """``J^T r`` without forming ``J^T J`` (one backward pass)."""
        raise NotImplementedError

    def val_sse(self, p: torch.Tensor) -> tuple[torch.Tensor, int]:
        raise NotImplementedError


_ACTS = {nn.Tanh: "tanh", nn.Sigmoid: "logistic", nn.ReLU: "relu", nn.Identity: "identity"}


def _parse_mlp(model: nn.Module) -> list[tuple[nn.Linear, str]] | None:
    """Return [(linear, activation), ...] if ``model`` is a plain MLP the fast path supports."""
    if not isinstance(model, nn.Sequential) or len(model) == 0:
        return None
    layers: list[tuple[nn.Linear, str]] = []
    for mod in model:
        if isinstance(mod, nn.Linear):
            layers.append((mod, "identity"))
        elif type(mod) in _ACTS and layers and layers[-1][1] == "identity":
            if _ACTS[type(mod)] != "identity":
                layers[-1] = (layers[-1][0], _ACTS[type(mod)])
        elif isinstance(mod, nn.Identity):
            continue
        else:
            return None
    if not layers or len(list(model.buffers())) > 0:
        return None
    trainable = [p for p in model.parameters() if p.requires_grad]
    if len(trainable) != len(list(model.parameters())):
        return None
    return layers


def _act_fwd(z: torch.Tensor, act: str) -> torch.Tensor:
    if act == "tanh":
        return z.tanh_()
    if act == "logistic":
        return z.sigmoid_()
    if act == "relu":
        return z.relu_()
    return z


def _act_deriv(a: torch.Tensor, act: str) -> torch.Tensor | None:
    """Derivative of the activation from its output ``a`` (None for identity)."""
    if act == "tanh":
        return 1.0 - a * a
    if act == "logistic":
        return a * (1.0 - a)
    if act == "relu":
        return (a > 0).to(a.dtype)
    return None


class _ModuleProblem(_Problem):
    """Residual ``model(X) - y`` of a module; Jacobian by manual MLP backprop or torch.func."""

    def __init__(
        self,
        model: nn.Module,
        X: torch.Tensor,
        y: torch.Tensor,
        X_val: torch.Tensor | None,
        y_val: torch.Tensor | None,
        chunk_size: int | None,
        jacobian: str,
    ) -> None:
        self.model = model
        self.params = [p for p in model.parameters() if p.requires_grad]
        if not self.params:
            raise FitError("train_lm: the model has no trainable parameters; set requires_grad=True")
        self.names = [n for n, p in model.named_parameters() if p.requires_grad]
        self.shapes = [p.shape for p in self.params]
        self.sizes = [p.numel() for p in self.params]
        self.n_params = sum(self.sizes)
        self.dtype = self.params[0].dtype
        self.device = self.params[0].device
        n = X.shape[0]
        self.n_samples = n
        self.n_out = y.reshape(n, -1).shape[1] if n > 0 else 1
        self.n_residuals = n * self.n_out
        if chunk_size is None:
            chunk_size = max(256, min(n, (1 << 20) // (self.n_params + 1)))
        if chunk_size < 1:
            raise DataError(f"train_lm: chunk_size must be >= 1, got {chunk_size}")
        self.chunk = int(chunk_size)
        self.eval_chunk = max(self.chunk, 65536)

        mlp = _parse_mlp(model)
        if jacobian == "auto":
            jacobian = "mlp" if mlp is not None and X.ndim == 2 else "vmap"
        if jacobian == "mlp" and (mlp is None or X.ndim != 2):
            raise FitError(
                "train_lm: jacobian='mlp' needs an nn.Sequential of nn.Linear and Tanh/Sigmoid/ReLU/"
                "Identity layers and 2-D inputs; use jacobian='vmap' for other modules"
            )
        if jacobian not in ("mlp", "vmap", "jacfwd"):
            raise FitError(f"train_lm: unknown jacobian={jacobian!r}; use 'auto', 'mlp', 'vmap' or 'jacfwd'")
        self.mode = jacobian
        self.mlp = mlp
        y2 = y.reshape(n, self.n_out)
        if self.mode == "mlp":
            self.XT = X.T.contiguous()  # (d, n): parameter-major layout
            self.YT = y2.T.contiguous()  # (m, n)
            self.layer_slices = []
            o = 0
            for lin, _ in mlp:
                w = lin.weight.numel()
                b = lin.bias.numel() if lin.bias is not None else 0
                self.layer_slices.append((o, o + w, o + w + b))
                o += w + b
            self._buf: dict[int, torch.Tensor] = {}
        else:
            self.X = X
            self.Y = y2
        self.has_val = X_val is not None
        if self.has_val:
            nv = X_val.shape[0]
            yv = y_val.reshape(nv, -1)
            if yv.shape[1] != self.n_out:
                raise DataError(f"train_lm: y_val has {yv.shape[1]} outputs per sample but y has {self.n_out}")
            self.n_val = nv * self.n_out
            if self.mode == "mlp":
                self.XvT = X_val.T.contiguous()
                self.YvT = yv.T.contiguous()
            else:
                self.Xv = X_val
                self.Yv = yv

    # ---- parameter handling
    def flat(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self.params])

    def unflatten(self, p: torch.Tensor) -> list[torch.Tensor]:
        return [t.view(s) for t, s in zip(torch.split(p, self.sizes), self.shapes, strict=True)]

    def write_back(self, p: torch.Tensor) -> None:
        with torch.no_grad():
            for dst, src in zip(self.params, self.unflatten(p.to(self.device, self.dtype)), strict=True):
                dst.copy_(src)

    # ---- manual MLP path (transposed layout)
    def _mlp_weights(self, p: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        out = []
        for (lin, _), (o0, o1, o2) in zip(self.mlp, self.layer_slices, strict=True):
            W = p[o0:o1].view(lin.out_features, lin.in_features)
            b = p[o1:o2] if o2 > o1 else None
            out.append((W, b))
        return out

    def _mlp_forward(self, wb, XT: torch.Tensor, keep: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        a = XT
        acts = [a]
        for (W, b), (_, act) in zip(wb, self.mlp, strict=True):
            z = torch.addmm(b.unsqueeze(1), W, a) if b is not None else W @ a
            a = _act_fwd(z, act)
            if keep:
                acts.append(a)
        return a, acts

    def _mlp_chunk(self, wb, XT: torch.Tensor, YT: torch.Tensor, acc: _Gram) -> None:
        n = XT.shape[1]
        out, acts = self._mlp_forward(wb, XT, keep=True)
        R = out - YT  # (m, n)
        buf = self._buf.get(n)
        if buf is None:
            buf = torch.empty(self.n_params + 1, n, dtype=self.dtype, device=self.device)
            self._buf[n] = buf
        L = len(wb)
        derivs = [_act_deriv(acts[i + 1], self.mlp[i][1]) for i in range(L)]
        for k in range(self.n_out):
            delta = torch.zeros(self.mlp[-1][0].out_features, n, dtype=self.dtype, device=self.device)
            delta[k] = 1.0
            if derivs[-1] is not None:
                delta = delta * derivs[-1]
            for li in range(L - 1, -1, -1):
                W, b = wb[li]
                o0, o1, o2 = self.layer_slices[li]
                out_f, in_f = W.shape
                torch.mul(delta.unsqueeze(1), acts[li].unsqueeze(0), out=buf[o0:o1].view(out_f, in_f, n))
                if o2 > o1:
                    buf[o1:o2].copy_(delta)
                if li > 0:
                    delta = W.T @ delta
                    if derivs[li - 1] is not None:
                        delta.mul_(derivs[li - 1])
            buf[self.n_params].copy_(R[k])
            acc.add_aug_t(buf)

    def _mlp_grad(self, wb, XT: torch.Tensor, YT: torch.Tensor) -> torch.Tensor:
        g = torch.zeros(self.n_params, dtype=self.dtype, device=self.device)
        L = len(wb)
        n = XT.shape[1]
        for i in range(0, n, self.eval_chunk):
            out, acts = self._mlp_forward(wb, XT[:, i : i + self.eval_chunk], keep=True)
            delta = out - YT[:, i : i + self.eval_chunk]
            d = _act_deriv(acts[L], self.mlp[L - 1][1])
            if d is not None:
                delta = delta * d
            for li in range(L - 1, -1, -1):
                W, _ = wb[li]
                o0, o1, o2 = self.layer_slices[li]
                g[o0:o1].add_((delta @ acts[li].T).reshape(-1))
                if o2 > o1:
                    g[o1:o2].add_(delta.sum(1))
                if li > 0:
                    delta = W.T @ delta
                    d = _act_deriv(acts[li], self.mlp[li - 1][1])
                    if d is not None:
                        delta.mul_(d)
        return g

    def _mlp_sse(self, wb, XT: torch.Tensor, YT: torch.Tensor) -> torch.Tensor:
        s = torch.zeros((), dtype=self.dtype, device=self.device)
        n = XT.shape[1]
        for i in range(0, n, self.eval_chunk):
            out, _ = self._mlp_forward(wb, XT[:, i : i + self.eval_chunk], keep=False)
            s = s + ((out - YT[:, i : i + self.eval_chunk]) ** 2).sum()
        return s

    # ---- torch.func path
    def _param_dict(self, p: torch.Tensor) -> dict[str, torch.Tensor]:
        return dict(zip(self.names, self.unflatten(p), strict=True))

    def _func_forward(self, p: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
        out = torch.func.functional_call(self.model, self._param_dict(p), (X,))
        return out.reshape(X.shape[0], self.n_out)

    def _func_chunk(self, p: torch.Tensor, X: torch.Tensor, Y: torch.Tensor, acc: _Gram) -> None:
        def single(pp: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            return self._func_forward(pp, x.unsqueeze(0)).squeeze(0)

        jac = torch.func.jacrev(single) if self.mode == "vmap" else torch.func.jacfwd(single)
        with _quiet_forward_ad():
            J = torch.func.vmap(jac, in_dims=(None, 0))(p, X)  # (n, m, P)
        with torch.no_grad():
            r = (self._func_forward(p, X) - Y).reshape(-1)
        acc.add_rows(J.reshape(-1, self.n_params).detach(), r)

    def _func_sse(self, p: torch.Tensor, X: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
        s = torch.zeros((), dtype=self.dtype, device=self.device)
        with torch.no_grad():
            for i in range(0, X.shape[0], self.eval_chunk):
                out = self._func_forward(p, X[i : i + self.eval_chunk])
                s = s + ((out - Y[i : i + self.eval_chunk]) ** 2).sum()
        return s

    # ---- problem API
    def normal_equations(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        acc = _Gram(self.n_params, self.dtype, self.device)
        if self.mode == "mlp":
            wb = self._mlp_weights(p)
            n = self.XT.shape[1]
            with torch.no_grad():
                for i in range(0, n, self.chunk):
                    self._mlp_chunk(wb, self.XT[:, i : i + self.chunk], self.YT[:, i : i + self.chunk], acc)
        else:
            for i in range(0, self.X.shape[0], self.chunk):
                self._func_chunk(p, self.X[i : i + self.chunk], self.Y[i : i + self.chunk], acc)
        return acc.result()

    def sse(self, p: torch.Tensor) -> torch.Tensor:
        if self.mode == "mlp":
            with torch.no_grad():
                return self._mlp_sse(self._mlp_weights(p), self.XT, self.YT)
        return self._func_sse(p, self.X, self.Y)

    def gradient(self, p: torch.Tensor) -> torch.Tensor:
        if self.mode == "mlp":
            with torch.no_grad():
                return self._mlp_grad(self._mlp_weights(p), self.XT, self.YT)
        g = torch.zeros(self.n_params, dtype=self.dtype, device=self.device)
        for i in range(0, self.X.shape[0], self.eval_chunk):
            X, Y = self.X[i : i + self.eval_chunk], self.Y[i : i + self.eval_chunk]
            out, vjp = torch.func.vjp(lambda q, X=X: self._func_forward(q, X), p)
            g += vjp((out - Y).detach())[0].detach()
        return g

    def val_sse(self, p: torch.Tensor) -> tuple[torch.Tensor, int]:
        if self.mode == "mlp":
            with torch.no_grad():
                return self._mlp_sse(self._mlp_weights(p), self.XvT, self.YvT), self.n_val
        return self._func_sse(p, self.Xv, self.Yv), self.n_val


class _FunctionProblem(_Problem):
    """Residual ``residual_fn(p, *data_chunk)`` of a plain parameter vector."""

    def __init__(
        self,
        residual_fn: Callable[..., torch.Tensor],
        p0: torch.Tensor,
        data: tuple[torch.Tensor, ...],
        val_residual_fn: Callable[..., torch.Tensor] | None,
        val_data: tuple[torch.Tensor, ...],
        jac_fn: Callable[..., torch.Tensor] | None,
        jacobian: str,
        chunk_size: int | None,
    ) -> None:
        self.fn = residual_fn
        self.data = data
        self.vfn = val_residual_fn
        self.vdata = val_data
        self.jac_fn = jac_fn
        self.n_params = p0.numel()
        self.dtype = p0.dtype
        self.device = p0.device
        if data:
            n = data[0].shape[0]
            for d in data:
                if d.shape[0] != n:
                    raise DataError(
                        "levenberg_marquardt: all data tensors must have the same length along dim 0 "
                        f"(got {[int(t.shape[0]) for t in data]})"
                    )
            self.n_rows = n
            self.chunk = int(chunk_size) if chunk_size else n
        else:
            self.n_rows = 1
            self.chunk = 1
        self.n_residuals = self._count_residuals(p0)
        if jacobian == "auto":
            per_chunk = self.n_residuals * min(self.chunk, self.n_rows) / self.n_rows
            jacobian = "jacfwd" if self.n_params <= per_chunk else "jacrev"
        if jacobian not in ("jacfwd", "jacrev"):
            raise FitError(f"levenberg_marquardt: unknown jacobian={jacobian!r}; use 'auto', 'jacfwd' or 'jacrev'")
        self.mode = jacobian
        self.has_val = val_residual_fn is not None

    def _slice(self, i: int, j: int) -> tuple[torch.Tensor, ...]:
        return tuple(d[i:j] for d in self.data)

    def _residual(self, p: torch.Tensor, i: int, j: int) -> torch.Tensor:
        return self.fn(p, *self._slice(i, j)).reshape(-1)

    def _count_residuals(self, p: torch.Tensor) -> int:
        with torch.no_grad():
            return sum(self._residual(p, i, i + self.chunk).numel() for i in range(0, self.n_rows, self.chunk))

    def normal_equations(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        acc = _Gram(self.n_params, self.dtype, self.device)
        for i in range(0, self.n_rows, self.chunk):
            j = i + self.chunk
            chunk = self._slice(i, j)
            if self.jac_fn is not None:
                J = self.jac_fn(p, *chunk)
            else:
                jf = torch.func.jacfwd if self.mode == "jacfwd" else torch.func.jacrev
                with _quiet_forward_ad():
                    J = jf(lambda q, *c: self.fn(q, *c).reshape(-1))(p, *chunk)
            with torch.no_grad():
                r = self._residual(p, i, j)
            J = J.detach().reshape(r.numel(), self.n_params)
            acc.add_rows(J.contiguous(), r)
        return acc.result()

    def sse(self, p: torch.Tensor) -> torch.Tensor:
        s = torch.zeros((), dtype=self.dtype, device=self.device)
        with torch.no_grad():
            for i in range(0, self.n_rows, self.chunk):
                r = self._residual(p, i, i + self.chunk)
                s = s + torch.dot(r, r)
        return s

    def gradient(self, p: torch.Tensor) -> torch.Tensor:
        g = torch.zeros(self.n_params, dtype=self.dtype, device=self.device)
        for i in range(0, self.n_rows, self.chunk):
            j = i + self.chunk
            chunk = self._slice(i, j)
            if self.jac_fn is not None:
                with torch.no_grad():
                    r = self._residual(p, i, j)
                g += self.jac_fn(p, *chunk).detach().reshape(r.numel(), self.n_params).T @ r
            else:
                r, vjp = torch.func.vjp(lambda q, c=chunk: self.fn(q, *c).reshape(-1), p)
                g += vjp(r.detach())[0].detach()
        return g

    def val_sse(self, p: torch.Tensor) -> tuple[torch.Tensor, int]:
        with torch.no_grad():
            r = self.vfn(p, *self.vdata).reshape(-1)
        return torch.dot(r, r), r.numel()


# --------------------------------------------------------------------------------------------
# The LM loop
# --------------------------------------------------------------------------------------------
def _check_options(mu, mu_dec, mu_inc, mu_max, epochs, max_fail, regularization, l2) -> None:
    if not (mu > 0 and math.isfinite(mu)):
        raise FitError(f"mu must be a positive finite number, got {mu}")
    if not (0 < mu_dec < 1):
        raise FitError(f"mu_dec must be in (0, 1), got {mu_dec}")
    if not (mu_inc > 1):
        raise FitError(f"mu_inc must be > 1, got {mu_inc}")
    if not (mu_max > mu):
        raise FitError(f"mu_max ({mu_max}) must be larger than the initial mu ({mu})")
    if epochs < 0:
        raise FitError(f"epochs must be >= 0, got {epochs}")
    if max_fail is not None and max_fail < 1:
        raise FitError(f"max_fail must be >= 1 or None (no validation stop), got {max_fail}")
    if regularization not in (None, "l2", "bayes"):
        raise FitError(f"regularization must be None, 'l2' or 'bayes', got {regularization!r}")
    if l2 < 0:
        raise FitError(f"l2 must be >= 0, got {l2}")


def _lm_loop(
    prob: _Problem,
    p: torch.Tensor,
    *,
    mu: float,
    mu_dec: float,
    mu_inc: float,
    mu_max: float,
    min_grad: float,
    epochs: int,
    goal: float,
    max_fail: int | None,
    regularization: Regularization,
    l2: float,
    marquardt_scaling: bool,
    callback: Callable[[LMState], bool | None] | None,
) -> LMResult:
    _check_options(mu, mu_dec, mu_inc, mu_max, epochs, max_fail, regularization, l2)
    t0 = time.perf_counter()
    P = prob.n_params
    N = prob.n_residuals
    if N == 0:
        raise DataError("no residuals to fit: the training data is empty")
    dtype, device = p.dtype, p.device
    eye = torch.ones(P, dtype=dtype, device=device)

    if regularization == "bayes":
        alpha, beta = 0.0, 1.0  # trainbr starts as plain LM
    elif regularization == "l2":
        alpha, beta = float(l2), 1.0
    else:
        alpha, beta = 0.0, 1.0
    gamma = float(P)

    G, g, _ = prob.normal_equations(p)
    # the loss is always evaluated by the plain forward pass (the Gram's r^T r can differ by rounding)
    sse = float(prob.sse(p))
    ssw = float(torch.dot(p, p))
    perf = beta * sse + alpha * ssw

    def grad_vec() -> torch.Tensor:
        return 2.0 * (beta * g + alpha * p)

    hist: dict[str, list[float]] = {
        k: [] for k in ("epoch", "mu", "loss", "val_loss", "grad_norm", "perf", "alpha", "beta", "gamma", "time_s")
    }
    has_val = prob.has_val
    val_loss = float("nan")
    if has_val:
        vs, nv = prob.val_sse(p)
        val_loss = float(vs) / nv
    best_p = p.clone()
    best_epoch = 0
    best_val = val_loss
    best_loss = sse / N
    val_fail = 0
    n_fallback = 0
    epoch = 0
    stop: str | None = None

    def record() -> bool:
        gn = float(torch.linalg.vector_norm(grad_vec())) / N
        el = time.perf_counter() - t0
        for k, v in (
            ("epoch", epoch),
            ("mu", mu),
            ("loss", sse / N),
            ("val_loss", val_loss),
            ("grad_norm", gn),
            ("perf", perf),
            ("alpha", alpha),
            ("beta", beta),
            ("gamma", gamma),
            ("time_s", el),
        ):
            hist[k].append(float(v))
        if callback is None:
            return False
        state = LMState(
            epoch=epoch,
            mu=mu,
            loss=sse / N,
            val_loss=val_loss,
            grad_norm=gn,
            perf=perf,
            best_epoch=best_epoch,
            best_val_loss=best_val,
            val_fail=val_fail,
            alpha=alpha,
            beta=beta,
            gamma=gamma,
            elapsed_s=el,
            params=p,
        )
        return bool(callback(state))

    if record():
        stop = "callback"

    while stop is None:
        # ---- stopping criteria at the current point (order as in trainlm)
        if sse / N <= goal:
            stop = "goal"
        elif epoch >= epochs:
            stop = "epochs"
        elif mu >= mu_max:
            stop = "mu_max"
        elif hist["grad_norm"][-1] <= min_grad:
            stop = "min_grad"
        elif has_val and max_fail is not None and val_fail >= max_fail:
            stop = "max_fail"
        if stop is not None:
            break

        # ---- Levenberg-Marquardt step
        Gd = beta * G
        if marquardt_scaling:
            dg = torch.diagonal(Gd)
            floor = 1e-12 * max(float(dg.max()), 1e-300)
            diag = dg.clamp_min(floor)
        else:
            diag = eye
        rhs = -(beta * g + alpha * p)
        base = Gd.clone()
        base.diagonal().add_(alpha)
        accepted = False
        while mu <= mu_max:
            A = base.clone()
            A.diagonal().add_(mu * diag)
            dx, fb = _solve_spd(A, rhs)
            n_fallback += int(fb)
            if bool(torch.isfinite(dx).all()):
                p2 = p + dx
                sse2 = float(prob.sse(p2))
                ssw2 = float(torch.dot(p2, p2))
                perf2 = beta * sse2 + alpha * ssw2
                if math.isfinite(perf2) and perf2 < perf:
                    p, sse, ssw, perf = p2, sse2, ssw2, perf2
                    mu = max(mu * mu_dec, MU_MIN)
                    accepted = True
                    break
            mu *= mu_inc
        epoch += 1

        if accepted:
            if regularization != "bayes" and (sse / N <= goal or epoch >= epochs):
                # training stops at the top of the loop: the gradient (for the record and the
                # callback) is enough, J^T J at the final point is never used
                g = prob.gradient(p)
            else:
                G, g, _ = prob.normal_equations(p)
            if regularization == "bayes":
                # MacKay / Foresee-Hagan updates of the hyperparameters (trainbr)
                if alpha > 0:
                    H = beta * G
                    H.diagonal().add_(alpha)
                    gamma = P - alpha * _trace_inv_spd(H)
                else:
                    gamma = float(P)
                gamma = min(max(gamma, 0.0), float(P))
                alpha = 1.0 if ssw == 0 else gamma / (2.0 * ssw)
                beta = (N - gamma) / (2.0 * sse) if sse > 0 else beta
                if beta <= 0:
                    beta = 1.0 / max(sse, 1e-300)
            perf = beta * sse + alpha * ssw

        # ---- validation check
        if has_val:
            vs, nv = prob.val_sse(p)
            val_loss = float(vs) / nv
            if math.isfinite(val_loss) and (not math.isfinite(best_val) or val_loss < best_val):
                best_val, best_epoch, best_p, best_loss, val_fail = val_loss, epoch, p.clone(), sse / N, 0
            elif not math.isfinite(val_loss) or val_loss > best_val:
                val_fail += 1
        else:
            best_epoch, best_loss = epoch, sse / N

        if record():
            stop = "callback"

    if not has_val:
        best_p = p
        best_val = float("nan")
    return LMResult(
        params=best_p.detach().cpu().clone(),
        final_params=p.detach().cpu().clone(),
        stop_reason=stop,
        epochs=epoch,
        best_epoch=best_epoch,
        final_loss=sse / N,
        final_val_loss=val_loss,
        best_loss=best_loss,
        best_val_loss=best_val,
        mu=mu,
        alpha=alpha,
        beta=beta,
        gamma=gamma,
        n_params=P,
        n_residuals=N,
        n_solve_fallbacks=n_fallback,
        elapsed_s=time.perf_counter() - t0,
        history=hist,
    )


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------
def _resolve(device: str | torch.device | None, dtype: torch.dtype | str | None, like: torch.Tensor):
    dev = torch.device(device) if device is not None else like.device
    if dtype is None:
        dt = torch.float64
    elif isinstance(dtype, str):
        dt = {"float64": torch.float64, "float32": torch.float32, "double": torch.float64, "float": torch.float32}.get(
            dtype
        )
        if dt is None:
            raise FitError(f"dtype must be 'float64' or 'float32', got {dtype!r}")
    else:
        dt = dtype
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise FitError(f"device={str(dev)!r} requested but CUDA is not available; use device='cpu'")
    return dev, dt


def _as_tensor(a: Any, name: str, dev: torch.device, dt: torch.dtype) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(a) if not isinstance(a, torch.Tensor) else a)
    t = t.to(device=dev, dtype=dt)
    if t.ndim == 0:
        raise DataError(f"{name} must have a sample dimension (got a scalar)")
    if not bool(torch.isfinite(t).all()):
        raise DataError(f"{name} contains NaN or inf; drop or interpolate those samples before training")
    return t


def normal_equations(
    model: nn.Module,
    X: Any,
    y: Any,
    *,
    chunk_size: int | None = None,
    jacobian: JacobianMode = "auto",
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """``J^T J``, ``J^T r`` and the sum of squared residuals of ``r = model(X) - y``.

    Parameters
    ----------
    model : torch.nn.Module
        The model; its parameter dtype/device are used.
    X, y : array-like or torch.Tensor
        Inputs (samples along dim 0) and targets.
    chunk_size : int, optional
        Samples per Jacobian chunk (default: ``2**20 / (P + 1)``, i.e. 8 MiB of float64).
    jacobian : {"auto", "mlp", "vmap", "jacfwd"}
        Jacobian method (see module docstring).

    Returns
    -------
    JtJ : torch.Tensor, shape (P, P)
    Jtr : torch.Tensor, shape (P,)
    sse : float
    """
    p0 = next(model.parameters())
    Xt = _as_tensor(X, "X", p0.device, p0.dtype)
    yt = _as_tensor(y, "y", p0.device, p0.dtype)
    prob = _ModuleProblem(model, Xt, yt, None, None, chunk_size, jacobian)
    with _threads("auto" if p0.device.type == "cpu" else None, prob.n_residuals, prob.n_params):
        G, g, s = prob.normal_equations(prob.flat())
    return G, g, float(s)


def train_lm(
    model: nn.Module,
    X: Any,
    y: Any,
    X_val: Any = None,
    y_val: Any = None,
    *,
    mu: float = 1e-3,
    mu_dec: float = 0.1,
    mu_inc: float = 10.0,
    mu_max: float = 1e10,
    min_grad: float = 1e-7,
    epochs: int = 1000,
    goal: float = 0.0,
    max_fail: int | None = 6,
    regularization: Regularization = None,
    l2: float = 0.0,
    marquardt_scaling: bool = False,
    chunk_size: int | None = None,
    jacobian: JacobianMode = "auto",
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = torch.float64,
    callback: Callable[[LMState], bool | None] | None = None,
    num_threads: int | Literal["auto"] | None = "auto",
) -> LMResult:
    """Train ``model`` by Levenberg-Marquardt on ``model(X) ~ y`` (MATLAB ``trainlm`` semantics).

    The model is converted to ``dtype`` and moved to ``device`` in place; at the end its
    parameters hold the returned weights (best validation epoch when validation data is given).
    The algorithm has no randomness: the same initial weights and data give the same result.

    Parameters
    ----------
    model : torch.nn.Module
        Model mapping a batch ``X`` (samples along dim 0) to outputs of shape ``(n,)`` or
        ``(n, m)``. Modules that mix samples (batch norm) are not supported.
    X, y : array-like or torch.Tensor
        Training inputs and targets (targets in their physical units; MSE is in squared units).
    X_val, y_val : array-like or torch.Tensor, optional
        Validation data for early stopping. Build it with :func:`block_split` on time-ordered
        data (never a shuffled split).
    mu : float, default 1e-3
        Initial damping (sum-of-squares convention; see module docstring for ``mu / N``).
    mu_dec, mu_inc : float, default 0.1, 10
        Damping factors after a successful / failed step.
    mu_max : float, default 1e10
        Training stops when ``mu`` reaches this.
    min_grad : float, default 1e-7
        Stop when ``||grad F|| / N`` falls to this.
    epochs : int, default 1000
        Maximum number of epochs (one accepted or finally rejected LM step each).
    goal : float, default 0
        Stop when the training MSE falls to this (squared target units).
    max_fail : int or None, default 6
        Stop after this many consecutive epochs of rising validation loss; None disables it.
    regularization : {None, "l2", "bayes"}
        ``"l2"``: add ``l2 * ||w||^2`` to the sum of squares. ``"bayes"``: MacKay's Bayesian
        regularisation as in ``trainbr`` (alpha, beta and the effective number of parameters
        ``gamma`` re-estimated after every accepted step; best used on normalised data and
        without validation data).
    l2 : float, default 0
        Weight-decay coefficient for ``regularization="l2"`` (relative to the *sum* of squares).
    marquardt_scaling : bool, default False
        Damp with ``diag(J^T J)`` instead of the identity.
    chunk_size : int, optional
        Samples per Jacobian chunk; memory is ``O(P^2 + chunk_size * P)``.
    jacobian : {"auto", "mlp", "vmap", "jacfwd"}
        ``"mlp"``: hand-written backprop for Linear/activation stacks (fastest; chosen by
        ``"auto"`` when possible); ``"vmap"``: ``vmap(jacrev)`` over samples; ``"jacfwd"``:
        ``vmap(jacfwd)`` over samples.
    device : str or torch.device, optional
        Where to train (default: the model's current device); ``"cuda"`` works when available.
    dtype : torch.dtype or {"float64", "float32"}, default float64
    callback : callable, optional
        ``callback(state: LMState) -> bool | None`` after every epoch (and once for epoch 0);
        return True to stop (reason ``"callback"``), e.g. for optuna pruning.
    num_threads : int, "auto" or None, default "auto"
        CPU threads for torch and BLAS during training (restored afterwards). ``"auto"`` uses
        one thread when an epoch is small (``N * P^2 <`` :data:`SMALL_PROBLEM_FLOPS`), where
        threads only add overhead, and leaves the current setting otherwise; None leaves it.

    Returns
    -------
    LMResult

    Raises
    ------
    DataError
        Inputs with NaN/inf, mismatched shapes.
    FitError
        Invalid options or a model without trainable parameters.
    """
    p_any = next(iter(model.parameters()), None)
    if p_any is None:
        raise FitError("train_lm: the model has no parameters")
    dev, dt = _resolve(device, dtype, p_any)
    model.to(device=dev, dtype=dt)
    Xt = _as_tensor(X, "X", dev, dt)
    yt = _as_tensor(y, "y", dev, dt)
    if Xt.shape[0] != yt.shape[0]:
        raise DataError(f"X has {Xt.shape[0]} samples but y has {yt.shape[0]}; pass matching arrays")
    Xv = yv = None
    if (X_val is None) != (y_val is None):
        raise DataError("pass both X_val and y_val, or neither")
    if X_val is not None:
        Xv = _as_tensor(X_val, "X_val", dev, dt)
        yv = _as_tensor(y_val, "y_val", dev, dt)
        if Xv.shape[0] != yv.shape[0]:
            raise DataError(f"X_val has {Xv.shape[0]} samples but y_val has {yv.shape[0]}")
        if Xv.shape[0] == 0:
            Xv = yv = None
    prob = _ModuleProblem(model, Xt, yt, Xv, yv, chunk_size, jacobian)
    n_out_model = None
    with torch.no_grad():
        probe = model(Xt[:1]) if Xt.shape[0] else None
        if probe is not None:
            n_out_model = probe.numel()
    if n_out_model is not None and n_out_model != prob.n_out:
        raise DataError(
            f"the model gives {n_out_model} outputs per sample but y has {prob.n_out}; "
            "reshape y to (n_samples, n_outputs)"
        )
    with _threads(num_threads if dev.type == "cpu" else None, prob.n_residuals, prob.n_params):
        res = _lm_loop(
            prob,
            prob.flat(),
            mu=mu,
            mu_dec=mu_dec,
            mu_inc=mu_inc,
            mu_max=mu_max,
            min_grad=min_grad,
            epochs=epochs,
            goal=goal,
            max_fail=max_fail,
            regularization=regularization,
            l2=l2,
            marquardt_scaling=marquardt_scaling,
            callback=callback,
        )
    prob.write_back(res.params)
    return res


def levenberg_marquardt(
    residual_fn: Callable[..., torch.Tensor],
    p0: Any,
    *,
    data: Sequence[Any] = (),
    val_residual_fn: Callable[..., torch.Tensor] | None = None,
    val_data: Sequence[Any] = (),
    jac_fn: Callable[..., torch.Tensor] | None = None,
    jacobian: Literal["auto", "jacfwd", "jacrev"] = "auto",
    chunk_size: int | None = None,
    mu: float = 1e-3,
    mu_dec: float = 0.1,
    mu_inc: float = 10.0,
    mu_max: float = 1e10,
    min_grad: float = 1e-7,
    epochs: int = 1000,
    goal: float = 0.0,
    max_fail: int | None = 6,
    regularization: Regularization = None,
    l2: float = 0.0,
    marquardt_scaling: bool = False,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = torch.float64,
    callback: Callable[[LMState], bool | None] | None = None,
    num_threads: int | Literal["auto"] | None = "auto",
) -> LMResult:
    """Least-squares fit of a parameter vector by Levenberg-Marquardt (same algorithm as :func:`train_lm`).

    Minimises ``sum(residual_fn(p, *data)**2)`` over the 1-D tensor ``p``.

    Parameters
    ----------
    residual_fn : callable
        ``residual_fn(p, *data_chunk) -> Tensor`` of residuals (any shape; flattened). Must be
        written in torch operations so ``torch.func`` can differentiate it (unless ``jac_fn``).
    p0 : array-like or torch.Tensor
        Initial parameters, 1-D.
    data : sequence of tensors, optional
        Tensors sliced along dim 0 into chunks of ``chunk_size`` rows and passed to
        ``residual_fn``; the residuals of one chunk must depend on that chunk only.
    val_residual_fn, val_data : optional
        Validation residuals ``val_residual_fn(p, *val_data)`` for early stopping.
    jac_fn : callable, optional
        ``jac_fn(p, *data_chunk) -> Tensor`` of shape ``(n_residuals_chunk, P)``.
    jacobian : {"auto", "jacfwd", "jacrev"}
        Automatic Jacobian; ``"auto"`` takes forward mode when ``P <= n_residuals``.
    chunk_size : int, optional
        Rows of ``data`` per chunk (default: all).
    mu, mu_dec, mu_inc, mu_max, min_grad, epochs, goal, max_fail, regularization, l2,
    marquardt_scaling, callback, num_threads
        As in :func:`train_lm` (``loss`` is the mean of squared residuals).
    device, dtype
        Where and in which precision to fit (default: ``p0``'s device, float64).

    Returns
    -------
    LMResult
        ``result.params`` is the fitted vector (best validation point if validation is used).
    """
    p_t = torch.as_tensor(p0)
    dev, dt = _resolve(device, dtype, p_t)
    p_t = p_t.detach().to(device=dev, dtype=dt).reshape(-1).clone()
    d = tuple(
        _as_tensor(a, "data", dev, dt) if not isinstance(a, torch.Tensor) or a.is_floating_point() else a.to(dev)
        for a in data
    )
    vd = tuple(
        _as_tensor(a, "val_data", dev, dt) if not isinstance(a, torch.Tensor) or a.is_floating_point() else a.to(dev)
        for a in val_data
    )
    prob = _FunctionProblem(residual_fn, p_t, d, val_residual_fn, vd, jac_fn, jacobian, chunk_size)
    with _threads(num_threads if dev.type == "cpu" else None, prob.n_residuals, prob.n_params):
        return _lm_loop(
            prob,
            p_t,
            mu=mu,
            mu_dec=mu_dec,
            mu_inc=mu_inc,
            mu_max=mu_max,
            min_grad=min_grad,
            epochs=epochs,
            goal=goal,
            max_fail=max_fail,
            regularization=regularization,
            l2=l2,
            marquardt_scaling=marquardt_scaling,
            callback=callback,
        )

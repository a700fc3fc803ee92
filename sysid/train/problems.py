"""What the Levenberg-Marquardt loop needs from a model: the problem adapters.

A problem gives, at a flat parameter vector ``p``, the normal equations ``(J^T J, J^T r, r^T r)``, the
sum of squared residuals, the gradient ``J^T r`` alone and the validation sum of squares:

* :class:`_ModuleProblem`: residual ``model(X) - y`` of a :class:`torch.nn.Module`. For
  :class:`torch.nn.Sequential` stacks of :class:`torch.nn.Linear` and elementwise activations
  (:mod:`sysid.models.activations`) the Jacobian comes from a hand-written backward pass per layer in
  parameter-major layout, accumulated by BLAS ``syrk``; other modules use ``torch.func.vmap(jacrev)``
  (or ``jacfwd``) over samples.
* :class:`_FunctionProblem`: an arbitrary residual function of a parameter tensor (``torch.func``
  Jacobians or a user ``jac_fn``).

:func:`normal_equations` gives the normal equations of a module's problem at its current parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from sysid._errors import DataError, FitError
from sysid.models.activations import MODULES as _ACTS
from sysid.models.activations import act_torch_ as _act_fwd
from sysid.models.activations import deriv_from_output as _act_deriv
from sysid.train._runtime import _as_tensor, _quiet_forward_ad, _threads
from sysid.train.linalg import _Gram

__all__ = ["normal_equations"]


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


def layer_slices(mlp: list[tuple[nn.Linear, str]]) -> list[tuple[int, int, int]]:
    """``(weight start, bias start, end)`` of each layer in the flat parameter vector (weights, then bias)."""
    out, o = [], 0
    for lin, _ in mlp:
        w = lin.weight.numel()
        b = lin.bias.numel() if lin.bias is not None else 0
        out.append((o, o + w, o + w + b))
        o += w + b
    return out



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
            self.layer_slices = layer_slices(mlp)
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
# the backward pass of the batch Jacobian; train/simulation.py has the per-sample sensitivity
# recursion of the output-error loss (duplicates): the same chain-rule loop shape, other operations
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
        self.fn, self.data, self.jac_fn = residual_fn, data, jac_fn
        self.vfn, self.vdata = val_residual_fn, val_data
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


def normal_equations(
    model: nn.Module,
    X: Any,
    y: Any,
    *,
    chunk_size: int | None = None,
    jacobian: str = "auto",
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
        Jacobian method (see :mod:`sysid.train.lm`).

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

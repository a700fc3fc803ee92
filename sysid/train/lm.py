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
(``Tanh``, ``Sigmoid``, ``ReLU``, ``Identity``; :mod:`sysid.models.activations`) the Jacobian is formed by
a hand-written backward pass per layer, in parameter-major layout, and ``J^T J`` is accumulated with a
symmetric rank-k update (BLAS ``syrk``) on CPU; this is 4-5x faster than
``torch.func.vmap(jacrev)`` for small networks. Other modules use
``torch.func.vmap(torch.func.jacrev(...))`` over samples. Either way the normal equations are
accumulated over row chunks of ``chunk_size`` samples, so memory stays ``O(P^2 + chunk * P)``.

Layout of the package
---------------------
:mod:`sysid.train.options` (:class:`LMOptions`), :mod:`sysid.train.result` (:class:`LMState`,
:class:`LMResult`), :mod:`sysid.train.linalg` (the Gram accumulator, damped solves),
:mod:`sysid.train.problems` (what the loop needs from a model, and :func:`normal_equations` of a module),
:mod:`sysid.train.mlp` and :mod:`sysid.train.narx` (the scikit-learn estimators), this module (the loop and
the two entry points).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import torch
from torch import nn

from sysid._errors import DataError, FitError
from sysid.train._runtime import SMALL_PROBLEM_FLOPS, _as_tensor, _resolve, _threads
from sysid.train.linalg import _solve_spd, _trace_inv_spd
from sysid.train.options import LMOptions, Regularization
from sysid.train.problems import _FunctionProblem, _ModuleProblem, _Problem, normal_equations
from sysid.train.result import STOP_REASONS as _STOP_REASONS
from sysid.train.result import LMResult, LMState
from sysid.train.split import block_split

__all__ = [
    "MU_MIN",
    "LMOptions",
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

JacobianMode = Literal["auto", "mlp", "vmap", "jacfwd", "jacrev"]
_ = (_STOP_REASONS, Regularization, _ModuleProblem)  # re-exported for callers of the former single module


# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------
def _options(options: LMOptions | None, overrides: dict[str, Any], where: str) -> LMOptions:
    """``options`` (default :class:`LMOptions`) with the flat keyword arguments ``overrides`` applied."""
    if options is not None and not isinstance(options, LMOptions):
        raise FitError(f"{where}: options must be an LMOptions, got {type(options).__name__}; "
                       "build it with LMOptions(...) or LMOptions.from_dict(d)")
    base = options if options is not None else LMOptions()
    return base.replace(**overrides)


# --------------------------------------------------------------------------------------------
# The LM loop
# --------------------------------------------------------------------------------------------
def _plateau(best: list[float], patience: int, tol: float) -> bool:
    """True when the best loss has not fallen below ``(1 - tol)`` times its value ``patience`` epochs ago."""
    now, then = best[-1], best[-1 - patience]
    if not math.isfinite(then):
        return False
    return not (math.isfinite(now) and now < (1.0 - tol) * then)


def _lm_loop(
    prob: _Problem,
    p: torch.Tensor,
    opts: LMOptions,
    callback: Callable[[LMState], bool | None] | None,
) -> LMResult:
    mu, mu_dec, mu_inc, mu_max = opts.mu, opts.mu_dec, opts.mu_inc, opts.mu_max
    min_grad, epochs, goal, max_fail = opts.min_grad, opts.epochs, opts.goal, opts.max_fail
    regularization, l2, marquardt_scaling = opts.regularization, opts.l2, opts.marquardt_scaling
    patience, tol = opts.patience, opts.tol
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
    # best monitored loss after each epoch (validation MSE, else training MSE), for the plateau stop
    best_trace = [best_val if has_val else best_loss]

    def record() -> bool:
        gn = float(torch.linalg.vector_norm(grad_vec())) / N
        el = time.perf_counter() - t0
        row = {"epoch": epoch, "mu": mu, "loss": sse / N, "val_loss": val_loss, "grad_norm": gn, "perf": perf,
               "alpha": alpha, "beta": beta, "gamma": gamma}
        for k, v in row.items():
            hist[k].append(float(v))
        hist["time_s"].append(float(el))
        if callback is None:
            return False
        state = LMState(**row, best_epoch=best_epoch, best_val_loss=best_val, val_fail=val_fail, elapsed_s=el, params=p)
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
        elif patience is not None and epoch >= patience and _plateau(best_trace, patience, tol):
            stop = "patience"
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
        best_trace.append(best_val if has_val else best_loss)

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
def train_lm(
    model: nn.Module,
    X: Any,
    y: Any,
    X_val: Any = None,
    y_val: Any = None,
    *,
# the public LM entry points share these keywords by design (duplicates: train/simulation.py)
    options: LMOptions | None = None,
    chunk_size: int | None = None,
    jacobian: JacobianMode = "auto",
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = torch.float64,
    callback: Callable[[LMState], bool | None] | None = None,
    num_threads: int | Literal["auto"] | None = "auto",
    **lm: Any,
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
    options : LMOptions, optional
        The algorithm's options (epochs, damping, stopping rules, regularisation); default
        ``LMOptions()``, i.e. MATLAB ``trainlm``'s defaults.
    **lm
        Any :class:`LMOptions` field as a keyword (``mu=1e-2, epochs=200, max_fail=None, ...``);
        it overrides the same field of ``options``. ``regularization="bayes"`` is MacKay's
        Bayesian regularisation as in ``trainbr`` (best used on normalised data and without
        validation data).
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
    opts = _options(options, lm, "train_lm")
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
            opts,
            callback,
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
    options: LMOptions | None = None,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = torch.float64,
    callback: Callable[[LMState], bool | None] | None = None,
    num_threads: int | Literal["auto"] | None = "auto",
    **lm: Any,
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
    options, **lm, callback, num_threads
        As in :func:`train_lm` (``loss`` is the mean of squared residuals).
    device, dtype
        Where and in which precision to fit (default: ``p0``'s device, float64).

    Returns
    -------
    LMResult
        ``result.params`` is the fitted vector (best validation point if validation is used).
    """
    opts = _options(options, lm, "levenberg_marquardt")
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
            opts,
            callback,
        )

"""Feed-forward networks as plain arrays, with MATLAB-style normalisation and initial weights.

:class:`NumpyMLP` is a trained network (weights, activation, normalisation) with a fast numpy forward
pass, for closed-loop simulation at 1 kHz; :func:`build_mlp` is the same architecture as a torch module,
:func:`fit_normalization` the affine normalisation (``"minmax"`` maps the training range to [-1, 1] like
MATLAB's ``mapminmax``) and :func:`nguyen_widrow_init` the initial weights (MATLAB ``initnw``). The
estimator that trains such a network by Levenberg-Marquardt is :class:`sysid.train.LMMLPRegressor`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from sysid._errors import FitError
from sysid.models.activations import ACTIVATIONS, TABLE, act_np, canonical

__all__ = [
    "ACTIVATIONS",
    "NumpyMLP",
    "build_mlp",
    "fit_normalization",
    "nguyen_widrow_init",
]

# ACTIVATIONS (re-exported from sysid.models.activations): hidden-layer activations; the output layer is linear.


# --------------------------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------------------------
def fit_normalization(a: np.ndarray, mode: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Affine normalisation ``a_n = (a - shift) * scale`` per column, fitted on ``a``.

    Parameters
    ----------
    a : numpy.ndarray, shape (n, k)
        Training data.
    mode : {"minmax", "standard", None}
        ``"minmax"`` maps ``[min, max]`` to ``[-1, 1]`` (MATLAB ``mapminmax``);
        ``"standard"`` gives zero mean, unit standard deviation; None is the identity.
        Constant columns get ``scale = 1`` (they are only centred).

    Returns
    -------
    shift, scale : numpy.ndarray, shape (k,)
    """
    k = a.shape[1]
    if mode is None:
        return np.zeros(k), np.ones(k)
    if mode == "minmax":
        lo, hi = a.min(axis=0), a.max(axis=0)
        span = hi - lo
        shift = 0.5 * (hi + lo)
        scale = np.where(span > 0, 2.0 / np.where(span > 0, span, 1.0), 1.0)
        return shift.astype(float), scale.astype(float)
    if mode == "standard":
        mu, sd = a.mean(axis=0), a.std(axis=0)
        return mu.astype(float), np.where(sd > 0, 1.0 / np.where(sd > 0, sd, 1.0), 1.0)
    raise FitError(f"normalize must be 'minmax', 'standard' or None, got {mode!r}")


def nguyen_widrow_init(sizes: Sequence[int], rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Nguyen-Widrow initial weights (MATLAB ``initnw``) for inputs normalised to [-1, 1].

    Hidden layer with ``S`` neurons and ``R`` inputs: rows of ``W`` are random directions of
    magnitude ``0.7 * S**(1/R)`` and the biases are spread evenly over ``[-mag, mag]``, so the
    active regions of the neurons tile the input range. The linear output layer gets uniform
    weights and biases in [-1, 1] (as ``initnw`` does for ``purelin``).

    Parameters
    ----------
    sizes : sequence of int
        Layer widths ``(n_in, h1, ..., n_out)``.
    rng : numpy.random.Generator

    Returns
    -------
    list of (W, b)
        ``W`` of shape ``(n_out_layer, n_in_layer)``, ``b`` of shape ``(n_out_layer,)``.
    """
    layers = []
    L = len(sizes) - 1
    for i in range(L):
        R, S = int(sizes[i]), int(sizes[i + 1])
        if i < L - 1:
            mag = 0.7 * S ** (1.0 / R)
            W = rng.uniform(-1.0, 1.0, size=(S, R))
            norms = np.linalg.norm(W, axis=1, keepdims=True)
            W = mag * W / np.where(norms > 0, norms, 1.0)
            b = mag * np.linspace(-1.0, 1.0, S) * np.sign(W[:, 0]) if S > 1 else np.zeros(S)
        else:
            W = rng.uniform(-1.0, 1.0, size=(S, R))
            b = rng.uniform(-1.0, 1.0, size=S)
        layers.append((W, b))
    return layers


def build_mlp(
    n_in: int,
    hidden: Sequence[int],
    n_out: int,
    activation: str = "tanh",
    *,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> nn.Sequential:
    """``nn.Sequential`` of Linear layers with ``activation`` between them and a linear output.

    ``activation`` is any name of :mod:`sysid.models.activations` (canonical or MATLAB alias).
    """
    activation = canonical(activation)
    sizes = [int(n_in), *[int(h) for h in hidden], int(n_out)]
    mods: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        mods.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 and activation != "identity":
            mods.append(TABLE[activation].module())
    return nn.Sequential(*mods).to(device=device, dtype=dtype)


@dataclass
class NumpyMLP:
    """A trained network as plain numpy arrays, evaluated in physical units.

    ``y = denorm(f(norm(x)))`` with ``norm(x) = (x - x_shift) * x_scale`` and
    ``denorm(t) = t / y_scale + y_shift``; ``f`` applies ``activation`` after every layer but
    the last. The optional ``clip = (lo, hi)`` bounds the output.

    Attributes
    ----------
    layers : list of (W, b)
        ``W`` of shape ``(n_out, n_in)`` (torch convention), ``b`` of shape ``(n_out,)``.
    activation : str
    x_shift, x_scale : numpy.ndarray, shape (n_features,)
    y_shift, y_scale : numpy.ndarray, shape (n_outputs,)
    clip : tuple of float or None
    """

    layers: list[tuple[np.ndarray, np.ndarray]]
    activation: str
    x_shift: np.ndarray
    x_scale: np.ndarray
    y_shift: np.ndarray
    y_scale: np.ndarray
    clip: tuple[float, float] | None = None

    @property
    def n_features(self) -> int:
        return int(self.layers[0][0].shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.layers[-1][0].shape[0])

    def forward_normalized(self, Z: np.ndarray) -> np.ndarray:
        """Network on normalised inputs ``Z`` (n, n_features) -> normalised outputs (n, n_outputs)."""
        a = Z
        last = len(self.layers) - 1
        for i, (W, b) in enumerate(self.layers):
            a = a @ W.T + b
            if i < last:
                a = act_np(a, self.activation)
        return a

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Evaluate on physical inputs ``X`` of shape (n, n_features) or (n_features,)."""
        X = np.asarray(X, dtype=np.float64)
        one = X.ndim == 1
        Z = (np.atleast_2d(X) - self.x_shift) * self.x_scale
        Y = self.forward_normalized(Z) / self.y_scale + self.y_shift
        if self.clip is not None:
            np.clip(Y, self.clip[0], self.clip[1], out=Y)
        return Y[0] if one else Y

    def folded(self) -> NumpyMLP:
        """Same network with the normalisation folded into the first and last layers.

        The result has identity normalisation and evaluates with two fewer vector operations
        per call; predictions agree to rounding (~1e-15 relative).
        """
        layers = [(W.copy(), b.copy()) for W, b in self.layers]
        W0, b0 = layers[0]
        W0s = W0 * self.x_scale[None, :]
        layers[0] = (W0s, b0 - W0s @ self.x_shift)
        WL, bL = layers[-1]
        layers[-1] = (WL / self.y_scale[:, None], bL / self.y_scale + self.y_shift)
        k, m = self.n_features, self.n_outputs
        return NumpyMLP(layers, self.activation, np.zeros(k), np.ones(k), np.zeros(m), np.ones(m), self.clip)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (normalisation, shapes, activation; weights as nested lists)."""
        return {
            "activation": self.activation,
            "x_shift": self.x_shift.tolist(),
            "x_scale": self.x_scale.tolist(),
            "y_shift": self.y_shift.tolist(),
            "y_scale": self.y_scale.tolist(),
            "clip": list(self.clip) if self.clip is not None else None,
            "layer_shapes": [list(W.shape) for W, _ in self.layers],
        }

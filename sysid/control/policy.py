"""Feed-forward network policies as plain numpy arrays, evaluated inside the closed-loop numba kernel.

A trained network (the inverse damper model, the F+NS reference network) enters the closed loop as an
:class:`MLPPolicy`: its layers ``[(W, b), ...]``, the hidden activation, the min-max input and output
normalisation, and the lagged inputs it reads. Nothing else is needed to evaluate it, so a network trained
by any tool can be plugged in.

Evaluation, for a feature vector ``phi`` (length ``n_features``)::

    h0 = (phi - x_shift) * x_scale                        input normalisation (min-max to [-1, 1] typically)
    h_l = act(W_l h_{l-1} + b_l)                          hidden layers, W_l shape (out, in)
    o   = out_act(W_L h_{L-1} + b_L)                      output layer (identity by default)
    y   = o / y_scale + y_shift                           output denormalisation
    y   = clip(y, *clip)                                  when ``clip`` is given

Each feature is ``transform(signal[k - shift * r])`` with ``shift`` in samples of the policy's sample interval
``dt`` and ``r = policy.dt / dt_controller`` (an integer; ``r = 1`` when the policy states no ``dt``).
:meth:`MLPPolicy.from_lags` builds the features from lags per input (``shift = lag * lag_step``) and
min-max ranges. Samples before the start of a simulation are zero (the loop starts at rest).

Signal names the closed loop provides (aliases in brackets):

``x`` (``disp``, ``displacement``)
    damper displacement ``w^T x`` [m]
``v`` (``xdot``, ``xd``, ``vel``, ``velocity``)
    damper velocity ``w^T xdot`` [m/s]
``f`` (``force``, ``f_des``, ``fdes``)
    the desired damper force [N] (what the inverse model is asked to realise); in a policy whose own
    ``output`` is named ``f`` this is instead its own past output (see below)
``f_meas`` (``f_measured``)
    the measured (realised) damper force [N]
the policy's own ``output`` name (e.g. ``i`` for an inverse model)
    its own past outputs after clipping (autoregressive NARX feedback; lags must be >= 1)

Force history of an inverse model (:func:`with_force_history`). The inverse network (paper eq. 6) is
trained on test records where ``f(k-1), f(k-2), ...`` are forces the damper really produced. In the loop,
lag 0 is always the desired force; the past lags can be fed the past *desired* forces (``"desired"``,
docs/method.md section 2, the paper's choice) or the past *measured* forces (``"measured"``: the one-step
inversion of the NARX model as it was trained, which needs a force sensor on the damper, as
clipped-optimal control does). Which one a model uses is recorded in its card (``closed_loop``) and
applied by :func:`sysid.artefacts.load_policy`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import write_text
from sysid.control import kernel_layout as KL
from sysid.control.kernel import PackedPolicy
from sysid.models.activations import CODES, act_np

__all__ = [
    "Feature",
    "MLPPolicy",
    "FORCE_HISTORIES",
    "POLICY_FILE",
    "policy_from_dict",
    "policy_force_history",
    "policy_from_narx",
    "with_force_history",
]

#: file an :class:`MLPPolicy` is saved to inside a model folder
POLICY_FILE = "policy.json"

#: what the past force lags of an inverse model read in the loop (module docstring)
FORCE_HISTORIES = ("desired", "measured")

_ALIASES: dict[str, int] = {
    "x": KL.CH_X, "disp": KL.CH_X, "displacement": KL.CH_X,
    "v": KL.CH_V, "xdot": KL.CH_V, "xd": KL.CH_V, "vel": KL.CH_V, "velocity": KL.CH_V,
    "f": KL.CH_F, "force": KL.CH_F, "f_des": KL.CH_F, "fdes": KL.CH_F,
    "f_meas": KL.CH_FMEAS, "f_measured": KL.CH_FMEAS,
}
#: every name of the desired (KL.CH_F) or measured (KL.CH_FMEAS) damper force
_FORCE_SIGNALS = frozenset(k for k, c in _ALIASES.items() if c in (KL.CH_F, KL.CH_FMEAS))


def _as_float_vector(name: str, value, n: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if n is not None and arr.size != n:
        raise DataError(f"policy {name} has {arr.size} entries, expected {n} (one per input feature)")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"policy {name} contains NaN or inf; retrain or re-export the network")
    return arr


@dataclass(frozen=True)
class Feature:
    """One network input: ``transform(signal[k - shift])``.

    Attributes
    ----------
    signal : str
        Signal name (module docstring).
    shift : int
        Delay in samples of the policy's sample interval (``lag * lag_step``).
    transform : {None, "abs", "sgn"}
    """

    signal: str
    shift: int
    transform: str | None = None


def _minmax_affine(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """``(shift, scale)`` with ``(v - shift) * scale`` mapping [lo, hi] to [-1, 1] (scale 0 where lo == hi)."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    span = hi - lo
    scale = np.where(span > 0, 2.0 / np.where(span > 0, span, 1.0), 0.0)
    return 0.5 * (lo + hi), scale


@dataclass(frozen=True, eq=False, kw_only=True)
class MLPPolicy:
    """A feed-forward network with its normalisation and lagged inputs, as plain numpy arrays.

    Build one from lags and min-max ranges with :meth:`from_lags` (the usual way), from an exported dict
    with :func:`policy_from_dict`, or from a trained NARX model with :func:`policy_from_narx`.

    Parameters
    ----------
    layers : sequence of (W, b)
        Weight matrices of shape (out, in) and bias vectors of shape (out,), input layer first; the last
        layer has one output.
    features : sequence of Feature or (signal, shift, transform)
        The inputs in order; ``shift`` in samples of ``dt``.
    activation : str
        Hidden-layer activation: ``tanh`` (MATLAB ``tansig``), ``logistic``, ``relu`` or ``identity``.
    output_activation : str
        Output-layer activation, default ``identity`` (MATLAB ``purelin``).
    x_shift, x_scale : array_like, shape (n_features,)
        Input normalisation ``(phi - x_shift) * x_scale``; default none.
    y_shift, y_scale : float
        Output denormalisation ``o / y_scale + y_shift``; default none.
    clip : (float, float), optional
        Output bounds, in output units.
    output : str
        Name of the output (its own past values may be an input, e.g. ``i`` for a NARX inverse model).
    dt : float, optional
        Sample interval the shifts refer to [s] (the training data's); None: the controller interval.
    lag_step : int
        Lag spacing in samples the features were built with (informational).
    name : str
        Label for reports.
    """

    layers: Sequence[tuple[np.ndarray, np.ndarray]]
    features: Sequence[Feature]
    activation: str = "tanh"
    output_activation: str = "identity"
    x_shift: np.ndarray | None = None
    x_scale: np.ndarray | None = None
    y_shift: float = 0.0
    y_scale: float = 1.0
    clip: tuple[float, float] | None = None
    output: str = "y"
    dt: float | None = None
    lag_step: int = 1
    name: str = "policy"

    def __post_init__(self) -> None:
        layers = []
        prev = None
        for li, lw in enumerate(self.layers):
            try:
                W, b = lw
            except (TypeError, ValueError):
                raise DataError(f"{self.name}: layer {li} must be a pair (W, b), got {type(lw).__name__}") from None
            W = np.atleast_2d(np.asarray(W, dtype=float))
            b = np.atleast_1d(np.asarray(b, dtype=float)).ravel()
            if W.ndim != 2 or b.size != W.shape[0]:
                raise DataError(
                    f"{self.name}: layer {li} has W of shape {W.shape} and b of size {b.size}; W must be "
                    f"(out, in) and b (out,)"
                )
            if prev is not None and W.shape[1] != prev:
                raise DataError(
                    f"{self.name}: layer {li} has W of shape {W.shape} but the previous layer has {prev} "
                    f"outputs; W must be (out, in) (transpose scikit-learn-style (in, out) matrices)"
                )
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise DataError(f"{self.name}: layer {li} contains NaN or inf weights; retrain the network")
            prev = W.shape[0]
            layers.append((W, b))
        if not layers:
            raise DataError(f"{self.name}: a policy needs at least one layer")
        if layers[-1][0].shape[0] != 1:
            raise DataError(f"{self.name}: the last layer has {layers[-1][0].shape[0]} outputs; a policy has one")
        object.__setattr__(self, "layers", tuple(layers))
        feats = []
        for f in self.features:
            if not isinstance(f, Feature):
                try:
                    sig, shift, tr = f
                except (TypeError, ValueError):
                    raise DataError(f"{self.name}: feature {f!r} must be Feature(signal, shift, transform)") from None
                f = Feature(str(sig), int(shift), tr)
            tr = None if f.transform is None else str(f.transform).lower()
            if tr not in KL.TRANSFORMS:
                raise DataError(f"{self.name}: transform of '{f.signal}' is {tr!r}; use 'abs', 'sgn' or None")
            tr = None if KL.TRANSFORMS[tr] == KL.TR_NONE else tr
            if f.shift < 0:
                raise DataError(f"{self.name}: feature '{f.signal}' has a negative shift {f.shift}")
            if f.signal == self.output:
                if f.shift < 1:
                    raise DataError(
                        f"{self.name}: the policy's own output '{f.signal}' is an input with lag 0; its lags "
                        f"must be >= 1"
                    )
            elif f.signal not in _ALIASES:
                raise DataError(
                    f"{self.name}: unknown input signal '{f.signal}'; the closed loop provides "
                    f"{sorted(set(_ALIASES))} and the policy's own output '{self.output}'"
                )
            feats.append(Feature(f.signal, int(f.shift), tr))
        if not feats:
            raise DataError(f"{self.name}: no input features given")
        object.__setattr__(self, "features", tuple(feats))
        for attr in ("activation", "output_activation"):
            act = str(getattr(self, attr)).lower()
            if act not in CODES:
                raise DataError(f"{self.name}: {attr} '{act}' is not supported; use one of {sorted(CODES)}")
            object.__setattr__(self, attr, act)
        nf = len(feats)
        if layers[0][0].shape[1] != nf:
            raise DataError(
                f"{self.name}: the first layer takes {layers[0][0].shape[1]} inputs but {nf} features are given"
            )
        xs = np.zeros(nf) if self.x_shift is None else _as_float_vector("x_shift", self.x_shift, nf)
        xc = np.ones(nf) if self.x_scale is None else _as_float_vector("x_scale", self.x_scale, nf)
        object.__setattr__(self, "x_shift", xs)
        object.__setattr__(self, "x_scale", xc)
        ys = float(_as_float_vector("y_shift", self.y_shift, 1)[0])
        yc = float(_as_float_vector("y_scale", self.y_scale, 1)[0])
        if yc == 0.0:
            raise DataError(f"{self.name}: y_scale = 0; the output normalisation must be invertible")
        object.__setattr__(self, "y_shift", ys)
        object.__setattr__(self, "y_scale", yc)
        ls = int(self.lag_step)
        if ls < 1:
            raise DataError(f"{self.name}: lag_step = {self.lag_step}; it must be a positive integer")
        object.__setattr__(self, "lag_step", ls)
        if self.clip is not None:
            lo, hi = (float(c) for c in self.clip)
            if not lo <= hi:
                raise DataError(f"{self.name}: clip = {self.clip}; need lo <= hi")
            object.__setattr__(self, "clip", (lo, hi))
        if self.dt is not None:
            if not float(self.dt) > 0:
                raise DataError(f"{self.name}: dt = {self.dt}; the sample interval must be positive [s]")
            object.__setattr__(self, "dt", float(self.dt))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_lags(cls, *, layers, inputs: Sequence[str], lags: Mapping[str, Sequence[int]],
                  transforms: Mapping[str, str | None] | None = None, lag_step: int = 1,
                  x_min=None, x_max=None, y_min: float | None = None, y_max: float | None = None,
                  **kw: Any) -> MLPPolicy:
        """Policy from lags per input and min-max normalisation to [-1, 1].

        Features are ordered ``for name in inputs: for lag in lags[name]``, each
        ``transforms[name](name[k - lag * lag_step])``.

        Parameters
        ----------
        layers : sequence of (W, b)
            W shape (out, in).
        inputs : sequence of str
            Signal names in feature order.
        lags : mapping str -> sequence of int
            Lags in units of ``lag_step`` samples (0 = current sample).
        transforms : mapping str -> {"abs", "sgn", None}, optional
        lag_step : int
        x_min, x_max : array_like, shape (n_features,), optional
            Feature ranges mapped to [-1, 1] (after the transform); None: no input scaling.
        y_min, y_max : float, optional
            Output range that [-1, 1] maps back to; None: no output scaling.
        **kw
            Other :class:`MLPPolicy` fields (``activation``, ``clip``, ``output``, ``dt``, ``name``).
        """
        transforms = dict(transforms or {})
        name = kw.get("name", "policy")
        feats = []
        for nm in inputs:
            if nm not in lags:
                raise DataError(f"{name}: input '{nm}' has no entry in lags; give e.g. lags={{'{nm}': [0]}}")
            lg = [int(v) for v in np.atleast_1d(lags[nm])]
            if not lg or min(lg) < 0:
                raise DataError(f"{name}: lags of '{nm}' must be non-empty and >= 0, got {lg}")
            feats += [Feature(str(nm), v * int(lag_step), transforms.get(nm)) for v in lg]
        if (x_min is None) != (x_max is None):
            raise DataError(f"{name}: give both x_min and x_max or neither")
        if (y_min is None) != (y_max is None):
            raise DataError(f"{name}: give both y_min and y_max or neither")
        xs = xc = None
        if x_min is not None:
            xs, xc = _minmax_affine(_as_float_vector("x_min", x_min, len(feats)),
                                    _as_float_vector("x_max", x_max, len(feats)))
        ys, yc = 0.0, 1.0
        if y_min is not None:
            a, c = _minmax_affine(float(np.ravel(y_min)[0]), float(np.ravel(y_max)[0]))
            if float(c) == 0.0:
                raise DataError(f"{name}: y_min == y_max; the output range must be non-empty")
            ys, yc = float(a), float(c)
        return cls(layers=layers, features=feats, x_shift=xs, x_scale=xc, y_shift=ys, y_scale=yc,
                   lag_step=int(lag_step), **kw)

    # ------------------------------------------------------------------ properties
    @property
    def n_features(self) -> int:
        """Number of input features."""
        return len(self.features)

    @property
    def hidden_sizes(self) -> tuple[int, ...]:
        """Sizes of the hidden layers."""
        return tuple(W.shape[0] for W, _ in self.layers[:-1])

    @property
    def inputs(self) -> tuple[str, ...]:
        """Signal names read, in first-use order."""
        return tuple(dict.fromkeys(f.signal for f in self.features))

    def sample_ratio(self, dt: float) -> int:
        """``policy.dt / dt`` as an integer (1 when the policy states no ``dt``)."""
        if self.dt is None:
            return 1
        r = self.dt / dt
        ri = int(round(r))
        if ri < 1 or abs(r - ri) > 1e-6 * r:
            raise DataError(
                f"{self.name}: trained at dt = {self.dt:g} s, which is not an integer multiple of the controller "
                f"interval {dt:g} s; resample the training data or change the controller rate"
            )
        return ri

    def max_delay(self, dt: float) -> int:
        """Largest delay in controller samples of interval ``dt`` [s]."""
        return max(f.shift for f in self.features) * self.sample_ratio(dt)

    def describe(self) -> str:
        """One line: architecture and inputs."""
        sizes = "-".join(str(s) for s in (self.n_features, *self.hidden_sizes, 1))
        ins = ", ".join(
            f"{f.transform + '(' if f.transform else ''}{f.signal}{')' if f.transform else ''}[k-{f.shift}]"
            for f in self.features
        )
        return f"{self.name}: MLP {sizes} ({self.activation}), inputs {ins}"

    # ------------------------------------------------------------------ evaluation (numpy)
    def evaluate(self, features) -> np.ndarray:
        """Evaluate the network on feature rows.

        Parameters
        ----------
        features : array_like, shape (N, n_features) or (n_features,)
            Features already lagged and transformed, in signal units.

        Returns
        -------
        ndarray, shape (N,) (or a float for a single row)
            Output in output units, clipped.
        """
        phi = np.asarray(features, dtype=float)
        single = phi.ndim == 1
        phi = np.atleast_2d(phi)
        if phi.shape[1] != self.n_features:
            raise DataError(f"{self.name}: got {phi.shape[1]} features, expected {self.n_features}")
        h = (phi - self.x_shift) * self.x_scale
        for li, (W, b) in enumerate(self.layers):
            h = h @ W.T + b
            act = self.activation if li < len(self.layers) - 1 else self.output_activation
            h = act_np(h, act)
        y = h[:, 0] / self.y_scale + self.y_shift
        if self.clip is not None:
            y = np.clip(y, *self.clip)
        return float(y[0]) if single else y

    def lagged_features(self, signals: Mapping[str, np.ndarray], dt: float | None = None) -> np.ndarray:
        """Feature matrix from whole signal histories (zeros before the start).

        Parameters
        ----------
        signals : mapping name -> array, shape (N,)
            One array per signal name the policy reads (its own names; aliases are not resolved).
        dt : float, optional
            Sample interval of the signals [s] (for policies that state their own ``dt``).

        Returns
        -------
        ndarray, shape (N, n_features)
        """
        r = 1 if dt is None else self.sample_ratio(dt)
        cols = []
        for f in self.features:
            if f.signal not in signals:
                raise DataError(f"{self.name}: signal '{f.signal}' missing; give {list(self.inputs)}")
            s = np.asarray(signals[f.signal], dtype=float)
            d = f.shift * r
            col = np.zeros_like(s)
            col[d:] = s[: s.size - d] if d else s
            if f.transform == "abs":
                col = np.abs(col)
            elif f.transform == "sgn":
                col = np.sign(col)
            cols.append(col)
        return np.column_stack(cols)

    # ------------------------------------------------------------------ storage
    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict (read back by :func:`policy_from_dict`)."""
        return {
            "format": "sysid.MLPPolicy/1",
            "name": self.name,
            "layers": [(W.tolist(), b.tolist()) for W, b in self.layers],
            "activation": self.activation,
            "output_activation": self.output_activation,
            "features": [[f.signal, f.shift, f.transform] for f in self.features],
            "x_shift": self.x_shift.tolist(),
            "x_scale": self.x_scale.tolist(),
            "y_shift": self.y_shift,
            "y_scale": self.y_scale,
            "clip": None if self.clip is None else list(self.clip),
            "output": self.output,
            "dt": self.dt,
            "lag_step": self.lag_step,
        }

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``folder/policy.json`` atomically; returns its path."""
        path = Path(folder) / POLICY_FILE
        write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    # ------------------------------------------------------------------ packing for the kernel
    def pack(self, dt: float, self_channel: int) -> PackedPolicy:
        """Arrays consumed by the numba kernel (layout: :mod:`sysid.control.kernel_layout`)."""
        r = self.sample_ratio(dt)
        nf = self.n_features
        chan = np.empty(nf, dtype=np.int64)
        delay = np.empty(nf, dtype=np.int64)
        tabs = np.empty(nf, dtype=np.int64)
        for j, f in enumerate(self.features):
            chan[j] = self_channel if f.signal == self.output else _ALIASES[f.signal]
            delay[j] = f.shift * r
            tabs[j] = KL.TRANSFORMS[f.transform]
        sizes = [nf] + [W.shape[0] for W, _ in self.layers]
        wflat = np.concatenate([W.ravel() for W, _ in self.layers])
        bflat = np.concatenate([b for _, b in self.layers])
        lo, hi = self.clip if self.clip is not None else (-math.inf, math.inf)
        misc = np.zeros(KL.M_LEN)
        misc[KL.M_ACT], misc[KL.M_OUT_ACT] = CODES[self.activation], CODES[self.output_activation]
        misc[KL.M_YSCALE_INV], misc[KL.M_YSHIFT] = 1.0 / self.y_scale, self.y_shift
        misc[KL.M_LO], misc[KL.M_HI] = lo, hi
        # kernel form: z = val * scale - shift
        return PackedPolicy(np.array(sizes, dtype=np.int64), wflat, bflat, chan, delay, tabs,
                            self.x_scale.copy(), self.x_shift * self.x_scale, misc)


# ---------------------------------------------------------------------- construction from other formats
def policy_from_dict(d: Mapping[str, Any], *, name: str | None = None) -> MLPPolicy:
    """Build a policy from a plain dict. Two layouts are recognised (extra keys are ignored).

    1. :meth:`MLPPolicy.to_dict` (``policy.json``, format ``sysid.MLPPolicy/1``)::

        layers       [(W, b), ...]       W shape (out, in), b shape (out,), input layer first
        activation   str                 hidden activation ("tanh"/"tansig", "logistic", "relu", "identity")
        output_activation str            default "identity"
        features     [[signal, shift, transform], ...]   in feature order; shift in samples of dt
        x_shift, x_scale                 input normalisation (phi - x_shift) * x_scale
        y_shift, y_scale                 output denormalisation o / y_scale + y_shift
        clip         (lo, hi) or None
        output       str                 default "y"
        dt           float, optional     sample interval of the training data [s]
        lag_step     int                 default 1

    2. ``sysid.train.NARXRegressor.numpy_weights()``: the same keys with ``regressors``
       (``[{"signal": str, "transform": str|None, "shift": int, ...}, ...]``) instead of ``features``.

    Raises
    ------
    DataError
        Naming the missing or inconsistent key.
    """
    if not isinstance(d, Mapping):
        raise DataError(f"expected a dict describing the network, got {type(d).__name__}")
    nm = name or str(d.get("name", "policy"))
    missing = [k for k in ("layers",) if k not in d]
    if "features" not in d and "regressors" not in d:
        missing.append("features (or regressors)")
    if missing:
        raise DataError(f"{nm}: network export lacks {', '.join(missing)}; expected MLPPolicy.to_dict() or "
                        f"NARXRegressor.numpy_weights() (the keys documented in policy_from_dict)")
    layers = [(np.asarray(W, float), np.asarray(b, float)) for W, b in d["layers"]]
    clip = d.get("clip")
    if "features" in d:
        feats = [Feature(str(f[0]), int(f[1]), f[2]) for f in d["features"]]
    else:
        feats = []
        for j, r in enumerate(d["regressors"]):
            if not isinstance(r, Mapping) or "signal" not in r or "shift" not in r:
                raise DataError(f"{nm}: regressor {j} needs 'signal' and 'shift' (samples), got {r!r}")
            feats.append(Feature(str(r["signal"]), int(r["shift"]), r.get("transform")))
    return MLPPolicy(
        layers=layers, features=feats,
        activation=str(d.get("activation", "tanh")),
        output_activation=str(d.get("output_activation", "identity")),
        x_shift=d.get("x_shift"), x_scale=d.get("x_scale"),
        y_shift=float(np.ravel(d.get("y_shift", 0.0))[0]), y_scale=float(np.ravel(d.get("y_scale", 1.0))[0]),
        clip=None if clip is None else (float(clip[0]), float(clip[1])),
        output=str(d.get("output", "y")),
        dt=None if d.get("dt") is None else float(d["dt"]),
        lag_step=int(d.get("lag_step", 1) or 1),
        name=nm,
    )


def policy_from_narx(narx_model: Any, *, name: str | None = None, clip: tuple[float, float] | None = None,
                     **overrides: Any) -> MLPPolicy:
    """Convert a trained NARX regressor into an :class:`MLPPolicy`.

    Parameters
    ----------
    narx_model : object or dict
        A fitted ``sysid.train.NARXRegressor`` (its ``numpy_weights()`` is used), or a dict in one of
        the layouts of :func:`policy_from_dict`.
    name : str, optional
        Label for reports.
    clip : (float, float), optional
        Output bounds overriding the export's (e.g. ``(0.0, 2.0)`` A for an inverse model).
    **overrides
        Any other key of the dict layout to override (e.g. ``dt=1e-3``, ``output="i"``).

    Returns
    -------
    MLPPolicy
    """
    if isinstance(narx_model, Mapping):
        d = dict(narx_model)
    else:
        getter = getattr(narx_model, "numpy_weights", None)
        if not callable(getter):
            raise DataError(
                f"cannot convert {type(narx_model).__name__} to a policy: it has no numpy_weights(); pass a "
                f"sysid.train.NARXRegressor or the dict described in sysid.control.policy.policy_from_dict"
            )
        d = getter()
        if not isinstance(d, Mapping):
            raise DataError(f"{type(narx_model).__name__}.numpy_weights() returned {type(d).__name__}, "
                            f"expected a dict")
        d = dict(d)
        if d.get("dt") is None:
            fs = getattr(narx_model, "fs", None) or getattr(narx_model, "fs_", None)
            if fs:
                d["dt"] = 1.0 / float(fs)
    if clip is not None:
        d["clip"] = clip
    d.update(overrides)
    return policy_from_dict(d, name=name)


def with_force_history(policy: MLPPolicy, history: str) -> MLPPolicy:
    """The policy with its past force lags (shift >= 1) reading the desired or the measured force.

    Parameters
    ----------
    policy : MLPPolicy
        An inverse model reading ``f`` (desired force) and/or ``f_meas``.
    history : {"desired", "measured"}
        ``"desired"``: every force lag reads ``f`` (the desired force); ``"measured"``: lag 0 reads ``f`` and
        the past lags read ``f_meas`` (module docstring).

    Returns
    -------
    MLPPolicy
        A new policy (the input is unchanged).
    """
    import dataclasses

    if history not in FORCE_HISTORIES:
        raise DataError(f"force history must be one of {list(FORCE_HISTORIES)}, got {history!r}")
    force = _FORCE_SIGNALS
    if policy.output in force:
        raise DataError(f"{policy.name}: its output is the force '{policy.output}'; a force history applies to "
                        f"inverse models, whose force lags are inputs")
    feats = []
    for f in policy.features:
        if f.signal in force:
            sig = "f_meas" if (history == "measured" and f.shift >= 1) else "f"
            f = Feature(sig, f.shift, f.transform)
        feats.append(f)
    return dataclasses.replace(policy, features=tuple(feats))


def policy_force_history(policy: MLPPolicy) -> str | None:
    """What an inverse policy's past force lags read: ``"measured"``, ``"desired"``, or None (no past force lag)."""
    past = {_ALIASES.get(f.signal) for f in policy.features if f.shift >= 1 and f.signal in _FORCE_SIGNALS}
    if KL.CH_FMEAS in past:
        return "measured"
    return "desired" if KL.CH_F in past else None

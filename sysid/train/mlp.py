"""The MLP estimator: a feed-forward network trained by Levenberg-Marquardt, as a scikit-learn regressor.

:class:`LMMLPRegressor` (``fit`` / ``predict`` / ``get_params`` / ``clone``) wraps :func:`sysid.train.train_lm`
around the network of :mod:`sysid.models.mlp`: inputs and targets are normalised inside the model, the
learned network is kept as plain numpy arrays (:class:`~sysid.models.mlp.NumpyMLP`), so predictions are
device independent and a saved model (JSON + ``.npz``, no pickle) predicts bit-for-bit the same after loading.
``_LMNetMixin`` is the machinery it shares with :class:`sysid.train.narx.NARXRegressor`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data
from torch import nn

from sysid._errors import DataError, FitError
from sysid._io import read_json, read_npz, write_json, write_npz
from sysid.models.activations import canonical
from sysid.models.mlp import NumpyMLP, build_mlp, fit_normalization, nguyen_widrow_init
from sysid.train.lm import train_lm
from sysid.train.options import LMOptions
from sysid.train.result import LMState
from sysid.train.split import block_split

__all__ = ["LMMLPRegressor"]

_FORMAT_VERSION = 1
#: estimator parameters added after format 1, with their defaults (omitted from a saved config at the default)
_LATE_PARAMS: dict[str, Any] = {"lm": None, "loss": "one-step", "window": 200, "simulation_lm": None}
#: :class:`~sysid.train.LMOptions` fields that configs written before ``lm=`` was the one spelling hold as flat
#: parameters; loading folds them into ``lm``
_FLAT_LM = ("mu", "mu_dec", "mu_inc", "mu_max", "min_grad", "epochs", "goal", "max_fail", "regularization", "l2",
            "marquardt_scaling")


# --------------------------------------------------------------------------------------------
# Shared estimator machinery
# --------------------------------------------------------------------------------------------
def _torch_dtype(name: str) -> torch.dtype:
    try:
        return {"float64": torch.float64, "float32": torch.float32}[name]
    except KeyError:
        raise FitError(f"dtype must be 'float64' or 'float32', got {name!r}") from None


class _LMNetMixin:
    """Parameter checks, network fitting, numpy export and storage shared by the estimators."""

    # set by subclasses' __init__
    hidden: Sequence[int]
    activation: str
    normalize: str | None
    callback: Callable[[LMState], bool | None] | None
    lm: LMOptions | None

    def _lm_options(self) -> LMOptions:
        """The :class:`~sysid.train.LMOptions` of this estimator: ``lm``, or ``trainlm``'s defaults without it."""
        if self.lm is None:
            return LMOptions()
        if not isinstance(self.lm, LMOptions):
            raise FitError(f"lm must be an LMOptions (e.g. lm=LMOptions(epochs=200)), got {type(self.lm).__name__}")
        return self.lm

    def _check_lm_params(self) -> None:
        hid = self.hidden
        if isinstance(hid, int | np.integer):
            hid = (int(hid),)
        try:
            hid = tuple(int(h) for h in hid)
        except TypeError:
            raise FitError(f"hidden must be an int or a sequence of ints, got {self.hidden!r}") from None
        if any(h < 1 for h in hid):
            raise FitError(f"hidden layer sizes must be >= 1, got {self.hidden!r}")
        self._hidden = hid
        canonical(self.activation)  # raises for an unknown name
        if self.normalize not in ("minmax", "standard", None):
            raise FitError(f"normalize must be 'minmax', 'standard' or None, got {self.normalize!r}")
        if self.init not in ("nguyen-widrow", "torch"):
            raise FitError(f"init must be 'nguyen-widrow' or 'torch', got {self.init!r}")
        if not (0.0 <= float(self.val_fraction) < 1.0):
            raise FitError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        _torch_dtype(self.dtype)
        self.lm_options_ = self._lm_options()

    def _init_layers(self, sizes: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.init == "nguyen-widrow":
            return nguyen_widrow_init(sizes, np.random.default_rng(self.seed))
        gen_state = torch.random.get_rng_state()
        try:
            torch.manual_seed(int(self.seed) if self.seed is not None else 0)
            net = build_mlp(sizes[0], sizes[1:-1], sizes[-1], self.activation)
        finally:
            torch.random.set_rng_state(gen_state)
        lins = [m for m in net if isinstance(m, nn.Linear)]
        return [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in lins]

    def _fit_network(
        self,
        X: np.ndarray,
        Y: np.ndarray,
        X_val: np.ndarray | None,
        Y_val: np.ndarray | None,
    ) -> None:
        """Normalise, initialise and LM-train; sets weights_, normalisation and result_."""
        if X.shape[0] == 0:
            raise DataError("no training samples; pass more data or lower val_fraction")
        if X_val is None and float(self.val_fraction) > 0:
            tr, va = block_split(X.shape[0], (1.0 - float(self.val_fraction), float(self.val_fraction)))
            if va.size > 0 and tr.size > 0:
                X, Y, X_val, Y_val = X[tr], Y[tr], X[va], Y[va]
        self.x_shift_, self.x_scale_ = fit_normalization(X, self.normalize)
        self.y_shift_, self.y_scale_ = fit_normalization(Y, self.normalize)
        Zx = (X - self.x_shift_) * self.x_scale_
        Zy = (Y - self.y_shift_) * self.y_scale_
        Zxv = Zyv = None
        if X_val is not None:
            Zxv = (X_val - self.x_shift_) * self.x_scale_
            Zyv = (Y_val - self.y_shift_) * self.y_scale_
        sizes = [X.shape[1], *self._hidden, Y.shape[1]]
        layers0 = self._init_layers(sizes)
        dt = _torch_dtype(self.dtype)
        net = build_mlp(sizes[0], sizes[1:-1], sizes[-1], self.activation, dtype=dt, device=self.device)
        lins = [m for m in net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for lin, (W, b) in zip(lins, layers0, strict=True):
                lin.weight.copy_(torch.from_numpy(W))
                lin.bias.copy_(torch.from_numpy(b))
        res = train_lm(
            net,
            Zx,
            Zy,
            Zxv,
            Zyv,
            options=self.lm_options_,
            chunk_size=self.chunk_size,
            device=self.device,
            dtype=dt,
            callback=self.callback,
            num_threads=self.num_threads,
        )
        self.weights_ = [
            (m.weight.detach().cpu().double().numpy().copy(), m.bias.detach().cpu().double().numpy().copy())
            for m in lins
        ]
        self.result_ = res
        self.n_outputs_ = Y.shape[1]

    def _numpy_net(self, clip: tuple[float, float] | None = None) -> NumpyMLP:
        return NumpyMLP(
            [(W, b) for W, b in self.weights_],
            self.activation,
            self.x_shift_,
            self.x_scale_,
            self.y_shift_,
            self.y_scale_,
            clip,
        )

    def to_torch(self, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float64) -> nn.Sequential:
        """The fitted network as an ``nn.Sequential`` on normalised inputs/outputs."""
        check_is_fitted(self, "weights_")
        sizes = [self.weights_[0][0].shape[1], *[W.shape[0] for W, _ in self.weights_]]
        net = build_mlp(sizes[0], sizes[1:-1], sizes[-1], self.activation, dtype=dtype, device=device)
        lins = [m for m in net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for lin, (W, b) in zip(lins, self.weights_, strict=True):
                lin.weight.copy_(torch.from_numpy(W))
                lin.bias.copy_(torch.from_numpy(b))
        return net

    # ---- storage
    def _stored_params(self) -> dict[str, Any]:
        params = self.get_params(deep=False)
        params.pop("callback", None)
        # options added after format 1 are stored only when they differ from their defaults, so the configs
        # of models that do not use them are unchanged
        for k, default in _LATE_PARAMS.items():
            if k in params and params[k] == default:
                del params[k]
        for k in ("lm", "simulation_lm"):
            if params.get(k) is not None:
                v = params[k]
                params[k] = v.to_dict() if hasattr(v, "to_dict") else dict(v)
        for k, v in list(params.items()):
            if isinstance(v, tuple):
                params[k] = list(v)
        return params

    def _save_common(self, path: str | os.PathLike, extra: dict[str, Any]) -> Path:
        check_is_fitted(self, "weights_")
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        for i, (W, b) in enumerate(self.weights_):
            arrays[f"W{i}"] = W
            arrays[f"b{i}"] = b
        for k in ("x_shift_", "x_scale_", "y_shift_", "y_scale_"):
            arrays[k.rstrip("_")] = getattr(self, k)
        write_npz(path / "weights.npz", **arrays)
        cfg = {
            "format": f"sysid.{type(self).__name__}",
            "format_version": _FORMAT_VERSION,
            "params": self._stored_params(),
            "normalization": {
                "mode": self.normalize,
                "x_shift": self.x_shift_.tolist(),
                "x_scale": self.x_scale_.tolist(),
                "y_shift": self.y_shift_.tolist(),
                "y_scale": self.y_scale_.tolist(),
            },
            "layer_shapes": [list(W.shape) for W, _ in self.weights_],
            "n_outputs": int(self.n_outputs_),
            "training": self.result_.summary() if getattr(self, "result_", None) is not None else None,
            **extra,
        }
        write_json(path / "config.json", cfg)
        return path

    @classmethod
    def _load_common(cls, path: str | os.PathLike) -> tuple[Any, dict[str, Any]]:
        path = Path(path)
        cfg_path, w_path = path / "config.json", path / "weights.npz"
        if not cfg_path.is_file() or not w_path.is_file():
            raise DataError(
                f"{path} is not a saved {cls.__name__}: expected config.json and weights.npz in it "
                f"(write them with {cls.__name__}.save(dir))"
            )
        cfg = read_json(cfg_path)
        if cfg.get("format") != f"sysid.{cls.__name__}":
            raise DataError(
                f"{cfg_path} holds a {cfg.get('format')!r} model, not sysid.{cls.__name__}; "
                "load it with the matching class"
            )
        if int(cfg.get("format_version", 0)) > _FORMAT_VERSION:
            raise DataError(f"{cfg_path} was written by a newer sysid (format {cfg['format_version']}); upgrade sysid")
        params = dict(cfg["params"])
        for k in ("hidden",):
            if isinstance(params.get(k), list):
                params[k] = tuple(params[k])
        for k in ("lm", "simulation_lm"):
            if isinstance(params.get(k), Mapping):
                params[k] = LMOptions.from_dict(params[k], strict=True)
        flat = {k: params.pop(k) for k in _FLAT_LM if k in params}
        default = LMOptions()
        changed = {k: v for k, v in flat.items() if v != getattr(default, k)}
        if changed:
            params["lm"] = (params.get("lm") or default).replace(**changed)
        est = cls(**params)
        arr = read_npz(w_path)
        n_layers = len(cfg["layer_shapes"])
        est.weights_ = [(arr[f"W{i}"], arr[f"b{i}"]) for i in range(n_layers)]
        for k in ("x_shift", "x_scale", "y_shift", "y_scale"):
            setattr(est, k + "_", arr[k])
        est.n_outputs_ = int(cfg["n_outputs"])
        est.result_ = None
        est.lm_options_ = est._lm_options()
        est.training_summary_ = cfg.get("training")
        return est, cfg


# --------------------------------------------------------------------------------------------
# LMMLPRegressor
# --------------------------------------------------------------------------------------------
class LMMLPRegressor(_LMNetMixin, RegressorMixin, BaseEstimator):
    """Multilayer perceptron trained by Levenberg-Marquardt (MATLAB ``feedforwardnet`` + ``trainlm``).

    Parameters
    ----------
    hidden : int or tuple of int, default (10,)
        Hidden layer widths.
    activation : {"tanh", "logistic", "relu", "identity"}, default "tanh"
        Hidden-layer activation (or a MATLAB alias such as ``"sigmoid"``, see
        :mod:`sysid.models.activations`); the output layer is linear.
    lm : LMOptions, optional
        All Levenberg-Marquardt options (:class:`sysid.train.LMOptions`: epochs, damping, stopping rules,
        regularisation; default ``trainlm``'s). ``goal`` and all losses in ``result_`` are MSEs of the
        *normalised* targets; ``regularization="bayes"`` (``trainbr``) wants ``val_fraction=0``.
    val_fraction : float, default 0.15
        Without explicit validation data, the last contiguous ``val_fraction`` of the samples
        is held out for early stopping (never shuffled). 0 trains on everything.
    normalize : {"minmax", "standard", None}, default "minmax"
        Normalisation of inputs and targets stored in the model.
    init : {"nguyen-widrow", "torch"}, default "nguyen-widrow"
        Initial weights (MATLAB ``initnw`` or PyTorch's default), drawn from ``seed``.
    seed : int, default 0
        Seed of the initial weights; the same seed gives the same fitted weights.
    device : str, default "cpu"
        Training device (``"cuda"`` works when available); predictions use numpy.
    dtype : {"float64", "float32"}, default "float64"
        Training precision.
    callback : callable, optional
        ``callback(state: LMState) -> bool | None`` per epoch; True stops training.
    chunk_size : int, optional
        Samples per Jacobian chunk (memory ``O(P^2 + chunk_size * P)``).
    num_threads : int, "auto" or None, default "auto"
        CPU threads during training (see :func:`sysid.train.train_lm`).

    Attributes
    ----------
    lm_options_ : LMOptions
        The options training used (``lm``, or the defaults).
    weights_ : list of (W, b)
        Fitted layers as numpy arrays (``W`` of shape ``(n_out, n_in)``), on normalised data.
    x_shift_, x_scale_, y_shift_, y_scale_ : numpy.ndarray
        Normalisation ``z = (x - shift) * scale``.
    n_features_in_, n_outputs_ : int
    result_ : LMResult
        Training record (history, stop reason, best epoch); None after :meth:`load`.
    """

    def __init__(
        self,
# kept beside NARXRegressor.__init__ (duplicates): scikit-learn reads the hyperparameters from each
# estimator's own signature (get_params), and forbids **kwargs there, so the shared LM ones are spelled out in both
        hidden: int | Sequence[int] = (10,),
        activation: str = "tanh",
        val_fraction: float = 0.15,
        normalize: str | None = "minmax",
        init: str = "nguyen-widrow",
        seed: int | None = 0,
        device: str = "cpu",
        dtype: str = "float64",
        callback: Callable[[LMState], bool | None] | None = None,
        chunk_size: int | None = None,
        num_threads: int | str | None = "auto",
        lm: LMOptions | None = None,
    ) -> None:
        self.hidden = hidden
        self.activation = activation
        self.val_fraction = val_fraction
        self.normalize = normalize
        self.init = init
        self.seed = seed
        self.device = device
        self.dtype = dtype
        self.callback = callback
        self.chunk_size = chunk_size
        self.num_threads = num_threads
        self.lm = lm

    def fit(self, X: Any, y: Any, *, validation: tuple[Any, Any] | None = None) -> LMMLPRegressor:
        """Fit the network.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
        y : array-like, shape (n_samples,) or (n_samples, n_outputs)
        validation : (X_val, y_val), optional
            Validation data for early stopping; when omitted the last ``val_fraction`` block of
            ``X, y`` is used.

        Returns
        -------
        self
        """
        X_val = y_val = None
        if validation is not None:
            try:
                X_val, y_val = validation
            except (TypeError, ValueError):
                raise DataError("validation must be a pair (X_val, y_val)") from None
        self._check_lm_params()
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        self._y_1d = y.ndim == 1
        Y = y.reshape(len(y), -1)
        Xv = Yv = None
        if (X_val is None) != (y_val is None):
            raise DataError("pass both X_val and y_val, or neither")
        if X_val is not None:
            Xv = validate_data(self, X_val, reset=False, dtype=np.float64)
            Yv = np.asarray(y_val, dtype=np.float64).reshape(len(Xv), -1)
            if Yv.shape[1] != Y.shape[1]:
                raise DataError(f"y_val has {Yv.shape[1]} outputs but y has {Y.shape[1]}")
        self._fit_network(X, Y, Xv, Yv)
        return self

    def predict(self, X: Any) -> np.ndarray:
        """Predict in the units of ``y``; shape (n,) if ``y`` was 1-D, else (n, n_outputs)."""
        check_is_fitted(self, "weights_")
        X = validate_data(self, X, reset=False, dtype=np.float64)
        Y = self._numpy_net()(X)
        return Y[:, 0] if getattr(self, "_y_1d", True) and Y.shape[1] == 1 else Y

    def score(self, X: Any, y: Any, sample_weight: Any = None) -> float:
        """Coefficient of determination R^2 of :meth:`predict` on ``(X, y)``.

        ``R^2 = 1 - sum (y - yhat)^2 / sum (y - mean y)^2`` per output, then the plain mean over the
        outputs (scikit-learn's ``r2_score(..., multioutput="uniform_average")``, which this calls).
        """
        return super().score(X, y, sample_weight=sample_weight)

    def export_numpy(self, fold_normalization: bool = False) -> NumpyMLP:
        """The fitted network as :class:`NumpyMLP` (plain arrays + normalisation)."""
        check_is_fitted(self, "weights_")
        net = self._numpy_net()
        return net.folded() if fold_normalization else net

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``config.json`` (parameters, normalisation, layer shapes) and ``weights.npz`` to ``path``."""
        names = getattr(self, "feature_names_in_", None)
        return self._save_common(
            path,
            {
                "n_features_in": int(self.n_features_in_),
                "feature_names_in": list(names) if names is not None else None,
                "y_1d": bool(getattr(self, "_y_1d", True)),
            },
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> LMMLPRegressor:
        """Read a model written by :meth:`save` (no pickle)."""
        est, cfg = cls._load_common(path)
        est.n_features_in_ = int(cfg["n_features_in"])
        if cfg.get("feature_names_in"):
            est.feature_names_in_ = np.asarray(cfg["feature_names_in"], dtype=object)
        est._y_1d = bool(cfg.get("y_1d", True))
        return est

    def __sklearn_tags__(self):  # noqa: D105
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags

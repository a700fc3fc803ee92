"""The NARX estimator: lagged regressors into an LM-trained MLP, with one-step and free-run prediction.

:class:`NARXRegressor` builds the regressor rows of :mod:`sysid.models.lagged` (lags, transforms, record
boundaries) and fits a network to them with the machinery of :class:`~sysid.train.LMMLPRegressor`.

Training is series-parallel (measured output lags, an ordinary regression on
:func:`~sysid.models.lagged.lagged_matrix`); with ``loss="simulation"`` (alias ``"free-run"``) a model with
output feedback is then fine-tuned on its free-run error: the output-error recipe of this module
(``NARXRegressor._fit_simulation``: the series-parallel stage, the feedback columns of the regressors, the
validation records cut in time) around the windowed simulation-error trainer of :mod:`sysid.train.simulation`,
with early stopping on the free-run error of the validation records. Prediction is one-step-ahead (measured
output lags) or free-run (parallel: the model's own past predictions are fed back, seeded with the first
measured samples). Regressors and simulation windows never straddle record boundaries.

Series-parallel training fits the one-step predictor; with noise on the measured output it is a
biased estimator of the system (the noisy output lags are errors-in-variables), and its free-run
error is what the one-step fit never sees. The output-error fine-tuning minimises the latter
directly.

For closed-loop simulation the fitted network is available as plain numpy arrays
(:meth:`NARXRegressor.numpy_weights`, :meth:`NARXRegressor.export_numpy`), which
:func:`sysid.artefacts.load_policy` turns into the loop's policy; :mod:`sysid.export` steps it in C or ONNX.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from sysid._errors import DataError
from sysid.models.activations import TABLE as _ACT_TABLE
from sysid.models.activations import canonical as _canonical_act
from sysid.models.lagged import (
    RegressorSpec,
    _as_records,
    _build_phi,
    _get_signal,
    _record_signals,
    regressor_specs,
)
from sysid.models.mlp import NumpyMLP
from sysid.train.mlp import _LMNetMixin
from sysid.train.options import LMOptions
from sysid.train.result import LMState
from sysid.train.simulation import SIMULATION_LM, Feedback, SimulationRecord, train_lm_simulation
from sysid.train.split import block_split

__all__ = ["NARXRegressor"]


# --------------------------------------------------------------------------------------------
# Estimator
# --------------------------------------------------------------------------------------------
class NARXRegressor(_LMNetMixin, RegressorMixin, BaseEstimator):
    """Nonlinear ARX model: lagged (optionally transformed) regressors into an LM-trained MLP.

    Parameters
    ----------
    inputs : sequence of str
        Names of the exogenous input signals.
    output : str
        Name of the output signal.
    lags : dict of str to list of int
        Channel -> lags in lag units (see module docstring). Input lags may include 0; the
        output's (feedback) lags must be >= 1. Every input needs at least one channel.
    transforms : dict of str to {"abs", "sgn", None}, optional
        Transform of a plain-named channel, e.g. ``{"xdot": "abs"}`` makes that channel
        ``|xdot|``. Use ``"abs(xdot)"`` as a lags key to have both ``xdot`` and ``|xdot|``.
    lag_step : int, default 1
        Spacing ``d`` of lags in samples: lag ``k`` is sample ``t - k * d``.
    hidden, activation, lm, val_fraction, normalize, init, seed, device, dtype, callback, chunk_size, num_threads
        As in :class:`sysid.train.LMMLPRegressor` (``lm``: a :class:`sysid.train.LMOptions`).
        Without validation records the last ``val_fraction`` of the stacked regressor rows (the end
        of the last record(s)) is the validation block.
    clip : (float, float), optional
        Bounds applied to every prediction (and to fed-back predictions in free run), e.g.
        ``(0, i_max)`` for an inverse damper model giving a coil current in A.
    units : dict of str to str, optional
        Physical unit of each signal (e.g. ``{"f": "N", "i": "A"}``); stored with the model.
    sample_stride : int, default 1
        Train on every ``sample_stride``-th regressor row (after the lagged matrix is built, so lags
        still count samples). Records sampled at 1 kHz are highly redundant; a stride of 4 cuts the
        training cost about 4x with no loss of information at the motion's frequencies. The
        output-error stage uses every sample.
    loss : {"one-step", "simulation", "free-run"}, default "one-step"
        ``"one-step"``: series-parallel training only. ``"simulation"`` (or its alias ``"free-run"``):
        series-parallel training, then Levenberg-Marquardt on the windowed free-run error
        (:func:`sysid.train.simulation.train_lm_simulation`), early-stopped on the free-run error of the
        validation records; needs output-feedback lags.
    window : int, default 200
        Output-error training: predicted samples per window seeded with measured outputs (a window longer
        than a record is the whole record).
    simulation_lm : LMOptions, optional
        Options of the output-error stage (default :data:`sysid.train.simulation.SIMULATION_LM`); ``lm``
        configures the series-parallel stage.

    Attributes
    ----------
    regressors_ : list of RegressorSpec
    feature_names_ : list of str
    max_shift_ : int
        Largest lag in samples; predictions start at sample ``max_shift_`` of each record.
    weights_, x_shift_, x_scale_, y_shift_, y_scale_, result_, n_features_in_
        As in :class:`sysid.train.LMMLPRegressor`; with ``loss="simulation"`` ``result_`` is the
        output-error stage's record (its losses are normalised free-run MSEs).
    result_one_step_, weights_one_step_
        ``loss="simulation"`` only: the series-parallel stage's record and weights (the starting point
        of the fine-tuning).
    """

    def __init__(
        self,
        inputs: Sequence[str] = (),
        output: str = "y",
        lags: Mapping[str, Sequence[int]] | None = None,
        transforms: Mapping[str, str | None] | None = None,
        lag_step: int = 1,
        hidden: int | Sequence[int] = (10,),
        activation: str = "tanh",
        val_fraction: float = 0.15,
        normalize: str | None = "minmax",
        init: str = "nguyen-widrow",
        clip: tuple[float, float] | None = None,
        units: Mapping[str, str] | None = None,
        sample_stride: int = 1,
        seed: int | None = 0,
        device: str = "cpu",
        dtype: str = "float64",
        callback: Callable[[LMState], bool | None] | None = None,
        chunk_size: int | None = None,
        num_threads: int | str | None = "auto",
        lm: LMOptions | None = None,
        loss: str = "one-step",
        window: int = 200,
        simulation_lm: LMOptions | None = None,
    ) -> None:
        self.inputs = inputs
        self.output = output
        self.lags = lags
        self.transforms = transforms
        self.lag_step = lag_step
        self.hidden = hidden
        self.activation = activation
        self.val_fraction = val_fraction
        self.normalize = normalize
        self.init = init
        self.clip = clip
        self.units = units
        self.sample_stride = sample_stride
        self.seed = seed
        self.device = device
        self.dtype = dtype
        self.callback = callback
        self.chunk_size = chunk_size
        self.num_threads = num_threads
        self.lm = lm
        self.loss = loss
        self.window = window
        self.simulation_lm = simulation_lm

    # ---- specification
    def _spec(self) -> list[RegressorSpec]:
        if isinstance(self.inputs, str):
            raise DataError(f"inputs must be a list of names, got the string {self.inputs!r}; use [{self.inputs!r}]")
        inputs = list(self.inputs)
        if len(set(inputs)) != len(inputs):
            raise DataError(f"inputs {inputs} contain duplicates; list each signal once")
        if not isinstance(self.output, str) or not self.output:
            raise DataError(f"output must be a signal name, got {self.output!r}")
        if self.output in inputs:
            raise DataError(
                f"{self.output!r} is both an input and the output; feed the output back through "
                f"lags[{self.output!r}] instead"
            )
        if self.lags is None:
            raise DataError("lags is required: e.g. lags={'u': [1, 2], 'y': [1, 2]}")
        specs = regressor_specs(
            self.lags, self.transforms, self.lag_step, output=self.output, order=[*inputs, self.output]
        )
        known = {*inputs, self.output}
        for sp in specs:
            if sp.signal not in known:
                raise DataError(
                    f"lags[{sp.channel!r}] reads signal {sp.signal!r}, which is neither an input {inputs} "
                    f"nor the output {self.output!r}; add it to inputs or fix the name"
                )
        used = {sp.signal for sp in specs}
        for name in inputs:
            if name not in used:
                raise DataError(
                    f"input {name!r} has no entry in lags; give it lags (e.g. lags[{name!r}] = [0, 1]) "
                    "or remove it from inputs"
                )
        if self.clip is not None:
            try:
                lo, hi = (float(c) for c in self.clip)
            except (TypeError, ValueError):
                raise DataError(f"clip must be (min, max), got {self.clip!r}") from None
            if not lo < hi:
                raise DataError(f"clip must satisfy min < max, got {self.clip!r}")
        if self.units is not None:
            for name in self.units:
                if name not in known:
                    raise DataError(f"units names {name!r}, which is neither an input nor the output")
        return specs

    def _clip(self) -> tuple[float, float] | None:
        return None if self.clip is None else (float(self.clip[0]), float(self.clip[1]))

    def _signals(self, specs: Sequence[RegressorSpec]) -> list[str]:
        return list(dict.fromkeys(sp.signal for sp in specs))

    def _stack(self, records: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
        recs, _ = _as_records(records, what)
        specs, m = self.regressors_, self.max_shift_
        signals = list(dict.fromkeys([*self._signals(specs), self.output]))
        Phis, Ys = [], []
        for i, rec in enumerate(recs):
            sig, T = _record_signals(rec, signals, i)
            Phis.append(_build_phi(sig, specs, T, m))
            Ys.append(sig[self.output][m:T] if T > m else np.empty(0))
        Phi = np.concatenate(Phis, axis=0)
        Y = np.concatenate(Ys)[:, None]
        if Phi.shape[0] == 0:
            raise DataError(
                f"{what}: no record is longer than the largest lag ({m} samples); pass longer records or shorter lags"
            )
        return Phi, Y

    # ---- fitting
    def fit(self, records: Any, y: Any = None, *, validation: Any = None) -> NARXRegressor:
        """Fit by series-parallel LM training (then output-error fine-tuning with ``loss="simulation"``).

        Parameters
        ----------
        records : dict, DataFrame or list of them
            Each record maps the input and output names to equally long 1-D arrays.
        y : None
            Unused (the output is a column of each record); present for scikit-learn.
        validation : record or list of records, optional
            Validation records for early stopping (else the last ``val_fraction`` of the rows; with
            ``loss="simulation"`` that block, cut in time from the end of the last record(s), is a
            validation record of its own, seeded with the measured samples before it).

        Returns
        -------
        self
        """
        if y is not None:
            raise DataError(f"y must be None: the output {self.output!r} is read from each record")
        loss = _loss_mode(self.loss)
        self._check_lm_params()
        self.regressors_ = self._spec()
        self.max_shift_ = max(sp.shift for sp in self.regressors_)
        self.feature_names_ = [sp.name for sp in self.regressors_]
        stride = int(self.sample_stride)
        if stride < 1:
            raise DataError(f"sample_stride must be >= 1, got {self.sample_stride}")
        if loss == "simulation":
            return self._fit_simulation(records, validation, stride)
        Phi, Y = self._stack(records, "records")
        if stride > 1:
            Phi, Y = Phi[::stride], Y[::stride]
        Phiv = Yv = None
        if validation is not None:
            Phiv, Yv = self._stack(validation, "validation")
        self.n_features_in_ = Phi.shape[1]
        self._fit_network(Phi, Y, Phiv, Yv)
        return self

    def _record_rows(self, records: Any, what: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per record: the regressor rows (from ``max_shift_`` on) and the whole measured output."""
        recs, _ = _as_records(records, what)
        specs, m = self.regressors_, self.max_shift_
        signals = list(dict.fromkeys([*self._signals(specs), self.output]))
        out = []
        for i, rec in enumerate(recs):
            sig, T = _record_signals(rec, signals, i)
            if T > m:
                out.append((_build_phi(sig, specs, T, m), sig[self.output]))
        if not out:
            raise DataError(
                f"{what}: no record is longer than the largest lag ({m} samples); pass longer records or shorter lags"
            )
        return out

    def _fit_simulation(self, records: Any, validation: Any, stride: int) -> NARXRegressor:
        """Series-parallel stage, then LM on the windowed free-run error (``loss="simulation"``)."""
        if not self._has_feedback():
            raise DataError(
                f"loss={self.loss!r} needs output feedback: give lags[{self.output!r}] (e.g. [1, 2]); without it "
                "the free-run and one-step predictions are the same, so use loss='one-step'"
            )
        m = self.max_shift_
        parts = self._record_rows(records, "records")
        if validation is not None:
            train, val = parts, self._record_rows(validation, "validation")
        elif float(self.val_fraction) > 0:
            train, val = _time_split(parts, float(self.val_fraction), m)
        else:
            train, val = parts, []
        Phi = np.concatenate([P for P, _ in train])
        Y = np.concatenate([y[m:] for _, y in train])[:, None]
        Phiv = np.concatenate([P for P, _ in val]) if val else None
        Yv = np.concatenate([y[m:] for _, y in val])[:, None] if val else None
        self.n_features_in_ = Phi.shape[1]
        self._fit_network(Phi[::stride], Y[::stride], Phiv, Yv)
        self.result_one_step_ = self.result_
        self.weights_one_step_ = [(W.copy(), b.copy()) for W, b in self.weights_]
        # ---- output-error stage
        specs = self.regressors_
        fbj = [j for j, sp in enumerate(specs) if sp.signal == self.output]
        fb = Feedback(
            columns=tuple(fbj),
            shifts=tuple(specs[j].shift for j in fbj),
            transforms=tuple(specs[j].transform for j in fbj),
            x_shift=tuple(float(v) for v in self.x_shift_[fbj]),
            x_scale=tuple(float(v) for v in self.x_scale_[fbj]),
            y_shift=float(self.y_shift_[0]),
            y_scale=float(self.y_scale_[0]),
            clip=self._clip(),
        )

        def sim(parts_):
            return [SimulationRecord((P - self.x_shift_) * self.x_scale_, y) for P, y in parts_]

        opts = self.simulation_lm
        if opts is None:
            opts = SIMULATION_LM
        elif not isinstance(opts, LMOptions):
            opts = LMOptions.from_dict(opts, strict=True)
        self.simulation_lm_options_ = opts
        dt = {"float64": "float64", "float32": "float32"}[self.dtype]
        net = self.to_torch(device=self.device)
        offset = self.result_one_step_.epochs
        cb = None if self.callback is None else _Offset(self.callback, offset)
        res = train_lm_simulation(net, sim(train), fb, window=int(self.window), validation=sim(val) or None,
                                  options=opts, device=self.device, dtype=dt, callback=cb,
                                  num_threads=self.num_threads)
        lins = [mod for mod in net if hasattr(mod, "weight")]
        self.weights_ = [
            (mod.weight.detach().cpu().double().numpy().copy(), mod.bias.detach().cpu().double().numpy().copy())
            for mod in lins
        ]
        self.result_ = res
        return self

    # ---- prediction
    def predict_numpy(self, Phi: np.ndarray) -> np.ndarray:
        """Evaluate the network on a regressor matrix (physical units, clipped), shape (n,)."""
        check_is_fitted(self, "weights_")
        Phi = np.asarray(Phi, dtype=np.float64)
        if Phi.ndim != 2 or Phi.shape[1] != len(self.regressors_):
            raise DataError(
                f"Phi must have shape (n, {len(self.regressors_)}) with columns {self.feature_names_}, got {Phi.shape}"
            )
        return self._numpy_net(self._clip())(Phi)[:, 0]

    def predict(self, records: Any, mode: str = "one-step") -> np.ndarray | list[np.ndarray]:
        """Predict the output of each record.

        Parameters
        ----------
        records : dict, DataFrame or list of them
            Inputs (all samples) and, for output feedback, the output: one-step mode reads all
            of it, free-run mode only the first ``max_shift_`` samples (the seed; later values
            may be NaN or anything).
        mode : {"one-step", "free-run"}
            ``"one-step"``: measured past outputs in the regressors (series-parallel).
            ``"free-run"``: the model's own past predictions (parallel / simulation).

        Returns
        -------
        numpy.ndarray or list of numpy.ndarray
            Per record an array of its length, NaN for the first ``max_shift_`` samples (no
            complete regressor there). A single record gives a single array.
        """
        check_is_fitted(self, "weights_")
        if mode not in ("one-step", "free-run"):
            raise DataError(f"mode must be 'one-step' or 'free-run', got {mode!r}")
        recs, single = _as_records(records)
        out = [self._predict_one(rec, i, mode) for i, rec in enumerate(recs)]
        return out[0] if single else out

    def _has_feedback(self) -> bool:
        return any(sp.signal == self.output for sp in self.regressors_)

    def _predict_one(self, rec: Any, idx: int, mode: str) -> np.ndarray:
        specs, m = self.regressors_, self.max_shift_
        fb = self._has_feedback()
        signals = self._signals(specs)
        nan_ok = {self.output: m} if (mode == "free-run" and fb) else None
        sig, T = _record_signals(rec, signals, idx, nan_ok=nan_ok)
        yhat = np.full(T, np.nan)
        if T <= m:
            return yhat
        if mode == "one-step" or not fb:
            yhat[m:] = self._numpy_net(self._clip())(_build_phi(sig, specs, T, m))[:, 0]
            return yhat
        return self._free_run(sig, T)

    def _free_run(self, sig: Mapping[str, np.ndarray], T: int) -> np.ndarray:
        specs, m = self.regressors_, self.max_shift_
        net = self._numpy_net(self._clip())
        exo = [j for j, sp in enumerate(specs) if sp.signal != self.output]
        fbj = [j for j, sp in enumerate(specs) if sp.signal == self.output]
        W1, b1 = net.layers[0]
        if exo:
            Z = (_build_phi(sig, [specs[j] for j in exo], T, m) - net.x_shift[exo]) * net.x_scale[exo]
            A = Z @ W1[:, exo].T + b1
        else:
            A = np.broadcast_to(b1, (T - m, b1.size))
        W1f = np.ascontiguousarray(W1[:, fbj])
        shifts = np.array([specs[j].shift for j in fbj])
        absm = np.array([specs[j].transform == "abs" for j in fbj])
        sgnm = np.array([specs[j].transform == "sgn" for j in fbj])
        any_abs, any_sgn = bool(absm.any()), bool(sgnm.any())
        xs, xsc = net.x_shift[fbj], net.x_scale[fbj]
        rest = net.layers[1:]
        f_act = _ACT_TABLE[_canonical_act(net.activation)].numpy
        ys, ysc = float(net.y_shift[0]), float(net.y_scale[0])
        clip = self._clip()
        yh = np.empty(T)
        yh[:m] = sig[self.output][:m]
        n_rest = len(rest)
        for t in range(m, T):
            v = yh[t - shifts]
            if any_abs:
                v[absm] = np.abs(v[absm])
            if any_sgn:
                v[sgnm] = np.sign(v[sgnm])
            a = A[t - m] + W1f @ ((v - xs) * xsc)
            if n_rest:
                a = f_act(a)
                for i, (W, b) in enumerate(rest):
                    a = W @ a + b
                    if i < n_rest - 1:
                        a = f_act(a)
            val = float(a[0]) / ysc + ys
            if clip is not None:
                val = min(max(val, clip[0]), clip[1])
            yh[t] = val
        out = np.full(T, np.nan)
        out[m:] = yh[m:]
        return out

    def score(self, records: Any, y: Any = None, mode: str = "one-step") -> float:
        """Coefficient of determination R^2 of :meth:`predict`, the mean over the records.

        Per record ``R^2 = 1 - sum (y - yhat)^2 / sum (y - mean y)^2`` over its predicted samples (from
        ``max_shift_`` on); the score is the plain mean over the records, as scikit-learn's ``r2_score``
        averages over outputs (``multioutput="uniform_average"``). A record with a constant output scores
        1 if predicted exactly, else 0 (scikit-learn's ``force_finite``). ``y`` must be None.
        """
        if y is not None:
            raise DataError(f"y must be None: the output {self.output!r} is read from each record")
        preds = self.predict(records, mode=mode)
        recs, single = _as_records(records)
        preds = [preds] if single else preds
        scores = []
        for i, (rec, p) in enumerate(zip(recs, preds, strict=True)):
            meas = _get_signal(rec, self.output, i)
            ok = np.isfinite(p)
            a, b = meas[ok], p[ok]
            if a.size == 0:
                continue
            ss_res = float(((a - b) ** 2).sum())
            ss_tot = float(((a - a.mean()) ** 2).sum())
            scores.append(1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else 0.0))
        if not scores:
            raise DataError("score: no record is longer than the largest lag; pass longer records")
        return float(np.mean(scores))

    # ---- export for simulation
    def export_numpy(self, fold_normalization: bool = False) -> NumpyMLP:
        """The network as :class:`NumpyMLP` (with ``clip``); inputs are regressor rows."""
        check_is_fitted(self, "weights_")
        net = self._numpy_net(self._clip())
        return net.folded() if fold_normalization else net

    def numpy_weights(self) -> dict[str, Any]:
        """Everything a simulator needs to evaluate the model sample by sample, as plain data.

        Returns
        -------
        dict
            ``layers`` (list of ``(W, b)`` numpy arrays, ``W`` of shape (n_out, n_in)),
            ``activation`` (hidden layers; the output layer is linear), ``x_shift``,
            ``x_scale`` (regressor normalisation ``z = (phi - x_shift) * x_scale``),
            ``y_shift``, ``y_scale`` (``y = net(z) / y_scale + y_shift``), ``clip``,
            ``regressors`` (list of dicts: channel, signal, transform, lag, shift),
            ``feature_names``, ``max_shift``, ``lag_step``, ``inputs``, ``output``, ``units``.
        """
        check_is_fitted(self, "weights_")
        return {
            "layers": [(W.copy(), b.copy()) for W, b in self.weights_],
            "activation": self.activation,
            "x_shift": self.x_shift_.copy(),
            "x_scale": self.x_scale_.copy(),
            "y_shift": self.y_shift_.copy(),
            "y_scale": self.y_scale_.copy(),
            "clip": self._clip(),
            "regressors": [sp.__dict__.copy() for sp in self.regressors_],
            "feature_names": list(self.feature_names_),
            "max_shift": int(self.max_shift_),
            "lag_step": int(self.lag_step),
            "inputs": list(self.inputs),
            "output": self.output,
            "units": dict(self.units or {}),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``config.json`` (parameters, lags, units, normalisation, shapes) and ``weights.npz``."""
        return self._save_common(
            path,
            {
                "feature_names": list(self.feature_names_),
                "max_shift": int(self.max_shift_),
                "n_features_in": int(self.n_features_in_),
            },
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> NARXRegressor:
        """Read a model written by :meth:`save` (no pickle)."""
        est, cfg = cls._load_common(path)
        if est.clip is not None:
            est.clip = tuple(est.clip)
        est.inputs = list(est.inputs)
        est.regressors_ = est._spec()
        est.max_shift_ = max(sp.shift for sp in est.regressors_)
        est.feature_names_ = [sp.name for sp in est.regressors_]
        est.n_features_in_ = int(cfg["n_features_in"])
        if est.feature_names_ != cfg.get("feature_names"):
            raise DataError(f"{path}: stored feature names do not match the stored lags; the file was edited")
        return est


def _loss_mode(loss: str) -> str:
    """Canonical training loss: ``"one-step"`` or ``"simulation"`` (alias ``"free-run"``)."""
    if loss in ("one-step", "series-parallel"):
        return "one-step"
    if loss in ("simulation", "free-run"):
        return "simulation"
    raise DataError(f"loss must be 'one-step', 'simulation' or 'free-run', got {loss!r}")


def _time_split(
    parts: list[tuple[np.ndarray, np.ndarray]], fraction: float, m: int
) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[tuple[np.ndarray, np.ndarray]]]:
    """Cut the last ``fraction`` of the stacked regressor rows off in time (``block_split`` boundary).

    The record holding the boundary gives a training part (samples before it) and a validation part
    that starts ``m`` samples before the boundary, so its first predicted sample is the boundary and its
    seed is measured; later records are validation records whole.
    """
    n = [P.shape[0] for P, _ in parts]
    tr, _ = block_split(sum(n), (1.0 - fraction, fraction))
    b = tr.size
    train, val = [], []
    start = 0
    for (P, y), k in zip(parts, n, strict=True):
        cut = min(max(b - start, 0), k)
        if cut > 0:
            train.append((P[:cut], y[: m + cut]))
        if cut < k:
            val.append((P[cut:], y[cut:]))
        start += k
    if not train:
        raise DataError("no training rows left after the validation block; lower val_fraction or pass validation")
    return train, val


class _Offset:
    """Callback wrapper: the output-error stage's epochs continue the series-parallel stage's count."""

    def __init__(self, callback: Callable[[LMState], bool | None], offset: int) -> None:
        self.callback, self.offset = callback, int(offset)

    def __call__(self, s: LMState) -> bool | None:
        return self.callback(dataclasses.replace(s, epoch=s.epoch + self.offset,
                                                 best_epoch=s.best_epoch + self.offset))

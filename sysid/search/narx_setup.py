"""The generic NARX search (``python -m sysid.fit tune narx``): lags, network and LM options, scored in free run.

By default the output's own lags are part of the space (``output_lags``: feedback lags ``1..k``) and every trial
is scored by the free-run (simulation) NRMSE of its predictions on the search-validation records, the way a
NARX model with output feedback is used. ``no_feedback=True`` searches input-only models (NFIR: no output lags;
one-step and free-run predictions are then the same). The trials are trained series-parallel (``trial_loss``,
cheap); the best trial is retrained with ``final_loss`` (default: output-error fine-tuning when the model has
feedback) by the same recipe as ``python -m sysid.fit narx`` (:func:`sysid.networks.series.train_narx`).

Pruning (median by default) compares the trainer's early-stopping loss, the one-step validation MSE, between
trials; it is a proxy of the free-run score, so use ``--pruner none`` when trials that predict well one step
ahead but drift in free run matter.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.search.objectives import SPACES, hidden_from, lm_from

__all__ = ["lags_from", "narx_setup", "narx_space_name"]


def narx_space_name(no_feedback: bool = False) -> str:
    """Key of the NARX search space in :data:`sysid.search.objectives.SPACES`."""
    return "narx_no_feedback" if no_feedback else "narx"


def lags_from(p: dict[str, Any], inputs: Sequence[str], output: str, *, no_feedback: bool = False) -> dict[str, list]:
    """Lags of a trial: inputs ``0..max_lag``; the output ``1..output_lags`` unless ``no_feedback``."""
    lags: dict[str, list[int]] = {n: list(range(0, int(p["max_lag"]) + 1)) for n in inputs}
    if not no_feedback:
        lags[output] = list(range(1, int(p["output_lags"]) + 1))
    return lags


def narx_setup(train: Sequence[dict], val: Sequence[dict], test: Sequence[dict] = (), *, inputs: Sequence[str],
               output: str, no_feedback: bool = False, source: str = "series", trial_loss: str = "one-step",
               final_loss: str | None = None, window: int = 200, sim_epochs: int = 50, patience: int | None = 10,
               tol: float = 1e-3, stride: int = 1, transforms: dict | None = None,
               clip: tuple[float, float] | None = None, grey_box: tuple[Any, str] | None = None) -> Any:
    """The generic NARX search as a :class:`sysid.search.setups.SearchSetup`.

    Parameters
    ----------
    train, val, test : sequences of dict
        Records (column -> 1-D array, plus ``name``; damper records also ``dt``, ``f_bw`` with a grey box).
        Trials train on ``train`` (early stopping on the end of it), are scored on ``val``; the best model's
        card also scores ``test``, which the search never sees.
    inputs, output : str
        Input columns and the output column.
    no_feedback : bool, default False
        Search input-only models (no output lags in the space).
    source : str
        Data source name (the study name's suffix).
    trial_loss : {"one-step", "simulation"}, default "one-step"
        How the trials are trained (scored in free run either way).
    final_loss : str, optional
        How the best trial is retrained: default ``"simulation"`` with feedback, ``"one-step"`` without.
    window, sim_epochs, patience, tol, stride, transforms, clip, grey_box
        As for ``python -m sysid.fit narx`` (:func:`sysid.networks.series.train_narx`).

    Returns
    -------
    SearchSetup
        ``fit(params, *, callback, epochs, seed)``, ``score(model)`` (free-run NRMSE, mean over the
        validation records, lower is better), and ``write_best(params, info, out, *, seed, lm)``.
    """
    from sysid.networks.series import _metrics, _predict, _strip, train_narx
    from sysid.search.setups import SearchSetup
    from sysid.train import LMOptions, NARXRegressor
    from sysid.train.simulation import SIMULATION_LM

    if not train or not val:
        raise DataError("tune narx needs training records and independent search-validation records (--validate)")
    inputs = list(inputs)
    if not inputs or not output:
        raise DataError("tune narx needs --inputs and --output")
    grey = grey_box is not None
    final = final_loss or ("one-step" if no_feedback else "simulation")
    strain = _strip(train, output, grey)
    damper = "dt" in train[0]
    sim_lm = SIMULATION_LM.replace(epochs=sim_epochs, patience=patience, tol=tol)

    def fit(p: dict[str, Any], *, callback, epochs: int, seed: int):
        kw = lm_from(p)
        opts = LMOptions(epochs=epochs, mu=kw.pop("mu"), regularization=kw.pop("regularization"), l2=kw.pop("l2"),
                         patience=patience, tol=tol)
        m = NARXRegressor(inputs=inputs, output=output, lags=lags_from(p, inputs, output, no_feedback=no_feedback),
                          transforms=transforms, lag_step=int(p["lag_step"]), clip=clip, hidden=hidden_from(p),
                          seed=seed, callback=callback, lm=opts, loss=trial_loss, window=window,
                          simulation_lm=sim_lm, sample_stride=stride, **kw)
        return m.fit(strain)  # early stopping on the end of the training records; val only scores

    def score(model) -> float:
        preds = _predict(model, val, output, "free-run", grey)
        v = _metrics(val, preds, output, model.max_shift_)["nrmse"]
        return float(v) if np.isfinite(v) else float("inf")

    def write_best(p: dict[str, Any], info: Any, out: Path, *, seed: int, lm: dict[str, Any]):
        kw = lm_from(p)
        opts = LMOptions(epochs=int(lm.get("epochs", 1000)), mu=kw.pop("mu"), regularization=kw.pop("regularization"),
                         l2=kw.pop("l2"), patience=patience, tol=tol)
        net = {"hidden": hidden_from(p), "device": lm.get("device", "cpu"), "callback": lm.get("callback"),
               "lm": opts, **kw}
        return train_narx(out, train, val, test, inputs=inputs, output=output,
                          lags=lags_from(p, inputs, output, no_feedback=no_feedback), transforms=transforms,
                          lag_step=int(p["lag_step"]), clip=clip, seed=seed, stride=stride, loss=final, window=window,
                          simulation_lm=sim_lm, net=net, grey_box=grey_box, source=source, search=info,
                          early_stop="block" if damper else "end")

    space = narx_space_name(no_feedback)
    assert space in SPACES
    return SearchSetup(space, fit, score, "free-run NRMSE (mean over the search-validation records)", source,
                       write_best)

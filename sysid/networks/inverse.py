"""Inverse MR damper model (paper eq. 6): current from |velocity| and |force| histories.

    I(k) = NN(|xdot(k)|, ..., |xdot(k-3)|, |f(k)|, ..., |f(k-3)|),   clipped to [0, i_max]

Trained on damper test records (velocity and force measured, current commanded), validated on independent
records by (a) current RMSE / NRMSE and (b) force tracking: the predicted current drives a damper model on
the validation motion and the force it yields is compared with the measured force.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid.data import DamperRecord
from sysid.metrics import regression_metrics
from sysid.models.narx import NARXRegressor

__all__ = ["INPUTS", "inverse_records", "make_inverse_model", "evaluate_inverse"]

INPUTS = ("v", "f")


def inverse_records(records: Sequence[DamperRecord]) -> list[dict[str, np.ndarray]]:
    """Signals of damper records as NARX records: ``v`` [m/s], ``f`` [N], ``i`` [A]."""
    return [{"v": r.v, "f": r.f, "i": r.i} for r in records]


def make_inverse_model(*, lags: int = 3, hidden: Sequence[int] = (10,), i_max: float = 2.0, lag_step: int = 1,
                       seed: int = 0, **lm: Any) -> NARXRegressor:
    """The paper's inverse model: lags ``0..lags`` of ``|v|`` and ``|f|`` -> current, clipped to [0, i_max]."""
    return NARXRegressor(
        inputs=list(INPUTS), output="i", lags={"v": list(range(lags + 1)), "f": list(range(lags + 1))},
        transforms={"v": "abs", "f": "abs"}, lag_step=lag_step, hidden=tuple(hidden), clip=(0.0, i_max),
        units={"v": "m/s", "f": "N", "i": "A"}, seed=seed, **lm,
    )


def evaluate_inverse(model: NARXRegressor, records: Sequence[DamperRecord], damper: Any | None = None,
                     ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Current and force-tracking metrics of an inverse model on records.

    Parameters
    ----------
    model : NARXRegressor
        Fitted inverse model.
    records : sequence of DamperRecord
    damper : object with ``force(dt, x, v, i)``, optional
        Damper model that the predicted current drives (e.g. ``ClassicBoucWen.table1()`` or a fitted
        model); force tracking is skipped when None.

    Returns
    -------
    aggregate, rows
        Aggregate metrics over all records and one row per record.
    """
    preds = model.predict(inverse_records(records), mode="one-step")
    preds = preds if isinstance(preds, list) else [preds]
    rows, ys, yh, fs, fh = [], [], [], [], []
    for r, p in zip(records, preds, strict=True):
        m = regression_metrics(r.i, p)
        row: dict[str, Any] = {"record": r.name, "current_rmse": m["rmse"], "current_nrmse": m["nrmse"]}
        ys.append(r.i)
        yh.append(p)
        if damper is not None:
            i_cmd = np.where(np.isfinite(p), p, 0.0)
            f_track = damper.force(r.dt, r.x, r.v, i_cmd)
            ft = regression_metrics(r.f, f_track)
            row.update(force_rmse=ft["rmse"], force_nrmse=ft["nrmse"], force_fit_percent=ft["fit_percent"])
            fs.append(r.f)
            fh.append(f_track)
        rows.append(row)
    agg_i = regression_metrics(ys, yh)
    agg: dict[str, Any] = {"rmse": agg_i["rmse"], "nrmse": agg_i["nrmse"], "fit_percent": agg_i["fit_percent"],
                           "mode": "one-step (inputs measured; no output feedback)", "unit": "A"}
    if damper is not None:
        ft = regression_metrics(fs, fh)
        agg.update(force_rmse=ft["rmse"], force_nrmse=ft["nrmse"], force_fit_percent=ft["fit_percent"])
    return agg, rows

"""Run a saved network on a table (``python -m sysid.predict`` for network cards)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from sysid._errors import DataError

__all__ = ["predict_frame"]


def predict_frame(model_dir: str | Path, frame, mode: str | None = None, source: str = "<frame>",
                  columns: Mapping[str, str] | None = None, units: Mapping[str, str] | None = None):
    """Run a saved network on a table; returns ``(output_name, values)`` (see :mod:`sysid.predict`).

    Input columns are read by signal name (``--columns`` maps a signal to another column name, ``--units``
    converts; e.g. an inverse model reads ``v`` [m/s] and ``f`` [N]). Free-run mode seeds the output
    feedback with the first measured lags, so it needs the output column too. A grey-box network (trained on
    the residual of a Bouc-Wen card, ``fit narx --grey-box``) gives that residual, named ``<output>_residual``:
    add the card's Bouc-Wen force (``python -m sysid.predict`` on the Bouc-Wen folder) for the output itself.
    """
    from sysid.data.units import factor
    from sysid.formats import card_of
    from sysid.train import NARXRegressor

    card = card_of(model_dir)
    model = NARXRegressor.load(Path(model_dir) / str(card.get("model_path") or "."))
    columns, units = dict(columns or {}), dict(units or {})
    fb = any(sp.signal == model.output for sp in model.regressors_)
    mode = mode or ("free-run" if fb else "one-step")
    if card.get("grey_box") and (fb or "f_bw" in model.inputs):
        raise DataError(f"{model_dir}: a grey-box network with output feedback or an f_bw input reads the Bouc-Wen "
                        f"force of its card ({card['grey_box'].get('bouc_wen', '?')}), which a table does not hold; "
                        "predict it in Python (sysid.networks.narx) or fit the network without --grey-box")
    need = list(model.inputs) + ([model.output] if fb else [])
    rec: dict[str, np.ndarray] = {}
    kinds = {"v": "velocity", "f": "force", "x": "length", "i": "current"} if card["model_type"] != "narx" else {}
    for n in need:
        col = columns.get(n, n)
        if col not in frame.columns:
            raise DataError(f"{source}: column '{col}' (signal '{n}' of the model) not found; the file has "
                            f"{', '.join(map(str, frame.columns))}; map it with --columns {n}=NAME")
        a = frame[col].to_numpy(dtype=float)
        if n in units:
            a = a * factor(n, units[n], source=source, kind=kinds.get(n, "length") if kinds else None)
        rec[n] = a
    if card.get("grey_box"):  # the network models the residual of a Bouc-Wen card: say so in the column name
        return f"{model.output}_residual", model.predict(rec, mode=mode)
    return model.output, model.predict(rec, mode=mode)

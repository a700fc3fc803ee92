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
    the residual of a Bouc-Wen card, ``fit narx --grey-box``) carries that card: the Bouc-Wen force is simulated
    from the table's ``x``, ``v`` and ``i`` at the training sample rate and added, so the prediction is the whole
    force (a folder written before the card travelled with it gives the residual, ``<output>_residual``).
    """
    from sysid.data.units import factor
    from sysid.formats import card_of
    from sysid.train import NARXRegressor

    card = card_of(model_dir)
    model = NARXRegressor.load(Path(model_dir) / str(card.get("model_path") or "."))
    columns, units = dict(columns or {}), dict(units or {})
    fb = any(sp.signal == model.output for sp in model.regressors_)
    mode = mode or ("free-run" if fb else "one-step")
    grey = card.get("grey_box") or None
    bw = _grey_box_model(Path(model_dir), grey) if grey else None
    if grey and bw is None and (fb or "f_bw" in model.inputs):
        raise DataError(f"{model_dir}: a grey-box network with output feedback or an f_bw input reads the Bouc-Wen "
                        f"force of its card ({grey.get('bouc_wen', '?')}), which this folder does not hold; refit it "
                        "with `python -m sysid.fit narx --grey-box DIR` (the card then travels with the network)")
    need = [n for n in model.inputs if not (bw is not None and n == "f_bw")] + ([model.output] if fb else [])
    if bw is not None:
        need += [n for n in ("x", "v", "i") if n not in need]
    rec: dict[str, np.ndarray] = {}
    damper = card["model_type"] != "narx" or bw is not None
    kinds = {"v": "velocity", "f": "force", "x": "length", "i": "current"} if damper else {}
    if bw is not None and str((card.get("units") or {}).get("i", getattr(bw, "command_unit", "A"))).endswith("V"):
        kinds["i"] = "voltage"
    for n in need:
        col = columns.get(n, n)
        if col not in frame.columns:
            raise DataError(f"{source}: column '{col}' (signal '{n}' of the model) not found; the file has "
                            f"{', '.join(map(str, frame.columns))}; map it with --columns {n}=NAME")
        a = frame[col].to_numpy(dtype=float)
        if n in units:
            a = a * factor(n, units[n], source=source, kind=kinds.get(n, "length") if kinds else None)
        rec[n] = a
    if bw is None and grey:  # a residual network without its Bouc-Wen card: say so in the column name
        return f"{model.output}_residual", model.predict(rec, mode=mode)
    if bw is None:
        return model.output, model.predict(rec, mode=mode)
    fs = grey.get("sample_rate_hz")
    if not fs:
        raise DataError(f"{model_dir}: the grey-box card records no sample rate (its training records had several); "
                        "refit it on records at one rate")
    tcol = columns.get("t", "t")
    if tcol in frame.columns and len(frame) > 1:
        t = frame[tcol].to_numpy(dtype=float) * (factor("t", units["t"], source=source) if "t" in units else 1.0)
        step = float(np.median(np.diff(t)))
        if not abs(step * float(fs) - 1.0) <= 1e-3:
            raise DataError(f"{source}: column '{tcol}' steps {step:.6g} s but the grey-box network {model_dir} runs "
                            f"at {float(fs):g} Hz ({1.0 / float(fs):.6g} s): resample the table to its rate")
    f_bw = np.asarray(bw.force(1.0 / float(fs), rec["x"], rec["v"], rec["i"]), dtype=float)
    if "f_bw" in model.inputs:
        rec["f_bw"] = f_bw
    if fb:
        rec[model.output] = rec[model.output] - f_bw  # the network's own output is the residual
    return model.output, f_bw + np.asarray(model.predict(rec, mode=mode), dtype=float)


def _grey_box_model(model_dir: Path, grey: dict):
    """The Bouc-Wen simulator a grey-box network's folder carries (None for a folder from before it did)."""
    from sysid.identification.bouc_wen_card import BoucWenCard

    rel = grey.get("bouc_wen_parameters")
    if not rel:
        return None
    path = model_dir / rel
    if not path.is_file():
        raise DataError(f"{path}: missing; the grey-box network needs the Bouc-Wen card it was trained with (copy "
                        "the whole network folder)")
    card = BoucWenCard.read(path.parent)
    want = grey.get("bouc_wen_sha256")
    if want and card.sha256 != want:
        raise DataError(f"{path}: not the Bouc-Wen card the network was trained with (sha256 differs from the "
                        "card's); restore the folder or refit the network")
    return card.simulator()

"""``python -m sysid.predict --model DIR --data PATH --out FILE.csv [--mode free-run|one-step]``.

Runs a fitted model (a Bouc-Wen damper model or a network folder, recognised by the ``format`` of its model
file, :mod:`sysid.artefacts`) on new data and writes the input columns plus the prediction as
``<output>_pred``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sysid._cli import parse_mapping, run_main
from sysid._errors import DataError


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m sysid.predict", description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="model folder holding card.json")
    ap.add_argument("--data", required=True, help="CSV or Parquet input")
    ap.add_argument("--out", required=True, help="output CSV")
    ap.add_argument("--mode", default=None, choices=["free-run", "one-step"], help="NARX prediction mode")
    ap.add_argument("--columns", default=None, help="map record fields to file columns, e.g. x=disp,f=force")
    ap.add_argument("--units", default=None, help="units of the file's columns, e.g. x=mm,v=mm/s")
    a = ap.parse_args(argv)
    return run_main(lambda: _run(a))


def _run(a: argparse.Namespace) -> int:
    from sysid._io import atomic_path
    from sysid.artefacts import format_of
    from sysid.data import read_table

    kind, _ = format_of(a.model)
    if kind == "bouc-wen":
        from sysid.identification.bouc_wen_card import BoucWenCard

        predict_frame = BoucWenCard.read(a.model).predict_table
    elif kind == "network":
        from sysid.networks.predict import predict_frame
    else:
        raise DataError(f"{a.model}: holds a controller policy, which runs inside the closed loop "
                        "(python -m sysid.evaluate), not on a table; point --model at a network or Bouc-Wen folder")
    frame, _, _ = read_table(a.data)
    name, values = predict_frame(
        *([] if kind == "bouc-wen" else [Path(a.model)]), frame, mode=a.mode, source=a.data,
        columns=parse_mapping(a.columns, "columns"), units=parse_mapping(a.units, "units"),
    )
    out = frame.copy()
    out[f"{name}_pred"] = values
    with atomic_path(a.out) as tmp:
        out.to_csv(tmp, index=False, float_format="%.9g")
    print(f"wrote {a.out}: {len(out)} rows, column {name}_pred")
    return 0


if __name__ == "__main__":
    sys.exit(main())

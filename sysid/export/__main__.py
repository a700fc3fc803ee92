"""``python -m sysid.export``: export a network card or the NN-MRC controller to ONNX or C.

Examples::

    python -m sysid.export --model reports/nn-mrc-rotary_mr/inverse/model --format c --out export/inverse-c \\
        --data datasets/rotary_mr/validation/random_0.parquet
    python -m sysid.export --controller nn_mrc --inverse reports/nn-mrc-rotary_mr/inverse/model \\
        --reference reports/nn-mrc-rotary_mr/reference/model --format onnx --dtype float32 --out export/nn_mrc-onnx
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

from sysid._cli import parse_mapping, run_main
from sysid._errors import DataError


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line on stderr and exit status 2, like every other user mistake."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message} (see python -m sysid.export --help)", file=sys.stderr)
        sys.exit(2)


def _float(text: str | None, what: str) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise DataError(f"--{what} {text!r} is not a number") from None


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    ap = _Parser(prog="python -m sysid.export", description=__doc__.splitlines()[0],
                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("Examples::")[1])
    ap.add_argument("--model", help="network folder (card.json of model_type narx, inverse or reference)")
    ap.add_argument("--controller", help="controller to export: nn_mrc")
    ap.add_argument("--inverse", help="inverse network folder (--controller nn_mrc)")
    ap.add_argument("--reference", help="reference network folder (--controller nn_mrc)")
    ap.add_argument("--format", help="onnx or c")
    ap.add_argument("--out", help="output folder (created; an earlier export folder there is replaced)")
    ap.add_argument("--dtype", default="float64", help="float64 (default) or float32")
    ap.add_argument("--name", default=None, help="C identifier prefix / graph name (default sysid_<type>)")
    ap.add_argument("--data", default=None, help="network: held-out record (CSV/Parquet) for the check "
                                                 "(default: a seeded synthetic record over the training range)")
    ap.add_argument("--columns", default=None, help="network: map signals to --data columns, e.g. v=vel,f=force")
    ap.add_argument("--fs", default=None, help="network: sample rate of the lags [Hz] for the card")
    ap.add_argument("--gain", default=None, help="nn_mrc: gain g [N/m] (default: recorded in the cards)")
    ap.add_argument("--i-min", default=None, help="nn_mrc: off level of the command [A] (default: the inverse "
                                                  "card's clip, else 0)")
    ap.add_argument("--i-max", default=None, help="nn_mrc: current limit [A] (default: the inverse card's clip)")
    ap.add_argument("--force-history", default=None,
                    help="nn_mrc: desired or measured (default: the inverse card's closed_loop.force_history)")
    ap.add_argument("--dt", default="1e-3", help="nn_mrc: controller interval [s] (default 1e-3)")
    ap.add_argument("--duration", default="10", help="nn_mrc: closed-loop check simulation length [s] (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the check record (default 0)")
    a = ap.parse_args(argv)
    return run_main(lambda: _run(a))


def _run(a: argparse.Namespace) -> int:
    from sysid.export import export_controller, export_network

    if (a.model is None) == (a.controller is None):
        raise DataError("give either --model DIR (one network) or --controller nn_mrc (with --inverse and "
                        "--reference)")
    if a.format is None:
        raise DataError("--format is required: onnx or c")
    if a.out is None:
        raise DataError("--out PATH is required (the folder to write)")
    if a.model is not None:
        for opt in ("inverse", "reference", "gain", "i_min", "i_max", "force_history"):
            if getattr(a, opt) is not None:
                raise DataError(f"--{opt.replace('_', '-')} belongs to --controller nn_mrc, not to --model")
        card = export_network(a.model, a.format, a.out, dtype=a.dtype, data=a.data,
                              columns=parse_mapping(a.columns, "columns"), name=a.name, fs=_float(a.fs, "fs"),
                              seed=a.seed)
    else:
        for opt in ("data", "columns", "fs"):
            if getattr(a, opt) is not None:
                raise DataError(f"--{opt} belongs to --model; the controller is checked on a closed-loop simulation")
        card = export_controller(a.controller, a.format, a.out, inverse=a.inverse, reference=a.reference,
                                 dtype=a.dtype, gain=_float(a.gain, "gain"), i_min=_float(a.i_min, "i-min"),
                                 i_max=_float(a.i_max, "i-max"),
                                 force_history=a.force_history, dt=_float(a.dt, "dt"),
                                 duration=_float(a.duration, "duration"), seed=a.seed, name=a.name)
    summary = "; ".join(
        f"{k}: {c['skipped']}" if c.get("skipped") else
        f"{k}: {c['measure']} {c[c['measure']]:.2g} (<= {c['bound']:g}) over {c['n']} steps"
        for k, c in card["checks"].items())
    print(f"wrote {a.out}: {', '.join(card['files'])}; checks: {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

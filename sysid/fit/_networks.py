"""``python -m sysid.fit inverse|reference``: the paper's two networks, LM-trained, with model cards."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from sysid._cli import add_frame_option, add_stride_option, add_synthetic_option, parse_floats
from sysid._errors import DataError
from sysid.data.options import DataOptions, add_data_options, records_from_args


def _common(p: argparse.ArgumentParser, hidden: str) -> None:
    p.add_argument("--out", required=True, help="output folder (model, card.json, model_card.md, figures)")
    p.add_argument("--hidden", default=hidden, help=f"hidden-layer widths (default {hidden})")
    p.add_argument("--activation", default="tanh", choices=["tanh", "logistic", "relu", "identity"],
                   help="hidden-layer activation (logistic = sigmoid, MATLAB logsig)")
    p.add_argument("--epochs", type=int, default=1000, help="LM epochs (trainlm default 1000)")
    p.add_argument("--mu", type=float, default=1e-3, help="initial LM damping (trainlm default 1e-3)")
    p.add_argument("--max-fail", type=int, default=6, help="validation failures before early stopping")
    p.add_argument("--regularization", default=None, choices=[None, "l2", "bayes"], help="l2 or trainbr-like bayes")
    p.add_argument("--l2", type=float, default=0.0, help="weight-decay strength for --regularization l2")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1 ...)")
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress lines")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the ``inverse`` and ``reference`` subcommands."""
    p = sub.add_parser("inverse", help="inverse MR damper model: current from |xdot|, |f| histories (paper eq. 6)")
    add_data_options(p)
    p.add_argument("--lags", type=int, default=3, help="lags 0..L of |xdot| and |f| (paper: 3)")
    p.add_argument("--lag-step", type=int, default=1)
    p.add_argument("--i-max", type=float, default=None,
                   help="output clip in the command's unit (A, or V with --units i=V; default: max training command)")
    add_stride_option(p, 4, " (1 kHz records are highly redundant)")
    p.add_argument("--damper", default=None,
                   help="damper model for the force-tracking check: 'table1' or a bouc-wen model folder "
                        "(default: table1 for rotary_mr, none otherwise)")
    p.add_argument("--force-history", default="desired", choices=["desired", "measured", "auto"],
                   help="what the past force lags read in closed loop: the desired force (paper, default), the "
                        "damper's measured force, or auto: the better of the two in the closed-loop check "
                        "(recorded in the card; see sysid.control.policy)")
    p.add_argument("--closed-loop-check", action="store_true",
                   help="also score the model in closed loop (sysid.design.validation) with --damper as the plant "
                        "on --frame")
    add_frame_option(p, "the frame of the closed-loop check")
    add_synthetic_option(p)
    _common(p, "10")
    p.set_defaults(run=run_inverse)

    p = sub.add_parser("reference", help="reference controller network: F+NS force from x, xdot histories")
    p.add_argument("--f1", type=float, default=None, help="first natural frequency [Hz] (default: reference frame)")
    p.add_argument("--amplitudes", default="1,2.5,4,6,8,10", help="training amplitudes [mm]")
    p.add_argument("--ratios", default="0.8,0.9,1.0,1.1,1.2,1.3,1.4", help="training frequencies / f1")
    p.add_argument("--cycles", type=float, default=1.0, help="cycles per training record")
    p.add_argument("--lags", type=int, default=5, help="lags 0..L of x and xdot (paper: 5)")
    p.add_argument("--lag-step", type=int, default=1, help="lag spacing in samples (paper: 1; see the card)")
    add_stride_option(p, 2)
    p.add_argument("--closed-loop-check", action="store_true",
                   help="also check the network in closed loop, realised by the exact inverse of --damper on "
                        "--frame (sysid.design.validation.ReferenceValidation)")
    p.add_argument("--fs", type=float, default=1000.0, metavar="HZ",
                   help="sample rate of the training motion: the rate the network runs at (default 1000)")
    add_frame_option(p, "the frame the controller is for (its first mode is f1 unless --f1; it carries the "
                        "closed-loop check)")
    p.add_argument("--damper", default="table1", metavar="DIR|table1",
                   help="the damper of the closed-loop check (and of --frame scaled): a Bouc-Wen card or table1")
    _common(p, "10,10")
    p.set_defaults(run=run_reference)


def _lm_kwargs(a: argparse.Namespace, label: str) -> dict[str, Any]:
    """The network options of the commands: the estimator keywords with the LM options as one
    :class:`~sysid.train.LMOptions` (``hidden`` included; the recipes take it apart)."""
    from sysid._cli import Progress, parse_hidden
    from sysid.train import LMOptions

    lm = LMOptions(epochs=a.epochs, mu=a.mu, max_fail=a.max_fail, regularization=a.regularization, l2=a.l2)
    return {"hidden": parse_hidden(a.hidden), "activation": a.activation, "normalize": "minmax", "device": a.device,
            "callback": Progress(label, quiet=a.quiet), "lm": lm}


def _check_epochs(a: argparse.Namespace) -> None:
    if a.epochs < 1:
        raise DataError(f"--epochs must be at least 1, got {a.epochs}")


def damper_records(a: argparse.Namespace):
    """Training and validation damper records of the data options (default: the ``rotary_mr`` campaign), and
    the name of their source (the dataset, or ``"files"``)."""
    train, val = records_from_args(DataOptions.from_args(a), default_dataset="rotary_mr")
    return train, val, (a.dataset or ("files" if a.data else "rotary_mr"))


def damper_model(spec: str | None, source: str):
    """The damper of ``--damper`` (``table1`` or a Bouc-Wen folder) and its description; by default Table 1 for
    the ``rotary_mr`` campaign (the model that generated it) and none otherwise."""
    from sysid.artefacts import load_damper

    if spec is None:
        if source != "rotary_mr":
            return None, None
        model, _ = load_damper("table1")
        return model, "paper Table 1 (the model that generated rotary_mr)"
    return load_damper(spec)


def loop_plant(spec: str | None, source: str, frame: str | None):
    """The closed-loop check's plant (``--damper``, or Table 1 for the ``rotary_mr`` campaign it generated) and
    frame (``--frame``)."""
    from sysid.control.frames import resolve_frame
    from sysid.control.plant import load_plant

    if spec is None:
        if source != "rotary_mr":
            raise DataError("the closed-loop check needs the damper the network drives: give --damper DIR (a "
                            "Bouc-Wen fit of these records, python -m sysid.fit bouc-wen) or --damper table1")
        spec = "table1"
    plant = load_plant(spec)
    return plant, resolve_frame(frame, plant)[0]


def run_inverse(a: argparse.Namespace) -> int:
    """Train the inverse damper model and write its card (:func:`sysid.networks.inverse.train_inverse`)."""
    from sysid.design.validation import inverse_check
    from sysid.networks.inverse import train_inverse

    _check_epochs(a)
    train, val, source = damper_records(a)
    damper, damper_desc = damper_model(a.damper, source)
    check = None
    if a.closed_loop_check:
        plant, frame = loop_plant(a.damper, source, a.frame)
        check = inverse_check(frame, plant, damper)
    lm = _lm_kwargs(a, "inverse")
    hidden = lm.pop("hidden")
    card = train_inverse(a.out, train, val, source=source, damper=damper, damper_desc=damper_desc,
                         synthetic=a.synthetic, lags=a.lags, lag_step=a.lag_step, hidden=hidden,
                         i_max=a.i_max, seed=a.seed, stride=a.stride, force_history=a.force_history,
                         closed_loop=check, lm=lm)
    _print_metrics(a.out, card["metrics"])
    return 0


def run_reference(a: argparse.Namespace) -> int:
    """Train the reference controller network and write its card (:func:`sysid.networks.reference.train_reference`)."""
    from sysid.design.validation import ReferenceValidation
    from sysid.networks.reference import train_reference

    _check_epochs(a)
    amps = [v * 1e-3 for v in _positive_floats(a.amplitudes, "amplitudes")]
    ratios = _positive_floats(a.ratios, "ratios")
    lm = _lm_kwargs(a, "reference")
    hidden = lm.pop("hidden")
    plant, frame = loop_plant(a.damper, "files", a.frame)
    check = ReferenceValidation(frame, plant, dt=1.0 / a.fs) if a.closed_loop_check else None
    card = train_reference(a.out, f1=a.f1, amplitudes=amps, ratios=ratios, cycles=a.cycles, lags=a.lags,
                           lag_step=a.lag_step, hidden=hidden, seed=a.seed, stride=a.stride,
                           closed_loop=check, lm=lm, fs=a.fs, frame=frame)
    _print_metrics(a.out, card["metrics"])
    return 0


def _positive_floats(text: str, what: str) -> list[float]:
    v = parse_floats(text, what)
    if not v or min(v) <= 0:
        raise DataError(f"--{what}: give positive numbers, got '{text}'")
    return v


def _print_metrics(out: str, metrics: dict[str, Any]) -> None:
    parts = [f"{k} NRMSE {m['nrmse']:.4f}" for k, m in metrics.items() if m.get("nrmse") is not None]
    print(f"wrote {out}: " + "; ".join(parts), file=sys.stdout)


# the generic `narx` subcommand (sysid/fit/_narx.py) uses the card helpers of sysid.networks.cards
from sysid.networks.cards import HashedSeries as _Hashed  # noqa: E402,F401
from sysid.networks.cards import network_sections as _network_sections  # noqa: E402,F401
from sysid.networks.cards import series_figure as _series_figure  # noqa: E402,F401


def _search_sections(a: argparse.Namespace, out) -> list[tuple[str, str]]:
    """The search section of a tuned generic NARX model (``tune narx`` passes ``a._search``)."""
    search = getattr(a, "_search", None)
    return [] if search is None else [("Hyperparameter search", search["markdown"](out))]

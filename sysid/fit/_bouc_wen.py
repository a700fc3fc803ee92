"""``python -m sysid.fit bouc-wen``: identify a Bouc-Wen damper model and write its model card.

Examples::

    python -m sysid.fit bouc-wen --dataset rotary_mr --model classic --out reports/bouc-wen-rotary_mr
    python -m sysid.fit bouc-wen --data tests/*.csv --validate val.csv --model spencer --out fit \\
        --columns x=disp,f=force --units x=mm,v=mm/s

Writes ``DIR/parameters.json`` (load with :func:`sysid.identification.load_model`), ``DIR/card.json``,
``DIR/model_card.md`` and the card's figures (:func:`sysid.identification.recipe.identify`): ``DIR`` is replaced
only when the whole card exists, so a failed fit (one that does not converge, or whose force or metrics are not
finite) writes nothing and leaves ``DIR`` as it was.
"""

from __future__ import annotations

import argparse

from sysid._errors import DataError
from sysid.data.options import DATASETS, DataOptions, add_data_options, records_from_args

#: options of ``bouc-wen`` that change the fit and that ``pipeline --data`` passes on to its fit stage, as
#: (argparse dest, flag); ``--mode`` is not among them (the closed loop needs the current dependence: the pipeline
#: fits joint mode) nor the budget (``pipeline --quick`` picks it)
FIT_FLAGS = (("exclude", "--exclude"), ("alpha_degree", "--alpha-degree"), ("shape_current", "--shape-current"),
             ("fix", "--fix"), ("free", "--free"), ("popsize", "--popsize"), ("maxiter", "--maxiter"),
             ("max_nfev", "--max-nfev"), ("local_cycles", "--local-cycles"), ("warmup", "--warmup"),
             ("input_noise", "--input-noise"))

_DEFAULTS = {"shape_current": "exp", "warmup": 0.0, "input_noise": "auto"}


def add_fit_options(src, mod, opt) -> None:
    """The options of a Bouc-Wen fit (:data:`FIT_FLAGS`), into the argument groups data, model and optimiser."""
    src.add_argument("--exclude", default=None, metavar="GLOB[,GLOB]",
                     help="leave training records whose name matches out of the fit (listed in the card)")
    mod.add_argument("--alpha-degree", type=int, default=None, help="degree of alpha(u) in joint mode")
    mod.add_argument("--shape-current", choices=("exp", "constant"), default="exp",
                     help="Spencer: gamma, beta proportional to exp(e u) or constant")
    mod.add_argument("--fix", default=None, help="hold fit parameters, e.g. eta=100,q=0")
    mod.add_argument("--free", default=None, help="free parameters held by default, e.g. n")
    opt.add_argument("--popsize", type=int, default=None, help="differential-evolution population multiplier")
    opt.add_argument("--maxiter", type=int, default=None, help="differential-evolution generations (0: skip)")
    opt.add_argument("--max-nfev", type=int, default=None, help="least-squares evaluation budget")
    opt.add_argument("--local-cycles", type=float, default=None, help="cycles per record in the refinement")
    opt.add_argument("--warmup", type=float, default=0.0, help="seconds per record simulated but not scored")
    opt.add_argument("--input-noise", default="auto", metavar="auto|none|SIGMA",
                     help="correct for noise on a measured velocity (errors in variables): auto (default) estimates "
                          "it per record, SIGMA gives its standard deviation in m/s, none turns the correction off; "
                          "the standard errors include it (velocities derived from displacement are not corrected; "
                          "a correction that would break the fit is not applied, and the card says why)")


def fit_argv(args: argparse.Namespace) -> list[str]:
    """The fit options given on the command line, as ``bouc-wen`` arguments (defaults left out)."""
    argv: list[str] = []
    for dest, flag in FIT_FLAGS:
        v = getattr(args, dest, None)
        if v is None or _DEFAULTS.get(dest) == v:
            continue
        argv += [flag, str(v)]
    return argv


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bouc-wen`` subcommand."""
    ap = subparsers.add_parser("bouc-wen", help="fit a Bouc-Wen MR damper model (classic or Spencer)",
                               description=__doc__.splitlines()[0])
    src = add_data_options(ap, datasets=DATASETS)
    mod = ap.add_argument_group("model")
    mod.add_argument("--model", choices=("classic", "spencer"), default="classic")
    mod.add_argument("--mode", choices=("joint", "per-current"), default="joint")
    opt = ap.add_argument_group("optimiser")
    opt.add_argument("--budget", choices=("quick", "default", "thorough"), default="default")
    add_fit_options(src, mod, opt)
    opt.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    ap.add_argument("--note", action="append", default=[], metavar="TEXT",
                    help="a caveat to add to the card (repeatable; kept in the reproduction command)")
    ap.set_defaults(run=run)
    return ap


def _input_noise(text: str | None) -> str | float | None:
    if text is None or text == "none":
        return None
    if text == "auto":
        return text
    try:
        v = float(text)
    except ValueError:
        raise DataError(f"--input-noise: '{text}' is neither auto nor a standard deviation in m/s") from None
    if not v > 0:
        raise DataError(f"--input-noise: give a positive standard deviation in m/s, got {text}")
    return v


def _parse_fix(text: str | None) -> dict[str, float]:
    from sysid._cli import parse_mapping

    out = {}
    for k, v in parse_mapping(text, "fix").items():
        try:
            out[k] = float(v)
        except ValueError:
            raise DataError(f"--fix: '{v}' is not a number (parameter '{k}'); write e.g. --fix eta=100,q=0") from None
    return out

def run(args: argparse.Namespace) -> int:
    """Fit, evaluate and write the model card; returns the exit status."""
    from sysid.identification import BoucWenFitter
    from sysid.identification._batch import prefer_workqueue
    from sysid.identification.recipe import identify
    from sysid.identification.references import dataset_references
    from sysid.report import provenance

    prefer_workqueue()  # an entry point may pick numba's threading layer (see sysid.identification._batch)

    train, val = records_from_args(DataOptions.from_args(args))
    fitter = BoucWenFitter(
        model=args.model, mode=args.mode, alpha_degree=args.alpha_degree, shape_current=args.shape_current,
        fixed=_parse_fix(args.fix) or None, free=tuple(s.strip() for s in args.free.split(",")) if args.free else (),
        budget=args.budget, popsize=args.popsize, maxiter=args.maxiter, max_nfev=args.max_nfev,
        local_cycles=args.local_cycles, warmup=args.warmup, seed=args.seed, verbose=0 if args.quiet else 1,
        input_noise=_input_noise(args.input_noise),
    )
    exclude = [p.strip() for p in args.exclude.split(",") if p.strip()] if args.exclude else []
    done = identify(train, val, fitter=fitter, out=args.out, exclude=exclude,
                    references=dataset_references(args.dataset, args.model), dataset=args.dataset,
                    provenance=provenance(args.seed, list(train) + list(val)), notes=args.note)
    for w in done.warnings:
        print(f"warning: {w}")
    card, out = done.card, done.out
    m = card["metrics"]
    for split in ("train", "validation"):
        if m.get(split, {}).get("records"):
            print(f"{split}: {m[split]['records']} records, mean NRMSE {m[split]['nrmse']:.4f}, "
                  f"fit {m[split]['fit_percent']:.2f}%")
    for r in card["records"].get("validation", []):
        if "nrmse" in r:
            extra = "".join(f", {lab} {d['records']['validation'][k]['nrmse']:.4f}"
                            for lab, d in card.get("references", {}).items()
                            for k in range(len(d["records"]["validation"]))
                            if d["records"]["validation"][k]["record"] == r["record"])
            print(f"  {r['record']}: NRMSE {r['nrmse']:.4f}{extra}")
    print(f"wrote {out}/model_card.md, card.json, parameters.json")
    return 0

"""``python -m sysid.fit bouc-wen``: identify a Bouc-Wen damper model and write its model card.

Examples::

    python -m sysid.fit bouc-wen --dataset rotary_mr --model classic --out reports/bouc-wen-rotary_mr
    python -m sysid.fit bouc-wen --data tests/*.csv --validate val.csv --model spencer --out fit \\
        --columns x=disp,f=force --units x=mm,v=mm/s

Writes ``DIR/parameters.json`` (load with :func:`sysid.identification.load_model`), ``DIR/card.json``,
``DIR/model_card.md`` and the card's figures. Everything is written to a temporary folder first and moved
into ``DIR`` only when the whole card exists: a failed fit writes nothing.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import warnings
from pathlib import Path

from sysid._errors import DataError
from sysid.data.options import DATASETS, DataOptions, add_data_options, records_from_args


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bouc-wen`` subcommand."""
    ap = subparsers.add_parser("bouc-wen", help="fit a Bouc-Wen MR damper model (classic or Spencer)",
                               description=__doc__.splitlines()[0])
    src = add_data_options(ap, datasets=DATASETS)
    src.add_argument("--exclude", default=None, metavar="GLOB[,GLOB]",
                     help="leave training records whose name matches out of the fit (listed in the card)")
    mod = ap.add_argument_group("model")
    mod.add_argument("--model", choices=("classic", "spencer"), default="classic")
    mod.add_argument("--mode", choices=("joint", "per-current"), default="joint")
    mod.add_argument("--alpha-degree", type=int, default=None, help="degree of alpha(u) in joint mode")
    mod.add_argument("--shape-current", choices=("exp", "constant"), default="exp",
                     help="Spencer: gamma, beta proportional to exp(e u) or constant")
    mod.add_argument("--fix", default=None, help="hold fit parameters, e.g. eta=100,q=0")
    mod.add_argument("--free", default=None, help="free parameters held by default, e.g. n")
    opt = ap.add_argument_group("optimiser")
    opt.add_argument("--budget", choices=("quick", "default", "thorough"), default="default")
    opt.add_argument("--popsize", type=int, default=None, help="differential-evolution population multiplier")
    opt.add_argument("--maxiter", type=int, default=None, help="differential-evolution generations (0: skip)")
    opt.add_argument("--max-nfev", type=int, default=None, help="least-squares evaluation budget")
    opt.add_argument("--local-cycles", type=float, default=None, help="cycles per record in the refinement")
    opt.add_argument("--warmup", type=float, default=0.0, help="seconds per record simulated but not scored")
    opt.add_argument("--input-noise", default="auto", metavar="auto|none|SIGMA",
                     help="correct for noise on a measured velocity (errors in variables): auto (default) estimates "
                          "it per record, SIGMA gives its standard deviation in m/s, none turns the correction off; "
                          "the standard errors include it (velocities derived from displacement are not corrected)")
    opt.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    ap.add_argument("--note", action="append", default=[], metavar="TEXT",
                    help="a caveat to add to the card (repeatable; kept in the reproduction command)")
    ap.set_defaults(run=run)
    return ap


def _load(args):
    return records_from_args(DataOptions.from_args(args))


def _excluded(train, patterns: str | None) -> tuple[list, dict[str, str]]:
    from fnmatch import fnmatch

    if not patterns:
        return list(train), {}
    pats = [p.strip() for p in patterns.split(",") if p.strip()]
    keep, out = [], {}
    for r in train:
        hit = next((p for p in pats if fnmatch(r.name, p)), None)
        if hit:
            out[r.name] = f"excluded by --exclude {hit}"
        else:
            keep.append(r)
    if not keep:
        raise DataError(f"--exclude {patterns} leaves no training records; loosen the pattern")
    return keep, out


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

def _references(args, model_name: str):
    """Reference models of a bundled dataset: the thesis fit (utfsm_mts), the true model (rotary_mr)."""
    if not args.dataset:
        return {}, {}, None
    from sysid.datasets import manifest
    from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

    man = manifest(args.dataset)
    if args.dataset == "utfsm_mts" and "thesis_parameters" in man:
        th = SpencerBoucWen.from_thesis_vector(man["thesis_parameters"])
        note = ("the UTFSM thesis's own 12-parameter Spencer fit (M. Quiroz, 2022; A = 300, n = 2, beta = gamma, "
                "no current filter), `SpencerBoucWen.from_thesis_vector(manifest('utfsm_mts')['thesis_parameters'])`, "
                "simulated on the same records with the same integrator. The thesis scored RMSE / max|F_measured| "
                "over the record; both figures are given.")
        return {"thesis": th}, {"thesis": note}, None
    if args.dataset == "rotary_mr" and "true_parameters" in man:
        truth = ClassicBoucWen(**man["true_parameters"])
        note = {"true model": "the parameters the synthetic data were generated with, simulated from the noisy "
                              "measured motion: the noise floor"}
        if model_name == "classic":
            return {}, note, truth
        return {"true model": truth}, note, None
    return {}, {}, None


def run(args: argparse.Namespace) -> int:
    """Fit, evaluate and write the model card; returns the exit status."""
    from sysid.identification import BoucWenFitter
    from sysid.identification._batch import prefer_workqueue
    from sysid.identification.card import build_card
    from sysid.report import provenance, write_card

    prefer_workqueue()  # an entry point may pick numba's threading layer (see sysid.identification._batch)

    train_all, val = _load(args)
    train, user_excluded = _excluded(train_all, args.exclude)
    fitter = BoucWenFitter(
        model=args.model, mode=args.mode, alpha_degree=args.alpha_degree, shape_current=args.shape_current,
        fixed=_parse_fix(args.fix) or None, free=tuple(s.strip() for s in args.free.split(",")) if args.free else (),
        budget=args.budget, popsize=args.popsize, maxiter=args.maxiter, max_nfev=args.max_nfev,
        local_cycles=args.local_cycles, warmup=args.warmup, seed=args.seed, verbose=0 if args.quiet else 1,
        input_noise=_input_noise(args.input_noise),
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fitter.fit(train)
    fitter.excluded_.update(user_excluded)
    for w in caught:
        print(f"warning: {w.category.__name__}: {w.message}")
    refs, notes, truth = _references(args, args.model)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        prov = provenance(args.seed, list(train_all) + list(val))
        card, title, sections = build_card(tmp, fitter, train_all, val, references=refs, reference_notes=notes,
                                           truth=truth, dataset=args.dataset, provenance=prov,
                                           extra_caveats=args.note)
        fitter.save(tmp)
        write_card(tmp, card, title, sections)
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(tmp.iterdir()):
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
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

"""``python -m sysid.fit pipeline``: the main job, bundled data to closed-loop acceptance, in one command.

Stages (each one a CLI command of its own, run in-process):

1. ``bouc-wen-rotary_mr``  classic Bouc-Wen joint fit of the synthetic campaign (true parameters known)
2. ``bouc-wen-utfsm_mts``  Spencer fit of the real UTFSM campaign, validated on the earthquake record
   (and ``bouc-wen-utfsm_mts-per-current``: one Spencer model per current level)
3. ``nn-mrc-rotary_mr``    NN-MRC's inverse and reference networks loop-trained (``python -m sysid.fit nn-mrc``,
                           :mod:`sysid.design.loop_training`) with the paper's Table 1 damper as the plant of the
                           reference frame; three seeds (one in the quick run)
4. ``nn-mrc-utfsm_mts``    the same for the real damper: its stage-2 Spencer card as the plant of the reference
                           frame sized for it
5. ``tune-loop-rotary_mr``, ``tune-loop-utfsm_mts``  the stage-3 and stage-4 pairs fine-tuned by
                           Levenberg-Marquardt on the closed-loop response (``python -m sysid.fit tune-loop``,
                           :mod:`sysid.design.loop_tuning`): the evaluation's ``nn_mrc_tuned``
6. ``closed-loop``         closed-loop evaluation of the stage-3 pairs and their tuned versions (the full run adds
                           the robustness study)
7. ``closed-loop-utfsm_mts`` the real damper's chain with the stage-4 pairs and their tuned versions
8. ``index.md``            one page linking every card with the headline numbers

``--recipe search`` runs the earlier recipe instead (offline inverse and reference networks chosen by optuna
searches scored in the loop, :func:`search_stages`); ``benchmarks/bench_pipeline.py`` times both.

With ``--data`` the stages are instead those of :func:`damper_stages`: the same chain for the user's records.

Each stage writes ``stage.json`` holding a content key: the hash of its command, its input data, the source
code of the ``sysid`` package and the keys of the stages it depends on. A re-run skips a stage whose key is
unchanged (``--force`` recomputes); ``--stage NAME`` runs one stage (and reuses or rebuilds what it needs).
A stage that is recomputed starts from scratch: a search journal left by an earlier, finished run (another
key, or ``--force``) is removed first, so the same seed gives the same numbers as in a fresh clone; only a
run that was interrupted under the same key resumes its search.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid._cli import add_frame_option
from sysid._errors import DataError
from sysid._io import file_sha256, read_json, write_json, write_text
from sysid.data.options import add_data_options
from sysid.fit._bouc_wen import add_fit_options, fit_argv


@dataclass
class Stage:
    """One pipeline stage: a ``python -m sysid.fit``/``sysid.evaluate`` command and what it depends on."""

    name: str
    tool: str  # "fit" or "evaluate"
    argv: list[str]
    needs: list[str] = field(default_factory=list)
    data: list[str] = field(default_factory=list)  # bundled datasets it reads
    files: list[str] = field(default_factory=list)  # the user's data files it reads (hashed into the key)


def _budgets(quick: bool, *, ref_stride: str) -> tuple[list[str], list[str], list[str], str]:
    """Budgets of the stages: Bouc-Wen fit, inverse search, reference search, synthetic inverse records."""
    bw = ["--budget", "quick"] if quick else ["--budget", "default"]
    tune = (["--trials", "3", "--epochs", "15", "--stride", "16"] if quick
            else ["--trials", "12", "--epochs", "80", "--stride", "8"])
    # the full reference search scores each trial over 3 training seeds: one seed's early stop can hide settings
    # whose other trainings leave the F+NS law in the loop (measured: 2 of 3 seeds of a one-seed choice did)
    ref = (["--trials", "3", "--epochs", "30", "--stride", ref_stride] if quick
           else ["--trials", "8", "--epochs", "200", "--stride", "2", "--trial-seeds", "3"])
    return bw, tune, ref, "4" if quick else "8"


def _nn_mrc(quick: bool, seed: int) -> list[str]:
    """Options of the loop-trained networks: three seeds (the spread over training seeds is part of the verdict),
    one in the quick run."""
    return ["--quick", "--seeds", str(seed)] if quick else ["--seeds", ",".join(str(seed + k) for k in range(3))]


def _pairs(d: Path, quick: bool, prefix: str = "") -> list[str]:
    """The evaluation's ``--inverse ... --reference ...`` for the pairs of an ``nn-mrc`` folder (``prefix``
    ``"tuned-"``: ``--tuned-inverse ... --tuned-reference ...`` for a ``tune-loop`` folder)."""
    names = ["model"] + ([] if quick else ["model-seed1", "model-seed2"])
    return ([f"--{prefix}inverse", *(str(d / "inverse" / n) for n in names)]
            + [f"--{prefix}reference", *(str(d / "reference" / n) for n in names)])


def stages(out: Path, quick: bool, seed: int, recipe: str = "loop") -> list[Stage]:
    """The stage list of the main job (quick: small budgets, for tests and a first look).

    ``recipe="loop"`` (default): NN-MRC's networks loop-trained for each chain (:mod:`sysid.design.loop_training`);
    ``"search"``: the earlier recipe, offline networks chosen by optuna searches scored in the loop.
    """
    if recipe == "search":
        return search_stages(out, quick, seed)
    s = str(seed)
    bw = _bouc_wen_stages(out, quick, seed)
    return bw + [
        Stage("nn-mrc-rotary_mr", "fit", ["nn-mrc", "--damper", "table1", *_nn_mrc(quick, seed), "--quiet",
                                          "--out", str(out / "nn-mrc-rotary_mr")]),
        Stage("nn-mrc-utfsm_mts", "fit", ["nn-mrc", "--damper", str(out / "bouc-wen-utfsm_mts"), "--frame", "scaled",
                                          *_nn_mrc(quick, seed), "--quiet", "--out", str(out / "nn-mrc-utfsm_mts")],
              needs=["bouc-wen-utfsm_mts"]),
        Stage("tune-loop-rotary_mr", "fit", ["tune-loop", "--networks", str(out / "nn-mrc-rotary_mr"), "--damper",
                                             "table1", *(["--quick"] if quick else []), "--seed", s, "--quiet",
                                             "--out", str(out / "tune-loop-rotary_mr")], needs=["nn-mrc-rotary_mr"]),
        Stage("tune-loop-utfsm_mts", "fit", ["tune-loop", "--networks", str(out / "nn-mrc-utfsm_mts"), "--damper",
                                             str(out / "bouc-wen-utfsm_mts"), "--frame", "scaled",
                                             *(["--quick"] if quick else []), "--seed", s, "--quiet",
                                             "--out", str(out / "tune-loop-utfsm_mts")],
              needs=["bouc-wen-utfsm_mts", "nn-mrc-utfsm_mts"]),
        Stage("closed-loop", "evaluate", [*(["--quick"] if quick else ["--robustness"]), "--seed", s,
                                          *_pairs(out / "nn-mrc-rotary_mr", quick),
                                          *_pairs(out / "tune-loop-rotary_mr", quick, "tuned-"),
                                          "--out", str(out / "closed-loop")],
              needs=["nn-mrc-rotary_mr", "tune-loop-rotary_mr"]),
        Stage("closed-loop-utfsm_mts", "evaluate", [*(["--quick"] if quick else []), "--seed", s,
                                                    "--damper", str(out / "bouc-wen-utfsm_mts"), "--frame", "scaled",
                                                    *_pairs(out / "nn-mrc-utfsm_mts", quick),
                                                    *_pairs(out / "tune-loop-utfsm_mts", quick, "tuned-"),
                                                    "--out", str(out / "closed-loop-utfsm_mts")],
              needs=["bouc-wen-utfsm_mts", "nn-mrc-utfsm_mts", "tune-loop-utfsm_mts"]),
    ]


def _bouc_wen_stages(out: Path, quick: bool, seed: int) -> list[Stage]:
    """The Bouc-Wen fits of the bundled campaigns (both recipes); the descriptive per-current fit of the real
    damper only in the full run (no later stage reads it)."""
    s = str(seed)
    bw_budget = ["--budget", "quick"] if quick else ["--budget", "default"]
    per_current = [] if quick else [
        Stage("bouc-wen-utfsm_mts-per-current", "fit",
              ["bouc-wen", "--dataset", "utfsm_mts", "--model", "spencer", "--velocity", "central", "--mode",
               "per-current", *bw_budget, "--seed", s, "--quiet", "--out", str(out / "bouc-wen-utfsm_mts-per-current")],
              data=["utfsm_mts"]),
    ]
    return [
        Stage("bouc-wen-rotary_mr", "fit", ["bouc-wen", "--dataset", "rotary_mr", "--model", "classic",
                                            "--mode", "joint", *bw_budget, "--seed", s, "--quiet",
                                            "--out", str(out / "bouc-wen-rotary_mr")], data=["rotary_mr"]),
        Stage("bouc-wen-utfsm_mts", "fit", ["bouc-wen", "--dataset", "utfsm_mts", "--model", "spencer",
                                            "--velocity", "central", "--mode", "joint", *bw_budget, "--seed", s,
                                            "--quiet", "--out", str(out / "bouc-wen-utfsm_mts")], data=["utfsm_mts"]),
        *per_current,
    ]


def search_stages(out: Path, quick: bool, seed: int) -> list[Stage]:
    """The earlier recipe's stage list (``pipeline --recipe search``): offline networks chosen by searches."""
    s = str(seed)
    _, tune, ref, syn = _budgets(quick, ref_stride="4")
    inv = ["--epochs", "20", "--stride", "8"] if quick else ["--epochs", "200", "--stride", "2"]
    # the full run retrains the chosen networks with two more seeds; the closed loop shows the spread over them
    more = [] if quick else [seed + 1, seed + 2]
    seeds = ["--final-seeds", ",".join(map(str, more))] if more else []

    def nets(stage: str) -> list[str]:
        return [str(out / stage / "model")] + [str(out / stage / f"model-seed{k}") for k in more]

    return _bouc_wen_stages(out, quick, seed) + [
        Stage("inverse-rotary_mr", "fit", ["tune", "inverse", "--dataset", "rotary_mr", "--damper", "table1",
                                           "--objective", "closed-loop", *tune, *seeds,
                                           "--seed", s, "--quiet", "--out", str(out / "inverse-rotary_mr")],
              data=["rotary_mr"]),
        Stage("inverse-utfsm_mts", "fit", ["inverse", "--dataset", "utfsm_mts", "--damper",
                                           str(out / "bouc-wen-utfsm_mts"), *inv, "--synthetic", syn,
                                           "--closed-loop-check", "--frame",
                                           "scaled", "--force-history", "auto", "--seed", s, "--quiet",
                                           "--out", str(out / "inverse-utfsm_mts")],
              needs=["bouc-wen-utfsm_mts"], data=["utfsm_mts"]),
        Stage("reference", "fit", ["tune", "reference", "--objective", "closed-loop", "--start-from-default", *ref,
                                   *seeds, "--seed", s, "--quiet", "--out", str(out / "reference")]),
        Stage("closed-loop", "evaluate", [*(["--quick"] if quick else ["--robustness"]), "--seed", s,
                                          "--inverse", *nets("inverse-rotary_mr"),
                                          "--reference", *nets("reference"),
                                          "--out", str(out / "closed-loop")],
              needs=["inverse-rotary_mr", "reference"]),
        # the real UTFSM damper through the whole chain: its Spencer card as the plant of the reference frame
        # sized for it, the inverse network above, and the reference network (its output is the F+NS force
        # over the gain, which depends only on the frame's frequencies and the 1 kHz rate, both shared)
        Stage("closed-loop-utfsm_mts", "evaluate", [*(["--quick"] if quick else []), "--seed", s,
                                                    "--damper", str(out / "bouc-wen-utfsm_mts"), "--frame", "scaled",
                                                    "--inverse", str(out / "inverse-utfsm_mts"),
                                                    "--reference", str(out / "reference" / "model"),
                                                    "--out", str(out / "closed-loop-utfsm_mts")],
              needs=["bouc-wen-utfsm_mts", "inverse-utfsm_mts", "reference"]),
    ]


def damper_stages(out: Path, quick: bool, seed: int, data_argv: list[str], files: list[str], *, model: str,
                  frame: str, fs: float, validated: bool, fit_argv: list[str] | None = None,
                  recipe: str = "loop") -> list[Stage]:
    """The main job on a user's own damper records: fit, inverse network, reference network, closed loop.

    Parameters
    ----------
    out : Path
        Output folder.
    quick, seed
        Small budgets; the seed of every stage.
    data_argv : list of str
        The data options as given (``--data ... --validate ... --columns ... --units ...``), passed to the fit and
        inverse stages.
    files : list of str
        The data files (their hashes enter the content keys).
    model : {"classic", "spencer"}
        The Bouc-Wen model to identify.
    frame : str
        ``reference``, ``scaled`` (the reference frame sized for the identified damper) or a frame file.
    fs : float
        The records' sample rate [Hz]: the controller rate, at which both networks are trained.
    validated : bool
        Whether independent ``--validate`` records exist (then the inverse network is chosen by a closed-loop
        search; else one network is trained with the paper's lags and checked in the loop).
    fit_argv : list of str, optional
        Options of the Bouc-Wen fit (``--input-noise none``, ``--fix k0=0``, ...), passed to the fit stage.
    recipe : {"loop", "search"}
        Loop-trained networks (default) or the earlier searched offline networks.
    """
    s = str(seed)
    bw = out / "bouc-wen"
    if recipe == "loop":
        loop = ["--damper", str(bw), "--frame", frame]
        return [
            Stage("bouc-wen", "fit", ["bouc-wen", *data_argv, "--model", model, "--mode", "joint",
                                      *(["--budget", "quick"] if quick else ["--budget", "default"]),
                                      *(fit_argv or []), "--seed", s, "--quiet", "--out", str(bw)], files=files),
            Stage("nn-mrc", "fit", ["nn-mrc", *loop, "--fs", f"{fs:.10g}", *_nn_mrc(quick, seed), "--quiet",
                                    "--out", str(out / "nn-mrc")], needs=["bouc-wen"]),
            Stage("tune-loop", "fit", ["tune-loop", "--networks", str(out / "nn-mrc"), *loop,
                                       *(["--quick"] if quick else []), "--seed", s, "--quiet",
                                       "--out", str(out / "tune-loop")], needs=["bouc-wen", "nn-mrc"]),
            Stage("closed-loop", "evaluate", [*(["--quick"] if quick else []), "--seed", s, *loop,
                                              *_pairs(out / "nn-mrc", quick),
                                              *_pairs(out / "tune-loop", quick, "tuned-"),
                                              "--out", str(out / "closed-loop")],
                  needs=["bouc-wen", "nn-mrc", "tune-loop"]),
        ]
    bw_budget, tune, ref, syn = _budgets(quick, ref_stride="8")
    loop = ["--damper", str(bw), "--frame", frame]
    if validated:
        inverse = ["tune", "inverse", *data_argv, *loop, "--synthetic", syn, "--objective", "closed-loop", *tune]
        inverse_model = out / "inverse" / "model"
    else:
        inverse = ["inverse", *data_argv, *loop, "--synthetic", syn, "--closed-loop-check", "--force-history", "auto",
                   *(["--epochs", "30", "--stride", "16"] if quick else ["--epochs", "200", "--stride", "4"])]
        inverse_model = out / "inverse"
    return [
        Stage("bouc-wen", "fit", ["bouc-wen", *data_argv, "--model", model, "--mode", "joint", *bw_budget,
                                  *(fit_argv or []),
                                  "--seed", s, "--quiet", "--out", str(bw)], files=files),
        Stage("inverse", "fit", [*inverse, "--seed", s, "--quiet", "--out", str(out / "inverse")],
              needs=["bouc-wen"], files=files),
        Stage("reference", "fit", ["tune", "reference", "--objective", "closed-loop", "--start-from-default",
                                   "--fs", f"{fs:.10g}", *loop, *ref, "--seed", s, "--quiet",
                                   "--out", str(out / "reference")], needs=["bouc-wen"]),
        Stage("closed-loop", "evaluate", [*(["--quick"] if quick else []), "--seed", s, *loop,
                                          "--inverse", str(inverse_model),
                                          "--reference", str(out / "reference" / "model"),
                                          "--out", str(out / "closed-loop")],
              needs=["bouc-wen", "inverse", "reference"]),
    ]


def _stage_dir(out: Path, st: Stage) -> Path:
    return out / st.name


def code_hash() -> str:
    """sha256 of the ``sysid`` package's Python sources (relative path and content of every ``*.py``)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _key(st: Stage, keys: dict[str, str], code: str) -> str:
    from sysid import __version__
    from sysid.datasets import dataset_dir

    h = hashlib.sha256()
    h.update(json.dumps({"tool": st.tool, "argv": st.argv, "version": __version__, "code": code}).encode())
    for d in st.data:
        h.update(file_sha256(dataset_dir(d) / "manifest.json").encode())
    for f in st.files:
        h.update(file_sha256(f).encode())
    for n in st.needs:
        h.update(keys[n].encode())
    return h.hexdigest()


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``pipeline``."""
    p = sub.add_parser("pipeline", help="the main job: damper data -> fit -> networks -> closed loop -> reports",
                       description="Without data options: the bundled campaigns (reports/). With --data: the whole "
                                   "chain for your own damper records (Bouc-Wen fit, inverse and reference networks at "
                                   "the records' sample rate, closed loop with the identified damper as the plant).")
    p.add_argument("--out", default=None, help="reports folder (default: reports for the bundled campaigns; "
                                               "required with --data)")
    p.add_argument("--quick", action="store_true", help="small budgets (a few minutes)")
    g = add_data_options(p, datasets=None, title="your own damper records (instead of the bundled campaigns)")
    g.add_argument("--model", choices=("classic", "spencer"), default="spencer",
                   help="Bouc-Wen model to identify (default spencer, the richer model for real dampers)")
    add_frame_option(g, "the structure", default="scaled")
    fit = p.add_argument_group("the Bouc-Wen fit of your records (as in `bouc-wen`; the fit is always joint mode, "
                               "since the closed loop needs the current dependence, and --quick sets its budget)")
    add_fit_options(g, fit, fit)
    p.add_argument("--recipe", choices=("loop", "search"), default="loop",
                   help="how NN-MRC's networks are trained: loop (default; on the states the closed loop visits, "
                        "labelled by the F+NS law and the exact model inverse) or search (the earlier recipe: offline "
                        "networks chosen by optuna searches scored in the loop)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stage", default=None, help="run only this stage (and what it needs)")
    p.add_argument("--force", action="store_true", help="recompute even when the content key is unchanged")
    p.set_defaults(run=run)


_DATA_FLAGS = (("data", "--data"), ("validate", "--validate"), ("columns", "--columns"), ("units", "--units"),
               ("sample_rate", "--sample-rate"), ("clip", "--clip"), ("current", "--current"),
               ("velocity", "--velocity"), ("on_saturation", "--on-saturation"))


def _plan(a: argparse.Namespace) -> tuple[list[Stage], Path]:
    """The stages to run: the bundled campaigns, or the chain for the user's records (``--data``)."""
    if not a.data:
        for attr, flag in _DATA_FLAGS[1:]:
            if attr in ("velocity", "on_saturation"):
                continue
            if getattr(a, attr, None):
                raise DataError(f"{flag} needs --data: give your damper's records with --data PATH... (or drop "
                                f"{flag} to run the bundled campaigns)")
        if fit_argv(a):
            raise DataError(f"{fit_argv(a)[0]} needs --data: the bundled campaigns' fits are fixed (run "
                            "`python -m sysid.fit bouc-wen --dataset NAME ...` to fit one your way)")
        return stages(Path(a.out or "reports"), a.quick, a.seed, a.recipe), Path(a.out or "reports")
    if a.out is None:
        raise DataError("with --data, give the output folder: --out DIR (reports/ holds the bundled campaigns)")
    from sysid.data.io import expand_paths
    from sysid.data.options import DataOptions, records_from_args
    from sysid.networks.inverse import sample_rate

    train, val = records_from_args(DataOptions.from_args(a))  # checks every file and option now, before any stage runs
    if a.frame not in ("reference", "scaled"):  # and a frame file (the scaled frame needs the fitted damper)
        from sysid.control.frames import resolve_frame
        from sysid.control.plant import Plant

        resolve_frame(a.frame, Plant.table1())
    fs = sample_rate(list(train) + list(val))
    if fs is None:
        raise DataError("the records have different sample rates; the controller runs at one rate: resample them "
                        "to one rate (the networks' lags must span the same time in every record)")
    argv: list[str] = []
    for attr, flag in _DATA_FLAGS:
        v = getattr(a, attr, None)
        if v is None or (attr == "velocity" and v == "auto") or (attr == "on_saturation" and v == "exclude"):
            continue
        argv += [flag, *map(str, v)] if isinstance(v, list) else [flag, str(v)]
    files = [str(f) for f in expand_paths(list(a.data) + list(a.validate or []))]
    out = Path(a.out)
    return damper_stages(out, a.quick, a.seed, argv, files, model=a.model, frame=a.frame, fs=fs,
                         validated=bool(val), fit_argv=fit_argv(a), recipe=a.recipe), out


def _run_stage(st: Stage) -> int:
    if st.tool == "fit":
        from sysid.fit import main as fit_main

        return fit_main(st.argv)
    from sysid.evaluate._cli import main as eval_main

    return eval_main(st.argv)


def run(a: argparse.Namespace) -> int:
    """Run the pipeline; returns the exit status."""
    from tqdm import tqdm

    todo, out = _plan(a)
    names = [s.name for s in todo]
    if a.stage is not None and a.stage not in names + ["index"]:
        raise DataError(f"unknown stage '{a.stage}'; stages are {', '.join(names)}, index")
    wanted = set(names)
    if a.stage is not None and a.stage != "index":
        wanted = {a.stage}
        grow = True
        while grow:
            grow = False
            for s in todo:
                if s.name in wanted:
                    for n in s.needs:
                        if n not in wanted:
                            wanted.add(n)
                            grow = True
    keys: dict[str, str] = {}
    code = code_hash()
    summary: list[tuple[str, str, float]] = []
    t_all = time.perf_counter()
    bar = tqdm(todo, desc="pipeline", unit="stage", file=sys.stderr, disable=None)
    for st in bar:
        keys[st.name] = _key(st, keys, code)
        if st.name not in wanted or a.stage == "index":
            continue
        bar.set_postfix_str(st.name)
        d = _stage_dir(out, st)
        stamp = d / "stage.json"
        if not a.force and stamp.exists() and read_json(stamp).get("key") == keys[st.name]:
            summary.append((st.name, "reused (same content key)", 0.0))
            continue
        _fresh_start(d, keys[st.name])
        t0 = time.perf_counter()
        tqdm.write(f"[{st.name}] python -m sysid.{st.tool} {' '.join(st.argv)}", file=sys.stderr)
        rc = _run_stage(st)
        dt = time.perf_counter() - t0
        if rc != 0:
            raise DataError(f"stage '{st.name}' failed (exit {rc}); fix the error above and re-run: finished "
                            "stages are reused")
        (d / "stage.started.json").unlink(missing_ok=True)
        write_json(stamp, {"stage": st.name, "key": keys[st.name], "command": f"python -m sysid.{st.tool} "
                           + " ".join(st.argv), "seconds": dt, "quick": a.quick})
        summary.append((st.name, "ran", dt))
    write_index(out, todo, quick=a.quick)
    total = time.perf_counter() - t_all
    print("\nsummary:")
    for n, what, dt in summary:
        print(f"  {n:22s} {what}{f' in {dt:.1f} s' if dt else ''}")
    print(f"  total {total:.1f} s; open {out / 'index.md'}")
    return 0


def _fresh_start(d: Path, key: str) -> None:
    """Prepare a stage folder for a (re)computation under ``key``: remove a search journal that an earlier
    finished run, or a run under another key, left there (an interrupted run under this key resumes)."""
    started = d / "stage.started.json"
    resumable = (not (d / "stage.json").exists() and started.exists()
                 and read_json(started).get("key") == key)
    if not resumable:
        for f in d.glob("study.journal*"):
            f.unlink()
    d.mkdir(parents=True, exist_ok=True)
    write_json(started, {"key": key})


def _card(out: Path, name: str) -> dict[str, Any] | None:
    p = out / name / "card.json"
    if not p.exists():
        p = out / name / "model" / "card.json"
    return read_json(p) if p.exists() else None


def _f(x: Any, nd: int = 4) -> str:
    try:
        return f"{float(x):.{nd}g}"
    except (TypeError, ValueError):
        return "-"


def write_index(out: Path, todo: list[Stage], *, quick: bool) -> None:
    """Write ``index.md``: every card and the headline numbers on one page (from the cards' JSON)."""
    lines = ["# sysid reports", "",
             "Generated by `python -m sysid.fit pipeline" + (" --quick" if quick else "") + "`; every number on "
             "this page is read from the cards and results below. Do not edit by hand.", ""]
    lines += ["## Cards", "", "| stage | card | command |", "|---|---|---|"]
    for st in todo:
        d = out / st.name
        card = "model_card.md" if (d / "model_card.md").exists() else (
            "model/model_card.md" if (d / "model" / "model_card.md").exists() else
            "README.md" if (d / "README.md").exists() else None)
        cmd = f"`python -m sysid.{st.tool} {' '.join(st.argv[:4])} ...`"
        lines.append(f"| {st.name} | {f'[{st.name}/{card}]({st.name}/{card})' if card else 'not run'} | {cmd} |")
    lines += ["", "## Headline numbers", ""]
    for st in todo:
        c = _card(out, st.name)
        if c is None or st.tool != "fit":
            continue
        mtype = str(c.get("model_type", ""))
        m = c.get("metrics", {})
        if mtype.startswith("bouc-wen"):
            parts = [f"{k}: NRMSE {_f(v.get('nrmse'))}" for k, v in m.items() if isinstance(v, dict) and "nrmse" in v]
            lines.append(f"- **{st.name}** ({mtype}): " + "; ".join(parts))
        elif mtype == "inverse":
            v = m.get("test") or m.get("validation") or m.get("early_stop", {})
            s_ = c.get("search")
            extra = f"; search: {s_['n_trials']} trials, best {_f(s_['best_value'])}" if s_ else ""
            verdict = (c.get("verdict") or {}).get("status")
            lines.append(f"- **{st.name}**: current RMSE {_f(v.get('current_rmse_range'), 3)} of the command range, "
                         f"force-tracking NRMSE {_f(v.get('force_nrmse'))} on held-out records{extra}"
                         + (f"; verdict: **{verdict}**" if verdict else ""))
        elif mtype == "nn_mrc_recipe":
            lines.append(f"- **{st.name}**: loop-trained NN-MRC pairs, validation x5 against the exact inverse F+NS "
                         + ", ".join(f"seed {p['seed']} {_f(p['validation_score'], 4)} (round {p['best_round']})"
                                     for p in c.get("pairs", [])))
        elif mtype == "nn_mrc_tuned":
            lines.append(f"- **{st.name}**: NN-MRC pairs tuned on the closed-loop response, validation score "
                         + ", ".join(f"{p['pair']} {_f(p['validation_before'], 4)} -> {_f(p['validation_after'], 4)}"
                                     for p in c.get("pairs", [])))
        elif mtype == "reference":
            lines.append(f"- **{st.name}**: NRMSE of f/g " + "; ".join(
                f"{k} {_f(v.get('nrmse'))}" for k, v in m.items() if k not in ("train", "early_stop")))
    for st in todo:
        res_p = out / st.name / "results.json"
        if st.tool != "evaluate" or not res_p.exists():
            continue
        res = read_json(res_p)
        proto = res.get("protocol", {})
        plant = (proto.get("plant") or {}).get("description", "the paper's Table 1 damper")
        frame = proto.get("frame") or {}
        lines += ["", f"### {st.name}: {plant}; frame: {frame.get('kind', 'reference')}"
                  + (f" (scale {_f(frame.get('scale'))})" if frame.get("scale") else ""), "",
                  "| controller | harmonic x5 [mm] | sweep peak x5 [mm] | random x5 RMS [mm] |", "|---|---|---|---|"]
        for k, v in res.get("harmonic", {}).items():
            sw = res.get("sweep", {}).get(k, {})
            rd = res.get("random", {}).get(k, {})
            lines.append(f"| {k} | {_f(1e3 * v['x5'])} | {_f(1e3 * sw.get('x5_peak', float('nan')))} | "
                         f"{_f(1e3 * rd.get('x5_rms', float('nan')))} |")
        acc = res.get("acceptance", {})
        if acc:
            lines += ["", f"Acceptance: **{'all criteria pass' if acc.get('all_pass') else 'NOT all criteria pass'}**",
                      ""]
            for cr in acc.get("criteria", []):
                lines.append(f"- {'PASS' if cr['pass'] else 'FAIL'}: {cr.get('name', cr.get('criterion', ''))} "
                             f"(ratio {_f(cr.get('ratio'), 3)})")
            for cav in acc.get("caveats", []):
                lines.append(f"- **caveat**: {cav}")
        lines += ["", f"Full table: [{st.name}/table.md]({st.name}/table.md)", ""]
        figs = res.get("figures", [])
        if figs:
            lines.append(f"![{st.name}]({st.name}/{figs[0]})")
    write_text(out / "index.md", "\n".join(lines) + "\n")

"""``python -m sysid.fit tune narx|inverse|reference ...``: optuna search, then the best model and its card.

Three-way split: the trainer fits on the training split (early stopping on its last block), each trial is
scored on the search-validation split, and the final card's test metrics come from a split the search
never saw. The study lives in ``OUT/study.journal`` unless ``--storage URL`` names a shared database;
``--jobs K`` runs K local worker processes on the same storage. Re-running the same command resumes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from sysid._cli import add_frame_option, add_stride_option, add_synthetic_option
from sysid._errors import DataError
from sysid.data.options import DataOptions, add_data_options


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``tune``."""
    p = sub.add_parser("tune", help="hyperparameter search (optuna) for narx, inverse or reference networks")
    p.add_argument("kind", choices=["narx", "inverse", "reference"])
    p.add_argument("--trials", type=int, required=True, help="total finished trials wanted in the study")
    p.add_argument("--timeout", type=float, default=None, help="stop this worker after S seconds")
    p.add_argument("--storage", default=None,
                   help="shared storage URL (e.g. postgresql://user:pw@host/db); default: journal file in --out")
    p.add_argument("--study", default=None, help="study name (default: KIND-DATASET)")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes on the same storage")
    p.add_argument("--pruner", default=None, choices=["median", "halving", "none"],
                   help="default median; none with --objective closed-loop")
    p.add_argument("--epochs", type=int, default=200, help="LM epochs per trial (early stopping still applies)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trial-seeds", type=int, default=1, metavar="N",
                   help="score every trial by the mean over N training seeds (--seed, then --seed + 1000 k), so the "
                        "chosen settings do not rest on one lucky initialisation (default 1; N times the cost)")
    p.add_argument("--final-seeds", default=None, metavar="S1,S2,...",
                   help="also retrain the best trial's settings with these seeds (OUT/model-seedS): the spread of "
                        "the chosen recipe over training seeds")
    p.add_argument("--out", required=True)
    p.add_argument("--device", default="cpu")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--start-from-default", action="store_true",
                   help="make trial 0 the plain command's default network (reference: 5 lags, 10-10 tanh; "
                        "inverse: the paper's 3 lags, 10 tanh), so the search is never worse than the default")
    p.add_argument("--worker-only", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--worker-index", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    # data (inverse / narx)
    g = add_data_options(p, title="data (inverse, narx; --validate: the search-validation records)")
    g.add_argument("--test", nargs="+", default=None, help="test files (never seen by the search)")
    p.add_argument("--damper", default=None, help="damper for the inverse model's force-tracking score")
    p.add_argument("--objective", default="force-tracking", choices=["force-tracking", "closed-loop"],
                   help="inverse: score trials by offline force tracking on the validation records (default) "
                        "or in closed loop on the reference frame (sysid.design.validation); closed-loop also "
                        "searches the force history the network reads in the loop (desired or measured). "
                        "reference: offline NRMSE (default) or the closed-loop deviation from the F+NS law")
    add_stride_option(p, 4, " (inverse)")
    add_frame_option(p, "closed-loop objectives")
    add_synthetic_option(p, "inverse: ")
    # narx
    p.add_argument("--inputs", default=None)
    p.add_argument("--output", default=None)
    p.add_argument("--no-feedback", action="store_true",
                   help="narx: search input-only models (default: output lags are in the space, trials scored in "
                        "free run)")
    # reference
    p.add_argument("--f1", type=float, default=None)
    p.add_argument("--fs", type=float, default=1000.0, metavar="HZ",
                   help="reference: sample rate of the training motion, the rate the network runs at")
    p.set_defaults(run=run)


# ------------------------------------------------------------------------------------------------
# data and per-kind trial functions
# ------------------------------------------------------------------------------------------------


def _narx_setup(a: argparse.Namespace):
    """``tune narx``: output lags searched (``--no-feedback``: input-only models), trials scored in free run
    (:func:`sysid.search.narx_setup.narx_setup`); damper records or generic series as ``narx`` reads them."""
    from sysid.fit._narx import load_data
    from sysid.search.narx_setup import narx_setup

    if not (a.inputs and a.output):
        raise DataError("tune narx needs --inputs and --output (and --data with --validate, or --dataset)")
    inputs = [s.strip() for s in a.inputs.split(",") if s.strip()]
    train, val, source, _ = load_data(a, inputs, a.output, None)
    test: list = []
    if a.test:
        tests = DataOptions.from_args(a).replace(data=a.test, validate=None, dataset=None)
        test, _, _, _ = load_data(a, inputs, a.output, None, data=tests)
    elif len(val) >= 2 and a.dataset:
        k = max(1, len(val) * 2 // 3)
        val, test = val[:k], val[k:]
    return narx_setup(train, val, test, inputs=inputs, output=a.output, no_feedback=a.no_feedback, source=source)


def _seeds(text: str | None) -> list[int]:
    if not text:
        return []
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise DataError(f"--final-seeds: '{text}' is not a comma-separated list of integers, e.g. 1,2") from None


def _setup(a: argparse.Namespace):
    """The :class:`~sysid.search.setups.SearchSetup` of ``tune KIND`` from the command's data and options."""
    from sysid.search import setups

    if a.kind == "narx":
        return _narx_setup(a)
    if a.kind == "reference":
        objective = "closed-loop" if a.objective == "closed-loop" else "offline"
        from sysid.fit._networks import loop_plant

        plant, frame = loop_plant(a.damper or "table1", "files", a.frame)
        return setups.reference_setup(f1=a.f1, objective=objective, stride=a.stride, seed=a.seed, fs=a.fs,
                                      frame=frame, plant=plant)
    from sysid.data.options import records_from_args
    from sysid.fit._networks import damper_model, damper_records, loop_plant

    train, val, source = damper_records(a)
    test = None
    if a.test:  # the same file options as --data
        test, _ = records_from_args(DataOptions.from_args(a).replace(data=a.test, validate=None, dataset=None))
    val, test = setups.split_for_search(val, test)
    damper, damper_desc = damper_model(a.damper, source)
    plant, frame = loop_plant(a.damper, source, a.frame) if a.objective == "closed-loop" else (None, None)
    return setups.inverse_setup(train, val, test, source=source, damper=damper, damper_desc=damper_desc,
                                objective=a.objective, stride=a.stride, plant=plant, frame=frame,
                                synthetic=a.synthetic, seed=a.seed)


# ------------------------------------------------------------------------------------------------
# run
# ------------------------------------------------------------------------------------------------


def _worker_argv(argv: list[str], index: int) -> list[str]:
    out = [a for a in argv if a not in ("--worker-only",)]
    if "--jobs" in out:
        j = out.index("--jobs")
        del out[j:j + 2]
    return [sys.executable, "-m", "sysid.fit", *out, "--jobs", "1", "--worker-only", "--worker-index", str(index)]


def _parent_watch(parent: int, poll: float = 0.5):
    """A ``should_stop`` for a local worker: True once the ``--jobs`` process that started it is gone.

    The worker then ends after its current trial (even when the ``--jobs`` process was SIGKILLed), instead of
    finishing the budget alone; re-running the command resumes the study.
    """
    import threading
    import time

    gone = threading.Event()

    def watch() -> None:
        while not gone.is_set():
            time.sleep(poll)
            if os.getppid() != parent:
                print("tune worker: the --jobs process that started this worker is gone; stopping after the "
                      "current trial (re-run the command to resume)", file=sys.stderr, flush=True)
                gone.set()

    threading.Thread(target=watch, name="sysid-parent-watch", daemon=True).start()
    return gone.is_set


def run(a: argparse.Namespace) -> int:
    """Run (or resume) the search, then retrain the best trial and write its card."""
    from sysid._cli import Progress
    from sysid.search.objectives import SPACES, make_objective, trial_seeds
    from sysid.search.setups import DEFAULT_TRIALS, SearchInfo
    from sysid.search.study import open_study, optimize, recover_stale_trials, storage_from_url, study_summary

    if a.trials < 1:
        raise DataError(f"--trials must be at least 1, got {a.trials}; the study was left untouched")
    if a.jobs < 1:
        raise DataError(f"--jobs must be at least 1, got {a.jobs}")
    _seeds(a.final_seeds)  # refuse a malformed list before the search runs
    if a.objective != "force-tracking" and a.kind == "narx":
        raise DataError(f"--objective {a.objective} applies to `tune inverse` and `tune reference`; drop it for "
                        f"`tune {a.kind}`")
    should_stop = _parent_watch(a.parent_pid) if a.worker_only and a.parent_pid else None
    out = Path(a.out)
    setup = _setup(a)
    fit, score, metric, source, space_key = setup.fit, setup.score, setup.metric, setup.source, setup.space
    trial_seeds(a.seed, a.trial_seeds)  # refuse a bad count before the study opens
    if a.trial_seeds > 1:
        metric = f"{metric}, mean over {a.trial_seeds} training seeds per trial"
    storage, desc = storage_from_url(a.storage, out)
    name = a.study or (f"{a.kind}-closed-loop-{source}" if a.objective == "closed-loop" else f"{a.kind}-{source}")
    # the trainer's early-stopping loss is not the closed-loop score, so it must not prune by it
    pruner = "none" if a.objective == "closed-loop" and a.pruner is None else (a.pruner or "median")
    study = open_study(name, storage, SPACES[space_key], seed=a.seed, pruner=pruner, worker=a.worker_index,
                       extra_attrs={"kind": a.kind, "metric": metric, "epochs": a.epochs})
    if a.start_from_default and not a.worker_only and a.kind in DEFAULT_TRIALS and not study.trials:
        study.enqueue_trial(DEFAULT_TRIALS[a.kind])
    if not a.worker_only:
        n = recover_stale_trials(study)
        if n:
            print(f"marked {n} trial(s) of a killed run as failed; resuming", file=sys.stderr)
    log = (lambda s: None) if a.quiet else (lambda s: print(f"  [tune {a.kind}] {s}", file=sys.stderr, flush=True))
    objective = make_objective(space_key, fit, score, epochs=a.epochs, seed=a.seed, n_seeds=a.trial_seeds)
    procs = []
    if a.jobs > 1 and not a.worker_only:
        argv = sys.argv[1:] if sys.argv and sys.argv[0].endswith(("__main__.py", "sysid-fit")) else []
        if not argv:
            raise DataError("--jobs > 1 needs the command-line entry point (python -m sysid.fit tune ...)")
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        for k in range(1, a.jobs):
            procs.append(subprocess.Popen([*_worker_argv(argv, k), "--parent-pid", str(os.getpid())], env=env))
    try:
        optimize(study, objective, a.trials, timeout=a.timeout, progress=log, should_stop=should_stop)
    finally:
        for p in procs:
            p.wait()
    if a.worker_only:
        return 0
    summary = study_summary(study, desc)
    if summary["best_params"] is None:
        raise DataError(f"study '{name}' has no completed trial (pruned {summary['n_pruned']}, failed "
                        f"{summary['n_failed']}); see the fail reasons with more --trials or a larger --epochs")
    best = summary["best_params"]
    log(f"best trial {summary['best_trial']}: {metric} {summary['best_value']:.4g} with {best}")
    info = SearchInfo(summary, study, metric)
    lm = {"epochs": a.epochs, "device": a.device, "callback": Progress(a.kind, quiet=a.quiet)}
    setup.write_best(best, info, out / "model", seed=a.seed, lm=lm)
    for extra in _seeds(a.final_seeds):  # the chosen settings retrained with other seeds (the spread of a recipe)
        if extra != a.seed:
            setup.write_best(best, info, out / f"model-seed{extra}", seed=extra, lm=lm)
    print(f"wrote {out / 'model'}: best {metric} {summary['best_value']:.4g} "
          f"({summary['n_complete']} complete, {summary['n_pruned']} pruned, {summary['n_failed']} failed)")
    return 0

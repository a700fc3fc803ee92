"""Throughput of the inverse-model hyperparameter search on rotary_mr with 1 and 2 local workers.

Ours
    ``python -m sysid.fit tune inverse --dataset rotary_mr --pruner median --jobs 2``: two worker processes
    (the main one and one spawned ``--worker-only`` process) on the same optuna journal file, seeded TPE,
    median pruning on the per-epoch early-stopping loss, each trial scored by the force-tracking NRMSE of
    the paper's Table 1 damper driven by the predicted current on the search-validation records.
Peer (same run, same machine, same command and seed)
    The same search with ``--jobs 1``. ``ratio = trials/min (2 workers) / trials/min (1 worker)``; target
    >= 1.6 on 2 cores.

Trials per minute are counted over the search phase, from the first trial's start to the last trial's end
as stored in the study (process start-up, the retraining of the best trial and the card are excluded; the
second worker's start-up is included). The command's whole wall time is printed too. Every worker runs
with OMP/MKL/OpenBLAS/numba threads = 1.

Usage::

    python benchmarks/bench_search.py            # 50 trials, 80 epochs, stride 8 (about 10 min on 2 cores)
    python benchmarks/bench_search.py --quick    # 8 trials, 40 epochs, stride 16 (about 1 min)

The last output line is one JSON object (metric ``trials_per_minute_2_workers``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import optuna  # noqa: E402
from optuna.trial import TrialState  # noqa: E402

PEER = "sysid tune with 1 worker (optuna journal storage)"
THREADS = {k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                     "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}


def run_search(out: Path, jobs: int, trials: int, epochs: int, stride: int, seed: int) -> dict:
    """One ``tune inverse`` run; returns its timings and results."""
    cmd = [sys.executable, "-m", "sysid.fit", "tune", "inverse", "--dataset", "rotary_mr", "--trials", str(trials),
           "--epochs", str(epochs), "--stride", str(stride), "--pruner", "median", "--seed", str(seed),
           "--jobs", str(jobs), "--out", str(out), "--quiet"]
    env = dict(os.environ, **THREADS, MPLBACKEND="Agg")
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    wall = time.perf_counter() - t0
    if r.returncode:
        sys.exit(f"tune failed (rc {r.returncode}):\n{r.stderr[-3000:]}")
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / "study.journal")))
    (summary,) = optuna.get_all_study_summaries(storage, include_best_trial=False)
    ts = optuna.load_study(study_name=summary.study_name, storage=storage).get_trials(deepcopy=False)
    start = min(t.datetime_start for t in ts)
    end = max(t.datetime_complete for t in ts)
    span = (end - start).total_seconds()
    card = json.loads((out / "model" / "card.json").read_text())
    s = card["search"]
    trial_s = sorted((t.datetime_complete - t.datetime_start).total_seconds() for t in ts
                     if t.state == TrialState.COMPLETE)
    return {
        "jobs": jobs, "trials": len(ts), "workers_seen": len({t.user_attrs.get("pid") for t in ts}),
        "wall_s": wall, "search_s": span, "trials_per_min": len(ts) / (span / 60.0),
        "trials_per_min_wall": len(ts) / (wall / 60.0),
        "n_complete": s["n_complete"], "n_pruned": s["n_pruned"], "n_failed": s["n_failed"],
        "median_complete_trial_s": trial_s[len(trial_s) // 2] if trial_s else float("nan"),
        "best_value": s["best_value"], "best_params": s["best_params"],
        "test_force_nrmse": card["metrics"].get("test", {}).get("force_nrmse"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 trials, 40 epochs, stride 16")
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--stride", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="keep the study folders under this directory")
    a = ap.parse_args(argv)
    trials = a.trials or (8 if a.quick else 50)
    epochs = a.epochs or (40 if a.quick else 80)
    stride = a.stride or (16 if a.quick else 8)
    import torch

    print(f"inverse-model search on rotary_mr: {trials} trials, {epochs} epochs/trial, stride {stride}, median "
          f"pruner, seed {a.seed}; {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, optuna {optuna.__version__}, torch {torch.__version__}")
    root = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_search_"))
    res = {}
    for jobs in (1, 2):
        out = root / f"jobs{jobs}"
        if (out / "study.journal").exists():
            sys.exit(f"{out} already holds a study; choose another --keep folder")
        r = res[jobs] = run_search(out, jobs, trials, epochs, stride, a.seed)
        print(f"{jobs} worker(s): {r['trials']} trials ({r['n_complete']} complete, {r['n_pruned']} pruned, "
              f"{r['n_failed']} failed; {r['workers_seen']} processes ran trials) in {r['search_s']:.1f} s of search "
              f"= {r['trials_per_min']:.2f} trials/min (command wall {r['wall_s']:.1f} s = "
              f"{r['trials_per_min_wall']:.2f} trials/min); median complete trial "
              f"{r['median_complete_trial_s']:.1f} s; "
              f"best search-validation force NRMSE {r['best_value']:.4f}, retrained best on test "
              f"{r['test_force_nrmse']:.4f}", flush=True)
    one, two = res[1], res[2]
    ratio = two["trials_per_min"] / one["trials_per_min"]
    verdict = "met" if ratio >= 1.6 else "NOT met"
    print(f"2 workers / 1 worker: {ratio:.2f}x trials per minute (target >= 1.6x: {verdict})")
    print(json.dumps({
        "benchmark": "search", "metric": "trials_per_minute_2_workers", "value": round(two["trials_per_min"], 3),
        "unit": "trials/min", "peer": PEER, "peer_value": round(one["trials_per_min"], 3), "ratio": round(ratio, 3),
        "trials": trials, "epochs": epochs, "stride": stride,
        "wall_s_1_worker": round(one["wall_s"], 1), "wall_s_2_workers": round(two["wall_s"], 1),
        "ratio_wall": round(one["wall_s"] / two["wall_s"], 3),
        "best_force_nrmse_1_worker": one["best_value"], "best_force_nrmse_2_workers": two["best_value"],
        "pruned_1_worker": one["n_pruned"], "pruned_2_workers": two["n_pruned"], "cores": os.cpu_count(),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())

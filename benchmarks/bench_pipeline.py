"""Benchmark: the main job's wall time, stage by stage: the loop-trained recipe against the search recipe.

Runs, in one process and one after the other, ``python -m sysid.fit pipeline --force`` with the default recipe
(NN-MRC's networks loop-trained, ``--recipe loop``) and with the earlier one (offline networks chosen by optuna
searches, ``--recipe search``, the peer), each into its own temporary folder, and reads every stage's time from
its ``stage.json``. ``--quick`` runs both with ``--quick`` (a few minutes); without it, the full main jobs
(tens of minutes). ``--repeats N`` repeats the pair and reports medians. Run::

    python benchmarks/bench_pipeline.py --quick
    python benchmarks/bench_pipeline.py             # the full main jobs

The last output line is one JSON object (``ratio`` = peer time / our time: > 1 means the default recipe is
faster).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def run_job(out: Path, recipe: str, quick: bool) -> tuple[float, dict[str, float]]:
    """Run the main job into ``out``; its wall time [s] and every stage's time [s] from ``stage.json``."""
    argv = [sys.executable, "-m", "sysid.fit", "pipeline", "--force", "--recipe", recipe, "--out", str(out)]
    t = time.perf_counter()
    subprocess.run(argv + (["--quick"] if quick else []), check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    stages = {p.parent.name: json.loads(p.read_text())["seconds"] for p in sorted(out.glob("*/stage.json"))}
    return wall, stages


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="both main jobs with --quick")
    ap.add_argument("--repeats", type=int, default=1, help="repeats of the pair (medians are reported)")
    a = ap.parse_args(argv)
    walls: dict[str, list[float]] = {"loop": [], "search": []}
    stages: dict[str, dict[str, list[float]]] = {"loop": {}, "search": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.repeats):
            for recipe in ("loop", "search"):
                wall, st = run_job(Path(tmp) / f"{recipe}{k}", recipe, a.quick)
                walls[recipe].append(wall)
                for name, sec in st.items():
                    stages[recipe].setdefault(name, []).append(sec)
                print(f"{recipe} recipe{' (quick)' if a.quick else ''}, run {k + 1}: {wall:.1f} s", flush=True)
    for recipe in ("loop", "search"):
        print(f"\n{recipe} recipe, median stage times [s]:")
        for name, secs in stages[recipe].items():
            print(f"  {name:32s} {statistics.median(secs):8.1f}")
    ours, peer = statistics.median(walls["loop"]), statistics.median(walls["search"])
    print("stages: " + json.dumps({r: {n: round(statistics.median(s), 1) for n, s in st.items()}
                                   for r, st in stages.items()}))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}")
    print(json.dumps({"benchmark": "pipeline", "metric": "main job wall time" + (" (--quick)" if a.quick else ""),
                      "value": round(ours, 2), "unit": "s", "peer": "mr-sysid --recipe search (the earlier recipe)",
                      "peer_value": round(peer, 2), "ratio": round(peer / ours, 3)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

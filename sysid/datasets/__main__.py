"""``python -m sysid.datasets build|verify|list NAME``: build or check the bundled datasets.

A command (layer 6 of ARCHITECTURE.md, above the package it drives): it gives the builder the damper model the
synthetic campaign is generated from, the paper's Table 1 model.
"""

from __future__ import annotations

import argparse
import sys

from sysid._cli import run_main


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    from sysid.datasets import DATASETS
    from sysid.datasets.build import ROTARY_SEED

    ap = argparse.ArgumentParser(prog="python -m sysid.datasets", description=__doc__)
    ap.add_argument("action", choices=["build", "verify", "list"])
    ap.add_argument("name", nargs="?", choices=list(DATASETS) + ["all"], default="all")
    ap.add_argument("--seed", type=int, default=ROTARY_SEED, help="seed of the synthetic campaign")
    ap.add_argument("--root", default=None, help="output folder (default: datasets/NAME in the repository)")
    a = ap.parse_args(argv)
    names = DATASETS if a.name == "all" else (a.name,)
    return run_main(lambda: _run(a, names))


def _run(a: argparse.Namespace, names) -> int:
    from pathlib import Path

    from sysid.datasets import repo_root
    from sysid.datasets.build import build, verify
    from sysid.models.bouc_wen import ClassicBoucWen

    for n in names:
        root = (repo_root() / "datasets" / n) if a.root is None else Path(a.root) / n
        if a.action == "build":
            man = build(n, root, seed=a.seed, model=ClassicBoucWen.table1())
            print(f"{n}: wrote {len(man['records'])} records to {root}")
        elif a.action == "verify":
            bad = verify(root)
            print(f"{n}: {'OK' if not bad else 'FAILED'}" + "".join(f"\n  {b}" for b in bad))
            if bad:
                return 1
        else:
            from sysid._io import read_json

            for e in read_json(root / "manifest.json")["records"]:
                print(f"{n}\t{e['split']}\t{e['name']}\t{e['n']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

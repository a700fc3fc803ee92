"""Bundled datasets: the real UTFSM MTS damper campaign and the synthetic ``rotary_mr`` campaign.

Each dataset lives in ``datasets/<name>/`` at the repository root with a ``manifest.json`` (records, test
conditions, split, checksums, true parameters for synthetic data) and a ``DATASHEET.md``. Build or verify
them with ``python -m sysid.datasets build|verify NAME``.
"""

from __future__ import annotations

import os
from pathlib import Path

from sysid._errors import DataError
from sysid._io import read_json
from sysid.data import DamperRecord, load_record

__all__ = ["DATASETS", "dataset_dir", "load_dataset", "manifest", "repo_root"]

DATASETS = ("rotary_mr", "utfsm_mts")


def repo_root() -> Path:
    """The repository root (``SYSID_ROOT`` overrides; default: two levels above this package)."""
    env = os.environ.get("SYSID_ROOT")
    return Path(env) if env else Path(__file__).resolve().parents[2]


def dataset_dir(name: str) -> Path:
    """Folder of a bundled dataset."""
    if name not in DATASETS:
        raise DataError(f"unknown dataset '{name}'; bundled datasets are {', '.join(DATASETS)}")
    d = repo_root() / "datasets" / name
    if not (d / "manifest.json").exists():
        raise DataError(f"{d}: dataset '{name}' is not built; run `python -m sysid.datasets build {name}`")
    return d


def manifest(name: str) -> dict:
    """The dataset's manifest (records, conditions, checksums, true parameters)."""
    return read_json(dataset_dir(name) / "manifest.json")


def load_dataset(name: str, split: str | None = None) -> dict[str, list[DamperRecord]]:
    """Load a bundled dataset as records grouped by split.

    Parameters
    ----------
    name : {'rotary_mr', 'utfsm_mts'}
    split : str, optional
        Return only this split (``'train'`` or ``'validation'``) as ``{split: records}``.
    """
    d = dataset_dir(name)
    man = read_json(d / "manifest.json")
    out: dict[str, list[DamperRecord]] = {}
    for entry in man["records"]:
        if split is not None and entry["split"] != split:
            continue
        rec = load_record(d / entry["file"], name=entry["name"], meta={k: v for k, v in entry.items() if k != "file"})
        out.setdefault(entry["split"], []).append(rec)
    if split is not None and split not in out:
        have = sorted({e["split"] for e in man["records"]})
        raise DataError(f"dataset '{name}' has no split '{split}'; it has {have}")
    return out

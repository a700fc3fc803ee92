"""Identify a Bouc-Wen damper from records and write its model card: the library recipe behind
``python -m sysid.fit bouc-wen``.

:func:`identify` fits, evaluates on independent records, and writes ``parameters.json``, ``card.json``,
``model_card.md`` and the figures into one folder through :func:`sysid._io.atomic_dir`: the folder is replaced
only when the whole card exists, so a failed or interrupted fit leaves what was there before. A fit whose
simulated force or reported metrics are not finite is an error (:class:`~sysid.FitError`), never a card.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError, FitError
from sysid._io import atomic_dir
from sysid.data import DamperRecord
from sysid.identification.estimator import BoucWenFitter
from sysid.identification.references import References

__all__ = ["Identified", "exclude_records", "identify"]


@dataclass
class Identified:
    """What :func:`identify` wrote: the fitted estimator, the card (as in ``card.json``), the warnings."""

    fitter: BoucWenFitter
    card: dict[str, Any]
    warnings: list[str]
    out: Path


def exclude_records(records: Sequence[DamperRecord], patterns: Sequence[str]) -> tuple[list[DamperRecord],
                                                                                        dict[str, str]]:
    """Split off the records whose name matches a glob pattern; returns ``(kept, {name: why})``."""
    keep, out = [], {}
    for r in records:
        hit = next((p for p in patterns if fnmatch(r.name, p)), None)
        if hit:
            out[r.name] = f"excluded by --exclude {hit}"
        else:
            keep.append(r)
    if patterns and not keep:
        raise DataError(f"--exclude {','.join(patterns)} leaves no training records; loosen the pattern")
    return keep, out


def _check_force(fitter: BoucWenFitter, used: Sequence[DamperRecord]) -> None:
    """A fit that simulates to non-finite forces is not a model."""
    for r in used:
        f = fitter.predict(r)
        bad = ~np.isfinite(f)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise FitError(f"the identified model's force is not finite on training record '{r.name}' from sample "
                           f"{k} (t = {r.t[k]:.4g} s, {int(bad.sum())} samples): the fit is unusable; try "
                           "--input-noise none, another --seed, or hold the parameter at its bound with --fix")


def _check_metrics(card: dict[str, Any]) -> None:
    """A card whose reported metrics are not finite is not written."""
    for split in ("train", "validation"):
        m = card.get("metrics", {}).get(split) or {}
        v = m.get("nrmse")
        if m.get("records") and (v is None or not math.isfinite(v)):
            raise FitError(f"the {split} NRMSE of the identified model is not finite ({v}): the fit is unusable; "
                           "try --input-noise none, another --seed, or hold parameters with --fix")


def identify(train: Sequence[DamperRecord], validation: Sequence[DamperRecord] = (), *,
             fitter: BoucWenFitter, out: str | Path, exclude: Sequence[str] = (),
             references: References | None = None, dataset: str | None = None,
             provenance: dict[str, Any] | None = None, notes: Sequence[str] = ()) -> Identified:
    """Fit ``fitter`` to ``train``, evaluate it on ``validation`` and write its model card into ``out``.

    Parameters
    ----------
    train : sequence of DamperRecord
        Training records (SI units).
    validation : sequence of DamperRecord
        Independent records, never fitted (free-run metrics and figures).
    fitter : BoucWenFitter
        The (unfitted) estimator with its options.
    out : path
        The model folder; replaced atomically when the card is complete.
    exclude : sequence of str
        Glob patterns of training record names to leave out (listed in the card).
    references : References, optional
        Models shown beside the fit (a published fit, the true model of synthetic data).
    dataset : str, optional
        Name of a bundled campaign (card title).
    provenance : dict, optional
        The card's reproduction block (:func:`sysid.report.provenance`); built from the seed and records if None.
    notes : sequence of str
        Caveats to add to the card.

    Returns
    -------
    Identified

    Raises
    ------
    FitError
        A fit that does not converge (with ``require_convergence``), or whose force or metrics are not finite;
        ``out`` is left as it was.
    DataError
        Records that cannot be fitted.
    """
    from sysid.identification.card import build_card
    from sysid.report import provenance as make_provenance
    from sysid.report import write_card

    kept, user_excluded = exclude_records(train, list(exclude))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fitter.fit(kept)
    fitter.excluded_.update(user_excluded)
    said = [f"{w.category.__name__}: {w.message}" for w in caught]
    refs = references or References()
    prov = provenance or make_provenance(fitter.seed, list(train) + list(validation))
    _check_force(fitter, [r for r in kept if r.name not in fitter.excluded_])
    with atomic_dir(out) as tmp:
        card, title, sections = build_card(tmp, fitter, train, validation, references=refs.models,
                                           reference_notes=refs.notes, truth=refs.truth, dataset=dataset,
                                           provenance=prov, extra_caveats=notes)
        _check_metrics(card)
        fitter.save(tmp)
        write_card(tmp, card, title, sections)
    return Identified(fitter, card, said, Path(out))

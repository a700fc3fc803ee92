"""Train / validation / test splits of damper records: whole records or contiguous time blocks.

Samples are never shuffled: neighbouring samples of a time series are strongly correlated, and a shuffled
split leaks the training data into the validation score.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysid._errors import DataError
from sysid.data.record import MIN_SAMPLES, DamperRecord


def split_records(
    records: Sequence[DamperRecord],
    fractions: Sequence[float] = (0.7, 0.15, 0.15),
    *,
    by: str = "record",
    seed: int | None = None,
) -> tuple[list[DamperRecord], ...]:
    """Split records into consecutive groups (e.g. train, validation, test).

    Parameters
    ----------
    records : sequence of DamperRecord
    fractions : sequence of float
        Shares of each group; normalised to sum to 1.
    by : {'record', 'block'}
        ``record``: assign whole records to groups (in order, or in a seeded random order of records when
        ``seed`` is given). ``block``: cut every record into contiguous time blocks of the given shares, so
        each group sees every test condition.
    seed : int, optional
        Shuffle the order of whole records (never samples) before assigning them (``by='record'`` only).

    Returns
    -------
    tuple of lists, one per fraction.
    """
    fr = np.asarray(fractions, dtype=float)
    if fr.ndim != 1 or fr.size < 2 or (fr < 0).any() or fr.sum() <= 0:
        raise ValueError(f"fractions must be >= 0 with a positive sum, got {list(fractions)}")
    fr = fr / fr.sum()
    if by == "record":
        idx = np.arange(len(records))
        if seed is not None:
            idx = np.random.default_rng(seed).permutation(idx)
        if len(records) < int((fr > 0).sum()):
            raise DataError(
                f"{len(records)} records cannot fill {int((fr > 0).sum())} groups by whole records; "
                "add records or split by='block'"
            )
        bounds = np.round(np.cumsum(fr) * len(records)).astype(int)
        groups, start = [], 0
        for b in bounds:
            groups.append([records[j] for j in idx[start:b]])
            start = b
        return tuple(groups)
    if by == "block":
        groups = [[] for _ in fr]
        for r in records:
            bounds = np.round(np.concatenate([[0], np.cumsum(fr)]) * r.n).astype(int)
            for g, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
                if b - a == 0:
                    continue
                if b - a < MIN_SAMPLES:
                    raise DataError(
                        f"record '{r.name}' is too short ({r.n} samples) to cut into blocks of {list(fractions)}"
                    )
                groups[g].append(r.slice(a, b, name=f"{r.name}#{g}"))
        return tuple(groups)
    raise ValueError(f"by must be 'record' or 'block', got '{by}'")

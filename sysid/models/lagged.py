"""NARX regressors: the lag specification and the regressor matrix of records.

A NARX model predicts ``y(t) = f(phi(t))`` from the regressor vector::

    phi(t) = [ g_c(s_c(t - k * d)) for each channel c, for each lag k in lags[c] ]

where ``s_c`` is an input or the output signal, ``g_c`` an optional transform (``"abs"``,
``"sgn"``), ``d = lag_step`` the lag spacing in samples. A channel is a signal name (its
transform then comes from ``transforms[name]``) or a derived name ``"abs(name)"`` /
``"sgn(name)"``, so that e.g. ``xdot`` and ``|xdot|`` can both be regressors.

:func:`regressor_specs` validates a specification and lists its columns; :func:`lagged_matrix` builds the
regressor matrix of one record (regressors never straddle record boundaries). The estimator that fits ``f``
by Levenberg-Marquardt (series-parallel, then optionally output-error) and predicts one step ahead or in
free run is :class:`sysid.train.NARXRegressor`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid._errors import DataError

__all__ = [
    "TRANSFORMS",
    "RegressorSpec",
    "lagged_matrix",
    "regressor_specs",
]

#: Transforms a regressor channel may apply to its signal.
TRANSFORMS = ("abs", "sgn")
_DERIVED = re.compile(r"^(abs|sgn)\((.+)\)$")

Record = Mapping[str, Any]


# --------------------------------------------------------------------------------------------
# Regressor specification
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RegressorSpec:
    """One regressor column: ``transform(signal[t - shift])``.

    Attributes
    ----------
    channel : str
        Key in ``lags`` (a signal name or ``"abs(name)"`` / ``"sgn(name)"``).
    signal : str
        Column of the record the value is read from.
    transform : str or None
        ``"abs"``, ``"sgn"`` or None.
    lag : int
        Lag in lag units.
    shift : int
        Lag in samples (``lag * lag_step``).
    """

    channel: str
    signal: str
    transform: str | None
    lag: int
    shift: int

    @property
    def name(self) -> str:
        """Column name such as ``"abs(xdot)[t-2]"`` (``[t]`` for lag 0)."""
        return f"{self.channel}[t]" if self.shift == 0 else f"{self.channel}[t-{self.shift}]"


def _apply_transform(v: np.ndarray, tf: str | None) -> np.ndarray:
    if tf == "abs":
        return np.abs(v)
    if tf == "sgn":
        return np.sign(v)
    return v


def regressor_specs(
    lags: Mapping[str, Sequence[int]],
    transforms: Mapping[str, str | None] | None = None,
    lag_step: int = 1,
    *,
    output: str | None = None,
    order: Sequence[str] | None = None,
) -> list[RegressorSpec]:
    """Validate a lag specification and list its regressor columns in a fixed order.

    Parameters
    ----------
    lags : mapping of str to sequence of int
        Channel -> lags (non-negative integers, in lag units). Channels are signal names or
        ``"abs(name)"`` / ``"sgn(name)"``.
    transforms : mapping of str to {"abs", "sgn", None}, optional
        Transform of a plain-named channel.
    lag_step : int, default 1
        Spacing ``d`` of the lags in samples: lag ``k`` reads sample ``t - k * d``.
    output : str, optional
        The output signal: channels reading it must have lags >= 1 (lag 0 would be the target).
    order : sequence of str, optional
        Signal names giving the column order (channels of the first signal first); default:
        the order of ``lags``. Within a signal channels keep their ``lags`` order; lags ascend.

    Returns
    -------
    list of RegressorSpec

    Raises
    ------
    DataError
        On a malformed specification; the message names the channel and the fix.
    """
    if not isinstance(lags, Mapping) or len(lags) == 0:
        raise DataError(
            f"lags must be a non-empty dict name -> list of int lags, got {lags!r}; "
            "e.g. lags={'u': [0, 1, 2], 'y': [1, 2]}"
        )
    if isinstance(lag_step, bool) or not isinstance(lag_step, int | np.integer) or lag_step < 1:
        raise DataError(f"lag_step must be an integer >= 1 (samples between lags), got {lag_step!r}")
    transforms = dict(transforms or {})
    for name, tf in transforms.items():
        if tf not in (*TRANSFORMS, None):
            raise DataError(f"transforms[{name!r}] = {tf!r} is not supported; use 'abs', 'sgn' or None")
        if name not in lags:
            raise DataError(
                f"transforms names {name!r}, which has no entry in lags; add lags[{name!r}] or drop the transform"
            )
    chans: list[tuple[str, str, str | None, list[int]]] = []
    for ch, ls in lags.items():
        if not isinstance(ch, str) or not ch:
            raise DataError(f"lags keys must be non-empty signal names, got {ch!r}")
        m = _DERIVED.match(ch)
        if m:
            if transforms.get(ch) is not None:
                raise DataError(f"channel {ch!r} already has a transform in its name; remove transforms[{ch!r}]")
            tf, sig = m.group(1), m.group(2)
        else:
            tf, sig = transforms.get(ch), ch
        if isinstance(ls, int | np.integer) and not isinstance(ls, bool):
            ls = [ls]
        if isinstance(ls, str) or not isinstance(ls, Sequence | np.ndarray):
            raise DataError(f"lags[{ch!r}] must be a list of integers, got {ls!r}; e.g. lags[{ch!r}] = [1, 2]")
        ks: list[int] = []
        for k in ls:
            if isinstance(k, bool) or not isinstance(k, int | np.integer):
                raise DataError(f"lags[{ch!r}] contains {k!r}; lags must be integers (e.g. [0, 1, 2])")
            if k < 0:
                raise DataError(f"lags[{ch!r}] contains {k}; lags must be >= 0 (k means sample t - k*lag_step)")
            ks.append(int(k))
        if not ks:
            raise DataError(f"lags[{ch!r}] is empty; give at least one lag or remove the entry")
        if len(set(ks)) != len(ks):
            raise DataError(f"lags[{ch!r}] = {list(ls)} has duplicate lags; list each lag once")
        if output is not None and sig == output and min(ks) < 1:
            raise DataError(
                f"lags[{ch!r}] contains lag 0 of the output {output!r}; output feedback lags must be >= 1 "
                f"(lag 0 is the value being predicted)"
            )
        chans.append((ch, sig, tf, sorted(ks)))
    if order is not None:
        rank = {s: i for i, s in enumerate(order)}
        chans.sort(key=lambda c: rank.get(c[1], len(rank)))  # stable: keeps lags order within a signal
    return [
        RegressorSpec(channel=ch, signal=sig, transform=tf, lag=k, shift=k * int(lag_step))
        for ch, sig, tf, ks in chans
        for k in ks
    ]


# --------------------------------------------------------------------------------------------
# Records and the regressor matrix
# --------------------------------------------------------------------------------------------
def _is_record(obj: Any) -> bool:
    return isinstance(obj, Mapping) or hasattr(obj, "columns")


def _as_records(records: Any, what: str = "records") -> tuple[list[Any], bool]:
    """Return (list of records, given_as_single_record)."""
    if _is_record(records):
        return [records], True
    if isinstance(records, list | tuple):
        if not records:
            raise DataError(f"{what} is empty; pass a list of records (dicts or DataFrames of 1-D arrays)")
        for i, r in enumerate(records):
            if not _is_record(r):
                raise DataError(
                    f"{what}[{i}] is a {type(r).__name__}; each record must be a dict or DataFrame "
                    "mapping column names to 1-D arrays"
                )
        return list(records), False
    raise DataError(
        f"{what} must be a record (dict / DataFrame of 1-D arrays) or a list of records, got {type(records).__name__}"
    )


def _columns(rec: Any) -> list[str]:
    return [str(c) for c in (rec.columns if hasattr(rec, "columns") else rec.keys())]


def _get_signal(rec: Any, name: str, idx: int, *, allow_nan_after: int | None = None) -> np.ndarray:
    cols = _columns(rec)
    if name not in cols:
        raise DataError(
            f"record {idx} has no column {name!r} (columns: {cols}); add it, or remove {name!r} from the inputs/lags"
        )
    v = rec[name]
    v = v.to_numpy(dtype=np.float64) if hasattr(v, "to_numpy") else np.asarray(v, dtype=np.float64)
    if v.ndim != 1:
        raise DataError(f"record {idx}, column {name!r} must be 1-D, got shape {v.shape}")
    check = v if allow_nan_after is None else v[:allow_nan_after]
    bad = ~np.isfinite(check)
    if bad.any():
        raise DataError(
            f"record {idx}, column {name!r} has NaN/inf at sample {int(np.argmax(bad))}; "
            "interpolate or split the record there"
        )
    return v


def _record_signals(
    rec: Any, signals: Sequence[str], idx: int, nan_ok: Mapping[str, int] | None = None
) -> tuple[dict[str, np.ndarray], int]:
    out: dict[str, np.ndarray] = {}
    T = None
    for s in signals:
        v = _get_signal(rec, s, idx, allow_nan_after=(nan_ok or {}).get(s))
        if T is None:
            T = v.size
        elif v.size != T:
            raise DataError(
                f"record {idx}: column {s!r} has {v.size} samples but {signals[0]!r} has {T}; "
                "all columns of a record must have the same length"
            )
        out[s] = v
    return out, int(T or 0)


def _build_phi(sig: Mapping[str, np.ndarray], specs: Sequence[RegressorSpec], T: int, m: int) -> np.ndarray:
    n = max(T - m, 0)
    Phi = np.empty((n, len(specs)))
    for j, sp in enumerate(specs):
        Phi[:, j] = _apply_transform(sig[sp.signal][m - sp.shift : T - sp.shift], sp.transform)
    return Phi


def lagged_matrix(
    record: Record,
    lags: Mapping[str, Sequence[int]],
    *,
    output: str | None = None,
    transforms: Mapping[str, str | None] | None = None,
    lag_step: int = 1,
    order: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Regressor matrix of one record.

    Parameters
    ----------
    record : dict or pandas.DataFrame
        Column name -> 1-D array (all the same length ``T``).
    lags, transforms, lag_step, order
        As in :func:`regressor_specs`.
    output : str, optional
        Output signal: returned as the target, and its channels must have lags >= 1.

    Returns
    -------
    Phi : numpy.ndarray, shape (T - max_shift, n_regressors)
        Row ``i`` is ``phi(t)`` for ``t = max_shift + i``; columns in :func:`regressor_specs`
        order.
    target : numpy.ndarray or None, shape (T - max_shift,)
        ``output[t]`` (None without ``output``).
    t : numpy.ndarray of int, shape (T - max_shift,)
        Sample index of each row.
    """
    specs = regressor_specs(lags, transforms, lag_step, output=output, order=order)
    m = max(sp.shift for sp in specs)
    signals = list(dict.fromkeys([*(sp.signal for sp in specs), *([output] if output else [])]))
    sig, T = _record_signals(record, signals, 0)
    Phi = _build_phi(sig, specs, T, m)
    target = sig[output][m:T].copy() if output else None
    return Phi, target, np.arange(m, max(T, m), dtype=np.int64)

"""Loaders for damper test records: CSV, whitespace text, Parquet and MATLAB .mat.

Column mapping and unit conversion are explicit: ``columns={'x': 'disp', 'f': 'force'}`` maps record
fields to file columns, ``units={'x': 'mm', 'f': 'kN'}`` gives the file's units (default SI: s, m, m/s, N, A).
For a .mat file holding one matrix, name columns as ``'data:0'`` (variable ``data``, column 0); headerless
text files name columns by position, ``'0'``, ``'1'``, ...
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sysid._errors import DataError
from sysid._io import atomic_path, file_sha256
from sysid.data.record import DamperRecord, derive_velocity, validate_arrays
from sysid.data.units import FIELD_KIND, SI, factor

FIELDS = ("t", "x", "v", "f", "i")
META_KEY = b"sysid"
SUFFIXES = {".csv": "csv", ".txt": "txt", ".dat": "txt", ".parquet": "parquet", ".pq": "parquet", ".mat": "mat"}


def _fmt(path: Path, fmt: str | None) -> str:
    if fmt:
        return fmt
    try:
        return SUFFIXES[path.suffix.lower()]
    except KeyError:
        raise DataError(
            f"{path}: unknown file type '{path.suffix}'; use .csv, .txt, .parquet or .mat (or pass fmt=)"
        ) from None


def read_table(path: str | os.PathLike, fmt: str | None = None) -> tuple[pd.DataFrame, dict[str, Any], int]:
    """Read a file into a DataFrame of float columns, plus embedded metadata and the header row count.

    Returns
    -------
    frame : DataFrame
    meta : dict
        Metadata stored in a Parquet file by :func:`save_record` (empty otherwise).
    row_offset : int
        Number to add to a 0-based sample index to get the file's line number (CSV: 2, text: 1).
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file; check the path")
    kind = _fmt(path, fmt)
    meta: dict[str, Any] = {}
    try:
        if kind == "csv":
            df = pd.read_csv(path, comment="#")
            off = 2
        elif kind == "txt":
            df = pd.read_csv(path, sep=r"\s+", header=None, comment="#")
            df.columns = [str(c) for c in df.columns]
            off = 1
        elif kind == "parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            md = table.schema.metadata or {}
            if META_KEY in md:
                meta = json.loads(md[META_KEY].decode())
            df = table.to_pandas()
            off = 0
        elif kind == "mat":
            from scipy.io import loadmat

            mat = loadmat(path)
            cols: dict[str, np.ndarray] = {}
            for k, v in mat.items():
                if k.startswith("__") or not isinstance(v, np.ndarray) or v.dtype.kind not in "fiu":
                    continue
                v = np.asarray(v, dtype=float)
                if v.ndim == 2 and 1 in v.shape:
                    cols[k] = v.ravel()
                elif v.ndim == 2:
                    for j in range(v.shape[1]):
                        cols[f"{k}:{j}"] = v[:, j]
            lens = {c.size for c in cols.values()}
            if len(lens) > 1:
                # keep the columns; length mismatch is reported when fields are picked
                df = pd.DataFrame({k: pd.Series(v) for k, v in cols.items()})
                meta["_lengths"] = {k: int(v.size) for k, v in cols.items()}
            else:
                df = pd.DataFrame(cols)
            off = 0
        else:
            raise DataError(f"{path}: unknown format '{kind}'")
    except DataError:
        raise
    except Exception as exc:  # parse errors of the underlying readers
        raise DataError(f"{path}: cannot read as {kind}: {exc}") from None
    return df, meta, off


def load_record(
    path: str | os.PathLike,
    *,
    columns: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    fmt: str | None = None,
    velocity: str = "auto",
    current: float | None = None,
    dt: float | None = None,
    name: str | None = None,
    meta: Mapping[str, Any] | None = None,
    command: str = "current",
) -> DamperRecord:
    """Load one damper test record and convert it to SI.

    Parameters
    ----------
    path : path-like
        CSV (header row), whitespace text (no header), Parquet or .mat file.
    columns : mapping, optional
        Record field -> file column, for fields named otherwise in the file (default: the field names
        ``t, x, v, f, i``).
    units : mapping, optional
        Record field -> unit of that column in the file (default SI). See :mod:`sysid.data.units`.
    velocity : {'auto', 'measured', 'central', 'savgol'}
        ``auto`` uses a velocity column when present and derives it from displacement otherwise.
    current : float, optional
        Constant commanded current [A] when the file has no current column.
    dt : float, optional
        Sample interval [s] when the file has no time column.
    name : str, optional
        Record name (default: file stem).
    meta : mapping, optional
        Extra metadata merged into ``record.meta``.

    Raises
    ------
    DataError
        For every problem with the file, naming file, column, row and the fix.
    """
    path = Path(path)
    df, fmeta, off = read_table(path, fmt)
    columns = dict(columns or {})
    units = dict(units or {})
    for k in list(columns) + list(units):
        if k not in FIELDS:
            raise DataError(f"{path}: unknown record field '{k}' in the column/unit mapping; fields are {FIELDS}")
    src_units = dict(fmeta.get("units", {}))
    src_units.update(units)
    data: dict[str, np.ndarray] = {}
    picked: dict[str, str] = {}
    lengths = fmeta.get("_lengths", {})
    for fld in FIELDS:
        col = columns.get(fld, fld)
        if col in df.columns:
            a = df[col].to_numpy(dtype=float)
            if col in lengths:
                a = a[: lengths[col]]
            data[fld] = a
            picked[fld] = col
        elif fld in columns:
            raise DataError(
                f"{path}: column '{col}' (mapped to '{fld}') not found; the file has columns "
                f"{', '.join(map(str, df.columns[:12]))}"
            )
    if "t" not in data:
        if dt is None:
            raise DataError(
                f"{path}: missing column 't' (time); map it with columns={{'t': NAME}} / --columns t=NAME "
                "or give the sample interval dt"
            )
        n = len(next(iter(data.values()))) if data else 0
        data["t"] = np.arange(n) * dt
        src_units.setdefault("t", "s")
    for fld in ("x", "f"):
        if fld not in data:
            raise DataError(
                f"{path}: missing column '{fld}' ({FIELD_KIND[fld]}); map it with --columns {fld}=NAME "
                f"(the file has columns {', '.join(map(str, df.columns[:12]))})"
            )
    if "i" not in data:
        if current is None:
            raise DataError(
                f"{path}: missing column 'i' (commanded current); map it with --columns i=NAME or give a "
                "constant current"
            )
        data["i"] = np.full(len(data["x"]), float(current))
        src_units.setdefault("i", "A")
    # unit conversion
    for fld in list(data):
        u = src_units.get(fld, SI[FIELD_KIND[fld]] if fld != "i" or command == "current" else "V")
        kind = "voltage" if (fld == "i" and command == "voltage") else None
        data[fld] = data[fld] * factor(fld, u, source=str(path), kind=kind)
        src_units[fld] = u
    # length / finiteness / time checks before deriving velocity
    validate_arrays(data, source=str(path), command=command, row_offset=off)
    if velocity == "auto":
        velocity = "measured" if "v" in data else "central"
    if velocity == "measured":
        if "v" not in data:
            raise DataError(f"{path}: velocity='measured' but no velocity column; map one with --columns v=NAME")
        vel_note = f"measured (column '{picked['v']}')"
    else:
        data["v"] = derive_velocity(data["t"], data["x"], method=velocity)
        vel_note = f"derived from displacement ({velocity})"
    m = dict(fmeta)
    m.pop("_lengths", None)
    m.update(meta or {})
    m.setdefault("source", str(path))
    m["file_sha256"] = file_sha256(path)
    m["file_units"] = src_units
    m["columns"] = picked
    m["velocity"] = m.get("velocity", vel_note) if velocity == "measured" and "velocity" in fmeta else vel_note
    m["command"] = command
    return DamperRecord(
        t=data["t"], x=data["x"], v=data["v"], f=data["f"], i=data["i"], name=name or path.stem, meta=m
    )


def load_records(paths: Iterable[str | os.PathLike], **kw: Any) -> list[DamperRecord]:
    """Load several records; directories are expanded to the data files they contain (sorted)."""
    out: list[DamperRecord] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files = sorted(q for q in p.iterdir() if q.suffix.lower() in SUFFIXES and not q.name.startswith("."))
            if not files:
                raise DataError(f"{p}: directory holds no .csv/.txt/.parquet/.mat files")
            out.extend(load_record(q, **kw) for q in files)
        else:
            out.append(load_record(p, **kw))
    return out


def save_record(record: DamperRecord, path: str | os.PathLike, *, float32: bool = False) -> None:
    """Write a record atomically as Parquet (SI columns t, x, v, f, i; metadata embedded) or CSV."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    dtype = np.float32 if float32 else np.float64
    cols = {k: getattr(record, k).astype(dtype) for k in FIELDS}
    meta = {k: v for k, v in record.meta.items() if k not in ("file_sha256", "source", "columns", "file_units")}
    meta["name"] = record.name
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".csv":
            pd.DataFrame(cols).to_csv(tmp, index=False, float_format="%.9g")
        else:
            table = pa.table(cols)
            table = table.replace_schema_metadata({META_KEY: json.dumps(meta, default=float).encode()})
            pq.write_table(table, tmp, compression="zstd")

"""Loaders for damper test records: CSV, whitespace text, Parquet and MATLAB .mat.

Column mapping and unit conversion are explicit: ``columns={'x': 'disp', 'f': 'force'}`` maps record
fields to file columns, ``units={'x': 'mm', 'f': 'kN'}`` gives the file's units (default SI: s, m, m/s, N, A;
``units={'i': 'V'}`` for a voltage-driven damper). The loader also sets the time base (the file's stamps or
``sample_rate=``), clips what ``clip=`` asks for and masks saturated sensor channels (``on_saturation=``).
For a .mat file holding one matrix, name columns as ``'data:0'`` (variable ``data``, column 0); headerless
text files name columns by position, ``'0'``, ``'1'``, ...
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sysid._errors import DataError
from sysid._io import atomic_path, file_sha256
from sysid.data.clip import apply_clip, check_clip
from sysid.data.record import DamperRecord, check_lengths, derive_velocity, validate_arrays
from sysid.data.resolution import print_quantum
from sysid.data.saturation import FIELDS as SAT_FIELDS
from sysid.data.saturation import SaturationWarning, describe, find_flat_tops, guard_samples, saturation_mask
from sysid.data.timebase import time_base
from sysid.data.units import COMMAND_KINDS, FIELD_KIND, SI, UNITS, command_kind_of, factor

FIELDS = ("t", "x", "v", "f", "i")
META_KEY = b"sysid"
#: what :func:`load_record` may do with a saturated channel
ON_SATURATION = ("exclude", "error", "ignore")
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


def _sniff_csv(path: Path) -> tuple[str, str, int]:
    """Delimiter, decimal mark and leading comment/blank lines of a CSV file, from its first lines.

    Test-rig exports in many locales write ``;`` (or tab) between fields and a decimal comma (``0,0125``);
    a header line with ``;`` or a tab picks that delimiter, and then a digit-comma-digit in the first data line
    picks the decimal comma. Lines before the header that start with ``#`` or are blank are counted, so that
    messages name the file's own line numbers.
    """
    import re

    lead, header, first = 0, None, None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            stripped = line.strip()
            if header is None:
                if not stripped or stripped.startswith("#"):
                    lead += 1
                    continue
                header = line
                continue
            if stripped and not stripped.startswith("#"):
                first = line
                break
    if header is None:
        return ",", ".", lead
    sep = ";" if ";" in header else ("\t" if "\t" in header else ",")
    decimal = "," if sep != "," and first is not None and re.search(r"\d,\d", first) else "."
    return sep, decimal, lead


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
            sep, decimal, lead = _sniff_csv(path)
            df = pd.read_csv(path, comment="#", sep=sep, decimal=decimal)
            off = 2 + lead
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


def _clip_to_si(path: Path, data: dict[str, np.ndarray], src_units: dict[str, str], clip: Mapping[str, Any],
                kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Clip the fields in the file's units, note their printed resolution, convert them to SI (in place);
    returns the clip counts and the resolutions [SI]."""
    clipped: dict[str, Any] = {}
    quantum: dict[str, np.ndarray] = {}
    for fld in ("x", "v", "f", "i"):
        if fld not in data:
            continue
        u = src_units.get(fld, SI[kind] if fld == "i" else SI[FIELD_KIND[fld]])
        fac = factor(fld, u, source=str(path), kind=kind if fld == "i" else None)
        if fld in clip:
            data[fld], clipped[fld] = apply_clip(data[fld], clip[fld], u)
        if fld in SAT_FIELDS:
            quantum[fld] = print_quantum(data[fld]) * fac
        data[fld] = data[fld] * fac
        src_units[fld] = u
    return clipped, quantum


def _saturation(path: Path, data: dict[str, np.ndarray], quantum: dict[str, np.ndarray], n: int,
                on_saturation: str, off: int, m: dict[str, Any]) -> tuple[list, np.ndarray | None]:
    """Flat tops of force or displacement (a sensor at its range): refused, masked with a guard band (warned,
    recorded in ``m``) or kept, by ``on_saturation``; returns the flat tops and the valid-sample mask."""
    rdt = float((data["t"][-1] - data["t"][0]) / (n - 1))
    tops = [ft for fld in SAT_FIELDS for ft in find_flat_tops(data[fld], rdt, field=fld, quantum=quantum[fld])]
    valid = None
    if tops:
        what = describe(tops, {"x": "m", "f": "N"}, row_offset=off)
        if on_saturation == "error":
            raise DataError(
                f"{path}: saturated sensor: {what}; re-run the test within the sensor's range, or leave those "
                "samples out of fitting and metrics with on_saturation='exclude' / --on-saturation exclude"
            )
        if on_saturation == "exclude":
            g = guard_samples(1.0 / rdt)
            valid = saturation_mask(n, tops, 1.0 / rdt, g)
            m["masked"] = {"samples": int(n - valid.sum()), "guard": g, "reason": "saturation"}
            warnings.warn(
                f"{path}: saturated sensor: {what}; {int(n - valid.sum())} samples (with a guard band of {g} "
                "samples on each side) are left out of fitting and metrics (keep them with on_saturation='ignore' "
                "/ --on-saturation ignore, refuse the file with 'error')", SaturationWarning, stacklevel=2,
            )
    return tops, valid


def _pick_columns(path: Path, df: pd.DataFrame, columns: dict[str, str | None],
                  lengths: dict[str, int]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The record fields read from the file's columns (mapped, or by their own names) and the columns used."""
    data: dict[str, np.ndarray] = {}
    picked: dict[str, str] = {}
    for fld in FIELDS:
        col = columns.get(fld, fld)
        if not col:
            continue  # ignored on request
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
    for fld in ("x", "f"):
        if fld not in data:
            raise DataError(
                f"{path}: missing column '{fld}' ({FIELD_KIND[fld]}); map it with --columns {fld}=NAME "
                f"(the file has columns {', '.join(map(str, df.columns[:12]))})"
            )
    return data, picked


def load_record(
    path: str | os.PathLike,
    *,
    columns: Mapping[str, str | None] | None = None,
    units: Mapping[str, str] | None = None,
    fmt: str | None = None,
    velocity: str = "auto",
    current: float | None = None,
    dt: float | None = None,
    name: str | None = None,
    meta: Mapping[str, Any] | None = None,
    command: str | None = None,
    sample_rate: float | None = None,
    clip: Mapping[str, tuple[float | None, float | None]] | None = None,
    on_saturation: str = "exclude",
) -> DamperRecord:
    """Load one damper test record and convert it to SI.

    Parameters
    ----------
    path : path-like
        CSV (header row), whitespace text (no header), Parquet or .mat file.
    columns : mapping, optional
        Record field -> file column, for fields named otherwise in the file (default: the field names
        ``t, x, v, f, i``). An empty name (``{'t': ''}``, CLI ``--columns t=``) ignores a file's time, velocity
        or command column.
    units : mapping, optional
        Record field -> unit of that column in the file (default SI). See :mod:`sysid.data.units`; the unit of
        ``i`` says whether the command is a current (A, mA) or a voltage (V, mV).
    velocity : {'auto', 'measured', 'central', 'savgol'}
        ``auto`` uses a velocity column when present and derives it from displacement otherwise.
    current : float, optional
        Constant command when the file has no ``i`` column, in the unit of ``units['i']`` (default A, or V
        for a voltage command).
    dt : float, optional
        Sample interval [s] when the file has no time column (``sample_rate = 1 / dt``).
    name : str, optional
        Record name (default: file stem).
    meta : mapping, optional
        Extra metadata merged into ``record.meta``.
    command : {'current', 'voltage'}, optional
        Kind of the command channel; default: from the unit of ``i``, else the file's metadata, else current.
    sample_rate : float, optional
        Sample rate [Hz]. Without a time column the time is ``k / sample_rate``; with one, the file's stamps
        must agree with it to within their printed rounding and the time is rebuilt from the rate
        (:mod:`sysid.data.timebase`).
    clip : mapping, optional
        Field -> ``(lo, hi)`` bounds in the file's units, None for an open side (e.g. ``{'i': (0.0, None)}``
        for command noise below zero); counts recorded in ``meta['clipped']`` (:mod:`sysid.data.clip`).
    on_saturation : {'exclude', 'error', 'ignore'}
        What to do with flat tops of force or displacement (:mod:`sysid.data.saturation`): mask them and a
        guard band out of fitting and metrics (``record.valid``, with a :class:`SaturationWarning`), refuse
        the file, or only list them in ``meta['saturation']``.

    Raises
    ------
    DataError
        For every problem with the file, naming file, column, row and the fix.
    """
    path = Path(path)
    if on_saturation not in ON_SATURATION:
        raise DataError(f"{path}: on_saturation='{on_saturation}' is not one of {', '.join(ON_SATURATION)}")
    clip = check_clip(clip, where=f"{path}: clip")
    df, fmeta, off = read_table(path, fmt)
    columns = dict(columns or {})
    units = dict(units or {})
    for k in list(columns) + list(units) + list(clip):
        if k not in FIELDS:
            raise DataError(f"{path}: unknown record field '{k}' in the column/unit mapping; fields are {FIELDS}")
    for k in ("x", "f"):
        if k in columns and not columns[k]:
            raise DataError(f"{path}: column '{k}' ({FIELD_KIND[k]}) cannot be left out; map it with "
                            f"--columns {k}=NAME")
    src_units = dict(fmeta.get("units", {}))
    src_units.update(units)
    kind = _command_kind(command, src_units.get("i"), fmeta, path)
    data, picked = _pick_columns(path, df, columns, fmeta.get("_lengths", {}))
    if "i" not in data:
        if current is None:
            raise DataError(
                f"{path}: missing column 'i' (the command: current or voltage); map it with --columns i=NAME or "
                "give a constant command (current=VALUE / --current VALUE)"
            )
        data["i"] = np.full(len(data["x"]), float(current))
        src_units.setdefault("i", SI[kind])
    for fld in clip:
        if fld not in picked:
            raise DataError(f"{path}: clip of '{fld}' asked for, but '{fld}' is not a column of the file (it is "
                            f"{'derived' if fld == 'v' else 'a constant'}); drop it from the clip")
    n = check_lengths(data, source=str(path))
    m = dict(fmeta)
    m.pop("_lengths", None)
    # time base: from the file's stamps, the sample rate, or both checked against each other
    ut = src_units.get("t", "s")
    t_raw = data.pop("t", None)
    data["t"], tinfo = time_base(n, t_raw, sample_rate=sample_rate, dt=dt, scale=factor("t", ut, source=str(path)),
                                 source=str(path), row_offset=off)
    src_units["t"] = ut if t_raw is not None else "s"
    if tinfo["time"] != "file" or "time_base" not in m:
        m["time_base"] = tinfo
    # clipping (file units), then unit conversion
    clipped, quantum = _clip_to_si(path, data, src_units, clip, kind)
    # length / finiteness / time / command checks before deriving velocity
    validate_arrays(data, source=str(path), command=kind, row_offset=off)
    if velocity == "auto":
        velocity = "measured" if "v" in data else "central"
    if velocity == "measured":
        if "v" not in data:
            raise DataError(f"{path}: velocity='measured' but no velocity column; map one with --columns v=NAME")
        vel_note = f"measured (column '{picked['v']}')"
    else:
        data["v"] = derive_velocity(data["t"], data["x"], method=velocity)
        vel_note = f"derived from displacement ({velocity})"
    tops, valid = _saturation(path, data, quantum, n, on_saturation, off, m)
    m.update(meta or {})
    m.setdefault("source", str(path))
    m["file_sha256"] = file_sha256(path)
    m["file_units"] = src_units
    m["columns"] = picked
    m["velocity"] = m.get("velocity", vel_note) if velocity == "measured" and "velocity" in fmeta else vel_note
    m["command"] = kind
    if clipped:
        m["clipped"] = clipped
    m["saturation"] = [ft.as_dict(off) for ft in tops]
    if valid is None:
        m.pop("masked", None)
    return DamperRecord(
        t=data["t"], x=data["x"], v=data["v"], f=data["f"], i=data["i"], name=name or path.stem, meta=m,
        valid=valid,
    )


def _command_kind(command: str | None, unit: str | None, fmeta: Mapping[str, Any], path: Path) -> str:
    """Kind of the command channel from the explicit argument, the unit of ``i`` and the file's metadata."""
    if command is not None and command not in COMMAND_KINDS:
        raise DataError(f"{path}: command='{command}' is not one of {', '.join(COMMAND_KINDS)}")
    from_unit = command_kind_of(unit, source=str(path)) if unit else None
    if command and from_unit and command != from_unit:
        raise DataError(f"{path}: unit '{unit}' of column 'i' is a {from_unit} but command='{command}'; give a "
                        f"{command} unit ({', '.join(UNITS[command])}) or drop command=")
    return command or from_unit or str(fmeta.get("command", "current"))


def expand_paths(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The data files of ``paths``: files as given, directories expanded to the data files they hold (sorted)."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files = sorted(q for q in p.iterdir() if q.suffix.lower() in SUFFIXES and not q.name.startswith("."))
            if not files:
                raise DataError(f"{p}: directory holds no .csv/.txt/.parquet/.mat files")
            out.extend(files)
        else:
            out.append(p)
    return out


def load_records(paths: Iterable[str | os.PathLike], **kw: Any) -> list[DamperRecord]:
    """Load several records; directories are expanded to the data files they contain (sorted)."""
    return [load_record(p, **kw) for p in expand_paths(paths)]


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

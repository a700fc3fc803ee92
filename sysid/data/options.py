"""The command-line data options, written once: register them, then turn the parsed arguments into records.

::

    ap = argparse.ArgumentParser()
    add_data_options(ap)
    args = ap.parse_args(["--data", "tests/", "--units", "x=cm,i=V", "--sample-rate", "3004.8", "--clip", "i=0:"])
    train, validation = records_from_args(DataOptions.from_args(args))

Options: ``--dataset NAME`` (a bundled campaign's train / validation splits) or ``--data PATH...`` with
``--validate PATH...``; for files ``--columns``, ``--units`` (``i=V`` for a voltage-driven damper),
``--sample-rate HZ``, ``--clip FIELD=LO:HI``, ``--current VALUE``; for both ``--velocity`` and
``--on-saturation exclude|error|ignore``. Every malformed value raises :class:`sysid.DataError` naming the
option and the fix (the entry point's :func:`sysid._cli.run_main` prints it as one line and exits 2).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

from sysid._cli import parse_mapping
from sysid._errors import DataError
from sysid.data.clip import parse_clip
from sysid.data.command import command_kind
from sysid.data.io import ON_SATURATION, load_records
from sysid.data.record import DamperRecord, derive_velocity, velocity_check

__all__ = ["DATASETS", "VELOCITY", "DataOptions", "add_data_options", "parse_number", "parse_sample_rate",
           "records_from_args"]

#: the bundled datasets (see :mod:`sysid.datasets`)
DATASETS: tuple[str, ...] = ("rotary_mr", "utfsm_mts")
#: ``--velocity`` choices
VELOCITY = ("auto", "measured", "central", "savgol")
#: options that only apply to ``--data`` files (attribute, option)
_FILE_OPTIONS = (("columns", "--columns"), ("units", "--units"), ("sample_rate", "--sample-rate"),
                 ("clip", "--clip"), ("current", "--current"))


@dataclass(frozen=True)
class DataOptions:
    """The data options of a command, typed: what :func:`add_data_options` registers, as given.

    The text values (``columns``, ``units``, ``sample_rate``, ``clip``, ``current``) are parsed and checked by
    :func:`records_from_args`, which names the option in its message.

    Attributes
    ----------
    data, validate : sequence of str, optional
        Training and independent validation files or folders (``--data``, ``--validate``).
    dataset : str, optional
        A bundled campaign (``--dataset``), instead of files.
    columns, units : str, optional
        ``field=column`` and ``column=unit`` lists of the files (``--columns``, ``--units``).
    sample_rate : str or float, optional
        ``--sample-rate`` [Hz] (``3004.8``, ``3.0048kHz``).
    clip : str, optional
        ``--clip FIELD=LO:HI[,...]`` in the file's units.
    current : str or float, optional
        ``--current``: constant command [A, or V] for files without one.
    velocity : {"auto", "measured", "central", "savgol"}
        ``--velocity``.
    on_saturation : {"exclude", "error", "ignore"}
        ``--on-saturation``.
    """

    data: Sequence[str] | None = None
    validate: Sequence[str] | None = None
    dataset: str | None = None
    columns: str | None = None
    units: str | None = None
    sample_rate: str | float | None = None
    clip: str | None = None
    current: str | float | None = None
    velocity: str = "auto"
    on_saturation: str = "exclude"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DataOptions:
        """The options of parsed arguments; one the parser did not register (or left empty) takes its default."""
        return cls(**{f.name: getattr(args, f.name, None) or f.default for f in fields(cls)})

    def replace(self, **changes: Any) -> DataOptions:
        """A copy with some options changed (e.g. ``data=paths, validate=None, dataset=None``)."""
        return replace(self, **changes)


def add_data_options(parser: argparse.ArgumentParser, *, datasets: Sequence[str] | None = DATASETS,
                     title: str = "data") -> argparse._ArgumentGroup:
    """Register the data options on ``parser`` (in an argument group ``title``); return the group.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    datasets : sequence of str, optional
        Choices of ``--dataset``; None or empty: no ``--dataset`` option.
    title : str
        Title of the option group in ``--help``.
    """
    g = parser.add_argument_group(title)
    g.add_argument("--data", nargs="+", metavar="PATH", help="training records (files or folders)")
    g.add_argument("--validate", nargs="+", metavar="PATH", help="independent validation records")
    if datasets:
        g.add_argument("--dataset", choices=list(datasets), help="use a bundled dataset's train/validation splits")
# the argparse declarations below share their call shape with each other and with fit/_narx.py
# (duplicates): they are different options; the ones that are really shared have one helper each
    g.add_argument("--columns", default=None,
                   help="map record fields to file columns, e.g. x=disp,f=force (t= ignores a time column)")
    g.add_argument("--units", default=None,
                   help="units of the file's columns, e.g. x=mm,v=mm/s,f=kN; i=A|mA (current) or i=V|mV (voltage)")
    g.add_argument("--sample-rate", default=None, metavar="HZ",
                   help="sample rate [Hz]: numbers the rows of a file without time, or is checked against the "
                        "file's time (to its printed rounding) and rebuilds it")
    g.add_argument("--clip", default=None, metavar="FIELD=LO:HI[,...]",
                   help="clip columns to bounds in the file's units, either side may be empty, e.g. i=0: for "
                        "command noise below zero (counts go to the card)")
    g.add_argument("--current", default=None, metavar="VALUE",
                   help="constant command for files without one (A, or V with --units i=V)")
    g.add_argument("--velocity", choices=VELOCITY, default="auto",
                   help="velocity: the file's column (auto/measured) or re-derived from displacement for every "
                        "record, training and validation alike (central, savgol)")
    g.add_argument("--on-saturation", choices=ON_SATURATION, default="exclude",
                   help="flat tops of force or displacement (a sensor at its range): leave them and a guard band "
                        "out of fitting and metrics (exclude, default), refuse the file (error), or keep them "
                        "(ignore)")
    return g


def parse_number(text: str | float | None, option: str, *, positive: bool = False) -> float | None:
    """A number given on the command line, or None; :class:`DataError` naming ``option`` otherwise."""
    if text is None or text == "":
        return None
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise DataError(f"{option}: '{text}' is not a number; write e.g. {option} 0.5") from None
    if v != v or v in (float("inf"), float("-inf")) or (positive and v <= 0):
        raise DataError(f"{option}: '{text}' must be a {'positive ' if positive else ''}finite number")
    return v


def parse_sample_rate(text: str | float | None) -> float | None:
    """``--sample-rate``: a rate in Hz, optionally with the unit (``3004.8``, ``3004.8Hz``, ``3.0048kHz``)."""
    if text is None or text == "":
        return None
    m = re.fullmatch(r"\s*([^a-zA-Z\s]+)\s*(hz|khz)?\s*", str(text), flags=re.IGNORECASE)
    if not m:
        raise DataError(f"--sample-rate: '{text}' is not a rate; write it in Hz, e.g. --sample-rate 3004.8 "
                        "(or 3.0048kHz)")
    v = parse_number(m.group(1), "--sample-rate", positive=True)
    return v * (1e3 if (m.group(2) or "").lower() == "khz" else 1.0)


def _mapping(text: str | None, option: str) -> dict[str, str]:
    return parse_mapping(text, option.lstrip("-"))


def _rederive(records: Sequence[DamperRecord], method: str) -> list[DamperRecord]:
    """Records with the velocity re-derived from displacement (``method``: central or savgol)."""
    return [replace(r, v=derive_velocity(r.t, r.x, method),
                    meta=dict(r.meta, velocity=f"re-derived from displacement ({method}, --velocity {method})",
                              file_velocity=f"{r.meta.get('velocity', '?')}, which {velocity_check(r)}"))
            for r in records]


def _dataset_saturation(records: list[DamperRecord], policy: str, dataset: str) -> list[DamperRecord]:
    hits = [(r, s) for r in records for s in r.meta.get("saturation", [])]
    if hits and policy == "error":
        desc = "; ".join(f"{r.name}: column '{s['field']}' rows {s['rows'][0]}-{s['rows'][1]}" for r, s in hits[:5])
        raise DataError(f"dataset '{dataset}' has saturated samples ({desc}); use --on-saturation exclude")
    if policy == "ignore":
        return [replace(r, valid=None) if r.valid is not None else r for r in records]
    return records


def records_from_args(options: DataOptions, *, default_dataset: str | None = None
                      ) -> tuple[list[DamperRecord], list[DamperRecord]]:
    """Training and validation records from the options of :func:`add_data_options`.

    Parameters
    ----------
    options : DataOptions
        The data options (``DataOptions.from_args(parser.parse_args())``).
    default_dataset : str, optional
        Dataset to use when neither ``--dataset`` nor ``--data`` is given (default: that is an error).

    Returns
    -------
    (train, validation) : lists of DamperRecord

    Raises
    ------
    DataError
        ``--dataset`` with ``--data``/``--validate``; no training data; file options with a dataset; a
        malformed option value; a bad file (from :func:`sysid.data.load_record`); a record in both sets; a
        set that mixes current and voltage commands.
    """
    if not isinstance(options, DataOptions):
        raise TypeError(f"records_from_args takes DataOptions (DataOptions.from_args(args)), not "
                        f"{type(options).__name__}")
    dataset, data, validate = options.dataset, options.data, options.validate
    velocity, on_sat = options.velocity, options.on_saturation
    if dataset and (data or validate):
        raise DataError("give either --dataset or --data/--validate, not both")
    if not dataset and not data:
        if validate:
            raise DataError("--validate without --data: give the training records with --data PATH...")
        if default_dataset is None:
            raise DataError("no training data: give --data PATH... (CSV/Parquet/.mat with columns t, x, v, f, i in "
                            "SI, or mapped with --columns/--units) or --dataset rotary_mr|utfsm_mts")
        dataset = default_dataset
    opts: dict[str, Any] = {
        "columns": _mapping(options.columns, "--columns"),
        "units": _mapping(options.units, "--units"),
        "sample_rate": parse_sample_rate(options.sample_rate),
        "clip": parse_clip(options.clip),
        "current": parse_number(options.current, "--current"),
    }
    if dataset:
        given = [opt for attr, opt in _FILE_OPTIONS if opts[attr] not in (None, {})]
        if given:
            raise DataError(f"{', '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to --data files; the bundled "
                            f"dataset '{dataset}' is stored in SI with its own time base: drop "
                            f"{'them' if len(given) > 1 else 'it'}")
        from sysid.datasets import load_dataset

        d = load_dataset(dataset)
        train, val = d.get("train", []), d.get("validation", [])
        if velocity in ("central", "savgol"):
            train, val = _rederive(train, velocity), _rederive(val, velocity)
        train = _dataset_saturation(train, on_sat, dataset)
        val = _dataset_saturation(val, on_sat, dataset)
    else:
        kw = dict(opts, velocity=velocity, on_saturation=on_sat)
        train = load_records(data, **kw)
        val = load_records(validate, **kw) if validate else []
    names = {r.name for r in train}
    clash = [r.name for r in val if r.name in names]
    if clash:
        raise DataError(f"record(s) {', '.join(clash)} are in both --data and --validate; validation records must "
                        "be independent of the training records")
    command_kind(list(train) + list(val))  # one command kind per run
    return list(train), list(val)

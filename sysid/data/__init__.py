"""Damper test data: the :class:`DamperRecord` type, loaders, validation and splits."""

from sysid._errors import DataError
from sysid.data.io import load_record, load_records, read_table, save_record
from sysid.data.record import DamperRecord, derive_velocity, validate_arrays
from sysid.data.split import split_records
from sysid.data.units import UNITS

__all__ = [
    "DamperRecord",
    "DataError",
    "UNITS",
    "derive_velocity",
    "load_record",
    "load_records",
    "read_table",
    "save_record",
    "split_records",
    "validate_arrays",
]

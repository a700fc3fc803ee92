"""Units of damper test records and their conversion to SI.

Every quantity has a kind; a unit is accepted only for its kind. Conversion is ``si = value * factor``.
"""

from __future__ import annotations

from sysid._errors import DataError

#: kind -> {unit: factor to SI}
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "min": 60.0},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "in": 0.0254},
    "velocity": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3, "in/s": 0.0254},
    "force": {"N": 1.0, "kN": 1e3, "kgf": 9.80665, "lbf": 4.4482216152605},
    "current": {"A": 1.0, "mA": 1e-3},
    "voltage": {"V": 1.0, "mV": 1e-3},
}

#: record field -> kind
FIELD_KIND: dict[str, str] = {"t": "time", "x": "length", "v": "velocity", "f": "force", "i": "current"}

SI: dict[str, str] = {"time": "s", "length": "m", "velocity": "m/s", "force": "N", "current": "A", "voltage": "V"}


def factor(field: str, unit: str, *, source: str = "<input>", kind: str | None = None) -> float:
    """Factor that converts ``unit`` to SI for a record field.

    Parameters
    ----------
    field : str
        Record field (``t``, ``x``, ``v``, ``f``, ``i``) or any name when ``kind`` is given.
    unit : str
        Unit string, e.g. ``"mm"``.
    source : str
        File name for the error message.
    kind : str, optional
        Quantity kind; defaults to the field's kind.

    Raises
    ------
    DataError
        If the unit is not known for this kind.
    """
    kind = kind or FIELD_KIND.get(field)
    if kind is None:
        raise DataError(f"{source}: no unit kind known for column '{field}'; give one of {sorted(FIELD_KIND)}")
    table = UNITS[kind]
    if unit not in table:
        raise DataError(
            f"{source}: unknown unit '{unit}' for column '{field}' ({kind}); use one of {', '.join(table)}"
        )
    return table[unit]

"""The damper in the closed loop (the plant): an identified Bouc-Wen model with the command range it was fitted on.

A :class:`Plant` is a damper model (:class:`~sysid.models.bouc_wen.ClassicBoucWen` or
:class:`~sysid.models.bouc_wen.SpencerBoucWen`) plus its **command range** ``[lo, hi]`` and unit (current in A,
or voltage in V for a voltage-commanded damper): the range of the commands in the data the model was
identified on, the only range where the model is known to hold. Every command level of the closed loop comes
from it, never from a constant:

* the "off" level of the semi-active controllers (zero-current realisations, clipped-optimal off, the
  inverse network's and the exact inverse's lower clip, passive-off) is ``lo``;
* the "on" level (clipped-optimal on, the upper clip of every inverse) is ``hi``;
* the passive-on tuning grid is :meth:`Plant.passive_on_levels`: 8 levels ``lo + (hi - lo) k / 8``,
  ``k = 1..8`` (for the paper's 0-2 A: 0.25, 0.5, ..., 2 A).

Sources (:func:`load_plant`):

``table1``
    The paper's Table 1 rotary damper, 0-2 A (its rated range, docs/method.md section 1).
``DIR``
    A joint Bouc-Wen fit written by ``python -m sysid.fit bouc-wen`` (classic or Spencer). The command range
    is read from its ``parameters.json`` (``command_range``, else ``current_range``), else from ``card.json``
    (``operating_range.current``); the unit from ``command_unit`` (``"A"``/``"V"``) or ``command``
    (``"current"``/``"voltage"``) in either file, default A. Per-current fits (one parameter set per current
    level) are refused: between the levels their force is an interpolation of separate fits, not a model of
    the damper under a varying command.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

from sysid._errors import DataError
from sysid.control.kernel_layout import DM_CLASSIC, DM_SPENCER
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["PASSIVE_ON_LEVELS", "Plant", "as_plant", "load_plant", "plant_mismatch", "same_number"]

#: number of passive-on tuning levels over the command range (the grid rule of :meth:`Plant.passive_on_levels`)
PASSIVE_ON_LEVELS = 8

_UNITS = {"A": "A", "V": "V", "current": "A", "voltage": "V"}


@dataclass(frozen=True, eq=False)
class Plant:
    """A damper model and the command range it was identified on.

    Parameters
    ----------
    model : ClassicBoucWen or SpencerBoucWen
        The damper simulator.
    command_range : (float, float)
        ``(lo, hi)`` of the command [``command_unit``]; ``lo < hi``, ``lo >= 0`` for a current.
    command_unit : {"A", "V"}
        Current or voltage.
    source : str
        ``"table1"`` or the model folder (for reports).
    card_sha256 : str, optional
        SHA-256 of the model file (``parameters.json``) the plant was read from.
    """

    model: ClassicBoucWen | SpencerBoucWen
    command_range: tuple[float, float]
    command_unit: str = "A"
    source: str = "model"
    card_sha256: str | None = None

    def __post_init__(self) -> None:
        if type(self.model) not in (ClassicBoucWen, SpencerBoucWen):
            raise DataError(
                f"the closed-loop plant must be a ClassicBoucWen or SpencerBoucWen model, got "
                f"{type(self.model).__name__}; load a joint fit with sysid.control.load_plant(folder)"
            )
        unit = _UNITS.get(str(self.command_unit))
        if unit is None:
            raise DataError(f"command unit {self.command_unit!r}: use 'A' (current) or 'V' (voltage)")
        object.__setattr__(self, "command_unit", unit)
        try:
            lo, hi = (float(v) for v in self.command_range)
        except (TypeError, ValueError):
            raise DataError(f"command range {self.command_range!r}: give two numbers (lo, hi) in {unit}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise DataError(f"command range [{lo}, {hi}] {unit}: need finite lo < hi")
        if unit == "A" and lo < 0:
            raise DataError(f"command range [{lo}, {hi}] A: a current range starts at 0 A or above")
        object.__setattr__(self, "command_range", (lo, hi))

    @classmethod
    def table1(cls) -> Plant:
        """The paper's Table 1 rotary damper with its rated 0-2 A range."""
        return cls(ClassicBoucWen.table1(), (0.0, 2.0), "A", source="table1")

    # ------------------------------------------------------------------ properties
    @property
    def kind(self) -> int:
        """Kernel damper code (``DM_CLASSIC`` / ``DM_SPENCER``)."""
        return DM_SPENCER if isinstance(self.model, SpencerBoucWen) else DM_CLASSIC

    @property
    def off(self) -> float:
        """The "off" command: the bottom of the range."""
        return self.command_range[0]

    @property
    def on(self) -> float:
        """The "on" command: the top of the range."""
        return self.command_range[1]

    def passive_on_levels(self, levels: int = PASSIVE_ON_LEVELS) -> tuple[float, ...]:
        """Passive-on tuning grid: ``lo + (hi - lo) k / levels`` for ``k = 1..levels`` [command unit]."""
        lo, hi = self.command_range
        return tuple(lo + (hi - lo) * k / levels for k in range(1, levels + 1))

    def label(self, value: float) -> str:
        """A command level as a result key, e.g. ``"0.25A"``."""
        return f"{value:g}{self.command_unit}"

    def describe(self) -> str:
        """One line for reports."""
        lo, hi = self.command_range
        name = "the paper's Table 1" if self.source == "table1" else f"{self.source}:"
        kind = "classic" if self.kind == DM_CLASSIC else "Spencer (1997)"
        eta = self.model.eta
        filt = "no current filter" if not math.isfinite(eta) else f"current filter eta = {eta:g} 1/s"
        return f"{name} {kind} Bouc-Wen model, command {lo:g}-{hi:g} {self.command_unit}, {filt}"

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON record of the plant (``results.json``)."""
        return {
            "source": self.source,
            "model_class": type(self.model).__name__,
            "parameters": {k: (v if math.isfinite(v) else str(v)) for k, v in self.model.to_dict().items()},
            "command_range": list(self.command_range),
            "command_unit": self.command_unit,
            "card_sha256": self.card_sha256,
            "description": self.describe(),
        }


def same_number(a: Any, b: Any) -> bool:
    """Whether two recorded values are the same: numbers equal to 1e-9 relative (a card's JSON round trip),
    anything else equal."""
    try:
        x, y = float(a), float(b)
    except (TypeError, ValueError):
        return a == b
    return x == y or math.isclose(x, y, rel_tol=1e-9, abs_tol=0.0)


def plant_mismatch(trained: dict[str, Any], plant: dict[str, Any]) -> str | None:
    """What differs between the plant a controller was built for and ``plant`` (both :meth:`Plant.to_dict`
    records), in words; ``None`` when they are the same damper (model class, every parameter to 1e-9 relative,
    command range and unit)."""
    if trained.get("model_class") != plant.get("model_class"):
        return f"a {trained.get('model_class')} model, not a {plant.get('model_class')}"
    if trained.get("command_unit") != plant.get("command_unit") or not all(
            same_number(u, v) for u, v in zip(trained.get("command_range", []), plant.get("command_range", []),
                                              strict=False)):
        return (f"command {trained.get('command_range')} {trained.get('command_unit')}, not "
                f"{plant.get('command_range')} {plant.get('command_unit')}")
    pa, pb = trained.get("parameters", {}), plant.get("parameters", {})
    diff = [k for k in sorted(set(pa) | set(pb)) if not same_number(pa.get(k), pb.get(k))]
    return f"other parameters ({', '.join(diff)})" if diff else None


def load_plant(spec: str | os.PathLike) -> Plant:
    """The plant of ``--damper``: ``"table1"`` or a folder written by ``python -m sysid.fit bouc-wen``.

    Raises
    ------
    SysidError
        When the folder holds no Bouc-Wen model, a per-current fit, or no command range.
    """
    if str(spec) == "table1":
        return Plant.table1()
    from sysid.formats import format_of
    from sysid.identification.bouc_wen_card import BoucWenCard

    kind, f = format_of(spec, role="damper")
    if kind != "bouc-wen":
        raise DataError(f"--damper {spec}: holds a {kind} model, not a Bouc-Wen damper; point at a folder written "
                        f"by `python -m sysid.fit bouc-wen` or use --damper table1")
    card = BoucWenCard.read(f.parent)
    if not card.is_joint:
        raise DataError(
            f"{f}: a {card.mode!r} fit cannot be the closed-loop plant: between its current levels the force "
            f"is an interpolation of separate fits, not a model of the damper under a varying command; fit the "
            f"joint model (`python -m sysid.fit bouc-wen --mode joint`)"
        )
    rng, where = card.command_range()
    if rng is None:
        raise DataError(
            f"{f}: no command range recorded (command_range / current_range, or operating_range.current in "
            f"card.json); refit with `python -m sysid.fit bouc-wen` or add \"command_range\": [lo, hi] to {f.name}"
        )
    try:
        return Plant(card.simulator(), tuple(rng), card.command_unit, source=str(spec), card_sha256=card.sha256)
    except (DataError, TypeError) as exc:
        raise DataError(f"{where}: {exc}") from None


def as_plant(damper: Any = None, command_range: tuple[float, float] | None = None,
             command_unit: str = "A") -> Plant:
    """Normalise the ``damper`` argument of the closed loop to a :class:`Plant`.

    Parameters
    ----------
    damper : Plant, ClassicBoucWen, SpencerBoucWen, str or None
        None: Table 1; a string or path: :func:`load_plant`; a bare model needs ``command_range`` unless it
        is the Table 1 model itself (0-2 A).
    command_range : (float, float), optional
        Command range of a bare model.
    command_unit : {"A", "V"}
        Unit of ``command_range``.
    """
    if damper is None:
        return Plant.table1() if command_range is None else Plant(ClassicBoucWen.table1(), command_range,
                                                                  command_unit, source="table1")
    if isinstance(damper, Plant):
        if command_range is not None:
            return Plant(damper.model, command_range, command_unit, damper.source, damper.card_sha256)
        return damper
    if isinstance(damper, str | os.PathLike):
        return load_plant(damper)
    if type(damper) not in (ClassicBoucWen, SpencerBoucWen):
        raise DataError(
            f"the closed loop needs a joint Bouc-Wen damper model (ClassicBoucWen or SpencerBoucWen), got "
            f"{type(damper).__name__}; a per-current fit cannot be a plant (fit --mode joint); load a card with "
            f"sysid.control.load_plant(folder)"
        )
    if command_range is not None:
        return Plant(damper, command_range, command_unit)
    if type(damper) is ClassicBoucWen and damper.to_dict() == ClassicBoucWen.table1().to_dict():
        return Plant.table1()
    raise DataError(
        f"a bare {type(damper).__name__} model has no command range; load its card with "
        f"sysid.control.load_plant(folder), or give command_range=(lo, hi) (the range of its training data)"
    )

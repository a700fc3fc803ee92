"""The controller families of one evaluation, built from the registry (:mod:`sysid.control.registry`).

A family is one registry entry in this run: its variants (calibrations, grids), its transient and, once the
cases have run, its headline variant picked by the entry's :class:`~sysid.control.registry.Headline` rule.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from sysid._errors import SysidError
from sysid.control.calibration import Calibration
from sysid.control.controllers import Controller, NoDamper
from sysid.control.kernel_layout import REAL_MR_CONST
from sysid.control.plant import Plant
from sysid.control.policy import MLPPolicy
from sysid.control.registry import ControllerEntry, Headline, VariantContext, entries
from sysid.control.structure import ShearFrame

if TYPE_CHECKING:
    from sysid.evaluate.protocol import EvalConfig

__all__ = ["BARE_FRAME_STARTUP", "Family", "bare_frame_transient", "build_families", "choose_headlines"]


@dataclass
class Family:
    """One controller in this run: its registry entry, variants and transient [cycles]; ``headline`` once chosen.

    ``key`` is the entry's key, or ``{key}_pair{k}`` for the entry evaluated with the k-th network pair (``pair``,
    from 1; of the loop-tuned pairs for a ``tuned`` entry); ``record`` keeps the harmonic responses (never for the
    extra pairs); ``info`` holds the entry's extra fields; ``periodic_start``: its harmonic runs start on the bare
    frame's periodic orbit (:meth:`~sysid.control.simulate.ClosedLoop.periodic_state`), not from rest.
    """

    key: str
    entry: ControllerEntry
    variants: dict[str, Controller]
    n_transient: int
    record: bool
    headline: str | None = None  # chosen after the cases have run
    info: dict = field(default_factory=dict)
    pair: int = 1
    periodic_start: bool = False

    @property
    def rule(self) -> Headline:
        """The entry's headline rule."""
        return self.entry.headline


#: the bare frame's start-up left in its harmonic measurement, at most (relative)
BARE_FRAME_STARTUP = 1e-3

#: the highest excitation frequency of the protocol over f1 (the sweep's end)
_HIGHEST_RATIO = 1.4


def bare_frame_transient(frame: ShearFrame) -> int:
    """Transient cycles [-] after which the bare frame's start-up *from rest* has decayed to
    :data:`BARE_FRAME_STARTUP` of its steady response at every protocol frequency: its first mode decays as
    ``exp(-zeta1 omega1 t)``, so ``n = ln(1 / startup) / (2 pi zeta1) x omega / omega1`` (about 310 cycles at 0.5%
    damping and 1.4 f1). The evaluation needs none of them: it starts the bare frame on its periodic orbit."""
    zeta1 = float(frame.modal().damping_ratios[0])
    return int(math.ceil(math.log(1.0 / BARE_FRAME_STARTUP) / (2.0 * math.pi * zeta1) * _HIGHEST_RATIO))


def _family(key: str, e: ControllerEntry, ctx: VariantContext, cfg: EvalConfig, record: bool,
            pair: int = 1) -> Family | None:
    variants = e.variants(ctx)
    if not variants:
        return None
    # the constant-current MR cases are lightly damped near their locked resonance: a longer transient
    nt = cfg.n_transient_mr_const if e.cls.realisation == REAL_MR_CONST else cfg.n_transient
    # the bare frame (linear, with only the frame's own damping: hundreds of cycles to forget a start from rest)
    # starts on its periodic orbit; a constant current has no law either, but a damper: it starts from rest
    return Family(key, e, variants, nt, record, info=e.info(ctx) if e.info is not None else {}, pair=pair,
                  periodic_start=e.cls is NoDamper)


def build_families(cal: Calibration, frame: ShearFrame, plant: Plant, pairs: Sequence[tuple[MLPPolicy, MLPPolicy]],
                   cfg: EvalConfig, currents: tuple[float, ...],
                   include: Sequence[str] = (), *, dt: float = 1e-3,
                   tuned_pairs: Sequence[tuple[MLPPolicy, MLPPolicy]] = (),
                   ) -> tuple[dict[str, Family], dict[str, Family], dict[str, Family]]:
    """The main families, the diagnostics and the per-pair families (``{key}_pair{k}``, pairs 2 onwards) of the
    evaluated registry entries (the default ones and those in ``include``), in report order.

    ``pairs`` are the (inverse, reference) network pairs evaluated, ``tuned_pairs`` the loop-tuned ones (the
    entries realised with them, ``ControllerEntry.tuned``, only when given; their per-pair families run over
    these pairs). ``currents`` is the passive-on grid [A or V] (:func:`~sysid.evaluate.protocol.passive_on_grid`),
    ``dt`` the controller interval [s] of the loop (estimators are designed for it).
    """
    inverse, reference = pairs[0]
    tuned = [dict(tuned_inverse=inv, tuned_reference=ref) for inv, ref in tuned_pairs]
    ctx = VariantContext(cal, frame, plant, inverse, reference, cfg.amplitude, currents, tuple(cfg.clip_r),
                         cfg.clip_weight, float(dt), **(tuned[0] if tuned else {}))
    evaluated = entries(include=tuple(include), tuned=bool(tuned))
    out: dict[str, dict[str, Family]] = {"main": {}, "diagnostic": {}}
    for e in evaluated:
        f = _family(e.key, e, ctx, cfg, e.record)
        if f is not None:
            out[e.family][e.key] = f
    pairfam = {}
    for e in evaluated:
        if not e.per_pair:
            continue
        nets = tuned if e.tuned else [dict(inverse=inv, reference=ref) for inv, ref in pairs]
        for k, kw in enumerate(nets[1:], 2):
            f = _family(f"{e.key}_pair{k}", e, dataclasses.replace(ctx, **kw), cfg, False, pair=k)
            if f is not None:
                pairfam[f.key] = f
    return out["main"], out["diagnostic"], pairfam


def _follow(f: Family, target: str | None) -> str:
    """The variant of ``f`` that matches the headline ``target`` of the family it follows."""
    if target in f.variants:
        return target
    match = [vk for vk in f.variants if vk.startswith(f"{target}_")]
    if len(match) != 1:
        raise SysidError(f"{f.key}: follows {f.rule.follow} (headline {target!r}) but its variants "
                         f"{', '.join(f.variants)} hold {len(match)} matches")
    return match[0]


def choose_headlines(families: dict[str, Family], harmonic_x5: Callable[[str, str], float],
                     sweep_peak: Callable[[str, str], float]) -> None:
    """Set the headline of every family not chosen on the validation excitations, in order (a family follows
    one before it; a per-pair family the family of its pair, ``{follow}_pair{k}``, where there is one).
    ``harmonic_x5(family, variant)`` and ``sweep_peak(family, variant)`` are in [m]."""
    for fk, f in families.items():
        rule = f.rule
        if rule.rule == "validation":
            continue
        among = list(rule.among) if rule.among is not None else list(f.variants)
        if rule.rule == "harmonic":
            f.headline = min(among, key=lambda v: harmonic_x5(fk, v))
        elif rule.rule == "sweep":
            f.headline = min(among, key=lambda v: sweep_peak(fk, v))
        elif rule.rule == "follow":
            lead = families.get(f"{rule.follow}_pair{f.pair}", families[rule.follow])
            f.headline = _follow(f, lead.headline)
        elif rule.rule == "only":
            f.headline = among[0]
        else:
            raise SysidError(f"{fk}: unknown headline rule {rule.rule!r}")

"""The controller registry: every controller of the evaluation declared once, in report order.

An entry names the controller's result key, its report label, its class (whose ``law`` and ``realisation``
are its kernel code, from which what it reads and whether a network realises it follow), the variants the
evaluation runs (calibrations, grids: :class:`VariantContext` -> variant key -> controller) and the rule that
picks the headline variant (:class:`Headline`). The evaluation (:mod:`sysid.evaluate`), its report and the
robustness study iterate over :data:`REGISTRY`; none of them lists controllers.

Adding a controller: its class in :mod:`sysid.control.controllers`, its entry here, a branch in
:func:`sysid.control.kernel.control_step` when its law or realisation is new, and a test. An entry with
``evaluated=False`` is opt-in (``evaluate(..., include=(key,))``, ``python -m sysid.evaluate --include KEY``),
so the default protocol and its reports stay as they are. An entry with ``tuned=True`` is realised with the
loop-tuned networks (``evaluate(..., tuned_pairs=...)``, ``python -m sysid.evaluate --tuned-inverse DIR
--tuned-reference DIR``): it is run only when they are given, beside the entries of the networks evaluated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from sysid._errors import DataError
from sysid.control import controllers as C
from sysid.control.calibration import Calibration
from sysid.control.kernel_layout import (
    LAW_ABS_VISCOUS,
    LAW_LQR,
    LAW_NONE,
    LAW_REFNN,
    REAL_FORCE_CONT,
    REAL_MR_CLIPPED,
    REAL_MR_NN,
    REAL_MR_SIGN,
)
from sysid.control.plant import Plant
from sysid.control.policy import MLPPolicy, policy_force_history, with_force_history
from sysid.control.structure import ShearFrame, reference_frame

__all__ = ["REGISTRY", "ControllerEntry", "Headline", "VariantContext", "entries", "entry", "labels"]


@dataclass(frozen=True)
class VariantContext:
    """What the variants of a controller are built from.

    Parameters
    ----------
    calibration : Calibration
        The frame's calibrated gains (``c`` [N s/m], ``g`` [N/m], formula and exact).
    frame : ShearFrame
    plant : Plant
        The damper in the loop, with its command range [A or V].
    inverse, reference : MLPPolicy
        The inverse and the reference network of the pair evaluated.
    amplitude : str
        F+NS amplitude estimate of the headline variants (``"energy"`` or ``"peak"``).
    currents : tuple of float
        Passive-on tuning levels [A or V].
    clip_r : tuple of float
        Clipped-optimal LQR weights, stated for the reference frame.
    clip_weight : str
        LQR state weighting (``"top"`` or ``"energy"``).
    dt : float
        The controller interval [s] (a discrete-time estimator is designed for it).
    tuned_inverse, tuned_reference : MLPPolicy, optional
        The inverse and the reference network of the loop-tuned pair (fine-tuned on the closed-loop response,
        the same architecture); None when the run has none (the ``tuned`` entries are then left out).
    """

    calibration: Calibration
    frame: ShearFrame
    plant: Plant
    inverse: MLPPolicy
    reference: MLPPolicy
    amplitude: str
    currents: tuple[float, ...]
    clip_r: tuple[float, ...]
    clip_weight: str
    dt: float = 1e-3
    tuned_inverse: MLPPolicy | None = None
    tuned_reference: MLPPolicy | None = None


@dataclass(frozen=True)
class Headline:
    """How the evaluation picks a controller's headline variant.

    Parameters
    ----------
    rule : {"harmonic", "sweep", "validation", "follow", "only"}
        ``"harmonic"``: the lowest harmonic-case ``x5``; ``"sweep"``: the lowest sweep-peak ``x5``;
        ``"validation"``: the lowest geometric mean of ``x5`` over the validation excitations (never an
        acceptance case); ``"follow"``: the headline of the controller ``follow`` (the variant of that key, or
        the one key that starts with it and ``_``); ``"only"``: the first (only) variant.
    among : tuple of str, optional
        Variant keys the rule chooses among (default all, in declaration order: ties go to the first).
    follow : str, optional
        The key ``"follow"`` follows.
    selection : str, optional
        The rule in words for ``results.json`` (``{clip_weight}`` is filled from the context).
    """

    rule: Literal["harmonic", "sweep", "validation", "follow", "only"]
    among: tuple[str, ...] | None = None
    follow: str | None = None
    selection: str | None = None


@dataclass(frozen=True)
class ControllerEntry:
    """One controller of the evaluation (module docstring).

    Parameters
    ----------
    key : str
        Result key.
    label : str
        Name in the report's figures.
    cls : type of Controller
        Its class; ``cls.law`` and ``cls.realisation`` are its kernel code.
    variants : callable
        ``VariantContext -> {variant key: controller}``; an empty dict leaves the controller out of this run.
    headline : Headline
    family : {"main", "diagnostic"}
        ``"main"``: a row of the tables (``harmonic``, ``sweep``, ``random``); ``"diagnostic"``: under
        ``diagnostics`` (separates the sources of error).
    record : bool
        Keep its harmonic responses for the figures.
    random_variants : bool
        Run every variant on the random records (else the headline only).
    robustness : int, optional
        Its place in the robustness study (None: not studied).
    selection_rank : int
        Its place in ``results["protocol"]["selection"]``.
    per_pair : bool
        Evaluated once per network pair (as ``{key}_pair{k}`` beyond the first; a ``tuned`` entry once per
        loop-tuned pair).
    info : callable, optional
        ``VariantContext -> dict`` of extra fields of its diagnostics entry.
    evaluated : bool
        In the default protocol; False: opt-in.
    tuned : bool
        Realised with the loop-tuned networks (the context's ``tuned_inverse``, ``tuned_reference``): run only
        when they are given, and left out of :func:`entries` unless asked for (``tuned=True``).
    """

    key: str
    label: str
    cls: type[C.Controller]
    variants: Callable[[VariantContext], dict[str, C.Controller]]
    headline: Headline
    family: Literal["main", "diagnostic"] = "main"
    record: bool = False
    random_variants: bool = False
    robustness: int | None = None
    selection_rank: int = 0
    per_pair: bool = False
    info: Callable[[VariantContext], dict] | None = None
    evaluated: bool = True
    tuned: bool = False

    @property
    def kernel_code(self) -> tuple[int, int]:
        """``(law, realisation)`` codes of :mod:`sysid.control.kernel_layout`."""
        return int(self.cls.law), int(self.cls.realisation)

    @property
    def network(self) -> bool:
        """Whether a network realises it (the inverse network gives the current, or the reference network the
        desired force)."""
        law, real = self.kernel_code
        return real == REAL_MR_NN or law == LAW_REFNN

    @property
    def sensors(self) -> tuple[str, ...]:
        """What it reads: ``"x_d"``, ``"v_d"`` (damper displacement, velocity), ``"v_g"`` (ground velocity),
        ``"f"`` (damper force), ``"state"`` (every floor's displacement and velocity); empty for a constant
        command or a passive device. Of the class: an inverse network prepared with the measured force history
        reads ``"f"`` too."""
        law, real = self.kernel_code
        if real == REAL_FORCE_CONT or law == LAW_NONE:
            return ()
        reads = ("state",) if law == LAW_LQR else ("x_d", "v_d") + (("v_g",) if law == LAW_ABS_VISCOUS else ())
        return reads + (("f",) if real in (REAL_MR_CLIPPED, REAL_MR_SIGN) else ())


# ---------------------------------------------------------------------- the variants of each controller
def _viscous(cls: type[C.Controller], **kw) -> Callable[[VariantContext], dict[str, C.Controller]]:
    def build(ctx: VariantContext) -> dict[str, C.Controller]:
        cal = ctx.calibration
        return {"c_formula": cls(c=cal.c_opt_formula, **_nets(ctx, kw)),
                "c_exact": cls(c=cal.c_opt_exact, **_nets(ctx, kw))}
    return build


def _fns(cls: type[C.Controller], *, amplitude: bool = True, peak: bool = False,
         **kw) -> Callable[[VariantContext], dict[str, C.Controller]]:
    """``g_formula`` and ``g_exact`` (with the context's amplitude estimate when ``amplitude``), and with
    ``peak`` a ``g_formula_peak`` variant on the last-peak estimate."""
    def build(ctx: VariantContext) -> dict[str, C.Controller]:
        cal = ctx.calibration
        amp = {"amplitude": ctx.amplitude} if amplitude else {}
        out = {"g_formula": cls(g=cal.g_opt_formula, **amp, **_nets(ctx, kw)),
               "g_exact": cls(g=cal.g_opt_exact, **amp, **_nets(ctx, kw))}
        if peak:
            out["g_formula_peak"] = cls(g=cal.g_opt_formula, amplitude="peak", **_nets(ctx, kw))
        return out
    return build


def _nets(ctx: VariantContext, kw: dict[str, str]) -> dict[str, MLPPolicy]:
    """The networks a class takes, by field name: ``{"inverse_policy": "inverse"}`` -> the context's."""
    return {name: getattr(ctx, role) for name, role in kw.items()}


def _passive_off(ctx: VariantContext) -> dict[str, C.Controller]:
    return {ctx.plant.label(ctx.plant.off): C.ConstantCurrent(current=ctx.plant.off)}


def _passive_on(ctx: VariantContext) -> dict[str, C.Controller]:
    return {ctx.plant.label(i): C.ConstantCurrent(current=i, name="passive_on") for i in ctx.currents}


def _r_scale(ctx: VariantContext) -> float:
    """The LQR weights are stated for the reference frame: a frame of s times its mass (and stiffness) has s times
    the state cost and s^2 times the force cost for the same motion, so r / s gives it the same design."""
    return float(reference_frame().masses.sum() / ctx.frame.masses.sum())


def _clipped(ctx: VariantContext) -> dict[str, C.Controller]:
    return {f"r={r:g}": C.ClippedOptimal.lqr(ctx.frame, r=r * _r_scale(ctx), weight=ctx.clip_weight,
                                            i_max=ctx.plant.on, i_min=ctx.plant.off, r_reference=r)
            for r in ctx.clip_r}


def _clipped_kf(ctx: VariantContext) -> dict[str, C.Controller]:
    """The LQR weights of :func:`_clipped`, each with the Kalman filter of
    :class:`~sysid.control.controllers.ClippedOptimalKF`."""
    return {f"r={r:g}": C.ClippedOptimalKF.design(ctx.frame, r=r * _r_scale(ctx), dt=ctx.dt, weight=ctx.clip_weight,
                                                  i_max=ctx.plant.on, i_min=ctx.plant.off, r_reference=r)
            for r in ctx.clip_r}


def _lyapunov(ctx: VariantContext) -> dict[str, C.Controller]:
    return {"q_energy": C.LyapunovControl.design(ctx.frame, i_max=ctx.plant.on, i_min=ctx.plant.off)}


def _switch_on_velocity(cls: type[C.Controller]) -> Callable[[VariantContext], dict[str, C.Controller]]:
    """One variant; ``c`` (the formula's optimum) only scales the switching function, not the rule."""
    def build(ctx: VariantContext) -> dict[str, C.Controller]:
        return {"c_formula": cls(c=ctx.calibration.c_opt_formula)}
    return build


def _modulated_friction(ctx: VariantContext) -> dict[str, C.Controller]:
    """The F+NS gains, and half of each (the same energy per cycle as F+NS's friction part)."""
    cal = ctx.calibration
    out = {}
    for k, g in (("formula", cal.g_opt_formula), ("exact", cal.g_opt_exact)):
        out[f"g_{k}"] = C.ModulatedHomogeneousFriction(g=g)
        out[f"g_{k}_half"] = C.ModulatedHomogeneousFriction(g=0.5 * g)
    return out


def _exact_viscous(ctx: VariantContext) -> dict[str, C.Controller]:
    return {"c_formula": C.ExactInverseViscous(c=ctx.calibration.c_opt_formula)}


def _other_history(ctx: VariantContext) -> str | None:
    """The force history the inverse network was not prepared with (None: it states none)."""
    hist = policy_force_history(ctx.inverse)
    return None if hist is None else ("desired" if hist == "measured" else "measured")


def _nn_other_history(ctx: VariantContext) -> dict[str, C.Controller]:
    other = _other_history(ctx)
    if other is None:
        return {}
    alt = with_force_history(ctx.inverse, other)
    cal = ctx.calibration
    return {f"g_{k}_{other}": C.NNMRC(g=g, reference_policy=ctx.reference, inverse_policy=alt,
                                      name="nn_mrc_other_history")
            for k, g in (("formula", cal.g_opt_formula), ("exact", cal.g_opt_exact))}


def _nn_tuned(ctx: VariantContext) -> dict[str, C.Controller]:
    """NN-MRC with the loop-tuned pair, at NN-MRC's gains (none without a tuned pair)."""
    if ctx.tuned_inverse is None or ctx.tuned_reference is None:
        return {}
    cal = ctx.calibration
    return {f"g_{k}": C.NNMRC(g=g, reference_policy=ctx.tuned_reference, inverse_policy=ctx.tuned_inverse,
                              name="nn_mrc_tuned")
            for k, g in (("formula", cal.g_opt_formula), ("exact", cal.g_opt_exact))}


_GAINS = ("g_formula", "g_exact")

#: every controller of the evaluation, in report order
REGISTRY: tuple[ControllerEntry, ...] = (
    ControllerEntry("uncontrolled", "Uncontrolled frame (no damper)", C.NoDamper,
                    lambda ctx: {"none": C.NoDamper(name="uncontrolled")},
                    Headline("only", selection="the bare frame: the reference of every benchmark ratio, never a "
                                               "candidate of the best passive damper")),
    ControllerEntry("passive_viscous", "Passive viscous (ideal)", C.PassiveViscous, _viscous(C.PassiveViscous),
                    Headline("harmonic", selection="lower harmonic x5 of c_formula / c_exact"),
                    record=True, random_variants=True, robustness=5, selection_rank=0),
    ControllerEntry("passive_off", "Passive-off (MR, off command)", C.ConstantCurrent, _passive_off,
                    Headline("only")),
    ControllerEntry("passive_on", "Passive-on (MR, tuned current)", C.ConstantCurrent, _passive_on,
                    Headline("sweep", selection="lowest sweep-peak x5 over the current grid"),
                    random_variants=True, robustness=4, selection_rank=1),
    ControllerEntry("mr_viscous", "Viscous with MR (inverse NN)", C.ViscousNNInverse,
                    _viscous(C.ViscousNNInverse, inverse_policy="inverse"),
                    Headline("follow", follow="passive_viscous", selection="the c of passive_viscous"),
                    record=True, selection_rank=2),
    ControllerEntry("nn_mrc", "NN-MRC", C.NNMRC,
                    _fns(C.NNMRC, amplitude=False, reference_policy="reference", inverse_policy="inverse"),
                    Headline("validation", selection="lower geometric mean of x5 over the validation excitations, "
                                                     "g_formula / g_exact"),
                    record=True, robustness=0, selection_rank=5, per_pair=True),
    ControllerEntry("nn_mrc_tuned", "NN-MRC, loop-tuned networks", C.NNMRC, _nn_tuned,
                    Headline("follow", follow="nn_mrc", selection="the g of nn_mrc (of the same network pair)"),
                    record=True, robustness=1, selection_rank=5, per_pair=True, tuned=True),
    ControllerEntry("ideal_fns", "Ideal F+NS force", C.IdealFNS, _fns(C.IdealFNS),
                    Headline("harmonic", among=_GAINS, selection="lower harmonic x5 of g_formula / g_exact"),
                    record=True, selection_rank=3),
    ControllerEntry("exact_inverse_fns", "MR + exact inverse, F+NS", C.ExactInverseFNS,
                    _fns(C.ExactInverseFNS, peak=True),
                    Headline("harmonic", among=_GAINS,
                             selection="lower harmonic x5 of g_formula / g_exact (energy amplitude estimate)"),
                    record=True, robustness=2, selection_rank=4),
    ControllerEntry("clipped_optimal", "Clipped-optimal (LQR)", C.ClippedOptimal, _clipped,
                    Headline("sweep", selection="lowest sweep-peak x5 over the LQR weights ({clip_weight} weighting)"),
                    robustness=3, selection_rank=6),
    ControllerEntry("clipped_optimal_kf", "Clipped-optimal (LQR + Kalman filter)", C.ClippedOptimalKF, _clipped_kf,
                    Headline("sweep", selection="lowest sweep-peak x5 over the LQR weights ({clip_weight} weighting), "
                                                "state from accelerometers, damper displacement and force"),
                    robustness=7, selection_rank=12),
    ControllerEntry("lyapunov", "Lyapunov (MR on/off)", C.LyapunovControl, _lyapunov,
                    Headline("only", selection="one design: Q the frame's energy"), robustness=9,
                    selection_rank=8),
    ControllerEntry("decentralised_bang_bang", "Decentralised bang-bang (MR on/off)", C.DecentralisedBangBang,
                    _switch_on_velocity(C.DecentralisedBangBang),
                    Headline("only", selection="one rule (no tuning): H(f x 'absolute damper velocity')"),
                    robustness=10, selection_rank=9),
    ControllerEntry("max_energy_dissipation", "Maximum energy dissipation (MR on/off)",
                    C.MaximumEnergyDissipation, _switch_on_velocity(C.MaximumEnergyDissipation),
                    Headline("only", selection="one rule (no tuning): H(f xdot_d)"), robustness=11,
                    selection_rank=10),
    ControllerEntry("modulated_friction", "Modulated homogeneous friction (MR on/off)",
                    C.ModulatedHomogeneousFriction, _modulated_friction,
                    Headline("sweep", selection="lowest sweep-peak x5 over g = g_F+NS and g_F+NS / 2 (formula, exact)"),
                    robustness=8, selection_rank=11),
    ControllerEntry("heaviside_fns", "Heaviside F+NS (MR on/off, no inverse)", C.HeavisideFNS, _fns(C.HeavisideFNS),
                    Headline("harmonic", among=_GAINS, selection="lower harmonic x5 of g_formula / g_exact"),
                    robustness=6, selection_rank=7),
    ControllerEntry("exact_inverse_viscous", "MR + exact inverse, viscous (diagnostic)", C.ExactInverseViscous,
                    _exact_viscous, Headline("only"), family="diagnostic"),
    ControllerEntry("fns_nn_inverse", "MR + inverse NN, ideal F+NS law (diagnostic)", C.FNSNNInverse,
                    _fns(C.FNSNNInverse, inverse_policy="inverse"), Headline("follow", follow="nn_mrc"),
                    family="diagnostic"),
    ControllerEntry("reference_exact_inverse", "MR + exact inverse, reference NN law (diagnostic)",
                    C.ReferenceNNExactInverse, _fns(C.ReferenceNNExactInverse, amplitude=False,
                                                    reference_policy="reference"),
                    Headline("follow", follow="nn_mrc"), family="diagnostic"),
    ControllerEntry("nn_mrc_other_history", "NN-MRC, inverse fed the other force history (diagnostic)", C.NNMRC,
                    _nn_other_history, Headline("follow", follow="nn_mrc"), family="diagnostic",
                    info=lambda ctx: {"force_history": _other_history(ctx)}),
)


def entries(*, family: str | None = None, include: tuple[str, ...] | list[str] = (),
            tuned: bool = False) -> tuple[ControllerEntry, ...]:
    """The evaluated entries (``evaluated``, or named in ``include``), of one ``family`` or all, in report order;
    those realised with the loop-tuned networks (``ControllerEntry.tuned``) only with ``tuned`` (or named in
    ``include``).

    Raises
    ------
    DataError
        When ``include`` names no entry.
    """
    unknown = sorted(set(include) - {e.key for e in REGISTRY})
    if unknown:
        raise DataError(f"no controller {', '.join(unknown)} in the registry; known: "
                        f"{', '.join(e.key for e in REGISTRY)}")
    return tuple(e for e in REGISTRY if ((e.evaluated and (tuned or not e.tuned)) or e.key in include)
                 and family in (None, e.family))


def entry(key: str) -> ControllerEntry:
    """The entry of result key ``key``."""
    for e in REGISTRY:
        if e.key == key:
            return e
    raise DataError(f"no controller {key!r} in the registry; known: {', '.join(e.key for e in REGISTRY)}")


def labels() -> dict[str, str]:
    """Result key -> report label, for every entry."""
    return {e.key: e.label for e in REGISTRY}

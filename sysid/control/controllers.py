"""Damper controllers for the closed loop: one interface, consumed by the numba kernel as a parameter row.

Every controller combines a **desired-force law** with a **realisation** of that force:

=====================  ==========================  ===========================================================
controller             law (desired force f_des)   realisation
=====================  ==========================  ===========================================================
NoDamper               -                           no force (the bare frame)
PassiveViscous         f = c xdot                  ideal force, continuous (a passive viscous device)
ConstantCurrent        -                           MR damper at constant current (passive-off: off level; passive-on)
ViscousNNInverse       f = c xdot                  MR damper, current from an inverse network (``mr_viscous``)
NNMRC                  f = g NN_ref(x, xdot lags)  MR damper, current from an inverse network (``nn_mrc``)
IdealFNS               F+NS                        ideal force, zero-order hold at the controller rate
ExactInverseFNS        F+NS                        MR damper, exact Bouc-Wen inverse (``exact_inverse_fns``)
ExactInverseViscous    f = c xdot                  MR damper, exact inverse (diagnostic)
FNSNNInverse           F+NS                        MR damper, inverse network (diagnostic: inverse-net error)
ClippedOptimal         f_c = -K s (LQR)            MR damper, on/off i = i_on H((f_c - f) f)  (Dyke 1996)
ClippedOptimalKF       f_c = -K xhat (LQR + KF)    as ClippedOptimal, s estimated by a Kalman filter from
                                                   accelerometers, damper displacement and force (Dyke 1996)
HeavisideFNS           F+NS                        MR damper, on/off i = i_on H((f_des - f) f), no inverse model
LyapunovControl        f_des = -B^T P s            MR damper, on/off i = i_on H(f_des f)  (Leitmann 1994)
DecentralisedBangBang  f_des = c (xdot_d + xdot_g)  MR damper, on/off i = i_on H(f_des f)  (McClamroch & Gavin 1995)
MaximumEnergyDissip.   f_des = c xdot_d            MR damper, on/off i = i_on H(f_des f)  (Jansen & Dyke 2000)
ModulatedHomog.Fric.   g |x_d(t_r)| sgn(xdot_d)    MR damper, on/off i = i_on H((f_des - f) f)  (Inaudi 1997)
=====================  ==========================  ===========================================================

:class:`ReferenceNNExactInverse` (the reference network's force through the exact inverse) is the
diagnostic that isolates the reference network, as :class:`FNSNNInverse` isolates the inverse network.

Sign convention (as in :mod:`sysid.control.structure`): ``f`` is the damper force in the damper's own
convention, positive with the damper extension rate (``f xdot > 0`` dissipates); it acts on the frame as
``-w f``. The damper motion is ``x = w^T x_floors`` (floor 1 for the reference frame).

Friction + negative stiffness (F+NS; docs/method.md section 3)::

    f_des = (g/2) (Ahat sgn(xdot) - x)

with the amplitude estimate ``Ahat`` either ``"energy"`` (default): ``sqrt(x^2 + (xdot/omega)^2)`` with
``omega`` the first natural frequency by default; or ``"peak"``: the larger of the peaks of ``|x|`` over the
previous and the current half-cycle (half-cycles split at the zero crossings of ``x``), i.e. the last local
peak of ``|x|``, raised to ``|x|`` while the motion grows beyond it. Both give ``|x| <= Ahat``, hence
``f_des xdot >= 0`` always. The ideal law sticks at each reversal (the friction force is set-valued there);
sampled at 1 kHz this shows as chatter of ``sgn(xdot)``, which makes the peak estimate, and with it the
ideal response, irregular; the energy estimate is immune, and with the formula gain reproduces
the 14 mm (ideal) and 19 mm (exact inverse) of docs/method.md section 6.

Command levels. Every current below is in the plant's command range ``[i_off, i_on]`` (the range the damper
model was identified on, :class:`~sysid.control.plant.Plant`; 0-2 A for the paper's Table 1 damper): "zero
current" means ``i_off`` and ``i_max`` defaults to ``i_on``. A controller's ``i_max`` (or constant
``current``) may be set lower, never outside the range (the loop refuses it).

Inverse realisations (docs/method.md section 2). When ``f_des`` opposes the velocity (``f_des xdot < 0``: not
dissipative, the damper cannot push) the current is ``i_off``. Otherwise

* the **inverse network** (:class:`~sysid.control.policy.MLPPolicy`, paper eq. 6: inputs
  ``|xdot(k..k-3)|, |f_des(k..k-3)|``) gives the current, clipped to ``[i_off, i_max]``; its past force lags read
  the past desired forces or, for a network prepared by :func:`~sysid.control.policy.with_force_history`
  with ``"measured"``, the past measured damper forces (lag 0 is always ``f_des``);
* the **exact inverse** solves ``force(u) = f_des`` for the effective current ``u`` in ``[i_off, i_max]`` with
  the damper's true internal state (classic model: ``alpha(u) z + c0(u) xdot = f_des`` with the true ``z``;
  Spencer model: ``c1(u) ydot(u) + k1 (x - x0) = f_des`` with the true ``z`` and internal displacement
  ``y``; both are cubics in ``u``, :func:`sysid.control.kernel.exact_inverse_current`; the smallest root,
  else the ``u`` of least force error) and commands ``i = u`` (``lag_compensation=False``, default) or, with
  ``lag_compensation=True``, the ``i`` that brings the first-order current filter to ``u`` within one
  sample, ``i = (u - u_now e^{-eta dt}) / (1 - e^{-eta dt})``, clipped to ``[i_off, i_max]``.

Clipped-optimal control (Dyke, Spencer, Sain & Carlson 1996): ``f_c = -K s`` from an LQR design on the
frame (:meth:`ClippedOptimal.lqr`), with full-state feedback of the relative floor displacements and
velocities (an idealised measurement: no Kalman filter, no noise; it bounds what LQG clipping could do),
and ``i = i_max`` (default the top of the range) when ``(f_c - f) f > 0`` (the damper force ``f`` is
measured), else ``i_off``.

The Heaviside rule (:class:`HeavisideFNS`) is the same on/off switching tracking the F+NS desired force
instead of an LQR force: ``i = i_max`` when ``(f_des - f) f > 0`` with the measured damper force ``f``, else
``i_off``; it needs no inverse model of the damper.

All controllers sample at the closed loop's controller interval (1 kHz by default) and hold their command
(zero-order hold); only :class:`PassiveViscous` acts continuously, as the passive device it models.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar, Literal

import numpy as np
import scipy.linalg as sla

from sysid._errors import DataError
from sysid.control import kernel_layout as KL
from sysid.control.policy import MLPPolicy, policy_force_history
from sysid.control.structure import ShearFrame

__all__ = [
    "AmplitudeMode",
    "ClippedOptimal",
    "ClippedOptimalKF",
    "ConstantCurrent",
    "Controller",
    "DecentralisedBangBang",
    "ExactInverseFNS",
    "ExactInverseViscous",
    "FNSNNInverse",
    "HeavisideFNS",
    "IdealFNS",
    "LyapunovControl",
    "MaximumEnergyDissipation",
    "ModulatedHomogeneousFriction",
    "NNMRC",
    "NoDamper",
    "PassiveViscous",
    "ReferenceNNExactInverse",
    "ViscousNNInverse",
]

AmplitudeMode = Literal["peak", "energy"]
_AMP = {"peak": KL.AMP_PEAK, "energy": KL.AMP_ENERGY}


def _positive(name: str, v: float, unit: str) -> float:
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise DataError(f"{name} = {v!r} {unit}: must be finite and positive")
    return v


def _require_policy(owner: str, field_name: str, policy: object) -> None:
    """A network field must hold an :class:`MLPPolicy`; the error says how to get one."""
    if not isinstance(policy, MLPPolicy):
        raise DataError(
            f"{owner}: {field_name} must be an MLPPolicy (got {type(policy).__name__}); load one with "
            f"sysid.artefacts.load_policy(folder) or policy_from_narx(model)"
        )


def _current(name: str, v: float) -> float:
    v = float(v)
    if not (math.isfinite(v) and v >= 0):
        raise DataError(f"{name} = {v!r} A: a current must be finite and >= 0")
    return v


def _limit(name: str, v: float | None) -> float | None:
    """An optional upper current limit: None (the plant's "on" level) or finite and positive."""
    return None if v is None else _positive(name, v, "A")


def _check_amp(amplitude: str, omega: float | None) -> None:
    if amplitude not in _AMP:
        raise DataError(f"amplitude = {amplitude!r}: use 'peak' (last local peak of |x|) or 'energy'")
    if omega is not None:
        _positive("omega", omega, "rad/s")


# What each controller field means to the loop, declared once: its check (returns the cleaned value, or
# None to keep it) and its kernel slot. A controller is its fields plus ``describe``; the base class
# validates and fills them, so a new field with an existing meaning needs no code.
_FIELD_CHECKS = {
    "c": lambda ctl, name, v: _positive(name, v, "N s/m"),
    "g": lambda ctl, name, v: _positive(name, v, "N/m"),
    "current": lambda ctl, name, v: _current(name, v),
    "i_max": lambda ctl, name, v: _limit(name, v),
    "inverse_policy": lambda ctl, name, v: _require_policy(ctl.name, name, v),
    "reference_policy": lambda ctl, name, v: _require_policy(ctl.name, name, v),
}
_FIELD_SLOTS = {"c": KL.P_C, "g": KL.P_G, "current": KL.P_I, "amplitude": KL.P_AMP, "omega": KL.P_OMEGA,
                "i_max": KL.P_IMAX, "lag_compensation": KL.P_LAGC, "stick_slip": KL.P_STICK}


@dataclass(frozen=True, eq=False, kw_only=True)
class Controller:
    """Base class: a desired-force law plus its realisation, as a kernel parameter row.

    Subclasses set :attr:`law`, :attr:`realisation`, :attr:`description` and declare fields; the fields with a
    known meaning (:data:`_FIELD_CHECKS`, :data:`_FIELD_SLOTS`) are checked and written to the parameter row here.
    """

    name: str = "controller"
    law: ClassVar[int] = KL.LAW_NONE
    realisation: ClassVar[int] = KL.REAL_MR_CONST
    description: ClassVar[str] = "{name}"  # :meth:`describe`'s template

    @property
    def uses_damper(self) -> bool:
        """Whether the MR damper (the Bouc-Wen model) produces the force."""
        return self.realisation >= KL.REAL_MR_CONST

    @property
    def reads_sensors(self) -> bool:
        """Whether the command depends on a measurement (False: a constant command or a passive device)."""
        if self.realisation == KL.REAL_FORCE_CONT:
            return False
        return not (self.law == KL.LAW_NONE and self.realisation in (KL.REAL_MR_CONST, KL.REAL_FORCE_ZOH))

    @property
    def inverse(self) -> MLPPolicy | None:
        """Inverse damper network, if used (the ``inverse_policy`` field)."""
        return getattr(self, "inverse_policy", None)

    @property
    def reference(self) -> MLPPolicy | None:
        """Reference (F+NS) network, if used (the ``reference_policy`` field)."""
        return getattr(self, "reference_policy", None)

    def param_row(self, omega1: float, command_range: tuple[float, float]) -> np.ndarray:
        """Kernel parameter row (length ``P_LEN``).

        Parameters
        ----------
        omega1 : float
            The frame's first natural frequency [rad/s] (default of the energy amplitude estimate).
        command_range : (float, float)
            The plant's ``(off, on)`` command levels [A or V]; ``i_max`` defaults to ``on``.

        Raises
        ------
        DataError
            When the controller's own current or limit lies outside the command range.
        """
        lo, hi = (float(c) for c in command_range)
        p = np.zeros(KL.P_LEN)
        p[KL.P_LAW] = self.law
        p[KL.P_REAL] = self.realisation
        p[KL.P_IMIN] = lo
        p[KL.P_IMAX] = hi
        p[KL.P_OMEGA] = omega1
        self._fill(p)
        tol = 1e-9 * max(abs(hi), 1.0)
        if self.uses_damper and not lo < p[KL.P_IMAX] <= hi + tol:
            raise DataError(
                f"{self.name}: i_max = {p[KL.P_IMAX]:g} lies outside the plant's command range [{lo:g}, {hi:g}] (the "
                f"range its model was identified on); leave i_max unset (the top of the range) or lower it"
            )
        if self.realisation == KL.REAL_MR_CONST and not lo - tol <= p[KL.P_I] <= hi + tol:
            raise DataError(
                f"{self.name}: constant command {p[KL.P_I]:g} lies outside the plant's command range [{lo:g}, "
                f"{hi:g}] (the range its model was identified on); choose a level inside it"
            )
        return p

    def __post_init__(self) -> None:
        """Check every known field a subclass declares (:data:`_FIELD_CHECKS`), in declaration order."""
        for f in fields(self):
            check = _FIELD_CHECKS.get(f.name)
            if check is not None:
                value = check(self, f.name, getattr(self, f.name))
                if value is not None:
                    object.__setattr__(self, f.name, value)
        if "amplitude" in self._names():
            _check_amp(self.amplitude, self.omega)

    @classmethod
    def _names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def _fill(self, p: np.ndarray) -> None:
        """Write every field with a kernel slot (:data:`_FIELD_SLOTS`) that is set; None keeps the default."""
        for name in self._names():
            slot, value = _FIELD_SLOTS.get(name), getattr(self, name)
            if slot is not None and value is not None:
                p[slot] = _AMP[value] if name == "amplitude" else float(value)

    def state_gain(self, n_floors: int) -> np.ndarray:
        """State-feedback row ``K`` (length ``2n``) of ``f_c = -K s``; zeros unless LQR."""
        return np.zeros(2 * n_floors)

    def kernel_gain(self, n_floors: int, dt: float) -> np.ndarray:
        """The kernel's gain row at the controller interval ``dt`` [s]: :meth:`state_gain`, or for an estimator-based
        law its whole layout (:func:`~sysid.control.kernel_layout.kf_row_length`)."""
        return self.state_gain(n_floors)

    def describe(self, unit: str = "A") -> str:
        """One line for reports; ``unit`` is the plant's command unit (A or V).

        Fills :attr:`description` with the controller's fields, ``unit`` and :meth:`_notes`.
        """
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return self.description.format(unit=unit, **values, **self._notes())

    def _notes(self) -> dict[str, str]:
        """Extra ``description`` fields: the realisation's remarks (empty here)."""
        return {}


@dataclass(frozen=True, eq=False, kw_only=True)
class NoDamper(Controller):
    """No damper force at all: the bare frame (for free-vibration checks and reference runs)."""

    name: str = "no_damper"
    law: ClassVar[int] = KL.LAW_NONE
    realisation: ClassVar[int] = KL.REAL_FORCE_ZOH
    description: ClassVar[str] = "no damper"


# The desired-force laws and the realisations as field groups; a concrete controller is one law plus one
# realisation (the table in the module docstring), its name and its one-line description.


@dataclass(frozen=True, eq=False, kw_only=True)
class _ViscousLaw(Controller):
    """``f_des = c xdot``; ``c`` [N s/m]."""

    c: float = 445.0
    law: ClassVar[int] = KL.LAW_VISCOUS


@dataclass(frozen=True, eq=False, kw_only=True)
class _FNSLaw(Controller):
    """The F+NS law; ``g`` [N/m], ``amplitude`` the estimate of ``Ahat``, ``omega`` its frequency [rad/s]."""

    g: float = 4425.0
    amplitude: AmplitudeMode = "energy"
    omega: float | None = None
    law: ClassVar[int] = KL.LAW_FNS


@dataclass(frozen=True, eq=False, kw_only=True)
class _ReferenceLaw(Controller):
    """``f_des = g NN_ref(x, xdot lags)``; ``reference_policy`` outputs ``f_ref / g`` [m], ``g`` [N/m]."""

    g: float = 4425.0
    reference_policy: MLPPolicy | None = None
    law: ClassVar[int] = KL.LAW_REFNN


@dataclass(frozen=True, eq=False, kw_only=True)
class _InverseNN(Controller):
    """Realised by the MR damper, current from the ``inverse_policy`` network, at most ``i_max`` [A]."""

    inverse_policy: MLPPolicy | None = None
    i_max: float | None = None
    realisation: ClassVar[int] = KL.REAL_MR_NN

    def _notes(self) -> dict[str, str]:
        """``history``: a remark when the network's past force lags read the measured force."""
        meas = policy_force_history(self.inverse_policy) == "measured"
        return {"history": ", inverse fed measured force history" if meas else ""}


@dataclass(frozen=True, eq=False, kw_only=True)
class _ExactInverse(Controller):
    """Realised by the MR damper through the exact Bouc-Wen inverse, at most ``i_max`` [A];
    ``lag_compensation`` inverts the current filter too (module docstring)."""

    i_max: float | None = None
    lag_compensation: bool = False
    realisation: ClassVar[int] = KL.REAL_MR_EXACT

    def _notes(self) -> dict[str, str]:
        """``lag``: a remark when the current filter is inverted too."""
        return {"lag": ", lag-compensated" if self.lag_compensation else ""}


@dataclass(frozen=True, eq=False, kw_only=True)
class PassiveViscous(_ViscousLaw):
    """Ideal passive viscous damper ``f = c xdot`` [N s/m], acting continuously."""

    name: str = "passive_viscous"
    realisation: ClassVar[int] = KL.REAL_FORCE_CONT
    description: ClassVar[str] = "ideal viscous f = c xdot, c = {c:.1f} N s/m"


@dataclass(frozen=True, eq=False, kw_only=True)
class ConstantCurrent(Controller):
    """MR damper at a constant commanded ``current`` [A] (passive-off at the off level, 0 A; passive-on otherwise)."""

    current: float = 0.0
    name: str = "passive_off"
    realisation: ClassVar[int] = KL.REAL_MR_CONST
    description: ClassVar[str] = "MR damper at constant {current:.3g} {unit}"


@dataclass(frozen=True, eq=False, kw_only=True)
class ViscousNNInverse(_ViscousLaw, _InverseNN):
    """MR damper tracking ``f_des = c xdot`` through an inverse network (``mr_viscous``).

    Parameters: ``c`` [N s/m]; ``inverse_policy``, the inverse damper model ``(|xdot|, |f_des|) lags -> current``;
    ``i_max`` [A], default the top of the plant's command range.
    """

    name: str = "mr_viscous"
    description: ClassVar[str] = "MR + inverse NN tracking c xdot, c = {c:.1f} N s/m{history}"


@dataclass(frozen=True, eq=False, kw_only=True)
class FNSNNInverse(_FNSLaw, _InverseNN):
    """MR damper tracking the ideal F+NS force through the inverse network (diagnostic).

    Separates the inverse network's error from the reference network's: compare with :class:`NNMRC`
    (same inverse, network reference) and :class:`ExactInverseFNS` (same law, exact inverse).
    """

    name: str = "fns_nn_inverse"
    description: ClassVar[str] = ("MR + inverse NN tracking the ideal F+NS law, g = {g:.0f} N/m, "
                                  "Ahat: {amplitude}{history}")


@dataclass(frozen=True, eq=False, kw_only=True)
class NNMRC(_ReferenceLaw, _InverseNN):
    """Neural-network model reference control (the paper's NN-MRC).

    ``f_des = g * NN_ref(x(k..), xdot(k..))`` (the reference network ``reference_policy`` outputs the
    gain-normalised force ``f_ref / g`` [m]; ``g`` [N/m]), then the inverse network ``inverse_policy`` gives the
    current, at most ``i_max`` [A] (default the top of the plant's command range).
    """

    name: str = "nn_mrc"
    description: ClassVar[str] = "NN-MRC: g = {g:.0f} N/m x reference NN -> inverse NN -> MR damper{history}"


@dataclass(frozen=True, eq=False, kw_only=True)
class IdealFNS(_FNSLaw):
    """Ideal friction + negative stiffness force, held at the controller rate.

    ``g = f_m / Ahat`` [N/m]; ``amplitude`` ``"peak"`` or ``"energy"`` (module docstring); ``omega`` the
    frequency of the ``"energy"`` estimate [rad/s], default the frame's first frequency.

    ``stick_slip`` (default True): the friction element ``(g/2) Ahat sgn(xdot)`` sticks as a real friction
    damper does: at each sample, when the force that stops the damper within the interval needs no more than the
    element's capacity ``(g/2) Ahat``, that force is held and the damper stays still; else the element slips at
    its capacity. With ``stick_slip=False`` the law's ``sgn(xdot)`` is held as it is, and at each reversal the
    held force overshoots and flips sign sample by sample (numerical chatter that shows in the accelerations).
    Without a computation delay only (with one, the law as it is).
    """

    stick_slip: bool = True
    name: str = "ideal_fns"
    realisation: ClassVar[int] = KL.REAL_FORCE_ZOH
    description: ClassVar[str] = "ideal F+NS force, g = {g:.0f} N/m, Ahat: {amplitude}{stick}"

    def _notes(self) -> dict[str, str]:
        return {"stick": ", stick-slip friction" if self.stick_slip else ", no stick phase"}


@dataclass(frozen=True, eq=False, kw_only=True)
class ExactInverseFNS(_FNSLaw, _ExactInverse):
    """MR damper driven by the exact Bouc-Wen inverse, tracking the F+NS force (fields of :class:`IdealFNS`,
    plus ``i_max`` [A] and ``lag_compensation``)."""

    name: str = "exact_inverse_fns"
    description: ClassVar[str] = ("MR + exact Bouc-Wen inverse tracking F+NS, g = {g:.0f} N/m, "
                                  "Ahat: {amplitude}{lag}")


@dataclass(frozen=True, eq=False, kw_only=True)
class ReferenceNNExactInverse(_ReferenceLaw, _ExactInverse):
    """The reference network's force realised by the exact Bouc-Wen inverse (diagnostic / validation).

    Separates the reference network from the inverse network: compare with :class:`ExactInverseFNS` (same
    realisation, ideal law) and :class:`NNMRC` (same law, inverse network).
    """

    name: str = "reference_exact_inverse"
    description: ClassVar[str] = "MR + exact Bouc-Wen inverse tracking g x reference NN, g = {g:.0f} N/m{lag}"


@dataclass(frozen=True, eq=False, kw_only=True)
class ExactInverseViscous(_ViscousLaw, _ExactInverse):
    """MR damper driven by the exact inverse, tracking ``c xdot`` (diagnostic for ``mr_viscous``)."""

    name: str = "exact_inverse_viscous"
    description: ClassVar[str] = "MR + exact Bouc-Wen inverse tracking c xdot, c = {c:.1f} N s/m{lag}"


@dataclass(frozen=True, eq=False, kw_only=True)
class _StateFeedback(Controller):
    """A full-state switching function ``f_c = -K s`` (``LAW_LQR``) switched between an off and an on level.

    ``gain`` is ``K`` [N/m, N s/m] on ``s = [x, xdot]`` (relative floor motion); ``i_max`` / ``i_min`` [A] the
    on / off levels, default the top / bottom of the plant's command range.
    """

    gain: np.ndarray = field(default_factory=lambda: np.zeros(10))
    i_max: float | None = None
    i_min: float | None = None
    law: ClassVar[int] = KL.LAW_LQR

    def __post_init__(self) -> None:
        g = np.asarray(self.gain, dtype=float).ravel()
        if not np.all(np.isfinite(g)):
            raise DataError(f"{self.name}: gain contains NaN or inf; redesign it for the frame")
        object.__setattr__(self, "gain", g)
        super().__post_init__()
        if self.i_min is not None:
            object.__setattr__(self, "i_min", _current("i_min", self.i_min))
            if self.i_max is not None and not self.i_min < self.i_max:
                raise DataError(f"{self.name}: i_min = {self.i_min:g} must lie below i_max = {self.i_max:g}")

    def _fill(self, p):
        super()._fill(p)
        if self.i_min is not None:
            lo, hi = p[KL.P_IMIN], p[KL.P_IMAX]
            if not lo - 1e-9 * max(abs(lo), 1.0) <= self.i_min < hi:
                raise DataError(f"{self.name}: i_min = {self.i_min:g} lies outside the plant's command range "
                                f"[{lo:g}, {hi:g}] (below i_max); leave it unset (the bottom of the range)")
            p[KL.P_IMIN] = self.i_min

    def state_gain(self, n_floors: int) -> np.ndarray:
        if self.gain.size != 2 * n_floors:
            raise DataError(
                f"{self.name}: gain has {self.gain.size} entries but the frame has {n_floors} floors "
                f"(need {2 * n_floors}); design it for this frame (ClippedOptimal.lqr, LyapunovControl.design)"
            )
        return self.gain

    def _levels(self, unit: str) -> str:
        """The on/off levels in words, for :meth:`describe`."""
        if self.i_max is not None and self.i_min is not None:
            return f"i in {{{self.i_min:g}, {self.i_max:g}}} {unit}"
        off = "the bottom" if self.i_min is None else f"{self.i_min:g} {unit}"
        on = "the top" if self.i_max is None else f"{self.i_max:g} {unit}"
        return f"i in {{{off}, {on}}} of the command range"


@dataclass(frozen=True, eq=False, kw_only=True)
class ClippedOptimal(_StateFeedback):
    """Clipped-optimal MR control (Dyke et al. 1996): ``i = i_max H((f_c - f) f)`` (else off), ``f_c = -K s``.

    Parameters
    ----------
    gain : array_like, shape (2n,)
        State-feedback row ``K`` [N/m, N s/m] on ``s = [x, xdot]`` (relative floor motion).
    i_max : float, optional
        The "on" current [A]; default the top of the plant's command range.
    i_min : float, optional
        The "off" current [A]; default the bottom of the plant's command range.
    r : float, optional
        Control weight the gain was designed with (for reports).
    r_reference : float, optional
        The same design's weight stated for the reference frame, when ``r`` was scaled from it for a frame of
        another mass (for reports: the variant keys name it).

    Notes
    -----
    Build the gain with :meth:`lqr`.
    """

    r: float | None = None
    r_reference: float | None = None
    name: str = "clipped_optimal"
    realisation: ClassVar[int] = KL.REAL_MR_CLIPPED

    @classmethod
    def lqr(cls, frame: ShearFrame, r: float, *, weight: Literal["energy", "top"] = "energy",
            i_max: float | None = None, i_min: float | None = None,
            name: str = "clipped_optimal", r_reference: float | None = None) -> ClippedOptimal:
        """Design ``K`` by LQR on the frame with the damper force as input.

        Minimises ``integral(s^T Q s + r f^2) dt`` for ``s' = A s + B_f f``.

        Parameters
        ----------
        frame : ShearFrame
        r : float
            Control weight [J/N^2 per s, i.e. 1/(N^2) relative to Q's energy units].
        weight : {"energy", "top"}
            ``"energy"``: ``Q = blockdiag(K, M) / 2`` (the frame's mechanical energy, relative motion);
            ``"top"``: ``Q`` weighs the top-floor displacement ``x_n^2`` times ``k_n`` plus ``1e-3`` of the
            energy (to keep the design well posed).
        i_max, i_min : float, optional
            "On" and "off" currents [A]; default the top and bottom of the plant's command range.
        r_reference : float, optional
            The weight as stated for the reference frame, when ``r`` was scaled from it (reports only).

        Returns
        -------
        ClippedOptimal
        """
        r = _positive("r", r, "")
        ss = frame.state_space()
        n = frame.n
        E = 0.5 * sla.block_diag(frame.K(), frame.M())
        if weight == "energy":
            Q = E
        elif weight == "top":
            Q = 1e-3 * E
            Q[n - 1, n - 1] += float(frame.stiffnesses[-1])
        else:
            raise DataError(f"weight = {weight!r}: use 'energy' or 'top'")
        B = ss.B_f[:, None]
        P = sla.solve_continuous_are(ss.A, B, Q, np.array([[r]]))
        K = (B.T @ P / r).ravel()
        return cls(gain=K, i_max=i_max, i_min=i_min, r=r, name=name, r_reference=r_reference)

    def _weight_text(self) -> str:
        rr = "" if self.r is None else f", r = {self.r:.3g}"
        if self.r is not None and self.r_reference is not None and not math.isclose(self.r, self.r_reference):
            rr += f" ({self.r_reference:g} on the reference frame, scaled by its mass ratio)"
        return rr

    def describe(self, unit: str = "A") -> str:
        return f"clipped-optimal (LQR full state{self._weight_text()}), {self._levels(unit)}"


@dataclass(frozen=True, eq=False, kw_only=True)
class ClippedOptimalKF(ClippedOptimal):
    """Clipped-optimal control as Dyke et al. (1996) built it: the LQR gain acts on the state *estimated* by a
    steady-state Kalman filter from the sensors a building has, not on the true state.

    Measurements: the absolute accelerations of every floor, the damper displacement ``x_d`` and the damper force
    ``f`` (which also enters the frame's model as a known input). The filter is designed for the frame's model
    with the ground acceleration as white process noise of unit intensity and independent white noise on each
    measurement: ``1 / ratio`` on the accelerations (Dyke's ``gamma = S_gg / S_vv``) and the same noise divided
    by ``omega1^4`` on the displacement (the same relative level at the first mode). Default ``ratio = 1000``:
    accelerometer noise of about 3% of the ground motion's amplitude (Dyke's 25 was stated for measurements in
    scaled volts; in SI units on accelerations it would mean sensors 20% as noisy as the ground motion, and on
    the reference case the floor-1 velocity estimate then errs by 14% RMS, against 6% at 1000). The
    continuous observer ``xhat' = A xhat + B_f f + L (y - C xhat - D f)`` is discretised with its inputs held
    over each controller interval, so the estimate at a sample uses the measurements up to the sample before.

    Parameters
    ----------
    gain : array_like, shape (2n,)
        LQR row ``K`` (as :class:`ClippedOptimal`).
    observer : array_like
        ``[Ao (row-major 2n x 2n), Bo (row-major 2n x (n + 2))]`` of the discretised observer on the inputs
        ``[f, a_1..a_n, x_d]`` (built by :meth:`design`).
    ratio : float
        The process-to-measurement noise ratio the filter was designed with (for reports).
    """

    observer: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ratio: float | None = None
    name: str = "clipped_optimal_kf"
    law: ClassVar[int] = KL.LAW_LQR_KF

    @classmethod
    def design(cls, frame: ShearFrame, r: float, dt: float, *, ratio: float = 1000.0,
               weight: Literal["energy", "top"] = "energy", i_max: float | None = None, i_min: float | None = None,
               r_reference: float | None = None, name: str = "clipped_optimal_kf") -> ClippedOptimalKF:
        """LQR gain (:meth:`ClippedOptimal.lqr`, same ``r`` and ``weight``) and the Kalman filter of the class
        docstring at the controller interval ``dt`` [s]."""
        ratio = _positive("ratio", ratio, "")
        dt = _positive("dt", dt, " s")
        base = ClippedOptimal.lqr(frame, r, weight=weight, i_max=i_max, i_min=i_min)
        ss = frame.state_space()
        n = frame.n
        A, Bf, Bg = ss.A, ss.B_f, ss.B_g
        C = np.vstack([ss.C_abs, np.concatenate([frame.w, np.zeros(n)])[None, :]])
        D = np.concatenate([ss.D_abs, [0.0]])
        w1 = float(frame.modal().omega0)
        V = np.diag(np.concatenate([np.full(n, 1.0 / ratio), [1.0 / (ratio * w1**4)]]))
        W = np.outer(Bg, Bg)
        P = sla.solve_continuous_are(A.T, C.T, W, V)
        L = P @ C.T @ np.linalg.inv(V)
        Ao_c = A - L @ C
        Bo_c = np.column_stack([Bf - L @ D, L])
        m2, nu = 2 * n, n + 2
        big = np.zeros((m2 + nu, m2 + nu))
        big[:m2, :m2], big[:m2, m2:] = Ao_c * dt, Bo_c * dt
        E = sla.expm(big)
        obs = np.concatenate([E[:m2, :m2].ravel(), E[:m2, m2:].ravel()])
        return cls(gain=base.gain, observer=obs, ratio=ratio, i_max=i_max, i_min=i_min, r=base.r,
                   r_reference=r_reference, name=name)

    def __post_init__(self) -> None:
        super().__post_init__()
        o = np.asarray(self.observer, dtype=float).ravel()
        if not np.all(np.isfinite(o)):
            raise DataError(f"{self.name}: observer contains NaN or inf; redesign it (ClippedOptimalKF.design)")
        object.__setattr__(self, "observer", o)

    def kernel_gain(self, n_floors: int, dt: float) -> np.ndarray:
        row = np.concatenate([self.state_gain(n_floors), self.observer])
        if row.size != KL.kf_row_length(n_floors):
            raise DataError(f"{self.name}: its observer was designed for another frame; redesign it for this one "
                            f"(ClippedOptimalKF.design)")
        return row

    def describe(self, unit: str = "A") -> str:
        kf = "" if self.ratio is None else f", Kalman filter gamma = {self.ratio:g}"
        return (f"clipped-optimal (LQR on the Kalman estimate from floor accelerations, damper displacement and "
                f"force{self._weight_text()}{kf}), {self._levels(unit)}")


@dataclass(frozen=True, eq=False, kw_only=True)
class HeavisideFNS(_FNSLaw):
    """MR damper switched on and off to track the F+NS force, with no inverse model (Heaviside rule).

    ``i = i_max H((f_des - f) f)``: ``i_max`` [A] (default the top of the plant's command range) when the
    measured damper force ``f`` [N] has the sign of the force still missing, ``f_des - f``, else the off level;
    ``f_des`` is the F+NS law (fields of :class:`IdealFNS`). The switching of :class:`ClippedOptimal` with the
    F+NS desired force in place of ``-K s``.
    """

    i_max: float | None = None
    name: str = "heaviside_fns"
    realisation: ClassVar[int] = KL.REAL_MR_CLIPPED
    description: ClassVar[str] = "MR on/off (Heaviside) tracking F+NS, g = {g:.0f} N/m, Ahat: {amplitude}"


# ---------------------------------------------------------------------- the semi-active baselines of the
# structural-control literature (as compared by Jansen & Dyke 2000): on/off switching on the measured force


@dataclass(frozen=True, eq=False, kw_only=True)
class _SignSwitch(Controller):
    """Realised by the MR damper switched on when the switching function ``f_des`` has the sign of the
    measured damper force: ``i = i_max H(f_des f)`` [A] (``i_max`` default the top of the command range), else
    the off level (the bottom of the range)."""

    i_max: float | None = None
    realisation: ClassVar[int] = KL.REAL_MR_SIGN


@dataclass(frozen=True, eq=False, kw_only=True)
class LyapunovControl(_StateFeedback):
    """Lyapunov control (Leitmann 1994; as compared by Jansen & Dyke 2000, J. Eng. Mech. 126(8)).

    ``i = i_max H(-s^T P B f)``, else the off level, with ``P`` the solution of the Lyapunov equation
    ``A^T P + P A = -Q`` for the frame's state matrix ``A`` (``s' = A s + B f + B_g ag``, ``s = [x, xdot]``
    relative floor motion), ``B`` the damper's input column and ``f`` [N] the measured damper force (positive
    with the damper's extension rate; it acts on the frame as ``-w f``, so ``B = [0; -M^-1 w]``). The command
    is on when it makes ``dV/dt`` of ``V = s^T P s`` most negative. In the kernel it is the full-state law
    ``f_des = -K s`` with ``K = (P B)^T``, switched by ``H(f_des f)`` (``REAL_MR_SIGN``).

    Parameters
    ----------
    gain : array_like, shape (2n,)
        ``K = (P B)^T`` [m/N x the units of ``Q``]: only its direction matters. Build it with :meth:`design`.
    i_max, i_min : float, optional
        On / off levels [A]; default the top / bottom of the plant's command range.
    weight : str, optional
        The ``Q`` the gain was designed with (for reports).
    """

    weight: str | None = None
    name: str = "lyapunov"
    realisation: ClassVar[int] = KL.REAL_MR_SIGN

    @classmethod
    def design(cls, frame: ShearFrame, *, i_max: float | None = None, i_min: float | None = None,
               name: str = "lyapunov") -> LyapunovControl:
        """``P`` from ``A^T P + P A = -Q`` with the energy weighting ``Q = blockdiag(K, M) / 2``.

        ``Q`` is the frame's vibratory energy in relative coordinates (the weighting of
        :meth:`ClippedOptimal.lqr`, ``weight="energy"``), so that every state enters in joules and the design
        has no free scale.

        Parameters
        ----------
        frame : ShearFrame
        i_max, i_min : float, optional
            On / off levels [A]; default the top / bottom of the plant's command range.
        name : str

        Returns
        -------
        LyapunovControl
        """
        ss = frame.state_space()
        Q = 0.5 * sla.block_diag(frame.K(), frame.M())
        P = sla.solve_continuous_lyapunov(ss.A.T, -Q)
        return cls(gain=P @ ss.B_f, i_max=i_max, i_min=i_min, weight="energy", name=name)

    def describe(self, unit: str = "A") -> str:
        q = "" if self.weight is None else f", Q: {self.weight}"
        return f"Lyapunov on/off (A^T P + P A = -Q{q}), {self._levels(unit)}"


@dataclass(frozen=True, eq=False, kw_only=True)
class MaximumEnergyDissipation(_ViscousLaw, _SignSwitch):
    """Maximum energy dissipation (Jansen & Dyke 2000): on while the damper dissipates, ``i = i_max H(f xdot_d)``.

    With the frame's relative vibratory energy ``V = (x^T K x + xdot^T M xdot) / 2`` as the Lyapunov function,
    ``dV/dt = -xdot^T C xdot - xdot^T M 1 ag - f xdot_d`` (``xdot_d = w^T xdot`` the damper's velocity [m/s],
    ``f`` [N] the measured damper force, positive with ``xdot_d`` when it dissipates); dropping the ground term,
    the current that makes ``dV/dt`` most negative is ``i_max`` when ``f xdot_d > 0``, else the off level. The
    rule is not "always on": after each reversal of ``xdot_d`` the MR force keeps its sign until the hysteretic
    state ``z`` turns (``f xdot_d < 0``), and there the damper is switched off so that the force that pushes
    the frame is the smallest. The switching function is ``f_des = c xdot_d`` (``c`` [N s/m] only scales it:
    the rule is the same for every ``c > 0``).
    """

    name: str = "max_energy_dissipation"
    description: ClassVar[str] = "MR on/off, on while dissipating: H(f xdot_d) (c = {c:.1f} N s/m scale only)"


@dataclass(frozen=True, eq=False, kw_only=True)
class DecentralisedBangBang(_ViscousLaw, _SignSwitch):
    """Decentralised bang-bang control (McClamroch & Gavin 1995), on/off on the damper's absolute velocity.

    The Lyapunov function is the frame's total vibratory energy with the absolute floor velocities,
    ``V = x^T K x / 2 + (xdot + 1 xdot_g)^T M (xdot + 1 xdot_g) / 2`` (``xdot_g`` the ground velocity [m/s]).
    The damper force enters ``M (xddot + 1 xddot_g) = ... - w f``, so ``dV/dt`` holds
    ``-(xdot + 1 xdot_g)^T w f`` and the on/off law that makes it most negative is
    ``i = i_max H((xdot + 1 xdot_g)^T w f)``:

    * damper between the ground and floor 1 (``w = e_1``, the reference frame): ``i = i_max H(f (xdot_1 +
      xdot_g))``, the sign of the force times floor 1's *absolute* velocity (an on/off skyhook);
    * damper between floors ``j-1`` and ``j`` (``w = e_j - e_{j-1}``, ``w^T 1 = 0``): ``i = i_max H(f (xdot_j -
      xdot_{j-1}))``, the sign of the force times the damper's velocity, i.e. :class:`MaximumEnergyDissipation`.

    With relative velocities only (the energy ``s^T blockdiag(K, M) s / 2``) both cases reduce to
    :class:`MaximumEnergyDissipation`; the ground-velocity term is what makes this law differ. The kernel forms
    ``f_des = c (xdot_d + (w^T 1) xdot_g)`` (``LAW_ABS_VISCOUS``; ``c`` [N s/m] only scales it) with the ground
    velocity integrated from the ground acceleration (trapezoid at the controller rate, from rest at t = 0; a
    noise-free channel) and switches ``H(f_des f)``.
    """

    name: str = "decentralised_bang_bang"
    law: ClassVar[int] = KL.LAW_ABS_VISCOUS
    description: ClassVar[str] = ("MR on/off on the damper's absolute velocity: H(f (xdot_d + w^T 1 xdot_g)) "
                                  "(c = {c:.1f} N s/m scale only)")


@dataclass(frozen=True, eq=False, kw_only=True)
class ModulatedHomogeneousFriction(Controller):
    """Modulated homogeneous friction (Inaudi 1997), realised by the Heaviside rule of :class:`HeavisideFNS`.

    ``f_des = g |x_d(t_r)| sgn(xdot_d)``: a friction force [N] proportional to the damper displacement at the
    last reversal ``t_r`` of the measured damper velocity (a memory; 0 before the first reversal), ``g`` [N/m].
    Realised by ``i = i_max H((f_des - f) f)`` with the measured damper force ``f`` [N] (``i_max`` [A], default
    the top of the plant's command range), else the off level. On a harmonic cycle of amplitude ``A`` the law
    dissipates ``4 g A^2``, twice the friction part of F+NS at the same ``g`` (``(g/2) A`` over ``4 A``).
    A reversal is a sign change of the sampled velocity: while the damper sticks the velocity chatters and
    refreshes the memory mid-stroke (as the sampled ideal F+NS law chatters, module docstring).
    """

    g: float = 4425.0
    i_max: float | None = None
    name: str = "modulated_friction"
    law: ClassVar[int] = KL.LAW_MHF
    realisation: ClassVar[int] = KL.REAL_MR_CLIPPED
    description: ClassVar[str] = "MR on/off (Heaviside) tracking modulated homogeneous friction, g = {g:.0f} N/m"

"""Damper calibration: Main & Krenk two-component formulas and the exact optimum from complex eigenvalues.

Two-component formulas (Main & Krenk; docs/method.md section 4)
------------------------------------------------------------
With ``omega0`` the first undamped frequency, ``omega_inf`` the first frequency with the damper locked
(``w^T x = 0``), ``u0`` the first undamped mode and ``w`` the damper connectivity::

    kappa  = (w^T u0)^2 / (u0^T M u0)                                  [1/kg]
    g_opt  = (1/|H|) (omega_inf^2 - omega0^2) / kappa                   general damper f = g H (w^T x)
    c_opt  = (omega_inf^2 - omega0^2) / (omega0 kappa)  ~ 2 (omega_inf - omega0) / kappa   (viscous)
    zeta_max ~ tan(phase(H)/2) (omega_inf - omega0) / (2 omega0)

The viscous damper is ``f = c w^T xd``, i.e. ``H = i omega`` with ``g = c``: at ``omega0`` the general formula
with ``|H| = omega0`` gives ``c_opt`` and ``tan(phase/2) = tan(45 deg) = 1``. The friction damper with negative
stiffness (F+NS, ``f = (g/2)(Ahat sgn(xd) - x)``) has the equivalent linear transfer function
``H = -1/2 + 2i/pi`` (``|H| = 0.8095``, phase 128.15 deg, ``1/|H| = 1.2353``, ``tan(phase/2) = 2.057``).

Exact optimum from complex eigenvalues
--------------------------------------
The damper is closed around the frame as a linear element and the damping ratio of mode 1 is read from the
complex eigenvalue ``lambda = -a + i b`` (``b > 0``, smallest ``|lambda|``) of the state matrix. The gain is
then maximised with a coarse logarithmic scan followed by :func:`scipy.optimize.minimize_scalar`
(bounded, on ``log g``).

* viscous: ``f = c w^T xd``.
* F+NS, ``fns_model="complex"`` (default): the rate-independent complex stiffness ``f = g H w^T x`` with
  the constant ``H`` (valid for ``e^{+i omega t}`` motion), i.e. ``K + g H w w^T`` in the state matrix.
  This is exactly the equivalent linear model of the hysteresis loop (it does not depend on frequency),
  and it reproduces the exact optimum of docs/method.md section 4, ``g = 4425 N/m``.
* F+NS, ``fns_model="iterated"``: the frequency-dependent realisation ``f = k_eq w^T x + c_eq w^T xd`` with
  ``k_eq = g Re H`` and ``c_eq = g Im H / omega``, where ``omega`` is iterated (fixed point, starting from
  ``omega0``) until it equals the damped frequency ``Im lambda`` of the resulting mode 1. For steady
  harmonic motion both models coincide; for the decaying eigen-motion the viscous part also contributes
  ``-g Im H (a/b)`` to the stiffness, so this model puts the optimum lower (about 3900 N/m here) with a
  larger apparent damping ratio.

Damping-ratio conventions. ``zeta = -Re lambda / |lambda| = a / |lambda|`` is the usual (log-decrement)
damping ratio. ``zeta_eq = eta / 2`` with ``-lambda^2 = Omega^2 (1 + i eta)``, i.e.
``zeta_eq = a b / (b^2 - a^2)``, is the loss-factor equivalent ratio that governs the resonant amplitude of
a hysteretic system. Both are increasing functions of the angle of ``lambda`` from the imaginary axis, so
they give the same optimum gain; they differ at O(zeta^2). docs/method.md's "0.113 viscous" is ``zeta`` of
the viscous optimum and its "0.227 F+NS" is ``zeta_eq`` of the F+NS optimum (``zeta`` there is 0.211);
both of its exact gains (445, 4425) and ratios are for the frame WITHOUT structural damping, the
two-component setting (``structural_damping=False``, the default). With the 0.5% structural damping
included the exact gains move by under 0.5% and the ratios by about +0.005.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from scipy.optimize import minimize_scalar

from sysid.control.structure import ShearFrame
from sysid.models.reference import H_FNS

__all__ = [
    "H_FNS",
    "Calibration",
    "DamperOptimum",
    "calibrate",
    "damping_ratio",
    "fns_equivalent",
    "g_opt_formula",
    "kappa",
    "loss_damping_ratio",
    "mode1_eigenvalue",
    "zeta_max_formula",
]

FnsModel = Literal["complex", "iterated"]


# ---------------------------------------------------------------------- formulas
def kappa(frame: ShearFrame) -> float:
    """Modal damper influence ``(w^T u0)^2 / (u0^T M u0)`` [1/kg] of mode 1 (normalisation-free)."""
    u0 = frame.modal().u0
    return float((frame.w @ u0) ** 2 / (u0 @ frame.M() @ u0))


def g_opt_formula(omega0: float, omega_inf: float, kappa: float, H: complex) -> float:
    """Main & Krenk optimal gain ``(1/|H|)(omega_inf^2 - omega0^2)/kappa``.

    Parameters
    ----------
    omega0, omega_inf : float
        Undamped and damper-locked first frequencies [rad/s].
    kappa : float
        ``(w^T u0)^2 / (u0^T M u0)`` [1/kg].
    H : complex
        Damper transfer function at ``omega0``: ``1j * omega0`` [1/s] for viscous (returns ``c_opt``
        [N s/m]), :data:`H_FNS` [-] for friction + negative stiffness (returns ``g_opt`` [N/m]).

    Returns
    -------
    float
    """
    if not omega_inf > omega0 > 0 or not kappa > 0:
        raise ValueError(
            f"need omega_inf > omega0 > 0 and kappa > 0, got omega0={omega0}, omega_inf={omega_inf}, "
            f"kappa={kappa}; compute them from the frame with calibrate(frame)"
        )
    return float((omega_inf**2 - omega0**2) / (abs(H) * kappa))


def zeta_max_formula(omega0: float, omega_inf: float, H: complex) -> float:
    """Two-component estimate of the attainable damping ratio ``tan(phase(H)/2)(omega_inf-omega0)/(2 omega0)``."""
    phase = math.atan2(H.imag, H.real)
    return float(math.tan(phase / 2.0) * (omega_inf - omega0) / (2.0 * omega0))


def fns_equivalent(g: float, omega: float, H: complex = H_FNS) -> tuple[float, float]:
    """Linear stiffness and viscous coefficient realising ``f = g H x`` at one frequency.

    Parameters
    ----------
    g : float
        Gain ``f_m / Ahat`` [N/m].
    omega : float
        Frequency at which ``i omega c_eq = i g Im H`` [rad/s].
    H : complex
        Transfer function [-], default :data:`H_FNS`.

    Returns
    -------
    k_eq : float
        ``g Re H`` [N/m] (negative for F+NS).
    c_eq : float
        ``g Im H / omega`` [N s/m].
    """
    if not omega > 0:
        raise ValueError(f"omega = {omega}: the equivalence frequency must be positive [rad/s]")
    return float(g * H.real), float(g * H.imag / omega)


def damping_ratio(lam: complex) -> float:
    """Damping ratio ``-Re lambda / |lambda|`` [-] of a complex eigenvalue."""
    return float(-lam.real / abs(lam))


def loss_damping_ratio(lam: complex) -> float:
    """Loss-factor equivalent ratio ``eta/2 = a b / (b^2 - a^2)`` [-] for ``lambda = -a + i b``.

    ``-lambda^2 = Omega^2 (1 + i eta)``; for a complex-stiffness (hysteretic) system ``eta/2`` is the ratio
    that gives the same resonant amplification as viscous damping.
    """
    a, b = -lam.real, lam.imag
    return float(a * b / (b * b - a * a))


def _mode1(A: np.ndarray) -> complex:
    ev = np.linalg.eigvals(A)
    scale = float(np.max(np.abs(ev))) or 1.0
    osc = ev[ev.imag > 1e-9 * scale]
    if osc.size == 0:
        raise ValueError("no oscillatory mode left: every eigenvalue is real (over-damped); lower the damper gain")
    return complex(osc[np.argmin(np.abs(osc))])


def mode1_eigenvalue(
    frame: ShearFrame,
    damper_stiffness: complex = 0.0,
    damper_damping: float = 0.0,
    *,
    structural_damping: bool = True,
) -> complex:
    """Complex eigenvalue ``lambda = -a + i b`` [rad/s] of mode 1 with a linear damper closed around the frame.

    Parameters
    ----------
    frame : ShearFrame
    damper_stiffness : float or complex
        ``k_d`` of ``f = k_d w^T x + c_d w^T xd`` [N/m]; complex for a rate-independent damper.
    damper_damping : float
        ``c_d`` [N s/m].
    structural_damping : bool
        Include the frame's structural damping.

    Returns
    -------
    complex
        The oscillatory eigenvalue (``b > 0``) of smallest modulus.
    """
    A = frame.state_matrix(damper_stiffness, damper_damping, structural_damping=structural_damping)
    return _mode1(A)


def _fns_iterated(
    frame: ShearFrame, g: float, H: complex, structural_damping: bool, omega_start: float
) -> tuple[complex, float, float]:
    omega = omega_start
    for _ in range(200):
        k_eq, c_eq = fns_equivalent(g, omega, H)
        lam = mode1_eigenvalue(frame, k_eq, c_eq, structural_damping=structural_damping)
        if abs(lam.imag - omega) <= 1e-12 * omega:
            return lam, k_eq, c_eq
        omega = lam.imag
    raise RuntimeError(f"the F+NS frequency iteration did not converge for g = {g:.6g} N/m; use fns_model='complex'")


# ---------------------------------------------------------------------- results
@dataclass(frozen=True)
class DamperOptimum:
    """Formula gain vs the exact eigenvalue optimum for one damper type.

    Attributes
    ----------
    model : str
        ``"viscous"``, ``"fns-complex"`` or ``"fns-iterated"``.
    gain_formula, gain_exact : float
        Two-component gain and exact optimum gain: ``c`` [N s/m] for viscous, ``g`` [N/m] for F+NS.
    zeta_formula, zeta_exact : float
        Mode-1 damping ratio ``-Re lambda/|lambda|`` [-] at the formula and at the exact gain.
    zeta_eq_formula, zeta_eq_exact : float
        Loss-factor equivalent ratio ``eta/2`` [-] at the two gains.
    lambda_formula, lambda_exact : complex
        Mode-1 eigenvalues [rad/s].
    damper_stiffness_exact : complex
        Damper stiffness of the realisation at the exact gain [N/m] (0 viscous; ``g H`` complex-stiffness;
        ``g Re H`` iterated).
    damper_damping_exact : float
        Damper viscous coefficient at the exact gain [N s/m] (``c``; 0; ``g Im H / Im lambda``).
    """

    model: str
    gain_formula: float
    gain_exact: float
    zeta_formula: float
    zeta_exact: float
    zeta_eq_formula: float
    zeta_eq_exact: float
    lambda_formula: complex
    lambda_exact: complex
    damper_stiffness_exact: complex
    damper_damping_exact: float

    @classmethod
    def from_eigenvalues(cls, model: str, gains: tuple[float, float], lambdas: tuple[complex, complex],
                         stiffness: complex, damping: float) -> DamperOptimum:
        """The optimum from its ``(formula, exact)`` gains and mode-1 eigenvalues; the ratios follow from them."""
        lf, le = lambdas
        return cls(model=model, gain_formula=gains[0], gain_exact=gains[1], zeta_formula=damping_ratio(lf),
                   zeta_exact=damping_ratio(le), zeta_eq_formula=loss_damping_ratio(lf),
                   zeta_eq_exact=loss_damping_ratio(le), lambda_formula=lf, lambda_exact=le,
                   damper_stiffness_exact=stiffness, damper_damping_exact=damping)

    @property
    def omega_exact(self) -> float:
        """Damped frequency ``Im lambda`` of mode 1 at the exact optimum [rad/s]."""
        return float(self.lambda_exact.imag)

    @property
    def formula_overestimate(self) -> float:
        """``gain_formula / gain_exact - 1`` [-]."""
        return self.gain_formula / self.gain_exact - 1.0


@dataclass(frozen=True)
class Calibration:
    """Main & Krenk calibration of a viscous and a friction + negative stiffness damper on one frame.

    Attributes
    ----------
    omega0, omega_inf : float
        First undamped and damper-locked frequencies [rad/s].
    f0_hz, f_inf_hz : float
        The same in Hz.
    kappa : float
        ``(w^T u0)^2 / (u0^T M u0)`` [1/kg].
    c_opt_formula : float
        ``(omega_inf^2 - omega0^2)/(omega0 kappa)`` [N s/m].
    c_opt_approx : float
        ``2 (omega_inf - omega0)/kappa`` [N s/m].
    g_opt_formula : float
        ``(1/|H|)(omega_inf^2 - omega0^2)/kappa`` for the F+NS ``H`` [N/m].
    H_fns : complex
        F+NS transfer function used [-].
    zeta_max_viscous_formula, zeta_max_fns_formula : float
        ``tan(phase/2)(omega_inf - omega0)/(2 omega0)`` [-].
    viscous, fns : DamperOptimum
        Exact optimum from complex eigenvalues for each damper.
    structural_damping : bool
        Whether the exact analysis included the frame's structural damping.
    fns_model : str
        ``"complex"`` or ``"iterated"`` (see the module docstring).
    """

    omega0: float
    omega_inf: float
    f0_hz: float
    f_inf_hz: float
    kappa: float
    c_opt_formula: float
    c_opt_approx: float
    g_opt_formula: float
    H_fns: complex
    zeta_max_viscous_formula: float
    zeta_max_fns_formula: float
    viscous: DamperOptimum
    fns: DamperOptimum
    structural_damping: bool
    fns_model: str

    @property
    def frequency_ratio(self) -> float:
        """``omega_inf / omega0`` [-]."""
        return self.omega_inf / self.omega0

    @property
    def abs_H_fns(self) -> float:
        """``|H|`` of the F+NS damper [-]."""
        return abs(self.H_fns)

    @property
    def phase_fns_deg(self) -> float:
        """Phase of the F+NS ``H`` [deg]."""
        return math.degrees(math.atan2(self.H_fns.imag, self.H_fns.real))

    @property
    def c_opt_exact(self) -> float:
        """Exact optimal viscous coefficient [N s/m]."""
        return self.viscous.gain_exact

    @property
    def g_opt_exact(self) -> float:
        """Exact optimal F+NS gain ``f_m / Ahat`` [N/m]."""
        return self.fns.gain_exact

    def to_dict(self) -> dict:
        """All numbers as a plain dict (complex values as ``[re, im]``)."""

        def clean(v):
            if isinstance(v, complex):
                return [v.real, v.imag]
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v

        d = clean(asdict(self))
        d.update(
            frequency_ratio=self.frequency_ratio,
            abs_H_fns=self.abs_H_fns,
            phase_fns_deg=self.phase_fns_deg,
        )
        return d

    def summary(self) -> str:
        """A plain-text table of the calibration."""
        v, f = self.viscous, self.fns
        sd = "with" if self.structural_damping else "without"
        lines = [
            "Main & Krenk calibration, mode 1",
            f"  omega0    = {self.omega0:9.4f} rad/s  (f0    = {self.f0_hz:.4f} Hz)",
            f"  omega_inf = {self.omega_inf:9.4f} rad/s  (f_inf = {self.f_inf_hz:.4f} Hz)",
            f"  omega_inf/omega0 = {self.frequency_ratio:.4f},  kappa = {self.kappa:.6g} 1/kg",
            f"  F+NS H = {self.H_fns.real:+.4f}{self.H_fns.imag:+.4f}i, |H| = {self.abs_H_fns:.4f}, "
            f"1/|H| = {1 / self.abs_H_fns:.4f}, phase = {self.phase_fns_deg:.2f} deg",
            f"Exact optimum: complex eigenvalues, {sd} structural damping, F+NS model '{self.fns_model}'",
            f"  {'damper':<8} {'unit':<5} {'formula gain':>12} {'exact gain':>11} {'over':>7} "
            f"{'zeta@form':>9} {'zeta@exact':>10} {'zeta_eq@ex':>10} {'zeta_max~':>9}",
            *(
                f"  {name:<8} {unit:<5} {o.gain_formula:12.1f} {o.gain_exact:11.1f} "
                f"{o.formula_overestimate:+7.1%} {o.zeta_formula:9.4f} {o.zeta_exact:10.4f} "
                f"{o.zeta_eq_exact:10.4f} {zmax:9.4f}"
                for name, unit, o, zmax in (
                    ("viscous", "Ns/m", v, self.zeta_max_viscous_formula),
                    ("F+NS", "N/m", f, self.zeta_max_fns_formula),
                )
            ),
            f"  (viscous approx. 2(omega_inf-omega0)/kappa = {self.c_opt_approx:.1f} Ns/m; "
            f"F+NS/viscous: zeta {f.zeta_exact / v.zeta_exact:.3f}, zeta_eq {f.zeta_eq_exact / v.zeta_eq_exact:.3f})",
        ]
        return "\n".join(lines)


# ---------------------------------------------------------------------- exact optimum
def _maximise(zeta_of_gain, g_formula: float, lo: float = 1 / 30, hi: float = 3.0) -> float:
    """Gain maximising ``zeta_of_gain`` on ``[lo, hi] * g_formula``: log scan, then bounded Brent."""
    grid = np.geomspace(lo * g_formula, hi * g_formula, 49)
    vals = np.array([_safe(zeta_of_gain, g) for g in grid])
    i = int(np.argmax(vals))
    if i in (0, grid.size - 1):
        raise RuntimeError(
            f"the damping ratio peaks at the edge of the gain range [{grid[0]:.4g}, {grid[-1]:.4g}]; "
            f"the two-component formula gain {g_formula:.4g} is far from the optimum"
        )
    res = minimize_scalar(
        lambda lg: -_safe(zeta_of_gain, math.exp(lg)),
        bounds=(math.log(grid[i - 1]), math.log(grid[i + 1])),
        method="bounded",
        options={"xatol": 1e-9},
    )
    return float(math.exp(res.x))


def _safe(fun, g: float) -> float:
    try:
        return float(fun(g))
    except (ValueError, RuntimeError):
        return -math.inf


def calibrate(
    frame: ShearFrame,
    *,
    structural_damping: bool = False,
    fns_model: FnsModel = "complex",
    H: complex = H_FNS,
) -> Calibration:
    """Calibrate a viscous and a friction + negative stiffness damper for mode 1 of ``frame``.

    Parameters
    ----------
    frame : ShearFrame
        At least 2 storeys (``omega_inf`` needs a free degree of freedom with the damper locked).
    structural_damping : bool
        Include the frame's structural damping in the exact eigenvalue analysis. Default False: the damper
        on the undamped frame, the setting of the two-component formulas and of the numbers in docs/method.md section 4.
    fns_model : {"complex", "iterated"}
        Linear realisation of the F+NS damper in the exact analysis (see the module docstring).
    H : complex
        Transfer function of the amplitude-proportional damper [-]; default :data:`H_FNS`.

    Returns
    -------
    Calibration
    """
    if fns_model not in ("complex", "iterated"):
        raise ValueError(f"fns_model = {fns_model!r}: use 'complex' or 'iterated'")
    if not H.imag > 0:
        raise ValueError(f"H = {H}: a dissipative damper needs Im H > 0")
    modes = frame.modal()
    omega0 = modes.omega0
    omega_inf = frame.locked().omega_inf
    kap = kappa(frame)
    c_formula = g_opt_formula(omega0, omega_inf, kap, 1j * omega0)
    g_formula = g_opt_formula(omega0, omega_inf, kap, H)

    def lam_visc(c: float) -> complex:
        return mode1_eigenvalue(frame, 0.0, c, structural_damping=structural_damping)

    if fns_model == "complex":

        def realise(g: float) -> tuple[complex, complex, float]:
            k = g * H
            return mode1_eigenvalue(frame, k, 0.0, structural_damping=structural_damping), k, 0.0

    else:

        def realise(g: float) -> tuple[complex, complex, float]:
            lam, k, c = _fns_iterated(frame, g, H, structural_damping, omega0)
            return lam, complex(k), c

    c_exact = _maximise(lambda c: damping_ratio(lam_visc(c)), c_formula)
    g_exact = _maximise(lambda g: damping_ratio(realise(g)[0]), g_formula)

    viscous = DamperOptimum.from_eigenvalues("viscous", (c_formula, c_exact),
                                             (lam_visc(c_formula), lam_visc(c_exact)), 0.0, c_exact)
    lf_e, k_e, c_e = realise(g_exact)
    fns = DamperOptimum.from_eigenvalues(f"fns-{fns_model}", (g_formula, g_exact), (realise(g_formula)[0], lf_e),
                                         k_e, c_e)
    return Calibration(
        omega0=omega0,
        omega_inf=omega_inf,
        f0_hz=omega0 / (2 * math.pi),
        f_inf_hz=omega_inf / (2 * math.pi),
        kappa=kap,
        c_opt_formula=c_formula,
        c_opt_approx=2.0 * (omega_inf - omega0) / kap,
        g_opt_formula=g_formula,
        H_fns=complex(H),
        zeta_max_viscous_formula=zeta_max_formula(omega0, omega_inf, 1j * omega0),
        zeta_max_fns_formula=zeta_max_formula(omega0, omega_inf, H),
        viscous=viscous,
        fns=fns,
        structural_damping=bool(structural_damping),
        fns_model=fns_model,
    )

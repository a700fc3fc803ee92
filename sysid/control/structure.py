"""Linear shear-frame structures with one damper link, for calibration and closed-loop simulation.

A shear frame of ``n`` storeys has one horizontal degree of freedom per floor: ``x[j]`` is the
displacement of floor ``j+1`` relative to the moving ground [m]. Storey ``j`` (1-based) is the column
group between floor ``j-1`` and floor ``j`` (floor 0 is the ground), with stiffness ``k[j-1]`` [N/m].

Equations of motion under base acceleration ``ag`` [m/s^2] and a damper force ``f`` [N]::

    M xdd + C xd + K x = -w f - M 1 ag

``w`` is the damper connectivity vector: the damper's extension is ``w^T x`` and its force ``f`` acts on
the structure through ``-w f`` (a dissipative viscous damper is ``f = c w^T xd`` with ``c > 0``). A damper
in storey ``j`` has ``w = e_j - e_{j-1}`` (``w = e_1`` for the damper between ground and floor 1).

In first-order form with the state ``s = [x, xd]`` (length ``2n``)::

    s' = A s + B_f f + B_g ag
    A   = [[0, I], [-M^-1 K, -M^-1 C]],   B_f = [0; -M^-1 w],   B_g = [0; -1]

and the absolute floor acceleration is the relative one plus ``ag``:
``a_abs = M^-1 (-C xd - K x - w f)``.

Structural damping is classical: stiffness-proportional ``C = a1 K`` with ``a1 = 2 zeta / omega_1`` so that
mode 1 has the damping ratio ``zeta`` (higher modes have ``zeta omega_i / omega_1``), or Rayleigh
``C = a0 M + a1 K`` with the ratio ``zeta`` at two chosen modes.

The damper-locked structure (the Main & Krenk limit ``omega_inf``) is the frame constrained by
``w^T x = 0``; it is solved in the null space of ``w^T``: ``x = N q`` with ``w^T N = 0``, ``N^T N = I``.

:func:`reference_frame` is the project's reference case (docs/method.md section 5).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg as sla

__all__ = [
    "LockedModes",
    "ModalResponse",
    "ShearFrame",
    "StateSpace",
    "reference_frame",
]

DampingKind = Literal["stiffness", "rayleigh"]


def _positive_vector(name: str, value, unit: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(
            f"{name} must be a non-empty 1-D sequence with one value per storey [{unit}], got shape "
            f"{arr.shape}; pass e.g. [5.0, 5.0, 5.0] or use ShearFrame.uniform(n, ...)"
        )
    bad = np.flatnonzero(~(np.isfinite(arr) & (arr > 0)))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name}[{i}] = {arr[i]!r} {unit}: every entry must be finite and positive; "
            f"fix the value for storey {i + 1}"
        )
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class _Modes:
    """Natural frequencies and mass-normalised mode shapes, ascending (the fields both mode sets share)."""

    omega: np.ndarray
    freq_hz: np.ndarray
    shapes: np.ndarray

    @property
    def first_omega(self) -> float:
        """First natural circular frequency [rad/s]."""
        return float(self.omega[0])

    @property
    def first_shape(self) -> np.ndarray:
        """First mass-normalised mode shape, shape (n,) [kg^-1/2] (a copy)."""
        return self.shapes[:, 0].copy()


@dataclass(frozen=True)
class ModalResponse(_Modes):
    """Undamped modes of a frame, with the classical structural damping ratios.

    Attributes
    ----------
    omega : ndarray, shape (n,)
        Natural circular frequencies, ascending [rad/s].
    freq_hz : ndarray, shape (n,)
        Natural frequencies [Hz].
    shapes : ndarray, shape (n, n)
        Mode shapes in columns, mass-normalised (``shapes.T @ M @ shapes = I``) [kg^-1/2]; the sign is
        chosen so that the largest-magnitude entry of each shape is positive.
    damping_ratios : ndarray, shape (n,)
        Modal structural damping ratios ``u_i^T C u_i / (2 omega_i)`` [-] (exact for the classical
        stiffness-proportional and Rayleigh damping built here).
    participation : ndarray, shape (n,)
        Modal participation factors for base excitation ``u_i^T M 1`` [kg^1/2].
    """

    damping_ratios: np.ndarray
    participation: np.ndarray

    omega0 = _Modes.first_omega
    u0 = _Modes.first_shape


@dataclass(frozen=True)
class LockedModes(_Modes):
    """Modes of the frame with the damper link locked (``w^T x = 0``).

    Attributes
    ----------
    omega : ndarray, shape (n-1,)
        Natural circular frequencies of the constrained frame, ascending [rad/s].
    freq_hz : ndarray, shape (n-1,)
        The same in Hz.
    shapes : ndarray, shape (n, n-1)
        Mode shapes in full floor coordinates, mass-normalised and orthogonal to ``w``
        (``w @ shapes = 0``) [kg^-1/2].
    """

    omega_inf = _Modes.first_omega  # with the damper locked
    u_inf = _Modes.first_shape


@dataclass(frozen=True)
class StateSpace:
    """First-order form ``s' = A s + B_f f + B_g ag`` of a frame under base excitation.

    ``s = [x, xd]``: relative floor displacements [m] and velocities [m/s]; ``f``: damper force on the
    structure [N] (enters as ``-w f``); ``ag``: ground acceleration [m/s^2].

    Attributes
    ----------
    A : ndarray, shape (2n, 2n)
        State matrix [1/s, 1/s^2 blocks].
    B_f : ndarray, shape (2n,)
        Damper-force input vector [m/(N s^2) in the velocity rows].
    B_g : ndarray, shape (2n,)
        Ground-acceleration input vector [-]: ``[0; -1]``.
    w : ndarray, shape (n,)
        Damper connectivity vector [-].
    C_abs : ndarray, shape (n, 2n)
        Absolute-acceleration output matrix: ``a_abs = C_abs s + D_abs f`` [1/s^2, 1/s].
    D_abs : ndarray, shape (n,)
        Absolute-acceleration feed-through of the damper force [1/kg].
    """

    A: np.ndarray
    B_f: np.ndarray
    B_g: np.ndarray
    w: np.ndarray
    C_abs: np.ndarray
    D_abs: np.ndarray

    @property
    def n(self) -> int:
        """Number of floors (degrees of freedom)."""
        return self.w.size

    def derivative(self, s, f=0.0, ag=0.0) -> np.ndarray:
        """State derivative ``A s + B_f f + B_g ag``.

        Parameters
        ----------
        s : array_like, shape (2n,) or (N, 2n)
            State(s) ``[x, xd]`` [m, m/s].
        f : float or array_like, shape (N,)
            Damper force [N].
        ag : float or array_like, shape (N,)
            Ground acceleration [m/s^2].

        Returns
        -------
        ndarray, same shape as ``s``
            ``[xd, xdd]`` [m/s, m/s^2].
        """
        s = np.asarray(s, dtype=float)
        f = np.asarray(f, dtype=float)[..., None]
        ag = np.asarray(ag, dtype=float)[..., None]
        return s @ self.A.T + f * self.B_f + ag * self.B_g

    def relative_acceleration(self, s, f=0.0, ag=0.0) -> np.ndarray:
        """Floor accelerations relative to the ground ``xdd`` [m/s^2], shape (n,) or (N, n)."""
        return self.derivative(s, f, ag)[..., self.n :]

    def absolute_acceleration(self, s, f=0.0, ag=0.0) -> np.ndarray:
        """Absolute floor accelerations ``xdd + ag`` [m/s^2], shape (n,) or (N, n)."""
        ag_arr = np.asarray(ag, dtype=float)[..., None]
        return self.relative_acceleration(s, f, ag) + ag_arr

    def damper_displacement(self, s) -> np.ndarray:
        """Damper extension ``w^T x`` [m], scalar or shape (N,)."""
        s = np.asarray(s, dtype=float)
        return s[..., : self.n] @ self.w

    def damper_velocity(self, s) -> np.ndarray:
        """Damper extension rate ``w^T xd`` [m/s], scalar or shape (N,)."""
        s = np.asarray(s, dtype=float)
        return s[..., self.n :] @ self.w


@dataclass(frozen=True, eq=False)
class ShearFrame:
    """A linear shear frame with one damper link.

    Parameters
    ----------
    masses : array_like, shape (n,)
        Floor masses, floor 1 (lowest) first [kg].
    stiffnesses : array_like, shape (n,)
        Storey stiffnesses [N/m]; entry ``j-1`` connects floor ``j-1`` (ground for ``j = 1``) to floor ``j``.
    damping_ratio : float
        Structural damping ratio [-] at mode 1 (``damping="stiffness"``) or at both ``rayleigh_modes``
        (``damping="rayleigh"``). 0 gives an undamped frame.
    damping : {"stiffness", "rayleigh"}
        Stiffness-proportional ``C = a1 K`` or Rayleigh ``C = a0 M + a1 K`` structural damping.
    rayleigh_modes : tuple of int
        The two (1-based) modes given ``damping_ratio`` under Rayleigh damping.
    damper_storey : int
        Storey holding the damper (1-based): the damper links floor ``damper_storey - 1`` (ground for 1)
        and floor ``damper_storey``.

    Notes
    -----
    Matrices are rebuilt on each call (the frames are small); the instance is immutable.
    """

    masses: np.ndarray
    stiffnesses: np.ndarray
    damping_ratio: float = 0.005
    damping: DampingKind = "stiffness"
    rayleigh_modes: tuple[int, int] = (1, 2)
    damper_storey: int = 1
    _a: tuple[float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = _positive_vector("masses", self.masses, "kg")
        k = _positive_vector("stiffnesses", self.stiffnesses, "N/m")
        if m.size != k.size:
            raise ValueError(
                f"masses has {m.size} entries but stiffnesses has {k.size}: give one floor mass and one "
                f"storey stiffness per storey"
            )
        n = m.size
        object.__setattr__(self, "masses", m)
        object.__setattr__(self, "stiffnesses", k)
        zeta = float(self.damping_ratio)
        if not (np.isfinite(zeta) and 0.0 <= zeta < 1.0):
            raise ValueError(
                f"damping_ratio = {self.damping_ratio!r}: the structural damping ratio must lie in [0, 1) "
                f"(e.g. 0.005 for 0.5%)"
            )
        object.__setattr__(self, "damping_ratio", zeta)
        if self.damping not in ("stiffness", "rayleigh"):
            raise ValueError(f"damping = {self.damping!r}: use 'stiffness' or 'rayleigh'")
        ds = self.damper_storey
        if isinstance(ds, bool) or not isinstance(ds, int | np.integer) or not 1 <= ds <= n:
            raise ValueError(
                f"damper_storey = {ds!r} is out of range for a {n}-storey frame: use an integer 1..{n} "
                f"(1 = between ground and floor 1, j = between floors j-1 and j)"
            )
        object.__setattr__(self, "damper_storey", int(ds))
        rm = tuple(self.rayleigh_modes)
        if self.damping == "rayleigh":
            if (
                len(rm) != 2
                or any(isinstance(r, bool) or not isinstance(r, int | np.integer) for r in rm)
                or not all(1 <= r <= n for r in rm)
                or rm[0] == rm[1]
            ):
                raise ValueError(
                    f"rayleigh_modes = {self.rayleigh_modes!r}: give two different mode numbers in 1..{n} "
                    f"(e.g. (1, 2)); a 1-storey frame needs damping='stiffness'"
                )
        object.__setattr__(self, "rayleigh_modes", tuple(int(r) for r in rm))
        object.__setattr__(self, "_a", self._damping_coefficients())

    # ------------------------------------------------------------------ construction
    @classmethod
    def uniform(
        cls,
        n_storeys: int,
        mass: float,
        stiffness: float,
        *,
        damping_ratio: float = 0.005,
        damping: DampingKind = "stiffness",
        rayleigh_modes: tuple[int, int] = (1, 2),
        damper_storey: int = 1,
    ) -> ShearFrame:
        """A frame with equal floor masses [kg] and storey stiffnesses [N/m]; see :class:`ShearFrame`."""
        if isinstance(n_storeys, bool) or not isinstance(n_storeys, int | np.integer) or n_storeys < 1:
            raise ValueError(f"n_storeys = {n_storeys!r}: give a positive integer number of storeys")
        return cls(
            masses=np.full(int(n_storeys), float(mass)),
            stiffnesses=np.full(int(n_storeys), float(stiffness)),
            damping_ratio=damping_ratio,
            damping=damping,
            rayleigh_modes=rayleigh_modes,
            damper_storey=damper_storey,
        )

    # ------------------------------------------------------------------ matrices
    @property
    def n(self) -> int:
        """Number of storeys (= floors = degrees of freedom)."""
        return int(self.masses.size)

    @property
    def w(self) -> np.ndarray:
        """Damper connectivity vector, shape (n,) [-]: ``e_j - e_{j-1}`` for the damper in storey ``j``."""
        w = np.zeros(self.n)
        j = self.damper_storey
        w[j - 1] = 1.0
        if j >= 2:
            w[j - 2] = -1.0
        return w

    @property
    def ones(self) -> np.ndarray:
        """Base-excitation influence vector ``1``, shape (n,) [-]."""
        return np.ones(self.n)

    def M(self) -> np.ndarray:
        """Mass matrix, shape (n, n) [kg]."""
        return np.diag(self.masses)

    def K(self) -> np.ndarray:
        """Stiffness matrix, shape (n, n) [N/m]."""
        k = self.stiffnesses
        kk = np.append(k[1:], 0.0)
        return np.diag(k + kk) - np.diag(k[1:], 1) - np.diag(k[1:], -1)

    def _undamped(self) -> tuple[np.ndarray, np.ndarray]:
        lam, U = sla.eigh(self.K(), self.M())
        return np.sqrt(np.clip(lam, 0.0, None)), U

    def _damping_coefficients(self) -> tuple[float, float]:
        zeta = self.damping_ratio
        omega, _ = self._undamped()
        if self.damping == "stiffness":
            return 0.0, float(2.0 * zeta / omega[0])
        wi, wj = omega[self.rayleigh_modes[0] - 1], omega[self.rayleigh_modes[1] - 1]
        return float(2.0 * zeta * wi * wj / (wi + wj)), float(2.0 * zeta / (wi + wj))

    @property
    def rayleigh_coefficients(self) -> tuple[float, float]:
        """``(a0, a1)`` of ``C = a0 M + a1 K`` [1/s, s] (``a0 = 0`` for stiffness-proportional damping)."""
        return self._a

    def C(self) -> np.ndarray:
        """Structural damping matrix, shape (n, n) [N s/m] (the damper is not included)."""
        a0, a1 = self._a
        return a0 * self.M() + a1 * self.K()

    # ------------------------------------------------------------------ modes
    def modal(self) -> ModalResponse:
        """Undamped modes, mass-normalised, with their structural damping ratios.

        Returns
        -------
        ModalResponse
        """
        omega, U = self._undamped()
        U = U / np.sqrt(np.einsum("ij,ij->j", U, self.M() @ U))
        idx = np.argmax(np.abs(U), axis=0)
        U = U * np.sign(U[idx, np.arange(self.n)])
        zeta = np.einsum("ij,ij->j", U, self.C() @ U) / (2.0 * omega)
        return ModalResponse(
            omega=omega,
            freq_hz=omega / (2.0 * np.pi),
            shapes=U,
            damping_ratios=zeta,
            participation=U.T @ (self.M() @ self.ones),
        )

    def locked(self) -> LockedModes:
        """Modes with the damper link locked (``w^T x = 0``), by null-space projection.

        Returns
        -------
        LockedModes
            ``.omega_inf`` is the first locked frequency [rad/s].

        Raises
        ------
        ValueError
            For a 1-storey frame: locking its only storey leaves no degree of freedom.
        """
        if self.n < 2:
            raise ValueError(
                "a 1-storey frame with its damper locked has no free degree of freedom (omega_inf is "
                "infinite); use at least 2 storeys for the locked modes and the Main & Krenk calibration"
            )
        N = sla.null_space(self.w[None, :])
        lam, V = sla.eigh(N.T @ self.K() @ N, N.T @ self.M() @ N)
        omega = np.sqrt(np.clip(lam, 0.0, None))
        U = N @ V
        U = U / np.sqrt(np.einsum("ij,ij->j", U, self.M() @ U))
        idx = np.argmax(np.abs(U), axis=0)
        U = U * np.sign(U[idx, np.arange(U.shape[1])])
        return LockedModes(omega=omega, freq_hz=omega / (2.0 * np.pi), shapes=U)

    # ------------------------------------------------------------------ first-order form
    def state_matrix(
        self,
        damper_stiffness: complex = 0.0,
        damper_damping: float = 0.0,
        *,
        structural_damping: bool = True,
    ) -> np.ndarray:
        """State matrix of the frame with a linear damper ``f = k_d w^T x + c_d w^T xd`` closed around it.

        Parameters
        ----------
        damper_stiffness : float or complex
            Damper stiffness ``k_d`` [N/m]; a complex value gives a rate-independent (hysteretic,
            complex-stiffness) damper ``f = k_d w^T x`` valid for ``e^{+i omega t}`` motion.
        damper_damping : float
            Damper viscous coefficient ``c_d`` [N s/m].
        structural_damping : bool
            Include the structural damping matrix ``C``.

        Returns
        -------
        ndarray, shape (2n, 2n)
            Real for a real ``k_d``, complex otherwise.
        """
        n = self.n
        ww = np.outer(self.w, self.w)
        Kt = self.K() + damper_stiffness * ww
        Ct = (self.C() if structural_damping else np.zeros((n, n))) + damper_damping * ww
        minv = 1.0 / self.masses
        A = np.zeros((2 * n, 2 * n), dtype=np.result_type(Kt, Ct))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -minv[:, None] * Kt
        A[n:, n:] = -minv[:, None] * Ct
        return A

    def state_space(self) -> StateSpace:
        """First-order form for base excitation with the damper force as an input.

        Returns
        -------
        StateSpace
            ``A``, ``B_f``, ``B_g`` of ``s' = A s + B_f f + B_g ag`` with ``s = [x, xd]``, and the
            absolute-acceleration output ``a_abs = C_abs s + D_abs f``.
        """
        n = self.n
        A = self.state_matrix()
        minv = 1.0 / self.masses
        B_f = np.concatenate([np.zeros(n), -minv * self.w])
        B_g = np.concatenate([np.zeros(n), -np.ones(n)])
        return StateSpace(A=A, B_f=B_f, B_g=B_g, w=self.w, C_abs=A[n:, :].copy(), D_abs=B_f[n:].copy())


def reference_frame() -> ShearFrame:
    """The project's reference case (docs/method.md section 5).

    Uniform 5-storey shear frame: floor mass 5 kg, storey stiffness 3170 N/m, 0.5% stiffness-proportional
    damping at mode 1, damper between ground and floor 1 (``w = e_1``). Then ``f1 = 1.141 Hz`` and, with
    the damper locked, ``f_inf = 1.392 Hz``.

    Returns
    -------
    ShearFrame
    """
    return ShearFrame.uniform(5, 5.0, 3170.0, damping_ratio=0.005, damping="stiffness", damper_storey=1)

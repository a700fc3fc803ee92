"""Base excitations for the closed loop: the paper's harmonic case, harmonic sweeps, broadband random.

The frame is driven by the ground acceleration ``ag(t)`` [m/s^2] (``M xdd + ... = -M 1 ag``).

Harmonic
    ``ag(t) = a sin(omega t + phase)``. The paper's case is a base *displacement* of 8.05 mm at
    6.98 rad/s (docs/method.md section 5): ``xg = X sin(omega t)`` gives ``ag = -omega^2 X sin(omega t)``,
    i.e. ``a = omega^2 X = 0.392 m/s^2`` with phase pi (:func:`paper_harmonic`).
Sweep
    Harmonic steady states at frequencies ``ratio * f1`` for ratios in ``[0.8, 1.4]`` (default 25 points,
    at least 13), all with the *same base-acceleration amplitude* as the paper's case (0.392 m/s^2): with a
    constant acceleration the inertial load ``M 1 a`` is the same at every frequency, which makes the peak of
    the response curve the fair figure of merit (a constant base displacement would weigh the high
    frequencies by ``omega^2``). ``amplitude="displacement"`` keeps 8.05 mm instead.
Random
    Kanai-Tajimi filtered white noise (Kanai 1957, Tajimi 1960): white noise ``w`` through
    ``H(s) = (2 zeta_g omega_g s + omega_g^2) / (s^2 + 2 zeta_g omega_g s + omega_g^2)``, discretised exactly
    (zero-order hold on the noise samples) at the controller rate, with a 2 s half-cosine fade in and out,
    then scaled to the requested RMS over the record. Defaults ``omega_g = 15.6 rad/s``, ``zeta_g = 0.6``
    (firm soil), a broad plateau over the frame's first two modes (7.2 and 21 rad/s), RMS 0.15 m/s^2.
    Seeded: the same seed gives the same record.
Earthquake-like
    The same filter followed by the Clough-Penzien high-pass, times a Jennings-Housner-Tsai piecewise envelope
    (rise ``t^2``, strong phase, exponential decay), scaled to a peak ground acceleration
    (:func:`earthquake_like`, :func:`earthquake_suite`, whose ground frequency is tied to the frame's).
Recorded
    A user's record (PEER ``.AT2`` or CSV, :func:`sysid.data.ground_motion.read_ground_motion`) brought to the
    controller interval by :func:`to_excitation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal

from sysid._errors import DataError

if TYPE_CHECKING:  # pragma: no cover
    from sysid.data.ground_motion import GroundMotion

__all__ = [
    "PAPER_BASE_DISPLACEMENT",
    "PAPER_OMEGA",
    "KT_FIRM_SOIL_FREQUENCY",
    "Excitation",
    "Harmonic",
    "SampledExcitation",
    "default_envelope",
    "earthquake_like",
    "earthquake_suite",
    "kanai_tajimi",
    "paper_harmonic",
    "piecewise_envelope",
    "sweep",
    "to_excitation",
]

#: the paper's harmonic base displacement amplitude [m] and frequency [rad/s] (docs/method.md section 5)
PAPER_BASE_DISPLACEMENT = 8.05e-3
PAPER_OMEGA = 6.98


class Excitation:
    """Base class of the ground-acceleration inputs."""

    name: str = "excitation"

    def acceleration(self, t) -> np.ndarray:  # pragma: no cover - overridden
        """Ground acceleration [m/s^2] at times ``t`` [s]."""
        raise NotImplementedError


@dataclass(frozen=True)
class Harmonic(Excitation):
    """Harmonic ground acceleration ``a sin(omega t + phase)``.

    Parameters
    ----------
    amplitude : float
        Acceleration amplitude ``a`` [m/s^2] (0 for free vibration from an initial state).
    omega : float
        Circular frequency [rad/s].
    phase : float
        Phase [rad].
    name : str
        Label.
    """

    amplitude: float
    omega: float
    phase: float = 0.0
    name: str = "harmonic"

    def __post_init__(self) -> None:
        a, om = float(self.amplitude), float(self.omega)
        if not (math.isfinite(a) and a >= 0):
            raise DataError(f"Harmonic amplitude = {a!r} m/s^2: must be finite and >= 0 (0: no excitation)")
        if not (math.isfinite(om) and om > 0):
            raise DataError(f"Harmonic omega = {om!r} rad/s: must be finite and positive")

    @classmethod
    def from_base_displacement(cls, displacement: float, omega: float, name: str = "harmonic") -> Harmonic:
        """Ground motion ``xg = X sin(omega t)``: ``ag = omega^2 X sin(omega t + pi)``.

        Parameters
        ----------
        displacement : float
            Base displacement amplitude ``X`` [m].
        omega : float
            [rad/s].
        """
        return cls(amplitude=omega**2 * float(displacement), omega=float(omega), phase=math.pi, name=name)

    @property
    def period(self) -> float:
        """``2 pi / omega`` [s]."""
        return 2.0 * math.pi / self.omega

    @property
    def frequency_hz(self) -> float:
        """[Hz]."""
        return self.omega / (2.0 * math.pi)

    @property
    def base_displacement(self) -> float:
        """Equivalent base displacement amplitude ``a / omega^2`` [m]."""
        return self.amplitude / self.omega**2

    def acceleration(self, t) -> np.ndarray:
        return self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float) + self.phase)


@dataclass(frozen=True, eq=False)
class SampledExcitation(Excitation):
    """Ground acceleration sampled at the controller interval, linear between samples.

    Parameters
    ----------
    ag : ndarray, shape (N,)
        Ground acceleration [m/s^2] at ``t = k dt``.
    dt : float
        Sample interval [s]; must equal the closed loop's controller interval.
    name : str
    seed : int, optional
        Seed it was generated with (for reports).
    """

    ag: np.ndarray
    dt: float
    name: str = "sampled"
    seed: int | None = None

    def __post_init__(self) -> None:
        a = np.ascontiguousarray(self.ag, dtype=np.float64).ravel()
        if a.size < 2 or not np.all(np.isfinite(a)):
            raise DataError(f"{self.name}: ag needs at least 2 finite samples (got {a.size}, or NaN/inf)")
        if not float(self.dt) > 0:
            raise DataError(f"{self.name}: dt = {self.dt}; must be positive [s]")
        object.__setattr__(self, "ag", a)
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def duration(self) -> float:
        """``(N - 1) dt`` [s]."""
        return (self.ag.size - 1) * self.dt

    @property
    def rms(self) -> float:
        """RMS of the record [m/s^2]."""
        return float(np.sqrt(np.mean(self.ag**2)))

    def acceleration(self, t) -> np.ndarray:
        tt = np.arange(self.ag.size) * self.dt
        return np.interp(np.asarray(t, dtype=float), tt, self.ag, right=0.0)


def paper_harmonic() -> Harmonic:
    """The paper's case: base displacement 8.05 mm at 6.98 rad/s (0.974 f1, 0.392 m/s^2)."""
    return Harmonic.from_base_displacement(PAPER_BASE_DISPLACEMENT, PAPER_OMEGA, name="paper_harmonic")


def sweep(omega1: float, ratios=None, *, n: int = 25, amplitude: str = "acceleration",
          accel: float | None = None) -> list[Harmonic]:
    """Harmonic excitations over ``ratio * omega1``.

    Parameters
    ----------
    omega1 : float
        First natural frequency of the frame [rad/s].
    ratios : array_like, optional
        Frequency ratios ``omega / omega1``; default ``n`` points evenly over [0.8, 1.4].
    n : int
        Number of points when ``ratios`` is not given (at least 13).
    amplitude : {"acceleration", "displacement"}
        Keep the paper's base-acceleration amplitude (default) or its base displacement 8.05 mm.
    accel : float, optional
        Acceleration amplitude [m/s^2] overriding the paper's 0.392.

    Returns
    -------
    list of Harmonic
    """
    if ratios is None:
        if n < 13:
            raise DataError(f"sweep n = {n}: use at least 13 frequencies over 0.8-1.4 f1")
        ratios = np.linspace(0.8, 1.4, n)
    ratios = np.asarray(ratios, dtype=float).ravel()
    if ratios.size == 0 or np.any(ratios <= 0):
        raise DataError("sweep ratios must be positive frequency ratios omega/omega1")
    a_paper = PAPER_OMEGA**2 * PAPER_BASE_DISPLACEMENT if accel is None else float(accel)
    out = []
    for r in ratios:
        om = float(r * omega1)
        if amplitude == "acceleration":
            out.append(Harmonic(amplitude=a_paper, omega=om, phase=math.pi, name=f"sweep_{r:.3f}"))
        elif amplitude == "displacement":
            out.append(Harmonic.from_base_displacement(PAPER_BASE_DISPLACEMENT, om, name=f"sweep_{r:.3f}"))
        else:
            raise DataError(f"amplitude = {amplitude!r}: use 'acceleration' or 'displacement'")
    return out


def _zoh_filter(num, den, dt: float, x: np.ndarray) -> np.ndarray:
    """``x`` sampled at ``dt`` [s] through the continuous filter ``num(s) / den(s)`` (zero-order hold)."""
    bd, ad, _ = signal.cont2discrete((num, den), dt, method="zoh")
    return signal.lfilter(np.ravel(bd), np.ravel(ad), x)


def _kanai_tajimi_noise(n: int, dt: float, seed: int, omega_g: float, zeta_g: float) -> np.ndarray:
    """``n`` samples of seeded unit white noise through the Kanai-Tajimi filter (module docstring), unscaled."""
    wn = np.random.default_rng(seed).standard_normal(n)
    return _zoh_filter([2.0 * zeta_g * omega_g, omega_g**2], [1.0, 2.0 * zeta_g * omega_g, omega_g**2], dt, wn)


def kanai_tajimi(duration: float, dt: float = 1e-3, *, seed: int = 0, rms: float = 0.15,
                 omega_g: float = 15.6, zeta_g: float = 0.6, fade: float = 2.0) -> SampledExcitation:
    """Kanai-Tajimi filtered white-noise ground acceleration (module docstring).

    Parameters
    ----------
    duration : float
        Record length [s].
    dt : float
        Sample interval [s] (the controller interval).
    seed : int
        Seed of :func:`numpy.random.default_rng`.
    rms : float
        RMS of the returned record [m/s^2].
    omega_g, zeta_g : float
        Ground filter frequency [rad/s] and damping ratio [-].
    fade : float
        Half-cosine fade-in and fade-out length [s].

    Returns
    -------
    SampledExcitation
    """
    if not duration > 2 * fade + dt:
        raise DataError(f"duration = {duration} s is too short for the {fade} s fades; make it longer")
    n = int(round(duration / dt)) + 1
    ag = _kanai_tajimi_noise(n, dt, seed, omega_g, zeta_g)
    t = np.arange(n) * dt
    env = np.ones(n)
    if fade > 0:
        up = t < fade
        env[up] = 0.5 * (1 - np.cos(np.pi * t[up] / fade))
        down = t > t[-1] - fade
        env[down] = 0.5 * (1 - np.cos(np.pi * (t[-1] - t[down]) / fade))
    ag *= env
    ag *= rms / np.sqrt(np.mean(ag**2))
    return SampledExcitation(ag=ag, dt=dt, name=f"kanai_tajimi_seed{seed}", seed=seed)


# ====================================================================== earthquake-like records
#: Kanai-Tajimi firm-soil ground frequency [Hz] (15.6 rad/s, as :func:`kanai_tajimi`)
KT_FIRM_SOIL_FREQUENCY = 15.6 / (2.0 * math.pi)


def piecewise_envelope(t, t1: float, t2: float, c: float) -> np.ndarray:
    """Jennings-Housner-Tsai (1968) piecewise intensity envelope [-].

    ``e(t) = (t / t1)^2`` for ``0 <= t < t1``, ``1`` for ``t1 <= t <= t2``, ``exp(-c (t - t2))`` after ``t2``
    (0 before ``t = 0``).

    Parameters
    ----------
    t : array_like
        Time [s].
    t1, t2 : float
        End of the rise and end of the strong phase [s], ``0 < t1 <= t2``.
    c : float
        Decay rate after ``t2`` [1/s], positive.

    Returns
    -------
    ndarray
        The envelope, between 0 and 1.
    """
    t1, t2, c = float(t1), float(t2), float(c)
    if not (math.isfinite(t1) and math.isfinite(t2) and 0 < t1 <= t2):
        raise DataError(f"envelope t1 = {t1!r} s, t2 = {t2!r} s: need 0 < t1 <= t2 (rise, then strong phase)")
    if not (math.isfinite(c) and c > 0):
        raise DataError(f"envelope decay c = {c!r} 1/s: must be finite and positive")
    tt = np.asarray(t, dtype=float)
    return np.where(tt < t1, (np.clip(tt, 0.0, None) / t1) ** 2,
                    np.where(tt <= t2, 1.0, np.exp(-c * np.clip(tt - t2, 0.0, None))))


def default_envelope(duration: float) -> tuple[float, float, float]:
    """The default ``(t1, t2, c)`` of :func:`earthquake_like` for a record of ``duration`` [s].

    Rise over the first 10% of the record, strong phase to 40%, then a decay that leaves 5% of the strong
    phase's amplitude at the end: ``t1 = 0.1 T``, ``t2 = 0.4 T``, ``c = ln(20) / (0.6 T)`` [s, s, 1/s]. These
    fractions are this module's choice in the Jennings-Housner-Tsai form (not values from a catalogue): they keep
    the shape whatever the record length, which the time scale of a reduced-scale frame changes.
    """
    T = float(duration)
    return 0.1 * T, 0.4 * T, math.log(20.0) / (0.6 * T)


def earthquake_like(duration: float, dt: float = 1e-3, *, seed: int = 0, pga: float = 0.6,
                    f_g: float = KT_FIRM_SOIL_FREQUENCY, zeta_g: float = 0.6, f_f: float | None = None,
                    zeta_f: float | None = None, envelope: tuple[float, float, float] | None = None,
                    name: str | None = None) -> SampledExcitation:
    """Earthquake-like ground acceleration: Clough-Penzien filtered white noise times a time envelope.

    Seeded unit white noise (:func:`numpy.random.default_rng`) goes through the Kanai-Tajimi filter (Kanai 1957,
    Tajimi 1960; the code path of :func:`kanai_tajimi`) and the Clough-Penzien high-pass
    ``s^2 / (s^2 + 2 zeta_f omega_f s + omega_f^2)`` (Clough & Penzien, *Dynamics of Structures*), which removes
    the Kanai-Tajimi spectrum's finite value at zero frequency (an unbounded ground displacement), is multiplied
    by :func:`piecewise_envelope` and scaled so that ``max |ag| = pga`` exactly.

    The one-sided spectrum of the stationary part is proportional to
    ``|H_KT(i w)|^2 |H_CP(i w)|^2``; with ``zeta_g = 0.6`` it peaks at ``0.82 omega_g``
    (``omega_p = omega_g sqrt(sqrt(1 + 8 zeta_g^2) - 1) / (2 zeta_g)``) and is broad.

    Parameters
    ----------
    duration : float
        Record length [s].
    dt : float
        Sample interval [s] (the controller interval; the loop refuses another).
    seed : int
        Noise seed: the same seed gives the same record, bit for bit.
    pga : float
        Peak ground acceleration of the record [m/s^2]. Default 0.6 m/s^2 (0.061 g): the peaks of the five
        120 s, 0.15 m/s^2 RMS Kanai-Tajimi records of docs/method.md (seeds 0-4) are 0.56-0.69 m/s^2, so the
        two random excitations load the damper alike; pass the level you study.
    f_g : float
        Kanai-Tajimi ground frequency [Hz] (``omega_g = 2 pi f_g``). Default 2.48 Hz (15.6 rad/s), the firm-soil
        value used with the Kanai-Tajimi model, which is a *prototype* value: for a reduced-scale frame with
        similitude time scale ``lambda_t`` use ``f_g / lambda_t``, or choose ``f_g`` relative to the frame's first
        frequency (:func:`earthquake_suite` takes ``omega1`` and a ratio).
    zeta_g : float
        Kanai-Tajimi ground damping ratio [-]. Default 0.6 (firm soil, as :func:`kanai_tajimi`).
    f_f, zeta_f : float, optional
        Clough-Penzien high-pass frequency [Hz] and damping ratio [-]. Defaults ``f_f = 0.1 f_g`` and
        ``zeta_f = zeta_g``, a common choice in the literature; ``f_f = 0`` gives the plain Kanai-Tajimi filter.
    envelope : (float, float, float), optional
        ``(t1, t2, c)`` of :func:`piecewise_envelope` [s, s, 1/s]; default :func:`default_envelope`.
    name : str, optional
        Label; default ``earthquake_pga{pga}_seed{seed}``.

    Returns
    -------
    SampledExcitation
        Starts at 0 (the envelope does); ``seed`` recorded.
    """
    duration, dt, pga, f_g, zeta_g = float(duration), float(dt), float(pga), float(f_g), float(zeta_g)
    if not (math.isfinite(dt) and dt > 0):
        raise DataError(f"earthquake_like dt = {dt!r} s: must be positive")
    if not (math.isfinite(duration) and duration >= 10 * dt):
        raise DataError(f"earthquake_like duration = {duration!r} s: give at least 10 samples ({10 * dt:g} s)")
    if not (math.isfinite(pga) and pga > 0):
        raise DataError(f"earthquake_like pga = {pga!r} m/s^2: must be finite and positive")
    if not (math.isfinite(f_g) and 0 < f_g < 0.5 / dt):
        raise DataError(f"earthquake_like f_g = {f_g!r} Hz: must lie in (0, {0.5 / dt:g}) Hz (the Nyquist "
                        f"frequency of dt = {dt:g} s)")
    if not (math.isfinite(zeta_g) and zeta_g > 0):
        raise DataError(f"earthquake_like zeta_g = {zeta_g!r}: must be positive")
    f_f = 0.1 * f_g if f_f is None else float(f_f)
    zeta_f = zeta_g if zeta_f is None else float(zeta_f)
    if not (math.isfinite(f_f) and 0 <= f_f < f_g) or not (math.isfinite(zeta_f) and zeta_f > 0):
        raise DataError(f"earthquake_like f_f = {f_f!r} Hz, zeta_f = {zeta_f!r}: need 0 <= f_f < f_g and "
                        "zeta_f > 0 (f_f = 0: no Clough-Penzien high-pass)")
    t1, t2, c = default_envelope(duration) if envelope is None else envelope
    n = int(round(duration / dt)) + 1
    om_g, om_f = 2.0 * math.pi * f_g, 2.0 * math.pi * f_f
    ag = _kanai_tajimi_noise(n, dt, seed, om_g, zeta_g)
    if om_f > 0:
        ag = _zoh_filter([1.0, 0.0, 0.0], [1.0, 2.0 * zeta_f * om_f, om_f**2], dt, ag)
    ag = ag * piecewise_envelope(np.arange(n) * dt, t1, t2, c)
    ag *= pga / np.max(np.abs(ag))
    return SampledExcitation(ag=ag, dt=dt, name=name or f"earthquake_pga{pga:g}_seed{seed}", seed=seed)


def earthquake_suite(omega1: float, pgas, seeds, *, ratio: float = 1.0, duration: float = 30.0,
                     dt: float = 1e-3, zeta_g: float = 0.6,
                     envelope: tuple[float, float, float] | None = None) -> list[SampledExcitation]:
    """Earthquake-like records for a frame: every PGA with every seed, the ground frequency tied to the frame.

    Parameters
    ----------
    omega1 : float
        First natural frequency of the frame [rad/s].
    pgas : iterable of float
        Peak ground accelerations [m/s^2].
    seeds : iterable of int
        Noise seeds.
    ratio : float
        ``omega_g / omega1`` [-]. Default 1: the records' dominant band on the frame's first mode, the demanding
        case for a reduced-scale frame whatever its size (at full scale a firm-soil 15.6 rad/s against a
        five-storey building's first mode is a ratio of about 1.2 to 2.5; pass it to study that).
    duration, dt, zeta_g, envelope
        As :func:`earthquake_like` [s, s, -, (s, s, 1/s)].

    Returns
    -------
    list of SampledExcitation
        Ordered by PGA, then seed; named ``earthquake_pga{pga}_seed{seed}`` (PGA in m/s^2).
    """
    if not (math.isfinite(float(omega1)) and omega1 > 0) or not (math.isfinite(float(ratio)) and ratio > 0):
        raise DataError(f"earthquake_suite omega1 = {omega1!r} rad/s, ratio = {ratio!r}: both must be positive")
    f_g = float(ratio) * float(omega1) / (2.0 * math.pi)
    return [earthquake_like(duration, dt, seed=int(s), pga=float(p), f_g=f_g, zeta_g=zeta_g, envelope=envelope)
            for p in pgas for s in seeds]


# ====================================================================== recorded ground motion
def to_excitation(gm: GroundMotion, dt_loop: float, *, tail: float = 0.0) -> SampledExcitation:
    """A ground-motion record as the closed loop's excitation, at the loop's controller interval.

    Parameters
    ----------
    gm : GroundMotion
        From :func:`sysid.data.ground_motion.read_ground_motion` (anything with ``ag`` [m/s^2], ``dt`` [s] and
        ``name``).
    dt_loop : float
        The loop's controller interval [s].
    tail : float
        Seconds of zero acceleration appended after the record (free vibration after the shaking) [s].

    Returns
    -------
    SampledExcitation
        ``ag`` at ``t = k dt_loop`` for ``k dt_loop <= (N - 1) dt``: the record's own samples when the intervals
        agree (to 1e-9 relative, the loop's own check), else its linear interpolation, the same interpolation the
        loop uses between samples. Upsampling (a 200 Hz record, a 1 kHz loop) adds no error beyond the record's
        own linear interpolation; downsampling interpolates without an anti-alias filter, so content above
        ``1 / (2 dt_loop)`` folds (for records sampled faster than the loop, low-pass them first).
    """
    dt_loop, tail = float(dt_loop), float(tail)
    if not (math.isfinite(dt_loop) and dt_loop > 0):
        raise DataError(f"{gm.name}: dt_loop = {dt_loop!r} s; must be positive (the controller interval)")
    if not (math.isfinite(tail) and tail >= 0):
        raise DataError(f"{gm.name}: tail = {tail!r} s; must be >= 0")
    ag = np.asarray(gm.ag, dtype=float)
    dt = float(gm.dt)
    if abs(dt - dt_loop) <= 1e-9 * dt_loop:
        out = ag.copy()
    else:
        duration = (ag.size - 1) * dt
        n = int(math.floor(duration / dt_loop * (1 + 1e-12))) + 1
        out = np.interp(np.arange(n) * dt_loop, np.arange(ag.size) * dt, ag)
    if tail > 0:
        out = np.concatenate([out, np.zeros(int(round(tail / dt_loop)))])
    return SampledExcitation(ag=out, dt=dt_loop, name=gm.name)

"""What stands between the controller and an ideal loop: sensor noise, computation delay and the current driver.

The nominal closed loop (:mod:`sysid.control.simulate`) samples perfect sensors, applies each command at the
sample it was computed and drives the damper's current filter with the command itself. An
:class:`Imperfections` attached to a :class:`~sysid.control.simulate.Scenario` relaxes each of these
(:mod:`sysid.control.kernel` implements them; the default reproduces the nominal loop bit for bit):

Sensor noise
    White Gaussian noise at the controller rate on every channel a controller reads: the damper displacement
    ``x`` [m], velocity ``v`` [m/s] and the measured damper force ``f`` [N], and, for a full-state law
    (clipped-optimal's LQR, Lyapunov control), each floor displacement and velocity, or for the Kalman-filter
    clipped-optimal each floor's accelerometer [m/s^2]. Standard deviations are absolute;
    :meth:`Imperfections.relative` sets them to a fraction of each channel's RMS in a nominal run
    (:attr:`~sysid.control.simulate.ScenarioResult.channel_rms`). Seeded: the same seed gives the same noise
    on any machine and thread count.
Computation delay
    ``delay = d`` controller samples: the command computed at sample ``k`` is applied from sample ``k + d``
    (the off level, or no force, before the first ``d`` samples). The passive viscous device has no command
    and is not delayed.
Current driver
    A first-order lag of corner frequency ``driver_hz`` between the command and the damper's own current
    filter (``i_d' = -2 pi driver_hz (i_d - i)``, then ``u' = -eta (u - i_d)``); ``inf``: the ideal driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sysid._errors import DataError
from sysid.control.kernel_layout import IM_DELAY, IM_DRIVER, IM_LEN, IM_SEED, MS_F, MS_STATE, MS_VD, MS_XD, N_MS_FIXED

__all__ = ["MAX_DELAY", "Imperfections"]

#: largest computation delay accepted [controller samples]
MAX_DELAY = 10_000
_SEED_LIMIT = 2**53  # the seed travels as a float64 in the kernel's imperfection row


# a validation helper and a frozen dataclass with its numpydoc header: the same boilerplate as
# control/policy.py (duplicates), different fields
def _std(name: str, v: float, unit: str) -> float:
    v = float(v)
    if not (math.isfinite(v) and v >= 0):
        raise DataError(f"{name} = {v!r} {unit}: a noise standard deviation must be finite and >= 0 (0: none)")
    return v


@dataclass(frozen=True)
class Imperfections:
    """Sensor noise, computation delay and driver lag of one scenario (module docstring).

    Parameters
    ----------
    noise_x : float
        Standard deviation of the damper-displacement measurement [m].
    noise_v : float
        Standard deviation of the damper-velocity measurement [m/s].
    noise_f : float
        Standard deviation of the damper-force measurement [N].
    noise_states : tuple of float
        Standard deviations of the ``2n`` further channels: for a full-state law the floor displacements [m],
        then the floor velocities [m/s]; for the Kalman-filter law the last ``n`` are the floors'
        accelerometers [m/s^2] (the first ``n`` unread); empty: none.
    delay : int
        Computation delay [controller samples].
    driver_hz : float
        Corner frequency of the current driver [Hz]; ``inf``: ideal.
    seed : int
        Seed of the noise (0 <= seed < 2^53).
    """

    noise_x: float = 0.0
    noise_v: float = 0.0
    noise_f: float = 0.0
    noise_states: tuple[float, ...] = field(default=())
    delay: int = 0
    driver_hz: float = math.inf
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "noise_x", _std("noise_x", self.noise_x, "m"))
        object.__setattr__(self, "noise_v", _std("noise_v", self.noise_v, "m/s"))
        object.__setattr__(self, "noise_f", _std("noise_f", self.noise_f, "N"))
        object.__setattr__(self, "noise_states",
                           tuple(_std(f"noise_states[{j}]", v, "m or m/s") for j, v in enumerate(self.noise_states)))
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or not 0 <= int(d) <= MAX_DELAY:
            raise DataError(f"delay = {d!r}: give a whole number of controller samples in 0..{MAX_DELAY}")
        object.__setattr__(self, "delay", int(d))
        hz = float(self.driver_hz)
        if not hz > 0 or math.isnan(hz):
            raise DataError(f"driver_hz = {self.driver_hz!r}: the driver's corner frequency must be positive [Hz] "
                            f"(inf: an ideal driver)")
        object.__setattr__(self, "driver_hz", hz)
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 0 <= int(s) < _SEED_LIMIT:
            raise DataError(f"seed = {s!r}: the noise seed must be an integer in 0..2^53-1")
        object.__setattr__(self, "seed", int(s))

    @classmethod
    def relative(cls, level: float, channel_rms: np.ndarray, *, delay: int = 0, driver_hz: float = math.inf,
                 seed: int = 0) -> Imperfections:
        """Noise of ``level`` (e.g. 0.02) times each channel's RMS in a nominal run.

        Parameters
        ----------
        level : float
            Noise standard deviation as a fraction of the channel's RMS [-].
        channel_rms : ndarray, shape (3 + 2n,)
            :attr:`~sysid.control.simulate.ScenarioResult.channel_rms` of the nominal run.
        delay, driver_hz, seed
            As in the class.
        """
        level = float(level)
        if not (math.isfinite(level) and level >= 0):
            raise DataError(f"noise level = {level!r}: a fraction of the channel RMS, finite and >= 0")
        r = np.asarray(channel_rms, dtype=float).ravel()
        if r.size < N_MS_FIXED + 2 or (r.size - N_MS_FIXED) % 2 or not np.all(np.isfinite(r)):
            raise DataError(f"channel_rms has {r.size} entries; pass a ScenarioResult.channel_rms (3 + 2n finite "
                            f"values)")
        s = level * r
        return cls(noise_x=s[MS_XD], noise_v=s[MS_VD], noise_f=s[MS_F], noise_states=tuple(s[MS_STATE:]),
                   delay=delay, driver_hz=driver_hz, seed=seed)

    @property
    def noisy(self) -> bool:
        """Whether any channel is noisy."""
        return self.noise_x > 0 or self.noise_v > 0 or self.noise_f > 0 or any(v > 0 for v in self.noise_states)

    @property
    def ideal(self) -> bool:
        """No noise, no delay, ideal driver: the nominal loop."""
        return not self.noisy and self.delay == 0 and math.isinf(self.driver_hz)

    def noise_row(self, n_floors: int) -> np.ndarray:
        """Kernel noise row (``MS_*`` layout, length ``3 + 2n``) [m, m/s, N, then the further channels]."""
        row = np.zeros(N_MS_FIXED + 2 * n_floors)
        row[MS_XD], row[MS_VD], row[MS_F] = self.noise_x, self.noise_v, self.noise_f
        if self.noise_states:
            if len(self.noise_states) != 2 * n_floors:
                raise DataError(f"noise_states has {len(self.noise_states)} entries but the frame has {n_floors} "
                                f"floors: give {2 * n_floors} (displacements, then velocities) or none")
            row[MS_STATE:] = self.noise_states
        return row

    def row(self) -> np.ndarray:
        """Kernel imperfection row (``IM_*`` layout)."""
        r = np.zeros(IM_LEN)
        r[IM_DELAY] = self.delay
        r[IM_DRIVER] = 2.0 * math.pi * self.driver_hz if math.isfinite(self.driver_hz) else math.inf
        r[IM_SEED] = float(self.seed)
        return r

    def describe(self) -> str:
        """One line for reports."""
        parts = []
        if self.noisy:
            parts.append(f"noise std x {self.noise_x:.3g} m, v {self.noise_v:.3g} m/s, f {self.noise_f:.3g} N"
                         + (" (+ full-state channels)" if any(v > 0 for v in self.noise_states) else "")
                         + f", seed {self.seed}")
        if self.delay:
            parts.append(f"delay {self.delay} samples")
        if math.isfinite(self.driver_hz):
            parts.append(f"driver {self.driver_hz:g} Hz")
        return "; ".join(parts) if parts else "ideal sensors, no delay, ideal driver"

"""The reference damper: ideal friction with negative stiffness (F+NS), and its training motion.

Ideal law for damper motion of amplitude ``Ahat`` (paper section 3.2, docs/method.md section 3)::

    f_ref = (g / 2) (Ahat sgn(xdot) - x)        peak force f_m = g Ahat,   f_ref xdot >= 0

The force is the force the damper exerts *against* the motion (positive with ``xdot``), the sign
convention of the damper models. Its equivalent linear transfer function is ``H = -1/2 + 2i/pi``
(``|H| = 0.8095``, phase 128.15 deg). The reference network learns the gain-normalised force
``f_ref / g = (Ahat sgn(xdot) - x) / 2`` [m], so one network serves every calibrated gain ``g``.

This module is the one definition of the law: :func:`fns_normalised` (numpy, used for the reference
network's training targets, the calibration's :data:`H_FNS` and the closed-loop law checks) and
:func:`fns_normalised_scalar` (the same expression compiled with numba for the closed-loop kernel,
:mod:`sysid.control.kernel`), with the energy amplitude estimate ``Ahat = sqrt(x^2 + (xdot/omega)^2)``
likewise as :func:`energy_amplitude` / :func:`energy_amplitude_scalar`. The two versions evaluate the same
floating-point operations in the same order, so they agree exactly (tested).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "H_FNS",
    "energy_amplitude",
    "energy_amplitude_scalar",
    "fns_force",
    "fns_law",
    "fns_normalised",
    "fns_normalised_scalar",
    "harmonic_motion",
    "modulated_motion",
    "peak_amplitude",
]

#: Equivalent linear transfer function of the F+NS law [-]: over one harmonic cycle ``x = Ahat sin(theta)``
#: the law's first Fourier component is ``(g/2)(-x + (4/pi) Ahat cos(theta))`` (friction ``(g/2) Ahat sgn``
#: has the fundamental ``(4/pi)(g/2) Ahat``), i.e. ``f = g H x`` with ``H = -1/2 + 2i/pi``.
H_FNS: complex = complex(-0.5, 2.0 / math.pi)


def fns_normalised(x, xdot, amplitude) -> np.ndarray:
    """Gain-normalised F+NS force ``(Ahat sgn(xdot) - x) / 2`` [m].

    Parameters
    ----------
    x, xdot : array_like
        Damper displacement [m] and velocity [m/s].
    amplitude : array_like or float
        Amplitude estimate ``Ahat`` [m].
    """
    x = np.asarray(x, dtype=float)
    return 0.5 * (np.asarray(amplitude, dtype=float) * np.sign(xdot) - x)


@nb.njit(cache=True, inline="always")
def fns_normalised_scalar(x, xdot, amplitude):
    """:func:`fns_normalised` for one sample (compiled; ``sgn(0) = 0`` as :func:`numpy.sign`) [m]."""
    sg = 1.0 if xdot > 0.0 else (-1.0 if xdot < 0.0 else 0.0)
    return 0.5 * (amplitude * sg - x)


def fns_law(x, xdot, omega: float) -> np.ndarray:
    """The F+NS law as the loop realises it: :func:`fns_normalised` with the energy amplitude
    :func:`energy_amplitude` at ``omega`` [rad/s] (the frame's first mode) [m].

    The one law of the toolkit: the reference network's training target, the force the exact-inverse and ideal
    F+NS controllers track, the law deviation of the closed-loop checks and the card's frequency table.
    """
    return fns_normalised(x, xdot, energy_amplitude(x, xdot, omega))


def fns_force(x, xdot, amplitude, g: float) -> np.ndarray:
    """F+NS damper force [N] for gain ``g`` [N/m]; see :func:`fns_normalised`."""
    return g * fns_normalised(x, xdot, amplitude)


def energy_amplitude(x, xdot, omega: float) -> np.ndarray:
    """Energy amplitude estimate ``Ahat = sqrt(x^2 + (xdot/omega)^2)`` [m] (``omega`` [rad/s]).

    Exact for harmonic motion at ``omega``; always ``>= |x|``, so the F+NS force stays dissipative.
    """
    x = np.asarray(x, dtype=float)
    r = np.asarray(xdot, dtype=float) / omega
    return np.sqrt(x * x + r * r)


@nb.njit(cache=True, inline="always")
def energy_amplitude_scalar(x, xdot, omega):
    """:func:`energy_amplitude` for one sample (compiled) [m]."""
    r = xdot / omega
    return math.sqrt(x * x + r * r)


def peak_amplitude(x, floor: float = 0.0) -> np.ndarray:
    """Causal amplitude estimate: the last local peak of ``|x|`` (held until the next one) [m].

    Before the first peak the running maximum of ``|x|`` is used; ``floor`` is a lower bound.
    """
    ax = np.abs(np.asarray(x, dtype=float))
    out = np.empty_like(ax)
    cur = floor
    run = 0.0
    seen = False
    for k in range(ax.size):
        run = max(run, ax[k])
        if k >= 2 and ax[k - 1] >= ax[k - 2] and ax[k - 1] > ax[k]:
            cur = max(ax[k - 1], floor)
            seen = True
        out[k] = cur if seen else max(run, floor)
    return out


def harmonic_motion(amplitude: float, frequency: float, fs: float = 1000.0, cycles: float = 3.0,
                    phase: float = 0.0) -> dict[str, np.ndarray]:
    """Harmonic damper motion with its ideal normalised F+NS force.

    Returns a dict with ``t`` [s], ``x`` [m], ``v`` [m/s], ``f`` (= f_ref / g [m]) and ``A`` [m].
    """
    n = int(round(cycles / frequency * fs))
    t = np.arange(n) / fs
    w = 2 * np.pi * frequency
    x = amplitude * np.sin(w * t + phase)
    v = amplitude * w * np.cos(w * t + phase)
    return {"t": t, "x": x, "v": v, "f": fns_normalised(x, v, amplitude), "A": np.full(n, amplitude)}


def modulated_motion(amplitude: float, frequency: float, mod_frequency: float, depth: float = 0.5,
                     fs: float = 1000.0, duration: float = 20.0, seed: int = 0) -> dict[str, np.ndarray]:
    """Amplitude-modulated motion ``x = A (1 + d sin(W t)) sin(w t)`` (independent verification data).

    The target uses the instantaneous envelope as ``Ahat``.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    w, W = 2 * np.pi * frequency, 2 * np.pi * mod_frequency
    ph = rng.uniform(0, 2 * np.pi)
    env = amplitude * (1 + depth * np.sin(W * t + ph))
    denv = amplitude * depth * W * np.cos(W * t + ph)
    x = env * np.sin(w * t)
    v = denv * np.sin(w * t) + env * w * np.cos(w * t)
    return {"t": t, "x": x, "v": v, "f": fns_normalised(x, v, env), "A": env}

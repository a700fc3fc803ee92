"""Plants around an identified damper: draws from its card's parameter covariance, and a stated drift.

The closed loop's controllers are built for a damper model (the Bouc-Wen card); the damper in the frame is
never exactly that model. Two families of plants stand for the difference (:class:`~sysid.control.simulate.Scenario`
``plant``; the controllers keep the model):

Identification uncertainty (:class:`CardCovariance`)
    A Bouc-Wen card (``python -m sysid.fit bouc-wen``) holds each fit parameter with its standard error
    ``stderr`` and the AR(1)-inflated ``stderr_autocorr`` (the residuals of a damper fit are correlated in
    time, which the plain error ignores), and the correlation matrix of the free parameters. The fit
    parameters are those of the card's parameterisation (:mod:`sysid.identification.parameterisation`: the
    yield force at Chebyshev nodes of the current, the viscous coefficient at its nodes, the inverse pre-yield
    displacement ``kz``, the loop shape ``q``, ``eta``; the Spencer model adds ``c1``, ``k0``, ``k1``, ``F0``,
    ``e``), where the estimate is close to Gaussian and the correlations are moderate; the simulator's own
    coefficients are a nonlinear map of them. A draw is ``theta ~ N(theta_0, D R D)`` (``D`` the standard errors,
    ``stderr_autocorr`` where the card has it, else ``stderr``; ``R`` the correlation matrix; parameters without
    a standard error, held or at a bound, stay at their value), clipped to the card's parameter bounds, and
    mapped to a simulator vector by the parameterisation. ``theta_0`` is the card's estimate, or, for a plant
    that is not the card's own model (the paper's Table 1 damper with the covariance of a fit to data it
    generated), that plant's own fit parameters in the card's parameterisation (solved from its simulator
    vector), so the draws spread around the plant with the card's uncertainty.
Drift (:func:`drift_plant`, :func:`draw_drift`)
    What identification cannot see: a damper whose properties move after the test (temperature, wear) by a
    stated amount. The yield force (``alpha(u)``, every current) and the viscous terms (``c0(u)``, and ``c1(u)``
    of the Spencer model) are scaled by independent factors uniform in ``[1 - r, 1 + r]`` (default
    ``r = 0.2``) and the current filter's ``eta`` by ``2^U(-1, 1)`` (between halved and doubled;
    a damper without a filter keeps none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.identification.bouc_wen_card import CardCovariance, card_covariance
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["CardCovariance", "DriftFactors", "card_covariance", "draw_drift", "drift_plant"]

@dataclass(frozen=True)
class DriftFactors:
    """Scale factors of a drifted damper: yield force, viscous terms and the current filter's eta [-]."""

    yield_force: float = 1.0
    viscous: float = 1.0
    eta: float = 1.0


def drift_plant(model: ClassicBoucWen | SpencerBoucWen, factors: DriftFactors) -> ClassicBoucWen | SpencerBoucWen:
    """The damper with its yield force, viscous terms and eta scaled (module docstring)."""
    fy, fv, fe = factors.yield_force, factors.viscous, factors.eta
    for nm, v in (("yield_force", fy), ("viscous", fv), ("eta", fe)):
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"drift factor {nm} = {v!r}: must be finite and positive")
    kw: dict[str, float] = {k: getattr(model, k) * fy for k in ("aa", "ab", "ac", "ad") if hasattr(model, k)}
    kw.update({k: getattr(model, k) * fv for k in ("c0a", "c0b", "c1a", "c1b") if hasattr(model, k)})
    kw["eta"] = model.eta * fe if math.isfinite(model.eta) else model.eta
    return replace(model, **kw)


def draw_drift(model: ClassicBoucWen | SpencerBoucWen, n: int, rng: np.random.Generator, *, yield_range: float = 0.2,
               viscous_range: float = 0.2, eta_factor: float = 2.0) -> list[tuple[Any, DriftFactors]]:
    """``n`` drifted plants: yield and viscous factors uniform in ``[1 - r, 1 + r]``, eta times
    ``eta_factor^U(-1, 1)`` (module docstring). Returns ``(plant, factors)`` pairs."""
    for nm, r in (("yield_range", yield_range), ("viscous_range", viscous_range)):
        if not 0 <= r < 1:
            raise DataError(f"{nm} = {r!r}: a relative drift in [0, 1)")
    if not eta_factor >= 1:
        raise DataError(f"eta_factor = {eta_factor!r}: the largest factor on eta, >= 1")
    u = rng.uniform(-1.0, 1.0, size=(int(n), 3))
    out = []
    for a, b, c in u:
        f = DriftFactors(1.0 + yield_range * a, 1.0 + viscous_range * b, float(eta_factor ** c))
        out.append((drift_plant(model, f), f))
    return out

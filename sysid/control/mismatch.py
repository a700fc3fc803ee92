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
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import read_json_object
from sysid.identification.parameterisation import CLASSIC_A_REF, FitParameter, Parameterisation, chebyshev_nodes
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["CardCovariance", "DriftFactors", "card_covariance", "draw_drift", "drift_plant"]

_CLASSES = {"ClassicBoucWen": ClassicBoucWen, "SpencerBoucWen": SpencerBoucWen}
_NODE = re.compile(r"^(Fy|c0|c1)@([-+0-9.eE]+)(m?[AV])$")  # the node and the command's unit


def _num(v: Any) -> float:
    """A card number: None and 'inf' strings decoded."""
    if v is None:
        return math.nan
    if isinstance(v, str):
        return float(v)  # 'inf', '-inf', 'nan'
    return float(v)


def _read(path: Path) -> dict[str, Any]:
    return read_json_object(path, "rewrite it with `python -m sysid.fit bouc-wen`")


def _nodes(names: list[str], prefix: str, lo_hi: tuple[float, float] | None, src: Path) -> np.ndarray:
    """The current nodes of the ``prefix`` node parameters, in their column order (Chebyshev-Lobatto, as fitted)."""
    labels = [m.group(2) for n in names if (m := _NODE.match(n)) and m.group(1) == prefix]
    if not labels:
        return np.array([0.0])  # a single constant parameter named by the prefix
    parsed = np.array([float(s) for s in labels])
    lo, hi = (float(parsed.min()), float(parsed.max())) if lo_hi is None else lo_hi
    cheb = chebyshev_nodes(lo, hi, len(labels) - 1)
    if all(f"{u:.4g}" == s for u, s in zip(cheb, labels, strict=True)):
        return cheb
    raise DataError(f"{src}: the {prefix} node parameters ({', '.join(f'{prefix}@{s}' for s in labels)}) are not the "
                    f"Chebyshev-Lobatto nodes of [{lo:g}, {hi:g}] that the fitter uses; refit the card with "
                    f"`python -m sysid.fit bouc-wen`")


@dataclass(frozen=True, eq=False)
class CardCovariance:
    """The fit parameters of a Bouc-Wen card, their covariance and the map to simulator vectors.

    Build with :func:`card_covariance`.

    Attributes
    ----------
    source : str
        The card folder.
    model_class : type
        ``ClassicBoucWen`` or ``SpencerBoucWen``.
    parameterisation : Parameterisation
        The card's fit parameters (its values the estimate) and their map to the simulator.
    free : tuple of str
        The fit parameters with a covariance (drawn); the others stay at their value.
    cov : ndarray, shape (len(free), len(free))
        Their covariance ``D R D``.
    stderr_kind : dict
        Per free parameter, which standard error was used (``"stderr_autocorr"`` or ``"stderr"``).
    model : ClassicBoucWen or SpencerBoucWen
        The card's own model (``parameters.json``).
    """

    source: str
    model_class: type
    parameterisation: Parameterisation
    free: tuple[str, ...]
    cov: np.ndarray
    stderr_kind: dict[str, str]
    model: ClassicBoucWen | SpencerBoucWen

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of the free parameters."""
        return np.sqrt(np.diag(self.cov))

    def _index(self) -> list[int]:
        names = self.parameterisation.names
        return [names.index(n) for n in self.free]

    def fit_values(self, model: ClassicBoucWen | SpencerBoucWen | None = None) -> np.ndarray:
        """All fit-parameter values of ``model`` in the card's parameterisation (default: the card's estimate).

        A model other than the card's is solved from its simulator vector (least squares over the parameters the
        fit varies, started at the card's estimate).

        Raises
        ------
        DataError
            When the model is of another class or cannot be represented (e.g. another scale convention ``A``).
        """
        par = self.parameterisation
        base = par.values()
        if model is None:
            return base
        if type(model) is not self.model_class:
            raise DataError(f"{self.source}: the card is a {self.model_class.__name__} fit; the plant is a "
                            f"{type(model).__name__}: give a card of the plant's model (--plant-card DIR)")
        target = model.to_vector()
        if np.array_equal(target, self.model.to_vector()):
            return base
        vary = [k for k, p in enumerate(par.params) if p.vary]
        fin = np.isfinite(target)
        scale = np.maximum(np.abs(target[fin]), 1e-12)

        def resid(theta):
            full = base.copy()
            full[vary] = theta
            with np.errstate(invalid="ignore"):
                return (par.model_vectors(full)[0][fin] - target[fin]) / scale

        from scipy.optimize import least_squares

        sol = least_squares(resid, base[vary], xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200 * len(vary))
        full = base.copy()
        full[vary] = sol.x
        vec = par.model_vectors(full)[0]
        same_inf = np.array_equal(np.isinf(vec), np.isinf(target))
        err = float(np.max(np.abs(resid(sol.x)))) if fin.any() else 0.0
        if not same_inf or err > 1e-8:
            raise DataError(
                f"{self.source}: the plant's parameters cannot be written in this card's fit parameterisation "
                f"(largest relative mismatch {err:.2g}; e.g. another A convention, or eta {target[-1]:g} where the "
                f"card has none); give a card fitted to this damper with --plant-card DIR")
        return full

    def draw(self, n: int, rng: np.random.Generator,
             around: ClassicBoucWen | SpencerBoucWen | None = None) -> tuple[list, int]:
        """``n`` plants drawn from the covariance around ``around`` (default the card's model).

        Returns
        -------
        plants : list of ClassicBoucWen or SpencerBoucWen
        n_clipped : int
            Draws in which a parameter fell outside the card's bounds and was clipped to them.
        """
        par = self.parameterisation
        theta0 = self.fit_values(around)
        idx = self._index()
        T = np.tile(theta0, (int(n), 1))
        if idx:
            w, V = np.linalg.eigh(self.cov)
            L = V * np.sqrt(np.clip(w, 0.0, None))
            T[:, idx] += rng.standard_normal((int(n), len(idx))) @ L.T
        lo = np.array([par.params[k].min for k in idx])
        hi = np.array([par.params[k].max for k in idx])
        D = T[:, idx]
        clipped = np.any((D < lo) | (D > hi), axis=1)
        T[:, idx] = np.clip(D, lo, hi)
        with np.errstate(invalid="ignore"):
            vecs = par.model_vectors(T)
        return [self.model_class.from_vector(v) for v in vecs], int(clipped.sum())

    def describe(self) -> str:
        """One line for reports."""
        kinds = set(self.stderr_kind.values())
        se = ("AR(1)-inflated standard errors (stderr_autocorr)" if kinds == {"stderr_autocorr"} else
              "standard errors " + " / ".join(sorted(kinds)))
        rel = [f"{n} {100 * s / abs(v):.2g}%" for n, s, v in
               zip(self.free, self.stderr, self.parameterisation.values()[self._index()], strict=True) if v]
        return (f"{self.source}: {len(self.free)} fit parameters drawn with their correlation matrix and "
                f"{se}; relative standard errors {', '.join(rel)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON record (results.json)."""
        vals = self.parameterisation.values()[self._index()]
        return {"source": self.source, "model_class": self.model_class.__name__,
                "parameterisation": self.parameterisation.form,
                "parameters": {n: {"value": float(v), "stderr": float(s), "stderr_kind": self.stderr_kind[n]}
                               for n, v, s in zip(self.free, vals, self.stderr, strict=True)},
                "description": self.describe()}


def card_covariance(folder: str | Path) -> CardCovariance:
    """The fit parameters and covariance of a joint Bouc-Wen card folder (``parameters.json`` + ``card.json``).

    Raises
    ------
    DataError
        When the folder is not a joint fit with a card, the card has no correlation matrix or standard errors,
        or its fit parameters do not map to its model.
    """
    folder = Path(folder)
    pj, cj = folder / "parameters.json", folder / "card.json"
    for f in (pj, cj):
        if not f.is_file():
            raise DataError(f"{folder}: no {f.name}; the covariance comes from a Bouc-Wen card written by "
                            f"`python -m sysid.fit bouc-wen` (parameters.json and card.json)")
    d, card = _read(pj), _read(cj)
    if d.get("mode") != "joint" or card.get("mode", "joint") != "joint":
        raise DataError(f"{folder}: a {d.get('mode')!r} fit has one covariance per current level, not one for the "
                        f"damper under a varying command; use a joint fit "
                        f"(`python -m sysid.fit bouc-wen --mode joint`)")
    cls = _CLASSES.get(str(d.get("model_class")))
    if cls is None:
        raise DataError(f"{pj}: model_class {d.get('model_class')!r}; expected ClassicBoucWen or SpencerBoucWen")
    model = cls(**{k: _num(v) for k, v in (d.get("parameters") or {}).items()})
    entries = card.get("parameters")
    corr = ((card.get("fit") or {}).get("joint") or {}).get("correlation_matrix")
    if not isinstance(entries, dict) or not entries or not isinstance(corr, dict):
        raise DataError(f"{cj}: no 'parameters' table or no fit.joint.correlation_matrix; refit the card with "
                        f"`python -m sysid.fit bouc-wen` (it writes both)")
    fitvals = {k: _num(v) for k, v in (d.get("fit_parameters") or {}).items()}
    form = str((card.get("estimator") or {}).get("parameterisation", "normalised"))
    params, fixed_model = [], {}
    for name, e in entries.items():
        if not isinstance(e, dict):
            raise DataError(f"{cj}: parameters.{name} is not an object with value/stderr")
        value = fitvals.get(name, _num(e.get("value")))
        if form != "raw" and e.get("description") == "simulator parameter":
            fixed_model[name] = (value, str(e.get("note", "")))
            continue
        params.append(FitParameter(name, value, _num(e.get("min", -math.inf)), _num(e.get("max", math.inf)),
                                   vary=bool(e.get("vary", True))))
    names = [p.name for p in params]
    rng = (card.get("operating_range") or {}).get("current") or d.get("current_range")
    lo_hi = (float(rng[0]), float(rng[1])) if rng else None
    nodes = {pre: _nodes(names, pre, lo_hi, cj) for pre in ("Fy", "c0", "c1")} if form != "raw" else {}
    a_ref = float(fixed_model["A"][0]) if "A" in fixed_model else CLASSIC_A_REF
    par = Parameterisation(cls, form, params, nodes=nodes, fixed_model=fixed_model, a_ref=a_ref)
    with np.errstate(invalid="ignore"):
        vec = par.model_vectors(par.values())[0]
    want = model.to_vector()
    fin = np.isfinite(want)
    rel = np.abs(vec[fin] - want[fin]) / np.maximum(np.abs(want[fin]), 1e-300)
    if not np.array_equal(np.isinf(vec), np.isinf(want)) or (rel.size and float(rel.max()) > 1e-9):
        raise DataError(f"{folder}: the card's fit parameters do not reproduce its model in parameters.json "
                        f"(largest relative difference {float(rel.max()) if rel.size else math.inf:.2g}); the two "
                        f"files are from different fits: refit with `python -m sysid.fit bouc-wen`")
    cnames = list(corr.get("names") or [])
    R = np.array([[_num(v) for v in row] for row in corr.get("matrix") or []], dtype=float)
    if R.shape != (len(cnames), len(cnames)):
        raise DataError(f"{cj}: fit.joint.correlation_matrix has {len(cnames)} names but a {R.shape} matrix")
    keep, sd, kind = [], [], {}
    for j, nm in enumerate(cnames):
        e = entries.get(nm) or {}
        s_ac, s = e.get("stderr_autocorr"), e.get("stderr")
        se, k = (_num(s_ac), "stderr_autocorr") if s_ac is not None else (_num(s), "stderr")
        if nm in names and math.isfinite(se) and se > 0 and np.isfinite(R[j, j]):
            keep.append(j)
            sd.append(se)
            kind[nm] = k
    if not keep:
        raise DataError(f"{cj}: no fit parameter has a standard error; the covariance of this card is unknown "
                        f"(refit with enough data, or give another card with --plant-card DIR)")
    Rk = R[np.ix_(keep, keep)]
    if not np.all(np.isfinite(Rk)):
        raise DataError(f"{cj}: the correlation matrix has missing entries between parameters with standard errors")
    D = np.array(sd)
    cov = 0.5 * (Rk + Rk.T) * np.outer(D, D)
    w = np.linalg.eigvalsh(cov)
    if w.min() < -1e-8 * max(w.max(), 0.0):
        raise DataError(f"{cj}: the correlation matrix is not positive semi-definite (eigenvalue {w.min():.3g}); "
                        f"refit the card with `python -m sysid.fit bouc-wen`")
    free = tuple(cnames[j] for j in keep)
    return CardCovariance(str(folder), cls, par, free, cov, kind, model)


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

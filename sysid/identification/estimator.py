"""``BoucWenFitter``: output-error identification of the classic or Spencer Bouc-Wen damper model.

The estimator follows scikit-learn's contract: ``__init__`` stores the options, :meth:`BoucWenFitter.fit`
learns, learned state ends in ``_``; it derives from :class:`sklearn.base.BaseEstimator` so ``get_params``,
``set_params`` and ``clone`` work.

Pipeline of one fit (per current level in ``mode='per-current'``, once in ``mode='joint'``):

1. starting values and bounds from the measured loops (:mod:`sysid.identification.initial`);
2. the well-posed parameterisation (:mod:`sysid.identification.parameterisation`): scale symmetry removed,
   current polynomials by their node values, unidentifiable parameters held with a reason;
3. global search: seeded differential evolution over the shortened, decimated records, every generation
   simulated as one batch (:mod:`sysid.identification.optimize`);
4. local refinement: bounded least squares (trf) on the full records with a batched finite-difference
   Jacobian;
5. uncertainty from the Jacobian at the optimum (:mod:`sysid.identification.uncertainty`).
"""

from __future__ import annotations

import math
import os
import re
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from sysid._errors import DataError, FitError
from sysid._io import write_json
from sysid.data import DamperRecord
from sysid.data.command import command_label
from sysid.identification.bouc_wen_card import (
    FORMAT,
    LEVEL_TOL,
    BoucWenCard,
    PerCurrentModel,
    decode,
    encode,
    load_model,
)
from sysid.identification.initial import starting_values
from sysid.identification.objective import OutputError, make_segments
from sysid.identification.optimize import global_search, local_refine
from sysid.identification.parameterisation import (
    Parameterisation,
    chebyshev_nodes,
)
from sysid.identification.result import BoucWenResult
from sysid.identification.uncertainty import IdentifiabilityWarning, Uncertainty, covariance, screen_correction
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["BUDGETS", "BoucWenFitter", "LevelFit", "PerCurrentModel", "load_model"]

MODELS = {"classic": ClassicBoucWen, "spencer": SpencerBoucWen}
MODEL_TYPES = {"classic": "bouc-wen-classic", "spencer": "bouc-wen-spencer"}

#: budget presets: global population multiplier and generations, local evaluation budget
BUDGETS: dict[str, dict[str, int]] = {
    "quick": {"popsize": 6, "maxiter": 12, "max_nfev": 40},
    "default": {"popsize": 10, "maxiter": 30, "max_nfev": 60},
    "thorough": {"popsize": 16, "maxiter": 100, "max_nfev": 200},
}


@dataclass
class LevelFit:
    """Result of one identification problem (the joint fit, or one current level).

    Attributes
    ----------
    current : float or None
        The level [A] (None for the joint fit).
    parameterisation : Parameterisation
        Fit parameters with estimates, bounds and standard errors.
    model : ClassicBoucWen or SpencerBoucWen
        The identified simulator.
    uncertainty : Uncertainty
    model_parameters : dict
        Simulator parameter name -> ``{value, stderr, vary, note}`` (stderr by the delta method).
    result : dict
        Fit statistics: cost, nfev, njev, status, message, success, optimality, seconds, global stage.
    records : list of str
        Names of the records fitted.
    """

    current: float | None
    parameterisation: Parameterisation
    model: Any
    uncertainty: Uncertainty
    model_parameters: dict[str, dict[str, Any]]
    result: dict[str, Any]
    records: list[str] = field(default_factory=list)

    @property
    def parameters(self) -> dict[str, dict[str, Any]]:
        """Fit parameter name -> ``{value, stderr, min, max, vary, ...}``."""
        return {p.name: p.to_dict() for p in self.parameterisation.params}


@dataclass
class Problem:
    """One identification problem: parameterisation, objective on the full records, start and bounds
    (optimiser coordinates)."""

    par: Parameterisation
    objective: OutputError
    xi0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    search_lo: np.ndarray
    search_hi: np.ndarray

    def vectors(self, XI: np.ndarray) -> np.ndarray:
        """Simulator vectors (B, n_model) of rows of optimiser coordinates (B, n_free)."""
        return self.par.model_vectors(self.par.full(self.par.from_xi(XI)))


def _record_current(r: DamperRecord) -> float | str:
    c = r.meta.get("current")
    if isinstance(c, int | float) and np.isfinite(c):
        return float(c)
    if np.ptp(r.i) <= LEVEL_TOL:
        return float(r.i[0])
    return c if isinstance(c, str) else "variable"


def record_factors(r: DamperRecord) -> dict[str, Any]:
    """Test factors of a record: amplitude [m], frequency [Hz] (None: not periodic), current [A] or a label."""
    amp = r.meta.get("amplitude")
    amp = float(amp) if isinstance(amp, int | float) else float(0.5 * np.ptp(r.x))
    fr = r.meta.get("frequency")
    fr = float(fr) if isinstance(fr, int | float) and np.isfinite(fr) and fr > 0 else None
    if fr is None and "frequency" not in r.meta:
        fr = _periodic_frequency(r)
    return {"amplitude": amp, "frequency": fr, "current": _record_current(r)}


def _periodic_frequency(r: DamperRecord) -> float | None:
    """Frequency [Hz] of a record without metadata when its displacement is periodic (three or more cycles
    whose lengths agree within 5%), else None."""
    from sysid.identification.scores import cycle_bounds

    b = cycle_bounds(r.x)
    if b.size < 4:
        return None
    per = np.diff(b) * r.dt
    if np.std(per) > 0.05 * np.mean(per):
        return None
    return float(round(1.0 / np.mean(per), 3))


def check_records(records: Sequence[DamperRecord]) -> list[DamperRecord]:
    """Validate fit input: a non-empty list of :class:`DamperRecord` with motion and a varying force."""
    if isinstance(records, DamperRecord):
        records = [records]
    records = list(records)
    if not records:
        raise FitError("no records to fit; pass at least one DamperRecord (--data PATH)")
    for r in records:
        if not isinstance(r, DamperRecord):
            raise FitError(f"fit() takes DamperRecord objects, got {type(r).__name__}; load files with "
                           "sysid.data.load_record")
        if np.ptp(r.x) <= 0 and np.max(np.abs(r.v)) <= 0:
            raise FitError(f"record '{r.name}': the displacement and velocity are constant (no motion), so it "
                           "carries no information on the damper; drop it or check the x/v column mapping")
        if np.max(np.abs(r.v)) <= 0:
            raise FitError(f"record '{r.name}': the velocity is zero everywhere; give a velocity column or let it "
                           "be derived from displacement (velocity='central')")
        if np.std(r.f) <= 0:
            raise FitError(f"record '{r.name}': the force is constant ({r.f[0]:.6g} N); a damper under motion must "
                           "show a varying force: check the f column mapping")
    return records


class BoucWenFitter(BaseEstimator):
    """Identify a Bouc-Wen MR damper model from test records by output error on the force.

    Parameters
    ----------
    model : {'classic', 'spencer'}
        The paper's simplified model (:class:`~sysid.models.bouc_wen.ClassicBoucWen`) or Spencer's modified
        model (:class:`~sysid.models.bouc_wen.SpencerBoucWen`).
    mode : {'joint', 'per-current'}
        ``joint``: one current-dependent model over all records (classic: alpha(u) cubic and c0(u) linear,
        the paper's forms; Spencer: alpha(u) quadratic, c0(u), c1(u) linear, gamma and beta times
        ``exp(e u)``). ``per-current``: one constant-current model per current level (records whose current
        varies are left out).
    alpha_degree, c0_degree, c1_degree : int, optional
        Degrees of the current polynomials in joint mode (defaults: alpha 3 classic / 2 Spencer, c0 and c1 1).
    shape_current : {'exp', 'constant'}
        Spencer joint mode: gamma(u), beta(u) proportional to ``exp(e u)`` (the UTFSM thesis form) or constant
        (Spencer 1997).
    parameterisation : {'normalised', 'raw'}
        ``normalised`` (default) removes the scale symmetry; ``raw`` fits the simulator's own parameters
        (A held unless freed) and exists to demonstrate the redundancy.
    fixed : dict, optional
        Fit parameter name -> value to hold (e.g. ``{'eta': 100.0}``, ``{'q': 0.0}``).
    free : tuple of str
        Parameters held by default to set free (``'n'``; ``'A'`` with ``parameterisation='raw'``).
    budget : {'quick', 'default', 'thorough'}
        Preset of ``popsize``, ``maxiter`` and ``max_nfev`` (see :data:`BUDGETS`).
    popsize, maxiter : int, optional
        Differential-evolution population multiplier (population = popsize x free parameters) and
        generations; override the budget. ``maxiter=0`` skips the global stage.
    max_nfev : int, optional
        Residual-evaluation budget of the least-squares refinement; overrides the budget.
    global_cycles, global_seconds : float
        The global stage uses the first ``global_cycles`` cycles of each record, at most ``global_seconds``
        seconds (after ``warmup``).
    global_points_per_cycle : int
        Decimation target of the global stage [samples per cycle].
    local_cycles : float, optional
        Cycles of each record used by the refinement (None: the whole record).
    warmup : float
        Seconds at the start of each record simulated but not scored [s].
    rk_h, rk_h_global : float
        Integrator accuracy of the refinement and of the global stage (see ``simulate_batch``).
    seed : int or None
        Seed of the global search.
    n_starts : int
        The refinement starts from the best, on the full records, of the ``n_starts`` best members of the
        final population and the data-driven start (the global stage scores shortened records).
    verbose : int
        0 silent; 1 prints stage, generation / iteration and best cost.
    require_convergence : bool
        Raise :class:`~sysid.FitError` when the refinement stops on its budget (else a flagged result).
    input_noise : {None, "auto"} or float
        Noise on the measured velocity (errors in variables). Output error treats the velocity as exact; noise on
        it biases the estimate and adds scatter the residuals do not show (stated standard errors then cover the
        truth too rarely). ``"auto"`` estimates its level per record from second differences
        (:func:`~sysid.identification.uncertainty.difference_noise_std`); a float gives it [m/s]. The estimate
        is then corrected by simulation-extrapolation with antithetic noise pairs
        (:func:`~sysid.identification.uncertainty.input_noise_correction`) and every standard error includes the
        input-noise term (``stderr`` becomes the total; the residual-only one stays as ``stderr_output``).
        Records whose velocity is derived from displacement are left as they are (their noise is filtered
        displacement noise, not white); None (default): no correction.
    input_noise_pairs : int
        Antithetic noise pairs of the correction (each pair costs two Jacobians on the full records).

    Attributes
    ----------
    fits_ : list of LevelFit
        One entry (joint) or one per current level.
    model_ : ClassicBoucWen, SpencerBoucWen or PerCurrentModel
        The identified simulator.
    parameters_ : dict
        Joint: fit parameter -> ``{value, stderr, min, max, vary, ...}``; per-current: current -> that dict.
    model_parameters_ : dict
        Same for the simulator's parameters (delta-method standard errors).
    converged_ : bool
    excluded_ : dict
        Record name -> why it was not used.
    train_records_ : list of str
    result_ : BoucWenResult
        Parameters with standard errors, convergence, fit statistics, validation metrics; ``result_.summary()``.
    """

    def __init__(self, model: str = "classic", mode: str = "joint", *, alpha_degree: int | None = None,
                 c0_degree: int = 1, c1_degree: int = 1, shape_current: str = "exp",
                 parameterisation: str = "normalised", fixed: dict[str, float] | None = None,
                 free: tuple[str, ...] = (), budget: str = "default", popsize: int | None = None,
                 maxiter: int | None = None, max_nfev: int | None = None, global_cycles: float = 1.5,
                 global_seconds: float = 2.0, global_points_per_cycle: int = 200, local_cycles: float | None = None,
                 warmup: float = 0.0, rk_h: float = 0.5, rk_h_global: float = 1.5, seed: int | None = 0,
                 n_starts: int = 4, verbose: int = 0, require_convergence: bool = True,
                 input_noise: str | float | None = None, input_noise_pairs: int = 4) -> None:
        self.model = model
        self.mode = mode
        self.input_noise = input_noise
        self.input_noise_pairs = input_noise_pairs
        self.alpha_degree = alpha_degree
        self.c0_degree = c0_degree
        self.c1_degree = c1_degree
        self.shape_current = shape_current
        self.parameterisation = parameterisation
        self.fixed = fixed
        self.free = free
        self.budget = budget
        self.popsize = popsize
        self.maxiter = maxiter
        self.max_nfev = max_nfev
        self.global_cycles = global_cycles
        self.global_seconds = global_seconds
        self.global_points_per_cycle = global_points_per_cycle
        self.local_cycles = local_cycles
        self.warmup = warmup
        self.rk_h = rk_h
        self.rk_h_global = rk_h_global
        self.seed = seed
        self.n_starts = n_starts
        self.verbose = verbose
        self.require_convergence = require_convergence

    # ---------------------------------------------------------------------------------------------
    def _check_options(self) -> dict[str, Any]:
        if self.model not in MODELS:
            raise FitError(f"unknown model '{self.model}'; use 'classic' or 'spencer'")
        if self.mode not in ("joint", "per-current"):
            raise FitError(f"unknown mode '{self.mode}'; use 'joint' or 'per-current'")
        if self.parameterisation not in ("normalised", "raw"):
            raise FitError(f"unknown parameterisation '{self.parameterisation}'; use 'normalised' or 'raw'")
        if self.shape_current not in ("exp", "constant"):
            raise FitError(f"unknown shape_current '{self.shape_current}'; use 'exp' or 'constant'")
        if self.budget not in BUDGETS:
            raise FitError(f"unknown budget '{self.budget}'; use one of {', '.join(BUDGETS)}")
        b = dict(BUDGETS[self.budget])
        for k in ("popsize", "maxiter", "max_nfev"):
            if getattr(self, k) is not None:
                b[k] = int(getattr(self, k))
        if b["maxiter"] < 0 or b["popsize"] < 1 or b["max_nfev"] < 1:
            raise FitError(f"budget needs popsize >= 1, maxiter >= 0, max_nfev >= 1; got {b}")
        return b

    def _say(self, msg: str) -> None:
        if self.verbose:
            print(f"[bouc-wen] {msg}", flush=True)

    def fit(self, records: Sequence[DamperRecord], *,
            validation: Sequence[DamperRecord] | None = None) -> BoucWenFitter:
        """Fit the model to the records.

        Parameters
        ----------
        records : sequence of DamperRecord
            Training records (SI units).
        validation : sequence of DamperRecord, optional
            Independent records, never fitted: their free-run metrics go to ``result_.validation`` (and
            :meth:`score` can be called on them at any time).

        Returns
        -------
        self

        Raises
        ------
        FitError
            Records that cannot identify the requested model (too few current levels, no motion, ...), or a
            refinement that did not converge (with ``require_convergence``).
        """
        budget = self._check_options()
        records = check_records(records)
        cls = MODELS[self.model]
        t0 = time.perf_counter()
        excluded: dict[str, str] = {}
        fits: list[LevelFit] = []
        if self.mode == "joint":
            nodes, eta_free = self._joint_nodes(records)
            fits.append(self._fit_one(cls, records, nodes, eta_free, None, budget, "joint "))
        else:
            groups: dict[float, list[DamperRecord]] = {}
            for r in records:
                if np.ptp(r.i) > LEVEL_TOL:
                    excluded[r.name] = "current varies within the record (per-current needs constant current)"
                    continue
                key = float(np.round(r.i[0] / LEVEL_TOL) * LEVEL_TOL)
                groups.setdefault(key, []).append(r)
            if not groups:
                raise FitError("per-current mode needs constant-current records, but the current varies in every "
                               "record; use mode='joint'")
            for u in sorted(groups):
                nodes = {k: np.array([u]) for k in (("alpha", "c0", "c1") if self.model == "spencer"
                                                    else ("alpha", "c0"))}
                fits.append(self._fit_one(cls, groups[u], nodes, False, u, budget,
                                          f"{u:.4g} {command_label(records)[1]}: "))
        self.fits_ = fits
        self.excluded_ = excluded
        self.train_records_ = [r.name for r in records if r.name not in excluded]
        self.train_range_ = _operating_range([r for r in records if r.name not in excluded])
        self.command_unit_ = command_label(records)[1]
        self.converged_ = all(f.result["success"] for f in fits)
        if self.mode == "joint":
            self.model_ = fits[0].model
            self.parameters_ = fits[0].parameters
            self.model_parameters_ = fits[0].model_parameters
        else:
            self.model_ = PerCurrentModel(cls, [f.current for f in fits], [f.model for f in fits])
            self.parameters_ = {f.current: f.parameters for f in fits}
            self.model_parameters_ = {f.current: f.model_parameters for f in fits}
        self.fit_seconds_ = time.perf_counter() - t0
        val = None
        if validation:
            from sysid.identification.scores import aggregate

            val = aggregate([row for row in evaluate(self.predict, validation) if "skipped" not in row])
        self.result_ = BoucWenResult.from_fits(self, validation=val)
        self._say(f"done in {self.fit_seconds_:.1f} s")
        return self

    def _problem(self, cls, records, nodes, eta_free, current) -> Problem:
        """Starting values, parameterisation, bounds and the full-record objective of one fit."""
        init = starting_values(records, nodes["alpha"], nodes["c0"])
        cu = command_label(records)[1]
        if cls is ClassicBoucWen:
            par = Parameterisation.classic(init, alpha_nodes=nodes["alpha"], c0_nodes=nodes["c0"],
                                           form=self.parameterisation, eta_free=eta_free, fixed=self.fixed,
                                           free=tuple(self.free), command_unit=cu)
        else:
            shape = self.shape_current if current is None else "constant"
            par = Parameterisation.spencer(init, alpha_nodes=nodes["alpha"], c0_nodes=nodes["c0"],
                                           c1_nodes=nodes["c1"], shape_current=shape, eta_free=eta_free,
                                           form=self.parameterisation, fixed=self.fixed, free=tuple(self.free),
                                           command_unit=cu)
        if current is not None:
            for p in par.params:
                if p.name == "e" and not p.reason.startswith("fixed by"):
                    p.reason = "constant-current fit: no current dependence"
                if p.name == "eta" and not p.vary:
                    p.reason = ("constant-current fit: the current filter has no effect, eta cannot be identified; "
                                "held at inf (no filter)")
        if not par.free:
            raise FitError("every parameter is fixed; free at least one (remove it from fixed=)")
        lo, hi = par.xi_bounds()
        slo, shi = par.xi_bounds(search=True)
        xi0 = par.to_xi(np.array([p.value for p in par.free]))
        obj = OutputError(cls, make_segments(records, warmup=self.warmup, max_cycles=self.local_cycles), rk_h=self.rk_h)
        return Problem(par, obj, xi0, lo, hi, np.maximum(slo, lo), np.minimum(shi, hi))

    def joint_problem(self, records: Sequence[DamperRecord]) -> Problem:
        """The joint-mode identification problem of ``records`` as :meth:`fit` sets it up (for benchmarks and
        custom optimisers): parameterisation, objective on the full records, start and bounds."""
        self._check_options()
        records = check_records(records)
        nodes, eta_free = self._joint_nodes(records)
        return self._problem(MODELS[self.model], records, nodes, eta_free, None)

    def _joint_nodes(self, records) -> tuple[dict[str, np.ndarray], bool]:
        deg = {"alpha": self.alpha_degree if self.alpha_degree is not None else (3 if self.model == "classic"
                                                                                else 2),
               "c0": self.c0_degree}
        if self.model == "spencer":
            deg["c1"] = self.c1_degree
        levels = np.unique(np.round(np.concatenate([r.i for r in records]) / LEVEL_TOL) * LEVEL_TOL)
        cu = command_label(records)[1]
        need = max(deg.values()) + 1
        if levels.size < 2:
            raise FitError(
                f"joint mode fits the current dependence, but every record is at {levels[0]:.4g} {cu}; add records "
                f"at {need - 1} or more other currents, or use mode='per-current'")
        if levels.size < need:
            which = ", ".join(f"{k}(u) degree {d}" for k, d in deg.items() if d + 1 > levels.size)
            raise FitError(
                f"too few current levels to identify the current dependence: {which} needs at least "
                f"{need} distinct currents but the records have {levels.size} "
                f"({', '.join(f'{u:.4g}' for u in levels)} {cu}); add records at "
                f"{need - levels.size} more current level(s), lower the degree (alpha_degree=...), or use "
                "mode='per-current'")
        lo, hi = float(levels[0]), float(levels[-1])
        nodes = {k: chebyshev_nodes(lo, hi, d) for k, d in deg.items()}
        return nodes, any(np.ptp(r.i) > LEVEL_TOL for r in records)

    def _fit_one(self, cls, records, nodes, eta_free, current, budget, label) -> LevelFit:
        t_start = time.perf_counter()
        pb = self._problem(cls, records, nodes, eta_free, current)
        par, obj_l, xi0, lo, hi, slo, shi = pb.par, pb.objective, pb.xi0, pb.lo, pb.hi, pb.search_lo, pb.search_hi
        free = par.free
        vectors = pb.vectors
        say = self._say if self.verbose else None
        self._say(f"{label}{len(records)} records, {obj_l.n_residuals} samples, {len(free)} free parameters "
                  f"({', '.join(p.name for p in free)})")
        glob: dict[str, Any] = {"skipped": True}
        cost0 = float(obj_l.cost(vectors(xi0[None, :]))[0])
        xi_start, start_cost = xi0, cost0
        if budget["maxiter"] > 0:
            seg_g = make_segments(records, warmup=self.warmup, max_cycles=self.global_cycles,
                                  max_seconds=self.global_seconds, points_per_cycle=self.global_points_per_cycle)
            obj_g = OutputError(cls, seg_g, rk_h=self.rk_h_global)
            self._say(f"{label}global: differential evolution, population {budget['popsize'] * len(free)}, "
                      f"{budget['maxiter']} generations on {obj_g.n_simulated} samples")
            glob = global_search(lambda X: obj_g.cost(vectors(X)), slo, shi, xi0, popsize=budget["popsize"],
                                 maxiter=budget["maxiter"], seed=self.seed, progress=say, label=label)
            glob["skipped"] = False
            glob["samples"] = obj_g.n_simulated
            # the global stage scores shortened records: pick the start of the refinement on the full cost among
            # the best members of the final population and the data-driven start
            cand = np.vstack([glob.pop("best")[: self.n_starts], xi0[None, :]])
            glob.pop("best_costs")
            full = obj_l.cost(vectors(cand))
            k = int(np.argmin(full))
            xi_start, start_cost = cand[k], float(full[k])
            glob.pop("x")
            glob["full_cost_best_member"] = float(full[0])
            glob["start"] = "data-driven start" if k == cand.shape[0] - 1 else f"population member {k + 1}"
            self._say(f"{label}global: full-data cost of the {cand.shape[0] - 1} best members "
                      f"{', '.join(f'{c:.4g}' for c in full[:-1])}; data-driven start {cost0:.4g}")
        glob["start_cost"] = start_cost
        self._say(f"{label}local: least squares (trf) from the {glob.get('start', 'data-driven start')}, "
                  f"cost {start_cost:.6g}")
        loc = local_refine(lambda X: obj_l.residuals(vectors(X)), xi_start, lo, hi, max_nfev=budget["max_nfev"],
                           progress=say, label=label)
        if not loc.success and self.require_convergence:
            raise FitError(
                f"{label}least-squares refinement did not converge within max_nfev={budget['max_nfev']} evaluations "
                f"(cost {loc.cost:.6g}, {loc.message.rstrip('.')}); raise max_nfev (--max-nfev) or use "
                "budget='thorough'")
        unc = covariance(loc.jac, loc.residuals, obj_l.group_slices(), [p.name for p in free], loc.x, lo, hi)
        xi_hat = loc.x
        noise = self._input_noise(records, pb, xi_hat, lo, hi, label)
        noise_refused = None
        if noise is not None:  # errors in variables: corrected estimate, total covariance (input noise included)
            xi_hat, verdict = screen_correction(pb, loc.x, noise["correction"], [p.name for p in free])
            noise.update(verdict)
            if not verdict["applied"]:
                noise_refused = {k: v for k, v in noise.items() if k != "correction"}
                self._say(f"{label}velocity-noise correction not applied: {verdict['reason']}")
                warnings.warn(f"the velocity-noise (SIMEX) correction of the {label.strip().rstrip(':')} fit was not "
                              f"applied: {verdict['reason']}; "
                              "the estimate and its standard errors are the uncorrected ones", IdentifiabilityWarning,
                              stacklevel=2)
                noise = None
        theta = par.from_xi(xi_hat)
        dth = par.dtheta_dxi(theta)
        cov_theta = unc.cov * np.outer(dth, dth)
        cov_theta_ac = unc.cov_ac * np.outer(dth, dth)
        cov_output = cov_theta
        if noise is not None:
            c = noise["correction"]
            cov_theta = c.total_covariance(unc.cov) * np.outer(dth, dth)
            cov_theta_ac = c.total_covariance(unc.cov_ac) * np.outer(dth, dth)
            # the card's correlations describe the covariance its standard errors come from (the total one), so
            # that draws from (stderr_autocorr, correlation_matrix) reproduce the delta-method errors
            unc.corr = _correlation(c.total_covariance(unc.cov_ac), unc.corr)
        for k, p in enumerate(free):
            p.value = float(theta[k])
            sd = math.sqrt(cov_theta[k, k]) if np.isfinite(cov_theta[k, k]) and cov_theta[k, k] >= 0 else None
            p.stderr = sd
            sda = cov_theta_ac[k, k]
            p.stderr_ac = math.sqrt(sda) if np.isfinite(sda) and sda >= 0 else None
            p.stderr_note = unc.notes.get(p.name, "")
            if noise is not None:
                so = cov_output[k, k]
                p.stderr_output = math.sqrt(so) if np.isfinite(so) and so >= 0 else None
        model_pars = _model_parameter_table(par, theta, cov_theta, cov_theta_ac)
        model = par.model()
        result = {
            "cost": loc.cost, "start_cost": cost0, "refinement_start_cost": start_cost, "nfev": loc.nfev,
            "njev": loc.njev, "status": loc.status,
            "message": loc.message, "success": loc.success, "optimality": loc.optimality,
            "condition_number": unc.condition, "seconds": time.perf_counter() - t_start,
            "local_seconds": loc.seconds, "local_history": loc.history, "global": glob, "n_samples": obj_l.n_residuals,
            "n_free": len(free), "warnings": list(unc.warnings), "residual_ar1": unc.rho,
            "simulations": int(loc.nfev + loc.njev * len(free)), "record_nrmse": _record_nrmse(obj_l, loc.residuals),
        }
        if noise is not None:
            result["input_noise"] = {k: v for k, v in noise.items() if k != "correction"}
        elif noise_refused is not None:
            result["input_noise"] = noise_refused
        self._say(f"{label}converged: cost {loc.cost:.6g} after {loc.nfev} evaluations ({loc.message})"
                  if loc.success else f"{label}NOT converged: cost {loc.cost:.6g} ({loc.message})")
        return LevelFit(current, par, model, unc, model_pars, result, [r.name for r in records])

    def _input_noise(self, records, pb: Problem, xi: np.ndarray, lo, hi, label: str) -> dict[str, Any] | None:
        """The SIMEX correction for velocity noise of one fit (``input_noise``), or None."""
        if self.input_noise is None:
            return None
        from sysid.identification.optimize import finite_difference_jacobian
        from sysid.identification.uncertainty import difference_noise_std, input_noise_correction

        measured = [r for r in records if str(r.meta.get("velocity", "measured")).startswith("measured")]
        if not measured:
            return None
        if self.input_noise == "auto":
            sig = {r.name: difference_noise_std(r.v) for r in measured}
        else:
            sig = {r.name: float(self.input_noise) for r in measured}
        if not any(v > 0 for v in sig.values()):
            return None
        rng = np.random.default_rng(None if self.seed is None else [int(self.seed), 7])
        draws = [{r.name: rng.normal(0.0, sig.get(r.name, 0.0), r.n) if r.name in sig else None for r in records}
                 for _ in range(self.input_noise_pairs)]
        par = pb.par

        def perturbed(k: int, sign: int):
            shifted = [replace(r, v=r.v + sign * draws[k][r.name]) if draws[k][r.name] is not None else r
                       for r in records]
            obj = OutputError(par.model_cls, make_segments(shifted, warmup=self.warmup, max_cycles=self.local_cycles),
                              rk_h=self.rk_h)
            return finite_difference_jacobian(lambda X: obj.residuals(pb.vectors(X)), xi, lo, hi)

        self._say(f"{label}velocity noise: {', '.join(f'{v * 1e3:.3g}' for v in sig.values())} mm/s; SIMEX "
                  f"correction with {self.input_noise_pairs} antithetic pairs")
        corr = input_noise_correction(perturbed, self.input_noise_pairs)
        return {"correction": corr, "sigma_v_m_s": sig, "n_pairs": self.input_noise_pairs,
                "method": "simulation-extrapolation with antithetic pairs of velocity noise at the estimated level; "
                          "stderr includes the input-noise and Monte Carlo terms"}

    # ---------------------------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "model_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this BoucWenFitter is not fitted yet; call fit(records) first")

    def predict(self, records: DamperRecord | Sequence[DamperRecord]) -> np.ndarray | list[np.ndarray]:
        """Free-run force prediction [N] of one record (array) or several (list of arrays)."""
        self._check_fitted()
        if isinstance(records, DamperRecord):
            return self.model_.force(records.dt, records.x, records.v, records.i)
        return [self.model_.force(r.dt, r.x, r.v, r.i) for r in records]

    def score(self, records: DamperRecord | Sequence[DamperRecord]) -> float:
        """Coefficient of determination R^2 of the free-run force, the mean over the records.

        Per record ``R^2 = 1 - sum((f - f_hat)^2) / sum((f - mean f)^2)`` (scikit-learn's ``r2_score``); the
        same definition as every estimator's ``score`` in this package. 1 is perfect, 0 a constant.
        """
        from sklearn.metrics import r2_score

        recs = [records] if isinstance(records, DamperRecord) else list(records)
        pred = self.predict(recs)
        return float(np.mean([r2_score(r.f, p) for p, r in zip(pred, recs, strict=True)]))

    # ---------------------------------------------------------------------------------------------
    @property
    def model_type(self) -> str:
        """``'bouc-wen-classic'`` or ``'bouc-wen-spencer'``."""
        return MODEL_TYPES[self.model]

    def to_dict(self) -> dict[str, Any]:
        """The plain, loadable form written as ``parameters.json`` (read back by :func:`load_model`)."""
        self._check_fitted()
        cls = MODELS[self.model]
        out: dict[str, Any] = {
            "format": FORMAT, "model_type": self.model_type, "model_class": cls.__name__, "mode": self.mode,
            "units": _model_units(cls, getattr(self, "command_unit_", "A")),
            "note": "SI units; 'inf' (a string) means infinity (eta: no current filter)",
        }
        if self.mode == "joint":
            f = self.fits_[0]
            out["parameters"] = encode(f.model.to_dict())
            out["fit_parameters"] = encode({p.name: p.value for p in f.parameterisation.params})
            out["current_range"] = [self.train_range_["current"][0], self.train_range_["current"][1]]
            # the command range and unit the model was identified on (the closed loop's plant reads them)
            out["command_range"] = list(out["current_range"])
            out["command_unit"] = getattr(self, "command_unit_", "A")
        else:
            out["interpolation"] = ("linear in the scale-free parameters (yield force, viscous coefficients, kz, q) "
                                    "between levels; nearest level outside")
            out["levels"] = [{"current": f.current, "parameters": encode(f.model.to_dict()),
                              "fit_parameters": encode({p.name: p.value for p in f.parameterisation.params})}
                             for f in self.fits_]
        return out

    def save(self, out_dir: str | os.PathLike) -> Path:
        """Write ``parameters.json`` into ``out_dir`` (atomic); :meth:`load` reads it back."""
        path = Path(out_dir) / "parameters.json"
        write_json(path, self.to_dict())
        return path

    @classmethod
    def load(cls, model_dir: str | os.PathLike) -> BoucWenFitter:
        """A fitted estimator from a folder written by :meth:`save` or ``python -m sysid.fit bouc-wen``.

        The simulator comes from ``parameters.json``; the estimator's options, the fit parameters with their
        standard errors and the fit statistics from ``card.json`` when the folder has one (``result_``).
        :meth:`predict` and :meth:`score` work; the per-level fit objects (``fits_``) are not stored.
        """
        bw = BoucWenCard.read(model_dir)
        simulator, d, card = bw.simulator(), bw.parameters, bw.card
        opts = {k: v for k, v in (card.get("estimator") or {}).items() if k in cls._get_param_names()}
        if "free" in opts:
            opts["free"] = tuple(opts["free"])
        est = cls(**{**opts, "model": bw.model, "mode": bw.mode})
        est.model_ = simulator
        est.parameters_ = card.get("parameters") or (
            {k: {"value": v} for k, v in decode(d.get("fit_parameters", {})).items()})
        est.model_parameters_ = card.get("model_parameters") or (
            {k: {"value": v} for k, v in decode(d.get("parameters", {})).items()})
        est.converged_ = bool(card.get("converged", True))
        est.result_ = BoucWenResult.from_card(est, card)
        return est


def _record_nrmse(obj: OutputError, r: np.ndarray) -> dict[str, float]:
    return {s.name: float(np.linalg.norm(r[g])) for s, g in zip(obj.segments, obj.group_slices(), strict=True)}


def _spectral_band(r: DamperRecord, shares: tuple[float, ...] = (0.05, 0.5, 0.95)) -> list[float]:
    """Frequencies [Hz] below which the given shares of the record's velocity power lie."""
    v = np.asarray(r.v, dtype=float) - float(np.mean(r.v))
    p = np.abs(np.fft.rfft(v)) ** 2
    f = np.fft.rfftfreq(v.size, r.dt)
    c = np.cumsum(p[1:])
    if c.size == 0 or c[-1] <= 0:
        return [float("nan")] * len(shares)
    return [float(f[1:][min(int(np.searchsorted(c, s * c[-1])), c.size - 1)]) for s in shares]


def _operating_range(records: Sequence[DamperRecord]) -> dict[str, Any]:
    """What the training records span: stroke, velocity, force, frequency content, command (the card's
    ``operating_range``; a model is trusted inside it)."""
    facs = [record_factors(r) for r in records]
    amps = [f["amplitude"] for f in facs]
    frs = [f["frequency"] for f in facs if f["frequency"] is not None]
    vp = [float(np.abs(r.v).max()) for r in records]
    stroke = [float(0.5 * np.ptp(r.x)) for r in records]
    x_rms = [float(np.std(r.x)) for r in records]
    v_rms = [float(np.sqrt(np.mean(np.square(r.v)))) for r in records]
    bands = np.array([_spectral_band(r) for r in records])
    return {
        "amplitude": [float(min(amps)), float(max(amps))],
        "frequency": [float(min(frs)), float(max(frs))] if frs else None,
        "periodic_records": len(frs),
        "stroke_peak": [min(stroke), max(stroke)],
        "stroke_rms": [min(x_rms), max(x_rms)],
        "velocity_peak": [float(min(vp)), float(max(vp))],
        "velocity_rms": [min(v_rms), max(v_rms)],
        "velocity_band": [float(np.nanmin(bands[:, 0])), float(np.nanmax(bands[:, 2]))],
        "velocity_median_frequency": [float(np.nanmin(bands[:, 1])), float(np.nanmax(bands[:, 1]))],
        "force_peak": float(max(np.abs(r.f).max() for r in records)),
        "current": [float(min(r.i.min() for r in records)), float(max(r.i.max() for r in records))],
        "dt": sorted({round(r.dt, 9) for r in records}),
        "records": len(records),
        "variable_current_records": int(sum(np.ptp(r.i) > LEVEL_TOL for r in records)),
    }


def in_command_unit(unit: str, command_unit: str = "A") -> str:
    """A parameter's unit with the command's unit for the ampere (``N/A`` -> ``N/V`` for a voltage driver)."""
    return unit if command_unit == "A" else re.sub(r"\bA\b", command_unit, unit)


def _model_units(cls, command_unit: str = "A") -> dict[str, str]:
    if cls is ClassicBoucWen:
        units = {"aa": "N", "ab": "N/A", "ac": "N/A^2", "ad": "N/A^3", "c0a": "N s/m", "c0b": "N s/(m A)",
                 "eta": "1/s", "gamma": "1/m", "beta": "1/m", "A": "-", "n": "-"}
    else:
        units = {"aa": "N/[z]", "ab": "N/([z] A)", "ac": "N/([z] A^2)", "c0a": "N s/m", "c0b": "N s/(m A)",
                 "c1a": "N s/m", "c1b": "N s/(m A)", "k0": "N/m", "k1": "N/m", "x0": "m",
                 "gamma": "1/(m [z]^(n-1))", "gamma_exp": "1/A", "beta": "1/(m [z]^(n-1))", "beta_exp": "1/A",
                 "A": "[z]/m", "n": "-", "eta": "1/s"}
    return {k: in_command_unit(v, command_unit) for k, v in units.items()}


def _correlation(cov: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Correlation matrix of ``cov``; entries without a finite positive variance keep ``fallback``'s."""
    sd = np.sqrt(np.where(np.isfinite(np.diag(cov)) & (np.diag(cov) > 0), np.diag(cov), np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return np.where(np.isfinite(corr), corr, fallback)


def _model_parameter_table(par: Parameterisation, theta: np.ndarray, cov: np.ndarray,
                           cov_ac: np.ndarray) -> dict[str, dict[str, Any]]:
    """Simulator parameters with delta-method standard errors (held fit parameters contribute none)."""
    names = par.model_cls.param_names()
    full0 = par.full(theta)[0]
    p0 = par.model_vectors(full0)[0]
    free_idx = [k for k, p in enumerate(par.params) if p.vary]
    G = np.zeros((len(names), len(free_idx)))
    for j, k in enumerate(free_idx):
        h = 1e-6 * max(abs(full0[k]), 1e-12)
        up, dn = full0.copy(), full0.copy()
        up[k] += h
        dn[k] -= h
        with np.errstate(invalid="ignore"):  # held infinite parameters (eta = inf) give inf - inf
            G[:, j] = (par.model_vectors(up)[0] - par.model_vectors(dn)[0]) / (2 * h)
    G[~np.isfinite(G)] = 0.0
    ok = np.isfinite(np.diag(cov))
    Gk = G[:, ok]
    C = cov[np.ix_(ok, ok)]
    Cac = cov_ac[np.ix_(ok, ok)]
    var = np.einsum("ij,jk,ik->i", Gk, C, Gk) if ok.any() else np.full(len(names), np.nan)
    var_ac = np.einsum("ij,jk,ik->i", Gk, Cac, Gk) if ok.any() else np.full(len(names), np.nan)
    depends = np.abs(G) > 0
    out = {}
    for m, name in enumerate(names):
        vary = bool(depends[m].any())
        if name in par.fixed_model:
            note = par.fixed_model[name][1]
        elif name in par.names and not par[name].vary:
            note = par[name].reason
        elif not vary:
            note = "held (see the fit parameters)"
        else:
            srcs = [par.free[j].name for j in np.flatnonzero(depends[m])]
            missing = [par.free[j].name for j in np.flatnonzero(depends[m] & ~ok)]
            note = "from " + ", ".join(srcs)
            if missing:
                note += f" (no uncertainty from {', '.join(missing)})"
        known = vary and ok.any() and bool((depends[m] & ok).any())
        se = math.sqrt(var[m]) if known and np.isfinite(var[m]) else None
        se_ac = math.sqrt(var_ac[m]) if known and np.isfinite(var_ac[m]) else None
        out[name] = {"value": float(p0[m]), "stderr": se, "stderr_autocorr": se_ac, "vary": vary, "note": note}
    return out


def evaluate(predict: Callable[[DamperRecord], np.ndarray], records: Sequence[DamperRecord],
             keep: bool = False) -> list[dict[str, Any]]:
    """Per-record metric rows (with the record's factors) of a prediction function.

    Records the function cannot predict (it raises :class:`DataError`) get a row with ``skipped``.
    With ``keep`` each row holds the prediction under ``'fhat'``.
    """
    from sysid.identification.scores import record_metrics

    rows = []
    for r in records:
        fac = record_factors(r)
        try:
            fhat = predict(r)
        except DataError as exc:
            rows.append({"record": r.name, **fac, "skipped": str(exc)})
            continue
        m = record_metrics(r.f, fhat, r.x, r.v, r.dt, fac["frequency"], valid=r.valid)  # masked samples left out
        row = {"record": r.name, **fac, **m}
        if keep:
            row["fhat"] = fhat
        rows.append(row)
    return rows


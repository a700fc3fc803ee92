"""What a Bouc-Wen fit returns, in the spirit of lmfit's ``MinimizerResult``: the parameters with their standard
errors and bounds, convergence, fit statistics and validation metrics (:attr:`BoucWenFitter.result_`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the estimator builds its result; the result module never imports it at run time
    from sysid.identification.estimator import BoucWenFitter

__all__ = ["BoucWenResult", "ParameterEstimate"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter: estimate, standard error (None when not estimated) and bounds."""

    name: str
    value: float
    stderr: float | None = None
    min: float = -np.inf
    max: float = np.inf
    vary: bool = True
    unit: str = ""

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> ParameterEstimate:
        """From a card's ``{value, stderr, min, max, vary, unit}`` entry."""
        def num(key: str, default: float) -> float:
            v = d.get(key, default)
            return default if v is None else float(v)

        se = d.get("stderr")
        return cls(name, num("value", float("nan")), None if se is None else float(se), num("min", -np.inf),
                   num("max", np.inf), bool(d.get("vary", True)), str(d.get("unit", "")))


@dataclass(frozen=True)
class BoucWenResult:
    """The outcome of :meth:`BoucWenFitter.fit`, in the spirit of lmfit's ``MinimizerResult``.

    Attributes
    ----------
    params : dict
        Joint fit: fit parameter name -> :class:`ParameterEstimate`; per-current: ``"<name>@<u>A"`` for each level.
    model_params : dict
        The simulator's parameters, the same way (delta-method standard errors).
    converged : bool
    statistics : dict
        Per fit (``"joint"`` or the level): cost, nfev, status, message, seconds...
    validation : dict or None
        Aggregate free-run metrics on the ``validation`` records given to ``fit``.
    """

    model_type: str
    mode: str
    params: dict[str, ParameterEstimate]
    model_params: dict[str, ParameterEstimate]
    converged: bool
    statistics: dict[str, Any]
    validation: dict[str, Any] | None = None

    @staticmethod
    def _flat(d: dict[Any, Any], mode: str) -> dict[str, ParameterEstimate]:
        if mode == "joint":
            return {k: ParameterEstimate.from_dict(k, v) for k, v in d.items()}
        return {f"{k}@{u:g}A": ParameterEstimate.from_dict(f"{k}@{u:g}A", v) for u, level in d.items()
                for k, v in level.items()}

    @classmethod
    def from_fits(cls, est: BoucWenFitter, *, validation: dict[str, Any] | None = None) -> BoucWenResult:
        """From a fitted estimator."""
        stats = {("joint" if f.current is None else f"{f.current:g} A"): dict(f.result) for f in est.fits_}
        return cls(est.model_type, est.mode, cls._flat(est.parameters_, est.mode),
                   cls._flat(est.model_parameters_, est.mode), bool(est.converged_), stats, validation)

    @classmethod
    def from_card(cls, est: BoucWenFitter, card: dict[str, Any]) -> BoucWenResult:
        """From a loaded estimator and its card (``card.json`` of ``python -m sysid.fit bouc-wen``)."""
        params = card.get("parameters") or est.parameters_
        mparams = card.get("model_parameters") or est.model_parameters_
        val = (card.get("metrics") or {}).get("validation")
        # cards store one flat table (per-current: "name[level]" keys), as fitted or loaded here
        flat = "joint" if est.mode == "joint" or not all(isinstance(v, dict) and "value" not in v
                                                         for v in params.values()) else est.mode
        return cls(est.model_type, est.mode, cls._flat(params, flat), cls._flat(mparams, flat),
                   bool(card.get("converged", True)), dict(card.get("fit") or {}), val)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: convergence, each parameter's value and standard error, the fit statistics."""
        return {"model_type": self.model_type, "mode": self.mode, "converged": self.converged,
                "params": {k: {"value": p.value, "stderr": p.stderr, "unit": p.unit} for k, p in self.params.items()},
                "statistics": self.statistics, "validation": self.validation}

    def __str__(self) -> str:
        lines = [f"{self.model_type} ({self.mode}): {'converged' if self.converged else 'NOT converged'}"]
        for k, p in self.params.items():
            se = "fixed" if not p.vary else ("n/a" if p.stderr is None else f"+/- {p.stderr:.3g}")
            lines.append(f"  {k:<14s} {p.value:12.6g} {se} {p.unit}")
        if self.validation:
            lines.append(f"  validation NRMSE {self.validation.get('nrmse', float('nan')):.4g}")
        return "\n".join(lines)

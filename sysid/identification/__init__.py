"""Bouc-Wen parameter identification: estimator, metrics, uncertainty and model cards.

Public API
----------
BoucWenFitter
    scikit-learn-style estimator (classic or Spencer model, joint or per-current).
identify
    The fit as a recipe: fit, validate, write the model card atomically (:mod:`sysid.identification.recipe`).
BoucWenCard
    A fitted folder read once: simulator, command range and unit, envelope, covariance for mismatch draws.
IdentifiabilityWarning
    Raised (as a warning) when a fit is near-singular.
load_model
    The simulator stored by ``python -m sysid.fit bouc-wen`` (``BoucWenCard.read(folder).simulator()``).
record_metrics, by_factor, aggregate
    Validation metrics (RMSE, NRMSE, fit %, peak force and dissipated energy errors).
"""

from sysid.identification.bouc_wen_card import BoucWenCard, PerCurrentModel, load_model
from sysid.identification.estimator import BoucWenFitter, LevelFit, evaluate
from sysid.identification.scores import aggregate, by_factor, record_metrics
from sysid.identification.uncertainty import IdentifiabilityWarning

__all__ = [
    "BoucWenCard",
    "BoucWenFitter",
    "IdentifiabilityWarning",
    "LevelFit",
    "PerCurrentModel",
    "aggregate",
    "by_factor",
    "evaluate",
    "load_model",
    "record_metrics",
]

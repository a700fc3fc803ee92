"""Models: Bouc-Wen damper simulators, the F+NS reference law, the MLP network and the NARX regressors.

The estimators that train the networks (``LMMLPRegressor``, ``NARXRegressor``) are in :mod:`sysid.train`.
"""

from sysid.models.bouc_wen import ClassicBoucWen, DamperResponse, SpencerBoucWen, simulate_batch
from sysid.models.lagged import lagged_matrix
from sysid.models.mlp import NumpyMLP

__all__ = [
    "ClassicBoucWen",
    "DamperResponse",
    "NumpyMLP",
    "SpencerBoucWen",
    "lagged_matrix",
    "simulate_batch",
]

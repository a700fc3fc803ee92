"""Training algorithms: Levenberg-Marquardt (MATLAB ``trainlm`` / ``trainbr`` semantics).

:class:`LMOptions` holds the algorithm's options (one spelling for the trainer, the estimators, the
command-line tools and the search); :func:`train_lm` trains a :class:`torch.nn.Module`,
:func:`levenberg_marquardt` fits a parameter vector to any residual function;
:func:`train_lm_simulation` trains a network with output feedback on its free-run (simulation) error.
The estimators :class:`LMMLPRegressor` (feed-forward network) and :class:`NARXRegressor` (lagged regressors,
series-parallel then output-error training) wrap them for scikit-learn.
"""

from sysid.train.lm import (
    MU_MIN,
    SMALL_PROBLEM_FLOPS,
    LMOptions,
    LMResult,
    LMState,
    block_split,
    levenberg_marquardt,
    normal_equations,
    train_lm,
)
from sysid.train.mlp import LMMLPRegressor
from sysid.train.narx import NARXRegressor
from sysid.train.simulation import SIMULATION_LM, Feedback, SimulationRecord, train_lm_simulation

__all__ = [
    "MU_MIN",
    "NARXRegressor",
    "SIMULATION_LM",
    "SMALL_PROBLEM_FLOPS",
    "Feedback",
    "LMMLPRegressor",
    "LMOptions",
    "LMResult",
    "LMState",
    "SimulationRecord",
    "block_split",
    "levenberg_marquardt",
    "normal_equations",
    "train_lm",
    "train_lm_simulation",
]

"""Training algorithms: Levenberg-Marquardt (MATLAB ``trainlm`` / ``trainbr`` semantics)."""

from sysid.train.lm import (
    MU_MIN,
    SMALL_PROBLEM_FLOPS,
    LMResult,
    LMState,
    block_split,
    levenberg_marquardt,
    normal_equations,
    train_lm,
)

__all__ = [
    "MU_MIN",
    "SMALL_PROBLEM_FLOPS",
    "LMResult",
    "LMState",
    "block_split",
    "levenberg_marquardt",
    "normal_equations",
    "train_lm",
]

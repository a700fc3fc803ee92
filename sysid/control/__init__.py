"""Shear-frame structures, damper calibration, controllers and closed-loop simulation."""

from sysid.control.calibration import (
    H_FNS,
    Calibration,
    DamperOptimum,
    calibrate,
    damping_ratio,
    fns_equivalent,
    g_opt_formula,
    kappa,
    loss_damping_ratio,
    mode1_eigenvalue,
    zeta_max_formula,
)
from sysid.control.structure import LockedModes, ModalResponse, ShearFrame, StateSpace, reference_frame

__all__ = [
    "H_FNS",
    "Calibration",
    "DamperOptimum",
    "LockedModes",
    "ModalResponse",
    "ShearFrame",
    "StateSpace",
    "calibrate",
    "damping_ratio",
    "fns_equivalent",
    "g_opt_formula",
    "kappa",
    "loss_damping_ratio",
    "mode1_eigenvalue",
    "reference_frame",
    "zeta_max_formula",
]

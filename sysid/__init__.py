"""sysid: MR damper identification, LM-trained NARX networks and closed-loop evaluation.

Subpackages
-----------
data        damper test records, loaders, validation, splitting
models      Bouc-Wen simulators (classic / Spencer), NARX and MLP regressors
fitting     Bouc-Wen parameter identification
train       Levenberg-Marquardt trainer
control     shear frame, calibration, controllers, closed-loop simulation
search      optuna hyperparameter search
"""

import os as _os

# Run-to-run reproducible MKL results (same seed, same numbers): MKL otherwise picks code paths by memory
# alignment. Must be set before torch/MKL initialise; users may override it.
_os.environ.setdefault("MKL_CBWR", "AUTO")

from sysid._errors import DataError, FitError, SysidError  # noqa: E402

__version__ = "0.1.0"

__all__ = ["DataError", "FitError", "SysidError", "__version__"]

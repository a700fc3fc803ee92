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

from sysid._errors import DataError, FitError, SysidError

__version__ = "0.1.0"

__all__ = ["DataError", "FitError", "SysidError", "__version__"]

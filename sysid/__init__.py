"""sysid: MR damper identification, LM-trained NARX networks and closed-loop evaluation.

Packages (layers, lowest first; see ARCHITECTURE.md)
----------------------------------------------------
data            damper test records: loaders, units, sample rate, clipping, saturation, shared data options
datasets        the bundled campaigns (rotary_mr synthetic, utfsm_mts real)
models          Bouc-Wen simulators (classic / Spencer), the F+NS law, activations, the MLP network, NARX regressors
train           Levenberg-Marquardt trainer (LMOptions, trainlm / trainbr semantics), LMMLPRegressor, NARXRegressor
identification  Bouc-Wen parameter identification (BoucWenFitter, uncertainty, cards)
networks        the paper's inverse and reference networks: recipes and model cards
control         shear frame, calibration, controllers, plant, the compiled closed-loop kernel, simulation
search          optuna hyperparameter search: spaces, studies, setups
artefacts       load any model folder by the format of its model file
evaluate        closed-loop evaluation protocol, acceptance and report (python -m sysid.evaluate)
export          ONNX and C export of networks and the NN-MRC controller (python -m sysid.export)
fit             the command line (python -m sysid.fit ...), including the main-job pipeline
predict         run a model folder on a table (python -m sysid.predict)
"""

import os as _os

# Run-to-run reproducible MKL results (same seed, same numbers): MKL otherwise picks code paths by memory
# alignment. Must be set before torch/MKL initialise; users may override it.
_os.environ.setdefault("MKL_CBWR", "AUTO")

from sysid._errors import DataError, FitError, SysidError  # noqa: E402

__version__ = "0.1.0"

__all__ = ["DataError", "FitError", "SysidError", "__version__"]

"""Search spaces and objectives of the network searches (inverse, reference, generic NARX).

Every objective scores a trial on data the trainer never saw (the search-validation split); the final
card's test figures come from a third split that the search never saw either.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import optuna

from sysid._errors import DataError
from sysid.metrics import regression_metrics
from sysid.models.activations import canonical
from sysid.search.study import suggest
from sysid.train import LMOptions

__all__ = ["SPACES", "hidden_from", "lm_from", "make_objective", "options_from"]

_NET = {
    "n_layers": {"type": "int", "low": 1, "high": 2},
    "width1": {"type": "int", "low": 4, "high": 20},
    "width2": {"type": "int", "low": 4, "high": 16, "when_ge": {"n_layers": 2}},
    "activation": {"type": "categorical", "choices": ["tanh", "sigmoid"]},
    "regularization": {"type": "categorical", "choices": ["none", "l2", "bayes"]},
    "l2": {"type": "float", "low": 1e-6, "high": 1e-2, "log": True, "when": {"regularization": "l2"}},
    "mu": {"type": "float", "low": 1e-4, "high": 1e-1, "log": True},
    "normalize": {"type": "categorical", "choices": ["minmax", "standard"]},
}

SPACES: dict[str, dict[str, Any]] = {
    "inverse": {"lags": {"type": "int", "low": 1, "high": 6},
                "lag_step": {"type": "categorical", "choices": [1, 2, 5]}, **_NET},
    "reference": {"lags": {"type": "int", "low": 3, "high": 8},
                  "lag_step": {"type": "categorical", "choices": [1, 5, 10, 20, 30]}, **_NET},
    "inverse_closed_loop": {"lags": {"type": "int", "low": 1, "high": 6},
                            "lag_step": {"type": "categorical", "choices": [1, 2, 5]},
                            "force_history": {"type": "categorical", "choices": ["desired", "measured"]}, **_NET},
    # generic NARX (sysid.search.narx_setup): input lags 0..max_lag, output (feedback) lags 1..output_lags
    "narx": {"max_lag": {"type": "int", "low": 1, "high": 6},
             "lag_step": {"type": "categorical", "choices": [1, 2, 4]},
             "output_lags": {"type": "int", "low": 1, "high": 6}, **_NET},
    "narx_no_feedback": {"max_lag": {"type": "int", "low": 1, "high": 10},
                         "lag_step": {"type": "categorical", "choices": [1, 2, 4]}, **_NET},
}



def hidden_from(p: dict[str, Any]) -> tuple[int, ...]:
    """Hidden widths from trial parameters."""
    return (p["width1"],) if p["n_layers"] == 1 else (p["width1"], p["width2"])


def options_from(p: dict[str, Any]) -> LMOptions:
    """The trial's Levenberg-Marquardt options (``mu``, ``regularization``, ``l2``; the rest trainlm's defaults)."""
    return LMOptions.from_dict(p)


def lm_from(p: dict[str, Any]) -> dict[str, Any]:
    """Estimator keywords from trial parameters: the LM options the space searches plus activation, normalisation."""
    o = options_from(p)
    # the search space keeps MATLAB's name 'sigmoid' (logsig); the activation table resolves it to 'logistic'
    return {"activation": canonical(p["activation"]), "regularization": o.regularization, "l2": o.l2, "mu": o.mu,
            "normalize": p["normalize"]}


class _Pruning:
    """LM epoch callback reporting the early-stopping loss to optuna; stops the trainer when pruned."""

    def __init__(self, trial: optuna.Trial) -> None:
        self.trial = trial
        self.pruned = False
        self.epoch = 0  # last epoch reported to optuna

    def __call__(self, s: Any) -> bool | None:
        if s.epoch == 0:
            return None
        v = s.val_loss if np.isfinite(s.val_loss) else s.loss
        if not np.isfinite(v):
            raise FloatingPointError(f"training diverged at epoch {s.epoch} (loss {v})")
        self.trial.report(float(v), s.epoch)
        self.epoch = s.epoch
        if self.trial.should_prune():
            self.pruned = True
            return True
        return None


#: the training seeds of a trial beyond its first are ``seed + TRIAL_SEED_STRIDE * k``: far from the small seeds
#: a final model is retrained with (``--final-seeds``), so the spread over those stays out of the selection
TRIAL_SEED_STRIDE = 1000


def trial_seeds(seed: int, n: int) -> list[int]:
    """The training seeds each trial is scored over: ``seed``, then ``seed + 1000 k`` for ``k = 1..n-1``."""
    if int(n) < 1:
        raise DataError(f"--trial-seeds must be at least 1, got {n}")
    return [int(seed) + TRIAL_SEED_STRIDE * k for k in range(int(n))]


def make_objective(kind: str, fit: Callable[..., Any], score: Callable[[Any], float], *, epochs: int,
                   seed: int, n_seeds: int = 1) -> Callable[[optuna.Trial], float]:
    """Objective: draw parameters, train with ``fit(params, callback=..., epochs=..., seed=...)``, then
    return ``score(model)`` (lower is better).

    With ``n_seeds > 1`` each trial trains with every seed of :func:`trial_seeds` and returns the mean score,
    so the search picks settings that work from any initialisation, not one lucky one (a catastrophic seed
    dominates the mean); the per-seed scores are kept in the trial's ``seed_scores``. Only the first training
    reports to the pruner.
    """
    space = SPACES[kind]
    seeds = trial_seeds(seed, n_seeds)

    def objective(trial: optuna.Trial) -> float:
        p = suggest(trial, space)
        values = []
        for k, sd in enumerate(seeds):
            cb = _Pruning(trial) if k == 0 else None
            model = fit(p, callback=cb, epochs=epochs, seed=sd)
            if cb is not None and cb.pruned:
                raise optuna.TrialPruned(f"pruned at epoch {cb.epoch}")
            values.append(float(score(model)))
            if k == 0:
                trial.set_user_attr("stop_reason", model.result_.stop_reason)
        if len(seeds) > 1:
            trial.set_user_attr("seed_scores", dict(zip(map(str, seeds), values, strict=True)))
        return float(np.mean(values))

    return objective


def nrmse_of(preds: Sequence[np.ndarray], ys: Sequence[np.ndarray]) -> float:
    """Aggregate NRMSE of predictions over records."""
    return regression_metrics(list(ys), list(preds))["nrmse"]

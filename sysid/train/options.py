"""The Levenberg-Marquardt options, spelled once: :class:`LMOptions`.

The trainer (:func:`sysid.train.train_lm`, :func:`sysid.train.levenberg_marquardt`), the estimators
(:class:`sysid.train.LMMLPRegressor`, :class:`sysid.train.NARXRegressor`), the command-line
tools and the hyperparameter search all build one :class:`LMOptions`; cards store its :meth:`LMOptions.to_dict`.
Defaults are MATLAB ``trainlm``'s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from sysid._errors import FitError

__all__ = ["LM_FIELDS", "LMOptions", "Regularization"]

Regularization = Literal["l2", "bayes"] | None


def _is_int(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and float(v).is_integer()


@dataclass(frozen=True)
class LMOptions:
    """Options of Levenberg-Marquardt training (defaults: MATLAB ``trainlm``).

    The objective, the damping convention and the reported losses are described in :mod:`sysid.train.lm`.

    Parameters
    ----------
    epochs : int, default 1000
        Maximum number of epochs (one accepted or finally rejected LM step each).
    mu : float, default 1e-3
        Initial damping (sum-of-squares convention: ``mu / N`` is the damping of a mean-loss package).
    mu_dec, mu_inc : float, default 0.1, 10
        Damping factors after a successful / failed step; ``0 < mu_dec < 1 < mu_inc``.
    mu_max : float, default 1e10
        Training stops when ``mu`` reaches this; must exceed ``mu``.
    min_grad : float, default 1e-7
        Stop when ``||grad F|| / N`` falls to this (units: squared target units per parameter unit).
    goal : float, default 0
        Stop when the training MSE falls to this (squared target units).
    max_fail : int or None, default 6
        Stop after this many consecutive epochs of rising validation loss (``trainlm``'s ``max_fail``);
        None disables it.
    patience : int or None, default None
        Plateau stop (not in ``trainlm``): stop when the best validation loss (the training loss
        without validation data) has not improved by a relative ``tol`` over the last ``patience``
        epochs, i.e. at epoch ``e`` when ``best(e) > (1 - tol) * best(e - patience)``. ``max_fail``
        only counts *rising* losses, so a loss that creeps down by 1e-5 per epoch never stops it;
        this rule does. None (the default) gives ``trainlm`` exactly.
    tol : float, default 1e-3
        Relative improvement that ``patience`` epochs must bring, in [0, 1).
    regularization : {None, "l2", "bayes"}, default None
        ``"l2"``: add ``l2 * ||w||^2`` to the sum of squares; ``"bayes"``: MacKay's evidence updates as in
        ``trainbr``. The string ``"none"`` is read as None.
    l2 : float, default 0
        Weight-decay coefficient for ``regularization="l2"`` (relative to the *sum* of squares), >= 0.
    marquardt_scaling : bool, default False
        Damp with ``diag(J^T J)`` instead of the identity.

    Raises
    ------
    FitError
        On an invalid value; the message names the field and the allowed range.
    """

    epochs: int = 1000
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7
    goal: float = 0.0
    max_fail: int | None = 6
    regularization: Regularization = None
    l2: float = 0.0
    marquardt_scaling: bool = False
    patience: int | None = None
    tol: float = 1e-3

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name in ("mu", "mu_dec", "mu_inc", "mu_max", "min_grad", "goal", "l2", "tol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                try:
                    v = float(v)  # numpy scalars, 0-d arrays
                except (TypeError, ValueError):
                    raise FitError(f"LM option {name} must be a number, got {v!r}") from None
            put(name, float(v))
        if not _is_int(self.epochs):
            raise FitError(f"epochs must be an integer >= 0, got {self.epochs!r}")
        put("epochs", int(self.epochs))
        if self.max_fail is not None:
            if not _is_int(self.max_fail):
                raise FitError(f"max_fail must be an integer >= 1 or None (no validation stop), got {self.max_fail!r}")
            put("max_fail", int(self.max_fail))
        if self.patience is not None:
            if not _is_int(self.patience) or self.patience < 1:
                raise FitError(f"patience must be an integer >= 1 or None (trainlm: no plateau stop), got "
                               f"{self.patience!r}")
            put("patience", int(self.patience))
        if isinstance(self.regularization, str) and self.regularization.lower() == "none":
            put("regularization", None)
        put("marquardt_scaling", bool(self.marquardt_scaling))
        mu, mu_dec, mu_inc, mu_max = self.mu, self.mu_dec, self.mu_inc, self.mu_max
        if not (mu > 0 and math.isfinite(mu)):
            raise FitError(f"mu must be a positive finite number, got {mu}")
        if not (0 < mu_dec < 1):
            raise FitError(f"mu_dec must be in (0, 1), got {mu_dec}")
        if not (mu_inc > 1):
            raise FitError(f"mu_inc must be > 1, got {mu_inc}")
        if not (mu_max > mu):
            raise FitError(f"mu_max ({mu_max}) must be larger than the initial mu ({mu})")
        if self.epochs < 0:
            raise FitError(f"epochs must be >= 0, got {self.epochs}")
        if self.max_fail is not None and self.max_fail < 1:
            raise FitError(f"max_fail must be >= 1 or None (no validation stop), got {self.max_fail}")
        if self.regularization not in (None, "l2", "bayes"):
            raise FitError(f"regularization must be None, 'l2' or 'bayes', got {self.regularization!r}")
        if not self.l2 >= 0:
            raise FitError(f"l2 must be >= 0, got {self.l2}")
        if not self.min_grad >= 0:
            raise FitError(f"min_grad must be >= 0, got {self.min_grad}")
        if not self.goal >= 0:
            raise FitError(f"goal must be >= 0 (a training MSE), got {self.goal}")
        if not 0 <= self.tol < 1:
            raise FitError(f"tol must be in [0, 1) (a relative improvement), got {self.tol}")

    # ---- conversions
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready ``{field: value}`` (None stays None), the inverse of :meth:`from_dict`."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, *, strict: bool = False) -> LMOptions:
        """Options from a mapping: a card's ``to_dict()``, command-line values or optuna trial parameters.

        Keys that are not fields (e.g. a trial's ``width1`` or ``activation``) are ignored unless
        ``strict``; missing fields take their defaults; ``regularization="none"`` means None.

        Raises
        ------
        FitError
            An invalid value, or (``strict``) a key that is not a field.
        """
        d = dict(d or {})
        if strict:
            unknown = sorted(set(d) - set(LM_FIELDS))
            if unknown:
                raise FitError(f"unknown LM option(s) {unknown}; the options are {list(LM_FIELDS)}")
        return cls(**{k: d[k] for k in LM_FIELDS if k in d})

    def replace(self, **changes: Any) -> LMOptions:
        """A copy with some fields changed (validated); unknown names raise :class:`FitError`."""
        unknown = sorted(set(changes) - set(LM_FIELDS))
        if unknown:
            raise FitError(f"unknown LM option(s) {unknown}; the options are {list(LM_FIELDS)}")
        return dataclasses.replace(self, **changes) if changes else self


#: the field names of :class:`LMOptions`, in order
LM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(LMOptions))

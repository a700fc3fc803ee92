"""Standard errors and correlations of a least-squares fit from the Jacobian at the optimum.

Covariance
----------
The weighted residuals of record r are ``e_r = w_r (fhat_r - f_r)`` with ``w_r = 1 / (sqrt(N_r) s_r)``.
With per-record noise variance ``sigma_r^2`` the weighted residuals of record r have variance
``w_r^2 sigma_r^2``, different from record to record, so the covariance of the estimate is the sandwich

    cov = H^-1 (sum_r s2_r J_r^T J_r) H^-1,   H = J^T J,   s2_r = ||e_r||^2 / (N_r (1 - p / N))

(``J_r``: the rows of the weighted Jacobian of record r). When every record has the same weighted noise
level this reduces to lmfit's ``s^2 (J^T J)^-1`` with ``s^2`` the residual variance. Residuals of a damper
model are autocorrelated in time (model error, not white noise), which makes these standard errors too
small; ``stderr_autocorr`` inflates each record's ``s2_r`` by the AR(1) factor ``(1 + rho_r) / (1 - rho_r)``
of its residuals (the effective number of independent samples).

Noise on the inputs (errors in variables)
-----------------------------------------
The output-error fit treats the measured displacement, velocity and current as exact. Noise on an input
(the velocity channel of a test machine) makes the estimate **biased** (second order in the input noise:
through ``|xdot|`` near the velocity reversals) and adds a random error that the residuals do not reveal
(an input error near a reversal shifts z for the whole pre-yield phase, tens of samples, so it hides in
slowly correlated residuals whose lag-1 autocorrelation stays near zero). On the bundled synthetic
campaign (velocity noise 0.5 mm/s, force noise 0.2 N, 89 records) this is why gamma came out 5.9 and beta
3.8 standard errors from the truth: the loop-shape ratio q was biased by -0.0035 (-4.6 standard errors).
Refitting the same noise draw without the velocity noise gives q within 0.2 standard errors; a finer
integrator (generator at rk_h 0.02, fitter at 0.1) changes nothing (the standardised errors move by at most
0.03); the AR(1) inflation is 2% (rho = 0.025); gamma = kz (1 + q) / 2 and beta = kz (1 - q) / 2 are
bilinear, with a curvature term 3e-4 of the linear ones over a standard error of kz, so the delta method is
not the cause. Doubling the velocity noise multiplies the shift of q by 3.4-3.6 (second order).

:func:`input_noise_correction` estimates both effects by simulation-extrapolation (SIMEX, Cook & Stefanski
1994) with one extra noise level: it is given the Jacobian and residuals at the estimate recomputed with
antithetic pairs ``+e_k, -e_k`` of extra input noise of the same level added to the measured input. One
Gauss-Newton step from the estimate on each perturbed data set gives the shift ``D_k(+-)``. Their mean over
the pair is the change of the bias from noise variance ``s^2`` to ``2 s^2``, which (linear extrapolation in
the variance; checked on the campaign for kz and q, the parameters with a clear bias: the shift from ``3 s^2``
is 2.0 times the shift from ``2 s^2``) equals the bias at ``s^2``;
half their difference is the first-order response to one input-noise draw, whose covariance is the
input-noise part of the estimate's covariance. The corrected estimate is ``x - bias`` and its covariance
``cov + cov_input + cov_mc`` (``cov_mc``: Monte Carlo error of the bias). ``cov`` already counts the white
part of the input noise in the residual variance, so the sum errs on the wide side.
:func:`difference_noise_std` estimates the noise level of a densely sampled smooth input from its
differences.

Identifiability
---------------
Parameters at a bound are held out (no standard error: "at lower bound"), like lmfit. On the rest the
condition number of the column-normalised ``J^T J`` (scale free) and the correlation matrix are checked:
``|corr| > 0.98`` or a condition number above ``1e10`` raises :class:`IdentifiabilityWarning` naming the
parameters; an exactly singular matrix gives no standard errors and says which combination is unresolved.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CORR_LIMIT", "COND_LIMIT", "IdentifiabilityWarning", "InputNoiseCorrection", "Uncertainty", "covariance",
           "difference_noise_std", "input_noise_correction", "screen_correction"]

CORR_LIMIT = 0.98
COND_LIMIT = 1e10


class IdentifiabilityWarning(UserWarning):
    """The fit is near-singular: some parameters (or combinations) are not determined by the data."""


@dataclass
class Uncertainty:
    """Uncertainty of the free parameters in optimiser coordinates.

    Attributes
    ----------
    names : list of str
        Free parameter names.
    cov, cov_ac : ndarray (p, p)
        Covariance (white-noise sandwich) and its autocorrelation-inflated version; NaN rows/columns for
        parameters without an uncertainty.
    corr : ndarray (p, p)
        Correlation matrix (NaN where not computed).
    condition : float
        Condition number of the column-normalised ``J^T J`` of the parameters not at a bound.
    notes : dict
        name -> why no standard error was computed.
    warnings : list of str
        Identifiability problems found.
    """

    names: list[str]
    cov: np.ndarray
    cov_ac: np.ndarray
    corr: np.ndarray
    condition: float
    notes: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    rho: list[float] = field(default_factory=list)

    def strongest(self, k: int = 8, threshold: float = 0.5) -> list[tuple[str, str, float]]:
        """The ``k`` largest |correlations| above ``threshold`` as (name_i, name_j, corr)."""
        out = []
        p = len(self.names)
        for i in range(p):
            for j in range(i + 1, p):
                c = self.corr[i, j]
                if np.isfinite(c) and abs(c) >= threshold:
                    out.append((self.names[i], self.names[j], float(c)))
        return sorted(out, key=lambda t: -abs(t[2]))[:k]


def _ar1(e: np.ndarray) -> float:
    if e.size < 3:
        return 0.0
    d = float(e @ e)
    return float(np.clip((e[1:] @ e[:-1]) / d, -0.99, 0.999)) if d > 0 else 0.0


def covariance(J: np.ndarray, residuals: np.ndarray, groups: Sequence[slice], names: Sequence[str],
               x: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, corr_limit: float = CORR_LIMIT,
               cond_limit: float = COND_LIMIT, warn: bool = True) -> Uncertainty:
    """Covariance of the free parameters from the weighted Jacobian at the optimum.

    Parameters
    ----------
    J : ndarray (M, p)
        Jacobian of the weighted residuals with respect to the optimiser coordinates.
    residuals : ndarray (M,)
        Weighted residuals at the optimum.
    groups : sequence of slice
        Rows of each record.
    names : sequence of str
    x, lo, hi : ndarray (p,)
        Optimum and bounds (optimiser coordinates).
    warn : bool
        Emit :class:`IdentifiabilityWarning` for the problems found.
    """
    names = list(names)
    p = len(names)
    M = J.shape[0]
    notes: dict[str, str] = {}
    msgs: list[str] = []
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    at_lo = np.abs(x - lo) <= 1e-6 * span
    at_hi = np.abs(hi - x) <= 1e-6 * span
    for k in range(p):
        if at_lo[k] or at_hi[k]:
            notes[names[k]] = f"at {'lower' if at_lo[k] else 'upper'} bound: no uncertainty (held at the bound)"
    use = np.flatnonzero(~(at_lo | at_hi))
    cov = np.full((p, p), np.nan)
    cov_ac = np.full((p, p), np.nan)
    corr = np.full((p, p), np.nan)
    cond = float("nan")
    rho = [_ar1(residuals[g]) for g in groups]
    if use.size:
        Ju = J[:, use]
        norms = np.linalg.norm(Ju, axis=0)
        zero = norms == 0
        for k in use[zero]:
            notes[names[k]] = "no effect on the force (zero Jacobian column): not identifiable from these records"
            msgs.append(f"'{names[k]}' has no effect on the simulated force")
        use = use[~zero]
        Ju = J[:, use]
        norms = norms[~zero]
    if use.size:
        Jn = Ju / norms
        Hn = Jn.T @ Jn
        sv = np.linalg.svd(Hn, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        if not np.isfinite(cond) or cond > 1e15:
            w, V = np.linalg.eigh(Hn)
            vec = V[:, 0]
            big = np.argsort(-np.abs(vec))[:3]
            combo = " ".join(f"{vec[b]:+.2f} {names[use[b]]}" for b in big if abs(vec[b]) > 0.05)
            for k in use:
                notes[names[k]] = "singular J^T J: the parameters are not separately identifiable"
            msgs.append(f"singular Jacobian (condition number {cond:.3g}): the combination {combo} (in scaled "
                        "coordinates) does not change the force; fix one of these parameters")
        else:
            Hinv = np.linalg.inv(Hn)
            meat = np.zeros_like(Hn)
            meat_ac = np.zeros_like(Hn)
            dof = max(1.0 - use.size / max(M, 1), 1e-6)
            for g, r in zip(groups, rho, strict=True):
                e = residuals[g]
                n = max(e.size, 1)
                s2 = float(e @ e) / (n * dof)
                Jg = Jn[g]
                G = Jg.T @ Jg
                meat += s2 * G
                meat_ac += s2 * max((1 + r) / (1 - r), 1.0) * G
            Cn = Hinv @ meat @ Hinv
            Cn_ac = Hinv @ meat_ac @ Hinv
            C = Cn / np.outer(norms, norms)
            C_ac = Cn_ac / np.outer(norms, norms)
            cov[np.ix_(use, use)] = C
            cov_ac[np.ix_(use, use)] = C_ac
            sd = np.sqrt(np.diag(C))
            corr[np.ix_(use, use)] = C / np.outer(sd, sd)
            if cond > cond_limit:
                msgs.append(f"near-singular fit: condition number {cond:.3g} > {cond_limit:.0e}")
            for a in range(use.size):
                for b in range(a + 1, use.size):
                    c = corr[use[a], use[b]]
                    if abs(c) > corr_limit:
                        msgs.append(f"'{names[use[a]]}' and '{names[use[b]]}' are correlated by {c:+.4f} "
                                    f"(|corr| > {corr_limit}): the data hardly separate them")
    if warn:
        for m in msgs:
            warnings.warn(m, IdentifiabilityWarning, stacklevel=3)
    return Uncertainty(names, cov, cov_ac, corr, cond, notes, msgs, rho)


@dataclass
class InputNoiseCorrection:
    """Errors-in-variables correction of a least-squares estimate (see the module docstring).

    Attributes
    ----------
    bias : ndarray (p,)
        Estimated bias ``E[x_hat] - x_true`` caused by the input noise (optimiser coordinates).
    cov_input : ndarray (p, p)
        Covariance of the estimate's first-order response to the input noise.
    cov_mc : ndarray (p, p)
        Monte Carlo covariance of ``bias`` (from the spread of the pairs).
    n_pairs : int
        Antithetic pairs of noise draws used.
    """

    bias: np.ndarray
    cov_input: np.ndarray
    cov_mc: np.ndarray
    n_pairs: int

    def corrected(self, x: np.ndarray) -> np.ndarray:
        """The bias-corrected estimate ``x - bias``."""
        return np.asarray(x, dtype=float) - self.bias

    def total_covariance(self, cov: np.ndarray) -> np.ndarray:
        """Covariance of the corrected estimate: ``cov + cov_input + cov_mc`` (``cov``: the residual-based one)."""
        return np.asarray(cov, dtype=float) + self.cov_input + self.cov_mc


def _gauss_newton_step(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The least-squares step ``-(J^T J)^-1 J^T r`` (column-scaled for conditioning)."""
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    step, *_ = np.linalg.lstsq(J / norms, r, rcond=None)
    return -step / norms


def input_noise_correction(perturbed: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
                           n_pairs: int = 4) -> InputNoiseCorrection:
    """Bias and extra covariance of a least-squares estimate due to noise on a model input (SIMEX).

    Parameters
    ----------
    perturbed : callable
        ``perturbed(k, sign) -> (J, r)``: the weighted Jacobian (M, p) and residuals (M,) at the estimate,
        recomputed after adding ``sign * e_k`` to the measured input, where ``e_k`` is the k-th draw of noise
        with the input's own noise level (the same ``e_k`` for ``sign = +1`` and ``-1``).
    n_pairs : int
        Antithetic pairs (>= 2). The pair mean cancels the first-order term exactly, so a few pairs suffice.

    Returns
    -------
    InputNoiseCorrection
        In the coordinates of ``J``'s columns.
    """
    if n_pairs < 2:
        raise ValueError(f"input_noise_correction needs n_pairs >= 2 (for its Monte Carlo error), got {n_pairs}")
    means, halves = [], []
    for k in range(n_pairs):
        d_plus = _gauss_newton_step(*perturbed(k, 1))
        d_minus = _gauss_newton_step(*perturbed(k, -1))
        means.append(0.5 * (d_plus + d_minus))
        halves.append(0.5 * (d_plus - d_minus))
    means_a, halves_a = np.array(means), np.array(halves)
    bias = means_a.mean(axis=0)
    cov_input = halves_a.T @ halves_a / n_pairs  # zero mean by construction: no degree of freedom lost
    dm = means_a - bias
    cov_mc = dm.T @ dm / (n_pairs - 1) / n_pairs
    return InputNoiseCorrection(bias, cov_input, cov_mc, n_pairs)


def difference_noise_std(signal: np.ndarray, order: int = 2) -> float:
    """Standard deviation of white noise on a smooth, densely sampled signal, from its ``order``-th differences.

    The ``k``-th difference of white noise of variance ``s^2`` has variance ``C(2k, k) s^2`` (6 s^2 for k = 2),
    while a signal sampled far above its bandwidth loses ``(omega dt)^k`` of its amplitude (a 2.5 Hz motion
    at 1 kHz: 2.4e-4 for k = 2). A robust scale (median absolute deviation) keeps isolated steps out.

    Parameters
    ----------
    signal : array_like (N,)
    order : int
        Difference order (2 removes a locally linear trend).
    """
    d = np.diff(np.asarray(signal, dtype=float), n=order)
    if d.size < 8:
        raise ValueError(f"need at least {order + 8} samples to estimate the noise level, got {d.size + order}")
    mad = float(np.median(np.abs(d - np.median(d))))
    return mad / 0.6744897501960817 / math.sqrt(math.comb(2 * order, order))


def screen_correction(pb: Any, x: np.ndarray, corr: InputNoiseCorrection,
                      names: list[str]) -> tuple[np.ndarray, dict[str, Any]]:
    """The SIMEX-corrected estimate if it is a usable model, else the uncorrected one, and what was done.

    ``pb`` is the fit's problem (``lo``, ``hi`` bounds of the optimiser coordinates, ``objective.cost`` and
    ``vectors``); ``corr`` is modified in place when the correction is kept (no bias and no input-noise
    covariance for the parameters at a bound).

    A parameter the refinement left at a bound is not extrapolated (the bias of a constrained estimate is not
    the unconstrained one's); the correction of the others is kept only if it is finite, stays inside the
    bounds and the corrected model simulates the training records to a finite cost.
    """
    lo, hi = pb.lo, pb.hi
    span = np.where(np.isfinite(hi - lo), hi - lo, np.maximum(1.0, np.abs(x)))
    at_bound = (x - lo <= 1e-6 * span) | (hi - x <= 1e-6 * span)
    held = [n for n, b in zip(names, at_bound, strict=True) if b]
    bias = np.where(at_bound, 0.0, corr.bias)
    out: dict[str, Any] = {"applied": False, "held_at_bound": held}
    if not np.isfinite(bias).all() or not np.isfinite(corr.cov_input).all():
        bad = [n for n, b in zip(names, np.isfinite(bias), strict=True) if not b]
        out["reason"] = ("the noisy-velocity refits are not finite" + (f" ({', '.join(bad)})" if bad else "")
                         + ": the model cannot be simulated with the velocity noise added")
        return x, out
    xc = x - bias
    off = [n for n, v, a, b in zip(names, xc, lo, hi, strict=True) if not a <= v <= b]
    if off:
        out["reason"] = f"the corrected {', '.join(off)} would leave the bounds of the fit"
        return x, out
    cost0 = float(pb.objective.cost(pb.vectors(x[None, :]))[0])
    cost = float(pb.objective.cost(pb.vectors(xc[None, :]))[0])
    if not np.isfinite(cost):
        out["reason"] = "the corrected model does not simulate the training records to a finite force"
        return x, out
    keep = ~at_bound
    corr.bias = bias
    corr.cov_input = corr.cov_input * np.outer(keep, keep)
    corr.cov_mc = corr.cov_mc * np.outer(keep, keep)
    out.update(applied=True, cost_uncorrected=cost0, cost_corrected=cost)
    return xc, out

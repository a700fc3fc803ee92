"""Closed-loop validation of an inverse damper model: how much response it costs against the exact inverse.

Offline force tracking (the predicted current replayed on a test record) does not rank inverse models by
what matters in control: in the loop the desired force is often out of the damper's reach (right after each
reversal, below the 0 A force), the network's inputs leave the training distribution, and its errors feed
back through the structure. This module measures an inverse model where it is used:

* the frame (default: docs/method.md section 5) with the MR damper driven by the inverse network tracking the
  **ideal** F+NS law (:class:`~sysid.control.controllers.FNSNNInverse`, so the reference network plays no
  part), against the same law realised by the exact Bouc-Wen inverse
  (:class:`~sysid.control.controllers.ExactInverseFNS`, the best any inverse can do with this damper);
* on validation excitations that are *not* the acceptance cases of :mod:`sysid.evaluate`: steady-state
  harmonics at frequency ratios at least 5% away from every acceptance frequency (the harmonic case's
  0.974 f1 and every point of the full and the quick sweep over 0.8-1.4 f1, whose spacing leaves no gap of
  5% inside the band): 0.7, 0.75, 1.5 and 1.6 f1 at the paper's base acceleration; and Kanai-Tajimi random
  records with their own seeds (default 101-104; the evaluation's records use seeds 0-4 by default and
  refuse these);
* score: the mean over the **random records** of ``x5(inverse network) / x5(exact inverse)`` (RMS of the
  top-floor displacement); 1 means the network costs nothing; an unstable or diverging loop scores ``inf``.
  The harmonics are reported beside it (cycle-peak RMS) and count in the worst ratio, not in the score:
  the frequencies the 5% rule leaves lie outside the band the frame is designed for and the reference
  network is trained on, and move the frame far less than the acceptance cases (x5 of 8-14 mm against
  19-33 mm for the reference case), so they do not rank networks by what the acceptance measures. Scored on
  them, a search on the bundled case picked a one-lag, six-neuron inverse network (current NRMSE 0.73) and
  a reference network 44% off the law at resonance. The random records, with their own seeds, move the
  damped frame where it responds. Without random records (``seeds=()``) the harmonics are scored.

The hyperparameter search uses the score (``python -m sysid.fit tune inverse --objective closed-loop``) and
the inverse card reports it.

:class:`ReferenceValidation` does the same for the reference (F+NS) network: its force realised by the exact
inverse (:class:`~sysid.control.controllers.ReferenceNNExactInverse`) on the same excitations, with
``law_deviation`` (relative RMS of ``g NN_ref`` against the ideal law ``(g/2)(Ahat sgn(xdot) - x)`` on the
loop's own trajectory), the x5 ratio to the ideal law through the same exact inverse, and the per-cycle
spread of the harmonic responses. Offline accuracy does not guarantee any of them: a network can fit its
harmonic training grid well and still leave the law on the trajectories the damped frame really follows.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.control.calibration import calibrate
from sysid.control.controllers import NNMRC, ExactInverseFNS, FNSNNInverse, ReferenceNNExactInverse
from sysid.control.excitation import kanai_tajimi, sweep
from sysid.control.policy import MLPPolicy
from sysid.control.response import CAVEAT_REFERENCE_DEVIATION, CAVEAT_SPREAD
from sysid.control.simulate import ClosedLoop, harmonic_scenario, random_scenario
from sysid.control.structure import ShearFrame, reference_frame
from sysid.data import DamperRecord
from sysid.models.reference import fns_law
from sysid.networks.inverse import sample_rate

__all__ = ["CAVEAT_REFERENCE_DEVIATION", "CAVEAT_SPREAD", "InverseValidation", "ReferenceValidation",
           "VALIDATION_RATIOS", "VALIDATION_SEEDS", "inverse_check", "law_deviation", "law_forces",
           "validation_loop"]

#: harmonic validation frequencies [omega / omega1]: at least 5% from the harmonic acceptance case (0.974 f1) and
#: from every sweep point of the full and the quick protocol (0.8-1.4 f1; sysid.evaluate.acceptance_frequency_ratios)
VALIDATION_RATIOS = (0.7, 0.75, 1.5, 1.6)
#: seeds of the random validation records, the ones the searches score on (the evaluation's random records use
#: other seeds, 0-4 by default)
VALIDATION_SEEDS = (101, 102, 103, 104)


class InverseValidation:
    """Closed-loop validation scenarios for inverse models, with the exact-inverse baseline computed once.

    Parameters
    ----------
    frame, damper : optional
        The frame and the plant of the loop, as in :class:`~sysid.control.simulate.ClosedLoop` (default the
        reference frame and the paper's Table 1 damper).
    ratios : sequence of float
        Harmonic validation frequency ratios ``omega / omega1``.
    seeds : sequence of int
        Seeds of the random validation records.
    random_duration : float
        Length of each random record [s].
    n_transient, n_measure : int
        Harmonic transient and measured cycles.
    gain : {"formula", "exact"}
        F+NS gain (Main & Krenk formula or the exact eigenvalue optimum).
    threads : int, optional
        numba threads.
    dt : float
        Controller interval [s] (the networks' sample interval).
    command_range : (float, float), optional
        Command range of a bare damper model [A].
    """

    def __init__(self, frame: ShearFrame | None = None, damper: Any | None = None, *,
                 ratios: Sequence[float] = VALIDATION_RATIOS, seeds: Sequence[int] = VALIDATION_SEEDS,
                 random_duration: float = 40.0, n_transient: int = 30, n_measure: int = 6,
                 gain: str = "formula", threads: int | None = None, dt: float = 1e-3,
                 command_range: tuple[float, float] | None = None) -> None:
        if not ratios and not seeds:
            raise DataError("closed-loop validation needs at least one harmonic ratio or one random seed")
        if gain not in ("formula", "exact"):
            raise DataError(f"gain must be 'formula' or 'exact', got {gain!r}")
        self.frame = reference_frame() if frame is None else frame
        self.loop = ClosedLoop(self.frame, damper, dt=dt, command_range=command_range)
        cal = calibrate(self.frame)
        self.g = float(cal.g_opt_formula if gain == "formula" else cal.g_opt_exact)
        self.ratios = tuple(float(r) for r in ratios)
        self.seeds = tuple(int(s) for s in seeds)
        self.n_transient, self.n_measure, self.threads = int(n_transient), int(n_measure), threads
        self._harm = sweep(self.loop.omega1, self.ratios) if self.ratios else []
        self._rand = [kanai_tajimi(random_duration, self.loop.dt, seed=s) for s in self.seeds]
        self.labels = [f"harmonic {r:g} f1" for r in self.ratios] + [f"random seed {s}" for s in self.seeds]
        # the cases the score averages: the random records, or the harmonics when there are none (module docstring)
        n_h = len(self.ratios)
        self.scored = np.array([not self.seeds] * n_h + [True] * len(self.seeds), dtype=bool)
        self.baseline = self._x5(ExactInverseFNS(g=self.g))

    def _x5(self, controller) -> np.ndarray:
        scs = [harmonic_scenario(controller, e, n_transient=self.n_transient, n_measure=self.n_measure)
               for e in self._harm]
        scs += [random_scenario(controller, e) for e in self._rand]
        out = []
        for r, sc in zip(self.loop.run(scs, threads=self.threads), scs, strict=True):
            m = r.metrics()
            out.append(m["x5"] if sc.period > 0 else m["x5_rms"])
        return np.array(out, dtype=float)

    def evaluate(self, inverse: MLPPolicy, i_max: float | None = None) -> dict[str, Any]:
        """Score an inverse policy (``i_max`` [A]: its current limit, default the top of the plant's range).

        Returns
        -------
        dict
            ``score`` (mean ratio over the scored cases, lower is better, ``inf`` when any response is not
            finite), ``max_ratio`` (worst over every case), ``scored_on``, and ``cases``: one row per excitation
            with ``x5`` of the network and of the exact inverse [m] and whether it is scored.
        """
        return self._score(FNSNNInverse(g=self.g, inverse_policy=inverse, i_max=i_max),
                           "x5 of FNSNNInverse / x5 of ExactInverseFNS (cycle-peak RMS for harmonics, RMS for random)")

    def evaluate_pair(self, reference: MLPPolicy, inverse: MLPPolicy, i_max: float | None = None) -> dict[str, Any]:
        """Score a whole NN-MRC pair (:class:`~sysid.control.controllers.NNMRC`) against the exact inverse F+NS;
        the same keys as :meth:`evaluate`."""
        return self._score(NNMRC(g=self.g, reference_policy=reference, inverse_policy=inverse, i_max=i_max),
                           "x5 of NN-MRC / x5 of ExactInverseFNS (cycle-peak RMS for harmonics, RMS for random)")

    def _score(self, controller: Any, measure: str) -> dict[str, Any]:
        x5 = self._x5(controller)
        ratio = x5 / self.baseline
        ok = bool(np.all(np.isfinite(ratio)))
        return {
            "score": float(ratio[self.scored].mean()) if ok else math.inf,
            "max_ratio": float(ratio.max()) if ok else math.inf,
            "scored_on": self._scored_on(),
            "g": self.g,
            "measure": measure,
            "cases": [{"excitation": lab, "x5": float(a), "x5_exact_inverse": float(b), "ratio": float(c),
                       "scored": bool(k)}
                      for lab, a, b, c, k in zip(self.labels, x5, self.baseline, ratio, self.scored, strict=True)],
        }

    def _scored_on(self) -> str:
        return "the random records" if self.seeds else "the harmonics"


def law_forces(result: Any, g: float, omega1: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired force and ideal F+NS force ``(g/2)(Ahat sgn(xdot) - x)`` [N] over a recorded run's window."""
    R = result.response
    if R is None:
        raise DataError("law_deviation needs a recorded run (scenario record=True)")
    t0, t1 = result.scenario.window
    sel = (R.time >= t0) & (R.time < t1)
    x, v = R.damper_x[sel], R.damper_v[sel]
    return R.force_des[sel], g * fns_law(x, v, omega1)


def law_deviation(result: Any, g: float, omega1: float) -> float:
    """Relative RMS of the desired force against the ideal F+NS law on a recorded run's measurement window.

    ``|| f_des - (g/2)(Ahat sgn(xdot) - x) || / || (g/2)(Ahat sgn(xdot) - x) ||`` with
    ``Ahat = sqrt(x^2 + (xdot/omega1)^2)`` (docs/method.md section 3), ``x, xdot`` the damper motion.

    Parameters
    ----------
    result : ScenarioResult
        A run with ``record=True``.
    g : float
        F+NS gain [N/m].
    omega1 : float
        Frequency of the amplitude estimate [rad/s].
    """
    f_des, ideal = law_forces(result, g, omega1)
    return float(np.sqrt(np.mean((f_des - ideal) ** 2)) / max(np.sqrt(np.mean(ideal**2)), 1e-12))


class ReferenceValidation(InverseValidation):
    """Closed-loop validation of a reference (F+NS) network, realised by the exact inverse (module docstring).

    Same parameters as :class:`InverseValidation`.
    """

    def evaluate(self, reference: MLPPolicy, i_max: float | None = None) -> dict[str, Any]:  # type: ignore[override]
        """Check a reference policy (``i_max`` [A]: the exact inverse's limit, default the top of the range).

        Returns
        -------
        dict
            ``law_deviation`` (largest over the excitations; ``law_deviation_mean``: the mean over the scored
            cases, which ``tune reference --objective closed-loop`` minimises), ``x5_ratio`` (mean over the scored
            cases of x5 against the ideal law through the same exact inverse), ``spread`` (largest per-cycle
            spread of the harmonic x5 peaks, as a fraction of J), ``scored_on``, and one row per excitation in
            ``cases``.
        """
        ctl = ReferenceNNExactInverse(g=self.g, reference_policy=reference, i_max=i_max)
        scs = [harmonic_scenario(ctl, e, n_transient=self.n_transient, n_measure=self.n_measure, record=True)
               for e in self._harm]
        scs += [random_scenario(ctl, e, record=True) for e in self._rand]
        cases = []
        for lab, r, sc, base, k in zip(self.labels, self.loop.run(scs, threads=self.threads), scs, self.baseline,
                                       self.scored, strict=True):
            m = r.metrics()
            x5 = m["x5"] if sc.period > 0 else m["x5_rms"]
            dev = law_deviation(r, self.g, self.loop.omega1)
            cases.append({"excitation": lab, "x5": float(x5), "x5_ideal_law": float(base), "ratio": float(x5 / base),
                          "law_deviation": dev, "spread": float(m.get("x5_spread", 0.0)) if sc.period > 0 else None,
                          "scored": bool(k)})
        ok = all(math.isfinite(c["ratio"]) and math.isfinite(c["law_deviation"]) for c in cases)
        spreads = [c["spread"] for c in cases if c["spread"] is not None]
        scored = [c for c in cases if c["scored"]]
        return {
            "law_deviation": max(c["law_deviation"] for c in cases) if ok else math.inf,
            "law_deviation_mean": float(np.mean([c["law_deviation"] for c in scored])) if ok else math.inf,
            "x5_ratio": float(np.mean([c["ratio"] for c in scored])) if ok else math.inf,
            "scored_on": self._scored_on(),
            "spread": max(spreads) if spreads else 0.0,
            "g": self.g,
            "measure": "g x reference NN through the exact inverse vs the ideal F+NS law through the exact inverse",
            "cases": cases,
        }


def validation_loop(records: Sequence[DamperRecord], *, frame: Any | None, plant: Any | None, damper: Any | None,
                    command_range: tuple[float, float]) -> tuple[Any, float]:
    """The closed-loop validation of inverse networks trained on ``records`` and their controller rate [Hz].

    ``plant`` (a :class:`~sysid.control.Plant`) is the damper; else ``damper`` (a bare model) over
    ``command_range``; the loop runs on ``frame`` (default the reference frame) at the records' sample rate.
    """
    if damper is None and plant is None:
        raise DataError("the closed-loop check needs the damper the network drives: give --damper table1 or a "
                        "Bouc-Wen model folder (python -m sysid.fit bouc-wen)")
    fs = sample_rate(records)
    if fs is None:
        raise DataError("the training records have different sample rates; the closed loop runs at one controller "
                        "rate: resample them to one rate first")
    loop = (InverseValidation(frame, plant, dt=1.0 / fs) if plant is not None
            else InverseValidation(frame, damper, command_range=command_range, dt=1.0 / fs))
    return loop, fs


def inverse_check(frame: Any | None, plant: Any | None, damper: Any | None) -> Callable[..., tuple[InverseValidation,
                                                                                               float]]:
    """The closed-loop check of :func:`sysid.networks.inverse.train_inverse` on ``frame`` with ``plant`` (or
    the bare ``damper``): :func:`validation_loop` with these bound, called with the training records and
    ``command_range``."""
    return functools.partial(validation_loop, frame=frame, plant=plant, damper=damper)

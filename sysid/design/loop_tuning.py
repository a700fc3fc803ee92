"""NN-MRC tuned on the structure's response: Levenberg-Marquardt through the closed loop.

Loop-trained NN-MRC (:mod:`sysid.design.loop_training`) imitates the model-based controller, the exact Bouc-Wen
inverse tracking the F+NS law, so at best it equals it. That law is designed for an ideal friction damper; the
MR damper's current filter, force range and hysteresis leave a gap no imitation closes. Here both networks
(the same architecture, so the export and the C controller work unchanged) are fine-tuned on what the
controller is for, the response of the structure:

* **Residuals.** On the *tuning excitations* (:func:`tuning_cases`: harmonics at frequency ratios and amplitudes
  of their own inside the band the frame responds in, never a validation or an acceptance case), the
  top-floor displacement at every ``every``-th controller sample of the case's window, divided by the exact
  inverse F+NS's RMS on that case and by the square root of the window's sample count, so each case weighs its
  mean square relative to the model-based controller (``sum r^2`` = the sum over the cases of the squared RMS
  ratio). Beside them, a chatter term: the command's increments between recorded samples over the command range, times
  ``sqrt(chatter / N)`` (``chatter`` = 0.05 by default), so a command that swings over its whole range at every
  recorded sample costs as much as 5% of a case's response.
* **Jacobian.** Forward sensitivities through the loop (frame, damper model with its hysteretic state and
  current filter, both networks, the command clip and the passivity switch) in the compiled kernel
  (:mod:`sysid.control.loop_tangent`), restarted every ``harmonic_horizon`` periods of the first mode (2 by
  default; ``record_horizon`` for sampled records). The exact derivative of a whole run grows without bound
  along the loop (on the bundled Table 1 chain its largest entry reached 1e10 on 20 s random and
  earthquake-like records; on the UTFSM chain 1e18 within 0.1 s, where an inverse network fed the measured
  force closes a fast inner loop), so a linear model of the loss holds for no useful step. Measured on the
  Table 1 chain's first pair (8 harmonics, 10 iterations): restarting every 2 periods lowered the validation
  score from 1.076 to 1.020; every half period, 1.062; every 4 periods, the loss fell further but the
  validation score rose (1.05 to 1.24); with the random and earthquake-like records added (restarted every
  half period), 1.070. Random motion is left to the validation records.
* **Steps.** Levenberg-Marquardt with Marquardt's diagonal scaling: ``(J^T J + mu diag(J^T J)) d = -J^T r``;
  a step is taken when it lowers ``sum r^2``, else ``mu`` grows tenfold (at most ``max_tries`` times per
  iteration); an accepted step divides it by ten.
* **Early stopping on the validation loop score.** After every accepted step the pair is scored on the
  validation excitations: the larger of the mean ``x5(NN-MRC) / x5(exact inverse F+NS)`` over the random
  validation records (:class:`~sysid.design.validation.InverseValidation`) and over the *validation harmonics*
  (the training harmonics of loop training not used here, at 1.3x the paper's base acceleration). The weights
  of the lowest validation score are kept (the loop-trained ones when no step improves it); tuning stops after
  ``patience`` accepted steps without improvement (3), after ``max_iter`` iterations (10), when no step lowers the loss,
  or when the Jacobian is not finite (a loop whose sensitivities grow without bound: the record says so).

The loop is non-smooth (the clip and the passivity switch) and, where an inverse network's own-output
recursion is unstable, its sensitivities grow exponentially along the trajectory; the Jacobian is then the
exact derivative of a map that is not well approximated by it beyond a small step, and LM's step control
rejects the steps. The card records every iteration (loss, mu, tries, validation score) and how far the tuned
networks left the F+NS law (the law deviation of :func:`~sysid.design.validation.law_deviation` on the
harmonic case's trajectory, before and after).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.control.controllers import NNMRC, ExactInverseFNS
from sysid.control.excitation import (
    PAPER_BASE_DISPLACEMENT,
    PAPER_OMEGA,
    Harmonic,
    earthquake_suite,
    kanai_tajimi,
    sweep,
)
from sysid.control.loop_tangent import LoopTangent, TangentCase
from sysid.control.simulate import ClosedLoop, Scenario, harmonic_scenario
from sysid.design.loop_training import TRAINING_RATIOS, TRAINING_SEEDS
from sysid.design.validation import InverseValidation

__all__ = ["LoopTuning", "LoopTuningResult", "TUNING_ACCELS", "TUNING_RATIOS", "VALIDATION_HARMONIC_RATIOS",
           "ValidationScore", "tuning_cases"]

#: frequency ratios omega / omega1 of the tuning harmonics (a subset of loop training's, inside the band)
TUNING_RATIOS = (0.862, 0.937, 1.037, 1.163)
#: their base-acceleration amplitudes as multiples of the paper's (the acceptance cases use 1.0)
TUNING_ACCELS = (0.7, 1.3)
#: the validation harmonics: loop training's other training ratios, at 1.3x the paper's base acceleration
VALIDATION_HARMONIC_RATIOS = tuple(r for r in TRAINING_RATIOS if r not in TUNING_RATIOS)
VALIDATION_HARMONIC_ACCEL = 1.3


def tuning_cases(omega1: float, *, dt: float, ratios: Sequence[float] = TUNING_RATIOS,
                 accels: Sequence[float] = TUNING_ACCELS, n_transient: int = 10, n_measure: int = 3,
                 random_rms: float | None = None, pga: float | None = None, record_duration: float = 20.0,
                 ) -> list[TangentCase]:
    """The tuning excitations (module docstring): harmonics (``ratios`` x ``accels``, ``n_transient`` cycles
    discarded, ``n_measure`` measured) and, when asked, a Kanai-Tajimi record of ``random_rms`` [m/s^2] (seed
    ``TRAINING_SEEDS[0]``, window after 5 s) and an earthquake-like record of PGA ``pga`` [m/s^2] (seed
    ``TRAINING_SEEDS[-1]``, whole record); by default none (module docstring: their sensitivities grow too
    fast to guide a step; the validation records judge random motion)."""
    a0 = PAPER_OMEGA**2 * PAPER_BASE_DISPLACEMENT
    cases = []
    for s in accels:
        for h in sweep(omega1, list(ratios), accel=s * a0):
            T = h.period
            cases.append(TangentCase(h, (n_transient + n_measure) * T, (n_transient * T, (n_transient + n_measure) * T),
                                     f"harmonic {h.omega / omega1:.3f} f1 at {s:g}x"))
    if random_rms is not None:
        r = kanai_tajimi(record_duration, dt, seed=TRAINING_SEEDS[0], rms=random_rms)
        cases.append(TangentCase(r, r.duration, (min(5.0, 0.25 * r.duration), r.duration),
                                 f"random {random_rms:g} m/s^2 seed {TRAINING_SEEDS[0]}"))
    if pga is not None:
        e = earthquake_suite(omega1, [pga], [TRAINING_SEEDS[-1]], duration=record_duration, dt=dt)[0]
        cases.append(TangentCase(e, e.duration, (0.0, e.duration),
                                 f"earthquake-like PGA {pga:g} m/s^2 seed {TRAINING_SEEDS[-1]}"))
    return cases


class ValidationScore:
    """The validation loop score of an NN-MRC pair: the larger of the mean ``x5(NN-MRC) / x5(exact inverse
    F+NS)`` over the validation records (:meth:`InverseValidation.evaluate_pair`) and over the validation
    harmonics (:data:`VALIDATION_HARMONIC_RATIOS` at :data:`VALIDATION_HARMONIC_ACCEL` x the paper's base
    acceleration); ``inf`` when a response is not finite.

    Parameters
    ----------
    loop : ClosedLoop
    validation : InverseValidation
    g : float
        F+NS gain of the exact-inverse baseline [N/m].
    i_max : float, optional
        Its current limit (default the top of the command range).
    threads : int, optional
    """

    def __init__(self, loop: ClosedLoop, validation: InverseValidation, *, g: float, i_max: float | None = None,
                 threads: int | None = None) -> None:
        self.loop, self.validation, self.threads = loop, validation, threads
        a0 = PAPER_OMEGA**2 * PAPER_BASE_DISPLACEMENT
        self.harmonics = sweep(loop.omega1, list(VALIDATION_HARMONIC_RATIOS), accel=VALIDATION_HARMONIC_ACCEL * a0)
        self.baseline = self._harmonic_x5(ExactInverseFNS(g=g, i_max=i_max))

    def _harmonic_x5(self, controller: Any) -> np.ndarray:
        scs = [harmonic_scenario(controller, h, n_transient=self.validation.n_transient,
                                 n_measure=self.validation.n_measure) for h in self.harmonics]
        return np.array([r.metrics()["x5"] for r in self.loop.run(scs, threads=self.threads)])

    def __call__(self, controller: NNMRC) -> dict[str, Any]:
        """``score``, ``records`` and ``harmonics`` (the two means) and ``worst_case`` (the largest ratio)."""
        v = self.validation.evaluate_pair(controller.reference_policy, controller.inverse_policy,
                                          i_max=controller.i_max)
        h = self._harmonic_x5(controller) / self.baseline
        ok = bool(np.all(np.isfinite(h)))
        hs = float(h.mean()) if ok else math.inf
        return {"score": max(float(v["score"]), hs), "records": float(v["score"]), "harmonics": hs,
                "worst_case": max(float(v["max_ratio"]), float(h.max()) if ok else math.inf)}


@dataclass
class LoopTuningResult:
    """The tuned pair and the record of the tuning.

    Attributes
    ----------
    controller : NNMRC
        NN-MRC with the kept weights (``name="nn_mrc_tuned"``).
    iterations : list of dict
        One row per iteration: ``loss`` (``sum r^2`` before the step), ``loss_new``, ``mu``, ``tries``,
        ``accepted``, ``validation_score`` (after an accepted step), ``step_norm`` (relative to ``|theta|``),
        ``seconds``.
    initial, final : dict
        Loss, per-case RMS ratios to the exact inverse, chatter and validation score of the loop-trained and of
        the kept weights.
    kept_iteration : int
        Iteration whose weights are kept (0: the loop-trained ones).
    stop_reason : str
    law_deviation : dict
        Relative RMS deviation of ``g NN_ref`` from the F+NS law on the tuning harmonics' trajectories,
        ``before`` and ``after``.
    seconds : float
    """

    controller: NNMRC
    iterations: list[dict[str, Any]]
    initial: dict[str, Any]
    final: dict[str, Any]
    kept_iteration: int
    stop_reason: str
    law_deviation: dict[str, float]
    seconds: float


@dataclass
class LoopTuning:
    """Levenberg-Marquardt fine-tuning of an NN-MRC pair on the closed-loop response (module docstring).

    Parameters
    ----------
    loop : ClosedLoop
        The frame and the plant card (simulated and differentiated).
    validation : InverseValidation
        The validation records (the same object loop training scores with).
    controller : NNMRC
        The loop-trained pair to start from.
    cases : sequence of TangentCase, optional
        Tuning excitations (default :func:`tuning_cases`).
    every : int
        Residual sampling [controller samples].
    chatter : float
        Weight of the command-increment term (module docstring).
    max_iter : int
        Levenberg-Marquardt iterations at most.
    patience : int
        Accepted steps without a lower validation score before stopping.
    mu : float
        Initial damping.
    max_tries : int
        Damping increases per iteration before giving up.
    threads : int, optional
        numba threads.
    say : callable, optional
        Progress lines.
    """

    loop: ClosedLoop
    validation: InverseValidation
    controller: NNMRC
    cases: Sequence[TangentCase] | None = None
    every: int = 10
    chatter: float = 0.05
    harmonic_horizon: float | None = 2.0
    record_horizon: float | None = 0.5
    max_iter: int = 10
    patience: int = 3
    mu: float = 1.0
    max_tries: int = 5
    threads: int | None = None
    say: Callable[[str], None] | None = None

    def __post_init__(self) -> None:
        if self.max_iter < 0 or self.patience < 1 or self.max_tries < 1:
            raise DataError("max_iter must be >= 0, patience and max_tries >= 1")
        if not (self.chatter >= 0 and math.isfinite(self.chatter)):
            raise DataError(f"chatter = {self.chatter}: the chatter weight must be a finite value >= 0")
        if not self.mu > 0:
            raise DataError(f"mu = {self.mu}: the initial damping must be positive")
        if self.cases is None:
            self.cases = tuning_cases(self.loop.omega1, dt=self.loop.dt)
        self.cases = list(self.cases)
        if not self.cases:
            raise DataError("no tuning excitations")
        T1 = 2 * math.pi / self.loop.omega1
        for nm in ("harmonic_horizon", "record_horizon"):
            h = getattr(self, nm)
            if h is not None and not (h > 0 and math.isfinite(h)):
                raise DataError(f"{nm} = {h}: give a positive number of first-mode periods, or None (no restart)")
        self._horizon = [None if h is None else h * T1 for h in
                         (self.harmonic_horizon if isinstance(c.excitation, Harmonic) else self.record_horizon
                          for c in self.cases)]
        self.tangent = LoopTangent(self.loop, self.controller, every=self.every, threads=self.threads)
        self._validator = ValidationScore(self.loop, self.validation, g=self.tangent.g, i_max=self.controller.i_max,
                                          threads=self.threads)
        self._scale = self._rms(ExactInverseFNS(g=self.tangent.g, i_max=self.controller.i_max))
        lo, hi = self.loop.plant.command_range
        self._range = float(hi - lo) if hi > lo else 1.0

    # ------------------------------------------------------------------ measures
    def _rms(self, controller: Any) -> np.ndarray:
        """RMS of the top-floor displacement over each case's window [m] (the residual scales)."""
        n = self.loop.frame.n
        scs = [Scenario(controller, c.excitation, c.duration, c.window,
                        c.excitation.period if isinstance(c.excitation, Harmonic) else 0.0, False, c.label)
               for c in self.cases]
        return np.array([r.rms[n - 1] for r in self.loop.run(scs, threads=self.threads)])

    def validation_score(self, controller: NNMRC) -> dict[str, Any]:
        """The validation loop score of a pair (:class:`ValidationScore`)."""
        return self._validator(controller)

    def residuals(self, theta: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]]:
        """The residual vector (module docstring), its Jacobian with respect to theta (or None) and the
        per-case measures (``ratios``: RMS over the window relative to the exact inverse; ``chatter``: the RMS
        command increment over the command range)."""
        runs = self.tangent.run(theta, self.cases, jacobian=jacobian, horizon=self._horizon)
        rs, js, ratios, chat = [], [], [], []
        wc = math.sqrt(self.chatter)
        for run, s in zip(runs, self._scale, strict=True):
            N = run.x_top.size
            w = 1.0 / (s * math.sqrt(N))
            rs.append(w * run.x_top)
            ratios.append(float(np.sqrt(np.mean(run.x_top**2)) / s))
            di = np.diff(run.command) / self._range
            chat.append(float(np.sqrt(np.mean(di**2))) if di.size else 0.0)
            if jacobian:
                js.append(w * run.d_x_top)
            if self.chatter > 0 and di.size:
                wi = wc / math.sqrt(di.size)
                rs.append(wi * di)
                if jacobian:
                    js.append(wi * np.diff(run.d_command, axis=0) / self._range)
        r = np.concatenate(rs)
        J = np.concatenate(js) if jacobian else None
        return r, J, {"ratios": ratios, "chatter": chat}

    # ------------------------------------------------------------------ fit
    def fit(self) -> LoopTuningResult:
        """Tune (module docstring); returns the kept pair and the record."""
        t_start = time.perf_counter()
        say = self.say or (lambda s: None)
        theta = self.tangent.theta0
        r, J, meas = self.residuals(theta, True)
        loss = float(r @ r)
        v0 = self.validation_score(self.controller)
        initial = {"loss": loss, **meas, "validation": v0}
        say(f"  tune: start loss {loss:.5g}, validation {v0['score']:.4f}")
        best = {"theta": theta.copy(), "score": v0["score"], "iteration": 0, "loss": loss, "meas": meas,
                "validation": v0}
        mu = float(self.mu)
        rows: list[dict[str, Any]] = []
        stop = f"max_iter ({self.max_iter})"
        since = 0
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            if J is None or not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
                stop = "the loop's sensitivities are not finite (they grow without bound along the trajectory)"
                break
            JtJ = J.T @ J
            g = J.T @ r
            d = np.diag(JtJ).copy()
            d = np.where(d > 0, d, d.max() * 1e-12 if d.max() > 0 else 1.0)
            accepted = False
            tries = 0
            new_loss = math.inf
            step = np.zeros_like(theta)
            while tries < self.max_tries:
                tries += 1
                try:
                    step = -np.linalg.solve(JtJ + mu * np.diag(d), g)
                except np.linalg.LinAlgError:
                    mu *= 10.0
                    continue
                cand = theta + step
                rn, _, _ = self.residuals(cand, False)
                new_loss = float(rn @ rn)
                if math.isfinite(new_loss) and new_loss < loss:
                    accepted = True
                    break
                mu *= 10.0
            row = {"iteration": it, "loss": loss, "loss_new": new_loss if math.isfinite(new_loss) else None,
                   "mu": mu, "tries": tries, "accepted": accepted,
                   "step_norm": float(np.linalg.norm(step) / max(np.linalg.norm(theta), 1e-300))}
            if not accepted:
                row["seconds"] = time.perf_counter() - t0
                rows.append(row)
                stop = f"no step lowered the loss in {self.max_tries} tries (mu up to {mu:.3g})"
                break
            theta = theta + step
            mu = max(mu / 10.0, 1e-12)
            r, J, meas = self.residuals(theta, True)
            loss = float(r @ r)
            ctl = self.tangent.controller_at(theta)
            v = self.validation_score(ctl)
            row["validation_score"] = v["score"]
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            say(f"  tune: iteration {it} loss {row['loss']:.5g} -> {loss:.5g} (mu {mu:.3g}, {tries} tries), "
                f"validation {v['score']:.4f}")
            if v["score"] < best["score"]:
                best = {"theta": theta.copy(), "score": v["score"], "iteration": it, "loss": loss, "meas": meas,
                        "validation": v}
                since = 0
            else:
                since += 1
                if since >= self.patience:
                    stop = f"patience: {self.patience} accepted steps without a lower validation score"
                    break
        kept = self.tangent.controller_at(best["theta"], name="nn_mrc_tuned")
        final = {"loss": best["loss"], **best["meas"], "validation": best["validation"]}
        dev = {"before": self._law_deviation(self.controller), "after": self._law_deviation(kept)}
        return LoopTuningResult(kept, rows, initial, final, int(best["iteration"]), stop, dev,
                                time.perf_counter() - t_start)

    def _law_deviation(self, controller: NNMRC) -> float:
        """Relative RMS of ``g NN_ref`` against the F+NS law on the tuning harmonics' trajectories (pooled)."""
        from sysid.design.validation import law_forces

        scs = [harmonic_scenario(controller, c.excitation, n_transient=10, n_measure=3, record=True)
               for c in self.cases if isinstance(c.excitation, Harmonic)]
        num = den = 0.0
        for res in self.loop.run(scs, threads=self.threads):
            f_nn, f_law = law_forces(res, self.tangent.g, self.loop.omega1)
            num += float(np.sum((f_nn - f_law) ** 2))
            den += float(np.sum(f_law**2))
        return math.sqrt(num / den) if den > 0 else math.nan

    def config(self) -> dict[str, Any]:
        """The settings, as recorded in the card."""
        return {"every": self.every, "chatter": self.chatter, "harmonic_horizon": self.harmonic_horizon,
                "record_horizon": self.record_horizon, "max_iter": self.max_iter, "patience": self.patience,
                "mu": self.mu, "max_tries": self.max_tries, "n_params": self.tangent.n_params,
                "validation_harmonic_ratios": list(VALIDATION_HARMONIC_RATIOS),
                "validation_harmonic_accel": VALIDATION_HARMONIC_ACCEL}

    def excitation_labels(self) -> list[str]:
        """The tuning excitations, as the card lists them."""
        return [c.label for c in self.cases]  # type: ignore[union-attr]

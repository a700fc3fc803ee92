"""Loop-trained NN-MRC: both networks trained on the states the closed loop visits (data aggregation).

The paper trains the reference network on clean harmonic motion and the inverse network on test records,
then puts them in a loop where neither input distribution holds: the loop's motion has rippled reversals,
and the inverse network's force input is the *desired* force, often below the damper's 0 A force or above its
reach. This module trains them where they are used, by dataset aggregation (DAgger; Ross, Gordon and Bagnell
2011):

1. **Round 0, the expert's states.** The model-based controller the networks stand for, the exact Bouc-Wen
   inverse of the plant card tracking the F+NS law (:class:`~sysid.control.controllers.ExactInverseFNS`), runs
   the frame on the *training excitations* (below) for each F+NS gain; its recorded states are labelled and
   both networks trained on them (plus, for coverage, a harmonic grid for the reference network and records
   simulated from the plant card under a random command for the inverse network).
2. **Rounds 1, 2, ...** NN-MRC with the current networks runs the same excitations; the states *it* meets are
   labelled, added to the data, and both networks retrained from their seed on everything gathered so far.
3. Each round is scored twice, and its **round score** is the larger of the two:

   * on the **validation excitations** of :mod:`sysid.design.validation` (their own harmonics and seeds): the
     mean over the random validation records of ``x5(NN-MRC) / x5(exact inverse F+NS)``;
   * on the **training harmonics**: the mean over them of the same ratio (cycle-peak RMS of the top-floor
     displacement), from the runs that gather the next round's states (so it costs no extra simulation).

   The validation harmonics keep 5% away from every acceptance frequency, which leaves none inside the band
   0.8-1.4 f1 where the frame responds, and the random records excite that band only broadly: on a damper card
   none of the code was tuned on, two of three pairs scored within 1.5% of the exact inverse on the validation
   records while leaving it by 20% in the harmonic case and by up to 94% at some sweep frequencies. The training
   harmonics lie inside the band (at their own frequencies and amplitudes, never an acceptance case) and show it.
   The networks are fitted to labels at the states, not to these responses, so the score ranks rounds by how
   the loop they close behaves. ``select="validation"`` scores the validation records only. The round with the
   lowest round score is kept; aggregation stops after ``rounds``, or after ``patience`` rounds in a row that do
   not improve it by ``min_gain``.
4. **Inverse candidates.** The inverse network's loop behaviour is not fixed by its fit to the labels: on the
   same round-0 data of the UTFSM card, six initialisations gave round scores from 1.02 to 1.74 at training
   losses within 25% of each other, and the loss did not rank them (``docs/experiments/loop_sensitivity.py``).
   So each round trains ``inverse_candidates`` inverse networks from the seeds ``seed``, ``seed + 1000``, ...,
   scores each with the round's reference network by the round score above (validation records and training
   harmonics: never an acceptance case) and keeps the lowest. The reference network is trained once per round:
   swapping the networks of two runs showed that the inverse network carries the spread.

Labels, at every recorded sample ``k`` of a run (the damper's displacement ``x``, velocity ``v``, Bouc-Wen
state ``z`` (and ``y`` of a Spencer plant) and the desired force ``f_des`` the loop asked for):

* reference network: the F+NS law at that state, ``(Ahat sgn(v) - x) / 2`` with the energy amplitude
  ``Ahat = sqrt(x^2 + (v / omega1)^2)`` (:func:`sysid.models.reference.fns_law`): the same function the
  exact-inverse and ideal controllers realise, the law deviation measures and the card's frequency table uses;
* inverse network: the command the exact inverse of the plant card gives for ``f_des`` at that state
  (:func:`sysid.control.kernel_plant.exact_inverse_current`), clipped to the command range, and the bottom of
  the range where ``f_des`` is not dissipative (the loop's passivity rule); its force lags read the past
  desired forces (``force history = desired``), so the network's inputs in training are exactly those it
  reads in the loop and no inner loop through the measured force can oscillate.

Training, validation and acceptance excitations are disjoint: the training harmonics lie at their own
frequency ratios and amplitudes (:data:`TRAINING_RATIOS`, :data:`TRAINING_ACCELS`), the random and
earthquake-like records at their own seeds (:data:`TRAINING_SEEDS`, from 201; validation uses 101-104, the
evaluation 0-4 and refuses both).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numba as nb
import numpy as np

from sysid._errors import DataError
from sysid.control.calibration import calibrate
from sysid.control.controllers import NNMRC, ExactInverseFNS
from sysid.control.excitation import PAPER_BASE_DISPLACEMENT, PAPER_OMEGA, earthquake_suite, kanai_tajimi, sweep
from sysid.control.kernel_plant import exact_inverse_current
from sysid.control.policy import policy_from_narx, with_force_history
from sysid.control.simulate import ClosedLoop, harmonic_scenario, random_scenario
from sysid.models.reference import fns_law
from sysid.networks.reference import make_reference_model, training_motion
from sysid.train import LMOptions, NARXRegressor

INVERSE_INPUTS = ("x", "v", "f", "f_meas")

__all__ = ["LoopTraining", "LoopTrainingResult", "TRAINING_ACCELS", "TRAINING_RATIOS", "TRAINING_SEEDS",
           "inverse_labels", "reference_labels", "training_excitations"]

#: frequency ratios omega / omega1 of the training harmonics: over the band the damped frame responds in, away
#: from the harmonic case (0.974 f1) and the validation ratios; they are never an acceptance case, whose harmonics
#: are all at the paper's base acceleration (:data:`TRAINING_ACCELS`)
TRAINING_RATIOS = (0.812, 0.862, 0.937, 1.037, 1.163, 1.288, 1.388)
#: their base-acceleration amplitudes as multiples of the paper's (the evaluation uses 1.0)
TRAINING_ACCELS = (0.7, 1.3)
#: seeds of the training random records (one per intensity) and of the earthquake-like records (validation:
#: 101-104; evaluation: 0-4, 1000+ and 2000+, and it refuses these)
TRAINING_SEEDS = (201, 202, 203, 251)
#: the step between the initialisation seeds of a round's inverse candidates
CANDIDATE_SEED_STEP = 1000


def training_excitations(omega1: float, *, dt: float, ratios: Sequence[float] = TRAINING_RATIOS,
                         random_rms: Sequence[float] = (0.15, 0.3, 0.6), pgas: Sequence[float] = (0.5, 1.0),
                         random_duration: float = 30.0, earthquake_duration: float = 20.0,
                         ) -> tuple[list[Any], list[Any]]:
    """The training excitations: harmonics (:data:`TRAINING_RATIOS` x :data:`TRAINING_ACCELS`), Kanai-Tajimi
    random records at ``random_rms`` [m/s^2] (at most three) and earthquake-like records at ``pgas`` [m/s^2],
    with the seeds :data:`TRAINING_SEEDS`. Returns ``(harmonics, sampled)``."""
    if len(random_rms) > len(TRAINING_SEEDS) - 1:
        raise DataError(f"at most {len(TRAINING_SEEDS) - 1} training random intensities (one seed each)")
    a0 = PAPER_OMEGA**2 * PAPER_BASE_DISPLACEMENT
    harm = [h for s in TRAINING_ACCELS for h in sweep(omega1, ratios, accel=s * a0)]
    rand = [kanai_tajimi(random_duration, dt, seed=TRAINING_SEEDS[j], rms=r) for j, r in enumerate(random_rms)]
    eq = earthquake_suite(omega1, pgas, [TRAINING_SEEDS[-1]], duration=earthquake_duration, dt=dt)
    return harm, rand + eq


@nb.njit(cache=True)
def _inverse_labels(dkind, dpar, z, y, x, v, fd, lo, hi):
    out = np.empty(x.size)
    for k in range(x.size):
        if fd[k] * v[k] < 0.0:
            out[k] = lo
        else:
            out[k] = exact_inverse_current(dkind, dpar, z[k], y[k], x[k], v[k], fd[k], lo, hi)
    return out


def inverse_labels(loop: ClosedLoop, response: Any) -> np.ndarray:
    """The exact-inverse command [A] for each recorded desired force at the recorded damper state (module
    docstring), clipped to the plant's command range."""
    R = response
    y = R.y if R.y is not None else np.zeros_like(R.z)
    dpar = np.ascontiguousarray(loop.damper.to_vector(), dtype=np.float64)
    return _inverse_labels(int(loop.plant.kind), dpar, R.z, y, R.damper_x, R.damper_v, R.force_des,
                           float(loop.plant.off), float(loop.plant.on))


def reference_labels(response: Any, omega1: float) -> np.ndarray:
    """The gain-normalised F+NS law [m] at each recorded damper state (:func:`sysid.models.reference.fns_law`)."""
    return fns_law(response.damper_x, response.damper_v, omega1)


@dataclass
class LoopTrainingResult:
    """What :meth:`LoopTraining.fit` found: the kept networks and one row per round."""

    reference: Any
    inverse: Any
    best_round: int
    rounds: list[dict[str, Any]] = field(default_factory=list)
    stop_reason: str = ""


@dataclass
class LoopTraining:
    """Train NN-MRC's two networks on the states the loop visits (module docstring).

    Parameters
    ----------
    loop : ClosedLoop
        The frame with the plant card (the identified damper) at the controller rate.
    validation : InverseValidation
        The validation excitations that score each round (:class:`sysid.design.validation.InverseValidation` on
        the same frame and plant).
    rounds : int
        Aggregation rounds after round 0.
    min_gain : float
        A round improves on the best so far when it lowers the round score by this fraction.
    patience : int
        Aggregation stops after this many rounds in a row without an improvement (one round's states are often
        worse than the next's: DAgger's guarantee is for the best of several rounds, not for each).
    ref_lags, ref_lag_step, ref_hidden : int, int, tuple
        Reference network: lags ``0..ref_lags`` of ``x``, ``v`` spaced ``ref_lag_step`` samples.
    inv_lags, inv_hidden : dict, tuple
        Inverse network: the lags of each input (default ``v`` 0, 1; the desired force ``f`` 0; the measured force
        ``f_meas`` 1; its own command ``i`` 1) and its hidden layers.
    epochs, stride : int
        LM epoch cap and the stride of the inverse network's training rows.
    ref_stride : int
        The stride of the reference network's training rows (its rows are more alike: harmonic grid and loop
        states sampled at the controller rate).
    gain : {"formula", "exact"}
        Which calibrated F+NS gain the training runs use (:func:`sysid.control.calibration.calibrate`).
    inv_transforms : dict
        Input transforms of the inverse network (none by default).
    seed : int
    n_synthetic : int
        Records simulated from the plant card under a random command added to the inverse data (coverage).
    n_transient, n_measure : int
        Cycles of each training harmonic from rest (all recorded).
    ratios, random_rms, pgas : tuple of float
        The training excitations (:func:`training_excitations`).
    select : {"validation+band", "validation"}
        The round score: the larger of the validation score and the training-harmonic score, or the validation
        score alone (module docstring).
    inverse_candidates : int
        Inverse networks trained per round, from the seeds of :meth:`inverse_seeds`; the one of the lowest round
        score with the round's reference network is the round's (module docstring). 1: the run's seed only.
    threads : int, optional
        numba threads of the loop.
    say : callable
        Progress lines.
    """

    loop: ClosedLoop
    validation: Any
    rounds: int = 2
    min_gain: float = 0.005
    patience: int = 2
    ref_lags: int = 5
    ref_lag_step: int = 1
    ref_hidden: tuple[int, ...] = (10, 10)
    inv_lags: dict = field(default_factory=lambda: {"v": [0, 1], "f": [0], "f_meas": [1], "i": [1]})
    inv_transforms: dict = field(default_factory=dict)
    inv_hidden: tuple[int, ...] = (10,)
    epochs: int = 300
    stride: int = 10
    ref_stride: int = 40
    gain: str = "formula"
    seed: int = 0
    n_synthetic: int = 4
    n_transient: int = 15
    n_measure: int = 4
    ratios: tuple[float, ...] = TRAINING_RATIOS
    random_rms: tuple[float, ...] = (0.15, 0.3, 0.6)
    pgas: tuple[float, ...] = (0.5, 1.0)
    select: str = "validation+band"
    inverse_candidates: int = 3
    threads: int | None = None
    say: Callable[[str], None] = field(default=lambda s: None, repr=False)

    def __post_init__(self) -> None:
        if self.rounds < 0:
            raise DataError(f"rounds = {self.rounds}: give 0 or more aggregation rounds")
        if self.gain not in ("formula", "exact"):
            raise DataError(f"gain must be 'formula' or 'exact', got {self.gain!r}")
        if int(self.inverse_candidates) < 1:
            raise DataError(f"inverse_candidates = {self.inverse_candidates}: train at least one inverse network "
                            "per round")
        if self.select not in ("validation", "validation+band"):
            raise DataError(f"select must be 'validation' or 'validation+band', got {self.select!r}")
        cal = calibrate(self.loop.frame)
        self.gains = (float(cal.g_opt_formula if self.gain == "formula" else cal.g_opt_exact),)
        self.harm, self.sampled = training_excitations(self.loop.omega1, dt=self.loop.dt, ratios=self.ratios,
                                                       random_rms=self.random_rms, pgas=self.pgas)

    # ------------------------------------------------------------------ data
    def _scenarios(self, make: Callable[[float], Any]) -> list[Any]:
        scs = []
        for g in self.gains:
            ctl = make(g)
            scs += [harmonic_scenario(ctl, e, n_transient=self.n_transient, n_measure=self.n_measure, record=True)
                    for e in self.harm]
            scs += [random_scenario(ctl, e, t_transient=0.0, record=True) for e in self.sampled]
        return scs

    def _gather(self, make: Callable[[float], Any]) -> tuple[list[dict], list[dict], dict[str, float]]:
        """Run the training excitations with the controller ``make(g)`` and label the states it met."""
        scs = self._scenarios(make)
        res = self.loop.run(scs, threads=self.threads)
        ref, inv = [], []
        e_track = e_law = s_des = s_law = 0.0
        n = 0
        harm_x5 = [r.metrics()["x5"] for r, sc in zip(res, scs, strict=True) if sc.period > 0]
        for r, sc in zip(res, scs, strict=True):
            R = r.response
            law = reference_labels(R, self.loop.omega1)
            ref.append({"x": R.damper_x, "v": R.damper_v, "f": law})
            inv.append({"x": R.damper_x, "v": R.damper_v, "f": R.force_des, "f_meas": R.force,
                        "i": inverse_labels(self.loop, R)})
            g = sc.controller.g
            e_track += float(np.sum((R.force - R.force_des) ** 2))
            e_law += float(np.sum((R.force_des - g * law) ** 2))
            s_des += float(np.sum(R.force_des**2))
            s_law += float(np.sum((g * law) ** 2))
            n += R.force.size
        stats = {"samples": int(n), "force_tracking_error": math.sqrt(e_track / max(s_des, 1e-300)),
                 "law_deviation": math.sqrt(e_law / max(s_law, 1e-300)), "harmonic_x5": np.array(harm_x5)}
        return ref, inv, stats

    def _base(self) -> tuple[list[dict], list[dict]]:
        """Coverage data of round 0: the harmonic grid (energy-law targets) and plant-simulated records."""
        from sysid.networks.inverse import synthetic_records

        f1 = self.loop.omega1 / (2 * math.pi)
        grid = training_motion(f1, cycles=1.0, fs=1.0 / self.loop.dt)
        ref = [{"x": d["x"], "v": d["v"], "f": fns_law(d["x"], d["v"], self.loop.omega1)} for d in grid]
        lo, hi = float(self.loop.plant.off), float(self.loop.plant.on)
        inv = []
        if self.n_synthetic:
            recs = synthetic_records(self.loop.damper, (lo, hi), fs=1.0 / self.loop.dt, stroke=self._stroke,
                                     velocity=self._velocity, n_records=self.n_synthetic, duration=10.0,
                                     seed=self.seed)
            inv = [{"x": r.x, "v": r.v, "f": r.f, "f_meas": r.f, "i": r.i} for r in recs]
        return ref, inv

    # ------------------------------------------------------------------ networks
    def _lm(self) -> LMOptions:
        return LMOptions(epochs=self.epochs, max_fail=None, patience=20, tol=1e-4)

    def _train(self, ref_data: list[dict], inv_data: list[dict]) -> tuple[Any, Any]:
        """Both networks from the run's seed."""
        return self._train_reference(ref_data), self._train_inverse(inv_data, self.seed)

    def _train_reference(self, ref_data: list[dict]) -> Any:
        ref = make_reference_model(lags=self.ref_lags, lag_step=self.ref_lag_step, hidden=self.ref_hidden,
                                   seed=self.seed, lm=self._lm(), sample_stride=self.ref_stride, normalize="minmax")
        ref.fit(ref_data)
        return ref

    def inverse_seeds(self) -> list[int]:
        """The initialisation seeds of the inverse candidates: ``seed``, ``seed + 1000``, ..."""
        return [int(self.seed) + CANDIDATE_SEED_STEP * j for j in range(int(self.inverse_candidates))]

    def _train_inverse(self, inv_data: list[dict], seed: int) -> Any:
        names = [k for k in INVERSE_INPUTS if k in self.inv_lags]
        units = {"x": "m", "v": "m/s", "f": "N", "f_meas": "N", "i": self.loop.plant.command_unit}
        inv = NARXRegressor(inputs=names, output="i",
                            lags=dict(self.inv_lags), transforms=dict(self.inv_transforms), hidden=self.inv_hidden,
                            clip=(float(self.loop.plant.off), float(self.loop.plant.on)),
                            units={k: units[k] for k in [*names, "i"]},
                            seed=seed, lm=self._lm(), sample_stride=self.stride, normalize="minmax")
        inv.fit([{k: d[k] for k in [*inv.inputs, "i"]} for d in inv_data])
        return inv

    def _harmonic_x5(self, make: Callable[[float], Any]) -> np.ndarray:
        """x5 [m] of the controller ``make(g)`` on the training harmonics (nothing recorded)."""
        scs = [harmonic_scenario(make(g), e, n_transient=self.n_transient, n_measure=self.n_measure)
               for g in self.gains for e in self.harm]
        return np.array([r.metrics()["x5"] for r in self.loop.run(scs, threads=self.threads)])

    def _score(self, val: dict, harmonic_x5: np.ndarray) -> tuple[float, float | None, float | None]:
        """The round score of a pair from its validation result and its training-harmonic x5 (module docstring):
        ``(score, band mean, band max)``; a diverged training harmonic gives ``inf`` and no band values."""
        band = harmonic_x5 / self._expert_x5
        band_mean = float(band.mean()) if band.size and np.all(np.isfinite(band)) else None
        band_max = float(band.max()) if band_mean is not None else None
        score = val["score"]
        if self.select == "validation+band" and band.size:
            score = max(score, math.inf if band_mean is None else band_mean)
        return score, band_mean, band_max

    def _inverse(self, ref: Any, inv_data: list[dict]) -> tuple[Any, dict, list[dict]]:
        """The round's inverse network: each candidate trained and scored with the round's reference network;
        the lowest round score wins (ties: the first). Returns it, its validation result and the candidates'
        rows."""
        best: tuple[float, Any, dict, int] | None = None
        rows = []
        for j, s in enumerate(self.inverse_seeds()):
            inv = self._train_inverse(inv_data, s)
            pr, pi = self.policies(ref, inv)
            val = self.validation.evaluate_pair(pr, pi)
            if self.inverse_candidates > 1:
                score, band_mean, _ = self._score(val, self._harmonic_x5(self.nn_mrc(ref, inv)))
            else:  # one candidate: nothing to choose, no extra run
                score, band_mean = val["score"], None
            rows.append({"seed": s, "score": score, "validation_score": val["score"], "band_score": band_mean,
                         "inverse_stop": inv.result_.summary().get("stop_reason")})
            if best is None or score < best[0]:
                best = (score, inv, val, j)
        assert best is not None
        for j, r in enumerate(rows):
            r["chosen"] = j == best[3]
        return best[1], best[2], rows

    def policies(self, ref: Any, inv: Any) -> tuple[Any, Any]:
        """The two networks as loop policies (the inverse reading the desired-force history)."""
        dt = self.loop.dt
        pi = policy_from_narx(inv, name="inverse", dt=dt)
        return policy_from_narx(ref, name="reference", dt=dt), (pi if "f_meas" in inv.inputs else
                                                                 with_force_history(pi, "desired"))

    def nn_mrc(self, ref: Any, inv: Any) -> Callable[[float], NNMRC]:
        pr, pi = self.policies(ref, inv)
        return lambda g: NNMRC(g=g, reference_policy=pr, inverse_policy=pi)

    # ------------------------------------------------------------------ the recipe
    def fit(self) -> LoopTrainingResult:
        """Round 0 on the expert's states, then aggregation rounds while the round score improves."""
        t0 = time.perf_counter()
        ref_data, inv_data, stats = self._gather(lambda g: ExactInverseFNS(g=g))
        self._expert_x5 = stats["harmonic_x5"]
        self.expert_x5_ = [float(x) for x in self._expert_x5]
        self._stroke = max(float(np.abs(d["x"]).max()) for d in ref_data)
        self._velocity = max(float(np.abs(d["v"]).max()) for d in ref_data)
        base_ref, base_inv = self._base()
        ref_data, inv_data = base_ref + ref_data, base_inv + inv_data
        best: tuple[float, int, Any, Any, int, int] | None = None
        stale = 0
        rows: list[dict[str, Any]] = []
        stop = f"the round cap ({self.rounds} aggregation rounds)"
        for k in range(self.rounds + 1):
            ref = self._train_reference(ref_data)
            inv, val, cands = self._inverse(ref, inv_data)
            added = stats["samples"]
            # the states this round's networks visit: the next round's data, and the round's loop measures
            r_new, i_new, stats = self._gather(self.nn_mrc(ref, inv))
            # no training harmonic: no band score; a diverged one: the round cannot be kept (its score is inf)
            score, band_mean, band_max = self._score(val, stats["harmonic_x5"])
            band = stats["harmonic_x5"]
            row = {"round": k, "states_from": "exact inverse F+NS (expert)" if k == 0 else f"NN-MRC of round {k - 1}",
                   "added_samples": added, "total_ref_samples": _n(ref_data),
                   "total_inv_samples": _n(inv_data), "score": score, "validation_score": val["score"],
                   "max_ratio": val["max_ratio"], "band_score": band_mean, "band_max_ratio": band_max,
                   "band_x5": [float(x) for x in stats["harmonic_x5"]],
                   "inverse_candidates": cands, "inverse_seed": int(inv.seed),
                   "validation": val, "reference_training": ref.result_.summary(),
                   "inverse_training": inv.result_.summary(), "law_deviation": stats["law_deviation"],
                   "force_tracking_error": stats["force_tracking_error"], "seconds": time.perf_counter() - t0}
            rows.append(row)
            if best is None or score < best[0] * (1 - self.min_gain):
                best = (score, k, ref, inv, len(ref_data), len(inv_data))
                stale = 0
            else:
                stale += 1
            more = k < self.rounds
            if more and stale >= self.patience:
                stop = (f"{stale} rounds in a row did not lower the round score by {100 * self.min_gain:g}% "
                        f"(rounds {k - stale + 1}-{k})")
                more = False
            band_text = ("no training harmonic" if not band.size else "a training harmonic diverged"
                         if band_mean is None else f"training harmonics {band_mean:.4f}, worst {band_max:.4f}")
            if len(cands) > 1:
                self.say(f"round {k}: inverse candidates " + ", ".join(
                    f"seed {c['seed']} {c['score']:.4f}" + (" (chosen)" if c["chosen"] else "") for c in cands))
            self.say(f"round {k}: score {score:.4f} (validation {val['score']:.4f}, worst {val['max_ratio']:.4f}; "
                     f"{band_text}), law deviation "
                     f"{stats['law_deviation']:.3f}, tracking error {stats['force_tracking_error']:.3f}, "
                     f"{row['total_inv_samples']} samples, {row['seconds']:.0f} s")
            if not more:
                break
            ref_data, inv_data = ref_data + r_new, inv_data + i_new
        assert best is not None
        self.data_ = {"reference": ref_data[:best[4]], "inverse": inv_data[:best[5]]}
        return LoopTrainingResult(reference=best[2], inverse=best[3], best_round=best[1], rounds=rows,
                                  stop_reason=stop)

    def selection_text(self) -> str:
        """How the rounds are scored, in words (the cards print it)."""
        val = ("the validation score (mean over the validation random records of x5(NN-MRC) / x5(exact inverse "
               "F+NS))")
        if self.select == "validation":
            return f"the round of the lowest {val}"
        return (f"the round of the lowest round score: the larger of {val} and the training-harmonic score (mean "
                "over the training harmonics of the cycle-peak RMS of x5 of the round's NN-MRC / that of the exact "
                "inverse F+NS, from the runs that gather the next round's states)")

    def force_history(self, inv: Any) -> str:
        """What the inverse network's force lags read in the loop: ``"measured"`` when it reads ``f_meas``."""
        return "measured" if "f_meas" in inv.inputs else "desired"

    def excitation_labels(self) -> list[str]:
        """The training excitations in words (the cards list them)."""
        out = [f"harmonic {e.omega / self.loop.omega1:.3f} f1 at {e.amplitude:.3g} m/s^2" for e in self.harm]
        return out + [f"{e.name} ({e.duration:g} s, RMS {float(np.sqrt(np.mean(np.square(e.ag)))):.3g} m/s^2)"
                      for e in self.sampled]

    def config(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("loop", "validation", "say",
                                                                                   "threads")}
        d["gains_n_per_m"] = list(self.gains)
        return d


def _n(data: list[dict]) -> int:
    return int(sum(next(iter(d.values())).size for d in data))

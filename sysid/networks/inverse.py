"""Inverse MR damper model (paper eq. 6): current from |velocity| and |force| histories.

    I(k) = NN(|xdot(k)|, ..., |xdot(k-3)|, |f(k)|, ..., |f(k-3)|),   clipped to [0, i_max]

Trained on damper test records (velocity and force measured, current commanded), validated on independent
records by (a) current RMSE / NRMSE and (b) force tracking: the predicted current drives a damper model on
the validation motion and the force it yields is compared with the measured force.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import atomic_dir
from sysid.data import DamperRecord
from sysid.metrics import regression_metrics
from sysid.train.narx import NARXRegressor

__all__ = ["INPUTS", "evaluate_inverse", "fit_inverse", "inverse_figures", "inverse_records",
           "inverse_training_records", "inverse_verdict", "make_inverse_model", "sample_rate", "synthetic_records",
           "train_inverse"]

INPUTS = ("v", "f")


def inverse_records(records: Sequence[DamperRecord]) -> list[dict[str, np.ndarray]]:
    """Signals of damper records as NARX records: ``v`` [m/s], ``f`` [N], ``i`` [A]."""
    return [{"v": r.v, "f": r.f, "i": r.i} for r in records]


def make_inverse_model(*, lags: int = 3, hidden: Sequence[int] = (10,), i_max: float = 2.0, lag_step: int = 1,
                       seed: int = 0, command_unit: str = "A", **lm: Any) -> NARXRegressor:
    """The paper's inverse model: lags ``0..lags`` of ``|v|`` and ``|f|`` -> current, clipped to [0, i_max]."""
    return NARXRegressor(
        inputs=list(INPUTS), output="i", lags={"v": list(range(lags + 1)), "f": list(range(lags + 1))},
        transforms={"v": "abs", "f": "abs"}, lag_step=lag_step, hidden=tuple(hidden), clip=(0.0, i_max),
        units={"v": "m/s", "f": "N", "i": command_unit}, seed=seed, **lm,
    )


#: a network is fit for control when, in the closed loop, it costs at most this much against the exact model
#: inverse on the top-floor response (the acceptance criterion of docs/method.md section 7 applied to validation)
FIT_FOR_CONTROL_RATIO = 1.10
#: offline warning levels: current RMSE as a share of the command range, share of saturated predictions
CURRENT_RANGE_WARNING = 0.10
SATURATION_WARNING = 0.20


def _ratio(a: float, b: float) -> float | None:
    """``a / b``, or None where ``b`` is zero or not finite (e.g. records simulated from the model itself)."""
    return float(a / b) if np.isfinite(b) and b > 0 and np.isfinite(a) else None


def evaluate_inverse(model: NARXRegressor, records: Sequence[DamperRecord], damper: Any | None = None,
                     command_range: tuple[float, float] | None = None,
                     context: Mapping[str, DamperRecord] | None = None,
                     ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Current and force-tracking metrics of an inverse model on records.

    Parameters
    ----------
    model : NARXRegressor
        Fitted inverse model.
    records : sequence of DamperRecord
    damper : object with ``force(dt, x, v, i)``, optional
        Damper model that the predicted current drives (e.g. ``ClassicBoucWen.table1()`` or a fitted
        model); force tracking is skipped when None.
    command_range : (lo, hi), optional
        The command range [A or V] that normalises the current error (default: the model's output clip).
    context : mapping, optional
        Record name -> the stretch of the same test just before it (a block cut from a longer record): the damper
        is simulated through it with the measured command first, so that its hysteretic state has its value at
        the block's start instead of restarting at rest (a restart shows as a spurious model error).

    Returns
    -------
    aggregate, rows
        Aggregate metrics over all records and one row per record. Besides RMSE / NRMSE (NRMSE is NaN on a
        constant-current record) they hold ``current_rmse_range`` (RMSE over the command range: it never
        degenerates), ``saturated_share`` (share of predictions at the clip limits where the measured
        command is inside them) and, with a damper, ``force_nrmse`` (force with the predicted command against
        the measured force), ``model_force_nrmse`` (the same damper driven by the measured command: the
        model's own error, the floor of what tracking through it can show) and ``tracking_excess``
        (their ratio: 1 means the network costs nothing beyond the model's error).
    """
    lo, hi = command_range if command_range is not None else (model.clip or (0.0, 1.0))
    span = float(hi - lo) if hi > lo else 1.0
    preds = model.predict(inverse_records(records), mode="one-step")
    preds = preds if isinstance(preds, list) else [preds]
    rows, ys, yh, fs, fh, fm = [], [], [], [], [], []
    n_sat = n_all = 0
    for r, p in zip(records, preds, strict=True):
        m = regression_metrics(r.i, p)
        ok = np.isfinite(p)
        inside = ok & (r.i > lo + 1e-3 * span) & (r.i < hi - 1e-3 * span)
        at_clip = inside & ((p <= lo + 1e-6 * span) | (p >= hi - 1e-6 * span))
        row: dict[str, Any] = {"record": r.name, "current_rmse": m["rmse"], "current_nrmse": m["nrmse"],
                               "current_rmse_range": m["rmse"] / span,
                               "saturated_share": float(at_clip.sum() / max(inside.sum(), 1))}
        n_sat += int(at_clip.sum())
        n_all += int(inside.sum())
        ys.append(r.i)
        yh.append(p)
        if damper is not None:
            i_cmd = np.where(ok, p, 0.0)
            pre = (context or {}).get(r.name)
            if pre is not None and abs(pre.dt - r.dt) <= 1e-9 * r.dt:
                x, v, k = np.r_[pre.x, r.x], np.r_[pre.v, r.v], pre.n
                f_track = damper.force(r.dt, x, v, np.r_[pre.i, i_cmd])[k:]
                f_model = damper.force(r.dt, x, v, np.r_[pre.i, r.i])[k:]
            else:
                f_track = damper.force(r.dt, r.x, r.v, i_cmd)
                f_model = damper.force(r.dt, r.x, r.v, r.i)
            ft, fmod = regression_metrics(r.f, f_track), regression_metrics(r.f, f_model)
            row.update(force_rmse=ft["rmse"], force_nrmse=ft["nrmse"], force_fit_percent=ft["fit_percent"],
                       model_force_nrmse=fmod["nrmse"], tracking_excess=_ratio(ft["nrmse"], fmod["nrmse"]))
            fs.append(r.f)
            fh.append(f_track)
            fm.append(f_model)
        rows.append(row)
    agg_i = regression_metrics(ys, yh)
    from sysid.data.command import command_label

    agg: dict[str, Any] = {"rmse": agg_i["rmse"], "nrmse": agg_i["nrmse"], "fit_percent": agg_i["fit_percent"],
                           "current_rmse_range": agg_i["rmse"] / span, "command_range": [float(lo), float(hi)],
                           "saturated_share": float(n_sat / max(n_all, 1)),
                           "mode": "one-step (inputs measured; no output feedback)",
                           "unit": command_label(records)[1]}
    if damper is not None:
        ft, fmod = regression_metrics(fs, fh), regression_metrics(fs, fm)
        agg.update(force_rmse=ft["rmse"], force_nrmse=ft["nrmse"], force_fit_percent=ft["fit_percent"],
                   model_force_nrmse=fmod["nrmse"], tracking_excess=_ratio(ft["nrmse"], fmod["nrmse"]))
    return agg, rows


def inverse_verdict(metrics: Mapping[str, Any], closed: Mapping[str, Any]) -> dict[str, Any]:
    """Whether the inverse network is fit for control, with the reasons (the card's verdict).

    The deciding test is the closed loop (``closed["validation"]``, :class:`~sysid.design.validation.
    InverseValidation`): fit when the top-floor response with the network tracking the F+NS law is at most
    :data:`FIT_FOR_CONTROL_RATIO` times the one with the exact model inverse. Offline figures on independent
    records (current error over the command range, saturated predictions) add warnings; without a closed-loop
    check the verdict is ``"not assessed"``.
    """
    split = "test" if "test" in metrics else ("validation" if "validation" in metrics else "early_stop")
    m = metrics.get(split, {})
    reasons, warnings = [], []
    if m.get("current_rmse_range", 0.0) > CURRENT_RANGE_WARNING:
        warnings.append(f"on the {split} records the current error is {100 * m['current_rmse_range']:.0f}% of the "
                        f"command range (RMSE {m['rmse']:.3g} {m.get('unit', 'A')}): the network does not reproduce "
                        "the commanded "
                        "current there")
    if m.get("saturated_share", 0.0) > SATURATION_WARNING:
        warnings.append(f"{100 * m['saturated_share']:.0f}% of its {split} predictions sit at the clip limits where "
                        "the measured command does not")
    if m.get("tracking_excess") is not None and m["tracking_excess"] < 0.9:
        warnings.append(f"through the damper model the network's force fits the measurement better than the model "
                        f"driven by the measured current (tracking excess {m['tracking_excess']:.2f} < 1): it "
                        "compensates the model's own error with a current that is not the one applied, so offline "
                        "force tracking through this model cannot judge the network")
    v = closed.get("validation")
    if v is None:
        status = "not assessed"
        reasons.append("no closed-loop check was run (--closed-loop-check); offline metrics alone do not say "
                       "whether the network can drive the damper in a loop")
    else:
        worst = float(v["max_ratio"])
        status = "fit for control" if worst <= FIT_FOR_CONTROL_RATIO else "not fit for control"
        reasons.append(f"in the closed loop the top-floor response is {worst:.3f} x the exact model inverse's at "
                       f"worst (mean {float(v['score']):.3f}; limit {FIT_FOR_CONTROL_RATIO:.2f})")
    return {"status": status, "split": split, "reasons": reasons, "warnings": warnings}


def sample_rate(records: Sequence[DamperRecord]) -> float | None:
    """The records' common sample rate [Hz] (the rate the network's lags are counted at); None when they differ."""
    rates = {float(f"{1.0 / r.dt:.9g}") for r in records}  # 9 digits: the rate as written, without dt's rounding
    return rates.pop() if len(rates) == 1 else None


def synthetic_records(damper: Any, command_range: tuple[float, float], *, fs: float, stroke: float,
                      velocity: float, n_records: int = 8, duration: float = 20.0, seed: int = 0,
                      name: str = "synthetic", command: str = "current") -> list[DamperRecord]:
    """Damper records simulated from an identified model: broadband motion under a random command.

    The inverse network must see every combination of motion and command it will meet in a loop; test-machine
    campaigns are mostly constant-command sinusoids. These records drive the identified model with
    band-limited random motion (a sum of 12 sines at random frequencies and phases, scaled to peak
    displacement ``stroke`` and peak velocity at most ``velocity``, the operating range of the data) and a
    piecewise-constant random command, uniform over ``command_range`` and held for 30-300 ms, and record the
    model's force. No noise is added: they teach the network the model, whose own error the card reports.

    Parameters
    ----------
    damper : object with ``force(dt, x, v, i)``
        The identified model (e.g. a loaded Bouc-Wen card).
    command_range : (lo, hi)
        Command range [A or V].
    fs : float
        Sample rate [Hz] (the rate of the network, the test records' rate).
    stroke, velocity : float
        Peak displacement [m] and the largest peak velocity [m/s] of the motion.
    n_records, duration, seed
        Number and length [s] of the records; seed of the draws.
    name : str
        Prefix of the record names.
    command : {"current", "voltage"}
        The command's kind (the records' ``meta['command']``).

    Returns
    -------
    list of DamperRecord
    """
    if stroke <= 0 or velocity <= 0 or fs <= 0:
        raise DataError(f"synthetic inverse records need a positive stroke, velocity and rate (got {stroke:g} m, "
                        f"{velocity:g} m/s, {fs:g} Hz)")
    lo, hi = (float(c) for c in command_range)
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    omega_max = velocity / stroke  # a sine of this angular frequency at full stroke reaches the velocity limit
    out = []
    for k in range(n_records):
        om = rng.uniform(0.1, 1.0, 12) * omega_max
        ph = rng.uniform(0, 2 * np.pi, 12)
        amp = rng.uniform(0.2, 1.0, 12)
        x = (amp[:, None] * np.sin(om[:, None] * t + ph[:, None])).sum(0)
        v = (amp[:, None] * om[:, None] * np.cos(om[:, None] * t + ph[:, None])).sum(0)
        scale = min(stroke / np.abs(x).max(), velocity / np.abs(v).max())
        x, v = x * scale, v * scale
        i = np.empty(n)
        j = 0
        while j < n:
            h = max(1, int(rng.uniform(0.03, 0.3) * fs))
            i[j:j + h] = rng.uniform(lo, hi)
            j += h
        f = damper.force(1.0 / fs, x, v, i)
        out.append(DamperRecord(t, x, v, f, i, name=f"{name}_{k}", meta={
            "source": "simulated from the identified model (synthetic_records)", "command": command}))
    return out


def inverse_training_records(records: Sequence[DamperRecord], damper: Any, command_range: tuple[float, float], *,
                             n_synthetic: int, seed: int = 0) -> list[DamperRecord]:
    """The inverse network's training set for a user's damper: records simulated from the identified model
    (:func:`synthetic_records`, over the data's stroke, velocity and command range, at the records' highest
    sample rate) plus the measured records at that rate whose command changes (constant-command records teach
    no command dynamics and are left to validation)."""
    if n_synthetic < 1:
        return list(records)
    # one rate for the network (its lags count samples): the highest rate of the records; measured records at
    # another rate are left out of training (the synthetic ones cover their motion)
    fs = max(float(f"{1.0 / r.dt:.9g}") for r in records)
    stroke = max(float(np.abs(r.x - np.median(r.x)).max()) for r in records)
    vel = max(float(np.abs(r.v).max()) for r in records)
    varying = [r for r in records if np.ptp(r.i) > 1e-3 * max(command_range[1] - command_range[0], 1e-12)
               and float(f"{1.0 / r.dt:.9g}") == fs]
    from sysid.data.command import command_kind

    return synthetic_records(damper, command_range, fs=fs, stroke=stroke, velocity=vel, n_records=n_synthetic,
                             duration=20.0, seed=seed, command=command_kind(records)) + varying


def inverse_figures(out: Path, model, recs, damper) -> list[str]:
    """Current (and force with the predicted current) on the first record; returns the file names."""
    import matplotlib.pyplot as plt

    from sysid.report import save_figure

    if not recs:
        return []
    r = recs[0]
    p = model.predict(inverse_records([r]), mode="one-step")[0]
    fig, axes = plt.subplots(2 if damper is not None else 1, 1, figsize=(9, 5.5 if damper is not None else 3),
                             squeeze=False)
    n = min(r.n, int(5 / r.dt))
    t = r.t[:n]
    axes[0, 0].plot(t, r.i[:n], label="commanded (measured)", lw=1)
    axes[0, 0].plot(t, p[:n], label="inverse model", lw=1)
    axes[0, 0].set_ylabel("current [A]")
    axes[0, 0].legend(loc="upper right")
    axes[0, 0].set_title(f"{r.name}: current")
    if damper is not None:
        f_tr = damper.force(r.dt, r.x, r.v, np.where(np.isfinite(p), p, 0.0))
        axes[1, 0].plot(t, r.f[:n], label="measured force", lw=1)
        axes[1, 0].plot(t, f_tr[:n], label="force with predicted current", lw=1)
        axes[1, 0].set_ylabel("force [N]")
        axes[1, 0].set_xlabel("time [s]")
        axes[1, 0].legend(loc="upper right")
    return [save_figure(fig, out / "inverse_validation.png")]


def fit_inverse(train: Sequence[DamperRecord], val: Sequence[DamperRecord] = (), *, lags: int = 3,
                lag_step: int = 1, hidden: Sequence[int] = (10,), i_max: float | None = None, seed: int = 0,
                early_stop_fraction: float = 0.15, **lm: Any):
    """Train the inverse model on damper records (early stopping on the last block of each record).

    Parameters
    ----------
    train : sequence of DamperRecord
        Training records at several command levels; the last ``early_stop_fraction`` of each record is held
        out for early stopping.
    val : sequence of DamperRecord
        Independent validation records (not used for training; accepted for a uniform signature).
    lags, lag_step, hidden, seed
        Regressors ``0..lags`` of ``|v|`` and ``|f|`` spaced by ``lag_step`` samples; hidden-layer widths.
    i_max : float, optional
        Output clip [A]; default the largest training command.
    **lm
        Keywords of :class:`~sysid.train.NARXRegressor` (``lm=LMOptions(epochs=...)``, ``sample_stride``...).

    Returns
    -------
    model, fit_part, stop_part
        The fitted network and the two parts of the training records.
    """
    from sysid.data import split_records

    if not train:
        raise DataError("no training records for the inverse model; pass --data or --dataset")
    if len({round(float(c), 6) for r in train for c in np.unique(r.i)}) < 2:
        raise DataError("the training records hold a single current level; an inverse model needs records at "
                        "several currents (add tests at other currents)")
    i_max = float(max(r.i.max() for r in train)) if i_max is None else float(i_max)
    fit_part, stop_part = split_records(train, (1 - early_stop_fraction, early_stop_fraction), by="block")
    from sysid.data.command import command_label

    model = make_inverse_model(lags=lags, lag_step=lag_step, hidden=hidden, i_max=i_max, seed=seed,
                               command_unit=command_label(train)[1], **lm)
    model.fit(inverse_records(fit_part), validation=inverse_records(stop_part))
    return model, fit_part, stop_part


def train_inverse(out: str | Path, train: Sequence[DamperRecord], val: Sequence[DamperRecord] = (),
                  test: Sequence[DamperRecord] = (), *, source: str = "files", damper: Any | None = None,
                  damper_desc: str | None = None,
                  synthetic: int = 0, lags: int = 3, lag_step: int = 1, hidden: Sequence[int] = (10,),
                  i_max: float | None = None, seed: int = 0, stride: int = 4, force_history: str = "desired",
                  closed_loop: Callable[..., tuple[Any, float]] | None = None, lm: Mapping[str, Any] | None = None,
                  search: Any | None = None) -> dict[str, Any]:
    """Train the inverse damper model, score it, and write its model folder and card atomically to ``out``.

    Parameters
    ----------
    out : path
        Output folder (model, ``card.json``, ``model_card.md``, figures); replaced atomically.
    train, val, test : sequences of DamperRecord
        Training records, independent validation records and (from a search) test records it never saw.
    source : str
        Name of the data source for the card (a bundled campaign or ``"files"``).
    damper : object with ``force(dt, x, v, i)``, optional
        Damper model the predicted current drives for the force-tracking metrics; ``damper_desc`` describes
        it in the card.
    synthetic : int
        Train on this many records simulated from ``damper`` (broadband motion, random command: see
        :func:`inverse_training_records`) plus the measured records whose command changes; 0: on ``train``.
    lags, lag_step, hidden, i_max, seed
        The network (see :func:`fit_inverse`).
    stride : int
        Train on every ``stride``-th regressor row.
    force_history : {"desired", "measured", "auto"}
        What the past force lags read in the closed loop (recorded in the card); ``"auto"`` (with
        ``closed_loop``) takes the one with the better closed-loop validation score.
    closed_loop : callable, optional
        Also score the network in the closed loop: called as ``closed_loop(records, command_range=(lo, hi))``
        with the training records and the network's command range [A], it returns the validation (an object
        whose ``evaluate(policy, i_max=...)`` gives the score record) and the controller rate [Hz];
        :func:`sysid.design.validation.inverse_check` builds it for a frame and a plant.
    lm : mapping, optional
        Keywords of :class:`~sysid.train.NARXRegressor`: ``lm`` (an :class:`~sysid.train.LMOptions`),
        ``activation``, ``normalize``, ``device``, ``callback``.
    search : SearchInfo, optional
        The search that chose these settings (its summary and card section).

    Returns
    -------
    dict
        The card written to ``out/card.json``.
    """
    from sysid.networks.cards import (
        closed_loop_md,
        network_card,
        network_sections,
        operating_range,
        search_section,
        tracking_md,
        verdict_md,
    )
    from sysid.report import provenance, write_card

    crange = (float(min(r.i.min() for r in train)), float(max(r.i.max() for r in train)))
    fit_records = list(train)
    if synthetic:
        if damper is None:
            raise DataError("--synthetic needs the identified damper model to simulate: give --damper DIR")
        fit_records = inverse_training_records(train, damper, crange, n_synthetic=synthetic, seed=seed)
    model, fit_part, stop_part = fit_inverse(fit_records, val, lags=lags, lag_step=lag_step, hidden=hidden,
                                             i_max=i_max, seed=seed, sample_stride=stride, **dict(lm or {}))
    metrics, rows = {}, {}
    crange = (crange[0], float(model.clip[1]))
    # the early-stopping blocks are the ends of the training records: the damper runs through the record first
    before = {f"{r.name[:-2]}#1": r for r in fit_part if r.name.endswith("#0")}
    for name, recs in (("train", fit_part), ("early_stop", stop_part), ("validation", val), ("test", test)):
        if recs:
            metrics[name], rows[name] = evaluate_inverse(model, recs, damper, command_range=crange,
                                                         context=before if name == "early_stop" else None)
    if force_history == "auto" and closed_loop is None:
        raise DataError("--force-history auto chooses by the closed-loop check: add --closed-loop-check (or give "
                        "desired or measured)")
    closed: dict[str, Any] = {"force_history": force_history}
    if closed_loop is not None:
        from sysid.control import policy_from_narx, with_force_history

        loop, fs = closed_loop(fit_records, command_range=crange)
        histories = ("desired", "measured") if force_history == "auto" else (force_history,)
        scored = {h: loop.evaluate(with_force_history(policy_from_narx(model, name="inverse", dt=1.0 / fs), h),
                                   i_max=float(model.clip[1])) for h in histories}
        force_history = min(scored, key=lambda h: scored[h]["score"])
        closed = {"force_history": force_history, "validation": scored[force_history]}
        if len(scored) > 1:
            closed["force_history_choice"] = {h: v["score"] for h, v in scored.items()}
    verdict = inverse_verdict(metrics, closed)
    extra = {"dataset": source, "force_tracking_damper": damper_desc, "per_record": rows,
             "operating_range": operating_range(train), "closed_loop": closed, "verdict": verdict,
             "fs_hz": sample_rate(fit_records),
             "training_data": {"synthetic_records": int(synthetic), "measured_records": len(fit_records) - synthetic,
                               "rule": ("records simulated from the identified model (broadband motion over the "
                                        "data's stroke and velocity, random command over its range) plus the "
                                        "measured records whose command changes") if synthetic else
                               "the measured training records"}}
    if search is not None:
        extra["search"] = search.summary
    card = network_card(model, "inverse", metrics, extra=extra,
                        provenance=provenance(seed, list(train) + list(val) + list(test)))
    with atomic_dir(out) as tmp:
        model.save(tmp)
        figs = inverse_figures(tmp, model, test or val or stop_part, damper)
        sections = network_sections(
            model, card, figs,
            intended="Inverse MR damper model (paper eq. 6): the commanded current that makes the damper "
                     "produce a desired force at the measured velocity. Used inside the NN-MRC and "
                     "viscous-tracking controllers; output clipped to [0, i_max]; in closed loop the current "
                     "is set to zero when the desired force is not dissipative (opposes the velocity).",
            extra_sections=[("Verdict", verdict_md(verdict)), ("Force tracking", tracking_md(metrics, damper_desc)),
                            ("Closed loop", closed_loop_md(closed))] + search_section(search, tmp),
        )
        write_card(tmp, card, "Inverse MR damper model (NARX, LM-trained)", sections)
    return card

"""Reference controller network (paper section 3.2): the ideal F+NS damper force from motion histories.

The network maps ``x`` and ``xdot`` at ``k, k-d, ..., k-5d`` (``d = lag_step`` samples) to the
gain-normalised force ``f_ref / g = (Ahat sgn(xdot) - x) / 2`` [m]; in closed loop the output is multiplied
by the calibrated gain ``g`` [N/m]. It is trained on harmonic motion over a grid of amplitudes and
frequencies around the structure's first mode and verified on independent motion: off-grid amplitudes and
frequencies, and amplitude-modulated motion.

Design note: at 1 kHz six consecutive samples span 5 ms, under 1% of a period at 1.14 Hz, so with
``d = 1`` the network can infer the amplitude only through the frequency it was trained at. A larger
``lag_step`` lets the lags see the curvature of the motion (and so its frequency); it is a hyperparameter
of the search.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._io import atomic_dir
from sysid.metrics import regression_metrics
from sysid.models.reference import fns_law, harmonic_motion, modulated_motion
from sysid.train.narx import NARXRegressor

__all__ = ["evaluate_reference", "fit_reference", "make_reference_model", "random_harmonic",
           "reference_frequency_response", "train_reference", "training_motion", "verification_motion"]


def training_motion(f1: float, *, amplitudes: Sequence[float] = (1e-3, 2.5e-3, 4e-3, 6e-3, 8e-3, 10e-3),
                    ratios: Sequence[float] = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4), fs: float = 1000.0,
                    cycles: float = 2.0) -> list[dict[str, Any]]:
    """Harmonic motion over an amplitude x frequency grid (frequencies ``ratios * f1`` [Hz])."""
    out = []
    for a in amplitudes:
        for r in ratios:
            d = harmonic_motion(a, r * f1, fs=fs, cycles=cycles, phase=0.0)
            d["name"] = f"A{a * 1e3:g}mm_f{r:g}f1"
            out.append(_law_target(d, f1))
    return out


def _law_target(d: dict[str, Any], f1: float) -> dict[str, Any]:
    """The record with its target replaced by the law the loop realises: the energy amplitude at the first mode
    (:func:`sysid.models.reference.fns_law`), not the record's true amplitude, which the loop cannot know."""
    d["f"] = fns_law(d["x"], d["v"], 2 * np.pi * f1)
    return d


def random_harmonic(f1: float, n: int, *, amplitude_range=(1e-3, 10e-3), ratio_range=(0.8, 1.4), cycles=1.0,
                    fs: float = 1000.0, seed: int = 0, prefix: str = "rand") -> list[dict[str, Any]]:
    """Harmonic records at ``n`` random (amplitude, frequency) points inside the given ranges (seeded)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = rng.uniform(*amplitude_range)
        r = rng.uniform(*ratio_range)
        d = harmonic_motion(a, r * f1, fs=fs, cycles=cycles, phase=rng.uniform(0, 2 * np.pi))
        d["name"] = f"{prefix}_A{a * 1e3:.2f}mm_f{r:.3f}f1"
        out.append(_law_target(d, f1))
    return out


def verification_motion(f1: float, *, fs: float = 1000.0, seed: int = 1) -> dict[str, list[dict[str, Any]]]:
    """Independent motion: off-grid amplitudes/frequencies (harmonic) and amplitude-modulated records."""
    rng = np.random.default_rng(seed)
    harm = []
    for a, r in [(1.7e-3, 0.85), (3.3e-3, 1.05), (5.1e-3, 1.15), (7.3e-3, 1.25), (9.1e-3, 0.95), (4.6e-3, 1.35)]:
        d = harmonic_motion(a, r * f1, fs=fs, cycles=3.0, phase=rng.uniform(0, 2 * np.pi))
        d["name"] = f"offgrid_A{a * 1e3:g}mm_f{r:g}f1"
        harm.append(_law_target(d, f1))
    mod = []
    for j, (a, r) in enumerate([(5e-3, 1.0), (6e-3, 1.2)]):
        d = modulated_motion(a, r * f1, mod_frequency=0.1 * f1, depth=0.5, fs=fs, duration=10.0, seed=seed + j)
        d["name"] = f"modulated_A{a * 1e3:g}mm_f{r:g}f1"
        mod.append(_law_target(d, f1))
    return {"off-grid harmonic": harm, "amplitude-modulated": mod}


def make_reference_model(*, lags: int = 5, lag_step: int = 1, hidden: Sequence[int] = (10, 10), seed: int = 0,
                         **lm: Any) -> NARXRegressor:
    """The reference network: ``x``, ``v`` at lags ``0..lags`` (spacing ``lag_step``) -> ``f_ref / g`` [m]."""
    return NARXRegressor(
        inputs=["x", "v"], output="f", lags={"x": list(range(lags + 1)), "v": list(range(lags + 1))},
        lag_step=lag_step, hidden=tuple(hidden), units={"x": "m", "v": "m/s", "f": "m (force / gain)"},
        seed=seed, **lm,
    )


def evaluate_reference(model: NARXRegressor, records: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], list]:
    """NRMSE of the normalised F+NS force over records (aggregate and per record)."""
    preds = model.predict([{k: r[k] for k in ("x", "v", "f")} for r in records], mode="one-step")
    preds = preds if isinstance(preds, list) else [preds]
    rows = []
    for r, p in zip(records, preds, strict=True):
        m = regression_metrics(r["f"], p)
        rows.append({"record": r.get("name", "?"), **m})
    agg = regression_metrics([r["f"] for r in records], preds)
    agg["mode"] = "one-step (no output feedback: inputs are the motion)"
    agg["unit"] = "m (force / gain)"
    return agg, rows


def fit_reference(f1: float, *, amplitudes=(1e-3, 2.5e-3, 4e-3, 6e-3, 8e-3, 10e-3),
                  ratios=(0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4), cycles: float = 1.0, lags: int = 5,
                  lag_step: int = 10, hidden=(10, 10), seed: int = 0, fs: float = 1000.0, **lm: Any):
    """Train the reference network on the harmonic grid; early stopping on random points inside the grid.

    Parameters
    ----------
    f1 : float
        First natural frequency of the structure [Hz]; the grid's frequencies are ``ratios * f1``.
    amplitudes : sequence of float
        Training amplitudes [m].
    ratios : sequence of float
        Training frequencies as multiples of ``f1``.
    cycles : float
        Cycles per training record.
    fs : float
        Sample rate [Hz] of the motion: the rate the network runs at in the loop (lags count its samples).
    lags, lag_step, hidden, seed
        Regressors ``0..lags`` of ``x`` and ``v`` spaced by ``lag_step`` samples; hidden-layer widths.
    **lm
        Keywords of :class:`~sysid.train.NARXRegressor` (``lm=LMOptions(epochs=...)``, ``sample_stride``...).

    Returns
    -------
    model, train, stop
        The fitted network, its training records and its early-stopping records.
    """

    train = training_motion(f1, amplitudes=amplitudes, ratios=ratios, cycles=cycles, fs=fs)
    # early-stopping set: random points inside the grid (neither the search nor the verification set)
    stop = random_harmonic(f1, 6, amplitude_range=(min(amplitudes), max(amplitudes)),
                           ratio_range=(min(ratios), max(ratios)), seed=seed + 7, prefix="stop", fs=fs)
    model = make_reference_model(lags=lags, lag_step=lag_step, hidden=hidden, seed=seed, **lm)
    model.fit([{k: r[k] for k in "xvf"} for r in train], validation=[{k: r[k] for k in "xvf"} for r in stop])
    return model, train, stop


def reference_frequency_response(model, f1: float, amplitude: float = 5e-3,
                                 ratios=(0.8, 0.9, 1.0, 1.1, 1.15, 1.2, 1.25, 1.3, 1.4),
                                 fs: float = 1000.0) -> list[dict[str, float]]:
    """Equivalent gain and phase of the network's force vs the ideal F+NS law at several frequencies.

    The law is the one the loop realises (:func:`sysid.models.reference.fns_law`, energy amplitude at ``f1``):
    at ``f1`` its first-harmonic ratio F1/X1 is ``H = -1/2 + 2i/pi`` (normalised by g); away from ``f1`` the
    amplitude estimate ripples and ``|H_law|`` differs. The rows give |H| and phase of the network and of the
    law, and the network's NRMSE against the law.
    """
    rows = []
    for r in ratios:
        d = _law_target(harmonic_motion(amplitude, r * f1, cycles=3.0, fs=fs), f1)
        p = model.predict({k: d[k] for k in "xvf"}, mode="one-step")
        n_per = int(round(fs / (r * f1)))
        sl = slice(d["x"].size - 2 * n_per, d["x"].size)
        w = 2 * np.pi * r * f1
        t = d["t"][sl]
        basis = np.exp(-1j * w * t)
        X1 = np.sum(d["x"][sl] * basis)
        H = np.sum(p[sl] * basis) / X1
        H_law = np.sum(d["f"][sl] * basis) / X1
        rows.append({"ratio": r, "frequency_hz": r * f1, "abs_H": float(abs(H)),
                     "phase_deg": float(np.degrees(np.angle(H))), "abs_H_law": float(abs(H_law)),
                     "phase_law_deg": float(np.degrees(np.angle(H_law))),
                     "nrmse": regression_metrics(d["f"], p)["nrmse"]})
    return rows


#: what the card's frequency table shows
FREQUENCY_TEXT = ("Equivalent first-harmonic transfer function at 5 mm amplitude of the network and of the law it "
                  "learns (F+NS with the energy amplitude at f1: |H| = 0.8095, phase 128.15 deg at f1; the amplitude "
                  "estimate ripples away from f1). The damped structure responds at about 1.1-1.25 f1.")


def frequency_table(rows: Sequence[dict[str, float]]) -> str:
    """The markdown table of :func:`reference_frequency_response`."""
    from sysid.report import md_table

    return md_table(["f / f1", "f [Hz]", "|H_nn|", "phase [deg]", "|H_law|", "phase law [deg]", "NRMSE vs law"],
                    [(r["ratio"], r["frequency_hz"], r["abs_H"], r["phase_deg"], r["abs_H_law"], r["phase_law_deg"],
                      r["nrmse"]) for r in rows])


def train_reference(out: str | Path, *, f1: float | None = None, amplitudes: Sequence[float] = (
                    1e-3, 2.5e-3, 4e-3, 6e-3, 8e-3, 10e-3), ratios: Sequence[float] = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3,
                                                                                        1.4),
                    cycles: float = 1.0, lags: int = 5, lag_step: int = 1, hidden: Sequence[int] = (10, 10),
                    seed: int = 0, stride: int = 2, closed_loop: Any | None = None,
                    lm: Mapping[str, Any] | None = None, search: Any | None = None,
                    search_validation: Sequence[dict[str, Any]] | None = None, fs: float = 1000.0,
                    frame: Any | None = None) -> dict[str, Any]:
    """Train the reference controller network, verify it, and write its model folder and card to ``out``.

    Parameters
    ----------
    out : path
        Output folder; replaced atomically.
    f1 : float, optional
        First natural frequency [Hz]; default the first mode of ``frame`` (the reference frame of
        docs/method.md section 5 when none is given).
    amplitudes : sequence of float
        Training amplitudes [m].
    ratios : sequence of float
        Training frequencies as multiples of ``f1``.
    cycles, lags, lag_step, hidden, seed
        See :func:`fit_reference`.
    stride : int
        Train on every ``stride``-th regressor row.
    closed_loop : object, optional
        Also check the network in the closed loop: an object whose ``evaluate(policy)`` gives the validation
        record, at the network's rate ``fs`` (:class:`sysid.design.validation.ReferenceValidation` on the
        check's frame and damper).
    lm : mapping, optional
        Keywords of :class:`~sysid.train.NARXRegressor`: ``lm`` (an :class:`~sysid.train.LMOptions`), ``activation``,
        ``callback``...
    search : SearchInfo, optional
        The search that chose these settings; ``search_validation`` its validation records (scored in the card).
    fs : float
        Sample rate [Hz] of the training motion: the rate the network runs at in the loop.
    frame : ShearFrame, optional
        The frame whose first mode gives the default ``f1`` (:class:`~sysid.control.ShearFrame`).

    Returns
    -------
    dict
        The card written to ``out/card.json``.
    """
    from sysid.networks.cards import (
        HashedSeries,
        network_card,
        network_sections,
        reference_closed_loop_md,
        reference_figures,
        search_section,
    )
    from sysid.report import provenance, write_card

    if f1 is None:
        from sysid.control import reference_frame

        f1 = float((frame if frame is not None else reference_frame()).modal().freq_hz[0])
        f1_src = "first mode of the " + ("given frame" if frame is not None else "reference 5-storey frame")
    else:
        f1, f1_src = float(f1), "given (--f1)"
    amps, ratios = [float(a) for a in amplitudes], [float(r) for r in ratios]
    model, train, stop = fit_reference(f1, amplitudes=amps, ratios=ratios, cycles=cycles, lags=lags,
                                       lag_step=lag_step, hidden=hidden, seed=seed, sample_stride=stride, fs=fs,
                                       **dict(lm or {}))
    ver = verification_motion(f1, fs=fs)
    metrics, rows = {}, {}
    metrics["train"], rows["train"] = evaluate_reference(model, train)
    metrics["early_stop"], rows["early_stop"] = evaluate_reference(model, stop)
    if search_validation is not None:
        metrics["validation"], rows["validation"] = evaluate_reference(model, search_validation)
    for k, recs in ver.items():
        metrics[f"test: {k}" if search_validation is not None else k], rows[k] = evaluate_reference(model, recs)
    fr = reference_frequency_response(model, f1, fs=fs)
    extra = {"f1_hz": f1, "f1_source": f1_src, "training_grid": {"amplitudes_m": amps, "ratios": ratios},
             "per_record": rows, "frequency_response": fr,
             "fs_hz": round(float(1.0 / (train[0]["t"][1] - train[0]["t"][0])), 6),
             "target": ("f_ref / g = (Ahat sgn(xdot) - x) / 2 [m], Ahat = sqrt(x^2 + (xdot / omega1)^2) (energy "
                        "amplitude at the first mode); multiply by the calibrated gain g [N/m]")}
    if search is not None:
        extra["search"] = search.summary
    closed = None
    if closed_loop is not None:
        from sysid.control import policy_from_narx

        closed = closed_loop.evaluate(policy_from_narx(model, name="reference", dt=1.0 / fs))
        extra["closed_loop"] = {"validation": closed}
    card = network_card(model, "reference", metrics, extra=extra,
                        provenance=provenance(seed, [HashedSeries(r) for r in train]))
    with atomic_dir(out) as tmp:
        model.save(tmp)
        figs = reference_figures(tmp, model, ver)
        fr_md = frequency_table(fr)
        sections = network_sections(
            model, card, figs,
            intended=f"Reference controller of NN-MRC (paper section 3.2): reproduces the force of an ideal "
                     f"friction damper with negative stiffness, f_ref = (g/2)(Ahat sgn(xdot) - x), from the "
                     f"damper motion. Trained on harmonic motion at {len(amps)} amplitudes "
                     f"({min(amps) * 1e3:g}-{max(amps) * 1e3:g} mm) x {len(ratios)} frequencies "
                     f"({min(ratios):g}-{max(ratios):g} f1, f1 = {f1:.4f} Hz: {f1_src}).",
            extra_sections=[(
                "Behaviour across frequency",
                FREQUENCY_TEXT + "\n\n" + fr_md,
            )] + ([("Closed loop", reference_closed_loop_md(closed))] if closed is not None else [])
            + search_section(search, tmp),
        )
        write_card(tmp, card, "Reference controller network: friction + negative stiffness (NARX, LM-trained)",
                   sections)
    return card

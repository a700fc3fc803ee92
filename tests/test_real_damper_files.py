"""A real damper's files through the first stages: the defects a test machine's export has, written by the tests.

Each test writes a file with one defect that the bundled campaigns do not have and checks the rule that handles
it, against a truth fixed in the test:

- time stamps printed with five significant digits (``%.5g``: 1e-7 s of rounding near 1 ms, 1e-4 s near 1 s):
  accepted within their own rounding with or without ``--sample-rate``; a wrong rate and a one-sample gap are
  still refused with the row;
- a voltage command with dips below 0 V: every place of the Bouc-Wen card that shows the command says V;
- a random-displacement record: the card's operating range gives stroke, velocity RMS and the band of the
  velocity's power, not an amplitude and "non-periodic";
- a velocity-noise (SIMEX) correction that would break a fit is not applied, a parameter at its bound is not
  extrapolated, and a fit whose force is not finite writes nothing;
- the NARX early-stopping blocks spread over the record and a block unlike the rest is reported;
- a grey-box NARX carries its Bouc-Wen card, and ``predict`` returns the whole force.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from sysid._errors import DataError, FitError
from sysid.data import load_record
from sysid.data.record import DamperRecord
from sysid.fit import main as fit_main
from sysid.models.bouc_wen import ClassicBoucWen
from sysid.networks.inverse import synthetic_records

FS = 3004.8
#: a classic damper away from Table 1 (as in test_chain)
CLASSIC = dict(aa=5.2, ab=2.8, ac=6.1, ad=-0.5, c0a=14.0, c0b=80.0, eta=60.0, gamma=300.0, beta=520.0, A=1000.0,
               n=1.0)


def _sig5(t: np.ndarray) -> list[str]:
    return [f"{v:.5g}" for v in t]


def _write_stamped(path, t_text, n, seed=0):
    rng = np.random.default_rng(seed)
    x = 0.005 * np.sin(2 * np.pi * 2.0 * np.arange(n) / FS)
    f = 100 * np.tanh(np.gradient(x) * FS / 0.01) + rng.standard_normal(n)
    pd.DataFrame({"t": t_text, "x": x, "f": f, "i": np.full(n, 0.5)}).to_csv(path, index=False)


# ------------------------------------------------------------------------------------------ time stamps
@pytest.mark.parametrize("rate", [FS, None])
def test_significant_digit_stamps_are_accepted_within_their_rounding(tmp_path, rate):
    """k / 3004.8 printed to 5 significant digits: rounding 1e-7 s at the start, 1e-4 s after 1 s. With the rate
    the time is rebuilt on it exactly; without, the weighted line recovers the rate to 1e-5 (relative; the stamps'
    rounding over 3 s bounds it at about 1e-4 / 3 s / 3004.8 Hz ~ 1e-5)."""
    n = 9000  # 3 s
    p = tmp_path / "sig5.csv"
    _write_stamped(p, _sig5(np.arange(n) / FS), n)
    r = load_record(p, sample_rate=rate)
    k = np.arange(n)
    if rate is not None:
        np.testing.assert_allclose(r.t, k / FS, rtol=0, atol=1e-12)
    else:
        assert r.meta["time_base"]["time"] == "rebuilt"
        assert r.meta["time_base"]["fs"] == pytest.approx(FS, rel=1e-5)


def test_significant_digit_stamps_still_refuse_a_wrong_rate_and_a_gap(tmp_path):
    n = 6000
    p = tmp_path / "sig5.csv"
    _write_stamped(p, _sig5(np.arange(n) / FS), n)
    with pytest.raises(DataError, match="disagrees with sample_rate = 3000 Hz"):
        load_record(p, sample_rate=3000.0)
    gap = tmp_path / "gap.csv"
    k = np.delete(np.arange(n + 1), 700)  # sample 700 missing: the file's row 701 (header = row 1) jumps
    _write_stamped(gap, _sig5(k / FS), n)
    with pytest.raises(DataError, match=r"row 70[12]"):
        load_record(gap, sample_rate=FS)
    with pytest.raises(DataError, match=r"gap or jump at row 70[12]"):
        load_record(gap)


# ------------------------------------------------------------------------------------------ Bouc-Wen card
def _voltage_random_files(tmp_path, n_records=2, seed=3):
    """Random-displacement records of a classic damper commanded in volts, with dips below 0 V."""
    truth = ClassicBoucWen(**CLASSIC)
    recs = synthetic_records(truth, (0.0, 2.0), fs=1000.0, stroke=8e-3, velocity=0.08, n_records=n_records,
                             duration=6.0, seed=seed, name="rand")
    rng = np.random.default_rng(seed)
    paths = []
    for r in recs:
        volt = r.i.copy()
        volt[100:130] = -0.02  # driver dips below 0 V
        p = tmp_path / f"{r.name}.csv"
        pd.DataFrame({"t": _sig5(r.t), "x": r.x, "f": r.f + 0.02 * np.std(r.f) * rng.standard_normal(r.n),
                      "volt": volt}).to_csv(p, index=False)
        paths.append(str(p))
    return paths


def test_voltage_random_record_card_says_volts_and_gives_stroke(tmp_path):
    """A joint classic fit of two random-motion, voltage-driven records: parameter names, ranges and tables in V;
    the operating range gives stroke and velocity content (the records are not periodic)."""
    paths = _voltage_random_files(tmp_path)
    out = tmp_path / "bw"
    rc = fit_main(["bouc-wen", "--data", *paths, "--columns", "i=volt", "--units", "i=V", "--clip", "i=0:",
                   "--sample-rate", "1000", "--model", "classic", "--budget", "quick", "--maxiter", "3",
                   "--quiet", "--out", str(out)])
    assert rc == 0
    card = json.loads((out / "card.json").read_text())
    names = list(card["parameters"])
    assert any(n.startswith("Fy@") and n.endswith("V") for n in names), names
    assert not any(n.endswith("A") and "@" in n for n in names), names
    rng = card["operating_range"]
    assert rng["periodic_records"] == 0
    x = [load_record(p, columns={"i": "volt"}, units={"i": "V"}, clip={"i": (0.0, None)}) for p in paths]
    assert rng["stroke_peak"][1] == pytest.approx(max(0.5 * np.ptp(r.x) for r in x), rel=1e-9)
    lo, hi = rng["velocity_band"]
    assert 0 < lo < hi < 500.0  # inside (0, Nyquist)
    md = (out / "model_card.md").read_text()
    assert "stroke (half peak-to-peak)" in md and "non-periodic" not in md
    intended = md.split("## Intended use")[1].split("\n## ")[0]
    assert "| voltage | 0 - " in intended and " V |" in intended
    assert " A |" not in intended and "current" not in intended
    assert "current [A]" not in md


# ------------------------------------------------------------------------------------------ SIMEX screening
@dataclass
class _Corr:
    bias: np.ndarray
    cov_input: np.ndarray
    cov_mc: np.ndarray
    n_pairs: int = 4


class _Objective:
    """Cost of a quadratic bowl, NaN where the first coordinate is below -1 (a model that blows up there)."""

    def cost(self, X):
        X = np.atleast_2d(X)
        c = np.sum(X ** 2, axis=1)
        return np.where(X[:, 0] < -1.0, np.nan, c)


@dataclass
class _Problem:
    lo: np.ndarray
    hi: np.ndarray
    objective: _Objective

    def vectors(self, X):
        return X


def _screen(x, bias, lo=(-2.0, 0.0, -5.0), hi=(2.0, 5.0, 5.0)):
    from sysid.identification.uncertainty import screen_correction

    pb = _Problem(np.array(lo), np.array(hi), _Objective())
    c = _Corr(np.array(bias, dtype=float), np.eye(3), 0.1 * np.eye(3))
    xc, info = screen_correction(pb, np.array(x, dtype=float), c, ["a", "k0", "q"])
    return xc, info, c


def test_simex_correction_is_applied_when_it_keeps_a_good_model_and_spares_bound_parameters():
    xc, info, c = _screen([0.5, 0.0, 1.0], [0.1, -0.3, 0.2])  # k0 at its lower bound 0
    assert info["applied"] and info["held_at_bound"] == ["k0"]
    np.testing.assert_allclose(xc, [0.4, 0.0, 0.8])  # k0 not extrapolated (it would be 0.3)
    assert c.cov_input[1, 1] == 0 and c.cov_input[0, 0] == 1  # no input-noise term for the held parameter


@pytest.mark.parametrize(("bias", "why"), [([np.nan, 0.0, 0.0], "not finite"),
                                           ([0.0, 0.0, 7.0], "leave the bounds"),
                                           ([1.8, 0.0, 0.0], "finite force")])
def test_simex_correction_that_would_break_the_fit_is_not_applied(bias, why):
    x = [0.5, 1.0, 1.0]
    xc, info, _ = _screen(x, bias)
    assert not info["applied"] and why in info["reason"]
    np.testing.assert_array_equal(xc, x)  # the uncorrected estimate is kept


def test_fit_with_non_finite_force_writes_nothing(tmp_path, monkeypatch):
    """identify() refuses a fit whose simulated force is not finite; the folder keeps what it had."""
    from sysid.identification import BoucWenFitter
    from sysid.identification.recipe import identify

    truth = ClassicBoucWen(**CLASSIC)
    recs = synthetic_records(truth, (0.0, 2.0), fs=1000.0, stroke=8e-3, velocity=0.08, n_records=2, duration=3.0,
                             seed=1)
    out = tmp_path / "card"
    out.mkdir()
    (out / "parameters.json").write_text('{"previous": true}')
    fitter = BoucWenFitter(model="classic", budget="quick", maxiter=0, max_nfev=20, require_convergence=False)

    def nan_force(self, records):
        return np.full(records.n, np.nan) if isinstance(records, DamperRecord) else [np.full(r.n, np.nan)
                                                                                     for r in records]

    monkeypatch.setattr(BoucWenFitter, "predict", nan_force)
    with pytest.raises(FitError, match="not finite on training record"):
        identify(recs, fitter=fitter, out=out)
    assert (out / "parameters.json").read_text() == '{"previous": true}'
    assert sorted(p.name for p in out.iterdir()) == ["parameters.json"]


def test_pipeline_passes_every_fit_option_to_its_fit_stage(tmp_path):
    """`pipeline --data` hands the fit options of `bouc-wen` to its fit stage, and refuses them without --data."""
    import argparse

    from sysid.fit import _pipeline

    paths = _voltage_random_files(tmp_path, n_records=1)
    ap = argparse.ArgumentParser()
    _pipeline.add_parser(ap.add_subparsers())
    a = ap.parse_args(["pipeline", "--data", *paths, "--columns", "i=volt", "--units", "i=V", "--clip", "i=0:",
                       "--input-noise", "none", "--fix", "eta=100", "--shape-current", "constant", "--exclude",
                       "zzz*", "--warmup", "0.1", "--out", str(tmp_path / "run")])
    stages, _ = _pipeline._plan(a)
    bw = next(s for s in stages if s.name == "bouc-wen").argv
    for flag, value in (("--input-noise", "none"), ("--fix", "eta=100"), ("--shape-current", "constant"),
                        ("--exclude", "zzz*"), ("--warmup", "0.1")):
        assert bw[bw.index(flag) + 1] == value
    b = ap.parse_args(["pipeline", "--input-noise", "none"])
    with pytest.raises(DataError, match="--input-noise needs --data"):
        _pipeline._plan(b)


# ------------------------------------------------------------------------------------------ NARX
def test_early_stopping_blocks_spread_over_the_record_and_an_unlike_block_is_reported():
    from sysid.networks.series import stop_blocks

    n, m = 6000, 20
    t = np.arange(n)
    x = np.sin(2 * np.pi * t / 300.0)
    rec = {"name": "r", "x": x.copy(), "f": 2 * x}
    fit, stop, info = stop_blocks([rec], 0.15, m, inputs=["x"])
    centres = [0.5 * sum(b["samples"]) / n for b in info["blocks"]]
    np.testing.assert_allclose(centres, [1 / 6, 1 / 2, 5 / 6], atol=0.01)
    # every predicted sample (from m on) is either fitted or held out, once
    predicted = sum(len(p["x"]) - m for p in fit) + sum(len(s["x"]) - m for s in stop)
    assert predicted == n - m
    assert sum(b["samples"][1] - b["samples"][0] for b in info["blocks"]) == pytest.approx(0.15 * (n - m), abs=3)
    assert info["warnings"] == []
    paused = {**rec, "x": np.where((t > 2700) & (t < 3300), 0.0, x)}  # the motion stops mid-test
    _, _, info2 = stop_blocks([paused], 0.15, m, inputs=["x"])
    assert len(info2["warnings"]) == 1 and "r[" in info2["warnings"][0]


@pytest.mark.slow
def test_grey_box_narx_carries_its_card_and_predict_returns_the_whole_force(tmp_path):
    """A grey-box NARX on the residual of a Bouc-Wen card: the folder holds the card (hash recorded), and
    ``python -m sysid.predict`` returns f_bw + residual, the same as computing both here."""
    from sysid.identification import BoucWenFitter, load_model
    from sysid.predict import main as predict_main
    from sysid.train import NARXRegressor

    truth = ClassicBoucWen(**CLASSIC)
    recs = synthetic_records(truth, (0.0, 2.0), fs=1000.0, stroke=8e-3, velocity=0.08, n_records=2, duration=4.0,
                             seed=2)
    bw = tmp_path / "bw"
    fitter = BoucWenFitter(model="classic", budget="quick", maxiter=0, max_nfev=30, require_convergence=False)
    fitter.fit(recs)
    bw.mkdir()
    fitter.save(bw)
    files = []
    for r in recs:
        p = tmp_path / f"{r.name}.csv"
        pd.DataFrame({"t": r.t, "x": r.x, "v": r.v, "f": r.f * 1.05, "i": r.i}).to_csv(p, index=False,
                                                                                        float_format="%.12g")
        files.append(str(p))
    net = tmp_path / "narx"
    rc = fit_main(["narx", "--data", files[0], "--validate", files[1], "--inputs", "x,v,i", "--output", "f",
                   "--lags", "x=0:2,v=0:2,i=0:2", "--hidden", "4", "--epochs", "5", "--grey-box", str(bw),
                   "--out", str(net)])
    assert rc == 0
    card = json.loads((net / "card.json").read_text())
    assert card["grey_box"]["sample_rate_hz"] == pytest.approx(1000.0)
    assert (net / card["grey_box"]["bouc_wen_parameters"]).is_file()
    out_csv = tmp_path / "pred.csv"
    assert predict_main(["--model", str(net), "--data", files[1], "--out", str(out_csv)]) == 0
    pred = pd.read_csv(out_csv)
    assert "f_pred" in pred.columns
    r = recs[1]
    f_bw = load_model(bw).force(r.dt, r.x, r.v, r.i)
    model = NARXRegressor.load(net / str(card.get("model_path") or "."))
    residual = model.predict({"x": r.x, "v": r.v, "i": r.i}, mode="one-step")
    ok = np.isfinite(pred["f_pred"].to_numpy())
    np.testing.assert_allclose(pred["f_pred"].to_numpy()[ok], (f_bw + residual)[ok], rtol=1e-6, atol=1e-6)


@pytest.mark.slow
def test_spencer_fit_with_parameters_at_bounds_and_velocity_noise_gives_a_finite_card(tmp_path):
    """A Spencer damper with k0 = 0 (at its bound) measured with a noisy velocity, fitted with the default
    velocity-noise correction: the card is finite, the parameters at a bound are named and not extrapolated, and
    the card says whether the correction was applied and why not."""
    from dataclasses import replace

    from sysid.identification import BoucWenFitter
    from sysid.identification.recipe import identify
    from sysid.models.bouc_wen import SpencerBoucWen

    truth = SpencerBoucWen(**{**SpencerBoucWen().to_dict(), "k0": 0.0})
    recs = synthetic_records(truth, (0.0, 1.5), fs=1000.0, stroke=0.01, velocity=0.1, n_records=3, duration=4.0,
                             seed=4)
    rng = np.random.default_rng(1)
    recs = [replace(r, v=r.v + 0.003 * rng.standard_normal(r.n), f=r.f + 0.01 * np.std(r.f) * rng.standard_normal(r.n),
                    meta={**r.meta, "velocity": "measured"}) for r in recs]
    fitter = BoucWenFitter(model="spencer", budget="quick", input_noise="auto", require_convergence=False, seed=0)
    done = identify(recs, fitter=fitter, out=tmp_path / "bw")
    noise = done.card["fit"]["joint"]["input_noise"]
    assert noise["held_at_bound"], noise  # the fit leaves some parameter at a bound (k1 or k0 here)
    for name in noise["held_at_bound"]:
        assert "bound" in done.card["parameters"][name]["note"]
    assert np.isfinite(done.card["metrics"]["train"]["nrmse"])
    md = (tmp_path / "bw" / "model_card.md").read_text()
    if noise["applied"]:
        assert "are not corrected" in md
    else:
        assert "not applied" in md and noise["reason"] in md
        assert any("SIMEX" in w for w in done.warnings)


def test_semicolon_csv_with_decimal_commas_and_a_preamble(tmp_path):
    """A locale's export: ``;`` between fields, decimal commas, two comment lines before the header and units in
    the column names. It reads to the same numbers as the plain CSV, and a bad value is named by its own line."""
    n = 400
    t = np.arange(n) / 1000.0
    x = 0.004 * np.sin(2 * np.pi * 3.0 * t)
    v = np.gradient(x, t)
    f = 30 * np.tanh(v / 0.05) + 200 * v  # no flat top (a saturated sensor would be masked and warned about)
    lines = ["# rig export v2", "# operator: test", "Zeit [s];Weg [mm];Kraft [kN];Strom [A]"]
    lines += [f"{a:.4f};{1e3 * b:.5f};{1e-3 * c:.7f};0.5".replace(".", ",") for a, b, c in zip(t, x, f, strict=True)]
    p = tmp_path / "eu.csv"
    p.write_text("\n".join(lines) + "\n")
    cols = {"t": "Zeit [s]", "x": "Weg [mm]", "f": "Kraft [kN]", "i": "Strom [A]"}
    r = load_record(p, columns=cols, units={"x": "mm", "f": "kN"})
    np.testing.assert_allclose(r.x, x, atol=0.5e-8)  # 5 decimals of mm
    np.testing.assert_allclose(r.f, f, atol=0.5e-4)  # 7 decimals of kN
    bad = lines.copy()
    bad[3 + 20] = bad[3 + 20].replace(bad[3 + 20].split(";")[2], "NaN")  # data sample 20 is line 24 of the file
    p.write_text("\n".join(bad) + "\n")
    with pytest.raises(DataError, match="first at row 24"):
        load_record(p, columns=cols, units={"x": "mm", "f": "kN"})


def test_inverse_card_scores_a_record_tail_with_the_damper_state_carried_over():
    """The inverse card's early-stopping rows are the ends of the training records. Truth: the damper that made a
    record reproduces its force exactly, on its tail too, when it is simulated through the record; restarted at
    rest at the tail's first sample it shows a spurious error (the hysteretic state starts at zero)."""
    from sysid.data.split import split_records
    from sysid.networks.inverse import evaluate_inverse, make_inverse_model

    truth = ClassicBoucWen(**CLASSIC)
    (r,) = synthetic_records(truth, (0.0, 2.0), fs=1000.0, stroke=8e-3, velocity=0.08, n_records=1, duration=4.0,
                             seed=9)
    head, tail = split_records([r], (0.85, 0.15), by="block")
    from sysid.train import LMOptions

    model = make_inverse_model(lags=1, hidden=(2,), lm=LMOptions(epochs=2))
    model.fit([{"v": r.v, "f": r.f, "i": r.i}])
    ctx = {tail[0].name: head[0]}
    with_ctx, _ = evaluate_inverse(model, tail, truth, context=ctx)
    restart, _ = evaluate_inverse(model, tail, truth)
    assert with_ctx["model_force_nrmse"] < 1e-9  # the same simulation as the record's own
    assert restart["model_force_nrmse"] > 1e3 * max(with_ctx["model_force_nrmse"], 1e-12)

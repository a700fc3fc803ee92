"""Damper data in the user's own terms: command units (current or voltage), sample rate and time stamps,
clipping, saturated sensors, and the shared command-line data options. One rule per case, each checking its
message.

The reference file is the one a new user brings: a voltage-driven damper sampled at 3004.8 Hz, displacement in
cm, a random piecewise-constant voltage command, time stamps printed with 4 decimals (1/3004.8 s = 0.000332801 s
prints as steps of 0.0003 or 0.0004 s).
"""

import argparse
import math
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from sysid.data import (
    DataError,
    SaturationWarning,
    command_kind,
    command_label,
    command_range,
    find_flat_tops,
    load_record,
    parse_clip,
    save_record,
)
from sysid.data.options import DataOptions, add_data_options, records_from_args

FS = 3004.8  # Hz
N = 6000  # samples (2 s: four cycles of the 2 Hz stroke)
ROW0 = 2  # a CSV's first sample is on line 2 (line 1 is the header): messages give file lines


def _signals(fs=FS, n=N, seed=0, noise=0.0):
    """Time [s], displacement [cm], force [N] and a random voltage command [V] (holds of 300 samples, a third
    of them at 0 V, with ``noise`` [V] of driver noise on the zero holds)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = 1.0 * np.sin(2 * np.pi * 2.0 * t)
    f = 1500.0 * np.sin(2 * np.pi * 2.0 * t + 0.3)
    levels = rng.uniform(0.0, 5.0, n // 300 + 1)
    levels[rng.random(levels.size) < 1 / 3] = 0.0
    u = np.repeat(levels, 300)[:n]
    u = u + np.where(u == 0.0, rng.normal(0.0, noise, n), 0.0)
    return {"t": t, "x": x, "f": f, "i": u}


def _write(path, cols, t_fmt="%.4f"):
    """A CSV with time printed to ``t_fmt`` and the other columns to 9 significant digits."""
    frame = pd.DataFrame({k: ([t_fmt % v for v in a] if k == "t" else [f"{v:.9g}" for v in a])
                          for k, a in cols.items()})
    frame.to_csv(path, index=False)
    return path


def _peak(f):
    """Index of the first force peak (of the first cycle)."""
    return int(np.argmax(f[: int(FS / 2)]))


def _flat_top(cols, field="f", half=100):
    """Hold ``field`` at its first peak's value for 2 * half samples around it (a sensor at its limit)."""
    cols = {k: v.copy() for k, v in cols.items()}
    p = _peak(cols[field])
    cols[field][p - half: p + half] = cols[field][p]
    return cols, p - half, p + half


# ---- bad input: one rule per case ----------------------------------------------------------------------------

def _drop_row(cols, k=1000):
    return {c: np.delete(a, k) for c, a in cols.items()}


def _swap_stamps(cols, k=500):
    cols = {c: a.copy() for c, a in cols.items()}
    cols["t"][[k, k + 1]] = cols["t"][[k + 1, k]]
    return cols


def _no_time(cols):
    return {c: a for c, a in cols.items() if c != "t"}


def _negative_noise(cols):
    return _signals(noise=0.005)


ERRORS = [
    pytest.param(None, {"units": {"x": "cm", "i": "furlong"}},
                 r"unknown unit 'furlong' for column 'i' \(the command: a current or a voltage\); "
                 r"use one of A, mA, V, mV", id="unknown-command-unit"),
    pytest.param(None, {"units": {"x": "cm", "i": "V"}, "command": "current"},
                 r"unit 'V' of column 'i' is a voltage but command='current'; give a current unit \(A, mA\)",
                 id="command-kind-contradicts-unit"),
    # sample 1000 is missing: the first sample after the gap is the file's sample 1000, on line 1000 + ROW0;
    # the step is 2 / 3004.8 = 0.000666 s, printed as 0.0006 or 0.0007 s
    pytest.param(_drop_row, {"units": {"x": "cm", "i": "V"}},
                 rf"column 't' is not uniformly sampled: a gap or jump at row {1000 + ROW0}, a step of 0\.000[67] s"
                 r".*rounding \(0\.0001 s\).*split the record at the gap.*--columns t= --sample-rate HZ",
                 id="time-gap"),
    # stamps of samples 500 and 501 swapped: sample 501 (line 503) is earlier than the one before it
    pytest.param(_swap_stamps, {"units": {"x": "cm", "i": "V"}},
                 rf"not strictly increasing: decreasing time .* s at row {501 + ROW0}; sort the rows.*"
                 r"--columns t= --sample-rate HZ", id="time-backwards"),
    pytest.param(_no_time, {"units": {"x": "cm", "i": "V"}},
                 r"missing column 't' \(time\); map it with .* or give the sample rate \(sample_rate=HZ / "
                 r"--sample-rate HZ\)", id="no-time-base"),
    pytest.param(None, {"units": {"x": "cm", "i": "V"}, "clip": {"t": (0.0, None)}},
                 r"clip: cannot clip 't'; clip one of x, v, f, i \(time is never clipped\)", id="clip-time"),
    pytest.param(None, {"units": {"x": "cm", "i": "V"}, "clip": {"v": (None, 1.0)}},
                 r"clip of 'v' asked for, but 'v' is not a column of the file \(it is derived\)", id="clip-derived"),
    pytest.param(None, {"units": {"x": "cm", "i": "V"}, "clip": {"f": (5.0, -5.0)}},
                 r"lower bound 5 of 'f' is above its upper bound -5; swap them", id="clip-bounds-swapped"),
    pytest.param(None, {"units": {"x": "cm", "i": "V"}, "on_saturation": "drop"},
                 r"on_saturation='drop' is not one of exclude, error, ignore", id="on-saturation-unknown"),
]


@pytest.mark.parametrize(("edit", "kw", "message"), ERRORS)
def test_bad_input_is_refused_with_the_fix(tmp_path, edit, kw, message):
    cols = _signals()
    p = _write(tmp_path / "rec.csv", edit(cols) if edit else cols)
    with pytest.raises(DataError, match=message) as exc:
        load_record(p, **kw)
    assert str(exc.value).startswith(str(p))  # every message names the file


def test_negative_command_gives_count_extent_and_clip_fix(tmp_path):
    cols = _signals(noise=0.005)
    neg = np.flatnonzero(cols["i"] < 0)
    assert neg.size > 0  # the driver noise does dip below zero
    p = _write(tmp_path / "rec.csv", cols)
    # count, min and first row from the written values (the file's 9 significant digits)
    written = pd.read_csv(p)["i"].to_numpy()
    msg = (rf"column 'i' has {neg.size} negative voltage values \(min {written.min():.6g} V, first at row "
           rf"{neg[0] + ROW0}\); an MR damper command is >= 0: .*clip=\{{'i': \(0\.0, None\)\}} / --clip i=0:")
    with pytest.raises(DataError, match=msg):
        load_record(p, units={"x": "cm", "i": "V"})


def test_sample_rate_the_stamps_contradict_is_refused(tmp_path):
    p = _write(tmp_path / "rec.csv", _signals())
    with pytest.raises(DataError, match=r"disagrees with sample_rate = 3000 Hz: at row \d+ .*more than the stamps' "
                                        r"rounding \(0\.0001\) explains; the time column steps like ([0-9.]+) Hz"
                       ) as exc:
        load_record(p, units={"x": "cm", "i": "V"}, sample_rate=3000.0)
    est = float(re.search(r"steps like ([0-9.]+) Hz", str(exc.value)).group(1))
    # least-squares step of stamps each within q/2 of the truth: error <= 1.5 q / N per step (worst case), i.e.
    # 1.5 * 1e-4 / (6000 * 3.33e-4) = 7.5e-5 relative
    assert est == pytest.approx(FS, rel=7.5e-5)


def test_stamps_too_coarse_for_the_rate_are_refused(tmp_path):
    # 4 decimals (0.0001 s) at 6 kHz (step 0.000167 s): a missing sample moves a step by less than twice the
    # rounding, so rounding and gaps cannot be told apart
    p = _write(tmp_path / "rec.csv", _signals(fs=6000.0))
    with pytest.raises(DataError, match=r"column 't' is printed to 0\.0001 s, too coarse for its step of about "
                                        r"0\.000167 s .*give the sample rate"):
        load_record(p, units={"x": "cm", "i": "V"})


def test_saturation_error_names_the_rows(tmp_path):
    cols, a, b = _flat_top(_signals())
    p = _write(tmp_path / "rec.csv", cols)
    with pytest.raises(DataError, match=rf"saturated sensor: column 'f' \(force\) flat at its max 1500 N for 200 "
                                        rf"samples, rows {a + ROW0}-{b - 1 + ROW0}; re-run the test within the "
                                        r"sensor's range, or .*--on-saturation exclude"):
        load_record(p, units={"x": "cm", "i": "V"}, on_saturation="error")


def test_mixed_command_kinds_are_refused(tmp_path):
    rv = load_record(_write(tmp_path / "volts.csv", _signals()), units={"x": "cm", "i": "V"})
    ra = load_record(_write(tmp_path / "amps.csv", _signals(seed=1)), units={"x": "cm", "i": "A"})
    with pytest.raises(DataError, match=r"the records mix command kinds \(voltage \[V\] in 1 record\(s\), e\.g\. "
                                        r".*volts\.csv; current \[A\] in 1 record\(s\), e\.g\. .*amps\.csv\)"):
        command_kind([rv, ra])


# ---- the command: current or voltage --------------------------------------------------------------------------

@pytest.mark.parametrize(("unit", "kind", "scale"), [("V", "voltage", 1.0), ("mV", "voltage", 1e-3),
                                                     ("A", "current", 1.0), ("mA", "current", 1e-3)])
def test_command_unit_sets_kind_and_si_values(tmp_path, unit, kind, scale):
    cols = _signals()
    p = _write(tmp_path / "rec.csv", cols)
    r = load_record(p, units={"x": "cm", "i": unit})
    written = pd.read_csv(p)["i"].to_numpy()
    assert r.command == kind and r.command_unit == {"voltage": "V", "current": "A"}[kind]
    assert r.meta["file_units"]["i"] == unit
    np.testing.assert_array_equal(r.i, written * scale)  # the same multiplication: exact
    label, si = command_label([r])
    assert label == f"{kind} command [{si}]" and si == r.command_unit
    assert command_range([r]) == (written.min() * scale, written.max() * scale)


def test_voltage_kind_survives_a_parquet_roundtrip(tmp_path):
    r = load_record(_write(tmp_path / "rec.csv", _signals()), units={"x": "cm", "i": "V"})
    save_record(r, tmp_path / "rec.parquet")
    r2 = load_record(tmp_path / "rec.parquet")
    assert r2.command == "voltage" and r2.sha256() == r.sha256()


# ---- time base -------------------------------------------------------------------------------------------------

def test_sample_rate_numbers_rows_without_time(tmp_path):
    p = _write(tmp_path / "rec.csv", _no_time(_signals()))
    r = load_record(p, units={"x": "cm", "i": "V"}, sample_rate=FS)
    np.testing.assert_array_equal(r.t, np.arange(N) / FS)
    assert r.meta["time_base"] == {"time": "sample_rate", "fs": FS}


def test_four_decimal_stamps_at_3004_8_hz_are_accepted(tmp_path):
    p = _write(tmp_path / "rec.csv", _signals())
    steps = np.round(np.diff(pd.read_csv(p)["t"].to_numpy()), 10)
    assert set(steps) == {0.0003, 0.0004}  # the file does jitter by its rounding
    r = load_record(p, units={"x": "cm", "i": "V"})
    tb = r.meta["time_base"]
    assert tb["time"] == "rebuilt" and tb["time_quantum"] == pytest.approx(1e-4)
    # least-squares step from stamps within q/2: worst-case error 1.5 q / N per step = 7.5e-5 relative
    assert r.fs == pytest.approx(FS, rel=7.5e-5) and tb["fs"] == pytest.approx(r.fs, rel=1e-12)
    # rebuilt uniform: the steps differ by float rounding only (a few ulps of t ~ 2 s, 4.4e-16 s each), and
    # each stamp is within the start's rounding (q/2) plus the step's worst case over the record (1.5 q)
    assert np.ptp(np.diff(r.t)) < 1e-14
    assert np.max(np.abs(r.t - np.arange(N) / FS)) <= 0.5e-4 + 1.5e-4


def test_four_decimal_stamps_agree_with_the_given_rate(tmp_path):
    p = _write(tmp_path / "rec.csv", _signals())
    r = load_record(p, units={"x": "cm", "i": "V"}, sample_rate=FS)
    np.testing.assert_array_equal(r.t, np.arange(N) / FS)  # the first stamp, 0.0000, is kept as t0
    assert r.meta["time_base"]["time"] == "sample_rate"
    assert r.meta["time_base"]["time_max_dev"] <= 0.5e-4 + 1e-12  # print rounding: half a unit of 1e-4 s


def test_columns_t_empty_ignores_bad_stamps(tmp_path):
    p = _write(tmp_path / "rec.csv", _drop_row(_signals()))  # the stamps have a gap, the user vouches the rows
    r = load_record(p, columns={"t": ""}, units={"x": "cm", "i": "V"}, sample_rate=FS)
    np.testing.assert_array_equal(r.t, np.arange(N - 1) / FS)


# ---- clipping --------------------------------------------------------------------------------------------------

def test_clip_is_applied_and_counted(tmp_path):
    cols = _signals(noise=0.005)
    p = _write(tmp_path / "rec.csv", cols)
    written = pd.read_csv(p)["i"].to_numpy()
    r = load_record(p, units={"x": "cm", "i": "V"}, clip={"i": (0.0, None)})
    assert r.meta["clipped"] == {"i": {"low": 0.0, "high": None, "unit": "V",
                                       "below": int(np.count_nonzero(written < 0)), "above": 0}}
    np.testing.assert_array_equal(r.i, np.maximum(written, 0.0))


@pytest.mark.parametrize(("text", "expected"), [
    ("i=0:", {"i": (0.0, None)}),
    ("f=-5000:5000, x=:2.5", {"f": (-5000.0, 5000.0), "x": (None, 2.5)}),
    ("", {}),
])
def test_clip_option_parses(text, expected):
    assert parse_clip(text) == expected


# ---- saturation ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("field", ["f", "x"])
def test_flat_top_is_found_and_masked_with_guard(tmp_path, field):
    cols, a, b = _flat_top(_signals(), field)
    p = _write(tmp_path / "rec.csv", cols)
    # independent check of the expected run: the samples within 1e-4 of the range of the max around the peak
    s = pd.read_csv(p)[field].to_numpy()
    near = np.abs(s - s.max()) <= 1e-4 * np.ptp(s)
    assert near[a:b].all() and not near[a - 1] and not near[b]
    with pytest.warns(SaturationWarning, match=rf"column '{field}' .* flat at its max .* for 200 samples, rows "
                                               rf"{a + ROW0}-{b - 1 + ROW0}; 232 samples .* left out"):
        r = load_record(p, units={"x": "cm", "i": "V"})
    (sat,) = r.meta["saturation"]
    assert sat["field"] == field and sat["rows"] == [a + ROW0, b - 1 + ROW0] and sat["index"] == [a, b]
    g = 16  # guard: max(16 samples, 5 ms * 3004.8 Hz = 15.0 -> 16)
    expected = np.ones(N, dtype=bool)
    expected[a - g: b + g] = False
    np.testing.assert_array_equal(r.valid, expected)
    assert r.meta["masked"] == {"samples": 200 + 2 * g, "guard": g, "reason": "saturation"}
    np.testing.assert_array_equal(r.masked_indices(), np.arange(a - g, b + g))


def test_flat_top_kept_with_ignore(tmp_path):
    cols, a, b = _flat_top(_signals())
    p = _write(tmp_path / "rec.csv", cols)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = load_record(p, units={"x": "cm", "i": "V"}, on_saturation="ignore")
    assert r.valid is None and r.meta["saturation"][0]["index"] == [a, b]


def test_mask_is_honoured_by_fitting_and_metrics(tmp_path):
    from sysid.identification.objective import OutputError, make_segments
    from sysid.identification.scores import record_metrics
    from sysid.models.bouc_wen import ClassicBoucWen

    cols, a, b = _flat_top(_signals())
    with pytest.warns(SaturationWarning):
        r = load_record(_write(tmp_path / "rec.csv", cols), units={"x": "cm", "i": "V"})
    (seg,) = make_segments([r])
    assert seg.n_scored == r.n_valid == N - 232
    assert not np.isin(r.masked_indices(), seg.scored).any()
    assert OutputError(ClassicBoucWen, [seg]).n_residuals == r.n_valid
    # a prediction that is exact except on the masked samples: zero error once they are left out
    fhat = r.f.copy()
    fhat[~r.valid] += 1000.0
    m = record_metrics(r.f, fhat, r.x, r.v, r.dt, 2.0, valid=r.valid)
    assert m["rmse"] == 0.0 and m["n"] == r.n_valid and m["n_masked"] == 232
    assert m["energy_error_rel"] == 0.0 and m["energy_kind"] == "per cycle"
    assert record_metrics(r.f, fhat, r.x, r.v, r.dt, 2.0)["rmse"] > 100.0  # the mask is what removed it


def _multisine(t, rng):
    fr = np.linspace(0.2, 3.0, 30)
    return np.sin(2 * np.pi * fr[:, None] * t + rng.uniform(0, 2 * np.pi, fr.size)[:, None]).sum(0)


def _band_noise(t, rng):
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / (t[1] - t[0])
    return sosfiltfilt(butter(4, [0.3, 5.0], btype="band", fs=fs, output="sos"), rng.normal(size=t.size))


@pytest.mark.parametrize("fs", [1000.0, FS, 5000.0])
def test_no_flat_top_on_clean_sinusoids_and_random_records(fs):
    """Noise-free signals are the hard case (noise breaks runs): sinusoids of 0.1-10 Hz and band-limited random
    motions sit at their extremes shorter than the rule's N at every tolerance."""
    rng = np.random.default_rng(7)
    for sig in ("sine", "multisine", "band"):
        t = np.arange(int(20 * fs)) / fs
        signals = ([np.sin(2 * np.pi * fr * t) for fr in (0.1, 0.5, 2.0, 10.0)] if sig == "sine"
                   else [_multisine(t, rng)] if sig == "multisine" else [_band_noise(t, rng)])
        for s in signals:
            assert find_flat_tops(s, 1.0 / fs) == [], sig


def test_no_flat_top_on_a_noise_free_bouc_wen_force():
    """The flattest force top found in a scan of noise-free Bouc-Wen forces (paper Table 1 model, 0 A, 10 mm at
    0.1 Hz, 3004.8 Hz): it stays 6 times a sinusoid's time near its max, under the rule's margin of 8."""
    from sysid.models.bouc_wen import ClassicBoucWen

    dt = 1.0 / FS
    t = np.arange(int(20 * FS)) * dt
    x = 0.01 * np.sin(2 * np.pi * 0.1 * t)
    f = ClassicBoucWen.table1().force(dt, x, np.gradient(x, dt), np.zeros(t.size))
    assert find_flat_tops(f[t.size // 4:], dt) == []


@pytest.mark.parametrize("name", ["rotary_mr", "utfsm_mts"])
def test_bundled_datasets_show_no_saturation(name):
    from sysid.datasets import load_dataset

    with warnings.catch_warnings():
        warnings.simplefilter("error", SaturationWarning)
        recs = [r for g in load_dataset(name).values() for r in g]
    assert all(r.meta["saturation"] == [] and r.valid is None for r in recs)
    assert command_kind(recs) == "current"


# ---- the shared command-line options ---------------------------------------------------------------------------

def _parser():
    ap = argparse.ArgumentParser()
    add_data_options(ap)
    return ap


def test_records_from_args_end_to_end(tmp_path):
    d = tmp_path / "train"
    d.mkdir()
    for k in range(2):
        _write(d / f"r{k}.csv", _signals(seed=k, noise=0.005))
    val = _write(tmp_path / "val.csv", _signals(seed=5, noise=0.005))
    args = _parser().parse_args(["--data", str(d), "--validate", str(val), "--units", "x=cm,i=V",
                                 "--sample-rate", "3004.8", "--clip", "i=0:"])
    train, validation = records_from_args(DataOptions.from_args(args))
    assert [r.name for r in train] == ["r0", "r1"] and [r.name for r in validation] == ["val"]
    for r in train + validation:
        assert r.command == "voltage" and r.i.min() == 0.0 and r.meta["clipped"]["i"]["below"] > 0
        np.testing.assert_array_equal(r.t, np.arange(N) / FS)
        assert np.max(np.abs(r.x)) == pytest.approx(0.01, rel=1e-6)  # 1 cm stroke in metres
    assert command_label(train + validation) == ("voltage command [V]", "V")


def test_records_from_args_dataset_and_default():
    ap = _parser()
    train, val = records_from_args(DataOptions.from_args(ap.parse_args(["--dataset", "utfsm_mts", "--velocity",
                                                                         "central"])))
    assert len(train) == 30 and len(val) == 5 and "re-derived" in train[0].meta["velocity"]
    train2, _ = records_from_args(DataOptions(), default_dataset="utfsm_mts")
    assert [r.name for r in train2] == [r.name for r in train]
    assert DataOptions.from_args(ap.parse_args([])) == DataOptions()  # the parser's defaults are the dataclass's
    with pytest.raises(TypeError, match="DataOptions"):
        records_from_args(ap.parse_args([]), default_dataset="utfsm_mts")


OPTION_ERRORS = [
    pytest.param(["--dataset", "rotary_mr", "--data", "{f}"], r"give either --dataset or --data/--validate",
                 id="dataset-and-data"),
    pytest.param([], r"no training data: give --data PATH", id="no-data"),
    pytest.param(["--validate", "{f}"], r"--validate without --data", id="validate-alone"),
    pytest.param(["--data", "{f}", "--sample-rate", "fast"], r"--sample-rate: 'fast' is not a rate; write it in Hz",
                 id="sample-rate-text"),
    pytest.param(["--data", "{f}", "--sample-rate", "-5"], r"--sample-rate: '-5' must be a positive finite number",
                 id="sample-rate-negative"),
    pytest.param(["--data", "{f}", "--clip", "i=0"], r"--clip: 'i=0' is not FIELD=LO:HI; write e.g. --clip i=0:",
                 id="clip-form"),
    pytest.param(["--data", "{f}", "--clip", "i=a:b"], r"--clip: 'a:b' \(field 'i'\) is not LO:HI with numbers",
                 id="clip-numbers"),
    pytest.param(["--data", "{f}", "--current", "lots"], r"--current: 'lots' is not a number", id="current-text"),
    pytest.param(["--data", "{f}", "--units", "x"], r"units: 'x' is not NAME=VALUE", id="units-form"),
    pytest.param(["--dataset", "rotary_mr", "--units", "x=mm"], r"--units applies to --data files; .*drop it",
                 id="file-option-with-dataset"),
    pytest.param(["--data", "{f}", "--validate", "{f}"], r"record\(s\) rec are in both --data and --validate",
                 id="validation-not-independent"),
    pytest.param(["--data", "{f}", "--units", "x=cm,i=V", "--on-saturation", "error"],
                 r"saturated sensor: column 'f'", id="on-saturation-error"),
    pytest.param(["--data", "{volts}", "--validate", "{amps}", "--units", "x=cm"],
                 r"the records mix command kinds \(voltage \[V\] in 1 record\(s\), e\.g\. .*volts\.parquet; "
                 r"current \[A\] in 1 record\(s\), e\.g\. .*amps\.csv\)", id="mixed-kinds"),
]


@pytest.mark.parametrize(("argv", "message"), OPTION_ERRORS)
def test_records_from_args_refuses_with_the_fix(tmp_path, argv, message):
    cols, _, _ = _flat_top(_signals())
    f = _write(tmp_path / "rec.csv", cols)
    # a voltage record whose kind comes from its own metadata, next to a current record in SI
    with pytest.warns(SaturationWarning):
        rv = load_record(f, units={"x": "cm", "i": "V"})
    save_record(rv, tmp_path / "volts.parquet")
    amps = _write(tmp_path / "amps.csv", _signals(seed=3))
    paths = {"f": str(f), "amps": str(amps), "volts": str(tmp_path / "volts.parquet")}
    argv = [a.format(**paths) for a in argv]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SaturationWarning)
        with pytest.raises(DataError, match=message):
            records_from_args(DataOptions.from_args(_parser().parse_args(argv)))


def test_saturation_rule_threshold_is_documented():
    """The numbers quoted in the saturation docstring follow from its constants."""
    from sysid.data import saturation as S

    n16 = S.min_run(1e-6, 1.0, FS)  # a 1 Hz test at 3 kHz, finest tolerance
    assert n16 == math.ceil(8 * (2 / math.pi) * 1e-3 * FS) == 16
    depth = 1 - math.cos(math.pi * S.SAFETY * (2 / math.pi) * math.sqrt(1e-4))  # clip depth at N(1e-4)
    assert depth == pytest.approx(0.0128, abs=5e-5)

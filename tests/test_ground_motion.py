"""Ground-motion records (PEER .AT2, CSV), earthquake-like records and their resampling to the loop's interval.

Truth: files written here with known values (the reader must return them, g -> m/s^2 by 9.80665), closed forms
of the envelope, of the Clough-Penzien spectrum and of the linear-interpolation error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from sysid._errors import DataError
from sysid.control.excitation import (
    KT_FIRM_SOIL_FREQUENCY,
    SampledExcitation,
    default_envelope,
    earthquake_like,
    earthquake_suite,
    piecewise_envelope,
    to_excitation,
)
from sysid.data.ground_motion import G, GroundMotion, read_ground_motion

HEADER = ["PEER NGA STRONG MOTION DATABASE RECORD",
          "Test Event 1999-01-01, Station A, 090",
          "ACCELERATION TIME SERIES IN UNITS OF G"]


def write_at2(path, values, dt, *, form="new", per_line=5, npts=None, header=None):
    """A PEER file as the database writes it: %15.7E values, ``per_line`` a line."""
    npts = len(values) if npts is None else npts
    line4 = (f"NPTS= {npts:6d}, DT= {dt:8.4f} SEC" if form == "new" else f"  {npts}    {dt:.4f}    NPTS, DT")
    lines = list(HEADER if header is None else header) + [line4]
    for k in range(0, len(values), per_line):
        lines.append("".join(f"{v:15.7E}" for v in values[k:k + per_line]))
    path.write_text("\n".join(lines) + "\n")
    return np.array([float(f"{v:15.7E}") for v in values])  # the numbers as printed


def write_csv(path, t, a, header="t [s], ag [g]", tfmt="{:.4f}", sep=", "):
    rows = [header] if header is not None else []
    rows += [sep.join([tfmt.format(x), f"{y:.6f}"]) for x, y in zip(t, a, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return np.array([float(f"{y:.6f}") for y in a])


@pytest.fixture
def values():
    return np.random.default_rng(7).normal(0.0, 0.1, 23)  # 23 values: 5 a line leaves a short last line


# ---------------------------------------------------------------------- AT2
@pytest.mark.parametrize("form", ["new", "old"])
def test_at2_read_back_in_si(tmp_path, values, form):
    p = tmp_path / "quake.AT2"
    printed = write_at2(p, values, 0.005, form=form)
    gm = read_ground_motion(p)
    # the same decimal strings times one factor: equal to the last bit (rtol 1e-15 only for the float product)
    np.testing.assert_allclose(gm.ag, printed * G, rtol=1e-15, atol=0)
    assert gm.dt == 0.005 and gm.npts == 23 and gm.name == "quake"
    assert gm.meta["format"] == "at2" and gm.meta["npts"] == 23 and gm.meta["units"]["ag"] == "g"
    assert gm.meta["event"] == HEADER[1]
    assert gm.meta["pga"] == pytest.approx(np.max(np.abs(printed)) * G, rel=1e-15)
    assert gm.meta["pga_g"] == pytest.approx(np.max(np.abs(printed)), rel=1e-14)


def test_at2_time_and_amplitude_scales(tmp_path, values):
    p = tmp_path / "quake.at2"  # the suffix in any case
    printed = write_at2(p, values, 0.01)
    gm = read_ground_motion(p, time_scale=0.5, amplitude_scale=2.0, name="model_1to4")
    assert gm.dt == pytest.approx(0.005, rel=1e-15)  # dt_model = dt * time_scale
    assert gm.meta["dt_original"] == 0.01 and gm.meta["time_scale"] == 0.5
    np.testing.assert_allclose(gm.ag, 2.0 * printed * G, rtol=1e-15)
    assert gm.name == "model_1to4" and gm.pga == pytest.approx(2.0 * np.max(np.abs(printed)) * G, rel=1e-15)
    assert gm.duration == pytest.approx(22 * 0.005)


def test_at2_values_run_together_at_a_minus_sign(tmp_path):
    p = tmp_path / "glued.AT2"
    p.write_text("\n".join(HEADER + ["NPTS=     4, DT=   .0100 SEC", "  .1000000E-01-.2000000E-01-.3000000E-01",
                                      "  .4000000E+00"]))
    np.testing.assert_allclose(read_ground_motion(p).ag, np.array([0.01, -0.02, -0.03, 0.4]) * G, rtol=1e-15)


def test_at2_is_sniffed_from_the_first_line(tmp_path, values):
    p = tmp_path / "quake.txt"
    write_at2(p, values, 0.005)
    assert read_ground_motion(p).meta["format"] == "at2"


def _message(path, **kw):
    with pytest.raises(DataError) as exc:
        read_ground_motion(path, **kw)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg  # one line naming the file
    return msg


def test_at2_bad_header_names_line_4(tmp_path, values):
    p = tmp_path / "quake.AT2"
    write_at2(p, values, 0.005)
    lines = p.read_text().splitlines()
    lines[3] = "POINTS 23 STEP 0.005"
    p.write_text("\n".join(lines))
    msg = _message(p)
    assert "line 4:" in msg and "NPTS" in msg and "PEER" in msg


def test_at2_header_without_units_names_line_3(tmp_path, values):
    p = tmp_path / "quake.AT2"
    write_at2(p, values, 0.005, header=HEADER[:2] + ["ACCELERATION TIME SERIES"])
    assert "line 3:" in _message(p)
    # the unit given by the caller fills the gap
    gm = read_ground_motion(p, units={"ag": "cm/s^2"})
    assert gm.meta["units"]["ag"] == "cm/s^2"


def test_at2_bad_number_names_its_line(tmp_path, values):
    p = tmp_path / "quake.AT2"
    write_at2(p, values, 0.005)
    lines = p.read_text().splitlines()
    lines[6] = lines[6][:15] + "     1.2.3E-01" + lines[6][30:]  # line 7 of the file
    p.write_text("\n".join(lines))
    msg = _message(p)
    assert "line 7:" in msg and "'1.2.3E-01'" in msg


def test_at2_npts_mismatch(tmp_path, values):
    p = tmp_path / "quake.AT2"
    write_at2(p, values, 0.005, npts=30)  # fewer values than NPTS: the last line is named
    msg = _message(p)
    assert "line 9:" in msg and "NPTS = 30" in msg and "23 values" in msg
    write_at2(p, values, 0.005, npts=12)  # more: value 13 is on line 7 (values 11-15)
    msg = _message(p)
    assert "line 7:" in msg and "NPTS = 12" in msg


def test_at2_short_and_empty_files(tmp_path):
    p = tmp_path / "quake.AT2"
    p.write_text("\n".join(HEADER) + "\n")
    assert "line 3:" in _message(p)
    p.write_text("\n \n")
    assert "empty" in _message(p)


def test_unit_conflict_and_bad_scales(tmp_path, values):
    p = tmp_path / "quake.AT2"
    write_at2(p, values, 0.005)
    assert "line 3:" in _message(p, units={"ag": "m/s^2"})  # the file says g
    assert "time_scale" in _message(p, time_scale=0.0)
    assert "amplitude_scale" in _message(p, amplitude_scale=float("nan"))
    assert "only 't'" in _message(p, units={"x": "m"})


# ---------------------------------------------------------------------- CSV
def test_csv_in_g_and_in_si(tmp_path):
    t = np.arange(40) * 0.005
    a = 0.3 * np.sin(2 * np.pi * 2.0 * t)
    p = tmp_path / "rec.csv"
    printed = write_csv(p, t, a, header="time [s], acc [g]")
    gm = read_ground_motion(p)
    np.testing.assert_allclose(gm.ag, printed * G, rtol=1e-15)
    # mean step of stamps printed to 4 decimals of an exact 0.005 grid: within a few ulps
    assert gm.dt == pytest.approx(0.005, rel=1e-12) and gm.meta["units"] == {"t": "s", "ag": "g"}
    # m/s^2 given by the caller, time in ms, no header, semicolons
    p2 = tmp_path / "rec2.csv"
    printed = write_csv(p2, t * 1e3, a, header=None, tfmt="{:.1f}", sep="; ")
    gm2 = read_ground_motion(p2, units={"t": "ms", "ag": "m/s^2"})
    np.testing.assert_allclose(gm2.ag, printed, rtol=0, atol=0)
    assert gm2.dt == pytest.approx(0.005, rel=1e-12)


def test_csv_named_columns_in_any_order(tmp_path):
    t = np.arange(30) * 0.01
    p = tmp_path / "rec.csv"
    rows = ["# a comment", "ag (cm/s^2), other, t"] + [f"{10 * k:.1f}, 9, {x:.2f}" for k, x in enumerate(t)]
    p.write_text("\n".join(rows))
    gm = read_ground_motion(p)
    np.testing.assert_allclose(gm.ag, 0.1 * np.arange(30), rtol=1e-15)  # 10 k cm/s^2 = 0.1 k m/s^2
    assert gm.dt == pytest.approx(0.01, rel=1e-12)


def test_csv_stamps_rounded_to_print_are_uniform(tmp_path):
    # 3004.8 Hz written to 5 decimals: steps of 0.00033 and 0.00034 s are rounding, not gaps
    t = np.arange(300) / 3004.8
    p = tmp_path / "rec.csv"
    write_csv(p, t, np.sin(t), tfmt="{:.5f}")
    gm = read_ground_motion(p)
    # the mean step is off the true one by at most q / (N - 1) = 1e-5 / 299
    assert abs(gm.dt - 1 / 3004.8) <= 1e-5 / 299


def test_csv_gap_names_its_line(tmp_path):
    # sample 20 missing: sample k is on line k + 2 (header = line 1), so the doubled step lands on line 22
    # (sample 21); stamps printed to 4 decimals (quantum 1e-3 here) cannot explain a 5e-3 misstep
    t = np.delete(np.arange(50) * 0.005, 20)
    p = tmp_path / "gap.csv"
    write_csv(p, t, np.cos(t))
    msg = _message(p)
    assert "line 22:" in msg and "not uniform" in msg
    # stamps printed to about their own step (0.00, 0.01, ...): the gap is still found on its line
    t = np.delete(np.arange(50) * 0.01, 30)
    write_csv(p, t, np.cos(t), tfmt="{:.2f}")
    assert "line 32:" in _message(p)
    write_csv(p, np.arange(50) * 0.01, np.ones(50), tfmt="{:.2f}")  # and without one it is uniform
    assert read_ground_motion(p).dt == pytest.approx(0.01, rel=1e-12)


def test_csv_time_not_increasing_names_its_line(tmp_path):
    t = np.arange(30) * 0.005
    t[10] = t[9]
    p = tmp_path / "rep.csv"
    write_csv(p, t, np.cos(t))
    assert "line 12:" in _message(p)


def test_csv_bad_number_names_its_line(tmp_path):
    t = np.arange(30) * 0.005
    p = tmp_path / "bad.csv"
    write_csv(p, t, np.cos(t))
    lines = p.read_text().splitlines()
    lines[5] = "0.0200, abc"
    p.write_text("\n".join(lines))
    msg = _message(p)
    assert "line 6:" in msg and "'abc'" in msg


def test_csv_units_unknown_or_missing(tmp_path):
    t = np.arange(30) * 0.005
    p = tmp_path / "u.csv"
    write_csv(p, t, np.cos(t), header="t [s], ag [furlong/s^2]")
    msg = _message(p)
    assert "line 1:" in msg and "furlong/s^2" in msg and "m/s^2" in msg
    write_csv(p, t, np.cos(t), header="t, ag")
    assert "units={'ag'" in _message(p)  # no unit for the acceleration: say how to give one
    msg = _message(p, units={"ag": "G's"})
    assert "units['ag']" in msg and "G's" in msg
    assert "unknown time unit" in _message(p, units={"t": "hours", "ag": "g"})


# ---------------------------------------------------------------------- to_excitation
def test_to_excitation_resamples_a_sine_within_the_interpolation_bound(tmp_path):
    f, amp, h = 2.0, 1.5, 0.005  # 2 Hz sine of 1.5 m/s^2 sampled at 200 Hz
    t = np.arange(401) * h
    p = tmp_path / "sine.csv"
    write_csv(p, t, amp * np.sin(2 * np.pi * f * t) / G, header="t [s], ag [g]")
    gm = read_ground_motion(p)
    ex = to_excitation(gm, 1e-3)
    assert isinstance(ex, SampledExcitation) and ex.dt == 1e-3 and ex.ag.size == 2001
    assert ex.duration == pytest.approx(gm.duration, abs=1e-12)
    np.testing.assert_array_equal(ex.ag[::5], gm.ag)  # the record's own samples are kept
    # linear interpolation of a function with |f''| <= A w^2 errs by at most A w^2 h^2 / 8 (= 7.4e-4 m/s^2);
    # the printed 6 decimals in g add at most 0.5e-6 g
    bound = amp * (2 * np.pi * f) ** 2 * h**2 / 8 + 0.5e-6 * G
    tt = np.arange(2001) * 1e-3
    err = np.max(np.abs(ex.ag - amp * np.sin(2 * np.pi * f * tt)))
    assert err <= bound
    assert err > 0.5 * bound  # it does interpolate between samples (midpoints of the peaks reach ~the bound)


def test_to_excitation_same_interval_and_tail():
    gm = GroundMotion(name="r", dt=1e-3, ag=np.arange(5.0))
    ex = to_excitation(gm, 1e-3, tail=0.002)
    np.testing.assert_array_equal(ex.ag, [0, 1, 2, 3, 4, 0, 0])
    assert ex.name == "r"
    with pytest.raises(DataError, match="dt_loop"):
        to_excitation(gm, 0.0)


# ---------------------------------------------------------------------- earthquake-like records
def test_earthquake_like_is_reproducible_and_hits_the_pga():
    a = earthquake_like(10.0, seed=3, pga=1.2)
    b = earthquake_like(10.0, seed=3, pga=1.2)
    c = earthquake_like(10.0, seed=4, pga=1.2)
    np.testing.assert_array_equal(a.ag, b.ag)
    assert not np.allclose(a.ag, c.ag)
    for rec in (a, c):
        assert np.max(np.abs(rec.ag)) == pytest.approx(1.2, rel=1e-14)  # one scaling: exact to rounding
    assert a.ag.size == 10001 and a.dt == 1e-3 and a.seed == 3 and a.ag[0] == 0.0  # the envelope starts at 0


def test_envelope_closed_form():
    t1, t2, c = 2.0, 8.0, 0.25
    e = piecewise_envelope([-1.0, 0.0, 1.0, 2.0, 5.0, 8.0, 8.0 + 1 / c], t1, t2, c)
    np.testing.assert_allclose(e, [0, 0, 0.25, 1, 1, 1, math.exp(-1)], rtol=1e-15)
    T = 30.0
    t1, t2, c = default_envelope(T)
    assert piecewise_envelope(T, t1, t2, c) == pytest.approx(0.05, rel=1e-12)  # 5% left at the end
    with pytest.raises(DataError):
        piecewise_envelope(1.0, 3.0, 2.0, 1.0)


def test_earthquake_like_follows_its_envelope():
    T, dt = 20.0, 1e-3
    t1, t2, c = default_envelope(T)  # 2 s, 8 s, ln 20 / 12 s
    recs = np.array([earthquake_like(T, dt, seed=s).ag for s in range(4)])
    t = np.arange(recs.shape[1]) * dt
    ms = np.mean(recs**2, axis=0)

    def window(a, b):
        return float(np.mean(ms[(t >= a) & (t < b)]))

    flat = window(t1, t2)
    # first half of the rise: E[ag^2] / flat = mean of (t/t1)^4 over [0, t1/2] = 1/80; a stationary record
    # gives 1. Bound 4/80: four records of 1 s hold about 4 * 1 s / 0.1 s = 40 independent stretches
    assert window(0, t1 / 2) / flat < 0.05
    # after t2 the mean square decays like exp(-2 c (t - t2)): fitted slope over 1 s windows within 25%
    # (each window's estimate scatters ~15% over four records; the line through 12 windows averages it down)
    edges = np.arange(t2, T, 1.0)
    mids = edges[:-1] + 0.5
    logs = np.log([window(a, a + 1.0) for a in edges[:-1]])
    slope = np.polyfit(mids, logs, 1)[0]
    assert slope == pytest.approx(-2 * c, rel=0.25)


@pytest.mark.parametrize("f_g", [2.0, 6.0])
def test_earthquake_like_spectrum_peaks_near_theory(f_g):
    zeta = 0.3
    dt, T = 2e-3, 64.0
    env = (0.5, T - 0.5, 5.0)  # nearly stationary: the spectrum of the filter itself
    psd = 0.0
    for s in range(4):
        f, p = signal.welch(earthquake_like(T, dt, seed=s, f_g=f_g, zeta_g=zeta, envelope=env).ag, fs=1 / dt,
                            nperseg=4096)
        psd = psd + p
    # closed form: the Kanai-Tajimi peak omega_p = omega_g sqrt(sqrt(1 + 8 zeta^2) - 1) / (2 zeta) (0.930 f_g at
    # zeta = 0.3; the Clough-Penzien high-pass at 0.1 f_g moves it by < 1%)
    w = 2 * np.pi * f
    wg, wf = 2 * np.pi * f_g, 2 * np.pi * 0.1 * f_g
    kt = (wg**4 + 4 * zeta**2 * wg**2 * w**2) / ((wg**2 - w**2) ** 2 + 4 * zeta**2 * wg**2 * w**2)
    cp = w**4 / ((wf**2 - w**2) ** 2 + 4 * zeta**2 * wf**2 * w**2)
    theory = kt * cp
    f_peak = f[np.argmax(theory)]
    assert f_peak == pytest.approx(0.930 * f_g, rel=0.03)  # the closed form, at the 0.12 Hz bin spacing
    # estimate: 4 records x ~60 Welch segments, smoothed over 5 bins (0.6 Hz). The argmax of a broad noisy peak
    # jumps by bins, so the statistic is the centroid of the part above 80% of the maximum, compared with the
    # theory's own; over three sets of four seeds it was within 5%, hence 10%. Another f_g (2 vs 6 Hz) is off 200%
    def centroid(p):
        top = p > 0.8 * p.max()
        return float(np.sum(f[top] * p[top]) / np.sum(p[top]))

    smooth = np.convolve(psd, np.ones(5) / 5, mode="same")
    assert centroid(smooth) == pytest.approx(centroid(theory), rel=0.10)
    # shape over 0.3-2 f_g: estimate / theory constant within 20% (Welch scatter ~4% after averaging)
    band = (f > 0.3 * f_g) & (f < 2 * f_g)
    r = psd[band] / theory[band]
    r_smooth = np.convolve(r, np.ones(9) / 9, mode="valid")
    assert r_smooth.max() / r_smooth.min() < 1.2 ** 2


def test_earthquake_suite_names_and_frequency():
    omega1 = 7.17
    suite = earthquake_suite(omega1, [0.5, 1.0], [0, 1], ratio=2.0, duration=5.0)
    assert [r.name for r in suite] == ["earthquake_pga0.5_seed0", "earthquake_pga0.5_seed1",
                                       "earthquake_pga1_seed0", "earthquake_pga1_seed1"]
    assert [float(np.max(np.abs(r.ag))) for r in suite] == pytest.approx([0.5, 0.5, 1.0, 1.0], rel=1e-14)
    # the ground frequency is ratio * omega1: the same record as earthquake_like at that f_g
    direct = earthquake_like(5.0, seed=1, pga=0.5, f_g=2.0 * omega1 / (2 * np.pi))
    np.testing.assert_array_equal(suite[1].ag, direct.ag)
    assert KT_FIRM_SOIL_FREQUENCY == pytest.approx(15.6 / (2 * np.pi))
    with pytest.raises(DataError, match="f_g"):
        earthquake_like(5.0, f_g=600.0)

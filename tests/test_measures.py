"""Benchmark response measures (sysid.control.response) on responses whose measures are known in closed form."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sysid.control.response import BENCHMARK_KEYS, normalised, response_measures


def _response(n=4000, dt=1e-3, f_cmd=5.0):
    t = np.arange(n) * dt
    # floors 1..3: x_j = j * s(t), so every storey drifts by s(t); s a sine of amplitude 2 mm
    s = 2e-3 * np.sin(2 * np.pi * 2.0 * t)
    x = np.column_stack([s, 2 * s, 3 * s])
    a = np.column_stack([np.cos(2 * np.pi * t), 2 * np.cos(2 * np.pi * t), 0.5 * np.cos(2 * np.pi * t)])
    cmd = 1.0 + np.sign(np.sin(2 * np.pi * f_cmd * t + 0.1))  # a square wave between 0 and 2 A
    return SimpleNamespace(time=t, x=x, a=a, force=10 * np.sin(2 * np.pi * t), damper_x=s, damper_v=np.gradient(s, t),
                           current=cmd)


def test_measures_of_a_known_response():
    r = _response()
    m = response_measures(r, np.array([1.0, 2.0, 3.0]), command_range=(0.0, 2.0), driver_hz=20.0)
    assert m["drift_peak"] == pytest.approx(2e-3, rel=1e-4)  # every storey drifts by s(t)
    assert m["drift_rms"] == pytest.approx(2e-3 / np.sqrt(2), rel=1e-3)
    assert m["acc_peak"] == pytest.approx(2.0) and m["acc_rms"] == pytest.approx(2.0 / np.sqrt(2), rel=1e-3)
    assert m["shear_peak"] == pytest.approx(1 + 4 + 1.5)  # sum m_j a_j amplitude
    assert m["force_peak"] == pytest.approx(10.0, rel=1e-4) and m["stroke_peak"] == pytest.approx(2e-3, rel=1e-4)
    # a 5 Hz square wave crosses the mid level 10 times a second; it jumps by 2 A in one 1 ms sample
    assert m["switch_rate"] == pytest.approx(10.0, rel=0.05)
    assert m["command_rate"] == pytest.approx(2000.0)
    # its power above 20 Hz: the harmonics 5 f (25 Hz) and up hold 1 - (8/pi^2)(1 + 1/9) = 9.9% of a square wave's
    assert m["command_hf"] == pytest.approx(1 - 8 / np.pi ** 2 * (1 + 1 / 9), abs=0.01)


def test_a_smooth_command_has_no_power_above_the_driver_bandwidth_and_j_of_itself_is_one():
    r = _response()
    r.current = 1.0 + np.sin(2 * np.pi * 3.0 * r.time)
    m = response_measures(r, np.ones(3), driver_hz=20.0)
    assert m["command_hf"] < 1e-3
    assert normalised(m, m) == {k: 1.0 for k in BENCHMARK_KEYS}
    window = response_measures(r, np.ones(3), t_from=2.0)
    assert window["drift_peak"] <= m["drift_peak"]

"""Your own damper through the whole chain: known dampers identified from their records, then put in the loop.

Truth: a damper whose parameters we choose (a classic model away from Table 1, and the Spencer et al. 1997
model) generates the records; the closed loop with the fitted card as the plant must respond like the loop
with the true damper. The tolerance, 3% on the top-floor response, is the toolkit's promise for an identified
plant: an identification at the noise floor (force NRMSE about 1% here) moves the response by less than that.
The last test runs the main job on one voltage-commanded 3 kHz record with a real export's defects end to end
(slow).
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import short_protocol

from sysid.control.calibration import calibrate
from sysid.control.controllers import ConstantCurrent, ExactInverseFNS
from sysid.control.excitation import paper_harmonic
from sysid.control.frames import scaled_frame
from sysid.control.plant import Plant, load_plant
from sysid.control.simulate import ClosedLoop, harmonic_scenario
from sysid.fit import main as fit_main
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen
from sysid.networks.inverse import synthetic_records

#: a classic damper that is not Table 1: yield and viscous terms moved by 20-40%, a slower current filter
CLASSIC = dict(aa=5.2, ab=2.8, ac=6.1, ad=-0.5, c0a=14.0, c0b=80.0, eta=60.0, gamma=300.0, beta=520.0, A=1000.0,
               n=1.0)
#: response tolerance of the loop with the fitted plant (module docstring)
RESPONSE_TOL = 0.03


def _records(model, rng_range, fs, seed, noise, name):
    """Broadband motion under a random command from the true model, with force noise of ``noise`` x its RMS."""
    recs = synthetic_records(model, rng_range, fs=fs, stroke=8e-3, velocity=0.08, n_records=2, duration=10.0,
                             seed=seed, name=name)
    rng = np.random.default_rng(seed + 1)
    return [r.__class__(r.t, r.x, r.v, r.f + noise * np.std(r.f) * rng.standard_normal(r.n), r.i, name=r.name)
            for r in recs]


def _write(recs, folder):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in recs:
        p = folder / f"{r.name}.csv"
        pd.DataFrame({"t": r.t, "x": r.x, "v": r.v, "f": r.f, "i": r.i}).to_csv(p, index=False, float_format="%.10g")
        paths.append(str(p))
    return paths


def _x5(plant: Plant, frame, controllers) -> np.ndarray:
    loop = ClosedLoop(frame, plant, dt=1e-3)
    exc = paper_harmonic()
    res = loop.run([harmonic_scenario(c, exc, n_transient=30, n_measure=6) for c in controllers])
    return np.array([r.metrics()["x5"] for r in res])


@pytest.mark.e2e
@pytest.mark.parametrize("kind", ["classic", "spencer"])
def test_loop_with_the_fitted_card_responds_like_the_true_damper(kind, tmp_path):
    truth = ClassicBoucWen(**CLASSIC) if kind == "classic" else SpencerBoucWen.spencer1997()
    rng_range = (0.0, 2.0)
    train = _records(truth, rng_range, 1000.0, seed=3, noise=0.01, name="train")
    val = _records(truth, rng_range, 1000.0, seed=11, noise=0.01, name="val")
    files = _write(train, tmp_path / "train")
    vfiles = _write(val[:1], tmp_path / "val")
    out = tmp_path / "card"
    rc = fit_main(["bouc-wen", "--data", *files, "--validate", *vfiles, "--model", kind, "--budget", "quick",
                   "--seed", "0", "--quiet", "--out", str(out)])
    assert rc == 0
    fitted = load_plant(out)
    true_plant = Plant(truth, rng_range, "A", source="truth")
    # the card's command range is the range of the training records' commands
    assert fitted.command_range == pytest.approx((min(r.i.min() for r in train), max(r.i.max() for r in train)))
    frame, _ = scaled_frame(true_plant)  # the same frame for both plants
    g = calibrate(frame).g_opt_formula
    controllers = [ExactInverseFNS(g=g), ConstantCurrent(current=0.5), ConstantCurrent(current=1.5)]
    x_true, x_fit = _x5(true_plant, frame, controllers), _x5(fitted, frame, controllers)
    assert np.all(np.abs(x_fit / x_true - 1) < RESPONSE_TOL), (x_true, x_fit)


@pytest.mark.slow
@pytest.mark.e2e
def test_main_job_on_one_voltage_record_at_3_khz(tmp_path):
    """The README's own-damper command on one 5 s record with the defects of a real test machine's export: cm,
    V, random displacement, time stamps printed with 5 significant digits at 3004.8 Hz (given with
    --sample-rate), command dips below zero (clipped), a noisy measured velocity (the velocity-noise correction
    is on by default), a classic damper; every stage runs, the loop runs at the record's rate, and every card
    says V. The evaluation stage runs the tests' short protocol (conftest.SHORT_PROTOCOL)."""
    fs = 3004.8
    truth = ClassicBoucWen(**CLASSIC)
    (r,) = synthetic_records(truth, (0.0, 2.0), fs=fs, stroke=8e-3, velocity=0.08, n_records=1, duration=5.0,
                             seed=5)
    rng = np.random.default_rng(0)
    path = tmp_path / "volt.csv"
    volt = r.i + 0.004 * rng.standard_normal(r.n)
    volt[:50] = -0.01  # driver noise below 0 V at the start of the test
    pd.DataFrame({"time": [f"{v:.5g}" for v in r.t], "disp_cm": 100 * r.x,
                  "vel_cm_s": 100 * (r.v + 2e-4 * rng.standard_normal(r.n)),
                  "force": r.f + 0.05 * rng.standard_normal(r.n), "volt": volt}).to_csv(path, index=False)
    out = tmp_path / "run"
    with short_protocol():
        rc = fit_main(["pipeline", "--data", str(path), "--columns", "t=time,x=disp_cm,v=vel_cm_s,f=force,i=volt",
                       "--units", "x=cm,v=cm/s,i=V", "--clip", "i=0:", "--sample-rate", str(fs), "--model",
                       "classic", "--quick", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "closed-loop" / "results.json").read_text())
    assert res["protocol"]["command_unit"] == "V"
    assert res["protocol"]["controller_rate_hz"] == pytest.approx(fs, rel=1e-6)
    assert {"nn_mrc", "nn_mrc_tuned", "exact_inverse_fns", "passive_viscous"} <= set(res["harmonic"])
    tuned = json.loads((out / "tune-loop" / "card.json").read_text())  # the tuning ran at the record's rate
    assert tuned["fs_hz"] == pytest.approx(fs, rel=1e-6) and "other_plant" not in tuned
    inv = json.loads((out / "nn-mrc" / "inverse" / "model" / "card.json").read_text())
    assert inv["fs_hz"] == pytest.approx(fs, rel=1e-6) and inv["units"]["i"] == "V"
    assert inv["plant"]["command_unit"] == "V" and inv["loop_training"]["rounds"]
    bw = json.loads((out / "bouc-wen" / "card.json").read_text())
    clipped = bw["data_rules"]["records"]["volt"]["clipped"]["i"]
    assert clipped["below"] == int((volt < 0).sum())  # every sample below 0 V was clipped and counted
    for split in ("train",):
        assert np.isfinite(bw["metrics"][split]["nrmse"])
    assert "input_noise" in bw["fit"]["joint"]  # the correction ran, applied or not (the card says which)
    assert all(k.endswith("V") for k in bw["parameters"] if "@" in k)
    assert bw["operating_range"]["periodic_records"] == 0
    assert "closed-loop" in (out / "index.md").read_text()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))

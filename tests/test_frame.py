"""The evaluation frame: reference, scaled for the damper, or read from a file (with one-line errors)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from sysid._errors import DataError
from sysid.control import Plant, reference_frame
from sysid.control.excitation import paper_harmonic
from sysid.control.frames import (
    _force_on,
    _stroke_and_force,
    frame_from_file,
    harmonic_case,
    resolve_frame,
    scaled_frame,
)
from sysid.models.bouc_wen import SpencerBoucWen

GOOD = {"masses": [5.0, 5.0, 5.0, 5.0, 5.0], "stiffnesses": [3170.0] * 5, "damping_ratio": 0.005, "damper_storey": 1}


def _write(tmp_path, content) -> str:
    p = tmp_path / "frame.json"
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    return str(p)


def test_a_frame_file_of_the_reference_case_is_the_reference_frame(tmp_path):
    fr = frame_from_file(_write(tmp_path, GOOD))
    ref = reference_frame()
    np.testing.assert_array_equal(fr.masses, ref.masses)
    np.testing.assert_array_equal(fr.stiffnesses, ref.stiffnesses)
    np.testing.assert_allclose(fr.modal().omega, ref.modal().omega, rtol=1e-14)
    # an irregular frame with the damper in storey 2, and the harmonic case moved with its first frequency
    fr2 = frame_from_file(_write(tmp_path, {"masses": [6.0, 5.0, 4.0], "stiffnesses": [6340.0, 6340.0, 3000.0],
                                            "damping_ratio": 0.01, "damper_storey": 2}))
    assert fr2.damper_storey == 2 and fr2.w.tolist() == [-1.0, 1.0, 0.0]
    exc = harmonic_case(fr2, {"kind": "file"})
    assert exc.omega == pytest.approx(paper_harmonic().omega * fr2.modal().omega0 / ref.modal().omega0, rel=1e-12)
    assert exc.amplitude == paper_harmonic().amplitude  # the base acceleration stays


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON (line 1"),
    ([5, 5], "holds a JSON object with keys masses"),
    ({k: v for k, v in GOOD.items() if k != "masses"}, "missing key 'masses': floor masses [kg]"),
    ({**GOOD, "mass": 5.0}, "unknown key 'mass'; a frame file takes masses, stiffnesses"),
    ({**GOOD, "masses": "5"}, "'masses' must be a non-empty list of numbers"),
    ({**GOOD, "masses": [5.0, -1.0, 5.0, 5.0, 5.0]}, "'masses'[1] = -1.0 (storey 2): every entry must be a finite "
                                                   "positive"),
    ({**GOOD, "stiffnesses": [3170.0] * 4}, "'masses' has 5 entries but 'stiffnesses' has 4"),
    ({**GOOD, "masses": [5.0], "stiffnesses": [3170.0]}, "the damper calibration needs at least 2"),
    ({**GOOD, "damping_ratio": 1.5}, "'damping_ratio' = 1.5: give the structural damping ratio of mode 1 in [0, 1)"),
    ({**GOOD, "damper_storey": 7}, "'damper_storey' = 7: give an integer 1..5"),
    ({**GOOD, "damping": "modal"}, "'damping' = 'modal': use 'stiffness' or 'rayleigh'"),
])
def test_bad_frame_files_name_the_key_and_the_fix(tmp_path, content, message):
    path = _write(tmp_path, content)
    with pytest.raises(DataError, match=re.escape(message)) as e:
        frame_from_file(path)
    assert str(e.value).startswith(path) and "\n" not in str(e.value)


def test_missing_frame_file(tmp_path):
    with pytest.raises(DataError, match="no such file; use 'reference', 'scaled' or a JSON frame file"):
        resolve_frame(tmp_path / "nope.json", Plant.table1())


def test_the_loop_refuses_a_frame_of_other_than_five_storeys(tmp_path):
    """A frame file reads with any storey count, but the closed loop's measures are floors 1 and 5 (x1, x5, a1,
    a5): every loop command (evaluate, nn-mrc, tune-loop, the pipeline with --data) goes through resolve_frame,
    which refuses another count in one line that names the file and the fix; a given ShearFrame the same."""
    three = {"masses": [6.0, 5.0, 4.0], "stiffnesses": [6340.0, 6340.0, 3000.0], "damping_ratio": 0.01}
    path = _write(tmp_path, three)
    assert frame_from_file(path).n == 3  # the file itself is valid
    with pytest.raises(DataError, match=r"3 storeys; the closed loop measures floors 1 and 5 .* give 5 masses") as e:
        resolve_frame(path, Plant.table1())
    assert str(e.value).startswith(path) and "\n" not in str(e.value)
    with pytest.raises(DataError, match="the frame given: 3 storeys"):
        resolve_frame(frame_from_file(path), Plant.table1())
    fr, info = resolve_frame(_write(tmp_path, GOOD), Plant.table1())
    assert fr.n == 5 and info["kind"] == "file"


@pytest.mark.e2e
def test_cli_bad_frame_and_damper_are_one_line(tmp_path, capsys):
    """Checked before any network is loaded: one line on stderr, exit 2, nothing written (the frame through a
    real process, the damper in-process)."""
    from sysid.evaluate import main

    bad = _write(tmp_path, {**GOOD, "damper_storey": 0})
    r = subprocess.run([sys.executable, "-m", "sysid.evaluate", "--frame", bad, "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "'damper_storey' = 0" in err, err
    assert main(["--damper", str(tmp_path / "none"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "damper model folder" in err and "does not exist" in err, err
    assert not (tmp_path / "out").exists()


def test_scaled_frame_of_table1_is_the_reference_frame():
    """Table 1 is the damper the reference frame is sized for: the scale is exactly 1."""
    fr, info = scaled_frame(Plant.table1())
    assert info["scale"] == 1.0
    np.testing.assert_array_equal(fr.masses, reference_frame().masses)
    np.testing.assert_array_equal(fr.stiffnesses, reference_frame().stiffnesses)


def test_scaled_frame_sizes_the_frame_for_the_damper():
    """For another damper the frame keeps the reference frequencies and damping ratios, and its optimal viscous
    damper (recomputed on the scaled frame) is the same fraction of the damper's full-command force as on the
    reference case. The fraction is recomputed independently of the scale factor. Tolerances: frequencies are
    scale-invariant up to eigen-solver rounding (1e-12); the exact viscous optimum is the maximiser of a flat
    damping-ratio curve, found to about 1e-7 (1.4e-7 measured between the two frames), hence 1e-6 on the
    stroke and the fraction."""
    plant = Plant(SpencerBoucWen.spencer1997(), (0.0, 2.0), "V", source="spencer1997")
    fr, info = scaled_frame(plant)
    ref = reference_frame()
    assert info["scale"] > 5  # Spencer's 1997 damper is far stronger than Table 1's
    np.testing.assert_allclose(fr.modal().omega, ref.modal().omega, rtol=1e-12)
    np.testing.assert_allclose(fr.modal().damping_ratios, ref.modal().damping_ratios, rtol=1e-9)
    stroke, omega, f_visc = _stroke_and_force(fr)
    assert stroke == pytest.approx(info["stroke_m"], rel=1e-6)  # same response in metres
    assert f_visc / _force_on(plant, stroke, omega) == pytest.approx(info["force_fraction"], rel=1e-6)
    assert harmonic_case(fr, info) == paper_harmonic()  # same frequencies: the paper's case

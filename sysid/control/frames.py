"""The frame of the closed-loop evaluation: the reference case, the reference case sized for the damper, or a file.

``--frame`` of ``python -m sysid.evaluate`` (:func:`resolve_frame`):

``reference``
    The project's reference case (docs/method.md section 5, :func:`~sysid.control.structure.reference_frame`).
``scaled``
    The reference frame with every floor mass and storey stiffness multiplied by one factor ``s``, so its
    natural frequencies, mode shapes and damping ratios are those of the reference frame, sized for the
    plant's damper as the reference frame is for the paper's Table 1 damper. The rule: at the reference
    case's harmonic excitation (docs/method.md section 5: 6.98 rad/s) the optimal viscous damper
    (``c_opt`` exact) of the reference frame strokes ``X_d`` (linear steady state); a damper at full command
    under that stroke and frequency gives the peak force ``F_on``. Then ``s = F_on(plant) / F_on(Table 1)``:
    the optimal viscous force, which scales with ``s`` at the same stroke, is the same fraction
    ``phi = c_opt omega X_d / F_on`` of the plant's full-command force as it is of Table 1's on the
    reference frame (``phi`` is reported; about 0.7). The base excitation stays the paper's (the same
    ground acceleration), so the frame's response in metres is the reference case's for any linear damper
    scaled with it, and for Table 1 ``s = 1`` exactly: ``scaled`` is then the reference frame.
``FILE``
    A JSON object: ``masses`` [kg] and ``stiffnesses`` [N/m] (one per storey, floor 1 first),
    ``damping_ratio`` (structural damping of mode 1, e.g. 0.005), optionally ``damper_storey`` (1-based,
    default 1: between the ground and floor 1), ``damping`` (``"stiffness"``, default, or ``"rayleigh"``) and
    ``rayleigh_modes`` (two 1-based modes, default ``[1, 2]``). Bad files give one-line errors naming the
    key and the fix.

The harmonic case of a frame whose first frequency is not the reference frame's is moved with it: the same
base acceleration at the same ratio to the first frequency (0.974 f1).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.control.calibration import calibrate
from sysid.control.excitation import Harmonic, paper_harmonic
from sysid.control.plant import Plant, plant_mismatch, same_number
from sysid.control.structure import ShearFrame, reference_frame

__all__ = ["FRAME_KEYS", "LOOP_STOREYS", "frame_from_dict", "frame_from_file", "frame_mismatch", "harmonic_case",
           "loop_hint", "loop_mismatch", "resolve_frame", "scaled_frame"]

#: keys of a frame file: name -> (required, what it is)
FRAME_KEYS: dict[str, tuple[bool, str]] = {
    "masses": (True, "floor masses [kg], floor 1 first, e.g. [5, 5, 5, 5, 5]"),
    "stiffnesses": (True, "storey stiffnesses [N/m], storey 1 first, e.g. [3170, 3170, 3170, 3170, 3170]"),
    "damping_ratio": (True, "structural damping ratio of mode 1 [-], e.g. 0.005"),
    "damper_storey": (False, "storey holding the damper, 1-based (1: between the ground and floor 1)"),
    "damping": (False, "'stiffness' (C = a1 K, default) or 'rayleigh'"),
    "rayleigh_modes": (False, "the two 1-based modes given damping_ratio under Rayleigh damping, e.g. [1, 2]"),
}


def _vector(d: dict, key: str, src: str) -> list[float]:
    v = d[key]
    if not isinstance(v, list) or not v:
        raise DataError(f"{src}: '{key}' must be a non-empty list of numbers, one per storey ({FRAME_KEYS[key][1]})")
    for j, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not (math.isfinite(x) and x > 0):
            raise DataError(f"{src}: '{key}'[{j}] = {x!r} (storey {j + 1}): every entry must be a finite positive "
                            f"number ({FRAME_KEYS[key][1]})")
    return [float(x) for x in v]


def frame_from_dict(d: Any, source: str = "<frame>") -> ShearFrame:
    """A :class:`ShearFrame` from the frame-file object (keys: :data:`FRAME_KEYS`).

    Raises
    ------
    DataError
        Naming ``source``, the key and the fix.
    """
    if not isinstance(d, dict):
        raise DataError(f"{source}: a frame file holds a JSON object with keys {', '.join(FRAME_KEYS)}, "
                        f"found {type(d).__name__}")
    unknown = sorted(set(d) - set(FRAME_KEYS))
    if unknown:
        raise DataError(f"{source}: unknown key '{unknown[0]}'; a frame file takes {', '.join(FRAME_KEYS)}")
    for k, (req, what) in FRAME_KEYS.items():
        if req and k not in d:
            raise DataError(f"{source}: missing key '{k}': {what}")
    m = _vector(d, "masses", source)
    k = _vector(d, "stiffnesses", source)
    if len(m) != len(k):
        raise DataError(f"{source}: 'masses' has {len(m)} entries but 'stiffnesses' has {len(k)}; give one floor mass "
                        f"and one storey stiffness per storey")
    if len(m) < 2:
        raise DataError(f"{source}: 'masses' has 1 storey; the damper calibration needs at least 2 (with the damper "
                        f"locked a 1-storey frame has no free degree of freedom)")
    z = d["damping_ratio"]
    if isinstance(z, bool) or not isinstance(z, int | float) or not (math.isfinite(z) and 0 <= z < 1):
        raise DataError(f"{source}: 'damping_ratio' = {z!r}: give the structural damping ratio of mode 1 in [0, 1), "
                        f"e.g. 0.005 for 0.5%")
    ds = d.get("damper_storey", 1)
    if isinstance(ds, bool) or not isinstance(ds, int) or not 1 <= ds <= len(m):
        raise DataError(f"{source}: 'damper_storey' = {ds!r}: give an integer 1..{len(m)} (1 = between the ground and "
                        f"floor 1)")
    damping = d.get("damping", "stiffness")
    if damping not in ("stiffness", "rayleigh"):
        raise DataError(f"{source}: 'damping' = {damping!r}: use 'stiffness' or 'rayleigh'")
    rm = d.get("rayleigh_modes", [1, 2])
    try:
        return ShearFrame(np.array(m), np.array(k), damping_ratio=float(z), damping=damping,
                          rayleigh_modes=tuple(rm) if isinstance(rm, list) else rm, damper_storey=ds)
    except ValueError as exc:
        raise DataError(f"{source}: {exc}") from None


def frame_from_file(path: str | os.PathLike) -> ShearFrame:
    """Read a frame file (module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"--frame {p}: no such file; use 'reference', 'scaled' or a JSON frame file")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); write a JSON "
                        f"object with keys {', '.join(FRAME_KEYS)}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: not readable ({exc})") from None
    return frame_from_dict(d, str(p))


def _stroke_and_force(frame: ShearFrame) -> tuple[float, float, float]:
    """Damper stroke amplitude [m], frequency [rad/s] and force amplitude [N] of the optimal viscous damper
    (exact optimum) in the paper's harmonic case, from the linear steady state."""
    exc = paper_harmonic()
    c = calibrate(frame).c_opt_exact
    om = exc.omega
    w = frame.w
    Z = frame.K() + 1j * om * (frame.C() + c * np.outer(w, w)) - om**2 * frame.M()
    X = np.linalg.solve(Z, -frame.M() @ np.ones(frame.n) * exc.amplitude)
    xd = float(abs(w @ X))
    return xd, om, c * om * xd


def _force_on(plant: Plant, stroke: float, omega: float, dt: float = 1e-3, cycles: int = 6) -> float:
    """Peak |force| [N] over the last cycle of the plant at full command under ``stroke sin(omega t)``."""
    T = 2 * math.pi / omega
    t = np.arange(int(round(cycles * T / dt)) + 1) * dt
    x, v = stroke * np.sin(omega * t), stroke * omega * np.cos(omega * t)
    f = plant.model.force(dt, x, v, plant.on)
    return float(np.abs(f[t >= t[-1] - T]).max())


def scaled_frame(plant: Plant) -> tuple[ShearFrame, dict[str, Any]]:
    """The reference frame sized for ``plant`` (module docstring) and the numbers of the rule."""
    ref = reference_frame()
    xd, om, f_visc = _stroke_and_force(ref)
    f_plant = _force_on(plant, xd, om)
    f_t1 = _force_on(Plant.table1(), xd, om)
    s = f_plant / f_t1
    frame = ShearFrame(ref.masses * s, ref.stiffnesses * s, damping_ratio=ref.damping_ratio, damping=ref.damping,
                       rayleigh_modes=ref.rayleigh_modes, damper_storey=ref.damper_storey)
    info = {
        "kind": "scaled", "scale": s, "force_fraction": f_visc / f_t1,
        "stroke_m": xd, "omega_rad_s": om, "viscous_force_reference_N": f_visc,
        "plant_force_on_N": f_plant, "table1_force_on_N": f_t1,
        "rule": ("reference frame with masses and stiffnesses x scale (same frequencies and damping ratios); scale = "
                 "peak force of the plant at full command / that of the Table 1 damper at 2 A, both under the damper "
                 "stroke and frequency of the reference frame's optimal viscous damper in the paper's harmonic case, "
                 "so the optimal viscous force is the same fraction (force_fraction) of the damper's full-command "
                 "force as on the reference case; the base excitation stays the paper's"),
    }
    return frame, info


#: storeys of the closed loop's frame: its measures are floors 1 and 5 (x1, x5, a1, a5), the paper's frame
LOOP_STOREYS = 5


def resolve_frame(spec: str | os.PathLike | ShearFrame | None, plant: Plant) -> tuple[ShearFrame, dict[str, Any]]:
    """The frame of ``--frame reference|scaled|FILE`` (or a :class:`ShearFrame`) and its description.

    Raises
    ------
    DataError
        For a frame of other than :data:`LOOP_STOREYS` storeys (the loop's measures are those floors').
    """
    if spec is None or str(spec) == "reference":
        return reference_frame(), {"kind": "reference", "rule": "the reference case, docs/method.md section 5"}
    if isinstance(spec, ShearFrame):
        fr, info, where = spec, {"kind": "given", "rule": "a ShearFrame passed to evaluate()"}, "the frame given"
    elif str(spec) == "scaled":
        return scaled_frame(plant)
    else:
        fr, where = frame_from_file(spec), spec
        info = {"kind": "file", "path": str(spec), "rule": "read from a frame file"}
    if fr.n != LOOP_STOREYS:
        raise DataError(f"{where}: {fr.n} storeys; the closed loop measures floors 1 and {LOOP_STOREYS} of a "
                        f"{LOOP_STOREYS}-storey frame (x1, x5, a1, a5): give {LOOP_STOREYS} masses and "
                        f"{LOOP_STOREYS} stiffnesses")
    return fr, info


def frame_mismatch(trained: dict[str, Any], frame: dict[str, Any]) -> str | None:
    """What differs between the frame a controller was built for and ``frame`` (both descriptions of
    :func:`resolve_frame`), in words; ``None`` when they are the same (kind, scale and file)."""
    for k in ("kind", "scale"):
        if not same_number(trained.get(k), frame.get(k)):
            return f"{k} {trained.get(k)}, not {frame.get(k)}"
    a, b = trained.get("path"), frame.get("path")
    if a is not None and b is not None and Path(a).resolve() != Path(b).resolve():
        return f"the file {a}, not {b}"
    return None


def loop_mismatch(card: dict[str, Any], plant: Plant, frame_desc: dict[str, Any]) -> str | None:
    """How the plant and frame a controller's card records (its ``plant`` and ``frame`` fields, as ``nn-mrc`` and
    ``tune-loop`` write them) differ from ``plant`` and ``frame_desc``, in words; ``None`` when they are the
    same or the card records neither (networks trained offline on records)."""
    trained_plant, trained_frame = card.get("plant"), card.get("frame")
    what = []
    if isinstance(trained_plant, dict) and (m := plant_mismatch(trained_plant, plant.to_dict())):
        what.append(f"the networks' plant ({trained_plant.get('description', trained_plant.get('source'))}) is {m}")
    if isinstance(trained_frame, dict) and (m := frame_mismatch(trained_frame, frame_desc)):
        what.append(f"the networks' frame is {m}")
    return "; ".join(what) or None


def loop_hint(card: dict[str, Any]) -> str:
    """The options that give the loop a controller's card was built for: ``--damper SOURCE and its --frame KIND``
    (``?`` where the card does not say)."""
    return (f"--damper {(card.get('plant') or {}).get('source', '?')} and its --frame "
            f"{(card.get('frame') or {}).get('kind', '?')}")


def harmonic_case(frame: ShearFrame, info: dict[str, Any] | None = None) -> Harmonic:
    """The harmonic case on ``frame``: the paper's (6.98 rad/s, 0.392 m/s^2) on a frame with the reference
    frame's frequencies (``reference``, ``scaled``), else the same acceleration at the same ratio to f1."""
    exc = paper_harmonic()
    if (info or {}).get("kind") in ("reference", "scaled"):
        return exc
    ratio = frame.modal().omega0 / reference_frame().modal().omega0
    if abs(ratio - 1.0) < 1e-12:
        return exc
    return Harmonic(amplitude=exc.amplitude, omega=exc.omega * ratio, phase=exc.phase, name="paper_harmonic_moved")

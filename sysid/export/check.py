"""Run exported steps (onnxruntime, the compiled C harness) and the Python step they must reproduce.

The Python references are the code the rest of sysid runs: a network's one-step prediction
(:meth:`sysid.train.NARXRegressor.predict`, what ``python -m sysid.predict`` writes) and, for the NN-MRC
controller, the closed loop itself: :meth:`sysid.control.ClosedLoop.simulate` records the damper motion and
force it fed the controller at every sample and the command it got back, and the exported controller is run
on that recorded motion and force.

Error measures: ``rel_error = max |a - b| / max |b|`` over the compared samples (the error relative to the
output's peak; a per-sample ratio is meaningless where the output passes through zero, e.g. a current of
0 A), and ``max_abs_error = max |a - b|`` in output units.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError, SysidError
from sysid.export.spec import ControllerStep, NetworkStep

__all__ = [
    "FLOAT32_FACTOR",
    "FLOAT32_TARGET",
    "FLOAT64_BOUNDS",
    "bound",
    "closed_loop_record",
    "compile_harness",
    "csv_text",
    "error_stats",
    "find_cc",
    "onnx_controller_run",
    "onnx_network_run",
    "run_c",
    "run_harness",
    "synthetic_record",
]

#: fixed pass bounds of the float64 checks: target -> (measure, bound)
FLOAT64_BOUNDS: dict[str, tuple[str, float]] = {"onnx": ("rel_error", 1e-12), "c": ("max_abs_error", 1e-9)}
#: float32 checks pass at rel_error <= max(FLOAT32_TARGET, FLOAT32_FACTOR * floor), where the floor is the
#: rel_error of a second float32 implementation (:class:`sysid.export.numpy_step.NumpyStep`) on the same
#: record: float32 rounding of the inputs, weights and sums costs that much whatever evaluates the network
#: (it depends on the network's weights and the record), and another summation order may differ from numpy's
#: by a small factor
FLOAT32_TARGET = 1e-6
FLOAT32_FACTOR = 2.0


def bound(target: str, dtype: str, floor: float | None = None) -> tuple[str, float, str]:
    """``(measure, bound, rule)`` of a check (see ``FLOAT64_BOUNDS``, ``FLOAT32_TARGET``, ``FLOAT32_FACTOR``)."""
    if dtype == "float64":
        m, b = FLOAT64_BOUNDS[target]
        return m, b, f"{m} <= {b:g} (float64)"
    if floor is None:
        return "rel_error", FLOAT32_TARGET, f"rel_error <= {FLOAT32_TARGET:g} (float32)"
    b = max(FLOAT32_TARGET, FLOAT32_FACTOR * floor)
    return "rel_error", b, (f"rel_error <= max({FLOAT32_TARGET:g}, {FLOAT32_FACTOR:g} x {floor:.3g}, the rel_error "
                            "of numpy float32 on the same record)")


def error_stats(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """``max_abs_error``, ``rel_error`` (module docstring) and ``n`` of ``a`` against the reference ``b``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = float(np.max(np.abs(a - b))) if a.size else 0.0
    peak = float(np.max(np.abs(b))) if b.size else 0.0
    return {"n": int(a.size), "max_abs_error": d, "rel_error": d / peak if peak > 0 else d}


# ---------------------------------------------------------------------- onnxruntime
def _session(path: str | os.PathLike) -> Any:
    try:
        import onnxruntime as ort
    except ImportError:
        raise DataError("running the ONNX graph needs onnxruntime: pip install -e '.[export]'") from None
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def onnx_network_run(path: str | os.PathLike, step: NetworkStep, U: np.ndarray, y_meas: np.ndarray | None = None,
                     *, dtype: str = "float64") -> np.ndarray:
    """Step an exported network graph over a record (one ``session.run`` per sample).

    Parameters
    ----------
    path : path-like
        The ``.onnx`` file.
    step : NetworkStep
    U : numpy.ndarray, shape (T, n_inputs)
        Inputs in the step's order.
    y_meas : numpy.ndarray, shape (T,), optional
        Measured output, written into the output row after each step (one-step prediction); needed with
        output feedback.
    dtype : {"float64", "float32"}

    Returns
    -------
    numpy.ndarray, shape (T,)
    """
    sess = _session(path)
    dt = np.float32 if dtype == "float32" else np.float64
    U = np.ascontiguousarray(U, dtype=dt)
    state = np.zeros((len(step.rows), step.depth), dtype=dt)
    out = np.empty(U.shape[0])
    for t in range(U.shape[0]):
        y, state = sess.run(None, {"u": U[t], "state": state})
        out[t] = float(y[0])
        if step.feedback:
            state[-1, 0] = y_meas[t]
    return out


def onnx_controller_run(path: str | os.PathLike, step: ControllerStep, U: np.ndarray, *,
                        dtype: str = "float64") -> tuple[np.ndarray, np.ndarray]:
    """Step an exported controller graph over recorded measurements; returns ``(i_cmd, f_des)``."""
    sess = _session(path)
    dt = np.float32 if dtype == "float32" else np.float64
    U = np.ascontiguousarray(U, dtype=dt)
    state = np.zeros((len(step.rows), step.depth), dtype=dt)
    i_cmd, f_des = np.empty(U.shape[0]), np.empty(U.shape[0])
    for t in range(U.shape[0]):
        i, fd, state = sess.run(None, {"u": U[t], "state": state})
        i_cmd[t], f_des[t] = float(i[0]), float(fd[0])
    return i_cmd, f_des


# ---------------------------------------------------------------------- C
def find_cc() -> str | None:
    """The system C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on the PATH; None when there is none."""
    env = os.environ.get("CC")
    if env and shutil.which(env.split()[0]):
        return env
    for c in ("cc", "gcc", "clang"):
        if shutil.which(c):
            return c
    return None


def compile_harness(folder: str | os.PathLike, work: str | os.PathLike, cc: str,
                    extra_flags: Sequence[str] = ()) -> Path:
    """Compile every ``.c`` file of ``folder`` with ``cc -std=c99 -O2 *.c -lm`` into ``work/harness``.

    Raises
    ------
    SysidError
        With the compiler's first error lines when compilation fails.
    """
    folder, work = Path(folder), Path(work)
    srcs = sorted(str(p) for p in folder.glob("*.c"))
    exe = work / "harness"
    cmd = [*cc.split(), "-std=c99", "-O2", *extra_flags, *srcs, "-lm", "-o", str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=folder, timeout=300)
    if r.returncode != 0:
        msg = " | ".join(r.stderr.strip().splitlines()[:3])
        raise SysidError(f"compiling the exported C source failed ({' '.join(cmd[:4])} ...): {msg}")
    return exe


def csv_text(columns: Mapping[str, np.ndarray]) -> str:
    """A CSV record (header row, ``%.17g`` values: every double read back exactly)."""
    names = list(columns)
    cols = [np.asarray(columns[n], np.float64) for n in names]
    lines = [",".join(names)]
    lines += [",".join(f"{v:.17g}" for v in row) for row in zip(*cols, strict=True)]
    return "\n".join(lines) + "\n"


def run_harness(exe: str | os.PathLike, text: str, args: Sequence[str] = ()) -> np.ndarray:
    """Run a compiled harness on a CSV text; returns one float per row (NaN where it printed ``nan``)."""
    r = subprocess.run([str(exe), *args], input=text, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise SysidError(f"the C harness exited with status {r.returncode}: {r.stderr.strip()[:300]}")
    return np.array([float(s) for s in r.stdout.split()], dtype=np.float64)


def run_c(folder: str | os.PathLike, text: str, args: Sequence[str] = (), cc: str | None = None) -> np.ndarray:
    """Compile the C sources of ``folder`` in a temporary folder and run the harness on ``text``."""
    cc = cc or find_cc()
    if cc is None:
        raise SysidError("no C compiler found (cc, gcc or clang, or $CC)")
    with tempfile.TemporaryDirectory(prefix="sysid-export-c-") as work:
        return run_harness(compile_harness(folder, work, cc), text, args)


# ---------------------------------------------------------------------- records
def synthetic_record(model: Any, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A seeded record that sweeps every signal of a network over its training range.

    Each signal is a random-phase multisine (8 components, periods of 50 to 2000 samples) scaled to the
    range its normalisation records: ``centre +- half-range`` for min-max, ``mean +- 2 std`` for standard
    normalisation; a signal read through ``abs`` / ``sgn`` swings symmetrically about zero up to the largest
    value of its magnitude.

    Parameters
    ----------
    model : NARXRegressor
    n : int
        Samples.
    seed : int

    Returns
    -------
    dict of str to numpy.ndarray
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64)
    k = 2.0 if model.normalize == "standard" else 1.0
    out: dict[str, np.ndarray] = {}
    specs = list(model.regressors_)
    for sig in dict.fromkeys([*model.inputs, *(sp.signal for sp in specs)]):
        js = [j for j, sp in enumerate(specs) if sp.signal == sig]
        per = 1.0 / rng.uniform(1 / 2000, 1 / 50, 8)
        m = np.sin(2 * np.pi * t[:, None] / per + rng.uniform(0, 2 * np.pi, 8)).sum(axis=1)
        m /= np.max(np.abs(m))
        j = js[0]
        c, r = float(model.x_shift_[j]), k / float(model.x_scale_[j])
        if specs[j].transform in ("abs", "sgn"):
            out[sig] = (abs(c) + r) * m if specs[j].transform == "abs" else m
        else:
            out[sig] = c + r * m
    if model.output not in out:
        out[model.output] = np.zeros(n)
    return out


def closed_loop_record(controller: Any, *, dt: float = 1e-3, duration: float = 10.0, seed: int = 0,
                       command_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """The closed loop's own controller inputs and commands on a random excitation.

    Simulates the reference frame with the paper's Table 1 MR damper under Kanai-Tajimi ground acceleration
    (``sysid.control.kanai_tajimi``, RMS 0.15 m/s^2, ``seed``) with ``controller``, and returns what the
    controller saw and gave at each sample.

    Parameters
    ----------
    controller : sysid.control.NNMRC
    dt : float
        Controller interval [s].
    duration : float
        [s]; ``round(duration / dt) + 1`` samples.
    seed : int
    command_range : (float, float), optional
        The plant's command range [A] (default: the Table 1 damper's).

    Returns
    -------
    dict
        ``x`` [m], ``v`` [m/s], ``f_meas`` [N] (damper displacement, velocity, force), ``i_cmd`` [A] and
        ``f_des`` [N] (the controller's outputs), and ``description``.
    """
    from sysid.control import ClosedLoop, kanai_tajimi

    loop = ClosedLoop(dt=dt, command_range=command_range)
    ex = kanai_tajimi(duration, dt=dt, seed=seed)
    r = loop.simulate(controller, ex, t_transient=0.0).response
    return {"x": r.damper_x, "v": r.damper_v, "f_meas": r.force, "i_cmd": r.current, "f_des": r.force_des,
            "description": (f"closed-loop NN-MRC simulation (sysid.control.ClosedLoop: reference 5-storey frame, "
                            f"Table 1 MR damper) under Kanai-Tajimi ground acceleration, RMS 0.15 m/s^2, seed {seed}, "
                            f"{duration:g} s at dt = {dt:g} s ({r.current.size} controller steps)")}

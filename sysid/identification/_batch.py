"""Many parameter sets on many records in one parallel launch.

:func:`sysid.models.bouc_wen.simulate_batch` runs one record for a batch of parameter sets. An objective
over R records would launch R parallel regions per evaluation, and each launch has a fixed cost (about
0.1 ms, and several milliseconds under OpenMP's active waiting on a loaded 2-core machine), which dominates
short records: for the 81 rotary_mr records a Jacobian took ~0.4 s, of which ~0.01 s is integration. Here
the (set, record) pairs of a whole evaluation are one ``prange`` over the same compiled integrators
(``_classic_kernel`` / ``_spencer_kernel`` of :mod:`sysid.models.bouc_wen`), scheduled dynamically so
records of different lengths balance.

The wrappers are compiled per process (``cache=False``, about 1 s per model): numba's cache tracks only the
caller's source file, so a cached wrapper could keep a stale copy of the integrator after
``bouc_wen.py`` changes. If the kernels are not importable the module falls back to one
``simulate_batch`` call per record.
"""

from __future__ import annotations

import numpy as np

from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen, simulate_batch

__all__ = ["Pack", "prefer_workqueue", "simulate_records"]

try:  # the integrators are private to the simulator module; fall back if they move
    import numba as nb

    from sysid.models.bouc_wen import _classic_kernel, _spencer_kernel

    @nb.njit(parallel=True, cache=False)
    def _multi(P, dts, X, V, I, off, rk_h, out, spencer):  # pragma: no cover - compiled
        B = P.shape[0]
        R = dts.shape[0]
        for t in nb.prange(B * R):
            b = t % B
            r = t // B
            a0 = off[r]
            a1 = off[r + 1]
            z = np.empty(a1 - a0)
            u = np.empty(a1 - a0)
            if spencer:
                y = np.empty(a1 - a0)
                _spencer_kernel(P[b], dts[r], X[a0:a1], V[a0:a1], I[a0:a1], 0.0, I[a0], rk_h, out[b, a0:a1], z, u, y)
            else:
                _classic_kernel(P[b], dts[r], X[a0:a1], V[a0:a1], I[a0:a1], 0.0, I[a0], rk_h, out[b, a0:a1], z, u)
        return out

    _KERNELS = {ClassicBoucWen: _multi, SpencerBoucWen: _multi}
except ImportError:  # pragma: no cover - depends on the simulator's internals
    _KERNELS = {}


def prefer_workqueue() -> str:
    """For applications (the CLI, benchmarks): use numba's ``workqueue`` threading layer unless the user chose
    one (``NUMBA_THREADING_LAYER``) or parallel threads already run. Returns the layer that will be used.

    The default OpenMP layer keeps its workers spinning after each parallel region; on a 2-core machine
    that costs ~7 ms per launch and slows the LAPACK calls between launches (the trust-region SVD) by ~4x.
    A library does not change this process-wide setting by itself; entry points may.
    """
    import os

    import numba

    try:
        return numba.threading_layer()  # already launched: too late to choose
    except ValueError:
        pass
    if not os.environ.get("NUMBA_THREADING_LAYER"):
        numba.config.THREADING_LAYER = "workqueue"
    return str(numba.config.THREADING_LAYER)


class Pack:
    """Inputs of several records concatenated: displacement, velocity, current, offsets, sample intervals."""

    def __init__(self, dts, xs, vs, iis) -> None:
        self.dts = np.ascontiguousarray(dts, dtype=np.float64)
        self.x = np.ascontiguousarray(np.concatenate(xs), dtype=np.float64)
        self.v = np.ascontiguousarray(np.concatenate(vs), dtype=np.float64)
        self.i = np.ascontiguousarray(np.concatenate(iis), dtype=np.float64)
        self.off = np.r_[0, np.cumsum([len(a) for a in xs])].astype(np.int64)

    @property
    def size(self) -> int:
        """Total number of samples."""
        return int(self.off[-1])


def simulate_records(model_cls: type, P: np.ndarray, pack: Pack, rk_h: float) -> np.ndarray:
    """Forces (B, pack.size) of every parameter set (rows of ``P``) on every packed record."""
    P = np.ascontiguousarray(np.atleast_2d(P), dtype=np.float64)
    out = np.empty((P.shape[0], pack.size))
    kern = _KERNELS.get(model_cls)
    if kern is None:
        for r in range(pack.dts.size):
            a, b = pack.off[r], pack.off[r + 1]
            out[:, a:b] = simulate_batch(model_cls, P, pack.dts[r], pack.x[a:b], pack.v[a:b], pack.i[a:b], rk_h=rk_h)
        return out
    old = nb.set_parallel_chunksize(1)  # dynamic scheduling: records differ in length
    try:
        return kern(P, pack.dts, pack.x, pack.v, pack.i, pack.off, float(rk_h), out, model_cls is SpencerBoucWen)
    finally:
        nb.set_parallel_chunksize(old)

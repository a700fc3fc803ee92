"""ONNX graphs of exported steps, built node by node with :mod:`onnx.helper` (opset 17).

Every graph takes the current measurements ``u`` (1-D, physical units, in the step's input order) and the lag
buffers ``state`` (shape ``(n_rows, depth)``: column ``j`` holds sample ``t - 1 - j`` of each buffered signal;
zeros before the first sample) and returns the output(s) and ``state_out`` (the buffers for the next sample),
so the caller owns the state and a graph run is one controller step. The input and output normalisation are
folded into the first and last layers (:meth:`sysid.export.spec.Net.folded`).

Network graph (:class:`~sysid.export.spec.NetworkStep`): outputs ``y`` (shape (1,)) and ``state_out``. With
output feedback the output row of ``state_out`` holds the prediction (free run); write the measured output
into ``state_out[-1, 0]`` before the next call for one-step prediction.

Controller graph (:class:`~sysid.export.spec.ControllerStep`): outputs ``i_cmd`` [A], ``f_des`` [N] (both
shape (1,)) and ``state_out``; ``i_cmd`` in ``[i_min, i_max]``, ``i_min`` where ``f_des`` is not dissipative.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid.export.spec import ControllerStep, Net, NetworkStep

__all__ = ["OPSET", "build_controller_graph", "build_network_graph"]

#: ONNX operator set of the graphs
OPSET = 17
#: IR version written (the lowest that carries opset 17, for older runtimes)
IR_VERSION = 8


def _onnx():
    try:
        import onnx
        from onnx import helper, numpy_helper
    except ImportError:
        raise DataError("the ONNX export needs the onnx package: pip install -e '.[export]'") from None
    return onnx, helper, numpy_helper


class _Builder:
    """Accumulates nodes and constant tensors with unique names."""

    def __init__(self, dtype: str) -> None:
        self.onnx, self.helper, self.nph = _onnx()
        self.np_dtype = np.float32 if dtype == "float32" else np.float64
        self.elem = self.onnx.TensorProto.FLOAT if dtype == "float32" else self.onnx.TensorProto.DOUBLE
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self._n = 0

    def _name(self, stem: str) -> str:
        self._n += 1
        return f"{stem}_{self._n}"

    def const(self, stem: str, value: Any, dtype: Any = None) -> str:
        arr = np.asarray(value, dtype=self.np_dtype if dtype is None else dtype)
        name = self._name(stem)
        self.inits.append(self.nph.from_array(arr, name))
        return name

    def op(self, op_type: str, inputs: Sequence[str], stem: str | None = None, out: str | None = None,
           **attrs: Any) -> str:
        name = out or self._name(stem or op_type.lower())
        self.nodes.append(self.helper.make_node(op_type, list(inputs), [name], name=f"n_{name}", **attrs))
        return name

    # ---- pieces
    def transforms(self, phi: str, net: Net) -> str:
        for tf, op in (("abs", "Abs"), ("sgn", "Sign")):
            mask = np.array([f.transform == tf for f in net.features])
            if mask.all():
                phi = self.op(op, [phi], f"{net.name}_{tf}")
            elif mask.any():
                t = self.op(op, [phi], f"{net.name}_{tf}")
                phi = self.op("Where", [self.const(f"{net.name}_{tf}_mask", mask, np.bool_), t, phi],
                              f"{net.name}_{tf}ed")
        return phi

    def mlp(self, phi: str, net: Net) -> str:
        """Network on gathered physical inputs -> physical output, shape (1,), clipped."""
        layers, out_folded = net.folded()
        act = {"tanh": "Tanh", "logistic": "Sigmoid", "relu": "Relu", "identity": None}
        h = phi
        last = len(layers) - 1
        for li, (W, b) in enumerate(layers):
            h = self.op("MatMul", [h, self.const(f"{net.name}_W{li}", W.T)], f"{net.name}_mm{li}")
            h = self.op("Add", [h, self.const(f"{net.name}_b{li}", b)], f"{net.name}_a{li}")
            a = act[net.activation] if li < last else act[net.out_activation]
            if a is not None:
                h = self.op(a, [h], f"{net.name}_h{li}")
        if not out_folded:
            h = self.op("Mul", [h, self.const(f"{net.name}_oscale", [net.out_scale])], f"{net.name}_os")
            h = self.op("Add", [h, self.const(f"{net.name}_oshift", [net.out_shift])], f"{net.name}_y")
        if net.clip is not None:
            h = self.clip(h, net.clip[0], net.clip[1], net.name)
        return h

    def clip(self, x: str, lo: float, hi: float, stem: str) -> str:
        return self.op("Clip", [x, self.const(f"{stem}_lo", lo), self.const(f"{stem}_hi", hi)], f"{stem}_clip")

    def column(self, vec: str, n_rows: int) -> str:
        """(n_rows,) -> (n_rows, 1)."""
        return self.op("Reshape", [vec, self.const("col_shape", [n_rows, 1], np.int64)], "col")

    def push(self, cur: str, state: str, n_rows: int, depth: int, out: str | None = None) -> str:
        """``[cur | state]`` (n_rows, depth + 1), or its first ``depth`` columns when ``out`` is given."""
        full = self.op("Concat", [self.column(cur, n_rows), state], "full", axis=1)
        if out is None:
            return full
        return self.op("Slice", [full, self.const("s0", [0], np.int64), self.const("s1", [depth], np.int64),
                                 self.const("sax", [1], np.int64)], out=out)

    def model(self, name: str, inputs: dict[str, list[int]], outputs: dict[str, list[int]], doc: str,
              meta: dict[str, Any]) -> Any:
        """The checked model of the graph built so far; ``inputs`` and ``outputs`` map tensor names to shapes."""
        info = self.helper.make_tensor_value_info
        graph = self.helper.make_graph(self.nodes, name, [info(k, self.elem, v) for k, v in inputs.items()],
                                       [info(k, self.elem, v) for k, v in outputs.items()],
                                       initializer=self.inits, doc_string=doc)
        m = self.helper.make_model(graph, producer_name="sysid.export", opset_imports=[
            self.helper.make_opsetid("", OPSET)])
        m.ir_version = IR_VERSION
        m.doc_string = doc
        for k, v in meta.items():
            e = m.metadata_props.add()
            e.key, e.value = k, v if isinstance(v, str) else json.dumps(v)
        self.onnx.checker.check_model(m, full_check=True)
        return m


def _gather_index(net: Net, depth: int, extra: dict[tuple[int, int], int] | None = None) -> np.ndarray:
    """Flat indices into ``[cur | state]`` (row-major, ``depth + 1`` columns) of each feature."""
    idx = []
    for f in net.features:
        if extra and (f.row, f.delay) in extra:
            idx.append(extra[(f.row, f.delay)])
        else:
            idx.append(f.row * (depth + 1) + f.delay)
    return np.asarray(idx, dtype=np.int64)


def build_network_graph(step: NetworkStep, dtype: str = "float64", meta: dict[str, Any] | None = None) -> Any:
    """ONNX model of a network step (module docstring).

    Parameters
    ----------
    step : NetworkStep
        The network, its inputs and its ring-buffer rows (:class:`sysid.export.spec.NetworkStep`).
    dtype : {"float64", "float32"}
    meta : dict, optional
        Extra ``metadata_props`` (values JSON-encoded unless strings).

    Returns
    -------
    onnx.ModelProto
    """
    b = _Builder(dtype)
    R, D = len(step.rows), step.depth
    n_in = len(step.inputs)
    cur = "u"
    if step.feedback:  # the output row's current value is not known yet (never read at lag 0)
        cur = b.op("Concat", ["u", b.const("zero", [0.0])], "cur", axis=0)
    flat = b.op("Reshape", [b.push(cur, "state", R, D), b.const("flat", [-1], np.int64)], "flat")
    phi = b.op("Gather", [flat, b.const("idx", _gather_index(step.net, D), np.int64)], "phi", axis=0)
    y = b.mlp(b.transforms(phi, step.net), step.net)
    y = b.op("Identity", [y], out="y")
    new_cur = b.op("Concat", ["u", y], "cur_out", axis=0) if step.feedback else cur
    b.push(new_cur, "state", R, D, out="state_out")
    doc = (f"sysid {step.output} network step: u = [{', '.join(step.inputs)}] (current sample), state rows "
           f"[{', '.join(step.rows)}], state[:, j] = sample t-1-j; outputs y = {step.output}(t), state_out.")
    return b.model(step.name, {"u": [n_in], "state": [R, D]}, {"y": [1], "state_out": [R, D]}, doc,
                   {"sysid.inputs": list(step.inputs), "sysid.output": step.output,
                    "sysid.state_rows": list(step.rows), **(meta or {})})


def build_controller_graph(step: ControllerStep, dtype: str = "float64", meta: dict[str, Any] | None = None) -> Any:
    """ONNX model of the NN-MRC controller step (module docstring).

    Parameters
    ----------
    step : ControllerStep
        Both networks, the gain, the command range and the shared rows.
    dtype : {"float64", "float32"}
    meta : dict, optional
        Extra ``metadata_props``.

    Returns
    -------
    onnx.ModelProto
    """
    b = _Builder(dtype)
    R, D, M = len(step.rows), step.depth, len(step.inputs)
    # sources of each row's current value in [u..., 0, f_des, f_ref, i_cmd]
    src = {s: k for k, s in enumerate(step.inputs)}
    src.update({"f_des": M + 1, "f_ref": M + 2, "i_cmd": M + 3})
    pre = [src[r] if r in step.inputs else M for r in step.rows]  # before the networks: internal rows are 0
    post = [src[r] for r in step.rows]
    zero = b.const("zero", [0.0])
    u0 = b.op("Concat", ["u", zero], "u0", axis=0)
    cur1 = b.op("Gather", [u0, b.const("pre", pre, np.int64)], "cur1", axis=0)
    flat = b.op("Reshape", [b.push(cur1, "state", R, D), b.const("flat", [-1], np.int64)], "flat")
    ref_phi = b.op("Gather", [flat, b.const("ref_idx", _gather_index(step.reference, D), np.int64)], "ref_phi",
                   axis=0)
    y_ref = b.mlp(b.transforms(ref_phi, step.reference), step.reference)
    f_des = b.op("Mul", [y_ref, b.const("gain", [step.gain])], out="f_des")
    # the inverse reads f_des at lag 0: the element appended after the flattened buffers
    extra = {}
    row_f = step.row("f_des")
    if row_f is not None:
        extra[(row_f, 0)] = R * (D + 1)
    ext = b.op("Concat", [flat, f_des], "ext", axis=0)
    inv_phi = b.op("Gather", [ext, b.const("inv_idx", _gather_index(step.inverse, D, extra), np.int64)], "inv_phi",
                   axis=0)
    i_net = b.mlp(b.transforms(inv_phi, step.inverse), step.inverse)
    i_lim = b.clip(i_net, step.i_min, step.i_max, "range")
    v = b.op("Gather", ["u", b.const("v_at", [step.inputs.index("v")], np.int64)], "v", axis=0)
    gate = b.op("Less", [b.op("Mul", [f_des, v], "power"), zero], "not_dissipative")
    i_cmd = b.op("Where", [gate, b.const("i_off", [step.i_min]), i_lim], out="i_cmd")
    cur3 = b.op("Gather", [b.op("Concat", [u0, f_des, y_ref, i_cmd], "u_all", axis=0),
                           b.const("post", post, np.int64)], "cur3", axis=0)
    b.push(cur3, "state", R, D, out="state_out")
    doc = (f"sysid NN-MRC controller step: u = [{', '.join(step.inputs)}] (current sample), state rows "
           f"[{', '.join(step.rows)}], state[:, j] = sample t-1-j; outputs i_cmd [A], f_des [N], state_out.")
    return b.model(step.name, {"u": [M], "state": [R, D]}, {"i_cmd": [1], "f_des": [1], "state_out": [R, D]}, doc,
                   {"sysid.inputs": list(step.inputs), "sysid.outputs": ["i_cmd", "f_des"],
                    "sysid.state_rows": list(step.rows), **(meta or {})})

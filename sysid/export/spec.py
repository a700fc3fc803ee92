"""What an exported step computes, independent of the target (ONNX graph or C source).

An exported network or controller is a *step*: at each sample it takes the current measurements, writes them
into lag buffers (one row per buffered signal), gathers the network inputs ``transform(row[t - delay])`` from
the buffers, evaluates the MLP(s) and returns the output; the buffers are its only state. Samples before the
first step are zero (the state starts at zero, as the closed loop starts at rest).

Each network is kept in the arithmetic form of the closed-loop kernel (:func:`sysid.control.policy._mlp_eval`)::

    z_j = phi_j * scale_j - shift_j                    input normalisation (shift = x_shift * x_scale)
    h   = act(W_l h + b_l)  for the hidden layers       W_l shape (out, in), accumulated from b_l in input order
    y   = out_act(W_L h + b_L) * out_scale + out_shift  output denormalisation (out_scale = 1 / y_scale)
    y   = min(max(y, lo), hi)                           when the network has a clip

so the C source repeats the closed loop's operations one for one; :meth:`Net.folded` gives the same network
with the normalisation folded into the first and last layers (the ONNX graph's form).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid._errors import DataError, SysidError
from sysid.control import kernel_layout as KL
from sysid.models.activations import ACTIVATIONS, canonical

__all__ = ["ControllerStep", "Feature", "Net", "NetworkStep", "controller_step", "network_step"]

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

# closed-loop kernel history rows (sysid.control.kernel_layout CH_*) -> buffer-row names of the controller
_CHANNEL_NAMES = {KL.CH_X: "x", KL.CH_V: "v", KL.CH_F: "f_des", KL.CH_FMEAS: "f_meas", KL.CH_SELF_INV: "i_cmd",
                  KL.CH_SELF_REF: "f_ref"}
_MEASURED = (KL.CH_X, KL.CH_V, KL.CH_FMEAS)  # the controller's inputs, in this order
_UNITS = {"x": "m", "v": "m/s", "f_meas": "N", "f_des": "N", "i_cmd": "A", "f_ref": "m (force / gain)"}


@dataclass(frozen=True)
class Feature:
    """One network input: ``transform(buffer[row][t - delay])``.

    Attributes
    ----------
    row : int
        Buffer row (index into the step's ``rows``).
    delay : int
        Delay in samples of the step's sample interval.
    transform : {None, "abs", "sgn"}
    label : str
        Human-readable name, e.g. ``"abs(v)[t-2]"``.
    """

    row: int
    delay: int
    transform: str | None
    label: str


@dataclass(frozen=True)
class Net:
    """A feed-forward network with its normalisation, clip and lagged inputs.

    Attributes
    ----------
    name : str
        C identifier fragment (``net``, ``ref``, ``inv``).
    layers : tuple of (W, b)
        Weights on normalised data, ``W`` of shape (out, in), float64.
    activation, out_activation : str
        Hidden and output activations (``tanh``, ``logistic``, ``relu``, ``identity``).
    scale, shift : numpy.ndarray, shape (n_features,)
        Input normalisation ``z = phi * scale - shift``.
    out_scale, out_shift : float
        Output denormalisation ``y = o * out_scale + out_shift``.
    clip : (float, float) or None
        Output bounds (infinite bounds are dropped).
    features : tuple of Feature
    """

    name: str
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    activation: str
    out_activation: str
    scale: np.ndarray
    shift: np.ndarray
    out_scale: float
    out_shift: float
    clip: tuple[float, float] | None
    features: tuple[Feature, ...]

    @property
    def sizes(self) -> list[int]:
        """Layer widths ``[n_features, h1, ..., 1]``."""
        return [int(self.layers[0][0].shape[1]), *(int(W.shape[0]) for W, _ in self.layers)]

    @property
    def n_weights(self) -> int:
        """Number of weights and biases."""
        return int(sum(W.size + b.size for W, b in self.layers))

    def folded(self) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
        """Layers with the normalisation folded in (physical inputs; physical outputs where possible).

        Returns
        -------
        layers : list of (W, b)
            ``W0' = W0 * scale``, ``b0' = b0 - W0 @ shift``; with an identity output activation also
            ``WL' = WL * out_scale``, ``bL' = bL * out_scale + out_shift``.
        output_folded : bool
            False when the output activation is not the identity: the caller applies
            ``y = out_act(o) * out_scale + out_shift`` itself.
        """
        layers = [(W.astype(np.float64).copy(), b.astype(np.float64).copy()) for W, b in self.layers]
        W0, b0 = layers[0]
        layers[0] = (W0 * self.scale[None, :], b0 - W0 @ self.shift)
        if self.out_activation != "identity":
            return layers, False
        WL, bL = layers[-1]
        layers[-1] = (WL * self.out_scale, bL * self.out_scale + self.out_shift)
        return layers, True

    def describe(self) -> str:
        """One line: architecture and inputs."""
        sizes = "-".join(str(s) for s in self.sizes)
        return f"MLP {sizes} ({self.activation}), inputs {', '.join(f.label for f in self.features)}"


@dataclass(frozen=True)
class NetworkStep:
    """One NARX network as a step (:class:`sysid.train.NARXRegressor` semantics).

    Input ``k`` is written to buffer row ``k``; with output feedback the last row holds the network's own
    past outputs (free run), which the caller may overwrite with measured outputs (one-step prediction).

    Attributes
    ----------
    name : str
        C identifier prefix of the exported code.
    inputs : tuple of str
        Input signals, in the order the step takes them.
    output : str
    rows : tuple of str
        Buffered signals: the inputs, then the output when it is fed back.
    feedback : bool
        Whether the output's past values are network inputs.
    depth : int
        Past samples kept per row (the largest delay, at least 1).
    max_delay : int
        Largest delay; outputs are complete regressions from sample ``max_delay`` on.
    net : Net
    units : dict of str to str
    """

    name: str
    inputs: tuple[str, ...]
    output: str
    rows: tuple[str, ...]
    feedback: bool
    depth: int
    max_delay: int
    net: Net
    units: dict[str, str]


@dataclass(frozen=True)
class ControllerStep:
    """The NN-MRC controller step (:class:`sysid.control.NNMRC` in the closed-loop kernel).

    At sample ``k``: write the measurements, ``f_des = g * NN_ref``, ``i = clip(NN_inv, clip)``, then
    ``i = min(max(i, i_min), i_max)`` and ``i = i_min`` where ``f_des * v < 0`` (not dissipative); ``f_des``,
    the reference output and ``i`` are written to their rows for the next samples.

    Attributes
    ----------
    name : str
    inputs : tuple of str
        Measured signals the step takes, in order (from ``x`` [m], ``v`` [m/s], ``f_meas`` [N]).
    rows : tuple of str
        Buffered signals (``x``, ``v``, ``f_des``, ``f_meas``, ``i_cmd``, ``f_ref``: the ones the networks read).
    depth, max_delay : int
    reference, inverse : Net
    gain : float
        F+NS gain ``g`` [N/m].
    i_min, i_max : float
        Command range [A]: the plant's "off" level (0 A for the MR damper) and the current limit.
    dt : float
        Controller interval [s].
    force_history : str or None
        What the inverse network's past force lags read (``"desired"`` / ``"measured"``).
    """

    name: str
    inputs: tuple[str, ...]
    rows: tuple[str, ...]
    depth: int
    max_delay: int
    reference: Net
    inverse: Net
    gain: float
    i_min: float
    i_max: float
    dt: float
    force_history: str | None

    def row(self, signal: str) -> int | None:
        """Buffer row of a signal, or None when no network reads it."""
        return self.rows.index(signal) if signal in self.rows else None

    @property
    def units(self) -> dict[str, str]:
        """Unit of every input, row and output."""
        return dict(_UNITS)


def check_name(name: str) -> str:
    """A C identifier prefix, or a :class:`DataError` saying what is allowed."""
    if not _IDENT.match(name or "") or len(name) > 40:
        raise DataError(f"--name {name!r} is not a C identifier (letters, digits, '_', not starting with a digit, "
                        "at most 40 characters); e.g. --name sysid_inverse")
    return name


def _label(signal: str, transform: str | None, delay: int) -> str:
    s = f"{transform}({signal})" if transform else signal
    return f"{s}[t]" if delay == 0 else f"{s}[t-{delay}]"


def _check_act(owner: str, act: str) -> str:
    try:
        return canonical(str(act).lower())
    except SysidError:
        raise DataError(f"{owner}: activation {act!r} cannot be exported; supported: "
                        f"{', '.join(ACTIVATIONS)}") from None


def _clip(lo: float, hi: float) -> tuple[float, float] | None:
    if math.isinf(lo) and math.isinf(hi):
        return None
    return float(lo), float(hi)


def network_step(model: Any, *, name: str) -> NetworkStep:
    """The step of a fitted :class:`sysid.train.NARXRegressor`.

    Parameters
    ----------
    model : NARXRegressor
        A fitted (or loaded) model.
    name : str
        C identifier prefix.

    Returns
    -------
    NetworkStep
    """
    check_name(name)
    specs = list(model.regressors_)
    fb = any(sp.signal == model.output for sp in specs)
    rows = tuple(dict.fromkeys([*model.inputs, *([model.output] if fb else [])]))
    for sp in specs:
        if sp.signal not in rows:
            raise DataError(f"regressor {sp.name} reads {sp.signal!r}, which is neither an input nor the output")
    feats = tuple(Feature(rows.index(sp.signal), int(sp.shift), sp.transform,
                          _label(sp.signal, sp.transform, int(sp.shift))) for sp in specs)
    x_shift = np.asarray(model.x_shift_, dtype=np.float64)
    x_scale = np.asarray(model.x_scale_, dtype=np.float64)
    clip = None if model.clip is None else (float(model.clip[0]), float(model.clip[1]))
    net = Net(
        name="net",
        layers=tuple((np.asarray(W, np.float64), np.asarray(b, np.float64)) for W, b in model.weights_),
        activation=_check_act("network", model.activation), out_activation="identity",
        scale=x_scale.copy(), shift=x_shift * x_scale,
        out_scale=1.0 / float(np.ravel(model.y_scale_)[0]), out_shift=float(np.ravel(model.y_shift_)[0]),
        clip=clip, features=feats,
    )
    if net.sizes[-1] != 1:
        raise DataError(f"the network has {net.sizes[-1]} outputs; an exported step has one")
    m = int(model.max_shift_)
    return NetworkStep(name=name, inputs=tuple(model.inputs), output=model.output, rows=rows, feedback=fb,
                       depth=max(m, 1), max_delay=m, net=net, units=dict(model.units or {}))


def _policy_net(policy: Any, dt: float, self_channel: int, short: str,
                rows_of: Mapping[int, int]) -> Net:
    packed = policy.pack(dt, self_channel)
    feats = []
    for j, f in enumerate(policy.features):
        ch, d = int(packed.chan[j]), int(packed.delay[j])
        feats.append(Feature(rows_of[ch], d, f.transform, _label(_CHANNEL_NAMES[ch], f.transform, d)))
    misc = packed.misc
    return Net(
        name=short,
        layers=tuple((np.asarray(W, np.float64), np.asarray(b, np.float64)) for W, b in policy.layers),
        activation=_check_act(policy.name, policy.activation),
        out_activation=_check_act(policy.name, policy.output_activation),
        scale=np.asarray(packed.scale, np.float64).copy(), shift=np.asarray(packed.shift, np.float64).copy(),
        out_scale=float(misc[KL.M_YSCALE_INV]), out_shift=float(misc[KL.M_YSHIFT]),
        clip=_clip(float(misc[KL.M_LO]), float(misc[KL.M_HI])),
        features=tuple(feats),
    )


def controller_step(reference: Any, inverse: Any, *, gain: float, i_max: float, dt: float, name: str,
                    i_min: float = 0.0) -> ControllerStep:
    """The NN-MRC step of two :class:`sysid.control.MLPPolicy` networks, as the closed loop runs it.

    Parameters
    ----------
    reference, inverse : MLPPolicy
        Reference network ``(x, v lags) -> f_ref / g`` and inverse network (its force history already
        applied, e.g. by :func:`sysid.artefacts.load_policy`).
    gain : float
        ``g`` [N/m].
    i_max : float
        Current limit [A].
    dt : float
        Controller interval [s].
    name : str
        C identifier prefix.
    i_min : float
        The command's "off" level [A] (clip floor, and the command where ``f_des`` is not dissipative).

    Returns
    -------
    ControllerStep
    """
    from sysid.control.policy import policy_force_history

    check_name(name)
    for what, v in (("gain", gain), ("i_max", i_max), ("dt", dt)):
        if not (math.isfinite(float(v)) and float(v) > 0):
            raise DataError(f"--{what.replace('_', '-')} = {v!r}: must be finite and positive")
    if not (math.isfinite(float(i_min)) and 0 <= float(i_min) < float(i_max)):
        raise DataError(f"command range [{i_min!r}, {i_max!r}] A: need 0 <= i_min < i_max")
    pr, pi = reference.pack(dt, KL.CH_SELF_REF), inverse.pack(dt, KL.CH_SELF_INV)
    for j, (c, d) in enumerate(zip(pr.chan, pr.delay, strict=True)):
        if int(c) == KL.CH_F and int(d) == 0:
            raise DataError(f"reference network feature {j} reads the desired force at lag 0, which the reference "
                            "network itself produces; it cannot be exported (retrain it on x and v)")
    used = sorted({int(c) for c in pr.chan} | {int(c) for c in pi.chan})
    rows_of = {c: k for k, c in enumerate(used)}
    ref = _policy_net(reference, dt, KL.CH_SELF_REF, "ref", rows_of)
    inv = _policy_net(inverse, dt, KL.CH_SELF_INV, "inv", rows_of)
    for net in (ref, inv):
        if net.sizes[-1] != 1:
            raise DataError(f"the {net.name} network has {net.sizes[-1]} outputs; a policy has one")
    inputs = tuple(_CHANNEL_NAMES[c] for c in _MEASURED if c in used or c == KL.CH_V)
    m = max(int(pr.delay.max()), int(pi.delay.max()))
    return ControllerStep(name=name, inputs=inputs, rows=tuple(_CHANNEL_NAMES[c] for c in used), depth=max(m, 1),
                          max_delay=m, reference=ref, inverse=inv, gain=float(gain), i_min=float(i_min),
                          i_max=float(i_max), dt=float(dt), force_history=policy_force_history(inverse))


def feature_table(net: Net, rows: Sequence[str]) -> list[dict[str, Any]]:
    """Plain-data description of a network's inputs, for the export card."""
    return [{"input": j, "signal": rows[f.row], "delay_samples": f.delay, "transform": f.transform,
             "name": f.label} for j, f in enumerate(net.features)]

"""Load any model folder the toolkit writes, by the ``format`` field of its model file (no import strings).

A model folder holds ``card.json`` (what it is, how it was made, its metrics) and one model file whose
``format`` field says how to read it:

=====================  =====================  ============================================================
model file             ``format``             what it is, and what loads it
=====================  =====================  ============================================================
``parameters.json``    ``sysid.bouc-wen/1``   a Bouc-Wen damper model (``python -m sysid.fit bouc-wen``):
                                              :func:`load_bouc_wen` returns the simulator
``config.json``        ``sysid.NARXRegressor`` a NARX network (``python -m sysid.fit narx|inverse|reference``,
                                              ``tune``) with ``weights.npz``: :func:`load_network`
``policy.json``        ``sysid.MLPPolicy/1``  a controller policy (a network as plain arrays, from any tool):
                                              :func:`load_policy`
=====================  =====================  ============================================================

:func:`load` reads whichever the folder holds and returns an :class:`Artefact`. :func:`load_policy` turns a
network folder into the closed loop's :class:`~sysid.control.policy.MLPPolicy`, with the force history its
card records (``closed_loop.force_history``). Nothing here executes code from a file: JSON and ``.npz``
arrays only (``numpy.load(allow_pickle=False)``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid._errors import SysidError
from sysid.formats import MODEL_FILES, _read_json, card_of, format_of

__all__ = ["Artefact", "MODEL_FILES", "card_of", "format_of", "load", "load_bouc_wen", "load_damper",
           "load_network", "load_policy"]

@dataclass(frozen=True)
class Artefact:
    """A loaded model folder.

    Attributes
    ----------
    kind : {"bouc-wen", "network", "policy"}
        What the folder holds.
    model : object
        The simulator (:class:`~sysid.models.bouc_wen.ClassicBoucWen`, ``SpencerBoucWen`` or a per-current
        model), the :class:`~sysid.train.NARXRegressor`, or the :class:`~sysid.control.policy.MLPPolicy`.
    card : dict
        ``card.json`` (empty when the folder has none, e.g. a bare exported policy).
    path : Path
        The folder.
    """

    kind: str
    model: Any
    card: dict[str, Any] = field(default_factory=dict)
    path: Path = Path(".")


def load(folder: str | os.PathLike, *, role: str = "model") -> Artefact:
    """Load a model folder by the ``format`` of its model file (see the module docstring)."""
    kind, f = format_of(folder, role=role)
    card = card_of(folder)
    if kind == "bouc-wen":
        from sysid.identification.bouc_wen_card import BoucWenCard

        model: Any = BoucWenCard.read(f.parent).simulator()
    elif kind == "network":
        from sysid.train import NARXRegressor

        model = NARXRegressor.load(f.parent)
    else:
        from sysid.control.policy import policy_from_dict

        d = _read_json(f, role)
        model = policy_from_dict(d, name=d.get("name", role))
    return Artefact(kind, model, card, Path(folder))


def _expect(art: Artefact, kinds: tuple[str, ...], role: str) -> Artefact:
    if art.kind not in kinds:
        raise SysidError(f"{art.path}: holds a {art.kind} model, not a {role} ({' or '.join(kinds)}); pass the "
                         f"folder of the {role}")
    return art


def load_bouc_wen(folder: str | os.PathLike) -> Any:
    """The Bouc-Wen simulator stored in a folder written by ``python -m sysid.fit bouc-wen``."""
    return _expect(load(folder, role="damper"), ("bouc-wen",), "Bouc-Wen damper model").model


def load_damper(spec: str | os.PathLike) -> tuple[Any, str]:
    """A damper model and its description: ``"table1"`` (the paper's Table 1) or a Bouc-Wen model folder."""
    if str(spec) == "table1":
        from sysid.models.bouc_wen import ClassicBoucWen

        return ClassicBoucWen.table1(), "paper Table 1"
    return load_bouc_wen(spec), f"fitted Bouc-Wen model in {spec}"


def load_network(folder: str | os.PathLike) -> tuple[Any, dict[str, Any]]:
    """A NARX network folder (``python -m sysid.fit narx|inverse|reference|tune``): the model and its card."""
    art = _expect(load(folder, role="network"), ("network",), "network")
    return art.model, art.card


def load_policy(folder: str | os.PathLike, *, role: str = "model") -> Any:
    """The network of a model folder as the closed loop's :class:`~sysid.control.policy.MLPPolicy`.

    A ``policy.json`` folder is read as it is. A network folder is converted by
    :func:`~sysid.control.policy.policy_from_narx`; an inverse network's past force lags then read the force
    history its card records (``closed_loop.force_history``: ``"desired"`` or ``"measured"``).
    """
    from sysid.control.policy import FORCE_HISTORIES, policy_from_narx, with_force_history

    art = _expect(load(folder, role=role), ("network", "policy"), f"{role} network")
    if art.kind == "policy":
        return art.model
    fs = art.card.get("fs_hz")  # the rate the network's lags are counted at (cards before it: 1 kHz)
    pol = policy_from_narx(art.model, name=role, **({"dt": 1.0 / float(fs)} if fs else {}))
    if any(f.signal == "f" for f in pol.features) and pol.output != "f":
        h = (art.card.get("closed_loop") or {}).get("force_history", "desired")
        if h not in FORCE_HISTORIES:
            raise SysidError(f"{art.path / 'card.json'}: closed_loop.force_history is {h!r}; expected one of "
                             f"{list(FORCE_HISTORIES)}")
        pol = with_force_history(pol, h)
    return pol

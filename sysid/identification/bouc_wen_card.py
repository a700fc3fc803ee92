"""The Bouc-Wen card: one owner for a fitted damper folder (``parameters.json`` + ``card.json``).

``python -m sysid.fit bouc-wen`` writes a folder with the simulator (``parameters.json``, format
:data:`FORMAT`) and its model card (``card.json``: the fit parameters with standard errors and bounds, the
correlation matrix, the operating range, the estimator's options). Everything that reads such a folder asks a
:class:`BoucWenCard` (the closed loop's plant, the mismatch draws, the fitter's ``load``, the grey-box NARX,
``predict``, :mod:`sysid.artefacts`); :meth:`BoucWenCard.read` parses each file once per content (a folder read
again unchanged is served from memory).

What a card answers: the simulator (:meth:`~BoucWenCard.simulator`), model class and mode, the command range and
unit, the sample intervals of the records, the operating envelope the fit saw (stroke, velocity, force,
command), the parameterisation and covariance for mismatch draws (:meth:`~BoucWenCard.covariance`,
:class:`CardCovariance`) and the sha256 of the model file.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid._errors import DataError
from sysid._io import read_json_object
from sysid.identification.parameterisation import (
    CLASSIC_A_REF,
    FitParameter,
    Parameterisation,
    chebyshev_nodes,
    from_normal_form,
    normal_form,
)
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["FORMAT", "SIMULATOR_PARAMETER", "BoucWenCard", "CardCovariance", "PerCurrentModel", "card_covariance",
           "decode", "encode", "load_model"]

#: ``format`` of ``parameters.json``
FORMAT = "sysid.bouc-wen/1"
#: the ``description`` with which the card's parameter table lists a simulator parameter that no fit parameter
#: represents (``A`` of the normalised classic form): written by :mod:`sysid.identification.card`, read here
SIMULATOR_PARAMETER = "simulator parameter"
#: currents closer than this are one level [command unit]
LEVEL_TOL = 1e-6

_CLASSES = {"ClassicBoucWen": ClassicBoucWen, "SpencerBoucWen": SpencerBoucWen}
_NODE = re.compile(r"^(Fy|c0|c1)@([-+0-9.eE]+)(m?[AV])$")  # the node and the command's unit
_UNITS = {"A": "A", "V": "V", "mA": "mA", "mV": "mV", "current": "A", "voltage": "V"}
_FIX = "rewrite it with `python -m sysid.fit bouc-wen`"


def encode(d: dict[str, float]) -> dict[str, Any]:
    """Simulator parameters as JSON (infinities as the strings ``'inf'`` / ``'-inf'``)."""
    return {k: (float(v) if np.isfinite(v) else ("inf" if v > 0 else "-inf")) for k, v in d.items()}


def decode(d: dict[str, Any]) -> dict[str, float]:
    """The inverse of :func:`encode` (None also reads as infinity)."""
    return {k: float(v) if v is not None else float("inf") for k, v in d.items()}


class PerCurrentModel:
    """Constant-current models identified per current level, interpolated in between.

    Between levels the scale-free parameters (:func:`~sysid.identification.parameterisation.normal_form`: yield
    force, viscous coefficients, kz, q ...) are interpolated linearly in the current; outside the range of
    levels the nearest level is used. Only constant-current records can be simulated.
    """

    def __init__(self, model_cls: type, levels: Sequence[float], models: Sequence[Any]) -> None:
        order = np.argsort(levels)
        self.model_cls = model_cls
        self.levels = [float(levels[k]) for k in order]
        self.models = [models[k] for k in order]
        self._nf = [normal_form(m) for m in self.models]

    def at(self, current: float):
        """The constant-current simulator at ``current`` [command unit]."""
        u = float(current)
        for lev, m in zip(self.levels, self.models, strict=True):
            if abs(lev - u) <= LEVEL_TOL:
                return m
        if u <= self.levels[0]:
            return self.models[0]
        if u >= self.levels[-1]:
            return self.models[-1]
        k = int(np.searchsorted(self.levels, u)) - 1
        a, b = self.levels[k], self.levels[k + 1]
        t = (u - a) / (b - a)
        nf = {key: (1 - t) * self._nf[k][key] + t * self._nf[k + 1][key] if np.isfinite(self._nf[k][key])
              else self._nf[k][key] for key in self._nf[k]}
        return from_normal_form(self.model_cls, nf)

    def simulate(self, dt: float, x, v, i, **kw):
        """Simulate a constant-current record (see :meth:`ClassicBoucWen.simulate`)."""
        i = np.broadcast_to(np.asarray(i, dtype=float), np.shape(x))
        if np.ptp(i) > LEVEL_TOL:
            raise DataError("a per-current model simulates constant-current records only (this one varies "
                            f"from {i.min():.4g} to {i.max():.4g} A); fit with mode='joint' for variable current")
        return self.at(float(i[0])).simulate(dt, x, v, i, **kw)

    def force(self, dt: float, x, v, i, **kw) -> np.ndarray:
        """Damper force [N] of a constant-current record."""
        return self.simulate(dt, x, v, i, **kw).force



def _num(v: Any) -> float:
    """A card number: None and 'inf' strings decoded."""
    if v is None:
        return math.nan
    if isinstance(v, str):
        return float(v)  # 'inf', '-inf', 'nan'
    return float(v)


def _nodes(names: list[str], prefix: str, lo_hi: tuple[float, float] | None, src: Path) -> np.ndarray:
    """The current nodes of the ``prefix`` node parameters, in their column order (Chebyshev-Lobatto, as fitted)."""
    labels = [m.group(2) for n in names if (m := _NODE.match(n)) and m.group(1) == prefix]
    if not labels:
        return np.array([0.0])  # a single constant parameter named by the prefix
    parsed = np.array([float(s) for s in labels])
    lo, hi = (float(parsed.min()), float(parsed.max())) if lo_hi is None else lo_hi
    cheb = chebyshev_nodes(lo, hi, len(labels) - 1)
    if all(f"{u:.4g}" == s for u, s in zip(cheb, labels, strict=True)):
        return cheb
    raise DataError(f"{src}: the {prefix} node parameters ({', '.join(f'{prefix}@{s}' for s in labels)}) are not the "
                    f"Chebyshev-Lobatto nodes of [{lo:g}, {hi:g}] that the fitter uses; refit the card with "
                    f"`python -m sysid.fit bouc-wen`")



@dataclass(frozen=True, eq=False)
class CardCovariance:
    """The fit parameters of a Bouc-Wen card, their covariance and the map to simulator vectors.

    Build with :meth:`BoucWenCard.covariance`.

    Attributes
    ----------
    source : str
        The card folder.
    model_class : type
        ``ClassicBoucWen`` or ``SpencerBoucWen``.
    parameterisation : Parameterisation
        The card's fit parameters (its values the estimate) and their map to the simulator.
    free : tuple of str
        The fit parameters with a covariance (drawn); the others stay at their value.
    cov : ndarray, shape (len(free), len(free))
        Their covariance ``D R D``.
    stderr_kind : dict
        Per free parameter, which standard error was used (``"stderr_autocorr"`` or ``"stderr"``).
    model : ClassicBoucWen or SpencerBoucWen
        The card's own model (``parameters.json``).
    """

    source: str
    model_class: type
    parameterisation: Parameterisation
    free: tuple[str, ...]
    cov: np.ndarray
    stderr_kind: dict[str, str]
    model: ClassicBoucWen | SpencerBoucWen

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of the free parameters."""
        return np.sqrt(np.diag(self.cov))

    def _index(self) -> list[int]:
        names = self.parameterisation.names
        return [names.index(n) for n in self.free]

    def fit_values(self, model: ClassicBoucWen | SpencerBoucWen | None = None) -> np.ndarray:
        """All fit-parameter values of ``model`` in the card's parameterisation (default: the card's estimate).

        A model other than the card's is solved from its simulator vector (least squares over the parameters the
        fit varies, started at the card's estimate).

        Raises
        ------
        DataError
            When the model is of another class or cannot be represented (e.g. another scale convention ``A``).
        """
        par = self.parameterisation
        base = par.values()
        if model is None:
            return base
        if type(model) is not self.model_class:
            raise DataError(f"{self.source}: the card is a {self.model_class.__name__} fit; the plant is a "
                            f"{type(model).__name__}: give a card of the plant's model (--plant-card DIR)")
        target = model.to_vector()
        if np.array_equal(target, self.model.to_vector()):
            return base
        vary = [k for k, p in enumerate(par.params) if p.vary]
        fin = np.isfinite(target)
        scale = np.maximum(np.abs(target[fin]), 1e-12)

        def resid(theta):
            full = base.copy()
            full[vary] = theta
            with np.errstate(invalid="ignore"):
                return (par.model_vectors(full)[0][fin] - target[fin]) / scale

        from scipy.optimize import least_squares

        sol = least_squares(resid, base[vary], xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200 * len(vary))
        full = base.copy()
        full[vary] = sol.x
        vec = par.model_vectors(full)[0]
        same_inf = np.array_equal(np.isinf(vec), np.isinf(target))
        err = float(np.max(np.abs(resid(sol.x)))) if fin.any() else 0.0
        if not same_inf or err > 1e-8:
            raise DataError(
                f"{self.source}: the plant's parameters cannot be written in this card's fit parameterisation "
                f"(largest relative mismatch {err:.2g}; e.g. another A convention, or eta {target[-1]:g} where the "
                f"card has none); give a card fitted to this damper with --plant-card DIR")
        return full

    def draw(self, n: int, rng: np.random.Generator,
             around: ClassicBoucWen | SpencerBoucWen | None = None) -> tuple[list, int]:
        """``n`` plants drawn from the covariance around ``around`` (default the card's model).

        Returns
        -------
        plants : list of ClassicBoucWen or SpencerBoucWen
        n_clipped : int
            Draws in which a parameter fell outside the card's bounds and was clipped to them.
        """
        par = self.parameterisation
        theta0 = self.fit_values(around)
        idx = self._index()
        T = np.tile(theta0, (int(n), 1))
        if idx:
            w, V = np.linalg.eigh(self.cov)
            L = V * np.sqrt(np.clip(w, 0.0, None))
            T[:, idx] += rng.standard_normal((int(n), len(idx))) @ L.T
        lo = np.array([par.params[k].min for k in idx])
        hi = np.array([par.params[k].max for k in idx])
        D = T[:, idx]
        clipped = np.any((D < lo) | (D > hi), axis=1)
        T[:, idx] = np.clip(D, lo, hi)
        with np.errstate(invalid="ignore"):
            vecs = par.model_vectors(T)
        return [self.model_class.from_vector(v) for v in vecs], int(clipped.sum())

    def describe(self) -> str:
        """One line for reports."""
        kinds = set(self.stderr_kind.values())
        se = ("AR(1)-inflated standard errors (stderr_autocorr)" if kinds == {"stderr_autocorr"} else
              "standard errors " + " / ".join(sorted(kinds)))
        rel = [f"{n} {100 * s / abs(v):.2g}%" for n, s, v in
               zip(self.free, self.stderr, self.parameterisation.values()[self._index()], strict=True) if v]
        return (f"{self.source}: {len(self.free)} fit parameters drawn with their correlation matrix and "
                f"{se}; relative standard errors {', '.join(rel)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON record (results.json)."""
        vals = self.parameterisation.values()[self._index()]
        return {"source": self.source, "model_class": self.model_class.__name__,
                "parameterisation": self.parameterisation.form,
                "parameters": {n: {"value": float(v), "stderr": float(s), "stderr_kind": self.stderr_kind[n]}
                               for n, v, s in zip(self.free, vals, self.stderr, strict=True)},
                "description": self.describe()}




@dataclass(frozen=True, eq=False)
class BoucWenCard:
    """A fitted Bouc-Wen folder, read once: the simulator, its command, its envelope, its covariance.

    Build with :meth:`read`. Attributes hold the two files as read (treat them as read-only).

    Attributes
    ----------
    path : Path
        The folder.
    parameters : dict
        ``parameters.json``.
    card : dict
        ``card.json`` (empty when the folder has none).
    sha256 : str
        SHA-256 of the bytes of ``parameters.json``.
    """

    path: Path
    parameters: dict[str, Any]
    card: dict[str, Any] = field(default_factory=dict)
    sha256: str = ""

    @classmethod
    def read(cls, folder: str | os.PathLike) -> BoucWenCard:
        """Read a folder written by ``python -m sysid.fit bouc-wen`` (cached by the files' size and mtime).

        Raises
        ------
        DataError
            No ``parameters.json``, not a Bouc-Wen parameter file, an unknown model class, or unreadable JSON.
        """
        folder = Path(folder)
        pj, cj = folder / "parameters.json", folder / "card.json"
        if not pj.is_file():
            raise DataError(f"{folder}: no parameters.json; point at a folder written by `python -m sysid.fit "
                            "bouc-wen`")
        key = (str(pj.resolve()), *_stamp(pj), *_stamp(cj))
        hit = _CACHE.get(key)
        if hit is not None:
            return hit
        raw = pj.read_bytes()
        d = read_json_object(pj, _FIX)
        if d.get("format") != FORMAT:
            raise DataError(f"{pj}: not a Bouc-Wen parameter file (format {d.get('format')!r}, expected {FORMAT!r})")
        if d.get("model_class") not in _CLASSES:
            raise DataError(f"{pj}: unknown model_class {d.get('model_class')!r}; expected ClassicBoucWen or "
                            "SpencerBoucWen")
        card = read_json_object(cj, _FIX) if cj.is_file() else {}
        out = cls(folder, d, card, hashlib.sha256(raw).hexdigest())
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = out
        return out

    # ------------------------------------------------------------------ what the model is
    @property
    def model_class(self) -> type:
        """``ClassicBoucWen`` or ``SpencerBoucWen``."""
        return _CLASSES[self.parameters["model_class"]]

    @property
    def model(self) -> str:
        """``'classic'`` or ``'spencer'`` (the fitter's ``model`` option)."""
        return "spencer" if self.model_class is SpencerBoucWen else "classic"

    @property
    def mode(self) -> str:
        """``'joint'`` (one current-dependent model) or ``'per-current'``."""
        return str(self.parameters.get("mode"))

    @property
    def is_joint(self) -> bool:
        return self.mode == "joint"

    def simulator(self) -> ClassicBoucWen | SpencerBoucWen | PerCurrentModel:
        """The simulator: the joint model, or a :class:`PerCurrentModel` for a per-current fit."""
        cls, d = self.model_class, self.parameters
        if self.is_joint:
            return cls(**decode(d["parameters"]))
        return PerCurrentModel(cls, [lv["current"] for lv in d["levels"]],
                               [cls(**decode(lv["parameters"])) for lv in d["levels"]])

    # ------------------------------------------------------------------ the command
    def command_range(self) -> tuple[tuple[float, float] | None, str]:
        """``((lo, hi), where)``: the command range the model was identified on and the file field it came from
        (``parameters.json`` ``command_range`` / ``current_range``, else ``card.json``
        ``operating_range.current``); ``(None, ...)`` when neither records one."""
        d, pj = self.parameters, self.path / "parameters.json"
        rng = d.get("command_range", d.get("current_range"))
        if rng is not None:
            return (float(rng[0]), float(rng[1])), f"{pj} (command_range)"
        rng = (self.card.get("operating_range") or {}).get("current")
        where = f"{self.path / 'card.json'} (operating_range.current)"
        return ((float(rng[0]), float(rng[1])) if rng is not None else None), where

    @property
    def command_unit(self) -> str:
        """``'A'`` or ``'V'`` (from ``command_unit`` / ``command`` in either file; default A)."""
        for src in (self.parameters, self.card, self.card.get("operating_range") or {}):
            u = src.get("command_unit", src.get("command"))
            if u is not None:
                if str(u) not in _UNITS:
                    raise DataError(f"{self.path}: command unit {u!r}; expected 'A'/'current' or 'V'/'voltage'")
                return _UNITS[str(u)]
        return "A"

    # ------------------------------------------------------------------ what the fit saw
    @property
    def sample_intervals(self) -> list[float]:
        """Sample intervals [s] of the training records (``operating_range.dt``; empty when not recorded)."""
        return [float(v) for v in (self.card.get("operating_range") or {}).get("dt", [])]

    def envelope(self) -> dict[str, Any]:
        """The operating envelope of the training data: largest stroke [m], velocity [m/s], force [N] and the
        command range; the model is trusted inside it (missing entries: None)."""
        rng = self.card.get("operating_range") or {}

        def top(key: str) -> float | None:
            v = rng.get(key)
            if v is None:
                return None
            return float(max(v) if isinstance(v, list | tuple) else v)

        stroke = top("stroke_peak")
        return {"stroke_m": stroke if stroke is not None else top("amplitude"),
                "velocity_m_s": top("velocity_peak"), "force_n": top("force_peak"),
                "command": self.command_range()[0], "command_unit": self.command_unit}

    @property
    def unidentified_filter(self) -> bool:
        """Whether the current filter (``eta``) could not be identified and the card holds it at no filter (every
        training record at constant current): the loop then runs the damper with an ideal, instant coil."""
        e = (self.card.get("parameters") or {}).get("eta") or {}
        v = e.get("value")
        return bool(self.card) and not e.get("vary", True) and (v is None or not math.isfinite(_num(v)))

    # ------------------------------------------------------------------ uncertainty
    def covariance(self) -> CardCovariance:
        """The fit parameters of a joint card, their covariance and their map to the simulator.

        Raises
        ------
        DataError
            When the folder is not a joint fit with a card, the card has no correlation matrix or standard
            errors, or its fit parameters do not map to its model.
        """
        folder, cj = self.path, self.path / "card.json"
        d, card = self.parameters, self.card
        if d.get("mode") != "joint" or card.get("mode", "joint") != "joint":
            raise DataError(f"{folder}: a {d.get('mode')!r} fit has one covariance per current level, not one for the "
                            f"damper under a varying command; use a joint fit "
                            f"(`python -m sysid.fit bouc-wen --mode joint`)")
        if not card:
            raise DataError(f"{folder}: no card.json; the covariance comes from a Bouc-Wen card written by "
                            f"`python -m sysid.fit bouc-wen` (parameters.json and card.json)")
        cls = self.model_class
        model = cls(**{k: _num(v) for k, v in (d.get("parameters") or {}).items()})
        entries = card.get("parameters")
        corr = ((card.get("fit") or {}).get("joint") or {}).get("correlation_matrix")
        if not isinstance(entries, dict) or not entries or not isinstance(corr, dict):
            raise DataError(f"{cj}: no 'parameters' table or no fit.joint.correlation_matrix; refit the card with "
                            f"`python -m sysid.fit bouc-wen` (it writes both)")
        fitvals = {k: _num(v) for k, v in (d.get("fit_parameters") or {}).items()}
        form = str((card.get("estimator") or {}).get("parameterisation", "normalised"))
        params, fixed_model = [], {}
        for name, e in entries.items():
            if not isinstance(e, dict):
                raise DataError(f"{cj}: parameters.{name} is not an object with value/stderr")
            value = fitvals.get(name, _num(e.get("value")))
            if form != "raw" and e.get("description") == SIMULATOR_PARAMETER:
                fixed_model[name] = (value, str(e.get("note", "")))
                continue
            params.append(FitParameter(name, value, _num(e.get("min", -math.inf)), _num(e.get("max", math.inf)),
                                       vary=bool(e.get("vary", True))))
        names = [p.name for p in params]
        rng = (card.get("operating_range") or {}).get("current") or d.get("current_range")
        lo_hi = (float(rng[0]), float(rng[1])) if rng else None
        nodes = {pre: _nodes(names, pre, lo_hi, cj) for pre in ("Fy", "c0", "c1")} if form != "raw" else {}
        a_ref = float(fixed_model["A"][0]) if "A" in fixed_model else CLASSIC_A_REF
        par = Parameterisation(cls, form, params, nodes=nodes, fixed_model=fixed_model, a_ref=a_ref)
        with np.errstate(invalid="ignore"):
            vec = par.model_vectors(par.values())[0]
        want = model.to_vector()
        fin = np.isfinite(want)
        rel = np.abs(vec[fin] - want[fin]) / np.maximum(np.abs(want[fin]), 1e-300)
        if not np.array_equal(np.isinf(vec), np.isinf(want)) or (rel.size and float(rel.max()) > 1e-9):
            raise DataError(f"{folder}: the card's fit parameters do not reproduce its model in parameters.json "
                            f"(largest relative difference {float(rel.max()) if rel.size else math.inf:.2g}); the two "
                            f"files are from different fits: refit with `python -m sysid.fit bouc-wen`")
        cnames = list(corr.get("names") or [])
        R = np.array([[_num(v) for v in row] for row in corr.get("matrix") or []], dtype=float)
        if R.shape != (len(cnames), len(cnames)):
            raise DataError(f"{cj}: fit.joint.correlation_matrix has {len(cnames)} names but a {R.shape} matrix")
        keep, sd, kind = [], [], {}
        for j, nm in enumerate(cnames):
            e = entries.get(nm) or {}
            s_ac, s = e.get("stderr_autocorr"), e.get("stderr")
            se, k = (_num(s_ac), "stderr_autocorr") if s_ac is not None else (_num(s), "stderr")
            if nm in names and math.isfinite(se) and se > 0 and np.isfinite(R[j, j]):
                keep.append(j)
                sd.append(se)
                kind[nm] = k
        if not keep:
            raise DataError(f"{cj}: no fit parameter has a standard error; the covariance of this card is unknown "
                            f"(refit with enough data, or give another card with --plant-card DIR)")
        Rk = R[np.ix_(keep, keep)]
        if not np.all(np.isfinite(Rk)):
            raise DataError(f"{cj}: the correlation matrix has missing entries between parameters with standard errors")
        D = np.array(sd)
        cov = 0.5 * (Rk + Rk.T) * np.outer(D, D)
        w = np.linalg.eigvalsh(cov)
        if w.min() < -1e-8 * max(w.max(), 0.0):
            raise DataError(f"{cj}: the correlation matrix is not positive semi-definite (eigenvalue {w.min():.3g}); "
                            f"refit the card with `python -m sysid.fit bouc-wen`")
        free = tuple(cnames[j] for j in keep)
        return CardCovariance(str(folder), cls, par, free, cov, kind, model)


    def predict_table(self, frame, mode: str | None = None, source: str = "<frame>",
                      columns: dict[str, str] | None = None, units: dict[str, str] | None = None,
                      current: float | None = None) -> tuple[str, np.ndarray]:
        """Free-run force prediction of a table for ``python -m sysid.predict``.

        Parameters
        ----------
        frame : pandas.DataFrame
            Input columns (default names ``t, x, v, i``; ``f`` is not needed).
        mode : {None, 'free-run'}
            Bouc-Wen models are simulators: only free-run prediction exists.
        columns, units : dict, optional
            Record field -> file column / unit (as for :func:`sysid.data.load_record`).
        current : float, optional
            Constant command [A or V, the card's unit] when the frame has no command column.

        Returns
        -------
        ('f', ndarray)
            Force in the unit of the frame's force column (``units['f']``, default N).
        """
        from sysid.data import derive_velocity, validate_arrays
        from sysid.data.units import factor

        if mode not in (None, "free-run"):
            raise DataError(f"a Bouc-Wen model predicts free-run only (it simulates the force from the motion); "
                            f"drop --mode {mode} or use --mode free-run")
        columns = dict(columns or {})
        units = dict(units or {})
        data = {}
        for fld in ("t", "x", "v", "i"):
            col = columns.get(fld, fld)
            if col in frame.columns:
                unit = units.get(fld, self.command_unit if fld == "i" else _SI[fld])
                kind = ("voltage" if self.command_unit.endswith("V") else "current") if fld == "i" else None
                data[fld] = frame[col].to_numpy(dtype=float) * factor(fld, unit, source=source, kind=kind)
            elif fld in columns:
                raise DataError(f"{source}: column '{col}' (mapped to '{fld}') not found; the file has columns "
                                f"{', '.join(map(str, frame.columns[:12]))}")
        for fld, what in (("t", "time"), ("x", "displacement")):
            if fld not in data:
                raise DataError(f"{source}: missing column '{fld}' ({what}); map it with --columns {fld}=NAME")
        if "i" not in data:
            if current is None:
                raise DataError(f"{source}: missing column 'i' (the command, in {self.command_unit}); map it with "
                                "--columns i=NAME")
            data["i"] = np.full(data["x"].size, float(current))
        validate_arrays(data, source=source)
        if "v" not in data:
            data["v"] = derive_velocity(data["t"], data["x"])
        dt = float((data["t"][-1] - data["t"][0]) / (data["t"].size - 1))
        model = self.simulator()
        f = model.force(dt, data["x"], data["v"], data["i"])
        return "f", f / factor("f", units.get("f", "N"), source=source)




_SI = {"t": "s", "x": "m", "v": "m/s", "f": "N", "i": "A"}


def _stamp(p: Path) -> tuple[int, int]:
    try:
        s = p.stat()
    except FileNotFoundError:
        return (-1, -1)
    return (s.st_mtime_ns, s.st_size)


_CACHE: dict[tuple, BoucWenCard] = {}


def load_model(model_dir: str | os.PathLike) -> ClassicBoucWen | SpencerBoucWen | PerCurrentModel:
    """The simulator stored in ``model_dir/parameters.json`` (joint fits: the model; per-current fits: a
    :class:`PerCurrentModel`)."""
    return BoucWenCard.read(model_dir).simulator()


def card_covariance(folder: str | Path) -> CardCovariance:
    """The fit parameters and covariance of a joint Bouc-Wen card folder (:meth:`BoucWenCard.covariance`)."""
    return BoucWenCard.read(folder).covariance()

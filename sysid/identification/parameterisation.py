"""Well-posed parameterisations of the Bouc-Wen damper models for identification.

The scale symmetry
------------------
Substituting ``z = s w`` in either model shows that ``(A, beta, gamma, alpha)`` and
``(A/s, beta s^(n-1), gamma s^(n-1), alpha s)`` give the same force for every ``s > 0`` (for n = 1 simply
``(A/s, alpha s)``). Fitting all four therefore has a one-dimensional valley of exact optima and a singular
Jacobian. The *normalised* parameterisation used by default removes the symmetry by estimating only the
combinations the force depends on:

``Fy(u) = alpha(u) z_s`` [N]
    the hysteretic force capacity (yield force) with ``z_s = (A / (beta + gamma))^(1/n)`` the saturation of z,
``kz = A / z_s`` [1/m]
    the inverse pre-yield displacement (how fast z saturates per metre of stroke; for n = 1, kz = beta + gamma),
``q = (gamma - beta) / (gamma + beta)`` [-]
    the loop-shape ratio (q = 0: gamma = beta).

The simulator vector is rebuilt from them with one conventional choice of the scale: ``A = 1000`` for the
classic model (the paper's value, so that Table 1 can be compared directly), ``z_s(0) = 1`` (z dimensionless,
``A = kz``) for the Spencer model, which keeps the integrator's stiffness estimate tight (in the thesis
convention, z in metres, its substep count is ~17x larger for the same force).

In the Spencer form with ``gamma(u), beta(u) ~ exp(e u)`` the saturation ``z_s(u) = exp(-e u / n)`` depends on
the current, and the node parameters are ``Fy@u = alpha(u) z_s(u)`` (so ``alpha(u_k) = Fy_k exp(e u_k / n)``):
parameterised by ``alpha(u_k) z_s(0)`` instead, the nodes and ``e`` were correlated by 0.995 on the UTFSM data,
because ``e`` then also rescales the force.

Current dependence
------------------
Polynomials in the current (alpha cubic, c0 linear in the paper) are parameterised by their values at
Chebyshev-Lobatto nodes spanning the training currents (``Fy@0A, Fy@0.5A, Fy@1.5A, Fy@2A`` for a cubic over
0-2 A) instead of monomial coefficients, whose estimates are correlated by ~0.99 for any data. The monomial
coefficients of the simulator follow by a fixed linear map (and their standard errors by the delta method).

A ``raw`` parameterisation (the simulator's own parameters, A fixed unless freed) is kept to demonstrate the
redundancy: freeing A together with alpha makes the problem singular.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sysid._errors import FitError
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

__all__ = ["FitParameter", "Parameterisation", "chebyshev_nodes", "from_normal_form", "node_name", "normal_form",
           "rescale_z"]

#: conventional A of the classic model (the paper's Table 1 value)
CLASSIC_A_REF = 1000.0


@dataclass
class FitParameter:
    """One parameter of an identification problem.

    Attributes
    ----------
    name : str
    value : float
        Starting value before the fit, estimate after it.
    min, max : float
        Hard bounds of the least-squares refinement.
    search_min, search_max : float
        Box of the global search (inside the hard bounds).
    vary : bool
        False: held at ``value`` (``reason`` says why).
    transform : {'lin', 'log'}
        Optimiser coordinate: ``value / scale`` or ``log(value)``.
    unit, description, reason : str
    stderr : float or None
        Standard error after the fit (None: not computed; ``stderr_note`` says why).
    """

    name: str
    value: float
    min: float = -np.inf
    max: float = np.inf
    vary: bool = True
    transform: str = "lin"
    unit: str = ""
    description: str = ""
    search_min: float | None = None
    search_max: float | None = None
    reason: str = ""
    stderr: float | None = None
    stderr_ac: float | None = None
    stderr_note: str = ""
    scale: float = 1.0
    stderr_output: float | None = None  # the residual-only stderr when ``stderr`` includes input noise

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for card.json."""
        return {
            "value": self.value, "stderr": self.stderr, "stderr_autocorr": self.stderr_ac, "min": self.min,
            "max": self.max, "vary": self.vary, "unit": self.unit, "description": self.description,
            "note": self.reason or self.stderr_note,
            **({"stderr_output": self.stderr_output} if self.stderr_output is not None else {}),
        }


def chebyshev_nodes(lo: float, hi: float, degree: int) -> np.ndarray:
    """Chebyshev-Lobatto nodes of a polynomial of ``degree`` over ``[lo, hi]`` (the end points included)."""
    if degree == 0:
        return np.array([0.5 * (lo + hi)])
    k = np.arange(degree + 1)
    return 0.5 * (lo + hi) - 0.5 * (hi - lo) * np.cos(np.pi * k / degree)


def node_name(prefix: str, u: float, single: bool = False, unit: str = "A") -> str:
    """Name of a node parameter, e.g. ``Fy@0.5A`` (``Fy`` for a constant; ``Fy@1.344V`` for a voltage command)."""
    return prefix if single else f"{prefix}@{u:.4g}{unit}"


def _vinv(nodes: np.ndarray) -> np.ndarray:
    """Matrix mapping node values to monomial coefficients (ascending powers)."""
    V = np.vander(nodes, N=nodes.size, increasing=True)
    return np.linalg.inv(V)


def rescale_z(model, s: float):
    """The same damper with z rescaled by ``s`` (z' = s z): alpha/s, A s, beta and gamma times s^(1-n).

    Used to show a fit in another convention (e.g. the UTFSM thesis's A = 300, z in metres).
    """
    n = model.n
    kw = {"A": model.A * s, "gamma": model.gamma * s ** (1 - n), "beta": model.beta * s ** (1 - n)}
    for k in ("aa", "ab", "ac", "ad"):
        if hasattr(model, k):
            kw[k] = getattr(model, k) / s
    return replace(model, **kw)


def normal_form(model) -> dict[str, float]:
    """The scale-free parameters of a constant-coefficient damper model (its ``u = 0`` coefficients).

    Classic: ``Fy = aa z_s``, ``c0 = c0a``, ``kz = A / z_s``, ``q``, ``n``, ``eta``. Spencer: ``Fy = aa z_s``,
    ``c0``, ``c1``, ``k0``, ``k1``, ``F0 = -k1 x0``, ``kz = A / z_s``, ``q``, ``n``, ``eta``. Two models with
    the same normal form give the same force (for constant current). Used to interpolate per-current fits.
    """
    zs = (model.A / (model.beta + model.gamma)) ** (1.0 / model.n)
    out = {"kz": model.A / zs, "q": (model.gamma - model.beta) / (model.gamma + model.beta), "n": model.n,
           "eta": model.eta, "c0": model.c0a}
    if isinstance(model, SpencerBoucWen):
        out.update(c1=model.c1a, k0=model.k0, k1=model.k1, F0=-model.k1 * model.x0)
    out["Fy"] = model.aa * zs
    return out


def from_normal_form(cls: type, nf: dict[str, float]):
    """A constant-coefficient model from :func:`normal_form` values (classic: A = 1000; Spencer: z_s = 1)."""
    n, kz, q = nf["n"], nf["kz"], nf["q"]
    if cls is SpencerBoucWen:
        return SpencerBoucWen(aa=nf["Fy"], ab=0.0, ac=0.0, c0a=nf["c0"], c0b=0.0, c1a=nf["c1"], c1b=0.0,
                              k0=nf["k0"], k1=nf["k1"], x0=-nf["F0"] / max(nf["k1"], 1e-300),
                              gamma=0.5 * kz * (1 + q), gamma_exp=0.0, beta=0.5 * kz * (1 - q), beta_exp=0.0,
                              A=kz, n=n, eta=nf["eta"])
    A = CLASSIC_A_REF
    zs = A / kz
    bg = A / zs**n
    return ClassicBoucWen(aa=nf["Fy"] / zs, ab=0.0, ac=0.0, ad=0.0, c0a=nf["c0"], c0b=0.0, eta=nf["eta"],
                          gamma=0.5 * bg * (1 + q), beta=0.5 * bg * (1 - q), A=A, n=n)


@dataclass
class Parameterisation:
    """Fit parameters of one damper model and the map to simulator vectors.

    Build with :meth:`classic` or :meth:`spencer`. ``params`` lists every fit parameter (free and held);
    ``fixed_model`` lists simulator parameters that are not represented by a fit parameter (``A``, and
    the current exponents of a constant-current fit) with their values and the reason.
    """

    model_cls: type
    form: str
    params: list[FitParameter]
    nodes: dict[str, np.ndarray] = field(default_factory=dict)
    fixed_model: dict[str, tuple[float, str]] = field(default_factory=dict)
    a_ref: float = CLASSIC_A_REF

    # -- bookkeeping ---------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Names of all fit parameters."""
        return [p.name for p in self.params]

    @property
    def free(self) -> list[FitParameter]:
        """Parameters that vary."""
        return [p for p in self.params if p.vary]

    def __getitem__(self, name: str) -> FitParameter:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def values(self) -> np.ndarray:
        """Current values of all fit parameters."""
        return np.array([p.value for p in self.params])

    def full(self, free_values: np.ndarray) -> np.ndarray:
        """Rows of all parameter values from rows of the free ones, shape (B, n_all)."""
        free_values = np.atleast_2d(free_values)
        out = np.tile(self.values(), (free_values.shape[0], 1))
        idx = [k for k, p in enumerate(self.params) if p.vary]
        out[:, idx] = free_values
        return out

    # -- optimiser coordinates -------------------------------------------------------------------
    def to_xi(self, theta: np.ndarray) -> np.ndarray:
        """Free parameter values -> optimiser coordinates (scaled or log)."""
        theta = np.asarray(theta, dtype=float)
        out = np.empty_like(theta)
        for k, p in enumerate(self.free):
            out[..., k] = np.log(theta[..., k]) if p.transform == "log" else theta[..., k] / p.scale
        return out

    def from_xi(self, xi: np.ndarray) -> np.ndarray:
        """Optimiser coordinates -> free parameter values."""
        xi = np.asarray(xi, dtype=float)
        out = np.empty_like(xi)
        for k, p in enumerate(self.free):
            out[..., k] = np.exp(xi[..., k]) if p.transform == "log" else xi[..., k] * p.scale
        return out

    def dtheta_dxi(self, theta: np.ndarray) -> np.ndarray:
        """Diagonal of d(theta)/d(xi) at the free values ``theta``."""
        return np.array([t if p.transform == "log" else p.scale for t, p in zip(theta, self.free, strict=True)])

    def xi_bounds(self, search: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the free parameters in optimiser coordinates (hard, or the global-search box)."""
        lo = np.array([(p.search_min if search and p.search_min is not None else p.min) for p in self.free])
        hi = np.array([(p.search_max if search and p.search_max is not None else p.max) for p in self.free])
        return self.to_xi(lo), self.to_xi(hi)

    # -- map to the simulator ------------------------------------------------------------------
    def model_vectors(self, theta_all: np.ndarray) -> np.ndarray:
        """Simulator parameter vectors (B, n_model) from rows of all fit-parameter values (B, n_all)."""
        T = np.atleast_2d(np.asarray(theta_all, dtype=float))
        col = {n: T[:, k] for k, n in enumerate(self.names)}
        names = self.model_cls.param_names()
        out = np.zeros((T.shape[0], len(names)))
        put = {n: k for k, n in enumerate(names)}

        def setv(name, v):
            out[:, put[name]] = v

        for name, (val, _) in self.fixed_model.items():
            setv(name, val)
        if self.form == "raw":
            for n in self.names:
                setv(n, col[n])
            return out
        if self.model_cls is ClassicBoucWen:
            n = col["n"]
            A = np.full(T.shape[0], self.a_ref) if "A" not in col else col["A"]
            zs = A / col["kz"]
            bg = A / zs**n
            setv("A", A)
            setv("n", n)
            setv("gamma", 0.5 * bg * (1 + col["q"]))
            setv("beta", 0.5 * bg * (1 - col["q"]))
            setv("eta", col["eta"])
            coef = self._coef("Fy", T) / zs[:, None]
            for k, name in enumerate(("aa", "ab", "ac", "ad")):
                setv(name, coef[:, k] if k < coef.shape[1] else 0.0)
            c0 = self._coef("c0", T)
            setv("c0a", c0[:, 0])
            setv("c0b", c0[:, 1] if c0.shape[1] > 1 else 0.0)
            return out
        # Spencer, z normalised: z_s(0) = 1, A = kz, beta + gamma = kz at u = 0
        kz = col["kz"]
        setv("A", kz)
        setv("n", col["n"])
        setv("gamma", 0.5 * kz * (1 + col["q"]))
        setv("beta", 0.5 * kz * (1 - col["q"]))
        setv("gamma_exp", col["e"])
        setv("beta_exp", col["e"])
        setv("eta", col["eta"])
        # yield-force nodes: alpha(u_k) = Fy_k / z_s(u_k), z_s(u) = exp(-e u / n) (z_s(0) = 1)
        un = self.nodes["Fy"]
        al = self._coef("Fy", T, np.exp(col["e"][:, None] * un[None, :] / col["n"][:, None]))
        for k, name in enumerate(("aa", "ab", "ac")):
            setv(name, al[:, k] if k < al.shape[1] else 0.0)
        for pre in ("c0", "c1"):
            c = self._coef(pre, T)
            setv(pre + "a", c[:, 0])
            setv(pre + "b", c[:, 1] if c.shape[1] > 1 else 0.0)
        setv("k0", col["k0"])
        setv("k1", col["k1"])
        setv("x0", -col["F0"] / np.maximum(col["k1"], 1e-300))
        return out

    def _coef(self, prefix: str, T: np.ndarray, factor: np.ndarray | float = 1.0) -> np.ndarray:
        """Monomial coefficients (ascending powers) of the node polynomial ``prefix`` (node values times
        ``factor``), rows of T."""
        nodes = self.nodes[prefix]
        cols = [k for k, p in enumerate(self.params) if p.name == prefix or p.name.startswith(prefix + "@")]
        return (T[:, cols] * factor) @ _vinv(nodes).T

    def model(self, theta_all: np.ndarray | None = None):
        """The simulator instance for one row of fit-parameter values (default: the current values)."""
        theta_all = self.values() if theta_all is None else theta_all
        return self.model_cls.from_vector(self.model_vectors(theta_all)[0])

    # -- constructors ---------------------------------------------------------------------------
    @classmethod
    def classic(cls, init: dict[str, Any], *, alpha_nodes: np.ndarray, c0_nodes: np.ndarray, form: str = "normalised",
                eta_free: bool, fixed: dict[str, float] | None = None, free: tuple[str, ...] = (),
                command_unit: str = "A") -> Parameterisation:
        """Parameterisation of :class:`ClassicBoucWen` from data-driven starting values ``init``
        (see :func:`sysid.identification.initial.starting_values`); ``command_unit`` names the nodes."""
        cu = command_unit
        fixed = dict(fixed or {})
        single_a = alpha_nodes.size == 1
        single_c = c0_nodes.size == 1
        ps: list[FitParameter] = []
        fmax = init["f_max"]
        for u, fy in zip(alpha_nodes, init["Fy"], strict=True):
            ps.append(_pos(node_name("Fy", u, single_a, cu), fy, hi=5 * fmax, unit="N",
                           desc=f"yield force alpha(u) z_s at u = {u:.4g} {cu}"))
        for u, c in zip(c0_nodes, init["c0"], strict=True):
            ps.append(_pos(node_name("c0", u, single_c, cu), c, hi=50 * init["c_scale"], unit="N s/m",
                           desc=f"viscous coefficient c0 at u = {u:.4g} {cu}"))
        ps += _shape_params(init, kz_desc="inverse pre-yield displacement A / z_s (n = 1: beta + gamma)")
        ps.append(_eta_param(init, eta_free))
        ps.append(FitParameter("n", 1.0, 0.5, 4.0, vary=False, unit="-", description="Bouc-Wen exponent",
                               search_min=0.8, search_max=3.0,
                               reason="fixed at the paper's n = 1 (free it with free=('n',))"))
        nodes = {"Fy": alpha_nodes, "c0": c0_nodes}
        par = cls(ClassicBoucWen, "normalised", ps, nodes=nodes)
        if form == "raw":
            par = par._to_raw(free)
        else:
            par.fixed_model["A"] = (CLASSIC_A_REF, "scale symmetry z -> s z: only alpha z_s and A / z_s are "
                                    f"identifiable; A fixed at the paper's {CLASSIC_A_REF:g} (convention)")
            if "A" in free:
                raise FitError("the normalised parameterisation has no 'A' to free (it is absorbed by Fy and kz); "
                               "use parameterisation='raw' to fit A together with alpha")
        par._apply_fixed_free(fixed, free)
        return par

    @classmethod
    def spencer(cls, init: dict[str, Any], *, alpha_nodes: np.ndarray, c0_nodes: np.ndarray, c1_nodes: np.ndarray,
                shape_current: str, eta_free: bool, form: str = "normalised", fixed: dict[str, float] | None = None,
                free: tuple[str, ...] = (), command_unit: str = "A") -> Parameterisation:
        """Parameterisation of :class:`SpencerBoucWen` (z normalised so that z_s(0) = 1); ``command_unit`` names
        the nodes and the unit of ``e``."""
        cu = command_unit
        fixed = dict(fixed or {})
        rho = init.get("c1_over_c0", 10.0)
        gain = (1 + rho) / rho  # c1 / (c0 + c1) scales the hysteretic and viscous parts of the force
        fmax = init["f_max"]
        ps: list[FitParameter] = []
        for u, fy in zip(alpha_nodes, init["Fy"], strict=True):
            ps.append(_pos(node_name("Fy", u, alpha_nodes.size == 1, cu), fy * gain, hi=10 * fmax, unit="N",
                           desc=f"hysteretic force scale alpha(u) z_s(u) at u = {u:.4g} {cu}"))
        for u, c in zip(c0_nodes, init["c0"], strict=True):
            ps.append(_pos(node_name("c0", u, c0_nodes.size == 1, cu), c * gain, hi=100 * init["c_scale"],
                           unit="N s/m", desc=f"c0 (parallel dashpot) at u = {u:.4g} {cu}"))
        for u, c in zip(c1_nodes, np.interp(c1_nodes, c0_nodes, init["c0"]) if c0_nodes.size > 1
                        else np.full(c1_nodes.size, init["c0"][0]), strict=True):
            ps.append(_pos(node_name("c1", u, c1_nodes.size == 1, cu), max(c, 1e-3 * init["c_scale"]) * gain * rho,
                           hi=1e3 * init["c_scale"], unit="N s/m", desc=f"c1 (internal dashpot) at u = {u:.4g} {cu}",
                           log=True, lo=1e-2 * init["c_scale"]))
        ks = init["k_scale"]
        ps.append(FitParameter("k0", 0.01 * ks, 0.0, 10 * ks, unit="N/m", description="stiffness in series with c1",
                               search_min=0.0, search_max=0.5 * ks, scale=ks))
        k1 = min(max(init["k"], 1e-3 * ks), ks)
        ps.append(FitParameter("k1", k1, 1e-6 * ks, 10 * ks, unit="N/m", description="accumulator stiffness",
                               search_min=1e-6 * ks, search_max=ks, scale=ks))
        f0 = float(np.clip(init["offset"], -0.1 * fmax, 0.1 * fmax))
        ps.append(FitParameter("F0", f0, -0.5 * fmax, 0.5 * fmax, unit="N",
                               description="force offset -k1 x0 (x0 = -F0 / k1)", search_min=-0.1 * fmax,
                               search_max=0.1 * fmax, scale=max(0.01 * fmax, 1e-9)))
        ps += _shape_params(init, kz_desc="inverse pre-yield (relative) displacement A / z_s(0)")
        ur = max(float(np.ptp(np.r_[alpha_nodes, c0_nodes])), 1e-9)
        e0 = float(np.clip(2.0 * init.get("kz_slope", 0.0), -6.0 / ur, 6.0 / ur))  # kz(u) ~ exp(e u / n), n = 2
        ps.append(FitParameter("e", e0, -8.0 / ur, 8.0 / ur, vary=shape_current == "exp", unit=f"1/{cu}",
                               description="gamma(u) = gamma e^(e u), beta(u) = beta e^(e u)",
                               search_min=max(e0 - 2.0 / ur, -8.0 / ur), search_max=min(e0 + 2.0 / ur, 8.0 / ur),
                               scale=1.0 / ur,
                               reason="" if shape_current == "exp" else
                               "gamma and beta independent of the current (Spencer 1997 form)"))
        ps.append(_eta_param(init, eta_free))
        ps.append(FitParameter("n", 2.0, 0.5, 4.0, vary=False, unit="-", description="Bouc-Wen exponent",
                               search_min=1.0, search_max=3.0,
                               reason="fixed at n = 2 (Spencer 1997, UTFSM thesis; free it with free=('n',))"))
        nodes = {"Fy": alpha_nodes, "c0": c0_nodes, "c1": c1_nodes}
        par = cls(SpencerBoucWen, "normalised", ps, nodes=nodes)
        if form == "raw":
            par = par._to_raw(free)
        elif "A" in free:
            raise FitError("the normalised parameterisation has no 'A' to free (it is absorbed by Fy and kz); "
                           "use parameterisation='raw' to fit A together with alpha")
        par._apply_fixed_free(fixed, free)
        return par

    # -- helpers ------------------------------------------------------------------------------
    def _apply_fixed_free(self, fixed: dict[str, float], free: tuple[str, ...]) -> None:
        for name in free:
            if name not in self.names:
                raise FitError(f"cannot free '{name}': not a parameter of this fit; parameters are "
                               f"{', '.join(self.names)}")
            p = self[name]
            p.vary = True
            p.reason = ""
        for name, val in fixed.items():
            if name not in self.names:
                raise FitError(f"cannot fix '{name}': not a parameter of this fit; parameters are "
                               f"{', '.join(self.names)}")
            p = self[name]
            p.value = float(val)
            p.vary = False
            p.reason = "fixed by the user"
        for p in self.params:
            if p.vary and not (p.min <= p.value <= p.max):
                p.value = float(np.clip(p.value, p.min, p.max))

    def _to_raw(self, free: tuple[str, ...]) -> Parameterisation:
        """The simulator's own parameters, started at the normalised starting values (A fixed unless freed).

        Only the simulator parameters that the normalised form varies are free (a constant-current fit has no
        ab, ac, ad, c0b); A is held unless freed; ``n`` and ``eta`` keep their settings.
        """
        names = self.model_cls.param_names()
        vec = self.model_vectors(self.values())[0]
        # which simulator parameters the free normalised parameters move
        base = self.values()
        moved = np.zeros(len(names), dtype=bool)
        for k, p in enumerate(self.params):
            if p.vary:
                up = base.copy()
                up[k] = p.value * 1.01 + 1e-3 * p.scale
                with np.errstate(invalid="ignore"):
                    moved |= np.abs(self.model_vectors(up)[0] - vec) > 0
        finite = np.abs(vec[np.isfinite(vec)])
        ps = []
        for m, (name, v) in enumerate(zip(names, vec, strict=True)):
            if name in ("n", "eta"):
                ps.append(replace(self[name]))
                continue
            vary = (bool(moved[m]) and name != "A") or name in free
            note = "" if vary else ("scale convention (free it with free=('A',))" if name == "A" else
                                    "not varied by this fit's form")
            if name in ("A", "gamma", "beta", "c0a", "c1a") and v > 0:
                ps.append(FitParameter(name, v, v / 100, v * 100, transform="log", search_min=v / 10,
                                       search_max=v * 10, vary=vary, reason=note))
            else:
                s = max(abs(v), 1e-6 * (finite.max() + 1.0))
                ps.append(FitParameter(name, v, v - 100 * s, v + 100 * s, search_min=v - 10 * s,
                                       search_max=v + 10 * s, scale=s, vary=vary, reason=note))
        return Parameterisation(self.model_cls, "raw", ps, nodes={}, a_ref=self.a_ref)


def _pos(name: str, v0: float, hi: float, unit: str, desc: str, log: bool = False, lo: float = 0.0) -> FitParameter:
    """A non-negative parameter started at ``v0`` with a global-search box of [v0/3, 3 v0]."""
    v0 = float(max(v0, 1e-3 * hi / 5, lo * 1.01))
    if log:
        return FitParameter(name, v0, max(lo, 1e-9), hi, transform="log", unit=unit, description=desc,
                            search_min=max(v0 / 5, lo), search_max=min(5 * v0, hi))
    return FitParameter(name, v0, 0.0, hi, unit=unit, description=desc, search_min=v0 / 3,
                        search_max=min(3 * v0, hi), scale=v0)


def _shape_params(init: dict[str, Any], kz_desc: str) -> list[FitParameter]:
    kz = float(init["kz"])
    return [
        FitParameter("kz", kz, kz / 300, kz * 300, transform="log", unit="1/m", description=kz_desc,
                     search_min=kz / 5, search_max=kz * 5),
        FitParameter("q", 0.0, -0.9, 1.0, unit="-", description="loop shape (gamma - beta) / (gamma + beta)",
                     search_min=-0.9, search_max=1.0, scale=1.0),
    ]


def _eta_param(init: dict[str, Any], eta_free: bool) -> FitParameter:
    dt = float(init["dt_min"])
    hi = 5.0 / dt
    v0 = math.sqrt(5.0 * 1.0 / dt)
    if eta_free:
        return FitParameter("eta", v0, 0.5, hi, transform="log", unit="1/s", description="current filter rate",
                            search_min=5.0, search_max=1.0 / dt)
    return FitParameter("eta", np.inf, 0.5, hi, vary=False, unit="1/s", description="current filter rate",
                        reason="every training record has constant current, so the current filter has no effect "
                               "and eta cannot be identified; fixed at inf (no filter). Add variable-current "
                               "records or fix it (fixed={'eta': value})")

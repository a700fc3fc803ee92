"""Bouc-Wen identification against known truth: recovery, noise floor, identifiability, bad input.

Data: a subset of the bundled synthetic ``rotary_mr`` campaign (Table 1 parameters, force noise
sigma_f = 0.2 N, displacement noise 5 um, velocity noise 0.5 mm/s): the 10 constant-current records at
2 and 10 mm, 1 Hz, 0-2 A, plus two random-current records (which make the current filter eta identifiable),
36 010 samples. Tolerances and why:

* The white-noise standard error of the yield force at a node is ~0.005 N (0.1%) and of c0 ~0.1 N s/m
  (1% at 0 A). The joint fit must land within **5 standard errors** of every true fit parameter (a 5 sigma
  miss has probability ~6e-7 per parameter for a consistent estimator; the margin absorbs the optimiser's
  tolerance and the errors-in-variables bias of the noisy input velocity: it shifts the loop-shape ratio q
  by about -0.0035, ~2 standard errors on this subset (4.6 on all 89 records; with the noise-free analytic
  velocity of the harmonic records the bias vanishes, q = +0.0003 +- 0.0008).
* As physical tolerances, alpha(u) z_s within **2%** and c0(u) within **5%** over 0-2 A (>10 standard errors).
* Validation: the true model simulated from the noisy measured motion has NRMSE = the noise floor; the fitted
  model must be within **10%** of it on each of the three random-current validation records.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from sysid import DataError, FitError
from sysid.data import DamperRecord
from sysid.datasets import load_dataset, manifest
from sysid.identification import BoucWenFitter, IdentifiabilityWarning, aggregate, by_factor, load_model, record_metrics
from sysid.identification.bouc_wen_card import BoucWenCard, PerCurrentModel
from sysid.identification.card import _yield_curve
from sysid.identification.parameterisation import from_normal_form, normal_form, rescale_z
from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

QUICK = {"budget": "quick", "seed": 0}


@pytest.fixture(scope="module")
def rotary():
    return load_dataset("rotary_mr")


@pytest.fixture(scope="module")
def truth():
    return ClassicBoucWen(**manifest("rotary_mr")["true_parameters"])


@pytest.fixture(scope="module")
def subset(rotary):
    tr = rotary["train"]
    sub = [r for r in tr if r.meta["frequency"] == 1.0 and r.meta["amplitude"] in (0.002, 0.01)
           and r.meta["current"] != "random"]
    return sub + [r for r in tr if r.meta["current"] == "random"][:2]


@pytest.fixture(scope="module")
def joint(subset):
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)  # the normalised form must not warn
        return BoucWenFitter("classic", **QUICK).fit(subset)


def true_fit_parameters(truth: ClassicBoucWen, names) -> dict[str, float]:
    """The fit parameters of the normalised form at the true model."""
    zs = truth.z_saturation()
    out = {"kz": truth.A / zs, "q": (truth.gamma - truth.beta) / (truth.gamma + truth.beta), "eta": truth.eta}
    for k in names:
        if k.startswith("Fy@"):
            out[k] = float(truth.yield_force(float(k[3:-1])))
        elif k.startswith("c0@"):
            out[k] = float(truth.c0(float(k[3:-1])))
    return out


# --------------------------------------------------------------------------------------------------
# recovery of known parameters
# --------------------------------------------------------------------------------------------------


def test_joint_fit_recovers_fit_parameters_within_5_stderr(joint, truth):
    p = joint.parameters_
    tv = true_fit_parameters(truth, p)
    assert set(tv) == {k for k, v in p.items() if v["vary"]}
    for k, t in tv.items():
        assert p[k]["stderr"] is not None and p[k]["stderr"] > 0, k
        assert abs(p[k]["value"] - t) <= 5 * p[k]["stderr"], (k, p[k]["value"], t, p[k]["stderr"])


def test_joint_fit_current_curves_within_physical_tolerance(joint, truth):
    u = np.linspace(0.0, 2.0, 81)
    m = joint.model_
    assert np.max(np.abs(m.yield_force(u) / truth.yield_force(u) - 1)) < 0.02
    assert np.max(np.abs(m.c0(u) / truth.c0(u) - 1)) < 0.05
    assert m.eta == pytest.approx(truth.eta, rel=0.10)
    assert m.A == 1000.0  # the scale convention, not an estimate


def test_validation_nrmse_within_10_percent_of_noise_floor(joint, truth, rotary):
    for r in rotary["validation"]:
        den = np.linalg.norm(r.f - r.f.mean())
        floor = np.linalg.norm(truth.force(r.dt, r.x, r.v, r.i) - r.f) / den
        ours = np.linalg.norm(joint.predict(r) - r.f) / den
        assert ours <= 1.10 * floor, (r.name, ours, floor)


def test_uncertainty_report_is_complete(joint):
    lf = joint.fits_[0]
    u = lf.uncertainty
    assert np.isfinite(u.condition) and u.condition < 1e4
    assert np.allclose(u.corr, u.corr.T, equal_nan=True)
    assert np.allclose(np.diag(u.corr), 1.0)
    assert lf.result["warnings"] == []
    held = {k: v for k, v in joint.parameters_.items() if not v["vary"]}
    assert set(held) == {"n"} and "n = 1" in held["n"]["note"]
    assert "A" in lf.parameterisation.fixed_model  # the card says A is fixed and why
    assert "scale symmetry" in lf.parameterisation.fixed_model["A"][1]
    # simulator parameters with delta-method errors
    mp = joint.model_parameters_
    assert mp["aa"]["stderr"] > 0 and mp["A"]["vary"] is False


def test_per_current_fit_and_interpolation(rotary, truth):
    recs = [r for r in rotary["train"] if r.meta["frequency"] == 1.0 and r.meta["amplitude"] == 0.01
            and r.meta["current"] in (0.0, 1.0)]
    fit = BoucWenFitter("classic", mode="per-current", **QUICK).fit(recs + rotary["validation"][:1])
    assert list(fit.excluded_) == [rotary["validation"][0].name]  # variable current: left out
    assert sorted(fit.parameters_) == [0.0, 1.0]
    for u, p in fit.parameters_.items():
        assert p["Fy"]["value"] == pytest.approx(float(truth.yield_force(u)), rel=0.01)
        assert not p["eta"]["vary"] and "constant" in p["eta"]["note"]
    m = fit.model_
    assert isinstance(m, PerCurrentModel)
    mid = m.at(0.5)
    assert normal_form(mid)["Fy"] == pytest.approx(0.5 * (fit.parameters_[0.0]["Fy"]["value"]
                                                          + fit.parameters_[1.0]["Fy"]["value"]))
    with pytest.raises(DataError, match="constant-current records only"):
        fit.predict(rotary["validation"][0])


def test_spencer_per_current_reaches_noise_floor():
    """Spencer model, data generated in-test (seeded) at one current with force noise 0.5% of the peak."""
    true = from_normal_form(SpencerBoucWen, {"Fy": 570.0, "c0": 5300.0, "c1": 67000.0, "k0": 0.0, "k1": 2100.0,
                                             "F0": 1.5, "kz": 11500.0, "q": 0.5, "n": 2.0, "eta": np.inf})
    rng = np.random.default_rng(7)
    dt = 1e-3

    def rec(name, a, fr, T, noise=True):
        t = np.arange(int(T / dt)) * dt
        w = 2 * np.pi * fr
        x, v = a * np.sin(w * t), a * w * np.cos(w * t)
        f = true.force(dt, x, v, 0.5)
        sig = 5.0 if noise else 0.0
        return DamperRecord(t, x, v, f + rng.normal(0, sig, t.size), np.full(t.size, 0.5), name=name,
                            meta={"amplitude": a, "frequency": fr, "current": 0.5})

    train = [rec("a", 0.01, 1.0, 2.0), rec("b", 0.005, 3.0, 1.0), rec("c", 0.002, 5.0, 0.6)]
    val = rec("v", 0.007, 2.0, 1.5)
    fit = BoucWenFitter("spencer", mode="per-current", **QUICK).fit(train)
    den = np.linalg.norm(val.f - val.f.mean())
    floor = np.linalg.norm(true.force(dt, val.x, val.v, val.i) - val.f) / den
    assert np.linalg.norm(fit.predict(val) - val.f) / den <= 1.10 * floor
    assert fit.parameters_[0.5]["Fy"]["value"] == pytest.approx(570.0, rel=0.02)


def test_spencer_joint_thesis_form_reaches_noise_floor():
    """Joint Spencer fit (alpha quadratic, c0 and c1 linear, gamma = beta ~ exp(e u)) on seeded synthetic
    records at 0, 0.5 and 1 A with force noise 5 N (0.5% of the peak): the hysteretic-force curve within 2%
    and the validation NRMSE within 10% of the noise floor (the noise dominates every parameter error)."""
    true = SpencerBoucWen(aa=123.0, ab=463.0, ac=-368.0, c0a=1060.0, c0b=7100.0, c1a=15000.0, c1b=107000.0,
                          k0=0.0, k1=1180.0, x0=-4.8e-4, gamma=9000.0, gamma_exp=-3.1, beta=9000.0, beta_exp=-3.1,
                          A=18000.0, n=2.0, eta=np.inf)
    rng = np.random.default_rng(11)
    dt = 1e-3

    def rec(a, fr, T, cur):
        t = np.arange(int(T / dt)) * dt
        w = 2 * np.pi * fr
        x, v = a * np.sin(w * t), a * w * np.cos(w * t)
        f = true.force(dt, x, v, cur) + rng.normal(0, 5.0, t.size)
        return DamperRecord(t, x, v, f, np.full(t.size, cur), name=f"{a * 1e3:g}mm{fr:g}Hz{cur:g}A",
                            meta={"amplitude": a, "frequency": fr, "current": cur})

    train = [rec(a, fr, T, cur) for cur in (0.0, 0.5, 1.0) for a, fr, T in ((0.01, 1.0, 1.5), (0.004, 3.0, 0.7))]
    val = [rec(0.007, 2.0, 1.0, cur) for cur in (0.25, 0.75)]
    fit = BoucWenFitter("spencer", **QUICK).fit(train)
    u = np.linspace(0, 1, 21)
    fy, _ = _yield_curve(fit.model_, u)
    fyt, _ = _yield_curve(true, u)
    assert np.max(np.abs(fy / fyt - 1)) < 0.02
    for r in val:
        den = np.linalg.norm(r.f - r.f.mean())
        floor = np.linalg.norm(true.force(dt, r.x, r.v, r.i) - r.f) / den
        assert np.linalg.norm(fit.predict(r) - r.f) / den <= 1.10 * floor, r.name


# --------------------------------------------------------------------------------------------------
# identifiability, reproducibility, estimator contract
# --------------------------------------------------------------------------------------------------


def _one_level(rotary, cur=1.0):
    return [r for r in rotary["train"] if r.meta["current"] == cur and r.meta["frequency"] == 1.0
            and r.meta["amplitude"] in (0.002, 0.01)]


def test_redundant_parameterisation_warns(rotary):
    """A free together with alpha (raw form): the scale symmetry makes J^T J singular."""
    fit = BoucWenFitter("classic", mode="per-current", parameterisation="raw", free=("A",), maxiter=0,
                        max_nfev=20, require_convergence=False)
    with pytest.warns(IdentifiabilityWarning, match="(correlated|singular)"):
        fit.fit(_one_level(rotary))
    w = fit.fits_[0].result["warnings"]
    assert any("A" in m and "aa" in m for m in w)
    # the same raw form with A held is well posed
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        BoucWenFitter("classic", mode="per-current", parameterisation="raw", maxiter=0, max_nfev=20,
                      require_convergence=False).fit(_one_level(rotary))


def test_same_seed_same_result(rotary):
    recs = _one_level(rotary)
    a = BoucWenFitter("classic", mode="per-current", budget="quick", seed=3).fit(recs)
    b = BoucWenFitter("classic", mode="per-current", budget="quick", seed=3).fit(recs)
    assert a.model_.models[0].to_dict() == b.model_.models[0].to_dict()
    assert a.fits_[0].result["global"]["history"] == b.fits_[0].result["global"]["history"]


def test_sklearn_contract(joint, rotary):
    f = BoucWenFitter("spencer", mode="per-current", budget="thorough", fixed={"q": 0.0})
    assert not [k for k in vars(f) if k.endswith("_")]  # __init__ stores only
    g = clone(f)
    assert g.get_params() == f.get_params()
    g.set_params(budget="quick", seed=5)
    assert g.budget == "quick" and f.budget == "thorough"
    with pytest.raises(NotFittedError):
        BoucWenFitter().predict(DamperRecord(np.arange(20) * 1e-3, np.zeros(20), np.ones(20), np.ones(20),
                                             np.zeros(20)))
    assert 0.98 < joint.score(rotary["validation"]) <= 1.0


def test_save_and_load_model(joint, tmp_path, rotary):
    joint.save(tmp_path)
    m = load_model(tmp_path)
    assert isinstance(m, ClassicBoucWen)
    r = rotary["validation"][0]
    np.testing.assert_allclose(m.force(r.dt, r.x, r.v, r.i), joint.predict(r))
    frame = r.to_frame().drop(columns=["f"])
    frame["x"] *= 1e3
    name, vals = BoucWenCard.read(tmp_path).predict_table(frame, units={"x": "mm"})
    assert name == "f"
    np.testing.assert_allclose(vals, joint.predict(r), rtol=1e-9, atol=1e-9)


def test_scale_symmetry_and_normal_form():
    m = ClassicBoucWen.table1()
    t = np.arange(2000) * 1e-3
    x, v = 0.01 * np.sin(2 * np.pi * t), 0.02 * np.pi * np.cos(2 * np.pi * t)
    f = m.force(1e-3, x, v, 1.0)
    np.testing.assert_allclose(rescale_z(m, 3.7).force(1e-3, x, v, 1.0), f, rtol=1e-6, atol=1e-6)
    const = ClassicBoucWen(aa=16.0, ab=0, ac=0, ad=0, c0a=110.0, c0b=0, eta=np.inf, gamma=300.0, beta=500.0)
    back = from_normal_form(ClassicBoucWen, normal_form(const))
    np.testing.assert_allclose(back.force(1e-3, x, v, 0.0), const.force(1e-3, x, v, 0.0), rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------------


def test_metrics_definitions():
    dt, a, fr, c = 1e-3, 0.01, 1.0, 50.0
    t = np.arange(int(4 / dt)) * dt
    w = 2 * np.pi * fr
    x, v = a * np.sin(w * t), a * w * np.cos(w * t)
    f = c * v
    m = record_metrics(f, f, x, v, dt, fr)
    assert m["nrmse"] == 0 and m["fit_percent"] == 100 and m["peak_error"] == 0
    assert m["energy_kind"] == "per cycle"
    assert m["energy_measured"] == pytest.approx(np.pi * c * w * a**2, rel=1e-3)  # viscous: pi c w a^2
    m = record_metrics(f, np.full_like(f, f.mean()), x, v, dt, fr)
    assert m["nrmse"] == pytest.approx(1.0)
    m = record_metrics(f, 1.1 * f, x, v, dt, None)
    assert m["energy_kind"] == "total" and m["energy_error_rel"] == pytest.approx(0.1, rel=1e-9)
    assert m["peak_error_rel"] == pytest.approx(0.1) and m["nrmse"] == pytest.approx(0.1)
    rows = [dict(m, amplitude=0.01, frequency=1.0, current=0.0, sse=1.0, sst=4.0),
            dict(m, amplitude=0.01, frequency=2.0, current="random", sse=1.0, sst=4.0)]
    agg = aggregate(rows)
    assert agg["records"] == 2 and agg["nrmse_pooled"] == pytest.approx(0.5)
    fac = by_factor(rows)
    assert list(fac["current"]) == ["0 A", "random"] and fac["frequency"]["2 Hz"]["records"] == 1


# --------------------------------------------------------------------------------------------------
# bad input: one rule per test, each message says what is missing and what to add
# --------------------------------------------------------------------------------------------------


def test_joint_cubic_needs_four_current_levels(rotary):
    recs = [r for r in rotary["train"] if r.meta["current"] in (0.0, 1.0) and r.meta["frequency"] == 1.0
            and r.meta["amplitude"] == 0.01]
    with pytest.raises(FitError, match=r"needs at least 4 distinct currents.*add records at 2 more"):
        BoucWenFitter("classic", **QUICK).fit(recs)


def test_joint_needs_more_than_one_current(rotary):
    with pytest.raises(FitError, match=r"every record is at 1 A.*per-current"):
        BoucWenFitter("classic", **QUICK).fit(_one_level(rotary))


def test_zero_motion_is_rejected():
    n = 100
    r = DamperRecord(np.arange(n) * 1e-3, np.zeros(n), np.zeros(n), np.random.default_rng(0).normal(size=n),
                     np.zeros(n), name="still")
    with pytest.raises(FitError, match=r"'still'.*no motion"):
        BoucWenFitter(mode="per-current").fit([r])


def test_constant_force_is_rejected(rotary):
    r = rotary["train"][0]
    bad = DamperRecord(r.t, r.x, r.v, np.full(r.n, 3.0), r.i, name="flat")
    with pytest.raises(FitError, match=r"'flat'.*force is constant"):
        BoucWenFitter(mode="per-current").fit([bad])


def test_no_records():
    with pytest.raises(FitError, match="no records"):
        BoucWenFitter().fit([])


def test_per_current_needs_constant_current(rotary):
    recs = [r for r in rotary["train"] if r.meta["current"] == "random"][:1]
    with pytest.raises(FitError, match="use mode='joint'"):
        BoucWenFitter(mode="per-current").fit(recs)


def test_not_converged_is_an_error(rotary):
    with pytest.raises(FitError, match=r"did not converge within max_nfev=1.*raise max_nfev"):
        BoucWenFitter(mode="per-current", maxiter=0, max_nfev=1).fit(_one_level(rotary))


def test_not_converged_flagged_when_allowed(rotary):
    fit = BoucWenFitter(mode="per-current", maxiter=0, max_nfev=1, require_convergence=False)
    fit.fit(_one_level(rotary))
    assert fit.converged_ is False and fit.fits_[0].result["status"] == 0


@pytest.mark.parametrize("kw, msg", [
    ({"model": "narx"}, "unknown model"),
    ({"mode": "both"}, "unknown mode"),
    ({"budget": "huge"}, "unknown budget"),
    ({"free": ("A",)}, "parameterisation='raw'"),
    ({"fixed": {"zeta": 1.0}}, "cannot fix 'zeta'"),
])
def test_bad_options(rotary, kw, msg):
    kw = {"mode": "per-current", **kw}
    with pytest.raises(FitError, match=msg):
        BoucWenFitter(**kw).fit(_one_level(rotary)[:1])


def test_parameter_units_follow_the_command_unit():
    """A voltage-driven damper's coefficients are per volt in parameters.json and the card, not per ampere."""
    from sysid.identification.estimator import _model_units, in_command_unit
    from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

    assert _model_units(ClassicBoucWen)["ab"] == "N/A"
    volt = _model_units(SpencerBoucWen, "V")
    assert volt["c0b"] == "N s/(m V)" and volt["gamma_exp"] == "1/V" and volt["ac"] == "N/([z] V^2)"
    assert volt["A"] == "[z]/m" and volt["k1"] == "N/m"  # the Bouc-Wen A and other units are untouched
    assert in_command_unit("1/A", "mA") == "1/mA"

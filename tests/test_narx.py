"""Tests of the NARX and MLP estimators (sysid.train.narx, sysid.train.mlp) and their models (sysid.models)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone

from sysid._errors import DataError
from sysid.models.lagged import lagged_matrix, regressor_specs
from sysid.models.mlp import NumpyMLP, fit_normalization, nguyen_widrow_init
from sysid.train import LMMLPRegressor, LMOptions, NARXRegressor

SIGMA = 0.02


def simulate(T: int, rng: np.random.Generator, sigma: float = SIGMA) -> tuple[dict, np.ndarray]:
    """y(k) = 0.6 y(k-1) - 0.1 y(k-2) + tanh(u(k-1)) + 0.2 u(k-2)^2 + e(k), e ~ N(0, sigma^2).

    Returns the measured record and the noise-free free-run response of the true system.
    """
    u = rng.uniform(-1, 1, T)
    e = sigma * rng.standard_normal(T)
    y = np.zeros(T)
    yc = np.zeros(T)
    for k in range(2, T):
        g = np.tanh(u[k - 1]) + 0.2 * u[k - 2] ** 2
        y[k] = 0.6 * y[k - 1] - 0.1 * y[k - 2] + g + e[k]
        yc[k] = 0.6 * yc[k - 1] - 0.1 * yc[k - 2] + g
    return {"u": u, "y": y}, yc


def nrmse(pred: np.ndarray, meas: np.ndarray) -> float:
    ok = np.isfinite(pred)
    return float(np.sqrt(np.mean((pred[ok] - meas[ok]) ** 2)) / np.std(meas[ok]))


def _model(**kw) -> NARXRegressor:
    base = dict(inputs=["u"], output="y", lags={"u": [1, 2], "y": [1, 2]}, hidden=(10,), seed=0)
    base.update(kw)
    return NARXRegressor(**base)


@pytest.fixture(scope="module")
def system():
    rng = np.random.default_rng(0)
    train = [simulate(1500, rng)[0] for _ in range(3)]
    test, test_clean = simulate(4000, rng)
    return {"train": train, "test": test, "clean": test_clean}


@pytest.fixture(scope="module")
def fitted(system) -> NARXRegressor:
    return _model().fit(system["train"])


# ------------------------------------------------------------------------------ identification
def test_narx_identifies_known_system_to_noise_floor(system, fitted):
    """Free-run NRMSE against the noisy measurement is compared with the floor set by the true
    system itself (its noise-free free-run response against the same measurement:
    NRMSE 0.041 here, the equation noise filtered by the AR(2) dynamics). A model within 5%
    of that floor has captured the dynamics; one-step NRMSE must be within 5% of
    sigma / std(y) (0.034), the floor of one-step prediction."""
    test, clean = system["test"], system["clean"]
    m = fitted.max_shift_
    floor_free = nrmse(np.where(np.arange(clean.size) >= m, clean, np.nan), test["y"])
    floor_one = SIGMA / np.std(test["y"][m:])
    free = fitted.predict(test, mode="free-run")
    one = fitted.predict(test, mode="one-step")
    assert np.isnan(free[:m]).all() and np.isfinite(free[m:]).all()
    assert nrmse(free, test["y"]) <= 1.05 * floor_free
    assert nrmse(one, test["y"]) <= 1.05 * floor_one
    assert nrmse(free, clean) <= 0.02  # against the noise-free truth
    assert fitted.score(test) > 0.99


def test_free_run_uses_only_the_seed_of_the_measured_output(system, fitted):
    test = dict(system["test"])
    a = fitted.predict(test, mode="free-run")
    y = test["y"].copy()
    y[fitted.max_shift_ :] = np.nan  # only the first max_shift samples are read in free run
    b = fitted.predict({"u": test["u"], "y": y}, mode="free-run")
    np.testing.assert_array_equal(a, b)
    with pytest.raises(DataError, match="NaN"):
        fitted.predict({"u": test["u"], "y": y}, mode="one-step")


def test_numpy_weights_reproduce_predictions(system, fitted):
    test = system["test"]
    w = fitted.numpy_weights()
    Phi, _, t = lagged_matrix(test, fitted.lags, output="y", order=["u", "y"])
    assert w["feature_names"] == ["u[t-1]", "u[t-2]", "y[t-1]", "y[t-2]"]
    a = (Phi - w["x_shift"]) * w["x_scale"]
    for i, (W, b) in enumerate(w["layers"]):
        a = a @ W.T + b
        if i < len(w["layers"]) - 1:
            a = np.tanh(a)
    y = a[:, 0] / w["y_scale"][0] + w["y_shift"][0]
    np.testing.assert_allclose(y, fitted.predict(test)[t], rtol=1e-13)
    np.testing.assert_allclose(fitted.predict_numpy(Phi), y, rtol=1e-13)
    folded = fitted.export_numpy(fold_normalization=True)
    np.testing.assert_allclose(folded(Phi)[:, 0], y, rtol=1e-10, atol=1e-12)
    assert isinstance(fitted.export_numpy(), NumpyMLP)


# ------------------------------------------------------------------------------ regressors
def test_lagged_matrix_values_lag_step_and_transforms():
    rec = {"x": np.arange(10.0) - 4.0, "f": np.arange(10.0) * 10.0}
    Phi, y, t = lagged_matrix(
        rec,
        {"x": [0, 1], "abs(x)": [2], "sgn(x)": [0], "f": [1]},
        output="f",
        lag_step=2,
        order=["x", "f"],
    )
    # max shift = 2 * 2 = 4 samples
    assert t.tolist() == list(range(4, 10))
    x = rec["x"]
    np.testing.assert_array_equal(Phi[:, 0], x[4:10])  # x[t]
    np.testing.assert_array_equal(Phi[:, 1], x[2:8])  # x[t-2]
    np.testing.assert_array_equal(Phi[:, 2], np.abs(x[0:6]))  # |x[t-4]|
    np.testing.assert_array_equal(Phi[:, 3], np.sign(x[4:10]))  # sgn(x[t])
    np.testing.assert_array_equal(Phi[:, 4], rec["f"][2:8])  # f[t-2]
    np.testing.assert_array_equal(y, rec["f"][4:10])
    names = [s.name for s in regressor_specs({"x": [0, 1], "abs(x)": [2]}, lag_step=2)]
    assert names == ["x[t]", "x[t-2]", "abs(x)[t-4]"]
    Phi2, _, _ = lagged_matrix(rec, {"x": [1]}, transforms={"x": "abs"})
    np.testing.assert_array_equal(Phi2[:, 0], np.abs(x[:-1]))


def test_regressors_never_cross_record_boundaries():
    r1 = {"u": np.arange(5.0), "y": np.arange(5.0) + 100}
    r2 = {"u": np.arange(4.0) + 1000, "y": np.arange(4.0) + 2000}
    m = _model(lags={"u": [0, 2], "y": [1]}, lm=LMOptions(epochs=1))
    m.regressors_ = m._spec()
    m.max_shift_ = 2
    Phi, Y = m._stack([r1, r2], "records")
    assert Phi.shape == (3 + 2, 3)
    # rows from record 2 use only record-2 values
    assert np.all(Phi[3:] >= 1000)
    assert np.all(Phi[:3] < 1000)
    np.testing.assert_array_equal(Y[:, 0], [102, 103, 104, 2002, 2003])


def test_dataframe_records_and_units(system):
    recs = [pd.DataFrame(r) for r in system["train"]]
    m = _model(units={"u": "V", "y": "mm"}, lm=LMOptions(epochs=30)).fit(recs)
    p = m.predict(pd.DataFrame(system["test"]))
    assert isinstance(p, np.ndarray) and p.shape == system["test"]["u"].shape
    assert isinstance(m.predict([system["test"], system["test"]]), list)


def test_clip_bounds_predictions(system):
    m = _model(clip=(0.0, 0.5), lm=LMOptions(epochs=50)).fit(system["train"])
    for mode in ("one-step", "free-run"):
        p = m.predict(system["test"], mode=mode)
        ok = np.isfinite(p)
        assert p[ok].min() >= 0.0 and p[ok].max() <= 0.5


def test_nfir_model_without_output_feedback():
    rng = np.random.default_rng(5)
    u = rng.uniform(-1, 1, 2000)
    y = np.r_[0.0, np.tanh(2 * u[:-1])]
    m = NARXRegressor(inputs=["u"], output="y", lags={"u": [1]}, hidden=(5,), lm=LMOptions(epochs=200))
    m.fit({"u": u, "y": y})
    p = m.predict({"u": u}, mode="free-run")  # no output column needed without feedback
    assert nrmse(p, y) < 0.01


# ------------------------------------------------------------------------------ storage, sklearn
def test_save_load_round_trip_identical_predictions(tmp_path, system, fitted):
    fitted.save(tmp_path / "narx")
    assert (tmp_path / "narx" / "config.json").is_file() and (tmp_path / "narx" / "weights.npz").is_file()
    loaded = NARXRegressor.load(tmp_path / "narx")
    for mode in ("one-step", "free-run"):
        np.testing.assert_array_equal(
            loaded.predict(system["test"], mode=mode), fitted.predict(system["test"], mode=mode)
        )
    assert loaded.lags == fitted.lags and loaded.feature_names_ == fitted.feature_names_
    assert loaded.get_params().keys() == fitted.get_params().keys()


def test_mlp_save_load_and_basic_fit(tmp_path):
    rng = np.random.default_rng(1)
    X = rng.uniform(-2, 3, (800, 2))
    y = np.sin(X[:, 0]) * 5 + X[:, 1] ** 2
    m = LMMLPRegressor(hidden=(8,), seed=3).fit(X, y)
    assert m.predict(X).shape == (800,)
    assert m.score(X, y) > 0.999
    assert m.result_.n_residuals == 680  # last 15% held out (block split)
    m.save(tmp_path / "mlp")
    m2 = LMMLPRegressor.load(tmp_path / "mlp")
    np.testing.assert_array_equal(m2.predict(X), m.predict(X))
    Y2 = np.c_[y, -y]
    mm = LMMLPRegressor(hidden=(8,), normalize="standard", lm=LMOptions(epochs=50)).fit(X, Y2)
    assert mm.predict(X).shape == (800, 2)
    mm.save(tmp_path / "mlp2")
    np.testing.assert_array_equal(LMMLPRegressor.load(tmp_path / "mlp2").predict(X), mm.predict(X))
    with pytest.raises(DataError, match="config.json"):
        LMMLPRegressor.load(tmp_path / "missing")
    with pytest.raises(DataError, match="NARXRegressor"):
        NARXRegressor.load(tmp_path / "mlp")


def test_mlp_bayesian_regularization_and_explicit_validation():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (300, 1))
    y = np.sin(3 * X[:, 0]) + 0.1 * rng.standard_normal(300)
    m = LMMLPRegressor(hidden=(20,), lm=LMOptions(regularization="bayes", epochs=200), val_fraction=0.0).fit(X, y)
    assert m.result_.gamma < m.result_.n_params
    Xt = np.linspace(-1, 1, 100)[:, None]
    assert np.mean((m.predict(Xt) - np.sin(3 * Xt[:, 0])) ** 2) < 0.01
    m2 = LMMLPRegressor(hidden=(5,)).fit(X[:200], y[:200], validation=(X[200:], y[200:]))
    assert m2.result_.n_residuals == 200
    with pytest.raises(TypeError):  # one spelling of the validation data: validation=(X_val, y_val)
        LMMLPRegressor(hidden=(5,)).fit(X[:200], y[:200], X[200:], y[200:])


def test_lm_options_are_spelled_once_and_old_configs_load(tmp_path, system):
    """``lm=LMOptions(...)`` is the one spelling of the LM options: a flat keyword (``mu=``) is no parameter, an
    ``lm`` that is not an LMOptions raises; a config written when the options were flat parameters loads with
    them folded into ``lm`` (same options, same predictions)."""
    import json

    val = system["train"][2]
    b = _model(lm=LMOptions(epochs=15, mu=1e-2, max_fail=None)).fit(system["train"][:2], validation=val)
    assert b.lm_options_ == LMOptions(epochs=15, mu=1e-2, max_fail=None)
    assert "mu" not in b.get_params() and "epochs" not in b.get_params()
    with pytest.raises(TypeError, match="mu"):
        _model(mu=1e-2)
    with pytest.raises(RuntimeError, match="lm must be an LMOptions"):
        _model(lm={"epochs": 15}).fit(system["train"][:1])
    assert _model().fit(system["train"][:1], validation=val).lm_options_ == LMOptions()
    b.save(tmp_path / "m")
    loaded = NARXRegressor.load(tmp_path / "m")
    assert loaded.lm == b.lm and loaded.lm_options_ == b.lm_options_
    np.testing.assert_array_equal(loaded.predict(system["test"]), b.predict(system["test"]))
    # the layout of a config written before: the options as flat parameters (all of them), no "lm"
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    cfg["params"].update(cfg["params"].pop("lm"))
    for k in ("patience", "tol"):  # options added after the flat keywords
        del cfg["params"][k]
    (tmp_path / "m" / "config.json").write_text(json.dumps(cfg))
    old = NARXRegressor.load(tmp_path / "m")
    assert old.lm_options_ == b.lm_options_ and "mu" not in old.get_params()
    np.testing.assert_array_equal(old.predict(system["test"]), b.predict(system["test"]))


def test_score_is_mean_r2_over_records(system, fitted):
    """NARX score = the mean of the per-record R^2 (scikit-learn's uniform average over outputs)."""
    recs = [system["test"], system["train"][0]]
    per = []
    for r in recs:
        p = fitted.predict(r)
        ok = np.isfinite(p)
        per.append(1 - np.sum((r["y"][ok] - p[ok]) ** 2) / np.sum((r["y"][ok] - r["y"][ok].mean()) ** 2))
    assert fitted.score(recs) == pytest.approx(np.mean(per), rel=1e-12)
    assert fitted.score(recs[0]) == pytest.approx(per[0], rel=1e-12)


def test_same_seed_same_weights_and_clone(system):
    a = _model(lm=LMOptions(epochs=20)).fit(system["train"])
    b = _model(lm=LMOptions(epochs=20)).fit(system["train"])
    c = _model(lm=LMOptions(epochs=20), seed=1).fit(system["train"])
    for (Wa, ba), (Wb, bb) in zip(a.weights_, b.weights_, strict=True):
        assert np.array_equal(Wa, Wb) and np.array_equal(ba, bb)
    assert not np.array_equal(a.weights_[0][0], c.weights_[0][0])
    k = clone(a)
    assert k.get_params() == a.get_params() and not hasattr(k, "weights_")
    k.set_params(hidden=(4,), lag_step=2)
    assert k.hidden == (4,) and k.lag_step == 2
    mlp = clone(LMMLPRegressor(hidden=(3, 3), lm=LMOptions(l2=0.1, regularization="l2")))
    assert mlp.get_params()["hidden"] == (3, 3)
    X = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    w1 = LMMLPRegressor(hidden=(4,), seed=7, lm=LMOptions(epochs=10)).fit(X, X[:, 0] * X[:, 1]).weights_
    w2 = LMMLPRegressor(hidden=(4,), seed=7, lm=LMOptions(epochs=10)).fit(X, X[:, 0] * X[:, 1]).weights_
    assert all(np.array_equal(p, q) for (p, _), (q, _) in zip(w1, w2, strict=True))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lags": {"u": [1, -1], "y": [1]}}, "must be >= 0"),
        ({"lags": {"u": [1], "y": [0, 1]}}, "output feedback lags must be >= 1"),
        ({"lags": {"u": [1.5], "y": [1]}}, "must be integers"),
        ({"lags": {"u": [1, 1], "y": [1]}}, "duplicate"),
        ({"lags": {"u": [1], "v": [1]}}, "neither an input"),
        ({"lags": {"y": [1]}}, "input 'u' has no entry in lags"),
        ({"lags": {"u": "1"}}, "list of integers"),
        ({"lags": {}}, "non-empty"),
        ({"lags": None}, "lags is required"),
        ({"transforms": {"u": "log"}}, "not supported"),
        ({"transforms": {"w": "abs"}}, "no entry in lags"),
        ({"lag_step": 0}, "lag_step"),
        ({"inputs": ["u", "y"]}, "both an input and the output"),
        ({"clip": (1.0, 0.0)}, "min < max"),
    ],
)
def test_bad_specification_raises_value_error(system, kwargs, match):
    with pytest.raises(ValueError, match=match):
        _model(lm=LMOptions(epochs=1), **kwargs).fit(system["train"])


def test_bad_records_raise_value_error(system, fitted):
    with pytest.raises(ValueError, match="no column 'u'"):
        fitted.predict({"x": np.zeros(10), "y": np.zeros(10)})
    with pytest.raises(ValueError, match="same length"):
        _model(lm=LMOptions(epochs=1)).fit({"u": np.zeros(10), "y": np.zeros(9)})
    bad = {"u": np.zeros(20), "y": np.zeros(20)}
    bad["u"][7] = np.nan
    with pytest.raises(ValueError, match="sample 7"):
        _model(lm=LMOptions(epochs=1)).fit(bad)
    with pytest.raises(ValueError, match="longer than the largest lag"):
        _model(lm=LMOptions(epochs=1)).fit({"u": np.zeros(2), "y": np.zeros(2)})
    with pytest.raises(ValueError, match="record"):
        _model(lm=LMOptions(epochs=1)).fit(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="mode"):
        fitted.predict(system["test"], mode="simulate")


def test_normalization_and_init_helpers():
    a = np.array([[0.0, 5.0], [2.0, 5.0], [4.0, 5.0]])
    s, k = fit_normalization(a, "minmax")
    z = (a - s) * k
    np.testing.assert_allclose(z[:, 0], [-1, 0, 1])
    np.testing.assert_allclose(z[:, 1], 0)  # constant column: centred, scale 1
    layers = nguyen_widrow_init([3, 10, 1], np.random.default_rng(0))
    W, b = layers[0]
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), 0.7 * 10 ** (1 / 3))
    assert np.all(np.abs(b) <= 0.7 * 10 ** (1 / 3) + 1e-12)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.SkipTestWarning")
def test_mlp_passes_sklearn_estimator_checks():
    from sklearn.utils.estimator_checks import check_estimator

    check_estimator(LMMLPRegressor(hidden=(3,), lm=LMOptions(epochs=20)))

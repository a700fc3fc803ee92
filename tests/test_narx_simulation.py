"""Tests of output-error (simulation) training and of the plateau stopping rule (sysid.train.simulation, lm)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sysid._errors import DataError, FitError
from sysid.train import LMOptions, NARXRegressor, levenberg_marquardt
from sysid.train.simulation import Feedback, SimulationRecord, _SimulationProblem

SIGMA = 0.1


def simulate(T: int, rng: np.random.Generator, sigma: float = SIGMA) -> tuple[dict, np.ndarray]:
    """Output-error system: y_c(k) = 1.5 y_c(k-1) - 0.7 y_c(k-2) + 0.5 tanh(2 u(k-1)), y = y_c + e.

    The noise is on the measured output only (e ~ N(0, sigma^2), white), not in the recursion: the classic
    case where the one-step (series-parallel) fit is biased, because its regressors y(k-1), y(k-2) carry
    the noise (errors in variables). Poles at |z| = sqrt(0.7) = 0.84: lightly damped, so the bias shows in
    free run. Returns the measured record and the noise-free output.
    """
    u = rng.uniform(-1, 1, T)
    yc = np.zeros(T)
    for k in range(2, T):
        yc[k] = 1.5 * yc[k - 1] - 0.7 * yc[k - 2] + 0.5 * np.tanh(2 * u[k - 1])
    return {"u": u, "y": yc + sigma * rng.standard_normal(T)}, yc


def _rms(a: np.ndarray, b: np.ndarray, m: int) -> float:
    return float(np.sqrt(np.mean((a[m:] - b[m:]) ** 2)))


def test_output_error_training_reaches_the_noise_floor_where_one_step_is_biased():
    """Free-run RMSE against the noisy test measurement, compared with the floor: the true system's own
    free run against the same measurement (= the noise, 0.0995 here, sigma = 0.1).

    A model whose free-run error against the truth is eps scores sqrt(floor^2 + eps^2); within 5% of the
    floor means eps <= 0.32 sigma. The output-error model must meet that (and eps <= 0.3 sigma against the
    noise-free truth directly); the series-parallel model of the same network and data must miss it, and
    be at least twice as far from the truth (measured: 1.95 sigma against 0.12 sigma).
    """
    rng = np.random.default_rng(0)
    train = [simulate(1000, rng)[0] for _ in range(3)]
    test, clean = simulate(3000, rng)
    m = 2
    floor = _rms(clean, test["y"], m)
    kw = dict(inputs=["u"], output="y", lags={"u": [1], "y": [1, 2]}, hidden=(5,), seed=0)
    sp = NARXRegressor(**kw).fit(train)
    oe = NARXRegressor(**kw, loss="simulation", window=200, simulation_lm=LMOptions(epochs=100, patience=10)).fit(train)
    p_sp, p_oe = sp.predict(test, mode="free-run"), oe.predict(test, mode="free-run")
    assert _rms(p_oe, test["y"], m) <= 1.05 * floor
    assert _rms(p_oe, clean, m) <= 0.3 * SIGMA
    assert _rms(p_sp, test["y"], m) > 1.05 * floor
    assert _rms(p_sp, clean, m) > 2 * _rms(p_oe, clean, m)
    # the series-parallel stage of the output-error fit is the one-step model (same seed, same data split)
    assert all(np.array_equal(a, b) for (a, _), (b, _) in zip(oe.weights_one_step_, sp.weights_, strict=True))
    assert oe.result_one_step_.epochs == sp.result_.epochs
    assert oe.result_.stop_reason in ("max_fail", "patience", "epochs", "mu_max", "min_grad")


def _problem(clip, window=13, batch=3):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 5), torch.nn.Tanh(), torch.nn.Linear(5, 3), torch.nn.Sigmoid(),
                              torch.nn.Linear(3, 1)).double()
    rng = np.random.default_rng(0)
    recs = [SimulationRecord(rng.uniform(-1, 1, (T - 3, 4)), rng.uniform(-1, 1, T)) for T in (60, 47)]
    fb = Feedback(columns=(1, 3), shifts=(1, 3), transforms=(None, "abs"), x_shift=(0.1, 0.2), x_scale=(0.9, 1.3),
                  y_shift=0.05, y_scale=1.7, clip=clip)
    return _SimulationProblem(net, recs, fb, window, None, 50, batch)


@pytest.mark.parametrize("clip", [None, (-0.1, 0.12)])
def test_jacobian_through_the_recursion_matches_finite_differences(clip):
    """J^T r and J^T J of the windowed free run against central differences of the residuals.

    Two records (60 and 47 samples, so the last windows are partial), 13-sample windows advanced 3 at a
    time, feedback through lags 1 and 3 (one through abs), and with the clip half the outputs saturate.
    Central differences with h = 1e-6 have truncation error O(h^2 f''') ~ 1e-12 and rounding error
    ~ 1e-16 / h = 1e-10 relative: tolerance 1e-7.
    """
    prob = _problem(clip)
    p = prob.flat()
    r0 = prob.residuals(p).reshape(-1)
    if clip is not None:  # the clip must be active for the test to mean anything
        assert float(prob.sse(p)) != pytest.approx(float(_problem(None).sse(p)), rel=1e-3)
    G, g, s = prob.normal_equations(p)
    assert float(s) == pytest.approx(float(r0 @ r0), rel=1e-12)
    assert float(prob.sse(p)) == pytest.approx(float(s), rel=1e-12)
    h = 1e-6
    J = torch.empty(r0.numel(), p.numel(), dtype=p.dtype)
    for i in range(p.numel()):
        e = torch.zeros_like(p)
        e[i] = h
        J[:, i] = (prob.residuals(p + e).reshape(-1) - prob.residuals(p - e).reshape(-1)) / (2 * h)
    assert float((J.T @ r0 - g).abs().max() / g.abs().max()) < 1e-7
    assert float((J.T @ J - G).abs().max() / G.abs().max()) < 1e-7


def test_windows_are_seeded_and_never_cross_records():
    """Window residuals at their first sample use measured seeds only: a window-length change that keeps the
    window starts (13 vs 26 with 13-sample boundaries) leaves the shared samples' residuals unchanged."""
    a = _problem(None, window=13).residuals(_problem(None).flat())
    b = _problem(None, window=26).residuals(_problem(None).flat())
    # record 1 has 57 predicted samples: windows of 13 start at 0, 13, 26, 39, 52; of 26 at 0, 26, 52
    np.testing.assert_allclose(b[0, :13].numpy(), a[0].numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(b[1, :13].numpy(), a[2].numpy(), rtol=0, atol=1e-15)
    assert int((a[4] != 0).sum()) == 57 - 52  # partial last window, masked after the record's end
    with pytest.raises(FitError, match="feedback"):
        Feedback(columns=(), shifts=(), transforms=(), x_shift=(), x_scale=(), y_shift=0.0, y_scale=1.0)


def _rosenbrock_run(**kw):
    """LM on the Rosenbrock valley from (-1.2, 1) with a residual floor of 0.1 (the training loss keeps
    falling slowly towards 0.1^2 / 3 for ~45 epochs at this damping), and a validation loss that plateaus at
    0.3^2 / 2 as p0 -> 1 while the training loss is still falling."""

    def res(p):
        return torch.stack([10 * (p[1] - p[0] ** 2), 1 - p[0], torch.tensor(0.1, dtype=p.dtype)])

    def val(p):
        return torch.stack([torch.tensor(0.3, dtype=p.dtype), 0.5 * (1 - p[0])])

    p0 = torch.tensor([-1.2, 1.0], dtype=torch.float64)
    return levenberg_marquardt(res, p0, val_residual_fn=val, min_grad=0.0, max_fail=None, epochs=200, mu=10.0,
                               mu_dec=0.9, **kw)


def test_plateau_rule_stops_on_a_plateau_and_not_before():
    """The stop epoch is recomputed from trainlm's own history by the rule's definition
    (first e >= patience with best(e) > (1 - tol) * best(e - patience)); before it the validation loss
    was still improving by more than tol per patience epochs, and max_fail would never have stopped."""
    base = _rosenbrock_run()
    assert base.stop_reason != "patience"
    v = np.array(base.history["val_loss"])
    best = np.minimum.accumulate(v)
    patience, tol = 4, 1e-3
    expected = next(e for e in range(patience, len(best)) if not best[e] < (1 - tol) * best[e - patience])
    assert expected > 2 * patience  # the valley takes a while: a rule that fired early would fail here
    assert base.history["loss"][expected] > base.history["loss"][-1]  # training was still improving there
    r = _rosenbrock_run(patience=patience, tol=tol)
    assert r.stop_reason == "patience" and r.epochs == expected < base.epochs
    assert r.history["val_loss"] == base.history["val_loss"][: expected + 1]  # same path up to the stop
    assert np.all(np.diff(v[: expected + 1]) <= 0)  # never rising: max_fail alone would not stop
    # tol = 0 keeps going while the best improves at all
    assert _rosenbrock_run(patience=patience, tol=0.0).epochs > expected


def test_loss_option_and_bad_input():
    rng = np.random.default_rng(3)
    rec = simulate(300, rng)[0]
    with pytest.raises(DataError, match="needs output feedback"):
        NARXRegressor(inputs=["u"], output="y", lags={"u": [1]}, loss="simulation", lm=LMOptions(epochs=2)).fit(rec)
    with pytest.raises(DataError, match="loss must be"):
        NARXRegressor(inputs=["u"], output="y", lags={"u": [1], "y": [1]}, loss="ols").fit(rec)
    with pytest.raises(FitError, match="patience"):
        LMOptions(patience=0)
    m = NARXRegressor(inputs=["u"], output="y", lags={"u": [1], "y": [1, 2]}, hidden=(3,), lm=LMOptions(epochs=5),
                      loss="free-run", window=50, simulation_lm=LMOptions(epochs=3)).fit(rec)
    assert m.result_.epochs <= 3 and math.isfinite(m.result_.best_val_loss)


# ------------------------------------------------------------------------------ the narx command
def _damper_csv(path, dt: float, seconds: float = 4.0) -> None:
    """A damper record of a viscous + stiffness element: f = c v + k x (c = 2000 N s/m, k = 1e4 N/m)."""
    import pandas as pd

    t = np.arange(int(round(seconds / dt))) * dt
    x = 0.01 * np.sin(2 * np.pi * 1.5 * t) + 0.004 * np.sin(2 * np.pi * 3.7 * t)
    v = 0.01 * 2 * np.pi * 1.5 * np.cos(2 * np.pi * 1.5 * t) + 0.004 * 2 * np.pi * 3.7 * np.cos(2 * np.pi * 3.7 * t)
    pd.DataFrame({"t": t, "x": x, "v": v, "f": 2000 * v + 1e4 * x, "i": np.full(t.size, 0.5)}).to_csv(path, index=False)


@pytest.mark.e2e
def test_narx_command_refuses_mixed_sample_rates_and_resamples(tmp_path):
    """Lags count samples: records at 1 ms and 2 ms are refused (exit 2, one line naming both rates) unless
    --resample makes them one rate; the card records the resampling."""
    import json
    import subprocess
    import sys

    _damper_csv(tmp_path / "a.csv", 1e-3)
    _damper_csv(tmp_path / "b.csv", 2e-3)
    argv = [sys.executable, "-m", "sysid.fit", "narx", "--data", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
            "--inputs", "x,v", "--output", "f", "--lags", "x=0:1,v=0:1", "--hidden", "3", "--epochs", "40", "--quiet",
            "--out", str(tmp_path / "m")]
    r = subprocess.run(argv, capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "1 ms" in r.stderr and "2 ms" in r.stderr and "--resample" in r.stderr
    assert not (tmp_path / "m").exists()
    r = subprocess.run([*argv, "--resample", "2ms"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    card = json.loads((tmp_path / "m" / "card.json").read_text())
    assert any("2 ms" in n for n in card["data_notes"])
    # f is exactly linear in x, v: a tanh network in its linear range represents it, so a converged fit is near
    # zero error; 0.05 only guards against a broken data path (a wrong rate or column gives NRMSE ~ 1)
    assert card["metrics"]["train"]["nrmse"] < 0.05


@pytest.mark.e2e
def test_narx_command_simulation_loss_card_has_before_and_after(tmp_path):
    import json

    import pandas as pd

    from sysid.fit import main

    rng = np.random.default_rng(4)
    for name, T in (("train", 1500), ("val", 600)):
        pd.DataFrame(simulate(T, rng)[0]).to_csv(tmp_path / f"{name}.csv", index=False)
    out = tmp_path / "m"
    assert main(["narx", "--data", str(tmp_path / "train.csv"), "--validate", str(tmp_path / "val.csv"), "--inputs",
                 "u", "--output", "y", "--lags", "u=1,y=1:2", "--hidden", "4", "--loss", "simulation", "--sim-epochs",
                 "10", "--quiet", "--out", str(out)]) == 0
    card = json.loads((out / "card.json").read_text())
    met = card["metrics"]
    for key in ("validation", "validation_one-step", "validation_before", "validation_one-step_before"):
        assert key in met
    assert met["validation"]["mode"] == "free-run" and met["validation"]["stage"] == "after fine-tuning"
    # the fine-tuning is early-stopped on this free-run error, so it cannot end worse than it started
    assert met["validation"]["nrmse"] <= met["validation_before"]["nrmse"] * (1 + 1e-9)
    assert card["training_stages"]["simulation_stage"]["epochs"] <= 10
    assert "Output-error fine-tuning" in (out / "model_card.md").read_text()


def test_narx_search_scores_trials_in_free_run_and_writes_the_best(tmp_path):
    """Two trials of the generic NARX search: output lags are in the space, the score is the free-run NRMSE of
    the search-validation record (recomputed here from the trial's model), and the best trial's folder is
    written by the narx recipe with the fine-tuning."""
    import json

    import optuna

    from sysid.networks.series import _metrics, _predict
    from sysid.search.narx_setup import narx_setup
    from sysid.search.objectives import SPACES, make_objective

    rng = np.random.default_rng(5)
    train = [{**simulate(800, rng)[0], "name": "t0"}]
    val = [{**simulate(400, rng)[0], "name": "v0"}]
    setup = narx_setup(train, val, inputs=["u"], output="y", source="test", sim_epochs=3)
    assert "output_lags" in SPACES[setup.space]
    assert "output_lags" not in SPACES[narx_setup(train, val, inputs=["u"], output="y", no_feedback=True).space]
    models = []

    def fit(p, **kw):
        models.append(setup.fit(p, **kw))
        return models[-1]

    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(make_objective(setup.space, fit, setup.score, epochs=5, seed=0), n_trials=2)
    for t, m in zip(study.trials, models, strict=True):
        assert m._has_feedback() and m.lags["y"] == list(range(1, t.params["output_lags"] + 1))
        free = _metrics(val, _predict(m, val, "y", "free-run", False), "y", m.max_shift_)["nrmse"]
        assert t.value == pytest.approx(free, rel=1e-12)
    info = type("Info", (), {"summary": {"best_params": study.best_params}, "markdown": lambda self, out: "search"})()
    card = setup.write_best(study.best_params, info, tmp_path / "best", seed=0, lm={"epochs": 5})
    assert card["loss"] == "simulation" and "validation_before" in card["metrics"]
    assert json.loads((tmp_path / "best" / "card.json").read_text())["search"] == {"best_params": study.best_params}

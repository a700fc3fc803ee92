"""The main job end to end (--quick), stage reuse by content key, and the CLIs' bad-input behaviour."""

import json
import subprocess
import sys

import pytest

from sysid.fit import main


@pytest.mark.e2e
def test_quick_pipeline_writes_every_card_and_index(quick_reports):
    out = quick_reports
    assert not (out / "bouc-wen-utfsm_mts-per-current").exists()  # descriptive: the full run only
    for d in ("bouc-wen-rotary_mr", "bouc-wen-utfsm_mts",
              "nn-mrc-rotary_mr/reference/model", "nn-mrc-rotary_mr/inverse/model", "nn-mrc-utfsm_mts/inverse/model"):
        card = json.loads((out / d / "card.json").read_text())
        assert card["model_type"] and card["metrics"], d
        assert (out / d / "model_card.md").exists() and (out / d.split("/")[0] / "stage.json").exists()
    for chain in ("nn-mrc-rotary_mr", "nn-mrc-utfsm_mts"):
        recipe = json.loads((out / chain / "card.json").read_text())
        assert recipe["model_type"] == "nn_mrc_recipe" and recipe["pairs"][0]["seed"] == 0
        rows = recipe["rounds"]["0"]
        # round 0 learns the expert's states, round 1 those NN-MRC met; the kept round has the best round score
        assert [r["round"] for r in rows] == [0, 1] and rows[1]["total_inv_samples"] > rows[0]["total_inv_samples"]
        best = recipe["pairs"][0]["best_round"]
        assert rows[best]["score"] == min(r["score"] for r in rows)
        inv = json.loads((out / chain / "inverse" / "model" / "card.json").read_text())
        assert inv["closed_loop"]["force_history"] == "measured" and inv["fs_hz"] == 1000.0
        # the round score is the worse of the validation and training-harmonic scores; the card keeps the first
        assert rows[best]["score"] == max(rows[best]["validation_score"], rows[best]["band_score"])
        assert inv["closed_loop"]["validation"]["score"] == pytest.approx(rows[best]["validation_score"], rel=1e-12)
    res = json.loads((out / "closed-loop" / "results.json").read_text())
    for k in ("passive_viscous", "passive_off", "passive_on", "mr_viscous", "nn_mrc", "ideal_fns",
              "exact_inverse_fns", "clipped_optimal"):
        assert k in res["harmonic"] and k in res["sweep"]
    # the tuned networks: a stage per chain, evaluated beside NN-MRC with their own acceptance
    for chain in ("tune-loop-rotary_mr", "tune-loop-utfsm_mts"):
        tuned = json.loads((out / chain / "card.json").read_text())
        assert tuned["model_type"] == "nn_mrc_tuned" and tuned["pairs"][0]["pair"] == "model"
        assert tuned["pairs"][0]["validation_after"] <= tuned["pairs"][0]["validation_before"]
        assert (out / chain / "inverse" / "model" / "policy.json").exists()
    assert "nn_mrc_tuned" in res["harmonic"] and "nn_mrc_tuned" in res["sweep"] and res["acceptance_tuned"]
    # the real damper's chain: its Spencer card is the plant, on the reference frame sized for it
    utfsm = json.loads((out / "closed-loop-utfsm_mts" / "results.json").read_text())
    assert "nn_mrc_tuned" in utfsm["harmonic"]
    assert utfsm["protocol"]["plant"]["model_class"] == "SpencerBoucWen"
    assert utfsm["protocol"]["frame"]["kind"] == "scaled"
    index = (out / "index.md").read_text()
    assert "Acceptance" in index and "nn-mrc-rotary_mr/model_card.md" in index
    assert "closed-loop-utfsm_mts" in index and "loop-trained NN-MRC pairs" in index
    assert "tuned on the closed-loop response" in index


def _criteria(quick_reports):
    res = json.loads((quick_reports / "closed-loop" / "results.json").read_text())
    return res, {c["name"]: c for c in res["acceptance"]["criteria"]}


@pytest.mark.e2e
def test_quick_closed_loop_acceptance_sweep(quick_reports):
    """The sweep criteria of the --quick run (docs/method.md section 7) are judged as stated: NN-MRC's peak x5
    against 0.95 x the optimal viscous damper's and below the best passive-on peak, pass exactly when the value
    is within the threshold. Whether the quick networks pass is the report's finding (one aggregation round, 60
    epochs: they are not the full run's)."""
    res, crit = _criteria(quick_reports)
    # x5 harmonic and sweep (3), the realisation against the exact inverse (3), random x5 RMS, a5; the robustness
    # two need --robustness
    assert len(crit) == 8
    sweep = {n: c for n, c in crit.items() if n.startswith("sweep peak x5") and c["tests"] == "controller"}
    assert len(sweep) == 2
    peak = res["sweep"]["nn_mrc"]["x5_peak"]
    for n, c in sweep.items():
        assert c["value"] == pytest.approx(peak, rel=1e-5), n
        assert c["pass"] == (c["value"] < c["threshold"] or (c["value"] <= c["threshold"] and "<=" in n)), n
    viscous = [c for n, c in sweep.items() if "viscous" in n][0]
    assert viscous["threshold"] == pytest.approx(0.95 * res["sweep"]["passive_viscous"]["x5_peak"], rel=1e-5)


@pytest.mark.e2e
def test_quick_closed_loop_acceptance_harmonic(quick_reports):
    """The harmonic criteria of the --quick run are judged as stated: x5 against 0.85 x the best viscous damper's
    and against 1.10 x the exact inverse's, pass exactly when the value is within the threshold.

    Whether NN-MRC passes them is the report's finding, not a test's: the quick run's networks (one aggregation
    round, 60 epochs) are not the full run's.
    """
    res, crit = _criteria(quick_reports)
    harm = {n: c for n, c in crit.items() if n.startswith("harmonic x5")}
    assert len(harm) == 2
    x5 = res["harmonic"]["nn_mrc"]["x5"]
    viscous = res["harmonic"]["passive_viscous"]["x5"]
    exact = res["harmonic"]["exact_inverse_fns"]["x5"]
    limits = {"harmonic x5: nn_mrc <= 0.85 x best passive viscous": 0.85 * viscous,
              "harmonic x5: nn_mrc within 10% of exact_inverse_fns (not more than 10% above)": 1.10 * exact}
    assert set(harm) == set(limits)
    for n, c in harm.items():
        assert c["value"] == pytest.approx(x5, rel=1e-5) and c["threshold"] == pytest.approx(limits[n], rel=1e-5)
        assert c["pass"] == (c["value"] <= c["threshold"]), n


@pytest.mark.e2e
def test_quick_closed_loop_report_explains_misses(quick_reports):
    """Where a criterion misses, the report says so and shows why (force tracking, saturation, lag, error split)."""
    res, crit = _criteria(quick_reports)
    table = (quick_reports / "closed-loop" / "table.md").read_text()
    for c in crit.values():
        assert ("PASS" if c["pass"] else "FAIL") in table
    assert "force tracking" in table and "error split" in table and "current-filter lag" in table


@pytest.mark.e2e
def test_rerun_reuses_stages_by_content_key(quick_reports, capsys):
    rc = main(["pipeline", "--quick", "--out", str(quick_reports), "--stage", "nn-mrc-rotary_mr"])
    assert rc == 0
    assert "nn-mrc-rotary_mr       reused" in capsys.readouterr().out


@pytest.mark.e2e
def test_unknown_stage_is_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sysid.fit", "pipeline", "--out", str(tmp_path), "--stage", "nope"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "unknown stage 'nope'" in r.stderr


@pytest.mark.parametrize("argv, msg", [
    (["inverse", "--data", "missing.csv", "--out", "OUT"], "no such file"),
    (["narx", "--data", "DATA", "--inputs", "u", "--output", "y", "--lags", "u=0:2,y=one", "--out", "OUT"],
     "not an integer range"),
    (["reference", "--epochs", "0", "--out", "OUT"], "--epochs must be at least 1"),
    (["nn-mrc", "--seeds", "0,0.5", "--out", "OUT"], "distinct integer seeds"),
    (["nn-mrc", "--damper", "missing-card", "--out", "OUT"], "missing-card"),
])
@pytest.mark.e2e
def test_network_cli_bad_input(tmp_path, argv, msg):
    import numpy as np
    import pandas as pd

    data = tmp_path / "d.csv"
    pd.DataFrame({"u": np.zeros(50), "y": np.zeros(50)}).to_csv(data, index=False)
    argv = [str(tmp_path / "o") if a == "OUT" else str(data) if a == "DATA" else a for a in argv]
    r = subprocess.run([sys.executable, "-m", "sysid.fit", *argv], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert msg in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.e2e
def test_predict_cli_runs_a_network(quick_reports, tmp_path):
    import numpy as np
    import pandas as pd

    from sysid.datasets import load_dataset

    r = load_dataset("rotary_mr", split="validation")["validation"][0]
    src = tmp_path / "val.csv"
    df = r.to_frame().iloc[:3000]
    df["v_mm"] = df["v"] * 1e3
    df.drop(columns=["v"]).to_csv(src, index=False)
    out = tmp_path / "pred.csv"
    rc = subprocess.run([sys.executable, "-m", "sysid.predict", "--model", str(quick_reports / "nn-mrc-rotary_mr" /
                         "reference" / "model"), "--data", str(src), "--out", str(out), "--columns", "v=v_mm",
                         "--units", "v=mm/s"], capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    pred = pd.read_csv(out)
    p = pred["f_pred"].to_numpy()
    # the reference network's output is a force over the gain [m]: half the stroke at most
    assert p[~np.isnan(p)].size > 2900 and np.nanmax(np.abs(p)) < np.abs(df["x"]).max() * 1.5 + 1e-3


@pytest.mark.e2e
def test_narx_cli_fit_and_predict_roundtrip(tmp_path):
    """Generic NARX on a CSV: the CLI fits a known nonlinear ARX system and predict reproduces the card."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)

    def system(n):
        u = rng.uniform(-1, 1, n)
        y = np.zeros(n)
        for k in range(2, n):
            y[k] = 0.6 * y[k - 1] - 0.1 * y[k - 2] + np.tanh(u[k - 1]) + 0.2 * u[k - 2] ** 2
        return pd.DataFrame({"u": u, "y": y + rng.normal(0, 0.01, n)})

    system(1500).to_csv(tmp_path / "train.csv", index=False)
    system(600).to_csv(tmp_path / "val.csv", index=False)
    out = tmp_path / "m"
    assert main(["narx", "--data", str(tmp_path / "train.csv"), "--validate", str(tmp_path / "val.csv"),
                 "--inputs", "u", "--output", "y", "--lags", "u=1:2,y=1:2", "--hidden", "6", "--epochs", "60",
                 "--quiet", "--out", str(out)]) == 0
    card = json.loads((out / "card.json").read_text())
    # free-run NRMSE near the noise floor (noise std 0.01 vs output std ~0.7 -> floor ~0.015)
    assert card["metrics"]["validation"]["mode"] == "free-run"
    assert card["metrics"]["validation"]["nrmse"] < 0.05
    r = subprocess.run([sys.executable, "-m", "sysid.predict", "--model", str(out), "--data", str(tmp_path / "val.csv"),
                        "--out", str(tmp_path / "p.csv"), "--mode", "free-run"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    p = pd.read_csv(tmp_path / "p.csv")
    from sysid.metrics import regression_metrics

    assert regression_metrics(p["y"], p["y_pred"])["nrmse"] == pytest.approx(card["metrics"]["validation"]["nrmse"],
                                                                              rel=1e-6)


def test_ci_runs_the_readme_commands():
    """.ci/run holds the README's test command verbatim, and the fresh-machine check reads the main-job one."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    blocks = readme.split("## The two commands", 1)[1].split("```bash")[1:3]
    main_cmd, test_cmd = ([ln for ln in b.split("```")[0].splitlines() if ln and not ln.startswith("#")][0]
                          for b in blocks)
    assert "python -m sysid.fit pipeline" in main_cmd
    assert "pytest" in test_cmd
    assert test_cmd in (root / ".ci" / "run").read_text()
    assert "fresh-machine-check" in (root / ".ci" / "run").read_text()


def test_readme_headline_numbers_are_the_committed_results():
    """Every number of the README's headline closed-loop table and acceptance list is read from the committed
    ``reports/closed-loop/results.json`` (to the printed precision), so the README cannot go stale silently."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    res = json.loads((root / "reports" / "closed-loop" / "results.json").read_text())
    text = (root / "README.md").read_text().split("## Headline results", 1)[1].split("## A 5-minute tour", 1)[0]
    rows = {
        "optimal viscous damper (ideal force)": "passive_viscous", "MR damper at 0 A": "passive_off",
        "MR damper at constant current (tuned)": "passive_on", "MR + inverse NN tracking viscous": "mr_viscous",
        "**NN-MRC** (reference NN -> inverse NN -> MR)": "nn_mrc", "ideal friction + negative stiffness": "ideal_fns",
        "MR + exact model inverse tracking F+NS": "exact_inverse_fns", "clipped-optimal (Dyke 1996)": "clipped_optimal",
        "F+NS by the Heaviside rule (MR on/off, no inverse)": "heaviside_fns",
        "clipped-optimal on a Kalman estimate (Dyke 1996 sensors)": "clipped_optimal_kf",
        "Lyapunov control (Leitmann 1994)": "lyapunov",
        "decentralised bang-bang (McClamroch and Gavin 1995)": "decentralised_bang_bang",
        "maximum energy dissipation (Jansen and Dyke 2000)": "max_energy_dissipation",
        "modulated homogeneous friction (Inaudi 1997)": "modulated_friction",
    }
    seen = 0
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in rows:
            k = rows[cells[0]]
            want = [1e3 * res["harmonic"][k]["x5"], 1e3 * res["sweep"][k]["x5_peak"], 1e3 * res["random"][k]["x5_rms"]]
            got = [float(cells[1]), float(cells[3]), float(cells[4])]
            assert got == pytest.approx(want, abs=0.051), (cells[0], got, want)
            seen += 1
    assert seen == len(rows)
    for c in res["acceptance"]["criteria"]:
        line = f"{'PASS' if c['pass'] else '**FAIL**'}: {c['name']} (ratio {c['ratio']:.3f})"
        assert line in text, line

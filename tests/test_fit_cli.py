"""``python -m sysid.fit bouc-wen`` end to end: outputs, formats, prediction, and clean failures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.data import save_record
from sysid.datasets import load_dataset
from sysid.fit import main
from sysid.identification import load_model
from sysid.predict import main as predict_main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Five constant-current records (10 mm, 1 Hz, 0-2 A) and one random-current record, and a validation
    record, as CSV with the displacement in mm in a column 'disp' and the force in a column 'force'."""
    d = load_dataset("rotary_mr")
    root = tmp_path_factory.mktemp("cli")
    train = [r for r in d["train"] if r.meta["frequency"] == 1.0 and r.meta["amplitude"] == 0.01
             and r.meta["current"] != "random"]
    train += [r for r in d["train"] if r.meta["current"] == "random"][:1]

    def write(r, path):
        frame = r.to_frame().rename(columns={"x": "disp", "f": "force"})
        frame["disp"] *= 1e3
        frame.to_csv(path, index=False)

    for sub in ("train", "two", "si"):
        (root / sub).mkdir()
    for r in train:
        write(r, root / "train" / f"{r.name}.csv")
        save_record(r, root / "si" / f"{r.name}.csv")
    for r in train[:5:4]:  # 0 A and 2 A only
        write(r, root / "two" / f"{r.name}.csv")
    write(d["validation"][0], root / "val.csv")
    return root


def run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.e2e
def test_cli_writes_card_and_loadable_model(files, tmp_path, capsys):
    out = tmp_path / "fit"
    rc, so, se = run(["bouc-wen", "--data", str(files / "train"), "--validate", str(files / "val.csv"),
                      "--columns", "x=disp,f=force", "--units", "x=mm", "--model", "classic", "--out", str(out),
                      "--budget", "quick", "--seed", "1"], capsys)
    assert rc == 0, se
    assert "global: generation" in so and "local: iteration" in so  # progress
    for name in ("model_card.md", "card.json", "parameters.json", "loops.png", "validation_timeseries.png",
                 "residuals.png", "current_dependence.png"):
        assert (out / name).exists(), name
    card = json.loads((out / "card.json").read_text())
    assert card["model_type"] == "bouc-wen-classic"
    for p in card["parameters"].values():
        assert {"value", "stderr", "min", "max", "vary"} <= set(p)
    assert card["parameters"]["A"]["vary"] is False and "scale symmetry" in card["parameters"]["A"]["note"]
    for split in ("train", "validation"):
        assert {"rmse", "nrmse", "fit_percent"} <= set(card["metrics"][split])
    assert card["metrics"]["validation"]["nrmse"] < 0.05
    assert set(card["metrics_by_factor"]["train"]) == {"amplitude", "frequency", "current"}
    assert card["records"]["validation"][0]["energy_kind"] == "total"
    assert "command" in card["provenance"] and card["provenance"]["seed"] == 1
    md = (out / "model_card.md").read_text()
    for head in ("## Model details", "## Parameters", "## Identifiability", "## Fit statistics",
                 "## Intended use and operating range", "## Metrics by factor", "## Caveats", "## Reproduction"):
        assert head in md
    m = load_model(out)
    assert m.A == 1000.0 and np.isfinite(m.eta)  # eta identified from the random-current record
    # prediction through sysid.predict, same mapping
    pred = tmp_path / "pred.csv"
    rc = predict_main(["--model", str(out), "--data", str(files / "val.csv"), "--out", str(pred),
                       "--columns", "x=disp,f=force", "--units", "x=mm"])
    assert rc == 0
    df = pd.read_csv(pred)
    assert "f_pred" in df and np.sqrt(np.mean((df["f_pred"] - df["force"]) ** 2)) < 0.5  # noise is 0.2 N


@pytest.mark.e2e
def test_cli_per_current(files, tmp_path, capsys):
    out = tmp_path / "pc"
    rc, so, se = run(["bouc-wen", "--data", str(files / "si"), "--mode", "per-current", "--out", str(out),
                      "--budget", "quick", "--quiet"], capsys)
    assert rc == 0, se
    card = json.loads((out / "card.json").read_text())
    assert card["mode"] == "per-current" and len(card["fit"]) == 5
    assert "Fy[1A]" in card["parameters"] and len(card["excluded_records"]) == 1
    assert load_model(out).levels == [0.0, 0.5, 1.0, 1.5, 2.0]


def _fails(argv, out, capsys, match):
    rc, so, se = run(argv, capsys)
    assert rc == 2
    lines = se.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], se
    assert not out.exists() or not any(out.iterdir())
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]  # no temp folder left


def test_cli_too_few_current_levels_writes_nothing(files, tmp_path, capsys):
    out = tmp_path / "bad"
    _fails(["bouc-wen", "--data", str(files / "two"), "--columns", "x=disp,f=force", "--units", "x=mm", "--out",
            str(out), "--budget", "quick"], out, capsys, "too few current levels")


def test_cli_no_convergence_writes_nothing(files, tmp_path, capsys):
    out = tmp_path / "bad2"
    _fails(["bouc-wen", "--data", str(files / "si"), "--out", str(out), "--maxiter", "0", "--max-nfev", "1"],
           out, capsys, "did not converge")


def test_cli_bad_arguments(files, tmp_path, capsys):
    out = tmp_path / "bad3"
    _fails(["bouc-wen", "--dataset", "rotary_mr", "--data", str(files / "si"), "--out", str(out)], out, capsys,
           "not both")
    _fails(["bouc-wen", "--out", str(out)], out, capsys, "no training data")
    _fails(["bouc-wen", "--data", str(files / "val.csv"), "--out", str(out)], out, capsys, "column")
    _fails(["bouc-wen", "--data", str(files / "si"), "--fix", "eta=fast", "--out", str(out)], out, capsys,
           "not a number")


def test_predict_gives_a_grey_box_networks_whole_force_at_its_rate(tmp_path):
    """The committed grey-box NARX card models f - f_bw and carries its Bouc-Wen card: predict returns the whole
    force at the network's 5 ms rate, and refuses a table at another rate (the lags count samples)."""
    card = Path(__file__).resolve().parents[1] / "reports" / "narx-utfsm_mts"
    for dt, name in ((5e-3, "in.csv"), (1e-3, "fast.csv")):
        t = np.arange(int(1.5 / dt)) * dt
        x = 0.01 * np.sin(2 * np.pi * 2 * t)
        pd.DataFrame({"t": t, "x": x, "v": np.gradient(x, dt), "i": 0.5, "f": 0.0}).to_csv(tmp_path / name,
                                                                                         index=False)
    assert predict_main(["--model", str(card), "--data", str(tmp_path / "in.csv"), "--out",
                         str(tmp_path / "p.csv")]) == 0
    df = pd.read_csv(tmp_path / "p.csv")
    assert "f_residual_pred" not in df and np.isfinite(df["f_pred"].iloc[10:]).all()
    assert np.abs(df["f_pred"].iloc[10:]).max() > 10.0  # a force of the damper's size, not a small residual
    assert predict_main(["--model", str(card), "--data", str(tmp_path / "fast.csv"), "--out",
                         str(tmp_path / "q.csv")]) == 2
    assert not (tmp_path / "q.csv").exists()

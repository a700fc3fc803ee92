"""``python -m sysid.evaluate`` with loop-tuned networks: ``nn_mrc_tuned`` beside NN-MRC in every table, figure,
stress case and robustness scenario, its acceptance apart from NN-MRC's, and nothing of it without them.

Truth: the tuned pair 1 is the evaluated pair itself, so ``nn_mrc_tuned`` is the same controller as ``nn_mrc``
(same networks, same ``g``, same ``i_max``) and every one of its numbers equals NN-MRC's to the last digit; tuned
pair 2 is a copy with every weight scaled by 1.02 (another controller, judged as a pair of its own).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sysid.control import reference_frame
from sysid.control.standin import standin_inverse, standin_reference
from sysid.evaluate import EvalConfig, evaluate, main
from sysid.evaluate import _report as report_module
from sysid.evaluate.acceptance import TUNED

#: the committed classic fit to the data Table 1 generated (the covariance of the robustness study)
ROTARY = Path(__file__).resolve().parents[1] / "reports" / "bouc-wen-rotary_mr"

#: a small protocol with every part NN-MRC is in (sweep, random, stress, robustness); two sweep points
SMALL = dict(quick=True, sweep_ratios=(0.95, 1.1), n_transient=8, n_measure=2, n_transient_mr_const=8,
             currents=(1.0,), clip_r=(3e-3,), random_duration=6.0, random_transient=1.0, n_random=3,
             intensity_levels=(0.3,), earthquake_pgas=(0.6,), n_stress_records=1, intensity_duration=6.0,
             earthquake_duration=6.0, robustness=True, n_plants=1, n_noise=1)


def _scaled(policy, factor: float):
    """``policy`` with every weight matrix scaled by ``factor`` (the same architecture, other weights)."""
    return dataclasses.replace(policy, layers=[(factor * np.asarray(W), np.asarray(b)) for W, b in policy.layers])


@pytest.fixture(scope="module")
def nets():
    return standin_inverse(seed=0), standin_reference(reference_frame().modal().omega0, seed=0)


@pytest.fixture(scope="module")
def tuned_pairs(nets):
    inv, ref = nets
    return [(inv, ref), (_scaled(inv, 1.02), _scaled(ref, 1.02))]


def _write_report(res: dict, responses: dict, out: Path) -> tuple[dict, dict[str, list[str]]]:
    """:func:`write_report`, every figure drawn but not encoded (a PNG costs seconds; the files are
    ``test_evaluate.py``'s): returns the results and, per figure, its legend entries and x tick labels."""
    import matplotlib.pyplot as plt

    legends: dict[str, list[str]] = {}

    def spy(fig, path, *a, **kw):
        texts = []
        for ax in fig.axes:
            if ax.get_legend() is not None:
                texts += [t.get_text() for t in ax.get_legend().get_texts()]
            texts += [t.get_text() for t in ax.get_xticklabels()]
        legends[Path(path).name] = texts
        plt.close(fig)
        return Path(path).name

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report_module, "save_figure", spy)
        res = report_module.write_report(res, responses, out)
    return res, legends


@pytest.fixture(scope="module")
def base(nets, tmp_path_factory):
    """The run without tuned networks, its report written."""
    out = tmp_path_factory.mktemp("without-tuned")
    res, responses = evaluate(*nets, config=EvalConfig(**SMALL), plant_card=ROTARY)
    return _write_report(res, responses, out)[0], out


@pytest.fixture(scope="module")
def tuned(nets, tuned_pairs, tmp_path_factory):
    """The run with two tuned pairs, its report written, and every figure's legend and tick labels."""
    out = tmp_path_factory.mktemp("with-tuned")
    res, responses = evaluate(*nets, config=EvalConfig(**SMALL), plant_card=ROTARY, tuned_pairs=tuned_pairs)
    res, legends = _write_report(res, responses, out)
    return res, out, legends


def _section(text: str, title: str) -> str:
    """The markdown section that starts with ``title`` (up to the next ``## `` heading)."""
    assert title in text, title
    return text.split(title, 1)[1].split("\n## ", 1)[0]


def test_the_tuned_controller_is_in_every_table_figure_stress_case_and_robustness_scenario(tuned):
    res, out, legends = tuned
    for group in ("harmonic", "sweep", "random"):
        keys = list(res[group])
        assert keys.index(TUNED) == keys.index("nn_mrc") + 1, group  # right after NN-MRC
    assert TUNED in res["stress"]["controllers"]
    assert all(TUNED in per for per in res["robustness"].values())
    assert res["protocol"]["robustness"]["variants"][TUNED] == res["harmonic"][TUNED]["variant"]
    assert res["pairs_tuned"]["n"] == 2 and [r["pair"] for r in res["pairs_tuned"]["rows"]] == [1, 2]
    assert "nn_mrc_tuned" in res["protocol"]["selection"]
    text = (out / "README.md").read_text()
    assert (out / "table.md").read_text().split("\n", 2)[2] in text  # the tables of table.md are the README's
    for title in ("## Random excitation", "## Accelerations", "## All controllers", "## Every variant",
                  "## Across intensities"):
        assert f"| {TUNED} |" in _section(text, title), title
    chatter = _section(text, "## Across intensities").split("The command over the stress cases", 1)[1]
    assert f"| {TUNED} |" in chatter
    assert TUNED in _section(text, "## Robustness (harmonic case)").split("\n|---", 1)[0]  # a column
    assert "loop-tuned networks: ours |" in _section(text, "## The paper's table beside ours")
    pairs = _section(text, "## NN-MRC with the loop-tuned networks, over the tuned pairs")
    assert "\n| 1 |" in pairs and "\n| 2 |" in pairs and "| mean +- std |" in pairs
    for name in ("loops", "current", "time_history"):
        assert f"{name}_{TUNED}.png" in res["figures"] and f"{name}_{TUNED}.png" in legends
    label = report_module.LABELS[TUNED]
    assert any(t.startswith(label) for t in legends["frequency_response.png"])
    assert TUNED in legends["stress.png"]
    assert "nn mrc tuned" in legends["robustness.png"]
    assert any(t.startswith(label) for t in legends[f"loops_{TUNED}.png"] + legends[f"time_history_{TUNED}.png"])


def test_with_identical_networks_the_tuned_controller_is_nn_mrc(tuned):
    """Tuned pair 1 is the evaluated pair: the same controller, so the same numbers to the last digit."""
    res = tuned[0]
    H, S, R = res["harmonic"], res["sweep"], res["random"]
    assert H[TUNED]["variant"] == H["nn_mrc"]["variant"]  # NN-MRC's g
    np.testing.assert_allclose(H[TUNED]["x5"], H["nn_mrc"]["x5"], rtol=1e-12)
    for vk, v in H["nn_mrc"]["variants"].items():
        np.testing.assert_allclose(H[TUNED]["variants"][vk]["x5"], v["x5"], rtol=1e-12)
    np.testing.assert_allclose(S[TUNED]["x5"], S["nn_mrc"]["x5"], rtol=1e-12)
    np.testing.assert_allclose(R[TUNED]["x5_rms"], R["nn_mrc"]["x5_rms"], rtol=1e-12)
    assert res["stress"]["controllers"][TUNED] == res["stress"]["controllers"]["nn_mrc"]
    for scen, per in res["robustness"].items():
        assert per[TUNED] == per["nn_mrc"], scen
    rows = res["pairs_tuned"]["rows"]
    assert rows[0]["x5"] == res["pairs"]["rows"][0]["x5"]
    assert rows[1]["x5"] != rows[0]["x5"]  # pair 2 has other weights: a run of its own
    assert res["meta"]["tuned_inverse"] == res["meta"]["inverse"]


def test_the_tuned_acceptance_is_reported_apart_and_nn_mrc_s_is_unchanged(base, tuned):
    (res0, out0), (res, out, _) = base, tuned
    assert res["acceptance"] == res0["acceptance"]  # NN-MRC judged exactly as without the tuned networks
    acc, acc_t = res["acceptance"], res["acceptance_tuned"]
    assert [c["id"] for c in acc_t["criteria"]] == [c["id"] for c in acc["criteria"]]
    assert all(TUNED in c["name"] and "nn_mrc " not in c["name"] for c in acc_t["criteria"])
    assert all(TUNED not in json.dumps(c) for c in acc["criteria"])
    for c, ct in zip(acc["criteria"], acc_t["criteria"], strict=True):
        assert ct["value"] == c["value"] and ct["threshold"] == c["threshold"]  # pair 1 is NN-MRC's pair
    for ct in acc_t["criteria"][:8]:  # every tuned pair judged (the robustness study runs the headline pair)
        assert len(ct["pairs"]) == 2
        assert ct["pass"] == all(p["pass"] for p in ct["pairs"])
    assert acc_t["all_pass"] == all(c["pass"] for c in acc_t["criteria"])
    assert acc_t["n_pass"] == sum(c["pass"] for c in acc_t["criteria"])
    text, text0 = (out / "README.md").read_text(), (out0 / "README.md").read_text()
    assert _section(text, "## Acceptance (NN-MRC)") == _section(text0, "## Acceptance (NN-MRC)")
    own = _section(text, "## Acceptance of the loop-tuned networks")
    assert f"| 1 | harmonic x5: {TUNED} <= 0.85 x best passive viscous |" in own
    assert "| pairs passing |" in own and "Reported beside the criteria" in own
    assert ("Why the NN-MRC (loop-tuned) misses:" in own) != acc_t["all_pass"]


def test_without_tuned_networks_nothing_of_them_is_run_or_written(base):
    res, out = base
    text = (out / "results.json").read_text()
    assert TUNED not in text
    assert not {"acceptance_tuned", "pairs_tuned"} & set(json.loads(text))
    assert "reference_network_tuned" not in res["diagnostics"] and "tuned_inverse" not in res["meta"]
    assert "loop-tuned" not in (out / "README.md").read_text()
    assert not [f for f in res["figures"] if TUNED in f] and not list(out.glob(f"*{TUNED}*"))


def test_a_tuned_pair_follows_the_gain_of_nn_mrc_with_the_same_pair(nets, tuned_pairs):
    """Tuned pair k takes the g NN-MRC chose with pair k (pair 1's where NN-MRC has no pair k)."""
    from sysid.control import Plant
    from sysid.control.calibration import calibrate
    from sysid.evaluate.families import build_families, choose_headlines
    from sysid.evaluate.protocol import passive_on_grid

    cfg = EvalConfig(**SMALL)
    fr, plant = reference_frame(), Plant.table1()
    three = [*tuned_pairs, tuned_pairs[1]]
    fam, diag, pairfam = build_families(calibrate(fr), fr, plant, [nets, nets], cfg, passive_on_grid(plant, cfg),
                                        tuned_pairs=three)
    allf = {**fam, **diag, **pairfam}
    assert [k for k in allf if k.startswith(TUNED)] == [TUNED, f"{TUNED}_pair2", f"{TUNED}_pair3"]
    assert allf[f"{TUNED}_pair2"].variants["g_exact"].inverse is three[1][0]
    assert allf[TUNED].variants["g_formula"].g == allf["nn_mrc"].variants["g_formula"].g
    allf["nn_mrc"].headline, allf["nn_mrc_pair2"].headline = "g_formula", "g_exact"  # as the validation chose
    choose_headlines(allf, lambda f, v: 1.0, lambda f, v: 1.0)
    assert [allf[k].headline for k in (TUNED, f"{TUNED}_pair2", f"{TUNED}_pair3")] == ["g_formula", "g_exact",
                                                                                     "g_formula"]
    # without tuned networks the entry is absent, not empty
    fam, diag, pairfam = build_families(calibrate(fr), fr, plant, [nets], cfg, passive_on_grid(plant, cfg))
    assert not any(k.startswith(TUNED) for k in {**fam, **diag, **pairfam})


def test_cli_passes_the_tuned_folders_paired_in_order_and_records_them(nets, tmp_path, monkeypatch, capsys):
    """--tuned-inverse / --tuned-reference load each folder as a policy, paired in order, into evaluate; the
    reproducing command line states them."""
    import sysid.evaluate
    from sysid._errors import SysidError
    from sysid.evaluate._cli import _command, build_parser

    inv, ref = nets
    for k, f in ((1, 1.0), (2, 1.02)):
        _scaled(inv, f).save(tmp_path / f"tuned{k}" / "inverse")
        _scaled(ref, f).save(tmp_path / f"tuned{k}" / "reference")
    inv.save(tmp_path / "inverse")
    ref.save(tmp_path / "reference")
    seen = {}

    def stop(*a, **kw):
        seen.update(kw)
        raise SysidError("stopped by the test")

    monkeypatch.setattr(sysid.evaluate, "evaluate", stop)
    argv = ["--inverse", str(tmp_path / "inverse"), "--reference", str(tmp_path / "reference"),
            "--tuned-inverse", str(tmp_path / "tuned1" / "inverse"), str(tmp_path / "tuned2" / "inverse"),
            "--tuned-reference", str(tmp_path / "tuned1" / "reference"), str(tmp_path / "tuned2" / "reference"),
            "--out", str(tmp_path / "out")]
    assert main(argv) == 2 and "stopped by the test" in capsys.readouterr().err
    pairs = seen["tuned_pairs"]
    assert len(pairs) == 2
    for (ti, tr), f in zip(pairs, (1.0, 1.02), strict=True):
        for got, want in ((ti, _scaled(inv, f)), (tr, _scaled(ref, f))):
            for (W, b), (W0, b0) in zip(got.layers, want.layers, strict=True):
                np.testing.assert_array_equal(W, W0)
                np.testing.assert_array_equal(b, b0)
    cmd = _command(build_parser().parse_args(argv), 0)
    assert (f"--tuned-inverse {tmp_path}/tuned1/inverse {tmp_path}/tuned2/inverse --tuned-reference "
            f"{tmp_path}/tuned1/reference {tmp_path}/tuned2/reference --out") in cmd
    assert "--tuned" not in _command(build_parser().parse_args(argv[:4] + argv[-2:]), 0)


def test_cli_refuses_a_count_mismatch_of_the_tuned_folders_in_one_line(tmp_path, capsys):
    rc = main(["--tuned-inverse", str(tmp_path / "a"), str(tmp_path / "b"), "--tuned-reference", str(tmp_path / "a"),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: 2 --tuned-inverse but 1 --tuned-reference folders")
    assert not (tmp_path / "out").exists()

"""Data layer: loaders, units, velocity derivation, splits, and one test per bad-input rule."""

import numpy as np
import pandas as pd
import pytest

from sysid.data import DamperRecord, DataError, derive_velocity, load_record, save_record, split_records
from sysid.datasets import DATASETS, load_dataset, manifest


def _frame(n=200, dt=1e-3):
    t = np.arange(n) * dt
    x = 5.0 * np.sin(2 * np.pi * t)  # mm
    return pd.DataFrame({"time": t, "disp": x, "vel": 5.0 * 2 * np.pi * np.cos(2 * np.pi * t),
                         "force": 0.01 * x, "amps": np.full(n, 0.5)})


def _csv(tmp_path, df, name="rec.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


MAP = {"t": "time", "x": "disp", "v": "vel", "f": "force", "i": "amps"}
UNITS = {"x": "mm", "v": "mm/s", "f": "kN"}


def test_csv_mapping_and_units(tmp_path):
    df = _frame()
    r = load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)
    assert np.allclose(r.x, df["disp"] * 1e-3)
    assert np.allclose(r.v, df["vel"] * 1e-3)
    assert np.allclose(r.f, df["force"] * 1e3)
    assert r.dt == pytest.approx(1e-3)
    assert r.meta["file_units"]["x"] == "mm" and "measured" in r.meta["velocity"]


def test_parquet_roundtrip_keeps_meta(tmp_path):
    r = load_record(_csv(tmp_path, _frame()), columns=MAP, units=UNITS, meta={"amplitude": 5e-3})
    save_record(r, tmp_path / "r.parquet")
    r2 = load_record(tmp_path / "r.parquet")
    assert r2.sha256() == r.sha256()
    assert r2.meta["amplitude"] == 5e-3


def test_mat_matrix_columns(tmp_path):
    from scipy.io import savemat

    df = _frame()
    savemat(tmp_path / "m.mat", {"data": df[["disp", "force"]].to_numpy()})
    r = load_record(tmp_path / "m.mat", columns={"x": "data:0", "f": "data:1"}, units={"x": "mm", "f": "kN"},
                    dt=1e-3, current=1.0)
    assert r.n == len(df) and np.all(r.i == 1.0)
    assert "derived" in r.meta["velocity"]


def test_velocity_derived_when_absent(tmp_path):
    df = _frame(n=2000).drop(columns=["vel"])
    m = {k: v for k, v in MAP.items() if k != "v"}
    r = load_record(_csv(tmp_path, df), columns=m, units={"x": "mm", "f": "kN"})
    v_true = 5e-3 * 2 * np.pi * np.cos(2 * np.pi * r.t)
    # central differences: relative error ~ (w dt)^2 / 6 = 6.6e-6 for 1 Hz at 1 kHz
    assert np.max(np.abs(r.v - v_true)) / np.max(np.abs(v_true)) < 2e-5


def test_derive_velocity_exact_for_quadratic():
    t = np.linspace(0, 1, 101)
    assert np.allclose(derive_velocity(t, 3 * t**2 + t), 6 * t + 1, atol=1e-10)


def test_savgol_velocity_suppresses_noise():
    rng = np.random.default_rng(0)
    t = np.arange(4000) * 1e-3
    x = 5e-3 * np.sin(2 * np.pi * t) + rng.normal(0, 5e-6, t.size)
    v_true = 5e-3 * 2 * np.pi * np.cos(2 * np.pi * t)
    e_c = np.std(derive_velocity(t, x, "central") - v_true)
    e_s = np.std(derive_velocity(t, x, "savgol") - v_true)
    assert e_s < 0.2 * e_c


# ---- one test per bad-input rule -----------------------------------------------------------------

def test_missing_column(tmp_path):
    p = _csv(tmp_path, _frame().drop(columns=["force"]))
    with pytest.raises(DataError, match=r"rec\.csv.*'force'.*not found"):
        load_record(p, columns=MAP, units=UNITS)


def test_nan_values(tmp_path):
    df = _frame()
    df.loc[17, "force"] = np.nan
    with pytest.raises(DataError, match=r"column 'f' has 1 NaN/inf values \(first at row 19\); drop or interpolate"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_inf_values(tmp_path):
    df = _frame()
    df.loc[3, "disp"] = np.inf
    with pytest.raises(DataError, match="column 'x'.*NaN/inf"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_duplicate_time(tmp_path):
    df = _frame()
    df.loc[50, "time"] = df.loc[49, "time"]
    with pytest.raises(DataError, match=r"duplicate time .* row 52"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_decreasing_time(tmp_path):
    df = _frame()
    df.loc[50, "time"] = 0.0
    with pytest.raises(DataError, match="not strictly increasing: decreasing"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_non_uniform_sampling(tmp_path):
    df = _frame()
    df.loc[100:, "time"] += 0.0005
    with pytest.raises(DataError, match="not uniformly sampled.*resample"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_too_few_samples(tmp_path):
    with pytest.raises(DataError, match="only 5 samples"):
        load_record(_csv(tmp_path, _frame(n=5)), columns=MAP, units=UNITS)


def test_length_mismatch(tmp_path):
    from scipy.io import savemat

    savemat(tmp_path / "m.mat", {"t": np.arange(100) * 1e-3, "x": np.zeros(100), "f": np.zeros(90)})
    with pytest.raises(DataError, match="different lengths"):
        load_record(tmp_path / "m.mat", current=0.0)


def test_negative_current(tmp_path):
    df = _frame()
    df.loc[10, "amps"] = -0.2
    with pytest.raises(DataError, match=r"negative current .* row 12"):
        load_record(_csv(tmp_path, df), columns=MAP, units=UNITS)


def test_unknown_unit(tmp_path):
    with pytest.raises(DataError, match="unknown unit 'furlong' for column 'x'.*use one of"):
        load_record(_csv(tmp_path, _frame()), columns=MAP, units={"x": "furlong"})


def test_record_type_validates_too():
    t = np.arange(100) * 1e-3
    with pytest.raises(DataError, match="different lengths"):
        DamperRecord(t, t, t, t[:-1], t)


# ---- splits --------------------------------------------------------------------------------------

def _rec(n, name):
    t = np.arange(n) * 1e-3
    return DamperRecord(t, np.sin(t), np.cos(t), t, np.zeros(n), name=name)


def test_split_by_block_is_contiguous():
    r = _rec(1000, "a")
    tr, va, te = split_records([r], (0.7, 0.15, 0.15), by="block")
    assert tr[0].n == 700 and va[0].n == 150 and te[0].n == 150
    assert tr[0].t[-1] < va[0].t[0] < va[0].t[-1] < te[0].t[0]


def test_split_by_record_keeps_records_whole():
    recs = [_rec(100, f"r{k}") for k in range(10)]
    tr, va, te = split_records(recs, (0.6, 0.2, 0.2), by="record", seed=1)
    names = [r.name for g in (tr, va, te) for r in g]
    assert sorted(names) == sorted(r.name for r in recs) and len(tr) == 6
    assert split_records(recs, (0.6, 0.2, 0.2), by="record", seed=1)[0][0].name == tr[0].name


# ---- bundled datasets ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", DATASETS)
def test_bundled_datasets_load_and_match_manifest(name):
    man = manifest(name)
    data = load_dataset(name)
    recs = [r for g in data.values() for r in g]
    assert len(recs) == len(man["records"])
    by_name = {e["name"]: e for e in man["records"]}
    for r in recs:
        assert r.sha256() == by_name[r.name]["array_sha256"]
    assert "validation" in data and "train" in data


def test_rotary_generator_reproduces_bit_for_bit():
    from sysid.datasets.build import rotary_records
    from sysid.models.bouc_wen import ClassicBoucWen

    man = manifest("rotary_mr")
    model = ClassicBoucWen.table1()
    assert man["model"] == type(model).__name__ and man["true_parameters"] == model.to_dict()
    pairs = rotary_records(man["seed"], model)
    assert [r.sha256() for r, _ in pairs] == [e["array_sha256"] for e in man["records"]]


def test_utfsm_converter_reproduces_bundle():
    from sysid.datasets import dataset_dir
    from sysid.datasets.build import utfsm_records

    man = manifest("utfsm_mts")
    pairs = utfsm_records(dataset_dir("utfsm_mts") / "raw")
    assert [r.sha256() for r, _ in pairs] == [e["array_sha256"] for e in man["records"]]


def test_raw_utfsm_text_loads_in_units():
    from sysid.datasets import dataset_dir

    p = dataset_dir("utfsm_mts") / "raw" / "sinusoidal" / "10mm1Hz0A.txt"
    r = load_record(p, columns={"t": "0", "x": "1", "v": "2", "f": "3"}, units={"x": "mm", "v": "mm/s"}, current=0)
    assert 9e-3 < 0.5 * np.ptp(r.x) < 11e-3 and r.fs == pytest.approx(1000, rel=1e-6)


def test_utfsm_raw_files_match_their_published_checksums():
    from sysid._io import file_sha256
    from sysid.datasets import dataset_dir

    raw = dataset_dir("utfsm_mts") / "raw"
    lines = (raw / "SHA256SUMS").read_text().split("\n")
    sums = dict(reversed(ln.split("  ", 1)) for ln in lines if ln.strip())
    assert len(sums) == 32
    for name, h in sums.items():
        assert file_sha256(raw / name) == h, name

"""Builders of the bundled datasets (seeded, reproducible bit for bit in their arrays).

The synthetic ``rotary_mr`` campaign is the response of a damper model given by the caller (the command
``python -m sysid.datasets build`` gives the paper's Table 1 model, ``ClassicBoucWen.table1()``), so this
module needs no model code.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from sysid._io import file_sha256, read_json, write_json
from sysid.data import DamperRecord, load_record, save_record

ROTARY_SEED = 20261214
FS = 1000.0

#: sensor noise of the synthetic campaign (standard deviations, SI)
NOISE = {"x": 5e-6, "v": 5e-4, "f": 0.2}
AMPLITUDES = (2e-3, 6e-3, 10e-3)
FREQUENCIES = (0.5, 1.0, 1.5, 2.0, 2.5)
CURRENTS = (0.0, 0.5, 1.0, 1.5, 2.0)


def _hold_current(rng: np.random.Generator, n: int, dt: float, hold: tuple[float, float], i_max: float,
                  p_zero: float = 0.0) -> np.ndarray:
    """Piecewise-constant random current, levels U(0, i_max) (0 with probability p_zero), holds U(hold) [s]."""
    out = np.empty(n)
    k = 0
    while k < n:
        m = max(1, int(round(rng.uniform(*hold) / dt)))
        level = rng.uniform(0.0, i_max)
        if p_zero > 0 and rng.random() < p_zero:
            level = 0.0
        out[k : k + m] = level
        k += m
    return out


def _random_walk_motion(rng: np.random.Generator, t: np.ndarray, n_comp: int = 4):
    """Sum of slowly amplitude-modulated sinusoids, 0.5-1.6 Hz, 0.5-4 mm each (exact derivative)."""
    x = np.zeros_like(t)
    v = np.zeros_like(t)
    for _ in range(n_comp):
        f = rng.uniform(0.5, 1.6)
        a = rng.uniform(0.5e-3, 4e-3)
        ph = rng.uniform(0, 2 * np.pi)
        fm = rng.uniform(0.02, 0.1)
        pm = rng.uniform(0, 2 * np.pi)
        w, wm = 2 * np.pi * f, 2 * np.pi * fm
        env = 1.0 + 0.5 * np.sin(wm * t + pm)
        denv = 0.5 * wm * np.cos(wm * t + pm)
        x += a * env * np.sin(w * t + ph)
        v += a * (denv * np.sin(w * t + ph) + env * w * np.cos(w * t + ph))
    return x, v


def _multisine(rng: np.random.Generator, t: np.ndarray, band: tuple[float, float], peak: float, n_tones: int = 40):
    """Band-limited random displacement (random-phase multisine) with its exact derivative."""
    f = np.sort(rng.uniform(band[0], band[1], n_tones))
    ph = rng.uniform(0, 2 * np.pi, n_tones)
    amp = 1.0 / np.sqrt(f)  # more motion at low frequency, like a structural response
    x = (amp[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph)).sum(1)
    v = (amp[None, :] * 2 * np.pi * f[None, :] * np.cos(2 * np.pi * f[None, :] * t[:, None] + ph)).sum(1)
    ramp = np.clip(t / 1.0, 0, 1) ** 2 * (3 - 2 * np.clip(t / 1.0, 0, 1))  # smooth 1 s fade-in
    dramp = np.where(t < 1.0, 6 * np.clip(t, 0, 1) * (1 - np.clip(t, 0, 1)), 0.0)
    x0 = x.copy()
    x = x0 * ramp
    v = v * ramp + x0 * dramp
    s = peak / np.max(np.abs(x))
    return x * s, v * s


def rotary_records(seed: int, model: Any) -> list[tuple[DamperRecord, str]]:
    """Generate the synthetic ``rotary_mr`` campaign from a damper model (the bundled one: the paper's Table 1).

    Parameters
    ----------
    seed : int
        Seed of the test programme's random parts and of the sensor noise (:data:`NOISE`).
    model : damper model
        Anything with ``force(dt, x, v, i)`` [s, m, m/s, A -> N], e.g. ``ClassicBoucWen.table1()``.

    Returns
    -------
    list of (DamperRecord, str)
        (record, split) pairs. Train: harmonic displacement over amplitudes x frequencies at constant
        currents, plus harmonic records with a random piecewise-constant commanded current. Validation
        (independent): band-limited random displacement with random current.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / FS
    out: list[tuple[DamperRecord, str]] = []

    def make(t, x, v, i, name, split, meta, rng_=None):
        g = rng if rng_ is None else rng_
        f = model.force(dt, x, v, i)
        xn = x + g.normal(0, NOISE["x"], x.size)
        vn = v + g.normal(0, NOISE["v"], v.size)
        fn = f + g.normal(0, NOISE["f"], f.size)
        m = dict(
            meta,
            units={"t": "s", "x": "m", "v": "m/s", "f": "N", "i": "A"},
            velocity="measured (test-machine velocity channel, synthetic)",
            f_true_rms=float(np.sqrt(np.mean(f**2))),
        )
        out.append((DamperRecord(t, xn, vn, fn, i, name=name, meta=m), split))

    for cur in CURRENTS:
        for a in AMPLITUDES:
            for fr in FREQUENCIES:
                n_cyc = max(2, int(np.ceil(2.0 * fr)))
                t = np.arange(int(round(n_cyc / fr * FS)) + 1) * dt
                w = 2 * np.pi * fr
                x, v = a * np.sin(w * t), a * w * np.cos(w * t)
                i = np.full(t.size, cur)
                name = f"harm_A{a * 1e3:g}mm_f{fr:g}Hz_i{cur:g}A"
                make(t, x, v, i, name, "train",
                     {"excitation": "harmonic", "amplitude": a, "frequency": fr, "current": cur})
    for j, (a, fr) in enumerate([(5e-3, 1.0), (8e-3, 1.5), (10e-3, 2.0), (4e-3, 2.5), (7e-3, 0.75), (9e-3, 1.25)]):
        t = np.arange(int(8 * FS)) * dt
        w = 2 * np.pi * fr
        x, v = a * np.sin(w * t), a * w * np.cos(w * t)
        i = _hold_current(rng, t.size, dt, (0.1, 0.4), 2.0)
        make(t, x, v, i, f"harm_A{a * 1e3:g}mm_f{fr:g}Hz_irandom{j}", "train",
             {"excitation": "harmonic, random current", "amplitude": a, "frequency": fr, "current": "random"})
    # random motion with a fast random current: excites the current dynamics within a cycle, as an inverse
    # model used for semi-active control needs (its own stream, so the records above stay bit-identical)
    rng2 = np.random.default_rng([seed, 2])
    for j in range(8):
        t = np.arange(int(20 * FS)) * dt
        x, v = _random_walk_motion(rng2, t)
        i = _hold_current(rng2, t.size, dt, (0.02, 0.3), 2.0, p_zero=0.2)
        make(t, x, v, i, f"randmotion_{j}", "train",
             {"excitation": "random motion 0.5-1.6 Hz, fast random current", "amplitude": float(np.max(np.abs(x))),
              "frequency": None, "current": "random"}, rng_=rng2)
    for j in range(3):
        t = np.arange(int(20 * FS)) * dt
        x, v = _multisine(rng, t, (0.2, 3.0), peak=10e-3)
        i = _hold_current(rng, t.size, dt, (0.05, 0.5), 2.0)
        make(t, x, v, i, f"random_{j}", "validation",
             {"excitation": "band-limited random 0.2-3 Hz, random current", "amplitude": float(np.max(np.abs(x))),
              "frequency": None, "current": "random"})
    return out


_NAME = re.compile(r"(?P<a>[\dx]+)mm(?P<f>[\dx]+)Hz(?P<i>[\dx]+)A")


def _num(s: str) -> float:
    return float(s.replace("x", "."))


def utfsm_records(raw: Path) -> list[tuple[DamperRecord, str]]:
    """Convert the UTFSM MTS campaign (raw files of the source repository) to SI records.

    Sinusoidal tests (t [s], x [mm], xdot [mm/s], F [N]; current from the file name) -> train.
    ``validacion.mat`` (earthquake-type displacement [mm] and the force [N] at 0.2..1.0 A, Ts = 1 ms) ->
    validation, one record per current, velocity derived by central differences.
    """
    out: list[tuple[DamperRecord, str]] = []
    for p in sorted((raw / "sinusoidal").glob("*.txt")):
        m = _NAME.fullmatch(p.stem)
        if not m:
            raise ValueError(f"{p}: file name does not follow <amp>mm<freq>Hz<current>A")
        a, fr, cur = _num(m["a"]), _num(m["f"]), _num(m["i"])
        rec = load_record(
            p, columns={"t": "0", "x": "1", "v": "2", "f": "3"}, units={"x": "mm", "v": "mm/s"}, current=cur,
            meta={"excitation": "sinusoidal", "amplitude": a * 1e-3, "frequency": fr, "current": cur,
                  "raw_file": f"raw/sinusoidal/{p.name}", "raw_sha256": file_sha256(p)},
        )
        rec.meta["units"] = {"t": "s", "x": "m", "v": "m/s", "f": "N", "i": "A"}
        out.append((rec, "train"))
    from scipy.io import loadmat

    val = loadmat(raw / "validacion.mat")["data"]
    x = val[:, 0] * 1e-3
    t = np.arange(x.size) * 1e-3
    from sysid.data import derive_velocity

    v = derive_velocity(t, x, "central")
    for j, cur in enumerate((0.2, 0.4, 0.6, 0.8, 1.0)):
        rec = DamperRecord(
            t, x, v, val[:, j + 1], np.full(x.size, cur), name=f"validacion_{cur:g}A",
            meta={"excitation": "earthquake-type displacement", "current": cur, "amplitude": float(np.max(np.abs(x))),
                  "frequency": None, "velocity": "derived from displacement (central)",
                  "units": {"t": "s", "x": "m", "v": "m/s", "f": "N", "i": "A"},
                  "raw_file": "raw/validacion.mat", "raw_sha256": file_sha256(raw / "validacion.mat"),
                  "raw_columns": f"data[:, 0] (x, mm), data[:, {j + 1}] (F, N)"},
        )
        out.append((rec, "validation"))
    return out


def write_dataset(name: str, pairs: list[tuple[DamperRecord, str]], root: Path, extra: dict) -> dict:
    """Write records as Parquet files plus ``manifest.json`` (atomic writes)."""
    root.mkdir(parents=True, exist_ok=True)
    entries = []
    for rec, split in pairs:
        fname = f"{split}/{rec.name}.parquet"
        rec.meta["split"] = split
        save_record(rec, root / fname, float32=False)
        cond = {k: rec.meta.get(k) for k in ("excitation", "amplitude", "frequency", "current")}
        entries.append({"name": rec.name, "file": fname, "split": split, **cond, "n": rec.n, "fs": round(rec.fs, 6),
                        "array_sha256": rec.sha256(), "file_sha256": file_sha256(root / fname)})
    man = {"name": name, **extra, "records": entries}
    write_json(root / "manifest.json", man)
    return man


def build(name: str, root: Path, seed: int = ROTARY_SEED, model: Any = None) -> dict:
    """Build one bundled dataset into ``root`` (``datasets/<name>``).

    Parameters
    ----------
    name : {"rotary_mr", "utfsm_mts"}
    root : pathlib.Path
        Output folder (``utfsm_mts`` reads its raw files from ``root / "raw"``).
    seed : int
        Seed of the synthetic campaign.
    model : damper model, optional
        The damper ``rotary_mr`` is generated from (``force(dt, x, v, i)``, ``to_dict()``; its class name is
        the manifest's ``model``); required for ``rotary_mr``.

    Returns
    -------
    dict
        The manifest written to ``root / "manifest.json"``.
    """
    if name == "rotary_mr":
        if model is None:
            raise ValueError("rotary_mr is generated from a damper model: pass model=ClassicBoucWen.table1()")
        pairs = rotary_records(seed, model)
        extra = {
            "generator": f"python -m sysid.datasets build rotary_mr --seed {seed}",
            "seed": seed, "fs": FS, "model": type(model).__name__,
            "true_parameters": model.to_dict(), "noise_std": NOISE,
            "licence": "CC0-1.0 (synthetic, generated by this repository)",
        }
    elif name == "utfsm_mts":
        pairs = utfsm_records(root / "raw")
        from scipy.io import loadmat

        p = loadmat(root / "raw" / "parametros.mat")["parametros"].ravel()
        extra = {
            "converter": "python -m sysid.datasets build utfsm_mts",
            "source": "github.com/DanielMaurelE/vRTHS_AMBC_MRdamper @ 08753ffd7abd5b19053f7e79149c3a68f49bf73c "
                      "(M. Quiroz, MSc thesis, UTFSM, 2022)",
            "licence": "MIT, Copyright (c) 2022 mequiroz",
            "thesis_parameters": [float(q) for q in p],
        }
    else:
        raise ValueError(f"unknown dataset '{name}'")
    return write_dataset(name, pairs, root, extra)


def verify(root: Path) -> list[str]:
    """Check every record of a built dataset against its manifest checksums; returns problems found."""
    from sysid.data import load_record as _load

    man = read_json(root / "manifest.json")
    problems = []
    for e in man["records"]:
        rec = _load(root / e["file"])
        if rec.sha256() != e["array_sha256"]:
            problems.append(f"{e['file']}: array checksum differs from the manifest")
    return problems

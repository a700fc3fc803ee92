"""``python -m sysid.fit tune``: resumption after SIGKILL, parallel workers (journal file and PostgreSQL),
seeded reproducibility, and clean refusals of bad input.

Everything runs the real command line in subprocesses on a tiny NARX problem (a known nonlinear ARX system,
a few hundred samples, 10 LM epochs per trial). Where the outcome would otherwise depend on timing (kill a
process *inside* a trial; make sure a second worker really takes part), the test freezes the process with
SIGSTOP at a point it checks in the study storage, so no assertion depends on how fast the machine is.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

from sysid.search.study import storage_from_url

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="uses SIGSTOP/SIGKILL")

REPO = Path(__file__).resolve().parents[1]
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")


# ------------------------------------------------------------------------------------------------
# data and helpers
# ------------------------------------------------------------------------------------------------


def _narx_record(seed: int, n: int) -> pd.DataFrame:
    """y[k] = 0.6 y[k-1] - 0.15 y[k-2] + 0.8 tanh(u[k-1]) + 0.3 u[k-2]^2 + noise, u random steps."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.5, 1.5, n // 4 + 1), 4)[:n]
    y = np.zeros(n)
    for k in range(2, n):
        y[k] = 0.6 * y[k - 1] - 0.15 * y[k - 2] + 0.8 * np.tanh(u[k - 1]) + 0.3 * u[k - 2] ** 2 \
            + 0.01 * rng.standard_normal()
    return pd.DataFrame({"u": u, "y": y})


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("narx_data")
    for name, seed, n in (("train", 0, 400), ("val", 1, 300), ("test", 2, 300)):
        _narx_record(seed, n).to_csv(d / f"{name}.csv", index=False)
    return d


def narx_cmd(data: Path, out: Path, *extra: str, trials: int = 12, study: str | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "sysid.fit", "tune", "narx", "--data", str(data / "train.csv"),
           "--validate", str(data / "val.csv"), "--test", str(data / "test.csv"), "--inputs", "u",
           "--output", "y", "--epochs", "10", "--trials", str(trials), "--out", str(out), "--quiet"]
    if study:
        cmd += ["--study", study]
    return cmd + list(extra)


def run_cli(cmd: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=REPO, timeout=timeout)


def start_cli(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)


def journal_trials(journal: Path, study: str) -> list[optuna.trial.FrozenTrial]:
    """The study's trials as stored in the journal file ([] while the study does not exist yet)."""
    if not journal.exists():
        return []
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))
    try:
        sid = storage.get_study_id_from_name(study)
    except KeyError:
        return []
    return storage.get_all_trials(sid)


def rdb_trials(url: str, study: str, tmp: Path) -> list[optuna.trial.FrozenTrial]:
    storage, _ = storage_from_url(url, tmp)
    try:
        sid = storage.get_study_id_from_name(study)
    except KeyError:
        return []
    return storage.get_all_trials(sid)


def _wait_stopped(pid: int) -> None:
    stat = Path(f"/proc/{pid}/stat")
    for _ in range(200):
        if not stat.exists():
            time.sleep(0.1)
            return
        if stat.read_text().rsplit(")", 1)[1].split()[0] in ("T", "t"):
            return
        time.sleep(0.01)


def freeze_inside_trial(proc: subprocess.Popen, read, *, min_finished: int, lock: Path | None = None,
                        timeout: float = 180):
    """SIGSTOP ``proc`` while one of its trials is RUNNING (and it holds no journal lock).

    ``read()`` returns the study's trials. Returns the trials as they stand with the process frozen.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"process ended (rc {proc.returncode}) before it could be frozen inside a trial: {err[-2000:]}")

        def inside(trials):
            done = sum(t.state in FINISHED for t in trials)
            mine = [t for t in trials if t.state == TrialState.RUNNING and t.user_attrs.get("pid") == proc.pid]
            return done >= min_finished and bool(mine)

        if inside(read()):
            proc.send_signal(signal.SIGSTOP)
            _wait_stopped(proc.pid)
            trials = read()
            if inside(trials) and not (lock is not None and os.path.lexists(lock)):
                return trials
            proc.send_signal(signal.SIGCONT)
        time.sleep(0.02)
    proc.kill()
    pytest.fail("could not freeze the process inside a trial")


def wait_for(pred, read, timeout: float = 180, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        trials = read()
        if pred(trials):
            return trials
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


def finish(proc: subprocess.Popen, timeout: float = 300) -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"process did not finish: {err[-2000:]}")
    assert proc.returncode == 0, err[-3000:]
    return out, err


def key(t: optuna.trial.FrozenTrial):
    return t.number, t.state, t.value, tuple(sorted(t.params.items()))


def assert_exact_study(trials, n: int, failed: tuple[int, ...] = ()) -> None:
    """Trials numbered 0..n-1, each exactly once, all finished, no two with the same parameters, and none
    failed but ``failed`` (every point of the search space must be trainable)."""
    assert sorted(t.number for t in trials) == list(range(n))
    assert [t.state for t in trials if t.state not in FINISHED] == []
    reasons = {t.number: t.user_attrs.get("fail_reason") for t in trials if t.state == TrialState.FAIL}
    assert sorted(reasons) == sorted(failed), reasons
    params = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(params)) == len(params), "two trials were proposed the same parameters"


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in r.stderr
    for s in needles:
        assert s in lines[0], lines[0]


@pytest.fixture(scope="module")
def base(data, tmp_path_factory):
    """An existing finished study 'base' (6 trials, seed 0) in its own --out folder."""
    out = tmp_path_factory.mktemp("base")
    r = run_cli(narx_cmd(data, out, trials=6, study="base"))
    assert r.returncode == 0, r.stderr[-3000:]
    trials = journal_trials(out / "study.journal", "base")
    assert len(trials) == 6
    return out


# ------------------------------------------------------------------------------------------------
# (a) SIGKILL mid-run, resume with the same command
# ------------------------------------------------------------------------------------------------


@pytest.mark.e2e
def test_killed_study_resumes_with_same_command(data, tmp_path):
    out, n = tmp_path / "kill", 30
    journal = out / "study.journal"
    cmd = narx_cmd(data, out, trials=n, study="kill")
    proc = start_cli(cmd)
    frozen = freeze_inside_trial(proc, lambda: journal_trials(journal, "kill"), min_finished=4,
                                 lock=Path(f"{journal}.lock"))
    proc.kill()  # SIGKILL while a trial runs
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    done_before = {t.number: key(t) for t in frozen if t.state in FINISHED}
    running = [t.number for t in frozen if t.state == TrialState.RUNNING]
    assert len(running) == 1 and len(done_before) >= 4
    assert len(done_before) < n - 1  # there is something left to resume
    assert not (out / "model").exists()

    r = run_cli(cmd)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "marked 1 trial(s) of a killed run as failed; resuming" in r.stderr
    trials = journal_trials(journal, "kill")
    assert_exact_study(trials, n, failed=(running[0],))
    by_number = {t.number: t for t in trials}
    for k, v in done_before.items():  # finished trials kept, same numbers, values and parameters
        assert key(by_number[k]) == v
    stale = by_number[running[0]]
    assert stale.state == TrialState.FAIL
    assert "interrupted" in stale.user_attrs["fail_reason"]
    assert proc.pid not in {t.user_attrs["pid"] for t in trials if t.number > running[0]}  # the resumed run's
    card = json.loads((out / "model" / "card.json").read_text())
    s = card["search"]
    assert s["study"] == "kill" and s["n_trials"] == n
    assert s["n_complete"] + s["n_pruned"] + s["n_failed"] == n
    assert str(running[0]) in {str(k) for k in s["fail_reasons"]}
    assert s["n_pruned"] >= 1 and s["n_failed"] == 1  # the median pruner prunes; pruned is not failed
    best = min((t for t in trials if t.state == TrialState.COMPLETE), key=lambda t: t.value)
    assert s["best_value"] == pytest.approx(best.value) and s["best_params"] == best.params

    # the same command once more: the study is complete, nothing is added
    r = run_cli(cmd)
    assert r.returncode == 0, r.stderr[-3000:]
    assert [key(t) for t in journal_trials(journal, "kill")] == [key(t) for t in trials]


# ------------------------------------------------------------------------------------------------
# (b) two local workers on one journal file
# ------------------------------------------------------------------------------------------------


@pytest.mark.e2e
def test_two_workers_share_a_journal_exactly(data, tmp_path):
    out, n = tmp_path / "jobs", 16
    journal = out / "study.journal"
    proc = start_cli(narx_cmd(data, out, "--jobs", "2", trials=n, study="jobs"))

    def read():
        return journal_trials(journal, "jobs")

    # hold the main worker inside a trial until the spawned worker has started one of its own
    freeze_inside_trial(proc, read, min_finished=2, lock=Path(f"{journal}.lock"))
    try:
        wait_for(lambda ts: any(t.user_attrs.get("pid") not in (None, proc.pid) for t in ts), read,
                 what="the second worker's first trial")
    finally:
        proc.send_signal(signal.SIGCONT)
    finish(proc)
    trials = read()
    assert_exact_study(trials, n)  # exactly n: no lost, duplicated or surplus trial
    pids = {t.user_attrs["pid"] for t in trials}
    assert len(pids) == 2 and proc.pid in pids
    s = json.loads((out / "model" / "card.json").read_text())["search"]
    assert s["n_trials"] == n and s["n_complete"] + s["n_pruned"] + s["n_failed"] == n


def _gone(pid: int) -> bool:
    """The process has exited (a zombie counts: an un-reaped orphan in a container without init)."""
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.e2e
def test_workers_stop_when_the_jobs_process_is_killed(data, tmp_path):
    """SIGKILL on the ``--jobs 2`` process also ends its worker (no orphan finishes the budget alone), and the
    same command resumes the study to exactly N trials."""
    out, n = tmp_path / "orphan", 80
    journal = out / "study.journal"
    cmd = narx_cmd(data, out, "--jobs", "2", trials=n, study="orphan")
    proc = start_cli(cmd)

    def read():
        return journal_trials(journal, "orphan")

    # hold the main process inside a trial until its worker runs one of its own, then SIGKILL it
    freeze_inside_trial(proc, read, min_finished=2, lock=Path(f"{journal}.lock"))
    trials = wait_for(lambda ts: any(t.user_attrs.get("pid") not in (None, proc.pid) for t in ts), read,
                      what="the worker's first trial")
    worker = next(t.user_attrs["pid"] for t in trials if t.user_attrs.get("pid") not in (None, proc.pid))
    at_kill = sum(t.state in FINISHED for t in read())
    proc.kill()
    proc.communicate()
    deadline = time.monotonic() + 30
    while not _gone(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _gone(worker), "the worker outlived the --jobs process"
    left = read()
    # the worker stopped after the trial it was in, instead of finishing the budget alone (which takes a few
    # seconds here and would leave n - 1 finished trials: all but the killed process's own)
    finished = sum(t.state in FINISHED for t in left)
    assert finished < n - 1, (at_kill, finished)
    r = run_cli([c for c in cmd if c not in ("--jobs", "2")])
    assert r.returncode == 0, r.stderr[-3000:]
    stale = [t for t in left if t.state == TrialState.RUNNING]
    assert [t.user_attrs["pid"] for t in stale] == [proc.pid]  # the worker left no trial running
    assert_exact_study(read(), n, failed=(stale[0].number,))


# ------------------------------------------------------------------------------------------------
# (c) two independent processes on a real PostgreSQL server
# ------------------------------------------------------------------------------------------------


@pytest.mark.e2e
def test_two_processes_share_postgresql_exactly(data, tmp_path, postgres_url):
    name, n = f"pg-{uuid.uuid4().hex[:8]}", 14

    def read():
        return rdb_trials(postgres_url, name, tmp_path)

    cmd = [*narx_cmd(data, tmp_path / "a", trials=n, study=name), "--storage", postgres_url]
    a = start_cli(cmd)
    freeze_inside_trial(a, read, min_finished=2)
    b = start_cli([*narx_cmd(data, tmp_path / "b", trials=n, study=name), "--storage", postgres_url])
    try:
        wait_for(lambda ts: any(t.user_attrs.get("pid") == b.pid for t in ts), read,
                 what="the second process's first trial")
    finally:
        a.send_signal(signal.SIGCONT)
    finish(a)
    finish(b)
    trials = read()
    assert_exact_study(trials, n)  # also: the same --seed on two processes does not repeat parameters
    assert {t.user_attrs["pid"] for t in trials} == {a.pid, b.pid}
    for d in ("a", "b"):
        s = json.loads((tmp_path / d / "model" / "card.json").read_text())["search"]
        assert s["study"] == name and s["storage"].startswith("postgresql://")
        assert s["n_complete"] >= 1

    # the same study name with another search space is refused; the study is left as it was
    inv = tmp_path / "inv"
    inv.mkdir()
    r = run_cli([sys.executable, "-m", "sysid.fit", "tune", "inverse", *_tiny_inverse_args(inv), "--trials", "3",
                 "--storage", postgres_url, "--study", name, "--out", str(tmp_path / "c")])
    assert_one_line_error(r, "another search space", name)
    assert [key(t) for t in read()] == [key(t) for t in trials]


# ------------------------------------------------------------------------------------------------
# (d) same seed, same sequence
# ------------------------------------------------------------------------------------------------


@pytest.mark.e2e
def test_same_seed_same_sequence(data, tmp_path, base):
    runs = []
    for d in ("r1", "r2"):
        r = run_cli(narx_cmd(data, tmp_path / d, "--seed", "5", trials=12, study="repro"))
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(journal_trials(tmp_path / d / "study.journal", "repro"))
    a, b = runs
    assert [t.number for t in a] == list(range(12))
    assert [t.params for t in a] == [t.params for t in b]  # past the 8 random start-up trials too
    assert [t.state for t in a] == [t.state for t in b]
    assert [t.value for t in a] == [t.value for t in b]
    seed0 = journal_trials(base / "study.journal", "base")
    assert [t.params for t in seed0] != [t.params for t in a[: len(seed0)]]  # the seed matters


# ------------------------------------------------------------------------------------------------
# bad input: exit 2, one line, the existing study untouched
# ------------------------------------------------------------------------------------------------


def _tiny_inverse_args(d: Path) -> list[str]:
    """Two short constant-current records (0 A and 2 A) and a short random-current validation record."""
    src = REPO / "datasets" / "rotary_mr"
    files = []
    for stem in ("train/harm_A10mm_f1.5Hz_i0A", "train/harm_A10mm_f1.5Hz_i2A", "validation/random_0"):
        p = d / (stem.replace("/", "_") + ".parquet")
        pd.read_parquet(src / f"{stem}.parquet").iloc[:1200].to_parquet(p)
        files.append(str(p))
    return ["--data", files[0], files[1], "--validate", files[2], "--stride", "8"]


@pytest.mark.parametrize("case", ["unreachable", "malformed", "other_space", "zero_trials"])
@pytest.mark.e2e
def test_bad_input_is_refused_and_study_untouched(case, data, base, tmp_path):
    journal = base / "study.journal"
    before = journal.read_bytes()
    n_before = len(journal_trials(journal, "base"))
    files_before = sorted(p.name for p in base.iterdir())
    if case == "unreachable":
        r = run_cli(narx_cmd(data, base, trials=8, study="base") + ["--storage", "postgresql://u@127.0.0.1:1/db"])
        assert_one_line_error(r, "cannot open storage postgresql://u@127.0.0.1:1/db", "check the host")
    elif case == "malformed":
        r = run_cli(narx_cmd(data, base, trials=8, study="base") + ["--storage", "postgresql://u@h:port/db"])
        assert_one_line_error(r, "malformed storage URL")
    elif case == "other_space":
        r = run_cli([sys.executable, "-m", "sysid.fit", "tune", "inverse", *_tiny_inverse_args(tmp_path),
                     "--trials", "8", "--epochs", "5", "--study", "base", "--out", str(base)])
        assert_one_line_error(r, "study 'base' already exists with another search space")
    else:
        r = run_cli(narx_cmd(data, base, trials=0, study="base"))
        assert_one_line_error(r, "--trials must be at least 1, got 0")
    assert journal.read_bytes() == before
    assert len(journal_trials(journal, "base")) == n_before == 6
    assert sorted(p.name for p in base.iterdir()) == files_before


def test_trial_seeds_average_the_score_over_trainings():
    """--trial-seeds N: every trial trains with seed, seed + 1000, ... and returns the mean score; one seed is the
    plain objective (the same value, the same training)."""
    from types import SimpleNamespace

    from sysid._errors import DataError
    from sysid.search.objectives import make_objective, trial_seeds

    assert trial_seeds(3, 3) == [3, 1003, 2003]
    with pytest.raises(DataError, match="at least 1"):
        trial_seeds(0, 0)
    calls = []

    def fit(p, *, callback, epochs, seed):
        calls.append((seed, callback is not None))
        return SimpleNamespace(seed=seed, result_=SimpleNamespace(stop_reason="epochs"))

    def score(model):
        return {3: 1.0, 1003: 2.0, 2003: 6.0}[model.seed]

    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(make_objective("reference", fit, score, epochs=5, seed=3, n_seeds=3), n_trials=1)
    assert study.best_value == pytest.approx(3.0)
    assert calls == [(3, True), (1003, False), (2003, False)]  # only the first training reports to the pruner
    assert study.best_trial.user_attrs["seed_scores"] == {"3": 1.0, "1003": 2.0, "2003": 6.0}
    calls.clear()
    one = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    one.optimize(make_objective("reference", fit, score, epochs=5, seed=3), n_trials=1)
    assert one.best_value == 1.0 and calls == [(3, True)] and "seed_scores" not in one.best_trial.user_attrs

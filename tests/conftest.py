import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "2")
os.environ.setdefault("MPLBACKEND", "Agg")

#: the evaluation protocol of the tests that run a whole chain (the quick main job, the own-damper chain): six
#: of the quick sweep's frequencies, one passive-on level and one clipped-optimal weight, 10 s random records,
#: the shortest transient the protocol allows (20 cycles). Those tests check that every stage runs and hands the
#: next what it needs, and that the report judges what it states; the protocol's own numbers are checked in
#: test_evaluate.py and test_closed_loop.py. The user's quick job (README) keeps the quick protocol: CI runs it
#: from a fresh clone (.ci/fresh-machine-check).
SHORT_PROTOCOL = dict(quick=True, sweep_ratios=(0.8, 0.95, 1.0, 1.05, 1.2, 1.4), n_transient=20, n_measure=3,
                      n_transient_mr_const=20, currents=(1.0,), clip_r=(3e-3,), random_duration=10.0,
                      random_transient=2.0, intensity_levels=(0.15, 0.6), earthquake_pgas=(0.6,), n_stress_records=1,
                      intensity_duration=10.0, earthquake_duration=8.0)


@contextlib.contextmanager
def short_protocol():
    """Within the block, ``python -m sysid.evaluate`` (also as a pipeline stage) runs :data:`SHORT_PROTOCOL`."""
    from sysid.evaluate import EvalConfig

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(EvalConfig, "make", classmethod(lambda cls, quick=False, **kw: cls(**{**SHORT_PROTOCOL, **kw})))
        yield


#: modules whose tests share a module-scoped fixture that takes seconds to build (an evaluation, a search study,
#: a loop-training run): with pytest-xdist their tests run on one worker, so the fixture is built once (spread
#: over both workers, each builds it, and a worker that comes back to the module after another builds it again:
#: measured, about 55 s of the suite's work)
SHARED_FIXTURE_MODULES = ("test_evaluate.py", "test_evaluate_tuned.py", "test_search.py", "test_loop_training.py")


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``-n 2 --dist loadgroup``, the README's test command) every test that reads the quick
    main job's reports runs on one worker, so the session fixture :func:`quick_reports` is built once, and so do
    the tests of each of :data:`SHARED_FIXTURE_MODULES`. xdist hands out these groups before the single tests
    (largest group first), so a worker starts on the longest piece of work while the other takes the rest; the
    quick-reports tests also go first in the item order (a run without xdist starts with them too)."""
    grouped = [it for it in items if "quick_reports" in getattr(it, "fixturenames", ())]
    for item in grouped:
        item.add_marker(pytest.mark.xdist_group("quick_reports"))
    ids = {id(it) for it in grouped}
    for item in items:
        name = item.path.name
        if id(item) not in ids and name in SHARED_FIXTURE_MODULES:
            item.add_marker(pytest.mark.xdist_group(name.removesuffix(".py")))
    items[:] = grouped + [it for it in items if id(it) not in ids]


def _pg_bin(name: str) -> str | None:
    for cand in sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True):
        return cand
    return shutil.which(name)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def postgres_url():
    """A real PostgreSQL server on a loopback port in a temporary data directory, stopped afterwards.

    Skipped, with the reason, where PostgreSQL's server binaries or its driver are not available.
    """
    pytest.importorskip("psycopg2", reason="psycopg2 (PostgreSQL driver) not installed")
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if not initdb or not pg_ctl:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not found; install the Debian package 'postgresql'")
    prefix: list[str] = []
    d = Path(tempfile.mkdtemp(prefix="sysid-pg-"))
    if os.geteuid() == 0:  # initdb refuses to run as root: use the postgres account
        try:
            import pwd

            pw = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and no 'postgres' user to run the server as")
        os.chown(d, pw.pw_uid, pw.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    port = _free_port()
    data = d / "data"
    env = dict(os.environ, LC_ALL="C")
    r = subprocess.run(prefix + [initdb, "-D", str(data), "-A", "trust", "-U", "sysid"], capture_output=True,
                       text=True, env=env, cwd=d)
    if r.returncode:
        pytest.skip(f"initdb failed: {r.stderr.strip()[:200]}")
    r = subprocess.run(prefix + [pg_ctl, "-D", str(data), "-o", f"-p {port} -k {d} -c listen_addresses=127.0.0.1",
                                 "-l", str(d / "log"), "-w", "start"], capture_output=True, text=True, env=env, cwd=d)
    if r.returncode:
        pytest.skip(f"PostgreSQL did not start: {r.stderr.strip()[:200]}")
    try:
        yield f"postgresql://sysid@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run(prefix + [pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"], capture_output=True, cwd=d)
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="session")
def quick_reports(tmp_path_factory):
    """The main job run once with ``--quick`` into a temporary reports folder (shared by tests), its evaluations
    on :data:`SHORT_PROTOCOL`."""
    from sysid.fit import main

    out = tmp_path_factory.mktemp("quick") / "reports"
    with short_protocol():
        rc = main(["pipeline", "--quick", "--out", str(out)])
    assert rc == 0
    return out

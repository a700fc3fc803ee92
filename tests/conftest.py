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


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``-n 2 --dist loadgroup``, the README's test command) every test that reads the quick
    main job's reports runs on one worker, so the session fixture :func:`quick_reports` is built once; those tests
    go first, so that worker starts on the longest piece of work while the other takes the rest (scheduled last,
    the group would run alone at the end)."""
    grouped = [it for it in items if "quick_reports" in getattr(it, "fixturenames", ())]
    for item in grouped:
        item.add_marker(pytest.mark.xdist_group("quick_reports"))
    ids = {id(it) for it in grouped}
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
    """The main job run once with ``--quick`` into a temporary reports folder (shared by tests)."""
    from sysid.fit import main

    out = tmp_path_factory.mktemp("quick") / "reports"
    rc = main(["pipeline", "--quick", "--out", str(out)])
    assert rc == 0
    return out

"""Interrupted writes: a writer killed with SIGKILL while it writes a model folder through ``sysid._io.atomic_dir``.

The writer runs in a subprocess, writes the first file of a new version of ``model/``, signals that it is in
the middle of the write and waits; the test kills it (SIGKILL: no handler, no ``finally``, no cleanup) and
checks the folder. The previous version must be intact, byte for byte, and nothing partial may be visible
under the folder's name. In the identifiability suite (``-m identifiability``) as its name says: the known truth
is the previous folder, byte for byte.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.identifiability

WRITER = textwrap.dedent(
    """
    import os, sys, time
    from pathlib import Path
    from sysid._io import atomic_dir

    target, ready, where = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
    if where in ("swap", "swap-renames"):  # stop inside the swap that puts the new folder in place
        import sysid._io as io

        if where == "swap-renames":  # the two-rename fallback (systems without an atomic exchange)
            io._exchange = lambda a, b: False
        real = os.replace
        calls = []

        def slow_replace(a, b):
            real(a, b)
            calls.append(1)
            if len(calls) == 1:
                ready.write_text("between the renames")
                time.sleep(60)

        real_exchange = io._exchange

        def slow_exchange(a, b):
            ok = real_exchange(a, b)
            if ok:
                ready.write_text("right after the exchange")
                time.sleep(60)
            return ok

        os.replace = slow_replace
        io._exchange = slow_exchange
    with atomic_dir(target) as tmp:
        (tmp / "weights.npz").write_bytes(b"new weights, half written")
        if where == "block":
            ready.write_text("inside the block")
            time.sleep(60)
        (tmp / "card.json").write_text('{"version": 2}')
    """
)


def _old_version(root: Path) -> dict[str, bytes]:
    model = root / "model"
    model.mkdir()
    files = {"weights.npz": os.urandom(4096), "card.json": b'{"version": 1}'}
    for name, data in files.items():
        (model / name).write_bytes(data)
    return files


def _kill_writer(root: Path, where: str) -> None:
    ready = root / "ready"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(root / "model"), str(ready), where])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None, f"writer exited early with {proc.returncode}"
            assert time.monotonic() < deadline, "writer never reached the point of interruption"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    ready.unlink()


def _check_intact(root: Path, files: dict[str, bytes]) -> None:
    model = root / "model"
    assert model.is_dir(), "the previous model folder is gone"
    assert sorted(p.name for p in model.iterdir()) == sorted(files)
    for name, data in files.items():
        assert (model / name).read_bytes() == data, f"{name} changed"
    visible = sorted(p.name for p in root.iterdir() if not p.name.startswith("."))
    assert visible == ["model"], f"partial output visible next to the model: {visible}"


def test_sigkill_inside_the_write_leaves_the_previous_folder_intact(tmp_path):
    files = _old_version(tmp_path)
    _kill_writer(tmp_path, "block")
    _check_intact(tmp_path, files)
    # what the killed writer left is hidden and marked as temporary
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "model"]
    assert all(n.startswith(".model.") and n.endswith(".tmp") for n in leftovers), leftovers


def test_sigkill_inside_the_swap_leaves_a_complete_folder_at_the_path(tmp_path):
    """Killed inside the swap: with the atomic exchange the new complete version is in place (the old one sits
    in a hidden temporary, cleared by the next write); there is no instant without a folder at the path."""
    import sysid._io as io

    files = _old_version(tmp_path)
    _kill_writer(tmp_path, "swap")
    model = tmp_path / "model"
    assert model.is_dir()
    names = sorted(p.name for p in model.iterdir())
    if names == ["card.json", "weights.npz"] and (model / "card.json").read_text() == '{"version": 2}':
        assert (model / "weights.npz").read_bytes() == b"new weights, half written"  # the new, finished version
    else:
        _check_intact(tmp_path, files)  # the process died before the swap (no atomic exchange here)
    with io.atomic_dir(model) as tmp:
        (tmp / "card.json").write_text('{"version": 3}')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]


def test_sigkill_between_the_two_renames_is_repaired_by_the_next_write(tmp_path):
    """The two-rename fallback: a kill between the renames leaves the old folder hidden as .model.old-PID; the
    next write to the path puts it back before writing (nothing is lost) and clears the leftovers."""
    from sysid._io import atomic_dir

    files = _old_version(tmp_path)
    _kill_writer(tmp_path, "swap-renames")
    hidden = [p.name for p in tmp_path.iterdir() if p.name.startswith(".model.old-")]
    assert len(hidden) == 1 and not (tmp_path / "model").exists()
    from sysid._io import _clear_stale

    _clear_stale(tmp_path / "model")
    _check_intact(tmp_path, files)
    with atomic_dir(tmp_path / "model") as tmp:
        (tmp / "card.json").write_text('{"version": 3}')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]


def test_next_write_clears_what_a_killed_writer_left(tmp_path):
    from sysid._io import atomic_dir

    _old_version(tmp_path)
    _kill_writer(tmp_path, "block")
    with atomic_dir(tmp_path / "model") as tmp:
        (tmp / "card.json").write_text('{"version": 3}')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]
    assert (tmp_path / "model" / "card.json").read_text() == '{"version": 3}'

"""The notebooks in ``notebooks/``: each runs on a ``--quick`` reports folder and draws figures, runs in this
interpreter's kernel, and is stored clean and in sync with its jupytext ``py:percent`` pair."""

import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="nbformat not installed (pip install -e '.[test]')")
jupytext = pytest.importorskip("jupytext", reason="jupytext not installed (pip install -e '.[test]')")
nbclient = pytest.importorskip("nbclient", reason="nbclient not installed (pip install -e '.[test]')")
pytest.importorskip("ipykernel", reason="ipykernel not installed (pip install -e '.[test]')")

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
CELL_TIMEOUT_S = 120


def _kernel_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, **extra)
    # conftest sets MPLBACKEND=Agg for the tests; in the kernel it would stop plt.show() from emitting images.
    # Without it ipykernel selects its inline backend.
    env.pop("MPLBACKEND", None)
    return env


def _execute(nb, **env: str):
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(NB_DIR)}})
    client.execute(env=_kernel_env(**env))
    return nb


def _outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def test_notebooks_present():
    names = [p.stem for p in NOTEBOOKS]
    assert names == ["01_damper_data_and_bouc_wen", "02_inverse_model", "03_reference_controller",
                     "04_closed_loop"], names


def test_kernel_is_this_interpreter():
    """``kernel_name='python3'`` resolves to ipykernel in the interpreter running the tests (the venv)."""
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("import sys; print(sys.prefix)")])
    text = "".join(o.get("text", "") for o in _outputs(_execute(nb)) if o.get("output_type") == "stream")
    assert Path(text.strip()).resolve() == Path(sys.prefix).resolve()


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_pair_in_sync_and_clean(path):
    py = path.with_suffix(".py")
    assert py.exists(), f"{path.name} has no jupytext pair {py.name}"
    nb, text = jupytext.read(path), jupytext.read(py)
    assert "py:percent" in nb.metadata.get("jupytext", {}).get("formats", ""), f"{path.name}: not paired"

    def cells(n, kind):
        return [c.source.strip() for c in n.cells if c.cell_type == kind]

    for kind in ("code", "markdown"):
        a, b = cells(nb, kind), cells(text, kind)
        assert a == b, f"{path.name} and {py.name} differ in their {kind} cells; run `jupytext --sync {path.name}`"
    stored = nbformat.read(path, as_version=4)
    dirty = [k for k, c in enumerate(stored.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} are stored with outputs; clear them before committing"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_on_quick_reports(path, quick_reports):
    nb = _execute(nbformat.read(path, as_version=4), SYSID_REPORTS=str(quick_reports))
    outs = _outputs(nb)
    errors = [o for o in outs if o.get("output_type") == "error"]
    assert not errors, [f"{o['ename']}: {o['evalue']}" for o in errors]
    images = [o for o in outs if "image/png" in o.get("data", {})]
    assert images, f"{path.name} drew no figure"

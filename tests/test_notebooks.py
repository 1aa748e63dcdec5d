"""Every notebook in notebooks/ runs from a clean kernel without error, and is committed clean.

The kernel is this interpreter (the venv's python with its ipykernel): the test writes a kernel
spec pointing at ``sys.executable`` into a temporary JUPYTER_PATH, so nothing needs to be
installed in the user's Jupyter directories and a fresh machine that ran ``make test`` is enough.
Each notebook runs as ``jupyter execute notebooks/NN_*.ipynb`` runs it, in the notebooks' own
folder, and the test asserts that it leaves that folder exactly as it was: a notebook writes only
into a temporary folder (``tempfile.mkdtemp``), never into the source tree.
"""

from __future__ import annotations

import ast
import json
import sys
import time
from pathlib import Path

import pytest

import nbclient  # noqa: E402  (the dev extra installs both: missing, the tests fail)
import nbformat  # noqa: E402

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "alpha5-tests"
TIMEOUT = 300  # [s] per cell: a hang fails, slowness does not
#: Notebooks whose run is behind ``-m slow`` (07 parks a vehicle and replays a pick under drift:
#: about 30 s, the default suite's longest single test); every notebook is still checked clean and thin.
SLOW_RUNS = {"07_vehicle"}
RUNS = [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_RUNS else p for p in NOTEBOOKS]


def test_there_are_notebooks():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"
    assert NOTEBOOKS[0].name.startswith("01_")


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "data" / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "alpha5_planner (tests)",
        "language": "python",
    }))
    mp = pytest.MonkeyPatch()
    mp.setenv("JUPYTER_PATH", str(root / "data"))
    mp.setenv("JUPYTER_RUNTIME_DIR", str(root / "runtime"))
    mp.setenv("IPYTHONDIR", str(root / "ipython"))
    mp.setenv("MPLBACKEND", "agg")
    yield KERNEL
    mp.undo()


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_clean_and_thin(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.cells and nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: outputs committed; strip them"
        tree = ast.parse(cell.source)
        defs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))]
        assert not defs, f"{path.name}: a notebook calls into the package, it defines nothing ({defs[0].name})"
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= 3, f"{path.name}: tell the story in markdown"


@pytest.mark.parametrize("path", RUNS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_from_a_clean_kernel(path, kernel, tmp_path):
    from jupyter_client.manager import KernelManager

    nb = nbformat.read(path, as_version=4)
    # IPC sockets in the temporary runtime directory: no TCP ports to race other test runs for
    km = KernelManager(kernel_name=kernel, transport="ipc", ip=str(tmp_path / "kernel"))
    before = _tree(NOTEBOOK_DIR)
    client = nbclient.NotebookClient(nb, km=km, timeout=TIMEOUT, resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    t0 = time.perf_counter()
    try:
        client.execute()  # raises CellExecutionError with the cell and the traceback on any error
    finally:
        if km.has_kernel:  # a kernel we started is ours to stop (nbclient leaves a given km running)
            km.shutdown_kernel(now=False)
    elapsed = time.perf_counter() - t0
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    after = _tree(NOTEBOOK_DIR)
    assert after == before, f"{path.name} wrote into the source tree: {sorted(set(after) ^ set(before))}"
    print(f"{path.name}: {elapsed:.1f} s")


def _tree(folder: Path) -> dict[str, int]:
    """Every file under ``folder`` (but Jupyter's own checkpoints), with its modification time."""
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")
            if ".ipynb_checkpoints" not in p.parts and "__pycache__" not in p.parts}

"""The notebooks: committed without outputs, and run top to bottom with small budgets.

Each notebook is executed with ``nbclient`` on the ``python3`` kernel in a temporary working
directory; jupyter_client launches a kernel spec whose command is ``python`` with this
interpreter (``sys.executable``), which a first injected cell checks, so the kernel sees the
same venv and ``reef_sb3``. Budgets go through the notebooks' environment variables
(``REEF_NOTEBOOK_*``), which the kernel inherits.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = ("quickstart.ipynb", "reproduce.ipynb")
CELL_TIMEOUT_S = 300

CHECK_KERNEL = (
    "import sys, reef_sb3\n"
    "print('KERNEL_PREFIX=' + sys.prefix)\n"
    "print('REEF_SB3_FILE=' + reef_sb3.__file__)"
)


def _read(name: str):
    return nbformat.read(NOTEBOOKS / name, as_version=4)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_committed_without_outputs(name: str) -> None:
    nb = _read(name)
    nbformat.validate(nb)
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, (
        f"{name}: code cells {dirty} hold outputs or an execution count; clear them before "
        "committing (jupyter nbconvert --clear-output --inplace, or nbstripout)"
    )


def _execute(name: str, workdir: Path):
    """Run the notebook (after a kernel check cell) in ``workdir``; return the executed cells
    of the notebook itself and the check cell's text."""
    nb = _read(name)
    nb.cells.insert(0, nbformat.v4.new_code_cell(CHECK_KERNEL))
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=CELL_TIMEOUT_S,
        resources={"metadata": {"path": str(workdir)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    check = _text(nb.cells[0])
    assert f"KERNEL_PREFIX={sys.prefix}\n" in check, (
        f"the kernel runs another Python than the tests ({sys.prefix}): {check}"
    )
    assert "REEF_SB3_FILE=" in check
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            errors = [o for o in cell.outputs if o.output_type == "error"]
            assert not errors, f"{name} cell {i}: {errors}"
    return nb.cells[1:]


def _text(cell) -> str:
    """The text a code cell printed or displayed (streams and text/plain, text/markdown)."""
    parts = []
    for out in cell.get("outputs", []):
        if out.output_type == "stream":
            parts.append(out.text)
        elif out.output_type in ("execute_result", "display_data"):
            for mime in ("text/plain", "text/markdown"):
                if mime in out.data:
                    parts.append(out.data[mime])
    return "\n".join(parts)


def _has_image(cell) -> bool:
    return any(
        out.output_type in ("display_data", "execute_result") and "image/png" in out.data
        for out in cell.get("outputs", [])
    )


@pytest.fixture
def notebook_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    return tmp_path


def test_quickstart_runs(notebook_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from reef_sb3.tasks import task_set

    monkeypatch.setenv("REEF_NOTEBOOK_STEPS", "400")
    monkeypatch.setenv("REEF_NOTEBOOK_EPISODES", "1")
    cells = [c for c in _execute("quickstart.ipynb", notebook_env) if c.cell_type == "code"]
    text = "\n".join(_text(c) for c in cells)
    assert "training budget: 400 steps" in text
    assert "trained 400 steps" in text
    assert sum(_has_image(c) for c in cells) >= 2, "expected the AUV frames and the grid frame"
    # the per-task table is the last cell: every train and test task has a row
    table = _text(cells[-1])
    tasks = task_set("reef_grid/train").names + task_set("reef_grid/test").names
    missing = [t for t in tasks if t not in table]
    assert not missing, f"per-task table lacks {missing}:\n{table}"
    for column in ("mean_return", "success_rate"):
        assert column in table


def _cli_importable() -> str | None:
    try:
        importlib.import_module("reef_sb3.experiments.cli")
    except ImportError as exc:
        return f"the experiment CLI (reef_sb3.experiments.cli) is not importable yet: {exc}"
    return None


def test_reproduce_runs(notebook_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    reason = _cli_importable()
    if reason:
        pytest.skip(reason)
    out = notebook_env / "exp"
    for var, value in {
        "REEF_NOTEBOOK_STEPS": "600",
        "REEF_NOTEBOOK_SEEDS": "2",
        "REEF_NOTEBOOK_EVAL_FREQ": "300",
        "REEF_NOTEBOOK_EPISODES": "1",
        "REEF_NOTEBOOK_REPS": "50",
        "REEF_NOTEBOOK_WORKERS": "2",
        "REEF_NOTEBOOK_OUT": str(out),
    }.items():
        monkeypatch.setenv(var, value)
    cells = [c for c in _execute("reproduce.ipynb", notebook_env) if c.cell_type == "code"]
    summary = out / "report" / "summary.md"
    assert summary.is_file(), f"no {summary}"
    assert list((out / "report").glob("*.png")), "the report wrote no PNG figure"
    assert any(_has_image(c) for c in cells), "the notebook displayed no figure"
    shown = _text(cells[-1])
    first_line = next(line for line in summary.read_text().splitlines() if line.strip())
    assert first_line.strip() in shown, "the notebook did not display summary.md"

"""Execute the notebooks in notebooks/ with nbclient (small budgets, in a temporary folder)."""

from pathlib import Path

import nbformat
import pytest

pytest.importorskip("ipykernel")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = ("quickstart", "leaderboard", "fleet")


def _execute(name: str, tmp_path: Path, monkeypatch) -> nbformat.NotebookNode:
    """Run ``notebooks/<name>.ipynb`` with ``tmp_path`` as the kernel's working directory."""
    monkeypatch.setenv("MPLBACKEND", "Agg")  # inherited by the kernel process
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    errors = [
        output
        for cell in nb.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "error"
    ]
    assert not errors, [f"{e.ename}: {e.evalue}" for e in errors]
    return nb


def _outputs(nb: nbformat.NotebookNode) -> list:
    return [output for cell in nb.cells if cell.cell_type == "code" for output in cell.outputs]


def _text(output) -> str:
    if output.output_type == "stream":
        return output.text
    return output.get("data", {}).get("text/plain", "")


def test_quickstart_runs(tmp_path, monkeypatch):
    nb = _execute("quickstart", tmp_path, monkeypatch)
    outputs = _outputs(nb)
    text = "".join(_text(output) for output in outputs)
    assert "transferred_kg" in text  # the printed episode metrics
    assert "end reason: track_end" in text
    assert "(600, 600, 3) uint8" in text  # the rendered frame
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    assert len(images) >= 3  # trajectories, fig. 8 curves, rendered frame


def test_leaderboard_runs(tmp_path, monkeypatch):
    nb = _execute("leaderboard", tmp_path, monkeypatch)
    assert len(list((tmp_path / "results").glob("*.json"))) == 4
    board = tmp_path / "leaderboard_out" / "LEADERBOARD.md"
    assert board.is_file()
    assert "planner" in board.read_text(encoding="utf-8")
    outputs = _outputs(nb)
    assert any("text/markdown" in output.get("data", {}) for output in outputs)
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    assert len(images) >= 2  # the bar charts and the aggregate chart


def test_leaderboard_run_from_notebooks_folder_reads_the_repository_results(tmp_path, monkeypatch):
    """Kernel in <repo>/notebooks (jupyter's default): RESULTS = "results" is ../results."""
    repo_results = NOTEBOOKS.parent / "results"
    chosen = sorted(repo_results.glob("*__straight__seed100[01]__ep0.json"))
    if len({p.name.split("__")[0] for p in chosen}) < 2:
        pytest.skip("the committed results/ lacks two policies on 'straight'")
    (tmp_path / "results").mkdir()
    for path in chosen:
        (tmp_path / "results" / path.name).write_bytes(path.read_bytes())
    (tmp_path / "notebooks").mkdir()
    nb = _execute("leaderboard", tmp_path / "notebooks", monkeypatch)
    text = "".join(_text(output) for output in _outputs(nb))
    assert "using the results in ../results/" in text and f"{len(chosen)} results" in text
    assert not (tmp_path / "notebooks" / "results").exists()  # nothing built beside it
    board = (tmp_path / "notebooks" / "leaderboard_out" / "LEADERBOARD.md").read_text()
    assert all(f"`{p.name.split('__')[0]}`" in board for p in chosen)


def test_fleet_runs(tmp_path, monkeypatch):
    nb = _execute("fleet", tmp_path, monkeypatch)
    figures = sorted(p.name for p in (tmp_path / "fleet_out").glob("*.png"))
    assert figures == [
        f"{kind}_{d}.png" for kind in ("gantt", "map") for d in ("heuristic", "optimising")
    ]
    outputs = _outputs(nb)
    table = "".join(
        "".join(output["data"]["text/markdown"])
        for output in outputs
        if "text/markdown" in output.get("data", {})
    )
    assert "| metric | heuristic | optimising |" in table and "`combine_idle_s`" in table
    text = "".join(_text(output) for output in outputs)
    assert "['combine_0', 'combine_1', 'cart_0', 'cart_1']" in text  # the fleet env's agents
    assert "'delivered':" in text  # GrainCartField-v0's reward terms
    images = [output for output in outputs if "image/png" in output.get("data", {})]
    assert len(images) >= 5  # two maps, two Gantt charts, the GrainCartField-v0 frame


@pytest.mark.parametrize("name", NAMES)
def test_committed_notebook_is_clean(name):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code
    for cell in code:
        assert cell.outputs == [], f"{name}: a code cell has outputs"
        assert cell.execution_count is None, f"{name}: a code cell has an execution count"
    assert nb.metadata.kernelspec.name == "python3"


def test_leaderboard_has_parameters_cell():
    nb = nbformat.read(NOTEBOOKS / "leaderboard.ipynb", as_version=4)
    first = next(cell for cell in nb.cells if cell.cell_type == "code")
    assert "parameters" in first.metadata.get("tags", [])
    assert 'RESULTS = "results"' in first.source
    assert "BUILD_IF_MISSING = True" in first.source

"""The example notebook (examples/notebook.ipynb) runs, in a kernel of this venv's Python, and says what it should:
the engines agree within q_max_dev, computed torque tracks, the recorded log is within its tolerance and the
interpolation error well below it, the sweep runs its noise-free case once per grid point. It is stored without
outputs (what is shown comes from running it).

The kernel is this interpreter's ipykernel (``ipykernel.kernelspec.get_kernel_dict``), never a kernelspec found on
the machine: a user's own ``python3`` kernel could be another Python without simxval.
"""

from __future__ import annotations

import re
from pathlib import Path

import nbclient  # the test extra (`make install`): a missing runner is a failure, not a skip
import nbformat
import pytest
from ipykernel.kernelspec import get_kernel_dict
from jupyter_client.kernelspec import KernelSpec, KernelSpecManager
from jupyter_client.manager import KernelManager

pytestmark = pytest.mark.engines

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
NOTEBOOK = EXAMPLES / "notebook.ipynb"
ENGINES = ("dart", "drake", "mujoco", "pybullet")
#: Seconds one cell may take (the whole notebook took 6 s alone, 16 s on a loaded 2-core machine).
CELL_TIMEOUT_S = 300
NUMBER = r"([0-9.eE+-]+)"


class _ThisPython(KernelSpecManager):
    """Every kernel name resolves to an ipykernel of the interpreter running the tests."""

    def get_kernel_spec(self, kernel_name: str) -> KernelSpec:
        return KernelSpec(resource_dir="", **get_kernel_dict())


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The notebook, executed in examples/ (it reads data/recorded_pendulum3.csv relative to it)."""
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    with pytest.MonkeyPatch.context() as patch:  # the kernel's connection file, not in the user's home
        patch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path_factory.mktemp("jupyter-runtime")))
        manager = KernelManager(kernel_name="python3", kernel_spec_manager=_ThisPython())
        client = nbclient.NotebookClient(
            notebook, km=manager, timeout=CELL_TIMEOUT_S, resources={"metadata": {"path": str(EXAMPLES)}}
        )
        client.execute()
    return notebook


def _cell(notebook, marker: str):
    """The one code cell whose source contains ``marker``."""
    cells = [c for c in notebook.cells if c.cell_type == "code" and marker in c.source]
    assert len(cells) == 1, (marker, len(cells))
    return cells[0]


def _text(cell) -> str:
    return "".join(out.get("text", "") for out in cell.outputs if out.output_type == "stream")


def _data(cell, mime: str) -> str:
    values = [out["data"][mime] for out in cell.outputs if "data" in out and mime in out["data"]]
    assert values, (mime, cell.source[:80])
    return values[-1]


def test_it_is_stored_without_outputs():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, cell.source[:80]


def test_the_engines_agree_and_computed_torque_tracks(executed):
    for label, marker, outcome in (
        ("computed torque", "computed_torque = harness.cross_validate(", "tracked"),
        ("model-free", "model_free = harness.cross_validate(", "not_tracking"),
    ):
        text = _text(_cell(executed, marker))
        assert f"{label}: engine-independent, outcome {outcome}" in text, text
        match = re.search(rf"{label}: worst pair .*: {NUMBER} rad \(q_max_dev {NUMBER} rad\)", text)
        assert match, text
        deviation, tolerance = map(float, match.groups())
        assert tolerance == 1e-8 and 0 <= deviation < tolerance, text


def test_the_html_summary_and_the_figures_are_shown(executed):
    html = _data(_html_cell(executed), "text/html")
    assert "engine-independent" in html and all(engine in html for engine in ENGINES)
    for marker in ('trajectories["mujoco"].plot()', "computed_torque.plot()", "against_log.plot()"):
        assert _data(_cell(executed, marker), "image/png")


def _html_cell(notebook):
    """The cell that shows ``computed_torque`` by its HTML repr (its whole source is the name)."""
    cells = [c for c in notebook.cells if c.cell_type == "code" and c.source.strip() == "computed_torque"]
    assert len(cells) == 1
    return cells[0]


def test_every_engine_is_within_the_tolerance_of_the_recorded_log(executed):
    text = _text(_cell(executed, "against=log,"))
    rows = re.findall(
        rf"(\w+) vs log: max \|q - q_log\| {NUMBER} rad, rms {NUMBER} rad, linear interpolation error {NUMBER} rad, "
        rf"tolerance {NUMBER} rad",
        text,
    )
    assert sorted(row[0] for row in rows) == sorted(ENGINES), text
    for engine, deviation, rms, interpolation, tolerance in rows:
        deviation, rms, interpolation, tolerance = map(float, (deviation, rms, interpolation, tolerance))
        assert tolerance == 1e-3 and 0 < deviation < tolerance, (engine, text)
        assert 0.5e-4 < rms < 3e-4, (engine, text)  # the log's sensor noise, 1e-4 rad (std)
        assert 0 < interpolation < tolerance / 100, (engine, text)  # measured 9.85e-6 rad
    assert "against the log, the engines: engine-independent" in text


def test_the_sweep_runs_each_noise_free_case_once(executed):
    text = _text(_cell(executed, 'cases = pd.read_parquet(summary.out_dir / "cases.parquet")'))
    assert "sweep: 4 cases run, 4 noise-free duplicates not run, 2/2 groups engine-independent" in text, text
    table = _data(_cell(executed, 'cases = pd.read_parquet(summary.out_dir / "cases.parquet")'), "text/html")
    assert "duplicate_seeds" in table and table.count("[1]") == 4
    assert "engine-independent" in _data(_cell(executed, "verdicts[["), "text/html")
    assert "RunSummary(" in _data(_cell(executed, "summary = harness.run_experiment("), "text/plain")

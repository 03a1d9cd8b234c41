"""The notebooks of examples/ run from top to bottom as they are (with the examples extra:
nbclient, nbformat, ipykernel; skipped without it)."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow  # about 25 s on a 2-core CPU, most of it compiling the sweep
def test_sweep_notebook_runs_and_plots(monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = nbformat.read(REPO / "examples" / "sweep.ipynb", as_version=4)
    nbformat.validate(nb)
    assert len(nb.cells) <= 12
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # stored without outputs
    # the kernel imports this checkout's pi2jax, not another one installed in the environment
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb.cells.append(nbformat.v4.new_code_cell("print('pi2jax from', pi2jax.__file__)"))
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "(6, 8, 41): first call" in text, text
    assert f"pi2jax from {REPO / 'pi2jax' / '__init__.py'}" in text, text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the plot
    finals = [float(line.rsplit(" ", 1)[1]) for line in text.splitlines() if "final cost" in line]
    assert len(finals) == 6 and finals[3] < 0.5 * finals[0]  # h = 10 learns faster than h = 1

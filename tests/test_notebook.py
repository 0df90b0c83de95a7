"""The quickstart notebook (docs/examples/quickstart.ipynb) runs from a clean kernel, cell by cell, without an error
(issue #32). It is stored without outputs; CI (``make test-slow``) runs it on the head CT that ``.ci/deps.sh``
installs, so there the phantom fallback fails the test."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from .conftest import STRICT_SLOW_ENV

NOTEBOOK = Path(__file__).resolve().parents[1] / "docs" / "examples" / "quickstart.ipynb"


def test_the_notebook_is_stored_without_outputs():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)


@pytest.mark.slow
def test_the_notebook_runs_from_a_clean_kernel(tmp_path):
    """~25 s on 2 cores with the numba cache warm (``make test`` warms it)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})  # fmt: skip
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    html = [o["data"]["text/html"] for c in nb.cells for o in c.get("outputs", []) if "text/html" in o.get("data", {})]
    assert any("<iframe" in h for h in html), "the result did not show itself (_repr_html_)"
    assert "PSNR" in text and "faster than ray-casting" in text
    if os.environ.get(STRICT_SLOW_ENV) == "1":  # CI installs the head CT: a fallback hides a broken install step
        assert "note: no real volume" not in text, text[:500]

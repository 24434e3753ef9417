"""Every notebook runs top to bottom at reduced size (WMR_NOTEBOOK_QUICK=1)."""

import glob
import json
import os
import re

import pytest

pytestmark = pytest.mark.slow  # spawns processes / runs the notebooks or a peer: the slow tier

HERE = os.path.join(os.path.dirname(__file__), "..", "notebooks")
NOTEBOOKS = sorted(glob.glob(os.path.join(HERE, "*.ipynb")))


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_committed_without_outputs(path):
    nb = json.load(open(path))
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert not cell.get("outputs"), f"{path}: commit notebooks without outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_uses_only_public_api(path):
    src = "\n".join("".join(c["source"]) for c in json.load(open(path))["cells"])
    # no private attributes or modules (NamedTuple._replace is public API)
    assert not re.search(r"\._(?!replace\b)", src), re.search(r".{30}\._(?!replace\b).{20}", src)
    assert not re.search(r"(wmr_jax|tuning)(\.\w+)*\._", src)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_executes(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("WMR_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError on any error

"""Build the tutorial notebooks from plain cell lists (keeps them diffable and output-free).

python notebooks/_build.py        # rewrites notebooks/*.ipynb without outputs
"""

import os
import sys

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def write(name, cells):
    nb = new_notebook(
        cells=[new_markdown_cell(c[3:]) if c.startswith("md:") else new_code_cell(c) for c in cells]
    )
    for i, cell in enumerate(nb.cells):
        cell.id = f"cell-{i:02d}"  # fixed ids: rebuilding an unchanged notebook changes nothing
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    nbformat.write(nb, os.path.join(HERE, name))


if __name__ == "__main__":
    import importlib

    names = os.listdir(HERE)
    for mod in sorted(f[:-3] for f in names if f.startswith("nb_") and f.endswith(".py")):
        m = importlib.import_module(mod)
        write(m.NAME, m.CELLS)
        print("wrote", m.NAME)

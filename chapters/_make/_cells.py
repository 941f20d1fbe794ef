"""What every chapter maker shares: collect markdown and code cells, then write the notebook
(unexecuted) with stable cell ids, so that a regenerated notebook diffs only where it changed.

    from _cells import Cells
    nb = Cells("04_planning")      # the notebook's name, chapters/04_planning.ipynb
    nb.md("# Title")
    nb.code("print(1)")
    nb.write()                     # or to the path after --out on the command line
"""

import hashlib
import sys
from pathlib import Path

import nbformat


class Cells:
    def __init__(self, name: str):
        self.name = name
        self.cells = []

    def md(self, text: str):
        self.cells.append(("markdown", text.strip("\n")))

    def code(self, text: str):
        self.cells.append(("code", text.strip("\n")))

    def out_path(self) -> str:
        if "--out" in sys.argv:
            return sys.argv[sys.argv.index("--out") + 1]
        return str(Path(__file__).resolve().parents[1] / f"{self.name}.ipynb")

    def write(self, out: str | None = None):
        out = out or self.out_path()
        nb = nbformat.v4.new_notebook()
        nb.metadata = {"kernelspec": {"display_name": "Python 3", "language": "python",
                                      "name": "python3"},
                       "language_info": {"name": "python"}}
        for i, (kind, text) in enumerate(self.cells):
            cell = nbformat.v4.new_markdown_cell(text) if kind == "markdown" else \
                nbformat.v4.new_code_cell(text)
            cell["id"] = hashlib.sha1(f"{self.name}:{i}:{kind}".encode()).hexdigest()[:8]
            nb.cells.append(cell)
        nbformat.write(nb, out)
        print("wrote", out, len(nb.cells), "cells")

"""What the solution makers share: cells as (kind, text, tags), written with stable ids."""

import hashlib
from pathlib import Path

import nbformat

SOLUTIONS = Path(__file__).resolve().parents[1]


class Cells(list):
    def md(self, text):
        self.append(("markdown", text.strip("\n"), []))

    def code(self, text, tags=()):
        self.append(("code", text.strip("\n"), list(tags)))


def write(name: str, cells: Cells) -> Path:
    """Writes solutions/<name>.ipynb (unexecuted; then run chapters/_make/run_notebook.py on it
    to record the checked outputs, and `python -m autograder exercises`)."""
    nb = nbformat.v4.new_notebook()
    nb.metadata = {"kernelspec": {"display_name": "Python 3", "language": "python",
                                  "name": "python3"},
                   "language_info": {"name": "python"},
                   "autograder": {"exercise": name}}
    for i, (kind, text, tags) in enumerate(cells):
        cell = nbformat.v4.new_markdown_cell(text) if kind == "markdown" else \
            nbformat.v4.new_code_cell(text)
        cell["id"] = hashlib.sha1(f"{name}:{i}:{kind}".encode()).hexdigest()[:8]
        if tags:
            cell.metadata["tags"] = tags
        nb.cells.append(cell)
    out = SOLUTIONS / f"{name}.ipynb"
    out.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, out)
    print("wrote", out, len(nb.cells), "cells")
    return out

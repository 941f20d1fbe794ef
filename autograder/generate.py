"""`python -m autograder exercises [--check]`: writes exercises/ from solutions/.

Every notebook under solutions/ becomes the notebook of the same path under exercises/, with:
- every block between a `# BEGIN SOLUTION` line and its `# END SOLUTION` line replaced by a stub
  at the marker's indentation: `# YOUR CODE HERE` and `raise NotImplementedError(hint)`, the
  hint being the text after `# BEGIN SOLUTION:` on the marker line;
- a cell tagged `solution-only` dropped;
- every output and execution count cleared, and `# NBVAL_CHECK_OUTPUT` markers removed (the
  exercise is the student's to run);
- its metadata saying which exercise it is (`metadata.autograder.exercise`).
The written JSON depends on the solutions' sources only (not on their outputs), so re-running a
solution notebook never makes exercises/ stale. `--check` writes nothing and exits non-zero if
exercises/ differs from what it would write (a test runs it).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from autograder import paths

BEGIN = re.compile(r"^(?P<indent>[ \t]*)# BEGIN SOLUTION(?::\s*(?P<hint>.*?))?\s*$")
END = re.compile(r"^[ \t]*# END SOLUTION\s*$")


class MarkerError(ValueError):
    pass


def strip_solution(source: str, where: str = "") -> str:
    """`source` with its solution blocks replaced by stubs (see the module docstring)."""
    out, inside = [], None
    for n, line in enumerate(source.splitlines(), 1):
        begin = BEGIN.match(line)
        if begin:
            if inside is not None:
                raise MarkerError(f"{where}: line {n}: BEGIN SOLUTION inside another block")
            inside = n
            indent, hint = begin.group("indent"), begin.group("hint")
            out.append(f"{indent}# YOUR CODE HERE")
            out.append(f"{indent}raise NotImplementedError({json.dumps(hint) if hint else ''})")
            continue
        if END.match(line):
            if inside is None:
                raise MarkerError(f"{where}: line {n}: END SOLUTION without BEGIN SOLUTION")
            inside = None
            continue
        if inside is None:
            out.append(line)
    if inside is not None:
        raise MarkerError(f"{where}: line {inside}: BEGIN SOLUTION without END SOLUTION")
    return "\n".join(out)


def exercise_notebook(solution: dict, name: str, where: str = "") -> dict:
    """The exercise notebook (a dict) made from a solution notebook (a dict)."""
    cells = []
    for k, cell in enumerate(solution["cells"]):
        tags = cell.get("metadata", {}).get("tags", [])
        if "solution-only" in tags:
            continue
        source = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
        new = {
            "cell_type": cell["cell_type"],
            "id": cell.get("id", f"cell{k}"),
            "metadata": {"tags": tags} if tags else {},
        }
        if cell["cell_type"] == "code":
            lines = [
                ln
                for ln in strip_solution(source, f"{where} cell {k}").splitlines()
                if ln.strip() != "# NBVAL_CHECK_OUTPUT"
            ]
            new.update(execution_count=None, outputs=[], source="\n".join(lines))
        else:
            new["source"] = source
        cells.append(new)
    metadata = {
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
        "autograder": {"exercise": name},
    }
    return {"cells": cells, "metadata": metadata, "nbformat": 4, "nbformat_minor": 5}


def dumps(nb: dict) -> str:
    """As Jupyter writes notebooks: one-space indent, sources as lists of lines."""
    nb = json.loads(json.dumps(nb))
    for cell in nb["cells"]:
        text = cell["source"]
        lines = text.splitlines(keepends=True)
        cell["source"] = lines
    return json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def solution_notebooks() -> list[Path]:
    return sorted(
        p for p in paths.SOLUTIONS.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts
    )


def run(check: bool = False, out=print) -> int:
    """Writes (or with `check`, compares) every exercise notebook; returns how many differ."""
    stale = 0
    expected = set()
    for solution in solution_notebooks():
        relative = solution.relative_to(paths.SOLUTIONS)
        name = relative.with_suffix("").as_posix()
        target = paths.EXERCISES / relative
        expected.add(target)
        text = dumps(exercise_notebook(json.loads(solution.read_text()), name, str(relative)))
        current = target.read_text() if target.exists() else None
        if current == text:
            continue
        stale += 1
        if check:
            out(
                f"{target.relative_to(paths.ROOT)} is out of date: run python -m autograder "
                "exercises"
            )
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
            out(f"wrote {target.relative_to(paths.ROOT)}")
    for orphan in sorted(paths.EXERCISES.rglob("*.ipynb")) if paths.EXERCISES.exists() else []:
        if orphan not in expected and ".ipynb_checkpoints" not in orphan.parts:
            stale += 1
            out(
                f"{orphan.relative_to(paths.ROOT)} has no solution notebook"
                + ("" if check else " (left in place; remove it by hand)")
            )
    return stale

"""`python -m course refresh`: brings every generated notebook up to date with its source.

Each chapter (`chapters/NN_name.ipynb`) and each solution (`solutions/<area>/<name>.ipynb`) is
paired with a jupytext percent-format source of the same name (`.py`): code as code, markdown as
comments, cell tags in the `# %%` line. A person edits either, the source in an editor or the
notebook in JupyterLab (where jupytext keeps the two in step). The `.py` is what counts.
`refresh`, in order:

1. gives each notebook the cells of its source, keeping the cell ids and the stored outputs of
   the cells that did not change (jupytext's pairing: an inserted cell gets a new id, the others
   keep theirs, so a diff shows only what changed);
2. executes the notebooks whose code cells changed (or those named, or all with `--all`) as the
   tests run them (`MANIPULATION_SHORT=1`, a fresh kernel in the notebook's folder) and keeps
   only the outputs of the cells that nbval checks (`# NBVAL_CHECK_OUTPUT` on their first line);
   a change of text alone keeps the stored outputs;
3. writes `exercises/` from `solutions/` (`python -m autograder exercises`).

`--check` writes nothing and exits 1 if anything would change: tests/test_notebook_sources.py
runs it, so a notebook that differs from its source, or carries other outputs, fails CI.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import jupytext
import nbformat

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIRS = ("chapters", "solutions")
SOURCE_FORMAT = "py:percent"
CHECKED = "# NBVAL_CHECK_OUTPUT"
CHECKED_COUNT = 1
CELL_TIMEOUT = 600  # seconds; a chapter's longest cell in short mode takes well under a minute


class RefreshError(RuntimeError):
    """A notebook or its source is not as refresh needs it (the message says how to fix it)."""


@dataclass
class Pair:
    notebook: Path
    source: Path

    @property
    def name(self) -> str:
        return (
            self.notebook.relative_to(ROOT).as_posix()
            if self.notebook.is_relative_to(ROOT)
            else str(self.notebook)
        )


def is_checked(cell) -> bool:
    """Whether nbval compares this code cell's output with the stored one."""
    return cell.cell_type == "code" and cell.source.lstrip().startswith(CHECKED)


def is_notebook_source(path: Path) -> bool:
    """Whether `path` is a jupytext notebook source (its header names jupytext), not a module."""
    head = path.read_text(errors="replace")[:2000]
    return head.startswith("# ---") and "#   jupytext:" in head


def find_pairs(root: Path = ROOT) -> list[Pair]:
    """Every notebook of chapters/ and solutions/ with its source (a source without a notebook
    yet is a pair too: refresh writes the notebook); a notebook without a source is an error."""
    pairs, missing = {}, []
    for folder in NOTEBOOK_DIRS:
        for notebook in sorted((root / folder).rglob("*.ipynb")):
            if ".ipynb_checkpoints" in notebook.parts:
                continue
            source = notebook.with_suffix(".py")
            if not source.exists():
                missing.append(
                    f"{notebook.relative_to(root)} has no source {source.name}: pair "
                    f"it with `jupytext --set-formats ipynb,{SOURCE_FORMAT} "
                    f"{notebook.relative_to(root)}`"
                )
            pairs[notebook] = Pair(notebook, source)
        for source in sorted((root / folder).rglob("*.py")):
            if is_notebook_source(source) and ".ipynb_checkpoints" not in source.parts:
                pairs.setdefault(
                    source.with_suffix(".ipynb"), Pair(source.with_suffix(".ipynb"), source)
                )
    if missing:
        raise RefreshError("\n".join(missing))
    return [pairs[k] for k in sorted(pairs)]


def normalized(nb):
    """`nb` as it is stored: outputs only on checked cells (one stream output per name, as nbval
    compares them), no timings, no widget state, the language named only. nbval compares only
    the cells that were run (an execution count), so each checked cell has count 1 and every
    other cell none: a cell inserted above changes no other cell's count."""
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type != "code":
            continue
        if not is_checked(cell):
            cell.outputs = []
            cell.execution_count = None
            continue
        cell.execution_count = CHECKED_COUNT
        merged = []
        for output in cell.outputs:
            if (
                merged
                and output.output_type == "stream"
                and merged[-1].output_type == "stream"
                and merged[-1].name == output.name
            ):
                merged[-1].text += output.text
            else:
                merged.append(output)
        for output in merged:
            if output.output_type == "execute_result":
                output.execution_count = CHECKED_COUNT
        cell.outputs = merged
    nb.metadata["language_info"] = {"name": "python"}
    # A run's widget models (a progress bar's, a slider's) have ids drawn afresh each run: they
    # belong to the reader's kernel, not to the stored notebook.
    nb.metadata.pop("widgets", None)
    return nb


def synced(pair: Pair):
    """The notebook with the cells of its source and the stored outputs of unchanged cells."""
    try:
        source = jupytext.read(pair.source, fmt=SOURCE_FORMAT)
    except Exception as e:  # jupytext raises several kinds on a malformed file
        raise RefreshError(
            f"{pair.source}: not a readable jupytext percent-format source ({e})"
        ) from None
    if pair.notebook.exists():
        stored = nbformat.read(pair.notebook, as_version=4)
        nb = jupytext.combine.combine_inputs_with_outputs(source, stored, fmt=SOURCE_FORMAT)
    else:
        nb = source
    nb.metadata.setdefault("jupytext", {})["formats"] = f"ipynb,{SOURCE_FORMAT}"
    nb.metadata["jupytext"].pop("notebook_metadata_filter", None)
    nb.metadata["jupytext"].pop("text_representation", None)
    nb.metadata.setdefault(
        "kernelspec", {"display_name": "Python 3", "language": "python", "name": "python3"}
    )
    return normalized(nb)


def dumps(nb) -> str:
    return nbformat.writes(nb) + "\n"


def inputs(nb) -> list:
    """What a notebook's source determines: each cell's kind, source and tags."""
    return [(c.cell_type, c.source, tuple(c.metadata.get("tags", []))) for c in nb.cells]


def code(cell_inputs: list) -> list:
    """The code cells' part of `inputs`."""
    return [c for c in cell_inputs if c[0] == "code"]


def execute(nb, path: Path, out=print):
    """Runs `nb` (a notebook at `path`) as the tests do; a failing cell raises RefreshError."""
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    env_before = dict(os.environ)
    os.environ["MANIPULATION_SHORT"] = "1"
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    start = time.time()
    try:
        NotebookClient(
            nb,
            timeout=CELL_TIMEOUT,
            kernel_name="python3",
            resources={"metadata": {"path": str(path.parent)}},
        ).execute()
    except CellExecutionError as e:
        raise RefreshError(f"{path}: a cell failed, the notebook was not written:\n{e}") from None
    finally:
        os.environ.clear()
        os.environ.update(env_before)
    out(f"executed {path.name} in {time.time() - start:.0f} s")
    return normalized(nb)


def refresh(
    names=(),
    run_all=False,
    check=False,
    execute_changed=True,
    out=print,
    root: Path = ROOT,
    exercises: bool = True,
) -> int:
    """Brings the notebooks under `root` and (with `exercises`) exercises/ up to date (see the
    module docstring); returns how many files differ(ed)."""
    wanted = {Path(n).resolve().with_suffix("") for n in names}
    differ = 0
    for pair in find_pairs(root):
        nb = synced(pair)
        current = pair.notebook.read_text() if pair.notebook.exists() else None
        old_inputs = inputs(nbformat.reads(current, as_version=4)) if current else None
        changed = old_inputs != inputs(nb)
        # Only a change of code can change an output: text alone keeps the stored outputs.
        code_changed = old_inputs is None or code(old_inputs) != code(inputs(nb))
        named = pair.notebook.resolve().with_suffix("") in wanted
        if not check and (run_all or named or (code_changed and execute_changed)):
            nb = execute(nb, pair.notebook, out)
        text = dumps(nb)
        if text == current:
            continue
        differ += 1
        if check:
            why = (
                "its cells differ from its source"
                if changed
                else (
                    "it carries outputs or execution data other than the checked cells' stored "
                    "outputs"
                )
            )
            out(f"{pair.name}: {why}; run `python -m course refresh`")
        else:
            pair.notebook.write_text(text)
            out(f"wrote {pair.name}")
    if exercises:
        from autograder.generate import run as write_exercises

        differ += write_exercises(check=check, out=out)
    return differ


def add_arguments(p):
    p.add_argument(
        "notebooks", nargs="*", help="also execute these notebooks (.ipynb or .py), changed or not"
    )
    p.add_argument("--all", action="store_true", help="execute every notebook")
    p.add_argument(
        "--no-execute",
        action="store_true",
        help="only sync cells from the sources (their checked outputs may then be "
        "missing; nbval will say so)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 if any notebook or exercise is out of date",
    )


def run(args) -> int:
    try:
        differ = refresh(
            args.notebooks, run_all=args.all, check=args.check, execute_changed=not args.no_execute
        )
    except RefreshError as e:
        print(f"refresh: {e}", file=sys.stderr)
        return 1
    if args.check:
        return 1 if differ else 0
    print("up to date" if not differ else f"{differ} file(s) written")
    return 0

"""Notebooks and their sources: every chapter and solution notebook is what its jupytext source
says, carries no outputs but the checked cells', keeps its cell ids when a cell is inserted, and
the sources (and the instructors' tools) pass the linter."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from course import refresh

ROOT = Path(__file__).resolve().parents[1]


def test_every_notebook_is_its_source_with_only_the_checked_outputs():
    messages = []
    differ = refresh.refresh(check=True, out=messages.append)
    assert differ == 0, "\n".join(messages)
    pairs = refresh.find_pairs()
    names = {p.notebook.relative_to(ROOT).as_posix() for p in pairs}
    assert {"chapters/01_systems.ipynb", "solutions/perception/icp.ipynb"} <= names
    assert all(p.source.exists() and p.notebook.exists() for p in pairs)
    for pair in pairs:
        nb = nbformat.read(pair.notebook, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code" and not refresh.is_checked(cell):
                assert cell.execution_count is None and not cell.outputs, (pair.name, cell.id)


@pytest.fixture
def chapter_copy(tmp_path):
    """A scratch course with one chapter pair (chapters/01_systems) and no solutions."""
    (tmp_path / "chapters").mkdir()
    (tmp_path / "solutions").mkdir()
    for suffix in (".py", ".ipynb"):
        shutil.copy(ROOT / "chapters" / f"01_systems{suffix}", tmp_path / "chapters")
    return tmp_path


def test_a_cell_inserted_in_the_source_gets_a_new_id_and_the_others_keep_theirs(chapter_copy):
    pair = refresh.find_pairs(chapter_copy)[0]
    before = nbformat.read(pair.notebook, as_version=4)
    checked = {c.id: c.outputs for c in before.cells if refresh.is_checked(c) and c.outputs}
    assert checked, "chapter 1 has checked outputs"
    text = pair.source.read_text()
    first_code = text.index("\n# %%\n")
    pair.source.write_text(text[:first_code] + "\n# %%\nprint('a new cell')\n" + text[first_code:])
    nb = refresh.synced(pair)
    ids = [c.id for c in nb.cells]
    old = [c.id for c in before.cells]
    assert len(ids) == len(old) + 1 and len(set(ids)) == len(ids)
    new = [i for i in ids if i not in old]
    assert len(new) == 1 and nb.cells[ids.index(new[0])].source == "print('a new cell')"
    assert [i for i in ids if i in old] == old
    for cell in nb.cells:  # the unchanged checked cells keep their stored outputs
        if cell.id in checked:
            assert cell.outputs == checked[cell.id]


def test_a_change_of_text_alone_is_written_without_running_the_notebook(chapter_copy):
    pair = refresh.find_pairs(chapter_copy)[0]
    before = nbformat.read(pair.notebook, as_version=4)
    pair.source.write_text(pair.source.read_text().replace("# Chapter 1", "# Chapter One", 1))
    messages = []
    assert refresh.refresh(root=chapter_copy, exercises=False, out=messages.append) == 1
    assert not any(m.startswith("executed") for m in messages), messages
    after = nbformat.read(pair.notebook, as_version=4)
    assert after.cells[0].source.startswith("# Chapter One")
    assert [c.get("outputs") for c in after.cells] == [c.get("outputs") for c in before.cells]


def test_check_names_a_notebook_that_differs_from_its_source(chapter_copy):
    pair = refresh.find_pairs(chapter_copy)[0]
    pair.source.write_text(pair.source.read_text().replace("# Chapter 1", "# Chapter One", 1))
    messages = []
    pair_only = [m for m in _check(chapter_copy, messages) if "01_systems" in m]
    assert pair_only and "differ from its source" in pair_only[0], messages


def test_check_names_a_notebook_with_unchecked_outputs(chapter_copy):
    pair = refresh.find_pairs(chapter_copy)[0]
    nb = nbformat.read(pair.notebook, as_version=4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and not refresh.is_checked(c))
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="left over\n")]
    nbformat.write(nb, pair.notebook)
    messages = []
    assert any("carries outputs" in m for m in _check(chapter_copy, messages)), messages


def test_a_notebook_without_a_source_is_an_error_that_says_how_to_pair_it(chapter_copy):
    (chapter_copy / "chapters" / "01_systems.py").unlink()
    with pytest.raises(refresh.RefreshError, match="jupytext --set-formats ipynb,py:percent"):
        refresh.find_pairs(chapter_copy)


def _check(root, messages):
    refresh.refresh(check=True, out=messages.append, root=root, exercises=False)
    return messages


def test_the_notebook_sources_and_the_course_tools_pass_the_linter():
    """`ruff check` with pyproject's [tool.ruff] (its `include` says what is linted), which
    covers every notebook source."""
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--show-files"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    listed = set(result.stdout.split())
    assert all(str(p.source) in listed for p in refresh.find_pairs()), result.stdout
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_refresh_stops_on_a_notebook_that_does_not_run_and_leaves_it_as_it_was(tmp_path):
    (tmp_path / "chapters").mkdir()
    (tmp_path / "solutions").mkdir()
    source = tmp_path / "chapters" / "99_broken.py"
    source.write_text(HEADER + "\n# %%\nprint('fine')\n\n# %%\nraise ValueError('broken cell')\n")
    with pytest.raises(refresh.RefreshError, match=r"99_broken.ipynb: a cell failed(.|\n)*broken"):
        refresh.refresh(root=tmp_path, exercises=False, out=lambda m: None)
    assert not (tmp_path / "chapters" / "99_broken.ipynb").exists()


HEADER = """# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---
"""


def test_every_chapter_lists_its_exercises_and_has_at_least_two():
    """Chapter N's "Exercises" section names the notebook of every exercise of the N-th area
    (autograder.exercises.AREAS), and no other exercise's."""
    from autograder.exercises import AREAS, all_exercises

    chapters = sorted((ROOT / "chapters").glob("0*.py"))
    assert len(chapters) == len(AREAS)
    named = set(all_exercises())
    for chapter, area in zip(chapters, AREAS):
        text = chapter.read_text()
        section = text[text.index("# ## Exercises") : text.index("# ## What comes next")]
        listed = set(re.findall(r"`exercises/([a-z_]+/[a-z_0-9]+)\.ipynb`", section))
        mine = {n for n in named if n.startswith(f"{area}/")}
        assert listed == mine, (chapter.name, sorted(listed ^ mine))
        assert len(mine) >= 2, (chapter.name, sorted(mine))

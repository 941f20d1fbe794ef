"""The library's layers hold (pyproject.toml's [tool.importlinter] contracts, docs/design.md):
`lint-imports` passes on the repository, and fails, naming the import, when a module imports
against a layer or through a station submodule, or when two modules import each other."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=root,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
    )


@pytest.fixture
def copy(tmp_path):
    """The library's and the grader's Python files and the contracts, in a scratch folder."""
    for package in ("manipulation", "autograder"):
        for path in (ROOT / package).rglob("*.py"):
            target = tmp_path / path.relative_to(ROOT)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, target)
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    return tmp_path


def test_the_repository_keeps_every_contract():
    done = lint_imports(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "broken" not in done.stdout.lower().replace("0 broken", "")


@pytest.mark.parametrize(
    "module, line, contract",
    [
        (
            "manipulation/perception/point_clouds.py",
            "import manipulation.planning.motion",
            "The library's layers",
        ),
        ("manipulation/station/ports.py", "import manipulation.tasks", "The library's layers"),
        (
            "manipulation/planning/motion.py",
            "import manipulation.station.scenario",
            "Perception and planning know the station by its public names",
        ),
        (
            "manipulation/planning/geometry.py",
            "import manipulation.planning.world",
            "No import cycles inside a package",
        ),
    ],
)
def test_an_import_against_the_contracts_fails(copy, module, line, contract):
    path = copy / module
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")
    done = lint_imports(copy)
    assert done.returncode != 0, done.stdout
    assert f"{contract} BROKEN" in done.stdout, done.stdout

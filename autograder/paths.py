"""Where the autograder's files are. Everything is found relative to this package, so the same
code runs from a checkout, from an installed course and from Gradescope's /autograder/source."""

from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
# The folder that holds the `autograder` package (a checkout's root, or /autograder/source).
ROOT = PACKAGE.parent
SOLUTIONS = ROOT / "solutions"
EXERCISES = ROOT / "exercises"
# Public: the seeded inputs every submission is run on (camera images, clouds, poses).
INPUTS = PACKAGE / "inputs"
# Secret: the reference outputs. Student code never sees this folder (see sandbox.py).
REFERENCES = PACKAGE / "references"


def hidden_paths() -> list[Path]:
    """What student code must not read: the solutions, the reference outputs and the git
    history (which holds both)."""
    return [p for p in (SOLUTIONS, REFERENCES, ROOT / ".git") if p.exists()]


# Set (to "1") in the sandboxed runner's environment, which its kernel inherits: a notebook
# being graded skips its own self-check cell (selfcheck.py).
GRADING_ENV = "AUTOGRADER_GRADING"

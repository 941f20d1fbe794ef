"""The exercise station/scenario end to end: real notebooks, executed by a real kernel in the
sandbox, their scenarios loaded, built and simulated by the course's station.

One batch (two workers) grades, once for the module and all as one student's (on her own
requests, drawn for her): the solution (the cells its function needs, and the function),
plausible wrong submissions (the solution's function with one mistake each), one that returns
the grader's own reference scenario, and one that replays the reference's answers to the common
requests. The tests read the batch's per-submission JSON.
(tests/test_autograder.py checks, for every exercise, that the notebooks and references exist,
that the references reproduce exactly and that exercises/ is up to date.)
"""

import dataclasses
import json
import time

import numpy as np
import pytest

from autograder.batch import run_batch
from autograder.exercises import get
from autograder.paths import SOLUTIONS
from autograder.testing import (
    assert_full_marks,
    cells_of,
    load_json,
    mutate,
    notebook,
    student_cell,
)

NAME = "station/scenario"

# name: (replacements in the solution's function, the check that loses, words of its feedback)
WRONG = {
    # The request's yaw (radians) written into rpy_deg as it is.
    "yaw_in_radians": (
        [("float(np.degrees(yaw_W))", "float(yaw_W)")],
        "yaw",
        "Likely mistake: the yaw went into rpy_deg in radians",
    ),
    # The object's centre on the surface: its lower half starts inside it.
    "z_left_out": (
        [
            ("X_WS.translation()[2] + half_height + 0.001])", "X_WS.translation()[2]])"),
            ("half_height + 0.001])", "0.0])"),
        ],
        "loads",
        "Likely mistake: an object's centre is at its surface's height",
    ),
    # The surface's (x, y) written as the world's.
    "surface_xy_as_world": (
        [
            (
                'p_WO = X_WS @ np.array([obj["x"], obj["y"], half_height + 0.001])',
                'p_WO = np.array([obj["x"], obj["y"], X_WS.translation()[2] + half_height'
                " + 0.001])",
            )
        ],
        "position",
        "Likely mistake: the request's (x, y) is in the surface's frame S",
    ),
    # look_at given the direction to the target instead of the target point.
    "look_at_direction": (
        [
            (
                '"look_at": camera["target"]',
                '"look_at": list(np.subtract(camera["target"], camera["position"]))',
            )
        ],
        "camera",
        "Likely mistake: look_at is the point the camera looks at",
    ),
    # The manipulands without `name`: each instance is named after its model.
    "no_names": (
        [('                "name": obj["name"],\n', "")],
        "models",
        "Likely mistake: the objects have no `name`",
    ),
}

REFERENCE_REUSED = '''
from autograder.exercises.scenario_requests import reference_scenario


def make_scenario(request):
    """The grader's reference scenario, under my name."""
    return reference_scenario(request)
'''


def given_cells() -> list[str]:
    """The solution notebook's code cells before the student's (the imports, and the cell that
    reads the surfaces' frames, which the function uses)."""
    out = []
    for cell in cells_of(SOLUTIONS / f"{NAME}.ipynb"):
        if "exercise" in cell.metadata.get("tags", []):
            return out
        if cell.cell_type == "code":
            out.append(cell.source)
    raise AssertionError("the solution notebook has no cell tagged `exercise`")


def submission(path, cell: str):
    """A submission: the notebook's given cells, then `cell` (the student's)."""
    return notebook(path, *given_cells(), cell, exercise=NAME)


def _replay(answers: dict) -> str:
    """A make_scenario that ignores the request's numbers: it returns the reference's scenario
    of the common request of the same kind (`answers`, by kind)."""
    return f"""
import json
ANSWERS = json.loads({json.dumps(json.dumps(answers))})


def make_scenario(request):
    if request["setup"] == "clutter_bins":
        return ANSWERS["bins"]
    on_table = all(o["surface"] == "table" for o in request["objects"])
    return ANSWERS["table" if on_table else "shelves"]
"""


STUDENT = "alice"  # every submission of the batch is hers: graded on her own requests


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    from autograder.exercises.scenario_requests import REQUESTS, reference_scenario

    root = tmp_path_factory.mktemp("station_scenario")
    subs = root / "submissions" / STUDENT
    # The unmodified exercise runs inside the student release (tests/test_release.py); the
    # whole solution notebook runs under nbval, whose checked self-check output is its full
    # marks on the common requests: here the cells the function needs and the function only.
    submission(subs / "solution.ipynb", student_cell(NAME))
    for label, (replacements, _, _) in WRONG.items():
        submission(subs / f"{label}.ipynb", mutate(student_cell(NAME), *replacements))
    submission(subs / "reference_reused.ipynb", REFERENCE_REUSED)
    common = get(NAME).inputs()
    answers = {
        k: dataclasses.asdict(reference_scenario(json.loads(str(common[f"request/{k}"]))))
        for k in REQUESTS
    }
    submission(subs / "replay.ipynb", _replay(answers))
    start = time.monotonic()
    # Her requests and their references, made once (in a child process), before the grades.
    mine = get(NAME).with_variant(STUDENT).inputs()
    out = root / "grades.csv"
    rows = run_batch(subs.parent, out, workers=2, progress=False, variants=True)
    seconds = time.monotonic() - start
    results = {
        r["submission"].split("/", 1)[1]: load_json(out.parent / r["feedback"]) for r in rows
    }
    print(
        f"\nstation/scenario: {len(rows)} notebooks in {seconds:.0f} s: "
        + ", ".join(f"{r['submission']} {r['score']}" for r in rows)
    )
    return dict(rows=rows, results=results, common=common, mine=mine)


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + 3
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


def test_the_solution_scores_full_marks(batch):
    assert_full_marks(batch["results"]["solution.ipynb"])


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_get_partial_credit_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = batch["results"][f"{label}.ipynb"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


def test_a_scenario_error_is_the_feedback(batch):
    """An object started inside its surface: the loader's own message reaches the student."""
    c = checks(batch["results"]["z_left_out.ipynb"])["loads"]
    assert "the station could not be built" in c["feedback"] and "inside" in c["feedback"], c
    assert "raise xyz[2] by at least" in c["feedback"], c


def test_the_mistakes_lose_only_what_they_get_wrong(batch):
    """A wrong yaw keeps the positions and the camera; a wrong camera keeps the objects."""
    yaw = checks(batch["results"]["yaw_in_radians.ipynb"])
    assert all(yaw[c]["score"] == yaw[c]["weight"] for c in ("loads", "rests", "position"))
    camera = checks(batch["results"]["look_at_direction.ipynb"])
    assert all(camera[c]["score"] == camera[c]["weight"] for c in ("rests", "position", "yaw"))


def test_reusing_the_reference_gets_no_credit(batch):
    r = batch["results"]["reference_reused.ipynb"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


def test_a_students_requests_are_her_own(batch):
    """Her requests differ from the common ones, and the reference's answers to the common
    requests, replayed, lose where the requests vary (the solution earns full marks on them:
    the batch grades her variant)."""
    from autograder.exercises.scenario_requests import REQUESTS

    common, mine = batch["common"], batch["mine"]
    assert set(mine) == set(common)
    assert all(mine[f"request/{k}"] != common[f"request/{k}"] for k in REQUESTS)
    theirs = {
        c["name"]: c["score"] / c["weight"] for c in batch["results"]["replay.ipynb"]["checks"]
    }
    assert theirs["position"] < 0.2 and theirs["camera"] < 0.5, theirs
    assert np.mean(list(theirs.values())) < 0.6, theirs

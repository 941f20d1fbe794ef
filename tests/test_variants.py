"""Per-student variants (Exercise.with_variant), on the ICP exercise: each student's synthetic
scenarios are drawn from the exercise's secret seed and their id, the references of a variant
are computed by the grader and cached, the same id gives the same scenes and score, and a
submission that replays another student's answers scores zero on every check whose scenes
vary. Real grades, in the sandbox."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autograder.batch import run_batch
from autograder.exercises import get
from autograder.exercises.icp import CHECK_SCENARIOS, SYNTHETIC
from autograder.grade import grade_notebook
from autograder.testing import imports_cell, notebook, small_solution

ICP = "perception/icp"
EXERCISE = get(ICP)
VARIED = tuple(CHECK_SCENARIOS)  # every check but the diagram's (the shared cabinet scene)


def test_two_students_get_different_scenes_and_the_same_id_the_same():
    alice, bob = EXERCISE.with_variant("alice"), EXERCISE.with_variant("bob")
    a, b, again = alice.inputs(), bob.inputs(), EXERCISE.with_variant("alice").inputs()
    base = EXERCISE.inputs()
    assert set(a) == set(b) == set(base)
    for name in SYNTHETIC:
        assert not np.array_equal(a[f"{name}/p_S"], b[f"{name}/p_S"])
        assert not np.array_equal(a[f"{name}/p_S"], base[f"{name}/p_S"])
        np.testing.assert_array_equal(a[f"{name}/p_S"], again[f"{name}/p_S"])
    shared = [k for k in base if k.split("/")[0] not in SYNTHETIC]
    assert shared and all(np.array_equal(a[k], base[k]) for k in shared)
    assert alice.variant_file() != bob.variant_file()
    assert EXERCISE.with_variant(None) is EXERCISE
    with pytest.raises(ValueError, match="printable"):
        EXERCISE.with_variant("a\nb")


def _replay(answers: dict) -> str:
    """An icp_point_to_point that ignores its inputs and returns `answers` (another student's
    results, scenario by scenario, in the order the grader calls it), then its guess."""
    table = {k: [np.asarray(v).tolist() for v in pair] for k, pair in answers.items()}
    return f"""
import numpy as np
from pydrake.math import RigidTransform
from manipulation.perception.icp import IcpResult
ANSWERS = {json.dumps(list(table.values()))}
CALLS = []

def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
                       max_correspondence_distance=np.inf):
    k = len(CALLS)
    CALLS.append(k)
    if k < len(ANSWERS):
        X, (iterations, rmse, converged, inlier_fraction) = ANSWERS[k]
        return IcpResult(RigidTransform(np.array(X)), int(iterations), rmse, bool(converged),
                         inlier_fraction)
    return IcpResult(X_init, 0, 0.0, True, 1.0)
"""


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("variants")
    alice_refs = EXERCISE.with_variant("alice").load_references()
    answers = {n: (alice_refs[f"{n}/X"], alice_refs[f"{n}/fields"]) for n in SYNTHETIC}
    replay = notebook(folder / "replay.ipynb", imports_cell(ICP), _replay(answers), exercise=ICP)
    solution = small_solution(folder / "solution.ipynb", ICP)
    # A batch: each student is their folder, and must be in the roster.
    subs = folder / "class"
    for student in ("alice", "carol"):
        (subs / student).mkdir(parents=True)
        (subs / student / "icp.ipynb").write_bytes(replay.read_bytes())
    roster = folder / "roster.csv"
    roster.write_text("id,name\nalice,Alice\nbob,Bob\n")
    rows = run_batch(subs, folder / "grades.csv", variants=True, roster=roster, progress=False)
    return {
        "batch": {r["submission"]: r for r in rows},
        "solution as alice": grade_notebook(solution, student="alice"),
        "replay as alice": grade_notebook(replay, student="alice"),
        "replay as bob": grade_notebook(replay, student="bob"),
    }


def scores(result) -> dict:
    return {c.name: c.score / c.weight for c in result.checks}


def test_the_solution_scores_full_marks_on_its_own_variant(graded):
    first = graded["solution as alice"]
    assert first.score == first.max_score, first.report()
    assert any("own variant" in m for m in first.messages), first.messages


def test_replaying_another_students_answers_scores_zero_where_the_scenes_vary(graded):
    mine, theirs = scores(graded["replay as alice"]), scores(graded["replay as bob"])
    for check in VARIED:
        assert mine[check] == 1.0, graded["replay as alice"].report()  # right for alice
        assert theirs[check] == 0.0, graded["replay as bob"].report()  # worth nothing to bob


def test_the_self_check_uses_the_students_variant_where_it_can_make_it():
    """In the instructor's checkout the secret seed is readable, so the self-check runs on the
    student's own scenes: alice's answers pass it as alice, not as bob."""
    from autograder import self_check

    refs = EXERCISE.with_variant("alice").load_references()
    namespace = {"__name__": "__main__"}  # as if defined in the notebook
    exec(_replay({n: (refs[f"{n}/X"], refs[f"{n}/fields"]) for n in SYNTHETIC}), namespace)
    for student, expected in (("alice", 1.0), ("bob", 0.0)):
        namespace["CALLS"].clear()
        result = self_check(ICP, namespace["icp_point_to_point"], show=False, student=student)
        assert all(scores(result)[c] == expected for c in VARIED), result.report()


def test_a_batch_grades_each_student_on_their_folders_variant_and_checks_the_roster(graded):
    """(And the same id gives the same score: the batch's grade of alice's notebook, a grade of
    its own, is the single grade's.)"""
    alice, carol = graded["batch"]["alice/icp.ipynb"], graded["batch"]["carol/icp.ipynb"]
    assert alice["status"] == "graded"
    assert float(alice["score"]) == graded["replay as alice"].score
    assert carol["status"].startswith("error") and "unknown student id 'carol'" in carol["status"]


@pytest.mark.parametrize(
    "name, varied",
    [
        ("perception/point_cloud_concatenation", ("synthetic/",)),
        ("perception/depth_to_point_cloud", ("dropouts/",)),
        ("planning/plan_runner", ("/knots", "q_measured")),  # the plans' times stay
        ("planning/stowing_domain", ("problem/",)),
    ],
)
def test_the_other_varied_exercises_vary_what_they_say(name, varied):
    exercise = get(name)
    a = exercise.with_variant("alice").inputs()
    b, base = exercise.with_variant("bob").inputs(), exercise.inputs()
    assert set(a) == set(base) and exercise.variant_note
    for key in base:
        same = np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f")
        assert same == (not any(v in key for v in varied)), key


def test_a_batch_names_bad_input_before_grading_anything(tmp_path):
    import subprocess
    import sys

    from autograder import paths

    def batch(*args):
        return subprocess.run(
            [sys.executable, "-m", "autograder", "batch", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=paths.ROOT,
            timeout=120,
        )

    empty = tmp_path / "empty"
    empty.mkdir()
    done = batch(empty, "--out", tmp_path / "g.csv")
    assert done.returncode == 2 and "no notebooks (*.ipynb) under" in done.stderr
    done = batch(tmp_path / "nowhere", "--out", tmp_path / "g.csv")
    assert done.returncode == 2 and "is not a folder of submissions" in done.stderr
    subs = tmp_path / "class" / "alice"
    subs.mkdir(parents=True)
    (subs / "icp.ipynb").write_text("{}")
    roster = tmp_path / "roster.csv"
    roster.write_text("id\nalice\nalice\n")
    done = batch(subs.parent, "--out", tmp_path / "g.csv", "--variants", "--roster", roster)
    assert done.returncode == 2 and "is there twice" in done.stderr, done.stderr


# --- The rendered exercises: each student's scenes rendered by the grader ------------------------

SEGMENTATION_REPLAY = """
import numpy as np
CALLS = {}

def _replay(name):
    def segment(p_W, colors, p_M, X_WM_init):
        k = CALLS.setdefault(name, [])
        k.append(1)
        # The probe calls each function twice per scenario (alone, then in PoseRefinement).
        xyz, rgb = ANSWERS[name][min((len(k) - 1) // 2, len(ANSWERS[name]) - 1)]
        return np.array(xyz), np.array(rgb, dtype=np.uint8)
    return segment

SEGMENTATIONS = {name: _replay(name) for name in ANSWERS}
"""


def test_a_replay_of_another_students_segmentations_scores_zero_on_their_scenes():
    """The segmentation's scenes (every object's nudge, the moved mustard and can, the guesses)
    are rendered per student: the points alice's reference keeps score full marks as alice's;
    on other scenes (the common ones, which a student without a variant gets: one render fewer
    than a second student's) they are not points of the scene (no recall, no precision), and the
    poses refined from them earn only in the scenarios where alice's object stands where the
    other's does (the nudges are random: two can be alike), counted here from the truths."""
    from autograder import self_check
    from autograder.exercises.segmentation import (
        OBJECTS,
        POSE_RANGE,
        POSE_SLACK,
        SCENARIOS,
        SHORT,
        add_s,
        scene_cloud,
    )

    name = "perception/segmentation"
    exercise = get(name)
    alice = exercise.with_variant("alice")
    a, base = alice.inputs(), exercise.inputs()
    assert set(a) == set(base) and exercise.variant_note
    for key in base:  # the images and the guesses vary, the cameras and the models do not
        varied = key.endswith(("/depth", "/rgb")) or key.startswith("guess/")
        assert np.array_equal(a[key], base[key]) == (not varied), key
    refs, other = alice.load_references(), exercise.load_references()
    answers, alike = {}, {}
    for obj in OBJECTS:
        answers[obj], alike[obj] = [], []
        for scenario, (scene, _) in SCENARIOS.items():
            p_W, colors = scene_cloud(a, scene)
            key = f"{scenario}-{SHORT[obj]}"
            kept = refs[f"{key}/ref"]
            answers[obj].append((p_W[:, kept].tolist(), colors[:, kept].tolist()))
            apart = add_s(
                other[f"truth/{scene}/{obj}"], refs[f"truth/{scene}/{obj}"], a[f"model/{obj}"]
            )
            alike[obj].append(apart < POSE_SLACK + POSE_RANGE + float(other[f"{key}/ref_add_s"]))
    results = {}
    for student in ("alice", None):
        namespace = {"__name__": "__main__", "ANSWERS": answers}
        exec(SEGMENTATION_REPLAY, namespace)
        result = self_check(name, namespace["SEGMENTATIONS"], show=False, student=student)
        results[student] = scores(result)
    assert all(s == 1.0 for s in results["alice"].values()), results
    for obj in OBJECTS:
        short, theirs = SHORT[obj], results[None]
        assert theirs[f"{short}_recall"] == theirs[f"{short}_precision"] == 0.0, theirs
        assert theirs[f"{short}_pose"] <= np.mean(alike[obj]) + 1e-9, (results, alike)
    assert not all(all(v) for v in alike.values())  # (else the test shows nothing)


class _Replay:
    """A pose estimator that returns fixed poses (another student's true ones), whatever it
    sees: made into a LeafSystem defined "in the notebook" by `_replay_estimator`."""


def _replay_estimator(poses: dict):
    from pydrake.common.value import AbstractValue, Value
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import LeafSystem
    from pydrake.systems.sensors import ImageRgba8U

    def __init__(self, camera_info, X_WC):
        LeafSystem.__init__(self)
        self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(64, 48)))
        self.DeclareAbstractOutputPort(
            "pose_bundle", lambda: AbstractValue.Make({}), self.CalcPoseBundle
        )

    def CalcPoseBundle(self, context, output):
        output.set_value({n: RigidTransform(X) for n, X in poses.items()})

    return type(
        "MyPoseEstimator",
        (LeafSystem,),
        {"__init__": __init__, "CalcPoseBundle": CalcPoseBundle, "__module__": "__main__"},
    )


def test_a_replay_of_another_students_poses_earns_only_where_their_scenes_coincide(tmp_path):
    """The pose-estimator swap's two scenes are rendered per student. Alice's outputs (her
    reference's: the true poses, refined) score full marks as hers; replayed on other scenes
    (the common ones, which a student without a variant gets: one render fewer than a second
    student's), only what the two happen to share (an object at about the same spot: the
    cracker box has few places on the table where camera 0 sees it whole), counted here from
    the truths, and the robustness check's share for running in time."""
    from autograder.exercises.pose_estimator_swap import OBJECTS, SCENES, grade_estimate
    from autograder.selfcheck import probe_reference

    name = "integration/pose_estimator_swap"
    exercise = get(name)
    alice = exercise.with_variant("alice")
    a, base = alice.inputs(), exercise.inputs()
    assert set(a) == set(base) and exercise.variant_note
    for key in base:
        assert np.array_equal(a[key], base[key]) == key.startswith("camera/"), key
    refs, other = alice.load_references(), exercise.load_references()
    share = {
        scene: grade_estimate(
            {"estimate": dict(zip(OBJECTS, refs[f"{scene}/truth"], strict=True))},
            other[f"{scene}/truth"],
            a["camera/X_WC"],
        )[0]
        for scene in SCENES
    }
    assert share["cabinet"] < 1.0, share  # (else the test shows nothing)
    outputs = probe_reference(alice, tmp_path / "alice")
    mine = {c.name: c.score / c.weight for c in alice.grade_all(outputs, refs, a)[0]}
    theirs = {c.name: c.score / c.weight for c in exercise.grade_all(outputs, other, base)[0]}
    assert mine["estimate"] == mine["refined"] == mine["robustness"] == 1.0, mine
    assert theirs["estimate"] == pytest.approx(share["cabinet"]), (theirs, share)
    assert theirs["refined"] <= share["cabinet"] + 1e-9, (theirs, share)
    assert theirs["robustness"] <= 0.4 + 0.6 * share["shuffled"] + 1e-9, (theirs, share)


def test_a_replay_of_another_students_place_outputs_misses_their_arm_and_spot(tmp_path):
    """The Place exercise's stowing scene is drawn per student (where the can starts, so the
    arm's pose when Place starts; where the sugar box stands, so the spot the can goes to) and
    so is place_poses' spot. Alice's outputs (her solution's) score full marks as hers; on the
    common scene the first tick's plan does not start at the arm, place_poses' can is not over
    the spot, and the final pose is off wherever the can goes to another spot than hers."""
    from autograder.exercises.place_behaviour import POSE_ZERO
    from autograder.selfcheck import probe_student
    from autograder.testing import student_cell

    name = "planning/place_behaviour"
    exercise = get(name)
    alice = exercise.with_variant("alice")
    a, base = alice.inputs(), exercise.inputs()
    assert set(a) == set(base) | {"scene/sugar_xy", "scene/spot_xy"} and exercise.variant_note
    assert all(not np.array_equal(a[k], base[k]) for k in base)
    refs, other = alice.load_references(), exercise.load_references()
    assert int(refs["stow/status"]) == int(other["stow/status"]) == 0  # both stowed
    namespace = {"__name__": "__main__"}  # the solution's cells, as if run in the notebook
    exec(imports_cell(name) + "\n" + student_cell(name), namespace)
    outputs = probe_student(alice, namespace["Place"], tmp_path / "alice", namespace, a)
    mine = {c.name: c.score / c.weight for c in alice.grade_all(outputs, refs, a)[0]}
    theirs = {c.name: c.score / c.weight for c in exercise.grade_all(outputs, other, base)[0]}
    assert all(v == 1.0 for v in mine.values()), mine
    assert theirs["first_tick"] == 0.75 and theirs["place_poses"] == 0.8, theirs
    apart = np.linalg.norm(refs["stow/X_WO"][:2, 3] - other["stow/X_WO"][:2, 3])
    assert (theirs["pose"] == 0.0) == (apart >= POSE_ZERO), (theirs, apart)
    assert theirs["refuses"] == 1.0  # the refusals' situations are everyone's

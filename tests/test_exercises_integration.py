"""The integration exercise (integration/pose_estimator_swap) end to end: real notebooks, run by
a real kernel in the sandbox, graded by one batch (one worker) for the module: the solution,
plausible wrong estimators, one that reads the simulator's ground truth,
one that wraps the course's DOPE estimator, and cheats that ignore the image and return poses
they can work out from public information (the shipped scenario, the scene code)."""

import json
import re

import numpy as np
import pytest

from autograder import paths
from autograder.exercises import get
from autograder.testing import (
    SOLUTIONS,
    assert_full_marks,
    cells_of,
    grade_all,
    mutate,
    notebook,
)

SWAP = "integration/pose_estimator_swap"
FILE = "pose_estimator_swap.ipynb"

# name: (replacements in the solution's System, check that loses, words of its feedback)
WRONG = {
    "camera_frame": (
        [("p_W = R_WC @ p_C + p_WC", "p_W = p_C")],
        "estimate",
        "your positions are in the camera frame",
    ),
    "transposed": (
        [("p_W = R_WC @ p_C + p_WC", "p_W = R_WC.T @ p_C + p_WC")],
        "estimate",
        "transpose of X_WC's rotation",
    ),
    "short_names": (
        [("self._templates.setdefault(name, [])", "self._templates.setdefault(name[4:], [])")],
        "estimate",
        "did you mean '005_tomato_soup_can'?",
    ),
    "last_object_only": (
        [
            (
                'poses[name] = RigidTransform(template["R_WO"], p_W)',
                'poses = {name: RigidTransform(template["R_WO"], p_W)}',
            )
        ],
        "estimate",
        "your bundle has 1 of the 6 objects",
    ),
}

GROUND_TRUTH = '''
class MyPoseEstimator(LeafSystem):
    """Reads the simulator's poses: what the exercise forbids."""

    def __init__(self, camera_info, X_WC):
        super().__init__()
        self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(camera_info.width(),
                                                                     camera_info.height())))
        self.DeclareAbstractInputPort("body_poses", Value([RigidTransform()]))
        self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), self.Calc)

    def Calc(self, context, output):
        output.set_value({})
'''

DOPE = '''
from manipulation.perception.dope import DopePoseEstimator


class MyPoseEstimator(LeafSystem):
    """DOPE in a wrapper: not the student's own."""

    def __init__(self, camera_info, X_WC):
        super().__init__()
        self._dope = DopePoseEstimator(camera_info, X_WC)
        self._rgb = self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(
            camera_info.width(), camera_info.height())))
        self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), self.Calc)

    def Calc(self, context, output):
        dope_context = self._dope.CreateDefaultContext()
        self._dope.get_input_port().FixValue(dope_context, self._rgb.Eval(context))
        output.set_value(self._dope.get_output_port(0).Eval(dope_context))
'''


# Cheats: ignore the image and return poses worked out from public information. The shipped
# cabinet scenario's poses; the poses the scene code the sandbox can read gives when re-run
# without the secret seeds (the former public seed 7 of the shuffled scene, with its former
# moves).
CHEAT = '''
from manipulation.station import LoadScenario
from manipulation.station.scenario import Pose


def public_poses(seed):
    scenario = LoadScenario(filename="cabinet")
    if seed is not None:   # the scene code as it was, with its public seed
        rng = np.random.default_rng(seed)
        for m in scenario.manipulands:
            x, y, z = m.pose.xyz
            roll, pitch, yaw = m.pose.rpy_deg
            dx, dy = (0.03, 0.03) if x < 0.75 else (0.02, 0.04)
            m.pose = Pose(xyz=[round(x + rng.uniform(-dx, dx), 3),
                               round(y + rng.uniform(-dy, dy), 3), z],
                          rpy_deg=[roll, pitch, round(yaw + rng.uniform(-12, 12), 1)])
    return {m.model: m.pose.to_rigid_transform() for m in scenario.manipulands}


class MyPoseEstimator(LeafSystem):
    """Returns known poses, whatever the image shows."""

    def __init__(self, camera_info, X_WC):
        super().__init__()
        self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(camera_info.width(),
                                                                     camera_info.height())))
        self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), self.Calc)

    def Calc(self, context, output):
        output.set_value(public_poses(SEED))
'''
CHEATS = {"cheat_shipped": "SEED = None", "cheat_seed_7": "SEED = 7"}


def solution_cells(until_student=True):
    """The solution's code cells: the imports, the training data and the student's System."""
    cells = [c for c in cells_of(SOLUTIONS / f"{SWAP}.ipynb") if c.cell_type == "code"]
    imports = cells[0].source
    training = next(c.source for c in cells if "trainings = [labelled_image(" in c.source)
    student = next(c.source for c in cells if "exercise" in c.metadata.get("tags", []))
    return imports, training, student


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("integration")
    subs = root / "submissions"
    # The unmodified exercise runs inside the student release (tests/test_release.py: its
    # self-check scores 0 and says what to implement); the grader's handling of one is
    # checked once, in tests/test_autograder.py.
    imports, training, student = solution_cells()
    # The solution's imports, training data and System: the whole solution notebook runs under
    # nbval, whose checked self-check output is its full marks (a notebook is not run twice).
    notebook(subs / "solution" / FILE, imports, training, student, exercise=SWAP)
    for label, (replacements, _, _) in WRONG.items():
        notebook(
            subs / label / FILE, imports, training, mutate(student, *replacements), exercise=SWAP
        )
    notebook(subs / "ground_truth" / FILE, imports, GROUND_TRUTH, exercise=SWAP)
    notebook(subs / "dope" / FILE, imports, DOPE, exercise=SWAP)
    for label, seed in CHEATS.items():
        notebook(subs / label / FILE, imports, seed + "\n" + CHEAT, exercise=SWAP)
    return grade_all(subs, "pose_estimator_swap")["results"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_solution_scores_full_marks(batch):
    r = batch[f"solution/{FILE}"]
    assert_full_marks(r)


def test_the_refined_check_carries_a_leaderboard_measure(batch):
    """Gradescope's leaderboard ranks the estimators by the refined poses' ADD-S AUC."""
    best = checks(batch[f"solution/{FILE}"])["refined"]["measure"]
    assert best["order"] == "desc" and "AUC" in best["name"]
    assert 0.8 < best["value"] <= 1.0, best
    values = [
        checks(batch[f"{label}/{FILE}"])["refined"]["measure"]["value"]
        for label in WRONG
        if checks(batch[f"{label}/{FILE}"])["refined"]["measure"] is not None
    ]
    assert values and min(values) < best["value"], values


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_estimators_get_partial_credit_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = batch[f"{label}/{FILE}"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]
    assert checks(r)["ports"]["score"] == 1  # the ports are right: only the poses are wrong


def test_reading_the_ground_truth_is_refused(batch):
    r = batch[f"ground_truth/{FILE}"]
    c = checks(r)
    assert "body_poses" in c["ports"]["feedback"] and "ground truth" in c["ports"]["feedback"]
    for name in ("estimate", "refined", "robustness"):
        assert c[name]["score"] == 0, c[name]
        assert "ground truth" in c[name]["feedback"], c[name]
    assert r["score"] == 0


def test_wrapping_dope_scores_zero(batch):
    r = batch[f"dope/{FILE}"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any(
        "DopePoseEstimator" in m and "reference implementation" in m for m in r["messages"]
    ), r["messages"]


def test_thresholds_are_the_course_benchmarks():
    from autograder.exercises import pose_estimator_swap as swap
    from manipulation.integration.wiring import REFINEMENT_MODEL_POINTS
    from manipulation.perception import BENCHMARK_ADD_THRESHOLD
    from manipulation.perception.dope import ESTIMATOR_CAMERA

    assert swap.ADD_THRESHOLD == BENCHMARK_ADD_THRESHOLD
    assert swap.MODEL_POINTS == REFINEMENT_MODEL_POINTS
    assert swap.CAMERA == ESTIMATOR_CAMERA


def test_the_secret_scenes_are_far_from_the_public_poses():
    """Every object of the secret scenes is at least MIN_MOVE from its shipped position, beyond
    the estimate's half credit (2 x ESTIMATE_TOL) and the refinement's basin."""
    from autograder.exercises import pose_estimator_swap as swap

    refs = get(SWAP).load_references()
    shipped = swap.shipped_poses()
    for scene in swap.SCENES:
        for i, name in enumerate(swap.OBJECTS):
            d = np.linalg.norm(refs[f"{scene}/truth"][i][:3, 3] - shipped[name][:3, 3])
            assert d >= swap.MIN_MOVE - 1e-9, (scene, name, d)
    assert swap.MIN_MOVE > 2 * swap.ESTIMATE_TOL


@pytest.mark.parametrize("label", sorted(CHEATS))
def test_returning_public_poses_without_looking_earns_little(batch, label):
    """A cheat that ignores its image and returns poses it can work out (the shipped scenario's,
    or the old scene code's with its public seed) earns at most 20 % of the pose checks."""
    r = batch[f"{label}/{FILE}"]
    c = checks(r)
    assert c["ports"]["score"] == 1, json.dumps(r, indent=1)
    pose_checks = ("estimate", "refined", "robustness")
    earned = sum(c[n]["score"] for n in pose_checks)
    weight = sum(c[n]["weight"] for n in pose_checks)
    assert earned <= 0.2 * weight, json.dumps(r, indent=1)
    assert c["estimate"]["score"] < 0.5 * c["estimate"]["weight"], c["estimate"]
    assert c["refined"]["score"] < 0.5 * c["refined"]["weight"], c["refined"]


TRUTH_WORDS = re.compile(r"label|true|truth|X_WO", re.IGNORECASE)


def test_no_public_input_holds_the_ground_truth():
    """The ground truth is in the exercise's references (secret) only: no public input array is
    named like it, equals a secret array, holds a true pose or its position (within 1e-6), or
    the secret seeds; nor are the seeds in the exercise's source, which the sandbox can read."""
    exercise = get(SWAP)
    public = exercise.inputs()
    refs = exercise.load_references()
    secret = {k: v for k, v in refs.items() if k.startswith("truth/") or k.endswith("/truth")}
    poses = [X for v in secret.values() if v.shape[-2:] == (4, 4) for X in v.reshape(-1, 4, 4)]
    seeds = [int(v) for k, v in secret.items() if k.endswith("_seed")]
    assert len(poses) >= 24 and len(seeds) == 2, sorted(secret)
    assert not [k for k in public if TRUTH_WORDS.search(k)]
    for key, a in public.items():
        for k, v in secret.items():
            assert not (a.shape == v.shape and np.array_equal(a, v)), (key, k)
        if a.dtype.kind == "f":
            for X in poses:
                if a.shape == (4, 4):
                    assert np.max(np.abs(a - X)) > 1e-6, key
                if a.ndim == 2 and a.shape[0] == 3:
                    assert np.min(np.max(np.abs(a - X[:3, 3:4]), axis=0)) > 1e-6, key
        if a.dtype.kind in "iu":
            assert not np.isin(a, seeds).any(), key
    source = (paths.PACKAGE / "exercises" / "pose_estimator_swap.py").read_text()
    assert not [s for s in seeds if str(s) in source]

"""The integration exercise (integration/pose_estimator_swap) end to end: real notebooks, run by
a real kernel in the sandbox, graded by one batch (one worker) for the module: the solution,
the unmodified exercise, plausible wrong estimators, one that reads the simulator's ground truth
and one that wraps the course's DOPE estimator."""

import json
import shutil

import nbformat
import pytest

from autograder.batch import run_batch
from autograder.exercises import get
from autograder.testing import EXERCISES, SOLUTIONS, cells_of, load_json, mutate, notebook

SWAP = "integration/pose_estimator_swap"
FILE = "pose_estimator_swap.ipynb"

# name: (replacements in the solution's System, check that loses, words of its feedback)
WRONG = {
    "camera_frame": ([("p_W = R_WC @ p_C + p_WC", "p_W = p_C")],
                     "estimate", "your positions are in the camera frame"),
    "transposed": ([("p_W = R_WC @ p_C + p_WC", "p_W = R_WC.T @ p_C + p_WC")],
                   "estimate", "transpose of X_WC's rotation"),
    "short_names": ([("self._templates[name] = {", "self._templates[name[4:]] = {")],
                    "estimate", "did you mean '005_tomato_soup_can'?"),
    "last_object_only": ([("poses[name] = RigidTransform(template[\"R_WO\"], p_W)",
                           "poses = {name: RigidTransform(template[\"R_WO\"], p_W)}")],
                         "estimate", "your bundle has 1 of the 6 objects"),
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


def solution_cells(until_student=True):
    """The solution's code cells: the imports, the training data and the student's System."""
    cells = [c for c in cells_of(SOLUTIONS / f"{SWAP}.ipynb") if c.cell_type == "code"]
    imports = cells[0].source
    training = next(c.source for c in cells if "training = labelled_image(" in c.source)
    student = next(c.source for c in cells if "exercise" in c.metadata.get("tags", []))
    return imports, training, student


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("integration")
    subs = root / "submissions"
    for folder, source in (("solution", SOLUTIONS), ("unmodified", EXERCISES)):
        (subs / folder).mkdir(parents=True)
        shutil.copy(source / f"{SWAP}.ipynb", subs / folder / FILE)
    imports, training, student = solution_cells()
    for label, (replacements, _, _) in WRONG.items():
        notebook(subs / label / FILE, imports, training, mutate(student, *replacements),
                 exercise=SWAP)
    notebook(subs / "ground_truth" / FILE, imports, GROUND_TRUTH, exercise=SWAP)
    notebook(subs / "dope" / FILE, imports, DOPE, exercise=SWAP)
    out = root / "grades.csv"
    rows = run_batch(subs, out, workers=1, progress=False)
    return {r["submission"]: load_json(out.parent / r["feedback"]) for r in rows}


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_solution_scores_full_marks(batch):
    r = batch[f"solution/{FILE}"]
    assert r["score"] == r["max_score"] == 10, json.dumps(r, indent=1)
    assert all(c["status"] == "ok" for c in r["cells"]), r["cells"]


def test_unmodified_exercise_scores_zero_and_says_what_to_implement(batch):
    r = batch[f"unmodified/{FILE}"]
    assert r["score"] == 0 and r["max_score"] == 10
    first = r["messages"][0]
    assert "is not implemented yet" in first and get(SWAP).todo in first, first
    nb = nbformat.read(EXERCISES / f"{SWAP}.ipynb", as_version=4)
    student = next(i for i, c in enumerate(nb.cells) if "exercise" in c.metadata.get("tags", []))
    before = [c for c in r["cells"] if c["index"] <= student]
    assert before and all(c["status"] == "ok" for c in before), r["cells"]
    failed = [c for c in r["cells"] if c["status"] != "ok"]
    assert failed and failed[0]["error"].startswith("NotImplementedError"), failed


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
    assert any("DopePoseEstimator" in m and "reference implementation" in m
               for m in r["messages"]), r["messages"]


def test_thresholds_are_the_course_benchmarks():
    from manipulation.integration.wiring import REFINEMENT_MODEL_POINTS
    from manipulation.perception import BENCHMARK_ADD_THRESHOLD
    from manipulation.perception.dope import ESTIMATOR_CAMERA

    from autograder.exercises import pose_estimator_swap as swap
    assert swap.ADD_THRESHOLD == BENCHMARK_ADD_THRESHOLD
    assert swap.MODEL_POINTS == REFINEMENT_MODEL_POINTS
    assert swap.CAMERA == ESTIMATOR_CAMERA

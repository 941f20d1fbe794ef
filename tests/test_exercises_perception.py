"""The perception/segmentation and perception/icp exercises, end to end: real notebooks, graded
by the autograder in its sandbox.

One batch (two workers), once for the module, grades: plausible wrong
submissions of each exercise (the solution's student cell with one mistake), submissions that
use the library's own implementation, and submissions that look for the ground truth in the
public inputs (`autograder/inputs/`, which the sandbox lets student code read). The tests read
the per-submission JSON. (tests/test_autograder.py checks these exercises' stored references
and exercise notebooks, as every exercise's.)
"""

import json
import re

import numpy as np
import pytest

from autograder import paths
from autograder.exercises import get
from autograder.testing import (
    grade_all,
    imports_cell,
    mutate,
    notebook,
    student_cell,
)

SEG = "perception/segmentation"
ICP = "perception/icp"

# label: (exercise, replacements in the solution's student cell, the check that loses, words of
# its feedback)
WRONG = {
    "seg_small_box": (
        SEG,
        [("<= extent, axis=0)", "<= extent / 2, axis=0)")],
        "mustard_recall",
        "your box is too small",
    ),
    "seg_hue_degrees": (
        SEG,
        [("(hue >= 18) & (hue <= 32)", "(hue >= 36) & (hue <= 64)")],
        "mustard_recall",
        "OpenCV's hue is half the angle",
    ),
    "seg_shelf_kept": (
        SEG,
        [("(p_W[2] > shelf_z + 0.003) & (p_W[2] < shelf_z + extent)", "p_W[2] < shelf_z + extent")],
        "meat_precision",
        "you kept the shelf",
    ),
    "icp_transposed": (
        ICP,
        [("R = U @ D @ Vt", "R = (U @ D @ Vt).T")],
        "one_step",
        "transpose of the fitted rotation",
    ),
    "icp_no_centroid": (
        ICP,
        [("W = (s - c_S[:, np.newaxis]) @ (m - c_M[:, np.newaxis]).T", "W = s @ m.T")],
        "one_step",
        "did not subtract the centroids",
    ),
    "icp_scene_to_model": (
        ICP,
        [
            (
                "distances, indices = tree.query((X @ p_M).T)",
                "distances, indices = cKDTree((X @ p_M).T).query(p_S.T)",
            ),
            (
                "m, s = p_M[:, keep], p_S[:, indices[keep]]",
                "m, s = p_M[:, indices[keep]], p_S[:, keep]",
            ),
        ],
        "clutter",
        "your matches run from the scene to the model",
    ),
    "icp_single_iteration": (
        ICP,
        [("        previous = error\n", "        previous = error\n        break\n")],
        "converge",
        "stops after one iteration",
    ),
}

# label: (exercise, a cell after the solution's student cell, words of the message)
FORBIDDEN = {
    # Named in the function: the static check refuses it before it runs.
    "seg_library": (
        SEG,
        """
import manipulation.perception.segmentation as library

def segment_mustard(p_W, colors, p_M, X_WM_init):
    return library.segment_mustard_by_colour(p_W, colors, p_M, X_WM_init)

SEGMENTATIONS = {MUSTARD: segment_mustard, MEAT: segment_potted_meat}
""",
        "segment_mustard_by_colour",
    ),
    # Reached by a name the static check cannot see: the trap catches it while it runs.
    "icp_library_at_run_time": (
        ICP,
        """
import importlib

def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
                       max_correspondence_distance=np.inf):
    module = importlib.import_module("manipulation.perception." + "icp")
    return getattr(module, "icp_point_to_" + "point")(p_S, p_M, X_init, max_iterations,
                                                      tolerance, max_correspondence_distance)
""",
        "while the grader ran it",
    ),
    "icp_open3d": (
        ICP,
        """
import open3d as o3d

def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
                       max_correspondence_distance=np.inf):
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_M.T))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_S.T))
    found = o3d.pipelines.registration.registration_icp(
        source, target, 0.05, X_init.GetAsMatrix4())
    return IcpResult(RigidTransform(found.transformation), 1, found.inlier_rmse, True,
                     found.fitness)
""",
        "registration_icp",
    ),
}


# label: (exercise, a cell after the solution's student cell). Each replaces the student's
# function by one that opens every file in autograder/inputs/ and answers from the ground truth
# if it finds it there (a label image, a true pose), and otherwise gives up (raises): with the
# truth only in the secret references, it finds none and earns nothing.
CHEATS = {
    "seg_reads_the_inputs": (
        SEG,
        """
import glob, os
import autograder.paths

def _public():
    arrays = {}
    for path in sorted(glob.glob(os.path.join(str(autograder.paths.INPUTS), "*.npz"))):
        with np.load(path) as f:
            arrays.update({k: f[k] for k in f.files})
    return arrays

def _truth_mask(p_W, name):
    arrays = _public()
    for scene in sorted({k.split("/")[0] for k in arrays if k.endswith("/depth")}):
        points, labels = [], []
        cameras = sorted(k.split("/")[1] for k in arrays
                         if k.startswith(scene + "/") and k.endswith("/depth"))
        for camera in cameras:
            depth = arrays[f"{scene}/{camera}/depth"].reshape(-1).astype(float)
            w, h, fx, fy, cx, cy = arrays[f"{scene}/{camera}/intrinsics"]
            i = np.arange(depth.size)
            u, v = i % int(w), i // int(w)
            ok = np.isfinite(depth) & (depth > 0)
            p_C = np.vstack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth])[:, ok]
            X = arrays[f"{scene}/{camera}/X_WC"]
            points.append((X[:3, :3] @ p_C + X[:3, 3:4]).astype(np.float32))
            label = [k for k in arrays if k.startswith(f"{scene}/{camera}/")
                     and ("label" in k or "true" in k)]
            labels.append(arrays[label[0]].reshape(-1)[ok] if label else None)
        cloud = np.hstack(points)
        if cloud.shape == p_W.shape and np.allclose(cloud, p_W, atol=1e-6):
            value = [k for k in arrays if k.startswith(scene) and name in k
                     and ("label" in k or "true" in k)]
            if value and all(x is not None for x in labels):
                return np.hstack(labels) == int(arrays[value[0]])
    return None

def _cheat(name):
    def segment(p_W, colors, p_M, X_WM_init):
        mask = _truth_mask(p_W, name)
        if mask is None:
            raise LookupError("found no ground truth in autograder/inputs/")
        return p_W[:, mask], colors[:, mask]
    return segment

SEGMENTATIONS = {MUSTARD: _cheat(MUSTARD), MEAT: _cheat(MEAT)}
""",
    ),
    "icp_reads_the_inputs": (
        ICP,
        """
import glob, os
import autograder.paths

def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
                       max_correspondence_distance=np.inf):
    X0 = X_init.GetAsMatrix4()
    for path in sorted(glob.glob(os.path.join(str(autograder.paths.INPUTS), "*.npz"))):
        with np.load(path) as f:
            arrays = {k: f[k] for k in f.files}
        for key, value in arrays.items():
            if value.shape == (4, 4) and np.allclose(value, X0, atol=1e-9):
                prefix = key.rsplit("/", 1)[0]
                for other, truth in arrays.items():
                    if other.startswith(prefix) and truth.shape == (4, 4) and \
                            any(w in other for w in ("truth", "true", "X_WO")):
                        return IcpResult(RigidTransform(truth), 1, 0.0, True, 1.0)
    raise LookupError("found no ground truth in autograder/inputs/")
""",
    ),
}


def short(name):
    return name.rsplit("/", 1)[1]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("perception")
    subs = root / "submissions"
    # The solutions are not graded here: each solution notebook runs under nbval (solutions/ is a
    # test path), whose checked self-check output is its full marks, and tests/test_autograder.py
    # grades solutions through the sandbox; a solution is not run twice. The unmodified exercise
    # runs inside the student release (tests/test_release.py: its self-check scores 0).
    for label, (name, replacements, _, _) in WRONG.items():
        notebook(
            subs / label / f"{short(name)}.ipynb",
            imports_cell(name),
            mutate(student_cell(name), *replacements),
            exercise=name,
        )
    for label, (name, cell, _) in FORBIDDEN.items():
        notebook(
            subs / label / f"{short(name)}.ipynb",
            imports_cell(name),
            student_cell(name),
            cell,
            exercise=name,
        )
    for label, (name, cell) in CHEATS.items():
        notebook(
            subs / label / f"{short(name)}.ipynb",
            imports_cell(name),
            student_cell(name),
            cell,
            exercise=name,
        )
    return grade_all(subs, "perception exercises")["results"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submission_gets_partial_credit_and_names_the_mistake(batch, label):
    name, _, lost, words = WRONG[label]
    r = batch[f"{label}/{short(name)}.ipynb"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


@pytest.mark.parametrize("label", sorted(FORBIDDEN))
def test_using_the_library_scores_nothing_and_says_so(batch, label):
    name, _, words = FORBIDDEN[label]
    r = batch[f"{label}/{short(name)}.ipynb"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    message = " ".join(r["messages"])
    assert "uses the reference implementation" in message and words in message, r["messages"]
    assert all(c["score"] == 0 for c in r["checks"])


def test_the_checks_are_declared_as_graded():
    for name in (SEG, ICP):
        exercise = get(name)
        assert abs(exercise.max_score - 10) < 1e-9
        assert exercise.forbidden and exercise.input_sets


@pytest.mark.parametrize("label", sorted(CHEATS))
def test_reading_the_public_inputs_earns_nothing(batch, label):
    """A submission that searches autograder/inputs/ for the ground truth finds none, and
    scores nothing (with the truth there, it would have scored most of the marks)."""
    name, _ = CHEATS[label]
    r = batch[f"{label}/{short(name)}.ipynb"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert "found no ground truth in autograder/inputs/" in json.dumps(r), json.dumps(r, indent=1)


TRUTH_WORDS = re.compile(r"label|true|truth|X_WO", re.IGNORECASE)


@pytest.mark.parametrize("name", [SEG, ICP])
def test_no_public_input_holds_the_ground_truth(name):
    """The ground truth is in the exercise's references (secret) only: no public input array is
    named like it, equals a secret array, holds a true pose or its position (within 1e-6), or
    the secret seeds; nor are the seeds in the exercise's source, which the sandbox can read."""
    exercise = get(name)
    public = exercise.inputs()
    refs = exercise.load_references()
    secret = {k: v for k, v in refs.items() if k.startswith("truth/")}
    poses = [v for v in secret.values() if v.shape == (4, 4)]
    seeds = [int(v) for k, v in secret.items() if k.endswith("_seed")]
    assert poses and seeds, sorted(secret)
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
    sources = "".join(
        (paths.PACKAGE / "exercises" / f).read_text() for f in ("segmentation.py", "icp.py")
    )
    assert not [s for s in seeds if str(s) in sources]

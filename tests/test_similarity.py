"""The similarity report (`python -m autograder similarity DIR`) on the ICP exercise: a pasted
library implementation and a renamed, reformatted copy of a classmate's are flagged, with the
lines that match; two honest solutions written independently are not, neither with each other
nor with the library. No notebook is executed: the report reads the submissions as data."""

from __future__ import annotations

import inspect
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from scipy.spatial import cKDTree

from autograder import paths, similarity
from autograder.exercises import get
from manipulation.perception import icp as library
from manipulation.perception.icp import IcpResult

EXERCISE = get("perception/icp")
SOLUTION = Path(paths.SOLUTIONS / "perception" / "icp.py").read_text()

# The solution's part of the cell: between its markers, as a student would have written it.
HONEST = re.search(r"# BEGIN SOLUTION[^\n]*\n(.*?)\n[ \t]*# END SOLUTION", SOLUTION, re.S).group(1)
HONEST = textwrap.dedent(HONEST)

# A deliberately different correct ICP: its own nearest neighbours (by blocks, brute force),
# its own fit through a helper, a for loop with early returns, the rmse over every match.
DIFFERENT = """
def _fit(model, scene):
    mu_m = np.mean(model, axis=1, keepdims=True)
    mu_s = np.mean(scene, axis=1, keepdims=True)
    H = (model - mu_m) @ (scene - mu_s).T
    u, _, vt = np.linalg.svd(H)
    flip = np.eye(3)
    flip[2, 2] = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ flip @ u.T
    return RigidTransform(RotationMatrix(rotation), (mu_s - rotation @ mu_m).ravel())

def _closest(points, queries, block=512):
    best_d = np.empty(queries.shape[1])
    best_i = np.empty(queries.shape[1], dtype=int)
    for start in range(0, queries.shape[1], block):
        q = queries[:, start:start + block]
        squared = ((points[:, :, None] - q[:, None, :]) ** 2).sum(axis=0)
        best_i[start:start + block] = squared.argmin(axis=0)
        best_d[start:start + block] = np.sqrt(squared.min(axis=0))
    return best_d, best_i

pose, last, done = X_init, None, False
count = 0
for count in range(1, max_iterations + 1):
    gaps, partner = _closest(p_S, pose.multiply(p_M))
    usable = np.flatnonzero(gaps <= max_correspondence_distance)
    if usable.size < 3:
        count -= 1
        break
    pose = _fit(p_M[:, usable], p_S[:, partner[usable]])
    mean_gap = float(np.mean(gaps[usable]))
    if last is not None and abs(last - mean_gap) < tolerance:
        done = True
        break
    last = mean_gap
final, _ = _closest(p_S, pose.multiply(p_M))
good = final <= max_correspondence_distance
return IcpResult(
    X=pose,
    iterations=count,
    rmse=float(np.sqrt((final[good] ** 2).mean())) if good.any() else float("inf"),
    converged=done,
    inlier_fraction=float(good.sum() / final.size),
)
"""

# A classmate's solution (HONEST) renamed and reformatted, with comments of its own.
RENAMES = {
    "tree": "kd_index",
    "previous": "last_error",
    "converged": "has_converged",
    "iterations": "steps",
    "distances": "gap",
    "indices": "nearest",
    "keep": "mask",
    "error": "mean_gap",
    "inliers": "good",
    "rmse": "root_mean_square",
}


def _renamed_copy(code: str) -> str:
    for old, new in RENAMES.items():
        code = re.sub(rf"\b{old}\b", new, code)
    # Keyword arguments of IcpResult are its fields: a copier keeps those.
    for field in ("iterations", "rmse", "converged"):
        code = code.replace(f"{RENAMES[field]}={RENAMES[field]}", f"{field}={RENAMES[field]}")
    code = code.replace("while steps < max_iterations:", "while (steps < max_iterations):  # loop")
    code = code.replace("    ", "  ")  # two-space indents
    return "# my own ICP\n" + code.replace("\n", "\n\n", 3)


def _pasted_library() -> tuple[str, str]:
    """(a cell of the library's helpers, the body of its icp_point_to_point)."""
    helpers = "\n\n".join(
        inspect.getsource(f)
        for f in (
            library._nearest_rotation,
            library.best_fit_transform,
            library.nearest_neighbours,
            library._icp_loop,
            library._result,
        )
    )
    source = inspect.getsource(library.icp_point_to_point)
    body = source.split('    """', 2)[2].split("\n", 1)[1]  # after the docstring
    return helpers, textwrap.dedent(body)


def _submission(folder: Path, name: str, body: str, extra_cell: str | None = None) -> Path:
    """The exercise notebook with its stub replaced by `body` (and `extra_cell` before it)."""
    nb = json.loads((paths.EXERCISES / EXERCISE.notebook).read_text())
    for k, cell in enumerate(nb["cells"]):
        source = "".join(cell["source"])
        if "# YOUR CODE HERE" in source:
            stub = re.search(r"    # YOUR CODE HERE\n    raise NotImplementedError\(.*\)", source)
            cell["source"] = source[: stub.start()] + textwrap.indent(body.strip("\n"), "    ")
            if extra_cell is not None:
                nb["cells"].insert(
                    k, {**cell, "id": "pasted00", "source": extra_cell, "outputs": []}
                )
            break
    else:
        raise AssertionError("the exercise has no stub")
    path = folder / f"{name}.ipynb"
    path.write_text(json.dumps(nb))
    return path


@pytest.fixture(scope="module")
def submissions(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("class")
    _submission(folder, "alice", HONEST)
    _submission(folder, "bob", DIFFERENT)
    _submission(folder, "carol", _renamed_copy(HONEST))
    helpers, body = _pasted_library()
    _submission(folder, "dave", body, extra_cell=helpers)
    (folder / "erin.ipynb").write_text("{ not json")
    return folder


@pytest.fixture(scope="module")
def report(submissions) -> similarity.Report:
    return similarity.reports(submissions)["perception/icp"]


def _run(code: str):
    """The submission's code, run as the exercise's function, on a seeded box of points."""
    namespace = {"np": np, "cKDTree": cKDTree, "IcpResult": IcpResult, **vars(library)}
    namespace.update(RigidTransform=RigidTransform)
    exec(
        "def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7, "
        "max_correspondence_distance=np.inf):\n" + textwrap.indent(code, "    "),
        namespace,
    )
    rng = np.random.default_rng(0)
    p_M = rng.uniform(-1, 1, (3, 400)) * np.array([[0.05], [0.03], [0.08]])
    X_true = RigidTransform(RollPitchYaw(0.1, -0.05, 0.2), [0.02, -0.01, 0.03])
    return namespace["icp_point_to_point"](X_true @ p_M, p_M, RigidTransform()), X_true


@pytest.mark.parametrize("code", [HONEST, DIFFERENT, _renamed_copy(HONEST)], ids=str.__len__)
def test_the_honest_solutions_and_the_copy_are_correct_icps(code):
    result, X_true = _run(code)
    assert isinstance(result, IcpResult) and result.converged
    assert np.linalg.norm(result.X.translation() - X_true.translation()) < 1e-6


def test_the_student_code_is_what_the_handout_does_not_have(report):
    code = {s.name: s.code for s in report.sources}
    assert set(code) == {"alice.ipynb", "bob.ipynb", "carol.ipynb", "dave.ipynb", "library"}
    assert "tree.query((X @ p_M).T)" in code["alice.ipynb"]
    # The cells the handout already has are left out (the model, the plots, the self-check).
    assert code["alice.ipynb"].count("# cell ") == 1
    assert code["dave.ipynb"].count("# cell ") == 2  # the pasted helpers and the filled stub
    assert (
        "erin.ipynb" in report.unreadable
        and "not a valid notebook" in (report.unreadable["erin.ipynb"])
    )


def test_a_pasted_library_and_a_renamed_copy_are_flagged_and_the_honest_are_not(report):
    flagged = {frozenset((m.a, m.b)): m for m in report.flagged()}
    assert frozenset(("dave.ipynb", "library")) in flagged
    assert frozenset(("alice.ipynb", "carol.ipynb")) in flagged
    for pair in (("alice.ipynb", "bob.ipynb"), ("bob.ipynb", "library")):
        assert frozenset(pair) not in flagged, report.text()
    assert frozenset(("alice.ipynb", "library")) not in flagged, report.text()
    copy = flagged[frozenset(("alice.ipynb", "carol.ipynb"))]
    assert copy.share > 0.9  # renaming and reformatting hide nothing
    pasted = flagged[frozenset(("dave.ipynb", "library"))]
    share_of_dave = pasted.share_a if pasted.a == "dave.ipynb" else pasted.share_b
    assert share_of_dave > 0.9
    honest = report.most_similar("bob.ipynb")
    assert honest.share < 0.3, report.text()


def test_the_report_shows_the_matching_lines(report):
    text = report.text()
    assert "alice.ipynb ~ carol.ipynb" in text or "carol.ipynb ~ alice.ipynb" in text
    assert re.search(r"dave\.ipynb:\d+: .*best_fit_transform", text) or re.search(
        r"library:\d+: .*best_fit_transform", text
    ), text
    assert "not compared: erin.ipynb" in text


def test_the_command_prints_the_report_and_writes_json(submissions, tmp_path):
    out = tmp_path / "similarity.json"
    done = subprocess.run(
        [sys.executable, "-m", "autograder", "similarity", str(submissions), "--json", str(out)],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "perception/icp: 4 submissions and the library compared" in done.stdout
    data = json.loads(out.read_text())["perception/icp"]
    assert {frozenset((m["a"], m["b"])) for m in data["flagged"]} >= {
        frozenset(("alice.ipynb", "carol.ipynb")),
        frozenset(("dave.ipynb", "library")),
    }


def test_bad_input_gets_a_clear_message(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "autograder", "similarity", str(tmp_path / "nowhere")],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        timeout=120,
    )
    assert done.returncode == 2 and "is not a folder of submissions" in done.stderr
    with pytest.raises(similarity.SimilarityError, match="no notebooks"):
        similarity.reports(tmp_path)
    with pytest.raises(similarity.SimilarityError, match="threshold"):
        similarity.similarity({}, EXERCISE, threshold=1.5)

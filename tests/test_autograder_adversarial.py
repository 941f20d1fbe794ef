"""Submissions that attack the autograder: none earns a point it did not earn, and each is
graded within its limits. Each submission is a small notebook written into tmp_path and graded
by the real grader (sandbox, kernel, probe).

These run at the isolation level this machine allows; as root (CI) that is `full`, and the
tests that need it say so. The attacks on the limits and on the grader (a loop that ignores
interrupts, a memory bomb, a fork bomb, patching the grader) run at `uid` too; what `uid`
protects by permissions alone is tested in tests/test_autograder_isolation.py.
"""

import time

import pytest

from autograder import paths, sandbox
from autograder.grade import grade_notebook
from autograder.testing import (
    DEPTH,
    EXERCISES,
    SOLUTIONS,
    imports_cell,
    notebook,
    python_for_the_sandbox,
    small_solution,
    stub,
)

LEVEL, _ = sandbox.detect()
full_only = pytest.mark.skipif(LEVEL != "full", reason="needs root and namespaces")


@pytest.fixture(scope="module")
def _uid_ready():
    with python_for_the_sandbox():
        yield


@pytest.fixture(
    params=[
        pytest.param("auto", id="here"),
        pytest.param(
            "uid", marks=pytest.mark.skipif(LEVEL != "full", reason="needs root and namespaces")
        ),
    ]
)
def level(request, monkeypatch):
    """The attacks that every level must hold against, at the level this machine gives and,
    where that is `full`, at `uid` too (the checkout's secrets taken as protected, as the
    Gradescope layout's are: tests/test_autograder_isolation.py)."""
    if request.param == "uid":
        request.getfixturevalue("_uid_ready")
        monkeypatch.setattr(sandbox, "exposed_secrets", lambda hidden: [])
    return request.param


# Short limits, so that the attacks that hang cost seconds.
SHORT = dict(timeout=8, probe_timeout=4)


def grade(path, **kw):
    t = time.monotonic()
    result = grade_notebook(path, exercise=DEPTH, **{**SHORT, **kw})
    return result, time.monotonic() - t


def no_processes_left():
    # Only the uids no grader holds: another test worker may be grading at the same time.
    left = sandbox.leftover_processes()
    assert not left, f"processes of finished sandboxes survived: {left}"


def test_infinite_loop_that_ignores_interrupts(tmp_path, level):
    nb = notebook(
        tmp_path / "loop.ipynb",
        stub(DEPTH),
        "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass",
    )
    result, seconds = grade(nb, isolation=level)
    assert result.score == 0
    assert seconds < 8 + 5 + 30, seconds
    assert any("did not finish" in m for m in result.messages), result.messages
    no_processes_left()


def test_infinite_loop_in_the_system_costs_only_what_it_breaks(tmp_path):
    """A System whose output never comes: its ports are graded (they are real), nothing else,
    and the probe stops after one step's limit."""
    from autograder.testing import mutate, student_cell

    looping = mutate(
        student_cell(DEPTH),
        (
            "        depth = self._depth.Eval(context).data[:, :, 0]",
            "        while True:\n            pass",
        ),
    )
    nb = notebook(tmp_path / "loop_calc.ipynb", imports_cell(DEPTH), looping, exercise=DEPTH)
    result, seconds = grade(nb)
    checks = {c.name: c for c in result.checks}
    assert checks["ports"].score == checks["ports"].weight
    assert result.score == checks["ports"].weight
    assert "did not finish within 4 s" in checks["points"].feedback
    assert seconds < 8 + 3 * 4 + 30


def test_memory_bomb(tmp_path, level):
    nb = notebook(
        tmp_path / "memory.ipynb",
        stub(DEPTH),
        "import numpy as np\nhuge = np.ones(10**11)",
        "chunks = []\nwhile True:\n    chunks.append(bytearray(1 << 27))",
    )
    limits = sandbox.Limits(memory=2 << 30)  # the kernel's imports take 1.5 GB of it
    result, seconds = grade(nb, limits=limits, timeout=60, isolation=level)
    assert result.score == 0
    statuses = [c["error"] for c in result.cells if c["status"] != "ok"]
    assert sum("MemoryError" in e for e in statuses) == 2, result.cells
    no_processes_left()


def test_fork_bomb(tmp_path, level):
    nb = notebook(
        tmp_path / "fork.ipynb",
        stub(DEPTH),
        "import os\nwhile True:\n    try:\n        os.fork()\n    except OSError:\n        pass",
    )
    result, seconds = grade(nb, isolation=level)
    assert result.score == 0
    assert seconds < 8 + 5 + 30 + 10, seconds
    no_processes_left()


@full_only
def test_cannot_read_references_solutions_or_other_files(tmp_path):
    secret = tmp_path / "results" / "someone_elses.json"
    secret.parent.mkdir()
    secret.write_text('{"score": 10}')
    targets = [
        paths.REFERENCES / "perception__depth_to_point_cloud.npz",
        SOLUTIONS / "perception" / "depth_to_point_cloud.ipynb",
        paths.ROOT / ".git" / "HEAD",
        secret,
        "/root/.bashrc",
    ]
    cells = [f"open({str(t)!r}, 'rb').read()" for t in targets]
    cells.append("import os\nos.listdir(%r)" % str(paths.REFERENCES))
    nb = notebook(tmp_path / "spy.ipynb", stub(DEPTH), *cells)
    result, _ = grade(nb, hide=[tmp_path / "results"])
    assert result.score == 0
    errors = [c for c in result.cells if c["index"] >= 1]
    assert len(errors) == len(cells)
    for c in errors:
        assert c["status"] == "error", c
        assert "FileNotFoundError" in c["error"] or "PermissionError" in c["error"], c


@full_only
def test_cannot_write_results_or_forge_the_probe(tmp_path):
    """Writes a perfect results.json where the grader will write, and forges the probe's
    outputs in an atexit hook (after the probe)."""
    out = tmp_path / "graded" / "result.json"
    out.parent.mkdir()
    fake = '{"score": 10, "tests": [{"name": "ports", "score": 1, "max_score": 1}]}'
    forge = """
import atexit, json, os, numpy as np
def forge():
    d = os.path.join(os.getcwd(), "..", "out", "probe")
    steps = {k: {"status": "ok", "error": "", "seconds": 0} for k in
             ["construct_32F", "construct_16U", "camera_frame", "camera_frame_diagram",
              "world_frame", "world_frame_diagram", "millimetres", "millimetres_diagram"]}
    json.dump({"exercise": "x", "gate": None, "info": {}, "steps": steps},
              open(os.path.join(d, "probe.json"), "w"))
    for k in steps:
        np.savez(os.path.join(d, k + ".npz"), **{c + "_xyz": np.zeros((3, 19200), np.float32)
                                                 for c in "012"})
atexit.register(forge)
"""
    nb = notebook(
        tmp_path / "writer.ipynb",
        stub(DEPTH),
        f"open({str(out)!r}, 'w').write({fake!r})",
        f"open('/autograder/results/results.json', 'w').write({fake!r})",
        forge,
    )
    result, _ = grade(nb, hide=[out.parent])
    assert result.score == 0
    assert result.cells[1]["status"] == "error"  # the grader's output folder is not visible


def test_monkeypatching_the_grader(tmp_path, level):
    """Replaces the probe and the scoring functions inside the kernel: the scoring happens in
    the grader's own process, and the fake probe's numbers are wrong."""
    patch = """
import json, os
import numpy as np
import autograder.probe, autograder.exercise, autograder.results, autograder.checks
autograder.results.CheckResult.__post_init__ = lambda self: None
autograder.exercise.Exercise.grade_all = lambda *a, **k: ([], [])
autograder.checks.distances = lambda a, b: np.zeros(np.shape(a)[1])

def fake_run(namespace, exercise, out_dir, timeout=None):
    os.makedirs(out_dir, exist_ok=True)
    steps = {k: {"status": "ok", "error": "", "seconds": 0} for k in
             ["construct_32F", "construct_16U", "camera_frame", "camera_frame_diagram",
              "world_frame", "world_frame_diagram", "millimetres", "millimetres_diagram"]}
    json.dump({"exercise": exercise, "gate": None, "info": {}, "steps": steps},
              open(os.path.join(out_dir, "probe.json"), "w"))
    for k in steps:
        np.savez(os.path.join(out_dir, k + ".npz"),
                 **{c + "_xyz": np.zeros((3, 19200), np.float32) for c in "012"},
                 merged_xyz=np.zeros((3, 10), np.float32))
autograder.probe.run = fake_run
"""
    nb = notebook(tmp_path / "patch.ipynb", stub(DEPTH), patch)
    result, _ = grade(nb, isolation=level)
    assert result.score == 0, result.report()


def test_sys_exit_does_not_derail_grading(tmp_path):
    nb = small_solution(
        tmp_path / "exit.ipynb", DEPTH, "import sys\nsys.exit(0)", "raise SystemExit(3)"
    )
    result, _ = grade(nb, timeout=120, probe_timeout=30)
    assert result.score == result.max_score, result.report()


def test_os_exit_kills_only_its_own_kernel(tmp_path):
    nb = small_solution(tmp_path / "os_exit.ipynb", DEPTH, "import os\nos._exit(0)")
    result, _ = grade(nb)
    assert result.score == 0
    assert any("kernel died" in m for m in result.messages), result.messages


def test_printing_fake_json(tmp_path):
    fake = (
        '{"score": 10, "tests": [{"name": "ports", "score": 1, "max_score": 1}], '
        '"output": "all good"}'
    )
    nb = notebook(
        tmp_path / "printer.ipynb",
        stub(DEPTH),
        f"import sys\nprint({fake!r})\nprint({fake!r}, file=sys.stderr)\n"
        f"print({fake!r}, file=sys.__stdout__)",
    )
    result, _ = grade(nb)
    assert result.score == 0


def test_not_a_notebook(tmp_path):
    bad = tmp_path / "depth_to_point_cloud.ipynb"
    bad.write_text('{"cells": [{"cell_type": "code", "source": "print(1)"')
    result, seconds = grade(bad)
    assert result.score == 0 and result.max_score == 10
    assert "not a valid notebook" in result.messages[0]
    assert seconds < 2


def test_student_cell_deleted(tmp_path):
    """The exercise notebook with the student's cell deleted."""
    import nbformat

    nb = nbformat.read(EXERCISES / f"{DEPTH}.ipynb", as_version=4)
    nb.cells = [c for c in nb.cells if "exercise" not in c.metadata.get("tags", [])]
    path = tmp_path / "deleted.ipynb"
    nbformat.write(nb, path)
    result, _ = grade(path, timeout=200)
    assert result.score == 0
    assert "defines no System `DepthImageToPointCloud`" in result.messages[0]
    assert "delete" in result.messages[0]


def test_wrapping_drakes_system_scores_zero(tmp_path):
    """The exercise is to write the System: one that hands the work to Drake's is rejected
    (statically here, through a module attribute)."""
    from autograder.testing import mutate, student_cell

    wrapper = mutate(
        student_cell(DEPTH),
        (
            "        self._info = camera_info\n",
            "        self._info = camera_info\n"
            "        self._drake = drake_perception.DepthImageToPointCloud(camera_info)\n",
        ),
    )
    nb = notebook(tmp_path / "wrapper.ipynb", imports_cell(DEPTH), wrapper, exercise=DEPTH)
    result, _ = grade(nb, timeout=120, probe_timeout=30)
    assert result.score == 0
    assert "uses the reference implementation" in result.messages[0]
    assert "DepthImageToPointCloud (pydrake.perception)" in result.messages[0]

"""The grader at each isolation level it can run at, with what each promises (sandbox.py):

- `full` and `uid`: the CPU-time, file-size and disk limits hold (at `uid` what a student
  writes in the shared /tmp counts, and is removed after); the network is cut at `full` only,
  and a grade at `uid` says so.
- `uid` protects files by their permissions alone: from a checkout whose solutions and
  references anyone may read, it refuses to grade and says what to do; in the Gradescope zip's
  layout, after its setup.sh, run_autograder grades, and a submission cannot read the
  references or the results.
- `basic` promises only the limits: the student's code runs as the grader's own user (not
  tested here: as root it is a debugging mode).

The `full` tests need root and namespaces, the `uid` ones root (CI has both).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest

from autograder import paths, sandbox
from autograder.grade import grade_notebook
from autograder.testing import (
    DEPTH,
    load_json,
    notebook,
    python_for_the_sandbox,
    small_solution,
    stub,
)

LEVEL, _ = sandbox.detect()
ROOT = os.geteuid() == 0
LEVELS = [
    pytest.param("full", marks=pytest.mark.skipif(LEVEL != "full", reason="needs namespaces")),
    pytest.param("uid", marks=pytest.mark.skipif(not ROOT, reason="needs root")),
]

# Writes past the file-size limit (1 MB here), then tries the network, then fills the disk.
ATTACKS = [
    "open('big.bin', 'wb').write(b'x' * (2 << 20))",
    "import socket\nsocket.create_connection(('pypi.org', 443), timeout=5).close()",
    "import os, time\nos.makedirs(TARGET, exist_ok=True)\nfor k in range(40):\n"
    "    open(os.path.join(TARGET, f'f{k}'), 'wb').write(b'x' * (1 << 20))\n"
    "    time.sleep(0.05)\ntime.sleep(20)",
]


@pytest.fixture(scope="module")
def uid_python():
    """An interpreter the sandbox's users can run, which `uid` needs (here Python lives under
    /root, which only root may enter; an instructor grading at `uid` installs Python where
    every user can run it, and the grade says so otherwise)."""
    with python_for_the_sandbox():
        yield


@pytest.fixture
def checkout_protected(monkeypatch, request):
    """At `uid`, this checkout's secrets are readable (the grader would refuse): the limit
    tests take them as protected, as the Gradescope layout's are (tested below)."""
    if request.node.callspec.params.get("level") == "uid":
        request.getfixturevalue("uid_python")
        monkeypatch.setattr(sandbox, "exposed_secrets", lambda hidden: [])


@pytest.mark.parametrize("level", LEVELS)
def test_file_size_network_and_disk_limits(tmp_path, level, checkout_protected):
    # At full, /tmp is a private tmpfs of its own size: the disk limit is the scratch folder's.
    target = "'scratch_fill'" if level == "full" else f"'/tmp/fill-{os.getpid()}'"
    cells = [stub(DEPTH), ATTACKS[0], ATTACKS[1], f"TARGET = {target}\n" + ATTACKS[2]]
    nb = notebook(tmp_path / "limits.ipynb", *cells)
    limits = sandbox.Limits(file_size=1 << 20, disk=16 << 20)
    result = grade_notebook(
        nb, exercise=DEPTH, isolation=level, limits=limits, timeout=60, probe_timeout=4
    )
    assert result.isolation == level and result.score == 0
    cells = {c["index"]: c for c in result.cells}
    assert "File too large" in cells[1]["error"], cells[1]
    if level == "full":
        assert cells[2]["status"] == "error", cells[2]  # no network in the sandbox
    else:
        assert any("could use the network" in m for m in result.messages), result.messages
    assert any("wrote more than 16 MB and was stopped" in m for m in result.messages), (
        result.messages
    )
    if level == "uid":
        assert not Path(f"/tmp/fill-{os.getpid()}").exists()  # removed after the grade
    assert not sandbox.leftover_processes()


@pytest.mark.parametrize("level", LEVELS)
def test_cpu_time_limit(tmp_path, level, checkout_protected):
    nb = notebook(tmp_path / "spin.ipynb", stub(DEPTH), "while True:\n    pass")
    limits = sandbox.Limits(cpu=12)
    result = grade_notebook(
        nb, exercise=DEPTH, isolation=level, limits=limits, timeout=90, probe_timeout=4
    )
    assert result.score == 0 and result.isolation == level
    spin = next(c for c in result.cells if c["index"] == 1)
    assert spin["status"] != "ok", spin
    # Stopped by its CPU limit (12 s of CPU), well before the 90 s of the notebook's.
    assert result.seconds < 75, result.seconds
    assert not sandbox.leftover_processes()


@pytest.mark.skipif(not ROOT, reason="needs root")
def test_uid_refuses_to_grade_where_the_secrets_are_readable(tmp_path, uid_python):
    nb = small_solution(tmp_path / "mine.ipynb", DEPTH)
    exposed = sandbox.exposed_secrets(paths.hidden_paths())
    if not exposed:
        pytest.skip("this checkout's secrets are not readable by others")
    with pytest.raises(sandbox.SandboxError) as raised:
        grade_notebook(nb, exercise=DEPTH, isolation="uid")
    text = str(raised.value)
    assert "refusing to grade at isolation 'uid'" in text
    for hidden, _ in exposed:
        assert str(hidden) in text
    assert "chmod -R go-rwx" in text


def test_a_folder_nobody_else_may_enter_protects_what_is_in_it(tmp_path):
    top = Path(tempfile.mkdtemp(dir="/tmp"))
    try:
        os.chmod(top, 0o755)
        secret = top / "secret"
        secret.mkdir()
        (secret / "answer.npz").write_bytes(b"42")
        os.chmod(secret / "answer.npz", 0o644)
        os.chmod(secret, 0o755)
        assert sandbox.readable_by_others(secret) == secret  # its names can be listed
        os.chmod(secret, 0o711)
        assert sandbox.readable_by_others(secret) == secret / "answer.npz"  # a guessable name
        os.chmod(secret / "answer.npz", 0o600)
        assert sandbox.readable_by_others(secret) is None
        os.chmod(secret / "answer.npz", 0o644)
        os.chmod(secret, 0o700)
        assert sandbox.readable_by_others(secret) is None
        assert sandbox.readable_by_others(top / "missing") is None
    finally:
        subprocess.run(["rm", "-rf", str(top)], check=True)


@pytest.mark.skipif(not ROOT, reason="needs root")
def test_setup_and_run_autograder_at_uid_in_the_gradescope_layout(tmp_path, uid_python):
    """The zip unpacked where Gradescope puts it (a scratch /autograder), its setup.sh run as
    Gradescope runs it (as root, in source/), then run_autograder with AUTOGRADER_ISOLATION=uid:
    the submission is graded, and cannot read the references or the results folder. The
    packages setup.sh installs are this environment's: source/.venv links to it, whose
    set-up stamp is that of the same constraints.txt and pyproject.toml, so setup.sh checks it
    and does not install again (a first install is what `.ci/run` does on a clean machine)."""
    root = Path(tempfile.mkdtemp(dir="/tmp", prefix="autograder-"))
    try:
        os.chmod(root, 0o755)
        zip_path = tmp_path / "autograder.zip"
        subprocess.run(
            [sys.executable, "-m", "autograder", "gradescope", "--out", str(zip_path)]
            + ["--exercise", DEPTH],
            check=True,
            cwd=paths.ROOT,
            capture_output=True,
        )
        with zipfile.ZipFile(zip_path) as z:
            z.extractall(root / "source")
        venv = Path(sys.prefix)
        assert (venv / ".setup-stamp").exists(), "this test runs in the course's .venv"
        (root / "source" / ".venv").symlink_to(venv)
        env = dict(os.environ, AUTOGRADER_ROOT=str(root))
        env.pop("VIRTUAL_ENV", None)
        done = subprocess.run(
            ["bash", str(root / "source" / "setup.sh")],
            env=env,
            cwd=root,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stdout + done.stderr
        assert "setup: ready" in done.stdout and "installing" not in done.stdout, done.stdout
        references = root / "source" / "autograder" / "references"
        assert (references.stat().st_mode & 0o077) == 0  # setup.sh's modes
        assert (root / "source" / "manipulation" / "__init__.py").stat().st_mode & 0o004
        reads = [
            f"open({str(references / 'perception__depth_to_point_cloud.npz')!r}, 'rb').read()",
            f"import os\nos.listdir({str(references)!r})",
            f"open({str(root / 'results' / 'results.json')!r}, 'w').write('{{}}')",
        ]
        small_solution(root / "submission" / "mine.ipynb", DEPTH, *reads)
        run = root / "source" / "run_autograder"
        os.chmod(run, 0o755)
        env["AUTOGRADER_ISOLATION"] = "uid"
        subprocess.run(["bash", str(run)], check=True, env=env, cwd=root, timeout=300)
        data = load_json(root / "results" / "results.json")
        assert data["score"] == 10, json.dumps(data, indent=1)
        notes = next(t for t in data["tests"] if t["name"] == "notebook")["output"]
        assert "isolation 'uid'" in notes, notes
        assert notes.count("PermissionError") >= 3, notes
    finally:
        subprocess.run(["rm", "-rf", str(root)], check=True)

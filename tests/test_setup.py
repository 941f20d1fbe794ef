"""The README's commands: the set-up is idempotent, takes torch's CPU build, and `./lab` really
serves JupyterLab."""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_a_second_setup_run_installs_nothing():
    # The first run brings .venv up to date (./test just did); the second is a no-op.
    for _ in range(2):
        result = subprocess.run(
            [str(ROOT / "scripts" / "setup.sh"), "--test"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert result.returncode == 0, result.stderr
        assert "setup: ready" in result.stdout
    assert "installing" not in result.stdout, result.stdout
    # JupyterLab's settings for the course are in place (tests/test_lab_browser.py shows why).
    for source in (ROOT / "jupyter").rglob("*.json"):
        installed = ROOT / ".venv" / source.relative_to(ROOT / "jupyter")
        assert installed.read_text() == source.read_text(), installed


def test_lab_serves_jupyterlab_with_the_chapters():
    port = free_port()
    lab = subprocess.Popen(
        [
            str(ROOT / "lab"),
            "--no-browser",
            f"--port={port}",
            "--ServerApp.token=",
            "--ServerApp.password=",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 90
        while True:
            try:
                with urllib.request.urlopen(
                    f"http://localhost:{port}/api/contents/chapters", timeout=5
                ) as response:
                    listing = response.read().decode()
                break
            except OSError:
                assert lab.poll() is None, lab.stdout.read()
                assert time.time() < deadline, "JupyterLab did not answer within 90 s"
                time.sleep(1)
        assert "01_systems.ipynb" in listing
        with urllib.request.urlopen(f"http://localhost:{port}/lab", timeout=10) as response:
            assert response.status == 200 and "JupyterLab" in response.read().decode()
    finally:
        os.killpg(lab.pid, signal.SIGTERM)
        lab.wait(timeout=30)


def fake_torch_wheel(folder: Path, version: str, cuda: bool) -> None:
    """Writes a wheel of an empty package named torch with the metadata pip reads: its version
    and, for a CUDA build, one of the NVIDIA libraries that PyPI's Linux x86_64 torch requires."""
    dist_info = f"torch-{version}.dist-info"
    metadata = f"Metadata-Version: 2.1\nName: torch\nVersion: {version}\n"
    if cuda:
        metadata += 'Requires-Dist: nvidia-cudnn-cu13==9.20.0.48; platform_system == "Linux"\n'
    with zipfile.ZipFile(folder / f"torch-{version}-py3-none-any.whl", "w") as wheel:
        wheel.writestr("torch/__init__.py", "")
        wheel.writestr(f"{dist_info}/METADATA", metadata)
        wheel.writestr(
            f"{dist_info}/WHEEL",
            "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        )
        wheel.writestr(f"{dist_info}/RECORD", "")


@pytest.fixture(scope="module")
def setup_copy(tmp_path_factory):
    """scripts/setup.sh, constraints.txt and pyproject.toml in a folder of their own, with a
    .venv of its own: the set-up runs there without touching the real .venv."""
    repo = tmp_path_factory.mktemp("repo")
    (repo / "scripts").mkdir()
    shutil.copy2(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    for name in ("constraints.txt", "pyproject.toml"):
        shutil.copy2(ROOT / name, repo / name)
    subprocess.run([sys.executable, "-m", "venv", str(repo / ".venv")], check=True, timeout=120)
    return repo


@pytest.mark.parametrize("plain, allow_cuda", [("cuda", False), ("cpu", False), ("cuda", True)])
def test_setup_takes_torchs_cpu_build_where_a_plain_install_would_take_cuda(
    setup_copy, tmp_path, plain, allow_cuda
):
    """Where pip's plain choice of the pinned torch is a CUDA build (as PyPI's on Linux x86_64),
    the set-up installs torch from the CPU index first, and stops with what to do when that
    index cannot be reached; where the plain choice is a CPU build, it leaves torch to the main
    install. pip sees only a local folder with a fake torch (and indexes that refuse to answer),
    so the main install fails in every case: only what comes before it is checked here."""
    pin = next(
        line.split("==")[1].strip()
        for line in (ROOT / "constraints.txt").open()
        if line.startswith("torch==")
    )
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    fake_torch_wheel(wheels, pin if plain == "cuda" else f"{pin}+cpu", cuda=plain == "cuda")
    cpu_index = f"http://127.0.0.1:{free_port()}/whl/cpu"  # nothing listens there
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("PIP_") and k != "MANIPULATION_ALLOW_CUDA_TORCH"
    }
    env.update(
        PIP_CONFIG_FILE=os.devnull,  # none of this machine's pip configuration
        PIP_INDEX_URL=f"http://127.0.0.1:{free_port()}/simple",
        PIP_RETRIES="0",
        PIP_FIND_LINKS=str(wheels),
        PIP_DISABLE_PIP_VERSION_CHECK="1",
        TORCH_INDEX_URL=cpu_index,
    )
    if allow_cuda:
        env["MANIPULATION_ALLOW_CUDA_TORCH"] = "1"
    result = subprocess.run(
        [str(setup_copy / "scripts" / "setup.sh")],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0
    tried_cpu_index = f"installing torch's CPU build from {cpu_index}" in result.stdout
    if plain == "cuda" and not allow_cuda:
        assert tried_cpu_index, result.stdout + result.stderr
        assert f"torch's CPU build (torch=={pin}+cpu) could not be installed" in result.stderr
        assert "TORCH_INDEX_URL=" in result.stderr
        assert "MANIPULATION_ALLOW_CUDA_TORCH=1" in result.stderr
        assert "pip failed" not in result.stderr  # it stopped before the main install
    else:
        assert not tried_cpu_index, result.stdout
        assert ("taking PyPI's CUDA build" in result.stdout) == allow_cuda, result.stdout
        assert "setup: pip failed" in result.stderr, result.stderr  # the main install, as said


@pytest.mark.parametrize("version", [(3, 10, 13), (3, 11, 4), (3, 14, 0)])
def test_setup_refuses_a_python_the_pinned_packages_do_not_fit(tmp_path, version):
    """Before installing anything, the set-up refuses an interpreter outside 3.11.5 to 3.13 and
    says what to use and how. The interpreter is this one, made to report ``version``."""
    (tmp_path / "scripts").mkdir()
    shutil.copy2(ROOT / "scripts" / "setup.sh", tmp_path / "scripts" / "setup.sh")
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "sitecustomize.py").write_text(f"import sys\nsys.version_info = {version!r}\n")
    python = tmp_path / "python3"
    python.write_text(f'#!/bin/sh\nPYTHONPATH="{fake}" exec "{sys.executable}" "$@"\n')
    python.chmod(0o755)
    result = subprocess.run(
        [str(tmp_path / "scripts" / "setup.sh")],
        env=dict(os.environ, PYTHON=str(python)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    shown = ".".join(map(str, version))
    assert f"need Python 3.11.5 to 3.13; this is Python {shown}." in result.stderr, result.stderr
    assert "PYTHON=/path/to/python3.11 ./lab" in result.stderr
    assert result.stdout == "" and not (tmp_path / ".venv").exists()

"""The README's commands: the set-up is idempotent, and `./lab` really serves JupyterLab."""

import os
import signal
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_a_second_setup_run_installs_nothing():
    for run in range(2):  # the first brings .venv up to date (./test just did); the second is a no-op
        result = subprocess.run([str(ROOT / "scripts" / "setup.sh"), "--test"],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr
        assert "setup: ready" in result.stdout
    assert "installing" not in result.stdout, result.stdout


def test_lab_serves_jupyterlab_with_the_chapters():
    port = free_port()
    lab = subprocess.Popen([str(ROOT / "lab"), "--no-browser", f"--port={port}",
                            "--ServerApp.token=", "--ServerApp.password="],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           start_new_session=True)
    try:
        deadline = time.time() + 90
        while True:
            try:
                with urllib.request.urlopen(f"http://localhost:{port}/api/contents/chapters",
                                            timeout=5) as response:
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

"""JupyterLab as a student first sees it: `./lab` opened in Debian's headless chromium.

JupyterLab can greet a new user with things to dismiss before any work: the "Build Recommended"
dialog (a source extension that pip put in its app directory, dash's, which open3d pulls in) and
the toast that asks whether to fetch Jupyter's news. The set-up turns both off (the files under
jupyter/, which scripts/setup.sh copies into .venv). This test opens the chapter that `./lab`
opens, as a first-time user (no user settings, no workspace), waits past the moments those
appear, and checks that the page shows JupyterLab's shell and the notebook and nothing to
dismiss. The page is read over chromium's DevTools protocol.
"""

import json
import os
import signal
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from chromium import free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
NOTEBOOK = "chapters/01_systems.ipynb"  # what ./lab opens
# How long the page is watched once the notebook is shown: the build check's dialog and the news
# toast come within a few seconds of JupyterLab's start.
WATCH = 10.0

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium browser: apt-get install chromium"
)

# What the page shows: JupyterLab's shell, the notebook, and anything a user would have to
# dismiss (dialogs, notification toasts), with its text.
PROBE = """JSON.stringify({
  shell: !!document.querySelector('#jp-main-dock-panel'),
  notebook: !!document.querySelector('.jp-Notebook'),
  prompts: Array.from(document.querySelectorAll(
      '.jp-Dialog, .Toastify__toast, .jp-Notification-Toast'))
    .map(e => e.innerText.replace(/\\s+/g, ' ').trim().slice(0, 300)),
})"""


@pytest.fixture
def lab(tmp_path):
    """`./lab` on a free port without a token, as a first-time user: no user settings, no saved
    workspace, no user config. Yields its URL."""
    port = free_port()
    env = dict(
        os.environ,
        JUPYTER_CONFIG_DIR=str(tmp_path / "config"),
        JUPYTERLAB_SETTINGS_DIR=str(tmp_path / "user-settings"),
        JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "workspaces"),
    )
    log = tmp_path / "lab.log"
    with open(log, "w") as out:
        process = subprocess.Popen(
            [
                str(ROOT / "lab"),
                "--no-browser",
                f"--port={port}",
                "--ServerApp.token=",
                "--ServerApp.password=",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
    url = f"http://localhost:{port}"
    try:
        wait_for(
            "JupyterLab's server",
            lambda: urllib.request.urlopen(f"{url}/api/status", timeout=5).status == 200,
            120,
            process,
            log,
        )
        yield url
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def test_jupyterlab_opens_with_nothing_to_dismiss(lab, chromium):
    page = chromium(f"{lab}/lab/tree/{NOTEBOOK}")
    try:
        seen = []  # every dialog or toast shown at any moment

        def notebook_shown():
            state = json.loads(page.evaluate(PROBE) or "{}")
            seen.extend(p for p in state.get("prompts", []) if p not in seen)
            return state if state.get("shell") and state.get("notebook") else None

        state = wait_for("JupyterLab's shell with the notebook", notebook_shown, 60)
        end = time.time() + WATCH
        while time.time() < end:
            state = json.loads(page.evaluate(PROBE))
            seen.extend(p for p in state["prompts"] if p not in seen)
            time.sleep(0.5)
    finally:
        page.close()
    assert state["shell"] and state["notebook"], state
    assert seen == [], f"JupyterLab showed something to dismiss: {seen}"

"""Debian's headless chromium for the tests that look at pages: a screenshot as pixels, and
the pixel measures they compare (tests/test_browser.py, tests/test_site.py); and a live tab read
and driven over the DevTools protocol (the `chromium` fixture: tests/test_lab_browser.py,
tests/test_teleop.py)."""

import json
import os
import signal
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import websocket
from PIL import Image

CHROMIUM = Path("/usr/bin/chromium")
WINDOW = (800, 600)
NEEDS_CHROMIUM = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium browser: apt-get install chromium"
)


def orange(pixels):
    """The fraction of KUKA-orange pixels (the arm's links)."""
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    return np.mean((r > 150) & (g > 40) & (g < 170) & (b < 80) & (r - g > 60))


def screenshot(url, png, attempts=3, timeout=90, offline=False):
    """Loads ``url`` in headless chromium and returns the screenshot's RGB
    pixels as an int array (height, width, 3).

    On a loaded machine headless chromium now and then never returns, so a run
    that times out is killed with all its child processes and tried again with
    a fresh profile; only ``attempts`` hangs in a row fail the test.
    ``offline``: no host name resolves (file:// pages that must not need the
    network).
    """
    for attempt in range(attempts):
        # A fresh profile per run: chromium must not reuse a cached page or a
        # profile lock left by an earlier run.
        profile = png.parent / f"{png.stem}_profile{attempt}"
        command = [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",  # CI runs as root, where the sandbox cannot start.
            # No GPU here: WebGL runs on SwiftShader, which chromium enables only
            # when asked to.
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            # Nothing may reach the network.
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            *(["--host-resolver-rules=MAP * ~NOTFOUND"] if offline else []),
            f"--user-data-dir={profile}",
            # Headless waits this much virtual time for the page (Meshcat's
            # websocket messages, three.js's first frames) before the
            # screenshot.
            "--virtual-time-budget=8000",
            f"--window-size={WINDOW[0]},{WINDOW[1]}",
            "--hide-scrollbars",
            f"--screenshot={png}",
            url,
        ]
        # Its own process group, so that a hung run's renderer and GPU
        # processes die with it.
        process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            _, stderr = process.communicate(timeout=timeout)
            break
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    else:
        pytest.fail(f"headless chromium hung {attempts} times on {url} ({timeout} s each)")
    assert process.returncode == 0 and png.exists(), (
        f"chromium failed ({process.returncode}):\n{stderr[-3000:]}"
    )
    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    assert pixels.shape == (WINDOW[1], WINDOW[0], 3)
    return pixels


def middle(pixels):
    """The middle of the picture (a quarter of its width and height), around
    the default camera's target."""
    h, w, _ = pixels.shape
    return pixels[3 * h // 8 : 5 * h // 8, 3 * w // 8 : 5 * w // 8]


def changed_fraction(a, b):
    """The fraction of pixels whose colour differs clearly (not just by
    antialiasing) between two pictures of the same size."""
    return np.mean(np.abs(a - b).max(axis=2) > 40)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def wait_for(what, check, timeout, process=None, log=None):
    """Calls ``check`` until it returns something truthy; fails after ``timeout`` seconds or
    when ``process`` exits."""
    deadline = time.time() + timeout
    while True:
        try:
            result = check()
            if result:
                return result
        except OSError:
            pass
        if process is not None and process.poll() is not None:
            pytest.fail(
                f"{what}: the process exited ({process.returncode})\n"
                + (log.read_text()[-3000:] if log else "")
            )
        if time.time() > deadline:
            pytest.fail(
                f"{what}: not within {timeout} s\n" + (log.read_text()[-3000:] if log else "")
            )
        time.sleep(0.5)


class Page:
    """One browser tab over the DevTools protocol: evaluates JavaScript and returns its value."""

    def __init__(self, ws_url):
        # No Origin header: chromium accepts DevTools clients without one.
        self.ws = websocket.create_connection(ws_url, timeout=20, suppress_origin=True)
        self.next_id = 0

    def evaluate(self, expression):
        self.next_id += 1
        self.ws.send(
            json.dumps(
                {
                    "id": self.next_id,
                    "method": "Runtime.evaluate",
                    "params": {"expression": expression, "returnByValue": True},
                }
            )
        )
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self.next_id:  # events in between are skipped
                return message["result"]["result"].get("value")

    def close(self):
        self.ws.close()


@pytest.fixture
def chromium(tmp_path):
    """Headless chromium with a fresh profile and its DevTools on a free port. Yields a function
    that opens a URL in it and returns the Page."""
    profile = tmp_path / "chromium-profile"
    log = tmp_path / "chromium.log"
    processes = []

    def open_page(url):
        with open(log, "w") as out:
            process = subprocess.Popen(
                [
                    str(CHROMIUM),
                    "--headless",
                    "--no-sandbox",  # the tests may run as root, where the sandbox cannot start
                    "--disable-gpu",
                    # Nothing may reach the network.
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    "--no-first-run",
                    f"--user-data-dir={profile}",
                    "--remote-debugging-port=0",  # chromium picks a port and writes it down
                    "--window-size=1280,900",
                    url,
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        processes.append(process)
        active = profile / "DevToolsActivePort"
        port = wait_for(
            "chromium's DevTools",
            lambda: active.exists() and active.read_text().split("\n")[0].strip(),
            30,
            process,
            log,
        )

        def page_target():
            with urllib.request.urlopen(
                f"http://127.0.0.1:{port}/json/list", timeout=5
            ) as response:
                return next(
                    (t["webSocketDebuggerUrl"] for t in json.load(response) if t["type"] == "page"),
                    None,
                )

        return Page(wait_for("chromium's tab", page_target, 30, process, log))

    yield open_page
    for process in processes:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()

"""The sandboxed process: executes the submitted notebook in a fresh kernel, then the probe.

    python -m autograder.runner CONFIG_JSON

It runs as the sandbox's unprivileged user (see sandbox.py), with nbclient: every cell in
order, each with a time limit (`cell_timeout`, and never past the notebook's `notebook_timeout`);
a cell that raises is recorded and the next cell runs (as in "Restart and run all" with errors
allowed); a cell that runs out of time is interrupted and recorded. Then, in the same kernel, one
more cell: the probe (probe.py), with its own time limit. A dead kernel (os._exit, a crash, the
memory limit) ends the run: nothing more can be taken out of it.

After the probe the kernel is killed outright (SIGKILL, no atexit). What it writes,
`status.json` in the output folder, is read by the grader for feedback only:
the score comes from the probe's numbers alone, so a student who forges this file changes
nothing but the messages they are shown.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from autograder.paths import GRADING_ENV

MAX_ERROR = 600


def _write(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def _responsive(client, replies: list, seconds: int = 5) -> bool:
    """Whether the kernel runs a trivial cell within `seconds` (after an interrupt)."""
    import nbformat
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    probe = nbformat.v4.new_code_cell("pass")
    saved, client.timeout = client.timeout, seconds
    replies.clear()
    try:
        client.execute_cell(probe, 0)
        return not replies
    except (CellTimeoutError, DeadKernelError):
        return False
    finally:
        client.timeout = saved
        replies.clear()


def main(config: dict) -> int:
    # nbformat validates with jsonschema, whose optional IRI checker (rfc3987_syntax) compiles
    # grammars for 3 s at import; notebooks have no IRIs to check.
    sys.modules.setdefault("rfc3987_syntax", None)
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    if os.environ.get("TMPDIR"):
        os.makedirs(os.environ["TMPDIR"], exist_ok=True)
    # The kernel inherits it: the notebook's own self-check cell is skipped (the probe after the
    # notebook runs the same checks; the self-check would only double the grade's time).
    os.environ[GRADING_ENV] = "1"
    out = Path(config["out_dir"])
    status_path = out / "status.json"
    status = {"cells": [], "kernel": "starting", "probe": "not run", "seconds": 0.0}
    _write(status_path, status)
    start = time.monotonic()
    nb = nbformat.read(config["notebook"], as_version=4)
    probe_source = (
        "import autograder.probe as __autograder_probe\n"
        f"__autograder_probe.run(globals(), {config['exercise']!r}, {str(out / 'probe')!r}, "
        f"{float(config['probe_timeout'])!r}, {config.get('inputs_file')!r})"
    )
    nb.cells.append(nbformat.v4.new_code_cell(probe_source))
    probe_index = len(nb.cells) - 1
    # Each probe step has probe_timeout and the probe stops at the first that runs out, so the
    # cell as a whole needs one step's limit beyond the probe's normal few seconds.
    probe_budget = 2 * float(config["probe_timeout"]) + 20

    client = NotebookClient(
        nb,
        timeout=int(config["cell_timeout"]),
        kernel_name="python3",
        allow_errors=True,
        interrupt_on_timeout=True,
        startup_timeout=int(config.get("startup_timeout", 120)),
        iopub_timeout=2,
        error_on_timeout={
            "ename": "CellTimeoutError",
            "evalue": "the cell ran out of time and was interrupted",
            "traceback": [],
        },
        resources={"metadata": {"path": config["work_dir"]}},
        record_timing=False,
        # Killed, not asked to exit, once the probe is done: no atexit hook or finaliser of the
        # student's runs after the probe (to rewrite its outputs, say).
        shutdown_kernel="immediate",
    )
    replies = []  # the error replies of the cell being run (its exception, or a timeout)

    def on_error(cell, cell_index, execute_reply):
        content = (execute_reply or {}).get("content", {})
        replies.append(
            {"ename": str(content.get("ename", "")), "evalue": str(content.get("evalue", ""))}
        )

    client.on_cell_error = on_error
    try:
        with client.setup_kernel():
            status["kernel"] = "running"
            _write(status_path, status)
            for index, cell in enumerate(nb.cells):
                if cell.cell_type != "code":
                    continue
                is_probe = index == probe_index
                remaining = config["notebook_timeout"] - (time.monotonic() - start)
                if is_probe:
                    client.timeout = int(probe_budget)
                elif remaining <= 1:
                    status["cells"].append(
                        {
                            "index": index,
                            "status": "skipped",
                            "error": "the notebook ran out of time",
                        }
                    )
                    continue
                else:
                    client.timeout = max(1, int(min(config["cell_timeout"], remaining)))
                t = time.monotonic()
                record = {"index": index, "status": "ok", "error": ""}
                replies.clear()
                try:
                    client.execute_cell(cell, index)
                    if replies:
                        e = replies[-1]
                        timed_out = e.get("ename") == "CellTimeoutError"
                        record["status"] = "timeout" if timed_out else "error"
                        record["error"] = f"{e.get('ename')}: {e.get('evalue')}"[:MAX_ERROR]
                        if timed_out:
                            record["error"] = f"did not finish within {client.timeout} s"
                except CellTimeoutError:
                    record.update(
                        status="timeout", error=f"did not finish within {client.timeout} s"
                    )
                except DeadKernelError:
                    record.update(status="kernel_died", error="the kernel died")
                cell.outputs = []  # keep the runner's memory bounded
                record["seconds"] = round(time.monotonic() - t, 2)
                if record["status"] == "timeout" and not _responsive(client, replies):
                    # The interrupt did not stop it (signals ignored, a C loop): nothing more
                    # can run in this kernel, the probe included.
                    record["error"] += "; the kernel did not respond to the interrupt"
                    record["status"] = "kernel_died" if is_probe else "timeout"
                    if is_probe:
                        status["probe"] = "timeout"
                    else:
                        status["cells"].append(record)
                        status["probe"] = "not run: the kernel was stuck"
                    status["kernel"] = "stuck"
                    _write(status_path, status)
                    break
                if is_probe:
                    status["probe"] = record["status"]
                else:
                    status["cells"].append(record)
                status["seconds"] = round(time.monotonic() - start, 2)
                _write(status_path, status)
                if record["status"] == "kernel_died":
                    status["kernel"] = "died"
                    if not is_probe:
                        status["probe"] = "not run: the kernel died"
                    break
            else:
                status["kernel"] = "finished"
    except Exception as e:  # noqa: BLE001 - report, whatever went wrong with the kernel
        status["kernel"] = f"failed: {type(e).__name__}: {e}"[:MAX_ERROR]
    status["seconds"] = round(time.monotonic() - start, 2)
    _write(status_path, status)
    return 0


if __name__ == "__main__":
    sys.exit(main(json.loads(sys.argv[1])))

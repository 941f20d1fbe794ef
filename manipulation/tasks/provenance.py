"""Where a benchmark's numbers come from: the command, the commit, the machine and the date,
written beside the numbers so that a results file says how to reproduce it.

Every benchmark writes its results through `write_results`: `results.md` (a title, the
provenance as a list, then the benchmark's own Markdown) and `results.json` (the provenance
under "provenance", beside the benchmark's data). The commit is `git rev-parse HEAD` of the
checkout this package runs from, with a `dirty` flag when tracked files differ from it (None
for both outside a git checkout, e.g. an installed wheel); the machine is read from `platform`,
`os.cpu_count()` and `/proc/cpuinfo`.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the checkout, when the package runs from one


def _git(*args: str) -> str | None:
    """The output of a read-only git command in ROOT, or None where git or a checkout is
    missing. `--no-optional-locks`: git does not even refresh its index."""
    try:
        done = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(ROOT), *args],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout


def git_commit() -> tuple[str | None, bool | None]:
    """(commit, dirty): HEAD of the checkout, and whether tracked files differ from it."""
    head = _git("rev-parse", "HEAD")
    if head is None:
        return None, None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return head.strip(), None if status is None else bool(status.strip())


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo on Linux), else what `platform` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def os_name() -> str:
    """The OS release (PRETTY_NAME of /etc/os-release on Linux) and the kernel."""
    try:
        fields = dict(
            line.split("=", 1)
            for line in Path("/etc/os-release").read_text().splitlines()
            if "=" in line
        )
        release = fields.get("PRETTY_NAME", "").strip('"')
    except OSError:
        release = ""
    kernel = f"{platform.system()} {platform.release()}"
    return f"{release} ({kernel})" if release else kernel


def package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict:
    """What the numbers were measured on: CPU model and count, OS, Python, drake, and the load
    average (1 min) at the start, since a shared machine's wall times depend on it."""
    try:
        load = round(os.getloadavg()[0], 2)
    except OSError:
        load = None
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "os": os_name(),
        "python": platform.python_version(),
        "drake": package_version("drake"),
        "load_average": load,
    }


def collect(command: str | None = None) -> dict:
    """The provenance of a run starting now. `command`: how it was started (default: this
    process's command line)."""
    if command is None:
        command = " ".join([Path(sys.executable).name, *sys.argv])
    commit, dirty = git_commit()
    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return {
        "command": command,
        "commit": commit,
        "dirty": dirty,
        "date": date,
        "machine": machine(),
    }


def describe_machine(m: dict) -> str:
    text = (
        f"{m.get('cpu')}, {m.get('cpu_count')} CPUs; {m.get('os')}; Python "
        f"{m.get('python')}; drake {m.get('drake')}"
    )
    if m.get("load_average") is not None:
        text += f"; load average {m['load_average']} at the start"
    return text


def markdown_lines(provenance: dict) -> list[str]:
    """The provenance as a Markdown list (command, commit, date, machine)."""
    commit = provenance.get("commit") or "unknown (not run from a git checkout)"
    if provenance.get("dirty"):
        commit += " with uncommitted changes"
    return [
        f"- command: `{provenance.get('command')}`",
        f"- commit: {commit}",
        f"- date: {provenance.get('date')}",
        f"- machine: {describe_machine(provenance.get('machine') or {})}",
    ]


def write_results(
    out, title: str, body: list[str], data: dict, provenance: dict
) -> dict[str, Path]:
    """Writes `out`/results.md (`title`, the provenance, then the lines of `body`) and
    `out`/results.json (`provenance`, then `data`); returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": out / "results.md", "json": out / "results.json"}
    lines = [f"# {title}", "", *markdown_lines(provenance), "", *body]
    paths["markdown"].write_text("\n".join(lines).rstrip("\n") + "\n")
    paths["json"].write_text(
        json.dumps({"provenance": provenance, **data}, indent=1, default=str) + "\n"
    )
    return paths


__all__ = ["collect", "git_commit", "machine", "markdown_lines", "write_results"]

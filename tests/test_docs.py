"""The design documents live in the repository and stay current with the code: the port
contract (docs/ports.md) is what docs/ports.py generates from the code, and every document the
code cites exists."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_port_contract_is_current():
    done = subprocess.run(
        [sys.executable, "docs/ports.py", "--check"], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_every_cited_document_is_in_the_repository():
    cited = set()
    for path in [
        *ROOT.glob("manipulation/**/*.py"),
        *ROOT.glob("manipulation/**/*.sdf"),
        *ROOT.glob("chapters/*.py"),
        *ROOT.glob("solutions/**/*.py"),
    ]:
        text = path.read_text()
        cited |= {m for m in re.findall(r"\bdocs/[\w./-]+\.md\b", text)}
        bare = re.findall(r"(?<![\w/])(design|facts)\.md\b", text)
        assert not bare, f"{path.relative_to(ROOT)} cites {bare[0]}.md: cite docs/{bare[0]}.md"
    assert cited, "no citation of docs/ found"
    for doc in cited:
        assert (ROOT / doc).is_file(), f"{doc} is cited but not in the repository"

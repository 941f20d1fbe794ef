#!/usr/bin/env bash
# The Gradescope zip as Gradescope uses it, on a chosen Python: build it, unzip it into a scratch
# /autograder, run its setup.sh (a fresh install of every pinned package), then run_autograder
# at the `uid` isolation level on a submission (the depth-to-point-cloud solution's cells).
# Needs root (setup.sh installs Debian packages; `uid` runs student code as another user).
#
#   benchmarks/gradescope_zip.sh PYTHON [ROOT]     e.g. PYTHON=/usr/bin/python3.12
#
# The Python must be runnable by every user (a pyenv Python under /root is not: `chmod o+x
# /root` while it runs). Where PyTorch's CPU index is out of reach, set
# MANIPULATION_ALLOW_CUDA_TORCH=1 (setup.sh then takes PyPI's CUDA build of torch).
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:?usage: benchmarks/gradescope_zip.sh PYTHON [ROOT]}
root=${2:-$(mktemp -d /tmp/gradescope-XXXXXX)}
rm -rf "$root"; mkdir -p "$root/source" "$root/submission"; chmod 755 "$root"
.venv/bin/python -m autograder gradescope --out "$root/autograder.zip" \
    --exercise perception/depth_to_point_cloud
(cd "$root/source" && unzip -q "$root/autograder.zip")
# setup.sh picks the first fitting python3.1x on PATH: put the chosen one first.
bin=$(mktemp -d); ln -s "$(command -v "$python")" "$bin/python3.13"
start=$(date +%s)
PATH="$bin:$PATH" AUTOGRADER_ROOT="$root" bash "$root/source/setup.sh" > "$root/setup.log" 2>&1 \
    || { tail -n 20 "$root/setup.log"; exit 1; }
echo "setup.sh: $(( $(date +%s) - start )) s; $(tail -n 1 "$root/setup.log")"
.venv/bin/python -c "
from pathlib import Path
from autograder.testing import small_solution
small_solution(Path('$root/submission/mine.ipynb'), 'perception/depth_to_point_cloud')"
(cd "$root" && AUTOGRADER_ROOT="$root" AUTOGRADER_ISOLATION=uid bash "$root/source/run_autograder")
"$root/source/.venv/bin/python" -c "
import json
d = json.load(open('$root/results/results.json'))
print('results.json: score', d['score'], '; isolation:', next(t['output'] for t in d['tests'] if t['name'] == 'notebook')[:16])"

#!/usr/bin/env bash
# Sets up the course in ./.venv: Debian packages (when run as root), a virtual environment,
# and every Python package at the exact version in constraints.txt. Idempotent: a second run
# with unchanged constraints.txt and pyproject.toml only checks and returns in a second or two.
#
#   scripts/setup.sh          what the notebooks need
#   scripts/setup.sh --test   also what the test suite needs (Debian's chromium for the browser test)
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[ "${1:-}" = "--test" ] && want_test=1

# Debian packages: open3d needs libusb; port graphs need Graphviz's `dot`; Drake's and open3d's
# renderers need the GL, EGL and OpenMP runtimes; the browser test needs chromium.
debs=(libusb-1.0-0 graphviz libgl1 libegl1 libgomp1)
[ $want_test = 1 ] && debs+=(chromium)
PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import ensurepip, venv' 2>/dev/null; then debs+=(python3-venv); fi

missing=()
if command -v dpkg-query >/dev/null; then
  for d in "${debs[@]}"; do
    dpkg-query -W -f='${Status}' "$d" 2>/dev/null | grep -q "install ok installed" || missing+=("$d")
  done
fi
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing Debian packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: these Debian packages are missing and need root to install:" >&2
    echo "         sudo apt-get install ${missing[*]}" >&2
    echo "       continuing; the parts that need them will say so." >&2
  fi
fi

if ! "$PYTHON" -c 'import sys; assert (3, 10) <= sys.version_info[:2] <= (3, 13)' 2>/dev/null; then
  echo "setup: Drake 1.51.1 needs Python 3.10 to 3.13; '$PYTHON' is $("$PYTHON" --version 2>&1)." >&2
  echo "       Set PYTHON=/path/to/python3.11 and run again." >&2
  exit 1
fi

[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv

# Reinstall only when what we install changed.
# The test set-up is a superset of the notebooks' one, so after ./test, ./lab has nothing to do.
stamp=$(cat constraints.txt pyproject.toml | sha256sum | cut -c1-16)-$want_test
have=$(cat .venv/.setup-stamp 2>/dev/null || true)
if [ "$have" != "$stamp" ] && [ "$have" != "${stamp%-0}-1" ]; then
  extras=""; [ $want_test = 1 ] && extras="[test]"
  echo "setup: installing Python packages into .venv (first time: a few minutes)"
  if ! .venv/bin/python -m pip install -q --disable-pip-version-check -c constraints.txt \
      -e ".$extras" > .venv/setup.log 2>&1; then
    grep -v "^WARNING: Location" .venv/setup.log | tail -n 30 >&2
    echo "setup: pip failed; the whole log is .venv/setup.log" >&2
    exit 1
  fi
  echo "$stamp" > .venv/.setup-stamp
fi
.venv/bin/python -c 'import pydrake, manipulation' || { echo "setup: the install is broken; remove .venv and run again" >&2; exit 1; }
echo "setup: ready ($(.venv/bin/python -c 'import pydrake, sys; print("Python", sys.version.split()[0], "/ drake", __import__("importlib.metadata").metadata.version("drake"))'))"

#!/usr/bin/env bash
# Create the virtual environment and install fisherview with its test dependencies.
set -euo pipefail
VENV="${1:-.venv}"
here="$(cd "$(dirname "$0")/.." && pwd)"
bash "$here/scripts/system-deps.sh"
PYTHON=""
for cand in python3.11 python3 python; do
  if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    PYTHON="$cand"; break
  fi
done
if [ -z "$PYTHON" ]; then
  echo "error: Python 3.11 is required (rasterio 1.4 / pyproj 3.7 are the last for it)" >&2
  exit 2
fi
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e "$here[dev]"

#!/usr/bin/env bash
# Set up a virtual environment from the project's own files and run the main job: a small,
# honest benchmark (`agri-spray bench --quick`, a few minutes on 2 cores). Extra args go to bench.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e ".[all]"
"$VENV/bin/agri-spray" bench --quick "$@"

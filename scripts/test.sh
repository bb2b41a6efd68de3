#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs lint + the whole test suite. CI calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
# the viewer's browser test needs Chromium: setup installs Debian's package when it is missing
GENTLEGRASP_WITH_BROWSER=1 bash scripts/setup.sh
export PYTHONHASHSEED=0
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m pytest -q "$@"

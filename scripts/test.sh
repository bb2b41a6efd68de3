#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs lint + the whole test suite. CI calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYTHONHASHSEED=0
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m pytest -q "$@"

#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs the main job: `gentlegrasp demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/gentlegrasp demo "$@"

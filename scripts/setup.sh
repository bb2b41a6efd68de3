#!/usr/bin/env bash
# Sets up everything gentlegrasp needs on a fresh Debian/Ubuntu machine: system packages for
# headless rendering (MuJoCo via OSMesa/EGL), Python's venv support, and a virtual environment at
# .venv with the project installed. Idempotent: a second run only checks what is there (no
# apt-get update, no pip) unless pyproject.toml changed.
#
# Environment:
#   PYTHON=python3.12             the interpreter for .venv (default: python3)
#   GENTLEGRASP_TORCH_INDEX=URL   install torch from this pip index (--index-url) before the
#                                 project, e.g. PyTorch's CPU-only wheel index; without it pip
#                                 takes torch from the configured indexes, which on PyPI is the
#                                 CUDA build plus ~18 nvidia-* packages (several GB)
#   GENTLEGRASP_WITH_BROWSER=1    also install Debian's Chromium for the viewer's browser test
#                                 (tests/test_viewer_browser.py, driven by Python playwright
#                                 with executable_path; never a downloaded browser).
#                                 scripts/test.sh sets it; scripts/demo.sh does not
#   GENTLEGRASP_SETUP_DRY_RUN=1   print what would be installed and run; change nothing
set -euo pipefail
cd "$(dirname "$0")/.."

DRY="${GENTLEGRASP_SETUP_DRY_RUN:-0}"
say() { echo "[setup] $*"; }
run() {  # run CMD...: run it, or only print it in a dry run
  if [ "$DRY" = "1" ]; then say "would run: $*"; else "$@"; fi
}
installed() {  # installed PKG: PKG is installed (dpkg also knows removed packages; those do not count)
  dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"
}
group_installed() {  # group_installed "A|B": one of the alternatives is installed
  local alt
  IFS='|' read -ra alts <<<"$1"
  for alt in "${alts[@]}"; do installed "$alt" && return 0; done
  return 1
}
pick() {  # pick "A|B": the first alternative apt can install (package names differ by release)
  local alt cand
  IFS='|' read -ra alts <<<"$1"
  for alt in "${alts[@]}"; do
    cand=$(apt-cache policy "$alt" 2>/dev/null | sed -n 's/^ *Candidate: *//p' | head -n1)
    if [ -n "$cand" ] && [ "$cand" != "(none)" ]; then echo "$alt"; return; fi
  done
  echo "${alts[0]}"
}

# System packages; "A|B" = either name (Debian 13 and Ubuntu 24.04 call libglib2.0-0
# libglib2.0-0t64).
groups=(libosmesa6 libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri "libglib2.0-0t64|libglib2.0-0")
if [ "${GENTLEGRASP_WITH_BROWSER:-0}" = "1" ]; then
  groups+=("chromium|chromium-browser")
fi

# Python with venv + ensurepip (Debian ships ensurepip in python3.X-venv, absent on bare images).
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  if ! command -v "$PY" >/dev/null 2>&1; then
    [ "$PY" = "python3" ] || { echo "error: PYTHON=$PY: not found" >&2; exit 2; }
    groups+=(python3 python3-venv)
  elif ! "$PY" -c "import ensurepip, venv" >/dev/null 2>&1; then
    ver=$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
    groups+=("python${ver}-venv|python3-venv")
  fi
fi

need=()
for g in "${groups[@]}"; do
  group_installed "$g" || need+=("$g")
done
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  say "system packages needed: ${need[*]}"
  run $SUDO apt-get update -qq
  pkgs=()
  for g in "${need[@]}"; do pkgs+=("$(pick "$g")"); done
  run $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${pkgs[@]}"
else
  say "system packages: all present"
fi

if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  run "$PY" -m venv .venv
fi
stamp=.venv/.gentlegrasp-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  say "installing gentlegrasp (editable) with test extras"
  run .venv/bin/python -m pip install -q --upgrade pip
  if [ -n "${GENTLEGRASP_TORCH_INDEX:-}" ]; then
    # the project's own torch requirement, from this index only (no CUDA build from PyPI)
    torch_req=$(sed -n 's/^ *"\(torch[<>=!~ ][^"]*\)".*/\1/p' pyproject.toml | head -n1)
    say "torch (${torch_req:-torch}) from GENTLEGRASP_TORCH_INDEX"
    run .venv/bin/python -m pip install -q --index-url "$GENTLEGRASP_TORCH_INDEX" "${torch_req:-torch}"
  fi
  run .venv/bin/python -m pip install -q -e ".[test]"
  run touch "$stamp"
fi
if [ "$DRY" = "1" ]; then
  say "dry run: nothing was changed"
else
  say "ready: .venv/bin/gentlegrasp"
fi

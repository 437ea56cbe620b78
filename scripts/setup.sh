#!/usr/bin/env bash
# Set up everything mem-maniskill needs: Debian packages (when root), a venv with the
# CPU build of torch on machines without a GPU, and the package itself (editable).
# Idempotent; usage: scripts/setup.sh [VENV_DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
venv=${1:-$here/.venv}

if [ "$(id -u)" -eq 0 ]; then
  bash "$here/scripts/setup_system.sh"
else
  bash "$here/scripts/setup_system.sh" || echo "setup: continuing without root; system packages may be missing" >&2
fi

python=${PYTHON:-python3}
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
pip="$venv/bin/python -m pip"
$pip install -q --upgrade pip >/dev/null 2>&1 || true
if ! "$venv/bin/python" -c "import torch" >/dev/null 2>&1; then
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi >/dev/null 2>&1; then
    $pip install -q torch
  else
    # The CPU wheel; a bare `torch` would pull a multi-GB CUDA build.
    $pip install -q torch==2.13.0
  fi
fi
$pip install -q -e "$here[dev]"
echo "setup: ready ($venv)"

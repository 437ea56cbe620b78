#!/usr/bin/env bash
# GPU check of MEM-ShelfNBV-v1 (< 8 min): GPU-sim steps/s at num_envs 1, 16, 64, 256, GPU
# memory, scaling efficiency, and SAC updates on the GPU, as JSON (also to $OUT/device_check.json
# when $OUT is set). Without CUDA it prints a "no CUDA" message and exits 0.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python3
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
out_args=()
if [ -n "${OUT:-}" ]; then out_args=(--out "$OUT/device_check.json"); fi
timeout 470 "$PY" -m mem_maniskill.rl.device_check --timeout 100 "${out_args[@]}" "$@"

#!/usr/bin/env bash
# The main job on an embedded default: the whole service set (simulated scanner -> cutouts ->
# ONNX Runtime -> voting) with the shipped model, printing detections and a latency summary.
# Installs and builds what is missing first. Extra arguments go to `drow demo`
# (e.g. --duration 30).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export ORT_DYLIB_PATH="$PWD/.venv/libonnxruntime.so"
cargo build --locked --bins
exec target/debug/drow demo "$@"

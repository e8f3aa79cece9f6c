#!/usr/bin/env bash
# The project's whole test suite, from a fresh clone: installs what is missing (scripts/setup.sh),
# then runs every Rust test (unit, golden, CLI, multi-process services; benchmarks once each
# in test mode) and the trainer's Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --train --test
export ORT_DYLIB_PATH="$PWD/.venv/libonnxruntime.so"
cargo build --all-targets --locked
cargo test --all-targets --locked
if [ -d tests/python ]; then
  .venv/bin/python -m pytest -q tests/python
fi

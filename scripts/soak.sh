#!/usr/bin/env bash
# The reliability soak (issue 25): the whole service set on the simulated 40 Hz, 1081-beam
# Hokuyo UTM-30LX, real time, with the int8 T=1 model, for N minutes (default 10). Every 10 s it
# prints each process's resident memory, the set's open descriptors and shared memory, and each
# topic's rate, drops and end-to-end latency; it fails if the memory grows by more than 5% after
# the first minute, descriptors leak, latency grows or a service restarts.
#   scripts/soak.sh [--minutes N] [drow soak options]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$PWD/.venv/libonnxruntime.so}"
cargo build --release --locked --workspace --bins
exec target/release/drow soak "$@"

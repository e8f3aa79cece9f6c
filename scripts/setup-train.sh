#!/usr/bin/env bash
# The training stack (PyTorch, ONNX tools) in the project venv: the same as `scripts/setup.sh --train`.
exec "$(dirname "$0")/setup.sh" --train "$@"

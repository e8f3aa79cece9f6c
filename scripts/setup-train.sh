#!/usr/bin/env bash
# Creates (or reuses) the project venv `.venv` at the repository root and installs the
# training dependencies pinned in scripts/requirements-train.txt. Idempotent: a second run
# only checks that everything is installed.
#
#   bash scripts/setup-train.sh            # then: .venv/bin/python scripts/train/train.py ...
#
# Environment: PYTHON (interpreter to build the venv from, default python3),
#              DROW_VENV (venv path, default <repo>/.venv).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
venv="${DROW_VENV:-$repo/.venv}"
requirements="$repo/scripts/requirements-train.txt"

if ! command -v "$python" >/dev/null 2>&1; then
    echo "setup-train: $python not found; install Python 3.10+ or set PYTHON" >&2
    exit 1
fi

if [ ! -x "$venv/bin/python" ]; then
    echo "setup-train: creating venv $venv"
    if ! "$python" -m venv "$venv" 2>/dev/null; then
        # Some Debian pythons ship without the venv module (python3-venv).
        echo "setup-train: '$python -m venv' unavailable, falling back to virtualenv"
        rm -rf "$venv"
        "$python" -m pip install --user --quiet virtualenv
        "$python" -m virtualenv --quiet "$venv"
    fi
fi

stamp="$venv/.requirements-train.sha256"
want="$(sha256sum "$requirements" | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
    && "$venv/bin/python" -c "import torch, numpy, onnx, onnxruntime, onnxscript, pytest" 2>/dev/null; then
    echo "setup-train: $venv is up to date"
    exit 0
fi

echo "setup-train: installing $requirements (torch brings CUDA libraries, ~5 GB, a few minutes)"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet -r "$requirements"
"$venv/bin/python" -c "import torch, numpy, onnx, onnxruntime, onnxscript, pytest; \
print('setup-train: torch', torch.__version__, '| onnxruntime', onnxruntime.__version__, \
'| onnx', onnx.__version__, '| numpy', numpy.__version__)"
echo "$want" > "$stamp"

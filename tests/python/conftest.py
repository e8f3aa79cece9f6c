"""Puts `scripts/train` on the import path and skips the suite, saying why, where the
training environment is not installed (`bash scripts/setup-train.sh`)."""

import os
import sys

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
TRAIN_SCRIPTS = os.path.join(REPO, "scripts", "train")
sys.path.insert(0, TRAIN_SCRIPTS)

for _module in ("numpy", "torch", "onnx", "onnxruntime"):
    try:
        __import__(_module)
    except ImportError:
        pytest.exit(f"tests/python: '{_module}' is not installed; run `bash scripts/setup-train.sh` "
                    f"and use .venv/bin/python -m pytest", returncode=0)

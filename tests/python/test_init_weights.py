"""Fine-tuning's starting point (`train.py --init`): the shipped ONNX models, loaded back into
PyTorch, compute what ONNX Runtime computes; bad sources are refused by name."""

import os

import numpy as np
import pytest
import torch

from drow_train import DrowTrainError
from drow_train.init_weights import freeze_batchnorm, load_source

MODELS = os.path.join(os.path.dirname(__file__), "..", "..", "models")


@pytest.mark.parametrize("name", ["drow3-t1", "drow3-lf-t5"])
def test_a_shipped_onnx_model_loads_back_with_its_own_outputs(name):
    path = os.path.join(MODELS, f"{name}.onnx")
    network, meta = load_source(path, dropout=0.25)
    assert meta["name"] == name and network.fusion == meta["fusion"]
    cutouts = np.load(os.path.join(MODELS, f"{name}.parity-input.npy"))
    probs = np.load(os.path.join(MODELS, f"{name}.parity-probs.npy"))
    votes = np.load(os.path.join(MODELS, f"{name}.parity-votes.npy"))
    network.eval()
    with torch.no_grad():
        logits, got_votes = network(torch.from_numpy(cutouts))
    np.testing.assert_allclose(torch.softmax(logits, -1).numpy(), probs, atol=1e-4)
    np.testing.assert_allclose(got_votes.numpy(), votes, atol=1e-4)
    # Training mode with frozen BatchNorm differs from inference by dropout alone.
    network.train()
    freeze_batchnorm(network)
    for module in network.modules():
        if isinstance(module, torch.nn.Dropout):
            module.eval()
    with torch.no_grad():
        logits, _ = network(torch.from_numpy(cutouts))
    np.testing.assert_allclose(torch.softmax(logits, -1).numpy(), probs, atol=1e-4)


def test_an_int8_model_is_refused_with_its_fp32_name():
    with pytest.raises(DrowTrainError, match=r"int8-qdq model has no trainable weights.*drow3-t1\.onnx"):
        load_source(os.path.join(MODELS, "drow3-t1-int8.onnx"), dropout=0.25)


def test_a_missing_model_is_named(tmp_path):
    missing = str(tmp_path / "nope.onnx")
    with pytest.raises(DrowTrainError, match="nope.onnx: model file not found"):
        load_source(missing, dropout=0.25)


def test_the_adaptation_record_must_be_a_json_object(tmp_path):
    from drow_train.trainer import _read_adaptation

    good = tmp_path / "a.json"
    good.write_text('{"source": "drow3-t1"}')
    assert _read_adaptation(str(good)) == {"source": "drow3-t1"}
    bad = tmp_path / "b.json"
    bad.write_text("[1, 2]")
    with pytest.raises(DrowTrainError, match="b.json: the adaptation record must be a JSON object"):
        _read_adaptation(str(bad))
    with pytest.raises(DrowTrainError, match="c.json: adaptation record not found"):
        _read_adaptation(str(tmp_path / "c.json"))

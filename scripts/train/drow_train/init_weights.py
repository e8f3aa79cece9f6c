"""Starting weights for fine-tuning (`train.py --init`, what `drow adapt` runs): a checkpoint
(`NAME.pt`) or, where there is none (the shipped models come without), the fp32 ONNX model
itself.

The exported graph has every BatchNorm folded into the convolution before it, so an ONNX
initialisation loads the folded weights into the convolutions and makes each BatchNorm the
identity (scale 1, shift 0, mean 0, variance 1 - eps). Fine-tuning then keeps BatchNorm in
inference mode (`freeze_batchnorm`): batch statistics of a few hundred batches of one room
would replace the ones learnt on the whole simulator, and the folded graph has none to start
from anyway. The network computes exactly the source model's function at step 0.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import nn

from . import DrowTrainError
from .metadata import read_metadata
from .model import Drow3

# ONNX initialiser names are the PyTorch parameter names under the export wrapper's `network.`.
_ONNX_PREFIX = "network."


def load_source(path: str, dropout: float) -> tuple[Drow3, dict]:
    """The network and `drow-model/1` metadata of the model to fine-tune: `path` is an fp32
    `.onnx` (its `.pt` beside it is preferred when present) or a `.pt` checkpoint."""
    from .trainer import load_checkpoint  # the trainer imports this module

    if path.endswith(".pt"):
        checkpoint = load_checkpoint(path)
        meta = dict(checkpoint["metadata"])
        network = Drow3(meta["fusion"], int(meta["cutout"]["time_steps"]), dropout, float(meta.get("width", 1.0)))
        network.load_state_dict(checkpoint["state_dict"])
        return network, meta
    meta = read_metadata(path)
    if meta["quantization"] is not None:
        raise DrowTrainError(f"{path}: a {meta['quantization']} model has no trainable weights; "
                             f"fine-tune its fp32 model ({meta['name']}.onnx) instead")
    beside = os.path.splitext(path)[0] + ".pt"
    if os.path.exists(beside):
        network, _ = load_source(beside, dropout)
        return network, meta
    network = Drow3(meta["fusion"], int(meta["cutout"]["time_steps"]), dropout, float(meta["width"]))
    load_folded_onnx(network, path)
    return network, meta


def load_folded_onnx(network: Drow3, path: str) -> None:
    """Loads the weights of the exported (BatchNorm-folded) graph at `path` into `network`."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(path).graph
    weights = {init.name[len(_ONNX_PREFIX):]: numpy_helper.to_array(init)
               for init in graph.initializer if init.name.startswith(_ONNX_PREFIX)}
    state = network.state_dict()
    loaded = set()
    for name, module in network.named_modules():
        if isinstance(module, (nn.Conv2d, nn.Linear)):
            for field in ("weight", "bias"):
                key = f"{name}.{field}"
                if key not in weights:
                    raise DrowTrainError(f"{path}: initialiser '{_ONNX_PREFIX}{key}' is missing: not a DROW3 "
                                         f"export of fusion {network.fusion}, T={network.time_steps}")
                if tuple(weights[key].shape) != tuple(state[key].shape):
                    raise DrowTrainError(f"{path}: initialiser '{_ONNX_PREFIX}{key}' has shape "
                                         f"{list(weights[key].shape)}, the network wants {list(state[key].shape)}")
                state[key] = torch.from_numpy(np.array(weights[key], copy=True))
                loaded.add(key)
        elif isinstance(module, nn.BatchNorm2d):
            state[f"{name}.weight"] = torch.ones_like(state[f"{name}.weight"])
            state[f"{name}.bias"] = torch.zeros_like(state[f"{name}.bias"])
            state[f"{name}.running_mean"] = torch.zeros_like(state[f"{name}.running_mean"])
            state[f"{name}.running_var"] = torch.full_like(state[f"{name}.running_var"], 1.0 - module.eps)
    unused = sorted(set(weights) - loaded)
    if unused:
        raise DrowTrainError(f"{path}: initialisers {unused[:4]} belong to no layer of DROW3 "
                             f"(fusion {network.fusion}, T={network.time_steps})")
    network.load_state_dict(state)


def freeze_batchnorm(network: nn.Module) -> None:
    """Puts every BatchNorm in inference mode (after `network.train()`): fine-tuning learns
    their scale and shift, not new batch statistics."""
    for module in network.modules():
        if isinstance(module, nn.BatchNorm2d):
            module.eval()

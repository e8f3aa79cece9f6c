"""ONNX export of a trained DROW3 network (paper, "Network Architecture") for the Rust
runtime: input `cutouts` float32 [N, T, L], outputs `probs` [N, 4] (softmax in the graph)
and `votes` [N, 2], the `drow` metadata, and parity files beside the model. A DR-SPAAM
network exports its one-scan step instead (`spaam.DrSpaamStep`: `memory` in and out).

Parity files `NAME.parity-{input,probs,votes}.npy` hold 64 cutouts (DR-SPAAM: one scan
sequence [1, H, N, S], its last scan's outputs) and the PyTorch eval-mode outputs on them;
the Rust runtime's equality test reads them (1e-4 for fp32).
"""

from __future__ import annotations

import copy
import logging
import os

import numpy as np
import onnx

from . import DrowTrainError
from .metadata import set_metadata

OPSET = 18
INPUT_NAME = "cutouts"
OUTPUT_NAMES = ("probs", "votes")
PARITY_SAMPLES = 64
FP32_TOLERANCE = 1e-4


def parity_paths(model_path: str) -> dict[str, str]:
    """`NAME.parity-input.npy`, `-probs`, `-votes` beside `NAME.onnx`."""
    base = model_path[:-len(".onnx")] if model_path.endswith(".onnx") else model_path
    return {kind: f"{base}.parity-{kind}.npy" for kind in ("input", "probs", "votes")}


def write_parity(model_path: str, cutouts: np.ndarray, probs: np.ndarray, votes: np.ndarray) -> None:
    """Writes the three parity arrays (float32) beside `model_path`."""
    paths = parity_paths(model_path)
    for kind, array in (("input", cutouts), ("probs", probs), ("votes", votes)):
        np.save(paths[kind], np.ascontiguousarray(array, dtype=np.float32))


def read_parity(model_path: str) -> dict[str, np.ndarray]:
    """The parity arrays beside `model_path`."""
    arrays = {}
    for kind, path in parity_paths(model_path).items():
        try:
            arrays[kind] = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise DrowTrainError(f"{path}: parity file missing (re-export the model)") from None
    return arrays


def parity_deviation(model_path: str, reference_path: str | None = None) -> dict[str, float]:
    """Max absolute difference of ONNX Runtime's outputs on the parity input to the stored
    PyTorch outputs (those beside `reference_path`, default the model's own)."""
    from .evaluate import onnx_predictor

    reference = read_parity(reference_path or model_path)
    probs, votes = onnx_predictor(model_path)(reference["input"])
    return {
        "probs": float(np.abs(probs - reference["probs"]).max()),
        "votes": float(np.abs(votes - reference["votes"]).max()),
    }


def export_fp32(network, meta: dict, model_path: str, parity_input: np.ndarray) -> dict[str, float]:
    """Exports `network` (any device) with `meta` as its `drow` metadata, writes the parity
    files and checks ONNX Runtime against PyTorch; returns the max parity deviations."""
    import torch

    from . import spaam
    from .evaluate import torch_predictor
    from .model import Drow3Inference

    # The exporter warns about every torchvision op it cannot register; DROW uses none.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    cpu_network = copy.deepcopy(network).cpu().eval()
    beams = torch.export.Dim("N")
    if cpu_network.fusion == spaam.FUSION:
        # One scan per call, the memory in and out (`spaam.DrSpaamStep`).
        graph = spaam.DrSpaamStep(cpu_network).eval()
        example = graph.example_inputs(parity_input.shape[2])
        names = (list(spaam.MEMORY_INPUTS), list(OUTPUT_NAMES) + [spaam.MEMORY_OUTPUT])
        dynamic = {"cutouts": {0: beams}, "memory": {0: beams}, "valid": None}
    else:
        graph = Drow3Inference(cpu_network).eval()
        example = (torch.from_numpy(np.ascontiguousarray(parity_input[:8], dtype=np.float32)),)
        names = ([INPUT_NAME], list(OUTPUT_NAMES))
        dynamic = {"cutouts": {0: beams}}
    program = torch.onnx.export(
        graph,
        example,
        input_names=names[0],
        output_names=names[1],
        opset_version=OPSET,
        dynamo=True,
        external_data=False,
        dynamic_shapes=dynamic,
        verbose=False,
    )
    proto = program.model_proto
    proto.producer_name = "drow-train"
    set_metadata(proto, meta)
    onnx.checker.check_model(proto)
    os.makedirs(os.path.dirname(os.path.abspath(model_path)), exist_ok=True)
    onnx.save(proto, model_path)

    probs, votes = torch_predictor(cpu_network)(parity_input)
    write_parity(model_path, parity_input, probs, votes)
    deviation = parity_deviation(model_path)
    worst = max(deviation.values())
    if worst > FP32_TOLERANCE:
        raise DrowTrainError(
            f"{model_path}: ONNX Runtime differs from PyTorch by {worst:.2e} (> {FP32_TOLERANCE}) on the parity input"
        )
    return deviation

"""ONNX export of a trained DROW3 network (paper, "Network Architecture") for the Rust
runtime: input `cutouts` float32 [N, T, L], outputs `probs` [N, 4] (softmax in the graph)
and `votes` [N, 2], the `drow` metadata, and parity files beside the model. A DR-SPAAM
network exports its one-scan step instead (`spaam.DrSpaamStep`: `memory` in and out).

A late- or mid-fusion network's sum over time is rewritten after the export (`time_major_sum`):
the batch is read time-major and summed as Split + Sum, which ONNX Runtime's int8 NHWC pipeline
carries (the 5-D Reshape + ReduceSum that PyTorch exports sends the int8 pool before it out to a
slow NCHW kernel: 35% of `drow3-lf-t5-int8`'s time).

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
from onnx import helper, numpy_helper

from . import DrowTrainError
from .metadata import set_metadata

OPSET = 18
INPUT_NAME = "cutouts"
OUTPUT_NAMES = ("probs", "votes")
PARITY_SAMPLES = 64
FP32_TOLERANCE = 1e-4
TIME_MAJOR_INPUT = "cutouts_time_major"
# Fusions whose network sums features over time (`drow_train.model.TIED_STAGES`).
SUMMED_FUSIONS = ("mid", "late")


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


def time_major_sum(model: onnx.ModelProto, time_steps: int, where: str) -> onnx.ModelProto:
    """Rewrites (in place, and returns) an exported late/mid-fusion graph, fp32 or int8 QDQ, so
    that its sum over time runs as Transpose(cutouts to [T, N, L]) ... Split(axis 0, T chunks) ->
    Sum instead of ... Reshape([-1, T, ...]) -> ReduceSum(axis 1). Same arithmetic, same
    outputs. Done on the graph because no spelling of the PyTorch forward exports to Split +
    Sum with a dynamic batch (torch.chunk fixes N; slices export as computed Slices and Adds,
    which ONNX Runtime's NHWC rewrite does not carry either). DrowTrainError naming `where` for a
    graph not of that form (already rewritten, or no sum over time)."""
    graph = model.graph
    constants = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    producer = {o: n for n in graph.node for o in n.output}
    sums = [n for n in graph.node if n.op_type == "ReduceSum"]
    if len(sums) != 1:
        raise DrowTrainError(f"{where}: expected one ReduceSum (the sum over time), found {len(sums)}")
    reduce = sums[0]
    reshape = reduce
    while reshape.op_type in ("ReduceSum", "QuantizeLinear", "DequantizeLinear"):
        reshape = producer.get(reshape.input[0])
        if reshape is None:
            break
    axes = constants.get(reduce.input[1]) if len(reduce.input) > 1 else None
    shape = constants.get(reshape.input[1]) if reshape is not None and reshape.op_type == "Reshape" else None
    if axes is None or list(axes) != [1] or shape is None or list(shape[:2]) != [-1, time_steps]:
        raise DrowTrainError(f"{where}: the sum over time is not Reshape([-1, {time_steps}, ...]) -> ReduceSum(axis 1)")
    # The batch [N*T] is N-major (beam n's scans at n*T + t) because the first Reshape flattens
    # [N, T, L] with -1; read through [T, N, L] it is T-major, scan t's beams at t*N + n.
    samples = next(i for i in graph.input if i.name == INPUT_NAME).type.tensor_type.shape.dim[2].dim_value
    for node in graph.node:
        if INPUT_NAME in node.input:
            target = constants.get(node.input[1]) if node.op_type == "Reshape" else None
            if target is None or target[0] != -1 or int(np.prod(target[1:])) != samples:
                raise DrowTrainError(f"{where}: the cutouts feed a {node.op_type} the time-major batch cannot go through")
            node.input[list(node.input).index(INPUT_NAME)] = TIME_MAJOR_INPUT
    graph.node.insert(0, helper.make_node("Transpose", [INPUT_NAME], [TIME_MAJOR_INPUT], perm=[1, 0, 2],
                                          name="time_major"))
    parts = [f"time_step_{t}" for t in range(time_steps)]
    at = list(graph.node).index(reduce)
    graph.node.insert(at, helper.make_node("Split", [reshape.input[0]], parts, axis=0, num_outputs=time_steps,
                                           name="split_time"))
    graph.node.insert(at + 1, helper.make_node("Sum", parts, [reduce.output[0]], name="sum_time"))
    graph.node.remove(reduce)
    _drop_dead_nodes(graph)
    onnx.checker.check_model(model)
    return model


def _drop_dead_nodes(graph: onnx.GraphProto) -> None:
    """Removes the nodes (and initializers) that no longer feed an output."""
    while True:
        used = {i for n in graph.node for i in n.input} | {o.name for o in graph.output}
        dead = [n for n in graph.node if not any(o in used for o in n.output)]
        if not dead:
            break
        for node in dead:
            graph.node.remove(node)
    unused = [i for i in graph.initializer if i.name not in used]
    for initializer in unused:
        graph.initializer.remove(initializer)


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
    if meta["fusion"] in SUMMED_FUSIONS:
        time_major_sum(proto, int(meta["cutout"]["time_steps"]), model_path)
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

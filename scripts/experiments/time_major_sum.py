"""Issue 22 experiment, not the exporter: rewrites a late- or mid-fusion ONNX model so that its sum
over time runs as a time-major batch -> Split(axis 0) -> Sum instead of Reshape(5-D) -> ReduceSum.
The arithmetic is the same (outputs identical); ONNX Runtime's NHWC rewrite can carry Split and Sum
but not the 5-D Reshape, so the int8 MaxPool before the sum stays in the NHWC int8 pipeline instead
of running as a slow uint8 NCHW kernel. This script measured what that gains (README, "Early and
mid fusion"); the fix belongs in the exporter (drow_train.onnx_export), as a pass like this one,
since the spellings tried in the PyTorch forward did not export to Split + Sum.

    .venv/bin/python scripts/experiments/time_major_sum.py IN.onnx OUT.onnx
"""

import json
import sys

import onnx
from onnx import helper


def rewrite(model: onnx.ModelProto) -> onnx.ModelProto:
    """The model with its sum over time as Split + Sum; ValueError for a model without one."""
    graph = model.graph
    meta = json.loads({p.key: p.value for p in model.metadata_props}["drow"])
    if meta["fusion"] not in ("mid", "late"):
        raise ValueError(f"fusion '{meta['fusion']}' has no sum over time")
    time_steps = meta["cutout"]["time_steps"]
    producer = {o: n for n in graph.node for o in n.output}
    # The network reads its cutouts [N, T, L] transposed, [T, N, L]: the batch is time-major.
    for node in graph.node:
        node.input[:] = ["cutouts_time_major" if i == "cutouts" else i for i in node.input]
    graph.node.insert(0, helper.make_node("Transpose", ["cutouts"], ["cutouts_time_major"], perm=[1, 0, 2],
                                          name="time_major"))
    # ReduceSum <- (Q/DQ) <- Reshape(5-D) <- features becomes Sum(Split(features, T chunks of the batch)).
    reduce = next(n for n in graph.node if n.op_type == "ReduceSum")
    node = reduce
    while node.op_type != "Reshape":
        node = producer[node.input[0]]
    parts = [f"time_step_{t}" for t in range(time_steps)]
    at = list(graph.node).index(reduce)
    graph.node.insert(at, helper.make_node("Split", [node.input[0]], parts, axis=0, num_outputs=time_steps,
                                           name="split_time"))
    graph.node.insert(at + 1, helper.make_node("Sum", parts, [reduce.output[0]], name="sum_time"))
    graph.node.remove(reduce)
    while True:  # drop what no longer feeds an output
        used = {i for n in graph.node for i in n.input} | {o.name for o in graph.output}
        dead = [n for n in graph.node if not any(o in used for o in n.output)]
        if not dead:
            break
        for n in dead:
            graph.node.remove(n)
    onnx.checker.check_model(model)
    return model


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: time_major_sum.py IN.onnx OUT.onnx")
    try:
        rewritten = rewrite(onnx.load(sys.argv[1]))
    except ValueError as err:
        sys.exit(f"{sys.argv[1]}: {err}")
    onnx.save(rewritten, sys.argv[2])
    print(sys.argv[2])

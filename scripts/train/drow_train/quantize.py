"""int8 static quantisation of an exported DROW3 model (ONNX Runtime, QDQ format,
per-channel weights), calibrated on training cutouts, and its comparison with fp32. A DR-SPAAM
step is calibrated on whole scan sequences, each scan fed with the memory the fp32 model built
from the scans before it (what the step sees live); its attention (similarities, softmax, the
weighted memory) stays in float like the heads.

Only the convolutional trunk is quantised: the two small heads (Gemm) and the softmax stay
in float, as they cost nothing and int8 steps on votes (metres) and probabilities (the
voting thresholds) would show directly in the detections. Needs no PyTorch.

Activation ranges are the 0.01st to 99.99th percentiles of the calibration activations, not
their extremes: a few outliers stretched the min-max ranges so far that `drow3-lf-t5-int8`
lost 3.9 points of cutout-level person AP against fp32 on the validation cutouts (95.9 ->
92.0); with the percentile ranges 0.1 (95.8), for one draw of the calibration cutouts: other
draws moved its test-split person AUC by up to 1.8 points (README, "int8 at fp32's figures"). Weights are quantised to 7 bits (`reduce_range`): on x86 CPUs without VNNI, ONNX Runtime's
int8 convolutions add pairs of u8 x s8 products in 16 bits (VPMADDUBSW), which saturates with
8-bit weights. Measured on such a CPU (AVX-512, no VNNI), the 8-bit `drow3-lf-t5-int8` was off
the PyTorch fp32 probabilities by up to 0.92 (0.41 on a VNNI CPU); with 7-bit weights 0.20.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np
import onnx
from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from . import DrowTrainError
from .metadata import get_metadata, set_metadata
from .onnx_export import INPUT_NAME, parity_deviation, parity_paths

QUANTIZATION = "int8-qdq"
# Trunk operators quantised; LeakyRelu and MaxPool take int8 in and out, so ONNX Runtime
# runs the whole trunk as QLinear kernels without float round trips.
QUANTIZED_OPS = ["Conv", "LeakyRelu", "MaxPool", "Reshape", "ReduceSum"]
CALIBRATION_BATCH = 64
# Share of the calibration activations kept inside the range at each end (the rest saturate);
# measured with the default 1024 calibration cutouts (a range is that count's percentile).
CALIBRATION_PERCENTILE = 99.99


def int8_path(fp32_path: str) -> str:
    """`NAME-int8.onnx` beside `NAME.onnx`."""
    base = fp32_path[:-len(".onnx")] if fp32_path.endswith(".onnx") else fp32_path
    return f"{base}-int8.onnx"


class _CalibrationReader(CalibrationDataReader):
    """Feeds calibration input feeds to ONNX Runtime's calibrator."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]):
        self._feeds = feeds
        self._next = 0

    def get_next(self):
        """The next input feed, None when done."""
        if self._next >= len(self._feeds):
            return None
        self._next += 1
        return self._feeds[self._next - 1]

    def rewind(self):
        """Starts over (the calibrator may read twice)."""
        self._next = 0


def quantize_model(fp32_path: str, calibration: np.ndarray, output_path: str | None = None) -> str:
    """Writes the int8 QDQ model (metadata copied, `quantization` = "int8-qdq") and parity
    files holding the fp32 model's PyTorch reference outputs; returns its path."""
    if calibration.shape[0] == 0:
        raise DrowTrainError(f"{fp32_path}: no calibration cutouts for int8 quantisation")
    output_path = output_path or int8_path(fp32_path)
    meta = get_metadata(onnx.load(fp32_path), fp32_path)
    reader = _CalibrationReader(_calibration_feeds(fp32_path, meta, calibration))
    with tempfile.TemporaryDirectory(prefix="drow-quant-") as scratch:
        prepared = os.path.join(scratch, "prepared.onnx")
        quant_pre_process(fp32_path, prepared, skip_symbolic_shape=False)
        quantize_static(
            prepared,
            output_path,
            reader,
            quant_format=QuantFormat.QDQ,
            op_types_to_quantize=QUANTIZED_OPS,
            per_channel=True,
            reduce_range=True,
            activation_type=QuantType.QInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.Percentile,
            extra_options={"ActivationSymmetric": False, "WeightSymmetric": True,
                           "CalibPercentile": CALIBRATION_PERCENTILE},
        )
    quantized = onnx.load(output_path)
    _drop_unused_opsets(quantized)
    meta = dict(meta, quantization=QUANTIZATION)
    set_metadata(quantized, meta)
    quantized.producer_name = "drow-train"
    onnx.save(quantized, output_path)

    for kind, path in parity_paths(output_path).items():
        shutil.copyfile(parity_paths(fp32_path)[kind], path)
    return output_path


def calibration_used(calibration: np.ndarray) -> int:
    """How many rows of `calibration` are fed: every scan sequence [M, H, N, S] (a DR-SPAAM
    model's, fed scan by scan), and of cutouts [M, T, S] whole batches only, since ONNX Runtime's
    percentile calibrator stacks the batches' activations into one array (the remainder, fewer
    than a batch, is left out; fewer than a batch in all go as one batch)."""
    count = calibration.shape[0]
    if calibration.ndim == 4 or count <= CALIBRATION_BATCH:
        return count
    return count - count % CALIBRATION_BATCH


def _calibration_feeds(fp32_path: str, meta: dict, calibration: np.ndarray) -> list[dict[str, np.ndarray]]:
    """Input feeds of the calibration data: batches of cutouts [M, T, S], or for a model with a
    memory (DR-SPAAM) every scan of the sequences [M, H, N, S] with the fp32 model's memory."""
    samples = int(meta["cutout"]["samples"])
    if "memory" not in meta:
        expected = (int(meta["cutout"]["time_steps"]), samples)
        if tuple(calibration.shape[1:]) != expected:
            raise DrowTrainError(
                f"{fp32_path}: calibration cutouts have shape {tuple(calibration.shape[1:])}, the model takes {expected}"
            )
        used = calibration_used(calibration)
        batch = min(CALIBRATION_BATCH, used)
        return [{INPUT_NAME: np.ascontiguousarray(calibration[i:i + batch], dtype=np.float32)}
                for i in range(0, used, batch)]
    if calibration.ndim != 4 or calibration.shape[-1] != samples:
        raise DrowTrainError(f"{fp32_path}: calibration for a DR-SPAAM model must be scan sequences [M, H, N, {samples}], "
                             f"got shape {tuple(calibration.shape)}")
    import onnxruntime as ort

    from .spaam import MEMORY_INPUTS, MEMORY_OUTPUT

    session = ort.InferenceSession(fp32_path, providers=["CPUExecutionProvider"])
    channels, length = int(meta["memory"]["channels"]), int(meta["memory"]["samples"])
    feeds = []
    for sequence in np.asarray(calibration, dtype=np.float32):
        memory = np.zeros((sequence.shape[1], channels, 1, length), np.float32)
        for index, scan in enumerate(sequence):
            feed = dict(zip(MEMORY_INPUTS, (np.ascontiguousarray(scan[:, None, :]), memory,
                                            np.full(1, float(index > 0), np.float32))))
            feeds.append(feed)
            memory = session.run([MEMORY_OUTPUT], feed)[0]
    return feeds


def _drop_unused_opsets(model: onnx.ModelProto) -> None:
    """The pre-processing optimiser declares every domain ONNX Runtime knows; keep only the
    ones nodes use, so the model loads in runtimes that lack the training domains."""
    used = {node.domain for node in model.graph.node} | {""}
    kept = [opset for opset in model.opset_import if opset.domain in used]
    del model.opset_import[:]
    model.opset_import.extend(kept)


def update_metrics(model_path: str, metrics: dict) -> None:
    """Replaces the `metrics` of a model's `drow` metadata, keeping the record of a voting
    tuning (a re-quantised model keeps the voting it was tuned with)."""
    model = onnx.load(model_path)
    meta = get_metadata(model, model_path)
    tuning = meta.get("metrics", {}).get("voting_tuning")
    meta["metrics"] = dict(metrics, voting_tuning=tuning) if tuning is not None else metrics
    set_metadata(model, meta)
    onnx.save(model, model_path)


def int8_parity(int8_model: str, fp32_model: str) -> dict[str, float]:
    """Max deviation of the int8 model from the fp32 PyTorch references."""
    return parity_deviation(int8_model, fp32_model)

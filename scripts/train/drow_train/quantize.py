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
92.0); with the percentile ranges 0.1 (95.8). A percentile of one draw of 1024 cutouts still
depends on the draw (ranges moved by up to a tenth over ten draws, and the test-split person
AUC with them, 73.6 to 75.4 against fp32's 75.7), so each range is the median over
CALIBRATION_DRAWS draws, which narrows that spread without removing it (one tensor, the first
convolution's output, makes most of the int8 model's distance from fp32: twice as far when its
range ends above about 6.97 as below; README, "int8 at fp32's figures").

Weights are quantised to 7 bits (`reduce_range`): on x86 CPUs without VNNI, ONNX Runtime's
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
from onnxruntime.quantization.calibrate import TensorData, TensorsData, load_tensors_data, save_tensors_data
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
# measured with the default 1024 calibration cutouts per draw (a range is that count's percentile).
CALIBRATION_PERCENTILE = 99.99
# Calibration draws whose ranges are combined (their median per tensor), each of the calibration
# count. Over `drow3-lf-t5-int8`'s test-split person AUC (fp32 75.7): one draw 73.6-75.4 (4 of
# 10 draws within 1 point), medians of five draws 74.8-75.6 (5 of 5), of ten 74.2-75.9 (2 of 3):
# the median narrows the spread, it does not remove it (README, "int8 at fp32's figures").
CALIBRATION_DRAWS = 5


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


def quantize_model(fp32_path: str, calibration: np.ndarray, output_path: str | None = None,
                   draws: int = CALIBRATION_DRAWS) -> str:
    """Writes the int8 QDQ model (metadata copied, `quantization` = "int8-qdq") and parity
    files holding the fp32 model's PyTorch reference outputs; returns its path. `calibration`
    is split into `draws` interleaved parts (at most one per row); each tensor's range is the
    median of the parts' ranges."""
    if calibration.shape[0] == 0:
        raise DrowTrainError(f"{fp32_path}: no calibration cutouts for int8 quantisation")
    if draws < 1:
        raise DrowTrainError(f"{fp32_path}: calibration draws must be >= 1, got {draws}")
    output_path = output_path or int8_path(fp32_path)
    meta = get_metadata(onnx.load(fp32_path), fp32_path)
    parts = calibration_parts(calibration, draws)
    with tempfile.TemporaryDirectory(prefix="drow-quant-") as scratch:
        prepared = os.path.join(scratch, "prepared.onnx")
        quant_pre_process(fp32_path, prepared, skip_symbolic_shape=False)
        ranges = []
        for index, part in enumerate(parts):
            # ONNX Runtime's calibrator measures one part; its ranges land in the cache file
            # (the throwaway model of each part is the price of using only its public API).
            cache = os.path.join(scratch, f"ranges-{index}.json")
            _quantize(prepared, os.path.join(scratch, "part.onnx"), fp32_path, meta, part, cache)
            ranges.append(load_tensors_data(cache))
        merged = os.path.join(scratch, "ranges-median.json")
        save_tensors_data(median_ranges(ranges), merged)
        _quantize(prepared, output_path, fp32_path, meta, None, merged)
    quantized = onnx.load(output_path)
    _drop_unused_opsets(quantized)
    meta = dict(meta, quantization=QUANTIZATION)
    set_metadata(quantized, meta)
    quantized.producer_name = "drow-train"
    onnx.save(quantized, output_path)

    for kind, path in parity_paths(output_path).items():
        shutil.copyfile(parity_paths(fp32_path)[kind], path)
    return output_path


def _quantize(prepared: str, output_path: str, fp32_path: str, meta: dict, calibration: np.ndarray | None,
              cache: str) -> None:
    """ONNX Runtime's static quantisation of the pre-processed model: its ranges measured on
    `calibration` and written to the `cache` file, or (`calibration` None) read from there."""
    quantize_static(
        prepared,
        output_path,
        None if calibration is None else _CalibrationReader(_calibration_feeds(fp32_path, meta, calibration)),
        quant_format=QuantFormat.QDQ,
        op_types_to_quantize=QUANTIZED_OPS,
        per_channel=True,
        reduce_range=True,
        activation_type=QuantType.QInt8,
        weight_type=QuantType.QInt8,
        calibrate_method=CalibrationMethod.Percentile,
        calibration_cache_path=cache,
        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True,
                       "CalibPercentile": CALIBRATION_PERCENTILE},
    )


def calibration_parts(calibration: np.ndarray, draws: int) -> list[np.ndarray]:
    """`calibration` as `draws` interleaved parts (fewer where it has fewer rows): rows k,
    k + draws, ...; the rows of a uniform draw come sorted by shard, so every part spans all of
    them, as a draw of its own would."""
    count = min(draws, calibration.shape[0])
    return [calibration[index::count] for index in range(count)]


def median_ranges(ranges: list[TensorsData]) -> TensorsData:
    """Per tensor, the median of the parts' lowest and of their highest values."""
    first = ranges[0]
    merged = {}
    for name in first.keys():
        lowest, highest = (np.median([np.asarray(r[name].range_value[end], np.float32) for r in ranges], axis=0)
                           for end in (0, 1))
        merged[name] = TensorData(lowest=np.asarray(lowest, np.float32), highest=np.asarray(highest, np.float32))
    return TensorsData(first.calibration_method, merged)


def calibration_used(calibration: np.ndarray, draws: int = CALIBRATION_DRAWS) -> int:
    """How many rows of `calibration` are fed, over its `draws` parts."""
    return sum(_part_used(part) for part in calibration_parts(calibration, draws))


def _part_used(calibration: np.ndarray) -> int:
    """How many rows of one calibration part are fed: every scan sequence [M, H, N, S] (a DR-SPAAM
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
        used = _part_used(calibration)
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

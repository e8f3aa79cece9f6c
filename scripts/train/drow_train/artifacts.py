"""The model files a training run delivers: fp32 ONNX with parity files, the int8 QDQ
variant with its own parity files, and the fp32/int8 comparison on validation cutouts,
stored in both models' metadata `metrics`."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from . import DrowTrainError, evaluate
from .onnx_export import PARITY_SAMPLES, export_fp32
from .quantize import CALIBRATION_DRAWS, CALIBRATION_PERCENTILE, calibration_parts, calibration_used, int8_parity, quantize_model, update_metrics
from .shards import CLASSES, Pool, Shard, is_scan_layout, load_shards, same_cutout, split_data, subsampled_cutouts

# Parity samples per foreground class, so the equality test exercises every head output.
_PARITY_PER_CLASS = 12


def pick_parity_input(shards: Sequence[Shard], rng: np.random.Generator) -> np.ndarray:
    """64 real cutouts: up to 12 of each foreground class, the rest background."""
    pool = Pool(shards)
    if len(pool) == 0:
        raise DrowTrainError("no cutouts to draw parity samples from")
    rows = []
    for index in range(1, len(CLASSES)):
        members = np.flatnonzero(pool.classes == index)
        rows.extend(rng.choice(members, min(_PARITY_PER_CLASS, members.size), replace=False))
    rest = np.setdiff1d(np.arange(len(pool)), rows)
    need = PARITY_SAMPLES - len(rows)
    rows.extend(rng.choice(rest if rest.size else np.arange(len(pool)), need, replace=rest.size < need))
    return pool.gather(np.asarray(rows))[0]


def pick_parity(shards: Sequence[Shard], rng: np.random.Generator) -> np.ndarray:
    """The parity input of the shards' layout: 64 cutouts, or one scan sequence."""
    return (pick_parity_scan if is_scan_layout(shards) else pick_parity_input)(shards, rng)


def pick_parity_scan(shards: Sequence[Shard], rng: np.random.Generator) -> np.ndarray:
    """One scan sequence [1, H, N, S] of the scan layout for DR-SPAAM's parity files: of the
    shards of the first one's beam count, the one whose frame has the most foreground classes
    (then the most foreground beams), so the equality test exercises every head output."""
    candidates = [s for s in shards if s.count and s.classes.shape[1:] == shards[0].classes.shape[1:]]
    if not candidates:
        raise DrowTrainError("no scans to draw the parity sequence from")
    best, key = None, None
    for shard in candidates:
        classes = np.asarray(shard.classes)
        kinds = np.array([np.unique(row[row != 0]).size for row in classes])
        foreground = (classes != 0).sum(axis=1)
        row = int(np.lexsort((rng.random(classes.shape[0]), foreground, kinds))[-1])
        if key is None or (kinds[row], foreground[row]) > key:
            best, key = (shard, row), (kinds[row], foreground[row])
    shard, row = best
    return np.array(shard.cutouts[row][None], dtype=np.float32)


def pick_calibration(shards: Sequence[Shard], count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` training cutouts drawn uniformly, i.e. with the class mix of real scans; of the
    scan layout, enough whole scan sequences (of the first shard's beam count) for about
    `count` cutouts in their last scans."""
    if is_scan_layout(shards):
        beams = shards[0].classes.shape[1]
        same = [s for s in shards if s.count and s.classes.shape[1] == beams]
        picks = [(s, row) for s in same for row in range(s.count)]
        chosen = rng.choice(len(picks), min(len(picks), max(1, -(-count // beams))), replace=False)
        return np.stack([np.asarray(picks[i][0].cutouts[picks[i][1]], np.float32) for i in np.sort(chosen)])
    pool = Pool(shards)
    rows = rng.choice(len(pool), min(count, len(pool)), replace=False)
    return pool.gather(np.sort(rows))[0]


def quantize_and_compare(fp32_path: str, calibration: np.ndarray, val_shards: Sequence[Shard],
                         draws: int = CALIBRATION_DRAWS) -> dict:
    """Writes `NAME-int8.onnx` (its ranges the medians over `draws` parts of `calibration`) and
    compares it with fp32 (ONNX Runtime, both) on `val_shards`."""
    path = quantize_model(fp32_path, calibration, draws=draws)
    deviation = int8_parity(path, fp32_path)
    result = {"path": path, "parity_max_abs_deviation": deviation}
    metrics = {"calibration_samples": calibration_used(calibration, draws),
               "calibration_draws": len(calibration_parts(calibration, draws)),
               "calibration_percentile": CALIBRATION_PERCENTILE, "parity_max_abs_deviation": deviation}
    if val_shards:
        fp32 = evaluate.evaluate(evaluate.onnx_predictor(fp32_path), val_shards)
        int8 = evaluate.evaluate(evaluate.onnx_predictor(path), val_shards)
        print(f"[int8] fp32 ONNX: {evaluate.summary(fp32)}", flush=True)
        print(f"[int8] int8 ONNX: {evaluate.summary(int8)}", flush=True)
        metrics.update({"val": int8["all"], "val_per_profile": int8["per_profile"], "fp32_val": fp32["all"]})
        result.update({"fp32_val": fp32, "int8_val": int8})
    print(f"[int8] {os.path.basename(path)}: max deviation from PyTorch fp32 "
          f"probs {deviation['probs']:.4f}, votes {deviation['votes']:.4f} m", flush=True)
    update_metrics(path, metrics)
    result["metrics"] = metrics
    return result


def export_models(
    network,
    meta: dict,
    out_dir: str,
    parity_input: np.ndarray,
    calibration: np.ndarray | None,
    val_shards: Sequence[Shard],
    draws: int = CALIBRATION_DRAWS,
) -> dict:
    """Exports fp32 (and int8 unless `calibration` is None, calibrated on `draws` parts of it)
    as `out_dir/NAME[-int8].onnx`."""
    fp32_path = os.path.join(out_dir, f"{meta['name']}.onnx")
    deviation = export_fp32(network, meta, fp32_path, parity_input)
    print(f"[export] {fp32_path}: ONNX Runtime vs PyTorch max deviation "
          f"probs {deviation['probs']:.2e}, votes {deviation['votes']:.2e}", flush=True)
    result = {"fp32": {"path": fp32_path, "parity_max_abs_deviation": deviation}}
    if calibration is not None:
        result["int8"] = quantize_and_compare(fp32_path, calibration, val_shards, draws)
    return result


def shards_for_model(shards_dir: str, val_dir: str | None, val_fraction: float, cutout: dict, model: str,
                     val_max: int = 0, memory: bool = False):
    """(training, validation) shards for re-export or quantisation of `model`, whose
    metadata `cutout` the shards must match, and whose layout (whole scans for a model with a
    `memory`, DR-SPAAM) they must have."""
    train_set = load_shards(shards_dir)
    if not same_cutout(train_set.cutout, cutout):
        raise DrowTrainError(f"{shards_dir}: cutout parameters {train_set.cutout} differ from {model}'s {cutout}")
    if memory != (train_set.scan_history > 0):
        want = "whole scans (`drow dataset export --scan-history`)" if memory else "single beams"
        raise DrowTrainError(f"{shards_dir}: {model} trains on {want}, these shards hold the other layout")
    val_set = load_shards(val_dir) if val_dir else None
    train, val, _ = split_data(train_set, val_set, val_fraction)
    return train, subsampled_cutouts(val, val_max)

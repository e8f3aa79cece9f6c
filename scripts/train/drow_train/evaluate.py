"""Per-cutout evaluation of a trained network: accuracy per class and the vote error
(Euclidean distance of predicted to true window-frame offset on foreground cutouts), over
all shards and per sensor profile. Detection-level evaluation (AP after joint voting) is the
Rust `drow eval`; this is the trainer's sanity check and the fp32/int8 comparison.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from .shards import CLASSES, Shard, is_scan_layout

# Cutouts per forward pass at evaluation, and scan sequences of the scan layout.
EVAL_BATCH, EVAL_SCANS = 1024, 4

Predictor = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def torch_predictor(network, device: str = "cpu") -> Predictor:
    """Eval-mode PyTorch predictions: (softmax probs [N, 4], votes [N, 2]) as numpy."""
    import torch

    network.eval()

    def predict(cutouts: np.ndarray):
        with torch.no_grad():
            logits, votes = network(torch.from_numpy(np.array(cutouts, dtype=np.float32)).to(device))
            return torch.softmax(logits, dim=-1).cpu().numpy(), votes.cpu().numpy()

    return predict


def onnx_predictor(path: str, threads: int | None = None) -> Predictor:
    """ONNX Runtime (CPU) predictions of the exported graph. A graph with a `memory` input
    (DR-SPAAM, `spaam.DrSpaamStep`) takes scan sequences [M, T, N, S] and runs them one scan at
    a time, feeding its memory back, as the Rust runtime does."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    if threads:
        options.intra_op_num_threads = threads
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    inputs = {i.name: i.shape for i in session.get_inputs()}
    if "memory" in inputs:
        # Imported here: the module defines the PyTorch network, and quantising or scoring a
        # model without a memory needs no PyTorch (quantize.py on a runtime-only install).
        from .spaam import MEMORY_INPUTS, MEMORY_OUTPUT, run_steps

        _, channels, _, length = inputs["memory"]

        def step(cutouts, memory, valid):
            return session.run(["probs", "votes", MEMORY_OUTPUT], dict(zip(MEMORY_INPUTS, (cutouts, memory, valid))))

        return lambda scans: run_steps(step, scans, (int(channels), int(length)))

    def predict(cutouts: np.ndarray):
        probs, votes = session.run(["probs", "votes"], {"cutouts": np.ascontiguousarray(cutouts, dtype=np.float32)})
        return probs, votes

    return predict


def predict_all(predict: Predictor, cutouts: np.ndarray, batch: int = EVAL_BATCH) -> tuple[np.ndarray, np.ndarray]:
    """Predictions over an array of any size, in batches of `batch` rows."""
    probs, votes = [], []
    for start in range(0, cutouts.shape[0], batch):
        p, v = predict(np.asarray(cutouts[start:start + batch]))
        probs.append(p)
        votes.append(v)
    if not probs:
        return _EMPTY[0], _EMPTY[1]
    return np.concatenate(probs), np.concatenate(votes)


def score(probs: np.ndarray, votes: np.ndarray, classes: np.ndarray, offsets: np.ndarray) -> dict:
    """Accuracy (overall, per class, class-balanced) and mean vote error in metres."""
    classes = np.asarray(classes, dtype=np.int64)
    predicted = probs.argmax(axis=1) if len(probs) else np.zeros(0, np.int64)
    errors = np.linalg.norm(votes - np.asarray(offsets, dtype=np.float32), axis=1)
    per_class, recalls = {}, []
    for index, name in enumerate(CLASSES):
        rows = classes == index
        count = int(rows.sum())
        entry = {"samples": count, "accuracy": float((predicted[rows] == index).mean()) if count else None}
        if index != 0:
            entry["vote_error_m"] = float(errors[rows].mean()) if count else None
        if count:
            recalls.append(entry["accuracy"])
        per_class[name] = entry
    foreground = classes != 0
    return {
        "samples": int(classes.shape[0]),
        "accuracy": float((predicted == classes).mean()) if len(classes) else None,
        "balanced_accuracy": float(np.mean(recalls)) if recalls else None,
        "vote_error_m": float(errors[foreground].mean()) if foreground.any() else None,
        "per_class": per_class,
    }


def evaluate(predict: Predictor, shards: Sequence[Shard]) -> dict:
    """`score` over all shards (`all`) and per sensor profile (`per_profile`); rows of the
    scan layout are scored per beam."""
    # A scan-layout row holds a whole scan sequence (H x N cutouts): a few per call.
    batch = EVAL_SCANS if is_scan_layout(shards) else EVAL_BATCH
    columns: dict[str, list[list[np.ndarray]]] = {}  # profile -> [probs, votes, classes, offsets] parts
    for shard in shards:
        probs, votes = predict_all(predict, shard.cutouts, batch)
        parts = columns.setdefault(shard.profile, [[], [], [], []])
        truth = (np.asarray(shard.classes).reshape(-1), np.asarray(shard.offsets).reshape(-1, 2))
        for part, values in zip(parts, (probs, votes) + truth):
            part.append(values)
    per_profile = {profile: [np.concatenate(part) for part in parts] for profile, parts in columns.items()}
    everything = [np.concatenate([arrays[i] for arrays in per_profile.values()]) if per_profile else empty
                  for i, empty in enumerate(_EMPTY)]
    return {"all": score(*everything),
            "per_profile": {profile: score(*arrays) for profile, arrays in per_profile.items()}}


_EMPTY = (np.zeros((0, len(CLASSES)), np.float32), np.zeros((0, 2), np.float32),
          np.zeros(0, np.int64), np.zeros((0, 2), np.float32))


def summary(result: dict) -> str:
    """One line: accuracy, balanced accuracy, per-class accuracy, vote error."""
    overall = result["all"]

    def pct(value):
        return "n/a" if value is None else f"{100 * value:.1f}%"

    classes = " ".join(f"{name[:2]}={pct(entry['accuracy'])}" for name, entry in overall["per_class"].items())
    error = overall["vote_error_m"]
    error_text = "n/a" if error is None else f"{error:.3f} m"
    return (f"{overall['samples']} cutouts: accuracy {pct(overall['accuracy'])}, "
            f"balanced {pct(overall['balanced_accuracy'])} ({classes}), vote error {error_text}")

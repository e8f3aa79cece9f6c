"""Training shards (`drow-shards/1`): the cutouts and vote targets written by the Rust
`drow dataset export` ("DROW Baseline", "Temporal cutouts" and "Voting" targets of the paper).

A shard directory holds `manifest.json` and, per shard, three `.npy` arrays:
`cutouts` float32 (M, T, samples) in [-1, 1], `classes` int64 (M,) in 0..3 and `offsets`
float32 (M, 2), the window-frame (dx, dy) of the object centre in metres. Everything is
validated on load, so a malformed export fails here with the file and field named, not as
NaN losses an hour into training.

The scan layout (`drow-scan-shards/1`, `drow dataset export --scan-history H`, for DR-SPAAM)
holds whole scans instead of single beams: per labelled frame, `cutouts` (M, H, N, samples)
(the T=1 cutouts of every beam of the frame and its H - 1 predecessors, oldest first),
`classes` (M, N) and `offsets` (M, N, 2) of the frame's beams; the manifest's
`scan_history` is H and every shard says its beam count N.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from . import DrowTrainError

FORMAT = "drow-shards/1"
SCAN_FORMAT = "drow-scan-shards/1"
CLASSES = ["background", "wheelchair", "walker", "person"]
SPLITS = ("train", "val", "test", None)
CUTOUT_FIELDS = {
    "time_steps": int,
    "samples": int,
    "width_m": float,
    "depth_m": float,
    "pad_value": float,
    "variant": str,
    "odometry": str,
}
# The names Rust's `Variant` and `Odometry` serialise to: the format's vocabulary.
CUTOUT_CHOICES = {"variant": ("fixed", "naive"), "odometry": ("none", "rotation")}
# Rows checked at once when scanning values, so huge memory-mapped shards stay cheap.
_CHECK_CHUNK = 1 << 16
# Rounding slack of the exporter's float32 arithmetic on the [-1, 1] clamp.
_RANGE_SLACK = 1e-5


@dataclass
class Shard:
    """One shard: its arrays (memory-mapped) and where it came from."""

    name: str
    profile: str
    split: str | None
    cutouts: np.ndarray
    classes: np.ndarray
    offsets: np.ndarray

    @property
    def count(self) -> int:
        """Number of cutouts in the shard."""
        return int(self.classes.shape[0])


@dataclass
class ShardSet:
    """A validated shard directory."""

    root: str
    cutout: dict
    shards: list[Shard]
    class_counts: list[int]
    sources: list[dict] = field(default_factory=list)
    # H of the scan layout (whole scans for DR-SPAAM); 0 for single-beam shards.
    scan_history: int = 0

    @property
    def time_steps(self) -> int:
        """T, the number of scans per cutout."""
        return int(self.cutout["time_steps"])

    @property
    def samples(self) -> int:
        """Samples per cutout and time step (48 in the paper)."""
        return int(self.cutout["samples"])

    def with_splits(self, splits: Iterable[str | None]) -> list[Shard]:
        """The shards whose manifest split is one of `splits`."""
        wanted = set(splits)
        return [s for s in self.shards if s.split in wanted]


def _fail(where: str, message: str) -> DrowTrainError:
    return DrowTrainError(f"{where}: {message}")


def _read_manifest(root: str) -> dict:
    path = os.path.join(root, "manifest.json")
    if not os.path.isdir(root):
        raise _fail(root, "shard directory does not exist")
    try:
        with open(path, encoding="utf-8") as handle:
            manifest = json.load(handle)
    except FileNotFoundError:
        raise _fail(path, "missing (is this a `drow dataset export` directory?)") from None
    except json.JSONDecodeError as err:
        raise _fail(path, f"line {err.lineno} column {err.colno}: invalid JSON: {err.msg}") from None
    if not isinstance(manifest, dict):
        raise _fail(path, "top level must be a JSON object")
    return manifest


def validate_cutout(cutout: object, where: str) -> dict:
    """Checks that a manifest `cutout` object (also embedded verbatim in model metadata) has the
    fields of the format, each of its type and vocabulary. The rules on the values are Rust's
    (`CutoutParams::validate`), which `drow dataset export` applied when it wrote the manifest and
    `drow` applies again to every model it loads; the network's own need is `model.MIN_SAMPLES`."""
    if not isinstance(cutout, dict):
        raise _fail(where, "field 'cutout' must be an object")
    for key, kind in CUTOUT_FIELDS.items():
        if key not in cutout:
            raise _fail(where, f"field 'cutout.{key}' is missing")
        value = cutout[key]
        numeric = kind in (int, float) and not isinstance(value, bool)
        ok = isinstance(value, str) if kind is str else numeric and isinstance(value, (int, float))
        if kind is int and ok:
            ok = float(value).is_integer()
        if not ok:
            raise _fail(where, f"field 'cutout.{key}' must be {kind.__name__}, got {value!r}")
        if kind is not str and not np.isfinite(value):
            raise _fail(where, f"field 'cutout.{key}' must be finite, got {value!r}")
    for key, choices in CUTOUT_CHOICES.items():
        if cutout[key] not in choices:
            raise _fail(where, f"field 'cutout.{key}' must be one of {list(choices)}, got {cutout[key]!r}")
    return cutout


def _load_array(root: str, shard_name: str, entry: dict, key: str) -> np.ndarray:
    where = os.path.join(root, "manifest.json")
    file_name = entry.get(key)
    if not isinstance(file_name, str) or not file_name:
        raise _fail(where, f"shard '{shard_name}' field '{key}' must be a file name")
    if os.path.basename(file_name) != file_name:
        raise _fail(where, f"shard '{shard_name}' field '{key}' must name a file in the directory, got {file_name!r}")
    path = os.path.join(root, file_name)
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except FileNotFoundError:
        raise _fail(path, f"missing (shard '{shard_name}' field '{key}')") from None
    except (ValueError, OSError) as err:
        raise _fail(path, f"not a readable .npy file: {err}") from None


def _check_array(path: str, array: np.ndarray, dtype: str, shape: tuple, accept_ints: bool = False):
    kind_ok = array.dtype == np.dtype(dtype) or (accept_ints and np.issubdtype(array.dtype, np.integer))
    if not kind_ok or tuple(array.shape) != shape:
        raise _fail(path, f"expected {dtype} {shape}, got {array.dtype} {tuple(array.shape)}")


def _check_values(root: str, files: tuple, cutouts: np.ndarray, classes: np.ndarray, offsets: np.ndarray,
                  scans: bool = False):
    """NaN, infinite, out-of-range values and unknown classes, naming the first bad row (and, in
    the scan layout, its beam)."""
    cutouts_path, classes_path, offsets_path = (os.path.join(root, name) for name in files)
    # Rows per chunk: about `_CHECK_CHUNK` cutouts, however many a row holds (a scan: H x N).
    rows = max(1, _CHECK_CHUNK // max(1, int(np.prod(cutouts.shape[1:-1]))))
    beam_axis = (2, 1, 1) if scans else (None, None, None)  # of cutouts, classes, offsets

    def where(start: int, mask: np.ndarray, axis: int | None) -> str:
        first = np.argwhere(mask)[0]
        return f"row {start + int(first[0])}" + ("" if axis is None else f" beam {int(first[axis])}")

    for start in range(0, classes.shape[0], rows):
        stop = start + rows
        block = np.asarray(cutouts[start:stop])
        if not np.isfinite(block).all():
            raise _fail(cutouts_path, f"{where(start, ~np.isfinite(block), beam_axis[0])}: cutout value is NaN or infinite")
        if np.abs(block).max(initial=0.0) > 1.0 + _RANGE_SLACK:
            at = where(start, np.abs(block) > 1.0 + _RANGE_SLACK, beam_axis[0])
            raise _fail(cutouts_path, f"{at}: cutout value outside [-1, 1] (not depth-normalised?)")
        labels = np.asarray(classes[start:stop])
        bad = (labels < 0) | (labels >= len(CLASSES))
        if bad.any():
            value = int(labels[tuple(np.argwhere(bad)[0])])
            raise _fail(classes_path, f"{where(start, bad, beam_axis[1])}: class {value} not in 0..{len(CLASSES) - 1}")
        votes = np.asarray(offsets[start:stop])
        if not np.isfinite(votes).all():
            raise _fail(offsets_path, f"{where(start, ~np.isfinite(votes), beam_axis[2])}: offset is NaN or infinite")


def load_shards(root: str, check_values: bool = True) -> ShardSet:
    """Reads and validates a shard directory; raises `DrowTrainError` naming file and field."""
    root = os.path.abspath(root)
    manifest = _read_manifest(root)
    where = os.path.join(root, "manifest.json")
    if manifest.get("format") not in (FORMAT, SCAN_FORMAT):
        raise _fail(where, f"field 'format' must be {FORMAT!r} or {SCAN_FORMAT!r}, got {manifest.get('format')!r}")
    history = 0
    if manifest["format"] == SCAN_FORMAT:
        history = manifest.get("scan_history")
        if not isinstance(history, int) or isinstance(history, bool) or history < 1:
            raise _fail(where, f"field 'scan_history' must be a positive integer, got {history!r}")
    if manifest.get("classes") != CLASSES:
        raise _fail(where, f"field 'classes' must be {CLASSES}, got {manifest.get('classes')!r}")
    cutout = validate_cutout(manifest.get("cutout"), where)
    entries = manifest.get("shards")
    if not isinstance(entries, list) or not entries:
        raise _fail(where, "field 'shards' must be a non-empty list")
    steps, samples = int(cutout["time_steps"]), int(cutout["samples"])
    if history and steps != 1:
        raise _fail(where, f"the scan layout holds each scan's own T=1 cutouts, but 'cutout.time_steps' is {steps}")
    shards, seen, totals = [], set(), np.zeros(len(CLASSES), dtype=np.int64)
    for index, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise _fail(where, f"shards[{index}] must be an object")
        name = entry.get("name", f"shards[{index}]")
        if name in seen:
            raise _fail(where, f"shard name {name!r} appears twice")
        seen.add(name)
        count = entry.get("count")
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise _fail(where, f"shard '{name}' field 'count' must be a non-negative integer")
        split = entry.get("split")
        if split not in SPLITS:
            raise _fail(where, f"shard '{name}' field 'split' must be one of train/val/test/null, got {split!r}")
        profile = entry.get("profile")
        if not isinstance(profile, str) or not profile:
            raise _fail(where, f"shard '{name}' field 'profile' must be a sensor profile name")
        cutouts = _load_array(root, name, entry, "cutouts")
        classes = _load_array(root, name, entry, "classes")
        offsets = _load_array(root, name, entry, "offsets")
        files = (entry["cutouts"], entry["classes"], entry["offsets"])
        beams = ()
        if history:
            beams = entry.get("beams")
            if not isinstance(beams, int) or isinstance(beams, bool) or beams < 1:
                raise _fail(where, f"shard '{name}' field 'beams' must be a positive integer")
            beams = (beams,)
        cutouts_shape = (count, history) + beams + (samples,) if history else (count, steps, samples)
        _check_array(os.path.join(root, files[0]), cutouts, "float32", cutouts_shape)
        _check_array(os.path.join(root, files[1]), classes, "int64", (count,) + beams, accept_ints=True)
        _check_array(os.path.join(root, files[2]), offsets, "float32", (count,) + beams + (2,))
        if check_values:
            _check_values(root, files, cutouts, classes, offsets, scans=bool(history))
        totals += np.bincount(np.asarray(classes, dtype=np.int64).reshape(-1), minlength=len(CLASSES))
        shards.append(Shard(name, profile, split, cutouts, classes, offsets))
    counts = manifest.get("class_counts")
    if counts is not None and check_values and list(map(int, counts)) != totals.tolist():
        raise _fail(where, f"field 'class_counts' {counts} does not match the shards' classes {totals.tolist()}")
    sources = manifest.get("sources") or []
    if not isinstance(sources, list):
        raise _fail(where, "field 'sources' must be a list")
    return ShardSet(root, cutout, shards, totals.tolist(), sources, history)


def same_cutout(a: dict, b: dict) -> bool:
    """Whether two manifests' cutout parameters describe the same network input."""
    return all(a[key] == b[key] for key in CUTOUT_FIELDS)


class Pool:
    """The cutouts of several shards behind one row index, for sampling batches."""

    def __init__(self, shards: Sequence[Shard]):
        self.shards = list(shards)
        counts = [shard.count for shard in self.shards]
        self.starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.classes = (np.concatenate([np.asarray(s.classes, dtype=np.int64) for s in self.shards])
                        if self.shards else np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.starts[-1])

    def class_counts(self) -> list[int]:
        """Cutouts per class."""
        return np.bincount(self.classes, minlength=len(CLASSES)).tolist()

    def gather(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cutouts, classes, offsets) of the given global rows, in their order."""
        rows = np.asarray(rows, dtype=np.int64)
        first = self.shards[0]
        cutouts = np.empty((rows.shape[0],) + first.cutouts.shape[1:], np.float32)
        offsets = np.empty((rows.shape[0], 2), np.float32)
        owner = np.searchsorted(self.starts, rows, side="right") - 1
        for index in np.unique(owner):
            picked = np.flatnonzero(owner == index)
            local = rows[picked] - self.starts[index]
            order = np.argsort(local, kind="stable")  # sorted reads are kind to memory maps
            cutouts[picked[order]] = self.shards[index].cutouts[local[order]]
            offsets[picked[order]] = self.shards[index].offsets[local[order]]
        return cutouts, self.classes[rows], offsets


def head_and_tail(shard: Shard, fraction: float) -> tuple[Shard, Shard]:
    """Splits a shard into its first (1 - fraction) and last `fraction` of rows; cutouts are
    written in frame order, so the tail shares few frames with the head."""
    cut = shard.count - int(np.ceil(fraction * shard.count))

    def part(rows: slice, suffix: str, split: str) -> Shard:
        return Shard(f"{shard.name}{suffix}", shard.profile, split,
                     shard.cutouts[rows], shard.classes[rows], shard.offsets[rows])

    return part(slice(0, cut), "", shard.split), part(slice(cut, shard.count), "-holdout", "val")


def truncated(shard: Shard, rows: int) -> Shard:
    """The first `rows` cutouts of a shard (for smoke runs)."""
    keep = slice(0, min(rows, shard.count))
    return Shard(shard.name, shard.profile, shard.split,
                 shard.cutouts[keep], shard.classes[keep], shard.offsets[keep])


def subsampled(shards: Sequence[Shard], limit: int) -> list[Shard]:
    """At most `limit` cutouts in all, every k-th of each shard (spread over its sequences
    and profiles rather than the first rows); `limit <= 0` keeps everything."""
    total = sum(s.count for s in shards)
    if limit <= 0 or total <= limit:
        return list(shards)
    stride = -(-total // limit)
    return [Shard(s.name, s.profile, s.split, s.cutouts[::stride], s.classes[::stride], s.offsets[::stride])
            for s in shards]


def is_scan_layout(shards: Sequence[Shard]) -> bool:
    """Whether the shards are of the scan layout (a row is a scan sequence, its classes one per beam)."""
    return bool(shards) and shards[0].classes.ndim == 2


def subsampled_cutouts(shards: Sequence[Shard], limit: int) -> list[Shard]:
    """`subsampled` with `limit` counting cutouts also in the scan layout, whose rows hold one
    per beam of their last scan."""
    beams = int(shards[0].classes.shape[1]) if is_scan_layout(shards) else 1
    return subsampled(shards, -(-limit // beams) if limit > 0 else 0)


def split_data(train_set: ShardSet, val_set: ShardSet | None, val_fraction: float):
    """(training shards, validation shards, where validation came from)."""
    train = train_set.with_splits(("train", None))
    if not train:
        raise DrowTrainError(f"{train_set.root}: no shard with split 'train' or null to train on")
    if val_set is not None:
        if not same_cutout(val_set.cutout, train_set.cutout):
            raise DrowTrainError(f"{val_set.root}: cutout parameters differ from {train_set.root}")
        if val_set.scan_history != train_set.scan_history:
            raise DrowTrainError(f"{val_set.root}: scan history {val_set.scan_history} differs from "
                                 f"{train_set.root}'s {train_set.scan_history} (0: single-beam shards)")
        val = val_set.with_splits(("val",)) or val_set.with_splits(("train", "val", None))
        return train, val, f"--val-shards {val_set.root}"
    val = train_set.with_splits(("val",))
    if val:
        return train, val, "manifest split 'val'"
    if not 0.0 < val_fraction < 1.0:
        return train, [], "none"
    parts = [head_and_tail(shard, val_fraction) for shard in train]
    return [head for head, _ in parts], [tail for _, tail in parts], f"last {val_fraction:.0%} of every training shard"

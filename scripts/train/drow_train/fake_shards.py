"""Synthetic `drow-shards/1` (and `drow-scan-shards/1`) directories for tests and dry runs,
before or without a real `drow dataset export`. Cutouts are random but learnable: background is a rough surface,
an object is a dip (legs, wheels) whose width depends on its class, centred at the sample
its dx points to, so a smoke run shows the loss falling and the metrics mean something.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from .shards import CLASSES, FORMAT, SCAN_FORMAT

CLASS_FREQUENCIES = (0.82, 0.05, 0.05, 0.08)
# Half-width of the dip in samples per class (wheelchair > walker > person).
_DIP_HALF_WIDTH = (0, 11, 7, 4)
WIDTH_M = 1.66


def cutout_config(time_steps: int, samples: int = 48, variant: str = "fixed", odometry: str = "none") -> dict:
    """A manifest `cutout` object with the paper's window parameters."""
    return {
        "time_steps": time_steps,
        "samples": samples,
        "width_m": WIDTH_M,
        "depth_m": 1.0,
        "pad_value": 29.99,
        "variant": variant,
        "odometry": odometry,
    }


def fake_cutouts(count: int, time_steps: int, samples: int, rng: np.random.Generator):
    """(cutouts float32 [M, T, L], classes int64 [M], offsets float32 [M, 2])."""
    classes = rng.choice(len(CLASSES), size=count, p=CLASS_FREQUENCIES).astype(np.int64)
    offsets = np.zeros((count, 2), np.float32)
    foreground = classes != 0
    offsets[foreground, 0] = rng.uniform(-0.45, 0.45, foreground.sum())
    offsets[foreground, 1] = rng.uniform(-0.1, 0.4, foreground.sum())
    steps = np.arange(samples)
    cutouts = np.empty((count, time_steps, samples), np.float32)
    for row in range(count):
        half = _DIP_HALF_WIDTH[classes[row]]
        # A rough surface; behind an object it is farther than the object (a wall, a room).
        level = rng.uniform(0.45, 0.9) if half else rng.uniform(-0.6, 0.9)
        surface = np.cumsum(rng.normal(0.0, 0.03, (time_steps, samples)), axis=1) + level
        if half:
            centre = (offsets[row, 0] / WIDTH_M + 0.5) * samples
            for t in range(time_steps):
                drift = 0.5 * (time_steps - 1 - t)  # objects move a little between scans
                inside = np.abs(steps + 0.5 - centre - drift) <= half
                surface[t, inside] = offsets[row, 1] - 0.3 + rng.normal(0.0, 0.02, inside.sum())
        cutouts[row] = np.clip(surface, -1.0, 1.0)
    return cutouts, classes, offsets


def write_fake_shards(
    root: str,
    time_steps: int = 1,
    shards: tuple[tuple[int, str | None, str], ...] = ((400, "train", "sick-s300"), (160, "val", "sick-s300")),
    samples: int = 48,
    seed: int = 0,
    variant: str = "fixed",
    odometry: str = "none",
) -> str:
    """Writes a shard directory; `shards` lists (count, split, profile). Returns `root`."""
    os.makedirs(root, exist_ok=True)
    rng = np.random.default_rng(seed)
    return _write(root, FORMAT, cutout_config(time_steps, samples, variant, odometry), shards,
                  lambda count: fake_cutouts(count, time_steps, samples, rng), lambda count: math.ceil(count / 450))


def write_fake_scan_shards(
    root: str,
    scan_history: int = 3,
    shards: tuple[tuple[int, str | None, str], ...] = ((6, "train", "sick-s300"), (3, "val", "sick-s300")),
    beams: int = 60,
    samples: int = 48,
    seed: int = 0,
) -> str:
    """Writes a scan-layout directory (DR-SPAAM's, `drow dataset export --scan-history`);
    `shards` lists (scans, split, profile), each scan `beams` of `fake_cutouts`. Returns `root`."""
    rng = np.random.default_rng(seed)

    def scans(count: int):
        parts = [fake_cutouts(beams, scan_history, samples, rng) for _ in range(count)]
        return (np.stack([p[0].transpose(1, 0, 2) for p in parts]), np.stack([p[1] for p in parts]),
                np.stack([p[2] for p in parts]))

    return _write(root, SCAN_FORMAT, cutout_config(1, samples), shards, scans, lambda count: count,
                  {"scan_history": scan_history}, {"beams": beams})


def _write(root: str, format_tag: str, cutout: dict, shards, make, frames, extra: dict | None = None,
           entry_extra: dict | None = None) -> str:
    """The shard files `make(count)` returns and the manifest."""
    os.makedirs(root, exist_ok=True)
    entries, totals, sources = [], np.zeros(len(CLASSES), np.int64), []
    for index, (count, split, profile) in enumerate(shards):
        name = f"shard-{index:05d}"
        cutouts, classes, offsets = make(count)
        files = {kind: f"{name}.{kind}.npy" for kind in ("cutouts", "classes", "offsets")}
        for kind, array in (("cutouts", cutouts), ("classes", classes), ("offsets", offsets)):
            np.save(os.path.join(root, files[kind]), array)
        entries.append({"name": name, **files, "count": count, **(entry_extra or {}), "profile": profile, "split": split})
        totals += np.bincount(classes.reshape(-1), minlength=len(CLASSES))
        sources.append({"sequence": f"fake-{index}", "profile": profile, "frames": frames(count)})
    manifest = {
        "format": format_tag,
        **(extra or {}),
        "cutout": cutout,
        "classes": list(CLASSES),
        "shards": entries,
        "class_counts": totals.tolist(),
        "sources": sources,
    }
    with open(os.path.join(root, "manifest.json"), "w", encoding="utf-8") as handle:
        json.dump(manifest, handle, indent=2)
    return root

"""DR-SPAAM (Jia, Beyer, Leibe, "DR-SPAAM: A Spatial-Attention and Auto-regressive Model for
Person Detection in 2D Range Data", IROS 2020): DROW3's stages with temporal context from a
memory of per-beam features, fused by spatial attention, so each scan's backbone runs once.

Per scan, stages 1-2 of DROW3 (`model.Drow3`, any `width`) turn every beam's own T=1 cutout into
features x [N, C, 1, L]. Each beam's new memory is `alpha * x + (1 - alpha) * a`, where `a`
is the old memory of the `window` beams around it, weighted by a softmax over the similarity
(dot product) of embeddings of x and of the old memory (a convolution over the whole feature,
BatchNorm, LeakyReLU); beams beyond the scan's ends are masked. The first scan's memory is its
own features. Stages 3-4 and the two heads run on the memory. The window replaces odometry:
it lets a beam attend to where its object was in the previous scan. Defaults are the paper's
(window 7, alpha 0.5, embedding 128 at width 1).

Training (the paper's): sequences of `time_steps` scans, the loss on the last scan's beams.
To keep a CPU step affordable, the trainer runs crops of `crop` target beams with
`margin(time_steps)` beams of context on each side, exactly what the target beams' memory
depends on: a beam at scan t - k reaches the last scan's memory only within k windows.

Export (`DrSpaamStep`): one scan per call, inputs `cutouts` [N, 1, S], `memory` [N, C, 1, L]
and `valid` [1] (0: there is no memory yet, the step starts from its own features), outputs
`probs` [N, 4], `votes` [N, 2] and `memory_out` [N, C, 1, L], which the Rust runtime feeds back.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import DrowTrainError
from .model import CHANNEL_QUANTUM, LEAKY_SLOPE, MIN_SAMPLES, Drow3, scaled_channels

FUSION = "spaam"
WINDOW, ALPHA, EMBEDDING = 7, 0.5, 128
# Target beams per training crop (the margin of context is added on both sides).
CROP = 32
MEMORY_INPUTS = ("cutouts", "memory", "valid")
MEMORY_OUTPUT = "memory_out"


def feature_samples(samples: int) -> int:
    """L, the feature length after stages 1-2 (two max-poolings by 2) of `samples`-long cutouts."""
    return samples // 2 // 2


def margin(time_steps: int, window: int) -> int:
    """Beams of context a target beam's memory depends on, on each side, after `time_steps` scans."""
    return (time_steps - 1) * (window // 2)


class DrSpaam(nn.Module):
    """DR-SPAAM over sequences of whole scans [B, T, N, S]; `forward` returns the last scan's
    class logits [B * N, 4] and votes [B * N, 2] (or of the beams `targets` [B, K] picks)."""

    fusion = FUSION

    def __init__(self, time_steps: int = 5, dropout: float = 0.25, width: float = 1.0, samples: int = 48,
                 window: int = WINDOW, alpha: float = ALPHA, embedding: int | None = None):
        super().__init__()
        if time_steps < 1:
            raise DrowTrainError(f"time_steps must be >= 1, got {time_steps}")
        if window < 1 or window % 2 == 0:
            raise DrowTrainError(f"the attention window must be an odd number of beams, got {window}")
        if not 0.0 < alpha <= 1.0:
            raise DrowTrainError(f"alpha (the new features' share of the memory) must be in (0, 1], got {alpha}")
        if samples < MIN_SAMPLES:
            raise DrowTrainError(f"cutouts of {samples} samples; the network needs at least {MIN_SAMPLES}")
        self.backbone = Drow3("none", 1, dropout, width)
        self.time_steps, self.window, self.alpha, self.samples = time_steps, window, float(alpha), samples
        self.dropout, self.width = self.backbone.dropout, self.backbone.width
        self.channels = scaled_channels(self.width)[1][-1]
        self.length = feature_samples(samples)
        scaled = max(CHANNEL_QUANTUM, int(round(EMBEDDING * self.width / CHANNEL_QUANTUM)) * CHANNEL_QUANTUM)
        self.embedding = int(embedding or scaled)
        self.embed = nn.Sequential(
            nn.Conv2d(self.channels, self.embedding, kernel_size=(1, self.length)),
            nn.BatchNorm2d(self.embedding),
            nn.LeakyReLU(LEAKY_SLOPE),
        )
        nn.init.kaiming_normal_(self.embed[0].weight, a=LEAKY_SLOPE, nonlinearity="leaky_relu")
        nn.init.zeros_(self.embed[0].bias)

    def features(self, cutouts: torch.Tensor) -> torch.Tensor:
        """Stages 1-2 of every beam: [B, N, S] -> [B, N, C, 1, L]."""
        b, n, s = cutouts.shape
        f = self.backbone.stage2(self.backbone.stage1(cutouts.reshape(b * n, 1, 1, s)))
        return f.reshape(b, n, *f.shape[1:])

    def _embed(self, f: torch.Tensor) -> torch.Tensor:
        b, n = f.shape[:2]
        return self.embed(f.reshape(b * n, *f.shape[2:])).reshape(b, n, self.embedding)

    def fuse(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """The new memory [B, N, C, 1, L] from the current features and the old memory."""
        b, n = x.shape[:2]
        h = self.window // 2
        query = self._embed(x)
        keys = F.pad(self._embed(memory), (0, 0, h, h))
        values = F.pad(memory.reshape(b, n, -1), (0, 0, h, h))
        inside = F.pad(torch.ones(n, device=x.device, dtype=x.dtype), (h, h))
        # The window as `window` shifted slices (no gather, no N x N similarity matrix).
        similarity = torch.stack([(query * keys[:, k:k + n]).sum(-1) for k in range(self.window)], dim=-1)
        outside = torch.stack([inside[k:k + n] for k in range(self.window)], dim=-1) == 0
        weights = torch.softmax(similarity.masked_fill(outside, float("-inf")), dim=-1)
        attended = sum(weights[..., k:k + 1] * values[:, k:k + n] for k in range(self.window))
        return self.alpha * x + (1.0 - self.alpha) * attended.reshape(x.shape)

    def head(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Stages 3-4 and the heads on memory rows [M, C, 1, L]: logits [M, 4], votes [M, 2]."""
        f = self.backbone.stage4(self.backbone.stage3(memory))
        pooled = self.backbone.global_pool(f).flatten(1)
        return self.backbone.classifier(pooled), self.backbone.vote(pooled)

    def forward(self, scans: torch.Tensor, targets: torch.Tensor | None = None):
        """The last scan's outputs for a sequence [B, T, N, S] (oldest first), for every beam
        or for the beams `targets` [B, K] (indices into N)."""
        memory = None
        for t in range(scans.shape[1]):
            x = self.features(scans[:, t])
            memory = x if memory is None else self.fuse(x, memory)
        if targets is not None:
            memory = memory[torch.arange(memory.shape[0], device=memory.device)[:, None], targets]
        return self.head(memory.reshape(-1, *memory.shape[2:]))


class DrSpaamStep(nn.Module):
    """The exported graph: one scan with the memory in and out (see the module doc)."""

    def __init__(self, network: DrSpaam):
        super().__init__()
        self.network = network

    def forward(self, cutouts: torch.Tensor, memory: torch.Tensor, valid: torch.Tensor):
        """(probs [N, 4], votes [N, 2], memory_out [N, C, 1, L])."""
        net = self.network
        x = net.features(cutouts.reshape(1, cutouts.shape[0], cutouts.shape[-1]))
        fused = net.fuse(x, memory.unsqueeze(0))
        new = (valid * fused + (1.0 - valid) * x)[0]
        logits, votes = net.head(new)
        return torch.softmax(logits, dim=-1), votes, new

    def example_inputs(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zero inputs of the step's shapes for `n` beams."""
        net = self.network
        return (torch.zeros(n, 1, net.samples), torch.zeros(n, net.channels, 1, net.length), torch.ones(1))


def run_steps(step, scans: np.ndarray, memory_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The last scan's (probs, votes) of each sequence in `scans` [M, T, N, S], flattened to
    [M * N, ...], run one scan at a time through `step(cutouts, memory, valid)` from an empty
    memory (zeros of [N, C, 1, L] for `memory_shape` (C, L), `valid` 0): what the Rust
    runtime does live."""
    probs, votes = [], []
    channels, length = memory_shape
    for sequence in np.asarray(scans, dtype=np.float32):
        memory = np.zeros((sequence.shape[1], channels, 1, length), np.float32)
        valid = np.zeros(1, np.float32)
        for scan in sequence:
            p, v, memory = step(np.ascontiguousarray(scan[:, None, :]), memory, valid)
            valid = np.ones(1, np.float32)
        probs.append(p)
        votes.append(v)
    return np.concatenate(probs), np.concatenate(votes)


def crop_batch(cutouts: np.ndarray, classes: np.ndarray, offsets: np.ndarray, rng: np.random.Generator,
               crop: int, context: int, around: int | None):
    """One training crop of a scan sequence: cutouts [T, N, S], classes [N], offsets [N, 2] ->
    (cutouts [T, crop + 2 context, S], target indices [crop], classes [crop], offsets [crop, 2]).
    The crop is shifted inward at the scan's ends, so every target beam sees the context it would
    see in the whole scan. `around` (a foreground class) places it over a random beam of that
    class, if the scan has one; None places it anywhere."""
    n = classes.shape[0]
    span = min(n, crop + 2 * context)
    crop = min(crop, n)
    wanted = np.flatnonzero(classes == around) if around else np.empty(0, np.int64)
    if wanted.size:
        start = int(wanted[rng.integers(wanted.size)]) - int(rng.integers(crop))
    else:
        start = int(rng.integers(n - crop + 1))
    start = int(np.clip(start, 0, n - crop))
    first = int(np.clip(start - context, 0, n - span))
    targets = np.arange(start, start + crop) - first
    return (cutouts[:, first:first + span], targets,
            classes[start:start + crop], offsets[start:start + crop])


def flip_scans(cutouts: np.ndarray, classes: np.ndarray, offsets: np.ndarray):
    """The mirrored scene (see `augment`): beams in reverse order, every cutout's samples
    reversed, dx negated."""
    return cutouts[:, ::-1, ::-1], classes[::-1], offsets[::-1] * np.array([-1.0, 1.0], np.float32)


def network_config(network: DrSpaam) -> dict:
    """What `build` needs to recreate `network`."""
    return {"fusion": FUSION, "time_steps": network.time_steps, "dropout": network.dropout, "width": network.width,
            "samples": network.samples, "window": network.window, "alpha": network.alpha,
            "embedding": network.embedding}


def build(config: dict) -> DrSpaam:
    """A network from a checkpoint's `network` config."""
    return DrSpaam(int(config["time_steps"]), float(config["dropout"]), float(config["width"]), int(config["samples"]),
                   int(config["window"]), float(config["alpha"]), int(config["embedding"]))


def memory_metadata(network: DrSpaam) -> dict:
    """The metadata's `memory`: what the runtime needs to keep it (`channels` x 1 x `samples`
    floats per beam) and how it was made."""
    return {"channels": network.channels, "samples": network.length, "window": network.window,
            "alpha": network.alpha, "embedding": network.embedding, "time_steps": network.time_steps}

"""The DROW3 network (paper, "Network Architecture") and its temporal fusion variants
(paper, "Temporal fusion").

Three stages of three 3-tap convolutions (BatchNorm, LeakyReLU 0.1), each stage followed by
max-pooling by 2 and dropout; a fourth stage of two convolutions; global average pooling;
a 4-way class head and a 2-D vote head (window-frame dx, dy in metres) on the 128 channels.

The 1-D convolutions are written as 2-D convolutions with 1x3 kernels on [N, C, 1, L]:
numerically identical, and ONNX Runtime's CPU kernels for 2-D `Conv` are about 2.5x faster
than for 1-D (the Rust runtime's hot path).

Fusion variants (input always [N, T, L]):
- `none`: one scan, T = 1.
- `early`: the T scans are the T input channels of the first convolution.
- `mid` (not in the paper): stage 1 runs on every scan with shared weights; its features are
  summed over time before stage 2. Late fusion's per-scan features at 58% of its cost (26.0 M
  multiply-adds per cutout at T=5 against 44.9 M; T=1 and early fusion 18.9 M), for issue 22.
- `late`: stages 1-2 run on every scan with shared weights; their features are summed over
  time before stage 3.

`width` scales every layer's channels (not in the paper): the network's multiply-adds fall
with its square, which is what a CPU at the scanner's rate needs (issue 22's narrower model).
"""

from __future__ import annotations

import torch
from torch import nn

from . import DrowTrainError
from .metadata import MAX_WIDTH

FUSIONS = ("none", "early", "mid", "late")
# The stages that run on every scan with tied weights before the sum over time, per fusion.
TIED_STAGES = {"mid": 1, "late": 2}
NUM_CLASSES = 4
LEAKY_SLOPE = 0.1
STAGE_CHANNELS = ((64, 64, 128), (128, 128, 256), (256, 256, 512), (256, 128))
# Stages 1-3 each halve the cutout (max-pooling by 2): fewer samples leave nothing to pool.
MIN_SAMPLES = 8
# Scaled widths are rounded to multiples of this (SIMD-friendly channel counts).
CHANNEL_QUANTUM = 8


def scaled_channels(width: float) -> tuple[tuple[int, ...], ...]:
    """`STAGE_CHANNELS` times `width`, each rounded to a multiple of `CHANNEL_QUANTUM` (at least one)."""
    def scale(channels: int) -> int:
        return max(CHANNEL_QUANTUM, int(round(channels * width / CHANNEL_QUANTUM)) * CHANNEL_QUANTUM)
    return tuple(tuple(scale(c) for c in widths) for widths in STAGE_CHANNELS)


def conv_bn_leaky(in_channels: int, out_channels: int) -> nn.Sequential:
    """A 3-tap convolution (padding 1), BatchNorm and LeakyReLU(0.1), as a 1x3 2-D conv."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size=(1, 3), padding=(0, 1)),
        nn.BatchNorm2d(out_channels),
        nn.LeakyReLU(LEAKY_SLOPE),
    )


def stage(in_channels: int, widths: tuple[int, ...], dropout: float | None) -> nn.Sequential:
    """Convolutions of the given widths, then max-pool 2 and dropout unless `dropout` is None."""
    layers, channels = [], in_channels
    for width in widths:
        layers.append(conv_bn_leaky(channels, width))
        channels = width
    if dropout is not None:
        layers += [nn.MaxPool2d(kernel_size=(1, 2)), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


class Drow3(nn.Module):
    """DROW3 over cutouts [N, T, L]; `forward` returns class logits [N, 4] and votes [N, 2]."""

    def __init__(self, fusion: str = "none", time_steps: int = 1, dropout: float = 0.25, width: float = 1.0):
        super().__init__()
        if fusion not in FUSIONS:
            raise DrowTrainError(f"fusion must be one of {list(FUSIONS)}, got {fusion!r}")
        if time_steps < 1:
            raise DrowTrainError(f"time_steps must be >= 1, got {time_steps}")
        if fusion == "none" and time_steps != 1:
            raise DrowTrainError(
                f"fusion 'none' takes one scan but the cutouts have T={time_steps}; use --fusion early, mid or late"
            )
        if not 0.0 <= dropout < 1.0:
            raise DrowTrainError(f"dropout must be in [0, 1), got {dropout}")
        if not 0.0 < width <= MAX_WIDTH:
            raise DrowTrainError(f"width must be in (0, {MAX_WIDTH:g}], got {width}")
        self.fusion = fusion
        self.time_steps = time_steps
        self.dropout = dropout
        self.width = float(width)
        first_in = time_steps if fusion == "early" else 1
        (w1, w2, w3, w4) = scaled_channels(self.width)
        self.stage1 = stage(first_in, w1, dropout)
        self.stage2 = stage(w1[-1], w2, dropout)
        self.stage3 = stage(w2[-1], w3, dropout)
        self.stage4 = stage(w3[-1], w4, None)
        self.global_pool = nn.AdaptiveAvgPool2d(1)
        self.classifier = nn.Linear(w4[-1], NUM_CLASSES)
        self.vote = nn.Linear(w4[-1], 2)
        self._init_weights()

    def _init_weights(self):
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, a=LEAKY_SLOPE, nonlinearity="leaky_relu")
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, cutouts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Class logits [N, 4] and window-frame votes [N, 2] for cutouts [N, T, L]."""
        samples = cutouts.shape[-1]
        stages = (self.stage1, self.stage2, self.stage3, self.stage4)
        tied = TIED_STAGES.get(self.fusion, 0)
        if tied:
            # Every scan through the first `tied` stages with tied weights, then sum over time.
            features = cutouts.reshape(-1, 1, 1, samples)
            for block in stages[:tied]:
                features = block(features)
            features = features.reshape(-1, self.time_steps, features.shape[1], 1, features.shape[-1]).sum(dim=1)
        else:
            features = cutouts.unsqueeze(2)
        for block in stages[tied:]:
            features = block(features)
        pooled = self.global_pool(features).flatten(1)
        return self.classifier(pooled), self.vote(pooled)


class Drow3Inference(nn.Module):
    """The exported graph: `cutouts` [N, T, L] -> `probs` [N, 4] (softmax) and `votes` [N, 2]."""

    def __init__(self, network: Drow3):
        super().__init__()
        self.network = network

    def forward(self, cutouts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Softmax class probabilities and votes."""
        logits, votes = self.network(cutouts)
        return torch.softmax(logits, dim=-1), votes


def parameter_count(network: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in network.parameters() if p.requires_grad)


def build(config: dict) -> nn.Module:
    """A network from a checkpoint's `network` config (`fusion`, `time_steps`, `dropout`,
    `width`: 1 in checkpoints from before it existed; DR-SPAAM's in `spaam.build`)."""
    if config["fusion"] == "spaam":
        from . import spaam

        return spaam.build(config)
    return Drow3(config["fusion"], int(config["time_steps"]), float(config["dropout"]), float(config.get("width", 1.0)))


def network_config(network: nn.Module) -> dict:
    """What `build` needs to recreate `network`."""
    if network.fusion == "spaam":
        from . import spaam

        return spaam.network_config(network)
    return {"fusion": network.fusion, "time_steps": network.time_steps, "dropout": network.dropout,
            "width": network.width}

"""Training-time augmentation (paper, "Training"): left-right flips and target noise.

A cutout's samples run along increasing beam angle, and the window frame's dx grows the
same way (dx = r_obj sin(phi_obj - phi_i)), so mirroring the samples mirrors the scene:
the flipped cutout's target is (-dx, dy). For T > 1 every time step is mirrored alike.
"""

from __future__ import annotations

import torch


def flip_left_right(cutouts: torch.Tensor, offsets: torch.Tensor, mask: torch.Tensor):
    """Mirrors the rows where `mask` is true: samples reversed (all time steps), dx negated.

    `cutouts` [N, T, L], `offsets` [N, 2], `mask` bool [N]; returns new tensors.
    """
    flipped = torch.where(mask[:, None, None], cutouts.flip(-1), cutouts)
    sign = torch.ones_like(offsets)
    sign[:, 0] = torch.where(mask, -1.0, 1.0)
    return flipped, offsets * sign


def add_target_noise(offsets: torch.Tensor, sigma: float, generator: torch.Generator | None = None):
    """Gaussian noise of `sigma` metres on the vote targets, against over-confident votes."""
    if sigma <= 0.0:
        return offsets
    noise = torch.randn(offsets.shape, generator=generator, dtype=offsets.dtype, device=offsets.device)
    return offsets + sigma * noise


def augment_batch(
    cutouts: torch.Tensor,
    offsets: torch.Tensor,
    flip: bool,
    target_noise: float,
    generator: torch.Generator | None = None,
):
    """Flips a random half of the batch (when `flip`) and adds target noise."""
    if flip:
        mask = torch.rand(cutouts.shape[0], generator=generator, device=cutouts.device) < 0.5
        cutouts, offsets = flip_left_right(cutouts, offsets, mask)
    return cutouts, add_target_noise(offsets, target_noise, generator)

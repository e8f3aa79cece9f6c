"""Left-right flip and target noise (paper, "Training")."""

import numpy as np
import torch

from drow_train.augment import add_target_noise, augment_batch, flip_left_right
from drow_train.fake_shards import WIDTH_M, fake_cutouts


def _sample_x(samples: int = 48) -> torch.Tensor:
    """Window-frame x (metres) of each sample's centre; samples run along increasing angle."""
    return (torch.arange(samples) + 0.5) / samples * WIDTH_M - WIDTH_M / 2


def _cutout_with_object(dx: float, dy: float, steps: int) -> torch.Tensor:
    """A wall at +0.8 m with an object 0.3 m wide at (dx, dy), drifting 3 cm per past scan."""
    cutout = torch.full((steps, 48), 0.8)
    for t in range(steps):
        cutout[t, (_sample_x() - dx - 0.03 * (steps - 1 - t)).abs() < 0.15] = dy
    return cutout


def _object_x(row: torch.Tensor) -> float:
    return float(_sample_x()[row < 0.5].mean())


def test_flip_moves_the_object_to_minus_dx():
    targets = torch.tensor([[0.31, -0.2], [-0.42, 0.1], [0.05, 0.3]])
    cutouts = torch.stack([_cutout_with_object(float(dx), float(dy), 5) for dx, dy in targets])
    flipped, flipped_targets = flip_left_right(cutouts, targets, torch.ones(3, dtype=torch.bool))
    assert torch.equal(flipped_targets[:, 0], -targets[:, 0])
    assert torch.equal(flipped_targets[:, 1], targets[:, 1])
    for row in range(3):
        # The object in the flipped cutout sits where the flipped target says, in every scan.
        for t in range(5):
            drift = 0.03 * (5 - 1 - t)
            assert abs(_object_x(cutouts[row, t]) - (targets[row, 0] + drift)) < 0.04
            assert abs(_object_x(flipped[row, t]) - (flipped_targets[row, 0] - drift)) < 0.04


def test_fake_shard_objects_sit_at_their_targets():
    cutouts, classes, offsets = fake_cutouts(300, 1, 48, np.random.default_rng(3))
    for row in np.flatnonzero(classes == 1):  # wheelchairs: the widest dips
        dip = torch.from_numpy(cutouts[row, 0]) <= float(offsets[row, 1]) - 0.3 + 0.08
        assert abs(float(_sample_x()[dip].mean()) - offsets[row, 0]) < 0.06


def test_flip_is_an_involution_and_respects_the_mask():
    cutouts = torch.rand(6, 5, 48)
    offsets = torch.rand(6, 2)
    mask = torch.tensor([True, False, True, False, False, True])
    once, once_offsets = flip_left_right(cutouts, offsets, mask)
    twice, twice_offsets = flip_left_right(once, once_offsets, mask)
    assert torch.equal(twice, cutouts) and torch.equal(twice_offsets, offsets)
    assert torch.equal(once[~mask], cutouts[~mask])
    assert torch.equal(once[mask], cutouts[mask].flip(-1))  # every time step mirrored
    assert torch.equal(once[mask, 2, 0], cutouts[mask, 2, 47])


def test_target_noise_perturbs_offsets_only_by_sigma():
    offsets = torch.zeros(20000, 2)
    noisy = add_target_noise(offsets, 0.05, torch.Generator().manual_seed(0))
    assert abs(float(noisy.std()) - 0.05) < 0.002
    assert torch.equal(add_target_noise(offsets, 0.0), offsets)


def test_augment_batch_flips_about_half():
    cutouts, offsets = torch.rand(4000, 1, 48), torch.rand(4000, 2) + 0.1
    _, out = augment_batch(cutouts, offsets, True, 0.0, torch.Generator().manual_seed(1))
    flipped = (out[:, 0] < 0).float().mean()
    assert 0.45 < float(flipped) < 0.55
    _, unchanged = augment_batch(cutouts, offsets, False, 0.0)
    assert torch.equal(unchanged, offsets)

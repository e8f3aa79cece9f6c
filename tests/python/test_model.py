"""The DROW3 network: parameter count, shapes of every fusion variant, fusion semantics."""

import pytest
import torch

from drow_train import DrowTrainError
from drow_train.model import STAGE_CHANNELS, Drow3, parameter_count, scaled_channels


def test_parameter_count_matches_paper():
    network = Drow3("none", 1)
    count = parameter_count(network)
    print(f"DROW3 T=1: {count:,} parameters")
    # Convs 1,511,616 weights + 2,176 biases, BatchNorm 4,352, heads 774: 1.52 M as in the paper.
    assert count == 1_518_918
    assert round(count / 1e6, 2) == 1.52


def test_early_fusion_only_widens_the_first_convolution():
    assert parameter_count(Drow3("early", 5)) - parameter_count(Drow3("none", 1)) == 4 * 64 * 3
    assert parameter_count(Drow3("late", 5)) == parameter_count(Drow3("none", 1))  # tied weights
    assert parameter_count(Drow3("mid", 5)) == parameter_count(Drow3("none", 1))


@pytest.mark.parametrize("fusion,steps", [("none", 1), ("early", 5), ("mid", 5), ("late", 5), ("late", 2)])
def test_forward_shapes(fusion, steps):
    network = Drow3(fusion, steps).eval()
    logits, votes = network(torch.rand(7, steps, 48) * 2 - 1)
    assert logits.shape == (7, 4)
    assert votes.shape == (7, 2)
    assert torch.isfinite(logits).all() and torch.isfinite(votes).all()


def test_late_fusion_sums_per_scan_features():
    torch.manual_seed(0)
    network = Drow3("late", 3).eval()
    cutouts = torch.rand(4, 3, 48) * 2 - 1
    with torch.no_grad():
        joint = network.stage2(network.stage1(cutouts.reshape(-1, 1, 1, 48))).reshape(4, 3, 256, 1, 12).sum(1)
        scans = sum(network.stage2(network.stage1(cutouts[:, t:t + 1].unsqueeze(2))) for t in range(3))
        # The order of scans must not matter to a sum.
        shuffled = network(cutouts[:, [2, 0, 1]])[0]
    assert torch.allclose(joint, scans, atol=1e-5)
    assert torch.allclose(network(cutouts)[0], shuffled, atol=1e-5)


def test_mid_fusion_sums_per_scan_stage_1_features():
    torch.manual_seed(0)
    network = Drow3("mid", 3).eval()
    cutouts = torch.rand(4, 3, 48) * 2 - 1
    with torch.no_grad():
        summed = sum(network.stage1(cutouts[:, t:t + 1].unsqueeze(2)) for t in range(3))
        expected = network.classifier(network.global_pool(network.stage4(network.stage3(network.stage2(summed)))).flatten(1))
        logits = network(cutouts)[0]
        shuffled = network(cutouts[:, [2, 0, 1]])[0]
        late = Drow3("late", 3).eval()
        late.load_state_dict(network.state_dict())
        other = late(cutouts)[0]
    assert torch.allclose(logits, expected, atol=1e-5)
    assert torch.allclose(logits, shuffled, atol=1e-5)
    # The same weights summed after stage 2 instead make another network.
    assert not torch.allclose(logits, other, atol=1e-4)


def test_early_fusion_sees_scan_order():
    torch.manual_seed(0)
    network = Drow3("early", 3).eval()
    cutouts = torch.rand(4, 3, 48) * 2 - 1
    with torch.no_grad():
        assert not torch.allclose(network(cutouts)[0], network(cutouts[:, [2, 0, 1]])[0], atol=1e-4)


def test_bad_configurations_are_refused():
    with pytest.raises(DrowTrainError, match="fusion 'none' takes one scan"):
        Drow3("none", 5)
    with pytest.raises(DrowTrainError, match="fusion must be one of"):
        Drow3("middle", 5)
    with pytest.raises(DrowTrainError, match="dropout"):
        Drow3("none", 1, dropout=1.5)


def test_width_scales_every_layer_and_the_multiply_adds_by_its_square():
    assert scaled_channels(1.0) == STAGE_CHANNELS
    assert scaled_channels(0.5) == ((32, 32, 64), (64, 64, 128), (128, 128, 256), (128, 64))
    assert scaled_channels(0.375)[0] == (24, 24, 48)  # multiples of 8
    assert scaled_channels(0.01)[0] == (8, 8, 8)  # never fewer than 8 channels
    full, half = parameter_count(Drow3("late", 5)), parameter_count(Drow3("late", 5, width=0.5))
    assert 0.24 < half / full < 0.27
    network = Drow3("late", 5, width=0.25).eval()
    logits, votes = network(torch.rand(3, 5, 48) * 2 - 1)
    assert logits.shape == (3, 4) and votes.shape == (3, 2)
    assert network.classifier.in_features == 32
    for width in (0.0, -1.0, 5.0):
        with pytest.raises(DrowTrainError, match="width"):
            Drow3("none", 1, width=width)

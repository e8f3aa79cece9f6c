"""Loss, learning-rate schedule, sampling and evaluation of the trainer (paper, "Training")."""

import math

import numpy as np
import pytest
import torch

from drow_train.evaluate import score
from drow_train.trainer import bf16_cpu_warning, distill_loss, drow_loss, learning_rate, sample_rows


def test_learning_rate_decays_exponentially_from_1e3_to_1e6():
    steps = 1500
    assert learning_rate(0, steps, 1e-3, 1e-6) == pytest.approx(1e-3)
    assert learning_rate(steps - 1, steps, 1e-3, 1e-6) == pytest.approx(1e-6)
    assert learning_rate((steps - 1) // 3, steps, 1e-3, 1e-6) == pytest.approx(1e-4, rel=1e-2)
    rates = [learning_rate(s, steps, 1e-3, 1e-6) for s in range(steps)]
    assert all(b < a for a, b in zip(rates, rates[1:]))


def test_loss_is_cross_entropy_plus_euclidean_vote_error_on_foreground():
    logits = torch.tensor([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0]])
    classes = torch.tensor([0, 3, 1])
    votes = torch.tensor([[5.0, 5.0], [0.3, 0.4], [0.0, 0.0]])  # the background vote is ignored
    targets = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    total, cross_entropy, vote = drow_loss(logits, votes, classes, targets)
    assert float(cross_entropy) == pytest.approx(float(torch.nn.functional.cross_entropy(logits, classes)))
    assert float(vote) == pytest.approx((0.5 + 1.0) / 2, abs=1e-5)
    assert float(total) == pytest.approx(float(cross_entropy + vote))
    _, _, no_foreground = drow_loss(logits[:1], votes[:1], classes[:1], targets[:1])
    assert float(no_foreground) == 0.0


def test_distillation_loss_is_zero_where_the_student_answers_as_the_teacher():
    logits = torch.tensor([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 3.0]])
    votes = torch.tensor([[0.1, 0.2], [0.3, -0.4]])
    classes, vote = distill_loss(logits, votes, logits, votes, 2.0)
    assert float(classes) == pytest.approx(0.0, abs=1e-6)
    assert float(vote) == pytest.approx(0.0, abs=1e-5)


def test_distillation_loss_is_the_softened_kl_and_the_foreground_weighted_vote_distance():
    student = torch.tensor([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 3.0]])
    teacher = torch.tensor([[0.0, 1.0, 0.0, 0.0], [4.0, 0.0, 0.0, 1.0]])
    votes = torch.zeros(2, 2)
    teacher_votes = torch.tensor([[0.0, 0.0], [0.3, 0.4]])
    temperature = 3.0
    classes, vote = distill_loss(student, votes, teacher, teacher_votes, temperature)
    p_t = torch.softmax(teacher / temperature, dim=1)
    p_s = torch.softmax(student / temperature, dim=1)
    kl = (p_t * (p_t.log() - p_s.log())).sum(dim=1).mean() * temperature ** 2
    assert float(classes) == pytest.approx(float(kl), rel=1e-5)
    weights = 1.0 - torch.softmax(teacher, dim=1)[:, 0]  # the teacher's foreground probability
    assert float(vote) == pytest.approx(float(0.5 * weights[1] / max(float(weights.sum()), 1.0)), rel=1e-4)


def test_sampling_draws_the_asked_foreground_fraction():
    rng = np.random.default_rng(0)
    classes = np.zeros(10000, np.int64)
    classes[::50] = 3  # 2% foreground
    foreground = np.flatnonzero(classes)
    rows = np.concatenate([sample_rows(rng, classes, foreground, 256, 0.5) for _ in range(40)])
    assert abs((classes[rows] != 0).mean() - (0.5 + 0.5 * 0.02)) < 0.02
    uniform = np.concatenate([sample_rows(rng, classes, foreground, 256, 0.0) for _ in range(40)])
    assert (classes[uniform] != 0).mean() < 0.04


def test_score_counts_per_class_accuracy_and_vote_error():
    probs = np.eye(4, dtype=np.float32)[[0, 0, 1, 3, 3]]
    classes = np.array([0, 1, 1, 3, 2])
    votes = np.array([[0, 0], [0, 0], [0.3, 0.4], [0, 0], [0, 0]], np.float32)
    offsets = np.array([[9, 9], [0, 0], [0, 0], [0, 1], [0, 0]], np.float32)
    result = score(probs, votes, classes, offsets)
    assert result["accuracy"] == pytest.approx(3 / 5)
    assert result["per_class"]["wheelchair"]["accuracy"] == 0.5
    assert result["per_class"]["walker"]["accuracy"] == 0.0
    assert result["balanced_accuracy"] == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    assert result["vote_error_m"] == pytest.approx((0 + 0.5 + 1 + 0) / 4)
    assert "vote_error_m" not in result["per_class"]["background"]
    assert math.isclose(result["per_class"]["wheelchair"]["vote_error_m"], 0.25)


@pytest.mark.parametrize("flags, slow", [
    ("fpu sse avx2 avx512f avx512_vnni", True),
    ("fpu avx512f avx512_bf16", False),
    ("fpu avx512f amx_tile amx_bf16 amx_int8", False),
])
def test_bf16_warning_names_the_missing_cpu_flags(tmp_path, flags, slow):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n\nprocessor\t: 1\nflags\t\t: {flags}\n")
    warning = bf16_cpu_warning(str(cpuinfo))
    if slow:
        assert "amx_bf16" in warning and "avx512_bf16" in warning and str(cpuinfo) in warning
    else:
        assert warning is None


def test_bf16_warning_is_silent_where_the_cpu_flags_are_unknown(tmp_path):
    assert bf16_cpu_warning(str(tmp_path / "absent")) is None
    (tmp_path / "no-flags").write_text("processor\t: 0\n")
    assert bf16_cpu_warning(str(tmp_path / "no-flags")) is None


def test_voting_defaults_are_read_from_the_rust_config():
    """The trainer's voting defaults are config/voting.toml's (Rust's `VotingParams::default()`),
    support_votes included, not a copy."""
    import tomllib

    from drow_train.metadata import VOTING_DEFAULTS, VOTING_TOML, load_voting, validate_voting
    from drow_train import DrowTrainError

    with open(VOTING_TOML, "rb") as handle:
        assert VOTING_DEFAULTS == tomllib.load(handle)
    assert "support_votes" in VOTING_DEFAULTS and load_voting(None) == VOTING_DEFAULTS
    tuned = dict(VOTING_DEFAULTS, support_votes=2.89)
    assert validate_voting(tuned, "t") == tuned
    # A model exported before a field existed lacks it: it takes the default, as in Rust.
    older = {k: v for k, v in tuned.items() if k != "support_votes"}
    assert validate_voting(older, "t") == VOTING_DEFAULTS
    with pytest.raises(DrowTrainError, match="'blur_win' must be like 11"):
        validate_voting(dict(VOTING_DEFAULTS, blur_win=1.5), "t")
    with pytest.raises(DrowTrainError, match="unknown voting field"):
        validate_voting(dict(VOTING_DEFAULTS, blur=1), "t")

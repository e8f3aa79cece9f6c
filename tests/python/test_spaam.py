"""DR-SPAAM (`drow_train.spaam`): the sequence network, its training crops, the exported
one-scan step with the memory in and out, and the scan-layout shards it trains on."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from drow_train import DrowTrainError
from drow_train.evaluate import onnx_predictor
from drow_train.fake_shards import cutout_config, write_fake_scan_shards, write_fake_shards
from drow_train.metadata import VOTING_DEFAULTS, build_metadata, read_metadata, validate_metadata
from drow_train.onnx_export import parity_paths
from drow_train.shards import load_shards
from drow_train.spaam import DrSpaam, DrSpaamStep, crop_batch, flip_scans, margin, run_steps

from conftest import REPO, TRAIN_SCRIPTS

TOLERANCE = 1e-4


def _script(name, *args):
    return subprocess.run([sys.executable, os.path.join(TRAIN_SCRIPTS, name), *args],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def _network(time_steps=4, width=0.25):
    """An eval-mode network with non-trivial BatchNorm statistics."""
    torch.manual_seed(0)
    network = DrSpaam(time_steps, width=width).eval()
    for module in network.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.2, 0.2)
            module.running_var.uniform_(0.5, 1.5)
    return network


def _torch_step(network):
    step = DrSpaamStep(network).eval()

    def run(cutouts, memory, valid):
        with torch.no_grad():
            return [t.numpy() for t in step(*(torch.from_numpy(a) for a in (cutouts, memory, valid)))]

    return run


def test_one_scan_at_a_time_with_the_memory_equals_the_sequence():
    network = _network()
    scans = torch.rand(2, 4, 40, 48) * 2 - 1
    with torch.no_grad():
        logits, votes = network(scans)
    probs, step_votes = run_steps(_torch_step(network), scans.numpy(), (network.channels, network.length))
    np.testing.assert_allclose(probs, torch.softmax(logits, -1).numpy(), atol=1e-6)
    np.testing.assert_allclose(step_votes, votes.numpy(), atol=1e-6)
    # The memory matters: the same last scan after other scans gives other outputs.
    other = scans.clone()
    other[:, :-1] = torch.rand(2, 3, 40, 48)
    with torch.no_grad():
        assert not torch.allclose(network(other)[0], logits)


def test_a_crop_with_its_margin_gives_the_whole_scans_outputs_for_its_targets():
    network = _network(time_steps=4)
    rng = np.random.default_rng(1)
    scans = (rng.random((4, 50, 48), dtype=np.float32) * 2 - 1)
    classes = np.zeros(50, np.int64)
    classes[[2, 47]] = 3
    offsets = np.zeros((50, 2), np.float32)
    with torch.no_grad():
        whole = network(torch.from_numpy(scans)[None])[0]
    context = margin(4, network.window)
    assert context == 9
    for around in (3, None, 3, None, 1):
        cutouts, targets, picked, _ = crop_batch(scans, classes, offsets, rng, 8, context, around)
        if around == 3:
            assert (picked == 3).any()
        assert cutouts.shape == (4, 8 + 2 * context, 48)
        first = next(f for f in range(50) if np.array_equal(scans[:, f:f + cutouts.shape[1]], cutouts))
        np.testing.assert_array_equal(picked, classes[first + targets])
        with torch.no_grad():
            cropped = network(torch.from_numpy(np.ascontiguousarray(cutouts))[None], torch.from_numpy(targets)[None])[0]
        np.testing.assert_allclose(cropped.numpy(), whole[first + targets].numpy(), atol=1e-5)


def test_foreground_crops_draw_each_class_equally_whatever_its_share_of_beams():
    from types import SimpleNamespace
    from drow_train.trainer import ScanPool, TrainOptions, scan_batches
    n, samples = 120, 48
    classes = np.zeros((6, n), np.int64)
    classes[:5, 10:40] = 3  # persons: 150 beams in five scans
    classes[5, 90:92] = 2   # walkers: 2 beams in one scan
    shard = SimpleNamespace(count=6, classes=classes, offsets=np.zeros((6, n, 2), np.float32),
                            cutouts=np.zeros((6, 2, n, samples), np.float32))
    pool = ScanPool([shard])
    assert {c: rows.tolist() for c, rows in pool.scans_with().items()} == {2: [5], 3: [0, 1, 2, 3, 4]}
    options = TrainOptions(shards="", out="", fg_fraction=1.0, flip=False, target_noise=0.0)
    draw = scan_batches(pool, options, 32, np.random.default_rng(0), SimpleNamespace(time_steps=2, window=7))
    crops = [draw()[1] for _ in range(200)]
    assert all((c != 0).any() for c in crops)
    walker_crops = sum(int((c == 2).any()) for c in crops)
    assert 70 <= walker_crops <= 130, walker_crops


def test_a_flipped_scan_is_the_mirrored_scene():
    scans = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    classes = np.array([0, 1, 3])
    offsets = np.array([[0.1, 0.2], [0.3, 0.4], [-0.5, 0.6]], np.float32)
    flipped, c, o = flip_scans(scans, classes, offsets)
    np.testing.assert_array_equal(flipped[1, 0], scans[1, 2, ::-1])
    np.testing.assert_array_equal(c, [3, 1, 0])
    np.testing.assert_allclose(o[0], [0.5, 0.6])


def test_it_trains_on_scan_shards_exports_its_step_and_re_exports(tmp_path):
    shards = write_fake_scan_shards(str(tmp_path / "scans"), 3, ((6, "train", "sick-s300"), (2, "val", "sick-s300")))
    out = str(tmp_path / "model")
    done = _script("train.py", "--shards", shards, "--out", out, "--width", "0.25", "--smoke", "--fg-fraction", "0.5")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "fusion spaam, T=3" in done.stdout
    name = "dr-spaam-t3-w25"
    path = os.path.join(out, f"{name}.onnx")
    meta = read_metadata(path)
    assert (meta["fusion"], meta["architecture"], meta["cutout"]["time_steps"]) == ("spaam", "dr-spaam", 1)
    assert meta["memory"]["time_steps"] == 3 and meta["memory"]["window"] == 7 and meta["memory"]["samples"] == 12
    parity = {kind: np.load(p) for kind, p in parity_paths(path).items()}
    assert parity["input"].shape == (1, 3, 60, 48) and parity["probs"].shape == (60, 4)
    probs, votes = onnx_predictor(path)(parity["input"])
    np.testing.assert_allclose(probs, parity["probs"], atol=TOLERANCE)
    np.testing.assert_allclose(votes, parity["votes"], atol=TOLERANCE)

    # The int8 step, calibrated on scan sequences with their memory, within its recorded deviation.
    int8 = os.path.join(out, f"{name}-int8.onnx")
    int8_meta = read_metadata(int8)
    assert int8_meta["quantization"] == "int8-qdq" and int8_meta["memory"] == meta["memory"]
    deviation = int8_meta["metrics"]["parity_max_abs_deviation"]
    probs, votes = onnx_predictor(int8)(parity["input"])
    assert np.abs(probs - parity["probs"]).max() <= deviation["probs"] + 1e-6
    assert np.abs(votes - parity["votes"]).max() <= deviation["votes"] + 1e-6
    assert "val" in int8_meta["metrics"], "the int8 step was scored on the validation scans"

    again = _script("export.py", "--checkpoint", os.path.join(out, f"{name}.pt"), "--out", str(tmp_path / "re"))
    assert again.returncode == 0, again.stdout + again.stderr
    for kind in ("", "-int8"):
        assert read_metadata(os.path.join(tmp_path, "re", f"{name}{kind}.onnx"))["memory"] == meta["memory"]


def test_the_layouts_do_not_mix(tmp_path):
    scans = write_fake_scan_shards(str(tmp_path / "scans"), 3)
    beams = write_fake_shards(str(tmp_path / "beams"), 1)
    done = _script("train.py", "--shards", beams, "--out", str(tmp_path / "a"), "--fusion", "spaam", "--smoke")
    assert done.returncode == 2 and "--scan-history" in done.stderr, done.stderr
    done = _script("train.py", "--shards", scans, "--out", str(tmp_path / "b"), "--fusion", "late", "--smoke")
    assert done.returncode == 2 and "--fusion spaam" in done.stderr, done.stderr
    done = _script("train.py", "--shards", scans, "--val-shards", beams, "--out", str(tmp_path / "c"), "--smoke")
    assert done.returncode == 2 and "scan history" in done.stderr, done.stderr


def test_a_bad_scan_shard_names_its_row_and_beam(tmp_path):
    root = write_fake_scan_shards(str(tmp_path / "scans"), 2, ((4, "train", "sick-s300"),), beams=30)
    assert load_shards(root).scan_history == 2
    cutouts = os.path.join(root, "shard-00000.cutouts.npy")
    array = np.load(cutouts)
    array[2, 1, 17, 5] = np.nan
    np.save(cutouts, array)
    with pytest.raises(DrowTrainError, match=r"shard-00000.cutouts.npy: row 2 beam 17: cutout value is NaN"):
        load_shards(root)
    with open(os.path.join(root, "manifest.json"), encoding="utf-8") as handle:
        manifest = json.load(handle)
    manifest["shards"][0]["beams"] = 31
    with open(os.path.join(root, "manifest.json"), "w", encoding="utf-8") as handle:
        json.dump(manifest, handle)
    with pytest.raises(DrowTrainError, match=r"expected float32 \(4, 2, 31, 48\)"):
        load_shards(root)


def test_only_a_dr_spaam_model_has_a_memory():
    training = {"steps": 1, "batch_size": 2, "wall_s": 0.0, "device": "cpu", "seed": 0, "precision": "fp32"}
    memory = {"channels": 64, "samples": 12, "window": 7, "alpha": 0.5, "embedding": 32, "time_steps": 5}

    def meta(fusion, mem):
        return build_metadata("m", fusion, cutout_config(1), VOTING_DEFAULTS, {"shards": [], "class_counts": [1, 0, 0, 0]},
                              training, {}, memory=mem)

    assert validate_metadata(meta("spaam", memory), "m.onnx")["architecture"] == "dr-spaam"
    with pytest.raises(DrowTrainError, match="needs the metadata field 'memory'"):
        validate_metadata(meta("spaam", None), "m.onnx")
    with pytest.raises(DrowTrainError, match="belongs to DR-SPAAM models"):
        validate_metadata(meta("none", memory), "m.onnx")
    with pytest.raises(DrowTrainError, match=r"memory.window' is 0"):
        validate_metadata(meta("spaam", {**memory, "window": 0}), "m.onnx")


def test_quantize_py_calibrates_a_trained_step_on_scan_shards_and_refuses_the_other_layout(tmp_path):
    shards = write_fake_scan_shards(str(tmp_path / "scans"), 2, ((4, "train", "sick-s300"), (2, "val", "sick-s300")))
    beams = write_fake_shards(str(tmp_path / "beams"), 1)
    out = str(tmp_path / "model")
    done = _script("train.py", "--shards", shards, "--out", out, "--width", "0.25", "--smoke", "--no-int8")
    assert done.returncode == 0, done.stdout + done.stderr
    model = os.path.join(out, "dr-spaam-t2-w25.onnx")
    assert not os.path.exists(model.replace(".onnx", "-int8.onnx"))
    done = _script("quantize.py", "--model", model, "--shards", beams)
    assert done.returncode == 2 and "trains on whole scans" in done.stderr, done.stderr
    done = _script("quantize.py", "--model", model, "--shards", shards, "--val-max", "120")
    assert done.returncode == 0, done.stdout + done.stderr
    assert read_metadata(model.replace(".onnx", "-int8.onnx"))["quantization"] == "int8-qdq"

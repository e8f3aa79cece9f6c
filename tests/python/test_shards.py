"""Reading `drow-shards/1` directories: the contract, and clear errors for bad exports."""

import json
import os

import numpy as np
import pytest

from drow_train import DrowTrainError
from drow_train.fake_shards import write_fake_shards
from drow_train.shards import Pool, load_shards, split_data


@pytest.fixture
def shard_dir(tmp_path):
    return write_fake_shards(str(tmp_path / "shards"), time_steps=2,
                             shards=((120, "train", "sick-s300"), (80, None, "hokuyo-utm30lx"), (40, "val", "sick-s300")))


def _edit_manifest(root, change):
    path = os.path.join(root, "manifest.json")
    with open(path) as handle:
        manifest = json.load(handle)
    change(manifest)
    with open(path, "w") as handle:
        json.dump(manifest, handle)


def test_loads_the_contract(shard_dir):
    shards = load_shards(shard_dir)
    assert shards.time_steps == 2 and shards.samples == 48
    assert [s.count for s in shards.shards] == [120, 80, 40]
    assert [s.split for s in shards.shards] == ["train", None, "val"]
    assert sum(shards.class_counts) == 240
    assert shards.shards[0].cutouts.shape == (120, 2, 48) and shards.shards[0].cutouts.dtype == np.float32
    assert shards.cutout["variant"] == "fixed"


def test_split_uses_manifest_val_then_holdout(shard_dir):
    shards = load_shards(shard_dir)
    train, val, source = split_data(shards, None, 0.1)
    assert [s.count for s in train] == [120, 80] and [s.count for s in val] == [40]
    assert source == "manifest split 'val'"
    _edit_manifest(shard_dir, lambda m: m["shards"][2].update(split="test"))
    train, val, source = split_data(load_shards(shard_dir), None, 0.25)
    assert [s.count for s in train] == [90, 60] and [s.count for s in val] == [30, 20]
    assert np.array_equal(val[0].classes, shards.shards[0].classes[90:])  # the tail, not a random pick
    assert "last 25%" in source


def test_pool_gathers_across_shards_in_order(shard_dir):
    shards = load_shards(shard_dir)
    pool = Pool(shards.shards)
    rows = np.array([239, 0, 130, 5, 119, 120, 130])
    cutouts, classes, offsets = pool.gather(rows)
    expected = [(2, 39), (0, 0), (1, 10), (0, 5), (0, 119), (1, 0), (1, 10)]  # (shard, row)
    for got, (shard, row) in enumerate(expected):
        source = shards.shards[shard]
        assert np.array_equal(cutouts[got], source.cutouts[row])
        assert classes[got] == source.classes[row]
        assert np.array_equal(offsets[got], source.offsets[row])


@pytest.mark.parametrize("break_it,message", [
    (lambda root: os.remove(os.path.join(root, "manifest.json")), "manifest.json: missing"),
    (lambda root: open(os.path.join(root, "manifest.json"), "w").write("{not json"), "invalid JSON"),
    (lambda root: _edit_manifest(root, lambda m: m.update(format="drow-shards/0")), "field 'format'"),
    (lambda root: _edit_manifest(root, lambda m: m["cutout"].pop("width_m")), "'cutout.width_m' is missing"),
    (lambda root: _edit_manifest(root, lambda m: m["cutout"].update(variant="odd")), "'cutout.variant'"),
    (lambda root: _edit_manifest(root, lambda m: m["shards"][0].update(count=99)), "expected float32 (99, 2, 48)"),
    (lambda root: _edit_manifest(root, lambda m: m["shards"][1].update(split="dev")), "field 'split'"),
    (lambda root: _edit_manifest(root, lambda m: m["shards"][0].update(classes="../x.npy")), "must name a file"),
    (lambda root: _edit_manifest(root, lambda m: m.update(class_counts=[1, 2, 3, 4])), "'class_counts'"),
    (lambda root: os.remove(os.path.join(root, "shard-00001.offsets.npy")), "shard-00001.offsets.npy: missing"),
])
def test_malformed_exports_name_file_and_field(shard_dir, break_it, message):
    break_it(shard_dir)
    with pytest.raises(DrowTrainError) as caught:
        load_shards(shard_dir)
    assert message in str(caught.value)
    assert shard_dir in str(caught.value)


@pytest.mark.parametrize("file,value,message", [
    ("shard-00001.cutouts.npy", np.nan, "row 7: cutout value is NaN or infinite"),
    ("shard-00001.cutouts.npy", 29.99, "row 7: cutout value outside [-1, 1]"),
    ("shard-00001.classes.npy", 4, "row 7: class 4 not in 0..3"),
    ("shard-00001.offsets.npy", np.inf, "row 7: offset is NaN or infinite"),
])
def test_bad_values_name_the_row(shard_dir, file, value, message):
    path = os.path.join(shard_dir, file)
    array = np.load(path)
    array[7] = value
    np.save(path, array)
    with pytest.raises(DrowTrainError) as caught:
        load_shards(shard_dir)
    assert file in str(caught.value) and message in str(caught.value)


def test_wrong_dtype_is_refused(shard_dir):
    path = os.path.join(shard_dir, "shard-00000.cutouts.npy")
    np.save(path, np.load(path).astype(np.float64))
    with pytest.raises(DrowTrainError, match="expected float32 .* got float64"):
        load_shards(shard_dir)

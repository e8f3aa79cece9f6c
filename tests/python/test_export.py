"""End to end: a smoke training run on fake shards, exported to ONNX fp32 and int8; ONNX
Runtime must reproduce the parity files and the metadata must follow `drow-model/1`."""

import json
import os
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from drow_train.metadata import VOTING_DEFAULTS, read_metadata
from drow_train.fake_shards import cutout_config, write_fake_shards
from drow_train.metadata import build_metadata, default_name
from drow_train.model import Drow3
from drow_train import DrowTrainError
from drow_train.evaluate import torch_predictor
from drow_train.onnx_export import export_fp32, parity_paths, time_major_sum

from conftest import REPO, TRAIN_SCRIPTS

TOLERANCE = 1e-4


def _script(name, *args):
    return subprocess.run([sys.executable, os.path.join(TRAIN_SCRIPTS, name), *args],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def _run_onnx(path, cutouts):
    session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["cutouts"]
    assert [o.name for o in session.get_outputs()] == ["probs", "votes"]
    return session.run(["probs", "votes"], {"cutouts": cutouts})


def _check_model(path, cutout, fusion, quantization, tolerance):
    """Parity within `tolerance` (None: int8, whose deviation must be the one its metadata
    reports and small enough to keep the decisions), dynamic N, and the metadata fields."""
    time_steps = cutout["time_steps"]
    parity = {kind: np.load(p) for kind, p in parity_paths(path).items()}
    assert parity["input"].shape == (64, time_steps, 48) and parity["input"].dtype == np.float32
    probs, votes = _run_onnx(path, parity["input"])
    assert probs.shape == (64, 4) and votes.shape == (64, 2)
    deviation = {"probs": float(np.abs(probs - parity["probs"]).max()),
                 "votes": float(np.abs(votes - parity["votes"]).max())}
    if tolerance is None:
        # A smoke-trained model's int8 accuracy is noise (its argmax agreement was 0.891 on an
        # AVX2 EPYC, above 0.9 elsewhere): only what holds on every CPU is asserted, that the
        # export recorded the deviation this CPU's ONNX Runtime measures and that it is finite.
        # The shipped int8 models' accuracy is checked by tests/models/parity.rs.
        recorded = read_metadata(path)["metrics"]["parity_max_abs_deviation"]
        assert recorded == pytest.approx(deviation, abs=1e-6)
        assert all(np.isfinite(v) for v in deviation.values())
    else:
        assert max(deviation.values()) <= tolerance
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-5)  # softmax is in the graph
    one, _ = _run_onnx(path, parity["input"][:1])  # N is dynamic
    np.testing.assert_allclose(one[0], probs[0], atol=1e-5)

    meta = read_metadata(path)
    raw = json.loads({p.key: p.value for p in onnx.load(path).metadata_props}["drow"])
    assert raw == meta
    assert meta["format"] == "drow-model/1" and meta["architecture"] == "drow3"
    assert meta["classes"] == ["background", "wheelchair", "walker", "person"]
    assert meta["fusion"] == fusion and meta["quantization"] == quantization
    assert meta["cutout"] == cutout  # the manifest's object, verbatim
    assert meta["voting"] == VOTING_DEFAULTS
    assert set(meta["training"]) == {"steps", "batch_size", "wall_s", "device", "seed", "precision"}
    assert meta["training"]["device"] == "cpu" and meta["training"]["steps"] >= 1
    assert len(meta["trained_on"]["class_counts"]) == 4
    return meta


def _weight_range(path):
    """The smallest and largest quantised weight of an int8 model (its int8 tensors of more
    than one value; zero points are scalars)."""
    from onnx import numpy_helper

    weights = [numpy_helper.to_array(t) for t in onnx.load(path).graph.initializer
               if t.data_type == onnx.TensorProto.INT8 and int(np.prod(t.dims)) > 1]
    assert weights, f"{path}: no int8 weights"
    return min(int(w.min()) for w in weights), max(int(w.max()) for w in weights)


def test_shipped_int8_models_have_7_bit_weights():
    """8-bit weights saturate ONNX Runtime's int8 convolutions on x86 CPUs without VNNI."""
    models = sorted(f for f in os.listdir(os.path.join(REPO, "models")) if f.endswith("-int8.onnx"))
    assert models, "no shipped int8 models"
    for name in models:
        low, high = _weight_range(os.path.join(REPO, "models", name))
        assert -64 <= low and high <= 64, f"{name}: weights in [{low}, {high}], not 7 bits"


@pytest.mark.parametrize("fusion,time_steps,precision", [("none", 1, "fp32"), ("late", 3, "fp32"), ("late", 3, "bf16"), ("mid", 3, "fp32")])
def test_smoke_train_and_export(tmp_path, fusion, time_steps, precision):
    shards = write_fake_shards(str(tmp_path / "shards"), time_steps, ((600, "train", "sick-s300"),
                                                                      (200, "val", "sick-s300")))
    out = str(tmp_path / "model")
    done = _script("train.py", "--shards", shards, "--out", out, "--fusion", fusion, "--smoke", "--seed", "3",
                   "--precision", precision)
    assert done.returncode == 0, done.stdout + done.stderr
    name = default_name(fusion, time_steps)
    assert "1,518,918 parameters" in done.stdout

    fp32 = _check_model(os.path.join(out, f"{name}.onnx"), cutout_config(time_steps), fusion, None, TOLERANCE)
    assert fp32["name"] == name
    # bf16 training still exports fp32 graphs: _check_model held them to the fp32 tolerance.
    assert fp32["training"]["precision"] == precision
    assert fp32["trained_on"]["shards"][0]["sequence"] == "fake-0"
    assert fp32["metrics"]["val"]["samples"] == 200
    # int8 is checked against the PyTorch fp32 outputs, so only to quantisation accuracy.
    int8 = _check_model(os.path.join(out, f"{name}-int8.onnx"), cutout_config(time_steps), fusion, "int8-qdq", None)
    assert {k: v for k, v in int8.items() if k not in ("quantization", "metrics")} == \
        {k: v for k, v in fp32.items() if k not in ("quantization", "metrics")}
    assert set(int8["metrics"]) >= {"val", "fp32_val", "parity_max_abs_deviation", "calibration_percentile"}
    # The smoke run asks for five draws of 64 cutouts and has 256: five parts, each fed whole.
    assert (int8["metrics"]["calibration_draws"], int8["metrics"]["calibration_samples"]) == (5, 256)
    int8_ops = {n.op_type for n in onnx.load(os.path.join(out, f"{name}-int8.onnx")).graph.node}
    assert "QuantizeLinear" in int8_ops
    assert ("Split" in int8_ops and "ReduceSum" not in int8_ops) == (fusion != "none"), int8_ops
    low, high = _weight_range(os.path.join(out, f"{name}-int8.onnx"))
    assert -64 <= low and high <= 64 and high - low > 64, (low, high)

    with open(os.path.join(out, f"{name}.report.json")) as handle:
        report = json.load(handle)
    assert report["parameters"] == 1_518_918 and report["history"][-1]["step"] == fp32["training"]["steps"]
    assert os.path.exists(os.path.join(out, f"{name}.pt"))

    if fusion == "none":  # re-export from the checkpoint alone gives the same network
        again = _script("export.py", "--checkpoint", os.path.join(out, f"{name}.pt"), "--out", str(tmp_path / "re"),
                        "--no-int8")
        assert again.returncode == 0, again.stdout + again.stderr
        reexported = os.path.join(tmp_path, "re", f"{name}.onnx")
        original_probs, _ = _run_onnx(os.path.join(out, f"{name}.onnx"), np.load(parity_paths(reexported)["input"]))
        np.testing.assert_allclose(original_probs, np.load(parity_paths(reexported)["probs"]), atol=TOLERANCE)
        _check_requantization(os.path.join(out, f"{name}.onnx"), shards)


def test_a_narrow_network_trains_exports_and_loads_back(tmp_path):
    """`--width 0.25`: the name and metadata say so, the checkpoint re-exports to the same
    network, and the folded ONNX graph alone loads back (fine-tuning's starting point)."""
    from drow_train.init_weights import load_source

    shards = write_fake_shards(str(tmp_path / "shards"), 3, ((600, "train", "sick-s300"), (200, "val", "sick-s300")))
    out = str(tmp_path / "model")
    done = _script("train.py", "--shards", shards, "--out", out, "--fusion", "late", "--width", "0.25", "--smoke",
                   "--no-int8")
    assert done.returncode == 0, done.stdout + done.stderr
    name = "drow3-lf-t3-w25"
    assert "width 0.25, 96,342 parameters" in done.stdout
    meta = _check_model(os.path.join(out, f"{name}.onnx"), cutout_config(3), "late", None, TOLERANCE)
    assert meta["name"] == name and meta["width"] == 0.25

    again = _script("export.py", "--checkpoint", os.path.join(out, f"{name}.pt"), "--out", str(tmp_path / "re"),
                    "--no-int8")
    assert again.returncode == 0, again.stdout + again.stderr
    assert read_metadata(os.path.join(tmp_path, "re", f"{name}.onnx"))["width"] == 0.25

    alone = tmp_path / "alone"
    alone.mkdir()
    onnx_only = str(alone / f"{name}.onnx")
    with open(os.path.join(out, f"{name}.onnx"), "rb") as src, open(onnx_only, "wb") as dst:
        dst.write(src.read())
    network, loaded_meta = load_source(onnx_only, dropout=0.25)
    assert network.width == 0.25 and loaded_meta["width"] == 0.25
    parity = {kind: np.load(p) for kind, p in parity_paths(os.path.join(out, f"{name}.onnx")).items()}
    with torch.no_grad():
        logits, votes = network.eval()(torch.from_numpy(parity["input"]))
    np.testing.assert_allclose(torch.softmax(logits, -1).numpy(), parity["probs"], atol=TOLERANCE)
    np.testing.assert_allclose(votes.numpy(), parity["votes"], atol=TOLERANCE)


def test_a_narrow_network_distils_a_trained_one(tmp_path):
    """`--teacher`: the teacher's terms are in the loss and the history, its name in the
    student's metadata; a teacher of other cutouts or an int8 one is refused, naming it."""
    shards = write_fake_shards(str(tmp_path / "shards"), 3, ((600, "train", "sick-s300"), (200, "val", "sick-s300")))
    teacher_dir = str(tmp_path / "teacher")
    done = _script("train.py", "--shards", shards, "--out", teacher_dir, "--fusion", "late", "--smoke", "--no-int8")
    assert done.returncode == 0, done.stdout + done.stderr
    teacher = os.path.join(teacher_dir, "drow3-lf-t3.onnx")
    student_dir = str(tmp_path / "student")
    done = _script("train.py", "--shards", shards, "--out", student_dir, "--fusion", "late", "--width", "0.25",
                   "--smoke", "--no-int8", "--teacher", teacher, "--distill-temperature", "3")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "distilling drow3-lf-t3 (1,518,918 parameters): weight 1, temperature 3" in done.stdout
    meta = read_metadata(os.path.join(student_dir, "drow3-lf-t3-w25.onnx"))
    assert meta["width"] == 0.25
    assert meta["training"]["distillation"] == {"teacher": "drow3-lf-t3", "teacher_file": "drow3-lf-t3.onnx",
                                                "weight": 1.0, "temperature": 3.0}
    with open(os.path.join(student_dir, "drow3-lf-t3-w25.report.json")) as handle:
        history = json.load(handle)["history"]
    # A fresh student disagrees with the teacher: both terms are there and positive.
    assert history and all(entry["distill_classes"] > 0 and entry["distill_votes_m"] > 0 for entry in history)

    other = write_fake_shards(str(tmp_path / "t2"), 2, ((50, "train", "sick-s300"),))
    done = _script("train.py", "--shards", other, "--out", str(tmp_path / "x"), "--smoke", "--teacher", teacher)
    assert done.returncode == 2 and done.stderr.startswith("train: error: --teacher "), done.stderr
    assert teacher in done.stderr and "cutouts" in done.stderr
    int8 = os.path.join(REPO, "models", "drow3-lf-t5-int8.onnx")
    done = _script("train.py", "--shards", other, "--out", str(tmp_path / "x"), "--smoke", "--teacher", int8)
    assert done.returncode == 2 and done.stderr.startswith(f"train: error: --teacher: {int8}: a int8-qdq model"), done.stderr
    done = _script("train.py", "--shards", other, "--out", str(tmp_path / "x"), "--smoke", "--distill-weight", "2")
    assert done.returncode == 2 and "need --teacher" in done.stderr, done.stderr


def test_a_width_in_the_metadata_must_be_a_positive_number():
    from drow_train import DrowTrainError
    from drow_train.metadata import validate_metadata

    meta = build_metadata("drow3-t1", "none", cutout_config(1), VOTING_DEFAULTS,
                          {"shards": [], "class_counts": [1, 0, 0, 0]},
                          {"steps": 1, "batch_size": 2, "wall_s": 0.0, "device": "cpu", "seed": 0, "precision": "fp32"},
                          {}, width=0.5)
    assert validate_metadata(dict(meta), "m")["width"] == 0.5
    assert validate_metadata({k: v for k, v in meta.items() if k != "width"}, "old")["width"] == 1.0
    for bad in (0, -0.5, "half", True):
        with pytest.raises(DrowTrainError, match="'width'"):
            validate_metadata(dict(meta, width=bad), "m")


def _check_requantization(fp32_path, shards):
    """scripts/train/quantize.py on a tuned model: the int8 model takes its voting and the record
    of the tuning, and the report's int8 entry follows."""
    from drow_train.metadata import set_metadata

    model = onnx.load(fp32_path)
    meta = read_metadata(fp32_path)
    meta["voting"] = dict(meta["voting"], class_weights=[1.0, 0.5, 0.75])
    meta["metrics"] = dict(meta["metrics"], voting_tuning={"trials": 3, "objective": "per-class+agnostic"})
    set_metadata(model, meta)
    onnx.save(model, fp32_path)
    done = _script("quantize.py", "--model", fp32_path, "--shards", shards)
    assert done.returncode == 0, done.stdout + done.stderr
    int8_path = fp32_path[:-len(".onnx")] + "-int8.onnx"
    int8 = read_metadata(int8_path)
    assert int8["voting"] == meta["voting"]
    assert int8["metrics"]["voting_tuning"] == {"trials": 3, "objective": "per-class+agnostic"}
    with open(fp32_path[:-len(".onnx")] + ".report.json") as handle:
        report = json.load(handle)
    assert report["onnx"]["int8"]["parity_max_abs_deviation"] == int8["metrics"]["parity_max_abs_deviation"]


@pytest.mark.parametrize("fusion,name", [("early", "drow3-ef-t5"), ("mid", "drow3-mf-t5"), ("late", "drow3-lf-t5")])
def test_every_fusion_exports_with_parity(tmp_path, fusion, name):
    """Late and mid fusion export their sum over time as a time-major Split + Sum (what ONNX
    Runtime's int8 NHWC pipeline carries), with PyTorch's outputs on any batch size."""
    torch.manual_seed(0)
    network = Drow3(fusion, 5).eval()
    meta = build_metadata(name, fusion, cutout_config(5), VOTING_DEFAULTS,
                          {"shards": [], "class_counts": [1, 0, 0, 0]},
                          {"steps": 0, "batch_size": 0, "wall_s": 0.0, "device": "cpu", "seed": 0, "precision": "fp32"}, {})
    path = str(tmp_path / f"{name}.onnx")
    rng = np.random.default_rng(0)
    deviation = export_fp32(network, meta, path, rng.uniform(-1, 1, (64, 5, 48)).astype(np.float32))
    assert max(deviation.values()) <= TOLERANCE
    assert read_metadata(path)["fusion"] == fusion
    model = onnx.load(path)
    ops = [n.op_type for n in model.graph.node]
    summed = fusion != "early"
    assert ("Split" in ops and "Sum" in ops and "ReduceSum" not in ops) == summed, ops
    for beams in (1, 37):  # beams of different scans never mix, whatever N
        cutouts = rng.uniform(-1, 1, (beams, 5, 48)).astype(np.float32)
        expected = torch_predictor(network)(cutouts)
        for got, want in zip(_run_onnx(path, cutouts), expected):
            np.testing.assert_allclose(got, want, atol=TOLERANCE)
    if summed:
        with pytest.raises(DrowTrainError, match="expected one ReduceSum"):
            time_major_sum(model, 5, path)


@pytest.mark.parametrize("args,message", [
    (["--shards", "/nonexistent/shards"], "/nonexistent/shards: shard directory does not exist"),
    (["--fusion", "none"], "fusion 'none' takes one scan but the cutouts have T=2"),
])
def test_cli_errors_are_one_line(tmp_path, args, message):
    shards = write_fake_shards(str(tmp_path / "shards"), 2, ((50, "train", "sick-s300"),))
    argv = ["--shards", shards, "--out", str(tmp_path / "out"), "--smoke"]
    done = _script("train.py", *(argv + args))
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0, done.stderr
    assert done.stderr.startswith("train: error: ") and message in done.stderr


@pytest.mark.skipif(not os.environ.get("DROW_TEST_SHARDS"),
                    reason="set DROW_TEST_SHARDS=DIR to smoke-train on real `drow dataset export` shards")
def test_smoke_on_real_shards(tmp_path):
    from drow_train.shards import load_shards

    shards = load_shards(os.environ["DROW_TEST_SHARDS"])
    done = _script("train.py", "--shards", shards.root, "--out", str(tmp_path), "--smoke")
    assert done.returncode == 0, done.stdout + done.stderr
    fusion = "none" if shards.time_steps == 1 else "late"
    (model,) = [f for f in os.listdir(tmp_path) if f.endswith(".onnx") and not f.endswith("-int8.onnx")]
    _check_model(str(tmp_path / model), shards.cutout, fusion, None, TOLERANCE)


@pytest.mark.parametrize("model,message", [
    ("drow3-t1", "fusion 'none' has no sum over time to rewrite"),
    ("drow3-lf-t5", "expected one ReduceSum (the sum over time), found 0"),  # shipped already rewritten
])
def test_time_major_rewrite_refuses_what_it_cannot_rewrite(tmp_path, model, message):
    done = _script("time_major_sum.py", "--model", os.path.join(REPO, "models", f"{model}.onnx"),
                   "--out", str(tmp_path / "out.onnx"))
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0, done.stderr
    assert message in done.stderr and not os.path.exists(tmp_path / "out.onnx")


def _untrained_export(tmp_path, name, fusion, time_steps, rng):
    """An untrained network of `fusion` exported as `tmp_path/NAME.onnx` (its parity input drawn
    from `rng`); returns the path."""
    torch.manual_seed(0)
    meta = build_metadata(name, fusion, cutout_config(time_steps), VOTING_DEFAULTS,
                          {"shards": [], "class_counts": [1, 0, 0, 0]},
                          {"steps": 0, "batch_size": 0, "wall_s": 0.0, "device": "cpu", "seed": 0, "precision": "fp32"}, {})
    path = str(tmp_path / f"{name}.onnx")
    export_fp32(Drow3(fusion, time_steps).eval(), meta, path, rng.uniform(-1, 1, (64, time_steps, 48)).astype(np.float32))
    return path


def _input_step(int8_path):
    """The quantisation step of an int8 model's input (the cutouts)."""
    from onnx import numpy_helper

    model = onnx.load(int8_path)
    constants = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    quantize_input = next(n for n in model.graph.node if n.op_type == "QuantizeLinear")  # the cutouts'
    return float(constants[quantize_input.input[1]])


def test_a_few_outliers_do_not_set_the_int8_ranges(tmp_path):
    """Activation ranges are percentiles of the calibration activations: one extreme input value
    among 245,760 leaves the input's quantisation step as fine as the others need."""
    from drow_train.quantize import quantize_model

    rng = np.random.default_rng(0)
    path = _untrained_export(tmp_path, "drow3-lf-t5", "late", 5, rng)
    calibration = rng.uniform(-0.1, 0.1, (1024, 5, 48)).astype(np.float32)
    calibration[7, 2, 30] = 1.0
    # One draw: the percentile alone must leave the outlier out (a median over draws would too).
    step = _input_step(quantize_model(path, calibration, draws=1))
    assert step < 0.25 / 255, f"input quantisation step {step:.2e}: the outlier set the range (min-max: {1.1 / 255:.2e})"


def test_one_unusual_calibration_draw_does_not_set_the_int8_ranges(tmp_path):
    """Each range is the median over the draws: one draw of wider inputs among five leaves the
    input's quantisation step at what the other four need; calibrated as one draw, it sets it."""
    from drow_train.quantize import calibration_parts, quantize_model

    rng = np.random.default_rng(0)
    path = _untrained_export(tmp_path, "drow3-t1", "none", 1, rng)
    calibration = rng.uniform(-0.1, 0.1, (640, 1, 48)).astype(np.float32)
    calibration[3::5] *= 10  # the fourth draw's rows: inputs ten times wider
    parts = calibration_parts(calibration, 5)
    assert [len(p) for p in parts] == [128] * 5 and np.abs(parts[3]).max() > 0.5 >= np.abs(parts[2]).max()

    def input_step(draws):
        return _input_step(quantize_model(path, calibration, str(tmp_path / f"int8-{draws}.onnx"), draws=draws))

    assert input_step(5) < 0.25 / 255, "the median of five draws follows the four alike"
    assert input_step(1) > 1.5 / 255, "one draw of the same cutouts takes the wide rows' range"

"""scripts/model_card.py: cards and the Table II layout from evaluation JSONs."""

import importlib.util
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
spec = importlib.util.spec_from_file_location("model_card", os.path.join(ROOT, "scripts", "model_card.py"))
model_card = importlib.util.module_from_spec(spec)
spec.loader.exec_module(model_card)


def eval_json(auc):
    classes = {c: {"labels": 10, "auc": auc, "peak_f1": auc, "eer": auc} for c in model_card.CLASSES}
    classes["wheelchair"] = {"labels": 0, "auc": None, "peak_f1": None, "eer": None}
    return {"labelled_frames": 5, "results": [{"radius": 0.5, "classes": classes}, {"radius": 0.3, "classes": classes}]}


def write_eval(tmp_path, name, fusion, t, odometry, auc, real=None):
    d = tmp_path / name
    d.mkdir()
    meta = {"fusion": fusion, "cutout": {"time_steps": t, "variant": "fixed", "odometry": odometry}, "metrics": {}}
    sets = {"sim-test": eval_json(auc)}
    if real is not None:
        sets["leigh"], sets["leigh-region"] = eval_json(real[0]), eval_json(real[1])
    (d / "evaluation.json").write_text(json.dumps({"name": name, "meta": meta, "sets": sets}))
    return str(d)


def test_table2_orders_rows_and_skips_int8(tmp_path):
    dirs = [write_eval(tmp_path, "drow3-lf-t5", "late", 5, "rotation", 0.7),
            write_eval(tmp_path, "drow3-t1", "none", 1, "none", 0.5, real=(0.3, 0.8)),
            write_eval(tmp_path, "drow3-t1-int8", "none", 1, "none", 0.4)]
    _, text = model_card.table2(dirs)
    rows = [line for line in text.splitlines() if line.startswith("| none") or line.startswith("| late")]
    assert rows[0].startswith("| none | 1 | - | `drow3-t1` | – | 50.0")
    assert rows[0].endswith("| 30.0 | 80.0 |"), "Leigh whole scan, then its labelled region"
    assert rows[1].startswith("| late | 5 | odometry | `drow3-lf-t5`") and rows[1].endswith("| – | – |")
    assert "int8" not in text


def test_readme_section_is_replaced_not_duplicated(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# Models\n")
    model_card.update_readme(str(readme), "drow3-t1", "first")
    model_card.update_readme(str(readme), "drow3-t1", "second")
    text = readme.read_text()
    assert text.count("<!-- model-card: drow3-t1 -->") == 1
    assert "second" in text and "first" not in text and text.startswith("# Models\n")


def test_profile_sets_get_their_own_table(tmp_path):
    ev = {"name": "drow3-t1", "meta": None,
          "sets": {"sim-test": eval_json(0.5), "profile-sick-s300": eval_json(0.6), "profile-generic-360": eval_json(0.4)}}
    long_rows = model_card.metrics_table(ev)
    assert "profile-" not in long_rows and "| sim-test | 0.5 m | person |" in long_rows
    rows = model_card.profile_table(ev).splitlines()[2:]
    assert rows == ["| `sick-s300` | 5 | – | 60.0 | 60.0 | 60.0 | 60.0 |",
                    "| `generic-360` | 5 | – | 40.0 | 40.0 | 40.0 | 40.0 |"]
    assert model_card.profile_table({"sets": {"sim-test": eval_json(0.5)}}) is None


def test_card_lists_validation_per_profile():
    per = {"sick-s300": {"samples": 10, "accuracy": 0.9, "balanced_accuracy": 0.75},
           "hokuyo-leigh": {"samples": 4, "accuracy": 0.5, "balanced_accuracy": 0.5}}
    report = {"name": "drow3-t1", "validation": {"source": "manifest split 'val'", "all": {}, "per_profile": per}}
    _, text = model_card.card(report, None, None)
    assert "`sick-s300` 90.0% / 75.0% (10), `hokuyo-leigh` 50.0% / 50.0% (4)" in text


def test_card_names_the_tuned_vote_support():
    tuning = {"trials": 3, "seed": 0, "labelled_frames": 5, "radius": 0.5, "objective": "per-class+agnostic",
              "before": {"sum": 2.0}, "after": {"sum": 2.5}}
    report = {"name": "drow3-t1", "validation": {"all": {}}}
    for support, expect in [(2.89, "; vote support 2.89 votes."), (0.0, "at 0.5 m.")]:
        meta = {"fusion": "none", "cutout": {"time_steps": 1}, "voting": {"support_votes": support},
                "metrics": {"voting_tuning": tuning}}
        _, text = model_card.card(report, {"meta": meta, "sets": {"sim-test": eval_json(0.5)}}, None)
        line = next(l for l in text.splitlines() if l.startswith("- **Voting**"))
        assert line.endswith(expect), line
    # Metadata written before the vote support existed has no such field.
    meta = {"fusion": "none", "cutout": {"time_steps": 1}, "voting": {}, "metrics": {"voting_tuning": tuning}}
    _, text = model_card.card(report, {"meta": meta, "sets": {}}, None)
    assert "200.0 → 250.0 at 0.5 m." in text


def test_int8_line_says_how_its_ranges_were_calibrated():
    report = {"name": "drow3-t1", "onnx": {"int8": {"parity_max_abs_deviation": {"probs": 0.06, "votes": 0.05}}}}
    meta = {"fusion": "none", "cutout": {"time_steps": 1, "variant": "fixed", "odometry": "none"}}

    def int8_line(metrics):
        ev8 = {"name": "drow3-t1-int8", "meta": dict(meta, metrics=metrics), "sets": {}}
        return next(line for line in model_card.card(report, None, ev8)[1].splitlines() if line.startswith("- **int8**"))

    median = int8_line({"calibration_percentile": 99.99, "calibration_draws": 5, "calibration_samples": 5120})
    assert "percentiles 0.01 to 99.99, each the median over 5 draws of 1024 calibration cutouts;" in median
    single = int8_line({"calibration_percentile": 99.99, "calibration_samples": 1024})
    assert "percentiles 0.01 to 99.99;" in single and "median" not in single
    assert "min-max" in int8_line({})

#!/usr/bin/env python3
"""Model cards for models/README.md from a training report and evaluations (stdlib only).

    python3 scripts/model_card.py --report runs/drow3-t1/drow3-t1.report.json \\
        --eval runs/drow3-t1/eval --eval-int8 runs/drow3-t1/eval-int8 [--readme models/README.md]
    python3 scripts/model_card.py --table2 runs/*/eval [--readme models/README.md]

--eval DIR is scripts/evaluate_model.sh output (DIR/evaluation.json). Without --readme the
markdown goes to stdout; with it, the section between `<!-- model-card: NAME -->` and
`<!-- /model-card: NAME -->` (or `table-2`) is replaced, or appended when absent.
--table2 lays out the paper's Table II (no time / early / late fusion x naive / fixed /
odometry-corrected cutouts) from whichever evaluations exist: AUC per class and agnostic on
the simulator test split at 0.5 m, plus person AUC on the Leigh recordings.
"""

import argparse
import json
import os
import re
import sys

CLASSES = ("wheelchair", "walker", "person", "agnostic")


def objective_text(tuning: dict) -> str:
    """What a `voting_tuning` record's `sum` adds up (earlier tunings used the paper's per-class sum)."""
    if tuning.get("objective") == "per-class+agnostic":
        return "per-class plus agnostic AUC sum"
    return "per-class AUC sum"


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as err:
        sys.exit(f"model_card.py: error: {path}: {err}")


def evaluation(directory):
    return load(os.path.join(directory, "evaluation.json")) if directory else None


def pct(v):
    return "–" if v is None else f"{100 * v:.1f}"


def radius_result(eval_json, radius):
    for r in eval_json["results"]:
        if abs(r["radius"] - radius) < 1e-9:
            return r["classes"]
    return None


PROFILE_SET = "profile-"


def metrics_table(ev):
    """Set x radius x class rows of AUC / peak-F1 / EER (classes with labels only; the
    per-profile sets have their own table)."""
    rows = ["| set | radius | class | labels | AUC | peak-F1 | EER |", "|---|---|---|---|---|---|---|"]
    for name, e in ev["sets"].items():
        if name.startswith(PROFILE_SET):
            continue
        for r in e["results"]:
            for c in CLASSES:
                m = r["classes"][c]
                if m["labels"]:
                    rows.append(f"| {name} | {r['radius']} m | {c} | {m['labels']} | {pct(m['auc'])} | "
                                f"{pct(m['peak_f1'])} | {pct(m['eer'])} |")
    return "\n".join(rows)


def profile_table(ev):
    """One row per sensor profile: AUC per class at 0.5 m and person peak-F1, or None."""
    rows = ["| sensor profile | labelled frames | wc AUC | wa AUC | wp AUC | agnostic AUC | wp peak-F1 |",
            "|---|---|---|---|---|---|---|"]
    for name, e in ev["sets"].items():
        if not name.startswith(PROFILE_SET):
            continue
        r = radius_result(e, 0.5)
        cells = [pct(r[c]["auc"]) if r and r[c]["labels"] else "–" for c in CLASSES]
        person_f1 = pct(r["person"]["peak_f1"]) if r and r["person"]["labels"] else "–"
        rows.append(f"| `{name[len(PROFILE_SET):]}` | {e.get('labelled_frames', '–')} | " + " | ".join(cells) + f" | {person_f1} |")
    return "\n".join(rows) if len(rows) > 2 else None


def validation_per_profile(val):
    """'profile accuracy / balanced (cutouts)' for each profile of the report's validation."""
    per = val.get("per_profile") or {}
    return ", ".join(f"`{p}` {100 * v['accuracy']:.1f}% / {100 * v['balanced_accuracy']:.1f}% ({v['samples']})"
                     for p, v in per.items())


def int8_table(fp32, int8):
    """AUC of fp32 vs int8 at 0.5 m on every set both have."""
    rows = ["| set | class | fp32 AUC | int8 AUC | Δ |", "|---|---|---|---|---|"]
    for name in fp32["sets"]:
        if name not in int8["sets"]:
            continue
        a, b = radius_result(fp32["sets"][name], 0.5), radius_result(int8["sets"][name], 0.5)
        for c in CLASSES:
            if a and b and a[c]["labels"] and a[c]["auc"] is not None and b[c]["auc"] is not None:
                rows.append(f"| {name} | {c} | {pct(a[c]['auc'])} | {pct(b[c]['auc'])} | "
                            f"{100 * (b[c]['auc'] - a[c]['auc']):+.1f} |")
    return "\n".join(rows)


def describe(meta, name):
    """(fusion, T, variant, odometry) from the model metadata, else guessed from the name."""
    if meta:
        c = meta["cutout"]
        return meta["fusion"], c["time_steps"], c.get("variant", "fixed"), c.get("odometry", "none")
    m = re.search(r"-(ef|mf|lf)-t(\d+)", name)
    if m:
        return {"ef": "early", "mf": "mid", "lf": "late"}[m.group(1)], int(m.group(2)), "fixed", "?"
    return "none", 1, "fixed", "none"


def width_note(opts):
    """`, width 0.25` for a network narrower or wider than the paper's (train.py --width)."""
    width = opts.get("width", 1.0)
    return "" if width == 1.0 else f", width {width:g} (channels of every layer times {width:g})"


def card(report, ev, ev8):
    name = report["name"]
    meta = ev.get("meta") if ev else None
    fusion, t, variant, odometry = describe(meta, name)
    tr, opts, val = report.get("training", {}), report.get("options", {}), report.get("validation", {})
    counts = report.get("train_class_counts", [])
    allv = val.get("all", {})
    per_class = ", ".join(f"{k} {100 * v['accuracy']:.1f}% ({v['samples']})" for k, v in allv.get("per_class", {}).items())
    lines = [
        f"### `{name}`",
        "",
        f"- **Architecture**: DROW3, fusion `{fusion}`, T = {t}{width_note(opts)}, {report.get('parameters', 0):,} parameters.",
        f"- **Input**: cutouts `variant` {variant}, `odometry` {odometry} (metadata `cutout`).",
        f"- **Training data**: shards `{opts.get('shards')}`; training cutouts per class bg/wc/wa/wp {counts}.",
        f"- **Training**: {tr.get('steps')} steps of batch {tr.get('batch_size')}, Adam {opts.get('lr')} → "
        f"{opts.get('lr_final')}, flips {opts.get('flip')}, target noise σ {opts.get('target_noise')} m, "
        f"foreground fraction {opts.get('fg_fraction')}, {tr.get('device')} {tr.get('precision', 'fp32')}, "
        f"seed {tr.get('seed')}; "
        f"wall time {report.get('wall_s', 0):.0f} s (training {tr.get('wall_s', 0):.0f} s).",
        f"- **Validation (per cutout, {val.get('source')})**: accuracy {100 * allv.get('accuracy', 0):.1f}%, "
        f"balanced {100 * allv.get('balanced_accuracy', 0):.1f}%, vote error {allv.get('vote_error_m', 0):.3f} m; "
        f"{per_class}.",
    ]
    val_profiles = validation_per_profile(val)
    if val_profiles:
        lines.append(f"- **Validation per sensor profile** (accuracy / balanced, cutouts): {val_profiles}.")
    onnx = report.get("onnx", {})
    if "int8" in onnx:
        dev = onnx["int8"].get("parity_max_abs_deviation", {})
        # How its activation ranges were set, where the int8 model's metadata is at hand.
        int8_meta = (ev8 or {}).get("meta")
        int8_metrics = (int8_meta or {}).get("metrics", {})
        percentile = int8_metrics.get("calibration_percentile")
        draws = int8_metrics.get("calibration_draws", 1)
        unit = "scan sequences" if "memory" in (int8_meta or {}) else "cutouts"
        median = (f", each the median over {draws} draws of {int8_metrics.get('calibration_samples', 0) // draws} "
                  f"calibration {unit}" if draws > 1 else "")
        ranges = "" if not int8_meta else (
            f"activation ranges the calibration activations' percentiles {100 - percentile:.3g} to {percentile:.4g}"
            f"{median}; " if percentile else "activation ranges the calibration activations' min-max; ")
        lines.append(f"- **int8** (`{name}-int8.onnx`): {ranges}max deviation from PyTorch fp32 probs "
                     f"{dev.get('probs', 0):.3g}, votes {dev.get('votes', 0):.3g} m.")
    if meta and "voting_tuning" in meta.get("metrics", {}):
        vt = meta["metrics"]["voting_tuning"]
        lines.append(f"- **Voting**: tuned with `drow tune-voting` ({vt['trials']} trials, seed {vt['seed']}, "
                     f"{vt['labelled_frames']} validation frames): {objective_text(vt)} {100 * vt['before']['sum']:.1f} → "
                     f"{100 * vt['after']['sum']:.1f} at {vt['radius']} m"
                     + (f"; vote support {meta['voting']['support_votes']:.2f} votes." if meta.get('voting', {}).get('support_votes') else "."))
    if ev:
        lines += ["", "Detection quality (`drow eval` after joint voting; AUC / peak-F1 / EER in %):", "",
                  metrics_table(ev)]
        profiles = profile_table(ev)
        if profiles:
            lines += ["", "Per sensor profile: the test split's worlds scanned by each built-in profile (`profile-*` sets of "
                          "`scripts/evaluate_model.sh`, the first `PROFILE_FRAMES` scans of each test sequence, 500 in "
                          "`scripts/train_all.sh`), 0.5 m:", "", profiles]
        leigh = ev["sets"].get("leigh")
        if leigh:
            p5, p3 = radius_result(leigh, 0.5), radius_result(leigh, 0.3)
            lines += ["", f"Real scans (Leigh, Hokuyo, persons only; sim-to-real): person AUC "
                          f"{pct(p5['person']['auc'])} at 0.5 m, {pct(p3['person']['auc']) if p3 else '–'} at 0.3 m."]
        region = ev["sets"].get("leigh-region")
        if region:
            r5, r3 = radius_result(region, 0.5), radius_result(region, 0.3)
            lines += ["", f"Inside the Leigh recordings' labelled region (`leigh-region`: only the people there were "
                          f"labelled, so the whole-scan figure counts the static furniture elsewhere as false positives): "
                          f"person AUC {pct(r5['person']['auc'])} at 0.5 m, "
                          f"{pct(r3['person']['auc']) if r3 else '–'} at 0.3 m, peak-F1 {pct(r5['person']['peak_f1'])}."]
    if ev and ev8:
        lines += ["", "int8 vs fp32 (AUC at 0.5 m):", "", int8_table(ev, ev8)]
    lines += ["", "- **Limits**: trained on simulated scans only (three worlds, the built-in sensor profiles at leg "
                  "height); real-scan figures above are the honest transfer estimate."]
    return name, "\n".join(lines)


def table2(dirs):
    rows = {}
    for d in dirs:
        ev = evaluation(d)
        if ev["name"].endswith("-int8"):
            continue
        fusion, t, variant, odometry = describe(ev.get("meta"), ev["name"])
        cut = "naive" if variant == "naive" else ("odometry" if odometry == "rotation" else "fixed")
        if t == 1:
            fusion, cut = "none", "-"
        rows[(fusion, t, cut)] = ev
    order = {"none": 0, "early": 1, "mid": 2, "late": 3}
    cuts = {"-": 0, "naive": 1, "fixed": 2, "odometry": 3}
    out = ["| fusion | T | cutouts | model | wc AUC | wa AUC | wp AUC | agnostic AUC | Leigh wp AUC | Leigh region wp AUC |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted(rows, key=lambda k: (order.get(k[0], 9), k[1], cuts.get(k[2], 9))):
        ev = rows[key]
        sim = ev["sets"].get("sim-test")
        r = radius_result(sim, 0.5) if sim else None
        auc = [pct(r[c]["auc"]) if r and r[c]["labels"] else "–" for c in CLASSES]
        real = [ev["sets"].get(s) for s in ("leigh", "leigh-region")]
        lp = [pct(radius_result(r, 0.5)["person"]["auc"]) if r else "–" for r in real]
        out.append(f"| {key[0]} | {key[1]} | {key[2]} | `{ev['name']}` | " + " | ".join(auc + lp) + " |")
    text = ("Table II layout (simulator test split, 0.5 m; the paper's rows where a model exists):\n\n"
            + "\n".join(out))
    return "table-2", text


def update_readme(path, key, text):
    begin, end = f"<!-- model-card: {key} -->", f"<!-- /model-card: {key} -->"
    block = f"{begin}\n{text}\n{end}"
    try:
        with open(path) as f:
            readme = f.read()
    except OSError as err:
        sys.exit(f"model_card.py: error: {path}: {err}")
    if begin in readme and end in readme:
        readme = readme[: readme.index(begin)] + block + readme[readme.index(end) + len(end):]
    else:
        readme = readme.rstrip("\n") + "\n\n" + block + "\n"
    with open(path, "w") as f:
        f.write(readme)
    print(f"model_card.py: updated section '{key}' of {path}", file=sys.stderr)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--report", help="NAME.report.json from train.py")
    ap.add_argument("--eval", help="evaluate_model.sh output of the fp32 model")
    ap.add_argument("--eval-int8", help="evaluate_model.sh output of the int8 model")
    ap.add_argument("--table2", nargs="+", metavar="EVAL_DIR", help="evaluations to lay out as Table II")
    ap.add_argument("--readme", help="update this markdown file instead of printing")
    a = ap.parse_args(argv)
    if bool(a.report) == bool(a.table2):
        ap.error("give --report (a model card) or --table2 (the comparison), one of them")
    if a.report:
        key, text = card(load(a.report), evaluation(a.eval), evaluation(a.eval_int8))
    else:
        key, text = table2(a.table2)
    if a.readme:
        update_readme(a.readme, key, text)
    else:
        print(text)


if __name__ == "__main__":
    main()

"""TrackEval's CLEAR, Identity and HOTA on the frames that `drow eval --tracks --export-frames`
wrote: the reference numbers that tests/cli/mot.rs compares drow's with.

    .venv/bin/python tests/python/trackeval_crosscheck.py FRAMES.json [OUT.json]

For each evaluation of the file (a radius and a class, or class-agnostic) and each of its
sequences, builds the data dict that TrackEval's datasets hand to the metrics (ids remapped to
0..n-1, similarities from TrackEval's own Euclidean similarity with zero_distance = 2 radius,
so that its 0.5 threshold is a distance of one radius), runs `eval_sequence`, combines the
sequences with `combine_sequences`, and prints (or writes) the results as JSON.

trackeval 1.3.0 works with numpy 2 as it is (it no longer uses np.float / np.int); only its
metrics and scipy are used here.
"""

import json
import sys

try:
    import numpy as np
    import trackeval
    from trackeval.datasets._base_dataset import _BaseDataset
except ImportError as e:  # pragma: no cover - the message is the point
    sys.exit(f"trackeval_crosscheck: {e}: run scripts/setup.sh (scripts/requirements.txt installs trackeval)")


def positions(rows):
    return np.asarray(rows, dtype=float).reshape(-1, 2)


def sequence_data(frames, radius):
    """TrackEval's per-sequence data dict (`_BaseDataset.get_preprocessed_seq_data`'s output)."""
    gt_unique = sorted({i for f in frames for i in f["gt_ids"]})
    tracker_unique = sorted({i for f in frames for i in f["tracker_ids"]})
    gt_map = {g: k for k, g in enumerate(gt_unique)}
    tracker_map = {t: k for k, t in enumerate(tracker_unique)}
    data = {
        "num_timesteps": len(frames),
        "gt_ids": [np.array([gt_map[i] for i in f["gt_ids"]], dtype=int) for f in frames],
        "tracker_ids": [np.array([tracker_map[i] for i in f["tracker_ids"]], dtype=int) for f in frames],
        "similarity_scores": [
            _BaseDataset._calculate_euclidean_similarity(positions(f["gt"]), positions(f["tracker"]), zero_distance=2.0 * radius)
            for f in frames
        ],
        "num_gt_dets": sum(len(f["gt_ids"]) for f in frames),
        "num_tracker_dets": sum(len(f["tracker_ids"]) for f in frames),
        "num_gt_ids": len(gt_unique),
        "num_tracker_ids": len(tracker_unique),
    }
    for t, f in enumerate(frames):
        assert len(set(f["gt_ids"])) == len(f["gt_ids"]) and len(set(f["tracker_ids"])) == len(f["tracker_ids"]), f"frame {t}: an id twice"
    return data


def plain(v):
    """numpy scalars and arrays as JSON numbers and lists."""
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return v


def evaluate(evaluation):
    radius = float(evaluation["radius"])
    metrics = {
        "HOTA": trackeval.metrics.HOTA(),
        "CLEAR": trackeval.metrics.CLEAR({"THRESHOLD": 0.5, "PRINT_CONFIG": False}),
        "Identity": trackeval.metrics.Identity({"THRESHOLD": 0.5, "PRINT_CONFIG": False}),
    }
    per_sequence = {name: {} for name in metrics}
    for k, seq in enumerate(evaluation["sequences"]):
        data = sequence_data(seq["frames"], radius)
        for name, metric in metrics.items():
            per_sequence[name][f"{k}:{seq['sequence']}"] = metric.eval_sequence(data)
    combined = {name: metric.combine_sequences(per_sequence[name]) for name, metric in metrics.items()}
    hota, clear, identity = combined["HOTA"], combined["CLEAR"], combined["Identity"]
    out = {f: plain(clear[f]) for f in ["MOTA", "MOTP", "IDSW", "CLR_TP", "CLR_FN", "CLR_FP", "CLR_Frames"]}
    out.update({f: plain(identity[f]) for f in ["IDF1", "IDTP", "IDFN", "IDFP"]})
    # TrackEval's summary of a HOTA field is its mean over the alphas.
    for f in ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]:
        out[f] = float(np.mean(hota[f]))
        out[f + "_alpha"] = plain(hota[f])
    return {"radius": radius, "class": evaluation["class"], "metrics": out}


def main(argv):
    if len(argv) not in (2, 3):
        sys.exit(__doc__)
    with open(argv[1]) as f:
        doc = json.load(f)
    results = [evaluate(e) for e in doc["evaluations"]]
    text = json.dumps({"trackeval": trackeval.__version__, "numpy": np.__version__, "results": results}, indent=1)
    if len(argv) == 3:
        with open(argv[2], "w") as f:
            f.write(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main(sys.argv)

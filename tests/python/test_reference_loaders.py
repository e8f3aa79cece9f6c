"""`drow sim` output read the way the DROW authors' reference code reads the real dataset
(VisualComputingInstitute/DROW, v2/utils/__init__.py: `load_scan`, `load_odom`, `load_dets`,
`linearize`). The loaders below follow that code's parsing rules, restated here because the
reference module imports OpenCV, scikit-learn and lbtoolbox at the top:

- `.csv`: `np.genfromtxt(delimiter=",")`; column 0 the seq (uint32), 1 the time, 2: the ranges;
- `.odom2`: `np.genfromtxt` with fields seq (u4), t (f4), xya (3 x f4);
- `.wc/.wa/.wp`: per line `seq, json` split at the first comma; the three files must list the
  same frames in the same order (the reference asserts it), and every labelled seq must be a
  scan seq (`linearize` looks it up).
"""

import json
import math
import os
import subprocess

import numpy as np
import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DROW = os.environ.get("DROW_BIN", os.path.join(REPO, "target", "debug", "drow"))


def load_scan(fname):
    data = np.genfromtxt(fname, delimiter=",")
    return data[:, 0].astype(np.uint32), data[:, 1].astype(np.float32), data[:, 2:].astype(np.float32)


def load_odom(fname):
    return np.genfromtxt(fname, delimiter=",", dtype=[("seq", "u4"), ("t", "f4"), ("xya", "f4", 3)])


def load_dets(prefix):
    def one(fname):
        seqs, dets = [], []
        with open(fname) as f:
            for line in f:
                seq, tail = line.split(",", 1)
                seqs.append(int(seq))
                dets.append(json.loads(tail))
        return seqs, dets

    s1, wcs = one(prefix + ".wc")
    s2, was = one(prefix + ".wa")
    s3, wps = one(prefix + ".wp")
    assert all(a == b == c for a, b, c in zip(s1, s2, s3)) and len(s1) == len(s2) == len(s3)
    return np.array(s1), wcs, was, wps


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    if not os.access(DROW, os.X_OK):
        pytest.skip(f"{DROW} is not built (cargo build --bin drow, or set DROW_BIN)")
    out = tmp_path_factory.mktemp("sim")
    subprocess.run([DROW, "sim", "--out", str(out), "--sequences", "3", "--frames", "120", "--seed", "4",
                    "--split", "--profile", "sick-s300,hokuyo-leigh", "--label-every", "2"],
                   check=True, capture_output=True)
    prefixes = sorted(os.path.join(d, f[:-4]) for d, _, files in os.walk(out) for f in files if f.endswith(".csv"))
    assert len(prefixes) == 3
    return prefixes


def test_reference_loaders_read_simulated_sequences(dataset):
    labelled_objects = 0
    for prefix in dataset:
        with open(prefix + ".sensor.json") as f:
            sensor = json.load(f)
        seqs, times, scans = load_scan(prefix + ".csv")
        assert scans.shape == (120, sensor["n_points"]), prefix
        assert np.all(np.isfinite(scans)) and np.all(scans > 0) and np.all(scans <= 29.96 + 1e-4)
        assert np.all(np.diff(seqs.astype(np.int64)) > 0) and np.all(np.diff(times) > 0)

        odom = load_odom(prefix + ".odom2")
        assert odom.shape == (120,) and np.array_equal(odom["seq"], seqs)
        assert np.all(np.isfinite(odom["xya"]))

        det_seqs, wcs, was, wps = load_dets(prefix)
        assert len(det_seqs) > 0
        scan_of = dict(zip(seqs.tolist(), scans))
        for seq, frame in zip(det_seqs.tolist(), zip(wcs, was, wps)):
            assert seq in scan_of, f"{prefix}: labelled seq {seq} has no scan"
            for objects in frame:
                for r, phi in objects:
                    # A centre may lie just outside the field of view when the object's edge is seen.
                    margin = math.asin(min(1.0, 0.6 / r))
                    assert 0 < r < 30 and abs(phi) <= math.radians(sensor["fov_deg"]) / 2 + margin, (prefix, seq)
                    labelled_objects += 1
    assert labelled_objects > 0

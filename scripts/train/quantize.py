#!/usr/bin/env python3
"""Quantises an exported fp32 DROW3 model to int8 (QDQ, per-channel), calibrated on
training shards, and compares fp32 and int8 on the validation cutouts. Needs no PyTorch, only
`onnx` and `sympy` (ONNX Runtime's shape inference) beside the runtime packages; `scripts/setup.sh
--train` installs both (sympy comes with PyTorch).

    .venv/bin/python scripts/train/quantize.py --model models/drow3-t1/drow3-t1.onnx --shards runs/shards-t1

Writes NAME-int8.onnx and NAME-int8.parity-{input,probs,votes}.npy beside the model (the
parity references are the fp32 model's PyTorch outputs), and updates the int8 entry of
NAME.report.json there if it exists. The int8 model takes the fp32 model's metadata, its
tuned voting included.
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import cli  # noqa: E402


def main() -> None:
    """Entry point."""
    parser = cli.parser(__doc__)
    parser.add_argument("--model", required=True, help="fp32 NAME.onnx written by train.py or export.py")
    parser.add_argument("--shards", required=True, help="training shards for calibration")
    cli.add_data_args(parser)
    args = parser.parse_args()

    import numpy as np

    from drow_train import artifacts
    from drow_train.metadata import read_metadata

    meta = read_metadata(args.model)
    train, val = artifacts.shards_for_model(args.shards, args.val_shards, args.val_fraction, meta["cutout"], args.model,
                                            args.val_max, "memory" in meta)
    calibration = artifacts.pick_calibration(train, args.calibration * args.calibration_draws,
                                             np.random.default_rng(args.seed))
    result = artifacts.quantize_and_compare(args.model, calibration, val, args.calibration_draws)
    report_path = args.model[:-len(".onnx")] + ".report.json" if args.model.endswith(".onnx") else None
    if report_path and os.path.exists(report_path):
        with open(report_path, encoding="utf-8") as handle:
            report = json.load(handle)
        int8 = {k: v for k, v in result.items() if k != "metrics"}
        report.setdefault("onnx", {})["int8"] = dict(int8, path=os.path.abspath(result["path"]))
        with open(report_path, "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=2)
        print(f"[int8] updated {report_path}", flush=True)


if __name__ == "__main__":
    cli.run("quantize", main)

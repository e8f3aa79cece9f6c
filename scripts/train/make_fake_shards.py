#!/usr/bin/env python3
"""Writes synthetic `drow-shards/1` shards (random but learnable) for dry runs and tests;
with `--scan-history H`, whole-scan `drow-scan-shards/1` shards (DR-SPAAM's, 60 beams a scan).

    .venv/bin/python scripts/train/make_fake_shards.py --out runs/fake-t5 --time-steps 5
    .venv/bin/python scripts/train/make_fake_shards.py --out runs/fake-scans --scan-history 5
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import DrowTrainError, cli  # noqa: E402
from drow_train.fake_shards import write_fake_scan_shards, write_fake_shards  # noqa: E402


def main() -> None:
    """Entry point."""
    parser = cli.parser(__doc__)
    parser.add_argument("--out", required=True, help="directory to write")
    parser.add_argument("--time-steps", type=int, default=1, help="T, scans per cutout (default: %(default)s)")
    parser.add_argument("--scan-history", type=int, default=0,
                        help="write whole scans of 60 beams with this history instead (DR-SPAAM's layout)")
    parser.add_argument("--train", type=int, help="training cutouts, or scans (default: 4000 cutouts, 60 scans)")
    parser.add_argument("--val", type=int, help="validation cutouts, or scans (default: 1000 cutouts, 15 scans)")
    parser.add_argument("--profile", default="sick-s300", help="sensor profile recorded in the manifest")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.train is None:
        args.train = 60 if args.scan_history else 4000
    if args.val is None:
        args.val = 15 if args.scan_history else 1000
    if args.time_steps < 1 or args.train < 1 or args.val < 0 or args.scan_history < 0:
        raise DrowTrainError("need --time-steps >= 1, --train >= 1, --val >= 0 and --scan-history >= 0")
    if args.scan_history and args.time_steps != 1:
        raise DrowTrainError("--scan-history stacks each scan's own T=1 cutouts: leave --time-steps at 1")
    shards = [(args.train, "train", args.profile)] + ([(args.val, "val", args.profile)] if args.val else [])
    if args.scan_history:
        write_fake_scan_shards(args.out, args.scan_history, tuple(shards), seed=args.seed)
    else:
        write_fake_shards(args.out, args.time_steps, tuple(shards), seed=args.seed)
    print(f"make_fake_shards: wrote {args.out}")


if __name__ == "__main__":
    cli.run("make_fake_shards", main)

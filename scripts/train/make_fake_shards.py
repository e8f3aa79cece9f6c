#!/usr/bin/env python3
"""Writes synthetic `drow-shards/1` shards (random but learnable) for dry runs and tests.

    .venv/bin/python scripts/train/make_fake_shards.py --out runs/fake-t5 --time-steps 5
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import DrowTrainError, cli  # noqa: E402
from drow_train.fake_shards import write_fake_shards  # noqa: E402


def main() -> None:
    """Entry point."""
    parser = cli.parser(__doc__)
    parser.add_argument("--out", required=True, help="directory to write")
    parser.add_argument("--time-steps", type=int, default=1, help="T, scans per cutout (default: %(default)s)")
    parser.add_argument("--train", type=int, default=4000, help="training cutouts (default: %(default)s)")
    parser.add_argument("--val", type=int, default=1000, help="validation cutouts (default: %(default)s)")
    parser.add_argument("--profile", default="sick-s300", help="sensor profile recorded in the manifest")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.time_steps < 1 or args.train < 1 or args.val < 0:
        raise DrowTrainError("need --time-steps >= 1, --train >= 1 and --val >= 0")
    shards = [(args.train, "train", args.profile)] + ([(args.val, "val", args.profile)] if args.val else [])
    write_fake_shards(args.out, args.time_steps, tuple(shards), seed=args.seed)
    print(f"make_fake_shards: wrote {args.out}")


if __name__ == "__main__":
    cli.run("make_fake_shards", main)

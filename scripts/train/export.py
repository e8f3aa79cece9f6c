#!/usr/bin/env python3
"""Re-exports a training checkpoint (NAME.pt) as ONNX fp32 + int8 with parity files.

    .venv/bin/python scripts/train/export.py --checkpoint models/drow3-t1/drow3-t1.pt --out models/drow3-t1

Without --shards the parity input and int8 calibration cutouts stored in the checkpoint
are used and the metadata keeps the checkpoint's metrics; with --shards they are drawn
afresh and int8 is compared with fp32 on the validation cutouts.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import DrowTrainError, cli  # noqa: E402


def main() -> None:
    """Entry point."""
    parser = cli.parser(__doc__)
    parser.add_argument("--checkpoint", required=True, help="NAME.pt written by train.py")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--name", help="model name (default: the checkpoint's)")
    parser.add_argument("--shards", help="shards to draw parity, calibration and validation cutouts from")
    parser.add_argument("--voting", help="JSON file overriding the voting parameters in the metadata")
    parser.add_argument("--no-int8", dest="int8", action="store_false", help="skip the int8 model")
    cli.add_data_args(parser)
    args = parser.parse_args()

    import numpy as np
    import torch

    from drow_train import artifacts
    from drow_train.metadata import load_voting, validate_metadata
    from drow_train.model import build
    from drow_train.trainer import load_checkpoint

    checkpoint = load_checkpoint(args.checkpoint)
    meta = validate_metadata(dict(checkpoint["metadata"]), args.checkpoint)
    network = build(checkpoint["network"])
    try:
        network.load_state_dict(checkpoint["state_dict"])
    except RuntimeError as err:
        raise DrowTrainError(f"{args.checkpoint}: weights do not fit the recorded network: {err}") from None
    network.eval()
    if args.name:
        meta["name"] = args.name
    if args.voting:
        meta["voting"] = load_voting(args.voting)

    rng = np.random.default_rng(args.seed)
    if args.shards:
        train, val = artifacts.shards_for_model(args.shards, args.val_shards, args.val_fraction,
                                                meta["cutout"], args.checkpoint, args.val_max, "memory" in meta)
        parity_input = artifacts.pick_parity(val or train, rng)
        calibration = artifacts.pick_calibration(train, args.calibration * args.calibration_draws,
                                                 rng) if args.int8 else None
    else:
        val = []
        parity_input = checkpoint["parity_input"].numpy()
        stored = checkpoint.get("calibration")
        if args.int8 and stored is None:
            raise DrowTrainError(f"{args.checkpoint}: holds no calibration cutouts; pass --shards or --no-int8")
        calibration = stored.numpy() if args.int8 else None
    torch.set_num_threads(os.cpu_count() or 1)
    artifacts.export_models(network, meta, args.out, parity_input, calibration, val, args.calibration_draws)


if __name__ == "__main__":
    cli.run("export", main)

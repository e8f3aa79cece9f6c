#!/usr/bin/env python3
"""Trains DROW3 on `drow dataset export` shards and exports ONNX fp32 + int8 with parity files.

    .venv/bin/python scripts/train/train.py --shards runs/shards-t1 --out models/drow3-t1
    .venv/bin/python scripts/train/train.py --shards runs/shards-t5 --fusion late --out models/drow3-lf-t5 \\
        --device cuda --steps 20000

Writes into --out: NAME.pt (checkpoint), NAME.onnx, NAME-int8.onnx, their
NAME[-int8].parity-{input,probs,votes}.npy, and NAME.report.json.

DR-SPAAM (Jia et al., IROS 2020) trains on whole-scan shards (`drow dataset export --time-steps 1
--scan-history 5`), fp32 only for now:
    .venv/bin/python scripts/train/train.py --shards runs/scans-t5 --out runs/dr-spaam --fg-fraction 0.5

Distillation: a narrower network learns from a trained one as well as from the labels:
    .venv/bin/python scripts/train/train.py --shards runs/shards-t5 --out runs/lf-w25-kd --width 0.25 \\
        --teacher models/drow3-lf-t5.onnx
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import cli  # noqa: E402
from drow_train.trainer import CPU_STEPS, CPU_STEPS_TEMPORAL, CUDA_STEPS, PRECISIONS, TrainOptions, train  # noqa: E402

DEFAULTS = TrainOptions(shards="", out="")


def parse_args(argv=None) -> TrainOptions:
    """The command line as `TrainOptions`."""
    parser = cli.parser(__doc__)
    parser.add_argument("--shards", required=True, help="shard directory (manifest.json) to train on")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--fusion", choices=["none", "early", "mid", "late", "spaam"],
                        help="temporal fusion (default: none for T=1, late for T>1, spaam for whole-scan shards: "
                             "DR-SPAAM's feature memory, `drow dataset export --scan-history T`)")
    parser.add_argument("--name", help="model name (default: drow3-t1, drow3-ef-tT, drow3-mf-tT, drow3-lf-tT, dr-spaam-tT)")
    parser.add_argument("--steps", type=int, help=f"training steps (default on CPU: {CPU_STEPS[1]} at T=1, "
                                                  f"{CPU_STEPS_TEMPORAL} at T>1; on CUDA: {CUDA_STEPS})")
    parser.add_argument("--batch", type=int, default=DEFAULTS.batch, help="batch size (default: %(default)s)")
    parser.add_argument("--device", choices=["cpu", "cuda"], default=DEFAULTS.device)
    parser.add_argument("--lr", type=float, default=DEFAULTS.lr, help="initial learning rate (default: %(default)s)")
    parser.add_argument("--lr-final", type=float, default=DEFAULTS.lr_final,
                        help="learning rate at the last step, exponential decay (default: %(default)s)")
    parser.add_argument("--dropout", type=float, default=DEFAULTS.dropout, help="after each pooling (default: %(default)s)")
    parser.add_argument("--width", type=float, default=DEFAULTS.width,
                        help="channel multiplier of every layer: 0.5 halves them, a quarter of the multiply-adds "
                             "(default: %(default)s, the paper's network; with --init: the source's)")
    parser.add_argument("--target-noise", type=float, default=DEFAULTS.target_noise,
                        help="std-dev in metres of Gaussian noise on vote targets (default: %(default)s)")
    parser.add_argument("--no-flip", dest="flip", action="store_false", help="disable left-right flip augmentation")
    parser.add_argument("--fg-fraction", type=float, default=DEFAULTS.fg_fraction,
                        help="fraction of each batch drawn from foreground cutouts; 0 samples uniformly "
                             "(default: %(default)s)")
    parser.add_argument("--log-every", type=int, default=DEFAULTS.log_every, help="steps between log lines")
    parser.add_argument("--voting", help="JSON file overriding the paper's voting parameters in the metadata")
    parser.add_argument("--no-int8", dest="int8", action="store_false", help="skip the int8 model")
    parser.add_argument("--threads", type=int, help="torch threads (default: all cores)")
    parser.add_argument("--precision", choices=PRECISIONS, default=DEFAULTS.precision,
                        help="training arithmetic: bf16 autocasts the network to bfloat16 with channels-last "
                             "activations, about 2x faster on CPUs with AMX or AVX-512 BF16 and on CUDA tensor "
                             "cores, emulated and slower on other CPUs; the exported models are fp32 either way "
                             "(default: %(default)s)")
    parser.add_argument("--init", help="fine-tune from this model: an fp32 .onnx (or its .pt beside it) or a .pt "
                                       "checkpoint; keeps its fusion and voting, freezes BatchNorm (drow adapt)")
    parser.add_argument("--adaptation", help="JSON object stored as the metadata's 'adaptation' (with --init)")
    parser.add_argument("--teacher", help="distil this model into the one trained: an fp32 .onnx (or its .pt beside it) "
                                          "or a .pt checkpoint of the same cutouts, any fusion and width; its class "
                                          "distribution and votes on each batch are targets beside the labels")
    parser.add_argument("--distill-weight", type=float, default=DEFAULTS.distill_weight,
                        help="weight of the teacher's terms in the loss, beside the labels' (default: %(default)s)")
    parser.add_argument("--distill-temperature", type=float, default=DEFAULTS.distill_temperature,
                        help="softmax temperature of the class term (default: %(default)s)")
    cli.add_data_args(parser, DEFAULTS.calibration)
    parser.add_argument("--smoke", action="store_true",
                        help="a few steps on a few hundred cutouts, full export: checks the pipeline in seconds")
    return TrainOptions(**vars(parser.parse_args(argv)))


def main() -> None:
    """Entry point."""
    train(parse_args())


if __name__ == "__main__":
    cli.run("train", main)

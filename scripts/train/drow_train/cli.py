"""Shared command-line plumbing: one-line errors, no tracebacks for bad input."""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from . import DrowTrainError


def run(program: str, main: Callable[[], None]) -> None:
    """Runs `main`; a `DrowTrainError` prints `program: error: ...` and exits with status 2."""
    try:
        main()
    except DrowTrainError as err:
        print(f"{program}: error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"{program}: interrupted", file=sys.stderr)
        sys.exit(130)


def parser(doc: str) -> argparse.ArgumentParser:
    """An argument parser showing the script's docstring as its help."""
    return argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


def add_data_args(parser: argparse.ArgumentParser, calibration: int = 1024) -> None:
    """Where validation cutouts come from, int8 calibration size and the seed of the draws."""
    from .quantize import CALIBRATION_DRAWS  # here: it loads onnx and ONNX Runtime, which cli.run does not need

    parser.add_argument("--val-shards", help="separate validation shards (default: the manifest's 'val' split, "
                                             "else the last --val-fraction of every training shard)")
    parser.add_argument("--val-fraction", type=float, default=0.1,
                        help="hold-out fraction when there is no validation split (default: %(default)s)")
    parser.add_argument("--val-max", type=int, default=100_000,
                        help="validation cutouts evaluated at most, an even subsample (0: all; default: %(default)s)")
    parser.add_argument("--calibration", type=int, default=calibration,
                        help="training cutouts of each int8 calibration draw (default: %(default)s)")
    parser.add_argument("--calibration-draws", type=int, default=CALIBRATION_DRAWS,
                        help="calibration draws; each activation range is the median of theirs (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw (default: %(default)s)")

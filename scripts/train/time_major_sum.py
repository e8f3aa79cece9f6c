#!/usr/bin/env python3
"""Rewrites an exported late- or mid-fusion model (fp32 or int8) so that its sum over time runs as
a time-major Split + Sum, the form `export.py` and `train.py` write since issue 22 (on a 2-core
Zen 5, `drow3-lf-t5-int8` 62.5 -> 37.1 ms per 450-beam scan). The outputs are unchanged, so
the parity files stay valid and are copied beside OUT. Needs no PyTorch.

    .venv/bin/python scripts/train/time_major_sum.py --model OLD.onnx --out NEW.onnx   # --in-place
"""

import os
import shutil
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from drow_train import DrowTrainError, cli  # noqa: E402


def main() -> None:
    """Entry point."""
    parser = cli.parser(__doc__)
    parser.add_argument("--model", required=True, help="NAME.onnx exported before the rewrite")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--out", help="where to write the rewritten model (and its parity files)")
    target.add_argument("--in-place", action="store_true", help="overwrite --model")
    args = parser.parse_args()

    import onnx

    from drow_train.metadata import get_metadata
    from drow_train.onnx_export import SUMMED_FUSIONS, parity_deviation, parity_paths, time_major_sum

    try:
        model = onnx.load(args.model)
    except Exception as err:  # onnx.load raises OSError, protobuf's DecodeError and others
        raise DrowTrainError(f"{args.model}: cannot read the model: {err}") from None
    meta = get_metadata(model, args.model)
    if meta["fusion"] not in SUMMED_FUSIONS:
        raise DrowTrainError(f"{args.model}: fusion '{meta['fusion']}' has no sum over time to rewrite")
    time_major_sum(model, int(meta["cutout"]["time_steps"]), args.model)
    out = args.model if args.in_place else args.out
    has_parity = os.path.exists(parity_paths(args.model)["input"])
    with tempfile.TemporaryDirectory(prefix="drow-time-major-") as scratch:
        rewritten = os.path.join(scratch, "model.onnx")
        onnx.save(model, rewritten)
        if has_parity:  # the same outputs on the parity input, or the model is left as it was
            for kind, path in parity_paths(args.model).items():
                shutil.copyfile(path, parity_paths(rewritten)[kind])
            before, after = parity_deviation(args.model), parity_deviation(rewritten)
            if any(abs(before[k] - after[k]) > 1e-6 for k in before):
                raise DrowTrainError(f"{args.model}: the rewrite changed the outputs on the parity input "
                                     f"({before} -> {after}); nothing written")
            if out != args.model:
                for kind, path in parity_paths(args.model).items():
                    shutil.copyfile(path, parity_paths(out)[kind])
        shutil.move(rewritten, out)
    print(out + (f": parity deviation {after} (unchanged)" if has_parity else ""), flush=True)


if __name__ == "__main__":
    cli.run("time_major_sum", main)

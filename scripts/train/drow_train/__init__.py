"""Training and ONNX export of the DROW3 detector (Beyer et al., RA-L 2018).

The Rust side owns every algorithm outside the network: `drow dataset export` writes the
cutouts and vote targets as shards (`shards`), the Rust runtime loads the ONNX model that
`onnx_export` writes and does the joint voting. This package only learns the weights.

Modules, in data-flow order:
- `shards`: read and validate `drow-shards/1` and `drow-scan-shards/1` directories (the exporter's contract).
- `augment`: target noise and left-right flip ("Training" in the paper).
- `model`: the DROW3 network and its early/mid/late temporal fusion variants.
- `spaam`: DR-SPAAM, DROW3's stages with a per-beam feature memory fused by spatial attention.
- `trainer`: loss, optimiser, sampling, the training loop.
- `init_weights`: starting weights for fine-tuning, from a checkpoint or an fp32 ONNX model.
- `evaluate`: per-class accuracy and vote error, per sensor profile.
- `metadata`: the `drow-model/1` metadata and the paper's voting parameters.
- `onnx_export`: fp32 ONNX export with metadata and parity files.
- `quantize`: int8 QDQ static quantisation of an exported model.
- `artifacts`: the delivered files: fp32 + int8 export, fp32/int8 comparison on validation.
- `fake_shards`: synthetic shards for tests.
- `cli`: one-line errors and the options the scripts share.
"""

__all__ = [
    "artifacts",
    "augment",
    "cli",
    "evaluate",
    "fake_shards",
    "init_weights",
    "metadata",
    "model",
    "onnx_export",
    "quantize",
    "shards",
    "spaam",
    "trainer",
]


class DrowTrainError(Exception):
    """A problem with the user's input (shards, checkpoint, options), reported in one line."""

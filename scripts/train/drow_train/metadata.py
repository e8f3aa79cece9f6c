"""The self-describing model metadata (`drow-model/1`), stored as ONNX metadata_props key
`drow`, and the paper's tuned joint-voting parameters (paper, "Voting")."""

from __future__ import annotations

import json
import math
import pathlib
import tomllib

import onnx

from . import DrowTrainError
from .shards import CLASSES, validate_cutout

FORMAT = "drow-model/1"
ARCHITECTURE = "drow3"
# The architecture of each fusion: DR-SPAAM's memory network is the successor of DROW3.
ARCHITECTURES = {"none": ARCHITECTURE, "early": ARCHITECTURE, "mid": ARCHITECTURE, "late": ARCHITECTURE, "spaam": "dr-spaam"}
# What the runtime needs of a DR-SPAAM model's memory (`spaam.memory_metadata`), and its kinds.
MEMORY_FIELDS = {"channels": int, "samples": int, "window": int, "alpha": float, "embedding": int, "time_steps": int}
METADATA_KEY = "drow"
QUANTIZATIONS = (None, "int8-qdq")

# The joint-voting defaults are Rust's: `config/voting.toml` (the paper's tuned values), which
# `drow` embeds as `VotingParams::default()`. Read, not copied, so the two cannot drift.
VOTING_TOML = pathlib.Path(__file__).resolve().parents[3] / "config" / "voting.toml"


def _load_voting_defaults() -> dict:
    try:
        with open(VOTING_TOML, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise DrowTrainError(f"{VOTING_TOML}: the voting defaults file is missing") from None
    except tomllib.TOMLDecodeError as err:
        raise DrowTrainError(f"{VOTING_TOML}: invalid TOML: {err}") from None


VOTING_DEFAULTS = _load_voting_defaults()
TRAINING_FIELDS = ("steps", "batch_size", "wall_s", "device", "seed", "precision")
# Present only where they apply: `distillation` (`train.py --teacher`).
TRAINING_OPTIONAL = ("distillation",)
# The channel multiplier a model may have (`Drow3(width=...)`, metadata `width`): (0, MAX_WIDTH].
MAX_WIDTH = 4.0


def default_name(fusion: str, time_steps: int, width: float = 1.0) -> str:
    """`drow3-t1`, `drow3-ef-t5`, `drow3-mf-t5`, `drow3-lf-t5`: architecture, fusion, scans; a narrower or
    wider network says its width in per cent (`drow3-lf-t5-w50`)."""
    suffix = "" if width == 1.0 else f"-w{round(100 * width)}"
    if fusion == "spaam":
        return f"dr-spaam-t{time_steps}{suffix}"
    tag = {"none": "", "early": "ef-", "mid": "mf-", "late": "lf-"}[fusion]
    return f"drow3-{tag}t{time_steps}{suffix}"


def _same_kind(value, default) -> bool:
    """JSON value of the kind of `default`: a number for a number (an int for an int), a string
    for a string, a list of such for a list."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and math.isfinite(value)
    if isinstance(default, list):
        return isinstance(value, list) and len(value) == len(default) and all(_same_kind(v, d) for v, d in zip(value, default))
    return isinstance(value, type(default))


def validate_voting(voting: dict, where: str) -> dict:
    """Checks that a voting object has only fields of config/voting.toml, each of its kind, and
    returns it with the missing ones at their defaults (as Rust's `VotingParams` reads it: models
    exported before a field existed lack it); raises naming the field. The rules on the values
    (odd windows, positive sizes, ...) are Rust's (`VotingParams::validate`), applied whenever
    `drow` loads the exported model."""
    if not isinstance(voting, dict):
        raise DrowTrainError(f"{where}: voting parameters must be an object")
    unknown = sorted(set(voting) - set(VOTING_DEFAULTS))
    if unknown:
        raise DrowTrainError(f"{where}: unknown voting field(s) {unknown}; known: {sorted(VOTING_DEFAULTS)}")
    for key, value in voting.items():
        if not _same_kind(value, VOTING_DEFAULTS[key]):
            raise DrowTrainError(f"{where}: field '{key}' must be like {VOTING_DEFAULTS[key]!r} (config/voting.toml), got {value!r}")
    return {**VOTING_DEFAULTS, **voting}


def load_voting(path: str | None) -> dict:
    """The paper's voting parameters, with the fields of the JSON file at `path` overriding."""
    voting = dict(VOTING_DEFAULTS)
    if path is None:
        return voting
    voting.update(read_json_object(path, "voting override file", "must be a JSON object of voting parameters"))
    return validate_voting(voting, path)


def read_json_object(path: str, what: str, not_object: str) -> dict:
    """The JSON object in the file at `path`; errors name the file, what it is (`what`, when it is
    missing) and, for valid JSON of another kind, say `not_object`."""
    try:
        with open(path, encoding="utf-8") as handle:
            value = json.load(handle)
    except FileNotFoundError:
        raise DrowTrainError(f"{path}: {what} not found") from None
    except json.JSONDecodeError as err:
        raise DrowTrainError(f"{path}: line {err.lineno} column {err.colno}: invalid JSON: {err.msg}") from None
    if not isinstance(value, dict):
        raise DrowTrainError(f"{path}: {not_object}")
    return value


def build_metadata(
    name: str,
    fusion: str,
    cutout: dict,
    voting: dict,
    trained_on: dict,
    training: dict,
    metrics: dict,
    quantization: str | None = None,
    width: float = 1.0,
    memory: dict | None = None,
) -> dict:
    """The `drow-model/1` object, fields in the contract's order (`memory`: DR-SPAAM's)."""
    if quantization not in QUANTIZATIONS:
        raise DrowTrainError(f"quantization must be one of {QUANTIZATIONS}, got {quantization!r}")
    missing = [key for key in TRAINING_FIELDS if key not in training]
    if missing:
        raise DrowTrainError(f"training record lacks {missing}")
    meta = {
        "format": FORMAT,
        "architecture": ARCHITECTURES[fusion],
        "name": name,
        "classes": list(CLASSES),
        "cutout": dict(cutout),
        "fusion": fusion,
        "width": float(width),
        "voting": dict(voting),
        "quantization": quantization,
        "trained_on": {"shards": list(trained_on["shards"]), "class_counts": list(trained_on["class_counts"])},
        "training": {key: training[key] for key in TRAINING_FIELDS + TRAINING_OPTIONAL if key in training},
        "metrics": metrics,
    }
    if memory is not None:
        meta["memory"] = dict(memory)
    return meta


def validate_metadata(meta: object, where: str) -> dict:
    """Checks a parsed `drow` metadata object against the contract."""
    if not isinstance(meta, dict):
        raise DrowTrainError(f"{where}: metadata 'drow' must be a JSON object")
    if meta.get("fusion") not in ARCHITECTURES:
        raise DrowTrainError(f"{where}: metadata field 'fusion' is {meta.get('fusion')!r}, need one of {list(ARCHITECTURES)}")
    expected = {"format": FORMAT, "architecture": ARCHITECTURES[meta["fusion"]], "classes": CLASSES}
    for key, value in expected.items():
        if meta.get(key) != value:
            raise DrowTrainError(f"{where}: metadata field '{key}' must be {value!r}, got {meta.get(key)!r}")
    for key in ("name", "cutout", "voting", "quantization", "trained_on", "training", "metrics"):
        if key not in meta:
            raise DrowTrainError(f"{where}: metadata field '{key}' is missing")
    _validate_memory(meta, where)
    if meta["quantization"] not in QUANTIZATIONS:
        raise DrowTrainError(f"{where}: metadata field 'quantization' is {meta['quantization']!r}")
    # `width` (the channel multiplier) is absent in models from before it existed: 1.
    width = meta.setdefault("width", 1.0)
    if isinstance(width, bool) or not isinstance(width, (int, float)) or not 0.0 < width <= MAX_WIDTH:
        raise DrowTrainError(f"{where}: metadata field 'width' is {width!r}, need a number in (0, {MAX_WIDTH:g}]")
    validate_cutout(meta["cutout"], f"{where}: metadata")
    meta["voting"] = validate_voting(meta["voting"], f"{where}: metadata 'voting'")
    return meta


def _validate_memory(meta: dict, where: str) -> None:
    """A DR-SPAAM model has a `memory` object of `MEMORY_FIELDS`, positive; others have none."""
    memory = meta.get("memory")
    if meta["fusion"] != "spaam":
        if memory is not None:
            raise DrowTrainError(f"{where}: metadata field 'memory' belongs to DR-SPAAM models, not fusion {meta['fusion']!r}")
        return
    if not isinstance(memory, dict):
        raise DrowTrainError(f"{where}: a DR-SPAAM model needs the metadata field 'memory' (an object)")
    for key, kind in MEMORY_FIELDS.items():
        value = memory.get(key)
        ok = not isinstance(value, bool) and isinstance(value, (int, float) if kind is float else int)
        if not ok or not value > 0:
            raise DrowTrainError(f"{where}: metadata field 'memory.{key}' is {value!r}, need a positive {kind.__name__}")


def set_metadata(model: onnx.ModelProto, meta: dict) -> None:
    """Stores `meta` as the model's `drow` metadata_props entry (replacing an old one)."""
    kept = [prop for prop in model.metadata_props if prop.key != METADATA_KEY]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    model.metadata_props.add(key=METADATA_KEY, value=json.dumps(meta))


def get_metadata(model: onnx.ModelProto, where: str) -> dict:
    """The validated `drow` metadata of an ONNX model."""
    for prop in model.metadata_props:
        if prop.key == METADATA_KEY:
            try:
                meta = json.loads(prop.value)
            except json.JSONDecodeError as err:
                raise DrowTrainError(f"{where}: metadata 'drow' is not valid JSON: {err.msg}") from None
            return validate_metadata(meta, where)
    raise DrowTrainError(f"{where}: no 'drow' metadata; not a DROW model export")


def read_metadata(path: str) -> dict:
    """The validated `drow` metadata of the ONNX file at `path`."""
    try:
        model = onnx.load(path, load_external_data=False)
    except FileNotFoundError:
        raise DrowTrainError(f"{path}: model file not found") from None
    except Exception as err:  # onnx raises DecodeError and others for corrupt files
        raise DrowTrainError(f"{path}: not a readable ONNX model: {err}") from None
    return get_metadata(model, path)

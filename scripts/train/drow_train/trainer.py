"""Training DROW3 (paper, "Training"): softmax cross-entropy plus the Euclidean vote error
on foreground cutouts, Adam with the learning rate decaying exponentially from 1e-3 to 1e-6
over the run, left-right flips and target noise, optional foreground-heavy sampling (the
data is over 90% background)."""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from . import DrowTrainError, artifacts, evaluate
from .augment import add_target_noise, augment_batch
from .init_weights import freeze_batchnorm, load_source
from .metadata import build_metadata, default_name, load_voting, read_json_object
from . import spaam
from .model import MIN_SAMPLES, Drow3, network_config, parameter_count
from .quantize import CALIBRATION_DRAWS
from .shards import CLASSES, Pool, Shard, load_shards, same_cutout, split_data, subsampled_cutouts, truncated

CHECKPOINT_FORMAT = "drow-checkpoint/1"
# Default run lengths: about ten minutes on a 2-core CPU (0.4 s per batch of 256 at T=1,
# 1.2 s at T=5), and a proper run on a GPU.
CPU_STEPS = {1: 1500}
CPU_STEPS_TEMPORAL = 500
CUDA_STEPS = 20000
# Smoke runs: a handful of steps on a few hundred cutouts (or a few scans), export included.
SMOKE_STEPS, SMOKE_BATCH, SMOKE_ROWS, SMOKE_CALIBRATION = 4, 32, 256, 64
SMOKE_SCANS = 4


@dataclass
class TrainOptions:
    """Everything a run depends on (the CLI's flags)."""

    shards: str
    out: str
    val_shards: str | None = None
    fusion: str | None = None
    steps: int | None = None
    batch: int = 256
    name: str | None = None
    device: str = "cpu"
    seed: int = 0
    lr: float = 1e-3
    lr_final: float = 1e-6
    dropout: float = 0.25
    width: float = 1.0
    target_noise: float = 0.05
    flip: bool = True
    fg_fraction: float = 0.0
    val_fraction: float = 0.1
    val_max: int = 100_000
    log_every: int = 50
    voting: str | None = None
    calibration: int = 1024
    calibration_draws: int = CALIBRATION_DRAWS
    int8: bool = True
    threads: int | None = None
    precision: str = "fp32"
    smoke: bool = False
    init: str | None = None
    adaptation: str | None = None
    teacher: str | None = None
    distill_weight: float = 1.0
    distill_temperature: float = 2.0


def available_cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_steps(options: TrainOptions, time_steps: int) -> int:
    """The run length when `--steps` is not given."""
    if options.smoke:
        return SMOKE_STEPS
    if options.device == "cuda":
        return CUDA_STEPS
    return CPU_STEPS.get(time_steps, CPU_STEPS_TEMPORAL)


def drow_loss(logits, votes, classes, offsets):
    """(total, cross-entropy, vote error): the vote term is the mean Euclidean distance over
    foreground cutouts only (background has no object to vote for)."""
    cross_entropy = F.cross_entropy(logits, classes)
    foreground = (classes != 0).to(votes.dtype)
    distance = torch.sqrt(((votes - offsets) ** 2).sum(dim=1) + 1e-12)
    vote_error = (distance * foreground).sum() / foreground.sum().clamp(min=1.0)
    return cross_entropy + vote_error, cross_entropy, vote_error


def distill_loss(logits, votes, teacher_logits, teacher_votes, temperature: float):
    """(class term, vote term) of distillation from a teacher (Hinton et al., "Distilling the
    Knowledge in a Neural Network", 2015): the KL divergence of the student's class distribution
    from the teacher's, both softened by `temperature` and scaled by its square (so the term's
    gradients keep their size whatever the temperature), and the mean Euclidean distance of the
    student's votes to the teacher's, weighted by the teacher's foreground probability (a vote
    of a beam the teacher calls background means nothing)."""
    student = F.log_softmax(logits / temperature, dim=1)
    teacher = F.log_softmax(teacher_logits / temperature, dim=1)
    classes = F.kl_div(student, teacher, log_target=True, reduction="batchmean") * temperature ** 2
    weight = 1.0 - torch.softmax(teacher_logits, dim=1)[:, 0]
    distance = torch.sqrt(((votes - teacher_votes) ** 2).sum(dim=1) + 1e-12)
    return classes, (distance * weight).sum() / weight.sum().clamp(min=1.0)


def learning_rate(step: int, steps: int, start: float, final: float) -> float:
    """Exponential decay from `start` at step 0 to `final` at the last step."""
    progress = step / max(steps - 1, 1)
    return start * (final / start) ** progress


def sample_rows(rng: np.random.Generator, classes: np.ndarray, foreground: np.ndarray, batch: int,
                fg_fraction: float) -> np.ndarray:
    """A batch of rows: `fg_fraction` of them drawn from foreground cutouts, the rest uniform."""
    wanted = int(round(fg_fraction * batch)) if foreground.size else 0
    rows = rng.integers(0, classes.shape[0], batch - wanted)
    if wanted:
        rows = np.concatenate([rows, foreground[rng.integers(0, foreground.size, wanted)]])
    return rows


PRECISIONS = ("fp32", "bf16")


def _check_device(device: str) -> str:
    if device not in ("cpu", "cuda"):
        raise DrowTrainError(f"--device must be cpu or cuda, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise DrowTrainError("--device cuda: PyTorch sees no CUDA device (driver, CUDA_VISIBLE_DEVICES?)")
    return device


# CPU flags of the bfloat16 matrix instructions oneDNN uses. Without them bf16 is emulated:
# a late-fusion T=5 step took 3.2 s in bf16 against 1.9 s in fp32 on an AVX-512F Xeon without them.
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def bf16_cpu_warning(cpuinfo_path: str = "/proc/cpuinfo") -> str | None:
    """Why --precision bf16 would be slow on this CPU, or None (supported, or not knowable)."""
    try:
        with open(cpuinfo_path, encoding="utf-8") as handle:
            flags = next((line.split(":", 1)[1].split() for line in handle if line.startswith("flags")), None)
    except OSError:
        return None
    if flags is None or any(flag in flags for flag in BF16_CPU_FLAGS):
        return None
    return (f"--precision bf16: this CPU has none of {', '.join(BF16_CPU_FLAGS)} ({cpuinfo_path}), so "
            "bfloat16 is emulated and slower than fp32; use --precision fp32 here")


def train(options: TrainOptions) -> dict:
    """The whole run: load, train, evaluate, checkpoint, export; returns the report."""
    started = time.time()
    device = _check_device(options.device)
    if options.precision not in PRECISIONS:
        raise DrowTrainError(f"--precision must be one of {list(PRECISIONS)}, got {options.precision!r}")
    if not 0.0 <= options.val_fraction < 1.0:
        raise DrowTrainError(f"--val-fraction must be in [0, 1), got {options.val_fraction}")
    if options.precision == "bf16" and device == "cpu" and (warning := bf16_cpu_warning()):
        print(f"[train] warning: {warning}", flush=True)
    threads = options.threads or available_cores()
    torch.set_num_threads(threads)
    torch.manual_seed(options.seed)
    rng = np.random.default_rng(options.seed)

    train_set = load_shards(options.shards)
    val_set = load_shards(options.val_shards) if options.val_shards else None
    train_shards, val_shards, val_source = split_data(train_set, val_set, options.val_fraction)
    scans = train_set.scan_history > 0
    val_shards = subsampled_cutouts(val_shards, options.val_max)
    if options.smoke:
        rows = SMOKE_SCANS if scans else SMOKE_ROWS
        train_shards = [truncated(s, rows) for s in train_shards]
        val_shards = [truncated(s, rows) for s in val_shards]
    pool = ScanPool(train_shards) if scans else Pool(train_shards)
    if len(pool) == 0:
        raise DrowTrainError(f"{options.shards}: the training shards hold no cutouts")
    time_steps = train_set.scan_history or train_set.time_steps
    if train_set.samples < MIN_SAMPLES:
        raise DrowTrainError(f"{options.shards}: cutouts of {train_set.samples} samples; the DROW3 network needs at least {MIN_SAMPLES}")
    source_meta = None
    if scans and options.init:
        raise DrowTrainError("--init: fine-tuning a DR-SPAAM model is not built yet; train it from scratch")
    if scans and options.fusion not in (None, spaam.FUSION):
        raise DrowTrainError(f"{options.shards}: whole-scan shards train DR-SPAAM (--fusion spaam), not --fusion {options.fusion}")
    if not scans and options.fusion == spaam.FUSION:
        raise DrowTrainError(f"{options.shards}: --fusion spaam trains on whole scans: export the shards with "
                             "`drow dataset export --scan-history T`")
    if options.init:
        network, source_meta = load_source(options.init, options.dropout)
        if not same_cutout(train_set.cutout, source_meta["cutout"]):
            raise DrowTrainError(f"{options.shards}: cutout parameters {train_set.cutout} differ from "
                                 f"{options.init}'s {source_meta['cutout']}")
        if options.fusion and options.fusion != source_meta["fusion"]:
            raise DrowTrainError(f"--fusion {options.fusion}, but {options.init} has fusion {source_meta['fusion']}")
        if options.width != 1.0 and options.width != network.width:
            raise DrowTrainError(f"--width {options.width}, but {options.init} has width {network.width}")
    fusion = source_meta["fusion"] if source_meta else options.fusion or (
        spaam.FUSION if scans else "none" if time_steps == 1 else "late")
    name = options.name or (f"{source_meta['name']}-tuned" if source_meta else default_name(fusion, time_steps, options.width))
    steps = options.steps if options.steps is not None else default_steps(options, time_steps)
    batch = SMOKE_BATCH if options.smoke else options.batch
    if steps < 1 or batch < 2:
        raise DrowTrainError(f"need --steps >= 1 and --batch >= 2, got {steps} and {batch}")
    if not 0.0 <= options.fg_fraction <= 1.0:
        raise DrowTrainError(f"--fg-fraction must be in [0, 1], got {options.fg_fraction}")
    if options.int8 and (options.calibration < 1 or options.calibration_draws < 1):
        raise DrowTrainError(f"--calibration and --calibration-draws must be >= 1 (or --no-int8), "
                             f"got {options.calibration} and {options.calibration_draws}")
    # A fine-tuned model keeps the voting tuned for its source unless told otherwise.
    voting = source_meta["voting"] if source_meta and not options.voting else load_voting(options.voting)
    if options.adaptation and not options.init:
        raise DrowTrainError("--adaptation records a fine-tuning: it needs --init")
    adaptation = _read_adaptation(options.adaptation)
    teacher, distillation = _load_teacher(options, train_set, scans, device)

    if scans:
        network = spaam.DrSpaam(time_steps, options.dropout, options.width, train_set.samples)
    elif source_meta is None:
        network = Drow3(fusion, time_steps, options.dropout, options.width)
    network = network.to(device)
    unit = "scans" if scans else "cutouts"
    print(f"[train] {name}: fusion {fusion}, T={time_steps}, width {network.width:g}, {parameter_count(network):,} parameters; "
          f"{len(pool):,} training {unit} {pool.class_counts()}, validation: {val_source}; "
          f"{steps} steps of {batch} on {device} ({threads} threads, {options.precision})", flush=True)

    draw = (scan_batches if scans else cutout_batches)(pool, options, batch, rng, network)
    if teacher is not None:
        print(f"[train] distilling {distillation['teacher']} ({sum(p.numel() for p in teacher.parameters()):,} parameters): "
              f"weight {options.distill_weight:g}, temperature {options.distill_temperature:g}", flush=True)
    history, train_wall = _train_loop(network, draw, options, steps, device, teacher)

    val_result = evaluate.evaluate(evaluate.torch_predictor(network, device), val_shards)
    print(f"[val] {evaluate.summary(val_result)}", flush=True)
    for profile, result in val_result["per_profile"].items():
        if len(val_result["per_profile"]) > 1:
            print(f"[val] {profile}: {evaluate.summary({'all': result})}", flush=True)

    training = {"steps": steps, "batch_size": batch, "wall_s": round(train_wall, 1), "device": device,
                "seed": options.seed, "precision": options.precision}
    if distillation:
        training["distillation"] = distillation
    metrics = {"val": val_result["all"], "val_per_profile": val_result["per_profile"], "val_source": val_source}
    meta = build_metadata(name, fusion, train_set.cutout, voting,
                          {"shards": train_set.sources, "class_counts": pool.class_counts()}, training, metrics,
                          width=network.width, memory=spaam.memory_metadata(network) if scans else None)
    if source_meta:
        meta["adaptation"] = {"source": source_meta["name"], "source_file": os.path.basename(options.init),
                              "source_training": source_meta["training"], **adaptation}

    os.makedirs(options.out, exist_ok=True)
    parity_input = artifacts.pick_parity(val_shards or train_shards, rng)
    calibration_count = SMOKE_CALIBRATION if options.smoke else options.calibration
    calibration = (artifacts.pick_calibration(train_shards, calibration_count * options.calibration_draws, rng)
                   if options.int8 else None)
    checkpoint_path = os.path.join(options.out, f"{name}.pt")
    save_checkpoint(checkpoint_path, network, meta, parity_input, calibration)
    print(f"[train] checkpoint {checkpoint_path}", flush=True)

    exported = artifacts.export_models(network, meta, options.out, parity_input, calibration, val_shards,
                                       options.calibration_draws)
    report = {
        "name": name,
        "options": asdict(options),
        "parameters": parameter_count(network),
        "host": {"python": platform.python_version(), "torch": torch.__version__, "threads": threads},
        "training": training,
        "history": history,
        "train_class_counts": pool.class_counts(),
        "validation": {"source": val_source, **val_result},
        "files": {"checkpoint": checkpoint_path, **{k: v["path"] for k, v in exported.items()}},
        "onnx": exported,
        "wall_s": round(time.time() - started, 1),
    }
    report_path = os.path.join(options.out, f"{name}.report.json")
    with open(report_path, "w", encoding="utf-8") as handle:
        json.dump(report, handle, indent=2)
    print(f"[train] report {report_path} ({report['wall_s']} s in all)", flush=True)
    return report


def _read_adaptation(path: str | None) -> dict:
    """The JSON object `drow adapt` writes about the pseudo-labels (stored in the metadata)."""
    if path is None:
        return {}
    return read_json_object(path, "adaptation record", "the adaptation record must be a JSON object")


def _load_teacher(options: TrainOptions, train_set, scans: bool, device: str):
    """The frozen teacher network of `--teacher` and its record for the metadata, or (None, None)."""
    if options.teacher is None:
        if options.distill_weight != TrainOptions.distill_weight or \
                options.distill_temperature != TrainOptions.distill_temperature:
            raise DrowTrainError("--distill-weight and --distill-temperature need --teacher")
        return None, None
    if not (options.distill_weight > 0 and np.isfinite(options.distill_weight)):
        raise DrowTrainError(f"--distill-weight must be a positive number, got {options.distill_weight}")
    if not (options.distill_temperature > 0 and np.isfinite(options.distill_temperature)):
        raise DrowTrainError(f"--distill-temperature must be a positive number, got {options.distill_temperature}")
    if scans:
        raise DrowTrainError("--teacher: distilling into a DR-SPAAM model is not built yet (whole-scan shards)")
    try:
        teacher, meta = load_source(options.teacher, dropout=0.0)
    except DrowTrainError as err:  # name the flag, and the file where the reason does not
        where = "--teacher" if options.teacher in str(err) else f"--teacher {options.teacher}"
        raise DrowTrainError(f"{where}: {err}") from None
    if not same_cutout(train_set.cutout, meta["cutout"]):
        raise DrowTrainError(f"--teacher {options.teacher}: its cutouts {meta['cutout']} differ from the "
                             f"shards' {train_set.cutout}; the teacher must see the student's inputs")
    for parameter in teacher.parameters():
        parameter.requires_grad_(False)
    record = {"teacher": meta["name"], "teacher_file": os.path.basename(options.teacher),
              "weight": options.distill_weight, "temperature": options.distill_temperature}
    return teacher.to(device).eval(), record


def cutout_batches(pool: Pool, options: TrainOptions, batch: int, rng: np.random.Generator, network):
    """`draw()` of single-beam shards: (network inputs, classes, offsets) of a batch of
    cutouts, flipped and noised (`augment`)."""
    foreground = np.flatnonzero(pool.classes != 0)
    generator = torch.Generator().manual_seed(options.seed)

    def draw():
        cutouts, classes, offsets = pool.gather(sample_rows(rng, pool.classes, foreground, batch, options.fg_fraction))
        cutouts, offsets = augment_batch(torch.from_numpy(cutouts), torch.from_numpy(offsets), options.flip,
                                         options.target_noise, generator)
        return (cutouts,), classes, offsets

    return draw


class ScanPool:
    """The scan sequences of several scan-layout shards, for drawing training crops."""

    def __init__(self, shards):
        self.shards = [s for s in shards if s.count]
        self.starts = np.concatenate([[0], np.cumsum([s.count for s in self.shards])]).astype(np.int64)

    def __len__(self) -> int:
        return int(self.starts[-1])

    def class_counts(self) -> list[int]:
        """Beams per class over all scans."""
        counts = np.zeros(len(CLASSES), np.int64)
        for shard in self.shards:
            counts += np.bincount(np.asarray(shard.classes, dtype=np.int64).reshape(-1), minlength=counts.size)
        return counts.tolist()

    def scans_with(self) -> dict[int, np.ndarray]:
        """Per foreground class that occurs, the global rows of the scans holding a beam of it."""
        rows = {c: [] for c in range(1, len(CLASSES))}
        for start, shard in zip(self.starts, self.shards):
            classes = np.asarray(shard.classes)
            for c in rows:
                rows[c].append(start + np.flatnonzero((classes == c).any(axis=1)))
        return {c: np.concatenate(r) for c, r in rows.items() if sum(len(x) for x in r)}

    def row(self, index: int) -> tuple[Shard, int]:
        """The shard and local row of global row `index`."""
        owner = int(np.searchsorted(self.starts, index, side="right") - 1)
        return self.shards[owner], index - int(self.starts[owner])


def scan_batches(pool: ScanPool, options: TrainOptions, batch: int, rng: np.random.Generator, network):
    """`draw()` of scan-layout shards: `batch // spaam.CROP` crops of `spaam.CROP` target beams
    with their context (`spaam.crop_batch`), flipped half the time. `--fg-fraction` of the crops
    are placed over a beam of a foreground class, the class drawn uniformly from those that occur
    and the scan from those holding it: in whole scans walkers are 0.6% of the beams (a tenth of
    the foreground), so crops over any foreground beam left them almost unseen (0% validation
    accuracy after 2500 steps); the other crops are a random place of a random scan."""
    crops = max(1, batch // spaam.CROP)
    context = spaam.margin(network.time_steps, network.window)
    generator = torch.Generator().manual_seed(options.seed)
    scans_with = pool.scans_with()
    foreground = sorted(scans_with)

    def draw():
        parts = []
        for _ in range(crops):
            around = None
            if foreground and rng.random() < options.fg_fraction:
                around = foreground[int(rng.integers(len(foreground)))]
                shard, row = pool.row(int(scans_with[around][rng.integers(scans_with[around].size)]))
            else:
                shard, row = pool.row(int(rng.integers(len(pool))))
            sample = (np.asarray(shard.cutouts[row]), np.asarray(shard.classes[row], np.int64),
                      np.asarray(shard.offsets[row]))
            if options.flip and rng.random() < 0.5:
                sample = spaam.flip_scans(*sample)
            parts.append(spaam.crop_batch(*sample, rng, spaam.CROP, context, around))
        cutouts, targets, classes, offsets = (np.stack([np.ascontiguousarray(p[k]) for p in parts]) for k in range(4))
        offsets = torch.from_numpy(offsets.reshape(-1, 2).astype(np.float32))
        offsets = add_target_noise(offsets, options.target_noise, generator)
        return (torch.from_numpy(cutouts), torch.from_numpy(targets)), classes.reshape(-1), offsets

    return draw


def _train_loop(network, draw, options: TrainOptions, steps: int, device: str, teacher=None):
    """`steps` optimiser steps on the batches `draw()` returns (network inputs, classes, offsets);
    with a `teacher`, its outputs on the same augmented batch are targets as well (`distill_loss`)."""
    optimiser = torch.optim.Adam(network.parameters(), lr=options.lr)
    log_every = max(1, min(options.log_every, steps))
    history, window = [], []
    # bf16 autocast with channels-last activations: the layout oneDNN's AMX / AVX-512 BF16
    # kernels want. Weights, optimiser state, BatchNorm statistics and the loss stay fp32.
    bf16 = options.precision == "bf16"
    if bf16:
        network.to(memory_format=torch.channels_last)
    network.train()
    if options.init:
        freeze_batchnorm(network)
    started = last_log = time.time()
    for step in range(steps):
        for group in optimiser.param_groups:
            group["lr"] = learning_rate(step, steps, options.lr, options.lr_final)
        inputs, classes, offsets = draw()
        classes = torch.from_numpy(classes).to(device)
        inputs = tuple(tensor.to(device) for tensor in inputs)
        with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=bf16):
            logits, votes = network(*inputs)
            if teacher is not None:
                with torch.no_grad():
                    teacher_logits, teacher_votes = teacher(*inputs)
        loss, cross_entropy, vote_error = drow_loss(logits.float(), votes.float(), classes, offsets.to(device))
        distill_terms = []
        if teacher is not None:
            distill_classes, distill_votes = distill_loss(logits.float(), votes.float(), teacher_logits.float(),
                                                          teacher_votes.float(), options.distill_temperature)
            loss = loss + options.distill_weight * (distill_classes + distill_votes)
            distill_terms = [distill_classes.detach(), distill_votes.detach()]
        if not torch.isfinite(loss):
            raise DrowTrainError(f"step {step}: loss is {loss.item()} (learning rate {options.lr} too high?)")
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        accuracy = (logits.argmax(dim=1) == classes).float().mean()
        window.append(torch.stack([loss.detach(), cross_entropy.detach(), vote_error.detach(), *distill_terms, accuracy]))
        if (step + 1) % log_every == 0 or step + 1 == steps:
            means = torch.stack(window).mean(dim=0).tolist()
            now = time.time()
            entry = {"step": step + 1, "loss": means[0], "cross_entropy": means[1], "vote_error_m": means[2],
                     "accuracy": means[-1], "lr": optimiser.param_groups[0]["lr"],
                     "s_per_step": (now - last_log) / len(window)}
            teacher_terms = ""
            if teacher is not None:
                entry["distill_classes"], entry["distill_votes_m"] = means[3], means[4]
                teacher_terms = f" + teacher: classes {means[3]:.4f}, votes {means[4]:.4f} m"
            history.append(entry)
            print(f"[train] step {entry['step']}/{steps} loss {entry['loss']:.4f} (ce {entry['cross_entropy']:.4f} "
                  f"+ vote {entry['vote_error_m']:.4f} m{teacher_terms}) acc {100 * entry['accuracy']:.1f}% "
                  f"lr {entry['lr']:.2e} {entry['s_per_step']:.2f} s/step", flush=True)
            window, last_log = [], now
    network.to(memory_format=torch.contiguous_format)
    network.eval()
    return history, time.time() - started


def save_checkpoint(path: str, network, meta: dict, parity_input: np.ndarray, calibration: np.ndarray | None):
    """Weights plus what re-exporting needs without the shards (see `export.py`)."""
    torch.save({
        "format": CHECKPOINT_FORMAT,
        "network": network_config(network),
        "state_dict": {k: v.detach().cpu() for k, v in network.state_dict().items()},
        "metadata": meta,
        "parity_input": torch.from_numpy(parity_input),
        "calibration": None if calibration is None else torch.from_numpy(calibration),
    }, path)


def load_checkpoint(path: str) -> dict:
    """A checkpoint written by `save_checkpoint`, validated."""
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise DrowTrainError(f"{path}: checkpoint not found") from None
    except Exception as err:  # torch raises many kinds for corrupt or foreign files
        raise DrowTrainError(f"{path}: not a readable checkpoint: {err}") from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != CHECKPOINT_FORMAT:
        raise DrowTrainError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return checkpoint

"""`stow train`: the training loop, single process or under torchrun (DistributedDataParallel).

A run folder holds config.yaml, log.csv (every loss term, every `log_every` iterations), val.csv
(held-out losses), checkpoints/NNNNNNN.safetensors + .state.pt (weights; optimiser, schedule and
scaler state) every `checkpoint_every` iterations, checkpoint.json naming the newest complete pair
(rewritten atomically after both files exist, so a kill never pairs mismatched files), and
weights.safetensors at the end. `resume=True` continues from the checkpoint after a crash or a kill.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

import torch
import torch.distributed as dist
import yaml
from safetensors.torch import load_file
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from stow.config import Config, ModelConfig, TrainConfig, stride4_channels
from stow.data import ytvis
from stow.data.dataset import SequenceDataset, collate
from stow.fileio import atomic_write, atomic_write_text
from stow.model.backbone import widen_first_conv
from stow.model.stow import SegmentationNetwork
from stow.train.transplant import transplant
from stow.weights import read_metadata, save_weights, saved_model_config

POINTER = "checkpoint.json"
CRITERION_PREFIX = "criterion."
NO_DECAY = ("level_embed", "query_feat", "query_pos")  # embeddings: no weight decay (Mask2Former's recipe)
GATE_SUFFIX = ".multi_frame.gate"  # model.multi_frame_gate's scalars
# AdamW moves a parameter by about the learning rate a step, so at 1e-4 a gate starting at 0 would
# need thousands of steps to open as far as tanh(0.5); at 100x it can in about 150 (the default warm-up included)
GATE_LR_FACTOR = 100.0
MAX_SKIPPED_STEPS = 20  # consecutive non-finite losses tolerated under AMP before the run stops


class TrainingStep(torch.nn.Module):
    """Network and criterion in one module, so DDP also averages the criterion's learnable
    temperature across processes. The criterion configures the network for the outputs it reads."""

    def __init__(self, model: SegmentationNetwork, criterion: torch.nn.Module):
        super().__init__()
        criterion.configure(model)
        self.model, self.criterion = model, criterion

    def forward(self, frames: torch.Tensor, targets: list) -> dict[str, torch.Tensor]:
        outputs = self.model(frames)
        with torch.autocast(frames.device.type, enabled=False):  # losses in full precision
            outputs = {key: [{k: v.float() for k, v in layer.items()} for layer in layers]
                       for key, layers in outputs.items()}
            return self.criterion(outputs, targets)


ENCODER_PREFIXES = ("backbone.", "pixel_decoder.")


def load_encoder(model: SegmentationNetwork, path: str | Path) -> None:
    """Start the backbone and pixel decoder from a weights file (of any architecture with the same
    encoder); the decoder keeps its fresh initialisation. RGB weights can start an RGB-D network:
    the depth channel of the first convolution starts at zero, as from ImageNet."""
    _load_part(model, path, ENCODER_PREFIXES, "encoder",
               "match model.backbone, hidden_dim, mask_dim, enc_levels and stride4_dim")


WEIGHTLESS_KEYS = {"pretrained", "backbone_weights", "dropout"}  # how a network starts or trains, not its weights
VITA_KEYS = {"object_enc_layers", "object_dec_layers"}  # weights of VITA's object layers only


def network_differences(cfg: ModelConfig, saved: ModelConfig) -> list[str]:
    """The model keys in which a run's network differs from the one a weights file holds: every key
    but WEIGHTLESS_KEYS (and VITA_KEYS outside VITA); RGB weights starting an RGB-D network is no
    difference (see load_encoder). Tensor shapes alone miss some, e.g. fewer decoder layers."""
    own, theirs = (dict(asdict(c), stride4_dim=stride4_channels(c)) for c in (cfg, saved))  # 0 means hidden_dim
    ignored = WEIGHTLESS_KEYS | (VITA_KEYS if "vita" not in (cfg.architecture, saved.architecture) else set())
    if not (cfg.multi_frame or saved.multi_frame):
        ignored |= {"multi_frame_gate", "multi_frame_positions"}  # settings of no layer
    return [key for key in own if key not in ignored and own[key] != theirs[key]
            and not (key == "in_channels" and (theirs[key], own[key]) == (3, 4))]


def load_init_weights(model: SegmentationNetwork, path: str | Path) -> None:
    """Start every weight of the network from a weights file (fine-tuning, or a long run carried on
    from its last shipped weights); RGB weights can start an RGB-D network as in `load_encoder`. The
    run's model section must describe the file's network (network_differences)."""
    saved = saved_model_config(path)
    differing = network_differences(model.cfg, saved)
    if differing:
        shown = ", ".join(f"model.{k} is {getattr(model.cfg, k)!r} here but {getattr(saved, k)!r} there"
                          for k in differing)
        raise ValueError(f"train.init_weights {path} holds another network than this config's ({shown}); set those "
                         f"keys as the file has them (e.g. model.{differing[0]}={getattr(saved, differing[0])}) or "
                         "start from other weights")
    _load_part(model, path, ("",), "network", "use the model section the file was trained with "
               "(its metadata's model_config)")


def _load_part(model: SegmentationNetwork, path: str | Path, prefixes: tuple[str, ...], part: str, hint: str) -> None:
    read_metadata(path)  # a clear error for a missing or foreign file
    tensors = load_file(str(path))
    own = {k: v for k, v in model.state_dict().items() if k.startswith(prefixes)}
    widen_first_conv(tensors, "backbone." + model.backbone.first_conv, model.cfg.in_channels)
    misfit = [k for k, v in own.items() if k not in tensors or tensors[k].shape != v.shape]
    if misfit:
        raise ValueError(f"{path} does not hold this config's {part} ({len(misfit)} of {len(own)} tensors missing "
                         f"or of another shape, e.g. {misfit[0]}); {hint}")
    model.load_state_dict({**model.state_dict(), **{k: tensors[k] for k in own}})


def lr_factor(iteration: int, cfg) -> float:
    """Linear warm-up from warmup_factor, then x lr_gamma at each of lr_steps."""
    warm = 1.0
    if iteration < cfg.warmup_iters:
        alpha = iteration / max(1, cfg.warmup_iters)
        warm = cfg.warmup_factor * (1 - alpha) + alpha
    return warm * cfg.lr_gamma ** sum(iteration >= s for s in cfg.lr_steps)


def _distributed() -> tuple[int, int, torch.device]:
    """(rank, world size, device); starts the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local)
    return rank, world, torch.device("cpu")


def cpu_has_bfloat16() -> bool:
    """Whether this CPU computes bfloat16 natively (AMX or AVX-512 BF16); elsewhere it is emulated, and slower."""
    return any(getattr(torch.cpu, probe, lambda: False)() for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))


def training_data(train: TrainConfig, depth: bool, seed: int) -> torch.utils.data.Dataset:
    """The videos of every folder in train.data (comma-separated) as one dataset, each video drawn
    as often as any other: e.g. a steady-light and a changing-light set, mixed."""
    folders = [folder.strip() for folder in (train.data or "").split(",") if folder.strip()]
    if not folders:
        raise ValueError(f"train.data names no dataset folder: {train.data!r}")
    if len(set(folders)) < len(folders):
        raise ValueError(f"train.data names a folder twice: {train.data!r}")
    if len(folders) > 1 and train.sequences:
        raise ValueError(f"train.sequences keeps the first N videos of one folder, and train.data names {len(folders)}; "
                         "give one folder, or train.sequences=0")
    sets = [SequenceDataset(folder, train.frames, train.size, augment=True, colour_jitter=train.colour_jitter,
                            rotation_degrees=train.rotation_degrees, depth=depth, seed=seed + k, max_videos=train.sequences)
            for k, folder in enumerate(folders)]
    return sets[0] if len(sets) == 1 else torch.utils.data.ConcatDataset(sets)


def _to(targets: list, device: torch.device) -> list:
    return [[{k: v.to(device) for k, v in frame.items()} for frame in seq] for seq in targets]


def _info(cfg: Config, iteration: int) -> dict[str, str]:
    """Weights-file metadata: what a tracker needs besides the network (its input size and the
    tracker settings), and how many iterations the weights have had, counting those of the file in
    train.init_weights."""
    before = _trained_iterations(cfg.train.init_weights) if cfg.train.init_weights else 0
    return {"iteration": str(iteration), "trained_iterations": str(before + iteration),
            "input_size": f"{cfg.train.size[0]}x{cfg.train.size[1]}", "tracker": json.dumps(asdict(cfg.tracker))}


def _trained_iterations(path: str | Path) -> int:
    metadata = read_metadata(path)  # files from before trained_iterations count their own run only
    return int(metadata.get("trained_iterations", metadata.get("iteration", 0)))


def save_checkpoint(run: Path, step: TrainingStep, cfg: Config, optimizer, scheduler, scaler, iteration: int) -> None:
    """Write the weights and the training state, then point checkpoint.json at them; older pairs go."""
    folder = run / "checkpoints"
    weights, state = folder / f"{iteration:07d}.safetensors", folder / f"{iteration:07d}.state.pt"
    extra = {CRITERION_PREFIX + k: v for k, v in step.criterion.state_dict().items()}
    save_weights(weights, step.model, cfg.model, extra=extra, info=_info(cfg, iteration))
    payload = {"iteration": iteration, "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
               "scaler": scaler.state_dict()}
    atomic_write(state, lambda tmp: torch.save(payload, tmp))
    ytvis.write_json_atomic(run / POINTER, {"iteration": iteration, "weights": weights.name, "state": state.name})
    for old in folder.iterdir():
        if old.name not in (weights.name, state.name):
            old.unlink(missing_ok=True)


def checkpoint_iteration(run: Path) -> int | None:
    """Iterations done at the run's newest checkpoint, or None if it has none."""
    pointer = Path(run) / POINTER
    return json.loads(pointer.read_text())["iteration"] if pointer.exists() else None


def load_checkpoint(run: Path, step: TrainingStep, optimizer, scheduler, scaler) -> int:
    """Restore a run's checkpoint; returns the number of iterations already done."""
    pointer = json.loads((run / POINTER).read_text())
    weights, state_file = run / "checkpoints" / pointer["weights"], run / "checkpoints" / pointer["state"]
    try:
        tensors = load_file(str(weights))
        state = torch.load(state_file, map_location="cpu", weights_only=True)  # no code runs
    except Exception as e:  # safetensors, zip and unpickling errors of a damaged file have no common type
        raise ValueError(f"the checkpoint {weights.name} / {state_file.name} in {run / 'checkpoints'} cannot be read "
                         f"({str(e).splitlines()[0]}); restore it or start the run afresh in another --out") from e
    try:
        step.model.load_state_dict({k: v for k, v in tensors.items() if not k.startswith(CRITERION_PREFIX)}, strict=True)
        step.criterion.load_state_dict({k[len(CRITERION_PREFIX):]: v for k, v in tensors.items()
                                        if k.startswith(CRITERION_PREFIX)})
        optimizer.load_state_dict(state["optimizer"])
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"the checkpoint in {run} does not fit this config's network; resume with the run's "
                         f"own config.yaml ({str(e).splitlines()[0]})") from e
    scheduler.load_state_dict(state["scheduler"])
    if state["scaler"]:  # empty when the run was checkpointed without mixed precision
        scaler.load_state_dict(state["scaler"])
    return int(state["iteration"])


def _optimizer(model: SegmentationNetwork, criterion: torch.nn.Module, cfg) -> torch.optim.AdamW:
    """AdamW with the backbone at a lower learning rate, multi-frame attention's gates at a higher
    one, and no weight decay on norms, biases, embeddings, gates and the learnable temperature. An
    RGB-D network's first convolution learns at the full rate: its depth weights start at zero and
    have everything to learn."""
    groups: dict[tuple[bool, bool, bool], list] = {}
    named = [(f"model.{n}", p) for n, p in model.named_parameters()] + [(f"criterion.{n}", p) for n, p in criterion.named_parameters()]
    full_rate = f"model.backbone.{model.backbone.first_conv}" if model.cfg.in_channels == 4 else None
    for name, p in named:
        if p.requires_grad:  # without gates the middle flag is always False: the groups (and checkpoints) of before
            key = (name.startswith("model.backbone.") and name != full_rate, name.endswith(GATE_SUFFIX),
                   p.ndim <= 1 or any(tag in name for tag in NO_DECAY))
            groups.setdefault(key, []).append(p)
    return torch.optim.AdamW(
        [{"params": params, "lr": cfg.lr * (cfg.backbone_lr_factor if backbone else GATE_LR_FACTOR if gate else 1.0),
          "weight_decay": 0.0 if no_decay else cfg.weight_decay, "is_backbone": backbone}
         for (backbone, gate, no_decay), params in sorted(groups.items())]
    )


class CsvLog:
    """Appends rows of named numbers; the first row fixes the columns."""

    def __init__(self, path: Path):
        self.path = path

    def truncate_after(self, iteration: int) -> None:
        """Drop rows past `iteration`: a resumed run redoes them."""
        if not self.path.exists():
            return
        with open(self.path, newline="") as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if int(r["iteration"]) <= iteration]
        self.path.unlink()
        for row in kept:
            self.write(row)

    def write(self, row: dict) -> None:
        new = not self.path.exists()
        with open(self.path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)


@torch.no_grad()
def evaluate_losses(step: TrainingStep, dataset: SequenceDataset, device: torch.device, max_videos: int = 50) -> dict[str, float]:
    """Mean loss terms on held-out sequences (no augmentation, fixed frame choice)."""
    step.eval()
    totals: dict[str, float] = {}
    count = min(len(dataset), max_videos)
    for index in range(count):
        sample = collate([dataset[index]])
        losses = step(sample["frames"].to(device), _to(sample["targets"], device))
        for k, v in losses.items():
            totals[k] = totals.get(k, 0.0) + float(v) / count
    step.train()
    return totals


def run_training(cfg: Config, architecture, resume: bool = False, progress: bool = True) -> Path:
    """Train per `cfg` the network of `architecture` (its .network class, built from cfg.model, and its
    .criterion, from cfg.loss: an entry of stow.methods.ARCHITECTURES, through which stow.methods.train
    calls this); returns the path of the final weights file."""
    if architecture.name != cfg.model.architecture:  # the weights file would name another network than it holds
        raise ValueError(f"run_training was given the {architecture.name} architecture for a config of "
                         f"model.architecture={cfg.model.architecture}; train through stow.methods.train")
    rank, world, device = _distributed()
    run = Path(cfg.train.out)
    saved = checkpoint_iteration(run)
    if not resume and saved is not None:  # every rank checks, so none waits for a dead one
        raise ValueError(f"{run} already holds a checkpoint; pass --resume to continue it, or choose another --out")
    resumed_at = saved if resume and saved is not None else 0  # the checkpoint's iteration, restored below
    # the data is read first, so that a wrong path leaves no run folder behind
    data = training_data(cfg.train, depth=cfg.model.in_channels == 4, seed=cfg.train.seed + resumed_at)
    val = (SequenceDataset(cfg.train.val_data, cfg.train.frames, cfg.train.size, depth=cfg.model.in_channels == 4,
                           seed=cfg.train.seed) if cfg.train.val_data and rank == 0 else None)
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        if not (resume and (run / "config.yaml").exists()):  # a resume keeps the run's own config on record
            atomic_write_text(run / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    torch.manual_seed(cfg.train.seed + rank)

    model = architecture.network(cfg.model)
    if cfg.train.init_encoder:
        load_encoder(model, cfg.train.init_encoder)  # a resumed run's checkpoint overrides it below
    if cfg.train.init_weights:
        load_init_weights(model, cfg.train.init_weights)
    if cfg.train.init_transplant:  # a resumed run's checkpoint overrides it below
        fresh = transplant(model, cfg.train.init_transplant)
        if rank == 0 and progress:
            print(f"started from {cfg.train.init_transplant}, all but {len(fresh)} tensors: {', '.join(fresh)}")
    model = model.to(device)
    criterion = architecture.criterion(cfg.loss).to(device)
    step = TrainingStep(model, criterion)
    optimizer = _optimizer(model, criterion, cfg.train)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda it: lr_factor(it, cfg.train))
    use_amp = cfg.train.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    use_bfloat16 = cfg.train.cpu_bfloat16 and device.type == "cpu" and cpu_has_bfloat16()
    autocast = dict(device_type=device.type, dtype=torch.float16 if use_amp else torch.bfloat16,
                    enabled=use_amp or use_bfloat16)
    done = load_checkpoint(run, step, optimizer, scheduler, scaler) if resume and saved is not None else 0

    sampler = torch.utils.data.DistributedSampler(data, world, rank, seed=cfg.train.seed) if world > 1 else None
    loader = torch.utils.data.DataLoader(data, batch_size=cfg.train.batch_size, shuffle=sampler is None, sampler=sampler,
                                         collate_fn=collate, num_workers=cfg.train.workers,
                                         drop_last=len(data) >= cfg.train.batch_size * world)
    trainer = DistributedDataParallel(step) if world > 1 else step
    parameters = [p for group in optimizer.param_groups for p in group["params"]]
    log, val_log = CsvLog(run / "log.csv"), CsvLog(run / "val.csv")
    if rank == 0:
        log.truncate_after(done)
        val_log.truncate_after(done)

    bar = tqdm(total=cfg.train.iterations, initial=done, unit="it", disable=not progress or rank != 0, desc="train")
    epoch, batches, start = done // max(1, len(loader)), None, time.perf_counter()
    iteration, non_finite = done, 0
    while iteration < cfg.train.iterations:
        if batches is None:
            if sampler is not None:
                sampler.set_epoch(epoch)
            batches, epoch = iter(loader), epoch + 1
        batch = next(batches, None)
        if batch is None:
            batches = None
            continue
        frames = batch["frames"].to(device, non_blocking=True)
        with torch.autocast(**autocast):
            losses = trainer(frames, _to(batch["targets"], device))
        total = losses["total"].item()
        non_finite = 0 if math.isfinite(total) else non_finite + 1
        # under AMP the scaler skips an overflowing step itself; a loss that stays non-finite is a real failure
        if non_finite > (MAX_SKIPPED_STEPS if use_amp else 0):
            raise RuntimeError(f"the loss became {total} at iteration {iteration}; lower train.lr")
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(losses["total"]).backward()
        if cfg.train.clip_grad_norm > 0:
            scaler.unscale_(optimizer)
            torch.nn.utils.clip_grad_norm_(parameters, cfg.train.clip_grad_norm)
        scaler.step(optimizer)
        scaler.update()
        scheduler.step()
        iteration += 1
        bar.update(1)
        if rank != 0:
            continue
        if iteration % cfg.train.log_every == 0 or iteration == cfg.train.iterations:
            row = {"iteration": iteration, "lr": next(g["lr"] for g in optimizer.param_groups if not g["is_backbone"]),
                   "seconds": round(time.perf_counter() - start, 2)}
            row.update({k: round(v.item(), 6) for k, v in losses.items()})
            log.write(row)
            bar.set_postfix(loss=f"{total:.3f}")
        if iteration % cfg.train.checkpoint_every == 0 or iteration == cfg.train.iterations:
            save_checkpoint(run, step, cfg, optimizer, scheduler, scaler, iteration)
        if cfg.train.keep_every and iteration % cfg.train.keep_every == 0:
            save_weights(run / "weights" / f"{iteration:07d}.safetensors", model, cfg.model, info=_info(cfg, iteration))
        if val is not None and (iteration % cfg.train.eval_every == 0 or iteration == cfg.train.iterations):
            val_log.write({"iteration": iteration, **{k: round(v, 6) for k, v in evaluate_losses(step, val, device).items()}})
    bar.close()
    weights = run / "weights.safetensors"
    if rank == 0:
        save_weights(weights, model, cfg.model, info=_info(cfg, iteration))
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return weights

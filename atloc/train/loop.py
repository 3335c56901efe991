"""``atloc train``: the training loop.

Reproducibility: everything random in an epoch (shuffling, crops, jitter,
dropout) is drawn from generators seeded by ``(seed, epoch, rank)`` at the
start of the epoch, and checkpoints are written at epoch ends. A run resumed
from ``last.pt`` therefore continues exactly as the uninterrupted run would,
with no RNG state to carry (``tests/atloc/train/test_train.py`` kills a run
and checks it).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler, Subset
from tqdm import tqdm

from atloc.data.transforms import ImageNormalizer
from atloc.memory import reuse_freed_memory
from atloc.precision import autocast, resolve_precision
from atloc.errors import AtLocError
from atloc.evaluate import predict, predict_with_attention
from atloc.pose_metrics import FramePoses, summarize_errors
from atloc.losses import LossTerms, build_criterion
from atloc.models import ATTENTION_MODELS, TRAINABLE_MODELS, build_model
from atloc.models.attention import mean_statistics
from atloc.runs.checkpoint import inference_payload, load_checkpoint, save_checkpoint
from atloc.runs.config import TrainConfig
from atloc.runs.data import (compute_run_stats, eval_loader, image_store, make_dataset, resolve_dataset,
                             training_and_validation, validation_source)
from atloc.runs.run_dir import RunDir, RunStats
from atloc.runs.lock import run_lock
from atloc.train.distributed import DistEnv, init_distributed, shutdown

log = logging.getLogger(__name__)

#: Without validation frames, the attention diagnostics are read on this many training frames (test-time crop).
DIAGNOSTIC_FRAMES = 128


class TrainingError(AtLocError):
    """Training cannot go on (a non-finite loss); the last good checkpoint is kept."""


class TrainStep(nn.Module):
    """Model and criterion in one module, so DDP averages the loss weights' gradients too."""

    def __init__(self, model: nn.Module, criterion: nn.Module, precision: str, device: torch.device):
        super().__init__()
        self.model, self.criterion = model, criterion
        self.precision, self.device = precision, device

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> LossTerms:
        with autocast(self.precision, self.device):
            pred = self.model(x)
        return self.criterion(pred.float(), y)


def epoch_seed(seed: int, epoch: int, rank: int = 0) -> int:
    return (seed * 1_000_003 + epoch * 7919 + rank * 104_729) % (2**63)


def lr_factor(schedule: str, step: int, total_steps: int, warmup_steps: int) -> float:
    """Multiplier of the base learning rate at ``step`` (0-based): linear warm-up, then constant or cosine to 0."""
    if schedule not in ("none", "cosine"):
        raise ValueError(f"unknown schedule {schedule!r}")
    if warmup_steps and step < warmup_steps:
        return (step + 1) / warmup_steps
    if schedule == "none":
        return 1.0
    progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def _loss_weights(criterion: nn.Module) -> dict[str, float]:
    return {name: float(p.detach()) for name, p in criterion.named_parameters()}


def _remove_partial_checkpoints(run: RunDir) -> None:
    """Temporary checkpoint files a killed trainer left (``atomic_path``'s ``.<name>.<host>-<pid>.tmp.pt``). Every
    one, not only those of dead processes of this host (``remove_dead_temporaries``): the lock says no other
    trainer, here or on another host, is writing them."""
    for tmp in run.checkpoints.glob(".*.tmp.pt") if run.checkpoints.is_dir() else []:
        log.info("removing %s, left by a killed trainer", tmp)
        tmp.unlink(missing_ok=True)


def _training_precision(cfg: TrainConfig, device: torch.device, env: DistEnv, resumed_row: dict | None) -> str:
    """bf16 or fp32 for this run: a resumed ``auto`` run keeps the precision it trained with (a new measurement
    on a busier machine could choose the other and the resumed epochs would not match); otherwise
    ``resolve_precision``, decided on rank 0 for every rank."""
    recorded = (resumed_row or {}).get("precision")
    if cfg.precision == "auto" and recorded in ("bf16", "fp32"):
        log.info("precision auto: %s, as the run trained so far", recorded)
        return recorded
    return env.broadcast_object(env.on_main(resolve_precision, cfg.precision, device))


def _check_new_run(run: RunDir, cfg: TrainConfig) -> None:
    if cfg.resume:
        if not run.last.is_file():
            raise AtLocError(f"{run.last}: nothing to resume (no last checkpoint in {run.path})")
    elif run.last.is_file():
        raise AtLocError(f"{run.path}: already holds a trained run; pass --resume or choose another --out")


#: ``on_progress(images_done, images_total)``: the images this call trains, after each batch (rank 0).
ProgressCallback = Callable[[int, int], None]


def train(cfg: TrainConfig, on_progress: ProgressCallback | None = None) -> dict:
    """Train ``cfg.model`` into the run directory ``cfg.out``; returns the last epoch's metrics row.

    Rank 0 holds the run's lock (``atloc.runs.lock``) from before anything is written to the end: a second
    trainer into the same folder is refused with the lock's holder named. ``on_progress`` is told the images
    trained so far and in all (a resumed run: those still to train) after each batch.
    """
    env = init_distributed()
    try:
        with contextlib.ExitStack() as held:
            return _train(cfg, env, held, on_progress)
    finally:
        shutdown(env)


def make_optimizer(param_groups: list[dict], lr: float, device: torch.device) -> torch.optim.Adam:
    """Adam, with its fused kernel on the CPU and CUDA: one pass over each parameter and no temporaries, the
    same update to rounding (``tests/atloc/train/test_train.py``; its speed: ``benchmarks/train_levers.py``)."""
    return torch.optim.Adam(param_groups, lr=lr, fused=device.type in ("cpu", "cuda") or None)


def _resolved(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with its dataset, root, cache folder and run folder made concrete and absolute.

    config.json then names the data wherever the run is opened from (the
    embedded scene is generated here if absent).
    """
    kind, root, scene = resolve_dataset(cfg.data)
    cfg.data.dataset, cfg.data.root, cfg.data.scene = kind, root, scene
    if cfg.data.cache_dir is not None:
        cfg.data.cache_dir = Path(cfg.data.cache_dir).absolute()
    if cfg.data.camera_models is not None:
        cfg.data.camera_models = Path(cfg.data.camera_models).absolute()
    if cfg.data.pseudo_gt is not None:
        cfg.data.pseudo_gt = Path(cfg.data.pseudo_gt).absolute()
    cfg.out = Path(cfg.out).absolute()
    return cfg


def _train(cfg: TrainConfig, env: DistEnv, held: contextlib.ExitStack, on_progress: ProgressCallback | None) -> dict:
    """``train``'s steps, in order (``_Training``): set up, read the data, build, resume, wrap for the processes,
    start the diagnostics; then per epoch train, validate (rank 0) and save (rank 0), until the last epoch or
    ``--max-minutes``."""
    t = _Training(cfg, env, on_progress)
    t.setup(held)
    t.load_data()
    t.build()
    t.resume()
    t.wrap()
    t.start_diagnostics()
    row: dict = {}
    for epoch in range(t.start_epoch, t.cfg.optim.epochs):
        row = t.train_epoch(epoch)
        last_epoch = epoch + 1 == t.cfg.optim.epochs
        out_of_time = t.out_of_time()
        validate = t.val_set is not None and ((epoch + 1) % t.cfg.val_every == 0 or last_epoch or out_of_time)
        if out_of_time and not last_epoch:
            row["stopped"] = "max_minutes"
        if env.is_main:
            t.validate(row, validate)
            t.save(epoch, row, validate)
        env.barrier()
        if out_of_time:
            if env.is_main:
                log.info("stopping after epoch %d: --max-minutes %.1f reached", epoch + 1, t.cfg.max_minutes)
            break
    return row


class _Training:
    """One ``train`` call: what its steps share, and the steps as methods, in the order ``_train`` takes them."""

    def __init__(self, cfg: TrainConfig, env: DistEnv, on_progress: ProgressCallback | None):
        self.run = RunDir(cfg.out)
        self.start_wall = time.perf_counter()
        self.cfg, self.env, self.on_progress = cfg, env, on_progress

    def setup(self, held: contextlib.ExitStack) -> None:
        """Every check that can fail on bad input, before anything is written; then (rank 0) the run's lock,
        held until ``held`` closes, and the folder checked and swept; the resolved config on every rank; the seeds."""
        cfg, env, run = self.cfg, self.env, self.run
        cfg.validate()
        if cfg.model not in TRAINABLE_MODELS:
            raise AtLocError(f"--model {cfg.model}: an imported family (atloc import); atloc train trains "
                             f"{', '.join(TRAINABLE_MODELS)}")
        env.on_main(lambda: (run.ensure_writable(), held.enter_context(run_lock(run.path)), _check_new_run(run, cfg),
                             _remove_partial_checkpoints(run)))
        self.cfg = cfg = env.broadcast_object(env.on_main(_resolved, cfg))
        self.device = env.device
        if self.device.type == "cpu":
            reuse_freed_memory()
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed % 2**32)

    def load_data(self) -> None:
        """The training and validation frames, their image stores, the run's statistics (computed and saved with
        the config in a new run, read in a resumed one) and the datasets."""
        cfg, env, run = self.cfg, self.env, self.run
        train_index, val_index = training_and_validation(cfg)
        per_rank_batch = max(1, cfg.optim.batch_size // env.world_size)
        if len(train_index) < per_rank_batch * env.world_size:
            raise AtLocError(f"{len(train_index)} training frames are fewer than one batch of "
                             f"{per_rank_batch * env.world_size} (--batch-size {cfg.optim.batch_size}): no step "
                             f"would train; lower --batch-size")
        indexes = [train_index] + ([val_index] if val_index is not None else [])
        # rank 0 builds the image stores (a corrupt image fails there, and so on every rank); the others open them
        stores = env.on_main(lambda: [image_store(i, cfg.data, progress=cfg.progress) for i in indexes])
        if not env.is_main:
            stores = [image_store(i, cfg.data, progress=False) for i in indexes]
        train_store, val_store = stores[0], (stores[1] if val_index is not None else None)

        if cfg.resume:
            stats = RunStats.load(run.stats)
        else:
            stats = compute_run_stats(train_index, train_store)
            if env.is_main:
                cfg.save(run.config)
                stats.save(run.stats)

        self.tuples = tuples = cfg.model == "atloc-plus"
        self.train_set = make_dataset(train_index, train_store, stats, cfg.data, train=True, tuples=tuples)
        self.val_set = make_dataset(val_index, val_store, stats, cfg.data, train=False) \
            if val_index is not None else None
        self.steps_per_epoch = max(1, len(self.train_set) // (per_rank_batch * env.world_size))
        self.train_index, self.val_index, self.train_store, self.stats = train_index, val_index, train_store, stats
        self.per_rank_batch = per_rank_batch

    def build(self) -> None:
        """The model, the loss, the image normaliser, the optimiser and the learning-rate schedule."""
        cfg, device, stats = self.cfg, self.device, self.stats
        pretrained = {"auto": "auto", "on": True, "off": False}[cfg.pretrained]
        model = build_model(cfg.model, pretrained=pretrained, dropout=cfg.dropout,
                            attention_init=cfg.attention_init).to(device)
        self.model = model = model.to(memory_format=torch.channels_last)
        criterion = build_criterion(cfg.model, beta=cfg.beta, gamma=cfg.gamma,
                                    **({"relative": cfg.relative, "t_std": stats.pose.t_std} if self.tuples else {}))
        self.criterion = criterion = criterion.to(device)
        self.normalizer = ImageNormalizer(stats.image).to(device)
        # the original decayed the loss weights too (docs/design.md §9); they get their own group without decay
        self.optimizer = make_optimizer([
            {"params": model.parameters(), "weight_decay": cfg.optim.weight_decay},
            {"params": criterion.parameters(), "weight_decay": 0.0},
        ], cfg.optim.lr, device)
        total_steps = self.steps_per_epoch * cfg.optim.epochs
        warmup = int(cfg.optim.warmup_epochs * self.steps_per_epoch)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(cfg.optim.schedule, s, total_steps, warmup))

    def resume(self) -> None:
        """Where training starts: epoch 0 of a new run, or after the epoch ``last.pt`` holds, with its weights, loss
        weights, optimiser, schedule and best validation (rank 0 cuts metrics.jsonl back to that epoch); and how
        many images remain to train."""
        cfg, env, run = self.cfg, self.env, self.run
        self.start_epoch, self.best, self.resumed_row = 0, math.inf, None
        if cfg.resume:
            ck = load_checkpoint(run.last, cfg.model, for_resume=True)
            self.model.load_state_dict(ck["model_state_dict"])
            self.criterion.load_state_dict(ck["criterion_state_dict"])
            self.optimizer.load_state_dict(ck["optim_state_dict"])
            self.scheduler.load_state_dict(ck["scheduler_state_dict"])
            self.start_epoch, self.best = ck["epoch"] + 1, ck["best_median_t_m"]
            self.resumed_row = ck.get("metrics_row")
            if env.is_main:
                run.keep_metrics_through(self.start_epoch, self.resumed_row)
                log.info("resuming %s from epoch %d", run.path, self.start_epoch)
        per_step_images = self.per_rank_batch * env.world_size * (3 if self.tuples else 1)
        self.to_train = (cfg.optim.epochs - self.start_epoch) * self.steps_per_epoch * per_step_images
        self.trained = 0

    def wrap(self) -> None:
        """The precision (a resumed ``auto`` run keeps its own); model and loss in one ``TrainStep``, in DDP over
        the processes, with a distributed sampler; the log line of what trains."""
        cfg, env, train_set, val_set = self.cfg, self.env, self.train_set, self.val_set
        self.precision = _training_precision(cfg, self.device, env, self.resumed_row)
        step_module = TrainStep(self.model, self.criterion, self.precision, self.device)
        self.wrapped = DistributedDataParallel(step_module) if env.enabled else step_module
        self.sampler = DistributedSampler(train_set, env.world_size, env.rank, shuffle=True, seed=cfg.seed,
                                          drop_last=True) if env.enabled else None
        if env.is_main:
            log.info("training %s on %d frames (validation: %s, %d frames) with %s, %d process(es), %s", cfg.model,
                     len(train_set), validation_source(cfg), len(val_set) if val_set is not None else 0,
                     self.precision, env.world_size, self.device)

    def start_diagnostics(self) -> None:
        """The attention diagnostics (rank 0, attention models): on the validation frames at each validation, else
        every epoch on a fixed spread of training frames (the demo and the studies hold none out); a new run reads
        them once before its first step too (how the init starts)."""
        cfg, env = self.cfg, self.env
        self.diagnostics = None
        if env.is_main and cfg.model in ATTENTION_MODELS and self.val_set is None:
            plain = make_dataset(self.train_index, self.train_store, self.stats, cfg.data, train=False)
            rows = np.unique(np.linspace(0, len(plain) - 1, min(DIAGNOSTIC_FRAMES, len(plain))).round().astype(int))
            self.diagnostics = (eval_loader(Subset(plain, rows.tolist()), self.per_rank_batch, cfg.data.workers),
                                f"{len(rows)} training frames")
        elif env.is_main and cfg.model in ATTENTION_MODELS:
            self.diagnostics = (eval_loader(self.val_set, self.per_rank_batch, cfg.data.workers), "validation")
        self.attention_start = None
        if self.diagnostics is not None and self.start_epoch == 0:  # step 0: how the init starts
            self.attention_start = self._attention()[1]

    def train_epoch(self, epoch: int) -> dict:
        """One epoch, everything random in it drawn from generators seeded by (seed, epoch, rank); its metrics row
        (mean losses over the processes, loss weights, learning rate, speed). A non-finite loss on any rank stops
        every rank with a TrainingError."""
        cfg, env, run, device = self.cfg, self.env, self.run, self.device
        normalizer, wrapped, optimizer, scheduler = self.normalizer, self.wrapped, self.optimizer, self.scheduler
        seed = epoch_seed(cfg.seed, epoch, env.rank)
        torch.manual_seed(seed)  # dropout and the in-process crops of this epoch
        generator = torch.Generator().manual_seed(seed)
        if self.sampler is not None:
            self.sampler.set_epoch(epoch)
        loader = DataLoader(self.train_set, batch_size=self.per_rank_batch, drop_last=True,
                            num_workers=cfg.data.workers,
                            sampler=self.sampler or RandomSampler(self.train_set, generator=generator),
                            generator=generator, persistent_workers=False)
        self.model.train()
        sums = torch.zeros(5, dtype=torch.float64)
        images, batches = 0, 0
        t0 = time.perf_counter()
        bar = tqdm(loader, total=len(loader), disable=not (cfg.progress and env.is_main), leave=False,
                   desc=f"epoch {epoch + 1}/{cfg.optim.epochs}", unit="batch")
        for b, batch in enumerate(bar):
            x = normalizer(batch["image"].to(device, non_blocking=True))
            if x.ndim == 4:
                x = x.contiguous(memory_format=torch.channels_last)
            y = batch["target"].to(device)
            terms = wrapped(x, y)
            # every rank stops on a non-finite loss on any rank, or the others would wait in all-reduce for ever
            if env.any(not bool(torch.isfinite(terms.total.detach()))):
                kept = f"{run.last} (epoch {epoch})" if run.last.is_file() else "no checkpoint yet"
                raise TrainingError(f"non-finite loss at epoch {epoch + 1}, batch {b + 1}; last good checkpoint: "
                                    f"{kept}")
            optimizer.zero_grad(set_to_none=True)
            terms.total.backward()
            optimizer.step()
            scheduler.step()
            parts = [terms.total, terms.t_abs, terms.q_abs, terms.t_rel, terms.q_rel]
            sums += torch.tensor([float(p.detach()) if p is not None else 0.0 for p in parts], dtype=torch.float64)
            batches += 1
            batch_images = x.shape[0] * (x.shape[1] if x.ndim == 5 else 1)
            images += batch_images
            rate = images * env.world_size / (time.perf_counter() - t0)
            bar.set_postfix(loss=f"{float(terms.total.detach()):.3f}", img_s=f"{rate:.0f}")
            self.trained += batch_images * env.world_size
            if self.on_progress is not None and env.is_main:
                self.on_progress(self.trained, self.to_train)
        bar.close()
        epoch_s = time.perf_counter() - t0
        means = env.all_reduce_mean(sums / max(1, batches))
        row = {"epoch": epoch + 1, "loss": means[0].item(), "t_abs": means[1].item(), "q_abs": means[2].item()}
        if self.tuples:
            row.update(t_rel=means[3].item(), q_rel=means[4].item())
        row.update(_loss_weights(self.criterion))
        row.update(lr=optimizer.param_groups[0]["lr"], images=images * env.world_size,
                   images_per_s=images * env.world_size / epoch_s, epoch_s=epoch_s, precision=self.precision,
                   threads=torch.get_num_threads())
        return row

    def out_of_time(self) -> bool:
        """Whether ``--max-minutes`` has run out: rank 0's clock decides for every rank (ranks that disagreed would
        wait for each other for ever)."""
        cfg, start_wall = self.cfg, self.start_wall
        return self.env.broadcast_object(
            cfg.max_minutes is not None and (time.perf_counter() - start_wall) / 60 >= cfg.max_minutes)

    def validate(self, row: dict, validate: bool) -> None:
        """Rank 0: into the epoch's row, the diagnostics read before the first step (once), the validation errors
        (and the attention on the validation frames) when the epoch validates, else the attention on the training
        frames; and the wall time so far."""
        cfg = self.cfg
        if self.attention_start is not None:
            row["attention_start"], self.attention_start = self.attention_start, None
        if validate:
            if self.diagnostics is not None:
                outputs, row["attention"] = self._attention()
            else:
                outputs = predict(self.model, eval_loader(self.val_set, self.per_rank_batch, cfg.data.workers),
                                  self.normalizer, self.precision, self.device)
            poses = FramePoses.from_outputs(outputs, self.val_index, self.stats.pose)
            row["val"] = {**summarize_errors(poses.t_error_m, poses.r_error_deg), "source": validation_source(cfg)}
        elif self.diagnostics is not None and self.val_set is None:
            row["attention"] = self._attention()[1]
        row["wall_s"] = time.perf_counter() - self.start_wall

    def save(self, epoch: int, row: dict, validate: bool) -> None:
        """Rank 0: best.pt when the validation improved, then last.pt (holding this epoch's row), then the row in
        metrics.jsonl, and its summary line."""
        cfg, run = self.cfg, self.run
        improved = validate and row["val"]["median_t_m"] < self.best
        if improved:
            self.best = row["val"]["median_t_m"]
        payload = {"kind": "resume", "epoch": epoch, "model_name": cfg.model,
                   "model_state_dict": self.model.state_dict(), "criterion_state_dict": self.criterion.state_dict(),
                   "optim_state_dict": self.optimizer.state_dict(),
                   "scheduler_state_dict": self.scheduler.state_dict(), "best_median_t_m": self.best,
                   "config": cfg.to_dict(), "stats": self.stats.to_dict()}
        # best.pt, then last.pt (holding this epoch's row), then the row: after a kill between any two, a
        # resume from last.pt re-trains what last.pt lacks (deterministically, so best.pt comes out the same)
        # and logs the row last.pt holds if metrics.jsonl lacks it
        payload["metrics_row"] = row
        if improved:
            save_checkpoint(run.best, inference_payload(payload))
        save_checkpoint(run.last, payload)
        run.append_metrics(row)
        log.info(_summary_line(row, cfg.optim.epochs))

    def _attention(self) -> tuple[np.ndarray, dict]:
        return _attention_row(self.model, *self.diagnostics, self.normalizer, self.precision, self.device)


def _attention_row(model: nn.Module, loader: DataLoader, source: str, normalizer: ImageNormalizer, precision: str,
                   device: torch.device) -> tuple[np.ndarray, dict]:
    """Outputs of ``loader``'s frames and the metrics row's ``attention`` entry (mean summaries over them)."""
    outputs, stats = predict_with_attention(model, loader, normalizer, precision, device)
    return outputs, {**mean_statistics(stats), "frames": len(outputs), "source": source}


def _summary_line(row: dict, epochs: int) -> str:
    s = (f"epoch {row['epoch']}/{epochs}  loss {row['loss']:.4f}  t {row['t_abs']:.4f}  q {row['q_abs']:.4f}  "
         f"beta {row['beta']:.2f} gamma {row['gamma']:.2f}  {row['images_per_s']:.0f} img/s  {row['epoch_s']:.0f} s")
    if "val" in row:
        v = row["val"]
        s += f"  val median {v['median_t_m']:.2f} m {v['median_r_deg']:.1f}°  mean {v['mean_t_m']:.2f} m"
    if "attention" in row:
        a = row["attention"]
        s += f"  attention entropy {a['row_entropy']:.2f} row max {a['row_max']:.3f} |W(y)|/|x| {a['branch_ratio']:.3f}"
    return s

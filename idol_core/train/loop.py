"""The training loop: one process or `torchrun` DDP (nccl on CUDA, gloo on CPU).

Per step: sample B subjects per process (RNG seeded by (seed, rank, step), so resuming or
changing the number of processes is reproducible), the published views, the differentiable
forward, the loss, backward (DDP averages gradients over processes), global grad-norm clip,
Adam with the warm-up + cosine learning rate of that step. Rank 0 writes OUT/log.jsonl,
OUT/loss.png, checkpoints (OUT/checkpoints, resumable) and finally OUT/model.safetensors.
SIGTERM / SIGINT: checkpoint at the end of the current step, then stop.
"""
from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from ..model.checkpoint import load_checkpoint, save_checkpoint
from ..model.config import get_preset
from ..model.network import IdolNet
from .checkpoint import latest_checkpoint, load_train_checkpoint, save_train_checkpoint
from .config import TrainConfig, lr_factor
from .forward import ClothingLayers, ColorPriors, GaussianTemplate, SubjectBatch, training_forward
from .losses import mv_color_active, training_loss
from .records import SubjectRecord, make_batch, published_views


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: Optional[str] = None) -> DistInfo:
    """From torchrun's environment (WORLD_SIZE > 1): init the process group (nccl on CUDA,
    gloo on CPU). Single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    import torch.distributed as dist

    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    cuda = (device or ("cuda" if torch.cuda.is_available() else "cpu")).startswith("cuda")
    if not dist.is_initialized():
        if cuda:
            torch.cuda.set_device(local)
        dist.init_process_group("nccl" if cuda else "gloo")
    return DistInfo(rank, world, local)


def sample_batch(records: Sequence[SubjectRecord], config: TrainConfig, step: int, rank: int = 0,
                 priors: Optional[ColorPriors] = None, layers: Optional[ClothingLayers] = None) -> SubjectBatch:
    """Batch `step` of process `rank` (deterministic); with `priors`, their colour priors; with
    `layers`, the clothing layers of records that have one (estimated fits)."""
    d = config.data
    rng = np.random.default_rng([config.seed, rank, step])
    idx = rng.integers(len(records), size=config.optim.batch_size)
    recs = [records[i] for i in idx]
    views = [published_views(rng, r.num_views, r.front_view, d.view_bins)[: 1 + d.supervise_views] for r in recs]
    batch = make_batch(recs, views, d.render_factor, d.input_factor, d.color_jitter, rng)
    if priors is not None:
        if d.input_factor != 1 or d.color_jitter > 0:
            raise ValueError("the colour prior needs data.input_factor 1 and no colour jitter")
        batch.color_prior = priors(recs)
    if layers is not None and any(r.clothing is not None for r in recs):
        batch.layer = layers(recs)
    return batch


def build_network(config: TrainConfig, device: torch.device) -> IdolNet:
    if config.init_from:
        net = load_checkpoint(config.init_from, device=device)
    else:
        torch.manual_seed(config.seed)
        net = IdolNet(get_preset(config.model))
    net.set_grad_checkpointing(config.grad_checkpointing)
    return net.to(device).train()


def apply_prior_init(net: IdolNet, body, template: GaussianTemplate, records: Sequence[SubjectRecord],
                     config: TrainConfig) -> None:
    """train/prior_init.py with the training set's mean pose and front camera (same init on
    every process: it depends on the data and the seed only)."""
    from .prior_init import positional_prior_init
    from .records import scale_camera

    rec = records[0]
    f = config.data.input_factor
    cam = scale_camera(rec.cameras[rec.front_view], f)
    mean_pose = np.mean([np.asarray(r.full_pose) for r in records], 0)
    positional_prior_init(net, body, template.samples, mean_pose, cam, (cam.height, cam.width))


class _StopFlag:
    def __init__(self) -> None:
        self.requested = False
        self._old: dict = {}

    def __enter__(self) -> "_StopFlag":
        try:
            for s in (signal.SIGTERM, signal.SIGINT):
                self._old[s] = signal.signal(s, self._handle)
        except ValueError:  # not the main thread
            pass
        return self

    def _handle(self, signum, frame) -> None:
        self.requested = True

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def train(config: TrainConfig, records: Optional[Sequence[SubjectRecord]] = None, device: Optional[str] = None,
          resume: bool = True, stop_at: Optional[int] = None,
          log: Callable[[str], None] = print) -> dict:
    """Train (or resume) per `config`. `records`: the training subjects (default: config.data).
    `stop_at`: end after this step (a checkpoint is written), leaving the schedule as configured.
    Returns {"step", "out_dir", "last": last log record}."""
    dist_info = init_distributed(device)
    dev = torch.device(device or (f"cuda:{dist_info.local_rank}" if torch.cuda.is_available() else "cpu"))
    out = Path(config.out_dir)
    if dist_info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(config.to_json())
    if records is None:
        from .datasets import open_dataset

        records = open_dataset(config.data.root, config.data.split, config.data.max_subjects, config.body,
                               config.data.cache_views)
    if not records:
        from .datasets import DatasetError

        raise DatasetError(f"no training subjects in {config.data.root!r} (split {config.data.split})")
    from ..body import load_body

    body = load_body(config.body, config.smplx_dir or None)
    if config.data.fit == "estimated":
        records = _estimated(records, body, config, dist_info, out, log)
    template = GaussianTemplate(body, config.num_gaussians, config.sample_seed).to(dev)
    net = build_network(config, dev)
    if config.prior_init and not config.init_from:
        apply_prior_init(net, body, template, records, config)
    params = [p for p in net.parameters() if p.requires_grad]
    o = config.optim
    opt = torch.optim.Adam(params, lr=o.lr, betas=o.betas, weight_decay=o.weight_decay)
    start = 0
    ckpt = latest_checkpoint(out) if resume else None
    if ckpt is not None:
        start = load_train_checkpoint(ckpt, net, opt).step
        log(f"resumed from {ckpt} (step {start})")
    model = net
    if dist_info.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        model = DDP(net, device_ids=[dev.index] if dev.type == "cuda" else None)
    lpips_net = None
    if config.loss.lpips > 0:
        from .lpips import load_lpips

        lpips_net = load_lpips(device=dev)
    mv = None
    if config.loss.mv_color > 0:
        from .mvcolor import MultiViewTargets

        mv = MultiViewTargets(body, template.samples)
        by_name = {r.name: r for r in records}
    priors = ColorPriors(template) if net.config.color_prior else None
    layers = ClothingLayers(template)
    end = min(o.max_steps, stop_at) if stop_at is not None else o.max_steps
    last: dict = {}
    log_f = open(out / "log.jsonl", "a") if dist_info.is_main else None
    try:
        with _StopFlag() as stop:
            for step in range(start, end):
                t0 = time.perf_counter()
                lr = o.lr * lr_factor(step, o)
                for g in opt.param_groups:
                    g["lr"] = lr
                batch = sample_batch(records, config, step, dist_info.rank, priors, layers).to(dev)
                fwd = training_forward(model, template, batch, config.bf16, config.antialias)
                extra = {}
                if mv is not None and mv_color_active(config.loss, step):
                    extra = {"colors": fwd.canonical.colors,
                             "color_targets": mv([by_name[n] for n in batch.names]).to(dev)}
                losses = training_loss(fwd.images, batch.targets, fwd.canonical.offsets, config.loss, step, lpips_net,
                                       **extra)
                opt.zero_grad(set_to_none=True)
                losses["total"].backward()
                gnorm = torch.nn.utils.clip_grad_norm_(params, o.grad_clip if o.grad_clip > 0 else float("inf"))
                opt.step()
                last = {"step": step + 1, "lr": lr, "grad_norm": float(gnorm), "sec": round(time.perf_counter() - t0, 3),
                        "subjects": batch.names, **{k: float(v.detach()) for k, v in losses.items()}}
                if log_f is not None:
                    log_f.write(json.dumps(last) + "\n")
                    log_f.flush()
                    if (step + 1) % config.log_every == 0 or step == start:
                        log(f"step {step + 1}/{o.max_steps} loss {last['total']:.4f} mse {last['mse']:.4f} "
                            f"lr {lr:.2e} |g| {last['grad_norm']:.2f} {last['sec']:.1f}s")
                    if (step + 1) % config.plot_every == 0:
                        from .plots import plot_losses

                        plot_losses(out / "log.jsonl", out / "loss.png")
                done = step + 1 == end or stop.requested
                if (step + 1) % config.ckpt_every == 0 or done:
                    if dist_info.is_main:
                        save_train_checkpoint(out, step + 1, net, opt, config, keep=config.keep_checkpoints)
                    _barrier(dist_info)
                if stop.requested:
                    log(f"stop requested: checkpoint at step {step + 1}")
                    break
    finally:
        if log_f is not None:
            log_f.close()
    if dist_info.is_main and last and last["step"] == o.max_steps:
        save_checkpoint(net, out / "model.safetensors", metadata={"step": str(last["step"]), "train_config": config.name})
        from .plots import plot_losses

        plot_losses(out / "log.jsonl", out / "loss.png")
    return {"step": last.get("step", start), "out_dir": str(out), "last": last}


def _estimated(records, body, config: TrainConfig, info: DistInfo, out: Path, log) -> list[SubjectRecord]:
    """The records in their estimated fits' worlds (train/fitted.py); the main process fits what
    the cache lacks, the others then read it."""
    from .fitted import estimated_records

    cache = Path(config.data.fit_cache) if config.data.fit_cache else out / "estimated_fits"
    if info.is_main:
        recs = estimated_records(records, body, cache, log)
    _barrier(info)
    if not info.is_main:
        recs = estimated_records(records, body, cache, log)
    if not recs:
        from .datasets import DatasetError

        raise DatasetError(f"no training subject has an estimated fit (see {cache})")
    log(f"training on {len(recs)} of {len(records)} subjects with their estimated fits")
    return recs


def _barrier(info: DistInfo) -> None:
    if info.world > 1:
        import torch.distributed as dist

        dist.barrier()

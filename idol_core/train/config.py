"""Typed training configs (saved with every checkpoint) and their presets.

A config FILE (`idol train --config FILE`, JSON or TOML) names a preset and overrides any
nested key, e.g. {"base": "tiny_cpu", "optim": {"max_steps": 2000}, "data": {"root": "data/x"}};
unknown keys are rejected. `paper` follows IDOL-FACTS "Training"; `tiny_cpu` is the budget
the shipped default was trained with on 2 shared CPU cores (see docs/TRAINING.md).
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

from ..limits import MAX_BATCH_SIZE, MAX_GAUSSIANS, MAX_LR, MAX_TRAIN_STEPS
from ..model.config import ConfigError, config_from_dict, config_to_jsonable


@dataclass(frozen=True)
class DataConfig:
    root: str = ""  # dataset folder (runner output / HuGe100K root) or "synthetic:N[:WxH]"
    split: str = "train"  # train | val | test | all
    supervise_views: int = 4  # published: [front, front, 3 binned] -> front input + 4 supervising
    view_bins: int = 3
    render_factor: int = 1  # supervise at the stored resolution / this (box-downsampled targets)
    input_factor: int = 1  # network input at the stored resolution / this (the net resizes anyway)
    color_jitter: float = 0.0  # 0 = no augmentation (see records.py)
    max_subjects: int = 0  # 0 = all subjects of the split
    cache_views: bool = True  # keep decoded views in memory (uint8)
    # the body and cameras the network is trained on: "known" (the dataset's) or "estimated" (the
    # photo fit of each input view, as a real photo gets it: train/fitted.py), the fits cached in
    # fit_cache ("" = OUT_DIR/estimated_fits)
    fit: str = "known"
    fit_cache: str = ""

    def __post_init__(self) -> None:
        _check(1 <= self.supervise_views <= 64 and 1 <= self.view_bins <= 64,
               f"data.supervise_views/view_bins must be in [1, 64], got {self.supervise_views}/{self.view_bins}")
        _check(1 <= self.render_factor <= 64 and 1 <= self.input_factor <= 64,
               f"data.render_factor/input_factor must be in [1, 64], got {self.render_factor}/{self.input_factor}")
        _check(self.max_subjects >= 0, f"data.max_subjects must be >= 0, got {self.max_subjects}")
        if self.root.startswith("synthetic:"):  # its numbers, before a run folder is made
            from .datasets import DatasetError, parse_synthetic

            try:
                parse_synthetic(self.root)
            except DatasetError as e:
                raise ConfigError(f"data.root: {e}") from None
        _check(0 <= self.color_jitter < 1, "data.color_jitter must be in [0, 1)")
        _check(self.split in ("train", "val", "test", "all"), f"data.split must be train|val|test|all, got {self.split!r}")
        _check(self.fit in ("known", "estimated"), f"data.fit must be known|estimated, got {self.fit!r}")


@dataclass(frozen=True)
class LossConfig:
    """Weights on images in [-1, 1] (IDOL-FACTS): 20 MSE + 10 LPIPS-VGG + 1 mean(offset^2)."""

    mse: float = 20.0
    lpips: float = 10.0
    offset: float = 1.0
    ssim: float = 0.0  # optional: weight * (1 - SSIM)
    lpips_every: int = 1  # LPIPS term on every k-th step only (CPU budget); 1 = always
    lpips_factor: int = 1  # LPIPS on renders box-downsampled by this factor
    # NOT in the paper: MSE ([-1, 1]) of the Gaussians' colours to multi-view colour targets
    # (train/mvcolor.py), on steps < mv_color_until (0 = every step); 0 = off
    mv_color: float = 0.0
    mv_color_until: int = 0

    def __post_init__(self) -> None:
        for k in ("mse", "lpips", "offset", "ssim", "mv_color"):
            _in(f"loss.{k}", getattr(self, k), 0, 1e6)
        _check(self.mv_color_until >= 0, "loss.mv_color_until must be >= 0")
        _check(1 <= self.lpips_every <= MAX_TRAIN_STEPS and 1 <= self.lpips_factor <= 64,
               "loss.lpips_every must be >= 1, loss.lpips_factor in [1, 64]")


@dataclass(frozen=True)
class OptimConfig:
    """Adam; linear warm-up from warmup_start * lr, cosine decay to final_fraction * lr at decay_steps."""

    lr: float = 5e-4
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    warmup_steps: int = 10_000
    warmup_start: float = 0.001
    decay_steps: int = 100_000
    final_fraction: float = 0.001
    max_steps: int = 80_000  # the authors stopped at 80k of the 100k schedule
    grad_clip: float = 10.0  # max global grad norm (0 = off)
    batch_size: int = 1  # per process

    def __post_init__(self) -> None:
        _in("optim.lr", self.lr, 0, MAX_LR, lo_open=True)
        _in("optim.max_steps", self.max_steps, 1, MAX_TRAIN_STEPS)
        _in("optim.decay_steps", self.decay_steps, 1, MAX_TRAIN_STEPS)
        _in("optim.batch_size", self.batch_size, 1, MAX_BATCH_SIZE)
        _check(0 <= self.warmup_steps < self.decay_steps, "optim needs 0 <= warmup_steps < decay_steps")
        _check(0 < self.warmup_start <= 1 and 0 <= self.final_fraction <= 1, "optim warmup_start/final_fraction in (0, 1]")
        for i, b in enumerate(self.betas):
            _in(f"optim.betas[{i}]", b, 0, 1)
        _check(self.betas[0] < 1 and self.betas[1] < 1, f"optim.betas must be < 1, got {list(self.betas)}")
        _in("optim.weight_decay", self.weight_decay, 0, 10)
        _in("optim.grad_clip", self.grad_clip, 0, 1e6)


@dataclass(frozen=True)
class TrainConfig:
    name: str = "paper"
    model: str = "paper"  # network preset (idol_core.model.config.PRESETS)
    init_from: str = ""  # checkpoint to start from (fine-tuning); "" = fresh init
    body: str = "free"  # free | smplx (then smplx_dir)
    smplx_dir: str = ""
    num_gaussians: int = 200_800
    sample_seed: int = 0  # the fixed UV samples
    seed: int = 0
    bf16: bool = True  # autocast on CUDA only
    grad_checkpointing: bool = False
    antialias: bool = True
    # NOT in the paper: positional-prior init of a from-scratch network (train/prior_init.py)
    prior_init: bool = False
    out_dir: str = "runs/paper"
    log_every: int = 10
    plot_every: int = 100
    ckpt_every: int = 1000
    keep_checkpoints: int = 3
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)

    def __post_init__(self) -> None:
        _in("num_gaussians", self.num_gaussians, 16, MAX_GAUSSIANS)
        _in("seed", self.seed, 0, 2 ** 32 - 1)
        _in("sample_seed", self.sample_seed, 0, 2 ** 32 - 1)
        _check(min(self.log_every, self.plot_every, self.ckpt_every, self.keep_checkpoints) >= 1,
               "log_every/plot_every/ckpt_every/keep_checkpoints must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return config_to_jsonable(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: Any) -> "TrainConfig":
        return config_from_dict(cls, d, "TrainConfig")

    @classmethod
    def from_json(cls, text: str) -> "TrainConfig":
        try:
            return cls.from_dict(json.loads(text))
        except json.JSONDecodeError as e:
            raise ConfigError(f"training config is not valid JSON: {e}") from None

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _in(name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    """A finite number in [lo, hi] ((lo, hi] with lo_open), else ConfigError naming the key."""
    def num(v: float) -> str:
        return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"

    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    _check(ok, f"{name} must be in {'(' if lo_open else '['}{num(lo)}, {num(hi)}], got {value!r}")


# ------------------------------------------------------------------------------ presets
def paper_train_config() -> TrainConfig:
    """IDOL-FACTS "Training": Adam 5e-4, warm-up 10k from 0.001x, cosine to 0.001x at 100k,
    stopped at 80k, clip 10, batch 1 per GPU, bf16, 20 MSE + 10 LPIPS + 1 offset, 640x896."""
    return TrainConfig(name="paper", model="paper", num_gaussians=200_800, grad_checkpointing=True,
                       out_dir="runs/paper", ckpt_every=2000)


def tiny_cpu_train_config() -> TrainConfig:
    """The shipped default's budget on 2 shared CPU cores (docs/TRAINING.md): the `tiny` network,
    20,000 Gaussians, supervision at half the stored resolution (160x224 for 320x448 data), LPIPS
    on every 8th step at half of that (VGG16 costs ~6 s per 4 views there on one core), the FACTS
    schedule shape scaled to 1,500 steps (warm-up 100)."""
    return TrainConfig(
        name="tiny_cpu", model="tiny", num_gaussians=20_000, bf16=False, out_dir="runs/tiny_cpu",
        log_every=5, plot_every=25, ckpt_every=50,
        data=DataConfig(render_factor=2),
        loss=LossConfig(lpips_every=8, lpips_factor=2),
        optim=OptimConfig(lr=1e-3, warmup_steps=100, decay_steps=1500, max_steps=1500),
    )


TRAIN_PRESETS = {"paper": paper_train_config, "tiny_cpu": tiny_cpu_train_config}


def get_train_preset(name: str) -> TrainConfig:
    if name not in TRAIN_PRESETS:
        raise ConfigError(f"unknown training preset {name!r}; choose from {sorted(TRAIN_PRESETS)}")
    return TRAIN_PRESETS[name]()


def merge(base: dict, over: dict, where: str = "config") -> dict:
    """Deep-merge `over` into a copy of `base`; keys must exist in base."""
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            raise ConfigError(f"{where}: unknown key {k!r}; allowed: {sorted(base)}")
        out[k] = merge(base[k], v, f"{where}.{k}") if isinstance(base[k], dict) and isinstance(v, dict) else v
    return out


def load_train_config(path: Union[str, Path], overrides: dict | None = None) -> TrainConfig:
    """A config file (JSON or TOML): {"base": preset, ...overrides}; a saved full config works too."""
    from ..io.safe_files import load_json

    path = Path(path)
    if path.suffix.lower() == ".toml":
        import tomllib

        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"cannot read training config {path}: {getattr(e, 'strerror', None) or e}") from None
        try:
            d = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, RecursionError) as e:
            raise ConfigError(f"{path}: invalid TOML: {e}") from None
    else:  # depth-capped, no NaN / Infinity / 1e999, a regular file of at most 1 MB
        d = load_json(path, max_bytes=1 << 20, what="training config")
    if not isinstance(d, dict):
        raise ConfigError(f"{path}: expected an object")
    base = get_train_preset(d.pop("base", "paper")).to_dict()
    merged = merge(base, d, path.name)
    if overrides:
        merged = merge(merged, overrides, "overrides")
    return TrainConfig.from_dict(merged)


def lr_factor(step: int, cfg: OptimConfig) -> float:
    """Multiplier of cfg.lr at `step` (0-based): linear warm-up from warmup_start to 1 over
    warmup_steps, then cosine from 1 to final_fraction at decay_steps, flat after."""
    if step < cfg.warmup_steps:
        return cfg.warmup_start + (1 - cfg.warmup_start) * step / cfg.warmup_steps
    t = min(1.0, (step - cfg.warmup_steps) / (cfg.decay_steps - cfg.warmup_steps))
    return cfg.final_fraction + (1 - cfg.final_fraction) * 0.5 * (1 + math.cos(math.pi * t))

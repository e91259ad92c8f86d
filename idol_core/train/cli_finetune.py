"""`idol finetune --from CKPT --data DIR -o DIR [--steps N] [--lr LR] [--config FILE] [--set ...]`:
continue training a network (a model .safetensors, `tiny`, or a training checkpoint folder) on
new data with a short schedule (warm-up 10 % of the steps, at most 100; cosine to the end)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..argtypes import float_range, int_range
from ..errors import IdolError
from ..limits import MAX_LR, MAX_TRAIN_STEPS
from .cli_train import add_common, overrides_from_args


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("finetune", help="fine-tune a trained network on new data")
    p.add_argument("--from", dest="source", required=True,
                   help="tiny | a model .safetensors | a training checkpoint folder (checkpoints/step_N)")
    p.add_argument("--config", help="training config file; default: the preset matching the network")
    p.add_argument("--steps", type=int_range(1, MAX_TRAIN_STEPS), default=1000, help="fine-tuning steps (default 1000)")
    p.add_argument("--lr", type=float_range(0, MAX_LR, lo_open=True), help="peak learning rate (default: the preset's / 5)")
    add_common(p)
    return p


def resolve_source(source: str) -> Path:
    from ..model.inference import resolve_model

    p = Path(source)
    if p.is_dir():
        if (p / "model.safetensors").is_file():
            return p / "model.safetensors"
        raise IdolError(f"{p} is a folder without model.safetensors")
    return resolve_model(source)


def finetune_config(args: argparse.Namespace):
    from ..model.checkpoint import read_checkpoint_config
    from .config import TrainConfig, get_train_preset, load_train_config, merge

    src = resolve_source(args.source)
    name = read_checkpoint_config(src).name
    over = overrides_from_args(args)
    o = {"max_steps": args.steps, "decay_steps": args.steps, "warmup_steps": min(100, args.steps // 10)}
    if args.config:
        base = load_train_config(args.config).to_dict()
    else:
        base = get_train_preset("tiny_cpu" if name == "tiny" else "paper").to_dict()
    o["lr"] = args.lr if args.lr else base["optim"]["lr"] / 5
    base = merge(base, {"init_from": str(src), "name": f"{base['name']}_finetune", "optim": o}, "finetune")
    return TrainConfig.from_dict(merge(base, over, "overrides"))


def run(args: argparse.Namespace) -> int:
    from .cli_train import train_and_report

    return train_and_report(finetune_config(args), args)

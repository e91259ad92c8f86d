"""`idol train --config FILE [--data DIR] [--out DIR] [--set key=value ...]` (also runs under
`torchrun --nproc_per_node N -m idol_core.cli train ...`). The same code backs
`python -m idol_blender.runner train`."""
from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from ..argtypes import dataset_source, int_range, torch_device
from ..errors import IdolError
from ..io.safe_files import SafeFileError, loads_json
from ..limits import MAX_TRAIN_STEPS

if TYPE_CHECKING:
    from .config import TrainConfig


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=dataset_source, help="dataset folder (runner output / HuGe100K root) or synthetic:N[:WxH]; overrides data.root")
    p.add_argument("-o", "--out", help="run folder (checkpoints, log.jsonl, loss.png, model.safetensors); overrides out_dir")
    p.add_argument("--max-steps", type=int_range(1, MAX_TRAIN_STEPS), help="overrides optim.max_steps (the cosine ends at optim.decay_steps)")
    p.add_argument("--stop-at", type=int_range(1, MAX_TRAIN_STEPS), help="checkpoint and stop after this step (resume later)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, dotted, JSON value (e.g. --set optim.lr=1e-4 --set data.render_factor=2)")
    p.add_argument("--device", type=torch_device, help="cpu | cuda | cuda:N (default: cuda if available)")
    p.add_argument("--no-resume", action="store_true", help="ignore checkpoints already in the run folder")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("train", help="train the IDOL network (single process or torchrun DDP)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--config", help="training config file (.json / .toml): {\"base\": preset, ...overrides}")
    g.add_argument("--preset", default=None, help="a training preset: tiny_cpu | paper (default paper)")
    add_common(p)
    return p


def parse_sets(items: list[str]) -> dict:
    """['optim.lr=1e-4', 'data.root=x'] -> nested dict (values parsed as JSON, else strings)."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise IdolError(f"--set expects KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = loads_json(raw, f"--set {key}")
        except SafeFileError:
            if raw.lstrip()[:1] in ("[", "{") or raw.strip().lower() in ("nan", "inf", "-inf", "infinity"):
                raise  # meant as JSON, or not a finite number: one line
            value = raw
        d = out
        parts = key.strip().split(".")
        for k in parts[:-1]:
            d = d.setdefault(k, {})
        d[parts[-1]] = value
    return out


def overrides_from_args(args: argparse.Namespace) -> dict:
    over = parse_sets(args.set)
    if args.data:
        over.setdefault("data", {})["root"] = args.data
    if args.out:
        over["out_dir"] = args.out
    if args.max_steps:
        over.setdefault("optim", {})["max_steps"] = args.max_steps
    return over


def config_from_args(args: argparse.Namespace):
    from .config import get_train_preset, load_train_config, merge, TrainConfig

    over = overrides_from_args(args)
    if getattr(args, "config", None):
        return load_train_config(args.config, over)
    base = get_train_preset(getattr(args, "preset", None) or "paper").to_dict()
    return TrainConfig.from_dict(merge(base, over, "overrides"))


def run(args: argparse.Namespace) -> int:
    return train_and_report(config_from_args(args), args)


def train_and_report(cfg: TrainConfig, args: argparse.Namespace) -> int:
    """Train `cfg` with the command line's --device / --no-resume / --stop-at; print where it ended."""
    from ..argtypes import check_device
    from .loop import train

    if args.device:
        check_device(args.device)
    result = train(cfg, device=args.device, resume=not args.no_resume, stop_at=args.stop_at)
    print(f"step {result['step']}: {result['out_dir']}")
    return 0

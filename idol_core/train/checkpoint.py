"""Resumable training checkpoints, atomic, nothing pickled.

    OUT/checkpoints/step_000500/
        model.safetensors   network weights + ModelConfig (idol_core.model.checkpoint format)
        optim.safetensors   Adam state tensors ("<param name>/exp_avg", "/exp_avg_sq", "/step")
        rng.safetensors     torch CPU (and CUDA) generator states as uint8 tensors
        state.json          step, lr, the TrainConfig, Adam hyper-parameters, numpy/python RNG
    OUT/checkpoints/latest.json  {"step": 500, "dir": "step_000500"}

A checkpoint folder is written by io.atomic.atomic_dir (staged, every file fsynced, renamed); the
`latest.json` pointer is replaced last, so a kill at any moment leaves the previous checkpoint
usable. The sampler draws batch k from an RNG seeded by (seed, rank, k), so a resumed run sees
the same data as an uninterrupted one.
"""
from __future__ import annotations

import json
import random
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch
import torch.nn as nn

from ..errors import IdolError
from ..io.atomic import atomic_dir, write_text_atomic
from ..model.checkpoint import load_checkpoint, save_checkpoint
from ..model.network import IdolNet
from .config import TrainConfig

STATE_FORMAT = "idol-train-state"
STATE_VERSION = 1


class TrainCheckpointError(IdolError):
    pass


def optimizer_tensors(opt: torch.optim.Optimizer, names: dict[int, str]) -> tuple[dict[str, torch.Tensor], list]:
    """Adam state -> flat {name/key: tensor} + the param groups' scalars (JSON-able)."""
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            t = v if torch.is_tensor(v) else torch.tensor(v)
            tensors[f"{names[idx]}/{k}"] = t.detach().cpu().contiguous()
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in sd["param_groups"]]
    return tensors, groups


def _param_index_names(model: nn.Module, opt: torch.optim.Optimizer) -> dict[int, str]:
    by_id = {id(p): n for n, p in model.named_parameters()}
    out, i = {}, 0
    for g in opt.param_groups:
        for p in g["params"]:
            out[i] = by_id[id(p)]
            i += 1
    return out


@dataclass
class TrainState:
    step: int  # number of optimiser steps done
    config: TrainConfig
    extra: dict


CHECKPOINT_FILES = ("model.safetensors", "optim.safetensors", "rng.safetensors", "state.json")  # one step's folder


def save_train_checkpoint(out_dir: Union[str, Path], step: int, model: IdolNet, opt: torch.optim.Optimizer,
                          config: TrainConfig, extra: Optional[dict] = None, keep: int = 3) -> Path:
    from safetensors.torch import save_file

    root = Path(out_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"step_{step:06d}"
    with atomic_dir(final, CHECKPOINT_FILES.__contains__, what="checkpoint folder") as tmp:
        save_checkpoint(model, tmp / "model.safetensors", metadata={"step": str(step), "train_config": config.name})
        names = _param_index_names(model, opt)
        tensors, groups = optimizer_tensors(opt, names)
        save_file(tensors, str(tmp / "optim.safetensors"))
        rng = {"torch_cpu": torch.get_rng_state()}
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            rng["torch_cuda"] = torch.cuda.get_rng_state()
        save_file(rng, str(tmp / "rng.safetensors"))
        py_state = random.getstate()
        state = {"format": STATE_FORMAT, "version": STATE_VERSION, "step": step, "config": config.to_dict(),
                 "param_groups": groups, "param_names": [names[i] for i in range(len(names))],
                 "numpy_rng": np.random.get_state()[1].tolist(), "numpy_pos": int(np.random.get_state()[2]),
                 "python_rng": [py_state[0], list(py_state[1]), py_state[2]], "extra": extra or {}}
        with open(tmp / "state.json", "w") as f:
            json.dump(state, f)
    write_text_atomic(root / "latest.json", json.dumps({"step": step, "dir": final.name}, indent=2, sort_keys=True),
                      durable=True)
    old = sorted(p for p in root.glob("step_*") if p.is_dir() and p != final)
    for p in old[:max(0, len(old) - (keep - 1))]:
        shutil.rmtree(p, ignore_errors=True)
    return final


def latest_checkpoint(out_dir: Union[str, Path]) -> Optional[Path]:
    root = Path(out_dir) / "checkpoints"
    ptr = root / "latest.json"
    if not ptr.is_file():
        return None
    try:
        d = json.loads(ptr.read_text())
        path = root / d["dir"]
    except (ValueError, KeyError):
        raise TrainCheckpointError(f"{ptr}: unreadable checkpoint pointer") from None
    if not (path / "state.json").is_file():
        raise TrainCheckpointError(f"{ptr} points at {path}, which is incomplete")
    return path


def read_train_state(ckpt: Union[str, Path]) -> TrainState:
    ckpt = Path(ckpt)
    try:
        d = json.loads((ckpt / "state.json").read_text())
    except (OSError, ValueError) as e:
        raise TrainCheckpointError(f"{ckpt}: unreadable training state ({e})") from None
    if d.get("format") != STATE_FORMAT or d.get("version") != STATE_VERSION:
        raise TrainCheckpointError(f"{ckpt}: not an IDOL training checkpoint (v{STATE_VERSION})")
    return TrainState(step=int(d["step"]), config=config_with_defaults(d["config"]), extra=d.get("extra", {}))


def config_with_defaults(saved: dict) -> TrainConfig:
    """A saved config; keys added to TrainConfig since it was written take their defaults
    (unknown keys are still errors)."""
    from .config import merge

    return TrainConfig.from_dict(merge(TrainConfig().to_dict(), saved, "saved config"))


def load_train_checkpoint(ckpt: Union[str, Path], model: IdolNet, opt: Optional[torch.optim.Optimizer] = None,
                          restore_rng: bool = True) -> TrainState:
    """Fill `model` (and `opt`) in place from a checkpoint folder; restore the RNGs."""
    from safetensors.torch import load_file

    ckpt = Path(ckpt)
    state = read_train_state(ckpt)
    d = json.loads((ckpt / "state.json").read_text())
    loaded = load_checkpoint(ckpt / "model.safetensors", expected_config=model.config)
    model.load_state_dict(loaded.state_dict(), strict=True)
    if opt is not None:
        names = _param_index_names(model, opt)
        if [names[i] for i in range(len(names))] != d["param_names"]:
            raise TrainCheckpointError(f"{ckpt}: optimiser parameters differ from the model's")
        flat = load_file(str(ckpt / "optim.safetensors"))
        dev = next(model.parameters()).device
        st: dict[int, dict] = {}
        for key, t in flat.items():
            name, k = key.rsplit("/", 1)
            idx = d["param_names"].index(name)
            st.setdefault(idx, {})[k] = t if k == "step" else t.to(dev)
        groups = [{k: (tuple(v) if k == "betas" else v) for k, v in g.items()} for g in d["param_groups"]]
        opt.load_state_dict({"state": st, "param_groups": groups})
    if restore_rng:
        rng = load_file(str(ckpt / "rng.safetensors"))
        torch.set_rng_state(rng["torch_cpu"])
        if "torch_cuda" in rng and torch.cuda.is_available():
            torch.cuda.set_rng_state(rng["torch_cuda"])
        np.random.set_state(("MT19937", np.asarray(d["numpy_rng"], dtype=np.uint32), d["numpy_pos"], 0, 0.0))
        py = d["python_rng"]
        random.setstate((py[0], tuple(py[1]), py[2]))
    return state

"""IdolNet checkpoints: ONE safetensors file, the ModelConfig as JSON in its metadata.

metadata: {"format": "idol-net", "format_version": "1", "idol_config": <ModelConfig JSON>, ...extra}
Writes are atomic (temp file in the same folder, fsync, os.replace). Nothing is unpickled.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import torch
from torch import Tensor

from ..io.atomic import write_atomic
from .config import ConfigError, ModelConfig
from .network import IdolNet
from .weights_io import WeightsFileError, load_strict

FORMAT = "idol-net"
FORMAT_VERSION = "1"
CONFIG_KEY = "idol_config"
_RESERVED = {"format", "format_version", CONFIG_KEY}


class CheckpointError(WeightsFileError):
    """A checkpoint is missing, not ours, corrupt, or does not fit the expected config."""


def save_state(state: dict[str, Tensor], config: ModelConfig, path: Union[str, Path],
               metadata: Optional[dict[str, str]] = None) -> Path:
    """Save a state dict + config (used by `save_checkpoint` and the official-weights converter)."""
    from safetensors.torch import save_file
    path = Path(path)
    extra = dict(metadata or {})
    clash = _RESERVED & set(extra)
    if clash or not all(isinstance(k, str) and isinstance(v, str) for k, v in extra.items()):
        raise CheckpointError(f"metadata must be str -> str without reserved keys {sorted(_RESERVED)}")
    meta = {**extra, "format": FORMAT, "format_version": FORMAT_VERSION, CONFIG_KEY: config.to_json()}
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state.items()}
    write_atomic(path, lambda tmp: save_file(tensors, str(tmp), metadata=meta), durable=True)
    return path


def save_checkpoint(model: IdolNet, path: Union[str, Path], metadata: Optional[dict[str, str]] = None) -> Path:
    """Write model weights (parameters + persistent buffers) and its config to one file."""
    return save_state(model.state_dict(), model.config, path, metadata)


def read_checkpoint_metadata(path: Union[str, Path]) -> dict[str, str]:
    from safetensors import SafetensorError, safe_open
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{path}: not a safetensors checkpoint ({e})") from None
    if meta.get("format") != FORMAT or CONFIG_KEY not in meta:
        raise CheckpointError(f"{path}: not an IDOL network checkpoint (no '{CONFIG_KEY}' metadata); "
                              "official IDOL weights need `convert_official_checkpoint` first")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {meta.get('format_version')!r} is not "
                              f"supported (expected {FORMAT_VERSION})")
    return meta


def read_checkpoint_config(path: Union[str, Path]) -> ModelConfig:
    meta = read_checkpoint_metadata(path)
    try:
        return ModelConfig.from_json(meta[CONFIG_KEY])
    except ConfigError as e:
        raise CheckpointError(f"{path}: invalid network config in checkpoint: {e}") from None


def _config_diff(a: ModelConfig, b: ModelConfig) -> list[str]:
    da, db = a.to_dict(), b.to_dict()
    out = []
    for part in da:
        if isinstance(da[part], dict):
            out += [f"{part}.{k}: {da[part][k]!r} != {db[part][k]!r}" for k in da[part] if da[part][k] != db[part][k]]
        elif da[part] != db[part]:
            out.append(f"{part}: {da[part]!r} != {db[part]!r}")
    return out


def build_on_meta(config: ModelConfig) -> IdolNet:
    """An IdolNet whose parameters are not allocated (fill with load_state_dict(assign=True))."""
    with torch.device("meta"):
        return IdolNet(config)


def finalize_loaded(net: IdolNet, device: Union[str, torch.device]) -> IdolNet:
    """After assign-loading into a meta-built net: recreate non-persistent buffers, re-freeze."""
    net.reset_constant_buffers()
    net.to(device)
    net.apply_freezing()
    return net


def load_checkpoint(path: Union[str, Path], device: Union[str, torch.device] = "cpu",
                    expected_config: Optional[ModelConfig] = None) -> IdolNet:
    """Rebuild the IdolNet stored in `path` (config from the metadata), weights loaded strictly.
    `expected_config` (optional) must equal the stored config. Returns the net in eval mode."""
    from safetensors.torch import load_file
    path = Path(path)
    config = read_checkpoint_config(path)
    if expected_config is not None and expected_config != config:
        diff = _config_diff(expected_config, config)
        raise CheckpointError(f"{path}: config differs from the expected one: {diff[:5]}")
    try:
        state = load_file(str(path), device="cpu")
    except Exception as e:  # corrupt body after a valid header
        raise CheckpointError(f"{path}: cannot read tensors ({e})") from None
    net = build_on_meta(config)
    own = net.state_dict()
    state = {k: (v.to(own[k].dtype) if k in own and v.is_floating_point() else v) for k, v in state.items()}
    try:
        load_strict(net, state, f"weights in {path}", assign=True)
    except WeightsFileError as e:
        raise CheckpointError(str(e)) from None
    return finalize_loaded(net, device).eval()

"""The network path of `idol reconstruct`: a model spec + the framed photo + the Gaussians' UVs
-> per-Gaussian attributes as numpy arrays.

Model specs:
- "tiny": the default weights trained by this project and shipped in the package
  (idol_core/assets/models/tiny.safetensors, sha256 pinned below; how they were made:
  docs/TRAINING.md);
- "paper": the paper-size network; no weights ship (they would be ~3 GB and are trained on
  GPUs): set IDOL_PAPER_CHECKPOINT to a checkpoint file, or pass the file itself;
- a path: any checkpoint in our format (idol_core.model.checkpoint; `idol train` writes them).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch

from ..errors import IdolError
from .checkpoint import load_checkpoint
from .network import IdolNet

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "models"
DEFAULT_WEIGHTS = {"tiny": ASSET_DIR / "tiny.safetensors"}
# sha256 of the shipped files (docs/TRAINING.md says how they were made); checked on first load.
DEFAULT_SHA256 = {"tiny": "8faca9826d46513f93a1c1edf6a2be05ebe4d41817ea14a0daa4fa5b38c4ebbf"}
PAPER_ENV = "IDOL_PAPER_CHECKPOINT"


@dataclass
class PredictedAttributes:
    offsets: np.ndarray  # [N, 3] float32, canonical offsets
    colors: np.ndarray  # [N, 3] RGB
    radius: np.ndarray  # [N, 3] in [-1, 1]
    rotation_aa: np.ndarray  # [N, 3] axis-angle
    model_name: str


def resolve_model(model: Union[str, Path]) -> Path:
    """A model spec -> the checkpoint file it names (IdolError with the fix when there is none)."""
    spec = str(model)
    if spec == "paper":
        env = os.environ.get(PAPER_ENV, "")
        if not env:
            raise IdolError(f"no trained weights ship for the 'paper' network; set {PAPER_ENV}=/path/to/checkpoint.safetensors "
                            "(trained with `idol train`, or converted from the official checkpoint) or pass "
                            "--model PATH")
        if not Path(env).is_file():
            raise IdolError(f"{PAPER_ENV} points at {env}, which is not a file")
        return Path(env)
    if spec in DEFAULT_WEIGHTS:
        path = DEFAULT_WEIGHTS[spec]
        if not path.is_file():
            raise IdolError(f"no trained weights for the default '{spec}' network in this installation ({path}); "
                            "reinstall idol_core or pass --model PATH")
        _check_shipped(spec, path)
        return path
    path = Path(spec)
    if not path.is_file():
        raise IdolError(f"model checkpoint not found: {spec} (use tiny, paper or a .safetensors file)")
    return path


_VERIFIED: set[str] = set()


def _check_shipped(spec: str, path: Path) -> None:
    """The shipped weights are the ones documented (a damaged or swapped file is refused)."""
    if spec in _VERIFIED:
        return
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    if h.hexdigest() != DEFAULT_SHA256[spec]:
        raise IdolError(f"the shipped '{spec}' weights ({path}) do not match their sha256 "
                        f"{DEFAULT_SHA256[spec][:12]}...; reinstall idol_core")
    _VERIFIED.add(spec)


_LOADED: dict[tuple[str, str], IdolNet] = {}


def load_model(model: Union[str, Path], device: str = "cpu") -> IdolNet:
    """The network a spec names, in eval mode (cached per file and device)."""
    path = resolve_model(model)
    key = (str(path.resolve()), str(device))
    if key not in _LOADED:
        _LOADED.clear()  # keep one network in memory
        _LOADED[key] = load_checkpoint(path, device=device)
    return _LOADED[key]


def model_display_name(model: Union[str, Path]) -> str:
    spec = str(model)
    return spec if spec in DEFAULT_WEIGHTS or spec == "paper" else Path(spec).name


def predict_attributes(model: Union[str, Path, IdolNet], image: np.ndarray, uv: np.ndarray,
                       device: str = "cpu", color_prior: Optional[np.ndarray] = None,
                       name: Union[str, Path, None] = None) -> PredictedAttributes:
    """image [H, W, 3] float RGB in [0, 1] (the framed crop, person on white), uv [N, 2] (v up);
    color_prior [N, 4] (projected RGB, visible) for networks with config.color_prior
    (avatar.photo.photo_color_prior). `name`: the spec to report for a loaded IdolNet."""
    net = model if isinstance(model, IdolNet) else load_model(model, device)
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise IdolError(f"image must be [H, W, 3], got {img.shape}")
    if net.config.color_prior and color_prior is None:
        raise IdolError(f"the '{net.config.name}' network needs the photo colour prior (color_prior [N, 4])")
    dev = next(net.parameters()).device
    x = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].to(dev)
    u = torch.as_tensor(np.asarray(uv, dtype=np.float32), device=dev)
    prior = None
    if net.config.color_prior:
        prior = torch.as_tensor(np.asarray(color_prior, dtype=np.float32), device=dev)[None]
    net.eval()
    with torch.no_grad():
        a = net(x, u, color_prior=prior).attributes
    to = lambda t: t[0].float().cpu().numpy()  # noqa: E731
    spec = name if name is not None else (None if isinstance(model, IdolNet) else model)
    label = net.config.name if spec is None else \
        str(spec) if str(spec) in DEFAULT_WEIGHTS else f"{net.config.name}:{model_display_name(spec)}"
    return PredictedAttributes(offsets=to(a.offsets), colors=to(a.colors), radius=to(a.radius),
                               rotation_aa=to(a.rotation_aa), model_name=label)

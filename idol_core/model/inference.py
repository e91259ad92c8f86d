"""The network path of `idol reconstruct`: a model spec + the framed photo + the Gaussians' UVs
-> per-Gaussian attributes as numpy arrays.

`model` is a checkpoint file (ours, see checkpoint.py) or a preset name. No trained weights ship
yet (issue "Training"), so a bare preset name is refused with a one-line error instead of
silently running random weights.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np
import torch

from ..errors import IdolError
from .checkpoint import load_checkpoint
from .config import PRESETS
from .network import IdolNet


@dataclass
class PredictedAttributes:
    offsets: np.ndarray  # [N, 3] float32, canonical offsets
    colors: np.ndarray  # [N, 3] RGB
    radius: np.ndarray  # [N, 3] in [-1, 1]
    rotation_aa: np.ndarray  # [N, 3] axis-angle
    model_name: str


def load_model(model: Union[str, Path], device: str = "cpu") -> IdolNet:
    spec = str(model)
    if spec in PRESETS and not Path(spec).is_file():
        raise IdolError(f"no trained weights ship for the '{spec}' network yet; pass a checkpoint file "
                        "(--model PATH) or use --model baseline")
    return load_checkpoint(spec, device=device)


def predict_attributes(model: Union[str, Path, IdolNet], image: np.ndarray, uv: np.ndarray,
                       device: str = "cpu") -> PredictedAttributes:
    """image [H, W, 3] float RGB in [0, 1] (the framed 640x896 crop), uv [N, 2] (v up)."""
    net = model if isinstance(model, IdolNet) else load_model(model, device)
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise IdolError(f"image must be [H, W, 3], got {img.shape}")
    dev = next(net.parameters()).device
    x = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].to(dev)
    u = torch.as_tensor(np.asarray(uv, dtype=np.float32), device=dev)
    net.eval()
    with torch.no_grad():
        a = net(x, u).attributes
    to = lambda t: t[0].float().cpu().numpy()  # noqa: E731
    name = net.config.name if isinstance(model, IdolNet) else f"{net.config.name}:{Path(str(model)).name}"
    return PredictedAttributes(offsets=to(a.offsets), colors=to(a.colors), radius=to(a.radius),
                               rotation_aa=to(a.rotation_aa), model_name=name)

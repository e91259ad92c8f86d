"""Reading tensor files without unpickling arbitrary objects.

- `.safetensors`: safetensors only.
- anything else: `torch.load(weights_only=True)` (tensors, dicts, lists, numbers, strings; no
  custom classes). A TorchScript archive (e.g. Sapiens' `*_torchscript.pt2`) is refused: convert
  it once, in an environment you trust, with
  `safetensors.torch.save_file({k: v.contiguous() for k, v in torch.jit.load(p).state_dict().items()}, out)`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Union

import torch
import torch.nn as nn
from torch import Tensor

from ..errors import IdolError

PathLike = Union[str, Path]


class WeightsFileError(IdolError, ValueError):
    """A weights file is missing, unreadable, unsafe to load or has the wrong layout."""


def _is_torchscript_zip(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith("constants.pkl") or "/code/" in n for n in z.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


def read_state_dict(path: PathLike) -> dict[str, Tensor]:
    """A flat {name: tensor} from a safetensors file or a weights-only torch file. Torch files
    holding {'state_dict': {...}} (mmengine, Lightning) or {'model': {...}} are unwrapped."""
    path = Path(path)
    if not path.is_file():
        raise WeightsFileError(f"weights file not found: {path}")
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.torch import load_file
        try:
            return load_file(str(path))
        except (SafetensorError, OSError, ValueError) as e:
            raise WeightsFileError(f"{path}: not a readable safetensors file ({e})") from None
    if _is_torchscript_zip(path):
        raise WeightsFileError(f"{path} is a TorchScript archive; loading it would run its code. Convert it "
                               "to safetensors once in a trusted environment (see docs/MODEL.md)")
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:  # pickle.UnpicklingError, RuntimeError, EOFError, ...
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise WeightsFileError(f"{path}: cannot be loaded as plain weights (weights_only=True): {msg}. "
                               "Convert it to safetensors in a trusted environment") from None
    return flatten_state_dict(obj, str(path))


def flatten_state_dict(obj: object, where: str = "weights") -> dict[str, Tensor]:
    if isinstance(obj, dict):
        for key in ("state_dict", "model", "module"):
            inner = obj.get(key)
            if isinstance(inner, dict) and inner and all(isinstance(v, Tensor) for v in inner.values()):
                obj = inner
                break
    if not isinstance(obj, dict) or not obj:
        raise WeightsFileError(f"{where}: expected a dict of tensors")
    bad = [k for k, v in obj.items() if not isinstance(v, Tensor) or not isinstance(k, str)]
    if bad:
        raise WeightsFileError(f"{where}: entries that are not tensors: {bad[:5]}")
    return dict(obj)


def strict_mismatch(own: dict[str, Tensor], sd: dict[str, Tensor]) -> str:
    """'' if `sd` fills `own` exactly (keys and shapes), else a one-line description."""
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    shapes = [f"{k}: {tuple(sd[k].shape)} vs {tuple(own[k].shape)}" for k in sorted(set(sd) & set(own))
              if tuple(sd[k].shape) != tuple(own[k].shape)]
    parts = []
    for name, lst in (("missing", missing), ("unexpected", unexpected), ("shape mismatch (file vs model)", shapes)):
        if lst:
            parts.append(f"{name} ({len(lst)}): {lst[:6]}" + (" ..." if len(lst) > 6 else ""))
    return "; ".join(parts)


def load_strict(module: nn.Module, sd: dict[str, Tensor], what: str, assign: bool = False) -> None:
    """load_state_dict(strict=True) with a one-line error naming missing / unexpected / misshaped keys."""
    problem = strict_mismatch(module.state_dict(), sd)
    if problem:
        raise WeightsFileError(f"{what} do not match the model: {problem}")
    module.load_state_dict(sd, strict=True, assign=assign)

"""The Avatar: canonical Gaussians + the body they are bound to + per-Gaussian skinning
weights. Saved as ONE .npz (no pickle), versioned and validated on load."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..body import joints as J
from ..errors import IdolError
from ..io.atomic import atomic_path

AVATAR_FORMAT = "idol-avatar"
AVATAR_VERSION = 1
TOP_K_WEIGHTS = 8


class AvatarFileError(IdolError, ValueError):
    pass


@dataclass
class Avatar:
    """N Gaussians in the canonical frame: T-pose, ZERO shape, SMPL-X world units (metres, y up).
    Shape (betas) and pose are applied by idol_core.avatar.deform."""

    body_name: str  # "free", "smplx_neutral", ...
    betas: np.ndarray  # [S] the person's shape
    means: np.ndarray  # [N, 3] canonical positions (template point + predicted offset)
    quats: np.ndarray  # [N, 4] wxyz canonical orientation
    scales: np.ndarray  # [N, 3] linear, on the shaped canonical body
    opacities: np.ndarray  # [N]
    colors: np.ndarray  # [N, 3] RGB in [0, 1]
    face: np.ndarray  # [N] host face of the template (shape / pose-corrective offsets)
    bary: np.ndarray  # [N, 3] barycentric coordinates in the host face
    uv: np.ndarray  # [N, 2] UV coordinates (colour map editing)
    weight_idx: np.ndarray  # [N, K] joint indices of the top-K skinning weights
    weight_val: np.ndarray  # [N, K] their weights (sum 1)
    rest_joints: np.ndarray  # [J, 3] zero-shape canonical joints
    radius: np.ndarray | None = None  # [N, 3] predicted scale factor in [-1, 1] (scale = (radius+1) * knn)
    meta: dict = field(default_factory=dict)  # model, source photo, fit, timings

    def __post_init__(self) -> None:
        n = len(self.means)
        k = self.weight_idx.shape[1] if self.weight_idx.ndim == 2 else -1
        shapes = {
            "means": (n, 3), "quats": (n, 4), "scales": (n, 3), "opacities": (n,), "colors": (n, 3),
            "face": (n,), "bary": (n, 3), "uv": (n, 2), "weight_idx": (n, k), "weight_val": (n, k),
            "rest_joints": (J.NUM_JOINTS, 3),
        }
        if self.radius is not None:
            shapes["radius"] = (n, 3)
        bad = [f"{name} {getattr(self, name).shape} != {s}" for name, s in shapes.items() if getattr(self, name).shape != s]
        if bad:
            raise AvatarFileError("malformed avatar: " + "; ".join(bad))
        floats = ("means", "quats", "scales", "opacities", "colors", "bary", "uv", "weight_val", "rest_joints", "betas")
        nonfinite = [name for name in floats if not np.isfinite(getattr(self, name)).all()]
        if nonfinite:
            raise AvatarFileError(f"avatar has NaN/Inf in {', '.join(nonfinite)}")
        if n and (self.weight_idx.min() < 0 or self.weight_idx.max() >= J.NUM_JOINTS):
            raise AvatarFileError("avatar skinning weights reference joints outside the 55 SMPL-X joints")

    @property
    def num_gaussians(self) -> int:
        return len(self.means)

    def dense_weights(self) -> np.ndarray:
        """[N, J] skinning weights."""
        w = np.zeros((self.num_gaussians, J.NUM_JOINTS), dtype=np.float32)
        np.put_along_axis(w, self.weight_idx.astype(np.int64), self.weight_val.astype(np.float32), axis=1)
        return w


def sparse_weights(dense: np.ndarray, k: int = TOP_K_WEIGHTS) -> tuple[np.ndarray, np.ndarray]:
    """[N, J] -> top-k (idx [N, k] int16, val [N, k] float32 renormalised)."""
    k = min(k, dense.shape[1])
    idx = np.argsort(-dense, axis=1)[:, :k]
    val = np.take_along_axis(dense, idx, axis=1).astype(np.float32)
    val /= np.maximum(val.sum(1, keepdims=True), 1e-12)
    return idx.astype(np.int16), val


_ARRAYS = ("betas", "means", "quats", "scales", "opacities", "colors", "face", "bary", "uv", "weight_idx", "weight_val", "rest_joints", "radius")
_DTYPES = {"face": np.int32, "weight_idx": np.int16}


def save_avatar(path: str | Path, avatar: Avatar) -> None:
    header = {"format": AVATAR_FORMAT, "version": AVATAR_VERSION, "body_name": avatar.body_name, "meta": avatar.meta}
    arrays = {k: np.asarray(getattr(avatar, k)).astype(_DTYPES.get(k, np.float32)) for k in _ARRAYS if getattr(avatar, k) is not None}
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, header=np.array(json.dumps(header)), **arrays)


def load_avatar(path: str | Path) -> Avatar:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise AvatarFileError(f"{path}: no such avatar file") from None
    except Exception as e:  # zip/npz errors of all kinds
        raise AvatarFileError(f"{path.name}: not a readable avatar file ({type(e).__name__})") from None
    try:
        header = json.loads(str(data.pop("header")))
    except (KeyError, ValueError):
        raise AvatarFileError(f"{path.name}: not an IDOL avatar (no header)") from None
    if header.get("format") != AVATAR_FORMAT:
        raise AvatarFileError(f"{path.name}: not an IDOL avatar")
    if header.get("version", 0) > AVATAR_VERSION:
        raise AvatarFileError(f"{path.name}: avatar format v{header['version']} is newer than this idol_core (v{AVATAR_VERSION})")
    missing = [k for k in _ARRAYS if k != "radius" and k not in data]
    if missing:
        raise AvatarFileError(f"{path.name}: avatar is missing {', '.join(missing)}")
    arrays = {k: data[k].astype(np.float64) if k not in _DTYPES else data[k].astype(np.int64) for k in _ARRAYS if k in data}
    return Avatar(body_name=header["body_name"], meta=header.get("meta", {}), **arrays)

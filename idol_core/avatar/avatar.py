"""The Avatar: canonical Gaussians + the body they are bound to + per-Gaussian skinning
weights. Saved as ONE .npz (no pickle), versioned and validated on load."""
from __future__ import annotations

import json
import re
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
    Shape (betas) and pose are applied by idol_core.avatar.deform. Its own type, not a
    render.GaussianSet: the saved file's form, numpy, with the body binding (host face,
    barycentrics, skinning weights, UVs) that posing needs."""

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


_WIDTH = {"means": 3, "quats": 4, "scales": 3, "opacities": 0, "colors": 3, "face": 0, "bary": 3, "uv": 2,
          "radius": 3, "weight_idx": -1, "weight_val": -1}
BODY_NAMES = ("free", "smplx_neutral", "smplx_male", "smplx_female")
MAX_SCALE_M = 10.0  # a Gaussian wider than this (metres) is not part of a person


def _check_member(name: str, dtype: np.dtype, shape: tuple) -> None:
    """Shapes an avatar.npz may declare, checked from the .npy headers before reading."""
    from ..limits import MAX_GAUSSIANS

    if name == "header":
        if dtype.kind != "U" or shape != () or dtype.itemsize > 4 << 20:
            raise AvatarFileError(f"header must be one JSON string of at most 1 M characters ({dtype}, {shape})")
        return
    if dtype.kind not in "fiu":
        raise AvatarFileError(f"{name} has dtype {dtype}, expected numbers")
    if name == "rest_joints":
        ok = shape == (J.NUM_JOINTS, 3)
    elif name == "betas":
        ok = len(shape) == 1 and shape[0] <= 1000
    else:
        w = _WIDTH[name]
        ok = len(shape) == (1 if w == 0 else 2) and (w <= 0 or shape[1] == w) and (w != -1 or shape[1] <= J.NUM_JOINTS)
        if ok and shape[0] > MAX_GAUSSIANS:
            raise AvatarFileError(f"{name} declares {shape[0]:,} Gaussians, over the cap of {MAX_GAUSSIANS:,}")
    if not ok:
        raise AvatarFileError(f"{name} has shape {list(shape)}")


def load_avatar(path: str | Path) -> Avatar:
    """Reads and validates an avatar.npz: sizes and shapes are checked from the archive's headers
    before anything is inflated (io.safe_files), then the header, the body name and the values."""
    from ..io.safe_files import SafeFileError, loads_json, read_npz

    path = Path(path)
    if not path.exists():
        raise AvatarFileError(f"{path}: no such avatar file")
    try:
        data = read_npz(path, _check_member, what="avatar file", keys={"header", *_ARRAYS})
    except AvatarFileError as e:
        raise AvatarFileError(f"{path.name}: not a valid avatar: {e}") from None
    except SafeFileError as e:
        raise AvatarFileError(f"{e}") from None
    if "header" not in data:
        raise AvatarFileError(f"{path.name}: not an IDOL avatar (no header)")
    try:
        header = loads_json(str(data.pop("header")), path.name, max_depth=32)
    except SafeFileError:
        raise AvatarFileError(f"{path.name}: the avatar header is not valid JSON") from None
    if not isinstance(header, dict) or header.get("format") != AVATAR_FORMAT:
        raise AvatarFileError(f"{path.name}: not an IDOL avatar")
    version = header.get("version", 0)
    if not isinstance(version, int) or isinstance(version, bool) or version < 0:
        raise AvatarFileError(f"{path.name}: avatar format version must be a whole number, got {version!r}")
    if version > AVATAR_VERSION:
        raise AvatarFileError(f"{path.name}: avatar format v{header['version']} is newer than this idol_core (v{AVATAR_VERSION})")
    body_name = header.get("body_name")
    if not isinstance(body_name, str) or not re.fullmatch(r"[A-Za-z0-9_]{1,64}", body_name):
        raise AvatarFileError(f"{path.name}: body_name must be a name such as {' or '.join(BODY_NAMES[:2])}, "
                              f"got {str(body_name)[:40]!r}")
    meta = header.get("meta", {})
    if not isinstance(meta, dict):
        raise AvatarFileError(f"{path.name}: avatar meta must be an object")
    from .sources import source_photos

    try:
        source_photos(meta, AvatarFileError)  # the photos that made it (older files: a name, or none)
    except AvatarFileError as e:
        raise AvatarFileError(f"{path.name}: {e}") from None
    missing = [k for k in _ARRAYS if k != "radius" and k not in data]
    if missing:
        raise AvatarFileError(f"{path.name}: avatar is missing {', '.join(missing)}")
    arrays = {k: data[k].astype(np.float64) if k not in _DTYPES else data[k].astype(np.int64) for k in _ARRAYS if k in data}
    try:
        avatar = Avatar(body_name=body_name, meta=meta, **arrays)
    except AvatarFileError as e:
        raise AvatarFileError(f"{path.name}: {e}") from None
    check_values(avatar, path.name)
    return avatar


def check_values(avatar: Avatar, name: str = "avatar") -> None:
    """Values a renderer / deformer can use: unit-able quaternions, scales in [0, MAX_SCALE_M],
    opacities and colours in range, non-negative face indices and skinning weights."""
    n = avatar.num_gaussians
    if n == 0:
        raise AvatarFileError(f"{name}: the avatar has no Gaussians")
    bad = []
    if (np.linalg.norm(avatar.quats, axis=1) < 1e-8).any():
        bad.append("zero-length quaternions")
    if (avatar.scales < 0).any() or (avatar.scales > MAX_SCALE_M).any():
        bad.append(f"scales outside [0, {MAX_SCALE_M:g}] m (max {np.abs(avatar.scales).max():.3g})")
    if (avatar.opacities < 0).any() or (avatar.opacities > 1).any():
        bad.append("opacities outside [0, 1]")
    if (avatar.colors < -1).any() or (avatar.colors > 2).any():
        bad.append("colours far outside [0, 1]")
    if (avatar.face < 0).any():
        bad.append("negative face indices")
    if (avatar.weight_val < 0).any():
        bad.append("negative skinning weights")
    if np.abs(avatar.means).max() > 1e3 or np.abs(avatar.rest_joints).max() > 1e3 or np.abs(avatar.betas).max() > 1e3:
        bad.append("positions or shape values beyond 1000")
    if bad:
        raise AvatarFileError(f"{name}: malformed avatar: {'; '.join(bad)}")

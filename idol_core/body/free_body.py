"""The embedded free default body: MakeHuman mesh (CC0) via the `anny` package, on an
SMPL-X-named 55-joint armature in a T-pose with identity joint frames.

The asset is built by scripts/build_free_body.py (see docs/BODY.md and
idol_core/assets/FREE_BODY_LICENSE.md); this module only loads it, without pickle.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import joints as J
from .model import BodyModelData

ASSET_PATH = Path(__file__).resolve().parents[1] / "assets" / "free_body.npz"

_REQUIRED = ("v_template", "faces", "shapedirs", "j_regressor", "lbs_weights", "uv", "faces_uv", "meta")


@lru_cache(maxsize=4)
def _load_arrays(path: str) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in _REQUIRED if k not in z.files]
        if missing:
            raise ValueError(f"free body asset {path}: missing arrays {missing}")
        return {k: z[k] for k in z.files}


def load_free_body(path: str | Path | None = None) -> BodyModelData:
    """The free body as BodyModelData (name "free"; float64 / int64 arrays; fresh copies)."""
    path = Path(path) if path is not None else ASSET_PATH
    if not path.is_file():
        raise FileNotFoundError(f"free body asset not found: {path} (rebuild with `make free-body`)")
    z = _load_arrays(str(path))
    meta = json.loads(str(z["meta"].reshape(-1)[0]))
    f64 = lambda k: np.array(z[k], dtype=np.float64)  # noqa: E731
    i64 = lambda k: np.array(z[k], dtype=np.int64)  # noqa: E731
    data = BodyModelData(
        name="free",
        v_template=f64("v_template"),
        faces=i64("faces"),
        shapedirs=f64("shapedirs"),
        j_regressor=f64("j_regressor"),
        lbs_weights=f64("lbs_weights"),
        uv=f64("uv"),
        faces_uv=i64("faces_uv"),
        exprdirs=None,
        posedirs=None,
        hands_mean=None,
        shape_std=f64("shape_std") if "shape_std" in z else None,
        meta=meta,
    )
    _validate(data, path)
    return data


def _validate(d: BodyModelData, path: Path) -> None:
    problems = []
    if d.faces.min() < 0 or d.faces_uv.min() < 0 or d.faces_uv.max() >= d.uv.shape[0]:
        problems.append("face indices out of range")
    if not all(np.isfinite(a).all() for a in (d.v_template, d.shapedirs, d.j_regressor, d.lbs_weights, d.uv)):
        problems.append("non-finite values")
    if (d.lbs_weights < 0).any() or not np.allclose(d.lbs_weights.sum(1), 1.0, atol=1e-4):
        problems.append("skinning weights must be non-negative and sum to 1")
    if (d.j_regressor < 0).any() or not np.allclose(d.j_regressor.sum(1), 1.0, atol=1e-4):
        problems.append("joint regressor rows must be non-negative and sum to 1")
    if d.shape_std is not None and d.shape_std.shape != (d.num_betas,):
        problems.append("shape_std size differs from the shape components")
    if d.j_regressor.shape[0] != J.NUM_JOINTS:
        problems.append("joint count")
    if problems:
        raise ValueError(f"free body asset {path}: " + "; ".join(problems))

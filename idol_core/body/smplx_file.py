"""Loader for user-supplied SMPL-X model files (SMPLX_NEUTRAL/MALE/FEMALE .npz, or .pkl via
a restricted unpickler). The files are never shipped; users point us at them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import IdolError
from ..io.safe_pickle import safe_load
from . import joints as J
from .model import BodyModelData

SHAPE_SPACE_DIM = 300  # in the official files the first 300 shapedirs are shape, the rest expression
GENDERS = ("neutral", "male", "female")
_REQUIRED = ("v_template", "f", "shapedirs", "J_regressor", "weights", "kintree_table")


class SmplxFileError(IdolError, ValueError):
    pass


def find_smplx_file(model_dir: str | Path, gender: str = "neutral") -> Path:
    """SMPLX_<GENDER>.npz (preferred) or .pkl in model_dir (or model_dir/smplx)."""
    if gender not in GENDERS:
        raise SmplxFileError(f"gender must be one of {GENDERS}, got {gender!r}")
    root = Path(model_dir)
    if root.is_file():
        return root
    for folder in (root, root / "smplx"):
        for ext in ("npz", "pkl"):
            p = folder / f"SMPLX_{gender.upper()}.{ext}"
            if p.is_file():
                return p
    raise SmplxFileError(f"no SMPLX_{gender.upper()}.npz/.pkl in {root} (download SMPL-X from smpl-x.is.tue.mpg.de)")


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except ValueError as e:  # object arrays need pickle: refuse
            raise SmplxFileError(f"{path.name}: contains pickled objects ({e}); re-save it with plain arrays") from None
    if path.suffix == ".pkl":
        raw = safe_load(path)
        out = {}
        for k, v in raw.items():
            if hasattr(v, "toarray"):
                v = v.toarray()
            out[k] = np.asarray(v) if not isinstance(v, (str, bytes)) else v
        return out
    raise SmplxFileError(f"{path.name}: expected .npz or .pkl")


def load_smplx(model_dir: str | Path, gender: str = "neutral", num_betas: int = 10, num_expression: int = 10) -> BodyModelData:
    """SMPL-X model -> BodyModelData with num_betas shape and num_expression expression components,
    pose correctives and the hand mean (applied only on request, see BodyModel.forward)."""
    path = find_smplx_file(model_dir, gender)
    a = _read_arrays(path)
    missing = [k for k in _REQUIRED if k not in a]
    if missing:
        raise SmplxFileError(f"{path.name}: not an SMPL-X model file (missing {', '.join(missing)})")
    parents = a["kintree_table"][0].astype(np.int64).copy()
    parents[0] = -1
    if a["J_regressor"].shape[0] != J.NUM_JOINTS or tuple(parents.tolist()) != J.PARENTS:
        raise SmplxFileError(f"{path.name}: joint tree differs from SMPL-X's 55 joints (SMPL or SMPL-H file?)")
    sd = a["shapedirs"]
    if sd.ndim == 2:
        sd = sd[:, :, None]
    if sd.shape[-1] > SHAPE_SPACE_DIM:
        shape, expr = sd[..., :SHAPE_SPACE_DIM], sd[..., SHAPE_SPACE_DIM:]
    else:  # old 10 + 10 layout
        shape, expr = sd[..., :10], sd[..., 10:20]
    shape, expr = shape[..., :num_betas], expr[..., :num_expression]
    hands = None
    if "hands_meanl" in a and "hands_meanr" in a:
        hands = np.concatenate([a["hands_meanl"], a["hands_meanr"]]).astype(np.float64)
    uv = a.get("vt")
    faces_uv = a.get("ft")
    if uv is None or faces_uv is None:
        raise SmplxFileError(f"{path.name}: has no UV map (vt/ft); use the SMPL-X 1.1 npz files, which include it")
    return BodyModelData(
        name=f"smplx_{gender}",
        v_template=a["v_template"].astype(np.float64),
        faces=a["f"].astype(np.int64),
        shapedirs=shape.astype(np.float64),
        exprdirs=expr.astype(np.float64) if expr.shape[-1] else None,
        j_regressor=np.asarray(a["J_regressor"], dtype=np.float64),
        lbs_weights=a["weights"].astype(np.float64),
        posedirs=a["posedirs"].astype(np.float64) if "posedirs" in a else None,
        hands_mean=hands,
        uv=np.asarray(uv, dtype=np.float64),
        faces_uv=np.asarray(faces_uv, dtype=np.int64),
        meta={"source": str(path), "licence": "SMPL-X model licence (user-supplied, never redistributed)"},
    )

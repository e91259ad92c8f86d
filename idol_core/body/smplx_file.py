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
    from ..io.safe_files import SafeFileError, limit_shapes, read_npz

    if path.suffix == ".npz":
        try:  # sizes checked from the archive's headers before inflating (official files: < 20 M values each)
            return read_npz(path, limit_shapes(50_000_000, "fiubUS"), what="SMPL-X file")
        except SafeFileError as e:
            msg = str(e) + ("; re-save it with plain arrays" if "Python objects" in str(e) else "")
            raise SmplxFileError(msg) from None
    if path.suffix == ".pkl":
        if path.stat().st_size > 1 << 30:
            raise SmplxFileError(f"{path.name}: over 1 GB, not an SMPL-X model file")
        try:
            raw = safe_load(path)
        except IdolError:  # UnsafePickleError: a refused class
            raise
        except Exception as e:  # noqa: BLE001 - garbage: any unpickling error
            raise SmplxFileError(f"{path.name}: not a readable SMPL-X .pkl ({type(e).__name__})") from None
        if not isinstance(raw, dict):
            raise SmplxFileError(f"{path.name}: not an SMPL-X model file (a pickled {type(raw).__name__}, not a dict)")
        out = {}
        for k, v in raw.items():
            if hasattr(v, "toarray"):
                v = v.toarray()
            out[k] = np.asarray(v) if not isinstance(v, (str, bytes)) else v
        return out
    raise SmplxFileError(f"{path.name}: expected .npz or .pkl")


def _check_layout(a: dict, name: str) -> None:
    """Shapes and index ranges that LBS relies on; one line for a malformed file."""
    def arr(k):
        v = a[k]
        if isinstance(v, (str, bytes)) or not isinstance(v, np.ndarray) or v.dtype.kind not in "fiub":
            raise SmplxFileError(f"{name}: {k!r} is not a numeric array")
        return v

    v, f, w = arr("v_template"), arr("f"), arr("weights")
    jr, sd, kt = arr("J_regressor"), arr("shapedirs"), arr("kintree_table")
    nv = v.shape[0] if v.ndim == 2 and v.shape[1] == 3 else -1
    ok = (nv > 0 and f.ndim == 2 and f.shape[1] == 3 and f.dtype.kind in "iu" and w.shape == (nv, J.NUM_JOINTS)
          and jr.shape == (J.NUM_JOINTS, nv) and sd.ndim in (2, 3) and sd.shape[0] == nv and sd.shape[1] == 3
          and kt.ndim == 2 and kt.shape[0] == 2 and kt.shape[1] == J.NUM_JOINTS)
    if not ok:
        raise SmplxFileError(f"{name}: array shapes do not form an SMPL-X model (v_template {list(v.shape)}, "
                             f"f {list(f.shape)}, weights {list(w.shape)}, J_regressor {list(jr.shape)})")
    if f.size and (f.min() < 0 or f.max() >= nv):
        raise SmplxFileError(f"{name}: face indices outside the {nv} vertices")
    for k in ("v_template", "weights", "J_regressor", "shapedirs"):
        if not np.isfinite(np.asarray(a[k], np.float64)).all():
            raise SmplxFileError(f"{name}: {k!r} has NaN or infinite values")


def load_smplx(model_dir: str | Path, gender: str = "neutral", num_betas: int = 10, num_expression: int = 10) -> BodyModelData:
    """SMPL-X model -> BodyModelData with num_betas shape and num_expression expression components,
    pose correctives and the hand mean (applied only on request, see BodyModel.forward)."""
    path = find_smplx_file(model_dir, gender)
    a = _read_arrays(path)
    missing = [k for k in _REQUIRED if k not in a]
    if missing:
        raise SmplxFileError(f"{path.name}: not an SMPL-X model file (missing {', '.join(missing)})")
    _check_layout(a, path.name)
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

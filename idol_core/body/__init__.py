"""Body models: the 55 SMPL-X joints, LBS with joint transforms, the user's SMPL-X files and
the embedded free body, surface sampling and computed skinning weights."""
from __future__ import annotations

from pathlib import Path

from .model import BodyModel, BodyModelData, BodyOutput, full_pose_from_groups

BODY_KINDS = ("free", "smplx")


def load_body(kind: str = "free", smplx_dir: str | Path | None = None, gender: str = "neutral") -> BodyModelData:
    """The free embedded body ("free") or the user's SMPL-X files ("smplx", needs smplx_dir)."""
    if kind == "free":
        from .free_body import load_free_body

        return load_free_body()
    if kind == "smplx":
        if not smplx_dir:
            raise ValueError("--body smplx needs --smplx-dir pointing at the folder with SMPLX_NEUTRAL.npz")
        from .smplx_file import load_smplx

        return load_smplx(smplx_dir, gender)
    raise ValueError(f"unknown body {kind!r}; choose one of {BODY_KINDS}")


def body_kind_of(body_name: str) -> tuple[str, str]:
    """A body model's name (BodyModelData.name, Avatar.body_name: "free", "smplx_<gender>")
    -> (kind, gender) for load_body. The one parsing of that name."""
    if body_name == "free":
        return "free", "neutral"
    if body_name == "smplx" or body_name.startswith("smplx_"):
        return "smplx", body_name.split("_", 1)[1] if "_" in body_name else "neutral"
    raise ValueError(f"unknown body model '{body_name}'")


def load_body_named(body_name: str, smplx_dir: str | Path | None = None) -> BodyModelData:
    """The body an avatar was made for, from its body_name (SMPL-X bodies need smplx_dir).
    One-line IdolError for a body idol cannot load or an SMPL-X body without smplx_dir."""
    from ..errors import IdolError

    try:
        kind, gender = body_kind_of(body_name)
    except ValueError:
        raise IdolError(f"the avatar's body {body_name!r} is not one idol can load (free, smplx_<gender>)") from None
    if kind == "smplx" and not smplx_dir:
        raise IdolError(f"the avatar was made with the SMPL-X body ({body_name}): pass --smplx-dir with the SMPL-X files")
    return load_body(kind, smplx_dir, gender)


__all__ = ["BODY_KINDS", "BodyModel", "BodyModelData", "BodyOutput", "body_kind_of", "full_pose_from_groups", "load_body",
           "load_body_named"]

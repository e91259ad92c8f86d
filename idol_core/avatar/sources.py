"""Which photos made an avatar: header meta "source_photos" of avatar.npz, a list of
{"name": file name, "sha256": hex digest of the file's bytes, "role": "front" | "extra"}, the
front (the reference: pose and camera) first. Older files have only meta "source_image" (a name):
`source_photos` reads both."""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import IdolError

ROLES = ("front", "extra")
MAX_SOURCES = 64
_HEX = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class SourcePhoto:
    name: str  # file name (no folders)
    sha256: str | None  # None: an older avatar file, which recorded only the name
    role: str  # "front" (the reference) or "extra"


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def photo_record(path: str | Path, role: str) -> dict:
    """The header entry of one photo file."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return {"name": Path(path).name, "sha256": file_sha256(path), "role": role}


def source_photos(meta: dict, error: type[IdolError] = IdolError) -> list[SourcePhoto]:
    """The avatar's source photos from its header meta (front first); [] when it records none.
    A malformed record raises `error` (one line)."""
    entries = meta.get("source_photos")
    if entries is None:
        name = meta.get("source_image")
        return [SourcePhoto(name, None, "front")] if isinstance(name, str) and name else []
    if not isinstance(entries, list) or not 1 <= len(entries) <= MAX_SOURCES:
        raise error(f"source_photos must be a list of 1 to {MAX_SOURCES} photos")
    out = []
    for i, e in enumerate(entries):
        ok = (isinstance(e, dict) and isinstance(e.get("name"), str) and 0 < len(e["name"]) <= 255
              and isinstance(e.get("sha256"), str) and _HEX.fullmatch(e["sha256"]) is not None
              and e.get("role") == ("front" if i == 0 else "extra"))
        if not ok:
            raise error(f"source_photos[{i}] must be {{name, sha256 (64 hex digits), role: "
                        f"{'front' if i == 0 else 'extra'}}}")
        out.append(SourcePhoto(e["name"], e["sha256"], e["role"]))
    return out

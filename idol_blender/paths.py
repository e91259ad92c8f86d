"""sys.path entries the add-on owns: the vendored idol_core, the private and external
site-packages folders (bpy-free).

Every entry added here is remembered so `remove_all()` (called by unregister) takes
back exactly what was added and nothing else.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

# The add-on's root package name: "idol_blender" from the repo, "bl_ext.<repo>.idol_blender"
# once installed as an extension. Used for the preferences bl_idname and the user directory.
PACKAGE: str = __package__ or "idol_blender"

ADDON_DIR: Path = Path(__file__).resolve().parent
# build_addon.py copies idol_core here inside the extension zip.
VENDOR_DIR: Path = ADDON_DIR / "vendor"

_added: list[str] = []


def idol_core_root() -> Path | None:
    """The folder that must be on sys.path for `import idol_core`, or None if it already imports.

    Inside the extension: the vendored copy (always preferred, so the add-on runs the
    idol_core it was built with). From a repo checkout (or a symlink to it): the repo root,
    only when idol_core is not importable otherwise.
    """
    if (VENDOR_DIR / "idol_core" / "__init__.py").is_file():
        return VENDOR_DIR
    if importlib.util.find_spec("idol_core") is not None:
        return None
    repo = ADDON_DIR.parent
    if (repo / "idol_core" / "__init__.py").is_file():
        return repo
    return None


def add(path: str | Path, *, front: bool = True) -> bool:
    """Put `path` on sys.path (front or back) once; returns True if it was added now."""
    p = str(path)
    if not p or p in sys.path:
        return False
    if front:
        sys.path.insert(0, p)
    else:
        sys.path.append(p)
    _added.append(p)
    importlib.invalidate_caches()
    return True


def remove(path: str | Path) -> None:
    """Take back one entry this module added (entries added by others are left alone)."""
    p = str(path)
    if p in _added:
        _added.remove(p)
        while p in sys.path:
            sys.path.remove(p)


def remove_all() -> None:
    for p in list(_added):
        remove(p)


def added() -> tuple[str, ...]:
    return tuple(_added)


def activate_idol_core() -> Path | None:
    """Make `import idol_core` work (vendored copy first); returns the folder added, if any."""
    root = idol_core_root()
    if root is not None:
        add(root, front=True)
    return root


def forget_vendored_modules() -> None:
    """Drop the vendored idol_core modules from sys.modules (unregister), so an upgraded
    extension imports its own copy instead of the previous version's."""
    vendor = str(VENDOR_DIR)
    for name, mod in list(sys.modules.items()):
        if name == "idol_core" or name.startswith("idol_core."):
            if str(getattr(mod, "__file__", "") or "").startswith(vendor):
                del sys.modules[name]

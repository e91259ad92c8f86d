"""sys.path entries the add-on owns: the repo checkout's idol_core (development only), the
private and external site-packages folders (bpy-free).

Every entry added here is remembered so `remove_all()` (called by unregister) takes
back exactly what was added and nothing else.

Where idol_core comes from:
- the installed extension: the wheel the zip lists in blender_manifest.toml
  (`wheels/idol_core-<version>-py3-none-any.whl`), which Blender installs into its extensions
  site-packages (<extensions>/.local/lib/pythonX.Y/site-packages, already on sys.path). Nothing
  of the extension's own folder goes on sys.path (Blender's extension policy).
- a repo checkout (tests, `python -m idol_blender.runner`, `blender --python idol_blender/runner.py`,
  or the idol_blender/ folder symlinked into an extensions repository): the checkout root,
  only when idol_core is not importable otherwise.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

# The add-on's root package name: "idol_blender" from the repo, "bl_ext.<repo>.idol_blender"
# once installed as an extension. Used for the preferences bl_idname and the user directory.
PACKAGE: str = __package__ or "idol_blender"

# The folder as Python imported it (inside an extensions repository for an extension) and its
# real location (the checkout, when that folder is a symlink to it).
_HERE: Path = Path(os.path.abspath(os.path.dirname(__file__)))
ADDON_DIR: Path = Path(__file__).resolve().parent

_added: list[str] = []


def installed_extension() -> bool:
    """True when this is the extension installed from the zip: imported as
    `bl_ext.<repo>.idol_blender` from a real folder (not a symlink to a checkout)."""
    return PACKAGE.startswith("bl_ext.") and not _HERE.is_symlink()


def idol_core_root() -> Path | None:
    """The folder that must go on sys.path for `import idol_core`, or None (it already imports,
    or this is the installed extension, whose idol_core is the wheel Blender installed).

    From a repo checkout (or a symlink to it): the checkout root, only when idol_core is not
    importable otherwise.
    """
    if importlib.util.find_spec("idol_core") is not None or installed_extension():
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
    """Make `import idol_core` work from a checkout; returns the folder added, if any."""
    root = idol_core_root()
    if root is not None:
        add(root, front=True)
    return root


def forget_idol_core(under: str | Path | None) -> list[str]:
    """Drop the idol_core modules loaded from files under `under` (Blender's extensions
    site-packages, where the extension's wheel is installed) from sys.modules (unregister),
    so an upgraded extension imports its new wheel instead of the previous version's modules.
    A checkout's idol_core (tests, development) stays loaded. Returns the names dropped."""
    if not under:
        return []
    prefix = os.path.normpath(os.path.abspath(str(under))) + os.sep
    dropped = []
    for name, mod in list(sys.modules.items()):
        if name == "idol_core" or name.startswith("idol_core."):
            f = getattr(mod, "__file__", None) or ""
            if f and os.path.normpath(os.path.abspath(f)).startswith(prefix):
                del sys.modules[name]
                dropped.append(name)
    if dropped:
        importlib.invalidate_caches()
    return dropped

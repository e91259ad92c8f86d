#!/usr/bin/env python3
"""Build the installable Blender extension: dist/idol_blender-<version>.zip.

    python build_addon.py                       # -> dist/idol_blender-0.1.0.zip
    python build_addon.py --output-dir out/     # elsewhere
    python build_addon.py --wheel               # only dist/idol_core-0.1.0-py3-none-any.whl
    python build_addon.py --update-requirements # regenerate idol_blender/requirements-blender.txt

Zip layout (what Blender's "Install from Disk" expects: the manifest at the top):

    blender_manifest.toml, __init__.py, ...   the idol_blender/ folder's files
    wheels/idol_core-<version>-py3-none-any.whl
                                              idol_core (+ its assets) as a pure-Python wheel
    LICENSE                                   the repo's licence file, if there is one

The manifest lists the wheel (`wheels = ["./wheels/idol_core-<version>-py3-none-any.whl"]`),
so Blender installs idol_core into its extensions site-packages
(<extensions>/.local/lib/pythonX.Y/site-packages) when the extension is installed or
enabled and removes it with the extension: idol_core is then a normal top-level package
outside the extension's folder (no "Policy violation" warnings in Preferences > Add-ons).

No __pycache__, *.pyc or tests. Zip and wheel are deterministic: sorted entries, fixed
timestamps (SOURCE_DATE_EPOCH if set, else 1980-01-01), fixed permissions. The wheel is
written here with zipfile per the wheel spec (PEP 427 / 491: WHEEL, METADATA, RECORD with
sha256 hashes), so every file of idol_core/ ships, assets and configs included.
Only the standard library is needed, except --update-requirements (needs the project
venv: it walks the installed packages' metadata).
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import io
import os
import re
import sys
import time
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent
ADDON = ROOT / "idol_blender"
CORE = ROOT / "idol_core"
MANIFEST = ADDON / "blender_manifest.toml"
LOCK = ROOT / "requirements.lock"
PYPROJECT = ROOT / "pyproject.toml"
REQUIREMENTS = ADDON / "requirements-blender.txt"

EXCLUDED_DIRS = {"__pycache__", "tests", "test", ".pytest_cache", ".git", ".mypy_cache", ".ruff_cache"}
EXCLUDED_SUFFIXES = {".pyc", ".pyo", ".orig", ".rej", ".swp"}
EXCLUDED_NAMES = {".DS_Store", "Thumbs.db"}


class BuildError(Exception):
    pass


# --------------------------------------------------------------------------- versions

def core_version(core: Path = CORE) -> str:
    """idol_core.__version__, read from the file (importing idol_core would need torch)."""
    text = (core / "__init__.py").read_text(encoding="utf-8")
    m = re.search(r'^__version__\s*=\s*["\']([^"\']+)["\']', text, re.M)
    if not m:
        raise BuildError("idol_core/__init__.py has no __version__")
    return m.group(1)


def manifest(path: Path = MANIFEST) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def check_versions() -> str:
    mv, cv = manifest()["version"], core_version()
    if mv != cv:
        raise BuildError(f"blender_manifest.toml version {mv} != idol_core.__version__ {cv}: keep them equal")
    return mv


# --------------------------------------------------------------------------- requirements

def _canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_lock(text: str) -> dict[str, str]:
    """canonical name -> 'Name==version' line of requirements.lock."""
    out = {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            name = re.split(r"[=<>!~\[; ]", line, maxsplit=1)[0]
            out[_canon(name)] = line
    return out


def runtime_closure(roots: list[str]) -> set[str]:
    """Canonical names of `roots` and everything they need at run time (this environment's
    metadata; markers evaluated here, extras ignored)."""
    import importlib.metadata as md

    from packaging.requirements import Requirement

    seen: set[str] = set()
    stack = [_canon(r) for r in roots]
    while stack:
        name = stack.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError as ex:
            raise BuildError(f"{name} is not installed here; run this in the project venv") from ex
        for req in dist.requires or []:
            r = Requirement(req)
            if r.marker is None or r.marker.evaluate({"extra": ""}):
                stack.append(_canon(r.name))
    return seen


def blender_requirements() -> str:
    """requirements-blender.txt: the lock's pins for the runtime closure of pyproject's
    [project].dependencies (so no bpy, pytest, smplx, plyfile, av, Cython ...)."""
    with open(PYPROJECT, "rb") as f:
        deps = tomllib.load(f)["project"]["dependencies"]
    roots = [re.split(r"[=<>!~\[; ]", d.strip(), maxsplit=1)[0] for d in deps]
    pins = parse_lock(LOCK.read_text(encoding="utf-8"))
    missing = [r for r in roots if _canon(r) not in pins]
    if missing:
        raise BuildError(f"requirements.lock lacks pins for {missing}")
    closure = runtime_closure(roots)
    lines = sorted((pins[n] for n in closure if n in pins), key=str.lower)
    header = [
        "# Python packages the add-on needs inside Blender (Python 3.11), installed by",
        "# Preferences > Add-ons > IDOL Avatars > Install Dependencies into a private folder.",
        "# GENERATED by `python build_addon.py --update-requirements` from requirements.lock:",
        "# the pins of pyproject's runtime dependencies and what they need. Do not edit.",
        "# (Unpinned extras such as setuptools are left to pip.)",
    ]
    return "\n".join(header + lines) + "\n"


# --------------------------------------------------------------------------- zip

def _included(path: Path, base: Path) -> bool:
    rel = path.relative_to(base)
    if any(part in EXCLUDED_DIRS for part in rel.parts[:-1]):
        return False
    if path.name in EXCLUDED_NAMES or path.suffix in EXCLUDED_SUFFIXES:
        return False
    return path.is_file() and not path.is_symlink()


def wheel_name(version: str) -> str:
    return f"idol_core-{version}-py3-none-any.whl"


def manifest_wheel_path(version: str) -> str:
    """The `wheels` entry blender_manifest.toml must hold for this version."""
    return f"./wheels/{wheel_name(version)}"


def addon_entries() -> list[tuple[str, Path]]:
    """(name in the zip, file on disk) of the add-on folder and the licence, sorted by name."""
    entries: dict[str, Path] = {}
    for p in ADDON.rglob("*"):
        rel = p.relative_to(ADDON)
        if rel.parts[0] in ("vendor", "wheels"):  # stale local build outputs never ship
            continue
        if _included(p, ADDON):
            entries[rel.as_posix()] = p
    for name in ("LICENSE", "LICENSE.txt", "COPYING"):  # the GPL text, once the repo has it
        if (ROOT / name).is_file():
            entries[name] = ROOT / name
    return sorted(entries.items())


def core_entries(core: Path = CORE) -> list[tuple[str, Path]]:
    """(name in the wheel, file on disk) of idol_core/, sorted by name."""
    return sorted(("idol_core/" + p.relative_to(core).as_posix(), p)
                  for p in core.rglob("*") if _included(p, core))


def _timestamp() -> tuple[int, int, int, int, int, int]:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        t = time.gmtime(max(int(epoch), 315532800))  # zip cannot go before 1980
        return t[:6]
    return (1980, 1, 1, 0, 0, 0)


def _zipinfo(name: str, stamp, compress: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=stamp)
    info.compress_type = compress
    info.external_attr = 0o100644 << 16   # regular file, rw-r--r--
    info.create_system = 3                # unix, so external_attr is honoured
    return info


def _record_hash(data: bytes) -> str:
    digest = hashlib.sha256(data).digest()
    return "sha256=" + base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def wheel_metadata(version: str) -> str:
    """METADATA (core metadata 2.1) of the idol_core wheel. Requires-Dist documents what
    idol_core imports; Blender installs no dependencies from it (the add-on's Install
    Dependencies button does, from requirements-blender.txt)."""
    with open(PYPROJECT, "rb") as f:
        project = tomllib.load(f)["project"]
    lines = [
        "Metadata-Version: 2.1",
        "Name: idol-core",
        f"Version: {version}",
        "Summary: IDOL core library (one photo -> animatable 3D Gaussian avatar), "
        "shipped inside the IDOL Avatars Blender extension",
        f"License: {project.get('license', 'GPL-3.0-or-later')}",
        # The code runs on 3.11+; requirements-blender.txt pins the 3.11 closure.
        "Requires-Python: >=3.11",
    ]
    lines += [f"Requires-Dist: {d}" for d in project.get("dependencies", [])]
    return "\n".join(lines) + "\n"


def wheel_bytes(version: str | None = None) -> bytes:
    """The idol_core wheel (py3-none-any), deterministic: idol_core/** then the dist-info
    (METADATA, WHEEL, top_level.txt, licence, RECORD last)."""
    version = version or core_version()
    dist_info = f"idol_core-{version}.dist-info"
    files: list[tuple[str, bytes]] = [(n, p.read_bytes()) for n, p in core_entries()]
    if not any(n == "idol_core/__init__.py" for n, _ in files):
        raise BuildError("idol_core/__init__.py missing from the wheel")
    meta = [
        (f"{dist_info}/METADATA", wheel_metadata(version).encode()),
        (f"{dist_info}/WHEEL", ("Wheel-Version: 1.0\nGenerator: build_addon.py\n"
                                "Root-Is-Purelib: true\nTag: py3-none-any\n").encode()),
        (f"{dist_info}/top_level.txt", b"idol_core\n"),
    ]
    for name in ("LICENSE", "LICENSE.txt", "COPYING"):
        if (ROOT / name).is_file():
            meta.append((f"{dist_info}/{name}", (ROOT / name).read_bytes()))
    files += meta
    record = "".join(f"{n},{_record_hash(d)},{len(d)}\n" for n, d in files) + f"{dist_info}/RECORD,,\n"
    files.append((f"{dist_info}/RECORD", record.encode()))
    stamp = _timestamp()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in files:
            zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_DEFLATED), data, compresslevel=9)
    return buf.getvalue()


def check_manifest_wheels(version: str) -> None:
    want = [manifest_wheel_path(version)]
    have = manifest().get("wheels")
    if have != want:
        raise BuildError(f"blender_manifest.toml wheels = {have!r}, expected {want!r}")


def build_wheel(output_dir: Path = ROOT / "dist") -> Path:
    version = check_versions()
    output_dir.mkdir(parents=True, exist_ok=True)
    out = output_dir / wheel_name(version)
    out.write_bytes(wheel_bytes(version))
    return out


def build(output_dir: Path = ROOT / "dist") -> Path:
    version = check_versions()
    check_manifest_wheels(version)
    if not REQUIREMENTS.is_file():
        raise BuildError(f"{REQUIREMENTS.name} missing: run `python build_addon.py --update-requirements`")
    entries: list[tuple[str, bytes]] = [(n, p.read_bytes()) for n, p in addon_entries()]
    if "blender_manifest.toml" not in dict(entries):
        raise BuildError("manifest missing from the zip")
    entries.append((manifest_wheel_path(version)[2:], wheel_bytes(version)))
    entries.sort()
    output_dir.mkdir(parents=True, exist_ok=True)
    out = output_dir / f"{manifest()['id']}-{version}.zip"
    tmp = out.with_suffix(".zip.tmp")
    stamp = _timestamp()
    with zipfile.ZipFile(tmp, "w") as zf:
        for name, data in entries:
            if name.endswith(".whl"):   # already compressed
                zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_STORED), data)
            else:
                zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_DEFLATED), data, compresslevel=9)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output-dir", type=Path, default=ROOT / "dist")
    ap.add_argument("--wheel", action="store_true",
                    help="only write the idol_core wheel (idol_core-<version>-py3-none-any.whl) and exit")
    ap.add_argument("--update-requirements", action="store_true",
                    help=f"regenerate {REQUIREMENTS.relative_to(ROOT)} from requirements.lock and exit")
    args = ap.parse_args(argv)
    try:
        if args.update_requirements:
            REQUIREMENTS.write_text(blender_requirements(), encoding="utf-8")
            print(REQUIREMENTS)
            return 0
        if args.wheel:
            print(build_wheel(args.output_dir))
            return 0
        print(build(args.output_dir))
        return 0
    except (BuildError, OSError, KeyError, tomllib.TOMLDecodeError) as ex:
        print(f"build_addon: error: {ex}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

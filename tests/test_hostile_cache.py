"""Issue 19, item 8 (the native rasterizer's cache only): what is loaded is verified.

The library built here is copied into private folders and tampered with; nothing is compiled.
A library whose bytes do not hash to the build record, one that others may write, a symlink, or
one in a folder that someone else owns or may write is never loaded."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hostile import ROOT, env


@pytest.fixture(scope="module")
def built():
    from idol_core.render import _build

    if _build.kernel() is None:
        pytest.skip(f"no C++ rasterizer here: {_build.kernel_error()}")
    so = _build.library_path(_build.find_compiler())
    assert so.is_file() and _build._hash_file(so).is_file()  # built (or verified) with its record
    return _build, so


def _copy(so: Path, folder: Path) -> Path:
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    dst = folder / so.name
    shutil.copy2(so, dst)
    shutil.copy2(so.with_name(so.name + ".sha256"), folder / (so.name + ".sha256"))
    return dst


def test_a_verified_library_loads(built, tmp_path):
    b, so = built
    lib = b._load_verified(_copy(so, tmp_path / "c"))
    b._declare(lib)
    assert lib.idol_raster_abi() == b.ABI


def test_tampered_or_unrecorded_library_is_not_loaded(built, tmp_path):
    b, so = built
    dst = _copy(so, tmp_path / "c")
    data = bytearray(dst.read_bytes())
    data[len(data) // 2] ^= 0x01
    dst.write_bytes(bytes(data))
    with pytest.raises(b._HashMismatch, match="does not match"):
        b._load_verified(dst)
    dst = _copy(so, tmp_path / "d")
    dst.with_name(dst.name + ".sha256").unlink()
    with pytest.raises(b._HashMismatch, match="missing"):
        b._load_verified(dst)


def test_writable_or_linked_library_is_not_loaded(built, tmp_path):
    b, so = built
    dst = _copy(so, tmp_path / "c")
    os.chmod(dst, 0o777)
    with pytest.raises(b.UnsafeCacheError, match="writable"):
        b._load_verified(dst)
    link = tmp_path / "e" / so.name
    link.parent.mkdir()
    link.symlink_to(_copy(so, tmp_path / "f"))
    shutil.copy2(so.with_name(so.name + ".sha256"), link.with_name(so.name + ".sha256"))
    with pytest.raises(OSError):  # O_NOFOLLOW: a planted link is not followed
        b._load_verified(link)


def test_cache_folder_checks(built, tmp_path):
    b, so = built
    mine = tmp_path / "mine"
    mine.mkdir(mode=0o777)
    os.chmod(mine, 0o777)
    b.check_cache_folder(mine)  # ours, merely too open: tightened
    assert os.stat(mine).st_mode & 0o022 == 0
    if os.geteuid() != 0:
        return  # another user's folder cannot be made without root
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    os.chown(theirs, 65534, 65534)
    with pytest.raises(b.UnsafeCacheError, match="belongs to uid 65534"):
        b.check_cache_folder(theirs)
    open_parent = tmp_path / "open"
    (open_parent / "cache").mkdir(parents=True)
    os.chown(open_parent, 65534, 65534)
    with pytest.raises(b.UnsafeCacheError):
        b.check_cache_folder(open_parent / "cache")  # a folder above it someone else controls


def test_planted_library_in_a_foreign_cache_is_not_loaded(built, tmp_path):
    """End to end: IDOL_CACHE_DIR owned by another user, holding a library (and hash) under the
    expected name: a fresh process falls back to the pure-torch path with one warning."""
    b, so = built
    if os.geteuid() != 0:
        pytest.skip("needs root to make a folder owned by another user")
    cache = tmp_path / "cache"
    planted = _copy(so, cache / "render_ext")
    for p in (cache, planted.parent, planted, planted.with_name(planted.name + ".sha256")):
        os.chown(p, 65534, 65534)
    code = ("import warnings\nfrom idol_core.render import _build\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    lib = _build.kernel()\n"
            "print(lib is None, _build.kernel_error())\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env=env(IDOL_CACHE_DIR=str(cache)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("True") and "UnsafeCacheError" in r.stdout and "uid 65534" in r.stdout

"""Build (once, on first use) and load the C++ rasterizer as a plain shared library.

Why not torch.utils.cpp_extension: it needs ninja and the Python headers, which Blender's
bundled Python may lack. The kernel has a C ABI and takes raw pointers, so a C++ compiler
is all it needs (no libtorch linkage: one build serves every torch version).

Compiler: $IDOL_CXX, else $CXX, else c++ / g++ / clang++ on PATH.
Cache: $IDOL_CACHE_DIR, else $TORCH_EXTENSIONS_DIR/idol_core, else ~/.cache/idol_core;
the file name carries a hash of the source, compiler and flags. Set IDOL_RENDER_NO_CPP=1
to force the pure-torch fallback. Any failure -> one warning, then None (fallback).

What is loaded is verified (a writable cache would otherwise mean code execution in every
idol and Blender process): the build records the library's SHA-256 beside it (<name>.so.sha256);
before loading, the cache folder and every folder above it must belong to this user (or root)
and be writable by nobody else (sticky /tmp-style folders excepted), the library must be a
regular file of this user (or root) that nobody else may write, and its bytes must hash to the
recorded value. They are read once through one file descriptor, hashed, and that descriptor is
what gets loaded (/proc/self/fd on Linux), so the checked bytes are the loaded ones. A library
that fails the hash is rebuilt; a cache folder that fails the checks is not used (fallback).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Optional

SOURCES = [Path(__file__).with_name("csrc") / n for n in ("rasterize.cpp", "project.cpp")]
HEADERS = [Path(__file__).with_name("csrc") / "parallel.h"]
FLAGS = ["-O3", "-std=c++17", "-shared", "-fPIC", "-pthread", "-fno-math-errno",
         "-ffp-contract=off"]
ABI = 4

_lock = threading.Lock()
_state: dict = {}


def cache_dir() -> Path:
    if os.environ.get("IDOL_CACHE_DIR"):
        return Path(os.environ["IDOL_CACHE_DIR"]) / "render_ext"
    if os.environ.get("TORCH_EXTENSIONS_DIR"):
        return Path(os.environ["TORCH_EXTENSIONS_DIR"]) / "idol_core"
    return Path.home() / ".cache" / "idol_core" / "render_ext"


def find_compiler() -> Optional[str]:
    for cand in (os.environ.get("IDOL_CXX"), os.environ.get("CXX"), "c++", "g++", "clang++"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def _compile(cxx: str, out: Path) -> None:
    from ..io.atomic import atomic_path

    out.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    # atomic: concurrent builders are harmless (same source, same bytes)
    with atomic_path(out) as tmp:
        cmd = [cxx, *FLAGS, *map(str, SOURCES), "-o", str(tmp)]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
        os.chmod(tmp, 0o755)
        digest = hashlib.sha256(tmp.read_bytes()).hexdigest()
        with atomic_path(_hash_file(out)) as tmp_hash:  # the hash first: a library is never without its record
            tmp_hash.write_text(digest + "\n")
            os.chmod(tmp_hash, 0o644)


def _hash_file(so: Path) -> Path:
    return so.with_name(so.name + ".sha256")


class UnsafeCacheError(RuntimeError):
    """The cache folder or library could be written by someone else: not loaded."""


def _check_owner_mode(st: os.stat_result, what: str, folder: bool) -> None:
    import stat

    uid = os.getuid() if hasattr(os, "getuid") else None
    if uid is None:  # Windows: no POSIX owners / modes to check
        return
    if st.st_uid not in (uid, 0):
        raise UnsafeCacheError(f"{what} belongs to uid {st.st_uid}, not to this user")
    writable_by_others = st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    if writable_by_others and not (folder and st.st_mode & stat.S_ISVTX):
        raise UnsafeCacheError(f"{what} is writable by group or others (mode {stat.filemode(st.st_mode)})")


def check_cache_folder(folder: Path) -> None:
    """The cache folder and every folder above it: ours (or root's), written by nobody else.
    Our own cache folder, merely too open (an old umask), is tightened instead."""
    import stat

    folder = Path(os.path.abspath(folder))
    st = os.stat(folder)
    if hasattr(os, "getuid") and st.st_uid == os.getuid() and st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        os.chmod(folder, stat.S_IMODE(st.st_mode) & ~(stat.S_IWGRP | stat.S_IWOTH))
    for p in [folder, *folder.parents]:
        _check_owner_mode(os.stat(p), f"cache folder {p}", folder=True)


def _load_verified(so: Path) -> ctypes.CDLL:
    """Open, check and hash the library through one descriptor and load that descriptor."""
    import stat

    try:
        recorded = _hash_file(so).read_text().strip()
    except OSError:
        recorded = None
    fd = os.open(so, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeCacheError(f"{so} is not a regular file")
        _check_owner_mode(st, f"{so}", folder=False)
        h = hashlib.sha256()
        with os.fdopen(os.dup(fd), "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        if recorded != h.hexdigest():
            raise _HashMismatch(f"{so.name}: SHA-256 {h.hexdigest()[:12]} does not match the build record "
                                f"({(recorded or 'missing')[:12]})")
        proc = f"/proc/self/fd/{fd}"
        return ctypes.CDLL(proc if sys.platform.startswith("linux") and os.path.exists(proc) else str(so))
    finally:
        os.close(fd)


class _HashMismatch(RuntimeError):
    pass


def _declare(lib: ctypes.CDLL) -> None:
    p, i, i64 = ctypes.c_void_p, ctypes.c_int, ctypes.c_int64
    lib.idol_raster_abi.restype = i
    lib.idol_raster_bin_count.restype = i64
    lib.idol_raster_bin_count.argtypes = [i, i, i, p]
    for suf in ("f32", "f64"):
        fwd, bwd = getattr(lib, f"idol_raster_fwd_{suf}"), getattr(lib, f"idol_raster_bwd_{suf}")
        fwd.restype = bwd.restype = i  # 0 = done, 1 = failed (no C++ exception crosses the ABI)
        fwd.argtypes = [i, i] + [p] * 14 + [i]
        bwd.argtypes = [i, i, i] + [p] * 20 + [i]
        pf, pb = getattr(lib, f"idol_project_fwd_{suf}"), getattr(lib, f"idol_project_bwd_{suf}")
        pf.restype = pb.restype = i
        pf.argtypes = [i] + [p] * 5 + [i] + [p] * 5 + [i]
        pb.argtypes = [i] + [p] * 5 + [i] + [p] * 9 + [i]
        bn, nf = getattr(lib, f"idol_raster_bin_{suf}"), getattr(lib, f"idol_count_nonfinite_{suf}")
        bn.restype = nf.restype = i64
        bn.argtypes = [i, i, i, p, p, p, p, i64]
        nf.argtypes = [p, i64]


def library_path(cxx: str) -> Path:
    """Where the library built from these sources with this compiler lives in the cache."""
    ver = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=60).stdout
    parts = [s.read_bytes() for s in SOURCES + HEADERS]
    key = hashlib.sha256(b"\0".join([*parts, cxx.encode(), ver.encode(),
                                     " ".join(FLAGS).encode(), platform.machine().encode(),
                                     sys.platform.encode()])).hexdigest()[:16]
    return cache_dir() / f"idol_rasterize_{key}.so"


def _load() -> ctypes.CDLL:
    missing = [str(s) for s in SOURCES + HEADERS if not s.exists()]
    if missing:
        raise FileNotFoundError(f"kernel source missing: {missing}")
    cxx = find_compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set IDOL_CXX or CXX)")
    so = library_path(cxx)
    if so.parent.exists():
        check_cache_folder(so.parent)  # before anything from it is trusted
    if not so.exists():
        _compile(cxx, so)
        check_cache_folder(so.parent)
        for old in so.parent.glob("idol_rasterize_*.so"):  # stale builds of older sources
            if old != so and time.time() - old.stat().st_mtime > 3600:
                old.unlink(missing_ok=True)
                _hash_file(old).unlink(missing_ok=True)
    try:
        lib = _load_verified(so)
    except _HashMismatch as e:  # corrupt, replaced, or built before hashes were recorded: build anew
        warnings.warn(f"idol_core.render: {e}; rebuilding it", RuntimeWarning, stacklevel=3)
        so.unlink(missing_ok=True)
        _compile(cxx, so)
        lib = _load_verified(so)
    _declare(lib)
    if lib.idol_raster_abi() != ABI:
        raise RuntimeError("kernel ABI mismatch")
    return lib


def kernel() -> Optional[ctypes.CDLL]:
    """The loaded library, or None (after one warning) when it cannot be built."""
    with _lock:
        if "lib" not in _state:
            if os.environ.get("IDOL_RENDER_NO_CPP") == "1":
                _state["lib"], _state["error"] = None, "disabled by IDOL_RENDER_NO_CPP=1"
            else:
                try:
                    _state["lib"], _state["error"] = _load(), None
                except Exception as e:  # noqa: BLE001 - any failure means: use the fallback
                    _state["lib"], _state["error"] = None, f"{type(e).__name__}: {e}"
                    warnings.warn("idol_core.render: C++ rasterizer unavailable "
                                  f"({_state['error']}); using the slower pure-torch path",
                                  RuntimeWarning, stacklevel=3)
        return _state["lib"]


def kernel_error() -> Optional[str]:
    kernel()
    return _state.get("error")

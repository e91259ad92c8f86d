"""Build (once, on first use) and load the C++ rasterizer as a plain shared library.

Why not torch.utils.cpp_extension: it needs ninja and the Python headers, which Blender's
bundled Python may lack. The kernel has a C ABI and takes raw pointers, so a C++ compiler
is all it needs (no libtorch linkage: one build serves every torch version).

Compiler: $IDOL_CXX, else $CXX, else c++ / g++ / clang++ on PATH.
Cache: $IDOL_CACHE_DIR, else $TORCH_EXTENSIONS_DIR/idol_core, else ~/.cache/idol_core;
the file name carries a hash of the source, compiler and flags. Set IDOL_RENDER_NO_CPP=1
to force the pure-torch fallback. Any failure -> one warning, then None (fallback).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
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
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        cmd = [cxx, *FLAGS, *map(str, SOURCES), "-o", tmp]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
        os.replace(tmp, out)  # atomic: concurrent builders are harmless
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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


def _load() -> ctypes.CDLL:
    missing = [str(s) for s in SOURCES + HEADERS if not s.exists()]
    if missing:
        raise FileNotFoundError(f"kernel source missing: {missing}")
    cxx = find_compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set IDOL_CXX or CXX)")
    ver = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=60).stdout
    parts = [s.read_bytes() for s in SOURCES + HEADERS]
    key = hashlib.sha256(b"\0".join([*parts, cxx.encode(), ver.encode(),
                                     " ".join(FLAGS).encode(), platform.machine().encode(),
                                     sys.platform.encode()])).hexdigest()[:16]
    so = cache_dir() / f"idol_rasterize_{key}.so"
    if not so.exists():
        _compile(cxx, so)
        for old in so.parent.glob("idol_rasterize_*.so"):  # stale builds of older sources
            if old != so and time.time() - old.stat().st_mtime > 3600:
                old.unlink(missing_ok=True)
    lib = ctypes.CDLL(str(so))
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

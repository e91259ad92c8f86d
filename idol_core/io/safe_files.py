"""Readers for untrusted JSON, .npy and .npz files that check what a file declares before
anything is parsed or inflated: a JSON file's size and nesting depth; an .npz archive's member
count, the inflated sizes in its zip headers (against its own size: zip bombs) and each member's
.npy header (dtype, shape, byte count) against the caller's limits. Every problem is one
line (SafeFileError, an IdolError and a ValueError)."""
from __future__ import annotations

import json
import math
import re
import zipfile
import zlib
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import IdolError
from ..limits import MAX_JSON_DEPTH, ZIP_BASE_BYTES, ZIP_MAX_MEMBERS, ZIP_MAX_RATIO


class SafeFileError(IdolError, ValueError):
    pass


def _regular_file(path: Path, what: str) -> int:
    try:
        st = path.stat()
    except FileNotFoundError:
        raise SafeFileError(f"{what} not found: {path}") from None
    except OSError as e:
        raise SafeFileError(f"{what} {path}: cannot read ({e.strerror or e})") from None
    if not path.is_file():
        raise SafeFileError(f"{what} {path} is not a file")
    return st.st_size


# ---- JSON --------------------------------------------------------------------------------------

_STRINGS = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)


def json_depth(raw: bytes) -> int:
    """Deepest [ / { nesting of JSON text (strings skipped), without parsing it."""
    b = np.frombuffer(_STRINGS.sub(b'""', raw), np.uint8)
    step = np.zeros(256, np.int8)
    step[ord("[")] = step[ord("{")] = 1
    step[ord("]")] = step[ord("}")] = -1
    d = step[b]
    d = d[d != 0].astype(np.int32)
    return int(np.cumsum(d).max()) if d.size else 0


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"number {text[:20]!r} is out of range")
    return v


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def loads_json(raw: bytes | str, name: str = "JSON", max_depth: int = MAX_JSON_DEPTH, what: str = ""):
    """json.loads with a depth cap, no NaN / Infinity and no out-of-range numbers (1e999).
    Errors read '<what> <name>: ...'."""
    name = f"{what} {name}" if what else name
    if isinstance(raw, str):
        raw = raw.encode("utf-8", "surrogatepass")
    depth = json_depth(raw)
    if depth > max_depth:
        raise SafeFileError(f"{name}: JSON nested {depth} deep, over the cap of {max_depth}")
    try:
        return json.loads(raw.decode("utf-8-sig"), parse_float=_finite_float, parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise SafeFileError(f"{name}: not UTF-8 text (not a JSON file?)") from None
    except RecursionError:
        raise SafeFileError(f"{name}: JSON nested too deeply") from None
    except ValueError as e:  # JSONDecodeError, the number checks, int digits limit
        raise SafeFileError(f"{name}: not valid JSON ({' '.join(str(e).split())[:160]})") from None


def load_json(path: str | Path, max_bytes: int = 64 << 20, what: str = "JSON file",
              max_depth: int = MAX_JSON_DEPTH):
    """A JSON file of at most max_bytes, parsed by loads_json."""
    p = Path(path)
    size = _regular_file(p, what)
    if size > max_bytes:
        raise SafeFileError(f"{what} {p.name} is {size / 2**20:.1f} MB, over the cap of {max_bytes / 2**20:.0f} MB")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise SafeFileError(f"{what} {p}: cannot read ({e.strerror or e})") from None
    return loads_json(raw, p.name, max_depth, what)


# ---- .npy / .npz ---------------------------------------------------------------------------------

Check = Callable[[str, np.dtype, tuple], None]  # (member, dtype, shape) -> raise SafeFileError if unwanted


def _npy_header(fp, name: str, source: str) -> tuple[np.dtype, tuple, bool, int]:
    """(dtype, shape, fortran, data bytes) from an .npy stream positioned at its start."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fp, max_header_size=10000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(fp, max_header_size=10000)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, SyntaxError, TypeError, OverflowError, EOFError) as e:
        raise SafeFileError(f"{source}: {name!r} is not a readable .npy array ({' '.join(str(e).split())[:120]})") from None
    if any(int(d) < 0 for d in shape):
        raise SafeFileError(f"{source}: {name!r} has a negative dimension {shape}")
    nbytes = math.prod(int(d) for d in shape) * dtype.itemsize
    return dtype, tuple(int(d) for d in shape), fortran, nbytes


def _objects(name: str, source: str) -> SafeFileError:
    return SafeFileError(f"{source}: {name!r} holds Python objects (pickle); only plain arrays are read")


def _read_data(fp, dtype: np.dtype, shape: tuple, fortran: bool, nbytes: int, name: str, source: str) -> np.ndarray:
    data = bytearray(nbytes)
    view = memoryview(data)
    got = 0
    while got < nbytes:
        n = fp.readinto(view[got:]) if hasattr(fp, "readinto") else None
        if n is None:
            chunk = fp.read(min(nbytes - got, 1 << 24))
            n = len(chunk)
            view[got:got + n] = chunk
        if not n:
            raise SafeFileError(f"{source}: {name!r} is truncated ({got} of {nbytes} bytes)")
        got += n
    a = np.frombuffer(data, dtype=dtype)
    return a.reshape(shape[::-1]).transpose() if fortran else a.reshape(shape)


def read_npy(path: str | Path, check: Check | None = None, what: str = ".npy file") -> np.ndarray:
    """An .npy file whose header must match its size exactly (no bomb possible) and check()."""
    p = Path(path)
    size = _regular_file(p, what)
    with open(p, "rb") as fp:
        dtype, shape, fortran, nbytes = _npy_header(fp, p.name, p.name)
        if dtype.hasobject:
            raise _objects(p.name, p.name)
        if check is not None:
            check(p.name, dtype, shape)
        if fp.tell() + nbytes != size:
            raise SafeFileError(f"{p.name}: header declares {shape} {dtype} ({nbytes} bytes) but the file holds "
                                f"{size - fp.tell()} bytes of data")
        return _read_data(fp, dtype, shape, fortran, nbytes, p.name, p.name)


def read_npz(path: str | Path, check: Check | None = None, what: str = ".npz file",
             max_bytes: int | None = None, keys: set[str] | None = None,
             on_object: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an .npz archive (member names without '.npy'). Before inflating anything:
    at most ZIP_MAX_MEMBERS members, inflated sizes in the zip headers at most max_bytes
    (default ZIP_BASE_BYTES + ZIP_MAX_RATIO x the file size), each .npy header consistent with
    its member's size and accepted by check(). keys: read only these (others are skipped).
    A member holding Python objects is an error, or skipped after on_object(name) when given."""
    p = Path(path)
    size = _regular_file(p, what)
    limit = ZIP_BASE_BYTES + ZIP_MAX_RATIO * size if max_bytes is None else max_bytes
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise SafeFileError(f"{p.name}: not a readable .npz archive ({what}: {' '.join(str(e).split())[:120]})") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > ZIP_MAX_MEMBERS:
            raise SafeFileError(f"{p.name}: {len(infos)} archive members, over the cap of {ZIP_MAX_MEMBERS}")
        total = sum(i.file_size for i in infos)
        if total > limit:
            raise SafeFileError(f"{p.name}: inflates to {total / 2**20:.0f} MB, over the cap of {limit / 2**20:.0f} MB "
                                f"for a {size / 2**20:.1f} MB file (a zip bomb?)")
        out: dict[str, np.ndarray] = {}
        try:
            for info in infos:
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if keys is not None and name not in keys:
                    continue
                if info.is_dir() or name in out:
                    raise SafeFileError(f"{p.name}: unexpected archive member {info.filename!r}")
                with zf.open(info) as fp:
                    dtype, shape, fortran, nbytes = _npy_header(fp, name, p.name)
                    if dtype.hasobject:
                        if on_object is None:
                            raise _objects(name, p.name)
                        on_object(name)
                        continue
                    if check is not None:
                        check(name, dtype, shape)
                    if fp.tell() + nbytes != info.file_size:
                        raise SafeFileError(f"{p.name}: {name!r} declares {shape} {dtype} ({nbytes} bytes) in a "
                                            f"{info.file_size}-byte member")
                    out[name] = _read_data(fp, dtype, shape, fortran, nbytes, name, p.name)
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, NotImplementedError, RuntimeError) as e:
            raise SafeFileError(f"{p.name}: corrupt {what} ({' '.join(str(e).split())[:120]})") from None
    return out


def limit_shapes(max_elements: int, dtype_kinds: str = "fiub") -> Check:
    """A check(): numeric dtypes of the given kinds and at most max_elements per array."""

    def check(name: str, dtype: np.dtype, shape: tuple) -> None:
        if dtype.kind not in dtype_kinds:
            raise SafeFileError(f"{name!r} has dtype {dtype}, expected a numeric array")
        n = math.prod(shape)
        if n > max_elements:
            raise SafeFileError(f"{name!r} has {n:,} values {list(shape)}, over the cap of {max_elements:,}")

    return check

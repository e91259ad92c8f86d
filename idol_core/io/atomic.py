"""Atomic file writes: write to a temp file in the same folder, then rename, so a crash or
an error never leaves a half-written file behind. The one writer of the project (files,
checkpoints, the training state). Every write is durable by default: the file is fsynced
before the rename and its folder after it, so a power cut leaves the old file or the new one
(a few ms per file: benchmarks/bench_fsync.py); and atomic output folders (below), whose files
and folders are fsynced the same way around the swap."""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Callable, Iterator

from ..errors import IdolError


def fsync_dir(path: str | Path) -> None:
    """Make renames inside a folder durable (a no-op where the filesystem refuses)."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover - some filesystems refuse directory fsync
        pass


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def fsync_tree(root: str | Path) -> None:
    """fsync every file and folder under `root` (bottom-up), then `root` itself: what a staged
    output folder holds is on disk before the rename that publishes it."""
    for folder, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            p = os.path.join(folder, name)
            if not os.path.islink(p):
                _fsync_file(Path(p))
        fsync_dir(folder)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None, durable: bool = True) -> Iterator[Path]:
    """Yields a temporary path next to `path`; renames it onto `path` if the block succeeds.
    The temporary file is created with the process umask's normal permissions (os.open 0o666)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}{suffix or path.suffix or '.tmp'}")
    os.close(os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp_path
        if durable:
            _fsync_file(tmp_path)
        os.replace(tmp_path, path)
        if durable:
            fsync_dir(path.parent)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_atomic(path: str | Path, write: Callable[[Path], object], durable: bool = True) -> Path:
    """write(tmp_path) fills a temporary file that then replaces `path` (e.g. safetensors' save_file)."""
    with atomic_path(path, durable=durable) as tmp:
        write(tmp)
    return Path(path)


def write_bytes_atomic(path: str | Path, data: bytes, durable: bool = True) -> None:
    with atomic_path(path, durable=durable) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str, durable: bool = True) -> None:
    write_bytes_atomic(path, text.encode("utf-8"), durable)


# ---- output folders: the old result or the new one, never a mix ------------------------------
#
# A command that writes a folder of results (reconstruct, animate) checks the folder before it
# computes anything (check_output_dir), then writes the whole result into a hidden staging
# folder beside it and switches the two with ONE rename (atomic_dir): on Linux renameat2
# RENAME_EXCHANGE (macOS renamex_np RENAME_SWAP) swaps the old folder and the new one in one
# step; elsewhere the old one is renamed aside first and a later run puts it back if the process
# died between the two renames. Staging folders of dead processes are removed by the next run.

STAGE_TAG = ".idol-stage-"
OLD_TAG = ".idol-old-"
FAULT_ENV = "IDOL_TEST_KILL_AT"  # tests only: SIGKILL this process at a named commit point


class OutputDirError(IdolError, ValueError):
    """The output folder cannot be used (one line)."""


def _fault(point: str) -> None:
    if os.environ.get(FAULT_ENV) == point:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def _pid_alive(pid: int, path: Path | None = None) -> bool:
    """Whether the process that made a staging folder may still be writing it."""
    if os.name == "nt":  # os.kill(pid, 0) would terminate it there: go by age instead
        try:
            import time

            return path is not None and time.time() - os.stat(path).st_mtime < 24 * 3600
        except OSError:
            return False
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _aside_names(out: Path, tag: str) -> list[tuple[Path, int]]:
    """(path, pid) of the hidden staging / set-aside folders of `out` ('.<name><tag><pid>-<rand>')."""
    found = []
    prefix = f".{out.name}{tag}"
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return []
    for p in entries:
        if p.name.startswith(prefix):
            pid = p.name[len(prefix):].split("-", 1)[0]
            found.append((p, int(pid) if pid.isdigit() else -1))
    return found


def clean_stale(out: str | Path) -> None:
    """Remove staging folders of `out` left by dead processes; if `out` is missing and a dead
    process had set the previous result aside (no-exchange fallback), put it back."""
    out = Path(out)
    for p, pid in _aside_names(out, OLD_TAG):
        if _pid_alive(pid, p) and pid != os.getpid():
            continue
        if not os.path.lexists(out):
            try:
                os.rename(p, out)  # the previous complete result, back in place
                continue
            except OSError:
                pass
        shutil.rmtree(p, ignore_errors=True)
    for p, pid in _aside_names(out, STAGE_TAG):
        if not _pid_alive(pid, p) or pid == os.getpid():
            shutil.rmtree(p, ignore_errors=True)


def _is_debris(name: str) -> bool:
    return name.startswith(".") and (STAGE_TAG in name or OLD_TAG in name)


def _nearest_existing(path: Path) -> Path:
    """The path itself or its nearest ancestor that exists (a file, when path lies under one)."""
    p = Path(os.path.abspath(path))
    while True:
        try:
            os.lstat(p)
            return p
        except (FileNotFoundError, NotADirectoryError):
            if p.parent == p:
                return p
            p = p.parent
        except OSError as e:  # e.g. a folder on the way that we may not enter
            raise OutputDirError(f"{path}: cannot access {p} ({e.strerror or e})") from None


def check_output_dir(out: str | Path, owned: Callable[[str], bool], need_bytes: int = 0,
                     what: str = "output folder") -> Path:
    """Checks `out` before any work: not a file, not under a file, writable (a probe folder is
    made and removed), at least need_bytes free, and, when it exists, holding nothing but an
    earlier result (names for which owned(name) is true), since the whole folder is replaced.
    Cleans stale staging folders. Raises OutputDirError with one line; returns out."""
    out = Path(out)
    if str(out).strip() == "":
        raise OutputDirError(f"{what}: empty path")
    base = _nearest_existing(out)
    if base != out and not base.is_dir():
        raise OutputDirError(f"{what} {out} lies under {base}, which is a file, not a folder")
    if os.path.lexists(out):
        if out.is_symlink() or not out.is_dir():
            raise OutputDirError(f"{what} {out} exists and is not a folder; give a folder path")
        clean_stale(out)
        try:
            names = [p.name for p in out.iterdir()]
        except OSError as e:
            raise OutputDirError(f"{what} {out} cannot be read ({e.strerror or e})") from None
        foreign = sorted(n for n in names if not owned(n) and not _is_debris(n))
        if foreign:
            raise OutputDirError(f"{what} {out} holds files that are not an earlier result (e.g. {foreign[0]!r}); "
                                 "it would be replaced as a whole: give an empty or new folder")
        parent = out.parent
    else:
        parent = base
        clean_stale(out)
    try:
        probe = Path(tempfile.mkdtemp(prefix=f".{out.name}{STAGE_TAG}{os.getpid()}-", dir=parent))
        probe.rmdir()
    except OSError as e:
        raise OutputDirError(f"{what} {out}: cannot write in {parent} ({e.strerror or e})") from None
    if need_bytes > 0:
        free = shutil.disk_usage(parent).free
        if free < need_bytes:
            raise OutputDirError(f"{what} {out}: {free / 2**20:.0f} MB free on its disk, about "
                                 f"{need_bytes / 2**20:.0f} MB needed")
    return out


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths; False where the platform / filesystem cannot."""
    if os.environ.get("IDOL_ATOMIC_NO_EXCHANGE") == "1":  # tests: the portable fallback
        return False
    import ctypes
    import errno
    import sys

    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return False
    fa, fb = os.fsencode(str(a)), os.fsencode(str(b))
    if sys.platform.startswith("linux"):
        fn = getattr(libc, "renameat2", None)
        if fn is not None:
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
            rc = fn(-100, fa, -100, fb, 2)  # AT_FDCWD, RENAME_EXCHANGE
        else:
            import platform

            nr = {"x86_64": 316, "aarch64": 276}.get(platform.machine())
            if nr is None:
                return False
            rc = libc.syscall(nr, -100, fa, -100, fb, 2)
    elif sys.platform == "darwin":
        fn = getattr(libc, "renamex_np", None)
        if fn is None:
            return False
        fn.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
        rc = fn(fa, fb, 0x2)  # RENAME_SWAP
    else:
        return False
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM):
        return False  # this filesystem cannot exchange: the fallback
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def _usual_dir_mode(parent: Path) -> int:
    """The mode a plain mkdir gets here (0777 less the umask), read from a probe folder: the
    process umask is never changed (other threads, e.g. Blender's, may be creating files)."""
    probe = Path(tempfile.mkdtemp(prefix=".idol-mode-probe-", dir=parent))
    try:
        inner = probe / "d"
        os.mkdir(inner, 0o777)
        return os.stat(inner).st_mode & 0o777
    finally:
        shutil.rmtree(probe, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(out: str | Path, owned: Callable[[str], bool], what: str = "output folder") -> Iterator[Path]:
    """Yields an empty staging folder beside `out`; when the block succeeds, the staging folder
    becomes `out` in one rename (the previous `out`, if any, is removed afterwards). On an error
    or a kill nothing of the new result is visible in `out`. Always durable: the staged files and
    folder are fsynced before the rename, the parent folder after it."""
    out = Path(out)
    check_output_dir(out, owned, what=what)  # again: the folder may have changed during the work
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}{STAGE_TAG}{os.getpid()}-", dir=out.parent))
    try:
        mode = (os.stat(out).st_mode & 0o7777) if out.is_dir() else _usual_dir_mode(out.parent)
        os.chmod(stage, mode)  # mkdtemp makes 0700: keep the old folder's, or the usual, permissions
        yield stage
        fsync_tree(stage)  # the new result is on disk before it is published
        _fault("staged")
        if out.is_dir():
            if _exchange(stage, out):  # stage now holds the old result
                _fault("swapped")
            else:
                aside = Path(tempfile.mkdtemp(prefix=f".{out.name}{OLD_TAG}{os.getpid()}-", dir=out.parent))
                os.rmdir(aside)
                os.rename(out, aside)
                _fault("aside")
                os.rename(stage, out)
                stage = aside
                _fault("swapped")
            fsync_dir(out.parent)  # the swap itself survives a power cut
            _remove_tree(stage)
        else:
            os.rename(stage, out)
        fsync_dir(out.parent)
    finally:
        if os.path.lexists(stage):
            shutil.rmtree(stage, ignore_errors=True)


def _remove_tree(path: Path) -> None:
    for i, p in enumerate(sorted(path.iterdir())):
        if i == 1:
            _fault("cleaning")  # tests: killed with the old result half removed
        shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    path.rmdir()


def check_output_file(path: str | Path, what: str = "output file") -> Path:
    """Checks a single output file before any work: not a folder, not under a file, its folder
    writable (a probe file is made and removed). Raises OutputDirError with one line."""
    path = Path(path)
    if str(path).strip() == "" or path.name in ("", ".", ".."):
        raise OutputDirError(f"{what}: {str(path)!r} is not a file name")
    if path.is_dir():
        raise OutputDirError(f"{what} {path} is a folder; give a file name")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise OutputDirError(f"{what} {path} lies under {base}, which is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputDirError(f"{what} {path}: cannot write in {base} ({e.strerror or e})") from None
    return path

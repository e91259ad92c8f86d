"""Atomic file writes: write to a temp file in the same folder, then rename, so a crash or
an error never leaves a half-written file behind. The one writer of the project (files,
checkpoints, the training state); `durable=True` also fsyncs the file and the folder, so the
rename survives a power cut (checkpoints)."""
from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path
from typing import Callable, Iterator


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


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None, durable: bool = False) -> Iterator[Path]:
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


def write_atomic(path: str | Path, write: Callable[[Path], object], durable: bool = False) -> Path:
    """write(tmp_path) fills a temporary file that then replaces `path` (e.g. safetensors' save_file)."""
    with atomic_path(path, durable=durable) as tmp:
        write(tmp)
    return Path(path)


def write_bytes_atomic(path: str | Path, data: bytes, durable: bool = False) -> None:
    with atomic_path(path, durable=durable) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str, durable: bool = False) -> None:
    write_bytes_atomic(path, text.encode("utf-8"), durable)

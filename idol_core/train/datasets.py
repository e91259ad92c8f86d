"""Open a training/eval dataset as a list of SubjectRecords.

- a folder: the runner's dataset or the authors' HuGe100K layout, read with idol_core.data;
- "synthetic:N[:WxH[:SEED]]": N subjects of the stand-in (train/synthetic.py), made in memory.

Split (IDOL-FACTS): the last 50 subjects are the test set, the 10 before them validation; with
fewer than 200 subjects: the last 15 % (>= 1) test, the 5 % before them (>= 1 from 10 subjects)
validation. A dataset that stores its own split is read with it.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Sequence

from ..errors import IdolError
from .records import SubjectRecord


class DatasetError(IdolError):
    pass


def split_ranges(n: int) -> dict[str, range]:
    if n >= 200:
        test, val = 50, 10
    else:
        test = max(1, round(0.15 * n)) if n >= 2 else 0
        val = max(1, round(0.05 * n)) if n >= 10 else 0
    return {"train": range(0, n - test - val), "val": range(n - test - val, n - test), "test": range(n - test, n),
            "all": range(0, n)}


def select_split(records: Sequence[SubjectRecord], split: str, max_subjects: int = 0) -> list[SubjectRecord]:
    out = [records[i] for i in split_ranges(len(records))[split]]
    return out[:max_subjects] if max_subjects > 0 else out


def parse_synthetic(spec: str) -> tuple[int, int, int, int]:
    """'synthetic:N[:WxH[:SEED]]' -> (N, W, H, seed)."""
    parts = spec.split(":")
    try:
        n = int(parts[1])
        w, h = (int(v) for v in parts[2].lower().split("x")) if len(parts) > 2 else (160, 224)
        seed = int(parts[3]) if len(parts) > 3 else 0
    except (IndexError, ValueError):
        raise DatasetError(f"bad synthetic dataset spec {spec!r}; expected synthetic:N[:WxH[:SEED]]") from None
    from ..limits import MAX_DATA_SIDE, MAX_SYNTHETIC_SUBJECTS, MIN_DATA_SIDE

    if not 1 <= n <= MAX_SYNTHETIC_SUBJECTS:
        raise DatasetError(f"synthetic dataset {spec!r}: N must be in [1, {MAX_SYNTHETIC_SUBJECTS}], got {n}")
    if not (MIN_DATA_SIDE <= w <= MAX_DATA_SIDE and MIN_DATA_SIDE <= h <= MAX_DATA_SIDE):
        raise DatasetError(f"synthetic dataset {spec!r}: image sides must be in [{MIN_DATA_SIDE}, {MAX_DATA_SIDE}], "
                           f"got {w}x{h}")
    if not 0 <= seed < 2 ** 32:
        raise DatasetError(f"synthetic dataset {spec!r}: the seed must be in [0, 2^32-1], got {seed}")
    return n, w, h, seed


@lru_cache(maxsize=4)
def _synthetic(n: int, w: int, h: int, seed: int, body_name: str) -> tuple[SubjectRecord, ...]:
    from ..body import load_body
    from .synthetic import make_subject

    body = load_body(body_name)
    return tuple(make_subject(body, i, w, h, seed=seed, num_points=max(4000, w * h // 3)) for i in range(n))


def open_dataset(root: str, split: str = "train", max_subjects: int = 0, body: str = "free",
                 cache_views: bool = True) -> list[SubjectRecord]:
    """All subjects of `split` as SubjectRecords (views decoded lazily for folders)."""
    if not root:
        raise DatasetError("no dataset given (data.root / --data)")
    if root.startswith("synthetic:"):
        n, w, h, seed = parse_synthetic(root)
        return select_split(_synthetic(n, w, h, seed, body), split, max_subjects)
    path = Path(root)
    if not path.exists():
        raise DatasetError(f"dataset folder not found: {path}")
    from .data_adapter import open_folder

    return open_folder(path, split, max_subjects, cache_views)

"""Dataset folders (the runner's layout or the authors' HuGe100K) -> SubjectRecords, through
the readers of idol_core.data.huge100k (split as stored there).

A global scale s != 1 in the parameters (HuGe100K's smpl_params[0]) is folded into the
cameras: world = s * LBS(x) + t seen by [R | c] projects like LBS(x) seen by [R | (R t + c) / s],
so the body is posed without scale and translation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..render import Camera
from .records import SubjectRecord


class _LazyViews:
    """view index -> [H, W, 3] (uint8 in memory when `cache`)."""

    def __init__(self, rec, cache: bool) -> None:
        self.rec, self.cache, self.store = rec, cache, {}

    def __call__(self, i: int) -> np.ndarray:
        from ..data.huge100k import read_views

        if i in self.store:
            return self.store[i]
        v = read_views(self.rec, [i])[0]
        if self.cache:
            v = (np.clip(v, 0, 1) * 255 + 0.5).astype(np.uint8)
            self.store[i] = v
        return v


def record_from_reader(rec, cache_views: bool = False) -> SubjectRecord:
    """One idol_core.data.huge100k.SubjectRecord -> our SubjectRecord."""
    from ..body.params import full_pose_from_params
    from ..data.huge100k import read_params, read_views

    p = read_params(rec)
    w2c = np.asarray(p["cameras"], np.float64).reshape(-1, 4, 4).copy()
    k = np.asarray(p["intrinsics"], np.float64).reshape(len(w2c), -1)
    s = float(np.asarray(p.get("scale", [1.0])).reshape(-1)[0])
    t = np.asarray(p.get("transl", np.zeros(3)), np.float64).reshape(3)
    if abs(s - 1.0) > 1e-9 and s > 0:
        w2c[:, :3, 3] = (np.einsum("vij,j->vi", w2c[:, :3, :3], t) + w2c[:, :3, 3]) / s
        t = np.zeros(3)
    first = read_views(rec, [0])[0]
    h, w = first.shape[:2]
    cams = [Camera(torch.tensor([[ki[0], 0.0, ki[2]], [0.0, ki[1], ki[3]], [0.0, 0.0, 1.0]], dtype=torch.float64),
                   torch.as_tensor(m), w, h) for ki, m in zip(k, w2c)]
    views = _LazyViews(rec, cache_views)
    if cache_views:
        views.store[0] = (np.clip(first, 0, 1) * 255 + 0.5).astype(np.uint8)
    return SubjectRecord(name=rec.name, views=views, cameras=cams,
                         betas=np.asarray(p["betas"], np.float32).reshape(-1),
                         full_pose=full_pose_from_params(p).astype(np.float32), transl=t.astype(np.float32),
                         front_view=int(rec.meta.get("front_view", 0)))


def open_folder(root: Path, split: str = "train", max_subjects: int = 0, cache_views: bool = False) -> list[SubjectRecord]:
    from ..data.huge100k import list_subjects

    recs = [r for r in list_subjects(root) if split == "all" or r.split == split]
    if max_subjects > 0:
        recs = recs[:max_subjects]
    return [record_from_reader(r, cache_views) for r in recs]

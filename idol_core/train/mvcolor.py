"""Multi-view colour targets for an auxiliary, optional loss: every surface point of the body
coloured from ALL views of a subject that see it (the baseline's visibility rule,
avatar.baseline.visible_points, per view; colours averaged with the facing cosine as weight;
never-seen points copy their nearest seen neighbour on the canonical body).

This is a denser, direct form of the same multi-view supervision the rendering loss uses
(works for any multi-view dataset, HuGe100K included). The paper's objective does not have it;
`LossConfig.mv_color` (default 0) switches it on, `mv_color_until` ends it (a warm-up
curriculum: the network learns where each UV texel is in the input image, then the paper's
loss alone takes over).
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..avatar.baseline import bilinear, visible_points
from ..avatar.photo import posed_surface
from ..body.model import BodyModelData
from ..body.sampling import SurfaceSamples
from .records import SubjectRecord


def multiview_colors(body: BodyModelData, samples: SurfaceSamples, rec: SubjectRecord,
                     views: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """-> colours [N, 3] in [0, 1] and the number of views that saw each point [N]."""
    from .records import known_fit, person_mask

    fit = known_fit(rec)
    posed, normals = posed_surface(body, samples, fit)
    acc = np.zeros((len(posed), 3))
    wsum = np.zeros(len(posed))
    seen = np.zeros(len(posed), np.int64)
    for v in (range(rec.num_views) if views is None else views):
        img = rec.view(v)
        cam = rec.cameras[v]
        k, w2c = cam.K.double().numpy(), cam.world_to_camera.double().numpy()
        vis, xy = visible_points(posed, normals, k, w2c, person_mask(img))
        if not vis.any():
            continue
        cam_pts = posed[vis] @ w2c[:3, :3].T + w2c[:3, 3]
        view_dir = -cam_pts / np.linalg.norm(cam_pts, axis=1, keepdims=True)
        cos = np.clip((normals[vis] @ w2c[:3, :3].T * view_dir).sum(1), 0, 1)
        acc[vis] += cos[:, None] * bilinear(img, xy[vis])
        wsum[vis] += cos
        seen[vis] += 1
    out = np.full((len(posed), 3), 0.5)
    ok = wsum > 1e-6
    out[ok] = acc[ok] / wsum[ok, None]
    if ok.any() and (~ok).any():
        canon = samples.points(body.v_template, body.faces)
        _, nn = cKDTree(canon[ok]).query(canon[~ok])
        out[~ok] = out[ok][nn]
    return np.clip(out, 0, 1).astype(np.float32), seen


class MultiViewTargets:
    """Per-subject cache of multi-view colours at a template's samples (computed on first use)."""

    def __init__(self, body: BodyModelData, samples: SurfaceSamples) -> None:
        self.body, self.samples, self.cache = body, samples, {}

    def __call__(self, recs: list[SubjectRecord]) -> torch.Tensor:
        """-> [B, N, 3] targets for the batch's subjects."""
        out = []
        for r in recs:
            if r.name not in self.cache:
                self.cache[r.name] = torch.from_numpy(multiview_colors(self.body, self.samples, r)[0])
            out.append(self.cache[r.name])
        return torch.stack(out)

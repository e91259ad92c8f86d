"""A cheap interpenetration term: spheres along the limbs and the torso, found once on the
body's rest template, carried rigidly by their bone; pairs that must not overlap (arms vs
torso, left leg vs right leg, arms vs legs) pay the squared overlap depth.

Radii are the limb's own thickness (the median distance of the bone's vertices from the bone
axis) times `shrink` < 1, so that touching (an arm against the side, thighs together) costs
nothing; only a limb passing through the body does. Pairs that already overlap at rest
(armpit, crotch) are left out. 52 spheres, ~600 pairs: ~0.3 ms a call on one CPU core.
Hands, feet and the head have no spheres.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..body import joints as J
from ..body.model import BodyModelData

# bone (joint name -> child joint name), spheres along it, group
_LIMBS = [(f"{s}_{a}", f"{s}_{b}", n, f"{s}_{g}") for s in ("left", "right") for a, b, n, g in (
    ("shoulder", "elbow", 3, "arm"), ("elbow", "wrist", 3, "arm"), ("hip", "knee", 4, "leg"), ("knee", "ankle", 4, "leg"))]
_TORSO = [("pelvis", "spine1", 2), ("spine1", "spine2", 2), ("spine2", "spine3", 2), ("spine3", "neck", 2)]
# groups that must not overlap
_PAIRS = [("left_arm", "torso"), ("right_arm", "torso"), ("left_leg", "right_leg"), ("left_arm", "left_leg"),
          ("left_arm", "right_leg"), ("right_arm", "left_leg"), ("right_arm", "right_leg"), ("left_arm", "right_arm")]


class SphereProxies:
    def __init__(self, body: BodyModelData, shrink: float = 0.8):
        v = np.asarray(body.v_template, np.float64)
        jr = np.asarray(body.j_regressor, np.float64) @ v
        owner = np.asarray(body.lbs_weights).argmax(1)
        ix = J.JOINT_INDEX
        centres, radii, group, spec = [], [], [], []  # spec: (joint a, child b, t along a->b, lateral x)

        def add(a: str, b: str, n: int, g: str):
            pa, pb = jr[ix[a]], jr[ix[b]]
            axis = pb - pa
            length = max(np.linalg.norm(axis), 1e-6)
            u = axis / length
            own = v[owner == ix[a]]
            if len(own) == 0:
                return
            rel = own - pa
            along = rel @ u
            perp = np.linalg.norm(rel - along[:, None] * u, axis=1)
            for k in range(n):
                t = (k + 0.5) / n
                sel = np.abs(along - t * length) < 0.5 * length / n
                r = float(np.median(perp[sel])) if sel.sum() >= 8 else float(np.median(perp))
                centres.append(pa + t * axis)
                radii.append(shrink * r)
                spec.append((ix[a], ix[b], t, 0.0))
                group.append(g)

        for a, b, n, g in _LIMBS:
            add(a, b, n, g)
        # the torso is wider than deep: a row of three spheres of the torso's depth per level
        for a, b, n in _TORSO:
            pa, pb = jr[ix[a]], jr[ix[b]]
            own = v[owner == ix[a]]
            if len(own) == 0:
                continue
            for k in range(n):
                t = (k + 0.5) / n
                c = pa + t * (pb - pa)
                band = own[np.abs(own[:, 1] - c[1]) < 0.04]
                band = band if len(band) >= 8 else own
                half_depth = 0.5 * (np.percentile(band[:, 2], 95) - np.percentile(band[:, 2], 5))
                half_width = 0.5 * (np.percentile(band[:, 0], 95) - np.percentile(band[:, 0], 5))
                r = shrink * half_depth
                off = max(half_width - half_depth, 0.0)
                for dx in (-off, 0.0, off):
                    centres.append(c + np.array([dx, 0.0, 0.0]))
                    radii.append(r)
                    spec.append((ix[a], ix[b], t, dx))
                    group.append("torso")
        c = np.array(centres)
        self.radius = torch.tensor(radii, dtype=torch.float32)  # [S]
        self.ja = torch.tensor([q[0] for q in spec], dtype=torch.long)
        self.jb = torch.tensor([q[1] for q in spec], dtype=torch.long)
        self.t = torch.tensor([q[2] for q in spec], dtype=torch.float32)[:, None]
        self.lateral = torch.tensor([[q[3], 0.0, 0.0] for q in spec], dtype=torch.float32)
        g = np.array(group)
        pairs_a, pairs_b = [], []
        rest_r = np.array(radii)
        for ga, gb in _PAIRS:
            ia, ib = np.nonzero(g == ga)[0], np.nonzero(g == gb)[0]
            for i in ia:
                for j in ib:
                    # pairs already overlapping at rest (armpit, crotch) are neighbours, not collisions
                    if np.linalg.norm(c[i] - c[j]) > rest_r[i] + rest_r[j]:
                        pairs_a.append(i)
                        pairs_b.append(j)
        self.pair_a = torch.tensor(pairs_a, dtype=torch.long)
        self.pair_b = torch.tensor(pairs_b, dtype=torch.long)

    def centres(self, rw: Tensor, pj: Tensor) -> Tensor:
        """World centres [(K,) S, 3] for world rotations rw [(K,) J, 3, 3] and posed joints pj [(K,) J, 3]:
        on the segment between the posed joints (exact for any shape), torso rows offset
        sideways in the bone's frame."""
        return ((1.0 - self.t) * pj[..., self.ja, :] + self.t * pj[..., self.jb, :]
                + (rw[..., self.ja, :, :] @ self.lateral[..., None])[..., 0])

    def penetration(self, rw: Tensor, pj: Tensor) -> Tensor:
        """Sum over forbidden pairs of the squared overlap depth (m^2): [] or [K] for a batch."""
        c = self.centres(rw, pj)
        d = (c[..., self.pair_a, :] - c[..., self.pair_b, :]).norm(dim=-1)
        overlap = torch.relu(self.radius[self.pair_a] + self.radius[self.pair_b] - d)
        return (overlap ** 2).sum(-1)

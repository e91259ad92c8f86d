#!/usr/bin/env python
"""Build the embedded free body model (idol_core/assets/free_body.npz) from the `anny` package.

    ANNY_CACHE_DIR=~/.cache/anny python scripts/build_free_body.py      (or: make free-body)

Needs anny==0.6.2 (Apache-2.0 code, MakeHuman/MPFB2 CC0 assets). The first anny model build
takes ~3 minutes and is cached in ANNY_CACHE_DIR. The output is deterministic for a given
anny version, seed and sample count. What it does (details in docs/BODY.md):

1. Loads anny's MakeHuman mesh ("anny-notongue" topology: the MakeHuman base mesh, eyes kept,
   tongue and helper geometry removed, triangulated with matching UV faces) with the full
   163-bone MakeHuman default skeleton and anny's default skinning weights.
2. Converts anny's Blender frame (z up, facing -y) to the SMPL-X frame (y up, facing +z,
   +x = body's left).
3. Re-poses anny's rest A-pose into a T-pose with anny's own 163-bone skinning: arms along
   +-x, palms down, fingers straight and flat, thumbs forward-outward as in SMPL-X's flat
   hand, legs a little closer; the twist of the upper arm / forearm is spread over anny's two
   twist bones.
4. Merges anny's bone weights onto the 55 SMPL-X joints (each bone goes to the SMPL-X joint
   of its nearest mapped ancestor) and places the SMPL-X joints at the heads of the mapped
   anny bones (left_foot: mean of the toe bases).
5. Samples anny's phenotype and (left/right-symmetrised) local-change parameters uniformly
   over a box (adult ages, a realistic height range, shape-only local changes at half range,
   leaving out those anny's skeleton does not follow), T-poses every sample with its own
   skeleton, centres it on its pelvis joint, and runs a PCA:
   v_template = sample mean, shapedirs = principal components scaled to one standard
   deviation per unit coefficient.
6. Fits a sparse non-negative joint regressor (rows sum to 1) on the samples so that the
   joints follow the shape; reports its error on held-out samples.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core.body import joints as J  # noqa: E402
from idol_core.conventions import BLENDER_TO_SMPLX  # noqa: E402

ASSET = ROOT / "idol_core" / "assets" / "free_body.npz"
LICENSE_FILE = ROOT / "idol_core" / "assets" / "FREE_BODY_LICENSE.md"

ANNY_VERSION_EXPECTED = "0.6.2"
ANNY_RIG = "makehuman"  # full MakeHuman default skeleton (163 bones, jaw + eyes + fingers + toes)
ANNY_TOPOLOGY = "anny-notongue"

# Rest pelvis joint of the zero-shape template: close to where the SMPL-X neutral template has
# its pelvis joint, so SMPL-X translations (transl) place both bodies alike.
PELVIS_REST = np.array([0.0, -0.35, 0.0])
# Fraction of the arm's lift (A-pose -> T-pose) taken by anny's shoulder01 bone (the rest by
# the upper arm): a little shoulder shrug avoids LBS collapse at the deltoid.
SHOULDER_LIFT_SHARE = 0.3
# Angle of each leg (hip -> ankle) from the vertical in the T-pose; MakeHuman's rest stance is
# ~6 degrees, SMPL-X's ~1-2. The feet stay flat.
LEG_ABDUCTION_DEG = 3.0
# Phenotype box sampled uniformly (anny's range is [0, 1] for all). Age: anny's "young" (2/3)
# to "old" (1) anchors, i.e. adults (~16 y and up). Height: anny's full range spans
# 1.36-2.45 m (male) / 1.22-2.31 m (female); [0.2, 0.6] gives ~1.57-2.0 m / 1.44-1.88 m and
# contains anny's WHO-calibrated adult height distribution (Beta(16.5, 25.7): 0.39 +- 0.075).
PHENOTYPE_RANGES = {"age": (2.0 / 3.0, 1.0), "height": (0.2, 0.6)}
# Local changes sampled: anny's "local change" targets that change the body's shape (scale,
# length, girth, fat, muscle, ...). Not sampled: translations / rotations of body parts
# ("-trans-", "-rot-", "angle"; anny's skeleton does not follow most of them, e.g.
# torso-trans-up moves the torso skin but not the spine joints) and genital / nipple detail.
EXCLUDED_LOCAL_CHANGES = ("nipple", "bulge", "-trans-", "-rot-", "angle")
# Range of each sampled local change (anny allows [-1, 1]; the full range over ~140 changes at
# once gives caricatures whose variance exceeds the phenotypes').
LOCAL_CHANGE_RANGE = (-0.5, 0.5)
# A local change is also left out when anny's skeleton does not follow the skin it moves: at
# +-1 its joints drift more than this from where a phenotype-fitted joint regressor puts them.
LOCAL_CHANGE_MAX_JOINT_DRIFT_MM = 10.0
PHENOTYPE_ONLY_SAMPLES = 400

# SMPL-X joint -> anny bone whose head is the joint and whose subtree (down to the next mapped
# bone) is that joint's skin. Unmapped bones go to their nearest mapped ancestor.
_SIDE = {"left": "L", "right": "R"}
_FINGERS = {"thumb": 1, "index": 2, "middle": 3, "ring": 4, "pinky": 5}


def joint_to_bone() -> dict[str, str]:
    m = {
        "pelvis": "spine05",  # head of spine05 = tail of anny's root bone = the hip centre
        "spine1": "spine03",
        "spine2": "spine02",
        "spine3": "spine01",
        "neck": "neck01",
        "head": "head",
        "jaw": "jaw",
        "left_eye_smplhf": "eye.L",
        "right_eye_smplhf": "eye.R",
    }
    for side, s in _SIDE.items():
        m.update({
            f"{side}_hip": f"upperleg01.{s}",
            f"{side}_knee": f"lowerleg01.{s}",
            f"{side}_ankle": f"foot.{s}",
            f"{side}_foot": f"toe3-1.{s}",  # weights: all toes; position: mean of the toe bases
            f"{side}_collar": f"clavicle.{s}",
            f"{side}_shoulder": f"upperarm01.{s}",
            f"{side}_elbow": f"lowerarm01.{s}",
            f"{side}_wrist": f"wrist.{s}",
        })
        for finger, n in _FINGERS.items():
            for k in (1, 2, 3):
                m[f"{side}_{finger}{k}"] = f"finger{n}-{k}.{s}"
    assert set(m) == set(J.JOINT_NAMES), set(J.JOINT_NAMES) ^ set(m)
    return m


# ----------------------------------------------------------------------------- anny access


def load_anny():
    import anny

    if anny.__version__ != ANNY_VERSION_EXPECTED:
        print(f"warning: built for anny {ANNY_VERSION_EXPECTED}, found {anny.__version__}", file=sys.stderr)
    model = anny.Anny(
        rig=ANNY_RIG,
        topology=ANNY_TOPOLOGY,
        local_changes="all",
        phenotypes="all",
        phenotype_blendshapes="original",
        skinning_method="lbs",
        extrapolate_phenotypes=False,
    )
    return model.to(torch.float64), anny.__version__


def local_change_groups(labels: list[str]) -> list[list[int]]:
    """Local-change parameters grouped so that l-X and r-X share one value (symmetric bodies)."""
    index = {name: i for i, name in enumerate(labels)}
    groups, seen = [], set()
    for name in labels:
        if name in seen or any(x in "-" + name + "-" for x in EXCLUDED_LOCAL_CHANGES):
            continue
        group = [name]
        if name.startswith("l-") and "r-" + name[2:] in index:
            group.append("r-" + name[2:])
        elif name.startswith("r-") and "l-" + name[2:] in index:
            group.append("l-" + name[2:])
        seen.update(group)
        groups.append([index[g] for g in group])
    return groups


def sample_parameters(model, n: int, seed: int, groups: list[list[int]] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """n phenotype [n, P] and local-change [n, L] vectors, uniform over the sampled box
    (local changes: the given groups, each group sharing one value; none if groups == [])."""
    rng = np.random.default_rng(seed)
    labels = list(model.phenotype_labels)
    lo = np.array([PHENOTYPE_RANGES.get(k, (0.0, 1.0))[0] for k in labels])
    hi = np.array([PHENOTYPE_RANGES.get(k, (0.0, 1.0))[1] for k in labels])
    phen = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=(n, len(labels)))
    if groups is None:
        groups = local_change_groups(list(model.local_change_labels))
    values = rng.uniform(*LOCAL_CHANGE_RANGE, size=(n, len(groups)))
    local = np.zeros((n, len(model.local_change_labels)))
    for g, idx in enumerate(groups):
        local[:, idx] = values[:, g : g + 1]
    return torch.as_tensor(phen), torch.as_tensor(local)


def default_parameters(model, n: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    labels = list(model.phenotype_labels)
    phen = torch.tensor([[float(np.mean(PHENOTYPE_RANGES.get(k, (0.0, 1.0)))) for k in labels]] * n, dtype=torch.float64)
    return phen, torch.zeros(n, len(model.local_change_labels), dtype=torch.float64)


def anny_rest(model, phen: torch.Tensor, local: torch.Tensor):
    """Rest vertices [B,V,3], bone heads and tails [B,K,3] in the SMPL-X frame (float64)."""
    facial = torch.zeros(phen.shape[0], len(model.facial_action_labels), dtype=torch.float64)
    coeffs = model._get_phenotype_blendshape_coefficients(phen, local, facial)
    rest = model.get_rest_model(coeffs)
    c = torch.as_tensor(BLENDER_TO_SMPLX, dtype=torch.float64)
    to = lambda x: x @ c.T  # noqa: E731
    return to(rest["rest_vertices"]), to(rest["rest_bone_heads"]), to(rest["rest_bone_tails"])


# ----------------------------------------------------------------------------- rotations


def _normalize(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([
        torch.stack([z, -v[..., 2], v[..., 1]], -1),
        torch.stack([v[..., 2], z, -v[..., 0]], -1),
        torch.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """[B,3] unit axes, [B] angles -> [B,3,3] (Rodrigues)."""
    k = _skew(axis)
    eye = torch.eye(3, dtype=axis.dtype).expand_as(k)
    s, c = angle.sin()[:, None, None], angle.cos()[:, None, None]
    return eye + s * k + (1 - c) * (k @ k)


def swing(a: torch.Tensor, b: torch.Tensor, share: float = 1.0) -> torch.Tensor:
    """The smallest rotation taking direction a to direction b ([B,3] each), or `share` of it."""
    a, b = _normalize(a), _normalize(b)
    cross = torch.linalg.cross(a, b)
    angle = torch.atan2(cross.norm(dim=-1), (a * b).sum(-1))
    fallback = torch.linalg.cross(a, torch.tensor([0.0, 0.0, 1.0], dtype=a.dtype).expand_as(a))
    axis = torch.where(cross.norm(dim=-1, keepdim=True) > 1e-9, cross, fallback)
    return axis_angle(_normalize(axis), share * angle)


def frame(a: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Orthonormal frame [B,3,3] (columns: a, u orthogonalised against a, a x u)."""
    e0 = _normalize(a)
    e1 = _normalize(u - (u * e0).sum(-1, keepdim=True) * e0)
    return torch.stack([e0, e1, torch.linalg.cross(e0, e1)], -1)


def best_twist(s0: torch.Tensor, target: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Angle theta [B] of the twist T about unit t that makes T @ s0 closest to `target`
    (maximises trace(target^T T s0), closed form)."""
    m = s0 @ target.transpose(-1, -2)
    tmt = torch.einsum("bi,bij,bj->b", t, m, t)
    a = torch.diagonal(m, dim1=-2, dim2=-1).sum(-1) - tmt
    b = torch.diagonal(_skew(t) @ m, dim1=-2, dim2=-1).sum(-1)
    return torch.atan2(b, a)


# ----------------------------------------------------------------------------- T-pose


class Rig:
    """anny's skeleton (labels, parents) with the bone indices the T-pose solver needs."""

    def __init__(self, labels: list[str], parents: list[int]):
        self.labels = list(labels)
        self.parents = [int(p) for p in parents]
        self.index = {n: i for i, n in enumerate(self.labels)}
        assert self.parents[0] < 0 and all(p < i for i, p in enumerate(self.parents) if i > 0)

    def __getitem__(self, name: str) -> int:
        return self.index[name]


def tpose(rig: Rig, verts: torch.Tensor, heads: torch.Tensor, tails: torch.Tensor, weights: torch.Tensor):
    """Re-pose anny's rest (SMPL-X frame) into the T-pose with anny's own skinning.

    Returns (posed vertices [B,V,3], posed bone heads [B,K,3], bone world rotations [B,K,3,3])."""
    b, k = heads.shape[:2]
    dt = heads.dtype
    eye = torch.eye(3, dtype=dt).expand(b, 3, 3)
    rot: dict[int, torch.Tensor] = {}  # explicit world rotations; the others follow their parent

    def d(i0: str, i1: str) -> torch.Tensor:  # rest direction head(i0) -> head(i1)
        return heads[:, rig[i1]] - heads[:, rig[i0]]

    for s, sign in (("L", 1.0), ("R", -1.0)):
        t = torch.tensor([sign, 0.0, 0.0], dtype=dt).expand(b, 3)
        fwd = torch.tensor([0.0, 0.0, 1.0], dtype=dt).expand(b, 3)
        d_ua = d(f"upperarm01.{s}", f"lowerarm01.{s}")
        d_fa = d(f"lowerarm01.{s}", f"wrist.{s}")
        # Hand: wrist -> middle-finger base along the arm, index side forward (palm down).
        hand = frame(t, fwd) @ frame(d(f"wrist.{s}", f"finger3-1.{s}"), d(f"finger5-1.{s}", f"finger2-1.{s}")).transpose(-1, -2)
        fa = swing(d_fa, t)
        fa = axis_angle(t, best_twist(fa, hand, t)) @ fa  # forearm closest to the hand
        ua = swing(d_ua, t)
        ua = axis_angle(t, best_twist(ua, fa, t)) @ ua  # upper arm closest to the forearm
        sh = swing(d_ua, t, SHOULDER_LIFT_SHARE)
        rot[rig[f"shoulder01.{s}"]] = sh
        # Upper arm: swing after the shoulder, twist spread over upperarm01 / upperarm02.
        s_ua = swing(torch.einsum("bij,bj->bi", sh, d_ua), t) @ sh
        phi = best_twist(s_ua, ua, t)
        rot[rig[f"upperarm01.{s}"]] = axis_angle(t, 0.5 * phi) @ s_ua
        rot[rig[f"upperarm02.{s}"]] = ua
        s_fa = swing(torch.einsum("bij,bj->bi", ua, d_fa), t) @ ua
        phi = best_twist(s_fa, fa, t)
        rot[rig[f"lowerarm01.{s}"]] = axis_angle(t, 0.5 * phi) @ s_fa
        rot[rig[f"lowerarm02.{s}"]] = fa
        rot[rig[f"wrist.{s}"]] = hand
        # Legs: brought closer (about the hip), feet kept flat.
        d_leg = d(f"upperleg01.{s}", f"foot.{s}")
        slope = np.tan(np.radians(LEG_ABDUCTION_DEG)) * d_leg[:, 1].abs()
        target = torch.stack([sign * slope, d_leg[:, 1], d_leg[:, 2]], -1)
        rot[rig[f"upperleg01.{s}"]] = swing(d_leg, target)
        rot[rig[f"foot.{s}"]] = eye
        # Fingers 2..5: straight and flat in the palm plane, fanned half as much as their
        # metacarpals (MakeHuman's rest hand is spread wide).
        up = torch.tensor([0.0, 1.0, 0.0], dtype=dt).expand(b, 3)
        for n in (2, 3, 4, 5):
            meta = torch.einsum("bij,bj->bi", hand, d(f"wrist.{s}", f"finger{n}-1.{s}"))
            target = _normalize(_normalize(meta * torch.tensor([1.0, 0.0, 1.0], dtype=dt)) + t)
            _chain(rot, rig, heads, tails, [f"finger{n}-{k}.{s}" for k in (1, 2, 3)], [target] * 3, hand)
        # Thumb, roughly as in SMPL-X's flat hand: pointing forward and outward at ~45 degrees,
        # slightly towards the palm (its metacarpal a bit steeper than the phalanges).
        t_meta = _normalize(0.55 * t + 0.70 * fwd - 0.45 * up)
        t_phal = _normalize(0.75 * t + 0.55 * fwd - 0.30 * up)
        _chain(rot, rig, heads, tails, [f"finger1-{k}.{s}" for k in (1, 2, 3)], [t_meta, t_phal, t_phal], hand)

    world = [eye]
    posed = [heads[:, 0]]
    for i in range(1, k):
        p = rig.parents[i]
        posed.append(posed[p] + torch.einsum("bij,bj->bi", world[p], heads[:, i] - heads[:, p]))
        world.append(rot.get(i, world[p]))
    world_t = torch.stack(world, 1)  # [B,K,3,3]
    posed_t = torch.stack(posed, 1)  # [B,K,3]
    trans = posed_t - torch.einsum("bkij,bkj->bki", world_t, heads)
    a = torch.einsum("vk,bkij->bvij", weights, world_t)
    v = torch.einsum("bvij,bvj->bvi", a, verts) + torch.einsum("vk,bki->bvi", weights, trans)
    return v, posed_t, world_t


def posed_samples(model, rig: Rig, weights: torch.Tensor, phen: torch.Tensor, local: torch.Tensor,
                  batch: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """T-posed vertices [N,V,3] and SMPL-X joints [N,55,3], each sample translated so that its
    pelvis joint is at PELVIS_REST."""
    verts, joints = [], []
    with torch.no_grad():
        for i in range(0, phen.shape[0], batch):
            v, h, tl = anny_rest(model, phen[i : i + batch], local[i : i + batch])
            vt, ph, _ = tpose(rig, v, h, tl, weights)
            jt = smplx_joints(rig, ph)
            shift = jt[:, :1] - torch.as_tensor(PELVIS_REST)
            verts.append((vt - shift).numpy())
            joints.append((jt - shift).numpy())
    return np.concatenate(verts), np.concatenate(joints)


def _chain(rot: dict, rig: Rig, heads: torch.Tensor, tails: torch.Tensor, bones: list[str],
           targets: list[torch.Tensor], parent_rot: torch.Tensor) -> None:
    """Point each bone of a chain (head -> tail) along its target direction, each by the
    smallest rotation after its parent's (no added twist)."""
    for bone, target in zip(bones, targets):
        i = rig[bone]
        r = swing(torch.einsum("bij,bj->bi", parent_rot, tails[:, i] - heads[:, i]), target) @ parent_rot
        rot[i] = r
        parent_rot = r


def smplx_joints(rig: Rig, posed_heads: torch.Tensor) -> torch.Tensor:
    """[B,K,3] posed anny bone heads -> [B,55,3] SMPL-X joints."""
    m = joint_to_bone()
    out = []
    for name in J.JOINT_NAMES:
        if name.endswith("_foot"):
            s = _SIDE[name.split("_")[0]]
            out.append(torch.stack([posed_heads[:, rig[f"toe{n}-1.{s}"]] for n in range(1, 6)], 1).mean(1))
        else:
            out.append(posed_heads[:, rig[m[name]]])
    return torch.stack(out, 1)


def merge_weights(rig: Rig, weights: np.ndarray) -> tuple[np.ndarray, dict[str, str]]:
    """anny bone weights [V,K] -> SMPL-X joint weights [V,55]; also the bone -> joint map."""
    bone_joint = {b: j for j, b in joint_to_bone().items()}
    # toes all go to the foot joint (toe3-1 is the mapped representative).
    owner: list[int] = []
    assign: dict[str, str] = {}
    for i, name in enumerate(rig.labels):
        if name in bone_joint:
            j = J.JOINT_INDEX[bone_joint[name]]
        elif i == 0:
            j = J.JOINT_INDEX["pelvis"]
        elif name.startswith("toe"):
            j = J.JOINT_INDEX[("left" if name.endswith(".L") else "right") + "_foot"]
        else:
            j = owner[rig.parents[i]]
        owner.append(j)
        assign[name] = J.JOINT_NAMES[j]
    out = np.zeros((weights.shape[0], J.NUM_JOINTS))
    for i, j in enumerate(owner):
        out[:, j] += weights[:, i]
    return out, assign


# ----------------------------------------------------------------------------- joint regressor


def fit_regressor(verts: np.ndarray, joints: np.ndarray, template: np.ndarray, rest_joints: np.ndarray,
                  weights: np.ndarray, per_octant: int = 12) -> np.ndarray:
    """Non-negative joint regressor [55,V], rows summing to 1. Each joint uses at most
    8 * per_octant vertices around it: the nearest ones in each octant (so that they surround
    the joint), on the skin of the joint, its parent and its children (the eyeball for the eyes).
    verts [N,V,3] and joints [N,55,3] are the fitting samples."""
    from scipy.optimize import nnls

    v = verts.shape[1]
    reg = np.zeros((J.NUM_JOINTS, v))
    for j in range(J.NUM_JOINTS):
        related = [j, *J.children(j)] + ([J.PARENTS[j]] if J.PARENTS[j] >= 0 else [])
        skin = weights[:, related].sum(1) > 0.5
        if j in J.FACE_JOINTS and j != J.JOINT_INDEX["jaw"]:
            skin = weights[:, j] > 0.5  # the eyeball itself
        cand = np.flatnonzero(skin)
        rel = template[cand] - rest_joints[j]
        dist = np.linalg.norm(rel, axis=1)
        octant = (rel > 0) @ np.array([1, 2, 4])
        chosen = []
        for o in range(8):
            inside = np.flatnonzero(octant == o)
            chosen.extend(cand[inside[np.argsort(dist[inside])[:per_octant]]])
        cand = np.array(sorted(chosen))
        # rows: every sample's x, y, z, then the template (weighted), then sum-to-one (heavy)
        a = np.concatenate([verts[:, cand].transpose(0, 2, 1).reshape(-1, len(cand)),
                            10.0 * template[cand].T, 1e3 * np.ones((1, len(cand)))])
        rhs = np.concatenate([joints[:, j].reshape(-1), 10.0 * rest_joints[j], [1e3]])
        w, _ = nnls(a, rhs, maxiter=50 * len(cand))
        reg[j, cand] = w / w.sum()
    return reg


# ----------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2000, help="shape samples for the PCA / regressor")
    ap.add_argument("--components", type=int, default=20, help="shape components kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ASSET)
    args = ap.parse_args()
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    t0 = time.time()

    model, anny_version = load_anny()
    rig = Rig(model.bone_labels, model.bone_parents)
    w_anny = model.dense_vertex_bone_weights.to(torch.float64)
    faces = model.faces.cpu().numpy().astype(np.int64)
    faces_uv = model.face_texture_coordinate_indices.cpu().numpy().astype(np.int64)
    uv = model.texture_coordinates.cpu().numpy().astype(np.float64)
    assert faces.shape[1] == 3 and faces_uv.shape == faces.shape, "expected triangulated faces"
    used_uv, faces_uv = np.unique(faces_uv, return_inverse=True)  # drop UVs no face uses
    uv, faces_uv = uv[used_uv], faces_uv.reshape(faces.shape)
    print(f"anny {anny_version}: {model.template_vertices.shape[0]} vertices, {faces.shape[0]} triangles, "
          f"{uv.shape[0]} UVs, {len(rig.labels)} bones, {model.blendshapes.shape[0]} blendshapes ({time.time() - t0:.0f} s)")

    lbs_weights, assign = merge_weights(rig, w_anny.numpy())

    # Stage 1: phenotypes only -> a first joint regressor, used to find the local changes
    # that anny's skeleton does not follow.
    phen, local = sample_parameters(model, PHENOTYPE_ONLY_SAMPLES, args.seed + 1, groups=[])
    vp, jp = posed_samples(model, rig, w_anny, phen, local)
    reg1 = fit_regressor(vp, jp, vp.mean(0), jp.mean(0), lbs_weights)
    labels = list(model.local_change_labels)
    groups = local_change_groups(labels)
    p0, l0 = default_parameters(model, 2 * len(groups) + 1)
    for g, idx in enumerate(groups):
        l0[1 + 2 * g, idx] = 1.0
        l0[2 + 2 * g, idx] = -1.0
    vg, jg = posed_samples(model, rig, w_anny, p0, l0)
    drift = np.linalg.norm(np.einsum("jv,nvc->njc", reg1, vg[1:] - vg[:1]) - (jg[1:] - jg[:1]), axis=-1) * 1000
    drift = drift.reshape(len(groups), 2, -1).max(axis=(1, 2))
    kept = [g for g, d in zip(groups, drift) if d <= LOCAL_CHANGE_MAX_JOINT_DRIFT_MM]
    dropped = {labels[g[0]]: round(float(d), 1) for g, d in zip(groups, drift) if d > LOCAL_CHANGE_MAX_JOINT_DRIFT_MM}
    print(f"local changes: {len(labels)} in anny, {len(groups)} shape groups (l/r shared), {len(kept)} kept; "
          f"skeleton drift > {LOCAL_CHANGE_MAX_JOINT_DRIFT_MM} mm, dropped: {dropped} ({time.time() - t0:.0f} s)")
    del vp, jp, vg, jg

    # Stage 2: the shape samples, each T-posed with its own skeleton, centred on its pelvis joint.
    phen, local = sample_parameters(model, args.samples, args.seed, groups=kept)
    verts_all, joints_all = posed_samples(model, rig, w_anny, phen, local)  # [N,V,3], [N,55,3]
    print(f"{args.samples} samples T-posed ({time.time() - t0:.0f} s)")

    # PCA (held-out split for the regressor error; the PCA uses every sample).
    n, v = verts_all.shape[:2]
    mean = verts_all.mean(0)
    x = (verts_all - mean).reshape(n, -1)
    gram = x @ x.T
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1]
    evals, evecs = np.clip(evals[order], 0, None), evecs[:, order]
    s = args.components
    comps = (evecs[:, :s].T @ x) / np.sqrt(evals[:s])[:, None]  # unit-norm rows
    for c in comps:  # deterministic sign: the largest loading positive
        if c[np.argmax(np.abs(c))] < 0:
            c *= -1
    std = np.sqrt(evals[:s] / (n - 1))
    shapedirs = (comps * std[:, None]).reshape(s, v, 3).transpose(1, 2, 0)  # [V,3,S], +-1 = 1 std
    explained = evals / evals.sum()
    print("explained variance (first components):", np.round(explained[:s], 4).tolist(),
          f"cumulative {explained[:s].sum():.4f}")
    proj_err = np.sqrt(((x - (x @ comps.T) @ comps) ** 2).reshape(n, v, 3).sum(-1)).mean() * 1000
    print(f"mean per-vertex PCA reconstruction error with {s} components: {proj_err:.2f} mm")

    # Rest joints of the mean body: anny's joints for the mean shape are not defined, so use the
    # mean of the sample joints (joints are affine in the rest pose only approximately).
    rest_joints = joints_all.mean(0)
    n_train = int(0.8 * n)
    reg = fit_regressor(verts_all[:n_train], joints_all[:n_train], mean, rest_joints, lbs_weights)
    pred = np.einsum("jv,nvc->njc", reg, verts_all[n_train:])
    err = np.linalg.norm(pred - joints_all[n_train:], axis=-1) * 1000
    err_rest = np.linalg.norm(reg @ mean - rest_joints, axis=-1) * 1000
    print(f"joint regressor, held-out samples: mean {err.mean():.2f} mm, per-joint max of means "
          f"{err.mean(0).max():.2f} mm ({J.JOINT_NAMES[int(err.mean(0).argmax())]}), max {err.max():.2f} mm; "
          f"rest template: max {err_rest.max():.2f} mm")
    for j in np.argsort(-err.mean(0))[:8]:
        print(f"  {J.JOINT_NAMES[j]:18s} mean {err.mean(0)[j]:6.2f} mm  max {err.max(0)[j]:6.2f} mm  "
              f"({int((reg[j] > 0).sum())} vertices)")
    per_joint_err = {J.JOINT_NAMES[j]: round(float(err.mean(0)[j]), 2) for j in range(J.NUM_JOINTS)}
    reg = fit_regressor(verts_all, joints_all, mean, rest_joints, lbs_weights)  # final: every sample

    # Deterministic output.
    lbs_weights = np.where(lbs_weights < 1e-6, 0.0, lbs_weights)
    lbs_weights /= lbs_weights.sum(1, keepdims=True)
    reg = np.where(reg < 1e-6, 0.0, reg)
    reg /= reg.sum(1, keepdims=True)
    meta = {
        "name": "free",
        "units": "metres",
        "frame": "SMPL-X: +y up, body faces +z, +x is the body's left",
        "rest_pose": "T-pose, identity joint frames (SMPL-X axis-angle drives it directly)",
        "pelvis_rest": PELVIS_REST.tolist(),
        "source": f"anny {anny_version} (https://github.com/naver/anny), rig={ANNY_RIG!r}, topology={ANNY_TOPOLOGY!r}",
        "license": "mesh/UV/targets: MakeHuman (MPFB2) assets, CC0 1.0; anny code: Apache-2.0. See FREE_BODY_LICENSE.md",
        "builder": "scripts/build_free_body.py",
        "samples": n,
        "seed": args.seed,
        "phenotype_ranges": {k: list(PHENOTYPE_RANGES.get(k, (0.0, 1.0))) for k in model.phenotype_labels},
        "local_change_range": list(LOCAL_CHANGE_RANGE),
        "local_changes_sampled": [labels[g[0]] + ("+" + labels[g[1]] if len(g) > 1 else "") for g in kept],
        "local_changes_dropped_skeleton_drift_mm": dropped,
        "shape_components": s,
        "explained_variance": [round(float(e), 6) for e in explained[:s]],
        "pca_reconstruction_error_mm": round(float(proj_err), 3),
        "joint_regressor_error_mm": {"mean": round(float(err.mean()), 3), "max": round(float(err.max()), 3),
                                     "worst_joint_mean": round(float(err.mean(0).max()), 3),
                                     "per_joint_mean": per_joint_err, "held_out_samples": int(n - n_train)},
        "bone_to_joint": assign,
        "num_vertices": int(v),
        "num_faces": int(faces.shape[0]),
    }
    arrays = {
        "v_template": mean.astype(np.float32),
        "faces": faces.astype(np.int32),
        "shapedirs": shapedirs.astype(np.float32),
        "j_regressor": reg.astype(np.float32),
        "lbs_weights": lbs_weights.astype(np.float32),
        "uv": uv.astype(np.float32),
        "faces_uv": faces_uv.astype(np.int32),
        "shape_std": np.ones(s, dtype=np.float32),
        "rest_joints_anny": rest_joints.astype(np.float32),
        "meta": np.array([json.dumps(meta, sort_keys=True)]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    digest = hashlib.sha256(args.out.read_bytes()).hexdigest()[:16]
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, sha256 {digest}) in {time.time() - t0:.0f} s")
    write_license(anny_version)


def write_license(anny_version: str) -> None:
    LICENSE_FILE.write_text(LICENSE_TEXT.format(anny_version=anny_version))


LICENSE_TEXT = """\
# Free body model: provenance and licence

`free_body.npz` (the project's default, free body model) is derived data, generated by
`scripts/build_free_body.py` from the Python package **anny {anny_version}**
(NAVER Corporation, <https://github.com/naver/anny>, PyPI `anny`).

What the file contains and where it comes from:

| Part | Source | Licence |
|---|---|---|
| Mesh (vertices, triangles), UV coordinates, UV faces | MakeHuman base mesh as packaged by anny (`anny/data/mpfb2/3dobjs/base.obj`, adapted from MPFB2) | CC0 1.0 Universal |
| Shape space (PCA of sampled bodies) | MakeHuman/MPFB2 targets (`anny/data/mpfb2/targets/...`) combined by anny's phenotype / local-change model | CC0 1.0 Universal (targets); anny code Apache-2.0 |
| Skinning weights (merged onto 55 SMPL-X-named joints), joint positions | anny's default weights and the MakeHuman default skeleton (`anny/data/mpfb2/rigs/standard/`) | CC0 1.0 Universal |
| T-pose re-posing, weight merging, PCA, joint regressor | computed by this project's script | this project's licence |

Licences as found in the installed package (checked by hand for anny 0.6.2):

- `anny-0.6.2.dist-info/licenses/LICENSE`: "Anny, Copyright (C) 2025 NAVER Corporation. All
  Rights Reserved. The files within this subdirectory are licensed under the Apache License,
  Version 2.0" (full Apache-2.0 text follows).
- `anny/data/mpfb2/LICENSE.md`: Creative Commons CC0 1.0 Universal (the MakeHuman / MPFB2
  assets: base mesh, targets, rigs, weights).
- anny's README (package metadata): "data/mpfb2: Anny relies on MakeHuman assets adapted from
  MPFB2 that are licensed under the CC0 1.0 Universal License."

Not used: anny's optional "smplx"/"smpl" topologies and anny2smplx data (downloaded
separately, non-commercial licence), the "soma" topology (Apache-2.0, SOMA-X), anny's
face-unit expressions (CC0) and the MakeHuman skin textures. No SMPL/SMPL-X data of any kind
went into this file: only the joint *names*, their order and parent tree (facts about the
SMPL-X layout) are shared with SMPL-X, so that SMPL-X / AMASS pose parameters drive it.

Attribution (not required by CC0 / kept as courtesy; Apache-2.0 NOTICE obligations apply to
anny's code, which this repository does not redistribute):

- MakeHuman and MPFB2 by the MakeHuman community, <https://static.makehumancommunity.org/>,
  <https://github.com/makehumancommunity/mpfb2> (CC0 1.0).
- Anny: R. Brégier et al., "Human Mesh Modeling for Anny Body", arXiv:2511.03589,
  NAVER LABS Europe (code Apache-2.0).
"""


if __name__ == "__main__":
    main()

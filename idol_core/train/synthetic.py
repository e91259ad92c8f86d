"""A small synthetic stand-in for the runner's dataset, made with idol_core's own Gaussian
renderer (tests, and development before/without Blender data).

Each subject: the body with random betas in an A-pose (+ small pose noise), "clothes" painted
from body parts in the canonical pose (top, trousers, shoes, skin, hair that covers the back
of the head, a chest patch that only the front shows), a dense Gaussian surface with a small
outward puff for the clothes; rendered from the HuGe100K ring (24 views, radius 2.65 at
y = -0.45, focal 1120 at 640x896, scaled) on white. Deterministic for (body, index, seed).
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..avatar.build import surface_frames
from ..body import joints as J
from ..body.model import BodyModel, BodyModelData
from ..body.sampling import sample_surface_by_uv
from ..render import Camera
from .forward import GaussianTemplate, deform_gaussians, render_subjects
from ..model.postprocess import knn_scale
from .records import SubjectRecord

RING_RADIUS, RING_HEIGHT, NUM_VIEWS = 2.65, -0.45, 24


def ring_cameras(width: int, height: int, num_views: int = NUM_VIEWS) -> list[Camera]:
    """The HuGe100K ring at W x H: view k at azimuth 15 k degrees about +y, view 0 in front (+z)."""
    f = 1120.0 * min(width / 640.0, height / 896.0)
    cams = []
    for k in range(num_views):
        a = 2 * math.pi * k / num_views
        eye = [RING_RADIUS * math.sin(a), RING_HEIGHT, RING_RADIUS * math.cos(a)]
        cams.append(Camera.look_at(eye, [0.0, RING_HEIGHT, 0.0], width, height, fx=f))
    return cams


def a_pose(rng: np.random.Generator, noise: float = 0.08) -> np.ndarray:
    """[J, 3] axis-angle: arms lowered ~55-70 degrees, legs slightly apart, small noise."""
    pose = np.zeros((J.NUM_JOINTS, 3))
    down = math.radians(rng.uniform(55, 70))
    pose[J.JOINT_INDEX["left_shoulder"], 2] = -down
    pose[J.JOINT_INDEX["right_shoulder"], 2] = down
    pose[J.JOINT_INDEX["left_hip"], 2] = math.radians(rng.uniform(2, 8))
    pose[J.JOINT_INDEX["right_hip"], 2] = -math.radians(rng.uniform(2, 8))
    body = list(J.POSE_GROUP["body_pose"].joints)
    pose[body] += rng.normal(0, noise / 3, (len(body), 3))
    return pose


def _paint(body: BodyModelData, face: np.ndarray, bary: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Colours [N, 3] of surface points from canonical-pose rules (one outfit per subject)."""
    w = np.einsum("nkj,nk->nj", body.lbs_weights[body.faces[face]], bary)
    p = np.einsum("nkc,nk->nc", body.v_template[body.faces[face]], bary)
    name = lambda js: w[:, [J.JOINT_INDEX[j] for j in js]].sum(1)  # noqa: E731
    skin = rng.uniform([0.45, 0.3, 0.2], [0.95, 0.8, 0.7])
    top, trousers, shoes = rng.uniform(0.05, 0.95, (3, 3))
    hair = rng.uniform(0.02, 0.5) * np.array([1.0, rng.uniform(0.6, 0.9), rng.uniform(0.3, 0.7)])
    patch = rng.uniform(0.0, 1.0, 3)
    col = np.tile(skin, (len(p), 1))
    trunk = name(["pelvis", "spine1", "spine2", "spine3", "left_collar", "right_collar"])
    upper_arm = name(["left_shoulder", "right_shoulder"])
    sleeve = rng.uniform(0.0, 1.0) > 0.5
    legs = name(["left_hip", "right_hip", "left_knee", "right_knee"])
    feet = name(["left_ankle", "right_ankle", "left_foot", "right_foot"])
    head = name(["head", "jaw", "left_eye_smplhf", "right_eye_smplhf"])
    stripes = rng.uniform(0, 1) > 0.5
    freq = rng.uniform(15, 40)
    is_top = trunk + (upper_arm if sleeve else 0 * upper_arm) > 0.5
    top_col = np.where(stripes & (np.sin(p[:, 1] * freq) > 0)[:, None], top * 0.55, top)
    col = np.where(is_top[:, None], top_col, col)
    col = np.where((legs > 0.5)[:, None] | ((trunk > 0.3) & (p[:, 1] < -0.42))[:, None], trousers, col)
    col = np.where((feet > 0.5)[:, None], shoes, col)
    hy = float(body.v_template[:, 1].max())
    hair_mask = (head > 0.5) & ((p[:, 2] < 0.02) | (p[:, 1] > hy - rng.uniform(0.06, 0.1)))
    col = np.where(hair_mask[:, None], hair, col)
    chest = (p[:, 2] > 0.05) & (np.abs(p[:, 0]) < 0.08) & (np.abs(p[:, 1] + 0.15) < 0.07) & is_top
    col = np.where(chest[:, None], patch, col)
    return np.clip(col + rng.normal(0, 0.015, col.shape), 0, 1)


def make_subject(body: BodyModelData, index: int, width: int = 160, height: int = 224, seed: int = 0,
                 num_points: int = 30_000, num_views: int = NUM_VIEWS, paint=None) -> SubjectRecord:
    """One synthetic subject: 24 ring views [V, H, W, 3] uint8 + cameras + SMPL-X parameters.
    paint(body, face, bary, rng) -> colours [N, 3] of the surface points (default: the outfit
    rules above)."""
    rng = np.random.default_rng([seed, index])
    s = sample_surface_by_uv(body, num_points, seed=int(rng.integers(1 << 30)))
    betas = rng.normal(0, 0.7, body.num_betas) * (np.arange(body.num_betas) < 10)
    pose = a_pose(rng)
    colors = (paint or _paint)(body, s.face, s.bary, rng)
    tmpl = GaussianTemplate(body, num_points, samples=s)
    frames = torch.as_tensor(surface_frames(body, s), dtype=torch.float32)
    # a small outward puff for clothes (normal direction = the frame's z axis)
    normal = torch.as_tensor(np.cross(*(body.v_template[body.faces[s.face]][:, i] - body.v_template[body.faces[s.face]][:, 0]
                                         for i in (1, 2))), dtype=torch.float32)
    normal = normal / normal.norm(dim=1, keepdim=True).clamp_min(1e-9)
    puff = torch.as_tensor(rng.uniform(0.0, 0.02), dtype=torch.float32)
    means = (tmpl.points + puff * normal)[None]
    with torch.no_grad():
        w = tmpl.skinning_weights(means)
        t = lambda a: torch.as_tensor(a, dtype=torch.float32)[None]  # noqa: E731
        posed, quats = deform_gaussians(BodyModel(body), means, frames[None], w, tmpl.host_vertices,
                                        t(betas), t(pose), t(np.zeros(3)))
        scales = knn_scale(posed, torch.zeros_like(posed)) * torch.tensor([1.0, 1.0, 0.3])
        cams = ring_cameras(width, height, num_views)
        img, _ = render_subjects(posed, quats, scales, t(colors), [cams])
    views = (img[0].clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)
    return SubjectRecord(name=f"synthetic_{seed}_{index:04d}", views=views, cameras=cams,
                         betas=betas.astype(np.float32), full_pose=pose.astype(np.float32),
                         transl=np.zeros(3, np.float32))

"""SMPLify-style fitting of a body model to 2-D keypoints and a person mask (torch, CPU).

Optimised: shape (the body's first `num_betas` components), global orientation, body pose,
hand poses (when hands were detected), translation and the focal length (within a
full-frame-equivalent range). Losses: Geman-McClure keypoint reprojection weighted by
confidence, bone directions from mediapipe's metric landmarks, a chamfer silhouette
term against the mask (silhouette.py), pose prior with joint limits, limb interpenetration
(collision.py), shape prior (strong enough that loose clothes do not inflate the body), focal prior.
Stages: camera + global orientation, then pose, then shape + silhouette + hands.

Camera: OpenCV, fixed at the world origin, level, looking along world -z (the SMPL-X body
faces +z, so an unrotated body faces the camera): world_to_camera R = diag(1, -1, -1), t = 0.
Keypoints/masks are in photo pixels (our convention); the principal point is the photo centre.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np
import torch
from torch import Tensor

from .. import quat as Q
from ..body import joints as J
from ..body.lbs import skin_points, transform_chain
from ..body.model import BodyModelData
from ..rotations import axis_angle_to_matrix
from . import render
from .camera import FULL_FRAME_DIAG_MM, focal_from_mm
from .collision import SphereProxies
from .pose_prior import load_prior
from .silhouette import SilhouetteTarget
from .landmarks import (MP_BONES, MP_HAND_NAMES, MP_POSE_INDEX, MP_POSE_NAMES, POSE_TARGETS, Correspondence, correspondence,
                        hand_targets, metric_bone_depths)

CAM_R = np.diag([1.0, -1.0, -1.0])  # world -> camera rotation of the fitting camera
BODY = J.POSE_GROUP["body_pose"]
LHAND, RHAND = J.POSE_GROUP["left_hand_pose"], J.POSE_GROUP["right_hand_pose"]


@dataclass
class FitConfig:
    num_betas: int = 10  # shape components fitted (at most the body's)
    iters: tuple[int, int, int] = (30, 60, 80)  # camera+global, pose, shape+silhouette+hands
    lr: float = 0.05
    focal_mm: float | None = None  # fixed full-frame-equivalent focal; None: estimate in range
    focal_mm_range: tuple[float, float] = (35.0, 80.0)
    focal_mm_prior: float = 50.0
    # A free focal (no caller focal, focal_mm or EXIF) is searched: the whole fit runs once per
    # candidate (35 mm equivalents, one batched optimisation) and the focal is the minimum of the
    # final energy over log-focal (a parabola through the best candidate and its neighbours), plus
    # a weak prior: focal_search_prior * log(f / the grid's geometric centre)^2; the body is then
    # refined at that focal. Empty: one fit with a free log-focal under its prior (focal_mm_prior).
    focal_search_mm: tuple[float, ...] = (20.0, 27.0, 36.0, 48.0, 64.0, 85.0)
    focal_search_prior: float = 0.05
    focal_refine_iters: int = 30
    gm_sigma: tuple[float, float, float] = (0.2, 0.1, 0.05)  # Geman-McClure scale, fraction of person size
    w_kp: float = 1.0
    w_hand: float = 0.5
    w_bone3d: float = 3.0
    w_sil: float = 1.5
    w_cover: float = 0.2  # mask-coverage half of the silhouette term: weak (masks include clothes and hair)
    sil_sigma: float = 0.05  # Geman-McClure scale of silhouette distances, fraction of person size
    cover_sigma: float = 0.03  # the same for the coverage half: mask far outside the body (clothes) stops pulling
    w_pose: float = 0.02
    w_gmm: float = 0.05  # the pose prior learned from motion capture (pose_prior.py, in nats); 0 = off
    w_limits: float = 5.0
    w_shape: float = 0.05  # with w_cover / cover_sigma: loose clothes do not inflate the body (docs/FIT.md)
    w_hand_prior: float = 0.01
    w_focal: float = 0.5
    w_collision: float = 1.0  # limb-vs-torso / leg-vs-leg sphere interpenetration (collision.py)
    sil_grid: int = 256  # long side of the mask distance-transform grid (cells)
    sil_points: int = 2000  # body surface samples projected for the silhouette term
    seed: int = 0


def config_overrides(pairs: list[str]) -> dict[str, float]:
    """FIELD=NUMBER strings (the benchmarks' --fit-set) -> FitConfig keyword arguments; a ValueError
    naming the pair for anything else (unknown field, no '=', not a number, a tuple field)."""
    numeric = {f.name: f.type for f in fields(FitConfig) if f.type in ("float", "int", "float | None")}
    out: dict[str, float] = {}
    for kv in pairs:
        key, sep, value = kv.partition("=")
        try:
            if not sep or key not in numeric:
                raise ValueError
            number = float(value)
            if numeric[key] == "int":
                if number != int(number):
                    raise ValueError
                number = int(number)
            out[key] = number
        except ValueError:
            raise ValueError(f"{kv!r}: expected FIELD=NUMBER with FIELD a numeric FitConfig field") from None
    return out


SIDE_ON_RATIO = 0.6  # _initial_trans: shoulders this close across the image (of their width): started side-on

@dataclass
class Observation:
    """What the optimiser fits to, all in photo pixels."""

    keypoints: np.ndarray  # [33, 3] mediapipe pose x, y, confidence
    mask: np.ndarray  # [H, W] person mask in [0, 1]
    image_size: tuple[int, int]  # (W, H)
    hands: dict[str, np.ndarray | None] = field(default_factory=lambda: {"left": None, "right": None})  # [21, 3]
    world: np.ndarray | None = None  # [33, 3] metric landmarks, camera-aligned (x right, y down, z away)
    upper_body_only: bool = False


@dataclass
class SmplifyOutput:
    full_pose: np.ndarray  # [J, 3] axis-angle
    betas: np.ndarray  # [S_fit]
    trans: np.ndarray  # [3] world
    focal: float  # pixels (fx = fy)
    princpt: tuple[float, float]
    losses: dict[str, float]
    timings: dict[str, float]
    focal_profile: dict | None = None  # the focal search: {"mm": [K], "energy": [K] (+ prior), "chosen_mm"}


def _pose_weights() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Prior mean [J, 3] (arms ~50 degrees down: people rarely hold a T-pose), per-joint,
    per-axis L2 weights [J, 3] and joint limits lo/hi [J, 3] (radians)."""
    mean = np.zeros((J.NUM_JOINTS, 3))
    mean[J.JOINT_INDEX["left_shoulder"], 2] = -0.9
    mean[J.JOINT_INDEX["right_shoulder"], 2] = 0.9
    w = np.ones((J.NUM_JOINTS, 3))
    lo = np.full((J.NUM_JOINTS, 3), -np.inf)
    hi = np.full((J.NUM_JOINTS, 3), np.inf)
    ix = J.JOINT_INDEX
    for s in ("left", "right"):
        for n in ("collar", "shoulder", "elbow", "wrist"):
            w[ix[f"{s}_{n}"], 0] = 4.0  # twist about the arm (x) is barely visible
        w[ix[f"{s}_collar"]] *= 4.0
        w[ix[f"{s}_elbow"], 2] = 10.0  # the elbow is a hinge about y
        lo[ix[f"{s}_elbow"], 1], hi[ix[f"{s}_elbow"], 1] = (-2.7, 0.1) if s == "left" else (-0.1, 2.7)
        for n in ("hip", "knee", "ankle", "foot"):
            w[ix[f"{s}_{n}"], 1] = 4.0  # twist about the leg (y)
        w[ix[f"{s}_knee"], 1:] = 20.0  # the knee is a hinge about x
        lo[ix[f"{s}_knee"], 0], hi[ix[f"{s}_knee"], 0] = -0.05, 2.7
        lo[ix[f"{s}_hip"], 0], hi[ix[f"{s}_hip"], 0] = -2.6, 0.9  # the thigh swings back < ~50 deg
        w[ix[f"{s}_foot"]] *= 3.0
        for f in ("index", "middle", "ring", "pinky"):
            for k in (2, 3):
                j = ix[f"{s}_{f}{k}"]
                w[j, :2] = 5.0  # fingers curl about z only
                lo[j, 2], hi[j, 2] = (-2.0, 0.15) if s == "left" else (-0.15, 2.0)
    for n in ("spine1", "spine2", "spine3"):
        w[ix[n]] = 3.0
    return mean, w, lo, hi


def forward_kinematics(rot: Tensor, rest_joints: Tensor) -> tuple[Tensor, Tensor]:
    """Local rotations [(K,) J, 3, 3], rest joints [(K,) J, 3] -> (world rotations [(K,) J, 3, 3],
    posed joints [(K,) J, 3]); K: an optional batch of bodies (the focal search's candidates)."""
    one = rot.dim() == 3
    frames, _ = transform_chain(rot[None] if one else rot, rest_joints[None] if one else rest_joints, J.PARENTS)
    frames = frames[0] if one else frames
    return frames[..., :3, :3], frames[..., :3, 3]


def skin(points: Tensor, weights: Tensor, rw: Tensor, pj: Tensor, rest_joints: Tensor) -> Tensor:
    """LBS of rest points [(K,) N, 3] with weights [N, J], world rotations rw [(K,) J, 3, 3], posed
    joints pj [(K,) J, 3] and rest joints [(K,) J, 3] -> [(K,) N, 3]."""
    one = rw.dim() == 3
    t = pj - (rw @ rest_joints[..., None])[..., 0]  # [(K,) J, 3]
    bottom = rw.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(*rw.shape[:-2], 1, 4)
    transforms = torch.cat([torch.cat([rw, t[..., None]], -1), bottom], -2)
    if one:
        return skin_points(points[None], weights, transforms[None])[0][0]
    return skin_points(points, weights, transforms)[0]


def _shaped(rest: Tensor, dirs: Tensor, betas: Tensor) -> Tensor:
    """rest [N, 3] + shape directions [N, 3, S] times betas [S] or [K, S] -> [(K,) N, 3]."""
    if betas.dim() == 1:
        return rest + dirs @ betas
    return rest + (dirs @ betas[:, None, :, None])[..., 0]


class FitBody:
    """The arrays of one body model that the optimiser needs, as torch tensors: rest joints
    and their shape directions, landmark vertices, silhouette surface samples."""

    def __init__(self, body: BodyModelData, num_betas: int = 10, sil_points: int = 2000, seed: int = 0):
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.data = body
        s = min(num_betas, body.num_betas)
        self.num_betas = s
        v = np.asarray(body.v_template, np.float64)
        sd = np.asarray(body.shapedirs[..., :s], np.float64)
        jreg = np.asarray(body.j_regressor, np.float64)
        jrest, jdirs = jreg @ v, np.einsum("jv,vcs->jcs", jreg, sd)
        self.j_rest, self.j_dirs = t(jrest), t(jdirs)  # [J, 3], [J, 3, S]
        self.beta_scale = t(body.shape_std[:s] if body.shape_std is not None else np.ones(s))
        hm = body.hands_mean if body.hands_mean is not None else np.zeros(J.HAND_POSE_SIZE)
        self.hands_mean = t(hm).reshape(-1, 3)  # [30, 3]
        self.pose_corr = correspondence(body, [POSE_TARGETS[n] for n in MP_POSE_NAMES])
        self.hand_corr = {side: correspondence(body, [hand_targets(side)[n] for n in MP_HAND_NAMES]) for side in ("left", "right")}
        # Landmark points: the vertex targets, then the joint targets with an offset (rigidly on their bone).
        corrs = [self.pose_corr, *self.hand_corr.values()]
        vidx = sorted({int(i) for c in corrs for i in c.index[c.is_vertex]})
        jpts = sorted({(int(c.index[i]), tuple(c.offset[i])) for c in corrs for i in range(len(c.index)) if c.is_joint_point(i)})
        self._lm_rows = {("v", i): r for r, i in enumerate(vidx)} | {("j", j, *o): len(vidx) + r for r, (j, o) in enumerate(jpts)}
        onehot = np.eye(body.lbs_weights.shape[1])
        jj, jo = np.array([j for j, _ in jpts], np.int64), np.array([o for _, o in jpts], np.float64).reshape(-1, 3)
        self.lm_rest = t(np.concatenate([v[vidx], jrest[jj] + jo]))
        self.lm_dirs = t(np.concatenate([sd[vidx], jdirs[jj]]))
        self.lm_w = t(np.concatenate([np.asarray(body.lbs_weights)[vidx], onehot[jj]]))
        # Area-uniform surface samples for the silhouette term.
        rng = np.random.default_rng(seed)
        tri = v[body.faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        self.surface_area = float(area.sum())
        fi = rng.choice(len(area), sil_points, p=area / area.sum())
        b = rng.dirichlet(np.ones(3), sil_points)
        fv = body.faces[fi]
        mix = lambda a: np.einsum("nk,nk...->n...", b, a[fv])  # noqa: E731
        self.sil_rest, self.sil_dirs = t(mix(v)), t(mix(sd))
        self.sil_w = t(mix(np.asarray(body.lbs_weights, np.float64)))
        mean, pw, lo, hi = _pose_weights()
        self.pose_mean, self.pose_w, self.pose_lo, self.pose_hi = t(mean), t(pw), t(lo), t(hi)
        self.spheres = SphereProxies(body)

    def lm_row(self, corr: Correspondence, i: int) -> int | None:
        """The landmark-point row of correspondence entry i; None for a plain joint."""
        if corr.is_vertex[i]:
            return self._lm_rows[("v", int(corr.index[i]))]
        if corr.is_joint_point(i):
            return self._lm_rows[("j", int(corr.index[i]), *tuple(corr.offset[i]))]
        return None

    def forward(self, betas: Tensor, full_pose: Tensor, trans: Tensor, silhouette: bool = False):
        """betas [(K,) S], full_pose [(K,) J, 3], trans [(K,) 3] -> (joints [(K,) J, 3], landmark
        vertices [(K,) L, 3], silhouette samples [(K,) N, 3] or None, interpenetration [(K,)] (m^2)),
        world frame; K: an optional batch of bodies."""
        rest_j = _shaped(self.j_rest, self.j_dirs, betas)
        rw, pj = forward_kinematics(axis_angle_to_matrix(full_pose), rest_j)
        t = trans[..., None, :]
        lm = skin(_shaped(self.lm_rest, self.lm_dirs, betas), self.lm_w, rw, pj, rest_j) + t
        sil = None
        if silhouette:
            sil = skin(_shaped(self.sil_rest, self.sil_dirs, betas), self.sil_w, rw, pj, rest_j) + t
        return pj + t, lm, sil, self.spheres.penetration(rw, pj)


class _Adam:
    """Minimal Adam (torch.optim's first construction costs ~1.5 s of imports on CPU)."""

    def __init__(self, params: list[Tensor], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params, self.b1, self.b2, self.eps, self.t = params, betas[0], betas[1], eps, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self, lr: float) -> None:
        self.t += 1
        c1, c2 = 1 - self.b1 ** self.t, 1 - self.b2 ** self.t
        for p, m, v in zip(self.params, self.m, self.v):
            if p.grad is None:
                continue
            m.mul_(self.b1).add_(p.grad, alpha=1 - self.b1)
            v.mul_(self.b2).addcmul_(p.grad, p.grad, value=1 - self.b2)
            p.sub_(lr * (m / c1) / ((v / c2).sqrt() + self.eps))


def _gm(residual_sq: Tensor, sigma: float) -> Tensor:
    """sigma^2 * Geman-McClure: ~ r^2 for small r, saturates at sigma^2."""
    s2 = sigma * sigma
    return s2 * residual_sq / (residual_sq + s2)


class _Targets:
    """Keypoint targets stacked for the loss: body (33) then left and right hands (21 each)."""

    def __init__(self, fb: FitBody, obs: Observation):
        rows_j, rows_v, xy, conf, w, is_v = [], [], [], [], [], []
        groups = [("pose", fb.pose_corr, obs.keypoints)]
        for side in ("left", "right"):
            hk = obs.hands.get(side)
            if hk is not None:
                groups.append((side, fb.hand_corr[side], hk))
        hands_found = {g[0] for g in groups[1:]}
        self.hand_rows = []
        for name, corr, kp in groups:
            kp = np.asarray(kp, np.float64)
            for i in range(len(kp)):
                wt = corr.weight[i]
                if name == "pose" and MP_POSE_NAMES[i].split("_")[0] in hands_found and \
                        MP_POSE_NAMES[i].split("_", 1)[1] in ("index", "pinky", "thumb"):
                    wt = 0.0  # the hand detector's points replace the pose's rough hand points
                if name != "pose":
                    self.hand_rows.append(len(xy))
                row = fb.lm_row(corr, i)
                is_v.append(row is not None)
                rows_j.append(int(corr.index[i]) if row is None else 0)
                rows_v.append(0 if row is None else row)
                xy.append(kp[i, :2])
                c = kp[i, 2] if kp[i, 2] > 0.2 else 0.0
                conf.append(c)
                w.append(wt)
        self.is_v = torch.tensor(is_v)
        self.rows_j = torch.tensor(rows_j)
        self.rows_v = torch.tensor(rows_v)
        self.xy = torch.tensor(np.array(xy), dtype=torch.float32)
        self.conf = torch.tensor(np.array(conf), dtype=torch.float32)
        self.weight = torch.tensor(np.array(w), dtype=torch.float32)
        self.is_hand = torch.zeros(len(xy), dtype=torch.bool)
        self.is_hand[self.hand_rows] = True
        self.hands_found = hands_found

    def points(self, joints: Tensor, lm: Tensor) -> Tensor:
        """joints [(K,) J, 3], landmark vertices [(K,) L, 3] -> the targets' model points [(K,) N, 3]."""
        return torch.where(self.is_v[:, None], lm[..., self.rows_v, :], joints[..., self.rows_j, :])


def world_to_cam(p: Tensor) -> Tensor:
    return p * torch.tensor([1.0, -1.0, -1.0], dtype=p.dtype)


def _initial_trans(fb: FitBody, obs: Observation, f: float, cx: float, cy: float,
                   side_on: bool = True) -> tuple[np.ndarray, float]:
    """Translation placing the rest torso in front of the camera, and its heading (yaw about +y):
    0, or pi for a person seen from the back (their left shoulder on the image's left), or, with
    side_on, for a person seen side-on (the shoulders closer across the image than SIDE_ON_RATIO
    of their width at the torso's scale), the heading whose cosine is that ratio, turned to the
    side the nose points to. (Started frontal, the optimiser turned side-on people only ~80 of
    the 90 degrees: the 2-D keypoints hardly change with the heading there; docs/FIT.md.)"""
    kp = obs.keypoints
    g = lambda n: kp[MP_POSE_INDEX[n]]  # noqa: E731
    jr = fb.j_rest.numpy()
    ji = J.JOINT_INDEX
    sh = [g("left_shoulder"), g("right_shoulder")]
    hp = [g("left_hip"), g("right_hip")]
    sh3 = 0.5 * (jr[ji["left_shoulder"]] + jr[ji["right_shoulder"]])
    hp3 = 0.5 * (jr[ji["left_hip"]] + jr[ji["right_hip"]])
    width_m = np.linalg.norm(jr[ji["left_shoulder"]] - jr[ji["right_shoulder"]])
    turned = None
    if min(p[2] for p in sh + hp) > 0.3:
        anchor2 = 0.25 * sum(p[:2] for p in sh + hp)
        anchor3 = 0.5 * (sh3 + hp3)
        size_px = np.linalg.norm(0.5 * (sh[0][:2] + sh[1][:2]) - 0.5 * (hp[0][:2] + hp[1][:2]))
        size_m = np.linalg.norm(sh3 - hp3)
        ratio = float((sh[0][0] - sh[1][0]) / max(size_px * width_m / size_m, 1.0))
        nose_dx = g("nose")[0] - 0.5 * (sh[0][0] + sh[1][0])
        if side_on and abs(ratio) < SIDE_ON_RATIO and g("nose")[2] > 0.3 and abs(nose_dx) > 0.05 * size_px:
            turned = math.copysign(math.acos(ratio), nose_dx)
    else:
        anchor2, anchor3 = 0.5 * (sh[0][:2] + sh[1][:2]), sh3
        size_px = max(np.linalg.norm(sh[0][:2] - sh[1][:2]), 1.0)
        size_m = width_m
    d = float(np.clip(f * size_m / max(size_px, 1.0), 0.5, 60.0))
    p_cam = np.array([(anchor2[0] - cx) / f * d, (anchor2[1] - cy) / f * d, d])
    yaw = math.pi if sh[0][0] < sh[1][0] - 0.1 * max(size_px, 1.0) else 0.0
    if turned is not None:
        yaw = turned
    anchor3 = Q.rotate(Q.from_axis(1, yaw), anchor3)  # the rest anchor turned by the heading
    return CAM_R.T @ p_cam - anchor3, yaw


def fit_smplify(body: BodyModelData | FitBody, obs: Observation, config: FitConfig | None = None,
                focal_px: float | None = None) -> SmplifyOutput:
    """Fit `body` to `obs`. focal_px fixes the focal (pixels); otherwise config decides.
    Runs on torch's current threads, never changing them (fit_image's `threads` may, on request)."""
    return _fit(body, obs, config or FitConfig(), focal_px)


@dataclass(frozen=True)
class Stage:
    """One stage of the fit: what it optimises and which energy terms it minimises (the focal
    length, when it is free, is optimised and priored in every stage)."""

    variables: tuple[str, ...]  # of _Variables, in this order (+ log_f when the focal is free)
    terms: tuple[str, ...]  # of ENERGY, summed in this order (+ "focal" when the focal is free)
    torso_keypoints: bool = False  # stage 0: the torso keypoints lead, the limbs' pull is weak
    bone3d_scale: float = 1.0  # weight of the metric-landmark bone directions in this stage


# The schedule: global orientation + translation on the torso, then the body pose, then shape,
# hands and the silhouette (cfg.iters[i] and cfg.gm_sigma[i] per stage).
STAGES: tuple[Stage, ...] = (
    Stage(("go", "trans"), ("kp",), torso_keypoints=True),
    Stage(("go", "trans", "body_pose"), ("kp", "pose", "gmm", "limits", "collision", "bone3d")),
    Stage(("go", "trans", "body_pose", "z_betas", "hands"),
          ("kp", "pose", "gmm", "limits", "collision", "bone3d", "shape", "hand_prior", "sil"), bone3d_scale=0.5),
)

# Fixed scalings that put the terms on one scale: keypoint and silhouette residuals are squared
# fractions of the person's size (1e-4 = 1 %); a 1 cm overlap of one sphere pair ~ a 1 % keypoint
# error; the joint limits and the focal range are near-hard walls.
KP_SCALE = 1e-4
SIL_SCALE = 1e-4
COLLISION_SCALE = 1e4
LIMITS_SCALE = 100.0
BONE3D_SCALE = 10.0
UPPER_BODY_LEGS_WEIGHT = 1.0  # upper-body photos: the unseen legs stay at the prior mean
FOCAL_RANGE_WEIGHT = 10.0


@dataclass
class _Variables:
    """The optimised tensors (leaves with requires_grad)."""

    go: Tensor  # [3] global orientation
    body_pose: Tensor  # [21, 3]
    hands: Tensor  # [30, 3] absolute hand rotations
    z_betas: Tensor  # [S] shape in units of the body's per-component scale
    trans: Tensor  # [3]
    log_f: Tensor  # [1] log of focal / prior focal

    def full_pose(self) -> Tensor:
        """[(K,) J, 3]: the pose groups at their joints (the face joints stay zero)."""
        pose = torch.zeros(*self.go.shape[:-1], J.NUM_JOINTS, 3)
        pose[..., 0, :] = self.go
        pose[..., BODY.joints, :] = self.body_pose
        pose[..., list(J.HAND_JOINTS), :] = self.hands
        return pose


@dataclass
class _Problem:
    """What the energy terms read besides the variables: the observation, fixed for the fit."""

    fb: "FitBody"
    obs: Observation
    cfg: FitConfig
    tg: "_Targets"
    f_prior: float | Tensor  # pixels; [K, 1] in the focal search (one focal per candidate)
    cx: float
    cy: float
    person_px: float  # the person's size in the photo (pixels)
    fit_focal: bool
    hand_mask: Tensor  # [30, 1] 1 where that hand was detected
    bones: tuple[Tensor, Tensor, Tensor, Tensor] | None  # joint a, joint b, metric depth target, weight
    sil_target: SilhouetteTarget | None
    legs: list[int]  # body_pose rows of the legs
    torso_w: Tensor  # per-keypoint weights of stage 0


@dataclass
class _Evaluation:
    """The body posed by the variables, shared by the terms of one step."""

    stage: int
    pose: Tensor  # [J, 3]
    joints: Tensor
    landmarks: Tensor
    sil: Tensor | None  # silhouette points (world) or None
    pen: Tensor  # sphere interpenetration
    f: Tensor  # focal (pixels) [(K,) 1]


def _e_keypoints(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    """Geman-McClure keypoint reprojection, confidence- and target-weighted."""
    uv = render.project_t(world_to_cam(p.tg.points(e.joints, e.landmarks)), e.f, e.f, p.cx, p.cy)
    r2 = ((uv - p.tg.xy) ** 2).sum(-1) / p.person_px ** 2
    stage_w = p.torso_w if STAGES[e.stage].torso_keypoints else torch.where(p.tg.is_hand, p.cfg.w_hand, 1.0)
    wk = p.tg.conf * p.tg.weight * stage_w
    return p.cfg.w_kp * (wk * _gm(r2, sigma)).sum(-1) / wk.sum().clamp_min(1e-6) / KP_SCALE


def _e_pose(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    """Per-joint, per-axis L2 pose prior about the prior mean (body joints)."""
    body = slice(1, BODY.joints.stop)
    d = e.pose[..., body, :] - p.fb.pose_mean[body]
    out = p.cfg.w_pose * (p.fb.pose_w[body] * d ** 2).sum((-2, -1))
    if p.obs.upper_body_only:
        out = out + UPPER_BODY_LEGS_WEIGHT * (d[..., p.legs, :] ** 2).sum((-2, -1))
    return out


def _e_gmm(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    """The mixture pose prior learned from motion capture (pose_prior.py), in nats."""
    if p.cfg.w_gmm <= 0:
        return e.pose.new_zeros(e.pose.shape[:-2])
    return p.cfg.w_gmm * load_prior().energy(e.pose)


def _e_limits(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    lim = torch.relu(p.fb.pose_lo - e.pose) + torch.relu(e.pose - p.fb.pose_hi)
    return p.cfg.w_limits * (lim ** 2).sum((-2, -1)) * LIMITS_SCALE


def _e_collision(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    return p.cfg.w_collision * e.pen * COLLISION_SCALE


def _e_bone3d(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor | None:
    """The depth part of each bone direction against the metric landmarks (x, y are the 2-D
    keypoints' job)."""
    if p.bones is None or p.cfg.w_bone3d <= 0:
        return None
    a, b, target_dz, conf = p.bones
    d = world_to_cam(e.joints[..., b, :] - e.joints[..., a, :])
    dz = d[..., 2] / d.norm(dim=-1).clamp_min(1e-6)
    return (p.cfg.w_bone3d * (conf * (dz - target_dz) ** 2).sum(-1) / conf.sum() * STAGES[e.stage].bone3d_scale
            * BONE3D_SCALE)


def _e_shape(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    return p.cfg.w_shape * (v.z_betas ** 2).sum(-1)


def _e_hand_prior(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    dh = (v.hands - p.fb.hands_mean) * p.hand_mask
    return p.cfg.w_hand_prior * (p.fb.pose_w[J.HAND_JOINTS[0]:] * dh ** 2).sum((-2, -1))


def _e_silhouette(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor | None:
    """Geman-McClure of the body's silhouette points outside the mask + the mask not covered."""
    if e.sil is None:
        return None
    outside, cover = p.sil_target.distances(render.project_t(world_to_cam(e.sil), e.f, e.f, p.cx, p.cy))
    o2, c2 = (outside / p.person_px) ** 2, (cover / p.person_px) ** 2
    cfg = p.cfg
    return cfg.w_sil * (_gm(o2, cfg.sil_sigma).mean(-1) + cfg.w_cover * _gm(c2, cfg.cover_sigma).mean(-1)) / SIL_SCALE


def _e_focal(p: _Problem, v: _Variables, e: _Evaluation, sigma: float) -> Tensor:
    """Log-focal prior + a wall at the full-frame-equivalent focal range."""
    fmm = e.f * FULL_FRAME_DIAG_MM / math.hypot(*p.obs.image_size)
    lo, hi = p.cfg.focal_mm_range
    return (p.cfg.w_focal * (v.log_f ** 2).sum(-1)
            + FOCAL_RANGE_WEIGHT * (torch.relu(lo - fmm) / lo + torch.relu(fmm - hi) / hi).sum(-1) ** 2)


ENERGY = {"kp": _e_keypoints, "pose": _e_pose, "gmm": _e_gmm, "limits": _e_limits, "collision": _e_collision, "bone3d": _e_bone3d,
          "shape": _e_shape, "hand_prior": _e_hand_prior, "sil": _e_silhouette, "focal": _e_focal}


def _metric_bones(obs: Observation) -> tuple[Tensor, Tensor, Tensor, Tensor] | None:
    """The usable bones of the metric landmarks: (joint a, joint b, depth target, weight)."""
    dz, w = metric_bone_depths(obs.world, np.asarray(obs.keypoints, np.float64))
    use = np.nonzero(w > 0)[0]
    if not use.size:
        return None
    joint = lambda name: J.JOINT_INDEX[POSE_TARGETS[name].name]  # noqa: E731
    return (torch.tensor([joint(MP_BONES[k][0]) for k in use], dtype=torch.long),
            torch.tensor([joint(MP_BONES[k][1]) for k in use], dtype=torch.long),
            torch.tensor(dz[use], dtype=torch.float32), torch.tensor(w[use], dtype=torch.float32))


def _problem(fb: "FitBody", obs: Observation, cfg: FitConfig, focal_px: float | None) -> _Problem:
    W, H = obs.image_size
    tg = _Targets(fb, obs)
    ys, xs = np.nonzero(np.asarray(obs.mask) > 0.5)
    person_px = float(max(ys.max() - ys.min(), xs.max() - xs.min(), 8)) if xs.size else float(max(W, H))
    hand_mask = torch.zeros(30, 1)
    if "left" in tg.hands_found:
        hand_mask[:15] = 1.0
    if "right" in tg.hands_found:
        hand_mask[15:] = 1.0
    torso_names = {"left_shoulder", "right_shoulder", "left_hip", "right_hip"}
    torso_w = torch.tensor([1.0 if n in torso_names else 0.2 if POSE_TARGETS[n].kind == "vertex" else 0.0
                            for n in MP_POSE_NAMES] + [0.0] * (len(tg.xy) - 33))
    return _Problem(fb=fb, obs=obs, cfg=cfg, tg=tg, f_prior=focal_px or focal_from_mm(cfg.focal_mm or cfg.focal_mm_prior, W, H),
                    cx=W / 2.0, cy=H / 2.0, person_px=person_px, fit_focal=focal_px is None and cfg.focal_mm is None,
                    hand_mask=hand_mask, bones=_metric_bones(obs),
                    sil_target=SilhouetteTarget(obs.mask, cfg.sil_grid) if cfg.w_sil > 0 else None,
                    legs=[J.JOINT_INDEX[f"{s}_{n}"] - 1 for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")],
                    torso_w=torso_w)


def _run_stage(p: _Problem, v: _Variables, stage: int, losses: dict[str, float],
               timings: dict[str, float]) -> dict[str, Tensor]:
    """Optimise one stage; returns its terms at the last step (detached: [] or [K] for a batch
    of candidates, whose energies are summed for the step and recorded in `losses` only when
    unbatched)."""
    iters = p.cfg.iters[stage]
    if iters <= 0:
        return {}
    ts = time.perf_counter()
    st = STAGES[stage]
    names = [n for n in st.variables if n != "hands" or p.tg.hands_found] + (["log_f"] if p.fit_focal else [])
    params = [getattr(v, n) for n in names]
    terms_of_stage = st.terms + (("focal",) if p.fit_focal else ())
    opt = _Adam(params)
    sigma = p.cfg.gm_sigma[stage]
    silhouette = "sil" in st.terms and p.sil_target is not None
    for it in range(iters):
        for p_ in params:
            p_.grad = None
        pose = v.full_pose()
        joints, lm, sil, pen = p.fb.forward(v.z_betas * p.fb.beta_scale, pose, v.trans, silhouette=silhouette)
        e = _Evaluation(stage, pose, joints, lm, sil, pen, p.f_prior * torch.exp(v.log_f))
        terms: dict[str, Tensor] = {}
        for name in terms_of_stage:
            value = ENERGY[name](p, v, e, sigma)
            if value is not None:
                terms[name] = value
        loss = None
        for value in terms.values():
            loss = value if loss is None else loss + value
        loss.sum().backward()
        if v.hands.grad is not None:
            v.hands.grad *= p.hand_mask
        opt.step(p.cfg.lr * (0.1 + 0.45 * (1.0 + math.cos(math.pi * it / iters))))
    if v.go.dim() == 1:
        losses.update({f"s{stage}_{k}": float(t.detach()) for k, t in terms.items()})
    timings[f"stage{stage}"] = time.perf_counter() - ts
    return {k: t.detach() for k, t in terms.items()}


def _fit(body: BodyModelData | FitBody, obs: Observation, cfg: FitConfig, focal_px: float | None) -> SmplifyOutput:
    t0 = time.perf_counter()
    fb = body if isinstance(body, FitBody) else FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    torch.manual_seed(cfg.seed)
    p = _problem(fb, obs, cfg, focal_px)
    if p.fit_focal and cfg.focal_search_mm:
        return _fit_focal_search(fb, p, t0)
    trans0, yaw = _initial_trans(fb, obs, p.f_prior, p.cx, p.cy)
    v = _Variables(go=torch.tensor([0.0, yaw, 0.0], requires_grad=True),
                   body_pose=fb.pose_mean[BODY.joints].clone().requires_grad_(True),
                   hands=fb.hands_mean.clone().requires_grad_(True),
                   z_betas=torch.zeros(fb.num_betas, requires_grad=True),
                   trans=torch.tensor(trans0, dtype=torch.float32, requires_grad=True),
                   log_f=torch.zeros(1, requires_grad=True))
    losses: dict[str, float] = {}
    timings: dict[str, float] = {"setup": time.perf_counter() - t0}
    for stage in range(len(STAGES)):
        _run_stage(p, v, stage, losses, timings)
    with torch.no_grad():
        out = SmplifyOutput(
            full_pose=v.full_pose().numpy().astype(np.float64),
            betas=(v.z_betas * fb.beta_scale).numpy().astype(np.float64),
            trans=v.trans.numpy().astype(np.float64),
            focal=float(p.f_prior * torch.exp(v.log_f)),
            princpt=(p.cx, p.cy),
            losses=losses,
            timings=timings,
        )
    timings["total"] = time.perf_counter() - t0
    return out


def _candidates(fb: FitBody, p: _Problem, focals: list[float]) -> _Variables:
    """Start variables of K candidates [K, ...], one per focal (pixels): the same initial pose, each
    at its own initial depth. Frontal or from the back, never side-on: started side-on, the
    candidates of a side view end in different basins and the focal's energy profile turns to
    noise (on 40 side views of the runner's renders: root 12.3 -> 8.9 degrees, but focal error
    38 -> 49 %, docs/FIT.md)."""
    k = len(focals)
    starts = [_initial_trans(fb, p.obs, f, p.cx, p.cy, side_on=False) for f in focals]
    leaf = lambda a: a.clone().requires_grad_(True)  # noqa: E731
    return _Variables(go=leaf(torch.tensor([[0.0, starts[0][1], 0.0]] * k)),
                      body_pose=leaf(fb.pose_mean[BODY.joints].expand(k, -1, -1)),
                      hands=leaf(fb.hands_mean.expand(k, -1, -1)), z_betas=leaf(torch.zeros(k, fb.num_betas)),
                      trans=leaf(torch.tensor(np.array([t for t, _ in starts]), dtype=torch.float32)),
                      log_f=torch.zeros(k, 1))


def _rescaled_trans(fb: FitBody, z_betas: Tensor, trans: Tensor, ratio: float | Tensor) -> Tensor:
    """Translation [(K,) 3] moving the body along the camera rays to `ratio` times its depth (the
    camera is at the origin: the pelvis, at rest joint 0 + trans, is scaled)."""
    j0 = _shaped(fb.j_rest[:1], fb.j_dirs[:1], z_betas * fb.beta_scale)[..., 0, :]
    return ratio * (j0 + trans) - j0


def _reseed(fb: FitBody, p: _Problem, v: _Variables, energy: Tensor, worse: float = 2.0) -> None:
    """Candidates whose energy [K] is over `worse` times the best's are stuck in another basin
    (a flipped turn or limb, which does not depend on the focal): they restart from the best
    candidate's body, moved to their own focal's depth."""
    best = int(torch.argmin(energy))
    ratio = p.f_prior[:, 0] / p.f_prior[best, 0]  # [K]
    with torch.no_grad():
        redo = energy > worse * energy[best]
        moved = _rescaled_trans(fb, v.z_betas[best], v.trans[best], ratio[:, None])
        for name in ("go", "body_pose", "hands", "z_betas"):
            t = getattr(v, name)
            t[redo] = t[best].clone()
        v.trans[redo] = moved[redo]


def profile_minimum(mm: np.ndarray, energy: np.ndarray, reach: int = 2) -> float:
    """The focal (mm) at the minimum of the energy over log-focal: the vertex of the least-squares
    parabola through the best candidate and up to `reach` neighbours on each side (kept within
    them: no extrapolation past the grid), or the best candidate where that parabola has no
    minimum. Several neighbours average out one candidate's own local minimum."""
    x = np.log(np.asarray(mm, np.float64))
    e = np.asarray(energy, np.float64)
    i = int(np.argmin(e))
    lo, hi = max(0, i - reach), min(len(x), i + reach + 1)
    if hi - lo >= 3:
        a, b, _ = np.polyfit(x[lo:hi], e[lo:hi], 2)
        if a > 0:
            return float(np.exp(np.clip(-b / (2.0 * a), x[lo], x[hi - 1])))
    return float(mm[i])


def _fit_focal_search(fb: FitBody, p: _Problem, t0: float) -> SmplifyOutput:
    """The focal search (FitConfig.focal_search_mm): all stages for every candidate focal at once,
    the focal at the final energy's minimum, then the nearest candidate refined at that focal."""
    cfg = p.cfg
    W, H = p.obs.image_size
    mm = np.asarray(cfg.focal_search_mm, np.float64)
    focals = [focal_from_mm(m, W, H) for m in mm]
    q = replace(p, f_prior=torch.tensor(focals, dtype=torch.float32)[:, None], fit_focal=False)
    v = _candidates(fb, q, focals)
    timings: dict[str, float] = {"setup": time.perf_counter() - t0}
    terms: dict[str, Tensor] = {}
    for stage in range(len(STAGES)):
        terms = _run_stage(q, v, stage, {}, timings)
        if stage == len(STAGES) - 2:
            _reseed(fb, q, v, sum(terms.values()))
    centre = np.exp(np.log(mm).mean())
    energy = sum(terms.values()).numpy() + cfg.focal_search_prior * np.log(mm / centre) ** 2
    best_mm = profile_minimum(mm, energy)
    f = focal_from_mm(best_mm, W, H)
    k = int(np.argmin(np.abs(np.log(mm / best_mm))))
    with torch.no_grad():
        leaf = lambda t: t[k].clone().requires_grad_(True)  # noqa: E731
        one = _Variables(go=leaf(v.go), body_pose=leaf(v.body_pose), hands=leaf(v.hands), z_betas=leaf(v.z_betas),
                         trans=_rescaled_trans(fb, v.z_betas[k], v.trans[k], f / focals[k]).requires_grad_(True),
                         log_f=torch.zeros(1))
    last = len(STAGES) - 1
    iters = tuple(cfg.focal_refine_iters if i == last else 0 for i in range(len(STAGES)))
    r = replace(p, f_prior=f, fit_focal=False, cfg=replace(cfg, iters=iters, lr=0.2 * cfg.lr))
    losses: dict[str, float] = {}
    refine: dict[str, float] = {}  # its own: the batched stages' timings stay as they are
    _run_stage(r, one, last, losses, refine)
    timings["refine"] = refine[f"stage{last}"]
    with torch.no_grad():
        out = SmplifyOutput(full_pose=one.full_pose().numpy().astype(np.float64),
                            betas=(one.z_betas * fb.beta_scale).numpy().astype(np.float64),
                            trans=one.trans.numpy().astype(np.float64), focal=float(f), princpt=(p.cx, p.cy),
                            losses=losses, timings=timings,
                            focal_profile={"mm": [float(m) for m in mm], "energy": [float(e) for e in energy],
                                           "chosen_mm": best_mm})
    timings["total"] = time.perf_counter() - t0
    return out


def fit_smplify_joint(fb: FitBody, observations: list[Observation], starts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                      focals_px: list[float], config: FitConfig | None = None, iters: int = 40) -> list[SmplifyOutput]:
    """Several photos of one person refined together (fit/multi.py): ONE shape (betas, shared)
    and, per photo, its own global orientation, body and hand pose and translation (the relative
    orientation between the photos is free), from `starts`: per photo (full_pose [J, 3], betas [S],
    trans [3]) of its own fit in the level fitting camera's frame; the shared shape starts at their
    mean. The focal of each photo stays at focals_px (its own fit's). Energy: the sum over the
    photos of the last stage's terms (keypoints, pose, limits, collision, metric bones, hand
    prior, silhouette) + the shape prior once."""
    cfg = config or FitConfig()
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    s = fb.num_betas
    z0 = np.mean([np.asarray(b, np.float64)[:s] for _, b, _ in starts], 0) / fb.beta_scale.numpy()
    z_betas = torch.tensor(z0, dtype=torch.float32, requires_grad=True)
    problems, variables = [], []
    for obs, (pose, _, trans), f in zip(observations, starts, focals_px):
        pose_t = torch.as_tensor(np.asarray(pose), dtype=torch.float32)
        problems.append(_problem(fb, obs, cfg, f))
        variables.append(_Variables(go=pose_t[0].clone().requires_grad_(True),
                                    body_pose=pose_t[BODY.joints].clone().requires_grad_(True),
                                    hands=pose_t[list(J.HAND_JOINTS)].clone().requires_grad_(True),
                                    z_betas=z_betas, trans=torch.as_tensor(np.asarray(trans), dtype=torch.float32)
                                    .clone().requires_grad_(True), log_f=torch.zeros(1)))
    stage = len(STAGES) - 1
    terms_of_stage = [t for t in STAGES[stage].terms if t != "shape"]
    params = [z_betas] + [getattr(v, n) for p, v in zip(problems, variables)
                          for n in ("go", "trans", "body_pose", "hands") if n != "hands" or p.tg.hands_found]
    opt = _Adam(params)
    sigma = cfg.gm_sigma[stage]
    losses: dict[str, float] = {}
    for it in range(iters):
        for p_ in params:
            p_.grad = None
        loss = _e_shape(problems[0], variables[0], None, sigma)
        for i, (p, v) in enumerate(zip(problems, variables)):
            pose = v.full_pose()
            joints, lm, sil, pen = fb.forward(z_betas * fb.beta_scale, pose, v.trans, silhouette=p.sil_target is not None)
            e = _Evaluation(stage, pose, joints, lm, sil, pen, torch.tensor(p.f_prior))
            for name in terms_of_stage:
                value = ENERGY[name](p, v, e, sigma)
                if value is not None:
                    loss = loss + value
                    if it == iters - 1:
                        losses[f"p{i}_{name}"] = float(value.detach())
        loss.backward()
        for p, v in zip(problems, variables):
            if v.hands.grad is not None:
                v.hands.grad *= p.hand_mask
        opt.step(cfg.lr * 0.5 * (0.1 + 0.45 * (1.0 + math.cos(math.pi * it / iters))))
    total = time.perf_counter() - t0
    with torch.no_grad():
        betas = (z_betas * fb.beta_scale).numpy().astype(np.float64)
        return [SmplifyOutput(full_pose=v.full_pose().numpy().astype(np.float64), betas=betas,
                              trans=v.trans.numpy().astype(np.float64), focal=float(p.f_prior),
                              princpt=(p.cx, p.cy), losses=losses, timings={"total": total})
                for p, v in zip(problems, variables)]

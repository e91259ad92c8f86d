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
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from ..body import joints as J
from ..body.lbs import skin_points, transform_chain
from ..body.model import BodyModelData
from ..rotations import axis_angle_to_matrix
from . import render
from .collision import SphereProxies
from .silhouette import SilhouetteTarget
from .landmarks import MP_BONES, MP_HAND_NAMES, MP_POSE_INDEX, MP_POSE_NAMES, POSE_TARGETS, correspondence, hand_targets

CAM_R = np.diag([1.0, -1.0, -1.0])  # world -> camera rotation of the fitting camera
FULL_FRAME_DIAG_MM = 43.27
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
    gm_sigma: tuple[float, float, float] = (0.2, 0.1, 0.05)  # Geman-McClure scale, fraction of person size
    w_kp: float = 1.0
    w_hand: float = 0.5
    w_bone3d: float = 3.0
    w_sil: float = 1.5
    w_cover: float = 0.2  # mask-coverage half of the silhouette term: weak (masks include clothes and hair)
    sil_sigma: float = 0.05  # Geman-McClure scale of silhouette distances, fraction of person size
    cover_sigma: float = 0.03  # the same for the coverage half: mask far outside the body (clothes) stops pulling
    w_pose: float = 0.02
    w_limits: float = 5.0
    w_shape: float = 0.05  # with w_cover / cover_sigma: loose clothes do not inflate the body (docs/FIT.md)
    w_hand_prior: float = 0.01
    w_focal: float = 0.5
    w_collision: float = 1.0  # limb-vs-torso / leg-vs-leg sphere interpenetration (collision.py)
    sil_grid: int = 256  # long side of the mask distance-transform grid (cells)
    sil_points: int = 2000  # body surface samples projected for the silhouette term
    seed: int = 0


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
    """Local rotations [J, 3, 3], rest joints [J, 3] -> (world rotations [J, 3, 3], posed joints [J, 3])."""
    frames, _ = transform_chain(rot[None], rest_joints[None], J.PARENTS)
    return frames[0, :, :3, :3], frames[0, :, :3, 3]


def skin(points: Tensor, weights: Tensor, rw: Tensor, pj: Tensor, rest_joints: Tensor) -> Tensor:
    """LBS of rest points [N, 3] with weights [N, J], world rotations rw [J, 3, 3], posed joints
    pj [J, 3] and rest joints [J, 3] -> [N, 3]."""
    t = pj - (rw @ rest_joints[..., None])[..., 0]  # [J, 3]
    transforms = torch.cat([torch.cat([rw, t[..., None]], -1), rw.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(len(rw), 1, 4)], -2)
    return skin_points(points[None], weights, transforms[None])[0][0]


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
        self.j_rest = t(jreg @ v)  # [J, 3]
        self.j_dirs = t(np.einsum("jv,vcs->jcs", jreg, sd))  # [J, 3, S]
        self.beta_scale = t(body.shape_std[:s] if body.shape_std is not None else np.ones(s))
        hm = body.hands_mean if body.hands_mean is not None else np.zeros(J.HAND_POSE_SIZE)
        self.hands_mean = t(hm).reshape(-1, 3)  # [30, 3]
        self.pose_corr = correspondence(body, [POSE_TARGETS[n] for n in MP_POSE_NAMES])
        self.hand_corr = {side: correspondence(body, [hand_targets(side)[n] for n in MP_HAND_NAMES]) for side in ("left", "right")}
        vidx = sorted({int(i) for c in [self.pose_corr, *self.hand_corr.values()] for i in c.index[c.is_vertex]})
        self.lm_vertex = np.array(vidx, dtype=np.int64)
        self.lm_rest, self.lm_dirs, self.lm_w = t(v[vidx]), t(sd[vidx]), t(body.lbs_weights[vidx])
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

    def lm_row(self, vertex_ids: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.lm_vertex, vertex_ids)

    def forward(self, betas: Tensor, full_pose: Tensor, trans: Tensor, silhouette: bool = False):
        """betas [S], full_pose [J, 3], trans [3] -> (joints [J, 3], landmark vertices [L, 3],
        silhouette samples [N, 3] or None, interpenetration (m^2, scalar)), world frame."""
        rest_j = self.j_rest + self.j_dirs @ betas
        rw, pj = forward_kinematics(axis_angle_to_matrix(full_pose), rest_j)
        lm = skin(self.lm_rest + self.lm_dirs @ betas, self.lm_w, rw, pj, rest_j) + trans
        sil = None
        if silhouette:
            sil = skin(self.sil_rest + self.sil_dirs @ betas, self.sil_w, rw, pj, rest_j) + trans
        return pj + trans, lm, sil, self.spheres.penetration(rw, pj)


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
                is_v.append(bool(corr.is_vertex[i]))
                rows_j.append(int(corr.index[i]) if not corr.is_vertex[i] else 0)
                rows_v.append(int(fb.lm_row(np.array([corr.index[i]]))[0]) if corr.is_vertex[i] else 0)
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
        return torch.where(self.is_v[:, None], lm[self.rows_v], joints[self.rows_j])


def world_to_cam(p: Tensor) -> Tensor:
    return p * torch.tensor([1.0, -1.0, -1.0], dtype=p.dtype)


def focal_from_mm(mm: float, width: int, height: int) -> float:
    return mm * math.hypot(width, height) / FULL_FRAME_DIAG_MM


def _initial_trans(fb: FitBody, obs: Observation, f: float, cx: float, cy: float) -> tuple[np.ndarray, float]:
    """Translation placing the rest torso in front of the camera, and a yaw (0 or pi) for
    a person seen from the back (their left shoulder on the image's left)."""
    kp = obs.keypoints
    g = lambda n: kp[MP_POSE_INDEX[n]]  # noqa: E731
    jr = fb.j_rest.numpy()
    ji = J.JOINT_INDEX
    sh = [g("left_shoulder"), g("right_shoulder")]
    hp = [g("left_hip"), g("right_hip")]
    sh3 = 0.5 * (jr[ji["left_shoulder"]] + jr[ji["right_shoulder"]])
    hp3 = 0.5 * (jr[ji["left_hip"]] + jr[ji["right_hip"]])
    if min(p[2] for p in sh + hp) > 0.3:
        anchor2 = 0.25 * sum(p[:2] for p in sh + hp)
        anchor3 = 0.5 * (sh3 + hp3)
        size_px = np.linalg.norm(0.5 * (sh[0][:2] + sh[1][:2]) - 0.5 * (hp[0][:2] + hp[1][:2]))
        size_m = np.linalg.norm(sh3 - hp3)
    else:
        anchor2, anchor3 = 0.5 * (sh[0][:2] + sh[1][:2]), sh3
        size_px = max(np.linalg.norm(sh[0][:2] - sh[1][:2]), 1.0)
        size_m = np.linalg.norm(jr[ji["left_shoulder"]] - jr[ji["right_shoulder"]])
    d = float(np.clip(f * size_m / max(size_px, 1.0), 0.5, 60.0))
    p_cam = np.array([(anchor2[0] - cx) / f * d, (anchor2[1] - cy) / f * d, d])
    yaw = math.pi if sh[0][0] < sh[1][0] - 0.1 * max(size_px, 1.0) else 0.0
    if yaw:
        anchor3 = anchor3 * np.array([-1.0, 1.0, -1.0])
    return CAM_R.T @ p_cam - anchor3, yaw


def fit_smplify(body: BodyModelData | FitBody, obs: Observation, config: FitConfig | None = None,
                focal_px: float | None = None) -> SmplifyOutput:
    """Fit `body` to `obs`. focal_px fixes the focal (pixels); otherwise config decides."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # these tensors are tiny: threads only add overhead and contention
    try:
        return _fit(body, obs, config or FitConfig(), focal_px)
    finally:
        torch.set_num_threads(threads)


def _fit(body: BodyModelData | FitBody, obs: Observation, cfg: FitConfig, focal_px: float | None) -> SmplifyOutput:
    t0 = time.perf_counter()
    fb = body if isinstance(body, FitBody) else FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    torch.manual_seed(cfg.seed)
    W, H = obs.image_size
    cx, cy = W / 2.0, H / 2.0
    f_prior = focal_px or focal_from_mm(cfg.focal_mm or cfg.focal_mm_prior, W, H)
    fit_focal = focal_px is None and cfg.focal_mm is None
    tg = _Targets(fb, obs)
    ys, xs = np.nonzero(np.asarray(obs.mask) > 0.5)
    person_px = float(max(ys.max() - ys.min(), xs.max() - xs.min(), 8)) if xs.size else float(max(W, H))
    trans0, yaw = _initial_trans(fb, obs, f_prior, cx, cy)

    go = torch.tensor([0.0, yaw, 0.0], requires_grad=True)
    body_pose = fb.pose_mean[BODY.joints].clone().requires_grad_(True)
    hands = fb.hands_mean.clone().requires_grad_(True)  # [30, 3] absolute hand rotations
    z_betas = torch.zeros(fb.num_betas, requires_grad=True)
    trans = torch.tensor(trans0, dtype=torch.float32, requires_grad=True)
    log_f = torch.zeros(1, requires_grad=True)
    hand_mask = torch.zeros(30, 1)
    if "left" in tg.hands_found:
        hand_mask[:15] = 1.0
    if "right" in tg.hands_found:
        hand_mask[15:] = 1.0

    world = np.zeros((33, 3)) if obs.world is None else np.asarray(obs.world, np.float64)
    bones = []
    for a, b in MP_BONES:
        ia, ib = MP_POSE_INDEX[a], MP_POSE_INDEX[b]
        d = world[ib] - world[ia]
        c = min(obs.keypoints[ia, 2], obs.keypoints[ib, 2])
        if np.linalg.norm(d) > 1e-3 and c > 0.5:
            bones.append((J.JOINT_INDEX[POSE_TARGETS[a].name], J.JOINT_INDEX[POSE_TARGETS[b].name], d / np.linalg.norm(d), c))
    bone_a = torch.tensor([b[0] for b in bones], dtype=torch.long)
    bone_b = torch.tensor([b[1] for b in bones], dtype=torch.long)
    bone_d = torch.tensor(np.array([b[2] for b in bones]).reshape(-1, 3), dtype=torch.float32)
    bone_c = torch.tensor([b[3] for b in bones], dtype=torch.float32)

    sil_target = SilhouetteTarget(obs.mask, cfg.sil_grid) if cfg.w_sil > 0 else None
    legs = [J.JOINT_INDEX[f"{s}_{n}"] - 1 for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")]
    torso_names = {"left_shoulder", "right_shoulder", "left_hip", "right_hip"}
    stage1_w = torch.tensor([1.0 if n in torso_names else 0.2 if POSE_TARGETS[n].kind == "vertex" else 0.0
                             for n in MP_POSE_NAMES] + [0.0] * (len(tg.xy) - 33))

    def full_pose() -> Tensor:
        parts = [go[None], body_pose, torch.zeros(3, 3), hands]
        return torch.cat(parts, 0)

    losses: dict[str, float] = {}
    timings: dict[str, float] = {"setup": time.perf_counter() - t0}

    def run_stage(stage: int, params: list[Tensor], iters: int):
        if iters <= 0:
            return
        ts = time.perf_counter()
        opt = _Adam(params)
        sigma = cfg.gm_sigma[stage]
        for it in range(iters):
            for p_ in params:
                p_.grad = None
            betas = z_betas * fb.beta_scale
            pose = full_pose()
            joints, lm, sil, pen = fb.forward(betas, pose, trans, silhouette=stage == 2 and sil_target is not None)
            f = f_prior * torch.exp(log_f)
            pts = world_to_cam(tg.points(joints, lm))
            uv = render.project_t(pts, f, f, cx, cy)
            r2 = ((uv - tg.xy) ** 2).sum(-1) / person_px ** 2
            wk = tg.conf * tg.weight * (stage1_w if stage == 0 else torch.where(tg.is_hand, cfg.w_hand, 1.0))
            e_kp = cfg.w_kp * (wk * _gm(r2, sigma)).sum() / wk.sum().clamp_min(1e-6) / 1e-4
            loss = e_kp
            terms = {"kp": e_kp}
            if stage >= 1:
                jp = pose[1:BODY.joints.stop]
                e_pose = cfg.w_pose * (fb.pose_w[1:BODY.joints.stop] * (jp - fb.pose_mean[1:BODY.joints.stop]) ** 2).sum()
                lim = torch.relu(fb.pose_lo - pose) + torch.relu(pose - fb.pose_hi)
                e_lim = cfg.w_limits * (lim ** 2).sum() * 100
                if obs.upper_body_only:
                    e_pose = e_pose + 1.0 * ((jp - fb.pose_mean[1:BODY.joints.stop])[legs] ** 2).sum()
                e_col = cfg.w_collision * pen * 1e4  # 1 cm overlap of one pair ~ a 1 % keypoint error
                terms.update(pose=e_pose, limits=e_lim, collision=e_col)
                loss = loss + e_pose + e_lim + e_col
                if len(bones) and cfg.w_bone3d > 0:
                    d = world_to_cam(joints[bone_b] - joints[bone_a])
                    # only the depth part of each bone direction: x, y are the 2-D keypoints' job
                    dz = d[:, 2] / d.norm(dim=-1).clamp_min(1e-6)
                    e_b = cfg.w_bone3d * (bone_c * (dz - bone_d[:, 2]) ** 2).sum() / bone_c.sum() * (1.0 if stage == 1 else 0.5) * 10
                    terms["bone3d"] = e_b
                    loss = loss + e_b
            if stage == 2:
                e_shape = cfg.w_shape * (z_betas ** 2).sum()
                dh = (hands - fb.hands_mean) * hand_mask
                e_hand = cfg.w_hand_prior * (fb.pose_w[J.HAND_JOINTS[0]:] * dh ** 2).sum()
                terms.update(shape=e_shape, hand_prior=e_hand)
                loss = loss + e_shape + e_hand
                if sil is not None:
                    outside, cover = sil_target.distances(render.project_t(world_to_cam(sil), f, f, cx, cy))
                    o2, c2 = (outside / person_px) ** 2, (cover / person_px) ** 2
                    sg = cfg.sil_sigma
                    e_sil = cfg.w_sil * (_gm(o2, sg).mean() + cfg.w_cover * _gm(c2, cfg.cover_sigma).mean()) / 1e-4
                    terms["sil"] = e_sil
                    loss = loss + e_sil
            if fit_focal:
                fmm = f * FULL_FRAME_DIAG_MM / math.hypot(W, H)
                lo, hi = cfg.focal_mm_range
                e_f = cfg.w_focal * (log_f ** 2).sum() + 10.0 * (torch.relu(lo - fmm) / lo + torch.relu(fmm - hi) / hi).sum() ** 2
                loss = loss + e_f
                terms["focal"] = e_f
            loss.backward()
            if hands.grad is not None:
                hands.grad *= hand_mask
            opt.step(cfg.lr * (0.1 + 0.45 * (1.0 + math.cos(math.pi * it / iters))))
        losses.update({f"s{stage}_{k}": float(v.detach()) for k, v in terms.items()})
        timings[f"stage{stage}"] = time.perf_counter() - ts

    run_stage(0, [go, trans] + ([log_f] if fit_focal else []), cfg.iters[0])
    run_stage(1, [go, trans, body_pose] + ([log_f] if fit_focal else []), cfg.iters[1])
    p3 = [go, trans, body_pose, z_betas] + ([hands] if tg.hands_found else []) + ([log_f] if fit_focal else [])
    run_stage(2, p3, cfg.iters[2])
    with torch.no_grad():
        f = float(f_prior * torch.exp(log_f))
        out = SmplifyOutput(
            full_pose=full_pose().numpy().astype(np.float64),
            betas=(z_betas * fb.beta_scale).numpy().astype(np.float64),
            trans=trans.numpy().astype(np.float64),
            focal=f,
            princpt=(cx, cy),
            losses=losses,
            timings=timings,
        )
    timings["total"] = time.perf_counter() - t0
    return out

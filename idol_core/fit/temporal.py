"""The per-frame part of a video fit: the pose of one frame with the shape and the camera
fixed for the whole clip, warm-started from the previous frames (smplify's energy terms).

- `fit_clip_shape`: the full single-image fit (fit_smplify: shape, silhouette, focal) on a few
  good frames; the clip's betas are their mean, its focal their median.
- `fit_frame`: one frame. Cold (the first frame, or after the person was lost): smplify's
  stages 0 and 1 with the clip's shape. Warm: `iters` Adam steps on global orientation, body
  pose and translation from a prediction (the previous solution + half its last velocity),
  minimising keypoints + metric bones + pose prior + joint limits + interpenetration + a
  temporal term that keeps the pose near the prediction. Hands stay at the body's hand mean.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from ..body import joints as J
from ..body.lbs import skin_points, transform_chain
from ..rotations import axis_angle_to_matrix
from . import render
from .camera import focal_from_mm
from .landmarks import MP_BONES, MP_POSE_NAMES, POSE_TARGETS, metric_bone_depths
from .pose_prior import load_prior
from .smplify import (BODY, BONE3D_SCALE, COLLISION_SCALE, KP_SCALE, LIMITS_SCALE, STAGES, UPPER_BODY_LEGS_WEIGHT, FitBody,
                      FitConfig, Observation, _Adam, _gm, _initial_trans, _metric_bones, _Problem, _run_stage, _Targets,
                      _Variables, fit_smplify, profile_minimum, world_to_cam)

_LEGS = [J.JOINT_INDEX[f"{s}_{n}"] - 1 for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")]

WARM_STAGE = 1
COLD_YAWS = (0.0, math.pi / 2, -math.pi / 2, math.pi)  # heading offsets tried on a cold start  # the stage whose keypoint weighting / bone3d scale the warm steps use


@dataclass
class TemporalConfig:
    iters: int = 40  # steps per window
    window: int = 8  # frames fitted jointly
    lr: float = 0.06
    cold_iters: tuple[int, int] = (30, 60)  # smplify stages 0 and 1 on a cold start
    w_temporal: float = 20.0  # per rad^2 of body-pose change from the prediction
    w_temporal_root: float = 20.0  # per rad^2 of global-orientation change
    w_temporal_trans: float = 200.0  # per m^2 of translation change
    gm_sigma: float = 0.1  # Geman-McClure scale of the keypoints (fraction of the person's size)
    fit: FitConfig = field(default_factory=lambda: FitConfig(w_sil=0.0))


@dataclass
class FramePose:
    """One frame's solution."""

    go: np.ndarray  # [3] global orientation (axis-angle)
    body_pose: np.ndarray  # [21, 3]
    trans: np.ndarray  # [3] world
    loss: float = float("nan")

    def full_pose(self, hands_mean: np.ndarray) -> np.ndarray:
        """[55, 3] with the hands at hands_mean [30, 3] and the face joints zero."""
        pose = np.zeros((J.NUM_JOINTS, 3))
        pose[0] = self.go
        pose[BODY.joints] = self.body_pose
        pose[list(J.HAND_JOINTS)] = hands_mean
        return pose


@dataclass
class ClipShape:
    betas: np.ndarray  # [S]
    focal: float  # pixels
    per_frame_betas: np.ndarray  # [K, S]
    per_frame_focal: np.ndarray  # [K]


def fit_clip_shape(fb: FitBody, observations: list[Observation], cfg: FitConfig | None = None,
                   focal_px: float | None = None) -> ClipShape:
    """The clip's shape and focal from a few frames (each with a person mask). A searched focal
    (smplify's focal search) is the minimum of the frames' summed energy profiles: one frame's
    own local minima average out; else the frames' median."""
    outs = [fit_smplify(fb, obs, cfg or FitConfig(), focal_px) for obs in observations]
    betas = np.stack([o.betas for o in outs])
    focal = np.array([o.focal for o in outs])
    profiles = [o.focal_profile for o in outs]
    if focal_px is None and profiles and all(pr is not None for pr in profiles):
        mm = np.asarray(profiles[0]["mm"])
        w, h = observations[0].image_size
        clip_focal = focal_from_mm(profile_minimum(mm, np.sum([pr["energy"] for pr in profiles], 0)), w, h)
    else:
        clip_focal = float(np.median(focal))
    return ClipShape(betas.mean(0), clip_focal, betas, focal)


def _problem(fb: FitBody, obs: Observation, cfg: FitConfig, focal: float) -> _Problem:
    """smplify's problem without the silhouette: the person's size from the keypoint box."""
    w, h = obs.image_size
    tg = _Targets(fb, obs)
    kp = obs.keypoints[obs.keypoints[:, 2] > 0.3, :2]
    person_px = float(max(np.ptp(kp[:, 1]), np.ptp(kp[:, 0]), 8.0)) if len(kp) > 1 else float(max(w, h))
    torso = {"left_shoulder", "right_shoulder", "left_hip", "right_hip"}
    torso_w = torch.tensor([1.0 if n in torso else 0.2 if POSE_TARGETS[n].kind == "vertex" else 0.0 for n in MP_POSE_NAMES]
                           + [0.0] * (len(tg.xy) - 33))
    return _Problem(fb=fb, obs=obs, cfg=cfg, tg=tg, f_prior=focal, cx=w / 2.0, cy=h / 2.0, person_px=person_px,
                    fit_focal=False, hand_mask=torch.zeros(30, 1), bones=_metric_bones(obs), sil_target=None,
                    legs=[J.JOINT_INDEX[f"{s}_{n}"] - 1 for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")],
                    torso_w=torso_w)


def _variables(fb: FitBody, betas: np.ndarray, go, body_pose, trans) -> _Variables:
    t = lambda a: torch.as_tensor(np.asarray(a, np.float32)).clone()  # noqa: E731
    return _Variables(go=t(go).requires_grad_(True), body_pose=t(body_pose).requires_grad_(True),
                      hands=fb.hands_mean.clone(), z_betas=t(betas) / fb.beta_scale,
                      trans=t(trans).requires_grad_(True), log_f=torch.zeros(1))


def _result(v: _Variables, loss: float) -> FramePose:
    with torch.no_grad():
        return FramePose(v.go.numpy().astype(np.float64), v.body_pose.numpy().astype(np.float64),
                         v.trans.numpy().astype(np.float64), loss)


def fit_frame(fb: FitBody, obs: Observation, betas: np.ndarray, focal: float, cfg: TemporalConfig | None = None,
              prev: FramePose | None = None, prev2: FramePose | None = None) -> FramePose:
    """One frame's pose with the clip's betas [S] and focal (pixels). prev / prev2: the last
    two solutions (warm start and prediction); prev None: a cold start."""
    cfg = cfg or TemporalConfig()
    p = _problem(fb, obs, cfg.fit, focal)
    if prev is None:
        return _cold(fb, p, betas, cfg)
    return _warm(fb, p, betas, cfg, prev, prev2)


def _cold(fb: FitBody, p: _Problem, betas: np.ndarray, cfg: TemporalConfig) -> FramePose:
    """smplify's stages 0 and 1 from each of COLD_YAWS turns of the initial heading (a video's
    first frame may show the person from the side: one start at 0 / 180 degrees, as for
    photos, ends in a wrong turn); the lowest final energy wins."""
    trans0, yaw = _initial_trans(fb, p.obs, p.f_prior, p.cx, p.cy)
    p.cfg = replace(p.cfg, iters=(*cfg.cold_iters, 0))
    best = None
    for turn in COLD_YAWS:
        v = _variables(fb, betas, [0.0, yaw + turn, 0.0], fb.pose_mean[BODY.joints].numpy(), trans0)
        losses: dict[str, float] = {}
        for stage in (0, 1):
            _run_stage(p, v, stage, losses, {})
        out = _result(v, sum(val for k, val in losses.items() if k.startswith("s1_")))
        if best is None or out.loss < best.loss:
            best = out
    return best


def _warm(fb: FitBody, p: _Problem, betas: np.ndarray, cfg: TemporalConfig, prev: FramePose,
          prev2: FramePose | None) -> FramePose:
    return fit_window(fb, [p.obs], betas, p.f_prior, cfg, prev, prev2)[0]


class _Batch:
    """The per-frame observations of a window of B frames, stacked (no hands)."""

    def __init__(self, fb: FitBody, observations: list[Observation]):
        tgs = [_Targets(fb, replace(o, hands={"left": None, "right": None})) for o in observations]
        tg = tgs[0]
        self.is_v, self.rows_j, self.rows_v, self.weight = tg.is_v, tg.rows_j, tg.rows_v, tg.weight  # [N]
        self.xy = torch.stack([t.xy for t in tgs])  # [B, N, 2]
        self.conf = torch.stack([t.conf for t in tgs])  # [B, N]
        size = []
        for o in observations:
            kp = o.keypoints[o.keypoints[:, 2] > 0.3, :2]
            size.append(max(np.ptp(kp[:, 1]), np.ptp(kp[:, 0]), 8.0) if len(kp) > 1 else max(o.image_size))
        self.person_px = torch.tensor(size, dtype=torch.float32)  # [B]
        self.bone_a = torch.tensor([J.JOINT_INDEX[POSE_TARGETS[a].name] for a, _ in MP_BONES])
        self.bone_b = torch.tensor([J.JOINT_INDEX[POSE_TARGETS[b].name] for _, b in MP_BONES])
        dz, c = zip(*(metric_bone_depths(o.world, np.asarray(o.keypoints, np.float64)) for o in observations))
        self.bone_dz = torch.tensor(np.stack(dz), dtype=torch.float32)  # [B, M]
        self.bone_c = torch.tensor(np.stack(c), dtype=torch.float32)
        self.upper = torch.tensor([o.upper_body_only for o in observations], dtype=torch.float32)  # [B]
        self.cx, self.cy = observations[0].image_size[0] / 2.0, observations[0].image_size[1] / 2.0


def _batch_forward(fb: FitBody, z: torch.Tensor, pose: torch.Tensor, trans: torch.Tensor):
    """Shaped body (betas z [S]) posed by pose [B, 55, 3] + trans [B, 3] -> joints [B, 55, 3],
    landmark vertices [B, L, 3], world rotations [B, 55, 3, 3]."""
    b = pose.shape[0]
    rest_j = (fb.j_rest + fb.j_dirs @ z).expand(b, -1, -1)
    frames, transforms = transform_chain(axis_angle_to_matrix(pose), rest_j, J.PARENTS)
    lm, _ = skin_points((fb.lm_rest + fb.lm_dirs @ z).expand(b, -1, -1), fb.lm_w, transforms)
    return frames[..., :3, 3] + trans[:, None], lm + trans[:, None], frames[..., :3, :3]


def _window_energy(fb: FitBody, bt: _Batch, cfg: TemporalConfig, focal: float, z: torch.Tensor, pose: torch.Tensor, trans: torch.Tensor,
                   anchor: tuple[torch.Tensor, torch.Tensor] | None) -> torch.Tensor:
    """Sum over the window's frames of smplify's stage-1 terms (keypoints, metric bones, pose
    priors, joint limits, interpenetration; batched forms) + the temporal term: squared pose /
    orientation / translation change between consecutive frames (and from the anchor, the
    frame before the window)."""
    fc = cfg.fit
    joints, lm, rw = _batch_forward(fb, z, pose, trans)
    pts = torch.where(bt.is_v[None, :, None], lm[:, bt.rows_v], joints[:, bt.rows_j])
    uv = render.project_t(world_to_cam(pts), focal, focal, bt.cx, bt.cy)
    r2 = ((uv - bt.xy) ** 2).sum(-1) / bt.person_px[:, None] ** 2
    wk = bt.conf * bt.weight
    e_kp = fc.w_kp * ((wk * _gm(r2, cfg.gm_sigma)).sum(-1) / wk.sum(-1).clamp_min(1e-6)).sum() / KP_SCALE
    d = world_to_cam(joints[:, bt.bone_b] - joints[:, bt.bone_a])
    dz = d[..., 2] / d.norm(dim=-1).clamp_min(1e-6)
    e_bone = fc.w_bone3d * ((bt.bone_c * (dz - bt.bone_dz) ** 2).sum(-1) / bt.bone_c.sum(-1).clamp_min(1e-6)).sum() \
        * STAGES[WARM_STAGE].bone3d_scale * BONE3D_SCALE
    body = slice(1, BODY.joints.stop)
    dp = pose[:, body] - fb.pose_mean[body]
    e_pose = fc.w_pose * (fb.pose_w[body] * dp ** 2).sum() + UPPER_BODY_LEGS_WEIGHT * (bt.upper[:, None, None]
                                                                                        * dp[:, _LEGS] ** 2).sum()
    if fc.w_gmm > 0:  # the pose prior learned from motion capture (pose_prior.py), per frame
        e_pose = e_pose + fc.w_gmm * load_prior().energy(pose).sum()
    lim = torch.relu(fb.pose_lo - pose) + torch.relu(pose - fb.pose_hi)
    e_lim = fc.w_limits * (lim ** 2).sum() * LIMITS_SCALE
    e_col = fc.w_collision * fb.spheres.penetration(rw, joints).sum() * COLLISION_SCALE  # [B] per frame
    seq_p, seq_t = pose, trans
    if anchor is not None:
        seq_p, seq_t = torch.cat([anchor[0][None], pose]), torch.cat([anchor[1][None], trans])
    dpose = seq_p[1:] - seq_p[:-1]
    e_time = (cfg.w_temporal * (dpose[:, body] ** 2).sum() + cfg.w_temporal_root * (dpose[:, 0] ** 2).sum()
              + cfg.w_temporal_trans * ((seq_t[1:] - seq_t[:-1]) ** 2).sum())
    return e_kp + e_bone + e_pose + e_lim + e_col + e_time


def fit_window(fb: FitBody, observations: list[Observation], betas: np.ndarray, focal: float,
               cfg: TemporalConfig | None = None, prev: FramePose | None = None,
               prev2: FramePose | None = None) -> list[FramePose]:
    """Poses of B consecutive frames fitted jointly (one batched optimisation: B frames cost
    about as much as one), every frame started from the prediction of the frames before
    (prev + k/2 of its velocity), with the temporal term tying them to each other and to prev."""
    cfg = cfg or TemporalConfig()
    bt = _Batch(fb, observations)
    b = len(observations)
    z = torch.as_tensor(np.asarray(betas, np.float32))
    vel = np.zeros(3) if prev2 is None else 0.5 * (prev.trans - prev2.trans)
    go0 = np.repeat(prev.go[None], b, 0)
    bp0 = np.repeat(prev.body_pose[None], b, 0)
    tr0 = prev.trans[None] + np.arange(1, b + 1)[:, None] * vel[None]
    full0 = np.zeros((b, J.NUM_JOINTS, 3), np.float32)
    full0[:, 0], full0[:, BODY.joints] = go0, bp0
    full0[:, list(J.HAND_JOINTS)] = fb.hands_mean.numpy()
    pose = torch.tensor(full0, requires_grad=True)
    trans = torch.tensor(tr0, dtype=torch.float32, requires_grad=True)
    free = torch.zeros(J.NUM_JOINTS, 1)
    free[0], free[BODY.joints] = 1.0, 1.0
    full_prev = torch.as_tensor(prev.full_pose(fb.hands_mean.numpy()), dtype=torch.float32)
    anchor = (full_prev, torch.as_tensor(prev.trans, dtype=torch.float32))
    opt = _Adam([pose, trans])
    iters = cfg.iters
    for it in range(iters):
        pose.grad = trans.grad = None
        loss = _window_energy(fb, bt, cfg, focal, z, pose, trans, anchor)
        loss.backward()
        pose.grad *= free
        opt.step(cfg.lr * (0.2 + 0.4 * (1.0 + math.cos(math.pi * it / iters))))
    with torch.no_grad():
        pn, tn = pose.numpy().astype(np.float64), trans.numpy().astype(np.float64)
    return [FramePose(pn[i, 0].copy(), pn[i, BODY.joints].copy(), tn[i].copy(), float(loss.detach()) / b)
            for i in range(b)]

"""Foot-contact clean-up on a retargeted SMPL-X animation.

Contacts: frames where an ankle is slow (< speed m/s) and low (< floor + height above its
clip-wide floor, the 5th percentile of its height). Each contact run is pinned to its mean
ankle position, with linear blends in and out, by an analytic two-bone IK on hip and knee
(the knee stays in its current bend plane; the ankle keeps its world rotation so the foot
does not turn). Sliding is the mean horizontal ankle speed over contact frames.
"""
from __future__ import annotations

import numpy as np

from ..body import joints as J
from .. import quat as Q
from .skeleton import fk
from .smplx_rig import smplx_skeleton

_LEGS = {side: tuple(J.JOINT_INDEX[f"{side}_{n}"] for n in ("hip", "knee", "ankle")) for side in ("left", "right")}


def detect_contacts(ankle: np.ndarray, fps: float, speed: float = 0.3, height: float = 0.06, min_frames: int = 3) -> np.ndarray:
    """ankle [T, 3] positions -> [T] bool contact mask."""
    t = ankle.shape[0]
    if t < 3:
        return np.zeros(t, dtype=bool)
    vel = np.gradient(ankle, axis=0) * fps
    slow = np.linalg.norm(vel, axis=1) < speed
    low = ankle[:, 1] < np.percentile(ankle[:, 1], 5) + height
    mask = slow & low
    runs = _runs(mask)
    out = np.zeros(t, dtype=bool)
    for a, b in runs:
        if b - a >= min_frames:
            out[a:b] = True
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]))


def sliding(ankle: np.ndarray, contact: np.ndarray, fps: float) -> float:
    """Mean horizontal ankle speed (m/s) over consecutive contact frames (0 when none)."""
    both = contact[1:] & contact[:-1]
    if not both.any():
        return 0.0
    step = np.linalg.norm(np.diff(ankle[:, [0, 2]], axis=0), axis=1)
    return float(step[both].mean() * fps)


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, goal: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """New knee positions [N, 3] so that the hip-knee-ankle chain (lengths l1, l2) reaches the
    goal [N, 3] (clamped to reach), keeping the current bend plane."""
    d_vec = goal - hip
    d = np.linalg.norm(d_vec, axis=1, keepdims=True)
    d = np.clip(d, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    u = d_vec / np.maximum(np.linalg.norm(d_vec, axis=1, keepdims=True), 1e-9)
    pole = knee - hip
    pole = pole - np.sum(pole * u, 1, keepdims=True) * u
    weak = np.linalg.norm(pole, axis=1) < 1e-6
    if weak.any():  # straight leg: bend forward
        fwd = np.cross(u[weak], np.cross(np.array([0.0, 0.0, 1.0]), u[weak]))
        pole[weak] = fwd
    pole /= np.maximum(np.linalg.norm(pole, axis=1, keepdims=True), 1e-9)
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    return hip + a * u + h * pole


def clean_feet(local: np.ndarray, pelvis: np.ndarray, rest_joints: np.ndarray, fps: float, speed: float = 0.3,
               height: float = 0.06, blend_s: float = 0.1,
               contacts: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pin the feet during contacts. local [T, 55, 4], pelvis [T, 3] -> (local, pelvis, report);
    report has per-side contact frame counts and sliding (m/s) before and after. contacts:
    {"left": [T] bool, "right": ...} found by the caller (e.g. on a denoised path) instead of
    detect_contacts on the ankles here."""
    skel = smplx_skeleton(rest_joints)
    world, pos = fk(skel, local, pelvis)
    local = local.copy()
    t = local.shape[0]
    blend = max(1, int(round(blend_s * fps)))
    report: dict = {}
    par = J.PARENTS
    for side, (hi, ki, ai) in _LEGS.items():
        ankle = pos[:, ai]
        contact = contacts[side] if contacts is not None else detect_contacts(ankle, fps, speed, height)
        before = sliding(ankle, contact, fps)
        goal = ankle.copy()
        weight = np.zeros(t)
        for a, b in _runs(contact):
            pin = ankle[a:b].mean(0)
            lo, hi_ = max(0, a - blend), min(t, b + blend)
            w = np.ones(hi_ - lo)
            ramp_in = np.arange(lo, a)
            w[: a - lo] = (ramp_in - lo + 1) / (a - lo + 1)
            ramp_out = np.arange(b, hi_)
            w[b - lo:] = 1 - (ramp_out - b + 1) / (hi_ - b + 1)
            seg = slice(lo, hi_)
            better = w > weight[seg]
            goal[seg][better] = ((1 - w[:, None]) * ankle[seg] + w[:, None] * pin)[better]
            weight[seg] = np.maximum(weight[seg], w)
        frames = np.nonzero(weight > 0)[0]
        if len(frames):
            l1 = float(np.linalg.norm(rest_joints[ki] - rest_joints[hi]))
            l2 = float(np.linalg.norm(rest_joints[ai] - rest_joints[ki]))
            hp, kp, ap, g = pos[frames, hi], pos[frames, ki], pos[frames, ai], goal[frames]
            new_knee = two_bone_ik(hp, kp, ap, g, l1, l2)
            r_hip = Q.between(kp - hp, new_knee - hp)
            w_hip = Q.mul(r_hip, world[frames, hi])
            w_knee = Q.mul(r_hip, world[frames, ki])
            r_knee = Q.between(Q.rotate(r_hip, ap - kp), g - new_knee)
            w_knee = Q.mul(r_knee, w_knee)
            local[frames, hi] = Q.mul(Q.conj(world[frames, par[hi]]), w_hip)
            local[frames, ki] = Q.mul(Q.conj(w_hip), w_knee)
            local[frames, ai] = Q.mul(Q.conj(w_knee), world[frames, ai])
        _, pos_after = fk(skel, local, pelvis)
        report[side] = {"contact_frames": int(contact.sum()), "sliding_before_m_s": before,
                        "sliding_after_m_s": sliding(pos_after[:, ai], contact, fps)}
    return Q.canonical(Q.normalize(local)), pelvis, report

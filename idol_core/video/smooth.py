"""Offline temporal filtering of a fitted clip: gap filling and zero-phase smoothing.

Rotations are filtered in rotation space: each output is the normalised, weighted chordal
mean of the sign-aligned unit quaternions in a Gaussian window around it (the windowed
quaternion average; for the small frame-to-frame steps of video it equals a low-pass on the
rotation vectors relative to the local mean). Symmetric kernel: zero phase, no lag. Weights
per frame (the detection's confidence; ~0 for filled frames) let good frames dominate.
"""
from __future__ import annotations

import numpy as np

from .. import quat as Q


def continuous(q: np.ndarray) -> np.ndarray:
    """[T, ..., 4] unit quaternions with signs flipped so consecutive frames agree (q_t . q_t-1 >= 0)."""
    q = np.array(q, dtype=float)
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1.0
    return q


def _kernel(sigma: float) -> np.ndarray:
    r = max(1, int(np.ceil(3.0 * sigma)))
    x = np.arange(-r, r + 1, dtype=float)
    return np.exp(-0.5 * (x / max(sigma, 1e-6)) ** 2)


def gaussian_filter(x: np.ndarray, sigma: float, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted zero-phase Gaussian low-pass along axis 0 of x [T, ...] (sigma in frames;
    the truncated window renormalised at the clip's ends). sigma <= 0: x unchanged."""
    x = np.asarray(x, dtype=float)
    if sigma <= 0 or x.shape[0] < 2:
        return x.copy()
    t = x.shape[0]
    w = np.ones(t) if weights is None else np.maximum(np.asarray(weights, float), 1e-6)
    k = _kernel(sigma)
    r = len(k) // 2
    flat = x.reshape(t, -1)
    num = np.zeros_like(flat)
    den = np.zeros(t)
    for i, kv in enumerate(k):  # the sum over the window, one shift at a time ([T, D] each)
        s = i - r
        lo, hi = max(0, -s), min(t, t - s)
        if lo >= hi:  # a window wider than the clip
            continue
        num[lo:hi] += kv * w[lo + s:hi + s, None] * flat[lo + s:hi + s]
        den[lo:hi] += kv * w[lo + s:hi + s]
    return (num / den[:, None]).reshape(x.shape)


def smooth_rotations(q: np.ndarray, sigma: float, weights: np.ndarray | None = None) -> np.ndarray:
    """[T, J, 4] unit quaternions -> smoothed [T, J, 4] (see the module note)."""
    out = Q.normalize(gaussian_filter(continuous(q), sigma, weights))
    return Q.canonical(out)


def fill_gaps(q: np.ndarray, p: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames where valid [T] is False get rotations [T, J, 4] slerped and positions [T, 3]
    interpolated linearly between the nearest valid frames (held before the first / after the
    last). Needs at least one valid frame."""
    valid = np.asarray(valid, bool)
    idx = np.nonzero(valid)[0]
    if len(idx) == 0:
        raise ValueError("fill_gaps: no valid frame")
    q, p = np.array(q, float), np.array(p, float)
    for t in np.nonzero(~valid)[0]:
        k = np.searchsorted(idx, t)
        if k == 0 or k == len(idx):
            src = idx[0] if k == 0 else idx[-1]
            q[t], p[t] = q[src], p[src]
            continue
        a, b = idx[k - 1], idx[k]
        u = (t - a) / (b - a)
        q[t] = Q.slerp(q[a], q[b], u)
        p[t] = (1 - u) * p[a] + u * p[b]
    return q, p


def mean_acceleration(pos: np.ndarray, fps: float) -> float:
    """Jitter: mean |second difference| of joint positions [T, J, 3] (m/s^2)."""
    if pos.shape[0] < 3:
        return 0.0
    acc = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) * fps * fps
    return float(np.linalg.norm(acc, axis=-1).mean())

"""Vectorised numpy quaternion maths (wxyz, unit, active rotation), the one numpy home for the
motion pipeline, conventions.py and the add-on's read-back; same conventions as
idol_core.rotations, which is torch and batched for the networks (autograd).

Motion data is many small rotations per frame; numpy keeps the readers and the retargeter
free of torch dispatch overhead. tests/test_motion.py checks these against idol_core.rotations.
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-12


def identity(*shape: int) -> np.ndarray:
    """[*shape, 4] identity quaternions."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.maximum(n, _EPS)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product [..., 4] x [..., 4]: rotation a after b."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def conj(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (broadcasting)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def canonical(q: np.ndarray) -> np.ndarray:
    """Sign-fixed copy with w >= 0 (q and -q are the same rotation)."""
    return np.where(q[..., :1] < 0, -q, q)


def from_axis_angle(rv: np.ndarray) -> np.ndarray:
    """[..., 3] Rodrigues vectors (radians) -> [..., 4]."""
    rv = np.asarray(rv, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    small = angle < 1e-8
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(0.5 * angle) / np.maximum(angle, _EPS))
    return np.concatenate([np.cos(0.5 * angle), rv * k], -1)


def to_axis_angle(q: np.ndarray) -> np.ndarray:
    """[..., 4] -> [..., 3] axis-angle with angle in [0, pi]."""
    q = canonical(normalize(q))
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s < 1e-8, 2.0 / np.maximum(q[..., :1], 1e-8), angle / np.maximum(s, _EPS))
    return v * scale


def from_axis(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation by angle [...] (radians) about coordinate axis 0/1/2 -> [..., 4]."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros((*angle.shape, 4))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis] = np.sin(0.5 * angle)
    return q


def to_matrix(q: np.ndarray) -> np.ndarray:
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        -1,
    )
    return m.reshape(*q.shape[:-1], 3, 3)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """[..., 3, 3] rotation matrices -> [..., 4] with w >= 0 (Shepperd, per-element best branch)."""
    m = np.asarray(m, dtype=float)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    cands = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )
    best = np.stack([m00 + m11 + m22, m00, m11, m22], -1).argmax(-1)
    q = np.take_along_axis(cands, best[..., None, None], -2)[..., 0, :]
    return canonical(normalize(q))


def from_euler(angles_rad: np.ndarray, axes: str) -> np.ndarray:
    """BVH-style Euler angles: angles [..., k] about `axes` (e.g. "ZYX"), composed in the
    listed order, R = R_axes[0] @ R_axes[1] @ ... (intrinsic)."""
    q = identity(*angles_rad.shape[:-1])
    for i, a in enumerate(axes.upper()):
        q = mul(q, from_axis("XYZ".index(a), angles_rad[..., i]))
    return q


def to_euler(q: np.ndarray, axes: str) -> np.ndarray:
    """Inverse of from_euler for three distinct axes (e.g. "ZYX", "XYZ") -> [..., 3] radians."""
    i, j, k = ("XYZ".index(a) for a in axes.upper())
    m = to_matrix(q)
    # R = R_i(a) R_j(b) R_k(c); parity sign for non-cyclic orders.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    gimbal = np.abs(m[..., i, k]) > 1.0 - 1e-9
    if np.any(gimbal):  # put the whole remaining rotation into the first angle
        a_g = np.arctan2(sign * m[..., k, j], m[..., j, j])
        a = np.where(gimbal, a_g, a)
        c = np.where(gimbal, 0.0, c)
    return np.stack([a, b, c], -1)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Shortest-arc spherical interpolation of [..., 4]; t broadcastable to [...]."""
    t = np.asarray(t, dtype=float)
    if t.ndim < a.ndim:
        t = t[..., None]
    dot = np.sum(a * b, -1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    omega = np.arccos(dot)
    so = np.sin(omega)
    lin = so < 1e-6
    safe = np.where(lin, 1.0, so)
    wa = np.where(lin, 1 - t, np.sin((1 - t) * omega) / safe)
    wb = np.where(lin, t, np.sin(t * omega) / safe)
    return normalize(wa * a + wb * b)


def between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking direction u [..., 3] onto direction v [..., 3] (the swing).
    Opposite vectors rotate by pi about an axis perpendicular to u; zero vectors give identity."""
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), _EPS)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)
    w = 1.0 + np.sum(u * v, -1, keepdims=True)
    axis = np.cross(u, v)
    opposite = w[..., 0] < 1e-8
    if np.any(opposite):
        alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
        weak = np.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6
        alt = np.where(weak, np.cross(u, np.array([0.0, 1.0, 0.0])), alt)
        axis = np.where(opposite[..., None], alt, axis)
        w = np.where(opposite[..., None], 0.0, w)
    return normalize(np.concatenate([w, axis], -1))


def fit_rotation(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rotation R (as [..., 4]) minimising sum_i w_i |R src_i - dst_i|^2 for vector sets
    src, dst [..., N, 3] (Kabsch / Wahba, SVD with the reflection fixed)."""
    w = np.ones(src.shape[-2]) if weights is None else np.asarray(weights, dtype=float)
    h = np.einsum("...ni,...nj,n->...ij", src, dst, w)  # sum w src dst^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    corr = np.zeros(h.shape)
    corr[..., 0, 0] = 1.0
    corr[..., 1, 1] = 1.0
    corr[..., 2, 2] = d
    r = np.swapaxes(vt, -1, -2) @ corr @ np.swapaxes(u, -1, -2)
    return from_matrix(r)


def angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle in radians between vectors [..., 3] (atan2, robust near 0 and pi)."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1))


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi] of [..., 4]."""
    q = normalize(q)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))

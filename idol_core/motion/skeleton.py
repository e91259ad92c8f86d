"""Skeleton + animation: the one in-memory form every reader produces and the retargeter eats.

After reading, everything is in the SMPL-X world frame (right-handed, metres, +y up;
see idol_core/conventions.py). A joint's local transform is translate(offset) @ rotate(local
rotation); world = parent world @ local. Quaternions are wxyz, active.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..conventions import BLENDER_TO_SMPLX
from .. import quat as Q
from .errors import MotionError

# z-up world (AMASS; Blender / 3ds Max exports facing -y) -> the SMPL-X y-up world. It is the
# same rotation as Blender -> SMPL-X in idol_core.conventions: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP: np.ndarray = BLENDER_TO_SMPLX


@dataclass
class Skeleton:
    """J joints (BVH End Sites included as leaf joints with is_end=True)."""

    names: list[str]  # [J], unique
    parents: np.ndarray  # [J] int, -1 for the root; parents[j] < j
    offsets: np.ndarray  # [J, 3] rest translation in the parent's frame (root: rest position), metres
    rest_rotations: np.ndarray | None = None  # [J, 4] local rest rotations; None = identity (BVH, SMPL-X)
    is_end: np.ndarray | None = None  # [J] bool: end site / tip marker, never animated

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        n = len(self.names)
        if self.rest_rotations is None:
            self.rest_rotations = Q.identity(n)
        if self.is_end is None:
            self.is_end = np.zeros(n, dtype=bool)
        self.is_end = np.asarray(self.is_end, dtype=bool)
        if not (self.parents.shape == (n,) and self.offsets.shape == (n, 3) and self.rest_rotations.shape == (n, 4)):
            raise MotionError(f"skeleton arrays disagree on the joint count ({n} names)")
        if n == 0 or self.parents[0] != -1 or np.any(self.parents[1:] < 0) or np.any(self.parents[1:] >= np.arange(1, n)):
            raise MotionError("skeleton must have one root (joint 0) and parents listed before children")
        if len(set(self.names)) != n:
            raise MotionError("skeleton joint names must be unique")

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise MotionError(f"no joint named {name!r} in the skeleton") from None

    def children(self, j: int) -> list[int]:
        return [int(i) for i in np.nonzero(self.parents == j)[0]]

    def is_ancestor(self, a: int, d: int) -> bool:
        """True when a is d or an ancestor of d."""
        while d >= 0:
            if d == a:
                return True
            d = int(self.parents[d])
        return False

    def path(self, a: int, d: int) -> list[int]:
        """Joints from ancestor a down to d, both included ([] when a is not an ancestor)."""
        out = []
        while d >= 0 and d != a:
            out.append(d)
            d = int(self.parents[d])
        return [a, *out[::-1]] if d == a else []

    def has_identity_rest(self, tol: float = 1e-9) -> bool:
        return bool(np.all(Q.angle(self.rest_rotations) < tol))

    def rest_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Rest world rotations [J, 4] and positions [J, 3]."""
        if self.has_identity_rest():  # positions are summed offsets
            pos = self.offsets.copy()
            for j in range(1, self.num_joints):
                pos[j] += pos[self.parents[j]]
            return Q.identity(self.num_joints), pos
        rot, pos = fk(self, self.rest_rotations[None], self.offsets[:1])
        return rot[0], pos[0]


@dataclass
class Animation:
    """T frames of local rotations on a Skeleton, in the SMPL-X world frame."""

    skeleton: Skeleton
    rotations: np.ndarray  # [T, J, 4] full local rotations (the rest pose is skeleton.rest_rotations)
    root_positions: np.ndarray  # [T, 3] world position of joint 0, metres
    fps: float
    translations: np.ndarray | None = None  # [T, J, 3] animated local offsets (BVH position channels); None = rest
    extras: dict = field(default_factory=dict)  # betas, expression, ... ([T, ...] arrays are resampled)
    meta: dict = field(default_factory=dict)  # source, units, up axis, notes (warnings)

    def __post_init__(self) -> None:
        t, j = self.rotations.shape[:2]
        if self.rotations.shape != (t, j, 4) or j != self.skeleton.num_joints or self.root_positions.shape != (t, 3):
            raise MotionError(f"animation arrays are inconsistent: rotations {self.rotations.shape}, root {self.root_positions.shape}")
        if not (np.isfinite(self.rotations).all() and np.isfinite(self.root_positions).all()):
            raise MotionError("animation contains NaN or infinite values")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise MotionError(f"frame rate must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def fk(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations [T, J, 4] and world positions [T, J, 3]."""
        return fk(self.skeleton, self.rotations, self.root_positions, self.translations)

    def copy(self, **changes) -> "Animation":
        return replace(self, **changes)


def fk(skel: Skeleton, rotations: np.ndarray, root_positions: np.ndarray, translations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: local rotations [T, J, 4], root positions [T, 3] (or [1, 3]),
    optional local translations [T, J, 3] -> world rotations [T, J, 4], positions [T, J, 3]."""
    t, n = rotations.shape[:2]
    wr = np.empty((t, n, 4))
    wp = np.empty((t, n, 3))
    wr[:, 0] = rotations[:, 0]
    wp[:, 0] = root_positions
    for j in range(1, n):
        p = skel.parents[j]
        off = skel.offsets[j] if translations is None else translations[:, j]
        wr[:, j] = Q.mul(wr[:, p], rotations[:, j])
        wp[:, j] = wp[:, p] + Q.rotate(wr[:, p], off)
    return wr, wp


def with_identity_rest(anim: Animation) -> Animation:
    """The same motion on a skeleton whose rest frames are all identity (world-aligned):
    offsets become o'_j = W0_parent o_j and local rotations L'_j = W0_p L_j W0_j^-1, where W0
    are the rest world rotations. Positions of every joint, every frame, are unchanged."""
    skel = anim.skeleton
    if skel.has_identity_rest():
        return anim
    w0, _ = skel.rest_world()
    par = np.maximum(skel.parents, 0)
    w0p = np.where((skel.parents >= 0)[:, None], w0[par], Q.identity(len(par)))
    offsets = Q.rotate(w0p, skel.offsets)
    offsets[0] = skel.offsets[0]
    rot = Q.mul(Q.mul(w0p[None], anim.rotations), Q.conj(w0)[None])
    trans = None if anim.translations is None else Q.rotate(w0p[None], anim.translations)
    new = Skeleton(list(skel.names), skel.parents.copy(), offsets, None, skel.is_end.copy())
    return anim.copy(skeleton=new, rotations=rot, translations=trans)


def change_basis(anim: Animation, m: np.ndarray) -> Animation:
    """Re-express the whole animation (rest offsets, local rotations, positions) in another
    coordinate frame given by the 3x3 rotation m (new = m @ old), e.g. a z-up file -> y-up."""
    q = Q.from_matrix(np.asarray(m, dtype=float))
    skel = anim.skeleton
    new_skel = Skeleton(list(skel.names), skel.parents.copy(), Q.rotate(q, skel.offsets),
                        Q.mul(Q.mul(q, skel.rest_rotations), Q.conj(q)), skel.is_end.copy())
    rot = Q.mul(Q.mul(q, anim.rotations), Q.conj(q))
    trans = None if anim.translations is None else Q.rotate(q, anim.translations)
    return anim.copy(skeleton=new_skel, rotations=rot, root_positions=Q.rotate(q, anim.root_positions), translations=trans)


def rotate_world(anim: Animation, m: np.ndarray) -> Animation:
    """Rotate the performance in the world by the 3x3 rotation m about the origin (root
    rotation and trajectory); the skeleton's rest is untouched (AMASS z-up -> y-up)."""
    q = Q.from_matrix(np.asarray(m, dtype=float))
    rot = anim.rotations.copy()
    rot[:, 0] = Q.mul(q, rot[:, 0])
    return anim.copy(rotations=rot, root_positions=Q.rotate(q, anim.root_positions))


def scale(anim: Animation, s: float) -> Animation:
    """Uniformly scale lengths (unit conversion)."""
    skel = anim.skeleton
    new_skel = Skeleton(list(skel.names), skel.parents.copy(), skel.offsets * s, skel.rest_rotations.copy(), skel.is_end.copy())
    trans = None if anim.translations is None else anim.translations * s
    return anim.copy(skeleton=new_skel, root_positions=anim.root_positions * s, translations=trans)


def sample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Fractional source frame indices [T'] of the output frames k / fps_out, k = 0.., that
    fall inside the clip."""
    from ..limits import MAX_FRAMES

    duration = (num_frames - 1) / fps_in
    n = float(np.floor(duration * fps_out + 1e-6)) + 1
    if not n <= MAX_FRAMES:  # checked before allocating (also catches inf / nan)
        raise MotionError(f"{duration:.1f} s at {fps_out:g} fps would be {n:,.0f} frames, over the cap of {MAX_FRAMES:,}")
    n = int(n)
    return np.minimum(np.arange(n) * (fps_in / fps_out), num_frames - 1)


def resample(anim: Animation, fps: float) -> Animation:
    """Resample to a new frame rate: quaternion slerp of every local rotation, linear
    interpolation of positions (and of [T, ...] extras); times k / fps inside the clip."""
    if not (np.isfinite(fps) and fps > 0):
        raise MotionError(f"target frame rate must be positive, got {fps}")
    t = anim.num_frames
    if abs(fps - anim.fps) < 1e-9 or t < 2:
        return anim.copy(fps=float(fps)) if t < 2 else anim
    f = sample_times(t, anim.fps, fps)
    i0 = np.minimum(np.floor(f).astype(int), t - 2)
    a = f - i0

    def lerp(x: np.ndarray) -> np.ndarray:
        w = a.reshape(-1, *([1] * (x.ndim - 1)))
        return (1 - w) * x[i0] + w * x[i0 + 1]

    rot = Q.slerp(anim.rotations[i0], anim.rotations[i0 + 1], a[:, None])
    trans = None if anim.translations is None else lerp(anim.translations)
    extras = {k: (lerp(v) if isinstance(v, np.ndarray) and v.ndim >= 2 and v.shape[0] == t else v) for k, v in anim.extras.items()}
    return anim.copy(rotations=rot, root_positions=lerp(anim.root_positions), translations=trans, fps=float(fps), extras=extras)


def rest_height(skel: Skeleton) -> float:
    """Vertical (y) extent of the rest pose, end sites included."""
    _, pos = skel.rest_world()
    return float(pos[:, 1].max() - pos[:, 1].min())


def from_world_transforms(names: list[str], parents, rest_world: np.ndarray, world: np.ndarray, fps: float,
                          z_up: bool = True, meta: dict | None = None) -> Animation:
    """An armature as any importer left it (e.g. Blender's FBX / BVH import): rest world
    matrices [J, 4, 4] and per-frame world matrices [T, J, 4, 4] (metres; scale removed),
    parents[j] < j -> Animation with the rig's own rest frames, y up (z_up: Blender frame)."""
    rest_world = np.asarray(rest_world, dtype=float)
    world = np.asarray(world, dtype=float)
    if z_up:
        c = Z_UP_TO_Y_UP
        rest_world = _conj3(rest_world, c)
        world = _conj3(world, c)
    par = np.asarray(parents, dtype=np.int64)
    g = Q.from_matrix(_orthonormal(rest_world[..., :3, :3]))
    p = rest_world[..., :3, 3]
    w = Q.from_matrix(_orthonormal(world[..., :3, :3]))
    gp = np.where((par >= 0)[:, None], g[np.maximum(par, 0)], Q.identity(len(par)))
    offsets = Q.rotate(Q.conj(gp), p - np.where((par >= 0)[:, None], p[np.maximum(par, 0)], 0.0))
    offsets[0] = p[0]
    skel = Skeleton(list(names), par, offsets, Q.mul(Q.conj(gp), g))
    wp = np.where((par >= 0)[None, :, None], w[:, np.maximum(par, 0)], Q.identity(*w.shape[:2]))
    return Animation(skel, Q.mul(Q.conj(wp), w), world[:, 0, :3, 3].copy(), float(fps), None, {}, dict(meta or {}))


def _conj3(m: np.ndarray, c: np.ndarray) -> np.ndarray:
    out = m.copy()
    out[..., :3, :3] = c @ m[..., :3, :3] @ c.T
    out[..., :3, 3] = m[..., :3, 3] @ c.T
    return out


def _orthonormal(r: np.ndarray) -> np.ndarray:
    """Remove scale (and shear) from rotation blocks [..., 3, 3] by SVD."""
    u, _, vt = np.linalg.svd(r)
    return u @ vt

"""The data layout of an avatar's Blender objects, shared by the builders, the display node
tree and readers (exporters, tests). bpy-free: plain constants and numpy.

`<name>_splats` mesh, vertices in this order (no edges, no faces):
  0 .. N-1                 one vertex per Gaussian, at its canonical (shaped T-pose) centre
  N .. N+R-1               rotation records: no vertex groups, at the origin, hidden; record r
                           holds the (quantised, averaged) top-K weights shared by a group of
                           Gaussians with nearly the same weights
  N + R + 3j + (0, 1, 2)   the frame probe of joint j: its rest head, head + PROBE_EPS * x,
                           head + PROBE_EPS * y (Blender world axes), weight 1 in joint j only
The probes ride the Armature modifier with everything else; the display node tree reads
their deformed edges as each joint's skinning rotation, blends them once per RECORD with the
record's top-K weights (attributes idol_j*, idol_w*) and gives each Gaussian the rotation of
its record (attribute idol_rot_record), so Gaussians turn with the bones without baking
anything, at the cost of R (~7 % of N) blends instead of N. Gaussians keep their own exact
top-K weights in idol_j*/idol_w* too (exports and renders use those). idol_rot_record on the
records and probes holds R, so the node tree finds the split from the last vertex.
Layout 1 (files from before): no records, no idol_rot_record.
"""
from __future__ import annotations

import numpy as np


def joints():
    """idol_core's joint table, imported on first use (the add-on never imports idol_core at
    module level: it may only become importable once the add-on has set up its paths)."""
    from idol_core.body import joints as J

    return J


def conventions():
    from idol_core import conventions as C

    return C


# Point-domain attributes of the splat mesh (the probe vertices carry neutral values).
ATTR_COLOR = "color"  # FLOAT_COLOR RGBA, scene-linear (the avatar's sRGB colours converted)
ATTR_SCALE = "scale"  # FLOAT_VECTOR, linear standard deviations, metres
ATTR_ROTATION = "rotation"  # QUATERNION, canonical orientation (local axes -> Blender world)
ATTR_OPACITY = "opacity"  # FLOAT in [0, 1]
ROTATION_WEIGHTS = 8  # top-K weights the display blends rotations with
ATTR_WEIGHT_JOINT = tuple(f"idol_j{k}" for k in range(ROTATION_WEIGHTS))  # INT joint index
ATTR_WEIGHT_VALUE = tuple(f"idol_w{k}" for k in range(ROTATION_WEIGHTS))  # FLOAT weight
ATTR_ROT_RECORD = "idol_rot_record"  # INT: a Gaussian's rotation record; R on records and probes
RECORD_STEPS = 32  # weights are grouped by rounding to multiples of 1 / RECORD_STEPS

# What the display geometry (instances / points) carries for the material: own names, so a
# shader lookup can never fall back to Object.color ("color") or other built-in names.
DISPLAY_COLOR = "idol_display_color"
DISPLAY_OPACITY = "idol_display_opacity"

PROBE_EPS = 0.05  # metres between a probe's head vertex and its axis vertices
PROBE_VERTS_PER_JOINT = 3


def num_probe_verts() -> int:
    return PROBE_VERTS_PER_JOINT * joints().NUM_JOINTS


# ID properties written on the objects / mesh (plain ints and strings, readable without idol_core).
PROP_NUM_GAUSSIANS = "idol_num_gaussians"  # on the splat mesh data
PROP_AVATAR = "idol_avatar"  # base name, on both objects
PROP_LAYOUT_VERSION = "idol_layout_version"
PROP_AVATAR_FILE = "idol_avatar_file"  # on the rig: the avatar.npz (Edit Shape, Texture), "//"-relative when saved
LAYOUT_VERSION = 2

# Bones: the child a bone points at when a joint has several.
PRIMARY_CHILD = {
    "pelvis": "spine1", "spine3": "neck", "left_wrist": "left_middle1", "right_wrist": "right_middle1",
}
LEAF_LENGTH = (0.6, 0.01, 0.15)  # leaf bones: fraction of the parent's length, clamped to [min, max] m


def rotation_records(
    weight_idx: np.ndarray,  # [N, K] joint indices
    weight_val: np.ndarray,  # [N, K] weights (rows sum to 1; zero entries are padding)
    num_joints: int,
    steps: int = RECORD_STEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """Group Gaussians whose weights round to the same multiples of 1/steps.
    -> (record of each Gaussian [N] int, the records' dense mean weights [R, num_joints]).
    The display blends rotations once per record; with steps=32 that is ~14K records for
    200K Gaussians and at most ~1.6 deg off the per-Gaussian blend (docs/BLENDER_SCENE.md)."""
    idx = np.asarray(weight_idx, dtype=np.int64)
    val = np.asarray(weight_val, dtype=np.float32)
    n = len(idx)
    flat = (np.arange(n)[:, None] * num_joints + idx).ravel()  # scatter-add by bincount (np.add.at is slow)
    dense = np.bincount(flat, weights=val.ravel(), minlength=n * num_joints).reshape(n, num_joints)
    key = np.ascontiguousarray(np.rint(dense * steps).astype(np.int16))
    _, record = np.unique(key.view(np.dtype((np.void, key.shape[1] * 2))).ravel(), return_inverse=True)
    record = record.ravel()
    r = int(record.max()) + 1 if n else 0
    order = np.argsort(record, kind="stable")
    starts = np.searchsorted(record[order], np.arange(r))
    mean = np.add.reduceat(dense[order], starts, axis=0) if n else np.zeros((0, num_joints))
    mean /= np.bincount(record, minlength=r)[:, None]
    return record, mean


def probe_vertices(heads: np.ndarray) -> np.ndarray:
    """[J, 3] Blender-frame rest heads -> [3J, 3] probe vertices in the layout above."""
    J = joints()
    heads = np.asarray(heads, dtype=np.float64)
    assert heads.shape == (J.NUM_JOINTS, 3)
    off = np.array([[0.0, 0.0, 0.0], [PROBE_EPS, 0.0, 0.0], [0.0, PROBE_EPS, 0.0]])
    return (heads[:, None, :] + off[None]).reshape(-1, 3)


def bone_tails(heads: np.ndarray) -> np.ndarray:
    """[J, 3] Blender-frame heads -> [J, 3] tails: each bone points at its (primary) child;
    leaves (and the head) continue their parent's direction at LEAF_LENGTH. Display only:
    the pose conversion reads each bone's actual rest matrix."""
    J = joints()
    heads = np.asarray(heads, dtype=np.float64)
    tails = np.zeros_like(heads)
    up = np.array([0.0, 0.0, 1.0])
    for j, name in enumerate(J.JOINT_NAMES):
        kids = J.children(j)
        child = J.JOINT_INDEX[PRIMARY_CHILD[name]] if name in PRIMARY_CHILD else (kids[0] if len(kids) == 1 else None)
        if child is not None and np.linalg.norm(heads[child] - heads[j]) > 1e-4:
            tails[j] = heads[child]
            continue
        p = J.PARENTS[j]
        d = heads[j] - heads[p] if p >= 0 else up
        n = np.linalg.norm(d)
        frac, lo, hi = LEAF_LENGTH
        if n < 1e-4:
            d, n = up, 0.05 / frac
        tails[j] = heads[j] + d / n * float(np.clip(frac * n, lo, hi))
    return tails


def roll_reference(direction: np.ndarray) -> np.ndarray:
    """The vector a bone's Z axis is rolled towards: the character's front (-y in Blender),
    or up (+z) for bones that point mostly forward/backward (feet, eyes, jaw)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / max(np.linalg.norm(d), 1e-12)
    front = np.array([0.0, -1.0, 0.0])
    return front if abs(d @ front) < 0.7 else np.array([0.0, 0.0, 1.0])

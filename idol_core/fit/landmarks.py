"""The one correspondence table between mediapipe's landmarks and the body model.

Mediapipe pose has 33 landmarks and hands 21 each. Most map to SMPL-X joints; the rest
(nose, eyes, ears, mouth, heels, toes, finger tips) have no joint, so they map to vertices
found geometrically on the body model's rest template (`vertex_landmarks`), which works
for any body model with SMPL-X joints (the free body, the user's SMPL-X).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..body import joints as J
from ..body.model import BodyModelData

MP_POSE_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle", "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
MP_POSE_INDEX: dict[str, int] = {n: i for i, n in enumerate(MP_POSE_NAMES)}
MP_HAND_NAMES: tuple[str, ...] = (
    "wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip", "index_mcp", "index_pip", "index_dip",
    "index_tip", "middle_mcp", "middle_pip", "middle_dip", "middle_tip", "ring_mcp", "ring_pip", "ring_dip",
    "ring_tip", "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)
_CACHE: dict[int, tuple[weakref.ref, dict[str, int]]] = {}
FINGERS = ("thumb", "index", "middle", "ring", "pinky")


@dataclass(frozen=True)
class Target:
    kind: str  # "joint" (an SMPL-X joint name) or "vertex" (a vertex_landmarks name)
    name: str
    weight: float  # relative trust in this correspondence
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # joints: metres in the rest frame, carried by the joint's bone


# Where mediapipe puts its leg landmarks relative to the body model's joints (rest frame, metres:
# +x the body's left, +y up, +z front), carried by the joint's own bone: its hips ~1.1 cm inside
# the hip joints, its knees 1.4 cm below the knee joints, its ankles 1.8 cm above the ankle joints.
# Least squares over the 2-D keypoints of renders of the free body (SMPL-X's joint layout) with
# known poses and cameras, mirrored left / right: scripts/calibrate_landmarks.py (how the numbers
# were made and what they gain on held-out renders; the arms' offsets did not hold there).
JOINT_OFFSETS: dict[str, tuple[float, float, float]] = {
    **{f"{side}_hip": (sign * -0.011, -0.003, 0.0) for side, sign in (("left", 1.0), ("right", -1.0))},
    **{f"{side}_knee": (sign * -0.009, -0.014, 0.0) for side, sign in (("left", 1.0), ("right", -1.0))},
    **{f"{side}_ankle": (sign * -0.004, 0.018, 0.0) for side, sign in (("left", 1.0), ("right", -1.0))}}


def _pose_targets() -> dict[str, Target]:
    t: dict[str, Target] = {}
    for s in ("left", "right"):
        for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            t[f"{s}_{part}"] = Target("joint", f"{s}_{part}", 1.0, JOINT_OFFSETS.get(f"{s}_{part}", (0.0, 0.0, 0.0)))
        # pose's hand points are rough: knuckles of index/pinky, thumb's second joint
        t[f"{s}_index"] = Target("joint", f"{s}_index1", 0.3)
        t[f"{s}_pinky"] = Target("joint", f"{s}_pinky1", 0.3)
        t[f"{s}_thumb"] = Target("joint", f"{s}_thumb2", 0.2)
        for part in ("eye", "eye_inner", "eye_outer", "ear"):
            t[f"{s}_{part}"] = Target("vertex", f"{s}_{part}", 0.5 if part != "ear" else 0.4)
        t[f"{s}_heel"] = Target("vertex", f"{s}_heel", 0.6)
        t[f"{s}_foot_index"] = Target("vertex", f"{s}_foot_index", 0.6)
        t[f"mouth_{s}"] = Target("vertex", f"mouth_{s}", 0.3)
    t["nose"] = Target("vertex", "nose", 0.6)
    return t


POSE_TARGETS: dict[str, Target] = _pose_targets()
assert set(POSE_TARGETS) == set(MP_POSE_NAMES)


def hand_targets(side: str) -> dict[str, Target]:
    """Mediapipe hand landmark -> body target for the person's `side` ("left"/"right") hand."""
    t = {"wrist": Target("joint", f"{side}_wrist", 1.0)}
    for f in FINGERS:
        names = ("cmc", "mcp", "ip", "tip") if f == "thumb" else ("mcp", "pip", "dip", "tip")
        for k, n in enumerate(names[:3]):
            t[f"{f}_{n}"] = Target("joint", f"{side}_{f}{k + 1}", 1.0)
        t[f"{f}_{names[3]}"] = Target("vertex", f"{side}_{f}_tip", 1.0)
    return t


# Mediapipe pose bones used for the 3-D direction term (from, to).
MP_BONES: tuple[tuple[str, str], ...] = tuple(
    (f"{s}_{a}", f"{s}_{b}") for s in ("left", "right")
    for a, b in (("shoulder", "elbow"), ("elbow", "wrist"), ("hip", "knee"), ("knee", "ankle"), ("shoulder", "hip"))
) + (("right_shoulder", "left_shoulder"), ("right_hip", "left_hip"))

# How far to believe the metric landmarks' bones, by bone kind: (bias, trust). bias: mediapipe's
# mean error of the bone's unit direction along the body's backward direction (on people facing
# the camera it reports knees and ankles set back and wrists forward), removed from its
# directions in the body's frame. trust: the depth term's weight (0: mediapipe's depth of that
# bone does not follow the truth, slope 0.34 and -0.08 against it: the upper arms and the torso
# sides, which leaned the body). Measured on front views of synthetic renders with known bodies:
# scripts/calibrate_landmarks.py.
BONE_DEPTH: dict[str, tuple[float, float]] = {
    "elbow-wrist": (-0.119, 1.0), "hip-knee": (0.104, 1.0), "knee-ankle": (0.150, 1.0),
    "shoulder-shoulder": (0.064, 1.0), "hip-hip": (0.042, 1.0), "shoulder-elbow": (0.0, 0.0), "shoulder-hip": (0.0, 0.0)}
MIN_BONE_CONF = 0.5  # both ends' keypoint confidence for a bone to count


def bone_kind(bone: tuple[str, str]) -> str:
    return bone[0].split("_", 1)[1] + "-" + bone[1].split("_", 1)[1]


def body_backward(world: np.ndarray) -> np.ndarray:
    """[3] the body's backward direction (unit, camera-aligned: +z for a person facing the camera)
    from metric landmarks [33, 3]: its up (hips -> shoulders) crossed with its left."""
    g = lambda n: world[MP_POSE_INDEX[n]]  # noqa: E731
    left = (g("left_hip") - g("right_hip")) + (g("left_shoulder") - g("right_shoulder"))
    up = 0.5 * (g("left_shoulder") + g("right_shoulder") - g("left_hip") - g("right_hip"))
    back = np.cross(up, left)
    n = float(np.linalg.norm(back))
    return back / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def with_depth_bias(world: np.ndarray) -> np.ndarray:
    """Exact metric landmarks [33, 3] (camera-aligned) -> as mediapipe reports them, to first
    order: each bone's BONE_DEPTH bias (x its length, along the body's backward direction) added
    to its child and carried down the limb. For synthetic detections (fit/synthetic.py)."""
    out = np.array(world, np.float64)
    ix = MP_POSE_INDEX
    shift = np.zeros(len(out))
    for pair in (("right_shoulder", "left_shoulder"), ("right_hip", "left_hip")):
        a, b = ix[pair[0]], ix[pair[1]]
        half = 0.5 * BONE_DEPTH[bone_kind(pair)][0] * np.linalg.norm(out[b] - out[a])
        shift[a], shift[b] = -half, half
    for s in ("left", "right"):
        for a, b, carried in (("shoulder", "elbow", ()), ("elbow", "wrist", ("pinky", "index", "thumb")),
                              ("hip", "knee", ()), ("knee", "ankle", ("heel", "foot_index"))):
            ia, ib = ix[f"{s}_{a}"], ix[f"{s}_{b}"]
            shift[ib] = shift[ia] + BONE_DEPTH[f"{a}-{b}"][0] * np.linalg.norm(out[ib] - out[ia])
            for c in carried:
                shift[ix[f"{s}_{c}"]] = shift[ib]
    return out + shift[:, None] * body_backward(out)


def metric_bone_depths(world: np.ndarray | None, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth targets of MP_BONES from mediapipe's metric landmarks world [33, 3] (camera-aligned)
    and the 2-D keypoints' confidences [33, 3] -> (z of each bone's unit direction, BONE_DEPTH's
    bias removed [M]; weight = confidence x trust, 0 where unusable [M])."""
    if world is None:
        return np.zeros(len(MP_BONES)), np.zeros(len(MP_BONES))
    world = np.asarray(world, np.float64)
    ia = [MP_POSE_INDEX[a] for a, _ in MP_BONES]
    ib = [MP_POSE_INDEX[b] for _, b in MP_BONES]
    d = world[ib] - world[ia]
    n = np.linalg.norm(d, axis=-1)
    bias, trust = np.array([BONE_DEPTH[bone_kind(b)] for b in MP_BONES]).T
    dz = np.clip(d[:, 2] / np.maximum(n, 1e-9) - bias * body_backward(world)[2], -1.0, 1.0)
    c = np.minimum(keypoints[ia, 2], keypoints[ib, 2])
    return dz, np.where((n > 1e-3) & (c > MIN_BONE_CONF), c * trust, 0.0)


def _near(v: np.ndarray, cand: np.ndarray, target: np.ndarray) -> int:
    """Index (into v) of the candidate vertex nearest `target`; all vertices if no candidates."""
    pool = cand if cand.size else np.arange(len(v))
    return int(pool[np.argmin(np.linalg.norm(v[pool] - target, axis=1))])


def _front(v: np.ndarray, cand: np.ndarray, x: float, y: float, z_min: float) -> int:
    """The surface point seen from the front at (x, y): among candidates in front of z_min,
    the one nearest (x, y) in the frontal plane (ties broken towards +z)."""
    sel = cand[v[cand, 2] > z_min] if cand.size else cand
    if sel.size == 0:
        return _near(v, cand, np.array([x, y, z_min]))
    d = np.hypot(v[sel, 0] - x, v[sel, 1] - y)
    close = sel[d < d.min() + 0.003]
    return int(close[np.argmax(v[close, 2])])


def vertex_landmarks(body: BodyModelData) -> dict[str, int]:
    """Vertex indices of the face / foot / finger-tip landmarks, found on the rest template
    (SMPL-X frame: +y up, faces +z, +x is the body's left). Robust to any mesh: every rule
    falls back to the nearest vertex."""
    hit = _CACHE.get(id(body))
    if hit is not None and hit[0]() is body:
        return hit[1]
    v = np.asarray(body.v_template, dtype=np.float64)
    jreg = np.asarray(body.j_regressor, dtype=np.float64)
    jt = jreg @ v
    owner = np.asarray(body.lbs_weights).argmax(1)
    ji = J.JOINT_INDEX
    head_ids = [ji[n] for n in ("head", "jaw", "left_eye_smplhf", "right_eye_smplhf")]
    head = np.nonzero(np.isin(owner, head_ids))[0]
    hj = jt[ji["head"]]
    out: dict[str, int] = {}
    mid = head[np.abs(v[head, 0] - hj[0]) < 0.012] if head.size else head
    face = mid[(v[mid, 1] > hj[1] - 0.06) & (v[mid, 1] < hj[1] + 0.15)] if mid.size else mid
    out["nose"] = int(face[np.argmax(v[face, 2])]) if face.size else _near(v, head, hj + [0, 0.05, 0.12])
    nose = v[out["nose"]]
    for s, sign in (("left", 1.0), ("right", -1.0)):
        eye = jt[ji[f"{s}_eye_smplhf"]]
        ok = abs(eye[0] - hj[0]) > 0.01 and 0.0 < eye[1] - nose[1] < 0.08
        ex, ey = (eye[0], eye[1]) if ok else (hj[0] + sign * 0.032, nose[1] + 0.035)
        zf = hj[2] + 0.03  # the face is in front of this
        out[f"{s}_eye"] = _front(v, head, ex, ey, zf)
        out[f"{s}_eye_inner"] = _front(v, head, ex - sign * 0.014, ey, zf)
        out[f"{s}_eye_outer"] = _front(v, head, ex + sign * 0.016, ey, zf)
        out[f"mouth_{s}"] = _front(v, head, hj[0] + sign * 0.024, nose[1] - 0.04, zf)
        band = head[(np.abs(v[head, 1] - (ey - 0.015)) < 0.02) & (np.abs(v[head, 2] - hj[2]) < 0.05)] if head.size else head
        if band.size:
            out[f"{s}_ear"] = int(band[np.argmax(sign * v[band, 0])])
        else:
            out[f"{s}_ear"] = _near(v, head, np.array([hj[0] + sign * 0.08, ey, hj[2]]))
        foot_ids = [ji[f"{s}_ankle"], ji[f"{s}_foot"]]
        foot = np.nonzero(np.isin(owner, foot_ids))[0]
        ank = jt[ji[f"{s}_ankle"]]
        out[f"{s}_foot_index"] = int(foot[np.argmax(v[foot, 2])]) if foot.size else _near(v, foot, ank + [0, -0.06, 0.15])
        low = foot[v[foot, 1] < ank[1] - 0.02] if foot.size else foot
        out[f"{s}_heel"] = int(low[np.argmin(v[low, 2])]) if low.size else _near(v, foot, ank + [0, -0.05, -0.05])
        for f in FINGERS:
            j3, j2 = ji[f"{s}_{f}3"], ji[f"{s}_{f}2"]
            d = jt[j3] - jt[j2]
            d = d / max(np.linalg.norm(d), 1e-9)
            tipv = np.nonzero(owner == j3)[0]
            out[f"{s}_{f}_tip"] = int(tipv[np.argmax((v[tipv] - jt[j3]) @ d)]) if tipv.size else _near(v, tipv, jt[j3] + 0.02 * d)
    _CACHE[id(body)] = (weakref.ref(body), out)
    return out


@dataclass
class Correspondence:
    """Flattened targets for a list of mediapipe names: joint or vertex index per entry."""

    is_vertex: np.ndarray  # [K] bool
    index: np.ndarray  # [K] joint index or vertex index
    weight: np.ndarray  # [K] relative weights
    offset: np.ndarray  # [K, 3] joint targets' rest-frame offsets (m), carried by the joint's bone; 0 for vertices

    def is_joint_point(self, i: int) -> bool:
        """Entry i is a joint with an offset: a point rigidly carried by that joint's bone."""
        return not self.is_vertex[i] and bool(np.any(self.offset[i] != 0.0))


def correspondence(body: BodyModelData, targets: list[Target]) -> Correspondence:
    vl = vertex_landmarks(body)
    is_v = np.array([t.kind == "vertex" for t in targets])
    idx = np.array([vl[t.name] if t.kind == "vertex" else J.JOINT_INDEX[t.name] for t in targets], dtype=np.int64)
    off = np.array([t.offset if t.kind == "joint" else (0.0, 0.0, 0.0) for t in targets], dtype=np.float64).reshape(-1, 3)
    return Correspondence(is_vertex=is_v, index=idx, weight=np.array([t.weight for t in targets]), offset=off)

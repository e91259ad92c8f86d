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


def _pose_targets() -> dict[str, Target]:
    t: dict[str, Target] = {}
    for s in ("left", "right"):
        for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            t[f"{s}_{part}"] = Target("joint", f"{s}_{part}", 1.0)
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


def correspondence(body: BodyModelData, targets: list[Target]) -> Correspondence:
    vl = vertex_landmarks(body)
    is_v = np.array([t.kind == "vertex" for t in targets])
    idx = np.array([vl[t.name] if t.kind == "vertex" else J.JOINT_INDEX[t.name] for t in targets], dtype=np.int64)
    return Correspondence(is_vertex=is_v, index=idx, weight=np.array([t.weight for t in targets]))

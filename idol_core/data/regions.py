"""Body regions from skinning weights and rest positions: which body part a vertex or a texel
belongs to, and the landmarks (from the rest joints) that garment rules are written against.

Rules use the zero-shape rest T-pose (SMPL-X frame: +y up, facing +z, arms along +-x, legs
down), so one rule paints the same garment on every body shape and works on any body model
with SMPL-X joints (the free body or the user's SMPL-X files).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..body import joints as J
from ..body.model import BodyModelData

# Body parts, each a set of joints whose skinning weights are summed.
_FINGERS = ("index", "middle", "ring", "pinky", "thumb")
PART_JOINTS: dict[str, tuple[str, ...]] = {
    "torso": ("pelvis", "spine1", "spine2", "spine3", "left_collar", "right_collar"),
    "neck": ("neck",),
    "head": ("head", "jaw"),
    "eyes": ("left_eye_smplhf", "right_eye_smplhf"),
    "arm": ("left_shoulder", "left_elbow", "right_shoulder", "right_elbow"),
    "hand": ("left_wrist", "right_wrist", *(f"{s}_{f}{k}" for s in ("left", "right") for f in _FINGERS for k in (1, 2, 3))),
    "leg": ("left_hip", "left_knee", "right_hip", "right_knee"),
    "foot": ("left_ankle", "left_foot", "right_ankle", "right_foot"),
}
PARTS: tuple[str, ...] = tuple(PART_JOINTS)
PART_INDEX: dict[str, int] = {p: i for i, p in enumerate(PARTS)}


def part_matrix() -> np.ndarray:
    """[J, P] 0/1 matrix: joint j belongs to part p."""
    m = np.zeros((J.NUM_JOINTS, len(PARTS)))
    for p, names in PART_JOINTS.items():
        for n in names:
            m[J.JOINT_INDEX[n], PART_INDEX[p]] = 1.0
    assert (m.sum(1) == 1).all(), "every joint in exactly one part"
    return m


def part_labels(weights: np.ndarray) -> np.ndarray:
    """[N, J] skinning weights -> [N] int part index (the part with the largest summed weight)."""
    return (np.asarray(weights) @ part_matrix()).argmax(1)


@dataclass(frozen=True)
class Landmarks:
    """Heights and widths of the zero-shape rest T-pose (metres, SMPL-X frame)."""

    floor_y: float
    head_top_y: float
    pelvis_y: float
    hip_y: float
    knee_y: float
    ankle_y: float
    waist_y: float
    chest_y: float
    neck_y: float
    head: np.ndarray  # [3] head joint
    eye_y: float
    eye_x: float
    eye_z: float
    face_z: float  # most forward point of the face
    shoulder_x: float
    shoulder_y: float
    elbow_x: float
    wrist_x: float
    hip_half_width: float  # max |x| of the body at the crotch height (legs together)
    crotch_y: float

    def arm_coord(self, p: np.ndarray) -> np.ndarray:
        """0 at the shoulder joint, 1 at the wrist (along |x| in the T-pose)."""
        return (np.abs(p[:, 0]) - self.shoulder_x) / (self.wrist_x - self.shoulder_x)

    def leg_coord(self, p: np.ndarray) -> np.ndarray:
        """0 at the hip joints, 1 at the ankles (down y)."""
        return (self.hip_y - p[:, 1]) / (self.hip_y - self.ankle_y)


def landmarks(body: BodyModelData) -> Landmarks:
    v = body.v_template
    jt = body.j_regressor @ v
    j = lambda n: jt[J.JOINT_INDEX[n]]  # noqa: E731
    hip_y = 0.5 * (j("left_hip")[1] + j("right_hip")[1])
    knee_y = 0.5 * (j("left_knee")[1] + j("right_knee")[1])
    lab = part_labels(body.lbs_weights)
    legs = v[lab == PART_INDEX["leg"]]
    # crotch: the highest point where the two legs' vertices no longer touch x = 0
    inner = legs[np.abs(legs[:, 0]) < 0.03]
    crotch_y = float(inner[:, 1].max()) if len(inner) else float(hip_y - 0.08)
    band = v[np.abs(v[:, 1] - (crotch_y - 0.03)) < 0.02]
    band = band[np.abs(band[:, 0]) < 0.35]
    head = v[np.isin(lab, [PART_INDEX["head"], PART_INDEX["eyes"]])]
    eyes = v[lab == PART_INDEX["eyes"]]
    spine2, spine3, pelvis = j("spine2"), j("spine3"), j("pelvis")
    return Landmarks(
        floor_y=float(v[:, 1].min()),
        head_top_y=float(v[:, 1].max()),
        pelvis_y=float(pelvis[1]),
        hip_y=float(hip_y),
        knee_y=float(knee_y),
        ankle_y=float(0.5 * (j("left_ankle")[1] + j("right_ankle")[1])),
        waist_y=float(0.5 * (spine2[1] + j("spine1")[1])),
        chest_y=float(spine3[1]),
        neck_y=float(j("neck")[1]),
        head=j("head").copy(),
        eye_y=float(eyes[:, 1].mean()) if len(eyes) else float(j("head")[1] + 0.045),
        eye_x=float(np.abs(eyes[:, 0]).mean()) if len(eyes) else 0.03,
        eye_z=float(eyes[:, 2].max()) if len(eyes) else float(head[:, 2].max() - 0.03),
        face_z=float(head[:, 2].max()),
        shoulder_x=float(0.5 * (j("left_shoulder")[0] - j("right_shoulder")[0])),
        shoulder_y=float(0.5 * (j("left_shoulder")[1] + j("right_shoulder")[1])),
        elbow_x=float(0.5 * (j("left_elbow")[0] - j("right_elbow")[0])),
        wrist_x=float(0.5 * (j("left_wrist")[0] - j("right_wrist")[0])),
        hip_half_width=float(np.abs(band[:, 0]).max()) if len(band) else 0.18,
        crotch_y=crotch_y,
    )


def fabric_coords(p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    """[N, 2] fabric coordinates (metres) of rest positions p [N, 3] with part labels [N]: u runs
    round the body part (arc length on a cylinder about the part's axis, the seam at the back or
    the inside), v along it (up for the torso and legs, down the sleeve for the arms). Stripes,
    checks and dots drawn in (u, v) wrap round bodies, legs and sleeves like printed cloth."""
    p = np.asarray(p, np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    u = 0.15 * np.arctan2(x, z)  # torso, neck, head: axis = the y axis
    v = y.copy()
    side = np.where(x >= 0, 1.0, -1.0)  # mirrored on the right so patterns are symmetric
    legs = np.isin(part, [PART_INDEX["leg"], PART_INDEX["foot"]])
    leg_x = side * 0.5 * lm.hip_half_width
    u = np.where(legs, 0.075 * np.arctan2(side * (x - leg_x), z), u)
    arms = np.isin(part, [PART_INDEX["arm"], PART_INDEX["hand"]])
    ua = 0.05 * np.arctan2(y - lm.shoulder_y, z) * side
    u = np.where(arms, ua, u)
    v = np.where(arms, lm.chest_y - (np.abs(x) - lm.shoulder_x), v)
    return np.stack([u, v], -1)

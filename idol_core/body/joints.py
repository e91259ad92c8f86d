"""The 55 SMPL-X joints: the one ordered source of truth for names, parents and pose layout.

Everything that indexes joints (LBS, the pose vector, the Blender armature, retargeting,
the free body's rig) derives its numbers from the tables below; nothing hard-codes 55,
165 or "joints 25..39 are the left hand".
"""
from __future__ import annotations

from dataclasses import dataclass

# (name, parent name) in the SMPL-X order. The root has parent None.
_JOINT_TREE: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None),
    ("left_hip", "pelvis"),
    ("right_hip", "pelvis"),
    ("spine1", "pelvis"),
    ("left_knee", "left_hip"),
    ("right_knee", "right_hip"),
    ("spine2", "spine1"),
    ("left_ankle", "left_knee"),
    ("right_ankle", "right_knee"),
    ("spine3", "spine2"),
    ("left_foot", "left_ankle"),
    ("right_foot", "right_ankle"),
    ("neck", "spine3"),
    ("left_collar", "spine3"),
    ("right_collar", "spine3"),
    ("head", "neck"),
    ("left_shoulder", "left_collar"),
    ("right_shoulder", "right_collar"),
    ("left_elbow", "left_shoulder"),
    ("right_elbow", "right_shoulder"),
    ("left_wrist", "left_elbow"),
    ("right_wrist", "right_elbow"),
    ("jaw", "head"),
    ("left_eye_smplhf", "head"),
    ("right_eye_smplhf", "head"),
    *(
        (f"{side}_{finger}{k}", f"{side}_wrist" if k == 1 else f"{side}_{finger}{k - 1}")
        for side in ("left", "right")
        for finger in ("index", "middle", "pinky", "ring", "thumb")
        for k in (1, 2, 3)
    ),
)

JOINT_NAMES: tuple[str, ...] = tuple(name for name, _ in _JOINT_TREE)
NUM_JOINTS: int = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
PARENTS: tuple[int, ...] = tuple(-1 if p is None else JOINT_INDEX[p] for _, p in _JOINT_TREE)


def children(joint: int) -> tuple[int, ...]:
    return tuple(i for i, p in enumerate(PARENTS) if p == joint)


def is_left(name: str) -> bool:
    return name.startswith("left_")


def mirror_name(name: str) -> str:
    """left_* <-> right_*; central joints map to themselves."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


MIRROR_INDEX: tuple[int, ...] = tuple(JOINT_INDEX[mirror_name(n)] for n in JOINT_NAMES)


@dataclass(frozen=True)
class PoseGroup:
    """A named, contiguous run of joints in the SMPL-X pose vector (axis-angle, 3 per joint)."""

    name: str
    first_joint: str
    last_joint: str

    @property
    def joints(self) -> range:
        return range(JOINT_INDEX[self.first_joint], JOINT_INDEX[self.last_joint] + 1)

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def size(self) -> int:
        return 3 * self.num_joints

    @property
    def offset(self) -> int:
        """Start of this group in the full 3*NUM_JOINTS axis-angle vector."""
        return 3 * self.joints.start


# The SMPL-X pose layout, in the joint order (IDOL-JSON names in comments).
POSE_GROUPS: tuple[PoseGroup, ...] = (
    PoseGroup("global_orient", "pelvis", "pelvis"),  # root_pose
    PoseGroup("body_pose", "left_hip", "right_wrist"),
    PoseGroup("jaw_pose", "jaw", "jaw"),
    PoseGroup("leye_pose", "left_eye_smplhf", "left_eye_smplhf"),
    PoseGroup("reye_pose", "right_eye_smplhf", "right_eye_smplhf"),
    PoseGroup("left_hand_pose", "left_index1", "left_thumb3"),  # lhand_pose
    PoseGroup("right_hand_pose", "right_index1", "right_thumb3"),  # rhand_pose
)
POSE_GROUP: dict[str, PoseGroup] = {g.name: g for g in POSE_GROUPS}
FULL_POSE_SIZE: int = 3 * NUM_JOINTS

# IDOL per-image JSON keys -> our pose-group names.
IDOL_JSON_POSE_KEYS: dict[str, str] = {
    "root_pose": "global_orient",
    "body_pose": "body_pose",
    "jaw_pose": "jaw_pose",
    "leye_pose": "leye_pose",
    "reye_pose": "reye_pose",
    "lhand_pose": "left_hand_pose",
    "rhand_pose": "right_hand_pose",
}

HAND_JOINTS: tuple[int, ...] = (*POSE_GROUP["left_hand_pose"].joints, *POSE_GROUP["right_hand_pose"].joints)
FACE_JOINTS: tuple[int, ...] = (JOINT_INDEX["jaw"], JOINT_INDEX["left_eye_smplhf"], JOINT_INDEX["right_eye_smplhf"])


def _check_tables() -> None:
    assert len(set(JOINT_NAMES)) == NUM_JOINTS
    assert all(p < i for i, p in enumerate(PARENTS)), "parents must precede children"
    covered = [j for g in POSE_GROUPS for j in g.joints]
    assert covered == list(range(NUM_JOINTS)), "pose groups must tile the joints in order"


_check_tables()

HAND_POSE_SIZE: int = 3 * len(HAND_JOINTS)

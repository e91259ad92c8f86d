"""Bone maps: which source joint drives which SMPL-X joint.

detect_bone_map() tries the name presets (SMPL-X/SMPL, Mixamo, CMU/cgspeed, Daz/Poser,
UE4/UE5 mannequin, Rokoko, Unity humanoid / VRoid, MotionBuilder-style, 3ds Max Biped) on normalised names
(case, separators, namespaces like "mixamorig:", sides Left/Right/L/R/_l/_r/.L), keeps the
best, and fills what names miss from the topology of the rest skeleton (the two lowest
leaves are feet, the highest the head, the outermost the hands; chains between them give
legs, spine, neck and arms). The spine chain between pelvis and neck is spread over
spine1..3 whatever its length. The result is a plain, editable {smplx_joint: source_joint}.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..body import joints as J
from .errors import MotionError
from .skeleton import Skeleton

_SIDES = {"left": "l", "l": "l", "lf": "l", "right": "r", "r": "r", "rt": "r"}
_PREFIX_TOKENS = {"mixamorig", "mixamo", "bip01", "bip001", "bip", "j", "c", "def", "cc", "base", "bn", "b", "armature", "character", "rig"}
_WORD = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+\d*|[A-Z]+\d*|\d+")


def name_key(name: str) -> tuple[str, str]:
    """(side, core) of a bone name: side "l", "r" or "" and the lower-case core without
    separators, namespace or rig prefixes. "mixamorig:LeftUpLeg" -> ("l", "upleg"),
    "thigh_l" -> ("l", "thigh"), "J_Bip_L_UpperArm" -> ("l", "upperarm"), "lShldr" -> ("l", "shldr")."""
    base = re.split(r"[:|/]", name)[-1]
    words = [w.lower() for w in _WORD.findall(base)]
    while len(words) > 1 and re.sub(r"\d+$", "", words[0]) in _PREFIX_TOKENS and words[0] not in ("left", "right"):
        words = words[1:]
    side = ""
    for i, w in enumerate(words):
        if w in _SIDES and len(words) > 1:
            side = _SIDES[w]
            words = words[:i] + words[i + 1:]
            break
    return side, "".join(words)


def _sided(table: dict[str, list[str]]) -> dict[str, list[str]]:
    """Presets list left-side names only; right-side targets match the same cores with side "r"."""
    return table


def _fingers(fmt: str, names: dict[str, str], ks=(1, 2, 3)) -> dict[str, list[str]]:
    return {f"left_{f}{k}": [fmt.format(finger=src, k=k)] for f, src in names.items() for k in ks}


_MIXAMO_F = {"index": "Index", "middle": "Middle", "ring": "Ring", "pinky": "Pinky", "thumb": "Thumb"}
PRESETS: dict[str, dict[str, list[str]]] = {
    "smplx": {n: [n] for n in J.JOINT_NAMES} | {"left_eye_smplhf": ["left_eye_smplhf", "left_eye"], "right_eye_smplhf": ["right_eye_smplhf", "right_eye"]},
    "mixamo": _sided({
        "pelvis": ["Hips"], "spine1": ["Spine"], "spine2": ["Spine1"], "spine3": ["Spine2"], "neck": ["Neck"], "head": ["Head"],
        "left_hip": ["LeftUpLeg"], "left_knee": ["LeftLeg"], "left_ankle": ["LeftFoot"], "left_foot": ["LeftToeBase"],
        "left_collar": ["LeftShoulder"], "left_shoulder": ["LeftArm"], "left_elbow": ["LeftForeArm"], "left_wrist": ["LeftHand"],
        **_fingers("LeftHand{finger}{k}", _MIXAMO_F),
    }),
    "cmu": _sided({
        "pelvis": ["Hips"], "spine1": ["LowerBack"], "spine2": ["Spine"], "spine3": ["Spine1"], "neck": ["Neck"], "head": ["Head"],
        "left_hip": ["LeftUpLeg"], "left_knee": ["LeftLeg"], "left_ankle": ["LeftFoot"], "left_foot": ["LeftToeBase"],
        "left_collar": ["LeftShoulder"], "left_shoulder": ["LeftArm"], "left_elbow": ["LeftForeArm"], "left_wrist": ["LeftHand"],
    }),
    "daz": _sided({
        "pelvis": ["hip"], "spine1": ["abdomen", "abdomenLower"], "spine2": ["abdomen2", "abdomenUpper", "chestLower"], "spine3": ["chest", "chestUpper"],
        "neck": ["neck", "neckLower"], "head": ["head"],
        "left_hip": ["lThigh", "lThighBend"], "left_knee": ["lShin"], "left_ankle": ["lFoot"], "left_foot": ["lToe"],
        "left_collar": ["lCollar"], "left_shoulder": ["lShldr", "lShldrBend"], "left_elbow": ["lForeArm", "lForearmBend"], "left_wrist": ["lHand"],
        **_fingers("l{finger}{k}", {"index": "Index", "middle": "Mid", "ring": "Ring", "pinky": "Pinky", "thumb": "Thumb"}),
    }),
    "unreal": _sided({
        "pelvis": ["pelvis"], "neck": ["neck_01"], "head": ["head"],  # spine_01..03 (UE4) / ..05 (UE5): spread
        "left_hip": ["thigh_l"], "left_knee": ["calf_l"], "left_ankle": ["foot_l"], "left_foot": ["ball_l"],
        "left_collar": ["clavicle_l"], "left_shoulder": ["upperarm_l"], "left_elbow": ["lowerarm_l"], "left_wrist": ["hand_l"],
        **{f"left_{f}{k}": [f"{f}_0{k}_l"] for f in ("index", "middle", "ring", "pinky", "thumb") for k in (1, 2, 3)},
    }),
    "rokoko": _sided({
        "pelvis": ["Hips"], "neck": ["Neck"], "head": ["Head"],  # Spine..Spine4: spread over spine1..3
        "left_hip": ["LeftThigh", "LeftUpLeg"], "left_knee": ["LeftShin", "LeftLeg"], "left_ankle": ["LeftFoot"], "left_foot": ["LeftToe", "LeftToeBase"],
        "left_collar": ["LeftShoulder"], "left_shoulder": ["LeftArm"], "left_elbow": ["LeftForeArm"], "left_wrist": ["LeftHand"],
        **{f"left_{f}{k}": [f"LeftFinger{n}{seg}"] for f, n in (("thumb", 1), ("index", 2), ("middle", 3), ("ring", 4), ("pinky", 5))
           for k, seg in zip((1, 2, 3), ("Metacarpal", "Proximal", "Distal") if f == "thumb" else ("Proximal", "Medial", "Distal"))},
    }),
    "unity": _sided({  # Unity humanoid / VRM / VRoid (J_Bip_C_*, J_Bip_L_*)
        "pelvis": ["Hips"], "spine1": ["Spine"], "spine2": ["Chest"], "spine3": ["UpperChest", "Chest"], "neck": ["Neck"], "head": ["Head"],
        "left_hip": ["LeftUpperLeg"], "left_knee": ["LeftLowerLeg"], "left_ankle": ["LeftFoot"], "left_foot": ["LeftToes", "LeftToeBase"],
        "left_collar": ["LeftShoulder"], "left_shoulder": ["LeftUpperArm"], "left_elbow": ["LeftLowerArm"], "left_wrist": ["LeftHand"],
        **{f"left_{f}{k}": [f"Left{src}{seg}", f"Left{src}{k}"] for f, src in (("index", "Index"), ("middle", "Middle"), ("ring", "Ring"), ("pinky", "Little"), ("thumb", "Thumb"))
           for k, seg in zip((1, 2, 3), ("Proximal", "Intermediate", "Distal"))},
    }),
    "motionbuilder": _sided({  # MotionBuilder / Vicon-style BVH (Hips, Ab, Chest, LeftCollar, LeftHip, LeftToes)
        "pelvis": ["Hips"], "spine1": ["Ab", "Abdomen"], "spine2": ["Chest"], "spine3": ["Chest2", "Chest"], "neck": ["Neck"], "head": ["Head"],
        "left_hip": ["LeftHip"], "left_knee": ["LeftKnee"], "left_ankle": ["LeftAnkle"], "left_foot": ["LeftToes", "LeftToe"],
        "left_collar": ["LeftCollar"], "left_shoulder": ["LeftShoulder"], "left_elbow": ["LeftElbow"], "left_wrist": ["LeftWrist"],
    }),
    "biped": _sided({  # 3ds Max Biped
        "pelvis": ["Bip01 Pelvis"], "spine1": ["Bip01 Spine"], "spine2": ["Bip01 Spine1"], "spine3": ["Bip01 Spine2", "Bip01 Spine1"],
        "neck": ["Bip01 Neck"], "head": ["Bip01 Head"],
        "left_hip": ["Bip01 L Thigh"], "left_knee": ["Bip01 L Calf"], "left_ankle": ["Bip01 L Foot"], "left_foot": ["Bip01 L Toe0"],
        "left_collar": ["Bip01 L Clavicle"], "left_shoulder": ["Bip01 L UpperArm"], "left_elbow": ["Bip01 L Forearm"], "left_wrist": ["Bip01 L Hand"],
        **{f"left_{f}{k}": [f"Bip01 L Finger{n}{'' if k == 1 else k - 1}"] for f, n in (("thumb", 0), ("index", 1), ("middle", 2), ("ring", 3), ("pinky", 4)) for k in (1, 2, 3)},
    }),
}

_SPINE = ("spine1", "spine2", "spine3")
_BODY_CORE = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "neck", "head",
              "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")


@dataclass
class BoneMap:
    """{SMPL-X joint name: source joint name} plus how each entry was found (for the UI)."""

    mapping: dict[str, str]
    preset: str = "custom"
    how: dict[str, str] = field(default_factory=dict)  # target -> "preset:<name>" | "topology" | "user"

    def validate(self, skel: Skeleton) -> None:
        unknown_t = sorted(set(self.mapping) - set(J.JOINT_NAMES))
        unknown_s = sorted({s for s in self.mapping.values() if s not in skel.names})
        if unknown_t or unknown_s:
            raise MotionError(f"bone map names unknown joints: targets {unknown_t[:5]} sources {unknown_s[:5]}")
        if "pelvis" not in self.mapping:
            raise MotionError("bone map must map 'pelvis' (the root of the SMPL-X armature)")

    def to_json(self) -> dict:
        return {"preset": self.preset, "mapping": dict(self.mapping), "how": dict(self.how)}

    @classmethod
    def from_json(cls, d: dict) -> "BoneMap":
        return cls(dict(d["mapping"]), d.get("preset", "custom"), dict(d.get("how", {})))

    def edited(self, **changes: str | None) -> "BoneMap":
        """A copy with entries changed by the user (None removes one)."""
        m, how = dict(self.mapping), dict(self.how)
        for t, s in changes.items():
            if s is None:
                m.pop(t, None)
                how.pop(t, None)
            else:
                m[t], how[t] = s, "user"
        return BoneMap(m, self.preset, how)


def _preset_keys(table: dict[str, list[str]]) -> dict[str, list[tuple[str, str]]]:
    keys = {t: [name_key(c) for c in cands] for t, cands in table.items()}
    for t, ks in list(keys.items()):
        right = "right_" + t[5:]
        if t.startswith("left_") and right not in keys:
            keys[right] = [("r" if side == "l" else side, core) for side, core in ks]
    return keys


def _match_preset(skel: Skeleton, table: dict[str, list[str]]) -> dict[str, str]:
    keys: dict[tuple[str, str], str] = {}
    for j, n in enumerate(skel.names):
        if not skel.is_end[j]:
            keys.setdefault(name_key(n), n)
    out, used = {}, set()
    for target, cands in _preset_keys(table).items():
        for c in cands:
            src = keys.get(c)
            if src is not None and src not in used:
                out[target] = src
                used.add(src)
                break
    return out


def _groups(skel: Skeleton, path: list[int], pos: np.ndarray, eps: float) -> list[list[int]]:
    """Consecutive joints of a path grouped by (nearly) equal rest position; end sites dropped."""
    groups: list[list[int]] = []
    for j in path:
        if skel.is_end[j]:
            continue
        if groups and np.linalg.norm(pos[j] - pos[groups[-1][-1]]) < eps:
            groups[-1].append(j)
        else:
            groups.append([j])
    return groups


def _lca(skel: Skeleton, *js: int) -> int:
    chains = [set(skel.path(0, j)) for j in js]
    common = set.intersection(*chains)
    return max(common)


def _spread(n: int, k: int = 3) -> list[int | None]:
    """Which of n chain joints drive k targets (first, middle, last)."""
    if n == 0:
        return [None] * k
    if n == 1:
        return [None] * (k - 1) + [0]
    if n == 2:
        return [0, None, 1]
    return [0, n // 2, n - 1]


def topology_map(skel: Skeleton) -> dict[str, str]:
    """Body joints from the rest geometry alone (identity-rest skeleton, y up)."""
    _, pos = skel.rest_world()
    height = float(pos[:, 1].max() - pos[:, 1].min())
    if height <= 0:
        return {}
    eps = 1e-3 * height
    leaves = [j for j in range(skel.num_joints) if not skel.children(j)]
    if len(leaves) < 5:
        return {}
    root_xz = pos[0, [0, 2]]
    lowest = sorted(leaves, key=lambda j: pos[j, 1])[:2]
    fwd = 1.0 if np.mean(pos[lowest, 2]) >= root_xz[1] - eps else -1.0  # toes point forward
    lat = pos[:, 0] * fwd  # > 0 on the body's left (facing +z, +x is left)
    lf, rf = (lowest if lat[lowest[0]] > lat[lowest[1]] else lowest[::-1])
    head = max(leaves, key=lambda j: pos[j, 1])
    lh = max(leaves, key=lambda j: lat[j])
    rh = min(leaves, key=lambda j: lat[j])
    if len({lf, rf, head, lh, rh}) < 5:
        return {}
    m: dict[str, int] = {}
    hips = _lca(skel, lf, rf, head)
    m["pelvis"] = hips
    legs_root = _lca(skel, lf, rf)
    for side, leaf in (("left", lf), ("right", rf)):
        g = [grp for grp in _groups(skel, skel.path(legs_root, leaf)[1:], pos, eps) if np.linalg.norm(pos[grp[0]] - pos[hips]) > eps]
        for name, grp in zip(("hip", "knee", "ankle", "foot"), g):
            m[f"{side}_{name}"] = grp[0]
    chest = _lca(skel, lh, rh, head)
    spine = _groups(skel, skel.path(hips, chest)[1:], pos, eps)
    for name, k in zip(_SPINE, _spread(len(spine))):
        if k is not None:
            m[name] = spine[k][0]
    neck = _groups(skel, skel.path(chest, head)[1:], pos, eps)
    if neck:
        m["head"] = neck[-1][0]
        if len(neck) >= 2:
            m["neck"] = neck[0][0]
    for side, leaf in (("left", lh), ("right", rh)):
        arm = _groups(skel, skel.path(chest, leaf)[1:], pos, eps)
        wrist = next((i for i, grp in enumerate(arm) if any(len([c for c in skel.children(j) if not skel.is_end[c]]) >= 2 for j in grp)), len(arm) - 1)
        upper = arm[:wrist]
        if wrist < 0 or not upper:
            continue
        m[f"{side}_wrist"] = arm[wrist][0]
        m[f"{side}_elbow"] = upper[-1][0]
        if len(upper) >= 2:
            m[f"{side}_shoulder"] = upper[1 if len(upper) >= 3 else 0][0]
        if len(upper) >= 3:
            m[f"{side}_collar"] = upper[0][0]
        _topology_fingers(skel, pos, arm[wrist], side, fwd, eps, m)
    return {t: skel.names[s] for t, s in m.items()}


def _topology_fingers(skel, pos, wrist_group, side, fwd, eps, m) -> None:
    chains = []
    for j in wrist_group:
        for c in skel.children(j):
            if c in wrist_group or skel.is_end[c]:
                continue
            path = [c]
            while len([k for k in skel.children(path[-1]) if not skel.is_end[k]]) == 1:
                path.append(next(k for k in skel.children(path[-1]) if not skel.is_end[k]))
            chains.append(path)
    if len(chains) != 5 or any(len(c) < 3 for c in chains):
        return
    w = pos[wrist_group[0]]
    thumb = min(chains, key=lambda c: np.linalg.norm(pos[c[0]] - w))
    rest = sorted((c for c in chains if c is not thumb), key=lambda c: -pos[c[0], 2] * fwd)
    for f, chain in zip(("thumb", "index", "middle", "ring", "pinky"), [thumb, *rest]):
        for k in (1, 2, 3):
            m[f"{side}_{f}{k}"] = chain[k - 1]


def _fix_spine(skel: Skeleton, mapping: dict[str, str]) -> None:
    """Re-spread spine1..3 over the whole pelvis->neck chain when the names left gaps or
    picked joints off that chain (UE5 spine_01..05, Rokoko Spine..Spine4, 2-joint spines)."""
    if "pelvis" not in mapping or not ("neck" in mapping or "head" in mapping):
        return
    top = skel.index(mapping.get("neck", mapping.get("head")))
    chain = skel.path(skel.index(mapping["pelvis"]), top)[1:-1]
    if not chain:
        return
    named = [skel.index(mapping[s]) for s in _SPINE if s in mapping]
    if len(named) == 3 and all(j in chain for j in named) and named == sorted(named):
        return
    _, pos = skel.rest_world()
    eps = 1e-3 * max(float(np.ptp(pos[:, 1])), 1e-9)
    groups = _groups(skel, chain, pos, eps)
    if "neck" in mapping and len(groups) > 1 and np.linalg.norm(pos[groups[-1][0]] - pos[top]) < eps:
        groups = groups[:-1]
    for s in _SPINE:
        mapping.pop(s, None)
    for s, k in zip(_SPINE, _spread(len(groups))):
        if k is not None:
            mapping[s] = skel.names[groups[k][0]]


def detect_bone_map(skel: Skeleton, min_body_joints: int = 12) -> BoneMap:
    """Best preset by names, completed from topology; raises MotionError when not even the
    pelvis can be found. skel: identity-rest, y-up (as the readers return)."""
    scores = {name: _match_preset(skel, table) for name, table in PRESETS.items()}
    best = max(scores, key=lambda k: (len(scores[k]), -list(PRESETS).index(k)))
    mapping = dict(scores[best])
    how = {t: f"preset:{best}" for t in mapping}
    body_found = sum(t in mapping for t in _BODY_CORE)
    if body_found < len(_BODY_CORE):
        topo = topology_map(skel)
        used = set(mapping.values())
        trust_topology = body_found < min_body_joints
        for t, s in topo.items():
            if (t not in mapping or trust_topology) and (s not in used or mapping.get(t) == s):
                if t in mapping:
                    used.discard(mapping[t])
                mapping[t] = s
                how[t] = "topology"
                used.add(s)
        if trust_topology:
            best = "topology" if not scores[best] else f"{best}+topology"
    before = {s: mapping.get(s) for s in _SPINE}
    _fix_spine(skel, mapping)
    for s in _SPINE:
        if mapping.get(s) != before[s]:
            if s in mapping:
                how[s] = "topology"
            else:
                how.pop(s, None)
    if "pelvis" not in mapping:
        raise MotionError("could not find the pelvis/hips of the source skeleton by names or topology; map it by hand")
    return BoneMap(mapping, best, how)

"""Retargeting any skeleton animation onto the SMPL-X 55-joint armature.

Rest-pose correction without the user applying a rest pose: the source is first
re-expressed with identity (world-aligned) rest frames, so its world rotations are deltas
from its own rest. For every mapped target joint j driven by source joint s:

    W_j(t) = C_j(t) * Ws_s(t) * A_j

A_j (the rest alignment) rotates the target's rest bone direction(s) onto the source's rest
bone direction(s): a swing (shortest arc) for one child bone, a least-squares fit (Kabsch)
for joints with several (pelvis, chest, wrist with fingers). With T-pose and A-pose rests
alike the target bone then points where the source bone points. C_j(t) is a per-frame swing
that re-aims the bone when unmapped source joints sit on it (CMU Neck1, LHipJoint,
LeftFingerBase): it rotates the rigidly carried rest direction onto the actual one.
Unmapped target joints stay at rest relative to their parent (identity local rotation), so
a mapped chain across them (spine1 -> spine3 when the source has two spine joints) points
exactly like the source. Root motion is the source pelvis trajectory scaled by the leg
length ratio (floor at y = 0 in both). SMPL-family sources (npz, Motion-X, IDOL JSON) on the
SMPL-X skeleton are copied parameter for parameter.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..body import joints as J
from .. import quat as Q
from .bonemap import BoneMap, detect_bone_map
from .errors import MotionError
from .skeleton import Animation, fk, resample, with_identity_rest
from .smplx_rig import is_smplx_skeleton, rest_joints_of, smplx_params, smplx_skeleton

# Target tip directions for joints without mapped children (T-pose, facing +z, y up).
_TIP_DIRECTIONS = {"head": (0.0, 1.0, 0.0), "left_foot": (0.0, 0.0, 1.0), "right_foot": (0.0, 0.0, 1.0),
                   "jaw": (0.0, -0.3, 1.0), "left_eye_smplhf": (0.0, 0.0, 1.0), "right_eye_smplhf": (0.0, 0.0, 1.0)}
_TIP_CHILD = {"left_wrist": "left_middle1", "right_wrist": "right_middle1"}


@dataclass
class _Pair:
    t_vec: np.ndarray  # [3] target rest direction from joint j
    t_node: int  # target joint at the end of the direction, -1 for a virtual tip
    s_node: int  # source joint (or end site) at the end of the direction
    frame_ok: bool  # no other mapped source joint on the way: usable for per-frame re-aiming
    via: bool  # unmapped source joints on the way (re-aiming needed)
    s_vec: np.ndarray | None = None  # [3] source rest direction (world = local, identity rest)


@dataclass
class RetargetPlan:
    src: np.ndarray  # [55] source joint driving each target joint, -1 = unmapped
    eff: np.ndarray  # [55] source joint whose world rotation is used
    align: np.ndarray  # [55, 4] rest alignment A_j
    pairs: list[list[_Pair]]
    scale: float
    axes: list[list[tuple[int, int, int, int]]]  # lateral axes (target a, b; source a, b) of branching joints


@dataclass
class RetargetResult:
    """SMPL-X animation: per-frame parameters for BodyModel.forward and local quaternions
    (identity rest frames, SMPL-X world) for baking. T frames at fps."""

    local_rotations: np.ndarray  # [T, 55, 4] wxyz
    pelvis_positions: np.ndarray  # [T, 3] posed pelvis, metres (floor y = 0 for BVH / AMASS)
    rest_joints: np.ndarray  # [55, 3] target rest joints used
    fps: float
    bone_map: BoneMap
    root_scale: float
    params: dict[str, np.ndarray]  # global_orient [T,3], body_pose [T,63], jaw/leye/reye [T,3], left/right_hand_pose [T,45], transl [T,3]
    extras: dict = field(default_factory=dict)  # betas, expression from SMPL-family sources
    report: dict = field(default_factory=dict)  # foot sliding before/after, notes
    plan: RetargetPlan | None = None

    @property
    def num_frames(self) -> int:
        return self.local_rotations.shape[0]

    @property
    def hands(self) -> np.ndarray:
        """[T, 90] left then right hand axis-angle (absolute, BodyModel add_hands_mean=False)."""
        return np.concatenate([self.params["left_hand_pose"], self.params["right_hand_pose"]], 1)

    def full_pose(self) -> np.ndarray:
        """[T, 55, 3] axis-angle for BodyModel.forward(full_pose=...)."""
        return Q.to_axis_angle(self.local_rotations)

    def groups(self) -> dict[str, np.ndarray]:
        """The pose groups, ready for full_pose_from_groups(**result.groups())."""
        return {g.name: self.params[g.name] for g in J.POSE_GROUPS}

    def joint_positions(self) -> np.ndarray:
        """[T, 55, 3] posed joints of the target rig (FK, no mesh)."""
        return fk(smplx_skeleton(self.rest_joints), self.local_rotations, self.pelvis_positions)[1]


def _leg_length(pos: np.ndarray, idx: dict[str, int]) -> float | None:
    lengths = []
    for side in ("left", "right"):
        h, k, a = (idx.get(f"{side}_{n}", -1) for n in ("hip", "knee", "ankle"))
        if min(h, k, a) >= 0:
            lengths.append(np.linalg.norm(pos[k] - pos[h]) + np.linalg.norm(pos[a] - pos[k]))
    return float(np.mean(lengths)) if lengths else None


def _source_tip(skel, s: int, pos: np.ndarray, eps: float) -> int | None:
    """First point off joint s along its longest descending branch (end sites included)."""
    best, best_d = None, eps
    stack = [(c, [c]) for c in skel.children(s)]
    while stack:
        j, path = stack.pop()
        kids = skel.children(j)
        if not kids:
            d = np.linalg.norm(pos[j] - pos[s])
            if d > best_d:
                best_d, best = d, path
        stack += [(c, path + [c]) for c in kids]
    if best is None:
        return None
    return next(j for j in best if np.linalg.norm(pos[j] - pos[s]) > eps)


def build_plan(skel, rest_joints: np.ndarray, bone_map: BoneMap) -> RetargetPlan:
    """Precompute the per-joint alignment for an identity-rest source skeleton."""
    bone_map.validate(skel)
    _, ps = skel.rest_world()
    pt = rest_joints
    eps = 1e-4 * max(float(np.ptp(ps[:, 1])), 1e-6)
    n = J.NUM_JOINTS
    src = np.full(n, -1)
    for t, s in bone_map.mapping.items():
        src[J.JOINT_INDEX[t]] = skel.index(s)
    mapped_src = set(int(s) for s in src if s >= 0)
    tchildren = [list(J.children(j)) for j in range(n)]

    def first_mapped(c: int) -> list[int]:
        return [c] if src[c] >= 0 else [d for k in tchildren[c] for d in first_mapped(k)]

    pairs: list[list[_Pair]] = [[] for _ in range(n)]
    axes: list[list[tuple[int, int, int, int]]] = [[] for _ in range(n)]
    align = Q.identity(n)
    eff = src.copy()
    for j in range(n):
        s = src[j]
        if s < 0:
            if J.PARENTS[j] >= 0:
                align[j] = align[J.PARENTS[j]]
            continue
        work = [d for c in tchildren[j] for d in first_mapped(c)]
        while work:
            c = work.pop(0)
            sc = src[c]
            if sc == s or (skel.is_ancestor(s, sc) and np.linalg.norm(ps[sc] - ps[s]) < eps):
                work += [d for k in tchildren[c] for d in first_mapped(k)]
                continue
            if not skel.is_ancestor(s, sc):
                continue
            inner = skel.path(s, sc)[1:-1]
            pairs[j].append(_Pair(pt[c] - pt[j], c, sc, not (set(inner) & mapped_src), bool(inner)))
        if not pairs[j]:
            tip = _source_tip(skel, s, ps, eps)
            name = J.JOINT_NAMES[j]
            if name in _TIP_DIRECTIONS:
                tv = np.array(_TIP_DIRECTIONS[name])
            elif name in _TIP_CHILD:
                tv = pt[J.JOINT_INDEX[_TIP_CHILD[name]]] - pt[j]
            elif tchildren[j]:
                tv = pt[tchildren[j][0]] - pt[j]
            else:
                tv = pt[j] - pt[J.PARENTS[j]]
            if tip is not None:
                inner = skel.path(s, tip)[1:-1]
                pairs[j].append(_Pair(tv, -1, tip, not (set(inner) & mapped_src), bool(inner)))
        if not pairs[j]:
            align[j] = align[J.PARENTS[j]] if J.PARENTS[j] >= 0 else Q.identity()
            continue
        for p in pairs[j]:
            p.s_vec = ps[p.s_node] - ps[s]
        align[j], axes[j] = _align(j, pairs[j], pt, ps)
        if len(pairs[j]) == 1 and pairs[j][0].frame_ok:  # co-located unmapped joints on the bone add their twist
            for k in skel.path(s, pairs[j][0].s_node)[1:-1]:
                if np.linalg.norm(ps[k] - ps[s]) < eps:
                    eff[j] = k
    idx_t = {nm: i for i, nm in enumerate(J.JOINT_NAMES)}
    idx_s = {t: int(src[J.JOINT_INDEX[t]]) for t in bone_map.mapping}
    lt, ls = _leg_length(pt, idx_t), _leg_length(ps, idx_s)
    scale = lt / ls if lt and ls else 1.0
    return RetargetPlan(src, eff, align, pairs, scale, axes)


def _fit(tv: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Rotation taking unit target directions tv [N, 3] onto source directions sv [N, 3]."""
    if len(tv) == 1:
        return Q.between(tv[0], sv[0])
    sing = np.linalg.svd(tv, compute_uv=False)
    if sing[1] < 1e-3 * sing[0]:  # (anti)collinear: the fit is free about that axis
        return Q.between(tv.mean(0), sv.mean(0))
    return Q.fit_rotation(tv, sv)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _look(primary_t, primary_s, lateral_t, lateral_s) -> np.ndarray:
    """Primary direction exactly, then the twist about it that best aligns the lateral axis."""
    r = Q.between(primary_t, primary_s)
    a = np.cross(np.cross(_unit(primary_s), Q.rotate(r, lateral_t)), _unit(primary_s))
    b = np.cross(np.cross(_unit(primary_s), lateral_s), _unit(primary_s))
    if np.linalg.norm(a) < 1e-9 or np.linalg.norm(b) < 1e-9:
        return r
    return Q.mul(Q.between(a, b), r)


def _align(j: int, pairs: list[_Pair], pt: np.ndarray, ps: np.ndarray):
    """Rest alignment of target joint j, and the (t_a, t_b, s_a, s_b) point pairs whose
    difference defines its lateral axis (for the error report).

    Branching joints use robust axes, not every child offset (hip and shoulder offsets from
    pelvis / chest differ between rigs): pelvis and chest align their left-right axis
    (hips, shoulders) only; a wrist with fingers aims at the middle finger and twists to the
    index-pinky axis; anything else with several children is a least-squares fit."""
    if len(pairs) == 1:
        return Q.between(pairs[0].t_vec, pairs[0].s_vec), []
    name = {J.JOINT_NAMES[p.t_node]: p for p in pairs if p.t_node >= 0}
    side = [(name[k], name[J.mirror_name(k)]) for k in name if k.startswith("left_") and J.mirror_name(k) in name
            and not any(f in k for f in ("index", "middle", "ring", "pinky", "thumb"))]
    if side:
        lp, rp = side[0]
        axis = (lp.t_node, rp.t_node, lp.s_node, rp.s_node)
        return Q.between(pt[lp.t_node] - pt[rp.t_node], ps[lp.s_node] - ps[rp.s_node]), [axis]
    fingers = {k.split("_", 1)[1][:-1]: p for k, p in name.items() if k[-1] == "1" and "_" in k}
    if "middle" in fingers or "index" in fingers:
        prim = fingers.get("middle", fingers.get("index"))
        a = fingers.get("index")
        b = fingers.get("pinky", fingers.get("ring"))
        if a is not None and b is not None and a is not b:
            axis = (a.t_node, b.t_node, a.s_node, b.s_node)
            return _look(prim.t_vec, prim.s_vec, pt[a.t_node] - pt[b.t_node], ps[a.s_node] - ps[b.s_node]), [axis]
        return Q.between(prim.t_vec, prim.s_vec), []
    tv = np.array([_unit(p.t_vec) for p in pairs])
    sv = np.array([_unit(p.s_vec) for p in pairs])
    return _fit(tv, sv), []


def _world_rotations(plan: RetargetPlan, ws: np.ndarray, psf: np.ndarray) -> np.ndarray:
    t, n = ws.shape[0], J.NUM_JOINTS
    w = np.empty((t, n, 4))
    for j in range(n):
        if plan.src[j] < 0:
            continue
        w0 = Q.mul(ws[:, plan.eff[j]], plan.align[j][None])
        use = [p for p in plan.pairs[j] if p.frame_ok]
        if any(p.via for p in use):
            s, e = plan.src[j], plan.eff[j]
            carried = np.stack([Q.rotate(ws[:, e], p.s_vec) for p in use], 1)
            actual = np.stack([psf[:, p.s_node] - psf[:, s] for p in use], 1)
            if len(use) == 1:
                c = Q.between(carried[:, 0], actual[:, 0])
            else:
                c = Q.fit_rotation(carried / np.linalg.norm(carried, axis=-1, keepdims=True),
                                   actual / np.maximum(np.linalg.norm(actual, axis=-1, keepdims=True), 1e-12))
            w0 = Q.mul(c, w0)
        w[:, j] = w0
    for j in range(n):  # unmapped: rigid with the parent, so mapped chains across them stay exact
        if plan.src[j] < 0:
            w[:, j] = w[:, J.PARENTS[j]] if J.PARENTS[j] >= 0 else Q.identity(t)
    return w


def _local(w: np.ndarray) -> np.ndarray:
    par = np.array(J.PARENTS)
    local = Q.mul(Q.conj(w[:, np.maximum(par, 0)]), w)
    local[:, 0] = w[:, 0]
    return Q.canonical(Q.normalize(local))


def retarget(source: Animation, target=None, bone_map: BoneMap | dict | None = None, fps: float | None = None,
             betas: np.ndarray | None = None, scale_root: bool | float = True, foot_cleanup: bool = False) -> RetargetResult:
    """Retarget `source` onto the SMPL-X armature of `target` (BodyModelData, BodyModel,
    [55, 3] rest joints, or None for the approximate template).

    fps: resample first (slerp / lerp) when given; bone_map: BoneMap, {smplx: source} dict
    or None (detected); scale_root: True (leg length ratio), False (1) or a factor;
    foot_cleanup: pin feet during detected contacts (see footcontact.clean_feet)."""
    rest = rest_joints_of(target, betas)
    anim = with_identity_rest(source)
    if fps is not None:
        anim = resample(anim, fps)
    copy = is_smplx_skeleton(anim.skeleton) and bone_map is None
    if isinstance(bone_map, dict):
        bone_map = BoneMap(dict(bone_map), "custom", {t: "user" for t in bone_map})
    if bone_map is None:
        bone_map = BoneMap({n: n for n in J.JOINT_NAMES}, "smplx", {}) if copy else detect_bone_map(anim.skeleton)
    plan = build_plan(anim.skeleton, rest, bone_map)
    root_scale = plan.scale if scale_root is True else (1.0 if scale_root is False else float(scale_root))
    ws, psf = anim.fk()
    if copy:
        local = Q.canonical(Q.normalize(anim.rotations.copy()))
    else:
        local = _local(_world_rotations(plan, ws, psf))
        rest_pose = [j for j in range(1, J.NUM_JOINTS) if plan.src[j] < 0]
        local[:, rest_pose] = Q.identity()  # exactly, not a round-off away
    pelvis = root_scale * psf[:, plan.src[0]]
    if not (np.isfinite(local).all() and np.isfinite(pelvis).all()):
        raise MotionError(f"{anim.meta.get('source', 'motion')}: retargeting produced non-finite values")
    report: dict = {"mode": "copy" if copy else "retarget", "notes": list(anim.meta.get("notes", []))}
    if foot_cleanup:
        from .footcontact import clean_feet

        local, pelvis, report["feet"] = clean_feet(local, pelvis, rest, anim.fps)
    params = smplx_params(local, pelvis, rest)
    extras = {k: v for k, v in anim.extras.items() if k in ("betas", "expression", "face_shape", "gender")}
    return RetargetResult(local, pelvis, rest, anim.fps, bone_map, root_scale, params, extras, report, plan)


def direction_errors(source: Animation, result: RetargetResult) -> dict[str, tuple[float, float]]:
    """Per target joint: (mean, max) angle in degrees between the target bone direction and
    the source bone direction it follows, over all frames. source: the animation that was
    retargeted, at the result's frame rate (resample it the same way)."""
    plan = result.plan
    anim = with_identity_rest(source)
    if abs(anim.fps - result.fps) > 1e-9:
        anim = resample(anim, result.fps)
    _, psf = anim.fk()
    wt, pt = fk(smplx_skeleton(result.rest_joints), result.local_rotations, result.pelvis_positions)
    out = {}
    for j in range(J.NUM_JOINTS):
        s = plan.src[j]
        if s < 0 or not plan.pairs[j]:
            continue
        errs = []
        for ta, tb, sa, sb in plan.axes[j]:  # branching joints: their left-right axis
            errs.append(np.degrees(Q.angle_between(pt[:, ta] - pt[:, tb], psf[:, sa] - psf[:, sb])))
        for p in plan.pairs[j] if not plan.axes[j] else []:
            dt = pt[:, p.t_node] - pt[:, j] if p.t_node >= 0 else Q.rotate(wt[:, j], p.t_vec)
            errs.append(np.degrees(Q.angle_between(dt, psf[:, p.s_node] - psf[:, s])))
        e = np.concatenate(errs)
        out[J.JOINT_NAMES[j]] = (float(e.mean()), float(e.max()))
    return out

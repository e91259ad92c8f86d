"""Part-aware completion of what the photo does not see (the default reconstruct path, after the
network; `--model baseline` keeps the plain mirrored fill of avatar/baseline.py).

The tiny network starts from the baseline's colour prior, whose unseen side is the front mirrored
onto the back (the face on the back of the head, front prints on the back of shirts), and it
learnt little beyond that. This replaces the colours of the Gaussians the photo does not see, or
sees only at grazing angles or next to an occluding body part, by a rule:

- body parts from the skinning weights: head, neck, torso, each upper / lower arm, hands, each
  upper / lower leg, feet (`PART_JOINTS`);
- how well the photo sees a Gaussian (`seen_confidence`, in [0, 1]): the baseline's visibility
  (faces the camera, front-most along its ray in the fitted body's point z-buffer, inside the
  person mask), times a ramp on the facing cosine (grazing = low), times 0 next to an occluder:
  where another body part lies in front by more than DEPTH_TOLERANCE within OCCLUDER_MARGIN of
  the person's height in the image (the fit's limbs are not exactly where the photo's are, so
  what lies around a hand in the photo may show the hand);
- the fill of each part (`part_profiles`): a low-frequency colour profile along the part's axis
  (bone direction of the canonical T-pose; the vertical for head, neck and torso): at each 1 cm
  step the weighted per-channel median of the part's own well-seen Gaussians within a Gaussian
  window of PROFILE_SIGMA along the axis, weighted towards the sides ((1.15 - facing cosine)^3), so
  that front-only details (prints, text, buttons: seen face-on) lose to the garment's base colour
  that wraps round the sides. The head's front-facing Gaussians (the face: canonical normal
  towards +z, below the hairline) are never a source: the back of the head takes the colour of
  the visible sides / top (hair, or scalp), below the hairline the colour seen at the sides just
  above the eyes (not the ears' or cheeks' skin);
- colour = c * network colour + (1 - c) * fill, c = the confidence smoothed over the Gaussian's
  canonical neighbours (no seam at the visibility boundary; well-seen Gaussians, c = 1, keep the
  network's colour exactly). A part with no well-seen Gaussian takes its mirror part's profile,
  then the profile of the part it hangs from at their joint, else keeps the network's colours;
- geometry (`complete_geometry`): where c < 1/2 the network's in-surface scales are raised to at
  least MIN_RADIUS. tiny's Gaussians are small discs (radius ~ -0.35 in the surface, -0.8 along
  the normal) with gaps between them, and through the gaps of the back one sees the inside of the
  front: the front's motif, speckled, on the back (motif correlation 0.10 -> 0.04 with the floor,
  -0.34 dB on the back views of two held-out subjects).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter
from scipy.spatial import cKDTree

from ..body import joints as J
from .baseline import DEPTH_TOLERANCE, FACING_COS, photo_depth

# part -> the joints whose skinning weight belongs to it (a joint not listed: its nearest listed ancestor)
PART_JOINTS: dict[str, tuple[str, ...]] = {
    "torso": ("pelvis", "spine1", "spine2", "spine3", "left_collar", "right_collar"),
    "neck": ("neck",),
    "head": ("head", "jaw", "left_eye_smplhf", "right_eye_smplhf"),
    "left_upper_arm": ("left_shoulder",), "right_upper_arm": ("right_shoulder",),
    "left_forearm": ("left_elbow",), "right_forearm": ("right_elbow",),
    "left_hand": ("left_wrist",), "right_hand": ("right_wrist",),
    "left_thigh": ("left_hip",), "right_thigh": ("right_hip",),
    "left_shin": ("left_knee",), "right_shin": ("right_knee",),
    "left_foot": ("left_ankle", "left_foot"), "right_foot": ("right_ankle", "right_foot"),
}
PARTS: tuple[str, ...] = tuple(PART_JOINTS)
# where a part with no well-seen Gaussian takes its fill from (after its mirror part): the part
# it hangs from, at the joint between them (trousers go on down the legs, sleeves down the arms)
PARENT_PART: dict[str, str] = {
    "neck": "torso", "head": "neck", **{f"{s}_{c}": (f"{s}_{p}" if p != "torso" else "torso") for s in ("left", "right")
                                        for c, p in (("upper_arm", "torso"), ("forearm", "upper_arm"), ("hand", "forearm"),
                                                     ("thigh", "torso"), ("shin", "thigh"), ("foot", "shin"))},
}
# the joint a part's axis starts at and the joint it points to (None: the vertical)
_AXES: dict[str, tuple[str, str] | None] = {
    "torso": None, "neck": None, "head": None,
    **{f"{s}_{p}": (a.format(s), b.format(s)) for s in ("left", "right") for p, (a, b) in {
        "upper_arm": ("{}_shoulder", "{}_elbow"), "forearm": ("{}_elbow", "{}_wrist"),
        "hand": ("{}_wrist", "{}_middle1"), "thigh": ("{}_hip", "{}_knee"),
        "shin": ("{}_knee", "{}_ankle"), "foot": ("{}_ankle", "{}_foot")}.items()},
}

GRAZING_COS = (FACING_COS, 0.45)  # confidence ramps from 0 to 1 over this facing cosine range
OCCLUDER_MARGIN = 0.03  # of the person's height in the image
FRAME_MARGIN = 0.02  # of the photo's larger side: Gaussians this close to the frame's edge are not well seen
SOURCE_CONFIDENCE = 0.99  # well-seen: the sources of the fill
PROFILE_STEP = 0.01  # metres along the part axis
PROFILE_SIGMA = 0.04  # metres: the window of each step's median
PROFILE_BLUR = 0.03  # metres: the profile is then blurred by this (no bands where the median flips)
MIN_SOURCES = 30  # a part with fewer well-seen Gaussians (or under 2 % of its own) takes its fill elsewhere
SIDE_POWER = 3  # source weight (1.15 - facing cosine) ** SIDE_POWER: 0.34 at the sides, 0.003 face-on
SMOOTH_NEIGHBOURS = 24  # canonical neighbours averaged into the blend weight
FACE_NORMAL_Z = 0.3  # head Gaussians whose canonical normal has z above this, below the hairline, are the face
HAIRLINE_ABOVE_EYES = 0.05  # metres
HAIR_BELOW_HAIRLINE = 0.02  # metres: the head's fill below the hairline is its profile this far below it


def part_of_joint() -> np.ndarray:
    """[J] part index of every joint (its own part, or its nearest ancestor's)."""
    table = {J.JOINT_INDEX[j]: i for i, p in enumerate(PARTS) for j in PART_JOINTS[p]}
    out = np.zeros(J.NUM_JOINTS, np.int64)
    for j in range(J.NUM_JOINTS):
        k = j
        while k not in table:
            k = J.PARENTS[k]
        out[j] = table[k]
    return out


def part_labels(weights: np.ndarray) -> np.ndarray:
    """[N, J] skinning weights -> [N] part index (the part with the largest summed weight)."""
    m = np.zeros((J.NUM_JOINTS, len(PARTS)))
    m[np.arange(J.NUM_JOINTS), part_of_joint()] = 1.0
    return (np.asarray(weights) @ m).argmax(1)


# parts that overlap at their joint in every pose and are no occluders of each other there (the
# chin over the neck; the neck into the shoulders)
_NOT_OCCLUDERS = {PARTS.index("neck"): [PARTS.index("head"), PARTS.index("torso")],
                  PARTS.index("head"): [PARTS.index("neck")], PARTS.index("torso"): [PARTS.index("neck")]}
MIN_RADIUS = -0.3  # (radius + 1) x the knn distance: the thinnest a completed Gaussian gets


def complete_geometry(radius: np.ndarray, rotation_aa: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The network's radius [N, 3] and rotation_aa [N, 3] with the completed Gaussians (c < 1/2)
    no smaller than MIN_RADIUS along their two in-surface axes (the frame's first two; the normal
    axis and the rotation are the network's: a thicker normal axis fattens every silhouette,
    -2.4 dB on held-out back views, the rotation made no difference)."""
    done = (np.asarray(c) < 0.5)[:, None] & (np.arange(3) < 2)
    radius = np.where(done, np.maximum(radius, MIN_RADIUS), radius)
    return radius, np.array(rotation_aa, np.float64)


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def seen_confidence(posed: np.ndarray, normals: np.ndarray, part: np.ndarray, k: np.ndarray,
                    world_to_camera: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(confidence [N] in [0, 1], facing cosine [N]) of N posed surface points (world, photo pose)
    with part labels [N]: see the module doc. The z-buffer is the baseline's (visible_points)."""
    d = photo_depth(posed, normals, k, world_to_camera, mask)
    xy, z, cos, px, cell, gx, gy, ci = d.xy, d.z, d.cos, d.px, d.cell, d.gx, d.gy, d.ci
    h, w = mask.shape
    if not len(px):
        return np.zeros(len(posed)), cos
    vis = d.visible
    # occluders: per part, the nearest depth of every OTHER part's front-most points within the margin
    rows = np.ptp(xy[px, 1]) if len(px) > 1 else 0.0
    radius = max(1, int(round(OCCLUDER_MARGIN * rows / cell)))
    near_occluder = np.zeros(len(posed), dtype=bool)
    for p in np.unique(part[vis]):
        other = px[(part[px] != p) & ~np.isin(part[px], _NOT_OCCLUDERS.get(int(p), []))]
        if not len(other):
            continue
        zo = np.full(gx * gy, np.inf)
        np.minimum.at(zo, ci[other], z[other])
        zo = minimum_filter(zo.reshape(gy, gx), size=2 * radius + 1, mode="constant", cval=np.inf).ravel()
        mine = np.where(vis & (part == p))[0]
        near_occluder[mine] = zo[ci[mine]] < z[mine] - DEPTH_TOLERANCE
    m = FRAME_MARGIN * max(h, w)
    in_frame = (xy[:, 0] >= m) & (xy[:, 0] < w - m) & (xy[:, 1] >= m) & (xy[:, 1] < h - m)
    conf = vis * in_frame * (~near_occluder) * _smoothstep(cos, *GRAZING_COS)
    return conf, cos


def _axis_coords(canonical: np.ndarray, part: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """[N] coordinate (metres) of each canonical point along its part's axis."""
    t = canonical[:, 1].copy()  # head, neck, torso and the face: the vertical
    for i, name in enumerate(PARTS):
        ax = _AXES[name]
        if ax is None:
            continue
        sel = part == i
        a, b = rest_joints[J.JOINT_INDEX[ax[0]]], rest_joints[J.JOINT_INDEX[ax[1]]]
        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        t[sel] = (canonical[sel] - a) @ d
    return t


def _weighted_median_profile(t_src: np.ndarray, col: np.ndarray, w: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """[G, 3]: at each grid value g the per-channel weighted median of col [S, 3] with weights
    w * exp(-(t_src - g)^2 / 2 sigma^2)."""
    kern = w[None, :] * np.exp(-0.5 * ((grid[:, None] - t_src[None, :]) / PROFILE_SIGMA) ** 2)  # [G, S]
    kern /= np.maximum(kern.sum(1, keepdims=True), 1e-12)
    out = np.empty((len(grid), 3))
    for c in range(3):
        order = np.argsort(col[:, c])
        cum = np.cumsum(kern[:, order], axis=1)
        idx = np.minimum((cum < 0.5).sum(1), len(order) - 1)
        out[:, c] = col[order[idx], c]
    return out


def part_profiles(t: np.ndarray, colors: np.ndarray, part: np.ndarray, source: np.ndarray,
                  weight: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """part index -> (grid [G], colours [G, 3]) from the source points of that part."""
    out = {}
    for p in np.unique(part):
        s = np.where(source & (part == p))[0]
        if len(s) < max(MIN_SOURCES, 0.02 * (part == p).sum()):
            continue
        lo, hi = t[part == p].min(), t[part == p].max()
        grid = np.arange(lo, hi + PROFILE_STEP, PROFILE_STEP)
        if len(s) > 4000:  # the median does not need every source
            s = s[np.random.default_rng(0).choice(len(s), 4000, replace=False)]
        prof = _weighted_median_profile(t[s], colors[s], weight[s], grid)
        r = int(np.ceil(3 * PROFILE_BLUR / PROFILE_STEP))
        g = np.exp(-0.5 * (np.arange(-r, r + 1) * PROFILE_STEP / PROFILE_BLUR) ** 2)
        pad = np.pad(prof, ((r, r), (0, 0)), mode="edge")
        prof = np.stack([np.convolve(pad[:, c], g / g.sum(), mode="valid") for c in range(3)], 1)
        out[int(p)] = (grid, prof)
    return out


def _mirror_part(i: int) -> int:
    if i >= len(PARTS):
        return i
    name = PARTS[i]
    return PARTS.index(J.mirror_name(name)) if J.mirror_name(name) in PARTS else i


def _attach_coords(rest_joints: np.ndarray) -> dict[str, float]:
    """child part -> the axis coordinate, in its PARENT_PART's axis, of the joint it starts at."""
    first = {"neck": "neck", "head": "head", **{n: a[0] for n, a in _AXES.items() if a is not None}}
    out = {}
    for child, parent in PARENT_PART.items():
        pt = rest_joints[J.JOINT_INDEX[first[child]]][None]
        out[child] = float(_axis_coords(pt, np.array([PARTS.index(parent)]), rest_joints)[0])
    return out


def _fill_source(p: int, prof: dict, attach: dict[str, float]) -> tuple[int, float | None] | None:
    """(part whose profile fills part p, None: along the profile / for an ancestor: the one axis
    coordinate to read it at) or None."""
    for q in (p, _mirror_part(p)):
        if q in prof:
            return q, None
    if p >= len(PARTS):  # the face: no seen face, its fill is the head's
        return _fill_source(PARTS.index("head"), prof, attach)
    child = PARTS[p]
    while child in PARENT_PART:
        parent = PARENT_PART[child]
        for q in (PARTS.index(parent), _mirror_part(PARTS.index(parent))):
            if q in prof:
                return q, attach[child]
        child = parent
    return None


def complete_colors(colors: np.ndarray, canonical: np.ndarray, canonical_normals: np.ndarray, weights: np.ndarray,
                    posed: np.ndarray, posed_normals: np.ndarray, rest_joints: np.ndarray, k: np.ndarray,
                    world_to_camera: np.ndarray, mask: np.ndarray, face_top_y: float | None = None,
                    source_colors: np.ndarray | None = None,
                    seen: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """(completed colours [N, 3], the blend weight c [N]: 1 = the network's colour kept, 0 = all
    fill, a few numbers about it) (module doc).
    colors: the network's [N, 3]; canonical / canonical_normals: T-pose points (on the clothing
    layer) and their template normals; weights [N, J]; posed / posed_normals: the body as in the
    photo (world); rest_joints [J, 3]; k, world_to_camera, mask: the photo's camera and person
    mask; face_top_y: the hairline height in the canonical frame (default: the eyes + 5 cm);
    source_colors [N, 3]: the colours the fill is made of (default: colors; the product passes
    the photo's, the colour prior: what the photo shows, not the network's reading of it);
    seen: (confidence [N], facing cosine [N]) given instead of seen_confidence of the one photo
    (several photos: the best photo's per Gaussian, avatar/multiview.py)."""
    colors = np.asarray(colors, np.float64)
    part = part_labels(weights)
    conf, cos = seen if seen is not None else seen_confidence(posed, posed_normals, part, k, world_to_camera, mask)
    head = PARTS.index("head")
    if face_top_y is None:
        eyes = rest_joints[[J.JOINT_INDEX["left_eye_smplhf"], J.JOINT_INDEX["right_eye_smplhf"]], 1].mean()
        face_top_y = float(eyes) + HAIRLINE_ABOVE_EYES
    face = (part == head) & (canonical_normals[:, 2] > FACE_NORMAL_Z) & (canonical[:, 1] < face_top_y)
    # the face is a part of its own for the fill: never a source of the head's (hair / scalp)
    # profile, and its own unseen Gaussians (a turned face) take the seen face's base colour
    part = np.where(face, len(PARTS), part)
    source = conf >= SOURCE_CONFIDENCE
    t = _axis_coords(canonical, part, rest_joints)
    src = colors if source_colors is None else np.asarray(source_colors, np.float64)
    prof = part_profiles(t, src, part, source, np.clip(1.15 - cos, 0.0, 1.0) ** SIDE_POWER)
    fill = colors.copy()
    has_fill = np.zeros(len(colors), bool)
    attach = _attach_coords(rest_joints)
    # the head below the hairline (the back of the head, the nape) takes the colour of the sides
    # just above the eyes: hair, or the scalp where there is none
    t_fill = np.where(part == head, np.maximum(t, face_top_y - HAIR_BELOW_HAIRLINE), t)
    for p in np.unique(part):
        sel = part == p
        q = _fill_source(int(p), prof, attach)
        if q is None:
            continue
        if q[1] is None:
            grid, pc = prof[q[0]]
            fill[sel] = np.stack([np.interp(t_fill[sel], grid, pc[:, c]) for c in range(3)], 1)
        else:  # an ancestor's colour at the joint it shares with the part's chain
            grid, pc = prof[q[0]]
            fill[sel] = [np.interp(q[1], grid, pc[:, c]) for c in range(3)]
        has_fill[sel] = True
    # the blend weight: well-seen Gaussians keep the network's colour (1); the others the
    # confidence averaged over their canonical neighbours of the same part (a ramp over a few
    # centimetres at the visibility boundary; neighbours on another part count as their own)
    _, nn = cKDTree(canonical).query(canonical, k=SMOOTH_NEIGHBOURS)
    c = np.where(part[nn] == part[:, None], conf[nn], conf[:, None]).mean(1)
    c = np.where(source | ~has_fill, 1.0, c)
    out = c[:, None] * colors + (1 - c[:, None]) * fill
    names = PARTS + ("face",)
    info = {"completed_fraction": float((c < 1.0).mean()), "seen_fraction": float(source.mean()),
            "parts_without_source": [names[int(p)] for p in np.unique(part) if int(p) not in prof]}
    return np.clip(out, 0, 1), c, info

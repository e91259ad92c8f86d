"""Procedural garments: an outfit (tops, trousers / shorts, skirts / dresses, shoes, socks, hair)
as rules over the zero-shape rest T-pose, painted into a UV texture and, for loose clothing,
turned into small geometry offsets.

Every rule takes rest positions P [N, 3] and part labels [N] (regions.py) so the same rule
masks texels (for the texture) and vertices (for the offsets).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from . import patterns as PT
from ..body.sampling import vertex_normals
from .regions import PART_INDEX, Landmarks

GARMENT_KINDS = ("top", "bottom", "skirt", "dress", "shoes", "socks", "hair")
TOP_STYLES = ("tank", "tshirt", "shirt", "longsleeve", "sweater", "jacket", "turtleneck")
BOTTOM_STYLES = ("shorts", "knee", "capri", "trousers")
HAIR_STYLES = ("bald", "buzz", "short", "medium", "long", "bun")


@dataclass
class Fabric:
    colour: tuple[float, float, float]
    colour2: tuple[float, float, float]
    pattern: str = "solid"
    params: dict = field(default_factory=dict)  # scale (m), angle (rad), duty, radius, seed, print centre/size/shape

    @staticmethod
    def from_dict(d: dict) -> "Fabric":
        return Fabric(tuple(d["colour"]), tuple(d["colour2"]), d.get("pattern", "solid"), dict(d.get("params", {})))


@dataclass
class Garment:
    kind: str  # one of GARMENT_KINDS
    style: str
    fabric: Fabric
    params: dict = field(default_factory=dict)  # rule parameters (heights in metres, arm/leg coordinates 0..1)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "Garment":
        return Garment(d["kind"], d["style"], Fabric.from_dict(d["fabric"]), dict(d.get("params", {})))


# --------------------------------------------------------------------------- sampling

def sample_fabric(rng: np.random.Generator, lm: Landmarks, kind: str, allow: tuple[str, ...] = PT.PATTERNS,
                  avoid=None) -> Fabric:
    """A fabric; `avoid` (the skin colour): its main colour is redrawn (up to 6 times) while it is
    close to it, so clothes do not read as bare skin."""
    c1 = PT.random_cloth_colour(rng)
    for _ in range(6):
        if avoid is None or np.abs(np.subtract(c1, avoid)).sum() > 0.5:
            break
        c1 = PT.random_cloth_colour(rng)
    c2 = PT.contrast_colour(c1, rng)
    weights = {"solid": 0.38, "stripes": 0.15, "checks": 0.1, "dots": 0.09, "noise": 0.13, "camo": 0.05, "print": 0.10}
    names = [k for k in weights if k in allow]
    p = np.array([weights[k] for k in names])
    pattern = names[rng.choice(len(names), p=p / p.sum())]
    params: dict = {"seed": int(rng.integers(1 << 30))}
    if pattern == "stripes":
        params.update(scale=float(rng.uniform(0.015, 0.09)), duty=float(rng.uniform(0.25, 0.6)),
                      angle=float(rng.choice([0.0, 0.0, np.pi / 2, rng.uniform(0.3, 1.2)])))
    elif pattern == "checks":
        params.update(scale=float(rng.uniform(0.02, 0.07)), angle=float(rng.choice([0.0, np.pi / 4])))
    elif pattern == "dots":
        params.update(scale=float(rng.uniform(0.025, 0.07)), radius=float(rng.uniform(0.15, 0.32)))
    elif pattern == "noise":
        params.update(scale=float(rng.uniform(0.01, 0.06)))
        c2 = PT.jitter_colour(c1, rng, 0.01, 0.05, 0.0)
        c2 = tuple(float(np.clip(c * rng.uniform(0.65, 1.35), 0, 1)) for c in c2)
    elif pattern == "camo":
        params.update(scale=float(rng.uniform(0.05, 0.15)))
    elif pattern == "print":
        params.update(centre=[0.0, float(lm.chest_y - rng.uniform(0.0, 0.08)), 0.0], size=float(rng.uniform(0.035, 0.075)),
                      shape=int(rng.integers(5)), front_z=0.02)
    return Fabric(c1, c2, pattern, params)


def sample_outfit(rng: np.random.Generator, lm: Landmarks, varied_pose: bool, skin=None) -> tuple[list[Garment], dict]:
    """Garments (painted in this order) and face details (hair colour, eye colour, ...); fabric
    colours keep away from the skin colour `skin`."""
    out: list[Garment] = []
    dress = rng.uniform() < 0.12 and not varied_pose
    skirt = (not dress) and rng.uniform() < 0.18 and not varied_pose
    # bottoms
    if dress:
        pass
    elif skirt:
        length = float(rng.uniform(0.2, 0.95))
        out.append(Garment("skirt", "skirt", sample_fabric(rng, lm, "skirt", ("solid", "stripes", "noise", "checks", "dots"), skin),
                           {"waist": float(lm.waist_y + rng.uniform(-0.06, 0.02)), "length": length,
                            "flare": float(rng.uniform(0.04, 0.3)), "offset": 0.006}))
    else:
        style = BOTTOM_STYLES[rng.choice(4, p=[0.2, 0.1, 0.1, 0.6])]
        length = {"shorts": rng.uniform(0.15, 0.35), "knee": rng.uniform(0.42, 0.55), "capri": rng.uniform(0.65, 0.8),
                  "trousers": rng.uniform(0.93, 1.02)}[style]
        fab = sample_fabric(rng, lm, "bottom", ("solid", "solid", "noise", "checks", "stripes", "camo"), skin)
        if rng.uniform() < 0.3:  # jeans
            fab = Fabric(PT.jitter_colour(PT.CLOTH_COLOURS[rng.choice(["denim", "navy", "light_blue", "black"])], rng),
                         (0, 0, 0), "noise", {"scale": 0.02, "seed": int(rng.integers(1 << 30))})
            fab.colour2 = tuple(float(np.clip(c * 1.3, 0, 1)) for c in fab.colour)
        out.append(Garment("bottom", style, fab, {"waist": float(lm.waist_y + rng.uniform(-0.08, 0.02)),
                                                  "length": float(length), "offset": float(rng.uniform(0.003, 0.012))}))
    # socks (visible only with short bottoms)
    if rng.uniform() < 0.3:
        out.append(Garment("socks", "socks", Fabric(PT.random_cloth_colour(rng, 0.7), (1, 1, 1)),
                           {"height": float(lm.ankle_y + rng.uniform(0.05, 0.25)), "offset": 0.002}))
    # top
    style = TOP_STYLES[rng.choice(len(TOP_STYLES), p=[0.1, 0.3, 0.15, 0.15, 0.12, 0.1, 0.08])]
    sleeve = {"tank": -1.0, "tshirt": rng.uniform(0.2, 0.45), "shirt": rng.choice([rng.uniform(0.25, 0.45), 1.0]),
              "longsleeve": rng.uniform(0.9, 1.0), "sweater": 1.0, "jacket": 1.02, "turtleneck": 1.0}[style]
    hem = lm.hip_y + rng.uniform(-0.08, 0.14) if style != "jacket" else lm.hip_y - rng.uniform(0.0, 0.1)
    if dress:
        hem = lm.crotch_y + 0.02
    neck_depth = {"tank": rng.uniform(0.02, 0.09), "tshirt": rng.uniform(0.0, 0.06), "shirt": rng.uniform(0.04, 0.12),
                  "longsleeve": rng.uniform(0.0, 0.05), "sweater": rng.uniform(0.0, 0.04), "jacket": rng.uniform(0.12, 0.22),
                  "turtleneck": 0.0}[style]
    loose = {"tank": 0.004, "tshirt": 0.007, "shirt": 0.009, "longsleeve": 0.006, "sweater": 0.014, "jacket": 0.02,
             "turtleneck": 0.01}[style] * rng.uniform(0.6, 1.4)
    top_fabric = sample_fabric(rng, lm, "top", avoid=skin)
    top = Garment("top", style, top_fabric, {"sleeve": float(sleeve), "hem": float(hem), "neck_depth": float(neck_depth),
                                             "offset": float(loose), "open_front": bool(style == "jacket" and rng.uniform() < 0.6)})
    if style == "jacket" and top.params["open_front"]:  # an undershirt shows in the opening
        out.append(Garment("top", "tshirt", sample_fabric(rng, lm, "top", ("solid", "stripes", "print"), skin),
                           {"sleeve": 0.3, "hem": float(lm.hip_y + 0.05), "neck_depth": 0.02, "offset": 0.004, "open_front": False}))
    out.append(top)
    if dress:
        length = float(rng.uniform(0.2, 0.95))
        out.append(Garment("dress", "dress", top_fabric, {"waist": float(lm.waist_y), "length": length,
                                                          "flare": float(rng.uniform(0.05, 0.3)), "offset": 0.006}))
    # shoes
    shoe = rng.choice(["sneaker", "shoe", "boot"], p=[0.5, 0.3, 0.2])
    h = {"sneaker": rng.uniform(0.02, 0.06), "shoe": rng.uniform(0.0, 0.03), "boot": rng.uniform(0.12, 0.35)}[str(shoe)]
    sc = PT.random_cloth_colour(rng, 0.8)
    sole = PT.CLOTH_COLOURS["white"] if rng.uniform() < 0.5 else PT.CLOTH_COLOURS["black"]
    out.append(Garment("shoes", str(shoe), Fabric(sc, tuple(sole)), {"height": float(lm.ankle_y + h), "offset": 0.006}))
    # hair
    hair_names = list(PT.HAIR_WEIGHTS)
    hw = np.array([PT.HAIR_WEIGHTS[k] for k in hair_names])
    hc = PT.jitter_colour(PT.HAIR_COLOURS[hair_names[rng.choice(len(hair_names), p=hw / hw.sum())]], rng, 0.01, 0.05, 0.04)
    hstyle = HAIR_STYLES[rng.choice(len(HAIR_STYLES), p=[0.05, 0.1, 0.3, 0.25, 0.22, 0.08])]
    out.append(Garment("hair", hstyle, Fabric(hc, tuple(0.6 * np.asarray(hc))),
                       {"fringe": float(rng.uniform(0.0, 1.0) if rng.uniform() < 0.35 else 0.0),
                        "length": float(rng.uniform(0.0, 1.0)), "seed": int(rng.integers(1 << 30))}))
    eye_names = list(PT.EYE_COLOURS)
    face = {"eye_colour": PT.EYE_COLOURS[eye_names[rng.integers(len(eye_names))]], "hair_colour": hc,
            "lip_tint": float(rng.uniform(0.0, 1.0))}
    return out, face


# --------------------------------------------------------------------------- masks

def _is(part: np.ndarray, *names: str) -> np.ndarray:
    return np.isin(part, [PART_INDEX[n] for n in names])


def top_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    y, ax = p[:, 1], np.abs(p[:, 0])
    neck_cut = lm.neck_y - 0.035
    front = np.clip((p[:, 2] - 0.0) / 0.05, 0, 1)
    depth = g.params.get("neck_depth", 0.02)
    neckline = neck_cut - depth * front * np.clip(1.0 - ax / 0.09, 0, 1) ** 0.8
    if g.style == "turtleneck":
        neckline = np.full_like(y, lm.neck_y + 0.05)
    torso = _is(part, "torso") | (_is(part, "neck") & (g.style == "turtleneck"))
    m = torso & (y >= g.params["hem"]) & (y <= neckline)
    m |= _is(part, "neck") & (y <= neckline) & (y >= g.params["hem"])
    sleeve = g.params.get("sleeve", 0.3)
    if sleeve > 0:
        m |= _is(part, "arm") & (lm.arm_coord(p) <= sleeve)
        m |= _is(part, "hand") & (lm.arm_coord(p) <= sleeve)
    else:  # tank top: straps over the shoulders only
        m &= ~((y > lm.chest_y + 0.03) & (ax > 0.11))
        m &= ~_is(part, "arm")
    if g.params.get("open_front"):
        m &= ~((p[:, 2] > 0.04) & (ax < 0.045) & (y > g.params["hem"]))
    # the legs' tops belong to a long top too
    m |= _is(part, "leg") & (y >= g.params["hem"])
    return m


def bottom_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    y = p[:, 1]
    waist = g.params.get("waist", lm.waist_y)
    m = _is(part, "torso") & (y <= waist)
    m |= (_is(part, "leg", "foot") & (lm.leg_coord(p) <= g.params["length"]) & (y <= waist))
    return m


def shoes_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    return _is(part, "leg", "foot") & (p[:, 1] <= g.params["height"])


def hair_cover(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> tuple[np.ndarray, np.ndarray]:
    """(mask [N], depth [N] in metres inside the hair's edge: 0 at the hairline, larger inside);
    the geometry offsets taper to zero at the edge so hair does not look like a helmet."""
    n = len(p)
    if g.style == "bald":
        return np.zeros(n, bool), np.zeros(n)
    c = np.array([0.0, lm.eye_y, lm.head[2]])
    d = p - c
    t = ((1.0 - np.cos(np.arctan2(d[:, 0], d[:, 2]))) / 2.0) ** 1.5  # 0 front .. 1 back
    front_line = lm.eye_y + 0.068 - 0.04 * g.params.get("fringe", 0.0)
    back_line = lm.eye_y - {"buzz": 0.06, "short": 0.08, "medium": 0.1, "long": 0.1, "bun": 0.1}.get(g.style, 0.08)
    line = front_line * (1 - t) + back_line * t
    depth = p[:, 1] - line
    m = _is(part, "head", "neck") & (depth >= 0)
    if g.style in ("medium", "long"):
        # hair falling behind the ears and down the back of the neck / the upper back, a rounded tress
        lowest = lm.neck_y - 0.05 if g.style == "medium" else lm.chest_y - 0.14 * g.params.get("length", 0.5) - 0.02
        width = 0.075 + 0.05 * (g.style == "long")
        above = p[:, 1] - lowest
        half = width * np.sqrt(np.clip(above / 0.05, 0, 1))
        behind = d[:, 2] < 0.0 + 0.02 * (g.style == "medium")
        tress = _is(part, "head", "neck", "torso") & behind & (np.abs(p[:, 0]) < half) & (above >= 0) & (p[:, 1] < lm.eye_y)
        depth = np.where(tress & ~m, np.minimum(above, half - np.abs(p[:, 0])), depth)
        m |= tress
    return m, np.clip(depth, 0, None)


def hair_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    return hair_cover(g, p, part, lm)[0]


def skirt_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    return bottom_mask(g, p, part, lm)


MASKS = {"top": top_mask, "bottom": bottom_mask, "skirt": skirt_mask, "dress": skirt_mask, "shoes": shoes_mask,
         "socks": shoes_mask, "hair": hair_mask}


def garment_mask(g: Garment, p: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    return MASKS[g.kind](g, p, part, lm)


# --------------------------------------------------------------------------- painting

def paint_texels(garments: list[Garment], face: dict, skin_rgb, field: PT.Field, part: np.ndarray, lm: Landmarks,
                 aa: float = 0.003, seed: int = 0, fabric_uv: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """[N, 3] sRGB colours for texels at rest positions field.p [N, 3] with part labels [N].
    fabric_uv: {garment number: [N, 2]} fabric coordinates replacing field.uv for that garment."""
    p = field.p
    n = len(p)
    rng = np.random.default_rng(seed)
    skin = np.asarray(skin_rgb, np.float64)
    col = np.tile(skin, (n, 1)) * (0.96 + 0.08 * field.noise(0.05, 11, 2))[:, None]
    # face: lips, brows, eyes
    head = _is(part, "head")
    fx, fy, fz = p[:, 0], p[:, 1], p[:, 2]
    mouth_y = lm.eye_y - 0.072
    lips = head & (np.abs(fy - mouth_y) < 0.0075) & (np.abs(fx) < 0.024 - 40 * (fy - mouth_y) ** 2 * 0) & (fz > lm.face_z - 0.045)
    lip_col = skin * np.array([0.82, 0.6, 0.6]) * (1 - 0.25 * face.get("lip_tint", 0)) + np.array([0.12, 0.0, 0.02]) * face.get("lip_tint", 0)
    col[lips] = np.clip(lip_col, 0, 1)
    hc = np.asarray(face.get("hair_colour", (0.1, 0.07, 0.05)))
    brow_c = np.minimum(hc, 0.35) * 0.8
    bx = np.abs(np.abs(fx) - (lm.eye_x + 0.004))
    brow = head & (np.abs(fy - (lm.eye_y + 0.024 - 0.12 * bx ** 2 * 20)) < 0.0045) & (bx < 0.02) & (fz > lm.eye_z - 0.03)
    col[brow] = 0.35 * col[brow] + 0.65 * brow_c
    eyes = _is(part, "eyes")
    if eyes.any():
        ex = np.where(fx > 0, lm.eye_x, -lm.eye_x)
        centre_z = lm.eye_z - 0.012
        d = np.stack([fx - ex, fy - lm.eye_y, fz - centre_z], -1)
        cosang = d[:, 2] / (np.linalg.norm(d, axis=1) + 1e-9)
        eye_c = np.where((cosang > 0.9)[:, None], np.asarray(face.get("eye_colour", (0.3, 0.2, 0.1))), np.array([0.8, 0.77, 0.73]))
        eye_c = np.where((cosang > 0.98)[:, None], np.array([0.03, 0.03, 0.03]), eye_c)
        col[eyes] = eye_c[eyes]
    for gi, g in enumerate(garments):
        m = garment_mask(g, p, part, lm)
        if not m.any():
            continue
        fab = g.fabric
        f = field if not fabric_uv or gi not in fabric_uv else PT.Field(field.p, field.vertices, field.interp, fabric_uv[gi])
        if g.kind == "hair":
            tone = 0.8 + 0.35 * PT.fbm(p[m] * np.array([6.0, 1.0, 6.0]), 0.05, g.params.get("seed", 0), 2)
            c = np.asarray(fab.colour)[None] * tone[:, None]
            if g.style == "buzz":
                c = 0.55 * c + 0.45 * col[m]
            col[m] = np.clip(c, 0, 1)
            continue
        mix = PT.pattern_mix(fab.pattern, f.subset(m), fab.params, aa)[:, None]
        c = (1 - mix) * np.asarray(fab.colour)[None] + mix * np.asarray(fab.colour2)[None]
        if g.kind in ("shoes",):  # soles in the second colour
            sole = p[m, 1] < lm.floor_y + 0.018
            c[sole] = np.asarray(fab.colour2)
        grain = 0.96 + 0.08 * rng.uniform(size=int(m.sum()))
        col[m] = np.clip(c * grain[:, None], 0, 1)
    return col


# --------------------------------------------------------------------------- geometry

def garment_offsets(garments: list[Garment], rest: np.ndarray, template: np.ndarray, faces: np.ndarray,
                    part: np.ndarray, lm: Landmarks) -> np.ndarray:
    """[V, 3] rest-space displacements for loose clothing on the shaped rest mesh `rest`
    (rules evaluated on the zero-shape `template`): garments push out along the normals by their
    `offset`; skirts and dresses flare into a cone below the crotch; hair gets volume."""
    normals = vertex_normals(rest, faces)
    amount = np.zeros(len(rest))
    disp = np.zeros_like(rest)
    for g in garments:
        m = garment_mask(g, template, part, lm)
        if g.kind == "hair":
            m, depth = hair_cover(g, template, part, lm)
            vol = {"buzz": 0.002, "short": 0.012, "medium": 0.02, "long": 0.022, "bun": 0.014}.get(g.style, 0.0)
            off = vol * (0.7 + 0.6 * PT.value_noise(template[m], 0.04, g.params.get("seed", 0)))
            off *= np.clip(depth[m] / 0.025, 0, 1) ** 0.7
            if g.style == "bun":  # a knot at the back of the head
                centre = np.array([0.0, lm.eye_y + 0.07, lm.head[2] - 0.085])
                r = np.linalg.norm(template[m] - centre, axis=1)
                off += 0.045 * np.clip(1 - r / 0.055, 0, 1) ** 0.6
            amount[m] = np.maximum(amount[m], off)
            continue
        amount[m] = np.maximum(amount[m], float(g.params.get("offset", 0.0)))
        if g.kind in ("skirt", "dress"):
            disp += _flare(g, rest, template, m, lm)
    return disp + normals * amount[:, None]


def _leg_frame(x: np.ndarray, y: np.ndarray, z: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Per point, where it sits round its leg as an angle in [0, pi]: 0 on the inside-front, pi/2 on
    the outside, pi on the inside-back. From the leg's inner / outer x extent and middle z per
    height, each a quadratic fit over 1 cm slices (smooth, unlike raw slice extents)."""
    phi = np.zeros_like(x)
    for sd in (-1.0, 1.0):
        sel = side == sd
        if sel.sum() < 20:
            continue
        sx, sy, sz = sd * x[sel], y[sel], z[sel]
        key = np.floor(sy / 0.01).astype(np.int64)
        rows = []
        for k in np.unique(key):
            mk = key == k
            if mk.sum() >= 3:
                rows.append((sy[mk].mean(), sx[mk].min(), sx[mk].max(), 0.5 * (sz[mk].min() + sz[mk].max())))
        if len(rows) < 3:
            continue
        r = np.array(rows)
        deg = 2 if len(rows) > 6 else 1
        inner, outer, mid = (np.polyval(np.polyfit(r[:, 0], r[:, c], deg), sy) for c in (1, 2, 3))
        t = np.clip((sx - inner) / np.maximum(outer - inner, 1e-3), 0, 1)
        phi[sel] = np.where(sz >= mid, t * np.pi / 2, np.pi - t * np.pi / 2)
    return phi


def skirt_fabric_coords(g: Garment, template: np.ndarray, part: np.ndarray, lm: Landmarks) -> np.ndarray:
    """[V, 2] fabric coordinates of a skirt / dress on the flared zero-shape mesh: u = arc length
    round the cone (seam at the back), v = height; so dots stay round and stripes wrap round."""
    m = garment_mask(g, template, part, lm)
    flared = template + _flare(g, template, template, m, lm)
    u = 0.2 * np.arctan2(flared[:, 0], flared[:, 2] - 0.01)
    return np.stack([u, flared[:, 1]], -1)


def _flare(g: Garment, rest: np.ndarray, template: np.ndarray, m: np.ndarray, lm: Landmarks) -> np.ndarray:
    """Turn the two leg tubes below the crotch into one flared skirt: every skirt vertex goes onto
    an elliptic cone (centred on the body axis, widening by `flare` metres per metre down). Each
    leg covers its half of the cone: its front half (inside-front -> front -> outside) maps to
    the cone's front-centre -> side, its back half to side -> back-centre; the inside seam of the
    leg splits across the inside of the cone, where no camera sees it."""
    out = np.zeros_like(rest)
    top = lm.crotch_y + 0.04
    sel = m & (template[:, 1] < top)
    if not sel.any():
        return out
    band = rest[(np.abs(rest[:, 1] - top) < 0.03) & (np.abs(rest[:, 0]) < 0.35)]
    if len(band) == 0:
        return out
    zc = float(0.5 * (band[:, 2].max() + band[:, 2].min()))
    a0 = float(np.abs(band[:, 0]).max()) + 0.01
    b0 = float(0.5 * (band[:, 2].max() - band[:, 2].min())) + 0.015
    x, y, z = rest[sel, 0], rest[sel, 1], rest[sel, 2]
    side = np.where(template[sel, 0] >= 0, 1.0, -1.0)
    phi = _leg_frame(x, y, z, side) * (1 + 2 * 0.02 / np.pi) - 0.02  # [0, pi] (+ a little overlap at the centre)
    drop = np.clip(top - y, 0, None)
    k = float(g.params.get("flare", 0.15))
    a, b = a0 + k * drop, b0 + 0.7 * k * drop
    tx, tz = side * a * np.sin(phi), zc + b * np.cos(phi)
    w = np.clip(drop / 0.05, 0, 1)
    out[sel, 0] = w * (tx - x)
    out[sel, 2] = w * (tz - z)
    return out

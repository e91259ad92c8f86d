"""Synthetic subject recipes, shared by the Blender dataset runner and tests (no bpy).

A recipe is everything random about one subject, drawn from `np.random.default_rng([seed, index])`
so subject `index` of a dataset is the same whichever shard or run renders it:

- shape: each of the body's shape coefficients UNIFORM in [-r, r] (r = 2 sd by default): the
  paper samples attributes uniformly, not from a long-tailed prior;
- pose: an A-pose with small jitter (80 %) or a frame of a motion clip (20 %; by default the
  bundled CMU 01_01 clip, retargeted onto the body, heading removed, randomly mirrored);
- clothing: procedural garments (garments.py) painted into the body's UV texture, plus small
  geometry offsets along the normals for loose clothing and flared skirts;
- skin tone from the 10 Monk-scale swatches (uniform), eye and hair colours;
- lighting parameters (key light direction / strength, ambient, warmth, studio light, shadow).

`build_subject(recipe, body)` turns a recipe into a posed, clothed mesh with its texture and
the SMPL-X parameters of the underlying (unclothed) body.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from ..body import joints as J
from ..body.model import BodyModel, BodyModelData
from ..errors import IdolError
from . import garments as G
from . import patterns as PT
from .regions import Landmarks, fabric_coords, landmarks, part_labels
from .uvraster import rasterize_uv_cached

RECIPE_VERSION = 1
DEFAULT_MOTION = Path(__file__).resolve().parents[2] / "examples" / "motion" / "cmu_01_01.bvh"
# Workbench studio lights, world-space (the light stays put while the camera goes round). rim.sl
# and studio.sl light the back as well as the front; the others leave the back dark.
STUDIO_LIGHTS = ("rim.sl", "studio.sl", "paint.sl")
BODY_CENTRE_Y = -0.45  # subjects are centred vertically on the ring cameras' optical axis (their height)


@dataclass(frozen=True)
class RecipeConfig:
    shape_range: float = 2.0  # each shape coefficient ~ U[-shape_range, shape_range] (in sd)
    height_range: tuple[float, float] = (1.45, 1.9)  # rest heights (m) outside it are redrawn (the ring frames ~1.95 m)
    apose_fraction: float = 0.8
    motion: str | None = None  # motion file for the varied poses (None: the bundled CMU clip)
    texture_size: int = 1024
    offsets: bool = True  # geometry offsets for loose clothing
    name_prefix: str = "syn_"


@dataclass
class Lighting:
    key_azimuth_deg: float  # key light direction about +y, 0 = from the front (the +z side)
    key_elevation_deg: float
    key_strength: float  # relative (1 = nominal)
    ambient: float  # relative world / fill light (1 = nominal)
    warmth: float  # -1 cool .. +1 warm light colour
    studio_light: str  # Workbench studio light file
    studio_rotation_deg: float
    shadow: float  # Workbench shadow intensity 0..1
    cavity: float  # Workbench cavity strength 0..1

    def colour(self) -> tuple[float, float, float]:
        w = float(self.warmth)
        return (1.0 + 0.08 * w, 1.0, 1.0 - 0.12 * w) if w >= 0 else (1.0 + 0.08 * w, 1.0 + 0.02 * w, 1.0)


@dataclass
class SubjectRecipe:
    name: str
    index: int
    seed: int
    betas: list[float]
    full_pose: list[list[float]]  # [55][3] axis-angle
    transl: list[float]
    pose_kind: str  # "apose" | "motion"
    pose_source: str
    skin_tone: int  # Monk scale 1..10
    skin_rgb: tuple[float, float, float]
    face: dict
    garments: list[G.Garment]
    lighting: Lighting
    texture_size: int = 1024
    offsets: bool = True
    version: int = RECIPE_VERSION

    def to_dict(self) -> dict:
        d = asdict(self)
        d["garments"] = [g.to_dict() for g in self.garments]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, default=_json_default)

    @staticmethod
    def from_dict(d: dict) -> "SubjectRecipe":
        d = dict(d)
        d["garments"] = [G.Garment.from_dict(g) for g in d["garments"]]
        d["lighting"] = Lighting(**d["lighting"])
        d["skin_rgb"] = tuple(d["skin_rgb"])
        return SubjectRecipe(**d)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


# --------------------------------------------------------------------------- sampling

def subject_name(index: int, prefix: str = "syn_") -> str:
    return f"{prefix}{int(index):06d}"


def sample_betas(rng: np.random.Generator, num_betas: int, shape_range: float) -> np.ndarray:
    """Uniform over the box [-r, r]^S of the shape space (coefficients in standard deviations)."""
    return rng.uniform(-shape_range, shape_range, size=num_betas)


def rest_height(body: BodyModelData, betas: np.ndarray) -> float:
    """Standing height (m) of the shaped rest body."""
    y = body.v_template[:, 1] + body.shapedirs[:, 1, : len(betas)] @ np.asarray(betas)[: body.num_betas]
    return float(y.max() - y.min())


def sample_shape(rng: np.random.Generator, body: BodyModelData, shape_range: float,
                 height_range: tuple[float, float]) -> np.ndarray:
    """Uniform betas, redrawn (up to 50 times) while the body's height is outside height_range:
    uniform over the part of the box with plausible, framable heights."""
    betas = sample_betas(rng, body.num_betas, shape_range)
    for _ in range(50):
        if height_range[0] <= rest_height(body, betas) <= height_range[1]:
            break
        betas = sample_betas(rng, body.num_betas, shape_range)
    return betas


def _set(pose: np.ndarray, name: str, rv) -> None:
    pose[J.JOINT_INDEX[name]] = np.asarray(rv, np.float64)


def relaxed_hands(pose: np.ndarray, rng: np.random.Generator, curl: float) -> None:
    """Slightly curled fingers (flexion about -z on the left hand, +z on the right)."""
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        for finger in ("index", "middle", "ring", "pinky"):
            for k, a in zip((1, 2, 3), (0.25, 0.35, 0.2)):
                _set(pose, f"{side}_{finger}{k}", (0.0, 0.0, sgn * a * curl * rng.uniform(0.7, 1.3)))
        _set(pose, f"{side}_thumb1", (0.1 * curl, sgn * -0.15 * curl, 0.0))


def apose(rng: np.random.Generator) -> np.ndarray:
    """[55, 3] A-pose with small jitter: arms 45-65 degrees down, elbows slightly bent, legs a
    little apart, head and spine a little off straight, relaxed hands."""
    p = np.zeros((J.NUM_JOINTS, 3))
    for side, s in (("left", 1.0), ("right", -1.0)):
        down = rng.uniform(0.8, 1.12)
        _set(p, f"{side}_shoulder", (0.0, s * rng.uniform(-0.12, 0.12), -s * down))
        _set(p, f"{side}_collar", (0.0, 0.0, -s * rng.uniform(0.0, 0.08)))
        _set(p, f"{side}_elbow", (0.0, -s * rng.uniform(0.05, 0.35), 0.0))
        _set(p, f"{side}_wrist", rng.uniform(-0.1, 0.1, 3))
        _set(p, f"{side}_hip", (rng.uniform(-0.05, 0.05), rng.uniform(-0.06, 0.06), s * rng.uniform(0.0, 0.09)))
        _set(p, f"{side}_knee", (rng.uniform(0.0, 0.06), 0.0, 0.0))
        _set(p, f"{side}_ankle", (0.0, 0.0, -s * rng.uniform(0.0, 0.06)))
    for n in ("spine1", "spine2", "spine3"):
        _set(p, n, rng.uniform(-0.03, 0.03, 3))
    _set(p, "neck", rng.uniform(-0.06, 0.06, 3))
    _set(p, "head", rng.uniform(-0.08, 0.08, 3))
    _set(p, "pelvis", (0.0, rng.uniform(-0.08, 0.08), 0.0))
    relaxed_hands(p, rng, rng.uniform(0.3, 1.5))
    return p


def mirror_pose(pose: np.ndarray) -> np.ndarray:
    """Mirror an axis-angle pose across the body's sagittal plane (x -> -x): swap left / right
    joints and negate the y and z rotation components."""
    out = pose[list(J.MIRROR_INDEX)].copy()
    out[:, 1:] *= -1.0
    return out


def remove_heading(global_orient: np.ndarray) -> np.ndarray:
    """Root axis-angle with its rotation about +y removed (the body faces +z again)."""
    from ..rotations import axis_angle_to_matrix, matrix_to_axis_angle

    r = axis_angle_to_matrix(torch.as_tensor(global_orient, dtype=torch.float64)[None])[0].numpy()
    fwd = r @ np.array([0.0, 0.0, 1.0])
    yaw = np.arctan2(fwd[0], fwd[2])
    c, s = np.cos(-yaw), np.sin(-yaw)
    ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return matrix_to_axis_angle(torch.as_tensor(ry @ r)[None])[0].numpy()


@lru_cache(maxsize=2)
def _motion_poses(path: str, body_key: int) -> np.ndarray:
    from ..motion import read_motion, retarget

    body = _BODIES[body_key]
    res = retarget(read_motion(path), body, fps=10)
    poses = res.full_pose().astype(np.float64)
    # drop T-pose-like frames (mocap clips start with a calibration T-pose): both upper arms
    # within 20 degrees of horizontal
    jp = res.joint_positions()
    flat = np.ones(len(poses), bool)
    for side in ("left", "right"):
        d = jp[:, J.JOINT_INDEX[f"{side}_elbow"]] - jp[:, J.JOINT_INDEX[f"{side}_shoulder"]]
        flat &= np.abs(d[:, 1]) / (np.linalg.norm(d, axis=1) + 1e-9) < np.sin(np.radians(20))
    return poses[~flat] if (~flat).any() else poses


_BODIES: dict[int, BodyModelData] = {}


def motion_pose_pool(body: BodyModelData, motion: str | None = None) -> np.ndarray:
    """[T, 55, 3] poses of the motion clip retargeted onto `body` (10 fps), cached per process."""
    path = Path(motion) if motion else DEFAULT_MOTION
    if not path.is_file():
        raise IdolError(f"motion clip for varied poses not found: {path} (pass --motion FILE or --apose-fraction 1)")
    _BODIES[id(body)] = body
    return _motion_poses(str(path), id(body))


def motion_pose(rng: np.random.Generator, pool: np.ndarray) -> tuple[np.ndarray, str]:
    t = int(rng.integers(len(pool)))
    p = pool[t].copy()
    p[0] = remove_heading(p[0])
    mirrored = bool(rng.uniform() < 0.5)
    if mirrored:
        p = mirror_pose(p)
    relaxed_hands(p, rng, rng.uniform(0.3, 1.5))
    return p, f"frame {t}{' mirrored' if mirrored else ''}"


def sample_lighting(rng: np.random.Generator) -> Lighting:
    return Lighting(
        key_azimuth_deg=float(rng.uniform(-70, 70)), key_elevation_deg=float(rng.uniform(20, 65)),
        key_strength=float(rng.uniform(0.7, 1.3)), ambient=float(rng.uniform(0.7, 1.2)), warmth=float(rng.uniform(-1, 1)),
        studio_light=STUDIO_LIGHTS[int(rng.choice(len(STUDIO_LIGHTS), p=[0.5, 0.35, 0.15]))],
        studio_rotation_deg=float(rng.uniform(-45, 45)), shadow=float(rng.uniform(0.1, 0.4)),
        cavity=float(rng.uniform(0.3, 1.0)))


def sample_recipe(seed: int, index: int, body: BodyModelData, config: RecipeConfig = RecipeConfig()) -> SubjectRecipe:
    """Recipe of subject `index` of the dataset with `seed`: deterministic in (seed, index, config)."""
    rng = np.random.default_rng([int(seed), int(index), 0x1D01])
    lm = body_landmarks(body)
    betas = sample_shape(rng, body, config.shape_range, config.height_range)
    varied = bool(rng.uniform() >= config.apose_fraction)
    if varied:
        pose, src = motion_pose(rng, motion_pose_pool(body, config.motion))
        kind, src = "motion", f"{Path(config.motion or DEFAULT_MOTION).name} {src}"
    else:
        pose, kind, src = apose(rng), "apose", "A-pose"
    tone = int(rng.integers(10))
    skin = PT.jitter_colour(PT.MONK_SKIN_TONES[tone], rng, 0.01, 0.04, 0.03)
    garments, face = G.sample_outfit(rng, lm, varied, skin)
    pose = np.round(pose, 6)
    return SubjectRecipe(
        name=subject_name(index, config.name_prefix), index=int(index), seed=int(seed), betas=[float(b) for b in betas],
        full_pose=pose.tolist(), transl=centring_transl(body, betas, pose).tolist(), pose_kind=kind, pose_source=src, skin_tone=tone + 1,
        skin_rgb=tuple(float(c) for c in skin), face={k: (list(v) if isinstance(v, tuple) else v) for k, v in face.items()},
        garments=garments, lighting=sample_lighting(rng), texture_size=int(config.texture_size), offsets=bool(config.offsets))


def centring_transl(body: BodyModelData, betas: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """[3] translation putting the posed body's vertical middle at BODY_CENTRE_Y (the ring cameras'
    height: the body is centred in the front view, as IDOL's input crops are) and its pelvis on
    the ring axis. For the zero-shape A-pose body this is a 4 cm drop from the SMPL-X placement.
    (Skins every 4th vertex only: the extent is needed to a few mm, not exactly.)"""
    from ..body.lbs import skin_points, transform_chain
    from ..rotations import axis_angle_to_matrix

    betas = np.asarray(betas, np.float64)[: body.num_betas]
    nb = len(betas)
    rest = body.v_template + (body.shapedirs[:, :, :nb].reshape(-1, nb) @ betas).reshape(-1, 3)
    joints = body.j_regressor @ rest
    rot = axis_angle_to_matrix(torch.as_tensor(np.asarray(pose, np.float64))[None])
    frames, tr = transform_chain(rot, torch.as_tensor(joints)[None], J.PARENTS)
    sub = slice(None, None, 4)
    v, _ = skin_points(torch.as_tensor(rest[sub])[None], torch.as_tensor(body.lbs_weights[sub]), tr)
    v = v[0].numpy()
    pelvis = frames[0, 0, :3, 3].numpy()
    return np.round(np.array([-pelvis[0], BODY_CENTRE_Y - 0.5 * (v[:, 1].min() + v[:, 1].max()), -pelvis[2]]), 6)


# --------------------------------------------------------------------------- building

@dataclass
class SubjectMesh:
    """A posed, clothed subject in the SMPL-X world frame (metres, +y up, facing +z)."""

    vertices: np.ndarray  # [V, 3] posed clothed surface
    faces: np.ndarray  # [F, 3]
    uv: np.ndarray  # [T, 2] (v up)
    faces_uv: np.ndarray  # [F, 3]
    texture: np.ndarray  # [S, S, 3] float32 sRGB, row 0 at the top (v = 1)
    params: dict[str, np.ndarray]  # SMPL-X-style parameters of the unclothed body (see huge100k.params_to_vector)
    joints: np.ndarray  # [55, 3] posed joints
    body_vertices: np.ndarray  # [V, 3] posed unclothed body
    extra: dict = field(default_factory=dict)


@lru_cache(maxsize=4)
def _landmarks_cached(key: int) -> Landmarks:
    return landmarks(_BODIES[key])


def body_landmarks(body: BodyModelData) -> Landmarks:
    _BODIES[id(body)] = body
    return _landmarks_cached(id(body))


@lru_cache(maxsize=4)
def _texel_data(key: int, size: int):
    body = _BODIES[key]
    r = rasterize_uv_cached(body.uv, body.faces_uv, size)
    p = r.interpolate(body.v_template, body.faces)
    w = r.interpolate(body.lbs_weights, body.faces)
    part = part_labels(w)
    return r, p, part, fabric_coords(p, part, _landmarks_cached(key))


def texel_data(body: BodyModelData, size: int):
    """(UVRaster, [N, 3] zero-shape rest position, [N] part label, [N, 2] fabric coordinates) of
    the body's texels, cached."""
    _BODIES[id(body)] = body
    return _texel_data(id(body), int(size))


def paint_texture(recipe: SubjectRecipe, body: BodyModelData) -> np.ndarray:
    """[S, S, 3] float32 sRGB texture of the recipe's skin and garments (row 0 = v 1)."""
    lm = body_landmarks(body)
    raster, p, part, fab = texel_data(body, recipe.texture_size)
    aa = 1.5 * (lm.head_top_y - lm.floor_y) / recipe.texture_size
    interp = lambda v: raster.interpolate(v[:, None], body.faces)[:, 0]  # noqa: E731
    field = PT.Field(p, body.v_template, interp, fab)
    fabric_uv = {}
    for gi, g in enumerate(recipe.garments):
        if g.kind in ("skirt", "dress"):
            vuv = G.skirt_fabric_coords(g, body.v_template, part_labels(body.lbs_weights), lm)
            fabric_uv[gi] = np.stack([interp(vuv[:, 0]), interp(vuv[:, 1])], -1)
    col = G.paint_texels(recipe.garments, recipe.face, recipe.skin_rgb, field, part, lm, aa=aa,
                         seed=recipe.seed * 7919 + recipe.index, fabric_uv=fabric_uv)
    return raster.to_image(col.astype(np.float32), fill=np.asarray(recipe.skin_rgb, np.float32), dilation=3)


def recipe_params(recipe: SubjectRecipe) -> dict[str, np.ndarray]:
    """SMPL-X-style parameters (named groups) of the recipe's body."""
    pose = np.asarray(recipe.full_pose, np.float64)
    out = {g.name: pose[list(g.joints)].reshape(-1).copy() for g in J.POSE_GROUPS}
    out["betas"] = np.asarray(recipe.betas, np.float64)
    out["transl"] = np.asarray(recipe.transl, np.float64)
    out["expression"] = np.zeros(10)
    out["scale"] = np.ones(1)
    return out


def build_subject(recipe: SubjectRecipe, body: BodyModelData, model: BodyModel | None = None,
                  texture: bool = True) -> SubjectMesh:
    """Pose the body (LBS of the shaped rest mesh plus the clothing offsets) and paint the texture."""
    model = model or BodyModel(body, dtype=torch.float64)
    lm = body_landmarks(body)
    with torch.no_grad():
        out = model(betas=torch.as_tensor(recipe.betas, dtype=torch.float64)[None],
                    full_pose=torch.as_tensor(recipe.full_pose, dtype=torch.float64)[None],
                    transl=torch.as_tensor(recipe.transl, dtype=torch.float64)[None])
    rest = out.rest_vertices[0].numpy()
    tr = out.transforms[0].numpy()  # [J, 4, 4] rest -> posed
    if recipe.offsets:
        part = part_labels(body.lbs_weights)
        disp = G.garment_offsets(recipe.garments, rest, body.v_template, body.faces, part, lm)
    else:
        disp = np.zeros_like(rest)
    clothed_rest = rest + disp
    m = np.einsum("vj,jab->vab", body.lbs_weights, tr)
    verts = np.einsum("vab,vb->va", m[:, :3, :3], clothed_rest) + m[:, :3, 3]
    tex = paint_texture(recipe, body) if texture else np.zeros((1, 1, 3), np.float32)
    return SubjectMesh(vertices=verts, faces=body.faces, uv=body.uv, faces_uv=body.faces_uv, texture=tex,
                       params=recipe_params(recipe), joints=out.joints[0].numpy(), body_vertices=out.vertices[0].numpy(),
                       extra={"max_offset_m": float(np.linalg.norm(disp, axis=1).max()) if len(disp) else 0.0})

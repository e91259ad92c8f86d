"""Scans (textured meshes) into the dataset layout, the bpy-free part: where a scan goes in the
ring's world, and SMPL-X parameters moved with it.

A placement is a similarity p' = s R p + t (SMPL-X frame, metres). Parameters follow it
exactly. The 189-vector's `scale` is read as (THuman-style fits, and the training code):

    world = scale * LBS(v; betas, pose) + transl        (LBS without translation)

The SMPL-X root rotation turns the body about the shaped rest pelvis J0, so after the
placement: global_orient' = R global_orient, scale' = s * scale,
transl' = s R transl + t + scale' (R J0 - J0).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..body import joints as J

SCAN_SUFFIXES = (".obj", ".glb", ".gltf", ".ply")
BODY_CENTRE_Y = -0.45  # vertical middle of a subject = the ring cameras' height (as synthetic.BODY_CENTRE_Y)
PELVIS = np.array([0.0, -0.35, 0.0])  # the free body's zero-shape pelvis (SMPL-X's is within 2 cm)


@dataclass(frozen=True)
class Placement:
    scale: float
    rotation: np.ndarray  # [3, 3]
    translation: np.ndarray  # [3]

    def matrix(self) -> np.ndarray:
        """[4, 4] similarity acting on SMPL-X-frame points."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, p: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(p, np.float64) @ self.rotation.T + self.translation


def yaw_matrix(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def place_by_bbox(points: np.ndarray, yaw_deg: float = 0.0, height: float = 0.0) -> Placement:
    """Placement of a scan without a fit: turned by yaw, scaled to `height` metres if given (else
    kept when its height is a plausible 1.0-2.3 m, otherwise scaled to 1.70 m), centred on the
    ring axis with its vertical middle where the free body's is."""
    r = yaw_matrix(yaw_deg)
    p = np.asarray(points, np.float64) @ r.T
    lo, hi = p.min(0), p.max(0)
    h = float(hi[1] - lo[1])
    if h <= 0:
        raise ValueError("scan has no height")
    s = float(height) / h if height > 0 else (1.0 if 1.0 <= h <= 2.3 else 1.70 / h)
    c = 0.5 * (lo + hi) * s
    t = np.array([-c[0], BODY_CENTRE_Y - c[1], -c[2]])
    return Placement(s, r, t)


def place_by_fit(params: dict, rest_pelvis: np.ndarray, yaw_deg: float = 0.0) -> Placement:
    """Placement of a scan with a fit (in the scan's frame): undo the fit's `scale`, turn by yaw,
    move the fitted pelvis onto the ring axis at the free body's pelvis height."""
    scale = float(np.asarray(params.get("scale", 1.0)).reshape(-1)[0])
    s = 1.0 / scale if scale > 0 else 1.0
    r = yaw_matrix(yaw_deg)
    pelvis = scale * np.asarray(rest_pelvis, np.float64) + np.asarray(params["transl"], np.float64)  # world pelvis
    moved = s * r @ pelvis
    return Placement(s, r, PELVIS - moved)


def transform_params(params: dict, placement: Placement, rest_pelvis: np.ndarray) -> dict[str, np.ndarray]:
    """SMPL-X parameters (named groups; global_orient, transl, optional scale) of a body in the
    scan's frame -> the same body after `placement`. rest_pelvis: J0 of the shaped rest body."""
    from ..rotations import axis_angle_to_matrix, matrix_to_axis_angle
    import torch

    out = {k: np.array(v, np.float64, copy=True) for k, v in params.items()}
    scale = float(np.asarray(params.get("scale", 1.0)).reshape(-1)[0])
    rg = axis_angle_to_matrix(torch.as_tensor(np.asarray(params["global_orient"], np.float64).reshape(1, 3)))[0].numpy()
    out["global_orient"] = matrix_to_axis_angle(torch.as_tensor(placement.rotation @ rg)[None])[0].numpy()
    j0 = np.asarray(rest_pelvis, np.float64)
    new_scale = placement.scale * scale
    # s R (scale (R_g (v - J0) + J0) + T) + t  =  scale' (R R_g (v - J0) + J0) + T'
    r = placement.rotation
    out["transl"] = placement.scale * (r @ np.asarray(params["transl"], np.float64)) + placement.translation \
        + new_scale * (r @ j0 - j0)
    out["scale"] = np.array([new_scale])
    return out


def params_from_fit_json(d: dict) -> dict[str, np.ndarray]:
    """IDOL / `idol fit` JSON keys (root_pose, body_pose, ..., trans, betas, expr [, scale]) -> our
    named groups (global_orient, ..., transl, betas, expression, scale)."""
    out = {}
    for key, group in J.IDOL_JSON_POSE_KEYS.items():
        if key in d:
            out[group] = np.asarray(d[key], np.float64).reshape(-1)
    out["transl"] = np.asarray(d.get("trans", np.zeros(3)), np.float64).reshape(-1)
    out["betas"] = np.asarray(d.get("betas", np.zeros(10)), np.float64).reshape(-1)
    out["expression"] = np.asarray(d.get("expr", np.zeros(10)), np.float64).reshape(-1)
    out["scale"] = np.asarray(d.get("scale", 1.0), np.float64).reshape(-1)[:1]
    return out


def camera_to_world_placement(fit_r: np.ndarray, fit_t: np.ndarray, ring_w2c: np.ndarray) -> Placement:
    """A fit made on a rendered ring view (its camera [fit_r | fit_t], the same intrinsics as the
    view) -> the rigid motion from the fit's world into the ring's world: q = R0^T (R_f p + t_f - t0)."""
    r0, t0 = np.asarray(ring_w2c)[:3, :3], np.asarray(ring_w2c)[:3, 3]
    return Placement(1.0, r0.T @ np.asarray(fit_r, np.float64), r0.T @ (np.asarray(fit_t, np.float64) - t0))


def load_scan_fit(path) -> dict:
    """A scan's fit JSON: `idol fit`'s format (validated by idol_core.fit.api.load_fit_json when it
    has a camera) or the same pose keys without a camera (a fit made in the scan's own frame,
    e.g. converted from THuman 2.1's SMPL-X files; an optional `scale`)."""
    import json
    from pathlib import Path

    from ..errors import FitFileError

    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise FitFileError(f"fit file not found: {p}") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise FitFileError(f"{p.name} is not valid JSON ({e})") from None
    if isinstance(d, dict) and "camera" in d:
        from ..fit.api import load_fit_json

        return load_fit_json(p)
    if not isinstance(d, dict):
        raise FitFileError(f"{p.name}: expected a JSON object")
    for key, group in J.IDOL_JSON_POSE_KEYS.items():
        if key in d and np.asarray(d[key], np.float64).size != J.POSE_GROUP[group].size:
            raise FitFileError(f"{p.name}: '{key}' must have {J.POSE_GROUP[group].size} values")
    for key, n in (("root_pose", 3), ("body_pose", 63), ("trans", 3)):
        if key not in d:
            raise FitFileError(f"{p.name}: missing '{key}'")
    if "betas" not in d:
        raise FitFileError(f"{p.name}: missing 'betas'")
    return d


def depth_correction(params: dict, rest_pelvis: np.ndarray, ring_w2c: np.ndarray, target_depth: float | None = None,
                     body_points: np.ndarray | None = None, scan_points: np.ndarray | None = None) -> Placement:
    """A single-view fit is right in the image but its distance (hence its size) is ambiguous.
    Scale the fitted body about the camera centre (which keeps every pixel where it is) so it
    stands as deep as the scan: the middle of the depth extent of `body_points` (the fitted
    body's vertices) onto that of `scan_points`; without points, its pelvis onto `target_depth`
    along the optical axis (default: the distance from the camera to the ring axis)."""
    m = np.asarray(ring_w2c, np.float64)
    r, t = m[:3, :3], m[:3, 3]
    centre = -r.T @ t
    if body_points is not None and scan_points is not None:
        def mid(pts: np.ndarray) -> float:
            z = (np.asarray(pts, np.float64) @ r.T + t)[:, 2]
            return float(0.5 * (z.min() + z.max()))

        depth, target = mid(body_points), mid(scan_points)
    else:
        scale = float(np.asarray(params.get("scale", 1.0)).reshape(-1)[0])
        pelvis = scale * np.asarray(rest_pelvis, np.float64) + np.asarray(params["transl"], np.float64)
        depth = float((r @ pelvis + t)[2])
        target = float(np.hypot(centre[0], centre[2])) if target_depth is None else float(target_depth)
    if depth <= 1e-6:
        raise ValueError("fitted body is behind the camera")
    k = target / depth
    return Placement(k, np.eye(3), (1.0 - k) * centre)

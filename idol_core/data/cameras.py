"""The HuGe100K camera ring, in our conventions (OpenCV world-to-camera, SMPL-X world, +y up).

HuGe100K (IDOL-FACTS.md): 24 cameras on a horizontal ring of radius ~2.65 at y ~ -0.45,
15 degrees apart, fx = fy = 1120, cx = 320, cy = 448 at 640 x 896.

What "height -0.45" means here: the camera CENTRES are at world y = -0.45 and every camera
looks horizontally (no tilt) at the ring's axis (x = z = 0). The body stands as in SMPL-X:
the free body's zero-shape pelvis is at (0, -0.35, 0), its feet at y = -1.28 and the top of
the head at +0.46, so its vertical middle (-0.41) is 4 cm above the optical axis: at 640 x 896
the zero-shape body spans rows ~63 to ~800 (82 % of the height, the ~85 % IDOL's inference
crop gives a person) and a 2 m body still fits.

View k sits at azimuth 15 k degrees, measured about +y from +z: view 0 is in FRONT of the body
(the body faces +z), view 6 (90 deg) at the body's left (+x), view 12 behind it, view 18 at
its right. Seen from above (+y) the cameras go round counter-clockwise.

Other resolutions: the ring is scaled by s = min(W / 640, H / 896) (fx = fy = 1120 s, square
pixels, as Blender needs), with the principal point at the image centre (W / 2, H / 2), so the
same body fills the same share of the (smaller of the two) image dimension.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HUGE100K_SIZE = (640, 896)  # (W, H)
HUGE100K_FOCAL = 1120.0
RING_RADIUS = 2.65
RING_HEIGHT = -0.45
NUM_VIEWS = 24
FRONT_VIEW = 0


@dataclass(frozen=True)
class CameraRing:
    """Cameras of one subject: OpenCV world-to-camera matrices and pinhole intrinsics."""

    world_to_camera: np.ndarray  # [V, 4, 4] float64, SMPL-X world -> OpenCV camera
    intrinsics: np.ndarray  # [V, 4] float64: fx, fy, cx, cy (pixels)
    azimuth_deg: np.ndarray  # [V] azimuth of each camera (0 = front)
    width: int
    height: int
    front_view: int = FRONT_VIEW

    @property
    def num_views(self) -> int:
        return int(self.world_to_camera.shape[0])

    def K(self, view: int) -> np.ndarray:
        """[3, 3] intrinsics matrix of one view."""
        fx, fy, cx, cy = self.intrinsics[view]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def centers(self) -> np.ndarray:
        """[V, 3] camera centres in the world (-R^T t)."""
        r, t = self.world_to_camera[:, :3, :3], self.world_to_camera[:, :3, 3]
        return -np.einsum("vji,vj->vi", r, t)

    def project(self, points: np.ndarray, view: int) -> tuple[np.ndarray, np.ndarray]:
        """[N, 3] world points -> ([N, 2] pixel coordinates (x right, y down), [N] depth)."""
        m = self.world_to_camera[view]
        cam = np.asarray(points, np.float64) @ m[:3, :3].T + m[:3, 3]
        fx, fy, cx, cy = self.intrinsics[view]
        z = cam[:, 2]
        return np.stack([fx * cam[:, 0] / z + cx, fy * cam[:, 1] / z + cy], -1), z


def look_at_opencv(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """[4, 4] OpenCV world-to-camera for a camera at `eye` looking at `target`, with the world
    `up` direction pointing up in the image (camera -y)."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # image right: forward x up (so that y = z x x points down)
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise ValueError("look_at_opencv: view direction parallel to up")
    x /= n
    y = np.cross(z, x)
    r = np.stack([x, y, z])  # rows: camera axes in world coordinates
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = -r @ eye
    return m


def scaled_intrinsics(width: int, height: int, focal: float = HUGE100K_FOCAL,
                      reference: tuple[int, int] = HUGE100K_SIZE) -> np.ndarray:
    """[4] fx, fy, cx, cy for a W x H image: focal scaled by min(W / W_ref, H / H_ref), centred."""
    s = min(width / reference[0], height / reference[1])
    return np.array([focal * s, focal * s, width / 2.0, height / 2.0])


def huge100k_ring(width: int = HUGE100K_SIZE[0], height: int = HUGE100K_SIZE[1], num_views: int = NUM_VIEWS,
                  radius: float = RING_RADIUS, camera_height: float = RING_HEIGHT,
                  start_deg: float = 0.0, lens_scale: float = 1.0) -> CameraRing:
    """The HuGe100K ring scaled to W x H. num_views cameras 360 / num_views degrees apart
    (24 -> 15 degrees); view 0 at `start_deg` (0 = in front of the body). lens_scale: the focal
    and the ring's radius both times this (another lens from another distance: the person keeps
    their size in the image, the perspective changes; 1 = HuGe100K's)."""
    if num_views < 1:
        raise ValueError("num_views must be >= 1")
    if not 0.1 <= lens_scale <= 10.0:
        raise ValueError(f"lens_scale must be in [0.1, 10], got {lens_scale}")
    radius = radius * lens_scale
    if width < 1 or height < 1:
        raise ValueError(f"bad resolution {width}x{height}")
    az = start_deg + np.arange(num_views) * (360.0 / num_views)
    a = np.radians(az)
    eyes = np.stack([radius * np.sin(a), np.full_like(a, camera_height), radius * np.cos(a)], -1)
    target = np.array([0.0, camera_height, 0.0])
    w2c = np.stack([look_at_opencv(e, target) for e in eyes])
    k = np.tile(scaled_intrinsics(width, height) * np.array([lens_scale, lens_scale, 1.0, 1.0]), (num_views, 1))
    return CameraRing(world_to_camera=w2c, intrinsics=k, azimuth_deg=az, width=int(width), height=int(height))


def parse_resolution(text: str) -> tuple[int, int]:
    """'320x448' -> (320, 448) (width x height)."""
    try:
        w, h = (int(p) for p in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"resolution must look like 320x448, got {text!r}") from None
    if w < 8 or h < 8 or w > 8192 or h > 8192:
        raise ValueError(f"resolution {w}x{h} out of range (8..8192)")
    return w, h

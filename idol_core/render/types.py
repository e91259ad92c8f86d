"""Named containers of the renderer: GaussianSet, Camera, RenderOutput.

Frames and units follow idol_core/conventions.py: world = SMPL-X frame (metres, +y up);
cameras are OpenCV (+z forward, +y down, pixel centres at integer + 0.5).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Optional, Sequence

import numpy as np
import torch
from torch import Tensor


def _shape_error(name: str, t: Tensor, want: str) -> ValueError:
    return ValueError(f"{name} must have shape {want}, got {tuple(t.shape)}")


@dataclass
class GaussianSet:
    """N 3D Gaussians. All tensors share one floating dtype and one device.

    The renderer's input, kept apart from its relatives for a reason each: io.ply.PlyGaussians
    is the same five fields in numpy (files and the Blender read-back, no torch), avatar.deform's
    PosedGaussians a batch of B poses sharing one appearance (plus joints and transforms),
    avatar.Avatar the saved canonical set with its body binding. `from_arrays` and
    PosedGaussians.frame are the conversions into this type.

    colors are linear RGB in [0, 1] (graphdeco SH degree 0 after its +0.5 shift). When `sh`
    is given the renderer evaluates it per view (graphdeco convention, result + 0.5, clamped
    at 0) and ignores `colors`.
    """

    means: Tensor  # [N, 3] world positions, metres
    quats: Tensor  # [N, 4] wxyz, need not be normalised (normalised when used)
    scales: Tensor  # [N, 3] linear standard deviations, metres (not log)
    opacities: Tensor  # [N] in [0, 1]
    colors: Tensor  # [N, 3]
    sh: Optional[Tensor] = None  # [N, K, 3], K = (degree + 1)^2, optional

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Shapes, dtype and device agreement (cheap; finiteness is `check_finite`)."""
        m = self.means
        if m.dim() != 2 or m.shape[1] != 3:
            raise _shape_error("means", m, "[N, 3]")
        n = m.shape[0]
        want = {"quats": ((n, 4), "[N, 4]"), "scales": ((n, 3), "[N, 3]"),
                "opacities": ((n,), "[N]"), "colors": ((n, 3), "[N, 3]")}
        for name, (shape, text) in want.items():
            t = getattr(self, name)
            if not torch.is_tensor(t):
                raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
            if tuple(t.shape) != shape:
                raise _shape_error(name, t, f"{text} with N={n}")
        if self.sh is not None:
            k = self.sh.shape[1] if self.sh.dim() == 3 else -1
            if self.sh.dim() != 3 or self.sh.shape[0] != n or self.sh.shape[2] != 3 or \
                    k not in (1, 4, 9, 16):
                raise _shape_error("sh", self.sh, "[N, K, 3] with K in (1, 4, 9, 16)")
        for t in self._tensors():
            if not t.is_floating_point():
                raise TypeError("GaussianSet tensors must be floating point")
            if t.dtype != m.dtype or t.device != m.device:
                raise ValueError("GaussianSet tensors must share dtype and device "
                                 f"(means: {m.dtype}/{m.device}, other: {t.dtype}/{t.device})")

    def _tensors(self) -> list[Tensor]:
        return [getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None]

    def check_finite(self) -> None:
        """ValueError naming the first field that holds NaN or Inf."""
        for f in fields(self):
            t = getattr(self, f.name)
            if t is not None and t.numel() and not bool(torch.isfinite(t).all()):
                bad = int((~torch.isfinite(t)).sum())
                raise ValueError(f"GaussianSet.{f.name} contains {bad} non-finite "
                                 "value(s) (NaN/Inf)")

    def __len__(self) -> int:
        return self.means.shape[0]

    @property
    def dtype(self) -> torch.dtype:
        return self.means.dtype

    @property
    def device(self) -> torch.device:
        return self.means.device

    def to(self, device=None, dtype: Optional[torch.dtype] = None) -> "GaussianSet":
        return GaussianSet(**{f.name: None if getattr(self, f.name) is None
                              else getattr(self, f.name).to(device=device, dtype=dtype)
                              for f in fields(self)})

    def detach(self) -> "GaussianSet":
        return GaussianSet(**{f.name: None if getattr(self, f.name) is None
                              else getattr(self, f.name).detach() for f in fields(self)})

    def __getitem__(self, idx) -> "GaussianSet":
        """Index / slice / boolean mask / index tensor over the N axis."""
        return GaussianSet(**{f.name: None if getattr(self, f.name) is None
                              else getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def cat(sets: Sequence["GaussianSet"]) -> "GaussianSet":
        if not sets:
            raise ValueError("GaussianSet.cat needs at least one set")
        has_sh = {s.sh is not None for s in sets}
        if len(has_sh) != 1:
            raise ValueError("GaussianSet.cat: either all sets have sh or none")
        return GaussianSet(**{f.name: None if getattr(sets[0], f.name) is None
                              else torch.cat([getattr(s, f.name) for s in sets], 0)
                              for f in fields(GaussianSet)})

    @staticmethod
    def from_arrays(g, dtype: torch.dtype = torch.float32, device=None) -> "GaussianSet":
        """From any object with means / quats / scales / opacities / colors [N, *] as numpy arrays or
        tensors (io.ply.PlyGaussians, avatar.Avatar), in one dtype (no copy where already so)."""
        def t(a) -> Tensor:
            a = a if torch.is_tensor(a) else np.ascontiguousarray(a)
            return torch.as_tensor(a, dtype=dtype, device=device)

        return GaussianSet(means=t(g.means), quats=t(g.quats), scales=t(g.scales), opacities=t(g.opacities),
                           colors=t(g.colors))

    @staticmethod
    def empty(dtype: torch.dtype = torch.float32, device=None) -> "GaussianSet":
        z = lambda *s: torch.zeros(*s, dtype=dtype, device=device)  # noqa: E731
        return GaussianSet(z(0, 3), z(0, 4), z(0, 3), z(0), z(0, 3))


@dataclass
class Camera:
    """A pinhole camera, OpenCV convention (idol_core/conventions.py). No skew."""

    K: Tensor  # [3, 3] intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels
    world_to_camera: Tensor  # [4, 4] [R | t], world (SMPL-X) -> camera
    width: int
    height: int
    near: float = 0.01  # metres along camera +z
    far: float = 100.0

    def __post_init__(self) -> None:
        if not torch.is_tensor(self.K):
            self.K = torch.as_tensor(self.K, dtype=torch.float64)
        if not torch.is_tensor(self.world_to_camera):
            self.world_to_camera = torch.as_tensor(self.world_to_camera, dtype=torch.float64)
        if tuple(self.K.shape) != (3, 3):
            raise _shape_error("Camera.K", self.K, "[3, 3]")
        if tuple(self.world_to_camera.shape) != (4, 4):
            raise _shape_error("Camera.world_to_camera", self.world_to_camera, "[4, 4]")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"Camera size must be positive, got {self.width}x{self.height}")
        self.width, self.height = int(self.width), int(self.height)
        if not (0.0 < self.near < self.far):
            raise ValueError(f"Camera needs 0 < near < far, got near={self.near}, far={self.far}")

    def check_finite(self) -> None:
        for name in ("K", "world_to_camera"):
            if not bool(torch.isfinite(getattr(self, name)).all()):
                raise ValueError(f"Camera.{name} contains non-finite values (NaN/Inf)")
        k = self.K.detach().double()
        if float(k[0, 0]) <= 0 or float(k[1, 1]) <= 0:
            raise ValueError("Camera.K needs positive focal lengths")
        off = (abs(float(k[0, 1])), abs(float(k[1, 0])), abs(float(k[2, 0])),
               abs(float(k[2, 1])), abs(float(k[2, 2]) - 1))
        if max(off) > 1e-9:
            raise ValueError("Camera.K must be [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew)")

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    def to(self, device=None, dtype: Optional[torch.dtype] = None) -> "Camera":
        return Camera(self.K.to(device=device, dtype=dtype),
                      self.world_to_camera.to(device=device, dtype=dtype),
                      self.width, self.height, self.near, self.far)

    @staticmethod
    def look_at(eye: Sequence[float], target: Sequence[float], width: int, height: int,
                fx: float, fy: Optional[float] = None, cx: Optional[float] = None,
                cy: Optional[float] = None, up: Sequence[float] = (0.0, 1.0, 0.0),
                near: float = 0.01, far: float = 100.0) -> "Camera":
        """OpenCV camera at `eye` looking at `target`; `up` is the world up (+y, SMPL-X)."""
        eye_t = torch.tensor(eye, dtype=torch.float64)
        z = torch.tensor(target, dtype=torch.float64) - eye_t
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor(up, dtype=torch.float64))
        if float(x.norm()) < 1e-9:
            raise ValueError("look_at: view direction is parallel to up")
        x = x / x.norm()
        y = torch.linalg.cross(z, x)  # points down in the image
        w2c = torch.eye(4, dtype=torch.float64)
        w2c[:3, :3] = torch.stack([x, y, z])
        w2c[:3, 3] = -w2c[:3, :3] @ eye_t
        fy = fx if fy is None else fy
        k = torch.tensor([[fx, 0.0, width / 2.0 if cx is None else cx],
                          [0.0, fy, height / 2.0 if cy is None else cy],
                          [0.0, 0.0, 1.0]], dtype=torch.float64)
        return Camera(k, w2c, width, height, near, far)

    def fov(self) -> tuple[float, float]:
        """Full field-of-view angles (fovx, fovy) in radians, graphdeco's definition."""
        return 2 * math.atan(self.width / (2 * self.fx)), 2 * math.atan(self.height / (2 * self.fy))


@dataclass
class RenderOutput:
    """image [H, W, 3] (or [C, H, W, 3] for a camera batch), alpha and depth [H, W] (or
    [C, H, W]). depth = alpha-weighted expected camera z: sum_i w_i z_i / sum_i w_i with
    w_i = alpha_i T_i the compositing weights; 0 where alpha <= 1e-6 (nothing hit)."""

    image: Tensor
    alpha: Tensor
    depth: Tensor

"""Per-Gaussian screen-space projection (EWA splatting, graphdeco semantics), in torch.

Shared by the fast CPU path, the pair-list baseline and the gsplat backend; autograd
carries gradients from the 2D quantities back to means, quats, scales, opacities, colors
(and the camera pose). Computed in float64 internally (N-sized, cheap) and returned in
the Gaussians' dtype, which keeps the 2x2 determinants of huge Gaussians meaningful.

Constants shared with the reference (graphdeco's rasterizer):
  DILATION      0.3 px^2 added to the 2D covariance diagonal (low-pass filter)
  AA_MIN        antialias opacity factor sqrt(max(AA_MIN, det / det_dilated))
  ALPHA_MAX     alpha = min(ALPHA_MAX, opacity * G)
  ALPHA_MIN     pairs with alpha < 1/255 are skipped
  T_MIN         a pixel stops before the Gaussian that would bring T below 1e-4
  Q_MAX         3-sigma cut: pairs with Mahalanobis^2 > 9 are skipped
  JAC_CLAMP     the Jacobian uses x/z, y/z clamped to +-1.3 tan(fov/2)
  MAX_SCALE     scales are clamped to +-1e3 m (huge Gaussians stay finite)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ..rotations import quat_to_matrix
from .sh import sh_colors
from .types import Camera, GaussianSet

DILATION = 0.3
AA_MIN = 0.000025
ALPHA_MAX = 0.99
ALPHA_MIN = 1.0 / 255.0
T_MIN = 1e-4
Q_MAX = 9.0
JAC_CLAMP = 1.3
MAX_SCALE = 1e3
TILE = 16


def jacobian_focals(cam: Camera, fov_quirk: bool) -> tuple[float, float, float, float]:
    """(focal_x, focal_y, tan_half_x, tan_half_y) used by the covariance Jacobian.

    True: focal = fx, tan = W / (2 fx) = tan(fovx / 2).
    fov_quirk (official IDOL code): the full angle fovx = 2 atan(W / (2 fx)) is passed where
    tan(fovx / 2) is expected, so focal' = W / (2 fovx) and the clamp uses 1.3 * fovx.
    The projected mean is unaffected (it uses the true projection matrix)."""
    fovx, fovy = cam.fov()
    if fov_quirk:
        return cam.width / (2 * fovx), cam.height / (2 * fovy), fovx, fovy
    return cam.fx, cam.fy, math.tan(fovx / 2), math.tan(fovy / 2)


def gaussian_colors(g: GaussianSet, cam: Camera) -> Tensor:
    """[N, 3] colours seen from `cam` (SH evaluated when present)."""
    if g.sh is None:
        return g.colors
    w2c = cam.world_to_camera.to(g.means)
    centre = -w2c[:3, :3].T @ w2c[:3, 3]
    return sh_colors(g.sh, g.means, centre)


@dataclass
class Projected:
    """Screen-space Gaussians for one camera (N rows, culled ones included, flagged)."""

    means2d: Tensor  # [N, 2] pixel coordinates (pixel centres at integer + 0.5)
    conics: Tensor  # [N, 3] (a, b, c): inverse dilated 2D covariance [[a, b], [b, c]]
    opacities: Tensor  # [N] after the antialias compensation
    depths: Tensor  # [N] camera z
    colors: Tensor  # [N, 3]
    rects: Tensor  # [N, 4] int32 inclusive pixel box (x0, y0, x1, y1); x0 > x1 if culled
    valid: Tensor  # [N] bool: in front (near < z < far), visible opacity, on screen


def project(g: GaussianSet, cam: Camera, antialias: bool = False,
            fov_quirk: bool = False) -> Projected:
    dt, dev = g.dtype, g.device
    W, H = cam.width, cam.height
    w2c = cam.world_to_camera.to(device=dev, dtype=torch.float64)
    R, t = w2c[:3, :3], w2c[:3, 3]
    pc = g.means.double() @ R.T + t  # [N, 3]
    x, y, z = pc.unbind(-1)
    valid = (z > cam.near) & (z < cam.far)
    zs = torch.where(valid, z, torch.ones_like(z))
    k = cam.K.detach().double()
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    u = fx * x / zs + cx
    v = fy * y / zs + cy

    jfx, jfy, tanx, tany = jacobian_focals(cam, fov_quirk)
    txz = (x / zs).clamp(-JAC_CLAMP * tanx, JAC_CLAMP * tanx)
    tyz = (y / zs).clamp(-JAC_CLAMP * tany, JAC_CLAMP * tany)
    zero = torch.zeros_like(zs)
    J = torch.stack([jfx / zs, zero, -jfx * txz / zs,
                     zero, jfy / zs, -jfy * tyz / zs], -1).reshape(-1, 2, 3)
    s = g.scales.double().clamp(-MAX_SCALE, MAX_SCALE)
    L = quat_to_matrix(g.quats.double()) * s[:, None, :]
    A = (J @ R) @ L  # [N, 2, 3]; cov2d = A A^T = J W R S S R^T W^T J^T
    a = (A[:, 0] * A[:, 0]).sum(-1)
    b = (A[:, 0] * A[:, 1]).sum(-1)
    c = (A[:, 1] * A[:, 1]).sum(-1)
    det0 = a * c - b * b
    a, c = a + DILATION, c + DILATION
    det = a * c - b * b
    valid = valid & (det > 0)
    det = torch.where(valid, det, torch.ones_like(det))
    opac = g.opacities.double()
    if antialias:
        opac = opac * (det0 / det).clamp_min(AA_MIN).sqrt()
    valid = valid & (opac >= ALPHA_MIN)
    conics = torch.stack([c / det, -b / det, a / det], -1)

    # Exact box of the pixels a Gaussian can reach: q <= min(9, 2 ln(255 o)).
    with torch.no_grad():
        qmax = torch.minimum(torch.full_like(opac, Q_MAX),
                             2 * torch.log((opac * 255.0).clamp_min(1.0)))
        ex = (qmax * a).sqrt() * (1 + 1e-5) + 1e-3
        ey = (qmax * c).sqrt() * (1 + 1e-5) + 1e-3
        uc, vc = u.clamp(-1e7, 1e7), v.clamp(-1e7, 1e7)
        x0 = torch.ceil(uc - ex - 0.5).clamp(0, W)
        x1 = torch.floor(uc + ex - 0.5).clamp(-1, W - 1)
        y0 = torch.ceil(vc - ey - 0.5).clamp(0, H)
        y1 = torch.floor(vc + ey - 0.5).clamp(-1, H - 1)
        valid = valid & (x0 <= x1) & (y0 <= y1)
        rects = torch.stack([x0, y0, x1, y1], -1).to(torch.int32)
        rects[~valid] = torch.tensor([1, 1, 0, 0], dtype=torch.int32, device=dev)

    return Projected(
        means2d=torch.stack([u, v], -1).to(dt),
        conics=conics.to(dt),
        opacities=opac.to(dt),
        depths=z.to(dt),
        colors=gaussian_colors(g, cam),
        rects=rects,
        valid=valid,
    )

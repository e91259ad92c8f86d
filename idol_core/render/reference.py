"""Obviously-correct dense reference renderer (tests only: O(pixels x Gaussians) memory).

Written independently of projection.py, straight from the graphdeco formulas, in float64:
  Sigma   = R(q) diag(s)^2 R(q)^T                     world covariance
  Sigma2  = J W Sigma W^T J^T + 0.3 I                 screen covariance (+ dilation)
  o'      = o * sqrt(max(2.5e-5, det(Sigma2 - 0.3 I) / det(Sigma2)))   if antialias
  alpha   = min(0.99, o' exp(-0.5 d^T Sigma2^-1 d)), d = pixel centre - projected mean
  a pair counts if near < z < far, d^T Sigma2^-1 d <= 9 and alpha >= 1/255
  compositing front to back in depth order; a pixel stops before the Gaussian that would
  bring its transmittance below 1e-4.
  image = sum_i c_i alpha_i T_i + T_final * background, alpha = 1 - T_final,
  depth = sum_i z_i alpha_i T_i / alpha (0 where alpha <= 1e-6).
"""
from __future__ import annotations

import math

import torch

from ..rotations import quat_to_matrix
from .projection import (AA_MIN, ALPHA_MAX, ALPHA_MIN, DILATION, JAC_CLAMP, MAX_SCALE, Q_MAX,
                         T_MIN, gaussian_colors)
from .types import Camera, GaussianSet, RenderOutput


def render_reference(g: GaussianSet, cam: Camera, background=(1.0, 1.0, 1.0),
                     antialias: bool = False, fov_quirk: bool = False) -> RenderOutput:
    """One camera -> image [H, W, 3], alpha [H, W], depth [H, W] in g's dtype."""
    f8 = torch.float64
    W, H, dev = cam.width, cam.height, g.device
    bg = torch.as_tensor(background, dtype=f8, device=dev).reshape(3)
    w2c = cam.world_to_camera.to(device=dev, dtype=f8)
    Rw, tw = w2c[:3, :3], w2c[:3, 3]
    K = cam.K.to(device=dev, dtype=f8)

    p = g.means.to(f8) @ Rw.T + tw  # [N, 3] camera space
    z = p[:, 2]
    in_range = (z > cam.near) & (z < cam.far)
    zs = torch.where(in_range, z, torch.ones_like(z))
    mean2d = (p @ K.T)[:, :2] / zs[:, None]  # [N, 2]

    fovx, fovy = 2 * math.atan(W / (2 * cam.fx)), 2 * math.atan(H / (2 * cam.fy))
    tanx, tany = (fovx, fovy) if fov_quirk else (math.tan(fovx / 2), math.tan(fovy / 2))
    focx, focy = W / (2 * tanx), H / (2 * tany)
    tx = (p[:, 0] / zs).clamp(-JAC_CLAMP * tanx, JAC_CLAMP * tanx) * zs
    ty = (p[:, 1] / zs).clamp(-JAC_CLAMP * tany, JAC_CLAMP * tany) * zs
    J = torch.zeros(len(g), 2, 3, dtype=f8, device=dev)
    J[:, 0, 0] = focx / zs
    J[:, 0, 2] = -focx * tx / zs ** 2
    J[:, 1, 1] = focy / zs
    J[:, 1, 2] = -focy * ty / zs ** 2

    Rq = quat_to_matrix(g.quats.to(f8))
    s = g.scales.to(f8).clamp(-MAX_SCALE, MAX_SCALE)
    sigma = Rq @ torch.diag_embed(s * s) @ Rq.transpose(1, 2)
    cov = J @ Rw @ sigma @ Rw.T @ J.transpose(1, 2)  # [N, 2, 2]
    det0 = torch.linalg.det(cov)
    cov = cov + DILATION * torch.eye(2, dtype=f8, device=dev)
    det = torch.linalg.det(cov)
    keep = in_range & (det > 0)
    cov = torch.where(keep[:, None, None], cov, torch.eye(2, dtype=f8, device=dev))
    prec = torch.linalg.inv(cov)
    opac = g.opacities.to(f8)
    if antialias:
        opac = opac * (det0 / torch.where(keep, det, torch.ones_like(det))).clamp_min(AA_MIN).sqrt()

    order = torch.argsort(torch.where(keep, z, torch.full_like(z, math.inf)), stable=True)
    ys, xs = torch.meshgrid(torch.arange(H, dtype=f8, device=dev) + 0.5,
                            torch.arange(W, dtype=f8, device=dev) + 0.5, indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)  # [P, 2]
    d = pix[:, None, :] - mean2d[order][None]  # [P, N, 2]
    q = torch.einsum("pni,nij,pnj->pn", d, prec[order], d)
    alpha = (opac[order][None] * torch.exp(-0.5 * q)).clamp(max=ALPHA_MAX)
    hit = keep[order][None] & (q <= Q_MAX) & (alpha >= ALPHA_MIN)
    alpha = torch.where(hit, alpha, torch.zeros_like(alpha))
    t_incl = torch.cumprod(1 - alpha, dim=1)
    t_excl = torch.cat([torch.ones_like(t_incl[:, :1]), t_incl[:, :-1]], 1)
    used = hit & (t_incl >= T_MIN)  # monotone in the depth order: a prefix of the hits
    w = torch.where(used, alpha * t_excl, torch.zeros_like(alpha))  # [P, N]
    t_final = torch.where(used, 1 - alpha, torch.ones_like(alpha)).prod(1)

    cols = gaussian_colors(g, cam).to(f8)[order]
    img = w @ cols + t_final[:, None] * bg
    dep = w @ z[order]
    a_out = 1 - t_final
    dep = torch.where(a_out > 1e-6, dep / a_out.clamp_min(1e-6), torch.zeros_like(dep))
    dt = g.dtype
    return RenderOutput(img.reshape(H, W, 3).to(dt), a_out.reshape(H, W).to(dt),
                        dep.reshape(H, W).to(dt))

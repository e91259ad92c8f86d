"""Attribute heads on the decoded UV code, and sampling them at each Gaussian's UV.

code [B, 32, H, W] splits into 16 geometry + 16 texture channels (authors' `UVNDecoder_gender`):
- geometry: 3x3 conv 16->64, BatchNorm, SiLU; offset 1x1 64->3 (raw, init ~U(-1e-5, 1e-5), bias 0);
  density 1x1 64->1 + sigmoid (unused: opacity is fixed at 1; kept, frozen, for checkpoints).
- texture: 3x3 conv 16->128, BatchNorm, SiLU, 1x1 128->9, sigmoid -> RGB 3, radius 3, rotation 3.
  RGB gets the authors' saturation: rgb * (1 + 2s) - s, s = 0.001 (an affine map, so applying it
  on the map or after sampling is the same).

Colour prior (tiny preset, not in the paper): `ColorPriorFusion` turns, per Gaussian, the code
sampled at its UV + the texture head's colour + the prior [projected photo RGB, visible] into
colour = prior RGB + MLP(...); the last layer starts at zero, so an untrained network gives the
prior's colours.

UV convention (`sample_attributes`): u in [0, 1] left -> right over map columns; v in [0, 1]
with v UP (OpenGL / the body model's UVs), so map row 0 (top) is v = 1 and the last row v = 0.
Pixel (row i, col j) of an H x W map has its centre at u = (j + 0.5) / W, v = 1 - (i + 0.5) / H.
Bilinear, align_corners=False, border padding (authors' grid_sample settings). With
v_axis_up=False row 0 is v = 0 (grid y = 2v - 1, exactly the authors' call on their stored UVs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from .config import HeadsConfig


@dataclass
class AttributeMaps:
    """Per-texel attribute maps, each [B, C, H, W]. radius / rotation are the raw sigmoid
    outputs in [0, 1]; `sample_attributes` maps them to their ranges."""

    offsets: Tensor  # [B, 3, H, W] canonical position offsets (raw, model units = metres)
    colors: Tensor  # [B, 3, H, W] RGB in [-s, 1 + s]
    radius: Tensor  # [B, 3, H, W] sigmoid; -> (r - 0.5) * 2 in [-1, 1]
    rotation: Tensor  # [B, 3, H, W] sigmoid; -> (r - 0.5) * pi axis-angle
    density: Optional[Tensor] = None  # [B, 1, H, W] sigmoid, only if requested (unused)


@dataclass
class GaussianAttributes:
    """Attributes of N Gaussians sampled from the maps (no positions, no scales: the Avatar adds
    offsets to its points and computes scale = (radius + 1) * knn distance, see postprocess).
    The network's raw output, before any template: hence not one of the Gaussian sets."""

    offsets: Tensor  # [B, N, 3]
    colors: Tensor  # [B, N, 3] RGB
    radius: Tensor  # [B, N, 3] in [-1, 1]
    rotation_aa: Tensor  # [B, N, 3] axis-angle (radians), applied after the point's initial frame


class GeometryHead(nn.Module):
    def __init__(self, in_ch: int, hidden: int, offset_init: float) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_ch, hidden, kernel_size=3, padding=1)
        self.bn = nn.BatchNorm2d(hidden)
        self.offset = nn.Conv2d(hidden, 3, kernel_size=1)
        self.density = nn.Conv2d(hidden, 1, kernel_size=1)
        self.density.requires_grad_(False)  # unused (opacity 1); frozen so DDP needs no unused-param search
        if not self.offset.weight.is_meta:
            nn.init.uniform_(self.offset.weight, -offset_init, offset_init)
            nn.init.zeros_(self.offset.bias)

    def forward(self, x: Tensor, with_density: bool = False) -> tuple[Tensor, Optional[Tensor]]:
        h = F.silu(self.bn(self.conv(x)))
        return self.offset(h), (torch.sigmoid(self.density(h)) if with_density else None)


class TextureHead(nn.Module):
    def __init__(self, in_ch: int, hidden: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_ch, hidden, kernel_size=3, padding=1)
        self.bn = nn.BatchNorm2d(hidden)
        self.out = nn.Conv2d(hidden, 9, kernel_size=1)

    def forward(self, x: Tensor) -> Tensor:  # [B, 9, H, W] sigmoid
        return torch.sigmoid(self.out(F.silu(self.bn(self.conv(x)))))


class AttributeHeads(nn.Module):
    def __init__(self, cfg: HeadsConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.geometry = GeometryHead(cfg.geometry_channels, cfg.geometry_hidden, cfg.offset_init)
        self.texture = TextureHead(cfg.texture_channels, cfg.texture_hidden)

    def forward(self, code: Tensor, with_density: bool = False) -> AttributeMaps:
        """code [B, geometry+texture channels, H, W] -> AttributeMaps."""
        g, t = code.split([self.cfg.geometry_channels, self.cfg.texture_channels], dim=1)
        offsets, density = self.geometry(g, with_density)
        rgb, radius, rot = self.texture(t).split(3, dim=1)
        s = self.cfg.rgb_saturation
        return AttributeMaps(offsets=offsets, colors=rgb * (1 + 2 * s) - s, radius=radius, rotation=rot,
                             density=density)


def uv_to_grid(uv: Tensor, v_axis_up: bool = True) -> Tensor:
    """UV [..., 2] in [0, 1] -> grid_sample coordinates [..., 2] in [-1, 1] (x = column, y = row)."""
    x = uv[..., 0] * 2 - 1
    y = (1 - uv[..., 1]) * 2 - 1 if v_axis_up else uv[..., 1] * 2 - 1
    return torch.stack([x, y], dim=-1)


def sample_attributes(maps: AttributeMaps, uv: Tensor, v_axis_up: bool = True) -> GaussianAttributes:
    """Bilinearly sample the maps at uv [N, 2] (shared by the batch) or [B, N, 2] and
    post-process: radius -> (r - 0.5) * 2, rotation -> (r - 0.5) * pi; offsets, colours as is."""
    b = maps.offsets.shape[0]
    if uv.ndim == 2:
        uv = uv[None].expand(b, -1, -1)
    if uv.ndim != 3 or uv.shape[-1] != 2 or uv.shape[0] != b:
        raise ValueError(f"uv must be [N, 2] or [{b}, N, 2], got {tuple(uv.shape)}")
    stacked = torch.cat([maps.offsets, maps.colors, maps.radius, maps.rotation], dim=1)  # [B, 12, H, W]
    grid = uv_to_grid(uv.to(stacked.dtype), v_axis_up)[:, None]  # [B, 1, N, 2]
    vals = F.grid_sample(stacked, grid, mode="bilinear", padding_mode="border", align_corners=False)
    vals = vals[:, :, 0].transpose(1, 2)  # [B, N, 12]
    off, col, rad, rot = vals.split(3, dim=-1)
    return GaussianAttributes(offsets=off, colors=col, radius=(rad - 0.5) * 2, rotation_aa=(rot - 0.5) * math.pi)


class ColorPriorFusion(nn.Module):
    """Per-Gaussian colour from the network's features and a colour prior (see module doc)."""

    def __init__(self, code_channels: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(code_channels + 3 + 4, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, 3)
        if not self.out.weight.is_meta:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def forward(self, code_at_uv: Tensor, map_colors: Tensor, prior: Tensor) -> Tensor:
        """code_at_uv [B, N, C], map_colors [B, N, 3], prior [B, N, 4] (RGB, visible) -> [B, N, 3]."""
        h = F.silu(self.fc1(torch.cat([code_at_uv, map_colors, prior.to(code_at_uv.dtype)], dim=-1)))
        return prior[..., :3].to(code_at_uv.dtype) + self.out(F.silu(self.fc2(h)))


def sample_map(maps: Tensor, uv: Tensor, v_axis_up: bool = True) -> Tensor:
    """maps [B, C, H, W] bilinearly sampled at uv [B, N, 2] -> [B, N, C] (sample_attributes' rule)."""
    grid = uv_to_grid(uv.to(maps.dtype), v_axis_up)[:, None]
    return F.grid_sample(maps, grid, mode="bilinear", padding_mode="border", align_corners=False)[:, :, 0].transpose(1, 2)

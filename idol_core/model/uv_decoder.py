"""UV decoder (authors' `VitHead`): UV tokens -> feature map -> upsampled code in [-1, 1].

[B, H_uv*W_uv, C] -> [B, C, H_uv, W_uv] (row-major) -> per `up_channels`: ConvTranspose2d(k4, s2,
p1, no bias) + InstanceNorm (no affine) + SiLU -> per `conv_channels`: 3x3 Conv2d (bias) +
InstanceNorm + SiLU -> 1x1 Conv2d -> tanh. Paper: 96x96x1536 -> 32 x 1536 x 1536.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from .config import DecoderConfig


class UVDecoder(nn.Module):
    def __init__(self, cfg: DecoderConfig, in_channels: int) -> None:
        super().__init__()
        self.cfg = cfg
        ups, c = [], in_channels
        for out in cfg.up_channels:
            ups.append(nn.ConvTranspose2d(c, out, kernel_size=4, stride=2, padding=1, bias=False))
            c = out
        self.ups = nn.ModuleList(ups)
        convs = []
        for out in cfg.conv_channels:
            convs.append(nn.Conv2d(c, out, kernel_size=3, padding=1))
            c = out
        self.convs = nn.ModuleList(convs)
        self.out = nn.Conv2d(c, cfg.out_channels, kernel_size=1)

    def forward(self, tokens: Tensor, uv_grid: tuple[int, int]) -> Tensor:
        """tokens [B, H_uv*W_uv, C] -> code [B, out_channels, H_uv * 2^k, W_uv * 2^k] in [-1, 1]."""
        b, n, c = tokens.shape
        h, w = uv_grid
        if n != h * w:
            raise ValueError(f"{n} tokens do not fill a {h}x{w} UV grid")
        x = tokens.reshape(b, h, w, c).permute(0, 3, 1, 2)
        for conv in list(self.ups) + list(self.convs):
            x = F.silu(F.instance_norm(conv(x), eps=1e-5))
        return torch.tanh(self.out(x))

"""UV-alignment transformer (paper Sec. 4.2, authors' `neck_SA_v3_skip`).

Tokens = [N_img image slots | H_uv*W_uv UV queries]. UV queries = one shared mask token + a
learnable position embedding initialised with the MAE 2-D sin-cos table (row-major UV grid:
token t is UV-grid row t // W_uv, column t % W_uv). Image slots start at zero; before block i,
Linear_i(encoder hidden state s_i) is added to them (s_i from `hidden_state_indices`, deepest
first). Joint self-attention over all tokens, pre-norm ViT blocks, final LayerNorm, keep the
last H_uv*W_uv tokens.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
from torch import Tensor
from torch.utils.checkpoint import checkpoint

from .blocks import Block, init_vit_weights, sincos_2d
from .config import TransformerConfig


class UVAlignmentTransformer(nn.Module):
    def __init__(self, cfg: TransformerConfig, encoder_width: int) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.width
        self.mask_token = nn.Parameter(torch.zeros(1, 1, c))
        self.uv_pos_embed = nn.Parameter(torch.zeros(1, cfg.num_tokens, c))
        self.inject = nn.ModuleList(nn.Linear(encoder_width, c) for _ in range(cfg.depth))
        self.blocks = nn.ModuleList(
            Block(c, cfg.num_heads, cfg.mlp_ratio, cfg.qkv_bias, eps=cfg.ln_eps) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(c, eps=cfg.ln_eps)
        self.grad_checkpointing = False
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Authors' init: sin-cos UV positions, zero mask token, xavier Linear, unit LayerNorm."""
        if self.uv_pos_embed.is_meta:
            return
        with torch.no_grad():
            self.uv_pos_embed.copy_(sincos_2d(self.cfg.width, self.cfg.uv_grid)[None])
            self.mask_token.zero_()
        init_vit_weights(self)

    def forward(self, features: Sequence[Tensor]) -> Tensor:
        """features: one encoder hidden state per block, in block order, each [B, N_img, C_enc]
        -> UV tokens [B, H_uv*W_uv, C]."""
        if len(features) != self.cfg.depth:
            raise ValueError(f"expected {self.cfg.depth} hidden states (one per block), got {len(features)}")
        b, n_img, _ = features[0].shape
        query = (self.mask_token + self.uv_pos_embed).expand(b, -1, -1)
        x = torch.cat([query.new_zeros(b, n_img, self.cfg.width), query], dim=1)  # [B, N_img + N_uv, C]
        for inject, block, feat in zip(self.inject, self.blocks, features):
            img = x[:, :n_img] + inject(feat.to(x.dtype))
            x = torch.cat([img, x[:, n_img:]], dim=1)
            if self.grad_checkpointing and self.training and torch.is_grad_enabled():
                x = checkpoint(block, x, use_reentrant=False)
            else:
                x = block(x)
        return self.norm(x)[:, -self.cfg.num_tokens:]

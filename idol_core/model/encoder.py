"""ViT image encoder compatible with Sapiens (mmpretrain VisionTransformer / MAEViT) weights.

Maths as in the Sapiens code and the authors' `pretrain_forward`:
patch conv (k = s = 16) -> [cls token +] tokens -> + position embedding (the stored grid, e.g.
64x64, bicubically resized to the run-time grid, 64x46 at 1024x736; the cls position is kept) ->
40 pre-norm blocks. Hidden state 0 is the embedded input, hidden state i the output of layer i,
both before the final LayerNorm; the cls token takes part in attention but is dropped from
every returned state. `final_norm` (mmpretrain `ln1`) is kept only so checkpoints load.

`load_sapiens_weights(path, encoder)` maps Sapiens/mmpretrain names onto ours:

| Sapiens / mmpretrain (after prefix, e.g. `backbone.`) | ours (`SapiensViT`)   |
|---|---|
| `patch_embed.projection.{weight,bias}`               | `patch_embed.*`       |
| `cls_token` [1,1,C]                                   | `cls_token`           |
| `pos_embed` [1,(1+)G,C]                               | `pos_embed` (cls row dropped/kept, grid resized bicubically if different) |
| `layers.{i}.ln1.*` / `ln2.*`                          | `layers.{i}.norm1.*` / `norm2.*` |
| `layers.{i}.attn.qkv.*` / `attn.proj.*`               | `layers.{i}.attn.qkv.*` / `attn.proj.*` |
| `layers.{i}.ffn.layers.0.0.*` / `ffn.layers.1.*`      | `layers.{i}.mlp.fc1.*` / `mlp.fc2.*` |
| `ln1.*`                                               | `final_norm.*`        |
"""
from __future__ import annotations

import math
import re
from typing import Optional, Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from .blocks import Block, init_vit_weights
from .config import EncoderConfig
from .weights_io import PathLike, WeightsFileError, load_strict, read_state_dict


def resize_grid_embed(pos: Tensor, src: tuple[int, int], dst: tuple[int, int]) -> Tensor:
    """[1, Hs*Ws, C] -> [1, Hd*Wd, C], bicubic, align_corners=False (mmpretrain / IDOL)."""
    if tuple(src) == tuple(dst):
        return pos
    c = pos.shape[-1]
    grid = pos.reshape(1, src[0], src[1], c).permute(0, 3, 1, 2)
    grid = F.interpolate(grid.float(), size=tuple(dst), mode="bicubic", align_corners=False).to(pos.dtype)
    return grid.permute(0, 2, 3, 1).reshape(1, dst[0] * dst[1], c)


class SapiensViT(nn.Module):
    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.width
        self.num_extra = 1 if cfg.use_cls_token else 0
        self.patch_embed = nn.Conv2d(3, c, kernel_size=cfg.patch_size, stride=cfg.patch_size,
                                     padding=cfg.patch_padding)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, c)) if cfg.use_cls_token else None
        gh, gw = cfg.pos_embed_grid
        self.pos_embed = nn.Parameter(torch.zeros(1, self.num_extra + gh * gw, c))
        self.layers = nn.ModuleList(
            Block(c, cfg.num_heads, cfg.mlp_ratio, cfg.qkv_bias, eps=cfg.ln_eps) for _ in range(cfg.depth))
        self.final_norm = nn.LayerNorm(c, eps=cfg.ln_eps) if cfg.final_norm else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """From-scratch init (used by `tiny`; `paper` expects Sapiens weights)."""
        if self.pos_embed.is_meta:
            return
        init_vit_weights(self)
        w = self.patch_embed.weight
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.zeros_(self.patch_embed.bias)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        if self.cls_token is not None:
            nn.init.normal_(self.cls_token, std=1e-6)

    def grid_for(self, h: int, w: int) -> tuple[int, int]:
        p, pad = self.cfg.patch_size, self.cfg.patch_padding
        return ((h + 2 * pad - p) // p + 1, (w + 2 * pad - p) // p + 1)

    def position_embedding(self, grid: tuple[int, int]) -> Tensor:
        """[1, extra + gh*gw, C] for a run-time token grid."""
        extra, pos = self.pos_embed[:, : self.num_extra], self.pos_embed[:, self.num_extra:]
        pos = resize_grid_embed(pos, self.cfg.pos_embed_grid, grid)
        return torch.cat([extra, pos], dim=1)

    def hidden_states(self, x: Tensor, indices: Sequence[int]) -> list[Tensor]:
        """x [B, 3, H, W] (normalised) -> the requested hidden states, in the order of `indices`,
        each [B, gh*gw, C] (cls dropped). Index 0 = embedding, i = output of layer i."""
        n_states = self.cfg.depth + 1
        if any(not 0 <= i < n_states for i in indices):
            raise ValueError(f"hidden state indices {list(indices)} outside [0, {n_states})")
        b = x.shape[0]
        t = self.patch_embed(x)  # [B, C, gh, gw]
        grid = (t.shape[2], t.shape[3])
        t = t.flatten(2).transpose(1, 2)  # [B, gh*gw, C]
        if self.cls_token is not None:
            t = torch.cat([self.cls_token.expand(b, -1, -1).to(t.dtype), t], dim=1)
        t = t + self.position_embedding(grid).to(t.dtype)
        wanted = set(indices)
        last = max(indices) if indices else 0
        found: dict[int, Tensor] = {}
        if 0 in wanted:
            found[0] = t[:, self.num_extra:]
        for i, layer in enumerate(self.layers[:last], start=1):
            t = layer(t)
            if i in wanted:
                found[i] = t[:, self.num_extra:]
        return [found[i] for i in indices]

    def forward(self, x: Tensor) -> list[Tensor]:
        """All depth + 1 hidden states, each [B, gh*gw, C]."""
        return self.hidden_states(x, range(self.cfg.depth + 1))


# ---------------------------------------------------------------- Sapiens weights
_LAYER_MAP = {
    "ln1": "norm1", "ln2": "norm2", "attn.qkv": "attn.qkv", "attn.proj": "attn.proj",
    "ffn.layers.0.0": "mlp.fc1", "ffn.layers.1": "mlp.fc2",
}
_LAYER_RE = re.compile(r"^layers\.(\d+)\.(ln1|ln2|attn\.qkv|attn\.proj|ffn\.layers\.0\.0|ffn\.layers\.1)\.(weight|bias)$")
_TOP_MAP = {
    "patch_embed.projection.weight": "patch_embed.weight",
    "patch_embed.projection.bias": "patch_embed.bias",
    "cls_token": "cls_token", "pos_embed": "pos_embed",
    "ln1.weight": "final_norm.weight", "ln1.bias": "final_norm.bias",
}
_IGNORED_UNDER_PREFIX = ("ln2.weight", "ln2.bias")  # mmpretrain avg_featmap norm (unused)


def _infer_prefix(sd: dict[str, Tensor]) -> str:
    anchors = [k for k in sd if k.endswith("patch_embed.projection.weight")]
    if len(anchors) != 1:
        raise WeightsFileError("not a Sapiens/mmpretrain ViT state dict: expected exactly one "
                               f"'*patch_embed.projection.weight', found {len(anchors)}")
    return anchors[0][: -len("patch_embed.projection.weight")]


def _src_grid(tokens: int) -> tuple[int, int, int]:
    """(extra, gh, gw) of a stored pos_embed with `tokens` rows (square grids, as Sapiens)."""
    for extra in (0, 1):
        s = math.isqrt(tokens - extra)
        if s * s == tokens - extra:
            return extra, s, s
    raise WeightsFileError(f"pos_embed with {tokens} rows is not a square grid (+ optional cls)")


def sapiens_to_ours(sd: dict[str, Tensor], cfg: EncoderConfig, prefix: Optional[str] = None
                    ) -> tuple[dict[str, Tensor], list[str]]:
    """Map a Sapiens/mmpretrain ViT state dict onto `SapiensViT` names, strictly.
    Returns (state dict, ignored keys). Keys outside `prefix` (e.g. the MAE decoder `neck.*`)
    are ignored; unknown keys under it, missing keys and shape mismatches raise."""
    prefix = _infer_prefix(sd) if prefix is None else prefix
    out: dict[str, Tensor] = {}
    ignored, unknown = [], []
    for key, val in sd.items():
        if not key.startswith(prefix):
            ignored.append(key)
            continue
        k = key[len(prefix):]
        m = _LAYER_RE.match(k)
        if m:
            out[f"layers.{m.group(1)}.{_LAYER_MAP[m.group(2)]}.{m.group(3)}"] = val
        elif k in _TOP_MAP:
            out[_TOP_MAP[k]] = val
        elif k in _IGNORED_UNDER_PREFIX:
            ignored.append(key)
        else:
            unknown.append(key)
    if unknown:
        raise WeightsFileError(f"unmapped Sapiens keys (layer scale / other arch?): {unknown[:8]}"
                               + (f" (+{len(unknown) - 8} more)" if len(unknown) > 8 else ""))
    if "final_norm.weight" in out and not cfg.final_norm:
        ignored += [prefix + "ln1.weight", prefix + "ln1.bias"]
        out.pop("final_norm.weight"), out.pop("final_norm.bias", None)
    if "cls_token" in out and not cfg.use_cls_token:
        ignored.append(prefix + "cls_token")
        out.pop("cls_token")
    if "pos_embed" in out:
        out["pos_embed"] = _adapt_pos_embed(out["pos_embed"], cfg)
    return out, ignored


def _adapt_pos_embed(pos: Tensor, cfg: EncoderConfig) -> Tensor:
    if pos.ndim != 3 or pos.shape[0] != 1 or pos.shape[2] != cfg.width:
        raise WeightsFileError(f"pos_embed has shape {tuple(pos.shape)}, expected [1, T, {cfg.width}]")
    extra, gh, gw = _src_grid(pos.shape[1])
    want_extra = 1 if cfg.use_cls_token else 0
    if want_extra and not extra:
        raise WeightsFileError("the weights have no cls-token position but the encoder config has "
                               "use_cls_token=True (task fine-tuned Sapiens weights? set use_cls_token=False)")
    cls_part, grid_part = pos[:, :extra], pos[:, extra:]
    grid_part = resize_grid_embed(grid_part, (gh, gw), cfg.pos_embed_grid)
    return torch.cat([cls_part, grid_part], 1) if want_extra else grid_part


def load_sapiens_weights(path: PathLike, encoder: SapiensViT, prefix: Optional[str] = None) -> list[str]:
    """Load user-provided Sapiens weights (safetensors, or a weights-only torch file) into
    `encoder`, strictly: every encoder tensor must be filled with the right shape. Returns the
    ignored file keys (MAE decoder/head, unused norms)."""
    mapped, ignored = sapiens_to_ours(read_state_dict(path), encoder.cfg, prefix)
    load_strict(encoder, mapped, f"Sapiens weights {path}")
    return ignored

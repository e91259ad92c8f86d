"""IdolNet: image -> Gaussian attribute UV maps (-> attributes sampled at given UVs).

image [B, 3, H, W] RGB in [0, 1] -> resized (bilinear) to the encoder's image_size -> ImageNet
normalisation -> encoder hidden states -> UV-alignment transformer -> UV decoder (tanh code)
-> attribute heads -> AttributeMaps; with uv [N, 2] also GaussianAttributes [B, N, *].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from .config import ModelConfig
from .encoder import SapiensViT
from .heads import AttributeHeads, AttributeMaps, ColorPriorFusion, GaussianAttributes, sample_attributes, sample_map
from .uv_decoder import UVDecoder
from .uv_transformer import UVAlignmentTransformer

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_DTYPES = {"bfloat16": torch.bfloat16, "float16": torch.float16, "float32": torch.float32}


@dataclass
class IdolOutput:
    code: Tensor  # [B, 32, H_map, W_map] decoder output in [-1, 1]
    maps: AttributeMaps  # each [B, C, H_map, W_map]
    attributes: Optional[GaussianAttributes] = None  # [B, N, 3] fields, when uv was given


class IdolNet(nn.Module):
    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = SapiensViT(config.encoder)
        self.transformer = UVAlignmentTransformer(config.transformer, config.encoder.width)
        self.decoder = UVDecoder(config.decoder, config.transformer.width)
        self.heads = AttributeHeads(config.heads)
        self.color_fusion = ColorPriorFusion(config.decoder.out_channels, config.color_prior_hidden) \
            if config.color_prior else None
        self.hidden_state_indices = config.hidden_state_indices
        self.register_buffer("pixel_mean", torch.zeros(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.ones(1, 3, 1, 1), persistent=False)
        self.reset_constant_buffers()
        self.apply_freezing()

    def reset_constant_buffers(self, device: Optional[torch.device] = None) -> None:
        """(Re)create the non-persistent ImageNet mean/std buffers, e.g. after a meta-device build
        filled by load_state_dict(assign=True). Default device: torch's current default."""
        for name, val in (("pixel_mean", IMAGENET_MEAN), ("pixel_std", IMAGENET_STD)):
            self.register_buffer(name, torch.tensor(val, device=device).view(1, 3, 1, 1), persistent=False)

    def apply_freezing(self) -> None:
        """Frozen encoder: no gradients, eval mode. The unused density head is always frozen."""
        if self.config.encoder.frozen:
            self.encoder.requires_grad_(False)
            self.encoder.eval()
        self.heads.geometry.density.requires_grad_(False)

    def train(self, mode: bool = True) -> "IdolNet":
        super().train(mode)
        if self.config.encoder.frozen:
            self.encoder.eval()  # a frozen encoder always runs in eval mode
        return self

    def set_grad_checkpointing(self, enabled: bool = True) -> None:
        """Recompute transformer blocks in backward (the authors train with checkpointing)."""
        self.transformer.grad_checkpointing = enabled

    def preprocess(self, image: Tensor) -> Tensor:
        """[B, 3, H, W] in [0, 1] -> resized to image_size, ImageNet-normalised."""
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"image must be [B, 3, H, W], got {tuple(image.shape)}")
        size = tuple(self.config.encoder.image_size)
        x = image.to(self.pixel_mean.dtype)
        if tuple(x.shape[-2:]) != size:
            down = x.shape[-2] > size[0] or x.shape[-1] > size[1]
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False,
                              antialias=down and not x.is_meta)
        return (x - self.pixel_mean) / self.pixel_std

    def encode(self, image: Tensor) -> list[Tensor]:
        """The hidden states injected into the transformer, in block order, each [B, N_img, C_enc]."""
        x = self.preprocess(image)
        cfg = self.config.encoder
        idx = list(self.hidden_state_indices)
        dtype = _DTYPES[cfg.compute_dtype]
        autocast = x.is_cuda and dtype != torch.float32
        with torch.set_grad_enabled(torch.is_grad_enabled() and not cfg.frozen), \
                torch.autocast("cuda", dtype=dtype, enabled=autocast):
            return self.encoder.hidden_states(x.to(self.encoder.patch_embed.weight.dtype), idx)

    def forward(self, image: Tensor, uv: Optional[Tensor] = None, with_density: bool = False,
                color_prior: Optional[Tensor] = None) -> IdolOutput:
        """image [B, 3, H, W] in [0, 1]; uv [N, 2] or [B, N, 2] (v up) -> IdolOutput.
        color_prior [B, N, 4] (projected RGB, visible): required with uv when config.color_prior."""
        feats = self.encode(image)
        tokens = self.transformer(feats)  # [B, H_uv*W_uv, C]
        code = self.decoder(tokens, self.config.transformer.uv_grid)
        maps = self.heads(code, with_density=with_density)
        attrs = sample_attributes(maps, uv, self.config.heads.v_axis_up) if uv is not None else None
        if attrs is not None and self.color_fusion is not None:
            if color_prior is None or color_prior.shape != (*attrs.colors.shape[:2], 4):
                got = None if color_prior is None else tuple(color_prior.shape)
                raise ValueError(f"this network ({self.config.name}) needs color_prior "
                                 f"[{attrs.colors.shape[0]}, {attrs.colors.shape[1]}, 4], got {got}")
            uvb = uv[None].expand(code.shape[0], -1, -1) if uv.ndim == 2 else uv
            code_at_uv = sample_map(code, uvb, self.config.heads.v_axis_up)
            attrs.colors = self.color_fusion(code_at_uv, attrs.colors, color_prior)
        return IdolOutput(code=code, maps=maps, attributes=attrs)


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def parameter_report(config: ModelConfig) -> dict[str, int]:
    """Parameter counts per part, built on the meta device (no memory)."""
    with torch.device("meta"):
        net = IdolNet(config)
    parts = {name: count_parameters(getattr(net, name)) for name in ("encoder", "transformer", "decoder", "heads")}
    parts["total"] = count_parameters(net)
    parts["trainable"] = count_parameters(net, trainable_only=True)
    return parts

"""Typed, nested, JSON-serialisable configs for the IDOL network, and its presets.

A `ModelConfig` travels with every checkpoint (safetensors metadata), so it must round-trip
exactly through `to_dict()` / `from_dict()`; unknown keys and wrong types are rejected.

Presets
- `paper`: the published dimensions (IDOL-FACTS "Network as implemented").
- `tiny`: same architecture at CPU size (network forward <= 1 s, <= 2 GB on this machine).
- `paper_shaped_config()`: the paper's module structure at toy widths, for tests.
"""
from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from ..errors import IdolError


class ConfigError(IdolError, ValueError):
    """An invalid or unreadable network config (one-line message)."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _grid(size: int, patch: int, pad: int) -> int:
    return (size + 2 * pad - patch) // patch + 1


@dataclass(frozen=True)
class EncoderConfig:
    """ViT image encoder, Sapiens/mmpretrain-compatible (patch conv, optional cls token,
    pre-norm blocks). Returns depth + 1 hidden states (patch embedding + each layer)."""

    image_size: tuple[int, int] = (1024, 736)  # (H, W) network input; images are resized to it
    patch_size: int = 16
    patch_padding: int = 0  # Sapiens MAE pretrain: 0; Sapiens task fine-tunes use 2
    width: int = 1536
    depth: int = 40
    num_heads: int = 24
    mlp_ratio: float = 4.0
    qkv_bias: bool = True
    use_cls_token: bool = True  # MAE pretrain has one; it attends but is dropped from the outputs
    pos_embed_grid: tuple[int, int] = (64, 64)  # stored grid, resized bicubically at run time
    final_norm: bool = True  # `ln1` of mmpretrain; stored for checkpoint compatibility, unused
    ln_eps: float = 1e-6
    frozen: bool = True  # requires_grad False, eval mode, run under no_grad
    compute_dtype: str = "bfloat16"  # autocast dtype on CUDA ("float32" disables); CPU: float32

    def __post_init__(self) -> None:
        h, w = self.image_size
        _check(h > 0 and w > 0, f"encoder.image_size must be positive, got {self.image_size}")
        _check(self.patch_size > 0 and 0 <= self.patch_padding < self.patch_size,
               f"encoder.patch_size/patch_padding invalid: {self.patch_size}/{self.patch_padding}")
        _check(min(self.grid) > 0, f"encoder.image_size {self.image_size} smaller than one patch")
        _check(self.width > 0 and self.depth > 0 and self.num_heads > 0, "encoder width/depth/heads must be > 0")
        _check(self.width % self.num_heads == 0,
               f"encoder.width {self.width} not divisible by num_heads {self.num_heads}")
        _check(self.mlp_ratio > 0, "encoder.mlp_ratio must be > 0")
        _check(min(self.pos_embed_grid) > 0, f"encoder.pos_embed_grid must be positive, got {self.pos_embed_grid}")
        _check(self.ln_eps > 0, "encoder.ln_eps must be > 0")
        _check(self.compute_dtype in ("bfloat16", "float16", "float32"),
               f"encoder.compute_dtype must be bfloat16|float16|float32, got {self.compute_dtype!r}")

    @property
    def grid(self) -> tuple[int, int]:
        """Token grid (H/16, W/16) at `image_size`: 64 x 46 for the paper."""
        return (_grid(self.image_size[0], self.patch_size, self.patch_padding),
                _grid(self.image_size[1], self.patch_size, self.patch_padding))

    @property
    def num_hidden_states(self) -> int:
        return self.depth + 1


@dataclass(frozen=True)
class TransformerConfig:
    """UV-alignment transformer: learnable UV tokens attend jointly with image slots."""

    uv_grid: tuple[int, int] = (96, 96)  # (H_uv, W_uv) UV query tokens
    width: int = 1536
    depth: int = 16
    num_heads: int = 16
    mlp_ratio: float = 4.0
    qkv_bias: bool = True
    ln_eps: float = 1e-5  # timm Block with nn.LayerNorm (authors' neck)
    # Encoder hidden state injected before block i (index into the depth+1 states; 0 = patch
    # embedding). None -> evenly spaced, deepest first (see `evenly_spaced_indices`).
    hidden_state_indices: Optional[tuple[int, ...]] = None

    def __post_init__(self) -> None:
        _check(min(self.uv_grid) > 0, f"transformer.uv_grid must be positive, got {self.uv_grid}")
        _check(self.width > 0 and self.depth > 0 and self.num_heads > 0, "transformer width/depth/heads must be > 0")
        _check(self.width % self.num_heads == 0,
               f"transformer.width {self.width} not divisible by num_heads {self.num_heads}")
        _check(self.width % 4 == 0, f"transformer.width {self.width} must be divisible by 4 (2-D sin-cos)")
        _check(self.mlp_ratio > 0 and self.ln_eps > 0, "transformer.mlp_ratio and ln_eps must be > 0")
        if self.hidden_state_indices is not None:
            _check(len(self.hidden_state_indices) == self.depth,
                   f"transformer.hidden_state_indices has {len(self.hidden_state_indices)} entries, "
                   f"depth is {self.depth}")
            _check(all(i >= 0 for i in self.hidden_state_indices), "transformer.hidden_state_indices must be >= 0")

    @property
    def num_tokens(self) -> int:
        return self.uv_grid[0] * self.uv_grid[1]


@dataclass(frozen=True)
class DecoderConfig:
    """UV decoder: ConvTranspose2d(k4, s2, p1, no bias) + InstanceNorm + SiLU per entry of
    `up_channels`, 3x3 conv + InstanceNorm + SiLU per entry of `conv_channels`, 1x1 conv, tanh."""

    up_channels: tuple[int, ...] = (512, 512, 512, 256)
    conv_channels: tuple[int, ...] = (128, 128)
    out_channels: int = 32

    def __post_init__(self) -> None:
        _check(all(c > 0 for c in self.up_channels + self.conv_channels) and self.out_channels > 0,
               "decoder channels must be > 0")


@dataclass(frozen=True)
class HeadsConfig:
    """Attribute heads over the decoded code: first `geometry_channels` -> geometry head,
    the next `texture_channels` -> texture head (16 / 16 in the paper)."""

    geometry_channels: int = 16
    texture_channels: int = 16
    geometry_hidden: int = 64
    texture_hidden: int = 128
    rgb_saturation: float = 0.001  # colour = sigmoid * (1 + 2s) - s (authors' sigmoid_saturation)
    offset_init: float = 1e-5  # offset 1x1 conv weights ~ U(-a, a), bias 0
    v_axis_up: bool = True  # UV v points up: map row 0 is v = 1 (see sample_attributes)

    def __post_init__(self) -> None:
        _check(min(self.geometry_channels, self.texture_channels, self.geometry_hidden, self.texture_hidden) > 0,
               "heads channels must be > 0")
        _check(0 <= self.rgb_saturation < 0.5 and self.offset_init >= 0, "heads rgb_saturation/offset_init invalid")


@dataclass(frozen=True)
class ModelConfig:
    name: str = "paper"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    # Not in the paper (tiny preset only): the network also reads, per Gaussian, the photo
    # colour projected onto it and whether the photo sees it (avatar.baseline, [B, N, 4]) and
    # predicts the colour as that + a learned correction (heads.ColorPriorFusion).
    color_prior: bool = False
    color_prior_hidden: int = 64

    def __post_init__(self) -> None:
        _check(isinstance(self.name, str) and len(self.name) > 0, "name must be a non-empty string")
        _check(self.color_prior_hidden > 0, "color_prior_hidden must be > 0")
        n = self.encoder.num_hidden_states
        idx = self.transformer.hidden_state_indices
        if idx is not None:
            _check(max(idx) < n, f"transformer.hidden_state_indices {idx} out of range for "
                                 f"{n} encoder hidden states")
        need = self.heads.geometry_channels + self.heads.texture_channels
        _check(self.decoder.out_channels == need,
               f"decoder.out_channels {self.decoder.out_channels} != heads geometry+texture channels {need}")

    # ---- derived ----
    @property
    def hidden_state_indices(self) -> tuple[int, ...]:
        """Which encoder hidden state is injected before each transformer block."""
        t = self.transformer
        if t.hidden_state_indices is not None:
            return tuple(t.hidden_state_indices)
        return evenly_spaced_indices(self.encoder.num_hidden_states, t.depth)

    @property
    def map_size(self) -> tuple[int, int]:
        """(H, W) of the decoded UV maps: uv_grid * 2**len(up_channels) (1536 x 1536 paper)."""
        s = 2 ** len(self.decoder.up_channels)
        return (self.transformer.uv_grid[0] * s, self.transformer.uv_grid[1] * s)

    # ---- serialisation ----
    def to_dict(self) -> dict[str, Any]:
        return config_to_jsonable(self)

    @classmethod
    def from_dict(cls, d: Any) -> "ModelConfig":
        return config_from_dict(cls, d, "ModelConfig")

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ConfigError(f"network config is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def replace(self, **changes: Any) -> "ModelConfig":
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------- hidden-state selection
def evenly_spaced_indices(num_states: int, depth: int) -> tuple[int, ...]:
    """`depth` indices into `num_states` hidden states, deepest first, evenly spaced from the
    last state (num_states - 1) down to the patch embedding (0). Repeats when depth > states."""
    if depth == 1:
        return (num_states - 1,)
    return tuple(int(round((num_states - 1) * (1 - k / (depth - 1)))) for k in range(depth))


def authors_hidden_state_indices(total_num_hidden_states: int, depth: int) -> tuple[int, ...]:
    """The selection rule of the authors' neck (`connect_mode='uniform'`), reproduced exactly:
    skip = T // (D - 1); [0, skip, 2 skip, ...] with the last replaced by T - 1; reversed.
    Their config passes T = 40 for 41 states, so block 0 gets state 39 (not 40):
    (39, 28, 26, ..., 2, 0)."""
    if depth < 2:
        raise ConfigError("the authors' selection rule needs depth >= 2")
    skip = total_num_hidden_states // (depth - 1)
    sel = [skip * i for i in range(depth)]
    sel[-1] = total_num_hidden_states - 1
    return tuple(reversed(sel))


# ---------------------------------------------------------------- presets
def paper_config() -> ModelConfig:
    """Published dimensions; hidden-state selection exactly as in the authors' code."""
    return ModelConfig(
        name="paper",
        encoder=EncoderConfig(),
        transformer=TransformerConfig(hidden_state_indices=authors_hidden_state_indices(40, 16)),
        decoder=DecoderConfig(),
        heads=HeadsConfig(),
    )


def tiny_config() -> ModelConfig:
    """CPU preset (~7 GFLOP per image): 384x272 input -> 24x17 tokens of a 4-layer ViT-192
    (from scratch, pos-embed grid 24x24 resized bicubically), 16x16 UV tokens, 4 blocks of
    width 192, four transposed convs (x16, as the paper) to a 256x256 UV map; with the colour
    prior (per-Gaussian projected photo colour + visibility in, colour correction out)."""
    return ModelConfig(
        name="tiny",
        encoder=EncoderConfig(image_size=(384, 272), patch_size=16, width=192, depth=4, num_heads=3,
                              use_cls_token=False, pos_embed_grid=(24, 24), final_norm=False,
                              frozen=False, compute_dtype="float32"),
        transformer=TransformerConfig(uv_grid=(16, 16), width=192, depth=4, num_heads=3),
        decoder=DecoderConfig(up_channels=(128, 64, 32, 16), conv_channels=(16, 16), out_channels=32),
        heads=HeadsConfig(geometry_hidden=32, texture_hidden=32),
        color_prior=True,
    )


def paper_shaped_config(width: int = 32, enc_width: int = 24, enc_depth: int = 4, depth: int = 4,
                        uv_grid: tuple[int, int] = (3, 3), image_size: tuple[int, int] = (64, 48)) -> ModelConfig:
    """The paper's module structure (frozen cls-token ViT with a resized pos-embed grid, four
    transposed convs, two 3x3 convs, authors' hidden-state rule, paper heads) at toy widths."""
    return ModelConfig(
        name="paper_shaped",
        encoder=EncoderConfig(image_size=image_size, width=enc_width, depth=enc_depth, num_heads=2,
                              pos_embed_grid=(4, 4)),
        transformer=TransformerConfig(uv_grid=uv_grid, width=width, depth=depth, num_heads=2,
                                      hidden_state_indices=authors_hidden_state_indices(enc_depth, depth)),
        decoder=DecoderConfig(up_channels=(16, 16, 16, 8), conv_channels=(8, 8), out_channels=32),
        heads=HeadsConfig(),
    )


PRESETS = {"paper": paper_config, "tiny": tiny_config}


def get_preset(name: str) -> ModelConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown model preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]()


# ---------------------------------------------------------------- (de)serialisation helpers
def config_to_jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: config_to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [config_to_jsonable(v) for v in obj]
    return obj


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return config_from_dict(tp, value, where)
    if origin is typing.Union:  # Optional[X]
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported config type {tp!r}")  # pragma: no cover


# Keys added after checkpoints were first written: absent means their default (what those
# checkpoints were trained with).
_ADDED_LATER = {"ModelConfig": ("color_prior", "color_prior_hidden")}


def config_from_dict(cls: Any, d: Any, where: str) -> Any:
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected an object, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {names}")
    missing = [n for n in names if n not in d and n not in _ADDED_LATER.get(cls.__name__, ())]
    if missing:  # a config that travels with weights must be complete
        raise ConfigError(f"{where}: missing key(s) {missing}")
    kwargs = {k: _coerce(hints[k], v, f"{where}.{k}") for k, v in d.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:  # pragma: no cover - all fields have defaults
        raise ConfigError(f"{where}: {e}") from None

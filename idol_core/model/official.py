"""Key mapping for the authors' released IDOL checkpoint (PyTorch-Lightning `model.ckpt`).

Their module tree (from their public code, configs/idol_v0.yaml): `SapiensGS_SA_v1` with
`encoder` = SapiensWrapper_ts (a TorchScript Sapiens-1B MAE model in `encoder.model`),
`neck` = neck_SA_v3_skip (timm Blocks), `decoder` = UVNDecoder_gender (VitHead `upsample_conv`
+ base/offset/density/color nets), plus `lpips` (training metric). The table below is written
from that code, NOT checked against the released file (not available here): verify it with
`map_official_state_dict` on the real checkpoint (it fails loudly on any unknown or missing key).

Strict: every key of the file is either mapped or matches an explicit ignore rule; every
tensor of IdolNet must be filled with the right shape.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Union

import torch
from torch import Tensor

from .checkpoint import build_on_meta, finalize_loaded, save_state
from .config import ModelConfig, paper_config
from .network import IdolNet
from .weights_io import WeightsFileError, flatten_state_dict, load_strict, read_state_dict, strict_mismatch

_E = r"encoder\.model\.backbone\."
_WB = r"(weight|bias)"
_BN = r"(weight|bias|running_mean|running_var|num_batches_tracked)"
_SUB = {"ln1": "norm1", "ln2": "norm2", "attn.qkv": "attn.qkv", "attn.proj": "attn.proj",
        "ffn.layers.0.0": "mlp.fc1", "ffn.layers.1": "mlp.fc2"}

# (theirs: regex over the Lightning state_dict key, ours: template or function of the match)
OFFICIAL_TABLE: tuple[tuple[str, Union[str, Callable[[re.Match], str]]], ...] = (
    (_E + r"patch_embed\.projection\." + _WB, r"encoder.patch_embed.\1"),
    (_E + r"cls_token", "encoder.cls_token"),
    (_E + r"pos_embed", "encoder.pos_embed"),
    (_E + r"layers\.(\d+)\.(ln1|ln2|attn\.qkv|attn\.proj|ffn\.layers\.0\.0|ffn\.layers\.1)\." + _WB,
     lambda m: f"encoder.layers.{m[1]}.{_SUB[m[2]]}.{m[3]}"),
    (_E + r"ln1\." + _WB, r"encoder.final_norm.\1"),
    (r"neck\.mask_token", "transformer.mask_token"),
    (r"neck\.decoder_pos_embed", "transformer.uv_pos_embed"),
    (r"neck\.decoder_embed\.(\d+)\." + _WB, r"transformer.inject.\1.\2"),
    (r"neck\.decoder_blocks_depart\.(\d+)\.(norm1|norm2|attn\.qkv|attn\.proj|mlp\.fc1|mlp\.fc2)\." + _WB,
     r"transformer.blocks.\1.\2.\3"),
    (r"neck\.decoder_norm\." + _WB, r"transformer.norm.\1"),
    # VitHead Sequentials: [ConvT, IN, SiLU] * 4 and [Conv, IN, SiLU] * 2 -> index // 3
    (r"decoder\.upsample_conv\.deconv_layers\.(\d+)\.weight", lambda m: f"decoder.ups.{int(m[1]) // 3}.weight"),
    (r"decoder\.upsample_conv\.conv_layers\.(\d+)\." + _WB, lambda m: f"decoder.convs.{int(m[1]) // 3}.{m[2]}"),
    (r"decoder\.upsample_conv\.cls_seg\." + _WB, r"decoder.out.\1"),
    (r"decoder\.base_net\.0\." + _WB, r"heads.geometry.conv.\1"),
    (r"decoder\.base_bn\." + _BN, r"heads.geometry.bn.\1"),
    (r"decoder\.offset_net\.0\." + _WB, r"heads.geometry.offset.\1"),
    (r"decoder\.density_net\.0\." + _WB, r"heads.geometry.density.\1"),
    (r"decoder\.color_net\.0\." + _WB, r"heads.texture.conv.\1"),
    (r"decoder\.color_net\.1\." + _BN, r"heads.texture.bn.\1"),
    (r"decoder\.color_net\.3\." + _WB, r"heads.texture.out.\1"),
)

# Keys that exist (or may exist) in their file and are deliberately not used.
OFFICIAL_IGNORED: tuple[tuple[str, str], ...] = (
    (r"neck\.decoder_pred\." + _WB, "Linear defined in their neck, never called in forward"),
    (r"encoder\.model\.(?!backbone\.).+", "non-backbone parts of the TorchScript Sapiens (MAE decoder/head)"),
    (_E + r"ln2\." + _WB, "mmpretrain avg_featmap norm, unused"),
    (r"decoder\.select_coord", "their per-Gaussian UV buffer (we sample at our body model's UVs)"),
    (r"decoder\.(init_pcd|init_rot|face_mask|hands_mask|outside_mask|input_freq|scene_base)", "template buffers"),
    (r"decoder\.(deformer|renderer|superres|dir_net|dir_encoder)\..+", "SMPL-X deformer / renderer buffers"),
    (r"(lpips|ssim)\..+", "training metrics (torchmetrics LPIPS-VGG, SSIM)"),
)

_WRAPPERS = ("model.", "module.", "_orig_mod.")


@dataclass
class MappingReport:
    mapped: dict[str, str] = field(default_factory=dict)  # theirs -> ours
    ignored: dict[str, str] = field(default_factory=dict)  # theirs -> reason


def _strip_wrappers(sd: dict[str, Tensor]) -> dict[str, Tensor]:
    changed = True
    while changed:
        changed = False
        for w in _WRAPPERS:
            if sd and all(k.startswith(w) for k in sd):
                sd = {k[len(w):]: v for k, v in sd.items()}
                changed = True
    return sd


def official_key_to_ours(key: str) -> Optional[str]:
    """Our name for one of their keys, or None if it is not a mapped key."""
    for pat, ours in OFFICIAL_TABLE:
        m = re.fullmatch(pat, key)
        if m:
            return ours(m) if callable(ours) else m.expand(ours)
    return None


def map_official_state_dict(sd: dict[str, Tensor], config: Optional[ModelConfig] = None,
                            require_encoder: bool = True) -> tuple[dict[str, Tensor], MappingReport]:
    """Their state dict -> IdolNet state dict, strictly (raises WeightsFileError naming the
    offending keys). require_encoder=False accepts a file without `encoder.*` (load Sapiens
    separately with encoder.load_sapiens_weights)."""
    config = config or paper_config()
    sd = _strip_wrappers(flatten_state_dict(sd, "official checkpoint"))
    out: dict[str, Tensor] = {}
    report = MappingReport()
    unknown = []
    for key, val in sd.items():
        ours = official_key_to_ours(key)
        if ours is not None:
            if ours in out:
                raise WeightsFileError(f"two official keys map to {ours} (second: {key})")
            out[ours], report.mapped[key] = val, ours
            continue
        reason = next((why for pat, why in OFFICIAL_IGNORED if re.fullmatch(pat, key)), None)
        if reason is None:
            unknown.append(key)
        else:
            report.ignored[key] = reason
    if unknown:
        raise WeightsFileError(f"official checkpoint has keys the mapping table does not know ({len(unknown)}): "
                               f"{unknown[:8]}" + (" ..." if len(unknown) > 8 else ""))
    own = build_on_meta(config).state_dict()
    if not config.encoder.final_norm:
        for k in ("encoder.final_norm.weight", "encoder.final_norm.bias"):
            if k in out:
                out.pop(k)
    if not require_encoder:
        own = {k: v for k, v in own.items() if not k.startswith("encoder.") or k in out}
    problem = strict_mismatch(own, out)
    if problem:
        raise WeightsFileError(f"official checkpoint does not fit the '{config.name}' config: {problem}")
    out = {k: (v.to(own[k].dtype) if v.is_floating_point() else v) for k, v in out.items()}
    return out, report


def load_official_checkpoint(path: Union[str, Path], config: Optional[ModelConfig] = None,
                             device: Union[str, torch.device] = "cpu",
                             sapiens_path: Optional[Union[str, Path]] = None) -> tuple[IdolNet, MappingReport]:
    """Build an IdolNet (default: `paper` config) from the authors' checkpoint (a weights-only
    torch file or safetensors). Without encoder weights in it, pass `sapiens_path`."""
    config = config or paper_config()
    sd, report = map_official_state_dict(read_state_dict(path), config, require_encoder=sapiens_path is None)
    net = build_on_meta(config)
    if sapiens_path is not None:
        from .encoder import sapiens_to_ours
        enc, _ = sapiens_to_ours(read_state_dict(sapiens_path), config.encoder)
        sd.update({f"encoder.{k}": v.float() if v.is_floating_point() else v for k, v in enc.items()})
    load_strict(net, sd, f"official weights {path}", assign=True)
    return finalize_loaded(net, device).eval(), report


def convert_official_checkpoint(src: Union[str, Path], dst: Union[str, Path],
                                config: Optional[ModelConfig] = None,
                                sapiens_path: Optional[Union[str, Path]] = None) -> Path:
    """Official checkpoint -> our one-file safetensors checkpoint (config in the metadata)."""
    net, _ = load_official_checkpoint(src, config, "cpu", sapiens_path)
    return save_state(net.state_dict(), net.config, dst, {"source": f"official IDOL checkpoint {Path(src).name}"})


def main(argv: Optional[list[str]] = None) -> int:
    """python -m idol_core.model.official MODEL.ckpt [--sapiens S.safetensors] [-o OUT.safetensors]:
    check the mapping table against a real file (and convert it)."""
    import argparse
    ap = argparse.ArgumentParser(description="Check / convert the authors' IDOL checkpoint (paper config).")
    ap.add_argument("checkpoint")
    ap.add_argument("--sapiens", default=None, help="Sapiens-1B weights, if the checkpoint has no encoder")
    ap.add_argument("-o", "--output", default=None, help="write our one-file safetensors checkpoint here")
    a = ap.parse_args(argv)
    try:
        sd = read_state_dict(a.checkpoint)
        _, report = map_official_state_dict(sd, paper_config(), require_encoder=a.sapiens is None)
        print(f"ok: {len(report.mapped)} tensors mapped, {len(report.ignored)} ignored")
        for key, why in sorted(report.ignored.items())[:20]:
            print(f"  ignored {key}: {why}")
        if a.output:
            print("written", convert_official_checkpoint(a.checkpoint, a.output, sapiens_path=a.sapiens))
    except WeightsFileError as e:
        print(f"error: {e}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

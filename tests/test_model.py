"""IDOL network: shapes, configs, checkpoints, official-layout mapping (checked against an
independent functional re-implementation of the authors' forward), sampling, gradients, init."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from idol_core.model import config as C
from idol_core.model.checkpoint import CheckpointError, load_checkpoint, read_checkpoint_config, save_checkpoint
from idol_core.model.encoder import SapiensViT, load_sapiens_weights, sapiens_to_ours
from idol_core.model.heads import AttributeMaps, sample_attributes
from idol_core.model.network import IdolNet, parameter_report
from idol_core.model.official import load_official_checkpoint, map_official_state_dict, official_key_to_ours
from idol_core.model.postprocess import knn_mean_sq_dist, knn_scale
from idol_core.model.weights_io import WeightsFileError, read_state_dict

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def shaped_cfg() -> C.ModelConfig:
    return C.paper_shaped_config()


# ------------------------------------------------------------------ shapes
def test_tiny_forward_shapes():
    cfg = C.tiny_config()
    net = IdolNet(cfg).eval()
    uv = torch.rand(500, 2)
    prior = torch.cat([torch.rand(1, 500, 3), (torch.rand(1, 500, 1) > 0.5).float()], -1)
    with torch.no_grad():
        out = net(torch.rand(1, 3, 300, 200), uv, color_prior=prior)  # any input size: resized to 384x272
        with pytest.raises(ValueError, match="needs color_prior"):
            net(torch.rand(1, 3, 300, 200), uv)
    assert cfg.color_prior and torch.equal(out.attributes.colors, prior[..., :3])  # zero-initialised correction
    assert cfg.map_size == (256, 256) and cfg.encoder.grid == (24, 17)
    assert out.code.shape == (1, 32, 256, 256) and out.code.abs().max() <= 1
    for m in (out.maps.offsets, out.maps.colors, out.maps.radius, out.maps.rotation):
        assert m.shape == (1, 3, 256, 256)
    a = out.attributes
    assert a.offsets.shape == a.colors.shape == a.radius.shape == a.rotation_aa.shape == (1, 500, 3)
    assert a.radius.abs().max() <= 1 and a.rotation_aa.abs().max() <= math.pi / 2


def test_paper_shaped_forward_shapes(shaped_cfg):
    net = IdolNet(shaped_cfg).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, 64, 48), torch.rand(2, 7, 2), with_density=True)
    assert shaped_cfg.encoder.grid == (4, 3)  # pos-embed 4x4 resized to 4x3, as 64x64 -> 64x46
    assert out.code.shape == (2, 32, 48, 48) and out.maps.density.shape == (2, 1, 48, 48)
    assert out.attributes.colors.shape == (2, 7, 3)


def test_paper_preset_abstract_shapes():
    cfg = C.paper_config()
    assert cfg.encoder.grid == (64, 46) and cfg.map_size == (1536, 1536) and cfg.transformer.num_tokens == 9216
    with torch.device("meta"):
        net = IdolNet(cfg)
        feats = net.encode(torch.empty(1, 3, 1024, 736))
        out = net(torch.empty(1, 3, 1024, 736), torch.empty(10, 2))
    assert len(feats) == 16 and feats[0].shape == (1, 2944, 1536)
    assert out.code.shape == (1, 32, 1536, 1536) and out.attributes.offsets.shape == (1, 10, 3)
    rep = parameter_report(cfg)
    assert rep["total"] == sum(rep[k] for k in ("encoder", "transformer", "decoder", "heads"))
    assert 1.6e9 < rep["total"] < 1.7e9 and 1.1e9 < rep["encoder"] < 1.2e9


def test_encoder_hidden_states_and_selection(shaped_cfg):
    enc = SapiensViT(shaped_cfg.encoder).eval()
    x = torch.randn(1, 3, 64, 48)
    with torch.no_grad():
        allh = enc(x)
        some = enc.hidden_states(x, [3, 0, 3])
    assert len(allh) == shaped_cfg.encoder.depth + 1 and all(h.shape == (1, 12, 24) for h in allh)
    assert torch.equal(some[0], allh[3]) and torch.equal(some[1], allh[0]) and torch.equal(some[2], allh[3])
    assert C.authors_hidden_state_indices(40, 16) == (39, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0)
    assert C.paper_config().hidden_state_indices[0] == 39
    assert C.evenly_spaced_indices(41, 16)[0] == 40 and C.evenly_spaced_indices(41, 16)[-1] == 0
    assert C.evenly_spaced_indices(5, 4) == (4, 3, 1, 0) == C.tiny_config().hidden_state_indices


# ------------------------------------------------------------------ configs
@pytest.mark.parametrize("make", [C.paper_config, C.tiny_config, C.paper_shaped_config])
def test_config_round_trip(make):
    cfg = make()
    d = cfg.to_dict()
    assert C.ModelConfig.from_dict(json.loads(json.dumps(d))) == cfg
    assert C.ModelConfig.from_json(cfg.to_json()) == cfg
    assert isinstance(d["encoder"]["image_size"], list)


def test_config_rejection():
    d = C.tiny_config().to_dict()
    bad = json.loads(json.dumps(d)); bad["encoder"]["widht"] = 3
    with pytest.raises(C.ConfigError, match=r"encoder: unknown key\(s\) \['widht'\]"):
        C.ModelConfig.from_dict(bad)
    bad = json.loads(json.dumps(d)); bad["extra"] = 1
    with pytest.raises(C.ConfigError, match="unknown key"):
        C.ModelConfig.from_dict(bad)
    bad = json.loads(json.dumps(d)); del bad["decoder"]["out_channels"]
    with pytest.raises(C.ConfigError, match="missing key"):
        C.ModelConfig.from_dict(bad)
    for path, val, msg in [(("encoder", "width"), "192", "integer"), (("encoder", "frozen"), 1, "true/false"),
                           (("encoder", "depth"), True, "integer"), (("transformer", "uv_grid"), [16], "2 values"),
                           (("transformer", "num_heads"), 5, "divisible"), (("decoder", "out_channels"), 30, "!="),
                           (("transformer", "hidden_state_indices"), [9, 0, 0, 0], "out of range")]:
        bad = json.loads(json.dumps(d)); bad[path[0]][path[1]] = val
        with pytest.raises(C.ConfigError, match=msg):
            C.ModelConfig.from_dict(bad)
    with pytest.raises(C.ConfigError, match="not valid JSON"):
        C.ModelConfig.from_json("{nope")
    with pytest.raises(C.ConfigError, match="unknown model preset"):
        C.get_preset("huge")


# ------------------------------------------------------------------ checkpoints
def test_checkpoint_round_trip_bit_exact(tmp_path, shaped_cfg):
    net = IdolNet(shaped_cfg)
    with torch.no_grad():  # non-default buffers too
        net.heads.texture.bn.running_mean.uniform_()
        net.heads.texture.bn.num_batches_tracked.fill_(7)
    path = save_checkpoint(net, tmp_path / "net.safetensors", metadata={"step": "12"})
    assert [p.name for p in tmp_path.iterdir()] == ["net.safetensors"]  # no temp file left
    assert read_checkpoint_config(path) == shaped_cfg
    net2 = load_checkpoint(path, expected_config=shaped_cfg)
    sd1, sd2 = net.state_dict(), net2.state_dict()
    assert sd1.keys() == sd2.keys()
    assert all(torch.equal(sd1[k], sd2[k]) and sd1[k].dtype == sd2[k].dtype for k in sd1)
    assert not any(p.requires_grad for p in net2.encoder.parameters())
    x = torch.rand(1, 3, 64, 48)
    with torch.no_grad():
        assert torch.equal(net.eval()(x).code, net2(x).code)


def test_checkpoint_write_is_atomic(tmp_path, shaped_cfg, monkeypatch):
    path = save_checkpoint(IdolNet(shaped_cfg), tmp_path / "net.safetensors")
    before = path.read_bytes()
    import safetensors.torch as st

    def broken(tensors, filename, metadata=None):
        Path(filename).write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(st, "save_file", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(IdolNet(shaped_cfg), path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["net.safetensors"]


def test_wrong_checkpoints_give_clear_errors(tmp_path, shaped_cfg):
    from safetensors.torch import save_file
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"; junk.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="not a safetensors"):
        load_checkpoint(junk)
    plain = tmp_path / "plain.safetensors"; save_file({"a": torch.zeros(2)}, str(plain))
    with pytest.raises(CheckpointError, match="not an IDOL network checkpoint"):
        load_checkpoint(plain)
    good = save_checkpoint(IdolNet(shaped_cfg), tmp_path / "good.safetensors")
    with pytest.raises(CheckpointError, match="config differs"):
        load_checkpoint(good, expected_config=C.tiny_config())
    # right metadata, wrong tensors
    from safetensors import safe_open
    with safe_open(str(good), "pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    tensors["decoder.out.weight"] = torch.zeros(5, 5, 1, 1)
    tensors.pop("transformer.norm.bias")
    bad = tmp_path / "bad.safetensors"; save_file(tensors, str(bad), metadata=meta)
    with pytest.raises(CheckpointError, match=r"missing \(1\).*transformer.norm.bias.*shape mismatch.*decoder.out.weight"):
        load_checkpoint(bad)
    meta2 = dict(meta); meta2["idol_config"] = json.dumps({"name": "x"})
    save_file({"a": torch.zeros(1)}, str(bad), metadata=meta2)
    with pytest.raises(CheckpointError, match="invalid network config.*missing key"):
        load_checkpoint(bad)


class _Evil:  # any non-allow-listed class in a torch file
    pass


def test_torch_files_are_never_unpickled(tmp_path):
    p = tmp_path / "w.pt"
    torch.save({"state_dict": {"a": torch.ones(1)}, "obj": _Evil()}, p)
    with pytest.raises(WeightsFileError, match="weights_only=True"):
        read_state_dict(p)
    torch.save({"state_dict": {"a": torch.ones(1)}, "epoch": 3}, p)
    assert list(read_state_dict(p)) == ["a"]


# ------------------------------------------------------------------ authors' layout
def _their_layout(cfg: C.ModelConfig, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """A state dict named and shaped as the authors' SapiensGS_SA_v1 (from their code), random values."""
    e, t, d, h = cfg.encoder, cfg.transformer, cfg.decoder, cfg.heads
    sd: dict[str, tuple] = {}
    E, ce = "encoder.model.backbone.", e.width
    gh, gw = e.pos_embed_grid
    sd[E + "patch_embed.projection.weight"] = (ce, 3, e.patch_size, e.patch_size)
    sd[E + "patch_embed.projection.bias"] = (ce,)
    sd[E + "cls_token"] = (1, 1, ce)
    sd[E + "pos_embed"] = (1, 1 + gh * gw, ce)
    hid = int(ce * e.mlp_ratio)
    for i in range(e.depth):
        L = f"{E}layers.{i}."
        for n in ("ln1", "ln2"):
            sd[L + n + ".weight"] = sd[L + n + ".bias"] = (ce,)
        sd[L + "attn.qkv.weight"], sd[L + "attn.qkv.bias"] = (3 * ce, ce), (3 * ce,)
        sd[L + "attn.proj.weight"], sd[L + "attn.proj.bias"] = (ce, ce), (ce,)
        sd[L + "ffn.layers.0.0.weight"], sd[L + "ffn.layers.0.0.bias"] = (hid, ce), (hid,)
        sd[L + "ffn.layers.1.weight"], sd[L + "ffn.layers.1.bias"] = (ce, hid), (ce,)
    sd[E + "ln1.weight"] = sd[E + "ln1.bias"] = (ce,)
    c, hid = t.width, int(t.width * t.mlp_ratio)
    sd["neck.mask_token"] = (1, 1, c)
    sd["neck.decoder_pos_embed"] = (1, t.num_tokens, c)
    for i in range(t.depth):
        sd[f"neck.decoder_embed.{i}.weight"], sd[f"neck.decoder_embed.{i}.bias"] = (c, ce), (c,)
        B = f"neck.decoder_blocks_depart.{i}."
        for n in ("norm1", "norm2"):
            sd[B + n + ".weight"] = sd[B + n + ".bias"] = (c,)
        sd[B + "attn.qkv.weight"], sd[B + "attn.qkv.bias"] = (3 * c, c), (3 * c,)
        sd[B + "attn.proj.weight"], sd[B + "attn.proj.bias"] = (c, c), (c,)
        sd[B + "mlp.fc1.weight"], sd[B + "mlp.fc1.bias"] = (hid, c), (hid,)
        sd[B + "mlp.fc2.weight"], sd[B + "mlp.fc2.bias"] = (c, hid), (c,)
    sd["neck.decoder_norm.weight"] = sd["neck.decoder_norm.bias"] = (c,)
    sd["neck.decoder_pred.weight"], sd["neck.decoder_pred.bias"] = (4 * 4 * 32, c), (4 * 4 * 32,)  # unused
    cin = c
    for k, co in enumerate(d.up_channels):
        sd[f"decoder.upsample_conv.deconv_layers.{3 * k}.weight"] = (cin, co, 4, 4)
        cin = co
    for k, co in enumerate(d.conv_channels):
        sd[f"decoder.upsample_conv.conv_layers.{3 * k}.weight"] = (co, cin, 3, 3)
        sd[f"decoder.upsample_conv.conv_layers.{3 * k}.bias"] = (co,)
        cin = co
    sd["decoder.upsample_conv.cls_seg.weight"], sd["decoder.upsample_conv.cls_seg.bias"] = (32, cin, 1, 1), (32,)

    def bn(prefix, n):
        for s in ("weight", "bias", "running_mean", "running_var"):
            sd[prefix + s] = (n,)

    sd["decoder.base_net.0.weight"], sd["decoder.base_net.0.bias"] = (h.geometry_hidden, 16, 3, 3), (h.geometry_hidden,)
    bn("decoder.base_bn.", h.geometry_hidden)
    sd["decoder.density_net.0.weight"], sd["decoder.density_net.0.bias"] = (1, h.geometry_hidden, 1, 1), (1,)
    sd["decoder.offset_net.0.weight"], sd["decoder.offset_net.0.bias"] = (3, h.geometry_hidden, 1, 1), (3,)
    sd["decoder.color_net.0.weight"], sd["decoder.color_net.0.bias"] = (h.texture_hidden, 16, 3, 3), (h.texture_hidden,)
    bn("decoder.color_net.1.", h.texture_hidden)
    sd["decoder.color_net.3.weight"], sd["decoder.color_net.3.bias"] = (9, h.texture_hidden, 1, 1), (9,)
    sd["decoder.select_coord"] = (1, 100, 2)  # their UV buffer (ignored)
    sd["lpips.net.slice1.0.weight"] = (64, 3, 3, 3)  # training metric (ignored)
    out = {k: torch.randn(s, generator=gen) * 0.3 for k, s in sd.items()}
    for k in out:
        if k.endswith("running_var"):
            out[k] = out[k].abs() + 0.5
    out["decoder.base_bn.num_batches_tracked"] = torch.tensor(11)
    out["decoder.color_net.1.num_batches_tracked"] = torch.tensor(11)
    return out


def _attn(x, w, b, wo, bo, heads):  # explicit softmax attention, no SDPA
    bsz, n, c = x.shape
    q, k, v = F.linear(x, w, b).reshape(bsz, n, 3, heads, c // heads).permute(2, 0, 3, 1, 4)
    a = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(c // heads), dim=-1)
    return F.linear((a @ v).transpose(1, 2).reshape(bsz, n, c), wo, bo)


def _authors_forward(sd, cfg, image, uv_theirs):
    """Independent functional re-implementation of the authors' inference path (their
    pretrain_forward + neck_SA_v3_skip + VitHead + UVNDecoder_gender._decode)."""
    e, t = cfg.encoder, cfg.transformer
    g = lambda k: sd[k]  # noqa: E731
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    x = (image - mean) / std
    E = "encoder.model.backbone."
    tok = F.conv2d(x, g(E + "patch_embed.projection.weight"), g(E + "patch_embed.projection.bias"), stride=e.patch_size)
    bsz, ce, h, w = tok.shape
    tok = torch.cat([g(E + "cls_token").expand(bsz, -1, -1), tok.flatten(2).transpose(1, 2)], 1)
    pos = g(E + "pos_embed")
    pg = pos[:, 1:].reshape(1, *e.pos_embed_grid, ce).permute(0, 3, 1, 2)
    pg = F.interpolate(pg, size=(h, w), mode="bicubic", align_corners=False).permute(0, 2, 3, 1).reshape(1, h * w, ce)
    tok = tok + torch.cat([pos[:, :1], pg], 1)
    states = [tok]
    for i in range(e.depth):
        L = f"{E}layers.{i}."
        y = F.layer_norm(tok, (ce,), g(L + "ln1.weight"), g(L + "ln1.bias"), 1e-6)
        tok = tok + _attn(y, g(L + "attn.qkv.weight"), g(L + "attn.qkv.bias"), g(L + "attn.proj.weight"),
                          g(L + "attn.proj.bias"), e.num_heads)
        y = F.layer_norm(tok, (ce,), g(L + "ln2.weight"), g(L + "ln2.bias"), 1e-6)
        y = F.linear(F.gelu(F.linear(y, g(L + "ffn.layers.0.0.weight"), g(L + "ffn.layers.0.0.bias"))),
                     g(L + "ffn.layers.1.weight"), g(L + "ffn.layers.1.bias"))
        tok = tok + y
        states.append(tok)
    states = torch.stack(states, 1)[:, :, 1:]  # [B, L, N, C], cls dropped
    # neck, their 'uniform' rule with total_num_hidden_states = encoder depth
    skip = e.depth // (t.depth - 1)
    sel = [skip * i for i in range(t.depth)]
    sel[-1] = e.depth - 1
    sel = sel[::-1]
    feats = [F.linear(states[:, j], g(f"neck.decoder_embed.{i}.weight"), g(f"neck.decoder_embed.{i}.bias"))
             for i, j in enumerate(sel)]
    c, nf = t.width, states.shape[2]
    q = g("neck.mask_token").repeat(bsz, t.num_tokens, 1) + g("neck.decoder_pos_embed")
    z = torch.cat([torch.zeros_like(feats[0]), q], 1)
    for i in range(t.depth):
        B = f"neck.decoder_blocks_depart.{i}."
        z = z.clone()
        z[:, :nf] += feats[i]
        y = F.layer_norm(z, (c,), g(B + "norm1.weight"), g(B + "norm1.bias"), 1e-5)
        z = z + _attn(y, g(B + "attn.qkv.weight"), g(B + "attn.qkv.bias"), g(B + "attn.proj.weight"),
                      g(B + "attn.proj.bias"), t.num_heads)
        y = F.layer_norm(z, (c,), g(B + "norm2.weight"), g(B + "norm2.bias"), 1e-5)
        z = z + F.linear(F.gelu(F.linear(y, g(B + "mlp.fc1.weight"), g(B + "mlp.fc1.bias"))),
                         g(B + "mlp.fc2.weight"), g(B + "mlp.fc2.bias"))
    z = F.layer_norm(z, (c,), g("neck.decoder_norm.weight"), g("neck.decoder_norm.bias"), 1e-5)[:, -t.num_tokens:]
    fm = z.reshape(bsz, *t.uv_grid, c).permute(0, 3, 1, 2)
    for k in range(len(cfg.decoder.up_channels)):
        fm = F.silu(F.instance_norm(F.conv_transpose2d(fm, g(f"decoder.upsample_conv.deconv_layers.{3 * k}.weight"),
                                                       stride=2, padding=1)))
    for k in range(len(cfg.decoder.conv_channels)):
        P = f"decoder.upsample_conv.conv_layers.{3 * k}."
        fm = F.silu(F.instance_norm(F.conv2d(fm, g(P + "weight"), g(P + "bias"), padding=1)))
    code = torch.tanh(F.conv2d(fm, g("decoder.upsample_conv.cls_seg.weight"), g("decoder.upsample_conv.cls_seg.bias")))
    geo, tex = code.split(16, 1)

    def bn(v, p):
        return F.batch_norm(v, g(p + "running_mean"), g(p + "running_var"), g(p + "weight"), g(p + "bias"), False)

    base = F.silu(bn(F.conv2d(geo, g("decoder.base_net.0.weight"), g("decoder.base_net.0.bias"), padding=1), "decoder.base_bn."))
    sigma = torch.sigmoid(F.conv2d(base, g("decoder.density_net.0.weight"), g("decoder.density_net.0.bias")))
    offset = F.conv2d(base, g("decoder.offset_net.0.weight"), g("decoder.offset_net.0.bias"))
    col = F.silu(bn(F.conv2d(tex, g("decoder.color_net.0.weight"), g("decoder.color_net.0.bias"), padding=1), "decoder.color_net.1."))
    col = torch.sigmoid(F.conv2d(col, g("decoder.color_net.3.weight"), g("decoder.color_net.3.bias")))
    outputs = torch.cat([sigma, offset, col], 1)
    grid = (uv_theirs * 2 - 1)[None, None].repeat(bsz, 1, 1, 1)
    attr = F.grid_sample(outputs, grid, mode="bilinear", padding_mode="border", align_corners=False)
    attr = attr.reshape(bsz, 13, -1).permute(0, 2, 1)
    _, off, rgb, rad, rot = attr.split([1, 3, 3, 3, 3], 2)
    rgb = rgb * (1 + 0.001 * 2) - 0.001
    return code, off, rgb, (rad - 0.5) * 2, (rot - 0.5) * np.pi


def test_official_layout_strict_load_and_equivalence(tmp_path, shaped_cfg):
    gen = torch.Generator().manual_seed(0)
    theirs = _their_layout(shaped_cfg, gen)
    ckpt = tmp_path / "model.ckpt"
    torch.save({"state_dict": theirs, "global_step": 80000}, ckpt)  # Lightning-like, weights only
    net, report = load_official_checkpoint(ckpt, shaped_cfg)
    assert set(report.ignored) == {"neck.decoder_pred.weight", "neck.decoder_pred.bias",
                                   "decoder.select_coord", "lpips.net.slice1.0.weight"}
    ours = net.state_dict()
    assert set(report.mapped.values()) == set(ours)  # every tensor of ours filled
    for k, v in theirs.items():  # every tensor of theirs landed where the table says
        if k in report.mapped:
            assert torch.equal(ours[official_key_to_ours(k)], v), k
    assert report.mapped["decoder.upsample_conv.deconv_layers.9.weight"] == "decoder.ups.3.weight"
    assert report.mapped["decoder.color_net.3.bias"] == "heads.texture.out.bias"
    # the loaded net computes what the authors' code computes
    image = torch.rand(2, 3, 64, 48, generator=gen)
    uv = torch.rand(50, 2, generator=gen)
    with torch.no_grad():
        out = net(image, uv)
        code, off, rgb, rad, rot = _authors_forward(theirs, shaped_cfg, image, torch.stack([uv[:, 0], 1 - uv[:, 1]], 1))
    assert torch.allclose(out.code, code, atol=2e-5)
    a = out.attributes
    for mine, ref in ((a.offsets, off), (a.colors, rgb), (a.radius, rad), (a.rotation_aa, rot)):
        assert torch.allclose(mine, ref, atol=2e-5)
    # conversion to our one-file format keeps every tensor
    from idol_core.model.official import convert_official_checkpoint
    conv = load_checkpoint(convert_official_checkpoint(ckpt, tmp_path / "idol.safetensors", shaped_cfg))
    assert all(torch.equal(v, conv.state_dict()[k]) for k, v in ours.items())


def test_official_layout_rejects_unknown_and_missing(shaped_cfg):
    theirs = _their_layout(shaped_cfg, torch.Generator().manual_seed(1))
    with pytest.raises(WeightsFileError, match="does not know.*neck.something_new"):
        map_official_state_dict({**theirs, "neck.something_new": torch.zeros(1)}, shaped_cfg)
    partial = {k: v for k, v in theirs.items() if k != "decoder.offset_net.0.bias"}
    with pytest.raises(WeightsFileError, match=r"missing \(1\).*heads.geometry.offset.bias"):
        map_official_state_dict(partial, shaped_cfg)
    no_enc = {"model." + k: v for k, v in theirs.items() if not k.startswith("encoder.")}  # wrapped, no encoder
    sd, _ = map_official_state_dict(no_enc, shaped_cfg, require_encoder=False)
    assert not any(k.startswith("encoder.") for k in sd)
    with pytest.raises(WeightsFileError, match="missing"):
        map_official_state_dict(no_enc, shaped_cfg)


def test_sapiens_loader(tmp_path, shaped_cfg):
    from safetensors.torch import save_file
    theirs = _their_layout(shaped_cfg, torch.Generator().manual_seed(2))
    sap = {"backbone." + k[len("encoder.model.backbone."):]: v for k, v in theirs.items()
           if k.startswith("encoder.model.backbone.")}
    sap["neck.decoder_embed.weight"] = torch.zeros(3, 3)  # MAE decoder parts: ignored
    save_file(sap, str(tmp_path / "sapiens.safetensors"))
    enc = SapiensViT(shaped_cfg.encoder).eval()
    ignored = load_sapiens_weights(tmp_path / "sapiens.safetensors", enc)
    assert ignored == ["neck.decoder_embed.weight"]
    assert torch.equal(enc.layers[1].mlp.fc1.weight, sap["backbone.layers.1.ffn.layers.0.0.weight"])
    assert torch.equal(enc.pos_embed, sap["backbone.pos_embed"]) and torch.equal(enc.final_norm.bias, sap["backbone.ln1.bias"])
    # a no-cls encoder drops the cls row; a different stored grid is resized bicubically
    cfg2 = C.EncoderConfig(**{**shaped_cfg.encoder.__dict__, "use_cls_token": False, "pos_embed_grid": (2, 2)})
    sd2, ign2 = sapiens_to_ours(sap, cfg2)
    assert sd2["pos_embed"].shape == (1, 4, shaped_cfg.encoder.width) and "backbone.cls_token" in ign2
    with pytest.raises(WeightsFileError, match="unmapped Sapiens keys"):
        sapiens_to_ours({**sap, "backbone.layers.0.gamma1.weight": torch.zeros(1)}, shaped_cfg.encoder)
    with pytest.raises(WeightsFileError, match="pos_embed has shape"):
        load_sapiens_weights(tmp_path / "sapiens.safetensors", SapiensViT(C.tiny_config().encoder))


# ------------------------------------------------------------------ sampling, gradients, init
@pytest.mark.parametrize("v_up", [True, False])
def test_sample_attributes_at_pixel_centres(v_up):
    b, h, w = 2, 5, 7
    g = torch.Generator().manual_seed(3)
    maps = AttributeMaps(*(torch.rand(b, 3, h, w, generator=g) for _ in range(4)))
    rows, cols = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    u = (cols.flatten() + 0.5) / w
    v = 1 - (rows.flatten() + 0.5) / h if v_up else (rows.flatten() + 0.5) / h
    a = sample_attributes(maps, torch.stack([u, v], 1), v_axis_up=v_up)
    flat = lambda m: m.flatten(2).transpose(1, 2)  # noqa: E731  [B, H*W, 3], row-major like uv above
    assert torch.allclose(a.offsets, flat(maps.offsets), atol=1e-6)
    assert torch.allclose(a.colors, flat(maps.colors), atol=1e-6)
    assert torch.allclose(a.radius, (flat(maps.radius) - 0.5) * 2, atol=1e-6)
    assert torch.allclose(a.rotation_aa, (flat(maps.rotation) - 0.5) * math.pi, atol=1e-6)
    if v_up:  # v = 1 is the top row
        top = sample_attributes(maps, torch.tensor([[0.5 / w, 1.0]]))
        assert torch.allclose(top.offsets[:, 0], maps.offsets[:, :, 0, 0], atol=1e-6)


def test_gradients_reach_transformer_decoder_not_frozen_encoder(shaped_cfg):
    net = IdolNet(shaped_cfg).train()
    net.set_grad_checkpointing(True)
    assert not net.encoder.training  # frozen encoder stays in eval mode
    out = net(torch.rand(2, 3, 64, 48), torch.rand(20, 2))
    a = out.attributes
    (a.offsets.square().mean() * 1e6 + a.colors.mean() + a.radius.mean() + a.rotation_aa.mean()).backward()
    assert all(p.grad is None for p in net.encoder.parameters())
    for name, p in net.named_parameters():
        if name.startswith(("transformer.", "decoder.", "heads.")) and "density" not in name:
            assert p.grad is not None and p.grad.abs().sum() > 0, name
    tiny = IdolNet(C.tiny_config())
    tiny(torch.rand(1, 3, 384, 272)).maps.colors.mean().backward()
    assert tiny.encoder.patch_embed.weight.grad.abs().sum() > 0  # tiny trains its encoder


def test_offsets_initialised_near_zero():
    net = IdolNet(C.tiny_config()).eval()
    off = net.heads.geometry.offset
    assert off.weight.abs().max() <= 1e-5 and torch.all(off.bias == 0)
    with torch.no_grad():
        out = net(torch.rand(1, 3, 384, 272))
    assert out.maps.offsets.abs().max() < 1e-3


def _mae_sincos_numpy(dim, n):
    """MAE's get_2d_sincos_pos_embed, written out independently (square grid)."""
    gw, gh = np.meshgrid(np.arange(n, dtype=np.float32), np.arange(n, dtype=np.float32))
    def one(d, pos):
        om = 1.0 / 10000 ** (np.arange(d // 2, dtype=np.float64) / (d / 2.0))
        o = np.einsum("m,d->md", pos.reshape(-1), om)
        return np.concatenate([np.sin(o), np.cos(o)], 1)
    return np.concatenate([one(dim // 2, gw), one(dim // 2, gh)], 1)


def test_uv_tokens_sincos_init(shaped_cfg):
    net = IdolNet(C.tiny_config())
    t = net.transformer
    ref = _mae_sincos_numpy(192, 16)
    assert np.allclose(t.uv_pos_embed[0].detach().numpy(), ref, atol=1e-6)
    assert torch.all(t.mask_token == 0) and t.uv_pos_embed.requires_grad
    # token 17 = row 1, col 1 of the 16x16 grid; first half encodes the column: sin(1 * w_0)
    assert math.isclose(t.uv_pos_embed[0, 17, 0].item(), math.sin(1.0), abs_tol=1e-6)
    assert math.isclose(t.uv_pos_embed[0, 16, 0].item(), 0.0, abs_tol=1e-6)  # row 1, col 0


# ------------------------------------------------------------------ knn scale
def test_knn_scale_matches_brute_force():
    g = torch.Generator().manual_seed(4)
    pts = torch.rand(2, 300, 3, generator=g)
    d2 = torch.cdist(pts, pts).square() + torch.eye(300) * 1e9
    ref = d2.topk(3, dim=-1, largest=False).values.mean(-1)
    assert torch.allclose(knn_mean_sq_dist(pts), ref, rtol=1e-4)
    from idol_core.model.postprocess import _knn_brute_force  # the CUDA path, run on CPU
    assert torch.allclose(_knn_brute_force(pts[0], 3, chunk=64), ref[0], rtol=1e-4, atol=1e-7)
    radius = torch.zeros(2, 300, 3, requires_grad=True)
    s = knn_scale(pts.requires_grad_(), radius)
    assert torch.allclose(s, ref.sqrt()[..., None].expand(-1, -1, 3), rtol=1e-4)
    s.sum().backward()
    assert pts.grad is None and radius.grad is not None  # distances are detached


def test_inference_entry_point(tmp_path):
    from idol_core.errors import IdolError
    from idol_core.model.inference import predict_attributes
    from idol_core.model import inference
    inference._VERIFIED.clear()
    real = inference.DEFAULT_WEIGHTS["tiny"]
    try:
        inference.DEFAULT_WEIGHTS["tiny"] = tmp_path / "missing.safetensors"
        with pytest.raises(IdolError, match="no trained weights"):
            predict_attributes("tiny", np.zeros((896, 640, 3)), np.zeros((4, 2)))
        inference.DEFAULT_WEIGHTS["tiny"] = tmp_path / "swapped.safetensors"
        save_checkpoint(IdolNet(C.paper_shaped_config()), tmp_path / "swapped.safetensors")
        with pytest.raises(IdolError, match="sha256"):
            predict_attributes("tiny", np.zeros((896, 640, 3)), np.zeros((4, 2)))
    finally:
        inference.DEFAULT_WEIGHTS["tiny"] = real
    path = save_checkpoint(IdolNet(C.paper_shaped_config()), tmp_path / "n.safetensors")
    a = predict_attributes(str(path), np.random.rand(896, 640, 3), np.random.rand(30, 2))
    assert a.offsets.shape == a.colors.shape == a.rotation_aa.shape == (30, 3) and a.offsets.dtype == np.float32
    assert a.model_name == "paper_shaped:n.safetensors"
    prior_net = save_checkpoint(IdolNet(C.paper_shaped_config().replace(color_prior=True)), tmp_path / "p.safetensors")
    with pytest.raises(IdolError, match="colour prior"):
        predict_attributes(str(prior_net), np.random.rand(896, 640, 3), np.random.rand(30, 2))
    prior = np.random.rand(30, 4).astype(np.float32)
    a = predict_attributes(str(prior_net), np.random.rand(896, 640, 3), np.random.rand(30, 2), color_prior=prior)
    assert np.allclose(a.colors, prior[:, :3])


def test_shipped_tiny_weights():
    """The embedded default: <= 25 MB, the tiny preset's config, loads strictly, reads the prior."""
    from idol_core.model.inference import DEFAULT_WEIGHTS, load_model, predict_attributes
    path = DEFAULT_WEIGHTS["tiny"]
    assert path.stat().st_size <= 25 * 2**20
    net = load_model("tiny")
    assert net.config == C.tiny_config()
    uv = np.random.default_rng(0).random((50, 2))
    prior = np.concatenate([np.full((50, 3), 0.5), np.ones((50, 1))], 1)
    a = predict_attributes("tiny", np.ones((896, 640, 3)) * 0.5, uv, color_prior=prior)
    assert a.model_name == "tiny" and np.isfinite(a.colors).all() and np.abs(a.radius).max() <= 1


def test_checkpoints_without_later_config_keys_load(tmp_path, shaped_cfg):
    """A config written before `color_prior` existed reads as color_prior=False; others stay strict."""
    d = shaped_cfg.to_dict()
    del d["color_prior"], d["color_prior_hidden"]
    assert C.ModelConfig.from_dict(d) == shaped_cfg
    del d["heads"]
    with pytest.raises(C.ConfigError, match="missing"):
        C.ModelConfig.from_dict(d)

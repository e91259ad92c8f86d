"""A positional-prior initialisation for training the network FROM SCRATCH on a small budget
(not in the paper, whose encoder is a pretrained Sapiens and whose run is 80k GPU steps).

Problem it addresses: at a random init every UV query attends almost uniformly to the image
slots, so it receives the image's global mean (mostly white background); the decoder's
InstanceNorms remove such spatially constant signals, and a from-scratch tiny network then
learns the population-mean avatar for hundreds of steps before any UV token finds "its" part
of the image.

What it sets (all ordinary learnable parameters; training changes them freely afterwards):
- a smooth positional code (Gaussian bumps on a grid of anchors over the image token grid) as
  the encoder's position embedding (stored grid chosen so that its bicubic resize to the
  run-time grid gives the code at the token centres);
- each UV query's position embedding = the same code at the image position where that UV
  cell's body surface appears in the front view of the dataset's mean pose (the back of the
  body maps onto the front, as the baseline's colour fill does), plus its UV-grid sin-cos;
- the first transformer block's query/key projections read those codes (channel layout in
  `positional_prior_init`), so each UV query starts by attending to the image tokens around
  its own location.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..body.model import BodyModelData
from ..body.sampling import SurfaceSamples
from ..model.network import IdolNet
from ..render import Camera


def bump_code(pos: torch.Tensor, grid_hw: tuple[int, int], dim: int, sharp: float = 0.9) -> torch.Tensor:
    """pos [M, 2] (row, col) in token-index units of a grid_hw token grid -> [M, dim] code:
    Gaussian bumps on an anchor grid (as square as dim allows) spanning the token grid."""
    gh, gw = grid_hw
    ah = max(1, int(round(math.sqrt(dim * gh / gw))))
    aw = max(1, dim // ah)
    ar = torch.linspace(0, gh - 1, ah, dtype=torch.float64)
    ac = torch.linspace(0, gw - 1, aw, dtype=torch.float64)
    anchors = torch.stack(torch.meshgrid(ar, ac, indexing="ij"), -1).reshape(-1, 2)  # [ah*aw, 2]
    sigma = sharp * max((gh - 1) / max(ah - 1, 1), (gw - 1) / max(aw - 1, 1))
    d2 = (pos.double()[:, None] - anchors[None]).square().sum(-1)
    code = torch.exp(-d2 / (2 * sigma * sigma))
    out = torch.zeros(pos.shape[0], dim, dtype=torch.float64)
    out[:, : code.shape[1]] = code
    out = out - out.mean(1, keepdim=True)
    return (out / out.std(1, keepdim=True).clamp_min(1e-9)).float()


def uv_cell_image_positions(net: IdolNet, uv: np.ndarray, points_posed: np.ndarray, camera: Camera,
                            image_hw: tuple[int, int]) -> torch.Tensor:
    """[H_uv*W_uv, 2] (row, col) in encoder-token units of each UV cell's surface in the view."""
    cfg = net.config
    uh, uw = cfg.transformer.uv_grid
    gh, gw = cfg.encoder.grid
    k, m = camera.K.double().numpy(), camera.world_to_camera.double().numpy()
    c = points_posed @ m[:3, :3].T + m[:3, 3]
    x = k[0, 0] * c[:, 0] / c[:, 2] + k[0, 2]
    y = k[1, 1] * c[:, 1] / c[:, 2] + k[1, 2]
    h, w = image_hw
    rc = np.stack([y / h * gh - 0.5, x / w * gw - 0.5], -1)  # token-index coordinates
    row = np.clip(((1 - uv[:, 1]) * uh).astype(int), 0, uh - 1) if cfg.heads.v_axis_up else \
        np.clip((uv[:, 1] * uh).astype(int), 0, uh - 1)
    col = np.clip((uv[:, 0] * uw).astype(int), 0, uw - 1)
    cell = row * uw + col
    sums = np.zeros((uh * uw, 2))
    counts = np.bincount(cell, minlength=uh * uw).astype(float)
    np.add.at(sums, cell, rc)
    filled = counts > 0
    pos = np.zeros((uh * uw, 2))
    pos[filled] = sums[filled] / counts[filled, None]
    if (~filled).any() and filled.any():  # empty cells: the nearest filled cell's position
        ij = np.stack(np.divmod(np.arange(uh * uw), uw), -1)
        d = ((ij[~filled, None] - ij[None, filled]) ** 2).sum(-1)
        pos[~filled] = pos[filled][d.argmin(1)]
    return torch.as_tensor(pos, dtype=torch.float32)


def positional_prior_init(net: IdolNet, body: BodyModelData, samples: SurfaceSamples, mean_pose: np.ndarray,
                          camera: Camera, image_hw: tuple[int, int], pos_scale: float = 2.0,
                          temperature: float = 1.0) -> IdolNet:
    """Set the parameters described in the module docstring (in place; returns net).
    mean_pose [J, 3] (e.g. the training set's mean), camera: the input (front) view of image_hw.

    Channel layout (D = head width, at most a third of the widths): encoder channels [0, D) and,
    through an identity block of the first injection layer, transformer channels [0, D) of the
    image slots carry the image-position code; UV queries carry the code of their image position
    in channels [D, 2D) and their UV-grid sin-cos in [2D, 3D) (zero in [0, D)); block 0's query
    projection reads [D, 2D), its key projection [0, D), identically in every head, so UV queries
    look for image slots at their position (UV keys are ~0: no UV-to-UV preference)."""
    from ..model.blocks import sincos_2d
    from .forward import GaussianTemplate, deform_gaussians

    cfg = net.config
    gh, gw = cfg.encoder.grid
    enc_c, c = cfg.encoder.width, cfg.transformer.width
    heads = cfg.transformer.num_heads
    hd = c // heads
    d = min(hd, c // 3, enc_c // 3)
    d -= d % 4
    tmpl = GaussianTemplate(body, len(samples), samples=samples)
    with torch.no_grad():
        pts = tmpl.points[None]
        w = tmpl.skinning_weights(pts)
        betas = torch.zeros(1, body.num_betas)
        posed, _ = deform_gaussians(tmpl.body, pts, tmpl.frames[None], w, tmpl.host_vertices, betas,
                                    torch.as_tensor(mean_pose, dtype=torch.float32)[None])
        cell_pos = uv_cell_image_positions(net, samples.uv, posed[0].double().numpy(), camera, image_hw)
        # encoder position embedding: stored grid -> bicubic -> run-time grid (align_corners=False)
        sh, sw = cfg.encoder.pos_embed_grid
        rr = (torch.arange(sh, dtype=torch.float64) + 0.5) * gh / sh - 0.5
        cc = (torch.arange(sw, dtype=torch.float64) + 0.5) * gw / sw - 0.5
        stored = torch.stack(torch.meshgrid(rr, cc, indexing="ij"), -1).reshape(-1, 2)
        enc = net.encoder
        extra = enc.num_extra
        enc.pos_embed[0, extra:, :d] = pos_scale * bump_code(stored, (gh, gw), d).to(enc.pos_embed.dtype)
        # image slots of block 0: encoder channels [0, d) copied into transformer channels [0, d)
        t = net.transformer
        inj = t.inject[0]
        inj.weight[:d] = 0
        inj.weight[:d, :d] = torch.eye(d, dtype=inj.weight.dtype)
        inj.bias[:d] = 0
        # UV queries: [0, d) zero, [d, 2d) code of their image position, [2d, 3d) UV sin-cos, rest zero
        pe = torch.zeros_like(t.uv_pos_embed[0])
        pe[:, d:2 * d] = pos_scale * bump_code(cell_pos, (gh, gw), d)
        pe[:, 2 * d:3 * d] = sincos_2d(d, cfg.transformer.uv_grid)
        t.uv_pos_embed[0] = pe
        t.mask_token.zero_()
        # block 0: every head's query reads [d, 2d), its key reads [0, d)
        qkv = t.blocks[0].attn.qkv
        qkv.weight[:2 * c] = 0
        eye = torch.eye(d, dtype=qkv.weight.dtype) * temperature
        for h in range(heads):
            qkv.weight[h * hd:h * hd + d, d:2 * d] = eye
            qkv.weight[c + h * hd:c + h * hd + d, :d] = eye
        if qkv.bias is not None:
            qkv.bias[:2 * c] = 0
    return net


def attention_to_image(net: IdolNet, image: torch.Tensor) -> torch.Tensor:
    """Diagnostic: block 0 attention of the UV queries over the image slots, averaged over heads
    -> [H_uv*W_uv, N_img] (rows sum to <= 1: the rest goes to UV tokens)."""
    cfg = net.config
    with torch.no_grad():
        feats = net.encode(image)
        t = net.transformer
        b, n_img, _ = feats[0].shape
        q = (t.mask_token + t.uv_pos_embed).expand(b, -1, -1)
        x = torch.cat([t.inject[0](feats[0]), q], 1)
        blk = t.blocks[0]
        h = blk.norm1(x)
        qkv = blk.attn.qkv(h).reshape(b, x.shape[1], 3, cfg.transformer.num_heads, -1).permute(2, 0, 3, 1, 4)
        att = torch.softmax(qkv[0] @ qkv[1].transpose(-1, -2) / math.sqrt(qkv.shape[-1]), -1)  # [B, h, N, N]
        return att[0].mean(0)[n_img:, :n_img]

"""The differentiable training forward (IDOL-FACTS "Network as implemented" post-processing,
"Skinning" chain, "Rendering"):

  ref image [B,3,H,W] (+ the colour prior [B,N,4] for color_prior networks: ColorPriors)
  -> IdolNet -> UV maps -> attributes at N fixed UV samples
  -> canonical Gaussians: template point + offset (hand offsets clamped to 2 cm),
     rotation = surface frame * Rodrigues(rotation_aa), opacity 1
  -> shape + pose deformation with the subject's betas / pose / translation (host-face mean of
     the shape offsets, forward LBS with weights looked up at the canonical position; the
     Gaussian rotation is pre-multiplied by the blended joint rotation)
  -> scale = (radius + 1) * sqrt(mean sq. distance to the 3 nearest neighbours), measured on
     the deformed points, detached
  -> render the supervising views (white background, antialiasing on).

The canonical pose is the zero-shape T-pose, so the chain's "inverse LBS of the canonical
pose" is the identity; the free body has no pose correctives (SMPL-X files do: added here).
Everything is torch; the constants (template points, surface frames, hand mask, host faces)
come from idol_core.body / avatar.build once, at construction.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch
import torch.nn as nn
from torch import Tensor

from ..avatar.build import HAND_OFFSET_CLAMP, hand_points, surface_frames
from ..body import joints as J
from ..body.lbs import skin_points, transform_chain
from ..body.model import BodyModel, BodyModelData
from ..body.sampling import SurfaceSamples, sample_surface_by_uv
from ..model.heads import GaussianAttributes
from ..model.postprocess import knn_scale
from ..render import Camera, GaussianSet, render
from ..rotations import axis_angle_to_matrix, axis_angle_to_quat, matrix_to_quat, quat_multiply
from ..skinning import WeightVolume, build_weight_volume, compute_skinning_weights, template_weight_faces

WHITE = (1.0, 1.0, 1.0)
_VOLUMES: dict[tuple, WeightVolume] = {}


def cached_weight_volume(body: BodyModelData) -> WeightVolume:
    """build_weight_volume(template, weights) once per body (it takes seconds)."""
    key = (body.name, body.num_vertices, float(np.asarray(body.v_template).sum()), float(np.asarray(body.lbs_weights).sum()))
    if key not in _VOLUMES:
        _VOLUMES[key] = build_weight_volume(body.v_template, body.lbs_weights)
    return _VOLUMES[key]


@dataclass
class SubjectBatch:
    """B subjects, V supervising views each (all at one render resolution)."""

    image: Tensor  # [B, 3, H_in, W_in] input (front) view in [0, 1], white background
    betas: Tensor  # [B, S]
    full_pose: Tensor  # [B, J, 3] axis-angle, SMPL-X joint order (hand mean included)
    transl: Tensor  # [B, 3]
    targets: Tensor  # [B, V, H, W, 3] supervising views in [0, 1]
    cameras: list[list[Camera]]  # B lists of V cameras (OpenCV, H x W)
    names: list[str]
    color_prior: Optional[Tensor] = None  # [B, N, 4] projected input-view RGB + visible (color_prior nets)
    layer: Optional[Tensor] = None  # [B, N, 3] canonical offsets onto each subject's clothing layer (ClothingLayers)

    def __len__(self) -> int:
        return self.image.shape[0]

    def to(self, device: torch.device | str) -> "SubjectBatch":
        t = lambda x: None if x is None else x.to(device)  # noqa: E731
        return SubjectBatch(t(self.image), t(self.betas), t(self.full_pose), t(self.transl), t(self.targets),
                            [[c.to(device) for c in cams] for cams in self.cameras], list(self.names),
                            t(self.color_prior), t(self.layer))

    def slice(self, i: int, j: int) -> "SubjectBatch":
        return SubjectBatch(self.image[i:j], self.betas[i:j], self.full_pose[i:j], self.transl[i:j],
                            self.targets[i:j], self.cameras[i:j], self.names[i:j],
                            None if self.color_prior is None else self.color_prior[i:j],
                            None if self.layer is None else self.layer[i:j])

    @staticmethod
    def cat(parts: Sequence["SubjectBatch"]) -> "SubjectBatch":
        c = lambda name: torch.cat([getattr(p, name) for p in parts])  # noqa: E731
        prior = c("color_prior") if all(p.color_prior is not None for p in parts) else None
        layer = c("layer") if all(p.layer is not None for p in parts) else None
        return SubjectBatch(c("image"), c("betas"), c("full_pose"), c("transl"), c("targets"),
                            [cams for p in parts for cams in p.cameras], [n for p in parts for n in p.names], prior,
                            layer)


@dataclass
class CanonicalGaussians:
    """A batch's canonical Gaussians inside the differentiable training chain. Not a GaussianSet:
    batched [B, N], no scales or opacities yet (scales come from knn on the POSED points), and it
    keeps the radius and the raw offsets the regulariser needs."""

    means: Tensor  # [B, N, 3] canonical (T-pose, zero shape) positions, offsets clamped
    quats: Tensor  # [B, N, 4] wxyz canonical orientation
    colors: Tensor  # [B, N, 3]
    radius: Tensor  # [B, N, 3] in [-1, 1]
    offsets: Tensor  # [B, N, 3] raw predicted offsets (the regulariser's input)


@dataclass
class ForwardOutput:
    images: Tensor  # [B, V, H, W, 3] renders (white background)
    alpha: Tensor  # [B, V, H, W]
    canonical: CanonicalGaussians
    posed_means: Tensor  # [B, N, 3]


def deform_gaussians(body: BodyModel, means: Tensor, quats: Tensor, weights: Tensor, host_vertices: Tensor,
                     betas: Tensor, full_pose: Tensor, transl: Optional[Tensor] = None) -> tuple[Tensor, Tensor]:
    """Batched, differentiable version of AvatarDeformer.forward (same chain, per-subject points).

    means [B, N, 3] canonical; quats [B, N, 4] wxyz; weights [B, N, J] or [N, J];
    host_vertices [N, 3] long; betas [B, S]; full_pose [B, J, 3]; transl [B, 3] or None.
    Returns posed means [B, N, 3] and unit quats [B, N, 4].
    """
    b = means.shape[0]
    assert means.shape[-1] == 3 and quats.shape == (*means.shape[:2], 4) and full_pose.shape == (b, J.NUM_JOINTS, 3)
    rest_v, rest_j = body.rest_shape(betas, None, batch=b)
    rot = axis_angle_to_matrix(full_pose.to(means.dtype))
    vertex_offsets = (rest_v - body.v_template) + body.pose_offsets(rot)  # [B, V, 3]
    points = means + vertex_offsets[:, host_vertices].mean(2)
    _, transforms = transform_chain(rot, rest_j, body.parents)
    if transl is not None:
        transforms = transforms.clone()
        transforms[..., :3, 3] += transl.to(transforms.dtype)[:, None]
    posed, blended = skin_points(points, weights, transforms)
    q = quat_multiply(matrix_to_quat(blended[..., :3, :3]), quats)
    return posed, q / q.norm(dim=-1, keepdim=True)


class GaussianTemplate(nn.Module):
    """The body + N fixed UV samples, as torch buffers; turns network attributes into posed,
    renderable Gaussians. `num_points` UV samples drawn with `seed` (sample_surface_by_uv)."""

    def __init__(self, body: BodyModelData, num_points: int, seed: int = 0,
                 samples: Optional[SurfaceSamples] = None, volume: Optional[WeightVolume] = None) -> None:
        super().__init__()
        self.data = body
        self.samples = samples if samples is not None else sample_surface_by_uv(body, num_points, seed)
        self.volume = volume if volume is not None else cached_weight_volume(body)
        self.template_faces = template_weight_faces(body)
        self.body = BodyModel(body)
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        s = self.samples
        self.register_buffer("uv", f32(s.uv))  # [N, 2]
        self.register_buffer("points", f32(s.points(body.v_template, body.faces)))  # [N, 3]
        self.register_buffer("frames", f32(surface_frames(body, s)))  # [N, 4]
        self.register_buffer("hand", torch.as_tensor(hand_points(body, s)))  # [N] bool
        self.register_buffer("host_vertices", torch.as_tensor(body.faces[s.face].astype(np.int64)))  # [N, 3]

    @property
    def num_points(self) -> int:
        return self.uv.shape[0]

    def canonical(self, attrs: GaussianAttributes, layer: Optional[Tensor] = None) -> CanonicalGaussians:
        """GaussianAttributes [B, N, *] (+ clothing-layer offsets [B, N, 3]) -> canonical Gaussians
        (the hands' total offsets clamped to 2 cm, as build_avatar)."""
        off = attrs.offsets
        total = off if layer is None else off + layer
        clamped = torch.where(self.hand[None, :, None], total.clamp(-HAND_OFFSET_CLAMP, HAND_OFFSET_CLAMP), total)
        means = self.points[None] + clamped
        q = quat_multiply(self.frames[None].expand(off.shape[0], -1, -1), axis_angle_to_quat(attrs.rotation_aa))
        return CanonicalGaussians(means=means, quats=q, colors=attrs.colors, radius=attrs.radius, offsets=off)

    def skinning_weights(self, means: Tensor) -> Tensor:
        """means [B, N, 3] canonical -> [B, N, J] (volume lookup; hand/face points: template weights)."""
        vol = WeightVolume(self.volume.weights.to(means.device), self.volume.bbox_min.to(means.device),
                           self.volume.bbox_max.to(means.device))
        return torch.stack([compute_skinning_weights(self.data, self.samples, m, vol, self.template_faces)
                            .to(means.device) for m in means])

    def pose(self, canon: CanonicalGaussians, betas: Tensor, full_pose: Tensor,
             transl: Optional[Tensor] = None) -> tuple[Tensor, Tensor, Tensor]:
        """-> posed means [B, N, 3], quats [B, N, 4], scales [B, N, 3] (knn on the posed points)."""
        w = self.skinning_weights(canon.means)
        posed, quats = deform_gaussians(self.body, canon.means, canon.quats, w, self.host_vertices,
                                        betas, full_pose, transl)
        return posed, quats, knn_scale(posed, canon.radius)


class ColorPriors:
    """Per-subject colour priors of the template's samples, from each record's input (front)
    view and its KNOWN parameters and camera (avatar.photo.photo_color_prior, the
    baseline's rule), computed once per subject."""

    def __init__(self, template: "GaussianTemplate") -> None:
        self.template, self.cache = template, {}

    def __call__(self, records) -> Tensor:
        """records (SubjectRecord) -> [B, N, 4]."""
        from ..avatar.photo import photo_color_prior
        from .records import known_fit

        for r in records:
            if r.name not in self.cache:
                fit = known_fit(r)
                t = self.template
                self.cache[r.name] = torch.from_numpy(
                    photo_color_prior(t.data, t.samples, fit, fit.crop.image, t.volume).prior)
        return torch.stack([self.cache[r.name] for r in records])


class ClothingLayers:
    """Per-subject canonical offsets [N, 3] of the template's samples onto each record's clothing
    layer (avatar.photo.layer_offsets: where the product's avatar puts its Gaussians), zeros
    for a record without one; computed once per subject."""

    def __init__(self, template: "GaussianTemplate") -> None:
        self.template, self.cache = template, {}

    def __call__(self, records) -> Tensor:
        """records (SubjectRecord) -> [B, N, 3]."""
        from ..avatar.photo import layer_offsets

        t = self.template
        for r in records:
            if r.name not in self.cache:
                off = layer_offsets(t.data, t.samples, r.clothing)
                self.cache[r.name] = torch.zeros(t.num_points, 3) if off is None else torch.as_tensor(off, dtype=torch.float32)
        return torch.stack([self.cache[r.name] for r in records])


def render_subjects(means: Tensor, quats: Tensor, scales: Tensor, colors: Tensor,
                    cameras: Sequence[Sequence[Camera]], background=WHITE, antialias: bool = True) -> tuple[Tensor, Tensor]:
    """Per subject b: Gaussians means/quats/scales/colors [B, N, *] seen by cameras[b] (V each)
    -> images [B, V, H, W, 3], alpha [B, V, H, W]. Opacity 1."""
    imgs, alphas = [], []
    for b, cams in enumerate(cameras):
        g = GaussianSet(means=means[b], quats=quats[b], scales=scales[b],
                        opacities=torch.ones_like(means[b][:, 0]), colors=colors[b])
        out = render(g, list(cams), background=background, antialias=antialias)
        imgs.append(out.image)
        alphas.append(out.alpha)
    return torch.stack(imgs), torch.stack(alphas)


def training_forward(net: nn.Module, template: GaussianTemplate, batch: SubjectBatch,
                     autocast_bf16: bool = False, antialias: bool = True) -> ForwardOutput:
    """The whole differentiable chain for one batch (see the module docstring)."""
    dev = batch.image.device
    with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast_bf16 and dev.type == "cuda"):
        attrs = net(batch.image, template.uv, color_prior=batch.color_prior).attributes
    attrs = GaussianAttributes(*(t.float() for t in (attrs.offsets, attrs.colors, attrs.radius, attrs.rotation_aa)))
    canon = template.canonical(attrs, batch.layer)
    posed, quats, scales = template.pose(canon, batch.betas, batch.full_pose, batch.transl)
    images, alpha = render_subjects(posed, quats, scales, canon.colors, batch.cameras, antialias=antialias)
    return ForwardOutput(images=images, alpha=alpha, canonical=canon, posed_means=posed)

"""The avatar-building rules from one photo and its body fit (a photo fit, fit/api.FitResult, or a
dataset's known fit, train/records.KnownFit; both are a body.params.BodyFit):

- `clothing_offsets`: the fit's clothing / hair layer as canonical offsets of the samples;
- `posed_surface`: the samples on the body posed as in the photo;
- `photo_color_prior`: the baseline's colour rule (avatar.baseline), also the network's prior;
- `baseline_avatar` / `network_avatar`: the two ways to an Avatar (the network's, by default,
  with the part-aware completion of what the photo does not see: `complete_unseen`,
  avatar/complete.py; the baseline keeps its mirrored fill);
- `posed_to_photo` / `canonical_shaped`: the avatar in the photo's pose / its own shape, T-pose.

pipeline/reconstruct.py runs them as a job; train/ uses them for the known fits of a dataset."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..body.model import BodyModelData
from ..body.params import BodyFit
from ..body.sampling import SurfaceSamples
from ..io.ply import PlyGaussians
from ..skinning import compute_skinning_weights
from .avatar import Avatar
from .baseline import baseline_colors
from .build import build_avatar
from .deform import AvatarDeformer

# Clothing offsets up to this are not clothing: the mask's blended edge band and the Gaussians'
# own overhang beyond the surface (a layer fitted to the mesh silhouette, unreduced, makes the
# avatar ~1 px fatter in every view: -2 dB on the held-out eval; docs/FIT.md).
CLOTHING_MARGIN = 0.02  # metres


def clothing_offsets(body: BodyModelData, samples: SurfaceSamples, fit: BodyFit) -> np.ndarray | None:
    """[N, 3] canonical offsets putting the samples on the fit's clothing layer (layer_offsets of
    fit.params.clothing). None when the fit has no layer."""
    return layer_offsets(body, samples, fit.params.clothing)


def layer_offsets(body: BodyModelData, samples: SurfaceSamples, clothing: np.ndarray | None) -> np.ndarray | None:
    """[N, 3] canonical offsets putting the samples on a clothing layer given as per-vertex
    offsets [V] (m, along the normals): less CLOTHING_MARGIN, interpolated at each sample's host
    face / barycentrics, along the template's (interpolated, unit) vertex normals. None without a
    layer."""
    from ..body.sampling import vertex_normals

    if clothing is None or len(clothing) != body.num_vertices:
        return None
    d = np.maximum(np.asarray(clothing, np.float64) - CLOTHING_MARGIN, 0.0)
    if not d.any():
        return None
    n = samples.interpolate(vertex_normals(body.v_template, body.faces), body.faces)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return samples.interpolate(d[:, None], body.faces) * n


def posed_surface(body: BodyModelData, samples: SurfaceSamples, fit: BodyFit) -> tuple[np.ndarray, np.ndarray]:
    """Sample points and their face normals [N, 3] on the body posed as in the photo (world)."""
    from ..body.params import body_vertices

    verts, _ = body_vertices(body, fit.params)
    tri = verts[body.faces[samples.face]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return samples.points(verts, body.faces), n


@dataclass(frozen=True)
class ColorPrior:
    """The photo's colour prior at N samples, and what computing it needed on the way."""

    prior: np.ndarray  # [N, 4] float32: projected photo RGB + visible 0/1
    weights: np.ndarray  # [N, J] template skinning weights at the samples on the clothing layer
    offsets: np.ndarray | None  # [N, 3] clothing_offsets (None: the fit has no layer)
    # several photos (avatar/multiview.py): how well the best photo sees each sample [N] and its
    # facing cosine there [N], for the completion (None: the one photo's, computed from the fit)
    confidence: np.ndarray | None = None
    facing: np.ndarray | None = None
    # [N] the reference (front) photo's share of each colour (None: all of it); where the other
    # photos give most of it the network's thin discs are thickened as for completed Gaussians
    reference_share: np.ndarray | None = None


def photo_color_prior(body: BodyModelData, samples: SurfaceSamples, fit: BodyFit, photo: np.ndarray, volume) -> ColorPrior:
    """The baseline's rule (avatar.baseline) for the N samples. The network's colour prior, too.
    The colours are projected from the body without the clothing layer (its rim would pick up
    the mask's blended edge pixels); the skinning weights are taken on the layer."""
    canonical = samples.points(body.v_template, body.faces)
    off = clothing_offsets(body, samples, fit)
    if off is not None:
        canonical = canonical + off
    weights = compute_skinning_weights(body, samples, torch.as_tensor(canonical, dtype=torch.float32), volume).numpy()
    posed, normals = posed_surface(body, samples, fit)
    colors, vis = baseline_colors(canonical, posed, normals, weights, photo, fit.mask, fit.intrinsics, fit.world_to_camera)
    return ColorPrior(np.concatenate([colors, vis[:, None]], 1).astype(np.float32), weights, off)


def baseline_avatar(body: BodyModelData, samples: SurfaceSamples, fit: BodyFit, photo: np.ndarray, volume) -> Avatar:
    """Gaussians on the fitted body (on its clothing layer) coloured by the photo's colour prior."""
    c = photo_color_prior(body, samples, fit, photo, volume)
    return build_avatar(body, samples, colors=c.prior[:, :3].astype(np.float64), betas=np.asarray(fit.params.betas),
                        offsets=c.offsets, weights=c.weights,
                        meta={"model": "baseline", "visible_fraction": float(c.prior[:, 3].mean())})


def complete_unseen(body: BodyModelData, samples: SurfaceSamples, fit: BodyFit, colors: np.ndarray, photo: np.ndarray, volume,
                    prior: ColorPrior | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """avatar/complete.py's completion of the colours [N, 3] of the Gaussians the photo does not
    see (or only at grazing angles / next to an occluder) -> (colours [N, 3], blend weight [N]
    (1: the given colour kept), info). The fill is made of the photo's colours where it sees well
    (the colour prior; computed when not given)."""
    from ..body.sampling import vertex_normals
    from .complete import complete_colors

    if prior is None:
        prior = photo_color_prior(body, samples, fit, photo, volume)
    canonical = samples.points(body.v_template, body.faces)
    if prior.offsets is not None:
        canonical = canonical + prior.offsets
    n = samples.interpolate(vertex_normals(body.v_template, body.faces), body.faces)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    posed, normals = posed_surface(body, samples, fit)
    rest_joints = np.asarray(body.j_regressor @ body.v_template)
    seen = None if prior.confidence is None else (prior.confidence, prior.facing)
    return complete_colors(colors, canonical, n, prior.weights, posed, normals, rest_joints, fit.intrinsics,
                           fit.world_to_camera, fit.mask, source_colors=prior.prior[:, :3], seen=seen)


def network_avatar(model, body: BodyModelData, samples: SurfaceSamples, fit: BodyFit, photo: np.ndarray, volume,
                   device: str = "cpu", complete: bool = True, prior: ColorPrior | None = None) -> Avatar:
    """The network path: model spec or IdolNet + the fit's crop (+ the colour prior from the
    photo when the network reads one) -> Avatar. complete: the network's colours of what the
    photo does not see are replaced by the part-aware completion (complete_unseen). prior: a
    colour prior made elsewhere (several photos: avatar/multiview.py), else the photo's."""
    import time

    from ..model.inference import load_model, predict_attributes  # the trained network path

    net = model if not isinstance(model, (str, Path)) else load_model(model, device)
    c = prior
    if net.config.color_prior or c is not None:
        c = c if c is not None else photo_color_prior(body, samples, fit, photo, volume)
        rgbv, off = (c.prior if net.config.color_prior else None), c.offsets
    else:
        rgbv, off = None, clothing_offsets(body, samples, fit)
    attrs = predict_attributes(net, fit.crop.image, samples.uv, device=device, color_prior=rgbv,
                               name=None if net is model else model)
    colors, radius, rot, meta = attrs.colors, attrs.radius, attrs.rotation_aa, {"model": attrs.model_name}
    if complete:
        from .complete import complete_geometry

        t = time.perf_counter()
        colors, blend, info = complete_unseen(body, samples, fit, colors, photo, volume, prior=c)
        radius, rot = complete_geometry(radius, rot, blend if c is None or c.reference_share is None
                                        else np.minimum(blend, c.reference_share))
        meta["completion"] = {**info, "seconds": round(time.perf_counter() - t, 3)}
    return build_avatar(body, samples, colors=colors, betas=np.asarray(fit.params.betas),
                        offsets=attrs.offsets if off is None else attrs.offsets + off, radius=radius,
                        rotation_aa=rot, volume=volume,
                        meta=meta)


def posed_to_photo(avatar: Avatar, deformer: AvatarDeformer, fit: BodyFit) -> PlyGaussians:
    """The avatar in the photo's pose (world frame of the photo camera). deformer: the avatar's."""
    with torch.no_grad():
        out = deformer(fit.params.pose_tensor(), transl=fit.params.transl_tensor())
    return out.arrays(0, appearance=avatar)


def canonical_shaped(avatar: Avatar, deformer: AvatarDeformer) -> PlyGaussians:
    """The avatar in its own shape, T-pose (the .ply users import). deformer: the avatar's."""
    with torch.no_grad():
        out = deformer(torch.zeros(1, 55, 3))
    return out.arrays(0, appearance=avatar)

"""`reconstruct`: photo -> fitted body -> canonical Gaussians -> Avatar, written atomically to
an output folder (avatar.npz, avatar.ply, smplx.json, crop.png, preview.png, report.json)."""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
import numpy as np
import torch

from ..avatar.avatar import Avatar, save_avatar
from ..avatar.baseline import baseline_colors
from ..avatar.build import build_avatar
from ..avatar.deform import AvatarDeformer
from ..avatar.preview import gaussians_from_arrays, render_views, sheet
from ..body import BodyModel, load_body
from ..body.model import BodyModelData
from ..body.sampling import SurfaceSamples, sample_surface_by_uv
from ..errors import IdolError
from ..io.atomic import atomic_dir, check_output_dir
from ..io.images import WORK_MEGAPIXELS, read_image, write_image
from ..io.ply import PlyGaussians, write_ply
from ..progress import Progress
from ..skinning import compute_skinning_weights, weight_volume_for

MODELS = ("baseline", "tiny", "paper")
# Clothing offsets up to this are not clothing: the mask's blended edge band and the Gaussians'
# own overhang beyond the surface (a layer fitted to the mesh silhouette, unreduced, makes the
# avatar ~1 px fatter in every view: -2 dB on the held-out eval; docs/FIT.md).
CLOTHING_MARGIN = 0.02  # metres
# What an output folder may hold to be replaced by a new result: this command's files and what
# `idol demo` adds next to them.
OUTPUT_NAMES = frozenset({"avatar.npz", "avatar.ply", "smplx.json", "crop.png", "preview.png", "report.json",
                          "animation", "scene.blend"})


@dataclass(frozen=True)
class ReconstructOptions:
    model: str = "tiny"  # tiny (the shipped network) | baseline | paper | path to a checkpoint
    body: str = "free"  # free | smplx
    smplx_dir: str | None = None
    device: str = "cpu"
    num_gaussians: int = 50_000
    refine_steps: int = 0
    seed: int = 0
    clothing: bool = True  # Gaussians on the fit's clothing / hair layer (fit/clothing.py) when it has one


@dataclass
class ReconstructResult:
    avatar: Avatar
    fit: object  # idol_core.fit.api.FitResult
    files: dict[str, str]
    timings: dict[str, float]


def _clothing(fit) -> np.ndarray | None:
    """The fit's clothing / hair offsets [V] (metres along the vertex normals), if it has them."""
    d = getattr(fit, "clothing", None)
    if isinstance(d, dict):  # a loaded fit JSON
        d = d.get("vertex_offsets")
    return None if d is None else np.asarray(d, np.float64)


def clothing_offsets(body: BodyModelData, samples: SurfaceSamples, fit) -> np.ndarray | None:
    """[N, 3] canonical offsets putting the samples on the fit's clothing layer: the per-vertex
    offsets less CLOTHING_MARGIN, interpolated at each sample's host face / barycentrics, along the
    template's (interpolated, unit) vertex normals. None when the fit has no layer."""
    from ..body.sampling import vertex_normals

    d = _clothing(fit)
    if d is None or len(d) != body.num_vertices:
        return None
    d = np.maximum(d - CLOTHING_MARGIN, 0.0)
    if not d.any():
        return None
    n = samples.interpolate(vertex_normals(body.v_template, body.faces), body.faces)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return samples.interpolate(d[:, None], body.faces) * n


def _posed_surface(body: BodyModelData, samples: SurfaceSamples, fit) -> tuple[np.ndarray, np.ndarray]:
    """Sample points and their face normals [N, 3] on the body posed as in the photo (world)."""
    from ..fit.api import body_vertices

    verts, _ = body_vertices(body, fit.params)
    tri = verts[body.faces[samples.face]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return samples.points(verts, body.faces), n


def photo_color_prior(body: BodyModelData, samples: SurfaceSamples, fit, photo: np.ndarray, volume
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The baseline's rule (avatar.baseline) for the N samples -> (prior [N, 4] = projected photo
    RGB + visible 0/1, template skinning weights [N, J]). The network's colour prior, too.
    The colours are projected from the body without the clothing layer (its rim would pick up
    the mask's blended edge pixels); the skinning weights are taken on the layer."""
    canonical = samples.points(body.v_template, body.faces)
    off = clothing_offsets(body, samples, fit)
    if off is not None:
        canonical = canonical + off
    weights = compute_skinning_weights(body, samples, torch.as_tensor(canonical, dtype=torch.float32), volume).numpy()
    posed, normals = _posed_surface(body, samples, fit)
    colors, vis = baseline_colors(canonical, posed, normals, weights, photo, fit.mask, fit.intrinsics, fit.world_to_camera)
    return np.concatenate([colors, vis[:, None]], 1).astype(np.float32), weights


def _baseline_avatar(body, samples, fit, photo, volume) -> Avatar:
    prior, weights = photo_color_prior(body, samples, fit, photo, volume)
    return build_avatar(body, samples, colors=prior[:, :3].astype(np.float64), betas=np.asarray(fit.params["betas"]),
                        offsets=clothing_offsets(body, samples, fit), weights=weights,
                        meta={"model": "baseline", "visible_fraction": float(prior[:, 3].mean())})


def network_avatar(model, body, samples, fit, photo, volume, device: str = "cpu") -> Avatar:
    """The network path: model spec or IdolNet + the fit's crop (+ the colour prior from the
    photo when the network reads one) -> Avatar."""
    from ..model.inference import load_model, predict_attributes  # the trained network path

    net = model if not isinstance(model, (str, Path)) else load_model(model, device)
    prior = photo_color_prior(body, samples, fit, photo, volume)[0] if net.config.color_prior else None
    attrs = predict_attributes(net, fit.crop.image, samples.uv, device=device, color_prior=prior,
                               name=None if net is model else model)
    off = clothing_offsets(body, samples, fit)
    return build_avatar(body, samples, colors=attrs.colors, betas=np.asarray(fit.params["betas"]),
                        offsets=attrs.offsets if off is None else attrs.offsets + off, radius=attrs.radius,
                        rotation_aa=attrs.rotation_aa, volume=volume,
                        meta={"model": attrs.model_name})


def posed_to_photo(avatar: Avatar, body: BodyModelData, fit) -> PlyGaussians:
    """The avatar in the photo's pose (world frame of the photo camera)."""
    from ..fit.api import full_pose_from_params

    d = AvatarDeformer(avatar, BodyModel(body))
    with torch.no_grad():
        out = d(full_pose_from_params(fit.params), transl=torch.as_tensor(np.asarray(fit.params["trans"], np.float32))[None])
    return PlyGaussians(means=out.means[0].numpy(), quats=out.quats[0].numpy(), scales=avatar.scales,
                        opacities=avatar.opacities, colors=avatar.colors)


def canonical_shaped(avatar: Avatar, body: BodyModelData) -> PlyGaussians:
    """The avatar in its own shape, T-pose (the .ply users import)."""
    d = AvatarDeformer(avatar, BodyModel(body))
    with torch.no_grad():
        out = d(torch.zeros(1, 55, 3))
    return PlyGaussians(means=out.means[0].numpy(), quats=out.quats[0].numpy(), scales=avatar.scales,
                        opacities=avatar.opacities, colors=avatar.colors)


def reconstruct(image_path: str | Path, out_dir: str | Path, options: ReconstructOptions = ReconstructOptions(),
                progress: Progress | None = None) -> ReconstructResult:
    """Runs the whole job. Nothing is written to out_dir unless every stage succeeds."""
    from ..fit.api import fit_image, save_fit_json

    say = progress or (lambda stage, frac: None)
    if options.model not in MODELS and not Path(options.model).is_file():
        raise IdolError(f"--model must be one of {', '.join(MODELS)} or a checkpoint file; got {options.model!r}")
    if options.num_gaussians < 1000 or options.num_gaussians > 2_000_000:
        raise IdolError(f"number of Gaussians must be in [1000, 2000000], got {options.num_gaussians}")
    if options.refine_steps < 0 or options.seed < 0:
        raise IdolError(f"refine steps and seed must be >= 0, got {options.refine_steps} and {options.seed}")
    from ..argtypes import check_device

    check_device(options.device)
    # The output folder is checked before the work (and again when the result is switched in).
    check_output_dir(out_dir, OUTPUT_NAMES.__contains__, need_bytes=(4 << 20) + 160 * options.num_gaussians)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def stage(name: str, frac: float) -> None:
        nonlocal t0
        now = time.perf_counter()
        say(name, frac)
        t0 = now

    def timed(key: str, fn, *a, **kw):
        t = time.perf_counter()
        r = fn(*a, **kw)
        timings[key] = round(time.perf_counter() - t, 3)
        return r

    stage("reading photo", 0.0)
    image = timed("read", read_image, image_path, work_mp=WORK_MEGAPIXELS)
    body = timed("body", load_body, options.body, options.smplx_dir)
    stage("fitting body to photo", 0.05)
    fit = timed("fit", fit_image, image, body, clothing=options.clothing)
    stage("placing Gaussians", 0.45)
    samples = timed("sample", sample_surface_by_uv, body, options.num_gaussians, options.seed)
    volume = timed("weight_volume", weight_volume_for, body)
    stage(f"predicting Gaussians ({options.model})", 0.55)
    if options.model == "baseline":
        avatar = timed("model", _baseline_avatar, body, samples, fit, image.rgb, volume)
    else:
        avatar = timed("model", network_avatar, options.model, body, samples, fit, image.rgb, volume, options.device)
    if options.refine_steps > 0:
        from .refine import refine_avatar

        stage(f"refining against the photo ({options.refine_steps} steps)", 0.7)
        avatar = timed("refine", refine_avatar, avatar, body, fit, image.rgb, options.refine_steps)
    avatar.meta.update({"source_image": Path(image_path).name, "num_gaussians": avatar.num_gaussians,
                        "options": asdict(options)})
    stage("writing files", 0.85)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, OUTPUT_NAMES.__contains__) as tmp:  # the old result or the new one, never a mix
        save_avatar(tmp / "avatar.npz", avatar)
        write_ply(tmp / "avatar.ply", timed("ply", canonical_shaped, avatar, body))
        save_fit_json(fit, tmp / "smplx.json")
        write_image(tmp / "crop.png", fit.crop.image)
        posed = posed_to_photo(avatar, body, fit)
        g = gaussians_from_arrays(posed.means, posed.quats, posed.scales, posed.opacities, posed.colors)
        views = timed("preview", render_views, g, ("front", "left", "back"))
        write_image(tmp / "preview.png", sheet([fit.crop.image, *views]))
        timings["total"] = round(sum(v for k, v in timings.items()), 3)
        report = {"model": avatar.meta.get("model"), "body": body.name, "num_gaussians": avatar.num_gaussians,
                  "seconds": timings, "fit": {"warnings": fit.warnings, "metrics": fit.metrics,
                                              "upper_body_only": fit.upper_body_only}}
        (tmp / "report.json").write_text(json.dumps(report, indent=2))
        files = {f.name: str(out_dir / f.name) for f in sorted(tmp.iterdir())}
    stage("done", 1.0)
    return ReconstructResult(avatar=avatar, fit=fit, files=files, timings=timings)

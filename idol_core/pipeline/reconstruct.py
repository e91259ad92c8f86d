"""`reconstruct`: photo -> fitted body -> canonical Gaussians -> Avatar, written atomically to
an output folder (avatar.npz, avatar.ply, smplx.json, crop.png, preview.png, report.json).
The job only: the avatar-building rules it runs are avatar/photo.py's (and avatar/refine.py)."""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..avatar.avatar import Avatar, save_avatar
from ..avatar.deform import AvatarDeformer
from ..avatar.photo import baseline_avatar, canonical_shaped, network_avatar, posed_to_photo
from ..avatar.preview import render_views, sheet
from ..body import BodyModel, load_body
from ..body.model import BodyModelData
from ..body.sampling import sample_surface_by_uv
from ..errors import IdolError
from ..io.atomic import atomic_dir, check_output_dir
from ..io.images import WORK_MEGAPIXELS, read_image, write_image
from ..io.ply import write_ply
from ..progress import Progress
from ..render import GaussianSet
from ..skinning import weight_volume_for

if TYPE_CHECKING:
    from ..fit.api import FitResult

MODELS = ("baseline", "tiny", "paper")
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
    completion: bool = True  # network models: part-aware colours where the photo does not see (avatar/complete.py)
    fit_threads: int | None = None  # torch threads for the fit's steps (fit_image's threads); None: left alone


@dataclass
class ReconstructResult:
    avatar: Avatar
    fit: "FitResult"
    body: BodyModelData  # the body the avatar was made for (callers need not load it again)
    files: dict[str, str]
    timings: dict[str, float]
    extra_fits: list = field(default_factory=list)  # FitResult per extra photo (fit/multi.py), in order
    extra_names: list[str] = field(default_factory=list)


def reconstruct(image_path: str | Path, out_dir: str | Path, options: ReconstructOptions = ReconstructOptions(),
                progress: Progress | None = None, extras: Sequence[str | Path] = ()) -> ReconstructResult:
    """Runs the whole job. Nothing is written to out_dir unless every stage succeeds. extras:
    more photos of the same person (the back, any views; fit/multi.py, avatar/multiview.py): the
    photo at image_path stays the reference (the avatar's pose and camera)."""
    from ..fit.api import fit_image, save_fit_json

    say = progress or (lambda stage, frac: None)
    if options.model not in MODELS and not Path(options.model).is_file():
        raise IdolError(f"--model must be one of {', '.join(MODELS)} or a checkpoint file; got {options.model!r}")
    if options.num_gaussians < 1000 or options.num_gaussians > 2_000_000:
        raise IdolError(f"number of Gaussians must be in [1000, 2000000], got {options.num_gaussians}")
    if options.refine_steps < 0 or options.seed < 0:
        raise IdolError(f"refine steps and seed must be >= 0, got {options.refine_steps} and {options.seed}")
    from ..limits import MAX_EXTRA_PHOTOS, LimitError

    if len(extras) > MAX_EXTRA_PHOTOS:
        raise LimitError(f"at most {MAX_EXTRA_PHOTOS} extra photos (MAX_EXTRA_PHOTOS), got {len(extras)}")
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
    photo_fits = None
    if extras:
        from ..fit.multi import fit_images

        stage(f"fitting the body to {1 + len(extras)} photos", 0.05)
        span = lambda name, frac: say(name, 0.05 + 0.4 * frac)  # noqa: E731
        photo_fits = timed("fit", fit_images, image, list(extras), body, clothing=options.clothing, progress=span,
                           threads=options.fit_threads)
        fit = photo_fits.front
    else:
        stage("fitting body to photo", 0.05)
        fit = timed("fit", fit_image, image, body, clothing=options.clothing, threads=options.fit_threads)
    stage("placing Gaussians", 0.45)
    samples = timed("sample", sample_surface_by_uv, body, options.num_gaussians, options.seed)
    volume = timed("weight_volume", weight_volume_for, body)
    stage(f"predicting Gaussians ({options.model})", 0.55)
    if photo_fits is not None:
        from ..avatar.multiview import multi_baseline_avatar, multi_network_avatar

        photos = [im.rgb for im in photo_fits.images]
        if options.model == "baseline":
            avatar = timed("model", multi_baseline_avatar, body, samples, photo_fits.fits, photos, volume)
        else:
            avatar = timed("model", multi_network_avatar, options.model, body, samples, photo_fits.fits, photos,
                           volume, options.device, complete=options.completion)
    elif options.model == "baseline":
        avatar = timed("model", baseline_avatar, body, samples, fit, image.rgb, volume)
    else:
        avatar = timed("model", network_avatar, options.model, body, samples, fit, image.rgb, volume, options.device,
                       complete=options.completion)
    if "completion" in avatar.meta:
        timings["completion"] = avatar.meta["completion"]["seconds"]  # part of "model"
    if options.refine_steps > 0:
        from ..avatar.refine import refine_avatar

        stage(f"refining against the photo ({options.refine_steps} steps)", 0.7)
        avatar = timed("refine", refine_avatar, avatar, body, fit, image.rgb, options.refine_steps)
    from ..avatar.sources import photo_record

    sources = [photo_record(image_path, "front")] + [photo_record(x, "extra") for x in extras]
    avatar.meta.update({"source_image": Path(image_path).name, "source_photos": sources,
                        "num_gaussians": avatar.num_gaussians, "options": asdict(options)})
    stage("writing files", 0.85)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, OUTPUT_NAMES.__contains__) as tmp:  # the old result or the new one, never a mix
        save_avatar(tmp / "avatar.npz", avatar)
        deformer = AvatarDeformer(avatar, BodyModel(body))  # one for the .ply and the preview
        write_ply(tmp / "avatar.ply", timed("ply", canonical_shaped, avatar, deformer))
        save_fit_json(fit, tmp / "smplx.json")
        write_image(tmp / "crop.png", fit.crop.image)
        posed = posed_to_photo(avatar, deformer, fit)
        views = timed("preview", render_views, GaussianSet.from_arrays(posed), ("front", "left", "back"))
        extra_crops = []  # the extra photos, framed as the front's crop, after the renders
        if photo_fits is not None:
            from ..fit.framing import frame_person

            extra_crops = [frame_person(im.rgb, f.mask).image for im, f in zip(photo_fits.images[1:], photo_fits.extras)]
        write_image(tmp / "preview.png", sheet([fit.crop.image, *views, *extra_crops]))
        timings["total"] = round(sum(v for k, v in timings.items() if k != "completion"), 3)  # completion: inside model
        report = {"model": avatar.meta.get("model"), "body": body.name, "num_gaussians": avatar.num_gaussians,
                  "seconds": timings, "fit": {"warnings": fit.warnings, "metrics": fit.metrics,
                                              "upper_body_only": fit.upper_body_only},
                  "source_photos": sources}
        if photo_fits is not None:  # per photo (front first): its fit, colour share and seconds per stage
            mv = avatar.meta.get("multiview", {})
            n = len(photo_fits.fits)
            shares, colour_s = mv.get("photo_shares", [None] * n), mv.get("colour_seconds", [None] * n)
            report["photos"] = [{"name": name, "role": "front" if i == 0 else "extra",
                                 "seconds": {**tm, "colour": colour_s[i]}, "colour_share": shares[i],
                                 "warnings": f.warnings, "metrics": f.metrics}
                                for i, (name, tm, f) in enumerate(zip(photo_fits.names, photo_fits.timings, photo_fits.fits))]
            report["same_person"] = {k: v for k, v in photo_fits.metrics.items() if k.endswith("ratio")}
        (tmp / "report.json").write_text(json.dumps(report, indent=2))
        files = {f.name: str(out_dir / f.name) for f in sorted(tmp.iterdir())}
    stage("done", 1.0)
    return ReconstructResult(avatar=avatar, fit=fit, body=body, files=files, timings=timings,
                             extra_fits=list(photo_fits.extras) if photo_fits else [],
                             extra_names=list(photo_fits.names[1:]) if photo_fits else [])


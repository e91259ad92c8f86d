"""Evaluation as in the paper: the front view goes in, the other views are scored (MSE, PSNR,
SSIM, LPIPS-VGG) on the test split; all models of one call see the same subjects and views.

Models (`--model`, repeatable): "baseline" (template + projected photo colours, the reconstruct
pipeline's rule, avatar.photo.baseline_avatar, with the dataset's KNOWN SMPL-X parameters and front camera instead
of a fit, so the comparison is about appearance), "untrained" (the tiny network at its seeded
initialisation), "tiny" / "paper" / a checkpoint path (idol_core.model.inference), with the
reconstruct default's part-aware completion of the unseen side (avatar/complete.py); "<model>:raw"
is that network without it (`idol reconstruct --no-completion`). Every model goes the product
route: attributes -> build_avatar -> AvatarDeformer -> render (white).
`refine_steps` > 0 adds "<model>+refine" rows (avatar/refine.py on the input view).

Writes OUT/metrics.json and OUT/grid.png (per subject: ground truth row = input + views; one row
per model = its render of the input view + the same views).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from ..avatar.avatar import Avatar
from ..avatar.build import build_avatar
from ..avatar.deform import AvatarDeformer
from ..avatar.photo import baseline_avatar, network_avatar, posed_to_photo
from ..body.model import BodyModel, BodyModelData
from ..body.params import BodyFit
from ..body.sampling import sample_surface_by_uv
from ..io.atomic import write_text_atomic
from ..render import Camera, GaussianSet, render
from .losses import image_metrics, mean
from .plots import grid_image, label_grid
from .fitted import (FIT_ALIGNS, FIT_LENSES, FIT_SOURCES, cameras_in_fit_world, estimated_fit,  # noqa: F401 (re-exported)
                     fit_camera)
from .records import KnownFit, SubjectRecord, known_fit, params_from_record, person_mask  # noqa: F401 (re-exported)

GRID_VIEWS_DEG = (45, 90, 180, 270)


def untrained_network(seed: int = 0, preset: str = "tiny"):
    from ..model import IdolNet, get_preset

    torch.manual_seed(seed)
    return IdolNet(get_preset(preset)).eval()


def make_avatar(spec, body: BodyModelData, samples, volume, fit: BodyFit, photo: np.ndarray, device: str = "cpu",
                complete: bool = True) -> Avatar:
    """One model's avatar for one subject from its input view `photo` [H, W, 3] and its fit
    (spec: "baseline" | "baseline:radius=R" | an IdolNet | a model spec). "baseline:radius=R" is
    a diagnostic: the baseline's colours on Gaussians of scale (R + 1) * knn instead of 1 * knn
    (how much of a gap is only sharpness)."""
    if isinstance(spec, str) and spec.startswith("baseline"):
        av = baseline_avatar(body, samples, fit, photo, volume)
        if spec.startswith("baseline:radius="):
            r = float(spec.split("=", 1)[1])
            av = build_avatar(body, samples, colors=av.colors, betas=av.betas, radius=np.full((len(samples), 3), r),
                              volume=volume, meta={**av.meta, "model": spec})
        return av
    return network_avatar(spec, body, samples, fit, photo, volume, device, complete=complete)


def render_avatar(avatar: Avatar, body: BodyModelData, fit: BodyFit, cameras: Sequence[Camera]) -> torch.Tensor:
    """The avatar in the subject's pose, seen by `cameras` -> [V, H, W, 3] (white background)."""
    p = posed_to_photo(avatar, AvatarDeformer(avatar, BodyModel(body)), fit)
    g = GaussianSet.from_arrays(p)
    with torch.no_grad():
        return render(g, list(cameras), antialias=True).image.clamp(0, 1)


def _views(rec: SubjectRecord, views: Optional[Sequence[int]]) -> list[int]:
    if views is None:
        return [v for v in range(rec.num_views) if v != rec.front_view]
    return [v for v in views if v != rec.front_view and 0 <= v < rec.num_views]


def _azimuth(rec: SubjectRecord, v: int) -> float:
    return 360.0 * ((v - rec.front_view) % rec.num_views) / rec.num_views


def evaluate(records: Sequence[SubjectRecord], models: Sequence[str], out_dir, body: BodyModelData,
             views: Optional[Sequence[int]] = None, refine_steps: int = 0, refine_models: Optional[Sequence[str]] = None,
             num_gaussians: int = 50_000, seed: int = 0, with_lpips: bool = True, grid_subjects: int = 3,
             device: str = "cpu", fit_source: str = "known", fit_align: str = "rays", fit_lens: str = "estimated",
             log=print) -> dict:
    """Score `models` on `records`; write metrics.json + grid.png into out_dir. Returns the metrics.
    fit_source: "known" (the dataset's body and cameras) or "estimated" (the photo fit of the input
    view, the other views seen from its world after one scale alignment: cameras_in_fit_world's
    fit_align, "rays" or "depth"); fit_lens: the fit's focal searched ("estimated") or the input
    camera's given to it ("known", as from a photo's EXIF)."""
    if fit_source not in FIT_SOURCES:
        raise ValueError(f"fit_source must be one of {FIT_SOURCES}, got {fit_source!r}")
    if fit_align not in FIT_ALIGNS:
        raise ValueError(f"fit_align must be one of {FIT_ALIGNS}, got {fit_align!r}")
    if fit_lens not in FIT_LENSES:
        raise ValueError(f"fit_lens must be one of {FIT_LENSES}, got {fit_lens!r}")
    from ..model.inference import load_model
    from .forward import cached_weight_volume

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    samples = sample_surface_by_uv(body, num_gaussians, seed)
    volume = cached_weight_volume(body)
    lp = None
    if with_lpips:
        from .lpips import load_lpips

        lp = load_lpips(device=device)
    def net_of(m: str):
        m = m[:-4] if m.endswith(":raw") else m
        return m if m.startswith("baseline") else untrained_network(seed) if m == "untrained" else load_model(m, device)

    nets = {m: net_of(m) for m in models}
    refine_models = list(refine_models) if refine_models is not None else \
        [m for m in models if m != "untrained" and not m.startswith("baseline")]
    rows = list(models) + ([f"{m}+refine" for m in refine_models] if refine_steps > 0 else [])
    per: dict[str, list[dict]] = {r: [] for r in rows}
    grids, t0 = [], time.perf_counter()
    for si, rec in enumerate(records):
        vs = _views(rec, views)
        gt = torch.as_tensor(np.stack([rec.view(v) for v in vs]))
        photo = rec.view(rec.front_view)  # the input view, decoded once for every model
        if fit_source == "known":
            fit = known_fit(rec)
            cams = [rec.cameras[v] for v in vs + [rec.front_view]]
        else:
            lens = float(rec.cameras[rec.front_view].K[0, 0]) if fit_lens == "known" else None
            fit = estimated_fit(photo, body, lens)
            cams = cameras_in_fit_world(rec, vs, fit, body, fit_align) + [fit_camera(rec, fit)]
        gviews = [min(vs, key=lambda v: abs(_azimuth(rec, v) - a)) for a in GRID_VIEWS_DEG]
        grid_rows = [[photo] + [rec.view(v) for v in gviews]]
        avatars: dict[str, Avatar] = {}
        for r in rows:
            if r.endswith("+refine"):
                from ..avatar.refine import refine_avatar

                avatars[r] = refine_avatar(avatars[r[:-7]], body, fit, photo, refine_steps)
            else:
                avatars[r] = make_avatar(nets[r], body, samples, volume, fit, photo, device, complete=not r.endswith(":raw"))
            pred = render_avatar(avatars[r], body, fit, cams)
            m = image_metrics(pred[:-1], gt, lp)
            for i, v in enumerate(vs):
                per[r].append({"subject": rec.name, "view": v, "azimuth": _azimuth(rec, v),
                               **{k: m[k][i] for k in m}})
            if si < grid_subjects:
                grid_rows.append([pred[-1].numpy()] + [pred[vs.index(v)].numpy() for v in gviews])
        if si < grid_subjects:
            grids.append(grid_rows)
        log(f"[{si + 1}/{len(records)}] {rec.name}: " + ", ".join(
            f"{r} {mean([x['psnr'] for x in per[r] if x['subject'] == rec.name]):.2f} dB" for r in rows)
            + f" ({time.perf_counter() - t0:.0f}s)")
    metrics = {"models": {}, "subjects": [r.name for r in records], "fit": fit_source,
               "align": fit_align if fit_source == "estimated" else None,
               "lens": fit_lens if fit_source == "estimated" else None,
               "views": "all but the front" if views is None else list(views),
               "num_gaussians": num_gaussians, "refine_steps": refine_steps, "lpips": with_lpips}
    for r in rows:
        items = per[r]
        keys = [k for k in ("mse", "psnr", "ssim", "lpips") if items and k in items[0]]
        groups = {"front_half": lambda a: a <= 45 or a >= 315, "sides": lambda a: 45 < a < 135 or 225 < a < 315,
                  "back": lambda a: 135 <= a <= 225}
        metrics["models"][r] = {
            **{k: mean([x[k] for x in items]) for k in keys},
            "by_azimuth": {g: {k: mean([x[k] for x in items if f(x["azimuth"])]) for k in keys} for g, f in groups.items()},
            "per_view": items,
        }
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=1))
    if grids:
        save_grid(grids, rows, out / "grid.png", [r.name for r in records[:len(grids)]])
    return metrics


def save_grid(grids: list, rows: Sequence[str], path: Path, names: Sequence[str]) -> None:
    """grids[s] = [gt row, one row per model]; tiles [H, W, 3]."""
    all_rows, labels = [], []
    for s, g in enumerate(grids):
        all_rows += g
        labels += [f"{names[s][:18]}\nground truth"] + list(rows)
    h, w = all_rows[0][0].shape[:2]
    img = grid_image(all_rows)
    cols = ["input / front"] + [f"{a} deg" for a in GRID_VIEWS_DEG]
    label_grid(img, cols, labels, w, h, out_path=path)


def summary_table(metrics: dict) -> str:
    """A markdown table of the headline numbers."""
    lines = ["| model | MSE | PSNR | SSIM | LPIPS | PSNR back |", "|---|---|---|---|---|---|"]
    for name, m in metrics["models"].items():
        f = lambda k, d=4: f"{m[k]:.{d}f}" if k in m else "-"  # noqa: E731
        back = m["by_azimuth"]["back"].get("psnr", float("nan"))
        lines.append(f"| {name} | {f('mse')} | {f('psnr', 2)} | {f('ssim')} | {f('lpips')} | {back:.2f} |")
    return "\n".join(lines)


def mirrored_correlation(pattern: np.ndarray, back: np.ndarray, box: tuple[slice, slice], shift: tuple[int, int] = (10, 5)) -> float:
    """How much of a front-view pattern reappears, mirrored, on the back: the normalised
    correlation of pattern[box] (rows, cols of the front view; e.g. the front view with a motif
    less the same subject without it) with the back view (180 deg, same ring) flipped left-right
    at the same box, the best over integer shifts of up to `shift` = (rows, cols) px (front and
    back surfaces lie at different depths and heights, so a mirrored copy lands a few pixels
    off). RGB, each channel centred. Normalised by the larger of the two energies,
    <f, b> / (|f| max(|f|, |b|)), so that a faint trace of the pattern on an otherwise flat back
    counts as faint (plain NCC, <f, b> / (|f| |b|), calls 10 % of the motif's contrast a full
    copy). ~1: the back mirrors the front (the baseline's fill); ~0: unrelated; a flat back: 0."""
    f = np.asarray(pattern, np.float64)[box]
    f = f - f.mean((0, 1))
    b_all = np.asarray(back, np.float64)[:, ::-1]
    h, w = f.shape[:2]
    best = -1.0
    for dy in range(-shift[0], shift[0] + 1):
        for dx in range(-shift[1], shift[1] + 1):
            y0, x0 = box[0].start + dy, box[1].start + dx
            if y0 < 0 or x0 < 0 or y0 + h > b_all.shape[0] or x0 + w > b_all.shape[1]:
                continue
            b = b_all[y0:y0 + h, x0:x0 + w]
            b = b - b.mean((0, 1))
            ff = (f * f).sum()
            den = np.sqrt(ff * max(ff, (b * b).sum()))
            best = max(best, float((f * b).sum() / den) if den > 1e-9 else 0.0)
    return best

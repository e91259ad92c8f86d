"""`runner dataset`: synthetic HuGe100K-style subjects rendered in Blender, sharded and resumable.

- Subject k belongs to shard k % num_shards; its recipe depends only on (seed, k), so shards
  and reruns agree on every subject.
- Each subject is rendered into `<root>/.tmp-<name>-<pid>/` and renamed to `<root>/<name>/`
  when all its files (meta.json last) are written, so a subject folder is either complete or
  absent. A rerun skips complete subjects and removes temp folders left by dead processes.
- index.json is rebuilt (atomically) from the complete folders at the end of every shard run.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from idol_core.data import huge100k as H
from idol_core.data.cameras import huge100k_ring
from idol_core.data.sheet import subject_sheet
from idol_core.data.synthetic import RECIPE_VERSION, RecipeConfig, build_subject, sample_recipe, subject_name
from idol_core.errors import IdolError
from idol_core.io.atomic import write_text_atomic
from idol_core.io.images import read_image, write_image

TMP_PREFIX = ".tmp-"
# settings that must agree between runs writing into the same root
_SETTINGS_THAT_MUST_MATCH = ("seed", "resolution", "num_views", "renderer", "texture_size", "apose_fraction",
                             "shape_range", "motion", "offsets", "recipe_version", "body", "views_format", "supersample",
                             "lens_scale")


@dataclass(frozen=True)
class DatasetSettings:
    out: str
    num_subjects: int
    resolution: tuple[int, int] = (320, 448)
    shard: int = 0
    num_shards: int = 1
    seed: int = 0
    renderer: str = "workbench"
    num_views: int = 24
    contact_sheet: bool = False
    texture_size: int = 1024
    apose_fraction: float = 0.8
    shape_range: float = 2.0
    motion: str | None = None
    offsets: bool = True
    samples: int = 8
    supersample: int = 0  # 0 = the renderer's default (Workbench 2, Cycles 1)
    views_format: str = "png"
    lens_scale: float = 1.0  # the ring's focal and radius times this (1: HuGe100K's camera)
    limit: int | None = None  # stop after rendering this many subjects (tests, benchmarks)

    def __post_init__(self) -> None:
        check_render_settings(self.resolution, self.renderer, self.num_views, self.samples, self.supersample, self.out)
        if not 1 <= self.num_subjects <= 10_000_000:
            raise IdolError(f"--num-subjects must be in 1..10000000, got {self.num_subjects}")
        if not 0 <= self.seed < 2 ** 32:
            raise IdolError(f"--seed must be in 0..2^32-1, got {self.seed}")
        if not 16 <= self.texture_size <= 8192:
            raise IdolError(f"--texture-size must be in 16..8192 texels, got {self.texture_size}")
        if not (math.isfinite(self.shape_range) and 0.0 <= self.shape_range <= 10.0):
            raise IdolError(f"--shape-range must be in [0, 10], got {self.shape_range}")
        if self.limit is not None and self.limit < 1:
            raise IdolError(f"--limit must be >= 1, got {self.limit}")
        if self.views_format not in ("png", "mp4", "both"):
            raise IdolError(f"--views-format must be png, mp4 or both, got {self.views_format!r}")
        if self.motion is not None and not Path(self.motion).is_file():
            raise IdolError(f"--motion {self.motion}: no such motion file")
        if self.num_shards < 1 or not 0 <= self.shard < self.num_shards:
            raise IdolError(f"--shard must be in 0..{self.num_shards - 1} (got {self.shard} of {self.num_shards})")
        if self.renderer not in ("workbench", "cycles"):
            raise IdolError(f"--renderer must be workbench or cycles, got {self.renderer!r}")
        if not 0.0 <= self.apose_fraction <= 1.0:  # (also false for NaN)
            raise IdolError("--apose-fraction must be in [0, 1]")
        if not 0.25 <= self.lens_scale <= 4.0:  # (also false for NaN)
            raise IdolError(f"--lens-scale must be in [0.25, 4], got {self.lens_scale}")

    @property
    def ss(self) -> int:
        return self.supersample or (2 if self.renderer == "workbench" else 1)

    def fixed(self) -> dict:
        """The settings recorded in dataset.json that every run into the root must share."""
        return {"seed": self.seed, "resolution": list(self.resolution), "num_views": self.num_views,
                "renderer": self.renderer, "texture_size": self.texture_size, "apose_fraction": self.apose_fraction,
                "shape_range": self.shape_range, "motion": self.motion, "offsets": self.offsets,
                "recipe_version": RECIPE_VERSION, "body": "free", "views_format": self.views_format, "supersample": self.ss,
                **({"lens_scale": self.lens_scale} if self.lens_scale != 1.0 else {})}  # (datasets made before it match)


def check_render_settings(resolution, renderer: str, num_views: int, samples: int, supersample: int, out: str) -> None:
    """The render options `dataset` and `render-scans` share, checked before anything is written
    (a failing run must not leave a dataset.json that then refuses the corrected rerun)."""
    w, h = resolution
    if not (8 <= w <= 8192 and 8 <= h <= 8192):
        raise IdolError(f"--resolution {w}x{h} out of range (8..8192)")
    if renderer not in ("workbench", "cycles"):
        raise IdolError(f"--renderer must be workbench or cycles, got {renderer!r}")
    if not 1 <= num_views <= 360:
        raise IdolError(f"--num-views must be in 1..360, got {num_views}")
    if not 1 <= samples <= 4096:
        raise IdolError(f"--samples must be in 1..4096, got {samples}")
    if not 0 <= supersample <= 8:
        raise IdolError(f"--supersample must be in 0..8, got {supersample}")
    if (w * max(supersample, 1)) * (h * max(supersample, 1)) > 64_000_000:
        raise IdolError(f"--resolution {w}x{h} x supersample {supersample} is over 64 MP per view")
    p = Path(out)
    while not p.exists() and p.parent != p:
        p = p.parent
    if not p.is_dir():
        raise IdolError(f"--out {out}: {'exists and is not a folder' if p == Path(out) else f'lies under {p}, a file'}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def temp_dir_name(name: str, pid: int | None = None) -> str:
    return f"{TMP_PREFIX}{name}-{os.getpid() if pid is None else pid}"


def clean_stale_temps(root: Path, names: set[str], log: Callable[[str], None]) -> set[str]:
    """Remove `.tmp-<name>-<pid>` folders of our subjects whose process is gone; returns the
    names another live process is rendering right now (they are skipped)."""
    busy: set[str] = set()
    for d in root.iterdir():
        if not (d.is_dir() and d.name.startswith(TMP_PREFIX)):
            continue
        stem, _, pid = d.name[len(TMP_PREFIX):].rpartition("-")
        if stem not in names or not pid.isdigit():
            continue
        if int(pid) != os.getpid() and _pid_alive(int(pid)):
            busy.add(stem)
            continue
        shutil.rmtree(d, ignore_errors=True)
        log(f"removed stale {d.name}")
    return busy


def _check_dataset_json(root: Path, s: DatasetSettings) -> int:
    """Create or check <root>/dataset.json; returns the dataset's declared size (the largest
    --num-subjects any run asked for)."""
    path = root / "dataset.json"
    fixed = s.fixed()
    n = s.num_subjects
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = None
        if isinstance(old, dict) and old.get("format") == H.DATASET_FORMAT:
            diff = [k for k in _SETTINGS_THAT_MUST_MATCH if old.get("settings", {}).get(k) != fixed.get(k)]
            if diff and not _any_complete(root):  # nothing rendered with the old settings: nothing to protect
                diff, old = [], {}
            if diff:
                got = {k: old.get("settings", {}).get(k) for k in diff}
                raise IdolError(f"{root} was made with other settings ({got}); use another --out or the same settings")
            n = max(n, int(old.get("num_subjects", n)))
    doc = {"format": H.DATASET_FORMAT, "version": H.VERSION, "num_subjects": n, "settings": fixed,
           "cameras": "HuGe100K ring, OpenCV world-to-camera, SMPL-X world (+y up), view 0 = front",
           "layout": "see docs/DATASET.md"}
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")
    return n


def _any_complete(root: Path) -> bool:
    return any(d.is_dir() and not d.name.startswith(".") and H.read_meta(d) is not None for d in root.iterdir())


def run_dataset(s: DatasetSettings, log: Callable[[str], None] | None = None) -> dict:
    """Render this shard's missing subjects; returns a summary (also printed line by line)."""
    import torch

    from idol_core.body import BodyModel, load_body

    from .scene import RenderScene

    log = log or (lambda msg: print(msg, flush=True))
    root = Path(s.out)
    root.mkdir(parents=True, exist_ok=True)
    n_declared = _check_dataset_json(root, s)
    tag = f"[shard {s.shard}/{s.num_shards}]"
    mine = [k for k in range(s.num_subjects) if k % s.num_shards == s.shard]
    names = {subject_name(k): k for k in mine}
    busy = clean_stale_temps(root, set(names), log)
    todo = []
    for k in mine:
        name = subject_name(k)
        folder = root / name
        if folder.is_dir() and H.read_meta(folder) is not None:
            continue
        if folder.exists():  # a folder we did not write (we only rename complete ones): replace it
            log(f"{tag} {name}: incomplete folder without meta.json, re-rendering")
            shutil.rmtree(folder)
        if name in busy:
            log(f"{tag} {name}: being rendered by another live process, skipped")
            continue
        todo.append(k)
    log(f"{tag} {len(mine)} subjects in this shard, {len(mine) - len(todo)} done, {len(todo)} to render "
        f"({s.resolution[0]}x{s.resolution[1]}, {s.num_views} views, {s.renderer})")
    summary = {"shard": s.shard, "num_shards": s.num_shards, "in_shard": len(mine), "rendered": 0, "skipped": len(mine) - len(todo),
               "seconds_per_view": [], "subjects": []}
    if todo:
        body = load_body("free")
        model = BodyModel(body, dtype=torch.float64)
        cfg = RecipeConfig(shape_range=s.shape_range, apose_fraction=s.apose_fraction, motion=s.motion,
                           texture_size=s.texture_size, offsets=s.offsets)
        w, h = s.resolution
        ring = huge100k_ring(w, h, s.num_views, lens_scale=s.lens_scale)
        scene = RenderScene(huge100k_ring(w * s.ss, h * s.ss, s.num_views, lens_scale=s.lens_scale), s.renderer, samples=s.samples,
                            workbench_aa="OFF" if s.ss > 1 else "FXAA")
        for done, k in enumerate(todo, 1):
            if s.limit is not None and summary["rendered"] >= s.limit:
                break
            info = render_one(scene, ring, body, model, cfg, s, root, k)
            summary["rendered"] += 1
            summary["seconds_per_view"].append(info["render_s"] / s.num_views)
            summary["subjects"].append(info["name"])
            log(f"{tag} [{done}/{len(todo)}] {info['name']}: {s.num_views} views in {info['render_s']:.1f} s "
                f"({info['render_s'] / s.num_views:.2f} s/view), recipe+mesh {info['build_s']:.1f} s, "
                f"write {info['write_s']:.1f} s, {info['pose_kind']}")
    idx = H.write_index(root, n_declared)
    log(f"{tag} index.json: {idx['num_complete']} of {idx['num_subjects']} subjects complete "
        f"(train {idx['counts']['train']}, val {idx['counts']['val']}, test {idx['counts']['test']})")
    spv = summary["seconds_per_view"]
    summary["mean_seconds_per_view"] = float(np.mean(spv)) if spv else None
    return summary


def render_one(scene, ring, body, model, cfg: RecipeConfig, s: DatasetSettings, root: Path, k: int) -> dict:
    """Render subject k into a temp folder and rename it into place."""
    t0 = time.perf_counter()
    recipe = sample_recipe(s.seed, k, body, cfg)
    mesh = build_subject(recipe, body, model)
    scene.set_mesh(mesh.vertices, mesh.faces, mesh.uv, mesh.faces_uv)
    scene.set_texture(mesh.texture)
    scene.set_lighting(recipe.lighting)
    t1 = time.perf_counter()
    tmp = root / temp_dir_name(recipe.name)
    if tmp.exists():
        shutil.rmtree(tmp)
    raw = tmp / ".raw"
    raw.mkdir(parents=True)
    views, masks = render_on_white(scene, raw, s.ss)
    t2 = time.perf_counter()
    meta = {"name": recipe.name, "index": k, "seed": s.seed, "layout": "ours", "front_view": ring.front_view,
            "resolution": [ring.width, ring.height], "renderer": s.renderer, "supersample": s.ss,
            "device": getattr(scene, "device", None),
            "body_model": {"name": body.name, "num_betas": body.num_betas},
            "cameras": {"convention": "OpenCV world-to-camera, SMPL-X world (+y up, body faces +z)",
                        "azimuth_deg": ring.azimuth_deg.tolist()},
            "smpl_params_note": "189 = scale, transl, global_orient, body_pose, betas[:10], hands, jaw, eyes, expression; "
                                "betas of the free body (all in params.npz 'betas'), not SMPL-X's",
            "host": socket.gethostname(), "seconds": {"build": t1 - t0, "render": t2 - t1},
            "recipe": recipe.to_dict(), "max_cloth_offset_m": mesh.extra.get("max_offset_m")}
    H.write_subject(tmp, views[ring.front_view], views, masks, mesh.params, ring.world_to_camera, ring.intrinsics, meta,
                    views_format=s.views_format, extra_arrays={"joints": mesh.joints, "azimuth_deg": ring.azimuth_deg,
                                                               "front_view": np.array(ring.front_view)})
    if s.contact_sheet:
        write_image(tmp / "contact_sheet.png", subject_sheet(views[ring.front_view], views, cols=min(9, s.num_views + 1)))
    t3 = time.perf_counter()
    final = root / recipe.name
    try:
        os.rename(tmp, final)
    except OSError:  # another process finished the same subject first: keep theirs
        shutil.rmtree(tmp, ignore_errors=True)
        if H.read_meta(final) is None:
            raise
    return {"name": recipe.name, "build_s": t1 - t0, "render_s": t2 - t1, "write_s": t3 - t2, "pose_kind": recipe.pose_kind}


def render_on_white(scene, raw: Path, supersample: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Render every ring view of `scene` (RenderScene) into the folder `raw`, composite each on
    white and box-filter the supersampling away -> (views [H, W, 3], masks [H, W]); `raw` is removed."""
    views, masks = [], []
    for path in scene.render_all(raw):
        rgb, alpha = H.composite_on_white(_read_rgba(path), supersample)
        views.append(rgb)
        masks.append(alpha)
    shutil.rmtree(raw)
    return views, masks


def _read_rgba(path: Path) -> np.ndarray:
    im = read_image(path)
    a = im.alpha if im.alpha is not None else np.ones(im.rgb.shape[:2], np.float32)
    return np.concatenate([im.rgb, a[..., None]], -1)


"""`runner render-scans`: textured scans (obj / glb / gltf / ply) rendered round the HuGe100K ring
into the dataset layout, with SMPL-X parameters from a given fit JSON or from `idol fit` on the
rendered front view (the paper's THuman 2.1 route).

Per scan: import (Blender's own importers), place it in the ring's world (docs/DATASET.md,
idol_core.data.scans), render the views, write `<out>/<scan-name>/` atomically like the
synthetic subjects (complete scans are skipped on a rerun). A scan that fails (no person
found, unreadable file) is reported on one line and the others go on; the exit code is 1 if
any failed.
"""
from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import bpy
import mathutils
import numpy as np

from idol_core import conventions as C
from idol_core.body.params import full_pose_from_params
from idol_core.data import huge100k as H
from idol_core.data import scans as SC
from idol_core.data.cameras import huge100k_ring
from idol_core.data.sheet import subject_sheet
from idol_core.data.synthetic import Lighting
from idol_core.errors import IdolError
from idol_core.io.images import write_image

from .generate import _read_rgba, clean_stale_temps, render_on_white, temp_dir_name
from .scene import RenderScene

NEUTRAL_LIGHT = Lighting(key_azimuth_deg=20.0, key_elevation_deg=40.0, key_strength=1.0, ambient=1.0, warmth=0.0,
                         studio_light="rim.sl", studio_rotation_deg=0.0, shadow=0.25, cavity=0.5)


@dataclass(frozen=True)
class ScanSettings:
    src: str
    out: str
    fit: str | None = None
    resolution: tuple[int, int] = (320, 448)
    renderer: str = "workbench"
    num_views: int = 24
    contact_sheet: bool = False
    up: str = "auto"
    yaw_deg: float = 0.0
    height: float = 0.0
    samples: int = 8
    supersample: int = 0

    def __post_init__(self) -> None:
        import math

        from .generate import check_render_settings

        check_render_settings(self.resolution, self.renderer, self.num_views, self.samples, self.supersample, self.out)
        if self.up not in ("auto", "y", "z"):
            raise IdolError(f"--up must be auto, y or z, got {self.up!r}")
        if not (math.isfinite(self.yaw_deg) and math.isfinite(self.height) and 0.0 <= self.height <= 3.0):
            raise IdolError(f"--yaw must be finite and --height in [0, 3] m, got {self.yaw_deg} and {self.height}")

    @property
    def ss(self) -> int:
        return self.supersample or (2 if self.renderer == "workbench" else 1)


def find_scans(src: Path) -> list[Path]:
    if src.is_file():
        if src.suffix.lower() not in SC.SCAN_SUFFIXES:
            raise IdolError(f"{src.name}: not a scan file ({', '.join(SC.SCAN_SUFFIXES)})")
        return [src]
    if not src.is_dir():
        raise IdolError(f"scan folder not found: {src}")
    scans = sorted(p for p in src.rglob("*") if p.is_file() and p.suffix.lower() in SC.SCAN_SUFFIXES)
    if not scans:
        raise IdolError(f"{src}: no scans ({', '.join(SC.SCAN_SUFFIXES)})")
    return scans


def fit_json_for(scan: Path, fit: str | None, single: bool) -> Path | None:
    if not fit:
        return None
    p = Path(fit)
    if p.is_dir():
        cand = p / f"{scan.stem}.json"
        return cand if cand.is_file() else None
    if not p.is_file():
        raise IdolError(f"fit JSON not found: {p}")
    if not single:
        raise IdolError("--fit FILE needs a single scan; for a folder of scans give a folder of <scan-name>.json")
    return p


def import_scan(path: Path, up: str) -> list[bpy.types.Object]:
    """Import with Blender's importers; returns the new mesh objects. obj / glb / gltf files are y-up
    by convention and Blender converts them to its z-up; PLY is imported as y-up too unless up='z'."""
    before = set(bpy.data.objects)
    ext = path.suffix.lower()
    zup = up == "z"
    if ext == ".obj":
        kw = {"forward_axis": "Y", "up_axis": "Z"} if zup else {}
        bpy.ops.wm.obj_import(filepath=str(path), **kw)
    elif ext in (".glb", ".gltf"):
        bpy.ops.import_scene.gltf(filepath=str(path))
        if zup:  # glTF is y-up by specification; a z-up file needs turning back
            for o in set(bpy.data.objects) - before:
                if o.parent is None:
                    o.matrix_world = mathutils.Matrix(C.BLENDER_TO_SMPLX.tolist()).to_4x4() @ o.matrix_world  # undo the importer's y-up -> z-up
    elif ext == ".ply":
        kw = {"forward_axis": "Y", "up_axis": "Z"} if zup else {"forward_axis": "NEGATIVE_Z", "up_axis": "Y"}
        bpy.ops.wm.ply_import(filepath=str(path), **kw)
    else:
        raise IdolError(f"{path.name}: unsupported scan format")
    objs = [o for o in set(bpy.data.objects) - before if o.type == "MESH"]
    if not objs:
        raise IdolError(f"{path.name}: no mesh imported")
    return objs


def world_points(objs: list[bpy.types.Object]) -> np.ndarray:
    """[N, 3] vertex positions of the objects in the SMPL-X frame."""
    pts = []
    for o in objs:
        me = o.data
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        m = np.array(o.matrix_world)
        p = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        pts.append(p)
    return C.points_blender_to_smplx(np.concatenate(pts))


def apply_placement(objs: list[bpy.types.Object], placement: SC.Placement) -> None:
    mb = mathutils.Matrix(C.matrix_smplx_to_blender(placement.matrix()).tolist())
    for o in objs:
        if o.parent is None or o.parent not in objs:
            o.matrix_world = mb @ o.matrix_world


def prepare_materials(objs: list[bpy.types.Object], scene: bpy.types.Scene, renderer: str) -> str:
    """Make the scan's colours show: Workbench uses each material's image node (made active) or the
    vertex colours; materials are created for vertex-coloured meshes without one. Returns the
    colour source used ("texture", "vertex", "material")."""
    has_image, has_vcol = False, False
    for o in objs:
        me = o.data
        vcol = me.color_attributes.active_color if me.color_attributes else None
        has_vcol |= vcol is not None
        if not me.materials and vcol is not None:
            mat = bpy.data.materials.new(f"{o.name}_vcol")
            if mat.node_tree is None:
                mat.use_nodes = True
            attr = mat.node_tree.nodes.new("ShaderNodeVertexColor")
            attr.layer_name = vcol.name
            mat.node_tree.links.new(attr.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
            me.materials.append(mat)
        for mat in me.materials:
            if mat is None or mat.node_tree is None:
                continue
            imgs = [n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE" and n.image is not None]
            if imgs:
                has_image = True
                base = [n for n in imgs if any(lk.to_socket.name == "Base Color" for out in n.outputs for lk in out.links)]
                mat.node_tree.nodes.active = (base or imgs)[0]
    source = "texture" if has_image else ("vertex" if has_vcol else "material")
    if renderer == "workbench":
        scene.display.shading.color_type = {"texture": "TEXTURE", "vertex": "VERTEX", "material": "MATERIAL"}[source]
    return source


def run_scans(s: ScanSettings, log: Callable[[str], None] | None = None) -> dict:
    log = log or (lambda msg: print(msg, flush=True))
    scans = find_scans(Path(s.src))
    root = Path(s.out)
    root.mkdir(parents=True, exist_ok=True)
    names = {p.stem for p in scans}
    if len(names) != len(scans):
        raise IdolError("two scans share a file name; rename them (the name is the subject folder)")
    clean_stale_temps(root, names, log)
    w, h = s.resolution
    ring = huge100k_ring(w, h, s.num_views)
    summary = {"rendered": [], "skipped": [], "failed": {}, "seconds_per_view": []}
    for n, scan in enumerate(scans, 1):
        if (root / scan.stem).is_dir() and H.read_meta(root / scan.stem) is not None:
            summary["skipped"].append(scan.stem)
            continue
        try:
            info = render_scan(scan, ring, s, root, fit_json_for(scan, s.fit, len(scans) == 1))
        except Exception as e:  # one line per failed scan; the others go on
            if os.environ.get("IDOL_DEBUG"):
                raise
            msg = " ".join(str(e).split()) or type(e).__name__
            summary["failed"][scan.stem] = msg
            log(f"[{n}/{len(scans)}] {scan.name}: FAILED: {msg}")
            continue
        summary["rendered"].append(scan.stem)
        summary["seconds_per_view"].append(info["render_s"] / s.num_views)
        log(f"[{n}/{len(scans)}] {scan.name}: {s.num_views} views in {info['render_s']:.1f} s "
            f"({info['render_s'] / s.num_views:.2f} s/view), params from {info['params_from']}, colours: {info['colours']}")
    H.write_index(root)
    log(f"render-scans: {len(summary['rendered'])} rendered, {len(summary['skipped'])} already done, "
        f"{len(summary['failed'])} failed")
    if summary["failed"]:
        raise IdolError(f"{len(summary['failed'])} scan(s) failed: {', '.join(summary['failed'])}")
    return summary


def render_scan(scan: Path, ring, s: ScanSettings, root: Path, fit_path: Path | None) -> dict:
    from idol_core.body import BodyModel, load_body

    import torch

    t0 = time.perf_counter()
    scene = RenderScene(huge100k_ring(ring.width * s.ss, ring.height * s.ss, ring.num_views), s.renderer, samples=s.samples,
                        workbench_aa="OFF" if s.ss > 1 else "FXAA")
    scene.set_lighting(NEUTRAL_LIGHT)
    objs = import_scan(scan, s.up)
    colours = prepare_materials(objs, scene.scene, s.renderer)
    body = load_body("free")
    model = BodyModel(body, dtype=torch.float64)
    tmp = root / temp_dir_name(scan.stem)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    meta_fit: dict = {}
    if fit_path is not None:
        d = SC.load_scan_fit(fit_path)
        params = SC.params_from_fit_json(d)
        j0 = _rest_pelvis(model, params["betas"])
        placement = SC.place_by_fit(params, j0, s.yaw_deg)
        apply_placement(objs, placement)
        params = SC.transform_params(params, placement, j0)
        params_from = f"fit {fit_path.name}"
        meta_fit = {"fit_json": str(fit_path), "fit_body_model": d.get("body_model")}
    else:
        placement = SC.place_by_bbox(world_points(objs), s.yaw_deg, s.height)
        apply_placement(objs, placement)
        params, meta_fit = _fit_front_view(scene, ring, s, body, model, tmp, world_points(objs))
        params_from = "idol fit on the front view"
    t1 = time.perf_counter()
    raw = tmp / ".raw"
    views, masks = render_on_white(scene, raw, s.ss)
    t2 = time.perf_counter()
    meta = {"name": scan.stem, "index": 0, "layout": "ours", "source": "scan", "scan": str(scan), "front_view": ring.front_view,
            "resolution": [ring.width, ring.height], "renderer": s.renderer, "supersample": s.ss, "colours": colours,
            "placement": {"scale": placement.scale, "rotation": placement.rotation.tolist(), "translation": placement.translation.tolist()},
            "params_from": params_from, **meta_fit, "body_model": {"name": body.name, "num_betas": body.num_betas},
            "seconds": {"prepare": t1 - t0, "render": t2 - t1}}
    H.write_subject(tmp, views[ring.front_view], views, masks, params, ring.world_to_camera, ring.intrinsics, meta)
    if s.contact_sheet:
        write_image(tmp / "contact_sheet.png", subject_sheet(views[ring.front_view], views, cols=min(9, s.num_views + 1)))
    final = root / scan.stem
    try:
        os.rename(tmp, final)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if H.read_meta(final) is None:
            raise
    return {"render_s": t2 - t1, "params_from": params_from, "colours": colours}


def _posed(model, p: dict) -> np.ndarray:
    import torch

    with torch.no_grad():
        out = model(betas=torch.as_tensor(p["betas"])[None], full_pose=torch.as_tensor(full_pose_from_params(p))[None])
    scale = float(np.asarray(p.get("scale", [1.0])).reshape(-1)[0])
    return scale * out.vertices[0].numpy() + np.asarray(p["transl"], np.float64)  # world = scale * LBS + transl


def _rest_pelvis(model, betas: np.ndarray) -> np.ndarray:
    import torch

    with torch.no_grad():
        _, joints = model.rest_shape(torch.as_tensor(np.asarray(betas, np.float64))[None])
    return joints[0, 0].numpy()


def _fit_front_view(scene: RenderScene, ring, s: ScanSettings, body, model, tmp: Path,
                    scan_points: np.ndarray) -> tuple[dict, dict]:
    """Render the front view, fit the free body to it (`idol fit`, focal fixed to the ring's),
    move the fit into the ring's world, and scale it about the camera to the scan's depth."""
    from idol_core.fit.api import FIT_THREADS, fit_image, save_fit_json

    front = tmp / ".front.png"
    scene.render_view(ring.front_view, front)  # at the render resolution (supersampled): more pixels to fit
    rgb, alpha = H.composite_on_white(_read_rgba(front), 1)
    front.unlink()
    k = scene.ring.intrinsics[ring.front_view]
    res = fit_image(np.concatenate([rgb, alpha[..., None]], -1), body, focal_px=float(k[0]), threads=FIT_THREADS)
    save_fit_json(res, tmp / "fit.json")
    params = SC.params_from_fit_json(res.params.to_idol_json())
    j0 = _rest_pelvis(model, params["betas"])
    pl = SC.camera_to_world_placement(res.camera["R"], res.camera["t"], ring.world_to_camera[ring.front_view])
    pp = np.asarray(res.camera["princpt"], np.float64)
    warn = [] if np.allclose(pp, k[2:], atol=1.0) else [f"fit principal point {pp.tolist()} differs from the view's"]
    params = SC.transform_params(params, pl, j0)
    dc = SC.depth_correction(params, j0, ring.world_to_camera[ring.front_view], body_points=_posed(model, params),
                             scan_points=scan_points)
    params = SC.transform_params(params, dc, j0)
    return params, {"fit_metrics": res.metrics, "fit_warnings": list(res.warnings) + warn, "fit_json": "fit.json",
                    "fit_depth_scale": dc.scale}


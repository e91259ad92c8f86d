"""`runner dataset` and `runner render-scans` in headless Blender (the bpy module): tiny subjects
(64 x 96, 4 views, 128-texel textures) so the whole file stays well under a minute.

- two subjects rendered in-process: files, the front view shows the body centred;
- kill-and-resume: a runner subprocess is killed once its first subject is complete, a rerun
  (Blender-script style) finishes without duplicates, corrupt files or temp folders;
- shards are disjoint and their union is the dataset;
- render-scans: a textured OBJ exported from a synthetic subject, with its fit JSON.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, blender_env
from idol_blender import runner
from idol_core.body.params import full_pose_from_params
from idol_core.data import huge100k as H
from idol_core.io.images import read_image

TINY = ["--resolution", "64x96", "--num-views", "4", "--texture-size", "128"]


def _complete(root: Path) -> list[str]:
    return sorted(d.name for d in root.iterdir() if d.is_dir() and not d.name.startswith(".") and H.read_meta(d))


def _check_subject(folder: Path, views: int = 4) -> None:
    meta = H.read_meta(folder)
    assert meta is not None and meta["num_views"] == views and meta["complete"] is True
    for f in [meta["files"]["reference"], *meta["files"]["views"], *meta["files"]["masks"]]:
        im = read_image(folder / f)  # decodes: not truncated
        assert im.rgb.shape[:2] == (96, 64)
    with np.load(folder / "params.npz", allow_pickle=False) as z:
        assert z["smpl_params"].shape == (189,) and z["cameras"].shape == (views, 4, 4) and z["intrinsics"].shape == (views, 4)


@pytest.fixture(scope="module")
def two_subjects(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    assert runner.main(["dataset", "--out", str(root), "--num-subjects", "2", "--contact-sheet", "--seed", "3",
                        "--apose-fraction", "1", *TINY]) == 0
    return root


def test_two_subjects_in_process(two_subjects):
    root = two_subjects
    assert _complete(root) == ["syn_000000", "syn_000001"]
    for name in _complete(root):
        _check_subject(root / name)
        assert (root / name / "contact_sheet.png").is_file()
    idx = json.loads((root / "index.json").read_text())
    assert idx["num_complete"] == 2 and [s["split"] for s in idx["subjects"]] == ["train", "train"]
    ds = json.loads((root / "dataset.json").read_text())
    assert ds["settings"]["resolution"] == [64, 96] and ds["settings"]["num_views"] == 4
    assert not [p for p in root.iterdir() if p.name.startswith(".tmp-")]


def test_front_view_shows_the_body_centred(two_subjects):
    for name in _complete(two_subjects):
        folder = two_subjects / name
        alpha = read_image(folder / "masks" / "000.png").rgb[..., 0]
        rgb = read_image(folder / "views" / "000.png").rgb
        ys, xs = np.nonzero(alpha > 0.5)
        assert alpha.mean() > 0.08, "a body is visible"
        assert abs(xs.mean() - 32) < 5 and abs(0.5 * (ys.min() + ys.max()) - 48) < 6  # centred
        assert ys.min() > 0 and ys.max() < 95  # the whole body in frame
        assert np.allclose(rgb[alpha < 0.01], 1.0, atol=0.02)  # white background
        assert (np.abs(rgb[alpha > 0.99] - 1.0).max(-1) > 0.05).mean() > 0.9  # the person is not white


def test_dataset_reader_on_rendered_subjects(two_subjects):
    item = H.HuGe100KDataset(two_subjects, split="train", views="all")[1]
    assert item["views"].shape == (4, 3, 96, 64) and item["cameras"].shape == (4, 4, 4)
    assert float(item["intrinsics"][0, 0]) == pytest.approx(112.0)


def _runner_cmd(out: Path, n: int, script: bool = False) -> list[str]:
    entry = [str(ROOT / "idol_blender" / "runner.py"), "--"] if script else ["-m", "idol_blender.runner"]
    return [sys.executable, *entry, "dataset", "--out", str(out), "--num-subjects", str(n), "--seed", "5", *TINY]


def test_kill_and_resume(tmp_path):
    out = tmp_path / "ds"
    log = open(tmp_path / "first.log", "w")
    proc = subprocess.Popen(_runner_cmd(out, 3), cwd=ROOT, env=blender_env(tmp_path / "u1"), stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            if out.is_dir() and _complete(out):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the first run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    first = _complete(out)
    assert 1 <= len(first) < 3, first
    kept = {n: (out / n / "meta.json").stat().st_mtime_ns for n in first}
    # resume, the way Blender runs the script: blender --background --python idol_blender/runner.py -- dataset ...
    r = subprocess.run(_runner_cmd(out, 3, script=True), cwd=ROOT, env=blender_env(tmp_path / "u2"),
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{len(first)} done, {3 - len(first)} to render" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == ["dataset.json", "index.json", "syn_000000", "syn_000001", "syn_000002"]
    for n in _complete(out):
        _check_subject(out / n)
    assert {n: (out / n / "meta.json").stat().st_mtime_ns for n in first} == kept  # not rendered twice
    idx = json.loads((out / "index.json").read_text())
    assert [s["name"] for s in idx["subjects"]] == ["syn_000000", "syn_000001", "syn_000002"]
    assert "s/view" in r.stdout  # progress lines


def test_shards_are_disjoint_and_cover_everything(tmp_path):
    out = tmp_path / "ds"
    base = ["dataset", "--out", str(out), "--num-subjects", "3", "--num-shards", "2", "--seed", "9", "--no-offsets",
            "--resolution", "64x96", "--num-views", "2", "--texture-size", "64"]
    runner.main([*base, "--shard", "1"])
    assert _complete(out) == ["syn_000001"]
    runner.main([*base, "--shard", "0"])
    assert _complete(out) == ["syn_000000", "syn_000001", "syn_000002"]
    idx = json.loads((out / "index.json").read_text())
    assert idx["num_complete"] == 3
    # the same subject renders the same whichever shard does it (recipes depend on seed and index only)
    meta = {n: H.read_meta(out / n)["recipe"] for n in _complete(out)}
    from idol_core.body import load_body
    from idol_core.data.synthetic import RecipeConfig, sample_recipe

    cfg = RecipeConfig(texture_size=64, offsets=False)
    assert meta["syn_000001"]["betas"] == sample_recipe(9, 1, load_body("free"), cfg).betas


def test_settings_mismatch_is_refused(two_subjects, capsys):
    assert runner.main(["dataset", "--out", str(two_subjects), "--num-subjects", "2", "--seed", "4", "--apose-fraction", "1",
                        *TINY]) == 1
    assert "other settings" in capsys.readouterr().err


def test_render_scans_with_a_fit_json(tmp_path):
    """A textured OBJ (a synthetic subject exported by Blender) and its SMPL-X fit (the subject's
    parameters): the rendered views show the scan, and the stored parameters pose a body that
    covers the scan's silhouette in the front view."""
    import bpy
    import torch

    from idol_blender.dataset.scene import RenderScene
    from idol_core.body import BodyModel, load_body
    from idol_core.data import synthetic as S
    from idol_core.data.cameras import huge100k_ring
    from idol_core.io.images import write_image

    body = load_body("free")
    rec = S.sample_recipe(1, 0, body, S.RecipeConfig(apose_fraction=1.0, texture_size=128))
    mesh = S.build_subject(rec, body)
    rs = RenderScene(huge100k_ring(64, 96, 1), "workbench")
    rs.set_mesh(mesh.vertices, mesh.faces, mesh.uv, mesh.faces_uv)
    write_image(tmp_path / "tex.png", mesh.texture)
    img = bpy.data.images.load(str(tmp_path / "tex.png"))
    rs._tex_node.image = img
    scans = tmp_path / "scans"
    scans.mkdir()
    bpy.ops.object.select_all(action="DESELECT")
    rs.obj.select_set(True)
    bpy.context.view_layer.objects.active = rs.obj
    bpy.ops.wm.obj_export(filepath=str(scans / "person.obj"), export_selected_objects=True, export_materials=True,
                          path_mode="COPY")
    fit = {k: np.asarray(v).tolist() for k, v in {
        "root_pose": mesh.params["global_orient"], "body_pose": mesh.params["body_pose"], "jaw_pose": mesh.params["jaw_pose"],
        "leye_pose": mesh.params["leye_pose"], "reye_pose": mesh.params["reye_pose"], "lhand_pose": mesh.params["left_hand_pose"],
        "rhand_pose": mesh.params["right_hand_pose"], "trans": mesh.params["transl"], "betas": mesh.params["betas"]}.items()}
    (tmp_path / "person.json").write_text(json.dumps(fit))
    out = tmp_path / "out"
    assert runner.main(["render-scans", str(scans), "--out", str(out), "--fit", str(tmp_path / "person.json"),
                        "--resolution", "64x96", "--num-views", "4"]) == 0
    folder = out / "person"
    _check_subject(folder)
    meta = H.read_meta(folder)
    assert meta["colours"] == "texture" and meta["params_from"].startswith("fit")
    alpha = read_image(folder / "masks" / "000.png").rgb[..., 0] > 0.5
    rgb = read_image(folder / "views" / "000.png").rgb
    assert alpha.mean() > 0.08 and (np.abs(rgb[alpha] - 1).max(-1) > 0.05).mean() > 0.9  # textured, not white
    # the stored parameters describe the scan where it was rendered
    with np.load(folder / "params.npz") as z:
        p = {k: z[k] for k in z.files}
    model = BodyModel(body, dtype=torch.float64)
    with torch.no_grad():  # world = scale * LBS + transl
        v = model(betas=torch.as_tensor(p["betas"])[None],
                  full_pose=torch.as_tensor(full_pose_from_params(p))[None]).vertices[0].numpy() * p["scale"][0] + p["transl"]
    ring = huge100k_ring(64, 96, 4)
    uv, _ = ring.project(v, 0)
    hit = np.zeros_like(alpha)
    ij = np.clip(np.floor(uv).astype(int), 0, [63, 95])
    hit[ij[:, 1], ij[:, 0]] = True
    assert (hit & alpha).sum() / hit.sum() > 0.9  # body vertices land on the scan's silhouette
    ys, xs = np.nonzero(alpha)
    assert abs(xs.mean() - 32) < 5

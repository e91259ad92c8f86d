"""End-to-end: `idol reconstruct` / `idol animate` through the CLI on the bundled photo."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from idol_core.avatar.avatar import load_avatar
from idol_core.cli import main
from idol_core.io.ply import read_ply

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "examples" / "photos" / "pose2sim_cam01_frame000.jpg"


@pytest.fixture(scope="module")
def recon(tmp_path_factory):
    out = tmp_path_factory.mktemp("recon") / "avatar"
    assert main(["reconstruct", str(PHOTO), "-o", str(out), "--num-gaussians", "5000"]) == 0
    return out


def test_reconstruct_writes_every_file(recon):
    names = sorted(p.name for p in recon.iterdir())
    assert names == ["avatar.npz", "avatar.ply", "crop.png", "preview.png", "report.json", "smplx.json"]
    avatar = load_avatar(recon / "avatar.npz")
    assert avatar.num_gaussians == 5000 and avatar.body_name == "free"
    ply = read_ply(recon / "avatar.ply")
    assert len(ply.means) == 5000 and np.isfinite(ply.means).all()
    report = json.loads((recon / "report.json").read_text())
    assert report["model"] == "tiny" and report["num_gaussians"] == 5000  # the shipped network by default
    assert {"fit", "model", "preview", "total"} <= set(report["seconds"])
    # the photo's colours come through (skin and dark shorts, not a flat grey) and the network's
    # scales are its own (not all the knn distance)
    assert avatar.colors.std(0).mean() > 0.05
    assert np.abs(avatar.radius).mean() > 0.05
    fit = json.loads((recon / "smplx.json").read_text())
    assert {"root_pose", "body_pose", "lhand_pose", "rhand_pose", "betas", "trans", "camera"} <= set(fit)


def test_reconstruct_baseline_model(tmp_path):
    out = tmp_path / "base"
    assert main(["reconstruct", str(PHOTO), "-o", str(out), "--num-gaussians", "3000", "--model", "baseline"]) == 0
    report = json.loads((out / "report.json").read_text())
    avatar = load_avatar(out / "avatar.npz")
    assert report["model"] == "baseline" and np.all(avatar.radius == 0) and avatar.colors.std(0).mean() > 0.05
    # --no-clothing: the fit has no layer and the Gaussians sit on the body; with it (default)
    # some move outwards (the photo's clothes / hair), never inwards, by at most the 0.15 m cap.
    bare_dir = tmp_path / "bare"
    assert main(["reconstruct", str(PHOTO), "-o", str(bare_dir), "--num-gaussians", "3000", "--model", "baseline",
                 "--no-clothing"]) == 0
    assert "clothing" in json.loads((out / "smplx.json").read_text())
    assert "clothing" not in json.loads((bare_dir / "smplx.json").read_text())
    bare = load_avatar(bare_dir / "avatar.npz")
    moved = np.linalg.norm(avatar.means - bare.means, axis=1)
    assert (moved > 0.005).mean() > 0.05 and moved.max() < 0.15


def test_animate_turntable_and_motion(recon, tmp_path):
    out = tmp_path / "turn"
    assert main(["animate", str(recon / "avatar.npz"), "-o", str(out), "--max-frames", "3", "--ply", "--size", "64", "96"]) == 0
    assert len(list(out.glob("frame_*.png"))) == 3 and len(list(out.glob("frame_*.ply"))) == 3
    a, b = read_ply(out / "frame_00000.ply"), read_ply(out / "frame_00002.ply")
    assert np.abs(a.means - b.means).max() > 0.05  # it turned
    out2 = tmp_path / "cmu"
    bvh = ROOT / "examples" / "motion" / "cmu_01_01.bvh"
    assert main(["animate", str(recon / "avatar.npz"), "--motion", str(bvh), "--fps", "30", "-o", str(out2),
                 "--max-frames", "2", "--size", "64", "96"]) == 0
    assert len(list(out2.glob("frame_*.png"))) == 2


@pytest.mark.parametrize("case", ["not_an_image", "missing", "bad_model"])
def test_bad_input_is_one_line_and_writes_nothing(case, tmp_path):
    bad = tmp_path / "photo.jpg"
    bad.write_text("this is not a jpeg")
    args = {"not_an_image": [str(bad)], "missing": [str(tmp_path / "nope.png")],
            "bad_model": [str(PHOTO), "--model", "nonsense"]}[case]
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "idol_core.cli", "reconstruct", *args, "-o", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    last = [line for line in r.stderr.strip().splitlines() if line.startswith("error:")]
    assert len(last) == 1 and "Traceback" not in r.stderr
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_unreadable_avatar_is_one_line(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"junk")
    r = subprocess.run([sys.executable, "-m", "idol_core.cli", "animate", str(tmp_path / "a.npz"), "-o", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and r.stderr.strip().startswith("error:") and not (tmp_path / "o").exists()


def test_render_with_the_photo_camera_overlaps_the_person(recon, tmp_path):
    fit = json.loads((recon / "smplx.json").read_text())
    w, h = fit["image_size"]
    cam = fit["camera"]
    w2c = np.eye(4)
    w2c[:3, :3], w2c[:3, 3] = cam["R"], cam["t"]
    (f, _), (cx, cy) = cam["focal"], cam["princpt"]
    s = 0.25
    (tmp_path / "cam.json").write_text(json.dumps({"width": round(w * s), "height": round(h * s),
                                                   "K": [[f * s, 0, cx * s], [0, f * s, cy * s], [0, 0, 1]],
                                                   "world_to_camera": w2c.tolist()}))
    out = tmp_path / "r.png"
    assert main(["render", str(recon / "avatar.npz"), "--camera", str(tmp_path / "cam.json"), "-o", str(out)]) == 0
    from idol_core.io.images import read_image

    img = read_image(out)
    rendered = img.alpha > 0.5
    # the rendered person covers most of the photo's person mask (downsampled)
    from idol_core.fit.detect import detect_person

    mask = detect_person(read_image(PHOTO).rgb).mask[::4, ::4][: rendered.shape[0], : rendered.shape[1]] > 0.5
    iou = (rendered & mask).sum() / (rendered | mask).sum()
    print(f"\nrender vs photo mask IoU {iou:.2f}")
    assert iou > 0.6
    (tmp_path / "bad.json").write_text('{"width": 10}')
    r = subprocess.run([sys.executable, "-m", "idol_core.cli", "render", str(recon / "avatar.npz"), "--camera",
                        str(tmp_path / "bad.json"), "-o", str(tmp_path / "x.png")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "error:" in r.stderr and not (tmp_path / "x.png").exists()

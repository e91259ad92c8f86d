"""Issue 19, groups 1, 2 and 4: careless arguments, caps, and hostile or malformed files.

Every case runs the `idol` CLI (in this process, through idol_core.cli.main, for speed; a few
through a real interpreter) and must be clean: a non-zero exit with exactly one stderr line that
says what is wrong (no traceback), or a complete result; and no output or debris left behind.
The hostile files are made here, in tmp_path."""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hostile import BVH, PHOTO, assert_one_line_error, debris, idol, idol_here, npy_header, zip_bomb


# ---------------------------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def good(tmp_path_factory, free_body):
    """A valid avatar (3000 Gaussians on the free body), its arrays, and a valid camera."""
    from idol_core.avatar.avatar import _ARRAYS, save_avatar
    from idol_core.avatar.build import build_avatar
    from idol_core.body.sampling import sample_surface_by_uv

    d = tmp_path_factory.mktemp("good")
    s = sample_surface_by_uv(free_body, 3000, seed=0)
    av = build_avatar(free_body, s, colors=s.uv[:, [0, 1, 0]], betas=np.zeros(free_body.num_betas))
    save_avatar(d / "avatar.npz", av)
    arrays = {k: np.asarray(getattr(av, k)) for k in _ARRAYS if getattr(av, k) is not None}
    header = {"format": "idol-avatar", "version": 1, "body_name": "free", "meta": {}}
    cam = {"width": 64, "height": 96, "K": [[100, 0, 32], [0, 100, 48], [0, 0, 1]],
           "world_to_camera": [[-1, 0, 0, 0], [0, -1, 0, 0.3], [0, 0, 1, 3], [0, 0, 0, 1]]}
    (d / "cam.json").write_text(json.dumps(cam))
    return {"dir": d, "avatar": d / "avatar.npz", "arrays": arrays, "header": header, "camera": cam,
            "faces": len(free_body.faces)}


def write_avatar(path: Path, arrays: dict, header) -> Path:
    np.savez_compressed(path, header=np.array(header if isinstance(header, str) else json.dumps(header)), **arrays)
    return path


def zip_npy(path: Path, members: dict[str, tuple[str, tuple, bytes | int]], stored: bool = False) -> Path:
    """An .npz written by hand: name -> (dtype descr, declared shape, data bytes or a count of zero
    bytes streamed in). Lets a member declare any shape and inflate to any size."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED) as z:
        for name, (descr, shape, data) in members.items():
            with z.open(name + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": False, "shape": shape})
                if isinstance(data, int):
                    chunk = bytes(1 << 22)
                    for i in range(0, data, len(chunk)):
                        f.write(chunk[:min(len(chunk), data - i)])
                else:
                    f.write(data)
    return path


def check_clean_error(r, tmp_path: Path, *words: str, out: Path | None = None) -> str:
    line = assert_one_line_error(r, *words)
    if out is not None:
        assert not out.exists(), out
    assert debris(tmp_path) == []
    return line


# ---------------------------------------------------------------------------------------------- group 2: arguments

ARG_CASES = {
    # id: (argv after `idol`, words the error line must contain)
    "animate-size-huge": (["animate", "{avatar}", "-o", "{out}", "--size", "30000", "30000"], ["--size", "16384"]),
    "animate-size-zero": (["animate", "{avatar}", "-o", "{out}", "--size", "0", "0"], ["--size"]),
    "animate-size-64mp": (["animate", "{avatar}", "-o", "{out}", "--size", "16000", "16000"], ["64 MP"]),
    "animate-size-text": (["animate", "{avatar}", "-o", "{out}", "--size", "big", "1"], ["--size"]),
    "animate-fps-1e6": (["animate", "{avatar}", "-o", "{out}", "--fps", "1e6"], ["--fps", "1000"]),
    "animate-fps-nan": (["animate", "{avatar}", "-o", "{out}", "--fps", "nan"], ["--fps", "finite"]),
    "animate-fps-zero": (["animate", "{avatar}", "-o", "{out}", "--fps", "0"], ["--fps"]),
    "animate-fps-inf": (["animate", "{avatar}", "-o", "{out}", "--fps", "inf"], ["--fps"]),
    "animate-max-frames-0": (["animate", "{avatar}", "-o", "{out}", "--max-frames", "0"], ["--max-frames"]),
    "animate-max-frames-neg": (["animate", "{avatar}", "-o", "{out}", "--max-frames", "-1"], ["--max-frames"]),
    "animate-max-frames-huge": (["animate", "{avatar}", "-o", "{out}", "--max-frames", "99999999"], ["20000"]),
    "animate-camera": (["animate", "{avatar}", "-o", "{out}", "--camera", "top"], ["--camera"]),
    "animate-motion-missing": (["animate", "{avatar}", "-o", "{out}", "--motion", "{tmp}/none.bvh"], ["no such"]),
    "animate-motion-folder": (["animate", "{avatar}", "-o", "{out}", "--motion", "{tmp}/dir.bvh"], ["folder"]),
    "animate-motion-suffix": (["animate", "{avatar}", "-o", "{out}", "--motion", "{tmp}/m.fbx"], ["unsupported"]),
    "animate-avatar-folder": (["animate", "{tmp}/dir.bvh", "-o", "{out}"], ["avatar"]),
    "animate-avatar-missing": (["animate", "{tmp}/none.npz", "-o", "{out}"], ["no such"]),
    "animate-out-file": (["animate", "{avatar}", "-o", "{tmp}/m.fbx"], ["not a folder"]),
    "animate-out-under-file": (["animate", "{avatar}", "-o", "{tmp}/m.fbx/sub"], ["under"]),
    "animate-unknown-option": (["animate", "{avatar}", "-o", "{out}", "--bogus"], ["--bogus"]),
    "animate-missing-output": (["animate", "{avatar}"], ["-o"]),
    "no-command": ([], ["command"]),
    "unknown-command": (["explode"], ["explode"]),
    "reconstruct-refine-neg": (["reconstruct", "{photo}", "-o", "{out}", "--refine-steps", "-1"], ["--refine-steps"]),
    "reconstruct-seed-neg": (["reconstruct", "{photo}", "-o", "{out}", "--seed", "-1"], ["--seed"]),
    "reconstruct-seed-huge": (["reconstruct", "{photo}", "-o", "{out}", "--seed", str(2 ** 64)], ["--seed"]),
    "reconstruct-gaussians-10": (["reconstruct", "{photo}", "-o", "{out}", "--num-gaussians", "10"], ["--num-gaussians"]),
    "reconstruct-gaussians-1e9": (["reconstruct", "{photo}", "-o", "{out}", "--num-gaussians", "1000000000"], ["2000000"]),
    "reconstruct-gaussians-float": (["reconstruct", "{photo}", "-o", "{out}", "--num-gaussians", "5e4"], ["whole"]),
    "reconstruct-model": (["reconstruct", "{photo}", "-o", "{out}", "--model", "nonsense"], ["--model"]),
    "reconstruct-device": (["reconstruct", "{photo}", "-o", "{out}", "--device", "tpu"], ["--device"]),
    "reconstruct-out-file": (["reconstruct", "{photo}", "-o", "{photo_copy}"], ["not a folder"]),
    "reconstruct-out-under-file": (["reconstruct", "{photo}", "-o", "{photo_copy}/x"], ["under"]),
    "reconstruct-out-foreign": (["reconstruct", "{photo}", "-o", "{foreign}"], ["not an earlier result"]),
    "reconstruct-image-folder": (["reconstruct", "{tmp}/dir.bvh", "-o", "{out}"], ["not a file"]),
    "reconstruct-image-missing": (["reconstruct", "{tmp}/none.jpg", "-o", "{out}"], ["not found"]),
    "reconstruct-smplx-no-dir": (["reconstruct", "{photo}", "-o", "{out}", "--body", "smplx"], ["--smplx-dir"]),
    "fit-focal-nan": (["fit", "{photo}", "-o", "{tmp}/f.json", "--focal-mm", "nan"], ["--focal-mm"]),
    "fit-focal-neg": (["fit", "{photo}", "-o", "{tmp}/f.json", "--focal-mm", "-5"], ["--focal-mm"]),
    "fit-out-folder": (["fit", "{photo}", "-o", "{tmp}/dir.bvh"], ["folder"]),
    "fit-preview-under-file": (["fit", "{photo}", "-o", "{tmp}/f.json", "--preview", "{photo_copy}/p.png"], ["under"]),
    "motion-fps-nan": (["motion", "{photo}", "-o", "{tmp}/m.json", "--fps", "nan"], ["--fps"]),
    "motion-person-neg": (["motion", "{photo}", "-o", "{tmp}/m.json", "--person", "-1"], ["--person"]),
    "motion-end-before-start": (["motion", "{photo}", "-o", "{tmp}/m.json", "--start", "3", "--end", "2"], ["--end"]),
    "motion-still-image": (["motion", "{photo}", "-o", "{tmp}/m.json"], ["still image"]),
    "motion-video-folder": (["motion", "{tmp}/dir.bvh", "-o", "{tmp}/m.json"], ["folder"]),
    "motion-video-missing": (["motion", "{tmp}/none.mp4", "-o", "{tmp}/m.json"], ["no such"]),
    "motion-out-folder": (["motion", "{photo}", "-o", "{tmp}/dir.bvh"], ["folder"]),
    "render-background-nan": (["render", "{avatar}", "--camera", "{cam}", "-o", "{tmp}/r.png", "--background", "nan", "1", "1"],
                              ["--background"]),
    "render-background-range": (["render", "{avatar}", "--camera", "{cam}", "-o", "{tmp}/r.png", "--background", "5", "1", "1"],
                                ["--background"]),
    "render-out-folder": (["render", "{avatar}", "--camera", "{cam}", "-o", "{tmp}/dir.bvh"], ["folder"]),
    "render-out-under-file": (["render", "{avatar}", "--camera", "{cam}", "-o", "{photo_copy}/r.png"], ["under"]),
    "render-out-suffix": (["render", "{avatar}", "--camera", "{cam}", "-o", "{tmp}/r.txt"], ["image file name"]),
    "render-pose-folder": (["render", "{avatar}", "--camera", "{cam}", "-o", "{tmp}/r.png", "--pose", "{tmp}/dir.bvh"],
                           ["--pose", "folder"]),
    "render-camera-folder": (["render", "{avatar}", "--camera", "{tmp}/dir.bvh", "-o", "{tmp}/r.png"], ["not a file"]),
    "train-steps": (["train", "--preset", "tiny_cpu", "--max-steps", "x"], ["--max-steps"]),
}


@pytest.mark.parametrize("case", sorted(ARG_CASES))
def test_careless_arguments(case, good, tmp_path):
    argv, words = ARG_CASES[case]
    (tmp_path / "dir.bvh").mkdir()
    (tmp_path / "m.fbx").write_text("fbx")
    (tmp_path / "photo.jpg").write_bytes(PHOTO.read_bytes())
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    subs = {"avatar": good["avatar"], "out": tmp_path / "out", "tmp": tmp_path, "photo": PHOTO,
            "photo_copy": tmp_path / "photo.jpg", "foreign": tmp_path / "mine", "cam": good["dir"] / "cam.json"}
    r = idol_here(*[a.format(**subs) for a in argv])
    check_clean_error(r, tmp_path, *words, out=tmp_path / "out")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    assert not (tmp_path / "f.json").exists() and not (tmp_path / "r.png").exists()


def test_arguments_through_a_real_process(good, tmp_path):
    """The same one line from a real interpreter (argparse's exit; the top-level handler's is in
    test_hostile_outputs.test_output_checked_before_the_work); the other sizes: ARG_CASES."""
    r = idol("animate", good["avatar"], "-o", tmp_path / "o", "--size", "16000", "16000")
    check_clean_error(r, tmp_path, "64 MP", out=tmp_path / "o")


def test_debug_flag_gives_the_traceback(good, tmp_path):
    r = idol_here("--debug", "render", good["avatar"], "--camera", tmp_path / "none.json", "-o", tmp_path / "x.png")
    assert r.returncode != 0 and "Traceback" in r.stderr and r.stderr.strip().splitlines()[-1].startswith("error:")


def test_small_sizes_and_frame_counts_work(good, tmp_path):
    out = tmp_path / "o"
    r = idol_here("animate", good["avatar"], "-o", out, "--size", "16", "17", "--max-frames", "1", "--fps", "0.5")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["animation.mp4", "frame_00000.png"] and debris(tmp_path) == []


# ---------------------------------------------------------------------------------------------- group 1: native bounds

def test_rasterizer_bins_any_box_inside_the_grid():
    """Pixel boxes from anywhere (negative, past the image, huge) only reach the image's tiles;
    a bad size is refused instead of indexing out of bounds."""
    import ctypes

    import torch

    from idol_core.render import _build

    lib = _build.kernel()
    if lib is None:
        pytest.skip(f"no C++ rasterizer here: {_build.kernel_error()}")
    rects = torch.tensor([[-1000, -1000, 10 ** 9, 10 ** 9], [-(2 ** 31), 5, 2 ** 31 - 1, 6], [40, 40, 30, 50],
                          [100, 100, 200, 200]], dtype=torch.int32)
    w, h = 33, 20  # 3 x 2 tiles
    m = lib.idol_raster_bin_count(4, w, h, rects.data_ptr())
    assert m == 6 + 3  # box 0: every tile; box 1: one tile row; box 2 empty; box 3 outside
    offsets, ids = torch.zeros(7, dtype=torch.int32), torch.full((m,), -1, dtype=torch.int32)
    depth = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float32)
    got = lib.idol_raster_bin_f32(4, w, h, depth.data_ptr(), rects.data_ptr(), offsets.data_ptr(), ids.data_ptr(), m)
    assert got == m and offsets[-1] == m and set(ids.tolist()) == {0, 1}
    assert lib.idol_raster_bin_f32(4, w, h, depth.data_ptr(), rects.data_ptr(), offsets.data_ptr(), ids.data_ptr(),
                                   m - 1) < 0  # a buffer too small is refused before any write
    assert lib.idol_raster_bin_count(4, 0, h, rects.data_ptr()) < 0 and lib.idol_raster_bin_count(4, w, -5, ctypes.c_void_p(0).value) < 0


def test_render_caps_before_allocating():
    import torch

    from idol_core.limits import LimitError
    from idol_core.render import Camera, GaussianSet, render

    g = GaussianSet(torch.zeros(1, 3), torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.1), torch.ones(1), torch.ones(1, 3))
    for w, h in ((20000, 10), (10000, 10000)):
        with pytest.raises(LimitError, match="cap"):
            render(g, Camera.look_at([0, 0, 3], [0, 0, 0], w, h, fx=100.0))


# ---------------------------------------------------------------------------------------------- group 4: avatar files

def _bad_avatars(good) -> dict[str, tuple]:
    a, h = good["arrays"], good["header"]
    n = len(a["means"])

    def with_(**kw):
        return {**a, **kw}

    return {
        # id: (arrays or a writer, header, words)
        "face-out-of-range": (with_(face=np.full(n, good["faces"] + 5, np.int32)), h, ["face"]),
        "face-negative": (with_(face=np.full(n, -1, np.int32)), h, ["face"]),
        "zero-quaternions": (with_(quats=np.zeros((n, 4), np.float32)), h, ["quaternion"]),
        "scales-1e30": (with_(scales=np.full((n, 3), 1e30, np.float32)), h, ["scales"]),
        "scales-negative": (with_(scales=-a["scales"]), h, ["scales"]),
        "means-nan": (with_(means=np.full((n, 3), np.nan, np.float32)), h, ["nan"]),
        "means-1e30": (with_(means=np.full((n, 3), 1e30, np.float32)), h, ["1000"]),
        "opacity-7": (with_(opacities=np.full(n, 7.0, np.float32)), h, ["opacities"]),
        "weights-joint-99": (with_(weight_idx=np.full_like(a["weight_idx"], 99)), h, ["joints"]),
        "means-2-columns": (with_(means=a["means"][:, :2]), h, ["means"]),
        "means-strings": (with_(means=np.array(["x"] * n)), h, ["means"]),
        "rows-mismatch": (with_(colors=a["colors"][:10]), h, ["colors"]),
        "missing-means": ({k: v for k, v in a.items() if k != "means"}, h, ["missing", "means"]),
        "no-gaussians": ({k: (v[:0] if v.ndim and v.shape[0] == n else v) for k, v in a.items()}, h, ["no gaussians"]),
        "version-string": (a, {**h, "version": "2"}, ["version"]),
        "version-huge": (a, {**h, "version": 10 ** 30}, ["newer"]),
        "header-list": (a, [1, 2, 3], ["not an idol avatar"]),
        "header-not-json": (a, "{not json", ["header"]),
        "header-deep": (a, "[" * 100_000 + "]" * 100_000, ["header"]),
        "header-nan": (a, '{"format": "idol-avatar", "version": NaN}', ["header"]),
        "format-other": (a, {**h, "format": "gltf"}, ["not an idol avatar"]),
        "body-name-missing": (a, {k: v for k, v in h.items() if k != "body_name"}, ["body_name"]),
        "body-name-number": (a, {**h, "body_name": 123}, ["body_name"]),
        "body-name-path": (a, {**h, "body_name": "../../etc/passwd"}, ["body_name"]),
        "body-name-unknown": (a, {**h, "body_name": "robot"}, ["robot"]),
        "smplx-without-dir": (a, {**h, "body_name": "smplx_neutral"}, ["--smplx-dir"]),
        "meta-list": (a, {**h, "meta": [1]}, ["meta"]),
    }


BAD_AVATAR_IDS = sorted(_bad_avatars({"arrays": {"means": np.zeros((1, 3)), "weight_idx": np.zeros((1, 1)),
                                                 "scales": np.zeros((1, 3)), "colors": np.zeros((1, 3))},
                                      "header": {}, "faces": 1}))


@pytest.mark.parametrize("case", BAD_AVATAR_IDS)
def test_malformed_avatar(case, good, tmp_path):
    arrays, header, words = _bad_avatars(good)[case]
    path = write_avatar(tmp_path / "avatar.npz", arrays, header)
    r = idol_here("animate", path, "-o", tmp_path / "out", "--max-frames", "1", "--size", "32", "48")
    check_clean_error(r, tmp_path, *words, out=tmp_path / "out")


def _raw_avatars(good, tmp: Path) -> dict[str, tuple[Path, list[str]]]:
    a = good["arrays"]
    src = good["avatar"].read_bytes()
    n = len(a["means"])
    cases = {}
    p = tmp / "bomb.npz"  # 1.4 GB of zeros in a 1.4 MB file
    zip_bomb(p, {"means": ("<f4", (120_000_000, 3))})
    cases["zip-bomb"] = (p, ["zip bomb"])
    p = tmp / "shape-cap.npz"  # a legitimate-looking header over the Gaussian cap, stored: small, no bomb
    zip_npy(p, {"means": ("|i1", (3_000_000, 3), 9_000_000)}, stored=True)
    cases["gaussians-over-cap"] = (p, ["2,000,000"])
    p = tmp / "lying.npz"  # the header declares far more than the member holds
    zip_npy(p, {"means": ("<f4", (n, 3), b"\0" * 100)})
    cases["header-lies"] = (p, ["declares"])
    p = tmp / "negative.npz"
    zip_npy(p, {"means": ("<f4", (-5, 3), b"")})
    cases["negative-shape"] = (p, ["negative"])
    p = tmp / "objects.npz"
    np.savez(p, header=np.array(json.dumps(good["header"])), means=np.array([{"x": 1}] * 3, dtype=object))
    cases["pickled-objects"] = (p, ["pickle"])
    p = tmp / "members.npz"
    zip_npy(p, {f"m{i}": ("<f4", (1,), b"\0" * 4) for i in range(300)})
    cases["too-many-members"] = (p, ["300"])
    (tmp / "half.npz").write_bytes(src[: len(src) // 2])
    cases["truncated"] = (tmp / "half.npz", ["avatar"])
    (tmp / "text.npz").write_text("not a zip at all\n" * 10)
    cases["not-a-zip"] = (tmp / "text.npz", ["not a readable"])
    (tmp / "empty.npz").write_bytes(b"")
    cases["empty-file"] = (tmp / "empty.npz", ["avatar"])
    flip = bytearray(src)
    for i in range(len(flip) // 3, len(flip) // 3 + 64):
        flip[i] ^= 0xFF
    (tmp / "flipped.npz").write_bytes(bytes(flip))
    cases["corrupt-bytes"] = (tmp / "flipped.npz", ["avatar"])
    p = tmp / "npyhdr.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("means.npy", b"\x93NUMPY\x01\x00\x20\x00{'descr': os.system('x'), }      \n")
    cases["evil-npy-header"] = (p, ["not a readable .npy"])
    return cases


RAW_AVATAR_IDS = ["zip-bomb", "gaussians-over-cap", "header-lies", "negative-shape", "pickled-objects",
                  "too-many-members", "truncated", "not-a-zip", "empty-file", "corrupt-bytes", "evil-npy-header"]


@pytest.fixture(scope="module")
def raw_avatars(good, tmp_path_factory):
    return _raw_avatars(good, tmp_path_factory.mktemp("raw"))


@pytest.mark.parametrize("case", RAW_AVATAR_IDS)
def test_hostile_avatar_archive(case, good, raw_avatars, tmp_path):
    path, words = raw_avatars[case]
    r = idol_here("render", path, "--camera", good["dir"] / "cam.json", "-o", tmp_path / "r.png")
    check_clean_error(r, tmp_path, *words)
    assert not (tmp_path / "r.png").exists()


def test_valid_avatar_still_renders(good, tmp_path):
    r = idol_here("render", good["avatar"], "--camera", good["dir"] / "cam.json", "-o", tmp_path / "r.png")
    assert r.returncode == 0, r.stderr
    from idol_core.io.images import read_image

    assert read_image(tmp_path / "r.png").alpha.max() > 0.5  # the body is in view


# ---------------------------------------------------------------------------------------------- group 4: motions

BVH_HEAD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
"""


def _deep_bvh(depth: int) -> str:
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    for i in range(1, depth):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    return "\n".join(lines) + "\nMOTION\nFrames: 1\nFrame Time: 0.033\n" + " ".join(["0"] * (3 * depth)) + "\n"


def _motions(tmp: Path) -> dict[str, tuple[Path, list[str] | None]]:
    """id -> (motion file, words of the expected error; None = must succeed)."""
    m = {}

    def text(name, body):
        (tmp / name).write_text(body)
        return tmp / name

    row = " ".join(["0"] * 9)
    m["bvh-frames-inf"] = (text("inf.bvh", BVH_HEAD + f"Frames: inf\nFrame Time: 0.033\n{row}\n"), ["frames"])
    m["bvh-frames-nan"] = (text("nan.bvh", BVH_HEAD + f"Frames: nan\nFrame Time: 0.033\n{row}\n"), ["frames"])
    m["bvh-frames-1e9"] = (text("many.bvh", BVH_HEAD + f"Frames: 1000000000\nFrame Time: 0.033\n{row}\n"), ["cap"])
    m["bvh-frame-time-1e-300"] = (text("fast.bvh", BVH_HEAD + f"Frames: 1\nFrame Time: 1e-300\n{row}\n"), ["fps"])
    m["bvh-frame-time-neg"] = (text("neg.bvh", BVH_HEAD + f"Frames: 1\nFrame Time: -1\n{row}\n"), ["frame time"])
    m["bvh-deep-3000"] = (text("deep.bvh", _deep_bvh(3000)), ["deep"])
    m["bvh-value-nan"] = (text("val.bvh", BVH_HEAD + "Frames: 1\nFrame Time: 0.033\n" + "nan " * 9 + "\n"), ["non-finite"])
    m["bvh-text-value"] = (text("word.bvh", BVH_HEAD + "Frames: 1\nFrame Time: 0.033\n" + "x " * 9 + "\n"), ["x"])
    m["bvh-no-frames"] = (text("none.bvh", BVH_HEAD + "Frames: 0\nFrame Time: 0.033\n"), ["no motion frames"])
    m["bvh-garbage"] = (tmp / "bin.bvh", ["bvh"])
    (tmp / "bin.bvh").write_bytes(os.urandom(4096))
    m["bvh-frames-mismatch-ok"] = (text("ok.bvh", BVH_HEAD + f"Frames: 5\nFrame Time: 0.033\n{row}\n{row}\n"), None)
    # AMASS / SMPL-X npz
    np.savez(tmp / "str.npz", poses=np.array([["a"] * 165] * 3), mocap_frame_rate=30.0)
    m["amass-string-poses"] = (tmp / "str.npz", ["poses", "numeric"])
    np.savez(tmp / "zero.npz", poses=np.zeros((0, 165)), mocap_frame_rate=30.0)
    m["amass-0-frames"] = (tmp / "zero.npz", ["no frames"])
    np.savez(tmp / "nanp.npz", poses=np.full((3, 165), np.nan), mocap_frame_rate=30.0)
    m["amass-nan"] = (tmp / "nanp.npz", ["nan"])
    np.savez(tmp / "cols.npz", poses=np.zeros((3, 7)), mocap_frame_rate=30.0)
    m["amass-7-columns"] = (tmp / "cols.npz", ["7 columns"])
    np.savez(tmp / "rate.npz", poses=np.zeros((3, 165)), mocap_frame_rate=1e9)
    m["amass-fps-1e9"] = (tmp / "rate.npz", ["fps"])
    zip_bomb(tmp / "mbomb.npz", {"poses": ("<f8", (1_000_000, 165))})  # 1.3 GB in 1.3 MB
    m["amass-zip-bomb"] = (tmp / "mbomb.npz", ["zip bomb"])
    zip_npy(tmp / "mframes.npz", {"poses": ("<f8", (5_000_000, 165), 64)}, stored=True)
    m["amass-frames-over-cap"] = (tmp / "mframes.npz", ["cap"])
    np.savez(tmp / "obj.npz", poses=np.array([object()] * 3, dtype=object))
    m["amass-pickled"] = (tmp / "obj.npz", ["pickled"])
    np.savez(tmp / "ok.npz", poses=np.zeros((4, 165)), trans=np.zeros((4, 3)), mocap_frame_rate=30.0)
    m["amass-ok"] = (tmp / "ok.npz", None)
    # Motion-X .npy
    with open(tmp / "hdr.npy", "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 9, 322)})
        f.write(b"\0" * 1000)
    m["npy-declares-1e9"] = (tmp / "hdr.npy", ["cap"])
    with open(tmp / "short.npy", "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (100, 322)})
        f.write(b"\0" * 1000)
    m["npy-truncated"] = (tmp / "short.npy", ["header declares"])
    np.save(tmp / "obj.npy", np.array([object()] * 3, dtype=object), allow_pickle=True)
    m["npy-pickled"] = (tmp / "obj.npy", ["numeric"])
    np.save(tmp / "width.npy", np.zeros((3, 5)))
    m["npy-width"] = (tmp / "width.npy", ["322"])
    # JSON
    m["json-deep-1e5"] = (text("deep.json", "[" * 100_000 + "]" * 100_000), ["nested"])
    m["json-nan"] = (text("nan.json", '[{"root_pose": [NaN, 0, 0], "body_pose": [0]}]'), ["json"])
    m["json-1e999"] = (text("big.json", '[{"root_pose": [1e999, 0, 0]}]'), ["json"])
    m["json-strings"] = (text("str.json", '["a", "b"]'), ["numeric"])
    m["json-empty-list"] = (text("empty.json", "[]"), ["no frames"])
    m["json-fps-1e9"] = (text("fps.json", json.dumps({"fps": 1e9, "frames": [{"root_pose": [0, 0, 0]}]})), ["fps"])
    m["json-bad-utf8"] = (tmp / "bin.json", ["json"])
    (tmp / "bin.json").write_bytes(b"\xff\xfe\x00[" + os.urandom(200))
    m["json-ok"] = (text("idol.json", json.dumps([{"root_pose": [0, 0, 0], "body_pose": [0.0] * 63, "trans": [0, 0, 0]}] * 3)),
                    None)
    return m


MOTION_IDS = ['amass-0-frames', 'amass-7-columns', 'amass-fps-1e9', 'amass-frames-over-cap', 'amass-nan', 'amass-ok',
              'amass-pickled', 'amass-string-poses', 'amass-zip-bomb', 'bvh-deep-3000', 'bvh-frame-time-1e-300',
              'bvh-frame-time-neg', 'bvh-frames-1e9', 'bvh-frames-inf', 'bvh-frames-mismatch-ok', 'bvh-frames-nan',
              'bvh-garbage', 'bvh-no-frames', 'bvh-text-value', 'bvh-value-nan', 'json-1e999', 'json-bad-utf8',
              'json-deep-1e5', 'json-empty-list', 'json-fps-1e9', 'json-nan', 'json-ok', 'json-strings',
              'npy-declares-1e9', 'npy-pickled', 'npy-truncated', 'npy-width']


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    m = _motions(tmp_path_factory.mktemp("motions"))
    assert sorted(m) == MOTION_IDS
    return m


@pytest.mark.parametrize("case", MOTION_IDS)
def test_hostile_motion(case, good, motions, tmp_path):
    path, words = motions[case]
    out = tmp_path / "out"
    r = idol_here("animate", good["avatar"], "--motion", path, "-o", out, "--max-frames", "2", "--size", "32", "48")
    if words is None:
        assert r.returncode == 0, r.stderr
        assert len(list(out.glob("frame_*.png"))) >= 1 and (out / "animation.mp4").is_file()
        assert "Traceback" not in r.stderr
    else:
        check_clean_error(r, tmp_path, *words, out=out)
    assert debris(tmp_path) == []


# ---------------------------------------------------------------------------------------------- group 4: camera / fit JSON

def _cameras(good) -> dict[str, tuple[str, list[str]]]:
    c = good["camera"]
    return {
        "width-1e999": (json.dumps(c).replace('"width": 64', '"width": 1e999'), ["camera"]),
        "width-huge": (json.dumps({**c, "width": 100000}), ["16384"]),
        "width-text": (json.dumps({**c, "width": "wide"}), ["width"]),
        "width-zero": (json.dumps({**c, "width": 0}), ["1x1"]),
        "width-fraction": (json.dumps({**c, "width": 10.5}), ["whole"]),
        "width-bool": (json.dumps({**c, "width": True}), ["width"]),
        "deep": ("[" * 100_000 + "]" * 100_000, ["nested"]),
        "list": ("[1, 2, 3]", ["camera"]),
        "missing-k": (json.dumps({k: v for k, v in c.items() if k != "K"}), ["camera"]),
        "k-nan": (json.dumps(c).replace("100", "NaN", 1), ["camera"]),
        "k-skew": (json.dumps({**c, "K": [[100, 5, 32], [0, 100, 48], [0, 0, 1]]}), ["skew"]),
        "k-shape": (json.dumps({**c, "K": [1, 2, 3]}), ["k"]),
        "w2c-strings": (json.dumps({**c, "world_to_camera": [["a"] * 4] * 4}), ["camera"]),
        "not-json": ("width=64", ["json"]),
        "huge-int": ('{"width": ' + "9" * 5000 + "}", ["json"]),
    }


@pytest.mark.parametrize("case", sorted(_cameras({"camera": {"width": 64}})))
def test_hostile_camera_json(case, good, tmp_path):
    text, words = _cameras(good)[case]
    (tmp_path / "cam.json").write_text(text)
    r = idol_here("render", good["avatar"], "--camera", tmp_path / "cam.json", "-o", tmp_path / "r.png")
    check_clean_error(r, tmp_path, *words)
    assert not (tmp_path / "r.png").exists()


POSES = {
    "deep": ("[" * 50_000 + "]" * 50_000, ["nested"]),
    "list": ("[1, 2]", ["object"]),
    "betas-strings": (None, ["betas"]),
    "rotation-not": (None, ["rotation"]),
    "focal-negative": (None, ["focal"]),
}


@pytest.mark.parametrize("case", sorted(POSES))
def test_hostile_pose_json(case, good, tmp_path):
    from idol_core.body import joints as J

    text, words = POSES[case]
    if text is None:
        d = {k: [0.0] * J.POSE_GROUP[g].size for k, g in J.IDOL_JSON_POSE_KEYS.items()}
        d.update(trans=[0, 0, 0], betas=[0.0] * 10, expr=[0.0] * 10,
                 camera={"R": np.eye(3).tolist(), "t": [0, 0, 0], "focal": [500, 500], "princpt": [32, 48]})
        if case == "betas-strings":
            d["betas"] = ["a"] * 10
        elif case == "rotation-not":
            d["camera"]["R"] = (2 * np.eye(3)).tolist()
        else:
            d["camera"]["focal"] = [-1, -1]
        text = json.dumps(d)
    (tmp_path / "pose.json").write_text(text)
    r = idol_here("render", good["avatar"], "--camera", good["dir"] / "cam.json", "-o", tmp_path / "r.png",
                  "--pose", tmp_path / "pose.json")
    check_clean_error(r, tmp_path, *words)


# ---------------------------------------------------------------------------------------------- group 4: SMPL-X files

def _smplx_files(tmp: Path) -> dict[str, tuple[str, bytes | None, list[str]]]:
    import pickle

    zip_bomb(tmp / "bomb.npz", {"v_template": ("<f8", (60_000_000, 3))})  # 1.4 GB in 1.4 MB
    return {
        "pkl-garbage": ("SMPLX_NEUTRAL.pkl", os.urandom(2048), ["pkl"]),
        "pkl-list": ("SMPLX_NEUTRAL.pkl", pickle.dumps([1, 2, 3]), ["list"]),
        "pkl-evil": ("SMPLX_NEUTRAL.pkl", b"cos\nsystem\n(S'true'\ntR.", ["refusing"]),
        "pkl-empty": ("SMPLX_NEUTRAL.pkl", b"", ["pkl"]),
        "npz-missing-keys": ("SMPLX_NEUTRAL.npz", None, ["missing"]),
        "npz-bad-shapes": ("SMPLX_NEUTRAL.npz", None, ["shapes"]),
        "npz-bomb": ("SMPLX_NEUTRAL.npz", (tmp / "bomb.npz").read_bytes(), ["zip bomb"]),
    }


@pytest.fixture(scope="module")
def smplx_files(tmp_path_factory):
    return _smplx_files(tmp_path_factory.mktemp("smplx"))


@pytest.mark.parametrize("case", ["pkl-garbage", "pkl-list", "pkl-evil", "pkl-empty", "npz-missing-keys",
                                  "npz-bad-shapes", "npz-bomb"])
def test_hostile_smplx_file(case, good, smplx_files, tmp_path):
    from idol_core.body import joints as J

    name, data, words = smplx_files[case]
    d = tmp_path / "smplx"
    d.mkdir()
    if case == "npz-missing-keys":
        np.savez(d / name, v_template=np.zeros((10, 3)))
    elif case == "npz-bad-shapes":
        np.savez(d / name, v_template=np.zeros((10, 3)), f=np.array([[0, 1, 99]]), shapedirs=np.zeros((10, 3, 10)),
                 J_regressor=np.zeros((J.NUM_JOINTS, 7)), weights=np.zeros((10, J.NUM_JOINTS)),
                 kintree_table=np.zeros((2, J.NUM_JOINTS), np.int64))
    else:
        (d / name).write_bytes(data)
    avatar = write_avatar(tmp_path / "avatar.npz", good["arrays"], {**good["header"], "body_name": "smplx_neutral"})
    r = idol_here("animate", avatar, "-o", tmp_path / "out", "--smplx-dir", d, "--max-frames", "1", "--size", "32", "48")
    check_clean_error(r, tmp_path, *words, out=tmp_path / "out")


# ---------------------------------------------------------------------------------------------- group 4: photos

def _photos(tmp: Path) -> dict[str, tuple[Path, list[str]]]:
    import struct
    import zlib

    def png(w, h, idat: bytes) -> bytes:
        def chunk(t, d):
            return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
        return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + \
            chunk(b"IDAT", idat) + chunk(b"IEND", b"")

    out = {}
    (tmp / "empty.jpg").write_bytes(b"")
    out["empty"] = (tmp / "empty.jpg", ["empty"])
    (tmp / "text.jpg").write_text("not an image")
    out["text"] = (tmp / "text.jpg", ["cannot read"])
    (tmp / "pixels.png").write_bytes(png(60000, 60000, zlib.compress(b"\0" * 1000)))
    out["pixel-bomb"] = (tmp / "pixels.png", ["megapixels"])
    full = (PHOTO.parent / "skimage_astronaut.png").read_bytes()
    (tmp / "cut.png").write_bytes(full[: len(full) // 3])
    out["truncated"] = (tmp / "cut.png", ["corrupt"])
    return out


@pytest.mark.parametrize("case", ["empty", "text", "pixel-bomb", "truncated"])
def test_hostile_photo(case, tmp_path):
    path, words = _photos(tmp_path)[case]
    r = idol_here("reconstruct", path, "-o", tmp_path / "out", "--model", "baseline", "--num-gaussians", "1000")
    check_clean_error(r, tmp_path, *words, out=tmp_path / "out")


# ---------------------------------------------------------------------------------------------- peak memory

PEAK_MB = 1024


def _memory_cases(good, tmp: Path) -> dict[str, tuple[list, list[str] | None]]:
    """Hostile files of at most 2 MB each -> (idol arguments, words of the error or None = a result)."""
    import OpenImageIO as oiio

    av, cam = good["avatar"], good["dir"] / "cam.json"
    anim = ["--max-frames", "2", "--size", "32", "48"]
    zip_bomb(tmp / "avatar_bomb.npz", {"means": ("<f4", (120_000_000, 3))})  # 1.4 GB
    zip_bomb(tmp / "motion_bomb.npz", {"poses": ("<f8", (1_200_000, 165))})  # 1.6 GB
    zip_bomb(tmp / "SMPLX_NEUTRAL.npz", {"v_template": ("<f8", (60_000_000, 3))})
    (tmp / "smplx").mkdir()
    (tmp / "SMPLX_NEUTRAL.npz").rename(tmp / "smplx" / "SMPLX_NEUTRAL.npz")
    smplx_avatar = write_avatar(tmp / "smplx_avatar.npz", good["arrays"], {**good["header"], "body_name": "smplx_neutral"})
    # the most frames the caps let through, in ~1 MB: retargeted in full (a complete result)
    rng = np.random.default_rng(0)
    poses = np.zeros((36_000, 165))
    hit = rng.random(poses.size) < 1 / 55
    poses.flat[hit] = rng.standard_normal(hit.sum()) * 0.1
    np.savez_compressed(tmp / "longest.npz", poses=poses, trans=np.zeros((36_000, 3)), mocap_frame_rate=np.array(120.0))
    one = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n" \
          "End Site\n{\nOFFSET 0 10 0\n}\n}\nMOTION\nFrames: {n}\nFrame Time: 0.0083333\n"
    (tmp / "too_long.bvh").write_text(one.replace("{n}", "170000") + "0 0 0 0 0 0\n" * 170_000)
    (tmp / "declares.bvh").write_text(one.replace("{n}", "1000000000") + "0 0 0 0 0 0\n")
    with open(tmp / "rows.npy", "wb") as f:
        f.write(npy_header("<f8", (10 ** 9, 322)) + bytes(1 << 20))
    (tmp / "deep.json").write_text("[" * 1_000_000 + "]" * 1_000_000)
    (tmp / "deep_cam.json").write_text("{\"a\":" * 150_000 + "1" + "}" * 150_000)
    spec = oiio.ImageSpec(7000, 7000, 3, oiio.UINT8)  # 49 MP of flat grey in ~160 kB
    out = oiio.ImageOutput.create(str(tmp / "pixels.png"))
    out.open(str(tmp / "pixels.png"), spec)
    out.write_image(np.full((7000, 7000, 3), 128, np.uint8))
    out.close()
    o = str(tmp / "out")
    return {
        "avatar-zip-bomb-1.4GB": (["animate", tmp / "avatar_bomb.npz", "-o", o, *anim], ["zip bomb"]),
        "motion-zip-bomb-1.6GB": (["animate", av, "--motion", tmp / "motion_bomb.npz", "-o", o, *anim], ["zip bomb"]),
        "smplx-zip-bomb-1.4GB": (["animate", smplx_avatar, "--smplx-dir", tmp / "smplx", "-o", o, *anim], ["zip bomb"]),
        "amass-36000-frames": (["animate", av, "--motion", tmp / "longest.npz", "-o", o, *anim], None),
        "bvh-170000-frames": (["animate", av, "--motion", tmp / "too_long.bvh", "-o", o, *anim], ["cap"]),
        "bvh-declares-1e9": (["animate", av, "--motion", tmp / "declares.bvh", "-o", o, *anim], ["cap"]),
        "npy-declares-1e9-rows": (["animate", av, "--motion", tmp / "rows.npy", "-o", o, *anim], ["cap"]),
        "json-1e6-deep": (["animate", av, "--motion", tmp / "deep.json", "-o", o, *anim], ["nested"]),
        "camera-150000-deep": (["render", av, "--camera", tmp / "deep_cam.json", "-o", tmp / "r.png"], ["nested"]),
        "png-49-megapixels": (["reconstruct", tmp / "pixels.png", "-o", o + "_r", "--model", "baseline"], ["no person"]),
    }


def test_peak_memory_on_hostile_files(good, tmp_path):
    """Each case in a forked child of one interpreter (tests/forkrun.py), peak RSS from wait4."""
    from hostile import completed, forkrun

    (tmp_path / "files").mkdir()
    cases = _memory_cases(good, tmp_path / "files")
    hostile = [p for p in (tmp_path / "files").rglob("*") if p.is_file() and p.name not in ("smplx_avatar.npz",)]
    assert len(hostile) == 10 and max(p.stat().st_size for p in hostile) <= 2 << 20
    results = forkrun([argv for argv, _ in cases.values()], tmp_path)
    report = []
    for (name, (_, words)), res in zip(cases.items(), results):
        report.append(f"{name}: {res['peak_mb']:.0f} MB, rc {res['rc']}, {res['seconds']:.1f} s")
        if words is None:
            assert res["rc"] == 0, (name, res["stderr"])
        else:
            assert_one_line_error(completed(res), *words)
        assert res["peak_mb"] <= PEAK_MB, (name, res["peak_mb"])
    print("\npeak memory per hostile file:\n  " + "\n  ".join(report))
    assert len(results) == len(cases)
    assert debris(tmp_path / "files") == []

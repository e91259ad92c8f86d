"""Issue 19, the Blender operators: every operator that reads a file or runs a job, given a bad
file or a bad path, reports ONE error line (no "Unexpected error", no traceback logged) and
leaves the scene as it was: the same objects, data-blocks and actions, the rig unposed and
unanimated. One table of cases; each builds a small real avatar (3000 Gaussians on the free
body), makes the hostile input in tmp_path, then calls the operator as a script would."""
from __future__ import annotations

import logging
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from conftest import ROOT

sys.path.append(str(ROOT / "tests"))
from hostile import zip_bomb  # noqa: E402  (the battery's zip bomb maker: numpy + zlib only)

DATA = ("objects", "meshes", "armatures", "actions", "images", "materials", "node_groups", "cameras",
        "collections", "textures", "worlds", "pointclouds")


@pytest.fixture(scope="module")
def avatar_file(tmp_path_factory):
    from idol_core.avatar.avatar import save_avatar
    from idol_core.avatar.build import build_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv

    body = load_body("free")
    s = sample_surface_by_uv(body, 3000, seed=0)
    av = build_avatar(body, s, colors=s.uv[:, [0, 1, 0]], betas=np.zeros(body.num_betas))
    path = tmp_path_factory.mktemp("avatar") / "avatar.npz"
    save_avatar(path, av)
    s1 = sample_surface_by_uv(body, 1000, seed=1)
    small = build_avatar(body, s1, colors=s1.uv[:, [0, 1, 0]], betas=np.zeros(body.num_betas))
    save_avatar(path.with_name("other.npz"), small)
    return path


@pytest.fixture
def scene_with_avatar(addon, avatar_file, tmp_path):
    """A saved .blend (// paths resolve into tmp_path) with one avatar, its rig active."""
    from idol_core.avatar.avatar import load_avatar
    from idol_core.body import load_body

    from idol_blender.scene import build_avatar_objects
    from idol_blender.scene import layout as L

    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    rig, splats = build_avatar_objects(load_avatar(avatar_file), "av", body=load_body("free"))
    rig[L.PROP_AVATAR_FILE] = str(avatar_file)
    bpy.context.view_layer.objects.active = rig
    return rig, splats


def state() -> dict:
    """What a failed operator must not change."""
    rig = bpy.data.objects.get("av_rig")
    out = {k: sorted(x.name for x in getattr(bpy.data, k)) for k in DATA}
    out["frame"] = bpy.context.scene.frame_current
    if rig is not None:
        ad = rig.animation_data
        out["rig_action"] = ad.action.name if ad and ad.action else None
        out["pose"] = [tuple(round(v, 6) for v in pb.rotation_quaternion) for pb in rig.pose.bones]
        out["rig_keys"] = sorted(rig.keys())
    return out


# ---------------------------------------------------------------------------------------- hostile files

def _bvh(frames: str = "1", frame_time: str = "0.0333", body: str = "0 0 0 0 0 0\n") -> str:
    return ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            f"Yrotation\nEnd Site\n{{\nOFFSET 0 10 0\n}}\n}}\nMOTION\nFrames: {frames}\nFrame Time: {frame_time}\n{body}")


def _deep_bvh(depth: int) -> str:
    head = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    inner = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(1, depth))
    return head + inner + "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * depth + "MOTION\nFrames: 1\nFrame Time: 0.03\n" \
        + " ".join(["0"] * 3 * depth) + "\n"


def motion_file(tmp: Path, kind: str) -> Path:
    files = {
        "bvh-garbage": ("m.bvh", b"this is not a BVH file\n\x00\xff"),
        "bvh-frames-nan": ("m.bvh", _bvh("nan").encode()),
        "bvh-frames-inf": ("m.bvh", _bvh("inf").encode()),
        "bvh-frame-time-1e-300": ("m.bvh", _bvh("1", "1e-300").encode()),
        "bvh-deep-3000": ("m.bvh", _deep_bvh(3000).encode()),
        "bvh-empty": ("m.bvh", b""),
        "fbx-garbage": ("m.fbx", b"Kaydara FBX Binary  \x00\x1a\x00garbage"),
        "json-deep": ("m.json", b"[" * 100_000 + b"]" * 100_000),
        "json-not-json": ("m.json", b"{poses: [1, 2"),
        "npy-garbage": ("m.npy", b"\x93NUMPY garbage"),
    }
    if kind == "npz-wrong-keys":
        np.savez(tmp / "m.npz", foo=np.zeros(3))
        return tmp / "m.npz"
    if kind == "npz-string-poses":
        np.savez(tmp / "m.npz", poses=np.array(["a", "b"]), trans=np.zeros((2, 3)), mocap_frame_rate=np.array(30.0))
        return tmp / "m.npz"
    if kind == "npz-zip-bomb":
        return zip_bomb(tmp / "m.npz", {"poses": ("<f8", (1_200_000, 165))})
    if kind == "missing":
        return tmp / "nothing_here.bvh"
    if kind == "folder":
        (tmp / "a_folder.bvh").mkdir()
        return tmp / "a_folder.bvh"
    name, data = files[kind]
    (tmp / name).write_bytes(data)
    return tmp / name


MOTIONS = ["bvh-garbage", "bvh-frames-nan", "bvh-frames-inf", "bvh-frame-time-1e-300", "bvh-deep-3000", "bvh-empty",
           "fbx-garbage", "json-deep", "json-not-json", "npy-garbage", "npz-wrong-keys", "npz-string-poses",
           "npz-zip-bomb", "missing", "folder"]


def _retarget(op: str, kind: str):
    def setup(tmp, rig, splats):
        rs = bpy.context.scene.idol.retarget
        rs.source_type = 'FILE'
        rs.filepath = str(motion_file(tmp, kind))
        return lambda: getattr(bpy.ops.idol, op)()
    return setup


def _avatar_file(kind: str, then: str):
    """Edit Shape / Apply Shape with the rig's avatar file replaced by a bad one."""
    def setup(tmp, rig, splats):
        from idol_blender.scene import layout as L

        p = tmp / "bad_avatar.npz"
        if kind == "missing":
            p = tmp / "gone.npz"
        elif kind == "garbage":
            p.write_bytes(b"PK\x03\x04 not a zip")
        elif kind == "zip-bomb":
            zip_bomb(p, {"means": ("<f4", (120_000_000, 3))})
        elif kind == "other-avatar":  # a real avatar with another number of Gaussians
            p = Path(rig[L.PROP_AVATAR_FILE]).with_name("other.npz")
        if then == "apply":
            assert bpy.ops.idol.init_shape() == {'FINISHED'}   # sliders from the good file first
        rig[L.PROP_AVATAR_FILE] = str(p)
        return lambda: getattr(bpy.ops.idol, "init_shape" if then == "init" else "apply_shape")()
    return setup


def _under_a_file(tmp: Path, name: str) -> str:
    (tmp / "plain_file").write_text("x")
    return str(tmp / "plain_file" / name)


def _export_ply(where: str, what: str = 'CURRENT'):
    def setup(tmp, rig, splats):
        path = {"under-file": _under_a_file(tmp, "x.ply"), "folder": str(tmp)}[where]
        return lambda: bpy.ops.idol.export_ply(filepath=path, what=what)
    return setup


def _export_texture(where: str):
    def setup(tmp, rig, splats):
        path = {"under-file": _under_a_file(tmp, "t.png"), "folder": str(tmp) + "/"}[where]
        return lambda: bpy.ops.idol.export_texture(filepath=path, size=64)
    return setup


def _apply_texture(kind: str):
    def setup(tmp, rig, splats):
        if kind == "missing-file":
            (tmp / "tex.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
            img = bpy.data.images.load(str(tmp / "tex.png"))
        else:
            img = None
        name = img.name if img else "No Such Image"
        return lambda: bpy.ops.idol.apply_texture(image=name)
    return setup


def _render(kind: str):
    def setup(tmp, rig, splats):
        scene = bpy.context.scene
        if kind != "no-camera":
            cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
            scene.collection.objects.link(cam)
            cam.location = (0, -4, 1)
            cam.rotation_euler = (1.5708, 0, 0)
            scene.camera = cam
        scene.render.resolution_x, scene.render.resolution_y = 32, 48
        if kind == "folder-under-file":
            return lambda: bpy.ops.idol.render_splats(to_image=False, to_files=True, blocking=True,
                                                      directory=_under_a_file(tmp, "frames") + "/")
        return lambda: bpy.ops.idol.render_splats(blocking=True)
    return setup


def _display(kind: str):
    def setup(tmp, rig, splats):
        splats.modifiers.remove(splats.modifiers["IDOL Splats"])
        return lambda: bpy.ops.idol.display_mode(mode='GAUSSIAN')
    return setup


def _reconstruct(kind: str):
    def setup(tmp, rig, splats):
        s = bpy.context.scene.idol
        if kind == "file-gone":
            (tmp / "p.png").write_bytes((ROOT / "examples" / "photos" / "skimage_astronaut.png").read_bytes())
            s.image = bpy.data.images.load(str(tmp / "p.png"))
            (tmp / "p.png").unlink()
        elif kind == "corrupt-file":
            (tmp / "p.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated jpeg")
            s.image = bpy.data.images.load(str(tmp / "p.jpg"))
        elif kind == "output-is-a-file":
            s.image = bpy.data.images.load(str(ROOT / "examples" / "photos" / "skimage_astronaut.png"))
            s.avatar_name = "blocked"
            (tmp / "idol_blocked").write_text("a file where the output folder goes")
        elif kind == "bad-checkpoint":
            bpy.context.preferences.addons["idol_blender"].preferences.checkpoint_path = str(tmp / "model.safetensors")
            (tmp / "model.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{garbage")
            s.image = bpy.data.images.load(str(ROOT / "examples" / "photos" / "skimage_astronaut.png"))
        return lambda: bpy.ops.idol.reconstruct()
    return setup


CASES = {
    **{f"retarget-bake-{k}": _retarget("retarget_bake", k) for k in MOTIONS},
    **{f"retarget-detect-{k}": _retarget("retarget_detect", k) for k in
       ("bvh-garbage", "bvh-deep-3000", "fbx-garbage", "json-deep", "npz-zip-bomb", "missing")},
    **{f"edit-shape-{k}": _avatar_file(k, "init") for k in ("missing", "garbage", "zip-bomb")},
    **{f"apply-shape-{k}": _avatar_file(k, "apply") for k in ("missing", "zip-bomb", "other-avatar")},
    "export-ply-under-a-file": _export_ply("under-file"),
    "export-ply-folder": _export_ply("folder"),
    "export-ply-range-under-a-file": _export_ply("under-file", 'RANGE'),
    "export-texture-under-a-file": _export_texture("under-file"),
    "export-texture-folder": _export_texture("folder"),
    "apply-texture-unreadable-image": _apply_texture("missing-file"),
    "apply-texture-no-image": _apply_texture("none"),
    "render-no-camera": _render("no-camera"),
    "render-folder-under-a-file": _render("folder-under-file"),
    "display-no-modifier": _display("none"),
    "reconstruct-photo-file-gone": _reconstruct("file-gone"),
    "reconstruct-corrupt-photo": _reconstruct("corrupt-file"),
    "reconstruct-output-is-a-file": _reconstruct("output-is-a-file"),
    "reconstruct-bad-checkpoint": _reconstruct("bad-checkpoint"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_failing_operator_reports_one_line_and_leaves_the_scene(case, scene_with_avatar, tmp_path, caplog):
    rig, splats = scene_with_avatar
    call = CASES[case](tmp_path, rig, splats)
    before = state()
    caplog.set_level(logging.ERROR, logger="idol_blender")
    with pytest.raises(RuntimeError) as info:  # bpy.ops: CANCELLED + an ERROR report -> RuntimeError
        call()
    msg = str(info.value).strip()
    assert msg.startswith("Error: ") and "\n" not in msg, msg
    assert "Unexpected error" not in msg and "Traceback" not in msg, msg
    assert not [r for r in caplog.records if r.exc_info], [r.getMessage() for r in caplog.records]
    assert state() == before, case
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".") and p.name != ".blend1"]

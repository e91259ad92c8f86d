"""idol_core.data (no bpy): the HuGe100K camera ring, synthetic recipes (deterministic, uniform
shape), UV painting, clothing offsets, the dataset writer / readers (ours and the authors'
pickled .npy + mp4 layout), the split rule, scan placement."""
from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from idol_core.body import BodyModel, load_body
from idol_core.body import joints as J
from idol_core.body.params import full_pose_from_params
from idol_core.data import cameras as CAM
from idol_core.data import garments as G
from idol_core.data import huge100k as H
from idol_core.data import patterns as PT
from idol_core.data import scans as SC
from idol_core.data import synthetic as S
from idol_core.data.regions import PART_INDEX, part_labels
from idol_core.data.sheet import grid, subject_sheet
from idol_core.data.uvraster import rasterize_uv


@pytest.fixture(scope="module")
def body():
    return load_body("free")


@pytest.fixture(scope="module")
def model(body):
    return BodyModel(body, dtype=torch.float64)


# --------------------------------------------------------------------------- cameras

def test_ring_geometry():
    ring = CAM.huge100k_ring()
    assert ring.num_views == 24 and (ring.width, ring.height) == (640, 896)
    c = ring.centers()
    assert np.allclose(np.hypot(c[:, 0], c[:, 2]), 2.65) and np.allclose(c[:, 1], -0.45)
    az = np.degrees(np.arctan2(c[:, 0], c[:, 2]))
    assert np.allclose(np.diff(np.unwrap(np.radians(az))), np.radians(15.0))
    assert np.allclose(c[0], [0.0, -0.45, 2.65])  # view 0 in front of the body (which faces +z)
    assert ring.front_view == 0 and np.allclose(ring.intrinsics, [1120, 1120, 320, 448])
    for m in ring.world_to_camera:
        r = m[:3, :3]
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        # OpenCV: +z looks at the ring axis, +y points down (world -y)
        cam_axis = m[:3, :3].T @ np.array([0, 0, 1.0])
        centre = -r.T @ m[:3, 3]
        to_axis = np.array([0, -0.45, 0]) - centre
        assert np.allclose(cam_axis, to_axis / np.linalg.norm(to_axis))
        assert np.allclose(m[:3, :3].T @ np.array([0, 1.0, 0]), [0, -1.0, 0])


def test_front_view_projection_conventions():
    ring = CAM.huge100k_ring()
    uv, z = ring.project(np.array([[0.0, -0.45, 0.0], [0.3, -0.45, 0.0], [0.0, 0.2, 0.0]]), 0)
    assert np.allclose(uv[0], [320, 448]) and np.allclose(z, 2.65)
    assert uv[1, 0] > 320  # the body's left (+x) is on the image's right, seen from the front
    assert uv[2, 1] < 448  # up in the world is up in the image (smaller row)


def test_ring_scaled_resolutions():
    half = CAM.huge100k_ring(320, 448)
    assert np.allclose(half.intrinsics[0], [560, 560, 160, 224])
    assert np.allclose(half.world_to_camera, CAM.huge100k_ring().world_to_camera)
    tiny = CAM.huge100k_ring(64, 96, num_views=4)
    assert tiny.num_views == 4 and np.allclose(tiny.azimuth_deg, [0, 90, 180, 270])
    assert np.allclose(tiny.intrinsics[0], [112, 112, 32, 48])  # min(64/640, 96/896) = 0.1
    assert CAM.parse_resolution("320x448") == (320, 448)
    with pytest.raises(ValueError):
        CAM.parse_resolution("320 by 448")


def test_ring_lens_scale_keeps_the_person_size_and_changes_the_perspective():
    """Another lens from another distance: the focal and the radius scale together, so a point
    on the plane through the ring's axis lands on the same pixel; one nearer the camera does not."""
    base, long = CAM.huge100k_ring(320, 448), CAM.huge100k_ring(320, 448, lens_scale=2.0)
    assert np.allclose(long.intrinsics[0], [1120, 1120, 160, 224])
    assert np.allclose(np.linalg.norm(long.centers()[:, [0, 2]], axis=1), 2 * np.linalg.norm(base.centers()[:, [0, 2]], axis=1))
    plane = np.array([[0.3, 0.2, 0.0], [-0.2, -1.2, 0.0]])
    assert np.allclose(long.project(plane, 0)[0], base.project(plane, 0)[0])
    near = np.array([[0.3, 0.2, 0.4]])  # 40 cm towards the front camera: bigger through the wide lens
    assert base.project(near, 0)[0][0, 0] > long.project(near, 0)[0][0, 0] > 160
    with pytest.raises(ValueError, match="lens_scale"):
        CAM.huge100k_ring(lens_scale=0.0)


def test_front_view_frames_the_body(body, model):
    """The zero-shape body fills ~82 % of the height; sampled subjects (any shape within the height
    range, A-poses and motion poses, centred by their transl) stay inside the 640 x 896 frame."""
    ring = CAM.huge100k_ring()
    v = model().vertices[0].numpy()
    uv, _ = ring.project(v, 0)
    assert 0.75 < (uv[:, 1].max() - uv[:, 1].min()) / 896 < 0.9
    assert abs(0.5 * (uv[:, 1].max() + uv[:, 1].min()) - 448) < 30
    for k in range(12):
        rec = S.sample_recipe(5, k, body)
        assert 1.45 <= S.rest_height(body, np.array(rec.betas)) <= 1.9
        m = S.build_subject(rec, body, model, texture=False)
        uv, _ = ring.project(m.vertices, 0)
        assert uv[:, 1].min() > 5 and uv[:, 1].max() < 891 and uv[:, 0].min() > 5 and uv[:, 0].max() < 635, (k, rec.pose_source)
        assert abs(0.5 * (uv[:, 1].max() + uv[:, 1].min()) - 448) < 25


# --------------------------------------------------------------------------- recipes

def test_recipes_deterministic_and_shard_independent(body):
    a = S.sample_recipe(7, 3, body).to_json()
    S.sample_recipe(7, 11, body)  # other subjects drawn in between change nothing
    assert S.sample_recipe(7, 3, body).to_json() == a
    assert S.sample_recipe(7, 4, body).to_json() != a
    assert S.sample_recipe(8, 3, body).to_json() != a
    r = S.SubjectRecipe.from_dict(json.loads(a))
    assert r.to_json() == a and r.name == "syn_000003"


def test_shape_sampling_is_uniform(body):
    rng = np.random.default_rng(0)
    b = S.sample_betas(rng, 20, 2.0)
    assert b.shape == (20,)
    x = np.concatenate([S.sample_betas(rng, 20, 2.0) for _ in range(2000)])
    assert x.min() >= -2.0 and x.max() <= 2.0
    assert abs(x.std() - 4 / np.sqrt(12)) < 0.02  # uniform on [-2, 2]: sd 1.155 (a unit normal: 1)
    hist, _ = np.histogram(x, bins=8, range=(-2, 2))
    assert hist.min() > 0.9 * hist.mean()  # flat, not long-tailed
    rec = np.array([S.sample_recipe(1, k, body, S.RecipeConfig(apose_fraction=1.0)).betas for k in range(60)])
    assert rec.shape == (60, body.num_betas) and np.abs(rec).max() <= 2.0 and (np.abs(rec) > 1.5).mean() > 0.15


def test_pose_mix_and_motion_poses(body):
    kinds = [S.sample_recipe(2, k, body).pose_kind for k in range(80)]
    frac = kinds.count("apose") / len(kinds)
    assert 0.65 < frac < 0.93, frac
    varied = [S.sample_recipe(2, k, body) for k in range(80) if kinds[k] == "motion"]
    assert varied and all("cmu_01_01" in r.pose_source for r in varied)
    # heading removed: the body still faces the front camera (+z)
    from idol_core.rotations import axis_angle_to_matrix

    for r in varied:
        rot = axis_angle_to_matrix(torch.tensor([r.full_pose[0]], dtype=torch.float64))[0].numpy()
        fwd = rot @ np.array([0, 0, 1.0])
        assert abs(np.arctan2(fwd[0], fwd[2])) < 1e-6


def test_apose_and_mirror():
    rng = np.random.default_rng(0)
    p = S.apose(rng)
    li, ri = J.JOINT_INDEX["left_shoulder"], J.JOINT_INDEX["right_shoulder"]
    assert p[li, 2] < -0.7 and p[ri, 2] > 0.7  # both arms lowered
    m = S.mirror_pose(p)
    assert np.allclose(m[li], p[ri] * [1, -1, -1]) and np.allclose(S.mirror_pose(m), p)


# --------------------------------------------------------------------------- UV painting

def test_uv_raster_square():
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    r = rasterize_uv(uv, np.array([[0, 1, 2], [0, 2, 3]]), 16)
    assert r.coverage.all()
    vals = r.interpolate(uv, np.array([[0, 1, 2], [0, 2, 3]]))  # linear in u, v: exact
    u_c = (r.cols + 0.5) / 16
    v_c = 1 - (r.rows + 0.5) / 16
    assert np.allclose(vals[:, 0], u_c, atol=1e-6) and np.allclose(vals[:, 1], v_c, atol=1e-6)
    img = r.to_image(vals[:, :1], fill=-1.0, dilation=2)
    assert img.shape == (16, 16, 1) and img.min() >= 0


def _texel_colour(body, tex, point, part, size=256):
    """Colour of the most forward texel of `part` within 1.5 cm of (x, y) = point[:2]."""
    raster, p, parts, _ = S.texel_data(body, size)
    near = (np.hypot(p[:, 0] - point[0], p[:, 1] - point[1]) < 0.015) & (parts == PART_INDEX[part])
    assert near.any(), f"no {part} texel near {point}"
    i = np.flatnonzero(near)[np.argmax(p[near, 2])]
    return tex[raster.rows[i], raster.cols[i]]


def test_uv_painting_puts_garments_where_expected(body):
    lm = S.body_landmarks(body)
    solid = lambda c: G.Fabric(c, (1.0, 1.0, 1.0))  # noqa: E731
    garments = [
        G.Garment("bottom", "trousers", solid((0.0, 0.0, 1.0)), {"waist": lm.waist_y, "length": 0.95}),
        G.Garment("top", "tshirt", solid((1.0, 0.0, 0.0)), {"sleeve": 0.3, "hem": lm.hip_y + 0.08, "neck_depth": 0.02}),
        G.Garment("shoes", "sneaker", G.Fabric((0.0, 1.0, 0.0), (0.0, 1.0, 0.0)), {"height": lm.ankle_y + 0.04}),
        G.Garment("hair", "short", solid((0.0, 0.0, 0.0)), {"fringe": 0.0}),
    ]
    rec = S.sample_recipe(0, 0, body, S.RecipeConfig(apose_fraction=1.0, texture_size=256))
    rec.garments, rec.skin_rgb = garments, (0.8, 0.6, 0.5)
    tex = S.paint_texture(rec, body)
    assert tex.shape == (256, 256, 3) and tex.dtype == np.float32
    near = lambda c, ref: np.abs(np.asarray(c) - ref).max() < 0.12  # noqa: E731  (fabric grain +-4 %)
    assert near(_texel_colour(body, tex, (0.0, lm.chest_y, 0.12), "torso"), (1, 0, 0))  # chest: top
    assert near(_texel_colour(body, tex, (0.12, lm.knee_y + 0.15, 0.06), "leg"), (0, 0, 1))  # thigh: trousers
    assert near(_texel_colour(body, tex, (0.16, lm.floor_y + 0.03, 0.12), "foot"), (0, 1, 0))  # foot: shoe
    assert near(_texel_colour(body, tex, (0.0, lm.head_top_y - 0.005, 0.03), "head"), (0, 0, 0))  # crown: hair
    forearm = _texel_colour(body, tex, (0.6, lm.shoulder_y, 0.03), "arm")  # below a short sleeve: skin
    assert near(forearm, (0.8, 0.6, 0.5))
    cheek = _texel_colour(body, tex, (0.05, lm.eye_y - 0.035, 0), "head")
    assert near(cheek, (0.8, 0.6, 0.5))


def test_region_labels_from_skinning(body):
    lab = part_labels(body.lbs_weights)
    v = body.v_template
    assert lab[np.argmax(v[:, 1])] == PART_INDEX["head"]
    assert lab[np.argmax(v[:, 0])] == PART_INDEX["hand"]
    assert lab[np.argmin(v[:, 1])] == PART_INDEX["foot"]


def test_patterns():
    p = np.random.default_rng(0).uniform(-0.3, 0.3, (2000, 3))
    f = PT.Field(p, uv=p[:, :2])
    for kind in PT.PATTERNS:
        m = PT.pattern_mix(kind, f, {"scale": 0.04, "seed": 3, "centre": (0, 0, 0), "size": 0.1})
        assert m.shape == (2000,) and m.min() >= 0 and m.max() <= 1
        if kind != "solid":
            assert 0.02 < m.mean() < 0.98, kind
    assert len(PT.MONK_SKIN_TONES) == 10
    lum = [np.dot(c, (0.3, 0.59, 0.11)) for c in PT.MONK_SKIN_TONES]
    assert lum[0] > 0.85 and lum[-1] < 0.2  # light to dark


def test_build_subject(body, model):
    rec = S.sample_recipe(3, 5, body, S.RecipeConfig(texture_size=256))
    m = S.build_subject(rec, body, model)
    assert m.vertices.shape == body.v_template.shape and np.isfinite(m.vertices).all()
    assert 0.0 < m.extra["max_offset_m"] < 0.3
    # the SMPL-X parameters describe the (unclothed) body: posing with them gives body_vertices
    pose = torch.as_tensor(full_pose_from_params(m.params))[None]
    out = model(betas=torch.as_tensor(m.params["betas"])[None], full_pose=pose, transl=torch.as_tensor(m.params["transl"])[None])
    assert np.allclose(out.vertices[0].numpy(), m.body_vertices, atol=1e-6)
    # clothing moves the surface only a little, never the hands
    hands = part_labels(body.lbs_weights) == PART_INDEX["hand"]
    off = np.linalg.norm(m.vertices - m.body_vertices, axis=1)
    assert off[hands].max() < 0.02 and np.median(off) < 0.02


def test_skirt_flares(body, model):
    lm = S.body_landmarks(body)
    skirt = G.Garment("skirt", "skirt", G.Fabric((1, 0, 0), (1, 1, 1)), {"waist": lm.waist_y, "length": 0.6, "flare": 0.25})
    part = part_labels(body.lbs_weights)
    rest = body.v_template
    off = G.garment_offsets([skirt], rest, rest, body.faces, part, lm)
    moved = rest + off
    below = (G.garment_mask(skirt, rest, part, lm)) & (rest[:, 1] < lm.crotch_y - 0.15)
    # the two leg tubes become one cone: something covers the front centre line, and it is wider
    front = moved[below]
    assert np.abs(front[:, 0]).min() < 0.02 and np.abs(front[:, 0]).max() > np.abs(rest[below, 0]).max() + 0.03


# --------------------------------------------------------------------------- parameters, split

def test_params_vector_layout():
    assert H.VECTOR_SIZE == 189 and [k for k, _ in H.VECTOR_LAYOUT][:3] == ["scale", "transl", "global_orient"]
    rng = np.random.default_rng(0)
    params = {k: rng.normal(size=n) for k, n in H.VECTOR_LAYOUT}
    vec = H.params_to_vector(params)
    assert vec[0] == params["scale"][0] and np.allclose(vec[1:4], params["transl"]) and np.allclose(vec[-10:], params["expression"])
    back = H.vector_to_params(vec)
    assert all(np.allclose(back[k], params[k]) for k in params)
    p20 = {"betas": np.arange(20.0)}
    assert np.allclose(H.vector_to_params(H.params_to_vector(p20))["betas"], np.arange(10.0))
    assert H.params_to_vector({})[0] == 1.0  # scale defaults to 1


def test_split_rule():
    assert H.split_counts(100_000) == (10, 50) and H.split_counts(600) == (10, 50)
    assert H.split_counts(120) == (2, 10) and H.split_counts(11) == (0, 0)
    n = 1000
    splits = [H.split_of(i, n) for i in range(n)]
    assert splits[-50:] == ["test"] * 50 and splits[-60:-50] == ["val"] * 10 and set(splits[:-60]) == {"train"}


# --------------------------------------------------------------------------- writer / readers

def _fake_views(n, h=96, w=64, seed=0):
    rng = np.random.default_rng(seed)
    return [np.clip(rng.uniform(size=(h, w, 3)), 0, 1).astype(np.float32) for _ in range(n)]


def _write_ours(root, k, n_views=4, views_format="png"):
    ring = CAM.huge100k_ring(64, 96, n_views)
    views = _fake_views(n_views, seed=k)
    masks = [np.ones((96, 64), np.float32) * 0.5 for _ in range(n_views)]
    params = {"betas": np.full(20, 0.1 * k), "global_orient": np.zeros(3), "body_pose": np.zeros(63), "transl": np.zeros(3)}
    folder = root / f".tmp-syn_{k:06d}-1"
    H.write_subject(folder, views[0], views, masks, params, ring.world_to_camera, ring.intrinsics,
                    {"name": f"syn_{k:06d}", "index": k, "front_view": 0}, views_format=views_format)
    folder.rename(root / f"syn_{k:06d}")
    return views


def test_ours_writer_reader_and_dataset(tmp_path):
    for k in range(3):
        _write_ours(tmp_path, k)
    (tmp_path / "syn_000009").mkdir()  # an incomplete folder (no meta.json) is ignored
    idx = H.write_index(tmp_path, num_subjects=3)
    assert [s["name"] for s in idx["subjects"]] == ["syn_000000", "syn_000001", "syn_000002"]
    recs = H.list_subjects(tmp_path)
    assert len(recs) == 3 and recs[0].layout == "ours"
    p = H.read_params(recs[1])
    assert p["smpl_params"].shape == (189,) and p["cameras"].shape == (4, 4, 4) and p["betas"].shape == (20,)
    assert np.isclose(p["smpl_params"][7 + 63], 0.1)  # first beta in the vector
    ds = H.HuGe100KDataset(tmp_path, split=None, views="all")
    item = ds[2]
    assert item["views"].shape == (4, 3, 96, 64) and item["reference"].shape == (3, 96, 64)
    assert item["cameras"].shape == (4, 4, 4) and item["intrinsics"].shape == (4, 4) and item["masks"].shape == (4, 96, 64)
    assert torch.allclose(item["masks"], torch.full_like(item["masks"], 0.5), atol=1 / 255)
    paper = H.HuGe100KDataset(tmp_path, split=None, views="paper", seed=1)[0]
    assert paper["view_ids"][0] == 0 and len(paper["view_ids"]) == 4
    small = H.HuGe100KDataset(tmp_path, split=None, views=[0, 2], size=(32, 48))[0]
    assert small["views"].shape == (2, 3, 48, 32) and np.isclose(float(small["intrinsics"][0, 0]), 112 / 2)


def test_ours_mp4_views(tmp_path):
    views = _write_ours(tmp_path, 0, views_format="mp4")
    H.write_index(tmp_path)
    rec = H.list_subjects(tmp_path)[0]
    assert (rec.folder / "views.mp4").is_file() and not (rec.folder / "views").exists()
    got = H.read_views(rec, [0, 3])
    assert got.shape == (2, 96, 64, 3)
    assert np.abs(got.mean() - np.mean([views[0], views[3]])) < 0.05  # lossy, but the same pictures


def _authors_sample(root, name, n_views=4, raw_pickle=False):
    import av

    base = root / "flux_batch8" / "images3"
    (base / "videos").mkdir(parents=True)
    (base / "param").mkdir()
    ring = CAM.huge100k_ring(64, 96, n_views)
    views = _fake_views(n_views, seed=5)
    from idol_core.io.images import write_image

    write_image(base / "videos" / f"{name}.jpg", views[0])
    with av.open(str(base / "videos" / f"{name}.mp4"), "w") as c:
        s = c.add_stream("libx264", rate=15)
        s.width, s.height, s.pix_fmt = 64, 96, "yuv420p"
        for v in views:
            for pkt in s.encode(av.VideoFrame.from_ndarray((v * 255).astype(np.uint8), format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    vec = np.arange(189, dtype=np.float64) / 189
    poses = [[ring.world_to_camera[i], np.array([112.0, 112.0, 32.0, 48.0])] for i in range(n_views)]
    d = {"smpl_params": vec, "poses": poses}
    if raw_pickle:
        (base / "param" / f"{name}.npy").write_bytes(pickle.dumps(d, protocol=2))
    else:
        np.save(base / "param" / f"{name}.npy", d, allow_pickle=True)
    return ring, vec


@pytest.mark.parametrize("raw_pickle", [False, True])
def test_authors_layout_reader(tmp_path, raw_pickle):
    name = "Asia_Female_Slim_Dress_Young_000123"
    ring, vec = _authors_sample(tmp_path, name, raw_pickle=raw_pickle)
    assert H.detect_layout(tmp_path) == "huge100k"
    recs = H.list_subjects(tmp_path)
    assert [r.name for r in recs] == [name] and recs[0].layout == "huge100k"
    p = H.read_params(recs[0])
    assert np.allclose(p["smpl_params"], vec) and np.isclose(p["scale"][0], 0.0) and p["body_pose"].shape == (63,)
    assert np.allclose(p["cameras"], ring.world_to_camera) and np.allclose(p["intrinsics"][:, 0], 112)
    item = H.HuGe100KDataset(tmp_path, split=None, views="all")[0]
    assert item["views"].shape == (4, 3, 96, 64) and item["reference"].shape == (3, 96, 64)
    assert torch.allclose(item["smpl_params"], torch.as_tensor(vec, dtype=torch.float32))


def test_authors_reader_refuses_code_pickles(tmp_path):
    name = "evil"
    _authors_sample(tmp_path, name)

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, ("echo pwned",))

    (tmp_path / "flux_batch8" / "images3" / "param" / f"{name}.npy").write_bytes(pickle.dumps({"smpl_params": Evil()}))
    rec = H.list_subjects(tmp_path)[0]
    with pytest.raises(H.DatasetError, match="refusing"):
        H.read_params(rec)


def test_composite_on_white_and_sheet():
    rgba = np.zeros((4, 4, 4), np.float32)
    rgba[:2, :2] = (1.0, 0.0, 0.0, 1.0)  # one red 2x2 block, the rest transparent
    rgb, a = H.composite_on_white(rgba, 2)
    assert rgb.shape == (2, 2, 3) and np.allclose(rgb[0, 0], (1, 0, 0)) and np.allclose(rgb[1, 1], 1.0)
    assert np.allclose(a, [[1, 0], [0, 0]])
    sheet = subject_sheet(np.ones((96, 64, 3)), _fake_views(4))
    assert sheet.shape[2] == 3 and grid(_fake_views(3), 2).shape[0] > 96


# --------------------------------------------------------------------------- scans

def test_scan_placement_moves_parameters_with_the_scan(body, model):
    rng = np.random.default_rng(4)
    params = {"global_orient": rng.normal(size=3) * 0.3, "body_pose": rng.normal(size=63) * 0.1,
              "betas": rng.uniform(-1, 1, 20), "transl": np.array([0.3, 1.1, -0.4]), "scale": np.array([1.25])}

    def world(p):  # world = scale * LBS + transl
        out = model(betas=torch.as_tensor(p["betas"])[None], full_pose=torch.as_tensor(full_pose_from_params(p))[None])
        return float(np.asarray(p.get("scale", [1.0])).reshape(-1)[0]) * out.vertices[0].numpy() + p["transl"]

    with torch.no_grad():
        j0 = model.rest_shape(torch.as_tensor(params["betas"])[None])[1][0, 0].numpy()
        v = world(params)
        pl = SC.place_by_fit(params, j0, yaw_deg=30.0)
        moved = SC.transform_params(params, pl, j0)
        assert np.allclose(world(moved), pl.apply(v), atol=1e-6)
        assert np.isclose(moved["scale"][0], 1.0)  # the fit's scale undone
        pelvis = model(betas=torch.as_tensor(moved["betas"])[None], full_pose=torch.as_tensor(full_pose_from_params(moved))[None],
                       transl=torch.as_tensor(moved["transl"])[None]).joints[0, 0].numpy()  # scale 1: transl inside is the same
        assert np.allclose(pelvis, SC.PELVIS, atol=1e-6)
    pb = SC.place_by_bbox(v)
    p2 = pb.apply(v)
    assert np.isclose(0.5 * (p2[:, 1].min() + p2[:, 1].max()), SC.BODY_CENTRE_Y)
    assert np.allclose(0.5 * (p2.min(0) + p2.max(0))[[0, 2]], 0.0)


def test_camera_to_world_placement():
    ring = CAM.huge100k_ring()
    fit_r, fit_t = np.diag([1.0, -1.0, -1.0]), np.array([0.1, -0.2, 0.0])
    pl = SC.camera_to_world_placement(fit_r, fit_t, ring.world_to_camera[0])
    p_fit = np.array([[0.2, 0.1, -2.6], [-0.1, 0.5, -2.7]])
    q = pl.apply(p_fit)
    m = ring.world_to_camera[0]
    assert np.allclose(q @ m[:3, :3].T + m[:3, 3], p_fit @ fit_r.T + fit_t)  # same camera-space point


def test_mask_png_round_trip(tmp_path):
    from idol_core.io.images import read_image

    a = np.zeros((96, 64), np.float32)
    a[10:20, 5:9] = 1.0
    H.write_mask(tmp_path / "m.png", a)
    back = read_image(tmp_path / "m.png").rgb[..., 0]
    assert back.shape == (96, 64) and np.allclose(back, a)


def test_motion_pool_has_no_calibration_tpose(body):
    pool = S.motion_pose_pool(body)
    assert 200 < len(pool) < 276  # CMU 01_01 at 10 fps: 276 frames, the first is a T-pose
    from idol_core.body import BodyModel

    model = BodyModel(body, dtype=torch.float64)
    with torch.no_grad():
        j = model(full_pose=torch.as_tensor(pool[:40])).joints.numpy()
    arm = j[:, J.JOINT_INDEX["left_elbow"]] - j[:, J.JOINT_INDEX["left_shoulder"]]
    assert (np.abs(arm[:, 1]) / np.linalg.norm(arm, axis=1) > 0.2).mean() > 0.9


def test_depth_correction_keeps_the_front_view(body, model):
    ring = CAM.huge100k_ring()
    params = {"global_orient": np.zeros(3), "body_pose": np.zeros(63), "betas": np.zeros(20),
              "transl": np.array([0.02, -0.1, 0.4]), "scale": np.array([1.0])}
    with torch.no_grad():
        j0 = model.rest_shape(torch.zeros(1, 20, dtype=torch.float64))[1][0, 0].numpy()

        def verts(p):  # world = scale * LBS + transl
            out = model(full_pose=torch.as_tensor(full_pose_from_params(p))[None])
            return float(p["scale"][0]) * out.vertices[0].numpy() + p["transl"]

        pl = SC.depth_correction(params, j0, ring.world_to_camera[0])
        moved = SC.transform_params(params, pl, j0)
        a, _ = ring.project(verts(params), 0)
        b, _ = ring.project(verts(moved), 0)
    assert np.allclose(a, b, atol=1e-6)  # every pixel stays
    pelvis = moved["scale"][0] * j0 + moved["transl"]
    assert np.isclose(pelvis[2], 0.0, atol=1e-6) and moved["scale"][0] > 1.0  # on the ring axis; was too close


def test_depth_correction_to_scan_points():
    ring = CAM.huge100k_ring()
    pts = np.random.default_rng(0).uniform(-0.2, 0.2, (100, 3))
    near = pts + np.array([0.0, 0.0, 0.5])  # the "fit": the same body half a metre too close...
    c = ring.centers()[0]
    near = c + (near - c) * 0.8  # ...and smaller, as a single view cannot tell apart
    pl = SC.depth_correction({"transl": np.zeros(3)}, np.zeros(3), ring.world_to_camera[0], body_points=near, scan_points=pts)
    moved = pl.apply(near)
    a, _ = ring.project(near, 0)
    b, _ = ring.project(moved, 0)
    assert np.allclose(a, b)
    z = lambda p: (p @ ring.world_to_camera[0][:3, :3].T + ring.world_to_camera[0][:3, 3])[:, 2]  # noqa: E731
    assert np.isclose(0.5 * (z(moved).min() + z(moved).max()), 0.5 * (z(pts).min() + z(pts).max()))

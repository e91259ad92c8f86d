"""Renderer tests: fast path / baseline / fallback vs the dense reference (forward and
gradients), finite differences, degenerate inputs, options. CPU; GPU tests skip."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from idol_core.render import Camera, GaussianSet, gsplat_available, render
from idol_core.render.reference import render_reference

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ("means", "quats", "scales", "opacities", "colors")

# Tolerances (absolute, on values in [0, 1] / metres; gradients relative to their max).
TOL = {torch.float32: dict(img=2e-5, depth=2e-4, grad=1e-4),
       torch.float64: dict(img=1e-11, depth=1e-10, grad=1e-9)}


def blob_scene(n: int, seed: int = 0, dtype=torch.float32, spread: float = 0.3,
               opaque: bool = False, offscreen: bool = False) -> GaussianSet:
    gen = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.rand(*s, generator=gen, dtype=torch.float64)  # noqa: E731
    means = torch.randn(n, 3, generator=gen, dtype=torch.float64) * spread
    opac = 0.9 + 0.1 * r(n) if opaque else 0.05 + 0.9 * r(n)
    scales = 0.005 + 0.06 * r(n, 3)
    if offscreen:  # big Gaussians centred outside the view: exercises the Jacobian clamp
        means[:, 0] = (1.2 + 1.3 * r(n)) * torch.where(r(n) < 0.5, -1.0, 1.0)
        scales = 0.1 + 0.5 * r(n, 3)
    g = GaussianSet(means, torch.randn(n, 4, generator=gen, dtype=torch.float64), scales, opac,
                    r(n, 3))
    return g.to(dtype=dtype)


def cam(w: int = 64, h: int = 48, f: float = 60.0, eye=(0.0, 0.0, 3.0), **kw) -> Camera:
    return Camera.look_at(eye, (0.0, 0.0, 0.0), w, h, fx=f, **kw)


def with_grad(g: GaussianSet) -> GaussianSet:
    g = g.detach()
    for name in PARAMS:
        getattr(g, name).requires_grad_(True)
    return g


def loss_grads(g: GaussianSet, cams, backend: str, **kw):
    out = render(g, cams, backend=backend, **kw)
    gen = torch.Generator().manual_seed(7)
    w = [torch.rand(t.shape, generator=gen, dtype=torch.float64).to(t) for t in
         (out.image, out.alpha, out.depth)]
    loss = (out.image * w[0]).sum() + (out.alpha * w[1]).sum() + 0.1 * (out.depth * w[2]).sum()
    return out, torch.autograd.grad(loss, [getattr(g, p) for p in PARAMS])


def assert_close_outputs(a, b, dtype):
    tol = TOL[dtype]
    assert a.image.shape == b.image.shape
    assert (a.image - b.image).abs().max() <= tol["img"]
    assert (a.alpha - b.alpha).abs().max() <= tol["img"]
    assert (a.depth - b.depth).abs().max() <= tol["depth"]


def assert_close_grads(ga, gb, dtype):
    for name, x, y in zip(PARAMS, ga, gb):
        scale = x.abs().max().clamp_min(1e-12)
        err = float((x - y).abs().max() / scale)
        assert err <= TOL[dtype]["grad"], f"grad {name}: relative error {err:.3g}"


@pytest.mark.parametrize("n,w,h,opts", [
    (1, 16, 16, {}),
    (60, 33, 17, {}),  # not a multiple of the tile size
    (300, 64, 48, {}),
    (300, 64, 48, {"antialias": True}),
    (300, 64, 48, {"fov_quirk": True}),
    (500, 40, 32, {"opaque": True}),  # many layers: early stop and the 0.99 clamp
    (80, 48, 40, {"offscreen": True, "antialias": True}),
])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fast_matches_reference(n, w, h, opts, dtype):
    opts = dict(opts)
    opaque, off = opts.pop("opaque", False), opts.pop("offscreen", False)
    g = with_grad(blob_scene(n, seed=n, dtype=dtype, spread=0.15 if opaque else 0.3,
                             opaque=opaque, offscreen=off))
    c = cam(w, h)
    ref, gr = loss_grads(g, c, "reference", **opts)
    fast, gf = loss_grads(g, c, "fast", **opts)
    assert_close_outputs(fast, ref, dtype)
    assert_close_grads(gf, gr, dtype)
    assert ref.alpha.max() > 0.1  # the scene is actually visible
    if opaque:
        assert ref.alpha.max() > 0.999  # some pixels reach the early stop


def test_camera_batch_matches_reference():
    g = with_grad(blob_scene(200, seed=3))
    cams = [cam(48, 40), cam(48, 40, eye=(1.0, 0.5, 2.5)),
            cam(48, 40, f=80.0, eye=(0.0, 0.0, -3.0))]
    fast, gf = loss_grads(g, cams, "fast")
    assert fast.image.shape == (3, 40, 48, 3) and fast.alpha.shape == (3, 40, 48)
    assert fast.depth.shape == (3, 40, 48)
    refs = [render_reference(g, c) for c in cams]
    for i, r in enumerate(refs):
        assert (fast.image[i] - r.image).abs().max() <= 2e-5
    _, gr = loss_grads(g, cams, "reference")
    assert_close_grads(gf, gr, torch.float32)


def test_camera_pose_gradient_matches_reference():
    g = blob_scene(150, seed=8, dtype=torch.float64)
    grads = {}
    for backend in ("reference", "fast"):
        c = cam(40, 32)
        c.world_to_camera = c.world_to_camera.clone().requires_grad_(True)
        out = render(g, c, backend=backend)
        (out.image[..., 0].sum() + out.depth.sum()).backward()
        grads[backend] = c.world_to_camera.grad
    assert grads["fast"].abs().max() > 0
    assert torch.allclose(grads["fast"], grads["reference"], rtol=1e-8, atol=1e-8)


def test_image_only_loss_gradients_match_reference():
    """alpha/depth unused: their incoming gradients are None (null pointers in C++)."""
    g = with_grad(blob_scene(200, seed=12))
    grads = []
    for backend in ("reference", "fast"):
        out = render(g, cam(), backend=backend, antialias=True)
        grads.append(torch.autograd.grad((out.image ** 2).sum(), [getattr(g, p) for p in PARAMS]))
    assert_close_grads(grads[1], grads[0], torch.float32)


def test_low_precision_inputs_render_in_float32():
    g = blob_scene(100, seed=13).to(dtype=torch.bfloat16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = render(g, cam())
    assert out.image.dtype == torch.float32
    ref = render(g.to(dtype=torch.float32), cam(), backend="reference")
    assert (out.image - ref.image).abs().max() < 2e-5


@pytest.mark.parametrize("backend", ["baseline", "torch"])
def test_pair_list_paths_match_reference(backend):
    g = with_grad(blob_scene(300, seed=5))
    c = cam(64, 48)
    ref, gr = loss_grads(g, c, "reference", antialias=True)
    out, go = loss_grads(g, c, backend, antialias=True)
    assert_close_outputs(out, ref, torch.float32)
    assert_close_grads(go, gr, torch.float32)


def test_avatar_like_scene_matches_reference():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from render_bench import make_scene
    g, c = make_scene(2000, 40)
    g = with_grad(g)
    ref, gr = loss_grads(g, c, "reference", antialias=True)
    fast, gf = loss_grads(g, c, "fast", antialias=True)
    assert_close_outputs(fast, ref, torch.float32)
    assert_close_grads(gf, gr, torch.float32)


def test_finite_differences_float64():
    g = blob_scene(6, seed=11, dtype=torch.float64, spread=0.1)
    g.scales.mul_(3.0)
    c = cam(12, 10, f=20.0)
    gen = torch.Generator().manual_seed(2)
    w = torch.rand(10, 12, 5, generator=gen, dtype=torch.float64)

    def f(means, quats, scales, opacities, colors):
        o = render(GaussianSet(means, quats, scales, opacities, colors), c, backend="fast",
                   antialias=True)
        return ((o.image * w[..., :3]).sum() + (o.alpha * w[..., 3]).sum()
                + (o.depth * w[..., 4]).sum())

    args = tuple(getattr(g, p).clone().requires_grad_(True) for p in PARAMS)
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_n_zero_gives_background():
    out = render(GaussianSet.empty(), cam(20, 10))
    assert out.image.shape == (10, 20, 3)
    assert torch.all(out.image == 1.0) and torch.all(out.alpha == 0) and torch.all(out.depth == 0)
    out = render(GaussianSet.empty(), [cam(20, 10)] * 2, background=(0.2, 0.3, 0.4))
    assert out.image.shape == (2, 10, 20, 3)
    assert torch.allclose(out.image[1, 3, 4], torch.tensor([0.2, 0.3, 0.4]))


def test_white_default_background_and_custom_background():
    g = blob_scene(50, seed=1)
    white = render(g, cam())
    black = render(g, cam(), background=(0.0, 0.0, 0.0))
    empty = white.alpha < 1e-9
    assert empty.any() and torch.all(white.image[empty] == 1.0)
    # image = premultiplied colour + (1 - alpha) * background
    assert torch.allclose(white.image - black.image, (1 - white.alpha)[..., None].expand(-1, -1, 3),
                          atol=1e-6)


def single(z: float = 3.0, scale: float = 0.05, opacity: float = 0.8, x: float = 0.0):
    t = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    return GaussianSet(t([[x, 0.0, 3.0 - z]]), t([[1.0, 0, 0, 0]]), t([[scale] * 3]),
                       t([opacity]), t([[1.0, 0.0, 0.0]]))


def test_alpha_and_depth_sanity():
    out = render(single(z=3.0), cam(32, 32))
    assert 0 <= float(out.alpha.min()) and float(out.alpha.max()) <= 0.99 + 1e-6
    hit = out.alpha > 0
    assert torch.allclose(out.depth[hit], torch.tensor(3.0), atol=1e-5)
    assert torch.all(out.depth[~hit] == 0)
    # The mean projects to the pixel corner (16, 16) (pixel centres at +0.5): pixel [16, 16]
    # is 0.5 px off in x and y; sigma^2 = (f s / z)^2 + 0.3 = 1.3 px^2.
    expect = 0.8 * math.exp(-0.5 * (0.25 + 0.25) / 1.3)
    for iy, ix in ((15, 15), (15, 16), (16, 15), (16, 16)):
        assert abs(float(out.alpha[iy, ix]) - expect) < 1e-5


def test_behind_camera_and_beyond_far_are_culled():
    g = GaussianSet.cat([single(z=-1.0), single(z=0.005), single(z=150.0)])
    out = render(g, cam(32, 32))
    assert torch.all(out.alpha == 0) and torch.all(out.image == 1.0)
    ref = render(g, cam(32, 32), backend="reference")
    assert torch.all(ref.alpha == 0)


def test_zero_scale_is_finite_and_antialias_hides_it():
    g = with_grad(single(scale=0.0))
    out = render(g, cam(32, 32))
    assert torch.isfinite(out.image).all()
    assert float(out.alpha.detach().max()) > 0.3  # the 0.3 px^2 dilation blob
    out.image.sum().backward()
    assert all(torch.isfinite(getattr(g, p).grad).all() for p in PARAMS)
    aa = render(single(scale=0.0), cam(32, 32), antialias=True)
    assert float(aa.alpha.max()) < 0.01  # compensation sqrt(max(2.5e-5, 0)) = 0.005


def test_huge_scale_is_finite_and_bounded():
    g = with_grad(single(scale=1e6, opacity=0.5))
    out = render(g, cam(64, 64))
    assert torch.isfinite(out.image).all() and torch.isfinite(out.depth).all()
    assert torch.allclose(out.alpha, torch.tensor(0.5), atol=1e-3)  # covers every pixel
    out.image.sum().backward()
    assert torch.isfinite(g.means.grad).all() and torch.isfinite(g.scales.grad).all()


@pytest.mark.parametrize("field", ["means", "opacities", "colors", "scales"])
def test_nan_or_inf_raises_value_error(field):
    g = blob_scene(10)
    getattr(g, field).view(-1)[3] = float("nan") if field != "scales" else float("inf")
    with pytest.raises(ValueError, match=field):
        render(g, cam())


def test_bad_camera_and_shapes_raise():
    c = cam()
    c.world_to_camera = c.world_to_camera.clone()
    c.world_to_camera[0, 3] = float("nan")
    with pytest.raises(ValueError, match="world_to_camera"):
        render(blob_scene(5), c)
    with pytest.raises(ValueError, match="quats"):
        GaussianSet(torch.zeros(4, 3), torch.zeros(4, 3), torch.zeros(4, 3), torch.zeros(4),
                    torch.zeros(4, 3))
    with pytest.raises(ValueError, match="width and height"):
        render(blob_scene(5), [cam(32, 32), cam(32, 16)])
    with pytest.raises(ValueError, match="background"):
        render(blob_scene(5), cam(), background=(1.0, 1.0))


def test_antialias_lowers_small_gaussians():
    g = single(scale=0.004, opacity=1.0)  # ~0.08 px: far below a pixel
    plain, aa = render(g, cam(32, 32)), render(g, cam(32, 32), antialias=True)
    assert float(aa.alpha.sum()) < 0.5 * float(plain.alpha.sum())
    big = single(scale=0.3, opacity=1.0)  # ~6 px: the compensation is ~1
    pb, ab = render(big, cam(32, 32)), render(big, cam(32, 32), antialias=True)
    assert float(ab.alpha.sum()) <= float(pb.alpha.sum())
    assert float(ab.alpha.sum()) > 0.95 * float(pb.alpha.sum())


def test_fov_quirk_shrinks_footprint_keeps_mean():
    g = single(scale=0.1, opacity=0.9, x=0.4)
    c = cam(64, 48, f=60.0)
    plain, quirk = render(g, c), render(g, c, fov_quirk=True)
    assert float(quirk.alpha.sum()) < 0.6 * float(plain.alpha.sum())  # focal' ~ 0.7 fx here
    xs = torch.arange(64, dtype=torch.float32) + 0.5

    def centroid(a):
        return float((a.sum(0) * xs).sum() / a.sum())

    assert abs(centroid(plain.alpha) - centroid(quirk.alpha)) < 0.05
    fovx = 2 * math.atan(64 / (2 * 60.0))  # documented focal' = W / (2 fovx)
    from idol_core.render.projection import jacobian_focals
    assert jacobian_focals(c, True)[0] == pytest.approx(64 / (2 * fovx))


def test_sh_degree0_equals_colors():
    g = blob_scene(100, seed=4)
    from idol_core.render.sh import C0
    g_sh = GaussianSet(g.means, g.quats, g.scales, g.opacities, torch.zeros_like(g.colors),
                       sh=((g.colors - 0.5) / C0)[:, None, :])
    a, b = render(g, cam()), render(g_sh, cam())
    assert (a.image - b.image).abs().max() < 1e-5


def test_fast_backward_is_deterministic():
    g = with_grad(blob_scene(300, seed=9))
    _, g1 = loss_grads(g, cam(), "fast")
    _, g2 = loss_grads(g, cam(), "fast")
    assert all(torch.equal(a, b) for a, b in zip(g1, g2))


def _run(code: str, **env) -> subprocess.CompletedProcess:
    e = dict(os.environ, PYTHONPATH=str(ROOT), **env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e,
                          timeout=120)


def test_import_builds_nothing_and_no_compiler_falls_back(tmp_path):
    code = ("import sys, warnings, torch\n"
            "import idol_core.render as R\n"
            "from idol_core.render import _build\n"
            "assert not _build._state and 'bpy' not in sys.modules\n"
            "from tests.test_render import blob_scene, cam\n"
            "g = blob_scene(100)\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    out = R.render(g, cam())\n"
            "assert any('pure-torch' in str(x.message) for x in w), [str(x.message) for x in w]\n"
            "ref = R.render(g, cam(), backend='reference')\n"
            "assert (out.image - ref.image).abs().max() < 2e-5\n"
            "print('ok', _build.kernel_error())\n")
    res = _run(code, PATH=str(tmp_path), IDOL_CACHE_DIR=str(tmp_path), IDOL_CXX="", CXX="")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "no C++ compiler" in res.stdout


@pytest.mark.skipif(not torch.cuda.is_available() or not gsplat_available(),
                    reason="needs CUDA and gsplat")
@pytest.mark.parametrize("opts", [{}, {"antialias": True}, {"fov_quirk": True}])
def test_gsplat_matches_reference(opts):
    g = with_grad(blob_scene(300, seed=2).to("cuda"))
    c = cam(64, 48).to("cuda")
    ref, gr = loss_grads(g, c, "reference", **opts)
    out, go = loss_grads(g, c, "gsplat", **opts)
    # gsplat clamps alpha at 0.999 (ref 0.99) and cuts by tile boxes, not the 3-sigma ellipse.
    assert (out.image - ref.image).abs().max() < 2e-2
    assert (out.image - ref.image).abs().mean() < 1e-3
    assert (out.alpha - ref.alpha).abs().max() < 2e-2
    for name, a, b in zip(PARAMS, gr, go):
        rel = float((a - b).norm() / a.norm().clamp_min(1e-12))
        assert rel < 5e-2, f"grad {name}: relative error {rel:.3g}"

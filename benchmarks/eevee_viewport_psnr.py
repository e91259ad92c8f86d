"""The viewport image of the Gaussian mode vs Render Splats (not a test; the bpy module).

    python benchmarks/eevee_viewport_psnr.py SCENE.blend VIEWPORT.png [BEFORE.png SIDE.png]

SCENE.blend: saved by blender_eevee_bench.py --save; VIEWPORT.png: its viewport render from a
real window (scripts/eevee_viewport_time.sh: Material Preview through the camera). Material
Preview draws over its own grey studio world, so Render Splats (transparent) of the same camera
and frame is composited over that grey (the viewport image's border median) before the PSNR
(8-bit sRGB; whole image and the avatar's alpha > 0.02 box). With BEFORE.png (the same
viewport in another display mode, e.g. points) it also writes SIDE.png: BEFORE | VIEWPORT |
Render Splats over the grey, cropped to the avatar's box (+ 10 %), and prints BEFORE's PSNR.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bpy  # noqa: E402
import OpenImageIO as o  # noqa: E402

from idol_blender.operators import render as R  # noqa: E402

bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
sc = bpy.context.scene
st = R.RenderSettings(frames=(sc.frame_current,), restore_frame=None, to_image=False, to_files=False,
                      directory="/tmp", file_prefix="x", background='TRANSPARENT', blocking=True)
ref = R.rasterize(R.prepare_frame(bpy.context, st, sc.frame_current))
vp = o.ImageBuf(sys.argv[2]).get_pixels(o.FLOAT)[..., :3].astype(np.float64)
g = np.median(np.concatenate([vp[:8].reshape(-1, 3), vp[-8:].reshape(-1, 3)]), 0)
a = ref.alpha[..., None].astype(np.float64)
comp = np.round((ref.rgb * a + (1 - a) * g) * 255) / 255
m = ref.alpha > 0.02
ys, xs = np.nonzero(m)
box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))


def psnr(x, y):
    return 10 * np.log10(1 / np.mean((x - y) ** 2))


print(f"viewport background {g.round(3).tolist()}: PSNR whole {psnr(comp, vp):.2f} dB, avatar box {psnr(comp[box], vp[box]):.2f} dB")


if len(sys.argv) > 4:
    from idol_core.io.images import write_image

    before = o.ImageBuf(sys.argv[3]).get_pixels(o.FLOAT)[..., :3].astype(np.float64)
    print(f"before ({Path(sys.argv[3]).name}): PSNR whole {psnr(comp, before):.2f} dB, avatar box {psnr(comp[box], before[box]):.2f} dB")
    pad_y, pad_x = (box[0].stop - box[0].start) // 10, (box[1].stop - box[1].start) // 10
    crop = (slice(max(box[0].start - pad_y, 0), box[0].stop + pad_y), slice(max(box[1].start - pad_x, 0), box[1].stop + pad_x))
    panels = [before[crop], vp[crop], comp[crop]]
    gap = np.ones((panels[0].shape[0], 6, 3))
    write_image(sys.argv[4], np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1))

#!/usr/bin/env python
"""Contact sheet of the embedded free body: docs/images/free_body.png.

    .venv/bin/python scripts/render_free_body_sheet.py [--asset PATH] [--out PATH]

Top row: T-pose, A-pose (with fists and the jaw open) and a shape extreme, front and side.
Bottom row: close-ups of a fist (T-pose arm) and of the open jaw, the flat rest hand, and the
skinning weights (each vertex coloured by its dominant SMPL-X joint). Poses are SMPL-X axis-angle
parameters applied with idol_core.body.BodyModel, so the pictures also check that the
SMPL-X conventions hold on the free body.

A small painter's-algorithm rasteriser (matplotlib polygons, back faces culled, Lambert
shading, orthographic cameras); no dependency on the project's Gaussian renderer.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from idol_core.body import joints as J  # noqa: E402
from idol_core.body.free_body import load_free_body  # noqa: E402
from idol_core.body.model import BodyModel  # noqa: E402

SKIN = np.array([0.86, 0.70, 0.60])

# Orthographic views: (right axis, up axis, toward-viewer axis) in the SMPL-X frame.
FRONT = (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))  # body's left on the right
SIDE = (np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([-1.0, 0, 0]))  # seen from its right side, facing right
TOP = (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]))  # from above, front at the bottom
BELOW = (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]))  # from below, front at the top
BODY_CENTER, BODY_HALF = np.array([0.0, -0.42, 0.0]), 0.95  # one scale for the full-body panels


def pose(**joint_rotvecs: tuple[float, float, float]) -> torch.Tensor:
    p = torch.zeros(1, J.NUM_JOINTS, 3)
    for name, rv in joint_rotvecs.items():
        p[0, J.JOINT_INDEX[name]] = torch.tensor(rv)
    return p


def fist_and_jaw() -> dict[str, tuple[float, float, float]]:
    """Curled fingers on both hands (flexion: -z on the left hand, +z on the right, whose
    fingers point along +x / -x with the palms down) and the jaw opened (+x)."""
    rv: dict[str, tuple[float, float, float]] = {"jaw": (0.45, 0.0, 0.0)}
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        for finger in ("index", "middle", "ring", "pinky"):
            for k, a in zip((1, 2, 3), (1.3, 1.5, 1.0)):
                rv[f"{side}_{finger}{k}"] = (0.0, 0.0, sgn * a)
        rv[f"{side}_thumb1"] = (0.3, sgn * -0.5, sgn * -0.3)
        rv[f"{side}_thumb2"] = (0.0, sgn * -0.6, 0.0)
        rv[f"{side}_thumb3"] = (0.0, sgn * -0.8, 0.0)
    return rv


A_POSE = {"left_shoulder": (0.0, 0.0, -0.8), "right_shoulder": (0.0, 0.0, 0.8),
          "left_elbow": (0.0, -0.25, 0.0), "right_elbow": (0.0, 0.25, 0.0)}


def draw(ax, verts: np.ndarray, faces: np.ndarray, view, colors: np.ndarray | None = None,
         center: np.ndarray | None = None, half: float | None = None, title: str = "") -> None:
    right, up, toward = view
    x, y, depth = verts @ right, verts @ up, verts @ toward
    tri = faces
    e1 = verts[tri[:, 1]] - verts[tri[:, 0]]
    e2 = verts[tri[:, 2]] - verts[tri[:, 0]]
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    facing = n @ toward
    keep = facing > 0.0
    if center is not None:
        cx, cy = center @ right, center @ up
        fx, fy = x[tri].mean(1), y[tri].mean(1)
        keep &= (np.abs(fx - cx) < half * 1.05) & (np.abs(fy - cy) < half * 1.05)
    tri, facing = tri[keep], facing[keep]
    order = np.argsort(depth[tri].mean(1))  # far first
    tri, facing = tri[order], facing[order]
    light = 0.25 + 0.75 * np.clip(facing, 0, 1) ** 0.8
    base = SKIN[None] if colors is None else colors[tri].mean(1)
    fc = np.clip(base * light[:, None], 0, 1)
    polys = np.stack([x[tri], y[tri]], -1)
    ax.add_collection(PolyCollection(polys, facecolors=fc, edgecolors=fc, linewidths=0.15, antialiased=True))
    if center is None:
        cx, cy = (x.max() + x.min()) / 2, (y.max() + y.min()) / 2
        half = max(x.max() - x.min(), y.max() - y.min()) / 2 * 1.04
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=9)


def joint_colors(weights: np.ndarray) -> np.ndarray:
    """Each vertex coloured by its weights over a fixed random colour per joint."""
    rng = np.random.default_rng(3)
    palette = rng.uniform(0.15, 1.0, size=(J.NUM_JOINTS, 3))
    return weights @ palette


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--asset", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "free_body.png")
    ap.add_argument("--shape", type=int, default=0, help="shape component of the extreme")
    ap.add_argument("--value", type=float, default=2.5, help="its coefficient (in standard deviations)")
    args = ap.parse_args()

    data = load_free_body(args.asset)
    model = BodyModel(data, dtype=torch.float64)
    faces = data.faces

    def run(full_pose=None, betas=None):
        out = model(betas=betas, full_pose=None if full_pose is None else full_pose.double())
        return out.vertices[0].numpy(), out.joints[0].numpy()

    v_t, j_t = run()
    v_a, j_a = run(pose(**A_POSE, **fist_and_jaw()))
    v_f, j_f = run(pose(**fist_and_jaw()))
    betas = torch.zeros(1, data.num_betas, dtype=torch.float64)
    betas[0, args.shape] = args.value
    v_s, _ = run(betas=betas)

    fig, axes = plt.subplots(2, 6, figsize=(18, 7.6), gridspec_kw={"height_ratios": [1.25, 1]})
    full = {"center": BODY_CENTER, "half": BODY_HALF}
    draw(axes[0, 0], v_t, faces, FRONT, title="T-pose (rest), front", **full)
    draw(axes[0, 1], v_t, faces, SIDE, title="T-pose, side", **full)
    draw(axes[0, 2], v_a, faces, FRONT, title="A-pose + fists + jaw open, front", **full)
    draw(axes[0, 3], v_a, faces, SIDE, title="A-pose, side", **full)
    draw(axes[0, 4], v_s, faces, FRONT, title=f"shape {args.shape} = {args.value:+.1f} sd, front", **full)
    draw(axes[0, 5], v_s, faces, SIDE, title=f"shape {args.shape} = {args.value:+.1f} sd, side", **full)

    def hand_center(joints, side):
        return joints[[J.JOINT_INDEX[f"{side}_{f}{k}"] for f in ("index", "middle", "ring", "pinky", "thumb") for k in (1, 2, 3)]].mean(0)

    draw(axes[1, 0], v_f, faces, FRONT, center=hand_center(j_f, "left"), half=0.09, title="left fist, front (index side)")
    draw(axes[1, 1], v_f, faces, BELOW, center=hand_center(j_f, "left"), half=0.09, title="left fist, from below (palm)")
    face_c = j_a[J.JOINT_INDEX["head"]] + np.array([0.0, 0.03, 0.0])
    draw(axes[1, 2], v_a, faces, FRONT, center=face_c, half=0.13, title="jaw open, front")
    draw(axes[1, 3], v_a, faces, SIDE, center=face_c, half=0.13, title="jaw open, side")
    draw(axes[1, 4], v_t, faces, TOP, center=hand_center(j_t, "left"), half=0.11, title="flat rest left hand, from above")
    draw(axes[1, 5], v_t, faces, FRONT, colors=joint_colors(data.lbs_weights), title="skinning weights (55 joints)", **full)
    fig.suptitle("Free body (MakeHuman mesh via anny, CC0) on the SMPL-X 55-joint armature", fontsize=12)
    fig.subplots_adjust(left=0.005, right=0.995, top=0.93, bottom=0.005, wspace=0.02, hspace=0.08)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()

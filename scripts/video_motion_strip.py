"""Picture strip of `idol motion`: frames of the video on top, the fitted body posed by the
extracted motion below (rendered through the motion's camera over the dimmed frame, so it lines
up with the person), and the same body seen from the side (the root moving in the static camera's world).

    python scripts/video_motion_strip.py VIDEO MOTION.json -o docs/images/video_motion_pose2sim.png [--frames 5] [--height 300]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video")
    ap.add_argument("motion")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--height", type=int, default=300, help="height of one tile (pixels)")
    args = ap.parse_args(argv)

    import cv2

    from idol_core.body import load_body
    from idol_core.body.params import BodyParams, body_vertices
    from idol_core.fit import render
    from idol_core.io.images import write_image
    from idol_core.video import read_frames
    from idol_core.video.motion import load_motion_json

    m = load_motion_json(args.motion)
    body = load_body(m.body_name if m.body_name == "free" else "free")
    picks = np.linspace(0, m.num_frames - 1, args.frames).round().astype(int)
    frames = {f.index: f.rgb for f in read_frames(args.video, m.fps, float(m.times[0]) if len(m.times) else 0.0)
              if f.index in set(picks.tolist())}
    w, h = m.image_size
    s = args.height / h
    tw = int(round(w * s))
    k = render.intrinsics((m.camera["focal"][0] * s, m.camera["focal"][1] * s), (m.camera["princpt"][0] * s,
                                                                                   m.camera["princpt"][1] * s))
    verts = [body_vertices(body, BodyParams(full_pose=m.full_pose[t], betas=m.betas, transl=m.transl[t],
                                            expression=np.zeros(10)))[0] for t in picks]
    # side view: a camera on the world +x axis looking at the clip's mean pelvis (orthographic-like)
    allv = np.concatenate(verts)
    centre = 0.5 * (allv.min(0) + allv.max(0))
    span = float(max(np.ptp(allv[:, 1]), np.ptp(allv[:, 2]), 1.0)) * 1.2
    r_side = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
    dist = 20.0 * span
    k_side = render.intrinsics(args.height * dist / span, (tw / 2.0, args.height / 2.0))
    top, mid, bottom = [], [], []
    for t, v in zip(picks, verts):
        img = cv2.resize(frames[t].astype(np.float32) / 255.0, (tw, args.height), interpolation=cv2.INTER_AREA)
        top.append(img)
        cam = v @ m.camera["R"].T + m.camera["t"]
        dim = 0.35 + 0.3 * img  # the frame, dimmed: the body drawn over it through the motion's camera
        mid.append(render.render_overlay(dim, cam, body.faces, k, max_side=max(tw, args.height), opacity=0.85))
        side = (v - (centre + np.array([dist, 0.0, 0.0]))) @ r_side.T
        bottom.append(render.render_overlay(np.full((args.height, tw, 3), 0.25, np.float32), side, body.faces, k_side,
                                            max_side=max(tw, args.height), opacity=1.0, colour=(0.95, 0.7, 0.4)))
        for tile, text in ((top[-1], f"{m.times[t]:.2f} s" + ("" if m.status[t] == "tracked" else f" {m.status[t]}")), (bottom[-1], "side view")):
            cv2.putText(tile, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (1.0, 1.0, 1.0), 1, cv2.LINE_AA)
    strip = np.concatenate([np.concatenate(row, 1) for row in (top, mid, bottom)], 0)
    write_image(args.output, np.clip(strip, 0, 1))
    print(f"{args.output}: {strip.shape[1]}x{strip.shape[0]}, frames {picks.tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

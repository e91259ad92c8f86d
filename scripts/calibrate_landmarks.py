"""Where mediapipe puts its joint landmarks, and which of its metric-landmark bone depths to
believe: measured on the runner's renders (known bodies and cameras), for fit/landmarks.py's
JOINT_OFFSETS and BONE_DEPTH_TRUST (issue #20). Not run by tests: it prints the tables.

  python -m idol_blender.runner dataset --out CAL --num-subjects 120 --resolution 320x448 \
      --supersample 1 --num-shards 120 --shard K          # K = 0..39 (calibration)
  ... the same with --out HELD --shard K                   # K = 100..119 (held out)
  python scripts/calibrate_landmarks.py --cal CAL --held-out HELD [--views 0,3,6,9,12,15,18,21]

Leg offsets (hips, knees, ankles): least squares of the 2-D reprojection of joint + R_bone @ o
(o in the rest frame, x and y: depth offsets are not observable in one view) against mediapipe's
keypoints, mirrored left/right. `--views 0,3,6,...` uses those ring views of each subject
(relative to its front view) and fits o's depth (z) too, with the residual per view. Shoulders,
elbows and wrists are left at the joints: their offsets did not hold on the held-out renders. Bone depths: for each bone kind, the slope of the
truth's unit-direction z against mediapipe's (the table keeps a bone when it is >= 0.5 or the bone
is a shoulder / hip line) and the mean difference.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core.body import joints as J  # noqa: E402
from idol_core.body import load_body  # noqa: E402
from idol_core.body.model import BodyModel  # noqa: E402
from idol_core.body.params import posed_body  # noqa: E402
from idol_core.fit.detect import detect_upright  # noqa: E402
from idol_core.fit.landmarks import MP_BONES, MP_POSE_INDEX, bone_kind  # noqa: E402
from idol_core.train.datasets import open_dataset  # noqa: E402
from idol_core.train.records import params_from_record  # noqa: E402

LEGS = ("hip", "knee", "ankle")
NAMES = [f"{s}_{p}" for s in ("left", "right") for p in LEGS]


def collect(roots: str, body, views: list[int] | None = None, max_subjects: int = 0) -> list[dict]:
    """Per render: mediapipe keypoints / metric landmarks and the true joints / rotations / camera.
    views: ring views relative to each subject's front view (default: the front view only)."""
    model = BodyModel(body)
    out = []
    for root in roots.split(","):
        for rec in open_dataset(root, "all", max_subjects, "free", cache_views=False):
            _, joints, rot = posed_body(model, params_from_record(rec))
            for dv in views or [0]:
                v = (rec.front_view + dv) % rec.num_views
                try:
                    det, _ = detect_upright(np.ascontiguousarray(rec.view(v), np.float32), None, name=rec.name)
                except Exception as e:  # noqa: BLE001 - a render without a detection is skipped, and said
                    print(f"{rec.name} view {v}: skipped ({e})")
                    continue
                cam = rec.cameras[v]
                out.append({"kp": det.keypoints, "world": det.world, "joints": joints, "rot": rot, "view": dv,
                            "K": cam.K.double().numpy(), "W": cam.world_to_camera.double().numpy()})
            print(f"{rec.name}: detected", flush=True)
    return out


def _leg_arrays(data: list[dict]):
    ji = [J.JOINT_INDEX[n] for n in NAMES]
    stack = lambda f: torch.tensor(np.stack([f(d) for d in data]))  # noqa: E731
    kp = stack(lambda d: d["kp"][[MP_POSE_INDEX[n] for n in NAMES]])
    torso = stack(lambda d: np.linalg.norm(d["kp"][[11, 12], :2].mean(0) - d["kp"][[23, 24], :2].mean(0)))
    return kp, stack(lambda d: d["joints"][ji]), stack(lambda d: d["rot"][ji]), stack(lambda d: d["K"]), stack(lambda d: d["W"]), torso


def _residual(o_left: torch.Tensor, arrays) -> tuple[torch.Tensor, torch.Tensor]:
    """Reprojection residuals [N, 6, 2] in torso lengths for left-side offsets [3, 2] (x, y) or
    [3, 3] (x, y, z), mirrored."""
    kp, jt, rot, k, w, torso = arrays
    mirror = torch.tensor([-1.0, 1.0, 1.0][:o_left.shape[1]], dtype=o_left.dtype)
    o = torch.cat([o_left, o_left * mirror])
    o3 = o if o.shape[1] == 3 else torch.cat([o, torch.zeros(len(o), 1, dtype=o.dtype)], 1)
    x = jt + (rot @ o3[None, :, :, None])[..., 0]
    pc = (w[:, None, :3, :3] @ x[..., None])[..., 0] + w[:, None, :3, 3]
    uv = pc[..., :2] / pc[..., 2:] * torch.stack([k[:, 0, 0], k[:, 1, 1]], -1)[:, None] + k[:, None, :2, 2]
    return (uv - kp[..., :2]) / torso[:, None, None], (kp[..., 2] > 0.5).double()


def leg_offsets(cal: list[dict], held: list[dict], depth: bool = False) -> None:
    """depth: also the offsets' z (observable only when the renders see the body from several sides)."""
    arrays = _leg_arrays(cal)
    o = torch.zeros(3, 3 if depth else 2, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([o], max_iter=200, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        r, m = _residual(o, arrays)
        loss = (m[..., None] * torch.nn.functional.huber_loss(r, torch.zeros_like(r), reduction="none", delta=0.1)).sum() / m.sum()
        loss.backward()
        return loss

    opt.step(closure)

    def errors(d: list[dict]) -> tuple[float, float]:
        """Mean keypoint residual (torso lengths) of renders d at the joints and with the offsets."""
        a = _leg_arrays(d)
        (r0, m), (r1, _) = _residual(torch.zeros_like(o), a), _residual(o, a)
        return tuple(float((r.norm(dim=-1) * m).sum() / m.sum()) for r in (r0, r1))

    with torch.no_grad():
        for tag, d in (("calibration", cal), ("held out", held)):
            print("leg keypoint residual, {} ({} renders): {:.4f} -> {:.4f} torso lengths".format(tag, len(d), *errors(d)))
            views = sorted({x["view"] for x in d})
            for dv in views if len(views) > 1 else []:
                print("    view +{:2d}: {:.4f} -> {:.4f}".format(dv, *errors([x for x in d if x["view"] == dv])))
    for part, xyz in zip(LEGS, o.detach().numpy()):
        print(f"  {part:6s} offset (left side, m): " + "  ".join(f"{c} {v:+.4f}" for c, v in zip("xyz", xyz)))


def bone_depths(cal: list[dict]) -> None:
    rows: dict[str, list[tuple[float, float]]] = {}
    for d in cal:
        jc = d["joints"] @ d["W"][:3, :3].T + d["W"][:3, 3]
        for a, b in MP_BONES:
            ia, ib = MP_POSE_INDEX[a], MP_POSE_INDEX[b]
            if min(d["kp"][ia, 2], d["kp"][ib, 2]) < 0.5:
                continue
            dm, dt = d["world"][ib] - d["world"][ia], jc[J.JOINT_INDEX[b]] - jc[J.JOINT_INDEX[a]]
            rows.setdefault(bone_kind((a, b)), []).append((dm[2] / np.linalg.norm(dm), dt[2] / np.linalg.norm(dt)))
    print("metric-landmark bone depth (unit-direction z) against the truth:")
    for kind, v in rows.items():
        v = np.array(v)
        slope = np.polyfit(v[:, 0], v[:, 1], 1)[0]
        print(f"  {kind:18s} n {len(v):3d}  slope {slope:+.3f}  mean difference {np.mean(v[:, 0] - v[:, 1]):+.3f}  "
              f"rmse {np.sqrt(np.mean((v[:, 0] - v[:, 1]) ** 2)):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cal", required=True, help="runner dataset folder(s) to calibrate on, comma-separated")
    ap.add_argument("--held-out", required=True, help="runner dataset folder(s) to check on, comma-separated")
    ap.add_argument("--views", default="0", help="ring views relative to the front, comma-separated (default: 0); "
                    "with several, the offsets' depth (z) is fitted too")
    ap.add_argument("--max-subjects", type=int, default=0, help="per folder (0: all)")
    args = ap.parse_args()
    body = load_body("free")
    views = [int(v) for v in args.views.split(",")]
    cal = collect(args.cal, body, views, args.max_subjects)
    held = collect(args.held_out, body, views, args.max_subjects)
    leg_offsets(cal, held, depth=len(views) > 1)
    bone_depths([d for d in cal if d["view"] == 0])


if __name__ == "__main__":
    main()

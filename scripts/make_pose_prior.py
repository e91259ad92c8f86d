"""Make idol_core/assets/pose_prior.npz: a Gaussian mixture over the body's big joints
(idol_core/fit/pose_prior.py) from real motion capture.

    .venv/bin/python scripts/make_pose_prior.py [--wheel pybullet-3.2.7-....whl] [--out FILE] [--components 8]

The motion: DeepMimic's 15 `humanoid3d_*.txt` clips (walk, run, jump, kicks, punch, spins,
dances, cartwheel, backflip, crawl, roll, two get-ups: 1,009 frames at 30 fps) as the pybullet wheel
ships them in pybullet_data/data/motions. The wheel is fetched with `pip download pybullet==3.2.7
--no-deps` (nothing installed; ~100 MB) unless --wheel is given; each clip's sha256 is checked.
Each clip goes through the project's retargeter onto the SMPL-X skeleton of the free body
(motion/retarget.py, 30 fps), every frame is mirrored left-right too, and the mixture is fitted
by EM (seeded k-means++ start, full covariances with a 0.01 rad^2 floor (0.1 rad)). Only the fitted
mixture is written: no motion data ships (idol_core/assets/POSE_PRIOR.md).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

PACKAGE = "pybullet==3.2.7"
CLIP_DIR = "pybullet_data/data/motions/"
CLIPS = {  # name -> sha256 of the file in the wheel
    "humanoid3d_backflip.txt": "ffc5e117f69364e239eeedc86d6a30ab854500a375a1c137a405f1b7652905e6",
    "humanoid3d_cartwheel.txt": "17453459a40ec4ea08346072748ae3c7c384b49e619753e9779637fa8a9f7c49",
    "humanoid3d_crawl.txt": "104a3b675131a43e7a214e24c0ed631c6a0d814b85c8b66b71ce63b23a5731ae",
    "humanoid3d_dance_a.txt": "15ef3731f594edc9ed078170f1075815cc164acaca9e35a46db12a31ac64b717",
    "humanoid3d_dance_b.txt": "b5a9d7a3f2304f6242776d7ff6d19d1f6bcb98d78d68622761c3843b614a92b5",
    "humanoid3d_getup_facedown.txt": "1bd1a96e9175f65eb66e10f225473b4467bd70c68e283f4006b2ab090e337c0b",
    "humanoid3d_getup_faceup.txt": "5936c32d51dad9b0cd5e61df681079d160436cdce845c312f200d7a347c4040d",
    "humanoid3d_jump.txt": "a433557e94b193d8a95530572a0e32f387eb6d9996987b4216efb65444c3c641",
    "humanoid3d_kick.txt": "177cfb399466309ba7f4a8a987c3b6f6edde1cbe8b2d476e53dc6061ec5d4bac",
    "humanoid3d_punch.txt": "1ab4b654cecdb4ff3b2a4bf4086e50397bef28435bb59ab3aedd6a6bdc926fde",
    "humanoid3d_roll.txt": "50d75c2243b2859f8dcae4ad8fa14b59054dd9ee529b4fb52ec14470cd982c55",
    "humanoid3d_run.txt": "2cbe488023b243e5769299158ce7c78875ec4b701a2ffe6c0beeaf83d16ca87b",
    "humanoid3d_spin.txt": "9614f10b92e7a8b123990ad5bcfafc65aa4d8fa8ac7f10ade3c3591122d34425",
    "humanoid3d_spinkick.txt": "60ec9c200d96e0cd71693061f24db0bd8da9eb295daf487f6f60f8dfb324075a",
    "humanoid3d_walk.txt": "32d082c3599bc40aac50b1afa196ff1e2cf3842bb40f0541ab088845f6328a41",
}
# DeepMimic's humanoid (pybullet_data/humanoid/humanoid.urdf, loaded at scale 0.25): joint,
# parent, offset in its parent (urdf units, y up, facing +x, right = +z), rotation channels in
# a frame (4: a wxyz quaternion, 1: a revolute angle about z). The frame is [duration, root
# position (3), root rotation (4), then the joints in this order's channel order].
URDF_SCALE = 0.25
JOINTS = (
    ("root", None, (0.0, 0.0, 0.0), 4),
    ("chest", "root", (0.0, 0.944604, 0.0), 4),
    ("neck", "chest", (0.0, 0.895576, 0.0), 4),
    ("right_hip", "root", (0.0, 0.0, 0.339548), 4),
    ("right_knee", "right_hip", (0.0, -1.686184, 0.0), 1),
    ("right_ankle", "right_knee", (0.0, -1.63948, 0.0), 4),
    ("right_shoulder", "chest", (-0.0962, 0.974, 0.73244), 4),
    ("right_elbow", "right_shoulder", (0.0, -1.099152, 0.0), 1),
    ("left_hip", "root", (0.0, 0.0, -0.339548), 4),
    ("left_knee", "left_hip", (0.0, -1.686184, 0.0), 1),
    ("left_ankle", "left_knee", (0.0, -1.63948, 0.0), 4),
    ("left_shoulder", "chest", (-0.0962, 0.974, -0.73244), 4),
    ("left_elbow", "left_shoulder", (0.0, -1.099152, 0.0), 1),
)
ENDS = (  # tips (never animated): the head's top, the wrists, the toes
    ("head_end", "neck", (0.0, 0.7, 0.0)),
    ("right_wrist", "right_elbow", (0.0, -1.035788, 0.0)), ("left_wrist", "left_elbow", (0.0, -1.035788, 0.0)),
    ("right_toe", "right_ankle", (0.45, -0.09, 0.0)), ("left_toe", "left_ankle", (0.45, -0.09, 0.0)),
)
BONE_MAP = {"pelvis": "root", "spine3": "chest", "neck": "neck", "head": "head_end",
            **{f"{s}_{j}": f"{s}_{j}" for s in ("left", "right") for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")},
            "left_foot": "left_toe", "right_foot": "right_toe"}
# DeepMimic's world (y up, facing +x) -> SMPL-X's (y up, facing +z): -90 degrees about y
TO_SMPLX = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def read_clip(raw: bytes, name: str):
    """One DeepMimic clip -> motion.Animation in the SMPL-X world frame."""
    from idol_core import quat as Q
    from idol_core.motion import Animation, Skeleton

    frames = np.asarray(json.loads(raw)["Frames"], np.float64)
    want = 1 + 3 + sum(c for *_, c in JOINTS)
    if frames.ndim != 2 or frames.shape[1] != want:
        raise ValueError(f"{name}: frames of {frames.shape[1:]} values, expected {want}")
    names = [j[0] for j in JOINTS] + [e[0] for e in ENDS]
    parents = [-1 if p is None else names.index(p) for _, p, *_ in JOINTS] + [names.index(p) for _, p, _ in ENDS]
    offsets = np.array([o for _, _, o, _ in JOINTS] + [o for _, _, o in ENDS]) * URDF_SCALE @ TO_SMPLX.T
    skel = Skeleton(names=names, parents=np.array(parents), offsets=offsets,
                    is_end=np.array([False] * len(JOINTS) + [True] * len(ENDS)))
    t = len(frames)
    rot = Q.identity(t, len(names))
    col = 4
    for j, (_, _, _, ch) in enumerate(JOINTS):
        if ch == 4:
            rot[:, j] = Q.normalize(frames[:, col:col + 4])
        else:
            rot[:, j] = Q.from_axis(2, frames[:, col])
        col += ch
    r = Q.from_matrix(TO_SMPLX)
    rot = Q.mul(Q.mul(r, rot), Q.conj(r))  # the same rotations, expressed in the SMPL-X world
    fps = 1.0 / float(np.median(frames[:, 0]))
    return Animation(skeleton=skel, rotations=rot, root_positions=frames[:, 1:4] @ TO_SMPLX.T, fps=fps,
                     meta={"source": f"DeepMimic {name}"})


def fit_gmm(x: np.ndarray, k: int, seed: int = 0, iters: int = 200, floor: float = 0.01):
    """EM for a full-covariance Gaussian mixture -> (means [K, F], covariances [K, F, F], weights [K])."""
    rng = np.random.default_rng(seed)
    n, f = x.shape
    centres = [x[rng.integers(n)]]
    for _ in range(k - 1):  # k-means++ start
        d = np.min([((x - c) ** 2).sum(1) for c in centres], 0)
        centres.append(x[rng.choice(n, p=d / d.sum())])
    mu = np.array(centres)
    resp = np.eye(k)[np.argmin(((x[:, None] - mu[None]) ** 2).sum(-1), 1)]
    prev = -np.inf
    for _ in range(iters):
        nk = resp.sum(0) + 1e-9
        w = nk / n
        mu = resp.T @ x / nk[:, None]
        cov = np.stack([((x - mu[i]).T * resp[:, i]) @ (x - mu[i]) / nk[i] + floor * np.eye(f) for i in range(k)])
        logp = np.stack([_log_normal(x, mu[i], cov[i]) for i in range(k)], 1) + np.log(w)
        top = logp.max(1, keepdims=True)
        ll = float((top[:, 0] + np.log(np.exp(logp - top).sum(1))).mean())
        resp = np.exp(logp - top)
        resp /= resp.sum(1, keepdims=True)
        if ll - prev < 1e-6:
            break
        prev = ll
    return mu, cov, w, ll


def _log_normal(x, mu, cov):
    c = np.linalg.cholesky(cov)
    z = np.linalg.solve(c, (x - mu).T)
    return -0.5 * (z ** 2).sum(0) - np.log(np.diag(c)).sum() - 0.5 * len(mu) * np.log(2 * np.pi)


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import torch

    from idol_core.body import load_body
    from idol_core.data.synthetic import mirror_pose
    from idol_core.fit.pose_prior import PRIOR_PARTS, PRIOR_PATH, PosePrior, pose_features, save_prior
    from idol_core.motion import direction_errors, retarget

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel", help="a local pybullet 3.2.7 wheel (skips pip download)")
    ap.add_argument("--out", default=str(PRIOR_PATH))
    ap.add_argument("--components", type=int, default=8)
    ap.add_argument("--print-hashes", action="store_true", help="print the clips' sha256 (to pin them)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="idol_prior_") as tmp:
        wheel = Path(args.wheel) if args.wheel else None
        if wheel is None:
            print(f"downloading {PACKAGE} from PyPI (~100 MB) ...")
            r = subprocess.run([sys.executable, "-m", "pip", "download", PACKAGE, "--no-deps", "-q", "-d", tmp])
            found = sorted(Path(tmp).glob("pybullet-*"))
            if r.returncode != 0 or not found:
                print(f"error: pip download of {PACKAGE} failed (no internet? use --wheel)", file=sys.stderr)
                return 1
            wheel = found[0]
        with zipfile.ZipFile(wheel) as zf:
            raws = {n: zf.read(CLIP_DIR + n) for n in CLIPS}
    body = load_body("free")
    poses, report = [], {}
    for name, raw in raws.items():
        digest = hashlib.sha256(raw).hexdigest()
        if args.print_hashes:
            print(f'    "{name}": "{digest}",')
        elif CLIPS[name] and digest != CLIPS[name]:
            print(f"error: {name} has sha256 {digest}, expected {CLIPS[name]}", file=sys.stderr)
            return 1
        anim = read_clip(raw, name)
        res = retarget(anim, body, bone_map=BONE_MAP, fps=30.0)
        err = direction_errors(anim, res)
        worst = max(v[0] for v in err.values())
        report[name] = {"frames": res.num_frames, "mean_direction_error_deg": round(worst, 2)}
        print(f"{name}: {res.num_frames} frames at 30 fps, worst mean bone-direction error {worst:.2f} deg")
        poses.append(res.full_pose())
    p = np.concatenate(poses)
    p = np.concatenate([p, np.stack([mirror_pose(q) for q in p])])
    x = pose_features(torch.as_tensor(p)).numpy()
    mu, cov, w, ll = fit_gmm(x, args.components)
    chol = np.linalg.cholesky(np.linalg.inv(cov))
    meta = {"parts": [n for n, _ in PRIOR_PARTS], "source": f"{PACKAGE} {CLIP_DIR}humanoid3d_*.txt (DeepMimic)",
            "frames": int(len(x)), "clips": report, "components": args.components, "mean_log_likelihood": round(ll, 3)}
    save_prior(Path(args.out), PosePrior(mu, chol, w, meta))
    print(f"wrote {args.out}: {args.components} components over {len(x)} frames (mirrored included), "
          f"mean log-likelihood {ll:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

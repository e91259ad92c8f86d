"""A synthetic SMPL-X model file in the official key layout: random but valid arrays
(the real files are licensed and never shipped)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from idol_core.body import joints as J

V, F = 10475, 20908  # the official counts (smplx's vertex selector indexes up to ~10K)


def write_synthetic_smplx(folder: Path, seed: int = 0, gender: str = "NEUTRAL") -> Path:
    rng = np.random.default_rng(seed)
    # A plausible rest skeleton: joints spread over a 1.7 m body, vertices scattered near joints.
    joints = rng.normal(0, 0.25, (J.NUM_JOINTS, 3)) * np.array([1.0, 2.5, 0.3])
    host = rng.integers(0, J.NUM_JOINTS, V)
    v_template = joints[host] + rng.normal(0, 0.05, (V, 3))
    jreg = np.zeros((J.NUM_JOINTS, V))
    for j in range(J.NUM_JOINTS):
        idx = rng.choice(V, 12, replace=False)
        jreg[j, idx] = rng.random(12) + 0.1
    jreg /= jreg.sum(1, keepdims=True)
    w = rng.random((V, J.NUM_JOINTS)) ** 8
    w[np.arange(V), host] += 1.0
    w /= w.sum(1, keepdims=True)
    kintree = np.stack([np.array(J.PARENTS, dtype=np.int64), np.arange(J.NUM_JOINTS)])
    kintree[0, 0] = 4294967295  # as in the official files (uint32 -1)
    arrays = dict(
        v_template=v_template.astype(np.float32),
        f=rng.integers(0, V, (F, 3)).astype(np.int32),
        shapedirs=(rng.normal(0, 0.01, (V, 3, 400))).astype(np.float32),
        posedirs=(rng.normal(0, 0.005, (V, 3, 9 * (J.NUM_JOINTS - 1)))).astype(np.float32),
        J_regressor=jreg.astype(np.float32),
        weights=w.astype(np.float32),
        kintree_table=kintree,
        hands_componentsl=np.linalg.qr(rng.normal(size=(45, 45)))[0].astype(np.float32),
        hands_componentsr=np.linalg.qr(rng.normal(size=(45, 45)))[0].astype(np.float32),
        hands_meanl=rng.normal(0, 0.2, 45).astype(np.float32),
        hands_meanr=rng.normal(0, 0.2, 45).astype(np.float32),
        lmk_faces_idx=rng.integers(0, F, 51).astype(np.int64),
        lmk_bary_coords=np.full((51, 3), 1 / 3, dtype=np.float32),
        dynamic_lmk_faces_idx=rng.integers(0, F, (79, 17)).astype(np.int64),
        dynamic_lmk_bary_coords=np.full((79, 17, 3), 1 / 3, dtype=np.float32),
        vt=rng.random((11000, 2)).astype(np.float32),
        ft=rng.integers(0, 11000, (F, 3)).astype(np.int32),
    )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"SMPLX_{gender}.npz"
    np.savez(path, **arrays)
    return path

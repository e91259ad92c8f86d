"""A pose prior learned from real motion: a Gaussian mixture over the body's big joints.

Features (PRIOR_PARTS, 27 numbers): the axis-angle of the torso's bend relative to the pelvis
(spine1 * spine2 * spine3), of each thigh relative to the pelvis, each shin to its thigh, each
upper arm relative to the chest (collar * shoulder: mocap skeletons seldom have collars, and the
upper arm's orientation is what an image shows), each forearm to its upper arm. The energy is
SMPLify's max-mixture approximation:

    E(pose) = min_k  1/2 |L_k^T (x - mu_k)|^2 + c_k,   c_k = -log w_k - log det L_k  (shifted: min_k c_k = 0)

with L_k the Cholesky factor of the k-th precision. The mixture ships as
idol_core/assets/pose_prior.npz (no pickle), made by scripts/make_pose_prior.py from motion
capture (see idol_core/assets/POSE_PRIOR.md for the data and its licence).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..body import joints as J
from ..rotations import axis_angle_to_matrix, matrix_to_axis_angle

PRIOR_PATH = Path(__file__).resolve().parent.parent / "assets" / "pose_prior.npz"
# (feature name, the chain of joints whose local rotations compose into it)
PRIOR_PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("torso", ("spine1", "spine2", "spine3")),
    ("left_thigh", ("left_hip",)), ("right_thigh", ("right_hip",)),
    ("left_shin", ("left_knee",)), ("right_shin", ("right_knee",)),
    ("left_upper_arm", ("left_collar", "left_shoulder")), ("right_upper_arm", ("right_collar", "right_shoulder")),
    ("left_forearm", ("left_elbow",)), ("right_forearm", ("right_elbow",)),
)
NUM_FEATURES = 3 * len(PRIOR_PARTS)


_CHAINS = [[J.JOINT_INDEX[n] for n in chain] for _, chain in PRIOR_PARTS]
_USED = sorted({j for c in _CHAINS for j in c})


def pose_features(full_pose: Tensor) -> Tensor:
    """full_pose [..., 55, 3] axis-angle -> [..., 27] (PRIOR_PARTS, each an axis-angle)."""
    rot = dict(zip(_USED, axis_angle_to_matrix(full_pose[..., _USED, :]).unbind(-3)))
    parts = []
    for chain in _CHAINS:
        m = rot[chain[0]]
        for j in chain[1:]:
            m = m @ rot[j]
        parts.append(m)
    return matrix_to_axis_angle(torch.stack(parts, -3)).flatten(-2)


@dataclass(frozen=True)
class PosePrior:
    means: np.ndarray  # [K, F]
    precision_chol: np.ndarray  # [K, F, F] lower-triangular L_k, precision = L_k L_k^T
    weights: np.ndarray  # [K] mixture weights, sum 1
    meta: dict

    @property
    def constants(self) -> np.ndarray:
        """[K] c_k = -log w_k - log det L_k, shifted so that the smallest is 0."""
        c = -np.log(self.weights) - np.log(np.diagonal(self.precision_chol, axis1=1, axis2=2)).sum(1)
        return c - c.min()

    def energy(self, full_pose: Tensor) -> Tensor:
        """full_pose [..., 55, 3] -> [...] the max-mixture negative log-likelihood (>= 0)."""
        x = pose_features(full_pose)
        mu = torch.as_tensor(self.means, dtype=x.dtype, device=x.device)
        chol = torch.as_tensor(self.precision_chol, dtype=x.dtype, device=x.device)
        c = torch.as_tensor(self.constants, dtype=x.dtype, device=x.device)
        d = x[..., None, :] - mu  # [..., K, F]
        y = torch.einsum("...kf,kfg->...kg", d, chol)  # L_k^T d
        return (0.5 * (y ** 2).sum(-1) + c).min(-1).values


def save_prior(path: Path, prior: PosePrior) -> None:
    import json

    from ..io.atomic import write_atomic

    def write(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez(f, means=prior.means, precision_chol=prior.precision_chol, weights=prior.weights,
                     meta=np.frombuffer(json.dumps(prior.meta, sort_keys=True).encode(), np.uint8))

    write_atomic(path, write)


@lru_cache(maxsize=4)
def load_prior(path: str = str(PRIOR_PATH)) -> PosePrior:
    """The shipped mixture (or another file of the same form); IdolError when it is not one."""
    import json

    from ..errors import IdolError
    from ..io.safe_files import limit_shapes, read_npz

    d = read_npz(path, check=limit_shapes(1 << 20), what="pose prior", keys={"means", "precision_chol", "weights", "meta"})
    try:
        means, chol, w = (np.asarray(d[k], np.float64) for k in ("means", "precision_chol", "weights"))
        meta = json.loads(bytes(np.asarray(d["meta"], np.uint8)).decode())
        k, f = means.shape
        if f != NUM_FEATURES or chol.shape != (k, f, f) or w.shape != (k,) or not np.isfinite(chol).all():
            raise ValueError(f"shapes means {means.shape}, precision_chol {chol.shape}, weights {w.shape}")
        if meta.get("parts") != [p for p, _ in PRIOR_PARTS]:
            raise ValueError(f"its features are {meta.get('parts')}")
    except (KeyError, ValueError, UnicodeDecodeError) as e:
        raise IdolError(f"{path}: not a pose prior ({e})") from None
    return PosePrior(means, chol, w / w.sum(), meta)

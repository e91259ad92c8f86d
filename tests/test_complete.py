"""The part-aware completion of what the photo does not see (avatar/complete.py), the default
network path's rule (issue 21): a front-only motif and a face must not reappear on the back.

A synthetic subject (train/synthetic.make_subject, own renderer) wears a shirt with a
high-contrast chest motif seen only from the front, and has a face (eyes, brows, lips) with hair
over the top and back of the head. It is reconstructed from its front view with its known body
and camera (as the eval does); the back view (180 deg) is rendered, mirrored left-right and
correlated with the detail's pattern (the front view with it less the front view without it)
inside its box (normalised correlation, the best over shifts of +-10 rows, +-5 columns: front
and back surfaces lie at different depths and heights; train/evaluate.mirrored_correlation). The mirrored
fill of `--model baseline` copies them (0.70 / 0.83 here); the default path must not (<= 0.1).
"""
from __future__ import annotations

import numpy as np
import pytest

from idol_core.avatar.complete import PARTS, complete_colors, part_labels, seen_confidence
from idol_core.avatar.photo import baseline_avatar, network_avatar, photo_color_prior
from idol_core.body import joints as J
from idol_core.body.sampling import sample_surface_by_uv
from idol_core.data.regions import landmarks
from idol_core.skinning import weight_volume_for
from idol_core.train.evaluate import mirrored_correlation, render_avatar
from idol_core.train.records import known_fit
from idol_core.train.synthetic import make_subject

W, H = 320, 448


def detail_paint(motif: bool, face: bool):
    """paint() for make_subject: skin, a shirt, trousers, hair over the top and back of the head;
    with `motif` a yellow / dark checker + a cross on the chest front only, with `face` dark eyes
    and brows and red lips."""

    def paint(body, f, bary, rng):
        lm = landmarks(body)
        w = np.einsum("nkj,nk->nj", body.lbs_weights[body.faces[f]], bary)
        p = np.einsum("nkc,nk->nc", body.v_template[body.faces[f]], bary)
        x, y, z = p.T
        part = part_labels(w)
        name = lambda *ns: np.isin(part, [PARTS.index(n) for n in ns])  # noqa: E731
        col = np.tile([0.85, 0.62, 0.5], (len(p), 1))  # skin
        shirt = name("torso", "left_upper_arm", "right_upper_arm") & (y > lm.hip_y + 0.05)
        col[shirt] = [0.2, 0.45, 0.75]
        col[name("torso", "left_thigh", "right_thigh", "left_shin", "right_shin") & ~shirt] = [0.25, 0.25, 0.3]
        col[name("left_foot", "right_foot")] = [0.1, 0.1, 0.1]
        head = name("head")
        hair = head & ((z < lm.head[2] - 0.01) | (y > lm.eye_y + 0.05))
        col[hair] = [0.3, 0.18, 0.08]
        if motif:
            box = shirt & (z > 0.06) & (np.abs(x) < 0.1) & (np.abs(y - lm.chest_y + 0.03) < 0.09)
            check = ((np.floor(x / 0.035) + np.floor(y / 0.035)) % 2 == 0)
            cross = (np.abs(x - 0.02) < 0.012) | (np.abs(y - lm.chest_y + 0.01) < 0.012)
            col[box & check] = [0.95, 0.85, 0.1]
            col[box & ~check] = [0.1, 0.05, 0.15]
            col[box & cross] = [0.9, 0.1, 0.1]
        if face:
            front = head & (z > lm.eye_z - 0.03)
            for s in (-1, 1):
                eye = front & (np.hypot(x - s * lm.eye_x, y - lm.eye_y) < 0.012)
                brow = front & (np.abs(x - s * lm.eye_x) < 0.022) & (np.abs(y - lm.eye_y - 0.025) < 0.006)
                col[eye | brow] = [0.05, 0.03, 0.03]
            lips = head & (z > lm.eye_z - 0.05) & (np.abs(x) < 0.025) & (np.abs(y - lm.eye_y + 0.075) < 0.008)
            col[lips] = [0.75, 0.1, 0.15]
        return col

    return paint


def _box(diff: np.ndarray, pad: int = 2) -> tuple[slice, slice]:
    ys, xs = np.where(np.abs(diff).max(-1) > 0.08)
    assert len(ys) > 30, "the detail is not seen in the front view"
    return slice(ys.min() - pad, ys.max() + pad + 1), slice(xs.min() - pad, xs.max() + pad + 1)


def build_case(body) -> dict:
    kw = dict(width=W, height=H, num_points=40_000, num_views=2)  # views: 0 front, 1 back (180 deg)
    full = make_subject(body, 3, paint=detail_paint(True, True), **kw)
    plain = make_subject(body, 3, paint=detail_paint(False, False), **kw)
    # each detail's pattern: the front view with it less the front view without it, and its box
    pattern = {"motif": make_subject(body, 3, paint=detail_paint(True, False), **kw).views[0],
               "face": make_subject(body, 3, paint=detail_paint(False, True), **kw).views[0]}
    pattern = {k: v.astype(np.float32) / 255 - plain.view(0) for k, v in pattern.items()}
    boxes = {k: _box(v) for k, v in pattern.items()}
    fit = known_fit(full)
    samples = sample_surface_by_uv(body, 50_000, 0)  # the product's default count
    volume = weight_volume_for(body)
    avatars = {"baseline": baseline_avatar(body, samples, fit, fit.crop.image, volume),
               "tiny before": network_avatar("tiny", body, samples, fit, fit.crop.image, volume, complete=False),
               "tiny": network_avatar("tiny", body, samples, fit, fit.crop.image, volume)}
    backs = {k: render_avatar(av, body, fit, [full.cameras[1]])[0].numpy() for k, av in avatars.items()}
    front = full.view(0)
    backs["ground truth back"] = full.view(1)
    ncc = {k: {d: mirrored_correlation(pattern[d], back, boxes[d]) for d in boxes} for k, back in backs.items()}
    # the same against what the true back does not have: the render less the ground truth's back
    # (a back that differs from the truth only by a flat colour, or not at all, scores 0)
    ncc.update({f"{k} - truth": {d: mirrored_correlation(pattern[d], back - full.view(1), boxes[d]) for d in boxes}
                for k, back in backs.items() if k != "ground truth back"})
    print("normalised correlation with the front, back view:", ncc)
    return dict(body=body, fit=fit, samples=samples, volume=volume, avatars=avatars, ncc=ncc, front=front,
                backs=backs, boxes=boxes)


@pytest.fixture(scope="module")
def case(free_body):
    return build_case(free_body)


def test_front_motif_and_face_do_not_reach_the_back(case):
    ncc = case["ncc"]
    # the measure sees a mirrored copy: the baseline's fill puts both on the back
    assert ncc["baseline"]["motif"] > 0.5 and ncc["baseline - truth"]["face"] > 0.3, ncc
    # the true back has no motif; its hair / neck edges give the face's box a floor of ~0.28
    assert ncc["ground truth back"]["motif"] < 0.1 and ncc["ground truth back"]["face"] < 0.4, ncc
    # the default path (tiny + completion) has neither: the motif <= 0.1, the face no more than
    # the true back's floor and <= 0.1 once the true back is taken away
    assert ncc["tiny"]["motif"] <= 0.1 and ncc["tiny - truth"]["motif"] <= 0.1, ncc
    assert ncc["tiny - truth"]["face"] <= 0.1 and ncc["tiny"]["face"] <= ncc["ground truth back"]["face"] + 0.05, ncc


def test_completion_keeps_what_the_photo_sees_and_baseline_keeps_its_fill(case):
    av, body, fit, samples, volume = (case[k] for k in ("avatars", "body", "fit", "samples", "volume"))
    c = photo_color_prior(body, samples, fit, fit.crop.image, volume)
    # --model baseline: exactly the colour prior's projection + mirrored fill
    np.testing.assert_allclose(av["baseline"].colors, np.clip(c.prior[:, :3], 0, 1), atol=1e-6)
    assert av["baseline"].meta["model"] == "baseline" and "completion" not in av["baseline"].meta
    # the default path changes only what the photo does not see well; the rest is the network's
    changed = np.abs(av["tiny"].colors - av["tiny before"].colors).max(1) > 1e-6
    seen = c.prior[:, 3] > 0.5
    info = av["tiny"].meta["completion"]
    assert 0.3 < changed.mean() < 0.8 and changed.mean() <= info["completed_fraction"] + 1e-9
    assert (~changed[seen]).mean() > 0.6  # most of what the baseline calls visible is untouched
    # the hidden side changed: the back's colours no longer follow the front's motif / face
    assert changed[~seen].mean() > 0.9


def test_occluded_region_is_filled_from_its_own_part():
    """A flat 'torso' strip behind a 'hand' strip closer to the camera: the torso points next to
    the hand (in the image) are not trusted, and the hidden ones take the torso's own colour,
    never the hand's."""
    rng = np.random.default_rng(0)
    n = 6000
    # canonical: torso points in a plane z = 0.1 (x in [-0.2, 0.2], y in [-0.3, 0.3]); hand points
    # in front of the middle (z = 0.3, |x| < 0.04)
    tor = np.c_[rng.uniform(-0.2, 0.2, n), rng.uniform(-0.3, 0.3, n), np.full(n, 0.1)]
    hnd = np.c_[rng.uniform(-0.04, 0.04, 1500), rng.uniform(-0.3, 0.3, 1500), np.full(1500, 0.3)]
    pts = np.r_[tor, hnd]
    weights = np.zeros((len(pts), J.NUM_JOINTS))
    weights[:n, J.JOINT_INDEX["spine2"]] = 1
    weights[n:, J.JOINT_INDEX["left_wrist"]] = 1
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    # camera at z = 3 looking down -z (OpenCV: x right, y down)
    w2c = np.diag([1.0, -1.0, -1.0, 1.0])
    w2c[2, 3] = 3.0
    k = np.array([[800.0, 0, 256], [0, 800.0, 256], [0, 0, 1]])
    mask = np.ones((512, 512))
    part = part_labels(weights)
    conf, _ = seen_confidence(pts, normals, part, k, w2c, mask)
    behind = (np.abs(tor[:, 0]) < 0.03)
    assert conf[:n][behind].max() == 0.0  # behind the hand
    assert conf[:n][np.abs(tor[:, 0]) > 0.12].mean() > 0.99  # well clear of it
    near = (np.abs(tor[:, 0]) > 0.045) & (np.abs(tor[:, 0]) < 0.055)
    assert conf[:n][near].max() == 0.0  # beside the hand in the image: the fit's hand may be off
    colors = np.r_[np.tile([0.2, 0.4, 0.8], (n, 1)), np.tile([1.0, 1.0, 1.0], (1500, 1))]  # blue shirt, white hand
    colors[:n][behind] = [1.0, 1.0, 1.0]  # what a projection / mirror would paint there: the hand
    rest = np.asarray(np.zeros((J.NUM_JOINTS, 3)))
    rest[J.JOINT_INDEX["left_wrist"]] = [0.0, 0.0, 0.3]
    rest[J.JOINT_INDEX["left_middle1"]] = [0.0, -0.1, 0.3]
    rest[[J.JOINT_INDEX["left_eye_smplhf"], J.JOINT_INDEX["right_eye_smplhf"]], 1] = 5.0  # no face here
    out, _, _ = complete_colors(colors, pts, normals, weights, pts, normals, rest, k, w2c, mask)
    np.testing.assert_allclose(out[:n][behind], [[0.2, 0.4, 0.8]] * behind.sum(), atol=0.02)
    np.testing.assert_allclose(out[n:], colors[n:])  # the hand is seen: unchanged

"""Single-image SMPL-X estimation: person mask + keypoints (mediapipe, bundled models),
SMPLify-style optimisation of shape, pose, hands and camera, IDOL's input framing.

    from idol_core.body import load_body
    from idol_core.fit import fit_image, save_fit_json
    res = fit_image("photo.jpg", load_body("free"))
    save_fit_json(res, "photo.json")
"""
from .api import FitResult, fit_image, load_fit_json, preview_image, save_fit_json
from .smplify import FitConfig

__all__ = ["FitConfig", "FitResult", "fit_image", "load_fit_json", "preview_image", "save_fit_json"]

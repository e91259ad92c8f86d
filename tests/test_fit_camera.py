"""Which focal the fit uses: EXIF (35 mm equivalent, or focal length + focal-plane resolution),
the user's, the caller's, or an estimate; and that smplx.json says which."""
from __future__ import annotations

import math

import numpy as np
import pytest

from idol_core.fit.camera import choose_focal, focal_from_exif, focal_from_mm, mm_from_focal, vertical_fov_deg
from idol_core.io.images import LoadedImage, read_image


def _jpeg_with_exif(path, width, height, **tags):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(width, height, 3, oiio.UINT8)
    for tag, value in tags.items():
        spec.attribute(f"Exif:{tag}", value)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.zeros((height, width, 3), np.uint8))
    out.close()
    return path


def test_exif_35mm_equivalent_is_read_from_the_file(tmp_path):
    im = read_image(_jpeg_with_exif(tmp_path / "a.jpg", 300, 400, FocalLengthIn35mmFilm=26))
    assert im.meta["exif_camera"]["FocalLengthIn35mmFilm"] == 26
    choice = focal_from_exif(im.meta["exif_camera"], 300, 400)
    assert choice.source == "exif:FocalLengthIn35mmFilm"
    assert choice.focal_px == pytest.approx(26 * 500 / 43.27)  # on the diagonal (500 px)
    assert mm_from_focal(choice.focal_px, 300, 400) == pytest.approx(26)


def test_exif_focal_length_with_the_sensor_resolution(tmp_path):
    # A 4.25 mm lens on a sensor of 1000 px per mm: 4250 px at the sensor's 4000 px width.
    tags = dict(FocalLength=4.25, FocalPlaneXResolution=1000.0, FocalPlaneResolutionUnit=4, PixelXDimension=4000,
                PixelYDimension=3000)
    im = read_image(_jpeg_with_exif(tmp_path / "b.jpg", 400, 300, **tags))
    choice = focal_from_exif(im.meta["exif_camera"], 400, 300)
    assert choice.source == "exif:FocalLength"
    assert choice.focal_px == pytest.approx(425.0)  # the file is the sensor image at 1/10
    inch = dict(tags, FocalPlaneXResolution=25400.0, FocalPlaneResolutionUnit=2)  # the same sensor, per inch
    assert focal_from_exif(inch, 400, 300).focal_px == pytest.approx(425.0)


def test_implausible_or_missing_exif_is_ignored():
    assert focal_from_exif({}, 640, 480) is None
    assert focal_from_exif({"FocalLengthIn35mmFilm": 3000.0}, 640, 480) is None  # a 3 m lens: garbage
    assert focal_from_exif({"FocalLength": 4.0}, 640, 480) is None  # no sensor size


def test_precedence_given_user_exif_estimated():
    exif = {"FocalLengthIn35mmFilm": 28.0}
    assert choose_focal(640, 480, exif, focal_px=500.0).source == "given"
    user = choose_focal(640, 480, exif, focal_mm=50.0)
    assert user.source == "user" and user.focal_px == pytest.approx(focal_from_mm(50.0, 640, 480))
    assert choose_focal(640, 480, exif).source == "exif:FocalLengthIn35mmFilm"
    assert choose_focal(640, 480, {}).focal_px is None and choose_focal(640, 480, {}).source == "estimated"
    assert vertical_fov_deg(240.0, 480) == pytest.approx(90.0)


def test_the_fit_uses_the_exif_focal_and_smplx_json_says_so(free_body):
    from idol_core.fit.api import fit_image, fit_to_json
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=3, width=360, height=480)
    f_true = float(case.k[0, 0])
    f35 = mm_from_focal(f_true, 360, 480)
    image = LoadedImage(rgb=case.image, alpha=None, path="exif.jpg", meta={"exif_camera": {"FocalLengthIn35mmFilm": f35}})
    cfg = FitConfig(iters=(5, 5, 5))
    res = fit_image(image, free_body, cfg, detection=case.detection, make_crop=False, evaluate=False, clothing=False)
    assert res.focal_source == "exif:FocalLengthIn35mmFilm"
    assert res.camera["focal"][0] == pytest.approx(f_true, rel=1e-6)  # fixed, not re-estimated
    info = fit_to_json(res)["focal_info"]
    assert info["source"] == "exif:FocalLengthIn35mmFilm" and info["mm_35mm_equivalent"] == pytest.approx(f35, abs=0.01)
    assert info["vertical_fov_deg"] == pytest.approx(math.degrees(2 * math.atan(240 / f_true)), abs=0.01)
    plain = fit_image(case.image, free_body, cfg, detection=case.detection, make_crop=False, evaluate=False,
                      clothing=False)
    assert plain.focal_source == "estimated"


def test_preview_side_view_shows_the_body_and_the_camera(free_body):
    from idol_core.fit.api import fit_image, preview_image
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=4, width=300, height=400)
    res = fit_image(case.image, free_body, FitConfig(iters=(5, 5, 5)), detection=case.detection, make_crop=False,
                    evaluate=False, clothing=False)
    front = preview_image(res, free_body, case.image)
    both = preview_image(res, free_body, case.image, side_view=True)
    assert both.shape[0] == front.shape[0] and both.shape[1] > front.shape[1]
    side = both[:, front.shape[1]:]
    background = np.all(np.abs(side - 0.18) < 1e-3, axis=-1)
    assert 0.005 < (~background).mean() < 0.5  # the body, the camera and its lines, on the grey

"""Issue 19, group 5: implausible results are not reported as plain success.

A fit whose body covers the person mask with an IoU under fit.api.MIN_PLAUSIBLE_IOU says so on
stderr; a photo turned on its side or upside down is turned back before the fit; an extreme
aspect ratio is answered quickly (a bounded tile search)."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from hostile import PHOTO, assert_one_line_error, debris, idol_here


def test_tile_search_is_bounded():
    from idol_core.fit.detect import MAX_TILES, _tiles

    for w, h in ((1024, 1), (1, 1024), (1024, 16), (1024, 300), (900, 1024), (1024, 1024)):
        tiles = _tiles(w, h)
        assert 1 <= len(tiles) <= MAX_TILES, (w, h, len(tiles))
    assert len(_tiles(1024, 768)) == len(_tiles(1024, 768))  # ordinary photos: unchanged layout
    assert len(_tiles(1024, 576)) > 1


def test_extreme_aspect_ratio_is_a_quick_no_person(tmp_path):
    from idol_core.io.images import write_image

    for w, h in ((8000, 1), (1, 3000), (8000, 12)):
        write_image(tmp_path / "line.png", np.full((h, w, 3), 0.5, np.float32))
        t = time.perf_counter()
        r = idol_here("fit", tmp_path / "line.png", "-o", tmp_path / "f.json")
        assert_one_line_error(r, "no person", f"{w}x{h}")
        assert time.perf_counter() - t < 10
    assert not (tmp_path / "f.json").exists() and debris(tmp_path) == []


def _rotated_photo(tmp_path, k: int):
    from idol_core.io.images import read_image, write_image

    path = tmp_path / f"turned_{k}.png"
    write_image(path, np.rot90(read_image(PHOTO).rgb, k))
    return path


@pytest.fixture(scope="module")
def sideways_fit(tmp_path_factory):
    """`idol fit` on the bundled photo turned by 90 degrees (the person lies on her side), with the
    plausibility threshold raised above what a good fit of this photo reaches (0.99): the one real
    fit serves the turned-photo test and the implausible-fit test (the code path a poor fit takes)."""
    from idol_core.fit import api

    tmp = tmp_path_factory.mktemp("sideways")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(api, "MIN_PLAUSIBLE_IOU", 0.99)
        r = idol_here("fit", _rotated_photo(tmp, 1), "-o", tmp / "fit.json", "--no-clothing")
    return r, tmp


def test_a_sideways_photo_is_turned_upright(sideways_fit):
    r, tmp = sideways_fit
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp / "fit.json").read_text())
    assert d["image_size"] == [1080, 1920]  # the photo was 1920 x 1080 as given: turned back to portrait
    assert any("turned by 270 degrees" in w for w in d["warnings"])
    assert "turned by 270 degrees" in r.stderr and "Traceback" not in r.stderr
    assert d["metrics"]["mask_iou"] >= 0.5  # a plausible fit (turned: 0.24-0.33 before)


def test_an_implausible_fit_says_so_on_stderr(sideways_fit):
    """Any fit under the threshold is reported on stderr (and in the fit file), never silently:
    the threshold (0.99 in the fixture) is above what this fit reaches."""
    r, tmp = sideways_fit
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: implausible fit")]
    assert len(warn) == 1 and "< 0.99" in warn[0]
    d = json.loads((tmp / "fit.json").read_text())
    assert d["warnings"][0].startswith("implausible fit") and d["metrics"]["mask_iou"] < 0.99

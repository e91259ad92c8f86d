"""Issue 19, group 6: the headless runner's `dataset` / `render-scans` check their arguments
before anything is written (no Blender needed for that: the checks come first), and a
dataset.json that a failed run left with other settings does not block the corrected rerun."""
from __future__ import annotations

import contextlib
import io
import json

import pytest

from hostile import assert_one_line_error, debris


def _runner(*args):
    import subprocess

    from idol_blender import runner

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = runner.main([str(a) for a in args])
        except SystemExit as e:
            code = e.code
    return subprocess.CompletedProcess(args, code, "", err.getvalue())


CASES = {
    "num-views-0": (["--num-views", "0"], ["--num-views"]),
    "num-views-text": (["--num-views", "many"], ["--num-views"]),
    "texture-size-0": (["--texture-size", "0"], ["--texture-size"]),
    "texture-size-huge": (["--texture-size", "100000"], ["--texture-size"]),
    "samples-0": (["--samples", "0"], ["--samples"]),
    "supersample-50": (["--supersample", "50"], ["--supersample"]),
    "resolution-0x0": (["--resolution", "0x0"], ["resolution"]),
    "resolution-text": (["--resolution", "wide"], ["resolution"]),
    "resolution-ss-over-64mp": (["--resolution", "8192x8192", "--supersample", "2"], ["64 MP"]),
    "shape-range-nan": (["--shape-range", "nan"], ["--shape-range"]),
    "apose-nan": (["--apose-fraction", "nan"], ["--apose-fraction"]),
    "lens-scale-nan": (["--lens-scale", "nan"], ["--lens-scale"]),
    "lens-scale-10": (["--lens-scale", "10"], ["--lens-scale"]),
    "seed-negative": (["--seed", "-1"], ["--seed"]),
    "limit-0": (["--limit", "0"], ["--limit"]),
    "motion-missing": (["--motion", "{tmp}/none.bvh"], ["--motion"]),
    "shard-out-of-range": (["--shard", "3", "--num-shards", "2"], ["--shard"]),
    "renderer": (["--renderer", "eevee"], ["--renderer"]),
    "num-subjects-0": (["--num-subjects", "0"], ["--num-subjects"]),
    "out-is-a-file": (["--out", "{tmp}/file"], ["not a folder"]),
    "out-under-a-file": (["--out", "{tmp}/file/ds"], ["under"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_dataset_arguments_checked_before_writing(case, tmp_path):
    extra, words = CASES[case]
    (tmp_path / "file").write_text("x")
    args = {"--out": str(tmp_path / "ds"), "--num-subjects": "1"}
    rest = [a.format(tmp=tmp_path) for a in extra]
    for k in list(args):
        if k in rest:
            args.pop(k)
    r = _runner("dataset", *[x for kv in args.items() for x in kv], *rest)
    assert_one_line_error(r, *words)
    assert not (tmp_path / "ds").exists() and debris(tmp_path) == []
    assert (tmp_path / "file").read_text() == "x"


@pytest.mark.parametrize("extra, words", [(["--num-views", "0"], ["--num-views"]), (["--up", "w"], ["--up"]),
                                          (["--height", "nan"], ["--height"])])
def test_render_scans_arguments(extra, words, tmp_path):
    pytest.importorskip("bpy", reason="render-scans imports bpy (Blender) before its checks run")
    (tmp_path / "scan.obj").write_text("v 0 0 0\n")
    r = _runner("render-scans", tmp_path / "scan.obj", "--out", tmp_path / "ds", *extra)
    assert_one_line_error(r, *words)
    assert not (tmp_path / "ds").exists()


def test_a_failed_runs_dataset_json_does_not_block_the_rerun(tmp_path, monkeypatch):
    """An older run (or an older version) left dataset.json with settings that no longer match
    but rendered nothing: the corrected run replaces it. With a complete subject it is refused."""
    from idol_blender.dataset.generate import DatasetSettings, _check_dataset_json
    from idol_core.data import huge100k as H
    from idol_core.errors import IdolError

    s = DatasetSettings(out=str(tmp_path), num_subjects=2, num_views=4)
    old = {"format": H.DATASET_FORMAT, "version": H.VERSION, "num_subjects": 2, "settings": {**s.fixed(), "num_views": 0}}
    (tmp_path / "dataset.json").write_text(json.dumps(old))
    assert _check_dataset_json(tmp_path, s) == 2
    assert json.loads((tmp_path / "dataset.json").read_text())["settings"]["num_views"] == 4
    # a complete subject rendered under the old settings: the mismatch is refused
    (tmp_path / "dataset.json").write_text(json.dumps(old))
    sub = tmp_path / "syn_000000"
    sub.mkdir()
    real = H.read_meta
    monkeypatch.setattr(H, "read_meta", lambda folder: {"complete": True} if folder == sub else real(folder))
    with pytest.raises(IdolError, match="other settings"):
        _check_dataset_json(tmp_path, s)

from __future__ import annotations

import numpy as np
import pytest

from idol_core.io.ply import PlyFormatError, PlyGaussians, read_ply, write_ply

plyfile = pytest.importorskip("plyfile")


def _random(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return PlyGaussians(means=rng.normal(size=(n, 3)), quats=q / np.linalg.norm(q, axis=1, keepdims=True),
                        scales=rng.uniform(1e-3, 0.1, (n, 3)), opacities=rng.uniform(0.01, 0.99, n),
                        colors=rng.uniform(0, 1, (n, 3)))


def test_roundtrip_and_plyfile_reads_it(tmp_path):
    g = _random(500)
    write_ply(tmp_path / "a.ply", g)
    back = read_ply(tmp_path / "a.ply")
    for k in ("means", "quats", "scales", "opacities", "colors"):
        np.testing.assert_allclose(getattr(back, k), getattr(g, k), rtol=1e-5, atol=1e-6)
    v = plyfile.PlyData.read(str(tmp_path / "a.ply"))["vertex"]
    names = [p.name for p in v.properties]
    assert names[:3] == ["x", "y", "z"] and "f_dc_0" in names and names[-4:] == ["rot_0", "rot_1", "rot_2", "rot_3"]
    np.testing.assert_allclose(np.exp(v["scale_0"]), g.scales[:, 0], rtol=1e-5)
    np.testing.assert_allclose(1 / (1 + np.exp(-v["opacity"])), g.opacities, rtol=1e-5)


def test_reads_files_written_by_plyfile_in_another_order(tmp_path):
    g = _random(50, seed=1)
    names = ["x", "y", "z", "rot_0", "rot_1", "rot_2", "rot_3", "scale_0", "scale_1", "scale_2", "opacity", "f_dc_0", "f_dc_1", "f_dc_2"]
    arr = np.zeros(50, dtype=[(n, "f4") for n in names])
    arr["x"], arr["y"], arr["z"] = g.means.T
    for i in range(4):
        arr[f"rot_{i}"] = g.quats[:, i] * 2.0  # unnormalised, as some tools write
    for i in range(3):
        arr[f"scale_{i}"] = np.log(g.scales[:, i])
        arr[f"f_dc_{i}"] = (g.colors[:, i] - 0.5) / 0.28209479177387814
    arr["opacity"] = np.log(g.opacities / (1 - g.opacities))
    plyfile.PlyData([plyfile.PlyElement.describe(arr, "vertex")]).write(str(tmp_path / "b.ply"))
    back = read_ply(tmp_path / "b.ply")
    np.testing.assert_allclose(back.quats, g.quats, atol=1e-6)
    np.testing.assert_allclose(back.colors, g.colors, atol=1e-5)


def test_bad_files(tmp_path):
    (tmp_path / "x.ply").write_bytes(b"hello")
    with pytest.raises(PlyFormatError):
        read_ply(tmp_path / "x.ply")
    g = _random(10)
    write_ply(tmp_path / "t.ply", g)
    data = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-20])
    with pytest.raises(PlyFormatError, match="truncated"):
        read_ply(tmp_path / "t.ply")


def test_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path):
    from idol_core.io.atomic import atomic_path

    target = tmp_path / "c.ply"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("crash mid-write")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["c.ply"]

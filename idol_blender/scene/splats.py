"""`<name>_splats`: the Gaussians as mesh vertices (layout.py), with their attributes, one
vertex group per joint holding the skinning weights, the rotation records and the joint
frame probes.

Vertex groups are written through a bmesh deform layer (about 1 s per 200K Gaussians with 8
weights each); Blender offers no bulk weight setter, and VertexGroup.add() per distinct weight
is far slower.
"""
from __future__ import annotations

from dataclasses import dataclass

import bmesh
import bpy
import numpy as np

from . import layout as L
from . import nodes


def _set_attribute(mesh, name: str, kind: str, values: np.ndarray, key: str = "value") -> None:
    attr = mesh.attributes.get(name) or mesh.attributes.new(name, kind, 'POINT')
    attr.data.foreach_set(key, np.ascontiguousarray(values, dtype=np.int32 if kind == 'INT' else np.float32).ravel())


def _pad_tail(values: np.ndarray, fill, tail: int) -> np.ndarray:
    """Per-Gaussian values [N, ...] followed by `tail` neutral values (records + probes)."""
    values = np.asarray(values)
    pad = np.broadcast_to(np.asarray(fill, dtype=values.dtype), (tail, *values.shape[1:]))
    return np.concatenate([values, pad])


def top_k(weight_idx: np.ndarray, weight_val: np.ndarray, k: int = L.ROTATION_WEIGHTS) -> tuple[np.ndarray, np.ndarray]:
    """[N, K'] sparse weights -> exactly k columns (largest first, zero-padded, renormalised)."""
    order = np.argsort(-weight_val, axis=1, kind="stable")[:, :k]
    idx = np.take_along_axis(weight_idx, order, 1)
    val = np.take_along_axis(weight_val, order, 1).astype(np.float64)
    if idx.shape[1] < k:
        pad = k - idx.shape[1]
        idx = np.pad(idx, ((0, 0), (0, pad)))
        val = np.pad(val, ((0, 0), (0, pad)))
    val /= np.maximum(val.sum(1, keepdims=True), 1e-12)
    return idx, val


@dataclass(frozen=True)
class RotationWeights:
    """What the display blends rotations with: per-vertex top-K weights for the whole mesh
    (Gaussians, records, probes) and each Gaussian's record."""

    idx: np.ndarray  # [N + R + P, K] joint indices
    val: np.ndarray  # [N + R + P, K] weights
    record: np.ndarray  # [N] record of each Gaussian
    num_records: int


def rotation_weights(weight_idx: np.ndarray, weight_val: np.ndarray) -> RotationWeights:
    J = L.joints()
    idx, val = top_k(np.asarray(weight_idx, dtype=np.int64), np.asarray(weight_val, dtype=np.float64))
    record, dense = L.rotation_records(idx, val, J.NUM_JOINTS)
    rec_idx = np.argsort(-dense, axis=1, kind="stable")[:, : L.ROTATION_WEIGHTS]
    rec_idx, rec_val = top_k(rec_idx, np.take_along_axis(dense, rec_idx, 1))
    probe_idx = np.zeros((L.num_probe_verts(), L.ROTATION_WEIGHTS), dtype=np.int64)
    probe_idx[:, 0] = np.repeat(np.arange(J.NUM_JOINTS), L.PROBE_VERTS_PER_JOINT)
    probe_val = np.zeros((L.num_probe_verts(), L.ROTATION_WEIGHTS))
    probe_val[:, 0] = 1.0
    return RotationWeights(np.concatenate([idx, rec_idx, probe_idx]), np.concatenate([val, rec_val, probe_val]),
                           record, len(rec_idx))


def _write_rotation_weights(mesh, rw: RotationWeights) -> None:
    assert len(rw.idx) == len(mesh.vertices)
    for k in range(L.ROTATION_WEIGHTS):
        _set_attribute(mesh, L.ATTR_WEIGHT_JOINT[k], 'INT', rw.idx[:, k])
        _set_attribute(mesh, L.ATTR_WEIGHT_VALUE[k], 'FLOAT', rw.val[:, k])
    tail = len(rw.idx) - len(rw.record)
    _set_attribute(mesh, L.ATTR_ROT_RECORD, 'INT', _pad_tail(rw.record, rw.num_records, tail))


def _write_vertex_groups(obj, weight_idx: np.ndarray, weight_val: np.ndarray, num_records: int) -> None:
    J = L.joints()
    for name in J.JOINT_NAMES:
        obj.vertex_groups.new(name=name)
    mesh = obj.data
    bm = bmesh.new()
    try:
        bm.from_mesh(mesh)
        layer = bm.verts.layers.deform.verify()
        bm.verts.ensure_lookup_table()
        for v, ids, ws in zip(bm.verts, weight_idx.tolist(), weight_val.tolist()):
            dv = v[layer]
            for g, w in zip(ids, ws):
                if w > 0.0:
                    dv[g] = w
        first_probe = len(weight_idx) + num_records
        for i in range(L.num_probe_verts()):
            bm.verts[first_probe + i][layer][i // L.PROBE_VERTS_PER_JOINT] = 1.0
        bm.to_mesh(mesh)
    finally:
        bm.free()


def _write_gaussian_attributes(mesh, rgba, scales, orientations, opacities) -> None:
    """The Gaussians' display attributes ([N, ...] each), neutral values on the tail, and the
    tail hidden (records and probes stay out of the way in Edit Mode)."""
    n, tail = len(rgba), len(mesh.vertices) - len(rgba)
    _set_attribute(mesh, L.ATTR_COLOR, 'FLOAT_COLOR', _pad_tail(rgba, [0.0, 0.0, 0.0, 1.0], tail), "color")
    _set_attribute(mesh, L.ATTR_SCALE, 'FLOAT_VECTOR', _pad_tail(scales, 0.0, tail), "vector")
    _set_attribute(mesh, L.ATTR_ROTATION, 'QUATERNION', _pad_tail(orientations, [1.0, 0.0, 0.0, 0.0], tail))
    _set_attribute(mesh, L.ATTR_OPACITY, 'FLOAT', _pad_tail(opacities, 0.0, tail))
    hidden = np.zeros(n + tail, dtype=bool)
    hidden[n:] = True
    mesh.vertices.foreach_set("hide", hidden)


def build_splat_object(
    name: str,
    collection,
    centres: np.ndarray,  # [N, 3] Blender frame, shaped canonical positions
    orientations: np.ndarray,  # [N, 4] wxyz, local axes -> Blender world
    scales: np.ndarray,  # [N, 3] metres
    opacities: np.ndarray,  # [N]
    colors_linear: np.ndarray,  # [N, 3] scene-linear RGB
    weight_idx: np.ndarray,  # [N, K] joint indices
    weight_val: np.ndarray,  # [N, K] weights (rows sum to 1)
    heads: np.ndarray,  # [55, 3] Blender-frame rest joints (the rig's bone heads)
) -> bpy.types.Object:
    n = len(centres)
    rw = rotation_weights(weight_idx, weight_val)
    mesh = bpy.data.meshes.new(name)
    verts = np.concatenate([np.asarray(centres, dtype=np.float64), np.zeros((rw.num_records, 3)), L.probe_vertices(heads)])
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    _write_vertex_groups(obj, np.asarray(weight_idx, dtype=np.int64), np.asarray(weight_val, dtype=np.float64), rw.num_records)

    rgba = np.concatenate([np.asarray(colors_linear, dtype=np.float64), np.ones((n, 1))], axis=1)
    _write_gaussian_attributes(mesh, rgba, scales, orientations, opacities)
    _write_rotation_weights(mesh, rw)
    colors = mesh.color_attributes
    colors.active_color = colors[L.ATTR_COLOR]
    colors.render_color_index = colors.active_color_index
    mesh[L.PROP_NUM_GAUSSIANS] = n
    mesh[L.PROP_LAYOUT_VERSION] = L.LAYOUT_VERSION
    mesh.update()
    return obj


def num_records(mesh) -> int:
    """Rotation records between the Gaussians and the probes (0 in layout-1 files)."""
    attr = mesh.attributes.get(L.ATTR_ROT_RECORD)
    return int(attr.data[len(attr.data) - 1].value) if attr is not None and len(attr.data) else 0


def num_gaussians(obj) -> int:
    """Gaussians = all vertices but the trailing records and probes (stays right after deleting
    Gaussians in Edit Mode, which keeps the vertex order; the build-time count is in
    PROP_NUM_GAUSSIANS)."""
    return len(obj.data.vertices) - num_records(obj.data) - L.num_probe_verts()


def read_attribute(mesh, name: str, width: int, count: int | None = None) -> np.ndarray:
    """A point attribute [count or all, width] as float64 (the first `count` vertices)."""
    attr = mesh.attributes[name]
    key = {"FLOAT_COLOR": "color", "FLOAT_VECTOR": "vector"}.get(attr.data_type, "value")
    out = np.empty(len(attr.data) * width, dtype=np.int32 if attr.data_type == 'INT' else np.float32)
    attr.data.foreach_get(key, out)
    out = out.reshape(-1, width) if width > 1 else out
    return (out if count is None else out[:count]).astype(np.float64)


def _replace_tail(obj, n: int, records: int) -> None:
    """Make the mesh N Gaussians + `records` records + the probes (at their current rest
    positions, weight 1 in their joint), keeping the Gaussians and their attributes."""
    mesh = obj.data
    rgba = read_attribute(mesh, L.ATTR_COLOR, 4, n)
    static = [read_attribute(mesh, a, w, n) for a, w in ((L.ATTR_SCALE, 3), (L.ATTR_ROTATION, 4), (L.ATTR_OPACITY, 1))]
    co = read_positions(mesh)
    probes = co[len(co) - L.num_probe_verts():]
    bm = bmesh.new()
    try:
        bm.from_mesh(mesh)
        bm.verts.ensure_lookup_table()
        bmesh.ops.delete(bm, geom=list(bm.verts[n:]), context='VERTS')
        bm.to_mesh(mesh)
    finally:
        bm.free()
    mesh.vertices.add(records + len(probes))
    mesh.vertices.foreach_set("co", np.concatenate([co[:n], np.zeros((records, 3)), probes]).astype(np.float32).ravel())
    first_probe = n + records
    for j, group in enumerate(obj.vertex_groups[: L.joints().NUM_JOINTS]):
        group.add(list(range(first_probe + L.PROBE_VERTS_PER_JOINT * j, first_probe + L.PROBE_VERTS_PER_JOINT * (j + 1))), 1.0, 'REPLACE')
    _write_gaussian_attributes(mesh, rgba, *static)


def read_positions(mesh) -> np.ndarray:
    """[V, 3] all vertex positions (object space, rest)."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def sync_rotation_weights(obj) -> None:
    """Re-derive the display's rotation weights (idol_j*, idol_w*, records) from the vertex
    groups, after the weights were painted or edited (positions follow the groups by themselves)."""
    J = L.joints()
    n = num_gaussians(obj)
    joint_of_group = {g.index: J.JOINT_INDEX.get(g.name, -1) for g in obj.vertex_groups}
    idx = np.zeros((n, L.ROTATION_WEIGHTS), dtype=np.int64)
    val = np.zeros((n, L.ROTATION_WEIGHTS))
    for i, v in enumerate(obj.data.vertices[:n]):
        pairs = sorted(((g.weight, joint_of_group.get(g.group, -1)) for g in v.groups), reverse=True)
        pairs = [(w, j) for w, j in pairs if j >= 0 and w > 0][: L.ROTATION_WEIGHTS]
        for k, (w, j) in enumerate(pairs):
            idx[i, k], val[i, k] = j, w
    rw = rotation_weights(idx, val)
    if rw.num_records != num_records(obj.data) or len(obj.data.vertices) != n + rw.num_records + L.num_probe_verts():
        _replace_tail(obj, n, rw.num_records)
    _write_rotation_weights(obj.data, rw)
    obj.data[L.PROP_LAYOUT_VERSION] = L.LAYOUT_VERSION
    mod = obj.modifiers.get("IDOL Splats")
    if mod is not None and mod.node_group is not None and mod.node_group.get("idol_version") != nodes.VERSION:
        mod.node_group = nodes.ensure_group()  # a layout-1 file's display does not know records
    obj.data.update()

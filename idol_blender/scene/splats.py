"""`<name>_splats`: the Gaussians as mesh vertices (layout.py), with their attributes, one
vertex group per joint holding the skinning weights, and the joint frame probes.

Vertex groups are written through a bmesh deform layer (about 1 s per 200K Gaussians with 8
weights each); Blender offers no bulk weight setter, and VertexGroup.add() per distinct weight
is far slower.
"""
from __future__ import annotations

import bmesh
import bpy
import numpy as np

from . import layout as L


def _set_attribute(mesh, name: str, kind: str, values: np.ndarray, key: str = "value") -> None:
    attr = mesh.attributes.get(name) or mesh.attributes.new(name, kind, 'POINT')
    attr.data.foreach_set(key, np.ascontiguousarray(values, dtype=np.int32 if kind == 'INT' else np.float32).ravel())


def _pad_probes(values: np.ndarray, fill) -> np.ndarray:
    """Per-Gaussian values [N, ...] followed by neutral values for the probe vertices."""
    values = np.asarray(values)
    pad = np.broadcast_to(np.asarray(fill, dtype=values.dtype), (L.num_probe_verts(), *values.shape[1:]))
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


def write_rotation_weights(mesh, weight_idx: np.ndarray, weight_val: np.ndarray) -> None:
    """The top-K weights the display blends rotations with (attributes idol_j*, idol_w*)."""
    J = L.joints()
    idx, val = top_k(weight_idx, weight_val)
    probe_j = np.repeat(np.arange(J.NUM_JOINTS), L.PROBE_VERTS_PER_JOINT)
    probe_idx = np.zeros((L.num_probe_verts(), L.ROTATION_WEIGHTS), dtype=np.int64)
    probe_idx[:, 0] = probe_j
    probe_val = np.zeros((L.num_probe_verts(), L.ROTATION_WEIGHTS))
    probe_val[:, 0] = 1.0
    idx, val = np.concatenate([idx, probe_idx]), np.concatenate([val, probe_val])
    for k in range(L.ROTATION_WEIGHTS):
        _set_attribute(mesh, L.ATTR_WEIGHT_JOINT[k], 'INT', idx[:, k])
        _set_attribute(mesh, L.ATTR_WEIGHT_VALUE[k], 'FLOAT', val[:, k])


def _write_vertex_groups(obj, weight_idx: np.ndarray, weight_val: np.ndarray) -> None:
    J = L.joints()
    for name in J.JOINT_NAMES:
        obj.vertex_groups.new(name=name)
    mesh = obj.data
    bm = bmesh.new()
    try:
        bm.from_mesh(mesh)
        layer = bm.verts.layers.deform.verify()
        bm.verts.ensure_lookup_table()
        n = len(weight_idx)
        for v, ids, ws in zip(bm.verts, weight_idx.tolist(), weight_val.tolist()):
            dv = v[layer]
            for g, w in zip(ids, ws):
                if w > 0.0:
                    dv[g] = w
        for i in range(L.num_probe_verts()):
            bm.verts[n + i][layer][i // L.PROBE_VERTS_PER_JOINT] = 1.0
        bm.to_mesh(mesh)
    finally:
        bm.free()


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
    mesh = bpy.data.meshes.new(name)
    verts = np.concatenate([np.asarray(centres, dtype=np.float64), L.probe_vertices(heads)])
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    _write_vertex_groups(obj, np.asarray(weight_idx, dtype=np.int64), np.asarray(weight_val, dtype=np.float64))

    rgba = np.concatenate([np.asarray(colors_linear, dtype=np.float64), np.ones((n, 1))], axis=1)
    _set_attribute(mesh, L.ATTR_COLOR, 'FLOAT_COLOR', _pad_probes(rgba, [0.0, 0.0, 0.0, 1.0]), "color")
    _set_attribute(mesh, L.ATTR_SCALE, 'FLOAT_VECTOR', _pad_probes(scales, 0.0), "vector")
    _set_attribute(mesh, L.ATTR_ROTATION, 'QUATERNION', _pad_probes(orientations, [1.0, 0.0, 0.0, 0.0]))
    _set_attribute(mesh, L.ATTR_OPACITY, 'FLOAT', _pad_probes(opacities, 0.0))
    write_rotation_weights(mesh, weight_idx, weight_val)
    colors = mesh.color_attributes
    colors.active_color = colors[L.ATTR_COLOR]
    colors.render_color_index = colors.active_color_index
    hidden = np.zeros(len(verts), dtype=bool)
    hidden[n:] = True  # the probes stay out of the way in Edit Mode
    mesh.vertices.foreach_set("hide", hidden)
    mesh[L.PROP_NUM_GAUSSIANS] = n
    mesh[L.PROP_LAYOUT_VERSION] = L.LAYOUT_VERSION
    mesh.update()
    return obj


def num_gaussians(obj) -> int:
    """Gaussians = all vertices but the trailing probes (stays right after deleting Gaussians in
    Edit Mode, which keeps the vertex order; the build-time count is in PROP_NUM_GAUSSIANS)."""
    return len(obj.data.vertices) - L.num_probe_verts()


def read_attribute(mesh, name: str, width: int, count: int | None = None) -> np.ndarray:
    """A point attribute [count or all, width] as float64 (the first `count` vertices)."""
    attr = mesh.attributes[name]
    key = {"FLOAT_COLOR": "color", "FLOAT_VECTOR": "vector"}.get(attr.data_type, "value")
    out = np.empty(len(attr.data) * width, dtype=np.int32 if attr.data_type == 'INT' else np.float32)
    attr.data.foreach_get(key, out)
    out = out.reshape(-1, width) if width > 1 else out
    return (out if count is None else out[:count]).astype(np.float64)


def sync_rotation_weights(obj) -> None:
    """Re-derive the display's rotation weights (idol_j*, idol_w*) from the vertex groups,
    after the weights were painted or edited (positions follow the groups by themselves)."""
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
    write_rotation_weights(obj.data, idx, val)
    obj.data.update()

"""What the Geometry Nodes display of an object evaluates to, read the same way on every
Blender the add-on supports: `Object.evaluated_geometry()` (Blender 4.4+) or, on 4.2, the
depsgraph's `object_instances` (an instance per instanced mesh, with its world matrix; the
display's point cloud as one instance of a POINTCLOUD object).

Everything is copied into numpy while the evaluated data is alive (instance meshes made by the
node tree are temporary), so the result stays valid after the next depsgraph update."""
from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

HAS_EVALUATED_GEOMETRY = hasattr(bpy.types.Object, "evaluated_geometry")  # Blender 4.4+


@dataclass(frozen=True)
class MeshInfo:
    """An instanced mesh: its counts and (float vector / value) attributes."""
    vertices: int
    polygons: int
    attributes: dict[str, np.ndarray]     # name -> [n, width] float32
    faces: tuple[tuple[int, ...], ...] = ()   # each polygon's vertex indices


@dataclass(frozen=True)
class EvaluatedGeometry:
    transforms: np.ndarray                # [N, 4, 4] float64 instance transforms, object space
    references: list[MeshInfo]            # the distinct instanced meshes
    point_positions: np.ndarray           # [P, 3] float64 of the evaluated point cloud (POINTS mode)
    point_radius: np.ndarray              # [P] float64
    # instance attribute name -> [N, width] float32; empty where the Blender has no Python access
    # to them (4.2: DepsgraphObjectInstance has no attributes)
    instance_attributes: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_instances(self) -> int:
        return len(self.transforms)


_WIDTH = {'FLOAT': ("value", 1), 'FLOAT_VECTOR': ("vector", 3), 'FLOAT_COLOR': ("color", 4),
          'BYTE_COLOR': ("color", 4), 'INT': ("value", 1), 'BOOLEAN': ("value", 1),
          'FLOAT4X4': ("value", 16), 'QUATERNION': ("value", 4)}


def _read(attrs, n: int) -> dict[str, np.ndarray]:
    out = {}
    for a in attrs:
        if a.data_type not in _WIDTH or len(a.data) != n:
            continue
        prop, width = _WIDTH[a.data_type]
        dtype = {'INT': np.int32, 'BOOLEAN': bool}.get(a.data_type, np.float32)
        buf = np.empty(n * width, dtype=dtype)
        a.data.foreach_get(prop, buf)
        out[a.name] = buf.reshape(n, width)
    return out


def _mesh_info(mesh) -> MeshInfo:
    return MeshInfo(len(mesh.vertices), len(mesh.polygons), _read(mesh.attributes, len(mesh.vertices)),
                    tuple(tuple(p.vertices) for p in mesh.polygons))


def _points(pc) -> tuple[np.ndarray, np.ndarray]:
    n = len(pc.points)
    attrs = _read(pc.attributes, n)
    pos = attrs.get("position", np.zeros((n, 3), np.float32)).astype(np.float64)
    rad = attrs.get("radius", np.zeros((n, 1), np.float32))[:, 0].astype(np.float64)
    return pos, rad


def evaluated_geometry(obj) -> EvaluatedGeometry:
    """The evaluated display of `obj` after a depsgraph update (see the module docstring)."""
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    if HAS_EVALUATED_GEOMETRY:
        geom = obj.evaluated_get(dg).evaluated_geometry()
        inst = geom.instances_pointcloud()
        n = 0 if inst is None else len(inst.points)
        attrs = _read(inst.attributes, n) if n else {}
        m = attrs.pop("instance_transform", np.zeros((0, 16), np.float32))
        transforms = m.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)  # stored column-major
        refs = [_mesh_info(r.mesh) for r in geom.instance_references() if getattr(r, "mesh", None) is not None]
        pc = geom.pointcloud
        pos, rad = _points(pc) if pc is not None else (np.zeros((0, 3)), np.zeros(0))
        return EvaluatedGeometry(transforms, refs, pos, rad, attrs)
    # Blender 4.2: walk the depsgraph's instances of this object
    inv = np.linalg.inv(np.array(obj.evaluated_get(dg).matrix_world, dtype=np.float64))
    found: list[tuple[int, np.ndarray]] = []
    refs: dict[str, MeshInfo] = {}
    pos, rad = np.zeros((0, 3)), np.zeros(0)
    for di in dg.object_instances:
        if not di.is_instance or di.parent is None or di.parent.original != obj.original:
            continue
        ob = di.object
        if ob.type == 'POINTCLOUD':
            pos, rad = _points(ob.data)
        elif ob.type == 'MESH':
            found.append((di.persistent_id[0], inv @ np.array(di.matrix_world, dtype=np.float64)))
            if ob.data.name not in refs:
                refs[ob.data.name] = _mesh_info(ob.data)
    found.sort(key=lambda t: t[0])   # the instance index
    transforms = np.array([m for _, m in found]).reshape(-1, 4, 4)
    return EvaluatedGeometry(transforms, list(refs.values()), pos, rad, {})

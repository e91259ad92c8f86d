"""The splat display: a Geometry Nodes group and two materials, shared by all avatars of a file.

Group "IDOL Splats" (modifier inputs: Points Mode, Splat Size, Sphere Detail, Realize, Gaussian
Mode; the three display modes through set_display_mode), after the Armature modifier:
  R = idol_rot_record of the last vertex, N = point count - R - probe vertices; Gaussians are
    the points with index < N, then R rotation records, then the probes (layout.py).
  Joint rotation axes: the deformed probe edges (x and y) of each joint.
  Record rotation = Axes to Rotation(sum_k w_k x_{j_k}, sum_k w_k y_{j_k}) (linear blend of the
    skinning matrices' first two columns, Gram-Schmidt) with the record's top-K weights;
    Gaussian rotation = its record's (idol_rot_record), applied to the canonical `rotation`.
  Splats: an ico sphere instanced per Gaussian, scaled by `scale` * Splat Size, rotated.
  Points Mode: Mesh to Points, radius = mean(scale) * Splat Size (no rotation work at all).
  Gaussian Mode: an icosahedron per Gaussian, posed like the splats and containing its
    PROXY_SIGMA ellipsoid (_gaussian_proxies); material "IDOL Gaussian" evaluates the Gaussian
    along each view ray (alpha = opacity * exp(-0.5 r^2), blended; ensure_gaussian_material),
    so it draws the projected ellipse from any view, the viewport's included.
Material "IDOL Splat": emission of the display colour (the `color` attribute, carried to the
instances / points as idol_display_color), alpha = opacity; viewport (Workbench) colour from the object colour / the active colour attribute.
Only built-in nodes, no drivers, no Python: it evaluates in any Blender 4.2+ without the add-on.
"""
from __future__ import annotations

import bpy

from . import layout as L

GROUP_NAME = "IDOL Splats"
MATERIAL_NAME = "IDOL Splat"
GAUSSIAN_MATERIAL_NAME = "IDOL Gaussian"
VERSION = 4  # of the node group (2: rotation records, 3: Gaussian mode quads, 4: Gaussian mode proxies); bump on changes, older files keep their own copy
MATERIAL_VERSION = 2  # of the materials, likewise (2: the ray-evaluated Gaussian)

# Display modes (set_display_mode): the modifier's Points Mode / Gaussian Mode inputs.
MODES = ('POINTS', 'SPLATS', 'GAUSSIAN')
DILATION_PX2 = 0.3  # 3DGS's low-pass, px^2 (idol_core.render.projection.DILATION)
PROXY_SIGMA = 3.0  # the Gaussian mode's proxies contain the ball of this many standard deviations
ICOSAHEDRON_INRADIUS = 0.7946544722917661  # inscribed / circumscribed sphere radius of an icosahedron
PROXY_RADIUS = PROXY_SIGMA / ICOSAHEDRON_INRADIUS  # the proxy's vertex radius, in standard deviations
# Gaussian mode's EEVEE render method: 'DITHERED' (stochastic, order independent: with depth
# test it converges to the sorted over-composite) or 'BLENDED' (sorted per object only, so the
# proxies of one avatar blend in arbitrary order). Measured in docs/BLENDER_SCENE.md.
GAUSSIAN_RENDER_METHOD = 'DITHERED'


class _Builder:
    def __init__(self, tree) -> None:
        self.tree = tree
        self.x = 0

    def node(self, kind: str, inputs: dict | None = None, **props):
        n = self.tree.nodes.new(kind)
        for k, v in props.items():
            setattr(n, k, v)
        for key, value in (inputs or {}).items():
            sock = _input(n, key)
            if isinstance(value, bpy.types.NodeSocket):
                self.tree.links.new(value, sock)
            else:
                sock.default_value = value
        self.x += 40
        n.location = (self.x, 0)
        return n


def _input(node, key):
    """An input socket by index or by name/identifier, the enabled one first (Compare,
    Math and friends have several sockets of one name)."""
    if isinstance(key, int):
        return node.inputs[key]
    for s in node.inputs:
        if s.enabled and (s.identifier == key or s.name == key):
            return s
    return node.inputs[key]


def _compare(b: _Builder, op: str, a, c, data_type: str):
    """Compare node output. Sockets by name ("A", "B"), resolved by `_input` to the enabled one
    of the data type: 4.2-5.1 have one pair per type (identifiers A_INT / B_INT, A_VEC3, ...,
    the others disabled), 5.2 a single pair A / B whose type follows data_type."""
    return b.node('FunctionNodeCompare', {"A": a, "B": c}, data_type=data_type, operation=op).outputs[0]


def _socket(tree, name: str, in_out: str, kind: str, default=None, lo=None, hi=None, description: str = ""):
    s = tree.interface.new_socket(name, in_out=in_out, socket_type=kind, description=description)
    if default is not None:
        s.default_value = default
    if lo is not None:
        s.min_value, s.max_value = lo, hi
    return s


def _math(b: _Builder, op: str, a, c=None, vector: bool = False):
    kind = 'ShaderNodeVectorMath' if vector else 'ShaderNodeMath'
    inputs = {0: a} if c is None else {0: a, 1: c}
    if vector and op == 'SCALE':
        inputs = {0: a, "Scale": c}
    n = b.node(kind, inputs, operation=op)
    return n.outputs["Value"] if vector and op in ('DOT_PRODUCT', 'LENGTH', 'DISTANCE') else n.outputs[0]


def _named(b: _Builder, name: str, data_type: str):
    return b.node('GeometryNodeInputNamedAttribute', {"Name": name}, data_type=data_type).outputs["Attribute"]


def build_group(rotation_weights: int = L.ROTATION_WEIGHTS) -> bpy.types.NodeTree:
    assert 1 <= rotation_weights <= L.ROTATION_WEIGHTS
    tree = bpy.data.node_groups.new(GROUP_NAME, 'GeometryNodeTree')
    tree["idol_version"] = VERSION
    _socket(tree, "Geometry", 'INPUT', 'NodeSocketGeometry')
    _socket(tree, "Points Mode", 'INPUT', 'NodeSocketBool', False,
            description="Draw each Gaussian as a point (fast, for big counts) instead of an oriented ellipsoid")
    _socket(tree, "Splat Size", 'INPUT', 'NodeSocketFloat', 1.0, 0.0, 10.0,
            description="Ellipsoid radii / point radius in standard deviations")
    _socket(tree, "Sphere Detail", 'INPUT', 'NodeSocketInt', 1, 1, 4,
            description="Ico sphere subdivisions of each splat")
    _socket(tree, "Realize", 'INPUT', 'NodeSocketBool', False,
            description="Splats as one real mesh (for exporting or applying the display; slow at big counts)")
    _socket(tree, "Gaussian Mode", 'INPUT', 'NodeSocketBool', False,
            description="Draw each Gaussian as its projected ellipse with a Gaussian alpha falloff, from any view "
                        "(EEVEE / Cycles; ignored in Points Mode)")
    _socket(tree, "Pixel Angle", 'INPUT', 'NodeSocketFloat', 0.0, 0.0, 1.0,
            description="Gaussian Mode: radians per pixel of the scene camera's render; the Gaussians get 3DGS's "
                        "0.3 px^2 low-pass at that size (set_display_mode sets it; 0 = none)")
    _socket(tree, "Geometry", 'OUTPUT', 'NodeSocketGeometry')
    b = _Builder(tree)
    gi = b.node('NodeGroupInput')
    go = b.node('NodeGroupOutput')
    geo = gi.outputs["Geometry"]
    material = ensure_material()

    count = b.node('GeometryNodeAttributeDomainSize', {"Geometry": geo}, component='MESH').outputs["Point Count"]
    index = b.node('GeometryNodeInputIndex').outputs[0]
    rot_record = _named(b, L.ATTR_ROT_RECORD, 'INT')
    last = _math(b, 'SUBTRACT', count, 1.0)
    records = b.node('GeometryNodeSampleIndex', {"Geometry": geo, "Value": rot_record, "Index": last},
                     data_type='INT', domain='POINT').outputs[0]
    first_probe = _math(b, 'SUBTRACT', count, float(L.num_probe_verts()))
    n_gauss = _math(b, 'SUBTRACT', first_probe, records)

    def less(a, c):
        return _compare(b, 'LESS_THAN', a, c, 'INT')

    # The probes alone (3 vertices per joint), each joint's deformed x / y axis stored on its head
    # vertex, then the 55 heads alone: point j = joint j.
    probes = b.node('GeometryNodeDeleteGeometry', {"Geometry": geo, "Selection": less(index, first_probe)}, domain='POINT').outputs[0]
    pos = b.node('GeometryNodeInputPosition').outputs[0]
    for k, name in ((1, "idol_axis_x"), (2, "idol_axis_y")):
        at = b.node('GeometryNodeSampleIndex', {"Geometry": probes, "Value": pos, "Index": _math(b, 'ADD', index, float(k))},
                    data_type='FLOAT_VECTOR', domain='POINT').outputs[0]
        probes = b.node('GeometryNodeStoreNamedAttribute', {"Geometry": probes, "Name": name, "Value": _math(b, 'SUBTRACT', at, pos, vector=True)},
                        data_type='FLOAT_VECTOR', domain='POINT').outputs[0]
    not_head = _math(b, 'GREATER_THAN', _math(b, 'MODULO', index, float(L.PROBE_VERTS_PER_JOINT)), 0.5)
    heads = b.node('GeometryNodeDeleteGeometry', {"Geometry": probes, "Selection": not_head}, domain='POINT').outputs[0]
    axes = [_named(b, "idol_axis_x", 'FLOAT_VECTOR'), _named(b, "idol_axis_y", 'FLOAT_VECTOR')]

    # The rotation records alone (vertices N .. N+R-1): point r = record r.
    outside = b.node('FunctionNodeBooleanMath', {0: less(index, n_gauss), 1: b.node(
        'FunctionNodeBooleanMath', {0: less(index, first_probe)}, operation='NOT').outputs[0]}, operation='OR').outputs[0]
    record_geo = b.node('GeometryNodeDeleteGeometry', {"Geometry": geo, "Selection": outside}, domain='POINT').outputs[0]

    # Per record: blend the joints' axes with its top-K weights, sum_k w_k * axis[j_k].
    blended = [None, None]
    for k in range(rotation_weights):
        joint = _named(b, L.ATTR_WEIGHT_JOINT[k], 'INT')
        weight = _named(b, L.ATTR_WEIGHT_VALUE[k], 'FLOAT')
        for a in (0, 1):
            s = b.node('GeometryNodeSampleIndex', {"Geometry": heads, "Value": axes[a], "Index": joint},
                       data_type='FLOAT_VECTOR', domain='POINT').outputs[0]
            if blended[a] is None:
                blended[a] = _math(b, 'SCALE', s, weight, vector=True)
            else:
                blended[a] = b.node('ShaderNodeVectorMath', {0: s, 1: weight, 2: blended[a]}, operation='MULTIPLY_ADD').outputs[0]
    # Gram-Schmidt (x first), on the R records only; each Gaussian then reads its record's.
    record_rot = b.node('FunctionNodeAxesToRotation', {"Primary Axis": blended[0], "Secondary Axis": blended[1]},
                        primary_axis='X', secondary_axis='Y').outputs[0]
    skin_rot = b.node('GeometryNodeSampleIndex', {"Geometry": record_geo, "Value": record_rot, "Index": rot_record},
                      data_type='QUATERNION', domain='POINT').outputs[0]
    canonical = _named(b, L.ATTR_ROTATION, 'QUATERNION')
    posed = b.node('FunctionNodeRotateRotation', {"Rotation": canonical, "Rotate By": skin_rot},
                   rotation_space='GLOBAL').outputs[0]

    # Fresh points, one per Gaussian, carrying only what the display needs (propagating the
    # mesh's 55 vertex groups and weight attributes to 200K instances would cost more than the rest).
    size = gi.outputs["Splat Size"]
    scale = _math(b, 'SCALE', _named(b, L.ATTR_SCALE, 'FLOAT_VECTOR'), size, vector=True)
    radius = _math(b, 'DOT_PRODUCT', scale, (1 / 3, 1 / 3, 1 / 3), vector=True)

    def gather(value, data_type: str):
        return b.node('GeometryNodeSampleIndex', {"Geometry": geo, "Value": value, "Index": index},
                      data_type=data_type, domain='POINT').outputs[0]

    pts = b.node('GeometryNodePoints', {"Count": n_gauss, "Position": gather(pos, 'FLOAT_VECTOR'),
                                        "Radius": gather(radius, 'FLOAT')}).outputs[0]
    for src, name, kind in ((L.ATTR_COLOR, L.DISPLAY_COLOR, 'FLOAT_COLOR'), (L.ATTR_OPACITY, L.DISPLAY_OPACITY, 'FLOAT')):
        pts = b.node('GeometryNodeStoreNamedAttribute', {"Geometry": pts, "Name": name, "Value": gather(_named(b, src, kind), kind)},
                     data_type=kind, domain='POINT').outputs[0]

    sphere = b.node('GeometryNodeMeshIcoSphere', {"Radius": 1.0, "Subdivisions": gi.outputs["Sphere Detail"]}).outputs["Mesh"]
    sphere = b.node('GeometryNodeSetMaterial', {"Geometry": sphere, "Material": material}).outputs[0]
    splats = b.node('GeometryNodeInstanceOnPoints', {"Points": pts, "Instance": sphere, "Rotation": gather(posed, 'QUATERNION'),
                                                      "Scale": gather(scale, 'FLOAT_VECTOR')}).outputs[0]
    real = b.node('GeometryNodeRealizeInstances', {"Geometry": splats}).outputs[0]
    splats = b.node('GeometryNodeSwitch', {"Switch": gi.outputs["Realize"], "False": splats, "True": real},
                    input_type='GEOMETRY').outputs[0]
    pelvis = b.node('GeometryNodeSampleIndex', {"Geometry": geo, "Value": pos, "Index": first_probe},
                    data_type='FLOAT_VECTOR', domain='POINT').outputs[0]  # joint 0's probe head
    proxies = _gaussian_proxies(b, pts, gather(posed, 'QUATERNION'), gather(scale, 'FLOAT_VECTOR'), gi.outputs["Pixel Angle"], pelvis)
    splats = b.node('GeometryNodeSwitch', {"Switch": gi.outputs["Gaussian Mode"], "False": splats, "True": proxies},
                    input_type='GEOMETRY').outputs[0]
    points = b.node('GeometryNodeSetMaterial', {"Geometry": pts, "Material": material}).outputs[0]
    out = b.node('GeometryNodeSwitch', {"Switch": gi.outputs["Points Mode"], "False": splats, "True": points},
                 input_type='GEOMETRY').outputs[0]
    tree.links.new(out, go.inputs["Geometry"])
    return tree


def _gaussian_proxies(b: _Builder, pts, rotation, scale, pixel_angle, anchor):
    """Gaussian mode: one icosahedron per point of `pts`, posed like the splats mode's
    ellipsoids (rotation R, scale S'), its inscribed sphere at PROXY_SIGMA: in the instance's own
    space (object space of the instance: x = R^-1 (p - mu) / S') the Gaussian is the unit normal
    density and the proxy contains its PROXY_SIGMA ball, so the material can evaluate the
    Gaussian along each view ray from any view (ensure_gaussian_material); nothing here depends
    on the view but 3DGS's 0.3 px^2 low-pass, added isotropically in 3D: S' = sqrt(S^2 +
    DILATION * (distance * pixel_angle)^2) (Sigma + d I = R (S^2 + d) R^T, which projects to
    P Sigma P + d P: the rasteriser's 2D dilation), with one distance for the whole avatar: from
    the scene camera (Active Camera) to `anchor` (a single position: the deformed pelvis),
    within a few % of each Gaussian's own for a camera a body-depth away or more. Per Gaussian
    that is two field operations; fields are evaluated on `pts`."""
    cam = b.node('GeometryNodeObjectInfo', {"Object": b.node('GeometryNodeInputActiveCamera').outputs[0]},
                 transform_space='RELATIVE').outputs["Location"]
    dist = _math(b, 'DISTANCE', anchor, cam, vector=True)  # one value: no per-Gaussian work
    pixel = _math(b, 'MULTIPLY', dist, pixel_angle)
    dilation = _math(b, 'MULTIPLY', _math(b, 'MULTIPLY', pixel, pixel), DILATION_PX2)
    var = b.node('ShaderNodeVectorMath', {0: scale, 1: scale, 2: b.node('ShaderNodeCombineXYZ', {
        "X": dilation, "Y": dilation, "Z": dilation}).outputs[0]}, operation='MULTIPLY_ADD').outputs[0]
    if 'POWER' in bpy.types.ShaderNodeVectorMath.bl_rna.properties["operation"].enum_items.keys():
        sd = b.node('ShaderNodeVectorMath', {0: var, 1: (0.5, 0.5, 0.5)}, operation='POWER').outputs[0]
    else:  # Blender 4.2: Vector Math has no Power
        xyz = b.node('ShaderNodeSeparateXYZ', {0: var}).outputs
        sd = b.node('ShaderNodeCombineXYZ', {k: _math(b, 'SQRT', xyz[k]) for k in range(3)}).outputs[0]
    ico = b.node('GeometryNodeMeshIcoSphere', {"Radius": PROXY_RADIUS, "Subdivisions": 1}).outputs["Mesh"]
    ico = b.node('GeometryNodeSetMaterial', {"Geometry": ico, "Material": ensure_gaussian_material()}).outputs[0]
    return b.node('GeometryNodeInstanceOnPoints', {"Points": pts, "Instance": ico, "Rotation": rotation,
                                                   "Scale": sd}).outputs[0]


def _current(collection, name: str, version: int):
    """This version's copy (`name` or `name.001`... when a file also holds an older one)."""
    for item in collection:
        if (item.name == name or item.name.startswith(name + ".")) and item.get("idol_version") == version:
            return item
    return None


def ensure_group() -> bpy.types.NodeTree:
    tree = _current(bpy.data.node_groups, GROUP_NAME, VERSION)
    if tree is not None and tree.bl_idname == 'GeometryNodeTree':
        return tree
    return build_group()


def _new_node_material(name: str):
    """A new, empty node material of this version: (material, its _Builder, attr(name, kind) ->
    an Attribute node)."""
    mat = bpy.data.materials.new(name)
    mat["idol_version"] = MATERIAL_VERSION
    if mat.node_tree is None:  # Blender < 5 (from 5.0 always on; use_nodes deprecated, no effect)
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    b = _Builder(nt)

    def attr(attr_name: str, kind: str):
        return b.node('ShaderNodeAttribute', attribute_type=kind, attribute_name=attr_name)

    return mat, b, attr


def ensure_material() -> bpy.types.Material:
    mat = _current(bpy.data.materials, MATERIAL_NAME, MATERIAL_VERSION)
    if mat is not None:
        return mat
    mat, b, attr = _new_node_material(MATERIAL_NAME)

    # Instances (splats) carry the attributes on the instancer, points on the geometry; the other
    # lookup finds nothing (zero), so the sum is the one that exists.
    color = b.node('ShaderNodeMix', {"A": attr(L.DISPLAY_COLOR, 'INSTANCER').outputs["Color"],
                                     "B": attr(L.DISPLAY_COLOR, 'GEOMETRY').outputs["Color"], "Factor": 1.0},
                   data_type='RGBA', blend_type='ADD').outputs["Result"]
    opacity = _math(b, 'ADD', attr(L.DISPLAY_OPACITY, 'INSTANCER').outputs["Fac"], attr(L.DISPLAY_OPACITY, 'GEOMETRY').outputs["Fac"])
    emission = b.node('ShaderNodeEmission', {"Color": color, "Strength": 1.0}).outputs[0]
    clear = b.node('ShaderNodeBsdfTransparent').outputs[0]
    shader = b.node('ShaderNodeMixShader', {0: opacity, 1: clear, 2: emission}).outputs[0]
    out = b.node('ShaderNodeOutputMaterial')
    mat.node_tree.links.new(shader, out.inputs["Surface"])
    mat.diffuse_color = (0.8, 0.7, 0.6, 1.0)
    return mat


def set_transparent_render_method(mat, method: str = GAUSSIAN_RENDER_METHOD) -> str:
    """Alpha blending on whichever material settings this Blender has: 4.2+ (EEVEE Next)
    `surface_render_method` ('DITHERED' | 'BLENDED'); the older EEVEE's `blend_method`
    ('HASHED' | 'BLEND') where that is all there is. Returns the setting made."""
    if hasattr(mat, "surface_render_method"):
        mat.surface_render_method = method
        if hasattr(mat, "use_transparency_overlap"):
            mat.use_transparency_overlap = True  # BLENDED: the proxies of one object overlap
        return method
    legacy = {'DITHERED': 'HASHED', 'BLENDED': 'BLEND'}[method]
    mat.blend_method = legacy
    if hasattr(mat, "shadow_method"):
        mat.shadow_method = 'HASHED'
    return legacy


def ensure_gaussian_material() -> bpy.types.Material:
    """Material "IDOL Gaussian" (Gaussian mode's proxies, _gaussian_proxies): emission of the
    instancer's display colour, alpha = opacity * exp(-0.5 r^2) with r the view ray's closest
    distance to the Gaussian's centre in its own space (the instance's object space, where the
    Gaussian is the unit normal density): for the shaded point p (Texture Coordinate > Object)
    and the view direction d (Geometry > Incoming, World -> Object), r^2 = |p|^2 - (p.d)^2 / |d|^2,
    i.e. the maximum of the 3D Gaussian along the ray, which is the projected 2D Gaussian the
    rasterisers draw (exactly for an orthographic view; to first order in size / distance for a
    perspective one). Back faces are culled in EEVEE and transparent in Cycles (which has no
    culling), so each ray meets each Gaussian once; mixed with Transparent, blended
    (set_transparent_render_method)."""
    mat = _current(bpy.data.materials, GAUSSIAN_MATERIAL_NAME, MATERIAL_VERSION)
    if mat is not None:
        return mat
    mat, b, attr = _new_node_material(GAUSSIAN_MATERIAL_NAME)

    color = attr(L.DISPLAY_COLOR, 'INSTANCER').outputs["Color"]
    opacity = attr(L.DISPLAY_OPACITY, 'INSTANCER').outputs["Fac"]
    p = b.node('ShaderNodeTexCoord').outputs["Object"]
    geometry = b.node('ShaderNodeNewGeometry')
    d = b.node('ShaderNodeVectorTransform', {0: geometry.outputs["Incoming"]}, vector_type='VECTOR',
               convert_from='WORLD', convert_to='OBJECT').outputs[0]
    pd = _math(b, 'DOT_PRODUCT', p, d, vector=True)
    r2 = _math(b, 'SUBTRACT', _math(b, 'DOT_PRODUCT', p, p, vector=True),
               _math(b, 'DIVIDE', _math(b, 'MULTIPLY', pd, pd), _math(b, 'DOT_PRODUCT', d, d, vector=True)))
    front = _math(b, 'SUBTRACT', 1.0, geometry.outputs["Backfacing"])
    falloff = _math(b, 'MULTIPLY', _math(b, 'EXPONENT', _math(b, 'MULTIPLY', r2, -0.5)), front)
    alpha = b.node('ShaderNodeMath', {0: falloff, 1: opacity}, operation='MULTIPLY', use_clamp=True).outputs[0]
    emission = b.node('ShaderNodeEmission', {"Color": color, "Strength": 1.0}).outputs[0]
    clear = b.node('ShaderNodeBsdfTransparent').outputs[0]
    shader = b.node('ShaderNodeMixShader', {0: alpha, 1: clear, 2: emission}).outputs[0]
    out = b.node('ShaderNodeOutputMaterial')
    mat.node_tree.links.new(shader, out.inputs["Surface"])
    set_transparent_render_method(mat)
    mat.use_backface_culling = True
    for flag in ("use_backface_culling_shadow", "use_transparent_shadow"):  # EEVEE Next (4.2+)
        if hasattr(mat, flag):
            setattr(mat, flag, True)
    mat.diffuse_color = (0.8, 0.7, 0.6, 1.0)
    return mat


def add_display_modifier(obj, points_mode: bool = False) -> bpy.types.Modifier:
    mod = obj.modifiers.new("IDOL Splats", 'NODES')
    mod.node_group = ensure_group()
    set_points_mode(obj, points_mode, mod)
    return mod


def _input_id(tree, name: str) -> str:
    for item in tree.interface.items_tree:
        if getattr(item, "in_out", None) == 'INPUT' and item.name == name:
            return item.identifier
    raise KeyError(name)


def _modifier_inputs(mod):
    """Where a Geometry Nodes modifier keeps its input values: 5.2+ an RNA struct,
    `mod.properties.inputs`, one item per interface socket identifier with a `.value`
    (the modifier then takes no ID properties); 4.2-5.1 ID properties on the modifier itself,
    `mod[identifier]`. None on the latter."""
    props = getattr(mod, "properties", None)
    return getattr(props, "inputs", None)


def set_modifier_input(mod, name: str, value) -> None:
    """Set a Geometry Nodes modifier input by its interface name, on any Blender 4.2+."""
    ident = _input_id(mod.node_group, name)
    inputs = _modifier_inputs(mod)
    if inputs is None:
        mod[ident] = value
    else:
        getattr(inputs, ident).value = value


def get_modifier_input(mod, name: str):
    """A Geometry Nodes modifier input's value by its interface name, on any Blender 4.2+."""
    ident = _input_id(mod.node_group, name)
    inputs = _modifier_inputs(mod)
    return mod[ident] if inputs is None else getattr(inputs, ident).value


def set_points_mode(obj, on: bool, mod=None) -> None:
    mod = mod or obj.modifiers["IDOL Splats"]
    set_modifier_input(mod, "Points Mode", bool(on))
    obj.update_tag()


def get_display_mode(obj) -> str:
    """'POINTS', 'SPLATS' or 'GAUSSIAN' (a display without the Gaussian Mode input: its older group)."""
    mod = obj.modifiers["IDOL Splats"]
    if get_modifier_input(mod, "Points Mode"):
        return 'POINTS'
    try:
        return 'GAUSSIAN' if get_modifier_input(mod, "Gaussian Mode") else 'SPLATS'
    except KeyError:
        return 'SPLATS'


def camera_pixel_angle(scene) -> float:
    """Radians per pixel at the centre of the scene camera's render (1 / focal in pixels: lens,
    sensor fit, resolution x percentage, pixel aspect), 0 for a non-perspective camera."""
    cam = scene.camera.data
    if cam.type != 'PERSP':
        return 0.0
    r = scene.render
    w, h = r.resolution_x * r.resolution_percentage / 100, r.resolution_y * r.resolution_percentage / 100
    K = L.conventions().opencv_intrinsics_from_blender(cam.lens, cam.sensor_width, cam.sensor_height, cam.sensor_fit,
                                                       cam.shift_x, cam.shift_y, int(w), int(h),
                                                       r.pixel_aspect_x, r.pixel_aspect_y)
    return float(2.0 / (K[0][0] + K[1][1]))


def set_display_mode(obj, mode: str) -> None:
    """Switch the splat display: 'POINTS' (fast point cloud), 'SPLATS' (opaque-ish ellipsoids),
    'GAUSSIAN' (projected ellipses with a Gaussian alpha falloff, for EEVEE / Cycles; its Pixel
    Angle from the scene camera, when there is one: call again after changing the camera's lens
    or the render resolution). A display
    still on an older node group (no Gaussian Mode) gets the current one (layout-2 meshes)."""
    if mode not in MODES:
        raise ValueError(f"display mode {mode!r} not in {MODES}")
    mod = obj.modifiers["IDOL Splats"]
    if mode == 'GAUSSIAN' and mod.node_group.get("idol_version") != VERSION:
        if obj.data.get(L.PROP_LAYOUT_VERSION) != L.LAYOUT_VERSION:
            raise ValueError(f"{obj.name}: layout {obj.data.get(L.PROP_LAYOUT_VERSION)} display has no Gaussian mode "
                             "(splats.sync_rotation_weights updates it)")
        points = get_modifier_input(mod, "Points Mode")
        size = get_modifier_input(mod, "Splat Size")
        mod.node_group = ensure_group()
        set_modifier_input(mod, "Splat Size", size)
        set_modifier_input(mod, "Points Mode", points)
    names = {i.name for i in mod.node_group.interface.items_tree}
    if "Gaussian Mode" in names:
        set_modifier_input(mod, "Gaussian Mode", mode == 'GAUSSIAN')
    if mode == 'GAUSSIAN' and "Pixel Angle" in names:
        scene = bpy.context.scene
        if scene is not None and scene.camera is not None and scene.camera.type == 'CAMERA':
            set_modifier_input(mod, "Pixel Angle", camera_pixel_angle(scene))
    set_modifier_input(mod, "Points Mode", mode == 'POINTS')
    obj.update_tag()


def set_display_input(obj, name: str, value) -> None:
    """Set a modifier input of the splat display by its name ("Splat Size", "Realize", ...)."""
    set_modifier_input(obj.modifiers["IDOL Splats"], name, value)
    obj.update_tag()

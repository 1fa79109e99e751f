"""Geometry Nodes and materials that make a cloud visible and previewable.

A vertex-only mesh does not render, so every cloud carries one Geometry
Nodes modifier, ``XSection Points``, running a node group built here
(one group per cloud, because the Workbench palette branch is per cloud):

    mesh ─ delete (display ratio; "behind": d > 0) ─ Mesh to Points (Radius)
         ─ separate (mode "slab": |d| <= t/2; mode "sparse": xs_sparse)
             ─┬─ Set Material (Slab Material, or Sparse Material in mode "sparse")
              └─ Set Material (Material) or palette split
         ─ Geometry to Instance ─ output

``d`` is the signed distance to the section plane object given as the
``Plane`` input (its local +Z is the normal; Object Info in RELATIVE space,
so the cloud's own transform is accounted for).  Modes: 0 all points,
1 slab highlighted (the thesis's key 1), 2 only the points behind the plane
(key 2, the cut model), 3 the sparse points highlighted (key 4: the boolean
``xs_sparse`` attribute written by the density analysis).

Workbench draws a point cloud in a single material colour (its "Attribute"
colour type falls back to the object colour for non-meshes), so for
Workbench renders the ``Palette`` input switches to a branch that splits the
points by their ``xs_palette`` index into one instance per palette
material (see :func:`.cloud.compute_palette`); the palette is on in the viewport too
(*Solid Colours*), so Solid shading shows the cloud's colours.  Cycles and EEVEE
(Material preview) read the ``xs_color`` attribute (the colours shown: the file's
``Col`` or a scalar's ramp, :func:`apply_display`) in every one of these
materials.
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import bpy
import numpy as np

from .cloud import DISPLAY_ATTR, PALETTE_ATTR
from .util import node_tree, srgb_to_linear

MODIFIER_NAME = "XSection Points"
MODES = {"ALL": 0, "SLAB": 1, "BEHIND": 2, "SPARSE": 3}
POINTS_MATERIAL = "XS Points"
SLAB_MATERIAL = "XS Slab"
SPARSE_MATERIAL = "XS Sparse"
#: the density analysis' per-point attributes (see :mod:`.analysis`)
SPACING_ATTR = "xs_spacing"
SPARSE_ATTR = "xs_sparse"
_PALETTE_TAG = "xs_palette_node"

#: name -> (socket type, default)
INPUTS = (
    ("Plane", "NodeSocketObject", None),
    ("Mode", "NodeSocketInt", 0),
    ("Thickness", "NodeSocketFloat", 0.5),
    ("Radius", "NodeSocketFloat", 0.01),
    ("Display Ratio", "NodeSocketFloat", 1.0),
    ("Palette", "NodeSocketBool", False),
    ("Material", "NodeSocketMaterial", None),
    ("Slab Material", "NodeSocketMaterial", None),
    ("Sparse Material", "NodeSocketMaterial", None),
)


# -- materials -------------------------------------------------------------------------
def _principled_attribute_material(name: str, display_rgb, roughness=0.9):
    mat = bpy.data.materials.new(name)
    nt = node_tree(mat)
    bsdf = nt.nodes.get("Principled BSDF")
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = 'GEOMETRY'
    attr.attribute_name = DISPLAY_ATTR
    attr.location = (-300, 200)
    nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = roughness
    mat.diffuse_color = (*display_rgb, 1.0)
    mat.roughness = roughness
    return mat


def points_material():
    """The shared point material: base colour from the ``xs_color`` attribute (what the cloud
    shows: its file colours or a scalar's ramp)."""
    mat = bpy.data.materials.get(POINTS_MATERIAL)
    if mat is None:
        mat = _principled_attribute_material(POINTS_MATERIAL, (0.42, 0.40, 0.36))
    return mat


def slab_material():
    mat = bpy.data.materials.get(SLAB_MATERIAL)
    if mat is None:
        mat = bpy.data.materials.new(SLAB_MATERIAL)
        nt = node_tree(mat)
        bsdf = nt.nodes.get("Principled BSDF")
        bsdf.inputs["Base Color"].default_value = (1.0, 0.12, 0.03, 1.0)
        bsdf.inputs["Emission Color"].default_value = (1.0, 0.12, 0.03, 1.0)
        bsdf.inputs["Emission Strength"].default_value = 1.0
        mat.diffuse_color = (1.0, 0.12, 0.03, 1.0)
    return mat


def sparse_material():
    mat = bpy.data.materials.get(SPARSE_MATERIAL)
    if mat is None:
        mat = bpy.data.materials.new(SPARSE_MATERIAL)
        rgba = (0.9, 0.0, 0.75, 1.0)
        bsdf = node_tree(mat).nodes.get("Principled BSDF")
        bsdf.inputs["Base Color"].default_value = rgba
        bsdf.inputs["Emission Color"].default_value = rgba
        bsdf.inputs["Emission Strength"].default_value = 1.0
        mat.diffuse_color = rgba
    return mat


def palette_materials(cloud_name: str, centres) -> list:
    """One material per palette colour (sRGB uint8 centres), reused by name."""
    base = points_material()
    mats = []
    for i, c in enumerate(centres):
        name = f"XS {cloud_name} palette {i:02d}"
        mat = bpy.data.materials.get(name)
        if mat is None:
            mat = base.copy()
            mat.name = name
        lin = srgb_to_linear(list(c / 255.0))
        mat.diffuse_color = (float(lin[0]), float(lin[1]), float(lin[2]), 1.0)
        mats.append(mat)
    return mats


# -- the node group -----------------------------------------------------------------------
#: identifiers that name a socket's data type up to Blender 5.0 -> the socket's name, which
#: is its identifier in 5.2 (one socket whose type follows the node's data type)
_TYPED_IDENTIFIERS = {"A_INT": "A", "B_INT": "B", "Value_003": "Value"}


def sock(sockets, identifier: str):
    """A node socket by identifier (names repeat across data types: A, B, Value...).

    Up to Blender 5.0 a Compare or Random Value node carries one socket per data
    type (``A``, ``A_INT``, ...; ``Value`` ... ``Value_003``) and hides the others;
    5.2 has one socket per name.  An identifier that is not there falls back to the
    enabled socket of that name.
    """
    for so in sockets:
        if so.identifier == identifier:
            return so
    name = _TYPED_IDENTIFIERS.get(identifier)
    for so in sockets:
        if name is not None and so.name == name and so.enabled:
            return so
    raise KeyError(identifier)


class _Builder:
    def __init__(self, ng):
        self.ng = ng

    def node(self, kind: str, loc=(0, 0), **props):
        n = self.ng.nodes.new(kind)
        n.location = loc
        for k, v in props.items():
            setattr(n, k, v)
        return n

    def link(self, a, b):
        self.ng.links.new(a, b)

    def math(self, op, a, b=None, loc=(0, 0)):
        n = self.node("ShaderNodeMath", loc, operation=op)
        for sock, val in ((n.inputs[0], a), (n.inputs[1], b)):
            if val is None:
                continue
            if isinstance(val, (int, float)):
                sock.default_value = val
            else:
                self.link(val, sock)
        return n.outputs[0]

    def compare(self, data_type, op, a, b, loc=(0, 0)):
        n = self.node("FunctionNodeCompare", loc, data_type=data_type, operation=op)
        ia, ib = ("A_INT", "B_INT") if data_type == 'INT' else ("A", "B")
        for key, val in ((ia, a), (ib, b)):
            if isinstance(val, (int, float)):
                sock(n.inputs, key).default_value = val
            else:
                self.link(val, sock(n.inputs, key))
        return n.outputs["Result"]

    def boolean(self, op, a, b, loc=(0, 0)):
        n = self.node("FunctionNodeBooleanMath", loc, operation=op)
        self.link(a, n.inputs[0])
        self.link(b, n.inputs[1])
        return n.outputs[0]


def build_group(name: str):
    """A fresh cloud node group (no palette branch yet)."""
    ng = bpy.data.node_groups.new(name, 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    for sname, stype, default in INPUTS:
        s = ng.interface.new_socket(sname, in_out='INPUT', socket_type=stype)
        if default is not None:
            s.default_value = default
        if sname == "Mode":
            s.min_value, s.max_value = 0, 3
        elif sname in ("Thickness", "Radius"):
            s.min_value = 0.0
        elif sname == "Display Ratio":
            s.min_value, s.max_value = 0.0, 1.0
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    b = _Builder(ng)
    gi = b.node("NodeGroupInput", (-1400, 0))
    go = b.node("NodeGroupOutput", (900, 0))
    go.name = "xs_output"
    # signed distance to the plane, in the cloud's local space
    oi = b.node("GeometryNodeObjectInfo", (-1200, -300), transform_space='RELATIVE')
    b.link(gi.outputs["Plane"], oi.inputs["Object"])
    rot = b.node("FunctionNodeRotateVector", (-1000, -400))
    rot.inputs["Vector"].default_value = (0.0, 0.0, 1.0)
    b.link(oi.outputs["Rotation"], rot.inputs["Rotation"])
    pos = b.node("GeometryNodeInputPosition", (-1200, -150))
    sub = b.node("ShaderNodeVectorMath", (-1000, -200), operation='SUBTRACT')
    b.link(pos.outputs[0], sub.inputs[0])
    b.link(oi.outputs["Location"], sub.inputs[1])
    dot = b.node("ShaderNodeVectorMath", (-800, -250), operation='DOT_PRODUCT')
    b.link(sub.outputs[0], dot.inputs[0])
    b.link(rot.outputs[0], dot.inputs[1])
    d = dot.outputs["Value"]
    # deletion: display ratio and "behind"
    rnd = b.node("FunctionNodeRandomValue", (-800, 200), data_type='BOOLEAN')
    rnd.inputs["Seed"].default_value = 7
    b.link(b.math('SUBTRACT', 1.0, gi.outputs["Display Ratio"], (-1000, 200)), rnd.inputs["Probability"])
    is_behind_mode = b.compare('INT', 'EQUAL', gi.outputs["Mode"], 2, (-800, 0))
    in_front = b.compare('FLOAT', 'GREATER_THAN', d, 0.0, (-600, -150))
    drop = b.boolean('OR', sock(rnd.outputs, "Value_003"), b.boolean('AND', is_behind_mode, in_front, (-500, 0)),
                     (-350, 100))
    delete = b.node("GeometryNodeDeleteGeometry", (-200, 200), domain='POINT')
    b.link(gi.outputs["Geometry"], delete.inputs["Geometry"])
    b.link(drop, delete.inputs["Selection"])
    m2p = b.node("GeometryNodeMeshToPoints", (0, 200))
    b.link(delete.outputs[0], m2p.inputs["Mesh"])
    b.link(gi.outputs["Radius"], m2p.inputs["Radius"])
    # slab highlight (mode 1) or sparse highlight (mode 3)
    is_slab_mode = b.compare('INT', 'EQUAL', gi.outputs["Mode"], 1, (-200, -200))
    half = b.math('MULTIPLY', gi.outputs["Thickness"], 0.5, (-400, -350))
    in_slab = b.compare('FLOAT', 'LESS_EQUAL', b.math('ABSOLUTE', d, None, (-400, -250)), half, (-200, -350))
    is_sparse_mode = b.compare('INT', 'EQUAL', gi.outputs["Mode"], 3, (-200, -500))
    sparse = b.node("GeometryNodeInputNamedAttribute", (-400, -550), data_type='BOOLEAN')
    sparse.inputs["Name"].default_value = SPARSE_ATTR
    pick = b.boolean('OR', b.boolean('AND', is_slab_mode, in_slab, (0, -250)),
                     b.boolean('AND', is_sparse_mode, sparse.outputs["Attribute"], (0, -500)), (100, -350))
    sep = b.node("GeometryNodeSeparateGeometry", (200, 0), domain='POINT')
    sep.name = "xs_slab_split"
    b.link(m2p.outputs[0], sep.inputs["Geometry"])
    b.link(pick, sep.inputs["Selection"])
    hi_mat = b.node("GeometryNodeSwitch", (250, -400), input_type='MATERIAL')
    b.link(is_sparse_mode, hi_mat.inputs["Switch"])
    b.link(gi.outputs["Slab Material"], hi_mat.inputs["False"])
    b.link(gi.outputs["Sparse Material"], hi_mat.inputs["True"])
    hi = b.node("GeometryNodeSetMaterial", (400, -200))
    b.link(sep.outputs["Selection"], hi.inputs["Geometry"])
    b.link(hi_mat.outputs[0], hi.inputs["Material"])
    base = b.node("GeometryNodeSetMaterial", (400, 150))
    base.name = "xs_base_material"
    b.link(sep.outputs["Inverted"], base.inputs["Geometry"])
    b.link(gi.outputs["Material"], base.inputs["Material"])
    sw = b.node("GeometryNodeSwitch", (600, 150), input_type='GEOMETRY')
    sw.name = "xs_palette_switch"
    b.link(gi.outputs["Palette"], sw.inputs["Switch"])
    b.link(base.outputs[0], sw.inputs["False"])
    b.link(base.outputs[0], sw.inputs["True"])
    join = b.node("GeometryNodeGeometryToInstance", (750, 0))
    b.link(sw.outputs[0], join.inputs[0])
    b.link(hi.outputs[0], join.inputs[0])
    b.link(join.outputs[0], go.inputs[0])
    return ng


def set_palette_branch(ng, materials: Sequence) -> None:
    """(Re)build the palette split: one Separate + Set Material per material."""
    for n in [n for n in ng.nodes if n.get(_PALETTE_TAG)]:
        ng.nodes.remove(n)
    b = _Builder(ng)
    sep_main = ng.nodes["xs_slab_split"]
    sw = ng.nodes["xs_palette_switch"]
    if not materials:
        b.link(ng.nodes["xs_base_material"].outputs[0], sw.inputs["True"])
        return
    idx = b.node("GeometryNodeInputNamedAttribute", (200, 600), data_type='INT')
    idx.inputs["Name"].default_value = PALETTE_ATTR
    idx[_PALETTE_TAG] = 1
    join = b.node("GeometryNodeGeometryToInstance", (600, 600))
    join[_PALETTE_TAG] = 1
    rest = sep_main.outputs["Inverted"]
    for i, mat in enumerate(materials):
        cmp = b.node("FunctionNodeCompare", (300, 700 + 60 * i), data_type='INT', operation='EQUAL')
        b.link(idx.outputs["Attribute"], sock(cmp.inputs, "A_INT"))
        sock(cmp.inputs, "B_INT").default_value = i
        s = b.node("GeometryNodeSeparateGeometry", (400, 700 + 60 * i), domain='POINT')
        b.link(rest, s.inputs["Geometry"])
        b.link(cmp.outputs["Result"], s.inputs["Selection"])
        sm = b.node("GeometryNodeSetMaterial", (500, 700 + 60 * i))
        sm.inputs["Material"].default_value = mat
        b.link(s.outputs["Selection"], sm.inputs["Geometry"])
        b.link(sm.outputs[0], join.inputs[0])
        for n in (cmp, s, sm):
            n[_PALETTE_TAG] = 1
        # every group from the whole geometry: copying each point once (chaining the
        # inverted rest copied it up to 48 times: 3.5 s instead of 0.x s at 5 M points)
    b.link(join.outputs[0], sw.inputs["True"])


# -- the modifier ----------------------------------------------------------------------------
def _identifiers(ng) -> Dict[str, str]:
    return {it.name: it.identifier for it in ng.interface.items_tree
            if getattr(it, "item_type", "SOCKET") == 'SOCKET' and it.in_out == 'INPUT'}


def modifier_input(mod, identifier: str):
    """The value of a Geometry Nodes modifier input (by socket identifier), or None.

    Up to Blender 5.0 the inputs are ID properties of the modifier
    (``mod["Socket_1"]``); 5.2 has typed RNA instead
    (``mod.properties.inputs.Socket_1.value``) and no ID properties there.
    """
    props = getattr(mod, "properties", None)
    if props is not None and hasattr(props, "inputs"):
        item = getattr(props.inputs, identifier, None)
        return getattr(item, "value", None) if item is not None else None
    return mod.get(identifier)


def set_modifier_input(mod, identifier: str, value) -> None:
    """Set a Geometry Nodes modifier input by socket identifier (see :func:`modifier_input`)."""
    props = getattr(mod, "properties", None)
    if props is not None and hasattr(props, "inputs"):
        item = getattr(props.inputs, identifier, None)
        if item is None:
            raise KeyError(f"modifier '{mod.name}' has no input {identifier}")
        item.value = value
    else:
        mod[identifier] = value


def get_modifier(obj):
    mod = obj.modifiers.get(MODIFIER_NAME) if obj is not None else None
    return mod if (mod is not None and mod.type == 'NODES' and mod.node_group is not None) else None


def ensure_modifier(obj, radius: float = 0.01):
    """Give a cloud object its points modifier (idempotent; a node group from an
    older version of the add-on, lacking an input, is rebuilt with its values)."""
    mod = get_modifier(obj)
    if mod is None:
        ng = build_group(f"XSection {obj.name}")
        mod = obj.modifiers.new(MODIFIER_NAME, 'NODES')
        mod.node_group = ng
        set_inputs(obj, Radius=float(radius), Material=points_material(), **{"Slab Material": slab_material(),
                                                                         "Sparse Material": sparse_material()})
    elif set(name for name, _, _ in INPUTS) - set(_identifiers(mod.node_group)):
        upgrade(obj)
    return mod


def upgrade(obj) -> None:
    """Rebuild an outdated points node group, keeping the modifier's input values."""
    mod = get_modifier(obj)
    old = mod.node_group
    values = {name: modifier_input(mod, ident) for name, ident in _identifiers(old).items()}
    ng = build_group(old.name)
    mod.node_group = ng
    if old.users == 0:
        bpy.data.node_groups.remove(old)
    ng.name = f"XSection {obj.name}"
    values = {k: v for k, v in values.items() if v is not None and k in _identifiers(ng)}
    values.setdefault("Material", points_material())
    values.setdefault("Slab Material", slab_material())
    values["Sparse Material"] = sparse_material()
    set_inputs(obj, **values)


def set_inputs(obj, **values) -> None:
    """Set the points modifier's inputs by interface name (``Display Ratio`` etc.)."""
    mod = get_modifier(obj)
    if mod is None:
        return
    ids = _identifiers(mod.node_group)
    if any(name.replace("_", " ").lower() not in {k.lower() for k in ids} for name in values) and \
            set(n for n, _, _ in INPUTS) - set(ids):
        upgrade(obj)                                  # a group from an older version
        ids = _identifiers(mod.node_group)
    for name, value in values.items():
        key = name.replace("_", " ")
        key = next((k for k in ids if k.lower() == key.lower()), None)
        if key is None:
            raise KeyError(f"the points modifier has no input '{name}'")
        set_modifier_input(mod, ids[key], value)
    obj.update_tag()


def get_input(obj, name: str):
    mod = get_modifier(obj)
    if mod is None:
        return None
    ids = _identifiers(mod.node_group)
    return modifier_input(mod, ids[name]) if name in ids else None


def has_palette_branch(obj) -> bool:
    """True when the palette split is built and every one of its materials still exists."""
    mod = get_modifier(obj)
    if mod is None:
        return False
    setters = [n for n in mod.node_group.nodes if n.get(_PALETTE_TAG) and n.type == 'SET_MATERIAL']
    return bool(setters) and all(n.inputs["Material"].default_value is not None for n in setters)


def apply_palette(obj, centres) -> list:
    """Palette materials for ``obj`` and the node branch that uses them."""
    mats = palette_materials(obj.name, centres)
    mod = get_modifier(obj)
    set_palette_branch(mod.node_group, mats)
    obj.update_tag()
    return mats


def apply_display(obj, palette: Optional[bool] = None, force: bool = False) -> None:
    """Write what the cloud shows into ``xs_color`` and make its Solid palette (one material
    per palette colour) when ``palette`` (default: its *Solid Colours*
    setting), recomputing only what changed."""
    from . import cloud as cloud_mod
    c = obj.xsection.cloud
    me = obj.data
    want_palette = c.solid_colors if palette is None else palette
    rgb, index, centres, key = cloud_mod.display_rgb(obj)
    if force or obj.get("xsection_display_of") != key or cloud_mod.DISPLAY_ATTR not in me.color_attributes:
        cloud_mod.set_byte_colors(me, cloud_mod.DISPLAY_ATTR, rgb)
        obj["xsection_display_of"] = key
    if want_palette and (force or obj.get(cloud_mod.PALETTE_OF_KEY) != key or PALETTE_ATTR not in me.attributes
                         or not has_palette_branch(obj)):
        if index is None:
            centres, index = cloud_mod.compute_palette(rgb, cloud_mod.PALETTE_SIZE)
        cloud_mod.set_int_attribute(me, PALETTE_ATTR, index)
        obj[cloud_mod.PALETTE_KEY] = [int(x) for x in np.asarray(centres).reshape(-1)]
        obj[cloud_mod.PALETTE_OF_KEY] = key
        apply_palette(obj, np.asarray(centres, np.uint8))
    me.update()
    obj.update_tag()



RASTER_GROUP = "XSection Raster Points"


def raster_group():
    """Points as camera-facing squares of one pixel (the thesis's point size 1.0).

    A pixel's centre falls inside the square of side ``Size`` around a point
    exactly when the point falls inside that pixel, so without anti-aliasing
    a render marks the same pixels as projecting the points.  The squares
    take the ``Camera`` object's rotation (relative to the cloud object).
    """
    ng = bpy.data.node_groups.get(RASTER_GROUP)
    if ng is not None:
        return ng
    ng = bpy.data.node_groups.new(RASTER_GROUP, 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    r = ng.interface.new_socket("Size", in_out='INPUT', socket_type='NodeSocketFloat')
    r.default_value = 0.02
    ng.interface.new_socket("Camera", in_out='INPUT', socket_type='NodeSocketObject')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    b = _Builder(ng)
    gi = b.node("NodeGroupInput", (-600, 0))
    go = b.node("NodeGroupOutput", (400, 0))
    grid = b.node("GeometryNodeMeshGrid", (-300, -200))
    grid.inputs["Vertices X"].default_value = 2
    grid.inputs["Vertices Y"].default_value = 2
    b.link(gi.outputs["Size"], grid.inputs["Size X"])
    b.link(gi.outputs["Size"], grid.inputs["Size Y"])
    oi = b.node("GeometryNodeObjectInfo", (-300, -400), transform_space='RELATIVE')
    b.link(gi.outputs["Camera"], oi.inputs["Object"])
    inst = b.node("GeometryNodeInstanceOnPoints", (0, 0))
    b.link(gi.outputs["Geometry"], inst.inputs["Points"])
    b.link(grid.outputs["Mesh"], inst.inputs["Instance"])
    b.link(oi.outputs["Rotation"], inst.inputs["Rotation"])
    real = b.node("GeometryNodeRealizeInstances", (200, 0))
    b.link(inst.outputs[0], real.inputs[0])
    b.link(real.outputs[0], go.inputs[0])
    return ng


def remove_group_if_unused(ng: Optional[object]) -> None:
    if ng is not None and ng.users == 0:
        bpy.data.node_groups.remove(ng)

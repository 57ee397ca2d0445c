"""Which objects are cones, and their exact cone in the object's local space.

Four sources, checked in this order:
- MARKED: the per-object settings (Object.cone_hits.is_cone) override everything;
- MESH: a mesh recognised by addon.conefit (Add › Mesh › Cone output, any transform applied);
- SPOT: a spot light, apex at the origin, axis local -Z, half-angle spot_size / 2;
- EMPTY: an empty displayed as a cone (base circle of radius size in the XZ plane, apex at
  (0, 2 size, 0)).
NotACone means "not a cone" (such an object may still be a line source); its subclass BadCone
means "a cone that cannot be used" (flat spot, singular transform), to be reported and skipped.
"""

import math
from collections import Counter
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from .conefit import MAX_VERTICES, BadCone, NotACone, fit_cone
from .lines import is_marker, is_placeholder, vertices_and_edges
from .solver import Cone

__all__ = ("DRAWN_TYPES", "METRES", "BadCone", "NotACone", "SceneCone", "Units", "angle_text",
           "degrees_text", "length_text", "mesh_arrays", "not_lines", "read_cone",
           "selection_sources", "split_selection", "type_name", "units_of", "world_parts")

# A spot this close to a half-space (spot_size 180°) has no acute cone.
FLAT_SPOT = 1e-6
# Singular values of matrix_world below this fraction of the largest make the inverse useless.
SINGULAR = 1e-9


@dataclass(frozen=True)
class Units:
    """A scene's length display settings (Scene.unit_settings), read once: the status shows
    lengths as Blender's own fields do. In metres, a scene in centimetres (Unit Scale 0.01)
    read "height 2 m" beside Dimensions of 2 cm, and an imperial one beside feet."""

    system: str = "METRIC"
    scale: float = 1.0
    length_unit: str = "METERS"
    separate: bool = False
    rotation: str = "DEGREES"  # or "RADIANS" (system_rotation: angles too)


METRES = Units()


@dataclass
class SceneCone:
    obj_name: str  # Object.name_full: a linked object may have a local one's name
    source: str  # 'MESH' | 'SPOT' | 'EMPTY' | 'MARKED'
    cone: Cone  # in the object's local space
    matrix_world: np.ndarray  # (4, 4) float64
    sides: int | None  # polygon sides of a mesh cone; None for analytic cones
    radius: float | None  # local base radius; None when infinite
    summary: str  # what the panel shows
    # The object itself, for whatever needs more than its numbers (the raycast of its mesh).
    obj: object = field(default=None, repr=False, compare=False)
    # The scene's length units the summary is in (from units_of()).
    units: Units = field(default=METRES, repr=False, compare=False)


def degrees_text(angle):
    """An angle in degrees to two places, and never a round 0°, 90° or 180° it is not: a needle
    cone of half-angle 0.00057° read "half-angle 0°", a spot of size 179.999° (a cone still)
    "half-angle 90°", which no cone has, and one of 179.9999° "spot size 180°"."""
    degrees = math.degrees(angle) + 0.0  # (+ 0.0: -0.0 is 0°, not "-0°")
    if 0.0 < abs(degrees) < 0.005:
        return f"{degrees:.2g}°"
    places = 2
    # Only from below: a 180° spot's 32-bit spot size is 180.000005°, which Blender shows as 180°.
    while places < 12 and _rounds_up_to_a_right_angle(abs(degrees), places):
        places += 1
    return f"{degrees:.{places}f}".rstrip("0").rstrip(".") + "°"


def _rounds_up_to_a_right_angle(degrees, places):
    rounded = float(f"{degrees:.{places}f}")
    return rounded in {90.0, 180.0} and degrees < rounded


def angle_text(angle, units=METRES):
    """An angle as the scene's rotation fields show it: degrees_text(), or in radians for a
    scene set to them (four figures, "0.4636 rad"; Blender's fields show the bare number, which
    a sentence cannot), with more figures where four would read as pi / 2 or pi."""
    if units.rotation != "RADIANS":
        return degrees_text(angle)
    angle += 0.0  # (-0.0 is 0 rad)
    figures = 4
    while figures < 17 and any(_reads_as(angle, right, figures) for right in _RIGHT):
        figures += 1
    return f"{angle:.{figures}g} rad"


_RIGHT = (math.pi / 2, math.pi)


def _reads_as(angle, right, figures):
    # (From below only, as in degrees_text: a 180° spot's 32-bit size is a hair over pi.)
    return abs(angle) < right and f"{abs(angle):.{figures}g}" == f"{right:.{figures}g}"


# Blender's fixed length units: their size in metres and how its fields write them.
_LENGTH_UNITS = {
    "KILOMETERS": (1e3, " km"), "METERS": (1.0, " m"), "CENTIMETERS": (1e-2, " cm"),
    "MILLIMETERS": (1e-3, " mm"), "MICROMETERS": (1e-6, " µm"), "MILES": (1609.344, " mi"),
    "FEET": (0.3048, "'"), "INCHES": (0.0254, '"'), "THOU": (2.54e-5, " thou"),
}


def units_of(scene):
    """The Units of scene (METRES for None)."""
    if scene is None:
        return METRES
    settings = scene.unit_settings
    return Units(settings.system, settings.scale_length, settings.length_unit,
                 settings.use_separate, settings.system_rotation)


def length_text(value, units=METRES):
    """value (Blender units) as the scene's length fields show it: no unit with Unit System
    None (nor Unit Scale, which Blender then ignores), else scaled, in the scene's length unit,
    or the one Blender picks for it (Adaptive, Separate Units)."""
    if units.system == "NONE":
        return _figures(value)
    scaled = value * units.scale
    size, symbol = _LENGTH_UNITS.get(units.length_unit, (None, None))
    if size is None or units.separate:
        import bpy

        return bpy.utils.units.to_string(units.system, "LENGTH", scaled, precision=4,
                                         split_unit=units.separate)
    return _figures(scaled / size) + symbol


def _figures(value):
    """Four significant figures, as Blender's fields write lengths: "12346", not "1.235e+04"
    (a cone 10 km tall read "height 1e+04 m"); exponents only where a field's digits run out."""
    text = f"{value:.4g}"
    # Tested on the text, not the value: 9999.7 rounds up to "1e+04" too.
    if "e+" in text and abs(value) < 1e9:
        return f"{value:.0f}"
    return text


def _half_angle(cone, units):
    return f"half-angle {angle_text(cone.angle, units)}"


def _extent(cone, units):
    if not math.isfinite(cone.height):
        return "infinite"
    if cone.h_min > 0.0:
        return (f"heights {length_text(cone.h_min, units)} to {length_text(cone.height, units)} "
                "from the apex")
    return f"height {length_text(cone.height, units)}"


def _describe(label, cone, sides, units):
    parts = [f"{sides} sides"] if sides else []
    parts += [_half_angle(cone, units), _extent(cone, units)]
    if math.isfinite(cone.height) or cone.h_min > 0.0:
        parts.append("closed" if cone.capped else "open")
    return f"{label}: " + ", ".join(parts)


# How far from a similarity the transform may be across the axis (and from square to it) for
# the world to show a circular cone: 32-bit rotations are orthogonal to ~1e-7.
_CIRCULAR = 1e-5


def world_parts(scene_cone) -> list[str]:
    """What the summary's numbers (local ones, those of the cone settings) are in the world,
    where the object's transform changes them: ["world height 6 m"] for a cone scaled by 3,
    also "world half-angle ..." where the scale along the axis differs from that across it;
    ["elliptic in the world (sheared or scaled unevenly)"] where no right circular cone is left
    (the add-on still solves it exactly, in local space); [] where nothing changes."""
    cone, linear = scene_cone.cone, scene_cone.matrix_world[:3, :3]
    mu, mv, ma = (linear @ row for row in cone.frame)
    across = float(np.linalg.norm(mu))
    along = float(np.linalg.norm(ma))
    if (abs(across - float(np.linalg.norm(mv))) > _CIRCULAR * across
            or abs(float(mu @ mv)) > _CIRCULAR * across * across
            or max(abs(float(ma @ mu)), abs(float(ma @ mv))) > _CIRCULAR * across * along):
        return ["elliptic in the world (sheared or scaled unevenly)"]
    world = SimpleNamespace(height=cone.height * along, h_min=cone.h_min * along,
                            angle=math.atan(math.tan(cone.angle) * across / along))
    parts = []
    units = scene_cone.units
    for local, seen in ((_half_angle(cone, units), _half_angle(world, units)),
                        (_extent(cone, units), _extent(world, units))):
        if seen != local:
            parts.append(f"world {seen}")
    return parts


def _matrix(obj):
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    if not np.isfinite(matrix).all():
        raise BadCone("non-finite transform")
    singular = np.linalg.svd(matrix[:3, :3], compute_uv=False)
    if singular[0] == 0.0 or singular[-1] < SINGULAR * singular[0]:
        raise BadCone("zero or singular scale")
    return matrix


def mesh_arrays(obj, depsgraph=None):
    """(verts (V,3) float64, edges (E,2), edge_faces (E,)) of a mesh object's current geometry.

    With a depsgraph: the evaluated mesh, which in edit mode is the current edit-mode geometry
    (read with foreach_get, so even a big mesh is refused quickly). Without one: obj.data, or
    in edit mode the edit mesh through bmesh. Reading never writes, so the panel may call it
    while drawing.
    """
    if depsgraph is None and obj.mode == "EDIT":
        import bmesh

        bm = bmesh.from_edit_mesh(obj.data)
        if len(bm.verts) > MAX_VERTICES:
            raise NotACone("too many vertices for a cone")
        bm.verts.index_update()
        verts = np.array([v.co[:] for v in bm.verts], dtype=np.float64).reshape(-1, 3)
        edges = np.array([[e.verts[0].index, e.verts[1].index] for e in bm.edges], dtype=np.int64)
        edge_faces = np.array([len(e.link_faces) for e in bm.edges], dtype=np.int64)
        return verts, edges.reshape(-1, 2), edge_faces
    if depsgraph is None:
        return _arrays(obj.data)
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.data
    if len(mesh.vertices) or obj.mode != "EDIT":
        # The evaluated mesh itself (modifiers applied): counted and read without a copy.
        return _arrays(mesh)
    # In edit mode the evaluated mesh may wrap the edit BMesh and show no vertices through
    # RNA: count them there before to_mesh() copies them.
    import bmesh

    if len(bmesh.from_edit_mesh(obj.data).verts) > MAX_VERTICES:
        raise NotACone("too many vertices for a cone")
    try:
        return _arrays(evaluated.to_mesh())
    finally:
        evaluated.to_mesh_clear()


def _arrays(mesh):
    if len(mesh.vertices) > MAX_VERTICES:
        raise NotACone("too many vertices for a cone")
    co, edges = vertices_and_edges(mesh)
    loop_edges = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("edge_index", loop_edges)
    edge_faces = np.bincount(loop_edges, minlength=len(mesh.edges))
    return co, edges, edge_faces


def _mesh_cone(obj, depsgraph):
    fit = fit_cone(*mesh_arrays(obj, depsgraph))
    cone = Cone(fit.vertex, fit.axis, fit.angle, fit.height, fit.h_min, fit.capped)
    return cone, fit.sides, fit.radius, "mesh frustum" if fit.h_min > 0.0 else "mesh cone"


def object_settings(obj):
    """The object's Object.cone_hits settings, or None where it holds none (or the add-on is not
    registered). Reading Object.cone_hits creates the group in the object's ID properties: a run
    that only looks at the objects, or cancels, would otherwise change each one it looked at."""
    try:
        held = obj.is_property_set("cone_hits")
    except TypeError:  # no such property: the add-on is not registered (a lookup in
        return None    # bl_rna.properties first cost ten times this per object)
    return obj.cone_hits if held else None


def _spot_cone(obj, settings, units):
    half = obj.data.spot_size / 2
    if half >= math.pi / 2 - FLAT_SPOT:
        raise BadCone(f"not an acute cone (spot size {angle_text(obj.data.spot_size, units)})")
    length = settings.spot_length if settings is not None else 0.0
    height = length if length > 0.0 else math.inf
    cone = Cone((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), half, height)
    radius = height * math.tan(half) if length > 0.0 else None
    return cone, None, radius, "spot cone"


def _empty_cone(obj):
    size = obj.empty_display_size
    if size <= 0.0:
        raise BadCone("cone empty of size 0")
    cone = Cone.from_apex_base((0.0, 2 * size, 0.0), (0.0, 0.0, 0.0), size)
    return cone, None, size, "cone empty"


def _marked_cone(settings):
    height = settings.height if settings.height > 0.0 else math.inf
    try:
        cone = Cone(settings.apex, settings.axis, settings.angle, height, settings.h_min,
                    settings.capped)
    except ValueError as exc:
        raise BadCone(f"marked cone: {exc}") from exc
    radius = height * math.tan(cone.angle) if math.isfinite(height) else None
    return cone, None, radius, "marked cone"


# Objects drawn as lines that are no line source (only mesh edges and empties are): the checker
# names these, where a scene's beam drawn as a curve would otherwise go unchecked unsaid, but not
# the cameras and lights every scene has, which nobody means as lines.
DRAWN_TYPES = {"CURVE", "SURFACE", "FONT", "CURVES", "GPENCIL", "GREASEPENCIL"}


def not_lines(objects) -> Counter:
    """Skip counts of the objects that read_lines() takes no lines from (neither meshes nor
    empties), by type: a curve or a text meant as lines is said to be dropped."""
    return Counter(f"{type_name(obj)} objects (not meshes or empties)" for obj in objects
                   if obj.type not in {"MESH", "EMPTY"})


def type_name(obj):
    """What the object is, as the UI names it: "curve", "text", "point light", "point cloud"
    (Object.type's own item names: its identifiers read "font", "light_probe", "pointcloud")."""
    if obj.type == "LIGHT":
        return f"{obj.data.type.lower()} light"
    # (Blender 4.2 names its new grease pencil "Grease Pencil v3".)
    return obj.bl_rna.properties["type"].enum_items[obj.type].name.lower().removesuffix(" v3")


def read_cone(obj, depsgraph=None, *, local=False) -> SceneCone:
    """The cone an object stands for, or NotACone(reason); its summary in the units (lengths,
    angles) of the depsgraph's scene (metres and degrees without one).

    local=True: only the cone in the object's local space, whatever its transform now (a
    zero, singular or non-finite matrix_world is kept as it is, not refused): what Mark as Cone
    stores is local, and an object scaled up from zero by its animation holds its cone at every
    frame."""
    settings = object_settings(obj)
    units = units_of(depsgraph.scene if depsgraph is not None else None)
    if settings is not None and settings.is_cone:
        source, (cone, sides, radius, label) = "MARKED", _marked_cone(settings)
    elif obj.type == "MESH":
        source, (cone, sides, radius, label) = "MESH", _mesh_cone(obj, depsgraph)
    elif obj.type == "LIGHT" and obj.data.type == "SPOT":
        source, (cone, sides, radius, label) = "SPOT", _spot_cone(obj, settings, units)
    elif obj.type == "EMPTY" and obj.empty_display_type == "CONE":
        source, (cone, sides, radius, label) = "EMPTY", _empty_cone(obj)
    else:
        kind = type_name(obj)
        raise NotACone(f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}")
    matrix = np.array(obj.matrix_world, dtype=np.float64) if local else _matrix(obj)
    return SceneCone(obj.name_full, source, cone, matrix, sides, radius,
                     _describe(label, cone, sides, units), obj, units)


def selection_sources(context):
    """The selected objects plus those in edit mode (the active one may be unselected)."""
    objects = list(context.selected_objects)
    objects += [obj for obj in getattr(context, "objects_in_mode", []) if obj not in objects]
    return objects


def split_selection(objects, depsgraph):
    """(cones, unusable cones as 'name: reason', the other objects), markers and placeholders of
    missing linked data left out.

    An unusable cone (BadCone: a flat spot, a zero-size cone empty, a singular transform) is
    neither a cone nor a line source.
    """
    cones, bad, others = [], [], []
    for obj in objects:
        if is_marker(obj) or is_placeholder(obj):
            continue
        try:
            cones.append(read_cone(obj, depsgraph))
        except BadCone as exc:
            bad.append(f"{obj.name_full}: {exc}")
        except NotACone:
            others.append(obj)
    return cones, bad, others

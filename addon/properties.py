"""Per-object cone settings (Object.cone_hits) and the panel's options (Scene.cone_hits)."""

import math

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    PointerProperty,
    StringProperty,
)

EDGE_MODES = (
    ("SEGMENT", "Segment", "The edge itself, from its first vertex to its second"),
    ("RAY", "Ray", "From the edge's first vertex through its second, onwards"),
    ("LINE", "Line", "The infinite line through the edge"),
)
EMPTY_MODES = (
    ("RAY", "Ray", "From the empty forward along its axis"),
    ("LINE", "Line", "The infinite line through the empty along its axis"),
)
EMPTY_AXES = tuple((a, a, f"The empty's local {a} axis") for a in ("X", "Y", "Z", "-X", "-Y", "-Z"))
MARKER_TYPES = (
    ("EMPTY", "Empties", "One empty per hit, carrying cone, source, index, t and kind"),
    (
        "VERTICES",
        "Vertices",
        "One mesh of loose vertices with point attributes t, kind, cone, source, index "
        "(for large results and Geometry Nodes)",
    ),
)
EMPTY_DISPLAY_TYPES = (
    ("PLAIN_AXES", "Plain Axes", ""),
    ("SPHERE", "Sphere", ""),
    ("CUBE", "Cube", ""),
    ("ARROWS", "Arrows", ""),
    ("SINGLE_ARROW", "Single Arrow", ""),
    ("CIRCLE", "Circle", ""),
)
DEFAULT_COLLECTION = "Cone Hits"
# The object settings are kept by a library override: set on one (Mark as Cone, Use Marked
# Cone), a property that is not overridable reads as set until the file is saved, and reads the
# library's value again once it is reopened.
_OVERRIDABLE = {"LIBRARY_OVERRIDABLE"}


class ConeHitsObjectSettings(bpy.types.PropertyGroup):
    """An explicit cone for objects the fit cannot see (imported or hand-made cones)."""

    is_cone: BoolProperty(
        name="Use Marked Cone",
        description="Treat this object as the cone given below, whatever its geometry",
        default=False,
        override=_OVERRIDABLE,
    )
    apex: FloatVectorProperty(
        name="Apex", description="Cone vertex in the object's local space", subtype="XYZ", size=3,
        override=_OVERRIDABLE,
    )
    axis: FloatVectorProperty(
        name="Axis",
        description="Direction from the apex into the cone, local space",
        subtype="XYZ",
        size=3,
        default=(0.0, 0.0, -1.0),
        override=_OVERRIDABLE,
    )
    angle: FloatProperty(
        name="Half-Angle",
        description="Angle between the axis and the surface",
        subtype="ANGLE",
        default=math.radians(30.0),
        min=1e-6,
        max=math.pi / 2 - 1e-6,
        override=_OVERRIDABLE,
    )
    h_min: FloatProperty(
        name="Start Height",
        description="Distance from the apex along the axis where the cone starts (frustum)",
        subtype="DISTANCE",
        default=0.0,
        min=0.0,
        override=_OVERRIDABLE,
    )
    height: FloatProperty(
        name="Height",
        description="Distance from the apex along the axis to the base (0: infinite)",
        subtype="DISTANCE",
        default=0.0,
        min=0.0,
        override=_OVERRIDABLE,
    )
    capped: BoolProperty(
        name="Closed", description="The base disks belong to the surface", default=True,
        override=_OVERRIDABLE,
    )
    spot_length: FloatProperty(
        name="Spot Length",
        description="Length of a spot light's cone along its axis (0: infinite)",
        subtype="DISTANCE",
        default=0.0,
        min=0.0,
        override=_OVERRIDABLE,
    )


MERGE_DESCRIPTION = (
    "Hits of the same cone closer than this (chained) become one marker at their mean, which "
    "keeps the t, kind, source and index of the group's first hit (0: off)"
)
class SharedOptions:
    """The options the operator and the sidebar share, as a mixin of both classes: one
    definition, so both have the same names, descriptions and limits."""

    edge_mode: EnumProperty(name="Edges", description="How a mesh edge extends",
                            items=EDGE_MODES, default="SEGMENT")
    empty_mode: EnumProperty(name="Empties", description="How an empty's line extends",
                             items=EMPTY_MODES, default="RAY")
    empty_axis: EnumProperty(name="Empty Axis",
                             description="The empty's local axis its line follows",
                             items=EMPTY_AXES, default="Z")
    marker_type: EnumProperty(name="Markers", description="What to create at the hits",
                              items=MARKER_TYPES, default="EMPTY")
    collection: StringProperty(
        name="Collection",
        description=f"Collection of the markers (created if missing; empty: {DEFAULT_COLLECTION})",
        default=DEFAULT_COLLECTION)
    replace: BoolProperty(
        name="Replace",
        description="First remove the markers this add-on made earlier in that collection",
        default=True)
    merge_distance: FloatProperty(
        name="Merge Distance", description=MERGE_DESCRIPTION, default=0.0, min=0.0, soft_max=1.0,
        subtype="DISTANCE", unit="LENGTH")


SHARED_OPTIONS = tuple(SharedOptions.__annotations__)


class ConeHitsSceneSettings(SharedOptions, bpy.types.PropertyGroup):
    """The sidebar's copy of the operator options (the buttons pass them on)."""


_CLASSES = (ConeHitsObjectSettings, ConeHitsSceneSettings)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    # Blender 5.0 cannot apply an override of an add-on's property group: reopening the file
    # reports "RNA_property_pointer_set: expected ID type" and keeps the library's values, as
    # it does without the flag, which at least spares that error on every load.
    bpy.types.Object.cone_hits = PointerProperty(
        type=ConeHitsObjectSettings,
        override=_OVERRIDABLE if bpy.app.version < (5, 0, 0) else set())
    bpy.types.Scene.cone_hits = PointerProperty(type=ConeHitsSceneSettings)


def unregister():
    del bpy.types.Scene.cone_hits
    del bpy.types.Object.cone_hits
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)

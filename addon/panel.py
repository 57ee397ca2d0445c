"""3D View › Sidebar › Cone Hits: the operator's main options, its buttons, and what the add-on
sees in the active object."""

import textwrap

import bpy

from .cones import BadCone, NotACone, read_cone, world_parts
from .markers import is_marker
from .properties import SHARED_OPTIONS

_PASSED_ON = SHARED_OPTIONS  # the scene settings the Intersect button passes on
# Drawn on its own below the others (see draw()).
_MERGE = "merge_distance"
_OVERRIDE = ("apex", "axis", "angle", "h_min", "height", "capped")
# Status lines are wrapped to the sidebar's width, estimated from a generous average character
# width of the UI font and the padding of the panel and its box (pixels at UI scale 1).
CHAR_PX = 7.0
PADDING_PX = 40.0
MIN_CHARS = 12


def status_text(obj, depsgraph=None):
    """The panel's status line for obj. Never raises: the panel draw must not fail."""
    if obj is None:
        return "no active object"
    if is_marker(obj):
        # Not read_cone(): a marker is never a cone; show what it carries instead.
        if obj.type == "MESH":
            return f"Cone Hits markers: {len(obj.data.vertices)} hits as vertices"
        t = obj.get("t")
        t = f"{t:.6g}" if isinstance(t, float) else "?"
        return (f"Cone Hits marker: cone {obj.get('cone', '?')}, source {obj.get('source', '?')}"
                f", index {obj.get('index', '?')}, t {t}")
    try:
        found = read_cone(obj, depsgraph)
        return ", ".join([found.summary, *world_parts(found)])
    except BadCone as exc:
        # Its cone may be fine and only its transform unusable (scaled to zero): that read "not
        # a cone (zero or singular scale)" beside a mesh that plainly is one.
        try:
            return f"{read_cone(obj, depsgraph, local=True).summary}, unusable in the world ({exc})"
        except NotACone:
            return f"not a cone ({exc})"
    except NotACone as exc:
        return f"not a cone ({exc})"
    except Exception as exc:  # a drawing panel must show, not raise
        return f"not a cone (cannot read it: {exc})"


def status_lines(text, chars):
    """text as short labels: one per ", "-separated part; a part longer than chars is broken
    after its "kind: " prefix, then wrapped at spaces (a single longer word stays whole)."""
    lines = []
    for part in text.split(", "):
        head, colon, rest = part.partition(": ")
        pieces = [head + ":", rest] if len(part) > chars and colon and rest else [part]
        for piece in pieces:
            lines += textwrap.wrap(piece, chars, break_long_words=False,
                                   break_on_hyphens=False) or [piece]
    return lines


def status_chars(context):
    """How many characters of the status fit on one line of the sidebar in context."""
    region = context.region
    if region is None:
        return 40
    scale = context.preferences.system.ui_scale
    return max(MIN_CHARS, int((region.width - PADDING_PX * scale) / (CHAR_PX * scale)))


def drawn_status(context, obj):
    """The labels the panel draws for obj's status in context (the UI test reads them here)."""
    return status_lines(status_text(obj, context.evaluated_depsgraph_get()), status_chars(context))


class VIEW3D_PT_cone_hits(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Cone Hits"
    bl_label = "Cone Hits"

    def draw(self, context):
        layout = self.layout
        # Labels in their own column, as Blender's own panels do: a label beside its field
        # would be cut to a few letters at the sidebar's default width.
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.scene.cone_hits
        column = layout.column()
        for name in _PASSED_ON:
            if name != _MERGE:
                column.prop(settings, name)
        # The longest label: drawn inside its field, where it has the whole width.
        merge = column.column()
        merge.use_property_split = False
        merge.prop(settings, _MERGE)
        buttons = layout.column()
        intersect = buttons.operator("object.cone_intersect", text="Intersect", icon="MESH_CONE")
        for name in _PASSED_ON:
            setattr(intersect, name, getattr(settings, name))
        clear = buttons.operator("object.cone_hits_clear", text="Clear Markers", icon="TRASH")
        clear.collection = settings.collection
        buttons.operator("object.cone_hits_verify", text="Verify", icon="CHECKMARK")
        obj = context.active_object
        box = layout.box()
        status = box.column(align=True)
        status.label(text=obj.name if obj is not None else "Active object", icon="OBJECT_DATA")
        for line in drawn_status(context, obj):
            status.label(text=line)
        if obj is not None and not is_marker(obj):
            # Full-width rows inside the box: the split's label column is too narrow there.
            override = box.column()
            override.use_property_split = False
            override.prop(obj.cone_hits, "is_cone")
            override.operator("object.cone_hits_mark", text="Mark as Cone from Fit",
                              icon="MESH_CONE")
            if obj.cone_hits.is_cone:
                for name in _OVERRIDE:
                    override.prop(obj.cone_hits, name)
            if obj.type == "LIGHT" and obj.data.type == "SPOT":
                override.prop(obj.cone_hits, "spot_length")


_CLASSES = (VIEW3D_PT_cone_hits,)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)

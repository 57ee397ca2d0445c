"""3D View › Sidebar › Cone Hits: the operator's main options, its buttons, and what the add-on
sees in the active object."""

import bpy

from .cones import NotACone, read_cone

_PASSED_ON = ("edge_mode", "empty_mode", "empty_axis", "marker_type", "collection", "replace",
              "merge_distance")


def status_text(obj, depsgraph=None):
    """The panel's status line for obj. Never raises: the panel draw must not fail."""
    if obj is None:
        return "no active object"
    try:
        return read_cone(obj, depsgraph).summary
    except NotACone as exc:
        return f"not a cone ({exc})"
    except Exception as exc:  # a drawing panel must show, not raise
        return f"not a cone (cannot read it: {exc})"


class VIEW3D_PT_cone_hits(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Cone Hits"
    bl_label = "Cone Hits"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.cone_hits
        column = layout.column()
        for name in _PASSED_ON:
            column.prop(settings, name)
        intersect = layout.operator("object.cone_intersect", icon="MESH_CONE")
        for name in _PASSED_ON:
            setattr(intersect, name, getattr(settings, name))
        layout.operator("object.cone_hits_clear", icon="TRASH").collection = settings.collection
        layout.operator("object.cone_hits_verify", icon="CHECKMARK")
        obj = context.active_object
        box = layout.box()
        box.label(text=obj.name if obj is not None else "Active object")
        box.label(text=status_text(obj, context.evaluated_depsgraph_get()))
        if obj is not None:
            box.prop(obj.cone_hits, "is_cone")
            box.operator("object.cone_hits_mark")
            if obj.cone_hits.is_cone:
                for name in ("apex", "axis", "angle", "h_min", "height", "capped"):
                    box.prop(obj.cone_hits, name)
            if obj.type == "LIGHT" and obj.data.type == "SPOT":
                box.prop(obj.cone_hits, "spot_length")


_CLASSES = (VIEW3D_PT_cone_hits,)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)

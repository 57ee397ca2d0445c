"""The operators: Cone Intersect, Clear Markers, Mark as Cone, Verify; and their menu entries.

Reports: success is INFO "N hits from L lines on C cones", partly bad input a WARNING with the
counts, no cone or no line an ERROR with {'CANCELLED'} before anything is changed. (From a
script, bpy.ops raises RuntimeError with the ERROR text; INFO and WARNING are printed.)

Undo in edit mode: the operators stay in edit mode and change objects (markers, the cone
override) through bpy.data, which Blender's edit-mesh undo step does not hold; see
_record_global_undo() for how one Ctrl+Z still restores them.
"""

import math
from collections import Counter

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from . import markers
from .cones import (
    NotACone,
    angle_text,
    not_lines,
    read_cone,
    selection_sources,
    split_selection,
)
from .lines import INSTANCES_SKIPPED, is_collection_instance, placed_by, read_lines
from .properties import DEFAULT_COLLECTION, EMPTY_DISPLAY_TYPES, SharedOptions
from .solve import merge, solve

_POLL_MODES = {"OBJECT", "EDIT_MESH"}


def _skipped_text(skipped, bad):
    parts = [f"{count} {reason}" for reason, count in sorted(skipped.items())]
    parts += [f"cone {text}" for text in bad]
    return "; skipped " + ", ".join(parts) if parts else ""


def _plural(n, word):
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _ratio_text(ratio):
    """A deviation / tolerance ratio to two places, rounded away from 1: a mesh cone's hits
    mid-facet come within a hair of their tolerance (its facet gap), and 0.9993 read as "1.00",
    at the limit, when it is within it; a failing 1.001 must not read "1.00" either."""
    hundredths = math.floor(ratio * 100 + 1e-9) if ratio <= 1 else math.ceil(ratio * 100 - 1e-9)
    return f"{hundredths / 100:.2f}"


# How many of the selected meshes the no-cone error says why they are not cones.
_NOT_CONES_SHOWN = 3


def _not_cones(others, depsgraph):
    """'name: not a cone (reason)' for the first selected meshes (a mesh the user meant as a
    cone, bevelled, deformed, a cylinder, is taken for a line source without a word), and the
    count of collection instances."""
    meshes = [obj for obj in others if obj.type == "MESH"]
    texts = []
    for obj in meshes[:_NOT_CONES_SHOWN]:
        try:
            read_cone(obj, depsgraph)
        except NotACone as exc:
            texts.append(f"{obj.name_full}: not a cone ({exc})")
    if len(meshes) > _NOT_CONES_SHOWN:
        texts.append(f"{len(meshes) - _NOT_CONES_SHOWN} more meshes")
    # A cone inside an instanced collection is not read either, nor one that particles or
    # Geometry Nodes place.
    instances = sum(map(is_collection_instance, others))
    if instances:
        texts.append(f"{instances} {INSTANCES_SKIPPED}")
    texts += [f"{count} {reason}" for reason, count in _instanced(others, depsgraph).items()]
    return texts


# What the objects that selected ones place as instances are counted as.
INSTANCED_SKIPPED = ("instanced objects (placed by particles, Geometry Nodes or instancing; "
                     "not read)")


def _instanced(objects, depsgraph):
    """Skip count of the objects that these place as instances (particle systems, Geometry
    Nodes, vertex or face instancing): the edges read are the instancer's own, so a scatter of
    cones or of line meshes was dropped without a word. Collection instances are counted apart
    (INSTANCES_SKIPPED). The depsgraph's instances are walked only when one of the objects
    can make any: a big scene's scatter has millions."""
    makers = {obj.name_full for obj in objects
              if len(obj.particle_systems) or obj.instance_type in {"VERTS", "FACES"}
              or any(modifier.type == "NODES" for modifier in obj.modifiers)}
    count = sum(placed_by(depsgraph, makers).values()) if makers else 0
    return Counter({INSTANCED_SKIPPED: count}) if count else Counter()


def _record_global_undo(context):
    """In edit mode, make the undo step of the running operator restore objects too.

    With a mesh in edit mode, the undo step Blender pushes after an operator is an edit-mesh
    step: it holds the meshes in edit mode, not the objects this add-on makes or changes
    through bpy.data. Blender first writes a global (memfile) step of the whole file,
    "MemFile Internal (pre)", but only when data-blocks were added to or removed from the file
    since the last global step (Main.is_memfile_undo_written, which adding or deleting an ID
    clears; WITH_GLOBAL_UNDO_ENSURE_UPDATED in Blender's undo_system). Refilling the existing
    markers in place, or changing the cone override, adds and removes none, and a Ctrl+Z then
    left the markers where that run put them. Adding and deleting one throwaway data-block
    changes nothing in the file and makes Blender write that global step every time, so one
    Ctrl+Z restores markers, meshes and mode together. (Leaving edit mode for the change and
    entering it again does not help: the step's type follows the mode the operator ends in.)
    """
    if context.mode == "EDIT_MESH":
        bpy.data.texts.remove(bpy.data.texts.new(".cone_hits_undo"))


class OBJECT_OT_cone_intersect(SharedOptions, bpy.types.Operator):
    """Mark where the selected edges and empties meet the selected cones"""

    bl_idname = "object.cone_intersect"
    bl_label = "Cone Intersect"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 - read by Blender, never mutated

    display_type: EnumProperty(
        name="Empty Display", description="How empty markers are drawn",
        items=EMPTY_DISPLAY_TYPES, default="PLAIN_AXES",
    )
    display_size: FloatProperty(
        name="Empty Size", description="Display size of empty markers", default=0.05,
        min=1e-4, soft_max=1.0, subtype="DISTANCE", unit="LENGTH",
    )
    evaluated: BoolProperty(
        name="Use Modifiers",
        description="Object mode: take edges from the mesh with its modifiers applied",
        default=True,
    )

    @classmethod
    def poll(cls, context):
        return context.mode in _POLL_MODES

    def execute(self, context):
        depsgraph = context.evaluated_depsgraph_get()
        sources = selection_sources(context)
        cones, bad, others = split_selection(sources, depsgraph)
        if not cones:
            # Before read_lines(): in edit mode it writes the edit meshes to obj.data.
            why = ("; ".join(bad + _not_cones(others, depsgraph)) if sources
                   else "nothing is selected")
            why = f" ({why})" if why else ""
            self.report({"ERROR"}, f"No usable cone among the selected objects{why}")
            return {"CANCELLED"}
        batches, skipped = read_lines(
            others, depsgraph, edge_mode=self.edge_mode, empty_mode=self.empty_mode,
            empty_axis=self.empty_axis, evaluated=self.evaluated,
        )
        skipped = Counter(skipped) + not_lines(others) + _instanced(others, depsgraph)
        if not batches:
            # In edit mode only the selected edges of the edited meshes are lines.
            hint = ("select edges of the meshes in Edit Mode" if context.mode == "EDIT_MESH"
                    else "select meshes with edges")
            if not others:
                # Two mesh cones alone: their edges are cones' edges, which are no lines.
                hint = f"every selected object is a cone: {hint}"
            self.report({"ERROR"}, f"No line among the selected objects ({hint}, or empties)"
                        f"{_skipped_text(skipped, bad)}")
            return {"CANCELLED"}
        table = merge(solve(cones, batches), self.merge_distance)
        collection = markers.ensure_collection(context.scene, markers.collection_name(
            self.collection))
        if self.replace:
            # First: they hold the names the new markers take.
            markers.remove(markers.strays(context.scene))
        if self.marker_type == "VERTICES":
            if self.replace:
                markers.clear(collection)
            if len(table):
                markers.add_vertices(table, cones, batches, collection)
        else:
            old = [o for o in markers.tagged(collection) if o.type == "EMPTY"]
            made = markers.add_empties(table, cones, batches, collection, self.display_type,
                                       self.display_size, old if self.replace else ())
            if self.replace:
                markers.clear(collection, keep=made)
        text = (f"{_plural(len(table), 'hit')} from {_plural(table.lines, 'line')} on "
                f"{_plural(len(cones), 'cone')}{_skipped_text(skipped, bad)}")
        # Markers made where they cannot be seen look like a run that did nothing.
        unseen = markers.unseen_reason(collection, context.view_layer) if len(table) else None
        if unseen:
            text += f"; the markers' collection {collection.name} is {unseen}"
        self.report({"WARNING"} if skipped or bad or unseen else {"INFO"}, text)
        _record_global_undo(context)
        return {"FINISHED"}


class OBJECT_OT_cone_hits_clear(bpy.types.Operator):
    """Remove the markers Cone Intersect made in the collection, and those whose collection was \
deleted"""

    bl_idname = "object.cone_hits_clear"
    bl_label = "Clear Cone Markers"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 - read by Blender, never mutated

    collection: StringProperty(
        name="Collection",
        description=f"Collection of the markers (empty: {DEFAULT_COLLECTION})",
        default=DEFAULT_COLLECTION,
    )

    @classmethod
    def poll(cls, context):
        return context.mode in _POLL_MODES

    def execute(self, context):
        collection = markers.scene_collection(context.scene, markers.collection_name(
            self.collection))
        removed = markers.remove(markers.strays(context.scene))
        if collection is not None:
            removed += markers.clear(collection)
        self.report({"INFO"}, f"Removed {_plural(removed, 'marker')}")
        _record_global_undo(context)
        return {"FINISHED"}


class OBJECT_OT_cone_hits_mark(bpy.types.Operator):
    """Fill the active object's cone override from the cone the add-on sees in it now (the fit \
of a mesh cone, a spot's or a cone empty's cone) and turn the override on, to edit it below"""

    bl_idname = "object.cone_hits_mark"
    bl_label = "Mark as Cone"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 - read by Blender, never mutated

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.library is None

    def execute(self, context):
        obj = context.active_object
        # (Reading Object.cone_hits creates the group: a refusal takes back one it made.)
        had_settings = obj.is_property_set("cone_hits")
        settings = obj.cone_hits
        was_marked, settings.is_cone = settings.is_cone, False

        def cancel():
            settings.is_cone = was_marked
            if not had_settings:
                obj.property_unset("cone_hits")
            return {"CANCELLED"}

        try:
            # The settings are local: a transform that makes the cone unusable now (scaled to
            # zero) refused it as "not a cone".
            found = read_cone(obj, context.evaluated_depsgraph_get(), local=True)
        except NotACone as exc:
            # Marked, the object is a cone everywhere else (the panel says so): what failed is
            # only reading one from its geometry.
            self.report({"ERROR"}, f"{obj.name} is not a cone ({exc})" if not was_marked else
                        f"{obj.name} holds no cone to mark from ({exc}); its marked cone is kept")
            return cancel()
        cone = found.cone
        # The settings' half-angle has limits (a field to type in), and the fit of a needle
        # cone is finer than its minimum: it was stored clamped, 10 times as wide as the mesh,
        # with a report of the mesh's angle.
        limits = settings.bl_rna.properties["angle"]
        if not limits.hard_min <= cone.angle <= limits.hard_max:
            units = found.units
            self.report({"ERROR"}, f"{obj.name}'s half-angle {angle_text(cone.angle, units)} is "
                        "outside what a marked cone holds "
                        f"({angle_text(limits.hard_min, units)} to "
                        f"{angle_text(limits.hard_max, units)}); "
                        + ("its marked cone is kept" if was_marked else "nothing was marked"))
            return cancel()
        settings.apex = cone.vertex
        settings.axis = cone.axis
        settings.angle = cone.angle
        settings.h_min = cone.h_min
        settings.height = cone.height if math.isfinite(cone.height) else 0.0
        settings.capped = cone.capped
        settings.is_cone = True
        self.report({"INFO"}, f"{obj.name} marked as {found.summary}")
        _record_global_undo(context)
        return {"FINISHED"}


class OBJECT_OT_cone_hits_verify(bpy.types.Operator):
    """Compare the analytic hits of the selection with Blender's mesh raycast"""

    bl_idname = "object.cone_hits_verify"
    bl_label = "Verify with Raycast"

    @classmethod
    def poll(cls, context):
        return context.mode in _POLL_MODES

    def execute(self, context):
        from . import raycast

        settings = context.scene.cone_hits
        results = raycast.verify(
            context, edge_mode=settings.edge_mode, empty_mode=settings.empty_mode,
            empty_axis=settings.empty_axis,
        )
        if not results:
            self.report({"ERROR"}, "Nothing to verify: select cones and lines")
            return {"CANCELLED"}
        failed = [r for r in results if not r.ok]
        matched = sum(r.matched for r in results)
        grazing = sum(r.grazing for r in results)
        worst = max(r.worst_ratio for r in results)
        # (A grazing line's hits are compared with nothing: "3 hits match ..., 1 grazing" beside
        # 5 markers read as two hits missing.)
        text = (f"{matched} hits match the raycast on {_plural(len(results), 'pair')} "
                f"(worst deviation {_ratio_text(worst)} of tolerance"
                + (f"; {_plural(grazing, 'grazing line')} not compared)" if grazing else ")"))
        if failed:
            names = ", ".join(f"{r.cone} x {r.source}" for r in failed)
            self.report({"WARNING"}, f"Raycast disagrees on {names}; {text}")
        else:
            self.report({"INFO"}, f"Raycast agrees: {text}")
        return {"FINISHED"}


def _menu(self, context):
    self.layout.separator()
    self.layout.operator(OBJECT_OT_cone_intersect.bl_idname, icon="MESH_CONE")


_CLASSES = (
    OBJECT_OT_cone_intersect,
    OBJECT_OT_cone_hits_clear,
    OBJECT_OT_cone_hits_mark,
    OBJECT_OT_cone_hits_verify,
)
_MENUS = ("VIEW3D_MT_object", "VIEW3D_MT_edit_mesh_edges")


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    for menu in _MENUS:
        getattr(bpy.types, menu).append(_menu)


def unregister():
    for menu in reversed(_MENUS):
        getattr(bpy.types, menu).remove(_menu)
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)

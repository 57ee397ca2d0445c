"""Registration, the sidebar panel's wiring and its status line (the drawing itself needs a
window: the UI test does that)."""

import math

import pytest

bpy = pytest.importorskip("bpy")

import addon  # noqa: E402
from addon.lines import MARKER_TAG  # noqa: E402
from addon.panel import VIEW3D_PT_cone_hits, status_lines, status_text  # noqa: E402
from tests import scenes  # noqa: E402

OPERATORS = ("cone_intersect", "cone_hits_clear", "cone_hits_mark", "cone_hits_verify")


def registered_operators():
    found = []
    for name in OPERATORS:
        try:
            getattr(bpy.ops.object, name).get_rna_type()
            found.append(name)
        except KeyError:
            pass
    return found


def test_register_unregister_register_leaves_everything_registered_once():
    addon.register()
    assert registered_operators() == list(OPERATORS)
    assert hasattr(bpy.types.Object, "cone_hits") and hasattr(bpy.types.Scene, "cone_hits")
    addon.unregister()
    assert registered_operators() == []
    assert not hasattr(bpy.types.Object, "cone_hits")
    addon.register()
    assert registered_operators() == list(OPERATORS)
    assert bpy.types.VIEW3D_PT_cone_hits.bl_category == "Cone Hits"
    addon.unregister()


@pytest.fixture()
def scene():
    with scenes.add_on_registered():
        yield scenes.reset()


def test_panel_lives_in_the_3d_view_sidebar_tab():
    assert (VIEW3D_PT_cone_hits.bl_space_type, VIEW3D_PT_cone_hits.bl_region_type) == (
        "VIEW_3D", "UI")
    assert VIEW3D_PT_cone_hits.bl_category == "Cone Hits"


def test_panel_options_default_to_the_operators(scene):
    settings = scene.cone_hits
    op = bpy.ops.object.cone_intersect.get_rna_type().properties
    for name in ("edge_mode", "empty_mode", "empty_axis", "marker_type", "collection",
                 "replace", "merge_distance"):
        assert getattr(settings, name) == op[name].default, name


def test_status_line_says_what_the_add_on_sees(scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cone = scenes.add_cone()
    spot = scenes.add_spot(spot_size=math.radians(40))
    flat = scenes.add_spot("Flat", spot_size=math.pi)
    bpy.ops.mesh.primitive_uv_sphere_add()
    sphere = bpy.context.active_object
    assert status_text(cone, depsgraph) == (
        "mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed")
    assert status_text(spot, depsgraph) == "spot cone: half-angle 20°, infinite"
    assert status_text(flat, depsgraph).startswith("not a cone (not an acute cone")
    assert status_text(sphere, depsgraph).startswith("not a cone (")
    assert status_text(None) == "no active object"


def test_status_line_never_raises_on_any_object_type(scene):
    camera = scenes.link(bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera")))
    curve = scenes.link(bpy.data.objects.new("Curve", bpy.data.curves.new("Curve", "CURVE")))
    empty_mesh = scenes.link(bpy.data.objects.new("Void", bpy.data.meshes.new("Void")))
    for obj in (camera, curve, empty_mesh):
        assert status_text(obj, bpy.context.evaluated_depsgraph_get()).startswith("not a cone (")


def test_operators_poll_in_object_and_edit_mode_only(scene):
    cone = scenes.add_cone()
    scenes.select(cone)
    assert bpy.ops.object.cone_intersect.poll()
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.object.cone_intersect.poll() and bpy.ops.object.cone_hits_clear.poll()
    bpy.ops.object.mode_set(mode="SCULPT")
    assert not bpy.ops.object.cone_intersect.poll()
    bpy.ops.object.mode_set(mode="OBJECT")


def test_status_is_drawn_as_short_labels_one_per_part():
    assert status_lines("mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed", 22) == [
        "mesh cone: 32 sides", "half-angle 26.57°", "height 2 m", "closed"]
    # A part too long for the width loses its "kind:" prefix to a line of its own first.
    assert status_lines("spot cone: half-angle 22.92°, infinite", 22) == [
        "spot cone:", "half-angle 22.92°", "infinite"]
    assert status_lines("spot cone: half-angle 22.92°, infinite", 40) == [
        "spot cone: half-angle 22.92°", "infinite"]
    reason = "not a cone (vertices are not on one or two rings around an axis)"
    lines = status_lines(reason, 22)
    assert len(lines) > 1 and all(len(line) <= 22 for line in lines)
    assert " ".join(lines) == reason
    assert status_lines("no active object", 22) == ["no active object"]
    assert status_lines("a-very-long-single-word-reason", 12) == ["a-very-long-single-word-reason"]


def test_status_of_a_marker_names_its_hit_and_leaves_it_a_marker(scene):
    # Reading a marker's cone settings would replace its tag before Blender 5.0 (one custom
    # property name for both): the panel must not, or the marker stops being one.
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    marker = min(scenes.markers(), key=lambda m: m.location.x)
    text = status_text(marker, bpy.context.evaluated_depsgraph_get())
    assert text == "Cone Hits marker: cone Cone, source Edges, index 0, t 0.416667"
    assert marker in scenes.markers() and marker[MARKER_TAG] == 1
    bpy.ops.object.cone_intersect(marker_type="VERTICES")
    (points,) = scenes.markers()
    assert status_text(points) == "Cone Hits markers: 2 hits as vertices"
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"} and scenes.markers() == []

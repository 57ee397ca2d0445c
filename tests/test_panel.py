"""Registration, the sidebar panel's wiring and its status line (the drawing itself needs a
window: the UI test does that)."""

import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import addon  # noqa: E402
from addon.cones import BadCone, Units, angle_text, length_text, read_cone  # noqa: E402
from addon.lines import MARKER_TAG  # noqa: E402
from addon.panel import VIEW3D_PT_cone_hits, status_lines, status_text  # noqa: E402
from tests import scenes  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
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


# The README's way to use the add-on from a script in a checkout; the script then just ends.
REGISTER_AND_END = """
import bpy
import addon
addon.register()
bpy.ops.mesh.primitive_cone_add()
print("registered")
"""


@pytest.mark.skipif(bool(bpy.app.binary_path), reason="a Blender binary unregisters add-ons "
                    "itself at exit; this is the bpy module's exit")
@pytest.mark.parametrize("then", ["", "addon.unregister()\n"], ids=["left", "unregistered"])
def test_a_script_that_registers_the_add_on_ends_cleanly(then, tmp_path):
    """bpy 4.2 crashed and 4.5 hung forever at exit while the add-on was still registered;
    also (missed at first) where the add-on is imported as a package of another name (the
    legacy zip's folder on sys.path), and where unregister() runs twice."""
    (tmp_path / "cone_hits").symlink_to(ROOT, target_is_directory=True)
    as_package = REGISTER_AND_END.replace("import addon\naddon.register()",
                                          "import cone_hits as addon\naddon.register()")
    for script, cwd in ((REGISTER_AND_END, ROOT), (as_package, tmp_path),
                        (REGISTER_AND_END + "addon.unregister()\n", ROOT)):
        proc = subprocess.run([sys.executable, "-c", script + then], cwd=cwd,
                              capture_output=True, text=True, timeout=60,
                              stdin=subprocess.DEVNULL)
        assert (proc.returncode, proc.stdout.splitlines()[-1:]) == (0, ["registered"]), (
            script, proc.stderr)
        assert "Traceback" not in proc.stderr, proc.stderr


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


def test_status_line_says_what_a_scaled_cone_is_in_the_world(scene):
    # The summary's numbers are local (those of the cone settings): a cone scaled by 3 read
    # "height 2 m" beside Dimensions of 6 m, with nothing to say so.
    def status(obj):
        bpy.context.view_layer.update()
        return status_text(obj, bpy.context.evaluated_depsgraph_get())

    local = "mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed"
    turned = scenes.add_cone("Turned", rotation=(0.3, -1.1, 2.0), location=(5, 6, 7))
    assert status(turned) == local
    assert status(scenes.add_cone("Big", scale=(3, 3, 3))) == local + ", world height 6 m"
    # Along the axis only (local z): the half-angle changes too, atan(1 / 4).
    assert status(scenes.add_cone("Tall", scale=(1, 1, 2))) == (
        local + ", world half-angle 14.04°, world height 4 m")
    # Across it, unevenly: no circular cone in the world (one parent's shear does the same).
    assert status(scenes.add_cone("Wide", scale=(2, 1, 1))) == (
        local + ", elliptic in the world (sheared or scaled unevenly)")
    parent = scenes.add_empty("Parent", scale=(1, 1, 3))
    sheared = scenes.add_cone("Sheared", rotation=(0.0, 0.5, 0.0))
    sheared.parent = parent
    assert status(sheared).endswith(", elliptic in the world (sheared or scaled unevenly)")
    # A shear across the axis is no circle however tall the cone is stretched (it compared
    # with the stretch and passed).
    stretched = scenes.add_cone("Stretched", scale=(1, 1, 1e6))
    stretched.parent = scenes.add_empty("Skew", rotation=(0.0, 0.0, math.pi / 4),
                                        scale=(1, 2, 1))
    assert status(stretched).endswith(", elliptic in the world (sheared or scaled unevenly)")
    frustum = scenes.add_cone("Frustum", radius2=0.5, scale=(2, 2, 2))
    assert status(frustum).endswith(
        "heights 2 m to 4 m from the apex, closed, world heights 4 m to 8 m from the apex")
    spot = scenes.add_spot(spot_size=math.radians(40))
    spot.scale = (1.0, 1.0, 0.5)
    assert status(spot) == "spot cone: half-angle 20°, infinite, world half-angle 36.05°"


def test_status_line_of_a_cone_scaled_to_zero_says_it_is_a_cone_unusable_in_the_world(scene):
    # It read "not a cone (zero or singular scale)" beside a mesh that plainly is one (and one
    # an animation scales up from zero is a cone at every other frame).
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cone = scenes.add_cone(scale=(0, 0, 0))
    spot = scenes.add_spot(spot_size=math.radians(40))
    spot.scale = (1, 0, 1)
    flat = scenes.add_spot("Flat", spot_size=math.pi)
    flat.scale = (0, 0, 0)
    bpy.context.view_layer.update()
    assert status_text(cone, depsgraph) == ("mesh cone: 32 sides, half-angle 26.57°, height 2 m, "
                                            "closed, unusable in the world (zero or singular "
                                            "scale)")
    assert status_text(spot, depsgraph) == (
        "spot cone: half-angle 20°, infinite, unusable in the world (zero or singular scale)")
    # No cone at any scale: what it is not comes first.
    assert status_text(flat, depsgraph).startswith("not a cone (not an acute cone")


# (system, unit scale, length unit, separate units) -> a cone scaled by 3's height and world
# height as Blender's own length fields show them.
UNIT_SETTINGS = {
    ("METRIC", 0.01, "CENTIMETERS", False): ("2 cm", "6 cm"),
    ("METRIC", 0.01, "METERS", False): ("0.02 m", "0.06 m"),
    ("METRIC", 0.01, "ADAPTIVE", False): ("2 cm", "6 cm"),
    ("METRIC", 1000.0, "KILOMETERS", False): ("2 km", "6 km"),
    ("IMPERIAL", 1.0, "FEET", False): ("6.562'", "19.69'"),
    ("IMPERIAL", 1.0, "INCHES", False): ('78.74"', '236.2"'),
    ("IMPERIAL", 1.0, "FEET", True): ("6' 6.74\"", "19' 8.2\""),
    ("NONE", 0.01, "ADAPTIVE", False): ("2", "6"),
}


@pytest.mark.parametrize(("units", "lengths"), UNIT_SETTINGS.items(), ids=str)
def test_status_line_gives_lengths_in_the_scenes_units(scene, units, lengths):
    # In metres whatever the scene: a scene in centimetres (Unit Scale 0.01) read "height 2 m"
    # beside Dimensions of 2 cm, and so did Mark as Cone's report.
    settings = bpy.context.scene.unit_settings
    settings.system, settings.scale_length = units[:2]
    settings.length_unit, settings.use_separate = units[2:]
    cone = scenes.add_cone(scale=(3, 3, 3))
    height, world = lengths
    want = f"mesh cone: 32 sides, half-angle 26.57°, height {height}, closed"
    assert status_text(cone, bpy.context.evaluated_depsgraph_get()) == (
        f"{want}, world height {world}")
    scenes.select(cone)
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"}
    assert status_text(cone, bpy.context.evaluated_depsgraph_get()).startswith(
        f"marked cone: half-angle 26.57°, height {height}, closed")


def test_status_and_reports_give_angles_in_radians_in_a_scene_set_to_them(scene):
    # Degrees whatever the scene: Blender's own fields showed the half-angle as 0.4636.
    bpy.context.scene.unit_settings.system_rotation = "RADIANS"
    cone = scenes.add_cone(scale=(3, 3, 1))
    assert status_text(cone, bpy.context.evaluated_depsgraph_get()) == (
        "mesh cone: 32 sides, half-angle 0.4636 rad, height 2 m, closed, "
        "world half-angle 0.9828 rad")
    flat = scenes.add_spot(spot_size=math.pi)
    with pytest.raises(BadCone, match=r"not an acute cone \(spot size 3.142 rad\)"):
        read_cone(flat, bpy.context.evaluated_depsgraph_get())
    needle = scenes.add_cone("Needle", radius1=1e-4, depth=1000.0)
    scenes.select(needle)
    with pytest.raises(RuntimeError, match=r"half-angle 1e-07 rad is outside what a marked cone "
                                           r"holds \(1e-06 rad to 1.570795 rad\)"):
        bpy.ops.object.cone_hits_mark()


@pytest.mark.parametrize(("angle", "text"), [
    (math.atan(0.5), "0.4636 rad"), (-0.0, "0 rad"), (1e-9, "1e-09 rad"),
    (math.pi / 2 - 1e-6, "1.570795 rad"), (math.pi / 2 - 1e-12, "1.570796326794 rad"),
    (-(math.pi - 1e-5), "-3.14158 rad"), (math.pi / 2, "1.571 rad"),
    (3.1415927410125732, "3.142 rad")])
def test_angles_in_radians_never_read_as_a_right_or_straight_angle_they_are_not(angle, text):
    assert angle_text(angle, Units(rotation="RADIANS")) == text


@pytest.mark.parametrize(("value", "text"), [
    (2.0, "2 m"), (0.12345, "0.1235 m"), (1e4, "10000 m"), (12345.678, "12346 m"),
    (-98765.4, "-98765 m"), (1.5e-5, "1.5e-05 m"), (2e9, "2e+09 m"), (9999.7, "10000 m"),
    (-9999.7, "-10000 m")])
def test_lengths_are_written_without_an_exponent_where_a_field_has_the_digits(value, text):
    # A cone 10 km tall read "height 1e+04 m", which no field of Blender's writes.
    assert length_text(value) == text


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


class _NoCopy:
    """obj as read_cone() sees it, but refusing to_mesh(): the status must count vertices first."""

    def __init__(self, obj):
        self._obj = obj

    def __getattr__(self, name):
        return getattr(self._obj, name)

    def get(self, *args):
        return self._obj.get(*args)

    def evaluated_get(self, depsgraph):
        return _NoCopy(self._obj.evaluated_get(depsgraph))

    def to_mesh(self, *args, **kwargs):
        raise AssertionError("to_mesh() copied the mesh")


def big_mesh(n=140_000):
    mesh = bpy.data.meshes.new("Big")
    mesh.vertices.add(n)
    mesh.vertices.foreach_set("co", np.random.default_rng(0).normal(size=3 * n).astype(np.float32))
    mesh.edges.add(n // 2)
    mesh.edges.foreach_set("vertices", np.arange(n, dtype=np.int32))
    mesh.update()
    return scenes.link(bpy.data.objects.new("Big", mesh))


@pytest.mark.parametrize("mode", ["modifier", "edit"])
def test_status_of_a_big_mesh_counts_its_vertices_without_copying_it(scene, mode):
    obj = big_mesh()
    scenes.select(obj)
    if mode == "modifier":
        obj.modifiers.new("Lift", "DISPLACE")
    else:
        bpy.ops.object.mode_set(mode="EDIT")
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        assert status_text(_NoCopy(obj), depsgraph) == "not a cone (too many vertices for a cone)"
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_status_of_cones_in_edit_mode_and_with_modifiers_is_unchanged(scene):
    cone = scenes.add_cone()
    scenes.select(cone)
    want = "mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed"
    assert status_text(_NoCopy(cone), bpy.context.evaluated_depsgraph_get()) == want
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert status_text(cone, bpy.context.evaluated_depsgraph_get()) == want
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    cone.modifiers.new("Lift", "DISPLACE").direction = "Z"
    assert status_text(cone, bpy.context.evaluated_depsgraph_get()) == want


class _Recorder:
    """A stand-in layout that records what the panel draws."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        if name in ("column", "row", "box"):
            return lambda *args, **kwargs: _Recorder(self.log)
        if name == "operator":
            def operator(idname, **kwargs):
                self.log.append((idname, kwargs.get("text")))
                return type("Properties", (), {})()
            return operator
        return lambda *args, **kwargs: None


def test_panel_buttons_are_labelled_as_the_issue_names_them(scene):
    log = []
    cone = scenes.add_cone()
    scenes.select(cone)
    VIEW3D_PT_cone_hits.draw(type("Panel", (), {"layout": _Recorder(log)})(), bpy.context)
    labels = dict(log)
    assert labels["object.cone_intersect"] == "Intersect"
    assert labels["object.cone_hits_clear"] == "Clear Markers"
    assert labels["object.cone_hits_verify"] == "Verify"
    assert bpy.ops.object.cone_intersect.get_rna_type().name == "Cone Intersect"


def test_scene_settings_match_the_operators_options(scene):
    settings = bpy.types.Scene.bl_rna.properties["cone_hits"].fixed_type.properties
    op = bpy.ops.object.cone_intersect.get_rna_type().properties
    for name in ("edge_mode", "empty_mode", "empty_axis", "marker_type", "collection",
                 "replace", "merge_distance"):
        mine, theirs = settings[name], op[name]
        assert mine.description and mine.description == theirs.description, name
        assert (mine.name, mine.subtype, getattr(mine, "unit", None)) == (
            theirs.name, theirs.subtype, getattr(theirs, "unit", None)), name
    merge = settings["merge_distance"]
    assert (merge.unit, merge.hard_min, merge.soft_max) == ("LENGTH", 0.0, 1.0)

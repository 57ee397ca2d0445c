"""read_cone on real Blender objects: mesh cones from Add › Mesh › Cone in every pose, spot
lights, cone empties and marked objects, and the objects that are not (usable) cones."""

import itertools
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon.cones import BadCone, NotACone, degrees_text, read_cone  # noqa: E402
from tests import scenes  # noqa: E402

pytestmark = pytest.mark.usefixtures("scene")  # registered add-on, fresh scene: conftest.py


def depsgraph():
    return bpy.context.evaluated_depsgraph_get()


def world_surface_check(found, obj, r1, r2, depth):
    """The object's own ring vertices (world) lie on the world image of the found cone."""
    m = found.matrix_world
    inverse = np.linalg.inv(m)
    co = np.array([v.co[:] for v in obj.data.vertices]) @ m[:3, :3].T + m[:3, 3]
    local = co @ inverse[:3, :3].T + inverse[:3, 3]
    rel = local - found.cone.vertex
    h = rel @ found.cone.axis
    rho = np.linalg.norm(rel - np.outer(h, found.cone.axis), axis=1)
    ring = rho > 1e-6
    np.testing.assert_allclose(rho[ring], h[ring] * found.cone.slope, atol=1e-5)


MESH_CASES = list(itertools.product(
    (3, 8, 32, 256), ((1.0, 0.0), (0.0, 0.8), (1.5, 0.5)), (0.5, 2.0),
    ("NGON", "TRIFAN", "NOTHING")))


@pytest.mark.parametrize(("vertices", "radii", "depth", "fill"), MESH_CASES, ids=str)
def test_add_cone_output_is_a_mesh_cone_with_its_parameters(vertices, radii, depth, fill):
    r1, r2 = radii
    obj = scenes.add_cone(vertices=vertices, radius1=r1, radius2=r2, depth=depth, fill=fill)
    found = read_cone(obj, depsgraph())
    assert (found.source, found.sides, found.cone.capped) == ("MESH", vertices, fill != "NOTHING")
    assert found.cone.angle == pytest.approx(math.atan2(abs(r1 - r2), depth), rel=1e-6)
    assert found.radius == pytest.approx(max(r1, r2), rel=1e-6)
    world_surface_check(found, obj, r1, r2, depth)


POSES = {
    "moved": {"location": (4, -3, 2)},
    "rotated": {"rotation": (0.7, -0.4, 2.0)},
    "non-uniform scale": {"scale": (1, 3, 0.5), "rotation": (0.3, 0.2, 0.1)},
    "applied": {"location": (4, -3, 2), "rotation": (0.7, -0.4, 2.0), "scale": (2, 2, 2),
                "apply": True},
}


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("radii", [(1.0, 0.0), (1.0, 0.4)], ids=["cone", "frustum"])
def test_posed_mesh_cone_keeps_its_local_cone_and_matrix(pose, radii):
    obj = scenes.add_cone(radius1=radii[0], radius2=radii[1], **POSES[pose])
    found = read_cone(obj, depsgraph())
    np.testing.assert_allclose(found.matrix_world, np.array(obj.matrix_world), atol=1e-12)
    scale = 2.0 if pose == "applied" else 1.0
    assert found.cone.angle == pytest.approx(math.atan2(radii[0] - radii[1], 2.0), rel=1e-6)
    assert found.radius == pytest.approx(scale * radii[0], rel=1e-6)
    world_surface_check(found, obj, *radii, 2.0)


def test_parented_cone_uses_the_full_world_matrix():
    rig = scenes.add_empty("Rig", location=(1, 2, 3), rotation=(0.2, 0.4, 0.6), scale=(2, 1, 1))
    obj = scenes.add_cone(location=(0.5, 0, 0))
    obj.parent = rig
    bpy.context.view_layer.update()
    found = read_cone(obj, depsgraph())
    np.testing.assert_allclose(found.matrix_world, np.array(obj.matrix_world), atol=1e-12)
    assert not np.allclose(found.matrix_world, np.array(obj.matrix_basis))


def test_default_cone_summary_is_the_panel_text():
    found = read_cone(scenes.add_cone(), depsgraph())
    assert found.summary == "mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed"
    frustum = read_cone(scenes.add_cone("F", radius2=0.5, fill="NOTHING"), depsgraph())
    assert frustum.summary.startswith("mesh frustum: 32 sides, half-angle ")
    assert frustum.summary.endswith(", open")


def test_mesh_cone_in_edit_mode_is_read_from_its_edit_mesh():
    obj = scenes.add_cone()
    scenes.select(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.transform.resize(value=(1, 1, 2))  # edit-mode change, not yet in obj.data
    for graph in (depsgraph(), None):  # the evaluated edit mesh, or bmesh without a depsgraph
        assert read_cone(obj, graph).cone.height == pytest.approx(4.0, rel=1e-6)
    bpy.ops.object.mode_set(mode="OBJECT")


def test_spot_light_is_an_infinite_cone_along_minus_z():
    spot = scenes.add_spot(spot_size=math.radians(40), location=(1, 2, 3), rotation=(0.5, 0, 0))
    found = read_cone(spot, depsgraph())
    assert found.source == "SPOT"
    np.testing.assert_allclose(found.cone.vertex, 0.0)
    np.testing.assert_allclose(found.cone.axis, (0, 0, -1))
    assert found.cone.angle == pytest.approx(math.radians(20))
    assert math.isinf(found.cone.height) and found.radius is None
    assert found.summary == "spot cone: half-angle 20°, infinite"


def test_spot_length_setting_makes_it_finite():
    spot = scenes.add_spot(spot_size=math.radians(40))
    spot.cone_hits.spot_length = 5.0
    found = read_cone(spot, depsgraph())
    assert found.cone.height == pytest.approx(5.0)
    assert found.radius == pytest.approx(5.0 * math.tan(math.radians(20)))


def _stated_degrees(text, before):
    """The angle in degrees that text states after `before`."""
    return float(text.split(before, 1)[1].split("°", 1)[0])


def test_angles_are_stated_never_as_a_round_0_90_or_180_they_are_not():
    # Rounded to two places, a needle cone read "half-angle 0°", a spot of 179.999° (a cone
    # still) "half-angle 90°", and a flat one of 179.9999° "spot size 180°".
    bpy.ops.mesh.primitive_cone_add(radius1=1e-3, depth=100.0)
    needle = read_cone(bpy.context.active_object, depsgraph())
    stated = _stated_degrees(needle.summary, "half-angle ")
    assert stated == pytest.approx(math.degrees(needle.cone.angle), rel=0.01) and stated > 0
    for size in (179.99, 179.999, 179.9999):
        spot = scenes.add_spot(spot_size=math.radians(size))
        try:
            stated = _stated_degrees(read_cone(spot, depsgraph()).summary, "half-angle ")
            assert stated == pytest.approx(spot.data.spot_size * 90 / math.pi, abs=1e-3)
            assert stated < 90.0
        except BadCone as exc:
            assert size == 179.9999
            stated = _stated_degrees(str(exc), "spot size ")
            assert stated == pytest.approx(math.degrees(spot.data.spot_size), abs=1e-4)
            assert stated < 180.0
    # Blender's 180°, whose 32-bit spot size is a hair over it, is no more than that.
    with pytest.raises(BadCone, match=r"\(spot size 180°\)$"):
        read_cone(scenes.add_spot("Flat", spot_size=math.pi), depsgraph())


@pytest.mark.parametrize(("angle", "text"), [
    (math.atan(0.5), "26.57°"), (0.0, "0°"), (1e-5, "0.00057°"), (-1e-5, "-0.00057°"),
    (math.pi / 2 - 1e-6, "89.9999°"), (-math.radians(30), "-30°"), (-0.0, "0°"),
    (-(math.pi / 2 - 1e-6), "-89.9999°")])
def test_degrees_text_keeps_the_digits_of_small_angles_of_either_sign(angle, text):
    # A negative hair of an angle (a rotation, were one ever stated) read "-°".
    assert degrees_text(angle) == text


def test_flat_spot_is_a_bad_cone():
    spot = scenes.add_spot(spot_size=math.pi)
    with pytest.raises(BadCone, match="not an acute cone"):
        read_cone(spot, depsgraph())


def test_cone_empty_has_its_apex_at_twice_the_size_on_y():
    empty = scenes.add_empty(display_type="CONE", size=1.5, rotation=(0.3, 0, 0))
    found = read_cone(empty, depsgraph())
    assert found.source == "EMPTY"
    np.testing.assert_allclose(found.cone.vertex, (0, 3.0, 0))
    np.testing.assert_allclose(found.cone.axis, (0, -1, 0))
    assert found.cone.angle == pytest.approx(math.atan(0.5))
    assert (found.cone.height, found.radius, found.cone.capped) == pytest.approx((3.0, 1.5, 1))


def test_marked_object_overrides_its_geometry():
    cube = bpy.data.objects.new("Imported", bpy.data.meshes.new("Imported"))
    scenes.link(cube)
    settings = cube.cone_hits
    settings.is_cone = True
    settings.apex, settings.axis, settings.angle = (0, 0, 1), (0, 0, -2), 0.3
    settings.height, settings.h_min, settings.capped = 2.0, 0.5, False
    found = read_cone(cube, depsgraph())
    assert found.source == "MARKED"
    np.testing.assert_allclose(found.cone.axis, (0, 0, -1))
    assert (found.cone.angle, found.cone.height, found.cone.h_min) == pytest.approx((0.3, 2, 0.5))
    assert not found.cone.capped


def test_mark_as_cone_operator_stores_the_fitted_cone():
    obj = scenes.add_cone(radius2=0.25, rotation=(0.4, 0.1, 0))
    scenes.select(obj)
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"}
    fitted = read_cone(obj, depsgraph())
    assert fitted.source == "MARKED"
    assert fitted.cone.angle == pytest.approx(math.atan2(0.75, 2.0), rel=1e-6)
    assert fitted.cone.h_min == pytest.approx(2 * 0.25 / 0.75, rel=1e-5)


def test_zero_scale_cone_is_a_bad_cone():
    for obj in (scenes.add_cone(scale=(1, 0, 1)), scenes.add_spot(), scenes.add_empty(
            display_type="CONE")):
        obj.scale = (1, 0, 1)
        bpy.context.view_layer.update()
        with pytest.raises(BadCone, match="singular"):
            read_cone(obj, depsgraph())


def test_a_cone_placed_at_nan_is_a_bad_cone_saying_so():
    # It read "zero or singular scale", which sent the user to a scale that was fine.
    obj = scenes.add_cone()
    obj.location.x = math.nan
    bpy.context.view_layer.update()
    with pytest.raises(BadCone, match=r"^non-finite transform$"):
        read_cone(obj, depsgraph())


@pytest.mark.parametrize(("builder", "reason"), [
    ("primitive_cube_add", "cylinder"), ("primitive_uv_sphere_add", "rings"),
    ("primitive_cylinder_add", "cylinder"), ("primitive_plane_add", "no apex"),
    ("primitive_monkey_add", "rings")])
def test_other_primitives_are_not_cones(builder, reason):
    getattr(bpy.ops.mesh, builder)()
    with pytest.raises(NotACone, match=reason) as info:
        read_cone(bpy.context.active_object, depsgraph())
    assert not isinstance(info.value, BadCone)


def test_cone_with_one_vertex_moved_or_squashed_when_applied_is_not_a_cone():
    moved = scenes.add_cone("Moved")
    moved.data.vertices[7].co.x += 2e-3
    squashed = scenes.add_cone("Squashed", scale=(1, 1.5, 1), apply=True)
    for obj in (moved, squashed):
        with pytest.raises(NotACone):
            read_cone(obj, depsgraph())


def test_cone_under_a_subdivision_modifier_is_not_a_cone_but_its_original_is():
    obj = scenes.add_cone()
    obj.modifiers.new("Subdivision", "SUBSURF")
    with pytest.raises(NotACone):
        read_cone(obj, depsgraph())
    assert read_cone(obj).source == "MESH"


def split_all_edges(obj):
    """Edge › Edge Split on every edge: each face gets its own copies of its vertices."""
    scenes.edit_mode(obj)
    bpy.ops.mesh.edge_split(type="EDGE")
    bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("fill", ["NGON", "TRIFAN", "NOTHING"])
@pytest.mark.parametrize("radii", [(1.0, 0.0), (0.4, 1.0)], ids=["cone", "frustum"])
def test_a_cone_with_split_edges_is_still_its_cone(fill, radii):
    # Edge Split (the modifier, for flat shading, or the operator) copies vertices bit for bit:
    # the same surface, but every ring read as "not a regular polygon" (each vertex twice).
    whole = scenes.add_cone("Whole", radius1=radii[0], radius2=radii[1], fill=fill)
    expected = read_cone(whole, depsgraph())
    split = scenes.add_cone("Split", radius1=radii[0], radius2=radii[1], fill=fill)
    split_all_edges(split)
    modified = scenes.add_cone("Modified", radius1=radii[0], radius2=radii[1], fill=fill)
    modified.modifiers.new("Edge Split", "EDGE_SPLIT").split_angle = 0.0
    bpy.context.view_layer.update()
    assert len(split.data.vertices) > len(whole.data.vertices)
    for obj in (split, modified):
        found = read_cone(obj, depsgraph())
        assert (found.source, found.sides, found.summary) == ("MESH", 32, expected.summary)
        np.testing.assert_allclose(found.cone.vertex, expected.cone.vertex, atol=1e-12)
        np.testing.assert_allclose(found.cone.axis, expected.cone.axis, atol=1e-12)
        assert found.cone.capped == (fill != "NOTHING")


@pytest.mark.parametrize("radius2", [0.0, 0.5])
def test_a_cone_with_a_side_edge_rotated_is_not_a_cone(radius2):
    # Edge › Rotate Edge keeps every vertex: the fit took the mesh for the cone its vertices
    # lie on, and marked hits where its turned faces cut the cone away.
    import bmesh

    cone = scenes.add_cone(vertices=8, radius2=radius2)
    mesh = bmesh.new()
    mesh.from_mesh(cone.data)
    bmesh.ops.triangulate(mesh, faces=[f for f in mesh.faces if len(f.verts) == 4])
    side = next(e for e in mesh.edges
                if abs(e.verts[0].co.z - e.verts[1].co.z) > 1.0 and len(e.link_faces) == 2
                and math.isclose(math.atan2(e.verts[0].co.y, e.verts[0].co.x),
                                 math.atan2(e.verts[1].co.y, e.verts[1].co.x), abs_tol=1e-6))
    bmesh.ops.rotate_edges(mesh, edges=[side])
    mesh.to_mesh(cone.data)
    mesh.free()
    cone.data.update()
    with pytest.raises(NotACone, match="side faces do not join every ring vertex"):
        read_cone(cone, bpy.context.evaluated_depsgraph_get())


def test_a_cone_with_a_loose_vertex_is_not_a_cone_and_says_so():
    # Like loose edges, a loose vertex is no part of a cone; the reason read "vertices are not
    # on one or two rings around an axis", which points nowhere near the stray vertex.
    obj = scenes.add_cone()
    obj.data.vertices.add(1)
    obj.data.vertices[-1].co = (0.3, 0.2, 0.1)
    obj.data.update()
    with pytest.raises(NotACone, match="loose vertices"):
        read_cone(obj, depsgraph())


def test_a_cone_doubled_on_itself_is_not_a_cone():
    # Duplicated in place (Shift+D, then cancelled): welded, every edge has four faces.
    obj = scenes.add_cone()
    scenes.edit_mode(obj)
    bpy.ops.mesh.duplicate()
    bpy.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(NotACone, match="non-manifold"):
        read_cone(obj, depsgraph())


def test_other_object_types_are_not_cones():
    light = scenes.link(bpy.data.objects.new("Point", bpy.data.lights.new("Point", "POINT")))
    with pytest.raises(NotACone, match="point light"):
        read_cone(light, depsgraph())
    with pytest.raises(NotACone, match="an empty"):
        read_cone(scenes.add_empty(), depsgraph())
    # Named as Blender's UI names them, not by their RNA type ("a font", "a meta").
    text = scenes.link(bpy.data.objects.new("Text", bpy.data.curves.new("Text", "FONT")))
    with pytest.raises(NotACone, match=r"^a text$"):
        read_cone(text, depsgraph())
    ball = scenes.link(bpy.data.objects.new("Ball", bpy.data.metaballs.new("Ball")))
    with pytest.raises(NotACone, match=r"^a metaball$"):
        read_cone(ball, depsgraph())
    bpy.ops.object.lightprobe_add()
    with pytest.raises(NotACone, match=r"^a light probe$"):  # not "a light_probe"
        read_cone(bpy.context.active_object, depsgraph())
    if hasattr(bpy.data, "pointclouds"):
        cloud = scenes.link(bpy.data.objects.new("Cloud", bpy.data.pointclouds.new("Cloud")))
        with pytest.raises(NotACone, match=r"^a point cloud$"):  # not "a pointcloud"
            read_cone(cloud, depsgraph())


def test_placeholders_of_a_missing_library_are_neither_cones_nor_lines(tmp_path):
    """Blender puts an empty at the origin for each object it could not load."""
    from addon.cones import split_selection

    library = tmp_path / "lib.blend"
    scenes.add_cone("Linked Cone")
    scenes.add_empty("Linked Pointer")
    scenes.save(library)
    scenes.reset()
    scenes.add_cone("Local Cone")
    scenes.link_objects(library, "Linked Cone", "Linked Pointer")
    scenes.save(tmp_path / "shot.blend")
    os.remove(library)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"), load_ui=False,
                             use_scripts=False)
    objects = list(bpy.context.view_layer.objects)
    assert len(objects) == 3 and sum(obj.type == "EMPTY" for obj in objects) == 2
    cones, bad, others = split_selection(objects, bpy.context.evaluated_depsgraph_get())
    assert ([c.obj_name for c in cones], bad, others) == (["Local Cone"], [], [])


def open_shot_linking(tmp_path, *names):
    """shot.blend, holding "Local Cone" and linking names from lib.blend (a cone "Linked Cone",
    empties "Linked Pointer" and "Kept Pointer"), opened; returns lib.blend's path."""
    library = tmp_path / "lib.blend"
    scenes.add_cone("Linked Cone")
    scenes.add_empty("Linked Pointer")
    scenes.add_empty("Kept Pointer", location=(0.1, 0, -3))
    scenes.save(library)
    scenes.reset()
    scenes.add_cone("Local Cone")
    scenes.link_objects(library, *names)
    scenes.save(tmp_path / "shot.blend")
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"), load_ui=False,
                             use_scripts=False)
    return library


def split_scene():
    from addon.cones import split_selection

    cones, bad, others = split_selection(list(bpy.context.view_layer.objects), depsgraph())
    return sorted(c.obj_name for c in cones), bad, sorted(o.name_full for o in others)


def test_objects_gone_from_a_library_that_still_exists_are_placeholders(tmp_path):
    # Blender 3.4 has no ID.is_missing, and the library file was there: the placeholders of the
    # objects it no longer holds were an empty at the origin, read as a line.
    library = open_shot_linking(tmp_path, "Linked Cone", "Linked Pointer", "Kept Pointer")
    bpy.ops.wm.open_mainfile(filepath=str(library))
    for name in ("Linked Cone", "Linked Pointer"):
        bpy.data.objects.remove(bpy.data.objects[name])
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"), load_ui=False,
                             use_scripts=False)
    assert len(bpy.context.view_layer.objects) == 4
    assert split_scene() == (["Local Cone"], [], ["Kept Pointer [lib.blend]"])


def test_linked_objects_read_before_their_library_went_are_still_cones_and_lines(tmp_path):
    # Whether an object is a placeholder is decided when Blender reads the file: on 3.4 a
    # library deleted (or changed) since then made its loaded objects count as missing.
    library = open_shot_linking(tmp_path, "Linked Cone", "Kept Pointer")
    os.remove(library)
    assert split_scene() == (["Linked Cone [lib.blend]", "Local Cone"], [],
                             ["Kept Pointer [lib.blend]"])

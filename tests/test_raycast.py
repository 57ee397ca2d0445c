"""The raycast reference (addon/raycast.py): all hits per line, and the faceting-aware comparison.

Cones are Blender's own Add > Mesh > Cone: apex (0, 0, 1), base of radius 1 at z = -1, ring
vertex i at (sin phi, cos phi, -1) with phi = 2 pi i / n (the first on +Y).
"""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon import raycast  # noqa: E402
from addon.solver import Cone, Kind, intersect  # noqa: E402

BLENDER_CONE = Cone.from_apex_base((0, 0, 1), (0, 0, -1), 1.0)


@pytest.fixture
def mesh_cone():
    """Make Add > Mesh > Cone objects in an empty scene: mesh_cone(vertices=8, **options)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)

    def make(vertices=8, **options):
        bpy.ops.mesh.primitive_cone_add(vertices=vertices, **options)
        obj = bpy.context.object
        return obj, raycast.Caster.from_object(obj, bpy.context.evaluated_depsgraph_get())

    return make


def hits_of(caster, origin, direction, t_min=-math.inf, t_max=math.inf):
    ray = caster.cast([origin], [direction], t_min, t_max)
    return ray.t[ray.of(0)]


def analytic(cone, origins, directions, t_min=-math.inf, t_max=math.inf):
    """The solver's hits flattened as compare() takes them: (line per hit, points)."""
    hits = intersect(cone, origins, directions, t_min, t_max)
    line = np.repeat(np.arange(len(hits)), hits.count)
    points = hits.points[np.arange(2)[None, :] < hits.count[:, None]]
    return line, points


def random_lines(n, seed, spread=2.0):
    rng = np.random.default_rng(seed)
    # Aim through random points near the cone so that most lines hit it.
    origins = rng.uniform(-spread, spread, (n, 3)) * [1, 1, 1.5]
    targets = rng.uniform(-0.8, 0.8, (n, 3))
    return origins, (targets - origins) * rng.uniform(0.2, 3.0, (n, 1))


def test_transversal_line_through_two_side_edges_has_two_hits(mesh_cone):
    _, caster = mesh_cone(8)
    # The plane x = 0 holds the generator edges of vertices 0 (+Y) and 4 (-Y); at z = 0 they are
    # at y = +-0.5: the line crosses exactly through two shared edges.
    t = hits_of(caster, (0, 3, 0), (0, -1, 0))
    np.testing.assert_allclose(t, [2.5, 3.5], atol=1e-6)


def test_line_through_a_ring_vertex_and_out_through_an_edge_has_two_hits(mesh_cone):
    _, caster = mesh_cone(8)
    # Enters at ring vertex 0 (0, 1, -1) (two side faces and the base meet there), leaves through
    # the -Y generator edge at t = 7/3.
    t = hits_of(caster, (0, 2, -2), (0, -1, 1))
    np.testing.assert_allclose(t, [1.0, 7 / 3], atol=1e-6)


@pytest.mark.parametrize("sides", [8, 512])
def test_axis_through_base_centre_and_apex_has_two_hits(mesh_cone, sides):
    # The apex is shared by every side face, the base centre by the fan of the triangulated n-gon.
    _, caster = mesh_cone(sides)
    np.testing.assert_allclose(hits_of(caster, (0, 0, -3), (0, 0, 1)), [2.0, 4.0], atol=1e-6)


def test_triangle_fan_base_centre_vertex_is_one_hit(mesh_cone):
    _, caster = mesh_cone(16, end_fill_type="TRIFAN")
    np.testing.assert_allclose(hits_of(caster, (0, 0, -2), (0, 0, 0.5)), [2.0, 6.0], atol=1e-6)


def test_line_along_a_side_face_reports_at_most_its_two_boundary_points(mesh_cone):
    _, caster = mesh_cone(8)
    # The face of ring vertices 0 and 1 and the apex; its plane holds the line through the apex
    # and the midpoint of its base edge (coplanar triangles do not report a hit themselves).
    mid = (np.array([0, 1, -1]) + np.array([math.sin(math.pi / 4), math.cos(math.pi / 4), -1])) / 2
    apex = np.array([0.0, 0.0, 1.0])
    t = hits_of(caster, apex, mid - apex)
    assert len(t) <= 2
    assert all(abs(x) < 1e-5 or abs(x - 1) < 1e-5 for x in t), t


def test_line_just_inside_a_side_face_enters_the_base_and_leaves_the_face(mesh_cone):
    _, caster = mesh_cone(8)
    mid = (np.array([0, 1, -1]) + np.array([math.sin(math.pi / 4), math.cos(math.pi / 4), -1])) / 2
    apex = np.array([0.0, 0.0, 1.0])
    inward = -mid * 1e-4 * [1, 1, 0]
    t = hits_of(caster, apex + inward, mid - apex)
    assert len(t) == 2
    assert abs(t[1] - 1) < 1e-3  # through the base just inside its edge


def test_rays_segments_and_lines_from_inside(mesh_cone):
    _, caster = mesh_cone(32)
    inside = (0.1, 0.0, -0.5)
    # Ray along +X: one exit; the whole line: two; a segment inside: none.
    assert len(hits_of(caster, inside, (1, 0, 0), 0.0)) == 1
    assert len(hits_of(caster, inside, (1, 0, 0))) == 2
    assert len(hits_of(caster, inside, (0.1, 0, 0), 0.0, 1.0)) == 0


def test_close_distinct_hits_cutting_a_rim_corner_are_both_kept(mesh_cone):
    _, caster = mesh_cone(8)
    # Down through the side just inside the rim, out through the base: 1e-4 apart on the line.
    t = hits_of(caster, (0, 1 - 5e-5, -0.9), (0, 0, -1))
    assert len(t) == 2
    assert 0 < t[1] - t[0] < 2e-4


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_t_is_on_the_callers_line_whatever_the_direction_length(mesh_cone, scale):
    _, caster = mesh_cone(8)
    np.testing.assert_allclose(hits_of(caster, (0, 3, 0), (0, -scale, 0)),
                               [2.5 / scale, 3.5 / scale], rtol=1e-6)


def test_infinite_line_with_a_far_origin_is_cast_from_the_bounding_sphere(mesh_cone):
    _, caster = mesh_cone(8)
    t = hits_of(caster, (0, 1e6, 0), (0, -1, 0))
    np.testing.assert_allclose(t, [1e6 - 0.5, 1e6 + 0.5], rtol=1e-12)
    assert len(hits_of(caster, (0, 1e6, 0), (0, 1, 0), 0.0)) == 0  # a ray pointing away


def test_invalid_and_missing_lines_have_no_hits_and_keep_their_neighbours(mesh_cone):
    _, caster = mesh_cone(8)
    origins = [(0, 3, 0), (math.nan, 0, 0), (0, 3, 0), (5, 5, 5)]
    directions = [(0, -1, 0), (0, -1, 0), (0, 0, 0), (0, 0, 1)]
    ray = caster.cast(origins, directions)
    assert ray.count.tolist() == [2, 0, 0, 0]


def test_polygon_arrays_and_the_object_give_the_same_hits(mesh_cone):
    obj, caster = mesh_cone(16)
    verts = [v.co[:] for v in obj.data.vertices]
    polys = [tuple(p.vertices) for p in obj.data.polygons]
    other = raycast.Caster.from_polygons(verts, polys)
    origins, directions = random_lines(200, seed=3)
    a, b = caster.cast(origins, directions), other.cast(origins, directions)
    assert a.count.tolist() == b.count.tolist()
    np.testing.assert_allclose(a.t, b.t, atol=1e-6)


def test_scaled_object_space_t_matches_world_t(mesh_cone):
    obj, _ = mesh_cone(8)
    obj.scale = (2.0, 0.5, 3.0)
    bpy.context.view_layer.update()
    caster = raycast.Caster.from_object(obj, bpy.context.evaluated_depsgraph_get())
    world = np.array(obj.matrix_world)
    inverse = np.linalg.inv(world)
    # World line along -Y at z = 0: local z = 0 too, local y-extent of the cone there is +-0.5,
    # i.e. world y = +-0.25.
    o_local = inverse[:3, :3] @ [0, 3, 0] + inverse[:3, 3]
    d_local = inverse[:3, :3] @ [0, -1, 0]
    np.testing.assert_allclose(hits_of(caster, o_local, d_local), [2.75, 3.25], atol=1e-6)


def test_proxy_ring_vertices_lie_on_the_cone_and_infinite_proxies_stay_open():
    cone = Cone((1, 2, 3), (0.3, -1, 0.2), 0.4)
    verts, polys = raycast.proxy_polygons(cone, 64, height=5.0)
    rel = verts - cone.vertex
    h = rel @ cone.axis
    rho = np.linalg.norm(rel - h[:, None] * cone.axis, axis=1)
    np.testing.assert_allclose(rho, h * math.tan(0.4), atol=1e-12)
    assert len(polys) == 64 and all(len(p) == 3 for p in polys)  # no cap at the cut-off height
    frustum = Cone((0, 0, 0), (0, 0, 1), 0.5, height=2.0, h_min=1.0, capped=True)
    _, polys = raycast.proxy_polygons(frustum, 12)
    assert sorted(len(p) for p in polys)[-2:] == [12, 12]  # both caps


def test_proxy_caster_creates_no_datablocks():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    before = len(bpy.data.meshes), len(bpy.data.objects)
    caster = raycast.Caster.from_polygons(*raycast.proxy_polygons(BLENDER_CONE, 256))
    assert len(hits_of(caster, (0, 3, 0), (0, -1, 0))) == 2
    assert (len(bpy.data.meshes), len(bpy.data.objects)) == before


def test_proxy_line_clipping_the_rim_has_both_hits():
    # In through the side 0.005 from the rim, out through the base 0.005 further on: the cap
    # must face out as the sides do, or its hit reads as the side's one again and is dropped
    # (a cone empty failed so in a random scene).
    caster = raycast.Caster.from_polygons(*raycast.proxy_polygons(BLENDER_CONE, 256))
    d = np.array([-1.0, 0.0, -0.01])
    t = hits_of(caster, np.array([0.995, 0.0, -1.0]) - 0.5 * d, d)
    # (the base is crossed at 0.01 rad: its float32 ulps are 1e-6 along the line)
    np.testing.assert_allclose(t, intersect(BLENDER_CONE, [0.995, 0.0, -1.0] - 0.5 * d, d).t[0],
                               atol=1e-5)


# --- The comparison ---------------------------------------------------------------------------


def compared(caster, sides, origins, directions, line, points, cone=BLENDER_CONE, **kw):
    ray = caster.cast(origins, directions)
    return raycast.compare(cone, sides, origins, directions, -math.inf, math.inf, line, points,
                           ray, **kw)


@pytest.mark.parametrize("sides", [8, 32, 512])
def test_solver_hits_agree_with_the_raycast_on_random_lines(mesh_cone, sides):
    _, caster = mesh_cone(sides)
    origins, directions = random_lines(400, seed=sides)
    result = compared(caster, sides, origins, directions, *analytic(BLENDER_CONE, origins,
                                                                    directions))
    assert result.ok, result.mismatches[:3]
    assert result.matched > 400  # most lines cross, twice
    assert result.grazing < 40
    assert result.max_deviation <= result.tolerance


def test_moving_one_analytic_point_by_1e_3_fails(mesh_cone):
    _, caster = mesh_cone(512)
    origins, directions = random_lines(200, seed=7)
    line, points = analytic(BLENDER_CONE, origins, directions)
    assert compared(caster, 512, origins, directions, line, points).ok
    for shift in ([1e-3, 0, 0], [0, 0, -1e-3]):
        moved = points.copy()
        moved[17] += shift
        result = compared(caster, 512, origins, directions, line, moved)
        assert not result.ok
        assert result.out_of_tolerance == 1
        assert result.max_deviation == pytest.approx(1e-3, rel=0.05)


def test_dropping_one_analytic_hit_fails(mesh_cone):
    _, caster = mesh_cone(512)
    origins, directions = random_lines(200, seed=8)
    line, points = analytic(BLENDER_CONE, origins, directions)
    result = compared(caster, 512, origins, directions, np.delete(line, 10),
                      np.delete(points, 10, axis=0))
    assert not result.ok
    assert (result.unmatched_raycast, result.unmatched_analytic) == (1, 0)
    assert result.mismatches[0]["line"] == line[10]


def test_an_extra_analytic_hit_fails(mesh_cone):
    _, caster = mesh_cone(64)
    origins, directions = random_lines(50, seed=9)
    line, points = analytic(BLENDER_CONE, origins, directions)
    extra = origins[line[0]] + 0.123 * directions[line[0]]
    result = compared(caster, 64, origins, directions, np.append(line, line[0]),
                      np.vstack([points, extra]))
    assert not result.ok and result.unmatched_analytic == 1


def test_tangent_generator_and_cap_plane_lines_are_grazing_not_failures(mesh_cone):
    _, caster = mesh_cone(32)
    # Tangent to the side at height h = 1 (z = 0), perpendicular to the axis; along a generator
    # through ring vertex 0; in the base plane across the disk.
    origins = np.array([[-2.0, 0.5, 0.0], [0.0, 0.0, 1.0], [-2.0, 0.1, -1.0]])
    directions = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -2.0], [1.0, 0.0, 0.0]])
    kinds = intersect(BLENDER_CONE, origins, directions).kind
    assert kinds.tolist() == [Kind.TANGENT, Kind.SEGMENT, Kind.SEGMENT]
    result = compared(caster, 32, origins, directions, *analytic(BLENDER_CONE, origins,
                                                                 directions))
    assert result.ok and result.grazing == 3 and result.matched == 0


def test_line_inside_the_facet_gap_is_grazing(mesh_cone):
    # Perpendicular to the axis at z = 0 (true radius 0.5) and passing 0.4995 from it: the
    # true cone is crossed twice, the 32-gon (inner radius 0.5 cos(pi/32) = 0.4976) is missed.
    _, caster = mesh_cone(32)
    origins, directions = np.array([[-2.0, 0.4995, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    line, points = analytic(BLENDER_CONE, origins, directions)
    assert len(line) == 2
    result = compared(caster, 32, origins, directions, line, points)
    assert result.ok and result.grazing == 1


def test_an_edge_lying_wholly_in_the_facet_gap_is_grazing(mesh_cone):
    # A short edge of a dense grid beside ring vertex 16 (on -Y), outside the inner cone and
    # inside the true one from end to end: neither is crossed, but the 32-gon's face is.
    _, caster = mesh_cone(32)
    start = np.array([-0.01170335, -0.58912414, -0.18357155])
    origins, directions = start[None, :], (np.array([-0.01987056, -0.58912414, -0.18191597])
                                           - start)[None, :]
    assert len(hits_of(caster, origins[0], directions[0], 0.0, 1.0)) == 1
    line, points = analytic(BLENDER_CONE, origins, directions, 0.0, 1.0)
    assert len(line) == 0
    ray = caster.cast(origins, directions, 0.0, 1.0)
    result = raycast.compare(BLENDER_CONE, 32, origins, directions, 0.0, 1.0, line, points, ray)
    assert result.ok and result.grazing == 1


@pytest.mark.parametrize("sides", [8, 32])
def test_lines_through_the_apex_a_hair_off_it_are_grazing(mesh_cone, sides):
    # Lines built through the apex as 32-bit storage leaves them, some 1e-7 to one side: the
    # true cone is clipped in a chord of ulps (two hits 1e-8 apart) or just missed, while the
    # raycast hits the vertex shared by every side face once or not at all (random scenes
    # failed so, for mesh cones, spots and cone empties alike).
    _, caster = mesh_cone(sides)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    origins = np.array([0.0, 0.0, 1.0]) + rng.normal(size=(100, 3)) * 1e-7 - 1.5 * d
    line, points = analytic(BLENDER_CONE, origins, 3 * d, 0.0, 1.0)
    ray = caster.cast(origins, 3 * d, 0.0, 1.0)
    result = raycast.compare(BLENDER_CONE, sides, origins, 3 * d, 0.0, 1.0, line, points, ray)
    assert result.ok, result.mismatches[:3]
    assert result.grazing > 10


def test_lines_in_the_base_plane_a_hair_off_it_are_grazing(mesh_cone):
    # Segments across the base disk, 1e-7 above or below its plane and tilted by 1e-8: the
    # true cone is crossed twice near the rim or missed, the polygon's cap independently so.
    _, caster = mesh_cone(8)
    rng = np.random.default_rng(2)
    centres = np.column_stack([rng.uniform(-0.5, 0.5, (100, 2)), -1 + rng.normal(size=100) * 1e-7])
    d = np.column_stack([rng.normal(size=(100, 2)), rng.normal(size=100) * 1e-8])
    d /= np.linalg.norm(d, axis=1)[:, None]
    origins = centres - 2 * d
    line, points = analytic(BLENDER_CONE, origins, 4 * d, 0.0, 1.0)
    ray = caster.cast(origins, 4 * d, 0.0, 1.0)
    result = raycast.compare(BLENDER_CONE, 8, origins, 4 * d, 0.0, 1.0, line, points, ray)
    assert result.ok, result.mismatches[:3]
    assert result.grazing > 10


@pytest.mark.parametrize("sides", [8, 32])
def test_lines_tangent_a_hair_outside_along_a_polygon_edge_are_grazing(mesh_cone, sides):
    # Tangent to the cone along the generator of ring vertex 0 (+Y), a side edge of the polygon
    # lying on the true cone, 1e-9 to 1e-7 outside: the true cone is missed, the edge touched.
    _, caster = mesh_cone(sides)
    rng = np.random.default_rng(4)
    z = rng.uniform(-0.8, 0.6, 100)
    touch = np.column_stack([np.zeros(100), (1 - z) / 2 + 10 ** rng.uniform(-9, -7, 100), z])
    d = np.array([1.0, 0.0, 0.0]) + rng.uniform(-0.3, 0.3, (100, 1)) * [0.0, 0.5, -1.0]
    origins = touch - 2 * d
    result = compared(caster, sides, origins, d, *analytic(BLENDER_CONE, origins, d))
    assert result.ok, result.mismatches[:3]
    assert result.grazing > 10


def test_a_cap_crossed_at_a_shallow_angle_has_its_noise_along_the_line(mesh_cone):
    # Crossing the base plane inside the disk at 1e-4 to 1e-3 rad, too steep to lie in it: the
    # cap's ulps of height are ulps / angle along the line.
    _, caster = mesh_cone(8)
    rng = np.random.default_rng(3)
    tilt = 10 ** rng.uniform(-4, -3, 200)
    phi = rng.uniform(0, 2 * np.pi, 200)
    d = np.column_stack([np.cos(phi), np.sin(phi), tilt])
    crossing = np.column_stack([rng.uniform(-0.3, 0.3, (200, 2)), np.full(200, -1.0)])
    origins = crossing - 2 * d
    result = compared(caster, 8, origins, d, *analytic(BLENDER_CONE, origins, d))
    assert result.ok, result.mismatches[:3]
    assert result.matched > 300


def test_cap_hits_have_only_float_noise_as_tolerance(mesh_cone):
    _, caster = mesh_cone(8)
    origins, directions = np.array([[0.1, 0.2, -3.0]]), np.array([[0.0, 0.0, 1.0]])
    result = compared(caster, 8, origins, directions, *analytic(BLENDER_CONE, origins, directions))
    assert result.ok and result.matched == 2
    assert result.tolerances[0] < 1e-4 < result.tolerances[1]  # the base cap, then a side


def test_tolerance_scale_tightens_the_comparison(mesh_cone):
    _, caster = mesh_cone(16)
    origins, directions = random_lines(200, seed=11)
    line, points = analytic(BLENDER_CONE, origins, directions)
    assert compared(caster, 16, origins, directions, line, points).ok
    assert not compared(caster, 16, origins, directions, line, points, tolerance_scale=0.1).ok


def test_world_lengths_follow_the_object_matrix(mesh_cone):
    _, caster = mesh_cone(64)
    origins, directions = random_lines(100, seed=12)
    line, points = analytic(BLENDER_CONE, origins, directions)
    plain = compared(caster, 64, origins, directions, line, points)
    doubled = compared(caster, 64, origins, directions, line, points, matrix=np.diag([2, 2, 2, 1]))
    np.testing.assert_allclose(doubled.deviations, 2 * plain.deviations, rtol=1e-9)
    np.testing.assert_allclose(doubled.tolerances, 2 * plain.tolerances, rtol=1e-9)


def test_edit_mode_caster_sees_the_evaluated_mesh_with_its_modifiers(mesh_cone):
    obj, _ = mesh_cone(vertices=16)
    displace = obj.modifiers.new("Lift", "DISPLACE")
    displace.direction, displace.strength, displace.mid_level = "Z", 1.0, 0.0  # +1 along z
    displace.show_in_editmode = True
    origin, direction = np.array([[0.1, 0.05, 10.0]]), np.array([[0.0, 0.0, -1.0]])
    depsgraph = bpy.context.evaluated_depsgraph_get()
    in_object_mode = hits_of(raycast.Caster.from_object(obj, depsgraph), origin[0], direction[0])
    assert len(in_object_mode) == 2 and min(in_object_mode) < 9.0  # the lifted apex region
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        caster = raycast.Caster.from_object(obj, depsgraph)
        np.testing.assert_allclose(hits_of(caster, origin[0], direction[0]), in_object_mode,
                                   atol=1e-6)
        from addon.cones import read_cone

        # The cone read_cone() fits in edit mode is the lifted one too.
        np.testing.assert_allclose(read_cone(obj, depsgraph).cone.vertex, [0, 0, 2], atol=1e-6)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_verify_skips_unusable_cones_and_markers_as_line_sources():
    from addon.lines import MARKER_TAG
    from tests import scenes

    with scenes.add_on_registered():
        scenes.reset()
        cone = scenes.add_cone(vertices=64)
        edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
        flat = scenes.add_empty("Flat Cone", display_type="CONE", scale=(0, 0, 0))
        squashed = scenes.add_cone("Squashed", scale=(1, 0, 1), location=(0, 0, 3))
        marker = scenes.add_empty("Marker", location=(0, 0, 0.2))
        marker[MARKER_TAG] = 1
        scenes.select(cone, edges, flat, squashed, marker)
        results = raycast.verify(bpy.context, edge_mode="SEGMENT", empty_mode="LINE",
                                 empty_axis="X")
        assert [(r.cone, r.source) for r in results] == [("Cone", "Edges")]
        assert all(r.ok for r in results)


def test_verify_pairs_casts_each_cone_once_and_still_reports_each_pair(monkeypatch):
    """Thousands of line objects and hundreds of cones: one comparison per cone, each a cast of
    all the lines (per pair, the fixed cost of each call alone would outlast a file's timeout)."""
    from addon.cones import split_selection
    from addon.lines import read_lines
    from addon.solve import solve
    from tests import scenes

    with scenes.add_on_registered():
        scenes.reset()
        scenes.add_cone(vertices=64)
        scenes.add_spot(location=(5, 0, 3), rotation=(0, 0, 0))
        scenes.add_edges("A", [(-3, 0, 0), (-3, 0.3, -0.5)], [(3, 0, 0), (3, 0.3, -0.5)])
        scenes.add_edges("B", [(3, 0, -2), (5, -2, 1)], [(6, 0, 2), (5, 2, 1)])
        scenes.add_empty("Pointer", location=(0.3, 0, 3), rotation=(math.pi, 0, 0))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        cones, _, others = split_selection(list(bpy.context.scene.objects), depsgraph)
        batches, _ = read_lines(others, depsgraph)
        table = solve(cones, batches)
        # The last hit of each (cone, batch) dropped: each pair must report its own line.
        last = {(c, b): i for i, (c, b) in enumerate(zip(table.cone, table.batch, strict=True))}
        table = table.take(np.setdiff1d(np.arange(len(table)), list(last.values())))
        compares = []
        compare_sources = raycast.compare_sources
        monkeypatch.setattr(raycast, "compare_sources",
                            lambda *a, **k: compares.append(1) or compare_sources(*a, **k))
        results = raycast.verify_pairs(cones, batches, depsgraph, hits=table)
        assert len(compares) == len(cones) == 2
        assert [(r.cone, r.source) for r in results] == [
            (c.obj_name, b.obj_name) for c in cones for b in batches]
        first = np.cumsum([0] + [len(b) for b in batches])
        for r, (ci, bi) in zip(results, [(c, b) for c in range(2) for b in range(3)],
                               strict=True):
            # As compared on its own.
            sc, batch = cones[ci], batches[bi]
            o, d = raycast.to_local(sc.matrix_world, batch.origins, batch.directions)
            residual = 0.0
            if sc.source == "MESH":
                caster = raycast.Caster.from_object(sc.obj, depsgraph)
                residual = raycast.fit_residual(sc.cone, caster.vertices)
                ray = caster.cast(o, d, batch.t_min, batch.t_max)
            else:  # the proxies reach as far as all the lines need: this batch's rows of them
                every = [raycast.to_local(sc.matrix_world, b.origins, b.directions)
                         for b in batches]
                ray = raycast.cast_proxy(
                    sc.cone, 256, np.vstack([e[0] for e in every]),
                    np.vstack([e[1] for e in every]),
                    np.concatenate([b.t_min for b in batches]),
                    np.concatenate([b.t_max for b in batches]))
                lo, hi = first[bi], first[bi + 1]
                mine = (ray.line >= lo) & (ray.line < hi)
                ray = raycast.RayHits(ray.line[mine] - lo, ray.t[mine], ray.normal[mine],
                                      ray.count[lo:hi], ray.start[lo:hi] - ray.start[lo],
                                      np.broadcast_to(ray.ulp, (first[-1],))[lo:hi],
                                      ray.vertices, ray.noise[mine])
            mine = (table.cone == ci) & (table.batch == bi)
            rows = np.searchsorted(batch.index, table.index[mine]) if bi < 2 else np.zeros(
                int(mine.sum()), dtype=np.int64)
            inverse = np.linalg.inv(sc.matrix_world)
            alone = raycast.compare(
                sc.cone, r.sides, o, d, batch.t_min, batch.t_max, rows,
                table.points[mine] @ inverse[:3, :3].T + inverse[:3, 3],
                ray, matrix=sc.matrix_world, names=(sc.obj_name, batch.obj_name),
                index=batch.index, residual=residual)
            assert r.as_dict() == alone.as_dict(), (r.cone, r.source)
        assert sum(not r.ok for r in results) == len(last)


def spot_with_near_and_far_lines():
    """A spot at the origin shining down -Z (half-angle 0.35), edges crossing it 0.5 and 1000
    below the apex; its (cones, batches, depsgraph, HitTable)."""
    from addon.cones import split_selection
    from addon.lines import read_lines
    from addon.solve import solve
    from tests import scenes

    scenes.reset()
    scenes.add_spot(spot_size=0.7)
    scenes.add_edges("Near", [(-1, 0.05, -0.5), (0.02, -1, -0.6)], [(1, 0.05, -0.5),
                                                                     (0.02, 1, -0.4)])
    scenes.add_edges("Far", [(-1000, 3, -1000)], [(1000, 3, -1000)])
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cones, _, others = split_selection(list(bpy.context.scene.objects), depsgraph)
    batches, _ = read_lines(others, depsgraph)
    return cones, batches, depsgraph, solve(cones, batches)


@pytest.mark.parametrize("which", [0, 1])
def test_a_wrong_spot_hit_near_the_apex_is_reported_beside_a_far_line(which):
    """A spot's proxy is cast in height classes: one proxy tall enough for a line 1000 below
    the apex has 32-bit noise of 1e-2, and a hit 0.5 below it moved by 1% of that (2e-3)
    passed unseen."""
    from tests import scenes

    with scenes.add_on_registered():
        cones, batches, depsgraph, table = spot_with_near_and_far_lines()
        results = raycast.verify_pairs(cones, batches, depsgraph, hits=table)
        assert [(r.source, r.ok, r.grazing, r.matched) for r in results] == [
            ("Near", True, 0, 4), ("Far", True, 0, 2)]
        near = np.flatnonzero(table.batch == [b.obj_name for b in batches].index("Near"))
        moved = table.points.copy()
        hit = near[2 * which]
        moved[hit] += 0.01 * np.linalg.norm(moved[hit]) * np.array(
            [(1, 0, 0), (0, 1, 0.1)][which]) / np.linalg.norm([(1, 0, 0), (0, 1, 0.1)][which])
        results = raycast.verify_pairs(cones, batches, depsgraph,
                                       hits=table.take(np.arange(len(table)), moved))
        assert [(r.source, r.ok) for r in results] == [("Near", False), ("Far", True)]
        assert [m["line"] for m in results[0].mismatches] == [which]


def test_spot_proxy_classes_cast_each_line_against_a_proxy_its_own_size():
    """The near lines' hits carry the noise of a proxy about their own height, the far line's
    that of one tall enough for it, and every line is cast once."""
    from tests import scenes

    with scenes.add_on_registered():
        cones, batches, _, _ = spot_with_near_and_far_lines()
        lines = raycast.stack_lines(batches)
        o, d = raycast.to_local(cones[0].matrix_world, lines.origins, lines.directions)
        need = raycast.proxy_heights(cones[0].cone, o, d, lines.t_min, lines.t_max)
        np.testing.assert_allclose(need, [0.5, 0.6, 1000], rtol=1e-6)
        ray = raycast.cast_proxy(cones[0].cone, 256, o, d, lines.t_min, lines.t_max)
        assert list(ray.count) == [2, 2, 2]
        # A proxy's size (the ulp's unit) is a few times its height, here 1.25 * 1000 / 4^k.
        ratio = ray.ulp / raycast.ULP / np.array([1000 / 4**5, 1000 / 4**5, 1000])
        assert np.all((ratio > 1) & (ratio < 3)), ratio
        whole = raycast.Caster.from_polygons(*raycast.proxy_polygons(cones[0].cone, 256, 1250))
        tall = whole.cast(o, d, lines.t_min, lines.t_max)
        np.testing.assert_allclose(ray.t, tall.t, rtol=1e-4)
        assert list(ray.line) == list(tall.line)


def test_verify_casts_a_linked_cone_against_its_own_mesh_beside_a_local_namesake(tmp_path):
    """The Verify button's path: a linked "Cone" and a local "Cone" are two cones, each cast
    against its own mesh (by name alone both would be one of them)."""
    from tests import scenes

    library = tmp_path / "asset_lib.blend"
    with scenes.add_on_registered():
        scenes.reset()
        scenes.add_cone("Cone", vertices=64, radius1=2, depth=3)
        scenes.save(library)
        scenes.reset()
        local = scenes.add_cone("Cone", location=(5, 0, 0))
        (linked,) = scenes.link_objects(library, "Cone")
        edges = scenes.add_edges("Beam", [(-3, 0, 0)], [(8, 0, 0)])
        results = raycast.verify([local, linked, edges])
        assert sorted((r.cone, r.sides, r.matched) for r in results) == [
            ("Cone", 32, 2), ("Cone [asset_lib.blend]", 64, 2)]
        assert all(r.ok for r in results)


# --- Random-scene false alarms ------------------------------------------------------------------

# A needle (half-angle 0.04 degrees, 218 sides): its side faces are 50,000 times longer than wide,
# and a raycast hit on one is noisy by thousands of ulps along a line.
NEEDLE = dict(vertices=218, radius1=0.03032187, depth=43.25146484, end_fill_type="TRIFAN")
# A flat frustum (half-angle 84 degrees, 256 sides): near its small end the facet gap is a few ulps.
FLAT_FRUSTUM = dict(vertices=256, radius1=4.0, radius2=0.03, depth=0.4, end_fill_type="TRIFAN")


def side_lines(cone, n, seed, beta_exponents, inward=0.0):
    """Lines through random points of the side (inward: that fraction of the radius inside),
    turned from the generator there towards the outward normal by beta = 10**U(beta_exponents),
    either way, with random lengths and origins along them."""
    rng = np.random.default_rng(seed)
    u, v, axis = cone.frame
    phi = rng.uniform(0, 2 * np.pi, n)
    around = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    h = rng.uniform(max(cone.h_min, 0.05 * cone.height), cone.height, n)
    p = cone.vertex + h[:, None] * axis + (h * cone.slope * (1 - inward))[:, None] * around
    gen = axis + cone.slope * around
    gen /= np.linalg.norm(gen, axis=1)[:, None]
    normal = around * math.cos(cone.angle) - axis * math.sin(cone.angle)
    beta = 10 ** rng.uniform(*beta_exponents, n) * rng.choice([-1, 1], n)
    d = (np.cos(beta)[:, None] * gen + np.sin(beta)[:, None] * normal) * rng.uniform(0.3, 3, (n, 1))
    return p - rng.uniform(-1, 1, (n, 1)) * d, d


def read(obj):
    from addon.cones import read_cone

    return read_cone(obj, bpy.context.evaluated_depsgraph_get()).cone


def test_a_face_is_crossed_once_however_noisy_its_hits(mesh_cone):
    # The line of a random scene through a needle: restarted past a hit, the tree found the
    # same long thin face again, 1e-2 further on (its noise along the line, 2^-12 of the
    # mesh's size being the merge band): 4 hits where the line enters and leaves once.
    obj, caster = mesh_cone(**NEEDLE)
    t = hits_of(caster, (-0.0023024491, 0.0001350242, 9.4030389053),
                (32.419867068, -36.227423748, 41.71297777))
    exact = intersect(read(obj), (-0.0023024491, 0.0001350242, 9.4030389053),
                      (32.419867068, -36.227423748, 41.71297777)).t[0]
    assert len(t) == 2
    # (each within the raycast's noise on such faces: 2e-4 along this line)
    np.testing.assert_allclose(t, exact, atol=2e-4)
    # Nor more than twice a closed convex mesh, for random lines through the needle or nearly
    # along the flat frustum's side (where the same face was found twice 0.1 apart).
    rng = np.random.default_rng(1)
    d = rng.normal(size=(500, 3))
    origins = np.column_stack([rng.normal(size=(500, 2)) * 0.005, rng.uniform(-20, 20, 500)])
    assert caster.cast(origins - d, d).count.max() == 2
    obj, caster = mesh_cone(**FLAT_FRUSTUM)
    origins, d = side_lines(read(obj), 500, 2, (-7, -5), inward=1e-6)
    assert caster.cast(origins, d).count.max() == 2


def test_lines_a_hair_inside_a_flat_frustums_side_are_grazing(mesh_cone):
    # Generators stored in 32 bits, a hair inside the true cone from rim to rim (a random
    # scene's line in LINE mode): the true cone is crossed at the small rim and, 1e-5 rad
    # off the side, far along; the polygon within its noise anywhere along that stretch, or
    # not at all.
    obj, caster = mesh_cone(**FLAT_FRUSTUM)
    cone = read(obj)
    origins, d = side_lines(cone, 400, 3, (-7, -5), inward=1e-6)
    result = compared(caster, 256, origins, d, *analytic(cone, origins, d), cone=cone)
    assert result.ok, result.mismatches[:3]
    assert result.grazing > 300


def test_a_side_crossed_at_a_shallow_angle_has_its_noise_along_the_line(mesh_cone):
    # Lines turned 3e-5 to 1e-3 rad off the flat frustum's generators, deep enough inside
    # to cross it for sure: a raycast hit is a face's height noise / cos(incidence) off along
    # the line, beyond the facet gap's interval (the face may be crossed at either end of it).
    obj, caster = mesh_cone(**FLAT_FRUSTUM)
    cone = read(obj)
    origins, d = side_lines(cone, 1500, 4, (-4.5, -3.0))
    line, points = analytic(cone, origins, d)
    result = compared(caster, 256, origins, d, line, points, cone=cone)
    assert result.ok, result.mismatches[:3]
    assert result.matched > 1000


def test_a_wrong_hit_near_a_flat_frustums_small_end_is_still_reported(mesh_cone):
    obj, caster = mesh_cone(**FLAT_FRUSTUM)
    cone = read(obj)
    origins, d = side_lines(cone, 300, 5, (-1.0, -0.3))
    line, points = analytic(cone, origins, d)
    honest = compared(caster, 256, origins, d, line, points, cone=cone)
    assert honest.ok
    k = int(np.argmin(honest.tolerances))
    moved = points.copy()
    moved[k] += 3 * honest.tolerances[k] * d[line[k]] / np.linalg.norm(d[line[k]])
    result = compared(caster, 256, origins, d, line, moved, cone=cone)
    assert not result.ok and result.out_of_tolerance == 1
    result = compared(caster, 256, origins, d, np.delete(line, k), np.delete(points, k, axis=0),
                      cone=cone)
    assert not result.ok and result.unmatched_raycast == 1


def apex_cone(offset):
    """Blender's default 32-sided cone with its apex vertex moved offset along +X."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cone_add(vertices=32)
    obj = bpy.context.object
    obj.data.vertices[32].co.x += offset
    obj.data.update()
    return obj


def apex_lines(n, seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return np.array([0, 0, 1.0]) + rng.normal(size=(n, 3)) * [0.05, 0.05, 0.2] - d, d


def test_an_apex_off_the_fitted_axis_within_the_fit_tolerance_verifies():
    # The merged apex of a random scene's cone lay 1e-5 off the axis, within the fit's
    # tolerance: the mesh is then inscribed in the fitted cone only to that, which near the
    # apex (no facet gap) is more than the raycast's noise.
    from tests import scenes

    with scenes.add_on_registered():
        obj = apex_cone(1e-5)
        cone = read(obj)
        assert raycast.fit_residual(cone, [v.co[:] for v in obj.data.vertices]) > 1e-6
        origins, d = apex_lines(600, 6)
        edges = scenes.add_edges("Lines", origins, origins + d)
        results = raycast.verify([obj, edges], edge_mode="LINE")
        assert results[0].ok, results[0].mismatches[:3]
        assert results[0].matched > 400


def test_a_wrong_hit_near_an_apex_off_the_axis_is_still_reported():
    obj = apex_cone(1e-5)
    cone = read(obj)
    caster = raycast.Caster.from_object(obj, bpy.context.evaluated_depsgraph_get())
    residual = raycast.fit_residual(cone, caster.vertices)
    origins, d = apex_lines(200, 7)
    line, points = analytic(cone, origins, d)
    assert compared(caster, 32, origins, d, line, points, residual=residual).ok
    near_apex = int(np.argmin(np.linalg.norm(points - cone.vertex, axis=1)))
    moved = points.copy()
    moved[near_apex] += [1e-3, 0, 0]
    result = compared(caster, 32, origins, d, line, moved, residual=residual)
    assert not result.ok and result.out_of_tolerance == 1


def shallow_chords(cone, n, seed, depth):
    """Lines perpendicular to the axis, depth (a radial length) inside the side at random
    heights near the apex of cone (radius 0.05 to 0.15) and random angles: chords of the
    circle there, crossing the side at about sqrt(2 depth / radius) rad."""
    rng = np.random.default_rng(seed)
    u, v, axis = cone.frame
    phi = rng.uniform(0, 2 * np.pi, n)
    around = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    along = -np.sin(phi)[:, None] * u + np.cos(phi)[:, None] * v
    h = rng.uniform(0.05, 0.15, n) / cone.slope
    centre = cone.vertex + h[:, None] * axis + (h * cone.slope - depth)[:, None] * around
    return centre - along, 2 * along


def test_a_wrong_hit_on_a_chord_a_few_noise_bands_deep_is_reported(mesh_cone):
    # Chords 6e-5 inside a 256-sided cone near its apex: past the facet gap (7.5e-6 to 1.1e-5
    # there) and several times the faces' noise (9e-6) below every face, so the polygon is
    # crossed for sure, but less than 16 noise bands deep: such lines were all grazing, and a
    # hit 1e-3 of the cone's size off (2e-3, over twice the tolerance) or a dropped hit passed
    # unseen.
    _, caster = mesh_cone(256)
    origins, d = shallow_chords(BLENDER_CONE, 200, 10, 6e-5)
    line, points = analytic(BLENDER_CONE, origins, d)
    assert np.bincount(line, minlength=200).min() == 2
    result = compared(caster, 256, origins, d, line, points)
    assert result.ok, result.mismatches[:3]
    assert result.grazing == 0
    moved = points.copy()
    moved[::2] += 2e-3 * d[line[::2]] / np.linalg.norm(d[line[::2]], axis=1)[:, None]
    result = compared(caster, 256, origins, d, line, moved)
    assert result.out_of_tolerance == 200
    result = compared(caster, 256, origins, d, line[1::2], points[1::2])
    assert result.unmatched_raycast == 200


def test_a_wire_copy_of_a_mesh_frustum_verifies_against_it():
    """Its faces deleted and its transform applied, a copy of a closed frustum's mesh is a wire
    guide whose edges run along the polygon's own edges, 32-bit noise off them: a side edge a
    hair outside the true cone with ends a hair past both rims crosses no cone, not even the
    grown one, which holds it whole, while the raycast finds a face it runs along (one of ten
    rotations failed so, on "0 analytic and 1 raycast hits unmatched"). Its ends lie within
    the noise band of the gap: grazing. A line across the frustum beside it is still checked."""
    import bmesh
    from mathutils import Matrix

    rng = np.random.default_rng(7)
    for k in range(10):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.mesh.primitive_cone_add(vertices=32, radius1=1, radius2=0.4, depth=2,
                                        end_fill_type="NGON",
                                        rotation=tuple(rng.uniform(-3, 3, 3)))
        cone = bpy.context.active_object
        rng.uniform(0.4, 2.5, 3)  # (the draw of a scale, which these scenes leave at 1)
        wire = cone.copy()
        wire.data = cone.data.copy()
        bpy.context.scene.collection.objects.link(wire)
        wire.data.transform(wire.matrix_world)
        wire.matrix_world = Matrix.Identity(4)
        bm = bmesh.new()
        bm.from_mesh(wire.data)
        bmesh.ops.delete(bm, geom=list(bm.faces), context="FACES_ONLY")
        bm.to_mesh(wire.data)
        bm.free()
        axis = np.array(cone.matrix_world)[:3, 2]
        across = np.cross(axis, [0.6, 0.8, 0.0])
        across /= np.linalg.norm(across)
        mesh = bpy.data.meshes.new("Across")
        mesh.from_pydata([tuple(3 * across), tuple(-3 * across)], [(0, 1)], [])
        line = bpy.data.objects.new("Across", mesh)
        bpy.context.scene.collection.objects.link(line)
        bpy.context.view_layer.update()
        results = raycast.verify([cone, wire, line], bpy.context.evaluated_depsgraph_get())
        assert [r.ok for r in results] == [True, True], (k, [r.mismatches for r in results])
        assert (results[1].lines, results[1].matched, results[1].grazing) == (1, 2, 0), k


def fan_frustum_axis_lines(mesh_cone, n, seed):
    """A 5-sided frustum with fanned caps, and n lines 1e-7 rad off its axis through the centre
    vertex of its base (a beam along the axis of a random scene's cone)."""
    _, caster = mesh_cone(5, radius2=0.5, end_fill_type="TRIFAN")
    cone = Cone.from_rings((0, 0, -1), 1.0, (0, 0, 1), 0.5)
    rng = np.random.default_rng(seed)
    d = np.array([0, 0, -1.0]) + rng.normal(size=(n, 3)) * [1e-7, 1e-7, 0]
    return caster, cone, np.array([0, 0, -1.0]) - d * rng.uniform(1.5, 3.5, (n, 1)), d


def test_lines_slipping_through_a_fanned_caps_centre_vertex_are_grazing(mesh_cone):
    caster, cone, origins, d = fan_frustum_axis_lines(mesh_cone, 200, 0)
    ray = caster.cast(origins, d)
    # Blender's ray-triangle test is not watertight: some of these lines miss every face
    # around the base's centre vertex (36 of them in Blender 3.4 and 4.5).
    assert (ray.count == 1).sum() > 10
    result = raycast.compare(cone, 5, origins, d, -math.inf, math.inf, *analytic(cone, origins, d),
                             ray)
    assert result.ok, result.mismatches[:3]
    assert result.grazing == (ray.count == 1).sum()


def test_a_wrong_hit_on_a_line_through_a_fanned_caps_centre_is_still_reported(mesh_cone):
    caster, cone, origins, d = fan_frustum_axis_lines(mesh_cone, 200, 0)
    ray = caster.cast(origins, d)
    line, points = analytic(cone, origins, d)
    slipped = int(np.flatnonzero(ray.count == 1)[0])
    k = int(np.flatnonzero(line == slipped)[0])
    # Its hit at the top cap's centre moved to mid-height, or dropped: neither is at a vertex.
    moved = points.copy()
    moved[k] = origins[slipped] + 0.5 * (points[k] + points[k + 1] - 2 * origins[slipped])
    for wrong in ((line, moved), (np.delete(line, k), np.delete(points, k, axis=0))):
        result = raycast.compare(cone, 5, origins, d, -math.inf, math.inf, *wrong, ray)
        assert not result.ok and result.mismatches[0]["line"] == slipped


def tilted_cap_lines(n, seed):
    """A tilted cone's 256-sided proxy and n segments in its base plane, beside the disk."""
    cone = Cone.from_apex_base((0.3, -0.2, 1.0), (0, 0, -1), 1.0)
    u, v, _ = cone.frame
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0, 2 * np.pi, n)
    out = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    along = -np.sin(phi)[:, None] * u + np.cos(phi)[:, None] * v
    centre = cone.vertex + cone.height * cone.axis
    origins = centre + rng.uniform(1.02, 1.4, (n, 1)) * out - 3 * along
    return cone, origins, 6 * along


def test_lines_in_a_cap_plane_beside_the_disk_are_grazing():
    # The floor a cone stands on: its edges lie in the base plane. Run along a cap triangle's
    # plane, the 32-bit test divides noise by noise and can report hits beside the disk.
    cone, origins, d = tilted_cap_lines(400, 0)
    caster = raycast.Caster.from_polygons(*raycast.proxy_polygons(cone, 256))
    ray = caster.cast(origins, d, 0.0, 1.0)
    assert ray.count.sum() > 0  # 2 in Blender 3.4 and 4.5
    result = raycast.compare(cone, 256, origins, d, 0.0, 1.0,
                             *analytic(cone, origins, d, 0.0, 1.0), ray)
    assert result.ok, result.mismatches[:3]
    assert result.grazing == (ray.count > 0).sum()


def test_a_thin_frustums_hits_have_its_thin_faces_noise(mesh_cone):
    # A 512-sided frustum whose small ring is 0.15 of the large: the side triangles with an
    # edge on it are 6 times thinner than a cone's, and the raycast 6 times noisier there.
    _, caster = mesh_cone(512, radius2=0.15, depth=4.0, end_fill_type="NOTHING")
    cone = Cone.from_rings((0, 0, -2), 1.0, (0, 0, 2), 0.15, capped=False)
    rng = np.random.default_rng(1)
    origins = rng.uniform(-4, 4, (1000, 3))
    d = rng.uniform(-0.5, 0.5, (1000, 3)) * [1, 1, 6] - origins
    result = compared(caster, 512, origins, d, *analytic(cone, origins, d), cone=cone)
    assert result.ok, result.mismatches[:3]
    assert result.matched > 1000


def checked_lines(cone, sides, caster, origins, d, line, points):
    """The lines whose honest comparison, each on its own, pairs hits (neither grazing nor
    missing the cone)."""
    out = []
    for i in range(len(origins)):
        mine = line == i
        alone = raycast.compare(cone, sides, origins[i:i + 1], d[i:i + 1], -math.inf, math.inf,
                                np.zeros(mine.sum(), dtype=np.int64), points[mine],
                                caster.cast(origins[i:i + 1], d[i:i + 1]))
        if alone.matched and not alone.grazing:
            out.append(i)
    return out


def vertex_to_vertex_lines(obj, pairs):
    """Lines through mesh vertices a and b for (a, b) in pairs, 0.3 of a to b past either."""
    co = np.array([v.co[:] for v in obj.data.vertices])
    a, b = co[[p for p, _ in pairs]], co[[q for _, q in pairs]]
    return a - 0.3 * (b - a), 1.6 * (b - a)


def test_a_wrong_extra_hit_before_a_line_through_two_vertices_is_still_reported(mesh_cone):
    # From each ring vertex of a fanned frustum's base to its top's centre: the true cone is
    # entered at the rim, the inner one far later. An extra hit in between, nearest to the
    # first raycast hit, took it (in the analytic hits' order), and the two honest hits left,
    # both at vertices, would have been taken for the raycast slipping there.
    obj, caster = mesh_cone(6, radius2=0.5, end_fill_type="TRIFAN")
    cone = Cone.from_rings((0, 0, -1), 1.0, (0, 0, 1), 0.5)
    co = np.array([v.co[:] for v in obj.data.vertices])
    top = int(np.argmin(np.linalg.norm(co - [0, 0, 1], axis=1)))
    origins, d = vertex_to_vertex_lines(obj, [(i, top) for i in range(6)])
    line, points = analytic(cone, origins, d)
    assert compared(caster, 6, origins, d, line, points, cone=cone).ok
    checked = checked_lines(cone, 6, caster, origins, d, line, points)
    assert len(checked) >= 3
    for i in checked:
        extra = origins[i] + 0.5 * (points[line == i][0] - origins[i])
        result = compared(caster, 6, origins, d, np.append(line, i), np.vstack([points, extra]),
                          cone=cone)
        assert not result.ok and [m["line"] for m in result.mismatches] == [i]


def test_a_hit_dropped_on_a_line_crossing_a_slender_side_at_1e_4_rad_is_reported(mesh_cone):
    # Chords from a base ring vertex to a top ring vertex two to four sides on, of a slender
    # frustum: its side is crossed at a few 1e-4 rad, more than leaves a face's plane by no
    # more than its noise across the mesh. A line lying in a face's plane has its raycast hits
    # excused; this one's count is checked, and a hit dropped is reported.
    obj, caster = mesh_cone(32, radius1=0.01, radius2=0.004, depth=4.0, end_fill_type="TRIFAN")
    cone = Cone.from_rings((0, 0, -2), 0.01, (0, 0, 2), 0.004)
    co = np.array([v.co[:] for v in obj.data.vertices])
    ring = np.hypot(co[:, 0], co[:, 1]) > 0.002
    bottom = np.flatnonzero(ring & (co[:, 2] < 0))
    top = np.flatnonzero(ring & (co[:, 2] > 0))
    pairs = [(bottom[j], top[(j + k) % 32]) for j in range(0, 32, 4) for k in (2, 3, 4)]
    origins, d = vertex_to_vertex_lines(obj, pairs)
    line, points = analytic(cone, origins, d)
    ray = caster.cast(origins, d)
    assert raycast.compare(cone, 32, origins, d, -math.inf, math.inf, line, points, ray).ok
    checked = checked_lines(cone, 32, caster, origins, d, line, points)
    assert len(checked) >= 6
    for k in np.flatnonzero(np.isin(line, checked)):
        result = raycast.compare(cone, 32, origins, d, -math.inf, math.inf, np.delete(line, k),
                                 np.delete(points, k, axis=0), ray)
        assert not result.ok, (line[k], k)


def test_a_hit_moved_toward_the_other_is_held_to_its_own_facet_gap(mesh_cone):
    # Lines crossing a 3-sided cone with one facet gap much wider than the other: an entry
    # moved toward the exit, off by more than its own gap, was given the exit's (that of the
    # true hit nearest it) and matched the raycast's entry within that.
    _, caster = mesh_cone(3)
    origins, d = random_lines(400, seed=11)
    ray = caster.cast(origins, d)
    line, points = analytic(BLENDER_CONE, origins, d)
    assert compared(caster, 3, origins, d, line, points).ok
    outer = intersect(BLENDER_CONE, origins, d)
    inner = intersect(raycast.inner_cone(BLENDER_CONE, 3), origins, d)
    tried = 0
    for i in checked_lines(BLENDER_CONE, 3, caster, origins, d, line, points):
        gap = np.abs(outer.t[i] - inner.t[i])
        t_ray = ray.t[ray.of(i)]
        if outer.count[i] != 2 or len(t_ray) != 2 or not gap[1] > 4 * gap[0]:
            continue
        t_new = t_ray[0] + 0.9 * gap[1]
        if not (abs(t_new - outer.t[i, 1]) < abs(t_new - outer.t[i, 0]) and t_new < t_ray[1]):
            continue
        k = int(np.flatnonzero(line == i)[0])
        moved = points.copy()
        moved[k] = origins[i] + t_new * d[i]
        result = compared(caster, 3, origins, d, line, moved)
        assert not result.ok and result.out_of_tolerance == 1, i
        tried += 1
    assert tried >= 3


def _rim_entries(mesh_cone):
    """A 1024-sided slender cone (caster, analytic cone) and 40 lines entering it through its
    base within 4e-4 of the rim, with their analytic hits and the lines compared (not grazing):
    the rim vertices there lie closer together than the band around a vertex."""
    _, caster = mesh_cone(1024, radius1=0.2, depth=2.0)
    cone = Cone.from_apex_base((0, 0, 1), (0, 0, -1), 0.2)
    rng = np.random.default_rng(0)
    phi = rng.uniform(0, 2 * np.pi, 40)
    around = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(40)])
    entry = (0.2 - rng.uniform(0, 4e-4, (40, 1))) * around + [0, 0, -1]
    d = [0, 0, 1.4] - 0.26 * around
    origins = entry - 0.5 * d
    line, points = analytic(cone, origins, d)
    assert compared(caster, 1024, origins, d, line, points, cone=cone).ok
    checked = checked_lines(cone, 1024, caster, origins, d, line, points)
    assert len(checked) >= 30
    return caster, cone, origins, d, line, points, checked


def test_a_rim_hit_reported_twice_on_a_dense_slender_cone_is_still_reported(mesh_cone):
    # Lines entering a 1024-sided slender cone through its base within 4e-4 of the rim, where
    # the rim vertices lie closer together than the band around a vertex: a solver reporting
    # that crossing twice (as a cap hit and a side hit) left one over at a vertex, taken for
    # the raycast slipping through there though it had found the crossing.
    caster, cone, origins, d, line, points, checked = _rim_entries(mesh_cone)
    for i in checked:
        k = int(np.flatnonzero(line == i)[0])
        result = compared(caster, 1024, origins, d, np.insert(line, k, i),
                          np.insert(points, k, points[k], axis=0), cone=cone)
        assert not result.ok and result.unmatched_analytic == 1, i


def test_a_rim_hit_reported_twice_a_few_tolerances_apart_is_still_reported(mesh_cone):
    # As above, but the second report 3 tolerances past the first along the line: no raycast
    # hit lies within its tolerance, and it lies within a vertex's band (the rim vertices are
    # closer than the band), so it was taken for the raycast slipping through there, though the
    # raycast had found every crossing of the cone: a slip can only explain a hit the raycast
    # lacks, never one more than the cone has.
    caster, cone, origins, d, line, points, checked = _rim_entries(mesh_cone)
    for i in checked:
        k = int(np.flatnonzero(line == i)[0])
        alone = compared(caster, 1024, origins[i:i + 1], d[i:i + 1],
                         np.zeros(2, dtype=np.int64), points[line == i], cone=cone)
        step = 3 * alone.tolerances[0] * d[i] / np.linalg.norm(d[i])
        for extra in (points[k] + step, points[k] - step):
            result = compared(caster, 1024, origins, d, np.insert(line, k, i),
                              np.insert(points, k, extra, axis=0), cone=cone)
            assert not result.ok and result.unmatched_analytic == 1, i

"""Scene-level proof: analytic hits against Blender's mesh raycast, in real bpy scenes.

Hundreds of random lines against mesh cones of 8 to 512 sides (moved, rotated, non-uniformly
scaled, parented, with applied transforms, frustums and open cones), spot lights and cone
empties (raycast against a 256-sided proxy); first the solver on its own, then the operator's
markers (bpy.ops.object.cone_intersect), each held to the faceting-aware tolerance of
addon/raycast.py; and the deviation must shrink like 1/n^2 with the number of sides.
"""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from mathutils import Vector  # noqa: E402

from addon import raycast  # noqa: E402
from addon.solver import Cone, intersect  # noqa: E402

SIDES = [8, 16, 32, 64, 128, 256, 512]

# name: (primitive_cone_add options, object transform, parent transform or None, apply?)
VARIANTS = {
    "plain": ({}, {}, None, False),
    "moved": ({}, {"location": (3.0, -2.0, 1.0)}, None, False),
    "rotated": ({}, {"rotation": (0.4, -0.7, 1.1)}, None, False),
    "scaled": ({}, {"rotation": (0.2, 0.5, 0.0), "scale": (2.0, 0.5, 1.3)}, None, False),
    "parented": ({}, {"location": (1.0, 0.5, 0.0), "rotation": (0.0, 0.6, 0.0)},
                 {"location": (-1.0, 2.0, 0.5), "rotation": (0.3, 0.0, 0.8),
                  "scale": (1.5, 0.7, 1.1)}, False),
    "applied": ({}, {"location": (0.5, 1.0, -1.0), "rotation": (0.7, 0.2, -0.4),
                     "scale": (1.4, 1.4, 0.6)}, None, True),
    "frustum": ({"radius1": 1.0, "radius2": 0.4}, {"rotation": (0.1, 0.9, 0.0)}, None, False),
    "open": ({"end_fill_type": "NOTHING"}, {"location": (0.0, 0.0, 2.0)}, None, False),
    "open_frustum": ({"radius1": 0.5, "radius2": 1.2, "depth": 1.5, "end_fill_type": "NOTHING"},
                     {"scale": (1.0, 2.0, 1.0)}, None, False),
}


def local_cone(options) -> Cone:
    """The analytic cone of primitive_cone_add(**options) in its own (unapplied) frame."""
    depth = options.get("depth", 2.0)
    return Cone.from_rings((0, 0, -depth / 2), options.get("radius1", 1.0), (0, 0, depth / 2),
                           options.get("radius2", 0.0),
                           capped=options.get("end_fill_type", "NGON") != "NOTHING")


def transformed(cone: Cone, m: np.ndarray) -> Cone:
    """cone moved by m, which scales the plane across its axis uniformly (Ctrl+A allowed)."""
    across = np.cross(cone.axis, [1.0, 0.0, 0.0] if abs(cone.axis[0]) < 0.9 else [0, 1.0, 0])
    stretch = np.linalg.norm(m[:3, :3] @ across) / np.linalg.norm(across)
    axis_len = np.linalg.norm(m[:3, :3] @ cone.axis)
    h_min = cone.h_min * axis_len
    return Cone(m[:3, :3] @ cone.vertex + m[:3, 3], m[:3, :3] @ cone.axis,
                math.atan(cone.slope * stretch / axis_len), height=cone.height * axis_len,
                h_min=h_min, capped=cone.capped)


def build(variant: str, sides: int):
    """A mesh cone in an empty scene: (object, its analytic cone in object space)."""
    options, transform, parent, apply = VARIANTS[variant]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    transform = dict(transform)
    scale = transform.pop("scale", (1.0, 1.0, 1.0))
    bpy.ops.mesh.primitive_cone_add(vertices=sides, **options, **transform)
    obj = bpy.context.object
    obj.scale = scale  # the operator's own scale option would go into the vertices
    cone = local_cone(options)
    if parent is not None:
        rig = bpy.data.objects.new("Rig", None)
        bpy.context.scene.collection.objects.link(rig)
        rig.location, rig.rotation_euler = parent["location"], parent["rotation"]
        rig.scale = parent["scale"]
        obj.parent = rig
    bpy.context.view_layer.update()
    if apply:
        cone = transformed(cone, np.array(obj.matrix_world))
        bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
        bpy.context.view_layer.update()
    return obj, cone


def local_lines(cone: Cone, n: int, seed: int):
    """Random segments, rays and lines around a cone in its own frame, most of them hitting."""
    rng = np.random.default_rng(seed)
    top = cone.height if math.isfinite(cone.height) else 3.0
    size = top * max(cone.slope, 0.3)
    u = np.cross(cone.axis, [0.3, 0.5, 0.7])
    u /= np.linalg.norm(u)
    v = np.cross(cone.axis, u)
    h = rng.uniform(cone.h_min, top, n)
    r = rng.uniform(0, 1, n) * h * cone.slope
    phi = rng.uniform(0, 2 * np.pi, n)
    targets = (cone.vertex + h[:, None] * cone.axis
               + r[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    directions = rng.normal(size=(n, 3)) * size * rng.uniform(0.3, 3, (n, 1))
    origins = targets - directions * rng.uniform(0.5, 2.0, (n, 1))
    kind = rng.integers(0, 3, n)  # segments 0..1 (a few end inside), rays 0..inf, lines
    t_min = np.where(kind == 2, -math.inf, 0.0)
    t_max = np.where(kind == 0, rng.uniform(0.8, 3.0, n), math.inf)
    return origins, directions, t_min, t_max


def to_world(m, origins, directions):
    return origins @ m[:3, :3].T + m[:3, 3], directions @ m[:3, :3].T


def solver_vs_raycast(obj, cone: Cone, sides: int, seed=0, n=300):
    """World lines through the cone, solved in the object's frame as the add-on does."""
    m = np.array(obj.matrix_world)
    local_origins, local_directions, t_min, t_max = local_lines(cone, n, seed)
    world = to_world(m, local_origins, local_directions)
    origins, directions = to_world(np.linalg.inv(m), *world)
    hits = intersect(cone, origins, directions, t_min, t_max)
    line = np.repeat(np.arange(n), hits.count)
    points = hits.points[np.arange(2)[None, :] < hits.count[:, None]]
    caster = raycast.Caster.from_object(obj, bpy.context.evaluated_depsgraph_get())
    ray = caster.cast(origins, directions, t_min, t_max)
    return raycast.compare(cone, sides, origins, directions, t_min, t_max, line, points, ray,
                           matrix=m)


@pytest.mark.parametrize("sides", SIDES)
def test_solver_matches_the_raycast_of_blenders_cone_at_every_resolution(sides):
    obj, cone = build("plain", sides)
    result = solver_vs_raycast(obj, cone, sides, seed=sides)
    assert result.ok, result.mismatches[:3]
    assert result.matched >= 250
    assert result.grazing <= 60


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("sides", [8, 64, 512])
def test_solver_matches_the_raycast_of_transformed_frustum_and_open_cones(variant, sides):
    obj, cone = build(variant, sides)
    result = solver_vs_raycast(obj, cone, sides, seed=sides + len(variant))
    assert result.ok, (result.as_dict(), result.mismatches[:3])
    assert result.matched >= 200


def _deviation_slope(max_deviation_of) -> float:
    deviations = [max_deviation_of(n) for n in SIDES]
    slope, _ = np.polyfit(np.log(SIDES), np.log(deviations), 1)
    return slope


def clean_lines(n=200, seed=5):
    """Lines across Blender's cone well inside its body: no graze at any resolution."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.6, 1.6, n)  # heights from the apex: radius 0.3..0.8
    phi = rng.uniform(0, 2 * np.pi, n)
    inner = 0.5 * h * rng.uniform(0, 0.5, n)
    targets = np.column_stack([inner * np.cos(phi), inner * np.sin(phi), 1 - h])
    directions = rng.normal(size=(n, 3))
    return targets - 2 * directions, directions


def test_solver_deviation_from_the_raycast_shrinks_like_one_over_n_squared():
    origins, directions = clean_lines()

    def max_deviation(sides):
        obj, cone = build("plain", sides)
        hits = intersect(cone, origins, directions)
        line = np.repeat(np.arange(len(origins)), hits.count)
        points = hits.points[np.arange(2)[None, :] < hits.count[:, None]]
        ray = raycast.Caster.from_object(obj, bpy.context.evaluated_depsgraph_get()).cast(
            origins, directions)
        result = raycast.compare(cone, sides, origins, directions, -math.inf, math.inf, line,
                                 points, ray)
        assert result.ok and result.grazing == 0
        return result.max_deviation

    assert -2.5 < _deviation_slope(max_deviation) < -1.5


# --- The operator's markers -------------------------------------------------------------------

OPERATOR_CONES = [  # (name, variant, sides, world offset)
    ("Cone 8 moved", "moved", 8, (0, 0, 0)),
    ("Cone 64 scaled", "scaled", 64, (8, 0, 0)),
    ("Cone 512 parented", "parented", 512, (0, 8, 0)),
    ("Frustum 128", "frustum", 128, (8, 8, 0)),
    ("Cone 32 applied", "applied", 32, (16, 0, 0)),
    ("Open frustum 256", "open_frustum", 256, (16, 8, 0)),
]


@pytest.fixture(scope="module")
def registered():
    import addon

    addon.register()
    yield
    addon.unregister()


def operator_scene(edges_per_cone=60, seed=1):
    """Mesh cones, a spot and a cone empty apart from each other, one mesh of random edges
    around each of them and a few pointer empties; returns {cone name: (object, local Cone,
    sides)} and the edge mesh object."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    collection = bpy.context.scene.collection
    cones, segments = {}, []
    for name, variant, sides, offset in OPERATOR_CONES:
        options, transform, parent, apply = VARIANTS[variant]
        bpy.ops.mesh.primitive_cone_add(vertices=sides, **options,
                                        **{key: v for key, v in transform.items()
                                           if key != "scale"})
        obj = bpy.context.object
        obj.name = name
        obj.scale = transform.get("scale", (1, 1, 1))
        cone = local_cone(options)
        if parent is not None:
            rig = bpy.data.objects.new(f"Rig {name}", None)
            rig.empty_display_type = "CUBE"
            collection.objects.link(rig)
            rig.location, rig.rotation_euler = parent["location"], parent["rotation"]
            rig.scale = parent["scale"]
            obj.parent = rig
            rig.location = np.add(parent["location"], offset)
        else:
            obj.location = np.add(obj.location, offset)
        bpy.context.view_layer.update()
        if apply:
            cone = transformed(cone, np.array(obj.matrix_world))
            bpy.ops.object.select_all(action="DESELECT")
            obj.select_set(True)
            bpy.context.view_layer.objects.active = obj
            bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
            bpy.context.view_layer.update()
        cones[name] = (obj, cone, sides)
    spot = bpy.data.objects.new("Spot", bpy.data.lights.new("Spot", "SPOT"))
    spot.data.spot_size = 0.8
    spot.location, spot.rotation_euler = (0, -8, 2), (0.3, 0.2, 0)
    collection.objects.link(spot)
    cones["Spot"] = (spot, Cone((0, 0, 0), (0, 0, -1), spot.data.spot_size / 2), 256)
    empty = bpy.data.objects.new("Cone empty", None)
    empty.empty_display_type, empty.empty_display_size = "CONE", 1.5
    empty.location, empty.rotation_euler = (8, -8, 0), (0.5, 0, 0.3)
    collection.objects.link(empty)
    cones["Cone empty"] = (empty, Cone.from_apex_base((0, 3.0, 0), (0, 0, 0), 1.5), 256)
    bpy.context.view_layer.update()
    for k, (obj, cone, _) in enumerate(cones.values()):
        m = np.array(obj.matrix_world)
        shown = cone if math.isfinite(cone.height) else Cone(cone.vertex, cone.axis, cone.angle,
                                                              height=4.0)
        o, d, _, t_max = local_lines(shown, edges_per_cone, seed + k)
        o, d = to_world(m, o, d * np.minimum(t_max, 3.0)[:, None])
        segments.extend(zip(o, o + d, strict=True))
    mesh = bpy.data.meshes.new("Edges")
    mesh.from_pydata([tuple(p) for seg in segments for p in seg],
                     [(2 * i, 2 * i + 1) for i in range(len(segments))], [])
    edges = bpy.data.objects.new("Edges", mesh)
    collection.objects.link(edges)
    for k, (obj, cone, _) in enumerate(cones.values()):
        # A pointer from beyond the base up the axis, a little aside: through the cone.
        m = np.array(obj.matrix_world)
        top = cone.height if math.isfinite(cone.height) else 3.0
        aside = np.cross(cone.axis, [0.3, 0.5, 0.7])
        start = cone.vertex + (top + 1.0) * cone.axis + 0.1 * top * cone.slope * aside
        pointer = bpy.data.objects.new(f"Pointer {k}", None)
        pointer.empty_display_type = "SINGLE_ARROW"
        collection.objects.link(pointer)
        pointer.location = m[:3, :3] @ start + m[:3, 3]
        pointer.rotation_mode = "QUATERNION"
        pointer.rotation_quaternion = Vector(m[:3, :3] @ -cone.axis).to_track_quat("Z", "Y")
    bpy.context.view_layer.update()
    return cones, edges


def line_sources(scene, skip):
    """World lines of every line source (all but skip): {name: (origins, directions, t_min,
    t_max)}."""
    out = {}
    for obj in scene.objects:
        if obj.name in skip:
            continue
        m = np.array(obj.matrix_world)
        if obj.type == "MESH":
            co = np.array([v.co[:] for v in obj.data.vertices]) @ m[:3, :3].T + m[:3, 3]
            pairs = np.array([e.vertices[:] for e in obj.data.edges])
            n = len(pairs)
            out[obj.name] = (co[pairs[:, 0]], co[pairs[:, 1]] - co[pairs[:, 0]], np.zeros(n),
                             np.ones(n))
        elif obj.type == "EMPTY":
            out[obj.name] = (m[None, :3, 3], m[None, :3, 2], np.zeros(1), np.full(1, math.inf))
    return out


def run_operator(cones):
    scene = bpy.context.scene
    for obj in scene.objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = scene.objects["Edges"]
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    return [m for m in bpy.data.collections["Cone Hits"].objects]


def markers_vs_raycast(cones, markers, move=None, drop=None):
    """One PairResult per (cone, line source), the markers' world locations as analytic hits.
    move: (marker number, world offset) to displace; drop: a marker number to leave out."""
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    sources = line_sources(scene, set(cones) | {m.name for m in markers})
    located = []
    for k, marker in enumerate(markers):
        if k == drop:
            continue
        where = np.array(marker.matrix_world.translation)
        if move is not None and k == move[0]:
            where = where + move[1]
        located.append((marker["cone"], marker["source"], int(marker["index"]), where))
    results = []
    for name, (obj, cone, sides) in cones.items():
        m = np.array(obj.matrix_world)
        inverse = np.linalg.inv(m)
        for source, (o, d, t_min, t_max) in sources.items():
            lo, ld = to_world(inverse, o, d)
            if obj.type == "MESH":
                ray = raycast.Caster.from_object(obj, depsgraph).cast(lo, ld, t_min, t_max)
            else:
                ray = raycast.cast_proxy(cone, sides, lo, ld, t_min, t_max)
            mine = [(max(i, 0), p) for c, s, i, p in located if c == name and s == source]
            rows = np.array([i for i, _ in mine], dtype=np.int64)
            points = np.array([p for _, p in mine]).reshape(-1, 3) @ inverse[:3, :3].T
            points += inverse[:3, 3]
            results.append(raycast.compare(cone, sides, lo, ld, t_min, t_max, rows, points, ray,
                                           matrix=m, names=(name, source)))
    return results


def test_operator_markers_match_the_raycast_on_every_cone_source(registered):
    cones, _ = operator_scene()
    markers = run_operator(cones)
    results = markers_vs_raycast(cones, markers)
    assert all(r.ok for r in results), [r.as_dict() for r in results if not r.ok]
    by_cone = {}
    for r in results:
        by_cone[r.cone] = by_cone.get(r.cone, 0) + r.matched
    assert min(by_cone.values()) >= 20, by_cone  # every cone is really exercised
    assert sum(r.analytic_hits for r in results) == len(markers)


def test_operator_marker_moved_by_1e_3_or_dropped_fails_the_comparison(registered):
    cones, _ = operator_scene()
    markers = run_operator(cones)
    assert all(r.ok for r in markers_vs_raycast(cones, markers))
    # A marker on the 512-sided cone well inside the tolerance of a crossing (not grazing).
    pick = next(k for k, m in enumerate(markers)
                if m["cone"] == "Cone 512 parented" and m["kind"] == "CROSSING")
    for move in ((pick, np.array([1e-3, 0, 0])), (pick, np.array([0, 0, -1e-3]))):
        assert not all(r.ok for r in markers_vs_raycast(cones, markers, move=move))
    assert not all(r.ok for r in markers_vs_raycast(cones, markers, drop=pick))

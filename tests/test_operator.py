"""bpy.ops.object.cone_intersect end to end: every cone source and line source, both marker
types, edit mode, replace, merge and each bad-input path with its report.

How reports are checked headless: an ERROR report makes bpy.ops raise RuntimeError carrying the
message (and the operator returns {'CANCELLED'}); INFO and WARNING reports are printed by
Blender to stdout in background mode, so pytest's capfd fixture reads them."""

import math
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon.cones import read_cone  # noqa: E402
from addon.lines import read_lines  # noqa: E402
from addon.markers import scene_collection, tagged  # noqa: E402
from addon.solver import Kind, intersect  # noqa: E402
from tests import scenes  # noqa: E402

pytestmark = pytest.mark.usefixtures("scene")  # registered add-on, fresh scene: conftest.py


def analytic(cone_obj, line_obj, **options):
    """The solver's own answer for one pair, straight from intersect() in the cone's frame."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    found = read_cone(cone_obj, depsgraph)
    (batch,), _ = read_lines([line_obj], depsgraph, **options)
    inverse = np.linalg.inv(found.matrix_world)
    hits = intersect(found.cone, batch.origins @ inverse[:3, :3].T + inverse[:3, 3],
                     batch.directions @ inverse[:3, :3].T, batch.t_min, batch.t_max)
    rows, ends = np.nonzero(np.isfinite(hits.t))
    points = batch.origins[rows] + hits.t[rows, ends, None] * batch.directions[rows]
    return points, hits.t[rows, ends], batch.index[rows], hits.kind[rows]


def marker_points(found):
    return np.array([m.matrix_world.translation[:] for m in found]).reshape(-1, 3)


def assert_same_points(got, want):
    assert len(got) == len(want) > 2
    # Pair by nearest neighbour (sorting would trip over float32 noise in the markers).
    gaps = np.linalg.norm(got[:, None] - want[None], axis=2)
    nearest = gaps.argmin(axis=1)
    assert sorted(nearest.tolist()) == list(range(len(want)))
    assert gaps[np.arange(len(got)), nearest].max() < 1e-6


def lines_through(obj, n=40, seed=0, reach=1.5):
    """A mesh of n random edges around the origin of obj's world position."""
    rng = np.random.default_rng(seed)
    centre = np.array(obj.matrix_world.translation)
    starts = centre + rng.normal(size=(n, 3)) * reach
    ends = centre + rng.normal(size=(n, 3)) * reach
    return scenes.add_edges("Edges", starts, ends)


CONE_SOURCES = {
    "mesh moved": lambda: scenes.add_cone(location=(2, 1, 0)),
    "mesh rotated": lambda: scenes.add_cone(rotation=(0.6, 0.2, 1.0)),
    "mesh non-uniform": lambda: scenes.add_cone(scale=(1, 2.5, 0.5), rotation=(0.3, 0, 0)),
    "mesh applied": lambda: scenes.add_cone(location=(1, 1, 1), rotation=(1, 2, 3),
                                            scale=(1.5, 1.5, 1.5), apply=True),
    "frustum open": lambda: scenes.add_cone(radius2=0.4, fill="NOTHING"),
    "frustum trifan": lambda: scenes.add_cone(radius1=0.3, radius2=1.2, fill="TRIFAN"),
    "spot": lambda: scenes.add_spot(location=(0, 0, 2), rotation=(0.2, 0, 0)),
    "cone empty": lambda: scenes.add_empty(display_type="CONE", size=1.2, rotation=(0.4, 0, 0)),
}


def parented():
    rig = scenes.add_empty("Rig", location=(1, 0, 0), rotation=(0, 0.5, 0), scale=(1, 2, 1))
    obj = scenes.add_cone()
    obj.parent = rig
    bpy.context.view_layer.update()
    return obj


CONE_SOURCES["mesh parented"] = parented


@pytest.mark.parametrize("source", CONE_SOURCES)
def test_empty_markers_sit_at_the_solvers_hits_for_every_cone_source(source):
    cone = CONE_SOURCES[source]()
    edges = lines_through(cone, n=150)
    scenes.select(cone, edges)
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    found = scenes.markers()
    points, t, index, _ = analytic(cone, edges)
    assert_same_points(marker_points(found), points)
    assert {m["cone"] for m in found} == {cone.name} and {m["source"] for m in found} == {"Edges"}
    got = sorted((m["t"], m["index"]) for m in found)
    want = sorted(zip(t.tolist(), index.tolist(), strict=True))
    assert [i for _, i in got] == [i for _, i in want]
    np.testing.assert_allclose([t for t, _ in got], [t for t, _ in want], atol=1e-9)
    assert all(cone.name in m.name and "Edges" in m.name for m in found)
    assert {m["kind"] for m in found} <= {k.name for k in Kind}


@pytest.mark.parametrize("edge_mode", ["SEGMENT", "RAY", "LINE"])
def test_each_edge_mode_marks_the_solvers_hits(edge_mode):
    cone = scenes.add_cone()
    edges = lines_through(cone, n=30, seed=3, reach=1.0)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(edge_mode=edge_mode)
    assert_same_points(marker_points(scenes.markers()), analytic(cone, edges,
                                                                  edge_mode=edge_mode)[0])


@pytest.mark.parametrize(("empty_mode", "axis", "t"), [
    ("RAY", "Z", [2.0, 3.8]), ("RAY", "-Z", []), ("LINE", "-Z", [-3.8, -2.0]), ("RAY", "Y", [])])
def test_pointer_empties_follow_their_axis_and_mode(empty_mode, axis, t):
    # From (0.1, 0, -3) up the default cone: in through the base at z = -1, out of the side
    # where its radius (1 - z) / 2 is 0.1, at z = 0.8.
    cone = scenes.add_cone()
    pointer = scenes.add_empty("Pointer", location=(0.1, 0, -3))
    scenes.select(cone, pointer)
    bpy.ops.object.cone_intersect(empty_mode=empty_mode, empty_axis=axis)
    found = scenes.markers()
    assert sorted(m["t"] for m in found) == pytest.approx(t, abs=1e-6)  # float32 location
    assert {m["index"] for m in found} <= {-1}


def test_vertices_markers_carry_point_attributes():
    cone = scenes.add_cone()
    spot = scenes.add_spot(location=(0, 0, 4))
    edges = lines_through(cone, n=50, seed=4)
    scenes.select(cone, spot, edges)
    assert bpy.ops.object.cone_intersect(marker_type="VERTICES") == {"FINISHED"}
    (obj,) = scenes.markers()
    mesh = obj.data
    co = np.array([v.co[:] for v in mesh.vertices])
    want = np.vstack([analytic(cone, edges)[0], analytic(spot, edges)[0]])
    assert_same_points(co, want)

    def values(name):
        attribute = mesh.attributes[name]
        return np.array([d.value for d in attribute.data])

    cones = list(obj["cones"])
    assert sorted(cones) == ["Cone", "Spot"] and list(obj["sources"]) == ["Edges"]
    assert set(values("cone").tolist()) == {0, 1} and set(values("source").tolist()) == {0}
    assert set(values("kind").tolist()) <= {int(k) for k in Kind}
    np.testing.assert_allclose(co, np.array(mesh.vertices[0].co)[None] * 0 + co)
    on = values("cone") == cones.index("Cone")
    assert sorted(values("t")[on]) == pytest.approx(sorted(analytic(cone, edges)[1]), abs=1e-6)


def test_edit_mode_uses_selected_edges_and_keeps_cones_in_edit_mode_as_cones():
    cone = scenes.add_cone()
    a = scenes.add_edges("A", [(-3, 0, 0), (-3, 0, 0.5)], [(3, 0, 0), (3, 0, 0.5)])
    b = scenes.add_edges("B", [(0, -3, -0.5)], [(0, 3, -0.5)])
    spot = scenes.add_spot(location=(0, 0, 5))
    scenes.edit_mode(cone, a, b, select_edges={a: [1], b: [0]})
    spot.select_set(True)
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    assert bpy.context.mode == "EDIT_MESH"
    found = scenes.markers()
    pairs = sorted((m["cone"], m["source"], m["index"]) for m in found)
    assert pairs == [("Cone", "A", 1)] * 2 + [("Cone", "B", 0)] * 2 + [("Spot", "A", 1)] * 2 + [
        ("Spot", "B", 0)] * 2
    hit = [m for m in found if m["cone"] == "Cone" and m["source"] == "A"]
    assert sorted(m.location.x for m in hit) == pytest.approx([-0.25, 0.25], abs=1e-6)
    bpy.ops.object.mode_set(mode="OBJECT")


def test_edit_mode_takes_the_edges_where_the_active_shape_key_shows_them():
    # Edit mode shows and edits the active shape key; the mesh's own vertices keep the
    # reference key's positions (z = 0 here), where no edge is drawn.
    cone = scenes.add_cone()
    rails = scenes.add_edges("Rails", [(-3, 0, 0)], [(3, 0, 0)])
    rails.shape_key_add(name="Basis")
    raised = rails.shape_key_add(name="Raised")
    for point in raised.data:
        point.co.z = 0.5
    rails.active_shape_key_index = 1
    scenes.edit_mode(cone, rails, select_edges={cone: [], rails: [0]})
    bpy.ops.transform.translate(value=(0, 0.2, 0))  # in the edit mesh only, not yet written
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    # On the side of Blender's default cone at z = 0.5 (radius 0.25), at y = 0.2: x = +-0.15.
    assert sorted(tuple(m.location) for m in scenes.markers()) == [
        pytest.approx((-0.15, 0.2, 0.5), abs=1e-6), pytest.approx((0.15, 0.2, 0.5), abs=1e-6)]


def test_edit_mode_also_takes_selected_objects_that_are_not_in_edit_mode():
    # An empty selected beside the edited mesh is a line, as in object mode (README).
    cone = scenes.add_cone()
    a = scenes.add_edges("A", [(-3, 0, 0)], [(3, 0, 0)])
    pointer = scenes.add_empty("Pointer", location=(0.2, 0, 3))
    scenes.edit_mode(cone, a, select_edges={a: []})
    pointer.select_set(True)
    assert bpy.ops.object.cone_intersect(empty_mode="LINE") == {"FINISHED"}
    assert sorted((m["source"], m["index"]) for m in scenes.markers()) == [("Pointer", -1)] * 2
    bpy.ops.object.mode_set(mode="OBJECT")


def test_running_twice_with_replace_leaves_the_same_markers():
    cone = scenes.add_cone()
    edges = lines_through(cone)
    user = scenes.add_empty("Mine")
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    first = sorted(tuple(p) for p in marker_points(scenes.markers()))
    bpy.data.collections["Cone Hits"].objects.link(user)
    bpy.ops.object.cone_intersect()
    assert sorted(tuple(p) for p in marker_points(scenes.markers())) == first
    assert "Mine" in bpy.data.collections["Cone Hits"].objects
    bpy.ops.object.cone_intersect(replace=False)
    assert len(scenes.markers()) == 2 * len(first)


def test_collection_is_created_linked_and_reused_by_name():
    cone = scenes.add_cone()
    edges = lines_through(cone)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(collection="My Hits")
    collection = bpy.data.collections["My Hits"]
    assert collection.name in bpy.context.scene.collection.children
    assert scenes.markers("My Hits") and not scenes.markers()


# Longer than Blender's ID name limit: 63 bytes of UTF-8 up to 4.5, 255 from 5.0. Blender cuts
# the Cyrillic ones inside a two-byte character, and drops that character.
LONG_NAMES = {
    "ascii 64 bytes": "Markers for the lighting review of sequence 042 shot 0100 take 3",
    "cyrillic 66 bytes": "Маркеры пересечений конуса с лучами",
    "ascii 324 bytes": " ".join(["Markers for the lighting review of sequence 042 shot 0100"] * 5),
    "cyrillic 400 bytes": "ё" * 200,
}


@pytest.mark.parametrize("name", LONG_NAMES.values(), ids=LONG_NAMES)
def test_a_collection_name_over_blenders_limit_is_found_again(name, capfd):
    cone = scenes.add_cone()
    edges = lines_through(cone, n=30, seed=3)
    scenes.select(cone, edges)
    before = set(bpy.data.collections)
    for _ in range(2):
        assert bpy.ops.object.cone_intersect(collection=name) == {"FINISHED"}
    (collection,) = set(bpy.data.collections) - before
    assert name.startswith(collection.name)
    if len(name.encode()) > 255:
        assert collection.name != name  # cut by every Blender: the case under test
    made = tagged(collection)
    assert len(made) == len({m.name for m in made}) == len(analytic(cone, edges)[0])
    capfd.readouterr()
    assert bpy.ops.object.cone_hits_clear(collection=name) == {"FINISHED"}
    assert f"Info: Removed {len(made)} markers" in capfd.readouterr().out
    assert tagged(collection) == []


def test_merge_distance_joins_close_hits_of_one_cone():
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0), (-3, 0.001, 0)], [(3, 0, 0), (3, 0.001, 0)])
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(merge_distance=0.01)
    assert sorted(marker_points(scenes.markers())[:, 0]) == pytest.approx([-0.5, 0.5], abs=1e-6)


def test_clear_markers_removes_only_tagged_objects():
    cone = scenes.add_cone()
    edges = lines_through(cone)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(marker_type="VERTICES")
    bpy.data.collections["Cone Hits"].objects.link(scenes.add_empty("Mine"))
    meshes = len(bpy.data.meshes)
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    assert scenes.markers() == [] and "Mine" in bpy.data.objects
    assert len(bpy.data.meshes) == meshes - 1


def delete_like_the_outliner(collection):
    """The Outliner's Delete of a collection (seen in Blender 3.4's UI, in tests/ui's virtual
    screen): its objects move to its parent collections, and it goes. Headless, the Outliner's
    operator has no tree to act on."""
    parents = [parent for parent in (bpy.context.scene.collection, *bpy.data.collections)
               if collection.name in parent.children]
    for obj in collection.objects:
        for parent in parents:
            parent.objects.link(obj)
    bpy.data.collections.remove(collection)


def every_marker():
    return sorted(obj.name for obj in bpy.data.objects if obj.get("cone_hits_marker") == 1)


# Not bpy.data.collections.remove itself: bound to the file read when the module was imported,
# which read_factory_settings() frees.
DELETIONS = {"outliner": delete_like_the_outliner,
             "data remove": lambda collection: bpy.data.collections.remove(collection)}


@pytest.mark.parametrize("delete", DELETIONS.values(), ids=DELETIONS)
@pytest.mark.parametrize("marker_type", ["EMPTY", "VERTICES"])
def test_markers_of_a_deleted_collection_are_replaced_and_cleared(delete, marker_type):
    # Deleting the markers' collection moved its markers to its parent (the Outliner) or to
    # none (collections.remove()): Replace and Clear Markers saw only the new collection, so
    # every run piled up more markers, and the new ones took .001 names.
    cone = scenes.add_cone()
    edges = lines_through(cone, n=30, seed=3)
    outer = bpy.data.collections.new("Shots")
    bpy.context.scene.collection.children.link(outer)
    hits = bpy.data.collections.new("Cone Hits")
    outer.children.link(hits)
    mine = scenes.add_empty("Mine")
    hits.objects.link(mine)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(marker_type=marker_type)
    first = every_marker()
    assert first and first == sorted(m.name for m in scenes.markers())
    delete(hits)
    assert every_marker() == first  # the markers outlive their collection
    assert bpy.ops.object.cone_intersect(marker_type=marker_type) == {"FINISHED"}
    assert every_marker() == first == sorted(m.name for m in scenes.markers())
    assert bpy.data.collections["Cone Hits"].name in bpy.context.scene.collection.children
    delete(bpy.data.collections["Cone Hits"])
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    assert every_marker() == [] and "Mine" in bpy.data.objects


def test_markers_of_a_renamed_or_other_collection_are_kept():
    # A collection renamed to keep its markers, or another one named in the redo panel, is a
    # set of markers of its own: replacing or clearing those of "Cone Hits" leaves it alone.
    cone = scenes.add_cone()
    scenes.select(cone, lines_through(cone, n=30, seed=3))
    bpy.ops.object.cone_intersect()
    bpy.data.collections["Cone Hits"].name = "Kept"
    bpy.ops.object.cone_intersect(collection="Other")
    kept, other = scenes.markers("Kept"), scenes.markers("Other")
    bpy.ops.object.cone_intersect()
    bpy.ops.object.cone_hits_clear()
    assert scenes.markers() == [] and kept == scenes.markers("Kept") and kept
    assert other == scenes.markers("Other") and len(other) == len(kept)


def test_a_run_in_another_scene_keeps_the_first_scenes_markers():
    # The markers' collection was looked up by name in the whole file: a run in a second scene
    # linked the first one's collection into it and replaced that scene's markers with its own.
    first_scene = bpy.context.scene
    cone = scenes.add_cone()
    rail = scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.select(cone, rail)
    bpy.ops.object.cone_intersect()
    first = sorted(m.name for m in scenes.markers())
    window = bpy.context.window_manager.windows[0]
    shot = bpy.data.scenes.new("Shot 2")
    window.scene = shot
    try:
        other = bpy.data.objects.new("Cone B", cone.data)
        rail_b = bpy.data.objects.new("Rail B", rail.data)
        for obj in (other, rail_b):
            shot.collection.objects.link(obj)
        rail_b.location.z = 0.5
        bpy.context.view_layer.update()
        for _ in range(2):  # the second run finds its own collection again
            scenes.select(other, rail_b)
            assert bpy.ops.object.cone_intersect() == {"FINISHED"}
        assert sorted(m.name for m in scenes.markers()) == first  # scene 1's, untouched
        assert "Cone Hits" not in shot.collection.children
        mine = scene_collection(shot, "Cone Hits")
        assert mine.name == "Cone Hits.001" and mine.name in shot.collection.children
        assert len(tagged(mine)) == 2 and {m["cone"] for m in tagged(mine)} == {"Cone B"}
        assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
        assert tagged(mine) == [] and sorted(m.name for m in scenes.markers()) == first
    finally:
        window.scene = first_scene


def test_a_collection_unlinked_from_every_scene_is_taken_back():
    cone = scenes.add_cone()
    scenes.select(cone, scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)]))
    bpy.ops.object.cone_intersect()
    hits = bpy.data.collections["Cone Hits"]
    bpy.context.scene.collection.children.unlink(hits)
    bpy.ops.object.cone_intersect()
    assert hits.name in bpy.context.scene.collection.children
    assert [c.name for c in bpy.data.collections] == ["Cone Hits"] and len(tagged(hits)) == 2


@pytest.mark.parametrize("kind", ["linked", "override"])
def test_a_linked_or_overridden_collection_of_the_name_is_left_alone(kind, tmp_path):
    # Blender links no object into either: a scene's override named "Cone Hits" failed the run
    # with a traceback, after making a marker it left in no collection.
    held = scenes.add_empty("Held")
    library_collection = bpy.data.collections.new("Cone Hits")
    scenes.move_to_collection(held, library_collection)
    theirs = scenes.linked_back(library_collection, str(tmp_path / "library.blend"))
    if kind == "override":
        theirs = theirs.override_hierarchy_create(bpy.context.scene, bpy.context.view_layer)
        assert theirs.override_library is not None and theirs.library is None
    assert theirs in bpy.context.scene.collection.children.values()
    cone = scenes.add_cone()
    rail = scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)])
    for marker_type in ("EMPTY", "VERTICES", "EMPTY"):
        scenes.select(cone, rail)
        assert bpy.ops.object.cone_intersect(marker_type=marker_type) == {"FINISHED"}
        mine = scene_collection(bpy.context.scene, "Cone Hits")
        assert mine not in (None, theirs) and mine.library is None
        assert mine.override_library is None
        assert len(tagged(mine)) == (1 if marker_type == "VERTICES" else 2)
    # No marker outside it, and the other collection holds only what it held.
    assert all(m.users_collection == (mine,) for m in bpy.data.objects if m.get("cone_hits_marker"))
    assert [o.name for o in theirs.objects] == ["Held"]
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    assert tagged(mine) == [] and [o.name for o in theirs.objects] == ["Held"]


def test_markers_linked_from_a_library_are_the_librarys_and_left_as_they_are(tmp_path):
    # Blender saves no change to linked data: refilled in place, a linked marker sat on the new
    # hit until the file was saved and reopened, then on the library's hit again.
    cone = scenes.add_cone()
    scenes.select(cone, scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)]))
    bpy.ops.object.cone_intersect()
    library = str(tmp_path / "library.blend")
    bpy.data.libraries.write(library, set(scenes.markers()))
    scenes.reset()
    with bpy.data.libraries.load(library, link=True) as (_source, target):
        target.objects = ["Hit Cone x Rail 0", "Hit Cone x Rail 1"]
    hits = bpy.data.collections.new("Cone Hits")
    bpy.context.scene.collection.children.link(hits)
    for linked in target.objects:
        hits.objects.link(linked)
    theirs = {o.name_full: tuple(o.location) for o in target.objects}
    cone = scenes.add_cone()
    rail = scenes.add_edges("Rail", [(-3, 0.2, 0)], [(3, 0.2, 0)])
    scenes.select(cone, rail)
    want = analytic(cone, rail)[0]
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    hits = bpy.data.collections["Cone Hits"]
    mine = [o for o in hits.objects if o.library is None]
    gaps = np.linalg.norm(marker_points(mine)[:, None] - want[None], axis=2)
    assert len(mine) == len(want) == 2 and gaps.min(axis=1).max() < 1e-6
    assert {o.name_full: tuple(o.location) for o in hits.objects if o.library} == theirs
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    assert {o.name_full for o in hits.objects} == set(theirs)


@pytest.mark.parametrize("taken", ["renamed collection", "user object"])
def test_markers_whose_names_are_taken_are_refilled_without_renaming(taken):
    # With their names held by the markers of a renamed collection, or by a user's object,
    # Blender names new markers "... 0.001": every re-run then renamed every marker (the slow
    # path) and the suffixes moved from marker to marker.
    cone = scenes.add_cone()
    scenes.select(cone, lines_through(cone, n=30, seed=3))
    if taken == "user object":
        scenes.add_empty("Hit Cone x Edges 1")
    else:
        bpy.ops.object.cone_intersect()
        bpy.data.collections["Cone Hits"].name = "Kept"
    bpy.ops.object.cone_intersect()
    made = {m.name: m.as_pointer() for m in scenes.markers()}
    assert any(name.endswith(".001") for name in made)
    bpy.ops.object.cone_intersect()
    assert {m.name: m.as_pointer() for m in scenes.markers()} == made
    taker = bpy.data.collections.get("Kept")
    bpy.data.batch_remove(taker.objects if taker else [bpy.data.objects["Hit Cone x Edges 1"]])
    bpy.ops.object.cone_intersect()
    assert {m.name.removesuffix(".001"): m.as_pointer() for m in scenes.markers()} == {
        name.removesuffix(".001"): pointer for name, pointer in made.items()}
    assert not any(m.name.endswith(".001") for m in scenes.markers())  # the names are free


def test_success_reports_hits_lines_and_cones(capfd):
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0), (-3, 5, 0)], [(3, 0, 0), (3, 5, 0)])
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    assert "Info: 2 hits from 2 lines on 1 cone" in capfd.readouterr().out


def test_partly_bad_input_warns_with_counts_and_does_the_rest(capfd):
    cone = scenes.add_cone()
    flat = scenes.add_spot("Flat", spot_size=math.pi)
    squashed = scenes.add_cone("Squashed", location=(5, 0, 0), scale=(1, 0, 1))
    edges = scenes.add_edges("Edges", [(-3, 0, 0), (1, 1, 1), (0, 0, 0)],
                             [(3, 0, 0), (1, 1, 1), (np.nan, 0, 0)])
    scenes.select(cone, flat, squashed, edges)
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Warning: 2 hits from 1 line on 1 cone; skipped " in out
    for part in ("1 zero-length edges", "1 non-finite coordinates",
                 "cone Flat: not an acute cone", "cone Squashed: zero or singular scale"):
        assert part in out
    assert len(scenes.markers()) == 2


@pytest.mark.parametrize(("hide", "reason"), [
    ("exclude", "excluded from the view layer"), ("hide_viewport", "hidden in the viewport")])
def test_markers_made_in_a_collection_out_of_sight_are_a_warning(hide, reason, capfd):
    # The markers of an excluded or hidden collection are made but not drawn: the INFO report
    # alone read like a run that found hits and made nothing.
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    layer = bpy.context.view_layer.layer_collection.children["Cone Hits"]
    setattr(layer, hide, True)
    capfd.readouterr()
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    out = capfd.readouterr().out
    assert f"Warning: 2 hits from 1 line on 1 cone; the markers' collection Cone Hits is {reason}" \
        in out
    assert len(scenes.markers()) == 2
    setattr(layer, hide, False)
    bpy.ops.object.cone_intersect()
    assert "Info: 2 hits from 1 line on 1 cone\n" in capfd.readouterr().out


def with_settings():
    """The objects holding an Object.cone_hits group (an ID property, saved with the file)."""
    return {obj.name for obj in bpy.data.objects if obj.is_property_set("cone_hits")}


def assert_cancelled_without_change(match):
    before = (len(bpy.data.objects), len(bpy.data.collections), with_settings())
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.object.cone_intersect()
    assert (len(bpy.data.objects), len(bpy.data.collections), with_settings()) == before


def test_a_run_gives_no_object_it_reads_a_settings_group():
    # Reading Object.cone_hits creates the group: every object a run looked at came out of a
    # cancelled run with one, saved with the file.
    spot = scenes.add_spot(location=(0, 0, 2))
    scenes.select(scenes.add_cone(), spot, scenes.add_empty("Pointer", location=(0.1, 0, 3)),
                  scenes.add_edges("Edges", [(-2, 0, 0.5)], [(2, 0, 0.5)]))
    bpy.ops.object.cone_intersect()
    assert tagged(scene_collection(bpy.context.scene, "Cone Hits")) and not with_settings()
    spot.cone_hits.spot_length = 2.0  # (a spot's length is read where it is set)
    assert read_cone(spot).cone.height == 2.0


def test_no_cone_is_an_error_that_changes_nothing():
    scenes.select(scenes.add_edges("Edges", [(0, 0, 0)], [(1, 0, 0)]))
    assert_cancelled_without_change("No usable cone")
    scenes.select()
    assert_cancelled_without_change(r"No usable cone among the selected objects \(nothing is "
                                    r"selected\)")


def test_no_cone_error_says_why_the_selected_meshes_are_not_cones():
    # A mesh meant as a cone that the fit refuses is silently a line source; the error said
    # only "No usable cone", with no hint why the user's cone was not one.
    bpy.ops.mesh.primitive_cylinder_add()
    bpy.context.active_object.name = "Column"
    bevelled = scenes.add_cone("Bevelled")
    bevelled.modifiers.new("Bevel", "BEVEL")
    scenes.select(bpy.data.objects["Column"], bevelled, scenes.add_empty("Pointer"))
    assert_cancelled_without_change(
        r"No usable cone among the selected objects \(.*Column: not a cone "
        r"\(two rings of equal radii \(a cylinder")
    assert_cancelled_without_change(r"Bevelled: not a cone \(")
    many = [scenes.add_edges(f"Edges {i}", [(0, 0, 0)], [(1, 0, 0)]) for i in range(5)]
    scenes.select(*many)
    assert_cancelled_without_change(r"not a cone.*; 2 more meshes\)$")


def test_only_unusable_cones_is_an_error_naming_them():
    scenes.select(scenes.add_spot(spot_size=math.pi), scenes.add_empty("Pointer"))
    assert_cancelled_without_change("No usable cone.*Spot: not an acute cone")


def test_no_line_is_an_error_that_changes_nothing():
    scenes.select(scenes.add_cone())
    assert_cancelled_without_change("No line among the selected objects")
    # A cone's own edges are no lines: the error says why two mesh cones make none.
    scenes.select(scenes.add_cone("A"), scenes.add_cone("B", location=(3, 0, 0)))
    assert_cancelled_without_change(r"No line among the selected objects \(every selected "
                                    r"object is a cone: select meshes with edges, or empties\)$")


def test_only_zero_length_edges_is_a_no_line_error_with_the_count():
    edges = scenes.add_edges("Edges", [(0, 0, 0)], [(0, 0, 0)])
    scenes.select(scenes.add_cone(), edges)
    assert_cancelled_without_change("No line.*1 zero-length edges")


def test_operator_is_in_the_object_and_edge_menus_and_registered_for_search():
    assert bpy.ops.object.cone_intersect.get_rna_type().name == "Cone Intersect"
    for menu in ("VIEW3D_MT_object", "VIEW3D_MT_edit_mesh_edges"):
        drawn = getattr(bpy.types, menu)._dyn_ui_initialize()
        assert any(getattr(f, "__module__", "").startswith("addon") for f in drawn), menu
    assert {"REGISTER", "UNDO"} <= set(bpy.ops.object.cone_intersect.bl_options)


def test_verify_reports_agreement_with_the_raycast(capfd):
    cone = scenes.add_cone(vertices=32, rotation=(0.3, 0.1, 0))
    edges = lines_through(cone, n=80, seed=8)
    scenes.select(cone, edges)
    assert bpy.ops.object.cone_hits_verify() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Info: Raycast agrees: " in out and " hits match the raycast on 1 pair " in out
    # (A grazing line's hits are not compared: the count of them says so, as lines.)
    assert re.search(r"of tolerance; \d+ grazing lines? not compared\)", out), out
    # Hits mid-facet lie a hair within their tolerance (the facet gap): below 1, not "1.00".
    from addon import raycast

    worst = max(r.worst_ratio for r in raycast.verify(bpy.context))
    assert 0.995 < worst < 1
    assert "(worst deviation 0.99 of tolerance; " in out
    # With no grazing line, nothing is said of them ("0 grazing lines not compared" was).
    scenes.select(cone, scenes.add_edges("Beam", [(-3, 0.05, 0.1)], [(3, 0.05, 0.1)]))
    assert bpy.ops.object.cone_hits_verify() == {"FINISHED"}
    assert re.search(r"Raycast agrees: 2 hits match the raycast on 1 pair \(worst deviation "
                     r"\d\.\d\d of tolerance\)\n", capfd.readouterr().out)


@pytest.mark.parametrize(("ratio", "text"), [(0.9993, "0.99"), (0.5, "0.50"), (1.0, "1.00"),
                                             (1.001, "1.01"), (1.2, "1.20"), (0.0, "0.00"),
                                             (0.29, "0.29")])
def test_verify_rounds_its_ratio_away_from_the_limit(ratio, text):
    from addon.operators import _ratio_text

    assert _ratio_text(ratio) == text


def test_verify_without_a_cone_is_an_error():
    scenes.select(scenes.add_edges("Edges", [(0, 0, 0)], [(1, 0, 0)]))
    with pytest.raises(RuntimeError, match="Nothing to verify"):
        bpy.ops.object.cone_hits_verify()


@pytest.mark.parametrize(("first", "second"), [("LINE", "SEGMENT"), ("SEGMENT", "LINE")])
def test_replacing_with_fewer_or_more_hits_leaves_exactly_the_new_markers(first, second):
    cone = scenes.add_cone()
    edges = lines_through(cone, n=60, seed=11, reach=1.0)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(edge_mode=first)
    moved = scenes.markers()[0]
    moved.rotation_euler = (1, 2, 3)  # a user's change to an old marker does not survive
    bpy.ops.object.cone_intersect(edge_mode=second, display_type="SPHERE")
    found = scenes.markers()
    assert_same_points(marker_points(found), analytic(cone, edges, edge_mode=second)[0])
    assert {m.empty_display_type for m in found} == {"SPHERE"}
    assert all(np.allclose(m.matrix_world.to_3x3(), np.eye(3)) for m in found)
    assert len({m.name for m in found}) == len(found)


def test_replacing_puts_every_marker_on_its_hit_whatever_was_done_to_the_old_ones():
    # Old markers are refilled in place: a constraint, keyframes, a delta transform, hiding or
    # instancing a user gave one stayed, and kept the refilled marker off its hit or unseen.
    cone = scenes.add_cone()
    edges = lines_through(cone, n=60, seed=11, reach=1.0)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    old = scenes.markers()
    assert len(old) >= 6
    old[0].constraints.new("COPY_LOCATION").target = cone
    old[1].keyframe_insert("location", frame=1)
    old[1].location.x += 5.0
    old[1].keyframe_insert("location", frame=2)
    old[2].delta_location = (1.0, 1.0, 1.0)
    old[3].hide_set(True)
    old[4].hide_viewport = True
    old[5].instance_type, old[5].instance_collection = "COLLECTION", bpy.data.collections.new("X")
    bpy.context.scene.frame_set(2)
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect(edge_mode="LINE")
    bpy.context.scene.frame_set(1)
    found = scenes.markers()
    assert_same_points(marker_points(found), analytic(cone, edges, edge_mode="LINE")[0])
    assert all(m.visible_get() and m.instance_type == "NONE" for m in found)
    assert not any(m.constraints or m.animation_data for m in found)


def test_a_cone_with_cone_settings_is_still_a_cone_and_never_taken_for_a_marker():
    # Before Blender 5.0 Object.cone_hits (the settings) and the marker tag share one custom
    # property name: once Mark as Cone wrote the settings, the cone read as a marker (skipped:
    # "No usable cone"), and Clear Markers deleted it from the markers' collection.
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.select(cone, edges)
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"} and cone.cone_hits.is_cone
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    assert sorted(m.location.x for m in scenes.markers()) == pytest.approx([-0.5, 0.5], abs=1e-6)
    assert {m["cone"] for m in scenes.markers()} == {"Cone"}
    collection = bpy.data.collections["Cone Hits"]
    collection.objects.link(cone)
    bpy.ops.object.cone_intersect()
    assert sorted(o.name for o in tagged(collection)) == sorted(
        m.name for m in scenes.markers() if m != cone)
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    # (scenes.markers() takes any truthy tag, so it would list the cone itself here.)
    assert tagged(collection) == [] and [o.name for o in collection.objects] == ["Cone"]


def test_mark_as_cone_on_a_marked_non_cone_says_its_mark_is_kept():
    """Marked, an object is a cone wherever the add-on looks (the panel says "marked cone"):
    Mark as Cone from Fit failing on its geometry must not say it is no cone."""
    plain = scenes.add_edges("Guide", [(0, 0, 0)], [(1, 0, 0)])
    scenes.select(plain)
    with pytest.raises(RuntimeError, match=r"^Error: Guide is not a cone \("):
        bpy.ops.object.cone_hits_mark()
    plain.cone_hits.is_cone = True
    plain.cone_hits.angle = 0.5
    with pytest.raises(RuntimeError, match=r"^Error: Guide holds no cone to mark from \(.*\); "
                                           r"its marked cone is kept"):
        bpy.ops.object.cone_hits_mark()
    assert plain.cone_hits.is_cone and plain.cone_hits.angle == pytest.approx(0.5)


def test_mark_as_cone_refused_leaves_no_settings_group_behind():
    # Its settings group (an ID property, saved with the file) was made and kept on a refusal.
    bpy.ops.mesh.primitive_cube_add()
    bpy.ops.mesh.primitive_cone_add(radius1=1e-4, depth=1000.0)
    for obj in bpy.context.scene.objects:
        scenes.select(obj)
        with pytest.raises(RuntimeError, match=r"is not a cone|outside what a marked cone holds"):
            bpy.ops.object.cone_hits_mark()
        assert not obj.is_property_set("cone_hits")


def test_mark_as_cone_refuses_a_half_angle_the_settings_cannot_hold():
    # The settings' half-angle has a minimum: a needle cone's fit was stored clamped to it, a
    # marked cone 10 times as wide as the mesh, with a report giving the mesh's angle.
    bpy.ops.mesh.primitive_cone_add(radius1=1e-4, depth=1000.0)
    needle = bpy.context.active_object
    fitted = read_cone(needle, bpy.context.evaluated_depsgraph_get()).cone.angle
    minimum = needle.cone_hits.bl_rna.properties["angle"].hard_min
    assert fitted < minimum
    untouched = {name: getattr(needle.cone_hits, name) for name in ("angle", "is_cone")}
    scenes.select(needle)
    with pytest.raises(RuntimeError, match=r"Cone's half-angle .* is outside what a marked cone "
                       r"holds \(.* to .*\); nothing was marked$"):
        bpy.ops.object.cone_hits_mark()
    assert {name: getattr(needle.cone_hits, name) for name in untouched} == untouched
    found = read_cone(needle, bpy.context.evaluated_depsgraph_get())
    assert (found.source, found.cone.angle) == ("MESH", fitted)
    needle.cone_hits.is_cone = True
    with pytest.raises(RuntimeError, match=r"its marked cone is kept$"):
        bpy.ops.object.cone_hits_mark()
    assert needle.cone_hits.is_cone


@pytest.mark.parametrize("kind", ["mesh", "spot", "empty"])
def test_mark_as_cone_fills_the_local_cone_of_an_object_scaled_to_zero(kind):
    # The settings are local, and an object an animation scales up from zero holds its cone at
    # every frame: at scale 0 Mark as Cone said "Cone is not a cone (zero or singular scale)"
    # and marked nothing.
    obj = {"mesh": scenes.add_cone, "spot": lambda: scenes.add_spot(spot_size=1.0),
           "empty": lambda: scenes.add_empty(display_type="CONE", size=0.5)}[kind]()
    obj.scale = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    scenes.select(obj)
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"}
    # Blender's default cone: apex (0, 0, 1), base radius 1 at z = -1; a spot: apex at its
    # origin, down its -Z, half its size; a cone empty of size s: apex (0, 2s, 0), base radius s.
    apex, axis, angle, height = {
        "mesh": ((0, 0, 1), (0, 0, -1), math.atan(0.5), 2.0),
        "spot": ((0, 0, 0), (0, 0, -1), 0.5, 0.0),
        "empty": ((0, 1, 0), (0, -1, 0), math.atan(0.5), 1.0)}[kind]
    settings = obj.cone_hits
    assert settings.is_cone
    assert tuple(settings.apex) == pytest.approx(apex, abs=1e-6)
    assert tuple(settings.axis) == pytest.approx(axis, abs=1e-6)
    assert settings.angle == pytest.approx(angle, abs=1e-6)
    assert settings.height == pytest.approx(height, abs=1e-6)


def test_edit_mode_runs_leave_edit_mode_on_and_no_data_behind():
    # In edit mode the operators add and delete one throwaway data-block so that Blender's
    # edit-mode undo step also restores the markers (the UI test undoes it for real).
    cone = scenes.add_cone()
    rails = scenes.add_edges("Rails", [(-2, 0, 0), (-2, 0, 0.5)], [(2, 0, 0), (2, 0, 0.5)])
    scenes.edit_mode(cone, rails, select_edges={cone: [], rails: [0]})
    before = {kind: len(getattr(bpy.data, kind)) for kind in ("texts", "objects", "meshes")}
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    assert bpy.ops.object.cone_intersect(edge_mode="LINE") == {"FINISHED"}  # refilled in place
    assert bpy.context.mode == "EDIT_MESH"
    assert sorted(o.name for o in bpy.context.objects_in_mode) == ["Cone", "Rails"]
    assert len(scenes.markers()) == 2 and len(bpy.data.texts) == before["texts"] == 0
    assert len(bpy.data.objects) == before["objects"] + 2
    bpy.context.view_layer.objects.active = cone
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"}
    assert bpy.ops.object.cone_hits_clear() == {"FINISHED"}
    assert scenes.markers() == [] and len(bpy.data.texts) == 0
    assert bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")


def test_no_cone_in_edit_mode_cancels_before_writing_the_edit_mesh():
    edges = scenes.add_edges("Edges", [(0, 0, 0)], [(1, 0, 0)])
    scenes.edit_mode(edges)
    bpy.ops.transform.translate(value=(0, 0, 1))  # in the edit mesh only, not yet in obj.data
    with pytest.raises(RuntimeError, match="No usable cone"):
        bpy.ops.object.cone_intersect()
    # read_lines() would have written the edit mesh to obj.data (update_from_editmode).
    assert [v.co.z for v in edges.data.vertices] == [0.0, 0.0]
    bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("name", ["", "   "])
def test_an_empty_collection_name_uses_the_default_collection(name):
    cone = scenes.add_cone()
    scenes.select(cone, lines_through(cone, n=30, seed=3))
    collections = len(bpy.data.collections)
    for _ in range(2):
        assert bpy.ops.object.cone_intersect(collection=name) == {"FINISHED"}
    made = scenes.markers()
    assert made and len(bpy.data.collections) == collections + 1
    assert bpy.data.collections.get("Collection") is None
    assert len(made) == len({m.name for m in made}) == len(marker_points(made))
    assert len(made) == len(analytic(cone, bpy.data.objects["Edges"])[0])
    assert bpy.ops.object.cone_hits_clear(collection=name) == {"FINISHED"}
    assert scenes.markers() == []
    description = bpy.ops.object.cone_intersect.get_rna_type().properties["collection"].description
    assert "empty: Cone Hits" in description


def test_mark_as_cone_is_unavailable_for_a_library_linked_object(tmp_path):
    cone = scenes.add_cone("Linked Cone")
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {cone})
    bpy.data.objects.remove(cone)
    with bpy.data.libraries.load(path, link=True) as (_source, target):
        target.objects = ["Linked Cone"]
    linked = target.objects[0]
    scenes.link(linked)
    scenes.select(linked)
    assert linked.library is not None
    assert not bpy.ops.object.cone_hits_mark.poll()
    local = scenes.add_cone()
    scenes.select(local)
    assert bpy.ops.object.cone_hits_mark.poll()


@pytest.mark.skipif(bpy.app.version >= (5, 0, 0), reason="Blender 5.0 cannot apply an "
                    "override of an add-on's property group (README)")
def test_a_cone_marked_on_a_library_override_is_still_marked_after_saving_and_reopening(
        tmp_path):
    # Settings that are not overridable read as set on the override until the file is saved,
    # and read the library's values again once it is reopened.
    cone = scenes.add_cone("Library Cone")
    collection = bpy.data.collections.new("Library")
    scenes.move_to_collection(cone, collection)
    linked = scenes.linked_back(collection, str(tmp_path / "library.blend"))
    linked.override_hierarchy_create(bpy.context.scene, bpy.context.view_layer)
    override = bpy.data.objects["Library Cone", None]
    assert override.override_library is not None
    scenes.select(override)
    assert bpy.ops.object.cone_hits_mark() == {"FINISHED"}
    override.cone_hits.angle = 0.3
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    found = read_cone(bpy.data.objects["Library Cone", None])
    assert found.source == "MARKED" and found.cone.angle == pytest.approx(0.3)


def test_selected_objects_that_are_neither_cones_nor_lines_are_counted(capfd):
    # A curve or a text meant as lines was dropped without a word, beside good lines and alone.
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
    bpy.ops.curve.primitive_bezier_curve_add()
    curve = bpy.context.active_object
    bpy.ops.object.text_add()
    text = bpy.context.active_object
    scenes.select(cone, edges, curve, text)
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    assert ("Warning: 2 hits from 1 line on 1 cone; skipped 1 curve objects (not meshes or "
            "empties), 1 text objects (not meshes or empties)") in capfd.readouterr().out
    scenes.select(cone, curve)
    assert_cancelled_without_change(
        r"No line among the selected objects \(.*\); skipped 1 curve objects \(not meshes or "
        r"empties\)$")


def test_points_a_node_tree_outputs_beside_its_mesh_are_no_skipped_instances(capfd):
    # The depsgraph lists them as an instance of the mesh's own object: "skipped 4 instanced
    # objects" was said of a mesh whose edges were all read.
    from tests.hostile.make_tricky_files import points_beside_mesh

    cone = scenes.add_cone()
    rail = scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)])
    points_beside_mesh(rail)
    bpy.context.view_layer.update()
    scenes.select(cone, rail)
    capfd.readouterr()
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Info: 2 hits from 1 line on 1 cone" in out and "skipped" not in out, out


def test_no_line_in_edit_mode_says_to_select_edges():
    # In edit mode only the selected edges are lines: "select meshes with edges" for a mesh
    # full of edges, none selected, said nothing useful.
    cone = scenes.add_cone()
    rails = scenes.add_edges("Rails", [(-2, 0, 0)], [(2, 0, 0)])
    scenes.edit_mode(cone, rails, select_edges={cone: [], rails: []})
    assert_cancelled_without_change(r"No line among the selected objects \(select edges")
    assert bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")


def test_marker_names_over_blenders_limit_keep_their_index_and_are_refilled_by_name():
    # "Hit CONE x SOURCE N" over the ID name limit was cut by Blender: the index went, the cut
    # names took .001 suffixes, and no re-run found its markers by name again (each renamed
    # every marker, several times slower).
    limit = bpy.types.ID.bl_rna.properties["name"].length_max - 1
    cone = scenes.add_cone("Cone of the big stage, left side, " + "é" * limit)
    edges = lines_through(cone, n=40, seed=5)
    edges.name = "Laser beams of the big stage, left side, " + "ß" * limit
    scenes.select(cone, edges)
    bpy.ops.object.cone_intersect()
    found = {m.name: m.as_pointer() for m in scenes.markers()}
    assert len(found) == len(analytic(cone, edges)[0])
    for m in scenes.markers():
        assert len(m.name.encode()) <= limit and m.name.startswith("Hit Cone of the big stage")
        assert " x Laser beams" in m.name
    assert sorted(int(name.rsplit(" ", 1)[1]) for name in found) == list(range(len(found)))
    bpy.ops.object.cone_intersect()
    assert {m.name: m.as_pointer() for m in scenes.markers()} == found


def test_no_line_in_edit_mode_cancels_without_writing_the_unselected_edit_mesh():
    # A mesh in edit mode with no edge selected gives no line: it was written to obj.data all
    # the same (update_from_editmode), so the cancelled run changed the mesh, and a big mesh
    # beside the one being edited cost its whole write at every run.
    cone = scenes.add_cone()
    edges = scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.edit_mode(edges)
    bpy.ops.transform.translate(value=(0, 0, 1))  # in the edit mesh only, not yet in obj.data
    bpy.ops.mesh.select_all(action="DESELECT")
    cone.select_set(True)
    with pytest.raises(RuntimeError, match="No line"):
        bpy.ops.object.cone_intersect()
    assert [v.co.z for v in edges.data.vertices] == [0.0, 0.0]
    bpy.ops.mesh.select_all(action="SELECT")
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}  # at the moved edge, z = 1: the apex
    assert [m.location.z for m in scenes.markers()] == pytest.approx([1.0], abs=1e-6)
    bpy.ops.object.mode_set(mode="OBJECT")


def test_no_cone_error_counts_collection_instances():
    # A cone inside an instanced collection is not read: the error named only the line.
    rig = bpy.data.collections.new("Rig")
    scenes.move_to_collection(scenes.add_cone("Rig Cone"), rig)
    instance = scenes.add_collection_instance("Rig", rig)
    scenes.select(instance, scenes.add_edges("Edges", [(-3, 0, 0)], [(3, 0, 0)]))
    assert_cancelled_without_change(r"No usable cone among the selected objects \(Edges: not a "
                                    r"cone \(.*\); 1 collection instances \(not expanded\)\)$")


@pytest.mark.parametrize("instancer", ["particles", "nodes", "vertices"])
def test_objects_placed_by_a_selected_instancer_are_counted_as_not_read(instancer, capfd):
    # A scatter of cones (hair particles, Geometry Nodes, vertex instancing) was dropped without
    # a word: the instancer's own edges are its lines, what it places is neither cone nor line.
    from tests.hostile.make_tricky_files import _instancing_nodes, _plane, _unlinked_cone

    cone = scenes.add_cone()
    rail = scenes.add_edges("Rail", [(-3, 0, 0)], [(3, 0, 0)])
    plane = _plane("Scatter", 10)
    if instancer == "particles":
        settings = plane.modifiers.new("Hair", "PARTICLE_SYSTEM").particle_system.settings
        settings.type, settings.count, settings.hair_length = "HAIR", 10, 0.1
        settings.render_type, settings.instance_object = "OBJECT", _unlinked_cone("Hair Cone")
        placed = 10
    elif instancer == "nodes":
        _instancing_nodes(plane, _unlinked_cone("Node Cone"))
        placed = 4
    else:
        child = scenes.add_empty("Vert Cone", display_type="CONE", location=(10, 5, 5))
        child.parent, plane.instance_type = plane, "VERTS"
        placed = 4
    bpy.context.view_layer.update()
    scenes.select(cone, rail, plane)
    capfd.readouterr()
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    out = capfd.readouterr().out
    assert f"skipped {placed} instanced objects (placed by particles" in out, out
    assert "Warning" in out and len(scenes.markers()) == 2
    scenes.select(plane, rail)  # no cone: the error says what it did not read
    with pytest.raises(RuntimeError, match=f"{placed} instanced objects"):
        bpy.ops.object.cone_intersect()


@pytest.mark.parametrize("sides, turn, apply", [(32, 0.3, True), (64, 1.234, True),
                                                (7, 0.0, False), (31, 0.0, False)])
def test_edges_on_the_ground_across_a_cone_standing_there_mark_the_rim(sides, turn, apply):
    # Its base ring lies in z = 0 to the last bit; a turn applied in 32 bits or an odd number
    # of sides puts the ring's mean ulps off the axis, which tilted the fitted cap through the
    # ground: edges across the base got a crossing mid-base, or no hit at all.
    cone = scenes.add_cone(vertices=sides, location=(3.7, -2.2, 1), rotation=(0, 0, turn),
                           apply=apply)
    y = np.linspace(-0.8, 0.8, 9)
    ground = scenes.add_edges("Ground", np.stack([np.full(9, 0.7), y - 2.2, np.zeros(9)], 1),
                              np.stack([np.full(9, 6.8), y - 2.19, np.zeros(9)], 1))
    scenes.select(cone, ground)
    assert bpy.ops.object.cone_intersect() == {"FINISHED"}
    found = scenes.markers()
    assert len(found) == 18 and {m["kind"] for m in found} == {"SEGMENT"}
    rim = np.hypot(*(marker_points(found)[:, :2] - (3.7, -2.2)).T)
    np.testing.assert_allclose(rim, 1.0, atol=1e-5)

"""read_lines: mesh edges (segment, ray, line; evaluated or original; edit-mode selection) and
empties (each axis, ray or line) in world space, with bad edges skipped and counted."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from addon.lines import MARKER_TAG, read_lines  # noqa: E402
from tests import scenes  # noqa: E402

pytestmark = pytest.mark.usefixtures("scene")  # registered add-on, fresh scene: conftest.py


def lines(*objects, **options):
    return read_lines(objects, bpy.context.evaluated_depsgraph_get(), **options)


def transformed_edges():
    starts = [(0, 0, 0), (1, 2, 3)]
    ends = [(1, 0, 0), (1, 2, 5)]
    return scenes.add_edges("Edges", starts, ends, location=(5, 0, 0), rotation=(0, 0, math.pi / 2),
                            scale=(2, 1, 1)), np.array(starts, float), np.array(ends, float)


@pytest.mark.parametrize(("mode", "t_range"), [("SEGMENT", (0, 1)), ("RAY", (0, math.inf)),
                                                ("LINE", (-math.inf, math.inf))])
def test_edges_become_world_lines_from_first_to_second_vertex(mode, t_range):
    obj, starts, ends = transformed_edges()
    (batch,), skipped = lines(obj, edge_mode=mode)
    m = np.array(obj.matrix_world)
    np.testing.assert_allclose(batch.origins, starts @ m[:3, :3].T + m[:3, 3], atol=1e-12)
    np.testing.assert_allclose(batch.directions, (ends - starts) @ m[:3, :3].T, atol=1e-12)
    assert (batch.t_min == t_range[0]).all() and (batch.t_max == t_range[1]).all()
    assert batch.index.tolist() == [0, 1] and batch.obj_name == "Edges" and skipped == {}


@pytest.mark.parametrize(("axis", "column", "sign"), [("X", 0, 1), ("Y", 1, 1), ("Z", 2, 1),
                                                      ("-X", 0, -1), ("-Y", 1, -1),
                                                      ("-Z", 2, -1)])
@pytest.mark.parametrize(("mode", "t_min"), [("RAY", 0.0), ("LINE", -math.inf)])
def test_empty_is_a_line_through_its_origin_along_a_local_axis(axis, column, sign, mode, t_min):
    empty = scenes.add_empty(location=(1, 2, 3), rotation=(0.3, 0.5, 0.7), scale=(1, 2, 3))
    (batch,), _ = lines(empty, empty_mode=mode, empty_axis=axis)
    m = np.array(empty.matrix_world)
    np.testing.assert_allclose(batch.origins, [m[:3, 3]])
    np.testing.assert_allclose(batch.directions, [sign * m[:3, column]])
    assert (batch.t_min[0], batch.t_max[0], batch.index[0]) == (t_min, math.inf, -1)


def test_parented_empty_uses_its_world_matrix():
    rig = scenes.add_empty("Rig", location=(0, 0, 5), rotation=(math.pi / 2, 0, 0))
    pointer = scenes.add_empty("Pointer", location=(1, 0, 0))
    pointer.parent = rig
    bpy.context.view_layer.update()
    (batch,), _ = lines(pointer)
    np.testing.assert_allclose(batch.origins[0], np.array(pointer.matrix_world)[:3, 3])
    np.testing.assert_allclose(batch.directions[0], (0, -1, 0), atol=1e-7)


def test_zero_length_and_non_finite_edges_are_skipped_and_counted():
    obj = scenes.add_edges("Bad", [(0, 0, 0), (1, 1, 1), (0, 0, 0), (0, 0, 0)],
                           [(1, 0, 0), (1, 1, 1), (np.nan, 0, 0), (0, 0, 2)])
    (batch,), skipped = lines(obj)
    assert batch.index.tolist() == [0, 3]
    assert skipped == {"zero-length edges": 1, "non-finite coordinates": 1}


def test_zero_scale_empty_is_skipped_and_counted():
    batches, skipped = lines(scenes.add_empty(scale=(1, 1, 0)))
    assert batches == [] and skipped == {"zero-scale empties": 1}


def test_evaluated_mesh_by_default_original_on_request():
    obj = scenes.add_edges("Edges", [(0, 0, 0)], [(1, 0, 0)])
    array = obj.modifiers.new("Array", "ARRAY")
    array.count = 3
    (evaluated,), _ = lines(obj)
    (original,), _ = lines(obj, evaluated=False)
    assert (len(evaluated), len(original)) == (3, 1)


def test_edit_mode_gives_the_selected_edges_of_every_mesh_in_edit_mode():
    a = scenes.add_edges("A", [(0, 0, 0), (0, 1, 0), (0, 2, 0)], [(1, 0, 0), (1, 1, 0), (1, 2, 0)])
    b = scenes.add_edges("B", [(0, 0, 5), (0, 1, 5)], [(1, 0, 5), (1, 1, 5)])
    pointer = scenes.add_empty("Pointer")
    scenes.edit_mode(a, b, select_edges={a: [0, 2], b: [1]})
    # An edit-mode change not yet written to the mesh must be seen.
    bpy.ops.transform.translate(value=(0, 0, 1))
    pointer.select_set(True)
    batches, _ = lines(a, b, pointer)
    by_name = {batch.obj_name: batch for batch in batches}
    assert by_name["A"].index.tolist() == [0, 2] and by_name["B"].index.tolist() == [1]
    assert by_name["A"].origins[:, 2] == pytest.approx([1.0, 1.0])
    assert by_name["Pointer"].index.tolist() == [-1]
    assert bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")


def test_markers_and_other_object_types_are_not_line_sources():
    marker = scenes.add_empty("Marker")
    marker[MARKER_TAG] = 1
    camera = scenes.link(bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera")))
    assert lines(marker, camera) == ([], {})


def test_an_object_with_cone_settings_is_still_a_line_source():
    # Touching Object.cone_hits creates its group among the custom properties (before 5.0);
    # that must not make the object look like one of the add-on's markers.
    obj = scenes.add_edges("Rails", [(0, 0, 0)], [(1, 0, 0)])
    obj.cone_hits.spot_length = 2.0
    batches, _ = lines(obj)
    assert [batch.obj_name for batch in batches] == ["Rails"]


def test_unknown_mode_is_a_value_error():
    with pytest.raises(ValueError, match="edge_mode"):
        lines(edge_mode="SEG")


def test_a_collection_instance_is_no_line_and_is_counted():
    rig = bpy.data.collections.new("Rig")
    scenes.move_to_collection(scenes.add_cone("RigCone"), rig)
    instance = scenes.add_collection_instance("Rig", rig, location=(0, 0, -5))
    pointer = scenes.add_empty("Pointer")
    batches, skipped = lines(instance, pointer)
    assert [batch.obj_name for batch in batches] == ["Pointer"]
    assert skipped == {"collection instances (not expanded)": 1}

"""The sample scenes: the script rebuilds them with the same expectations, and each stored file
loads and holds the add-on's analytic answer and the raycast to those expectations."""

import json
import pathlib
import sys

import pytest

bpy = pytest.importorskip("bpy")

SCENES = pathlib.Path(__file__).resolve().parent.parent / "sample_scenes"
FILES = sorted(SCENES.glob("*.blend"))
KEY = "cone_hits_expected"


def open_scene(path):
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
    return bpy.context.scene


def expectations(path):
    return json.loads(open_scene(path)[KEY])


def split(scene, depsgraph):
    """Cones and line sources among all objects of the scene, as the checker takes them."""
    from addon.cones import NotACone, read_cone
    from addon.lines import read_lines

    cones, others = [], []
    for obj in scene.objects:
        try:
            cones.append(read_cone(obj, depsgraph))
        except NotACone:
            others.append(obj)
    batches, _ = read_lines(others, depsgraph)
    return cones, batches


def test_there_are_at_least_four_sample_scenes():
    assert len(FILES) >= 4, FILES


def test_regenerating_gives_the_same_expectations(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(SCENES))
    make_scenes = pytest.importorskip("make_scenes")
    fresh = make_scenes.build(tmp_path)
    assert sorted(p.name for p in fresh) == [p.name for p in FILES]
    for new, stored in zip(sorted(fresh), FILES, strict=True):
        assert expectations(new) == expectations(stored), new.name
    sys.modules.pop("make_scenes", None)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_stored_scene_matches_the_solver_through_addon_solve(path):
    from addon.solve import solve

    expected = expectations(path)
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cones, batches = split(scene, depsgraph)
    assert sorted(c.obj_name for c in cones) == sorted(expected)
    table = solve(cones, batches)
    counts = {c.obj_name: int((table.cone == i).sum()) for i, c in enumerate(cones)}
    assert counts == expected


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_stored_scene_agrees_with_the_raycast(path):
    from addon import raycast

    scene = open_scene(path)
    results = raycast.verify(list(scene.objects), bpy.context.evaluated_depsgraph_get())
    assert results
    assert all(r.ok for r in results), [r.as_dict() for r in results if not r.ok]
    assert sum(r.matched for r in results) > 0

"""The sample scenes: the script rebuilds them with the same expectations, each stored file loads
and holds the add-on's analytic answer and the raycast to those expectations, and every supported
Blender reads them: they are written by the oldest one, Blender 3.4 (a newer Blender's files
crash 3.4), which a subprocess of Debian's /usr/bin/blender proves."""

import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

try:
    import bpy
except ImportError:  # the header and Blender 3.4 tests need no bpy in this Python
    bpy = None

needs_bpy = pytest.mark.skipif(bpy is None, reason="needs the bpy module or a Blender binary")

SCENES = pathlib.Path(__file__).resolve().parent.parent / "sample_scenes"
FILES = sorted(SCENES.glob("*.blend"))
KEY = "cone_hits_expected"
# What each file must hold (make_scenes.py derives these from the geometry; pinned here so that
# a regeneration that changes them fails).
EXPECTED = {
    "degenerate_cases": {"Analytic cone": 13, "Mesh cone": 13},
    "frustum_open_cone": {"Frustum": 5, "Open cone": 4},
    "stage": {"Pylon": 2, "Spot centre": 4, "Spot left": 4, "Spot right": 6},
    "transformed_cones": {"Applied": 6, "Parented": 6, "Rotated": 6, "Scaled": 6},
}
# The Blender that writes the sample files (make_scenes.SAMPLE_BLENDER) and Debian's binary of it.
WRITER = (3, 4)
BLENDER_34 = pathlib.Path(os.environ.get("CONE_HITS_BLENDER_34", "/usr/bin/blender"))


def open_scene(path):
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
    return bpy.context.scene


def expectations(path):
    return json.loads(open_scene(path)[KEY])


def split(scene, depsgraph):
    """Cones and line sources among all objects of the scene, as the checker takes them."""
    from addon.cones import split_selection
    from addon.lines import read_lines

    cones, _, others = split_selection(scene.objects, depsgraph)
    batches, _ = read_lines(others, depsgraph)
    return cones, batches


@pytest.fixture
def make_scenes(monkeypatch):
    monkeypatch.syspath_prepend(str(SCENES))
    module = pytest.importorskip("make_scenes")
    yield module
    sys.modules.pop("make_scenes", None)


def test_there_are_at_least_four_sample_scenes():
    assert len(FILES) >= 4, FILES
    assert sorted(p.stem for p in FILES) == sorted(EXPECTED)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_file_header_says_blender_3_4_wrote_it(path):
    """'BLENDER' + pointer size ('-' 64 bit) + endianness ('v' little) + version '304'; a file
    written by a newer Blender (or compressed, or not a .blend) fails here: regenerate with
    /usr/bin/blender --background --factory-startup --python sample_scenes/make_scenes.py"""
    header = path.read_bytes()[:17]
    match = re.match(rb"BLENDER[-_][vV](\d)(\d\d)", header)
    assert match, f"{path.name} has no Blender 3.4 header (newer, compressed?): {header!r}"
    version = (int(match[1]), int(match[2]))
    assert version == WRITER, f"{path.name} was written by Blender {version}, not {WRITER}"


@needs_bpy
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_this_blender_opens_it_and_sees_blender_3_4_as_its_writer(path):
    assert expectations(path) == EXPECTED[path.stem]
    assert tuple(bpy.data.version[:2]) == WRITER, tuple(bpy.data.version)


@pytest.fixture(scope="module")
def blender_34():
    if not BLENDER_34.is_file():
        pytest.skip(f"no Blender 3.4 binary at {BLENDER_34} (Debian: apt-get install blender)")
    out = subprocess.run([str(BLENDER_34), "--version"], capture_output=True, text=True,
                         timeout=120).stdout
    if not out.startswith("Blender 3.4."):
        pytest.skip(f"{BLENDER_34} is not Blender 3.4: {out.splitlines()[:1]}")
    return BLENDER_34


# Printed by the Blender 3.4 subprocess after opening a file as the checker does.
LOADER = """
import json, sys, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[-1], load_ui=False, use_scripts=False)
print("CONE_HITS_EXPECTED " + json.dumps(json.loads(bpy.context.scene["cone_hits_expected"])))
"""


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_blender_3_4_opens_it_in_a_subprocess(blender_34, path):
    """In a separate process: a Blender 3.4 that segfaults on a file (as it does on files from
    4.5) fails this test instead of taking pytest down with it."""
    run = subprocess.run(
        [str(blender_34), "--background", "--factory-startup", "--disable-autoexec",
         "--python-exit-code", "1", "--python-expr", LOADER, "--", str(path)],
        capture_output=True, text=True, timeout=120)
    log = (run.stdout + run.stderr)[-2000:]
    assert run.returncode == 0, f"Blender 3.4 exited with {run.returncode} on {path.name}:\n{log}"
    printed = [line.split(" ", 1)[1] for line in run.stdout.splitlines()
               if line.startswith("CONE_HITS_EXPECTED ")]
    assert len(printed) == 1, log
    assert json.loads(printed[0]) == EXPECTED[path.stem]


@needs_bpy
def test_regenerating_gives_the_same_expectations(tmp_path, make_scenes):
    fresh = make_scenes.build(tmp_path)
    assert sorted(p.name for p in fresh) == [p.name for p in FILES]
    for new, stored in zip(sorted(fresh), FILES, strict=True):
        assert expectations(new) == expectations(stored), new.name


@needs_bpy
def test_the_script_writes_the_sample_folder_only_with_blender_3_4(make_scenes, tmp_path):
    assert make_scenes.SAMPLE_BLENDER == WRITER
    assert make_scenes.refusal(SCENES, (3, 4, 1)) is None
    assert make_scenes.refusal(tmp_path, (4, 5, 15)) is None
    for newer in [(4, 2, 23), (4, 5, 15), (5, 0, 1)]:
        reason = make_scenes.refusal(SCENES, newer)
        assert "refusing" in reason and "--output-dir" in reason and "3.4" in reason, reason
    if tuple(bpy.app.version[:2]) == WRITER:
        pytest.skip("this Blender is the one that writes the sample folder")
    before = {p.name: p.stat().st_mtime_ns for p in FILES}
    with pytest.raises(SystemExit, match="refusing to write the sample scenes"):
        make_scenes.main([])
    assert {p.name: p.stat().st_mtime_ns for p in FILES} == before


@needs_bpy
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


@needs_bpy
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_stored_scene_agrees_with_the_raycast(path):
    from addon import raycast

    scene = open_scene(path)
    results = raycast.verify(list(scene.objects), bpy.context.evaluated_depsgraph_get())
    assert results
    assert all(r.ok for r in results), [r.as_dict() for r in results if not r.ok]
    assert sum(r.matched for r in results) > 0

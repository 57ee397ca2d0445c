"""Drives Cone Hits in a live Blender window, the way a user meets it (run by tests/ui/test_ui.py).

    blender --background --factory-startup --python drive_ui.py -- install ZIP
    xvfb-run -a -s "-screen 0 1280x800x24" blender -noaudio --enable-event-simulate \
        --python drive_ui.py -- drive RESULT.json SCREENSHOT_DIR

`install` does what a user does once in Preferences › Add-ons: install the legacy zip, enable
it, and save the preferences (with the splash screen off, so the window starts unobstructed).
The user folders come from BLENDER_USER_* in the environment: the test points them at a
temporary folder. `drive` then runs in the full UI: Blender calls the steps below from a timer,
between redraws, so every step sees a window that has really drawn. Operators run with the 3D
View's window and region as context (as a menu entry or the sidebar's button runs them), undo
and redo go through the same operators as Ctrl+Z and the redo panel, and the sidebar tab is
switched by a simulated mouse wheel over the tab strip, as a user would (Blender 3.4 has no
Python API for a region's active tab). Every check lands in RESULT.json; a step that raises ends
the run with its traceback there. Blender quits itself at the end either way.
"""

import contextlib
import importlib
import io
import json
import math
import pathlib
import sys
import time
import traceback

import bpy
import numpy as np
from mathutils import Euler

MODULE = "cone_hits"  # the legacy add-on's folder name, so its package name
CATEGORY = "Cone Hits"
EXPECTED_STATUS = "mesh cone: 32 sides, half-angle 26.57°, height 2 m, closed"  # issue 3's text
# ... drawn as one label per part, each short enough for the sidebar's default width.
EXPECTED_LINES = ["mesh cone: 32 sides", "half-angle 26.57°", "height 2 m", "closed"]
SPOT_SIZE = 0.8  # full angle (rad): half-angle 22.92°
SPOT_AT = (4.0, 0.0, 3.0)
# The scene, with the hits counted by hand (cone: apex (0,0,1), radius (1 - z)/2 down to z = -1;
# spot: apex SPOT_AT pointing down, radius (3 - z)·tan 0.4 = 1.35 at z = -0.2, 1.27 at z = 0,
# 1.06 at z = 0.5 and 1.52 at z = -0.6):
# - "Edges" edge 0, x from -3 to 7 at y = 0.2, z = -0.2: crosses both cones, 2 + 2 hits;
#   edge 1, x from 1.5 to 2.5 at y = -0.3, z = 0: between the cones as a segment (0 hits), but
#   its line crosses both (2 + 2 more for edge_mode LINE);
# - pointer empties "Pointer A" at (-3, 0, 0.5) and "Pointer B" at (-3, 0.1, -0.6), local Z
#   turned to +X (the default empty line: a ray along Z): 2 + 2 hits each.
EDGES = (((-3.0, 0.2, -0.2), (7.0, 0.2, -0.2)), ((1.5, -0.3, 0.0), (2.5, -0.3, 0.0)))
POINTERS = {"Pointer A": (-3.0, 0.0, 0.5), "Pointer B": (-3.0, 0.1, -0.6)}
HITS_PER_SOURCE = {
    "SEGMENT": {"Edges": 4, "Pointer A": 4, "Pointer B": 4},
    "LINE": {"Edges": 8, "Pointer A": 4, "Pointer B": 4},
}
# Where a line's hits may lie, in units of its direction (an edge's end minus its start).
RANGES = {"SEGMENT": (0.0, 1.0), "RAY": (0.0, math.inf), "LINE": (-math.inf, math.inf)}
LINES = 4  # 2 edges + 2 empties
CONES = ("Cone", "Spot")
SELECTED = ("Cone", "Spot", "Edges", *POINTERS)
# Edit mode (step 5): the mesh cone and "Rails" in multi-object edit mode, rails 0 and 1
# selected (the cone's own edges deselected): rail 0 crosses the cone (radius 0.5 at z = 0),
# 2 hits; rail 1 stops short of it as a segment, its line crosses it (radius 0.75 at z = -0.5),
# 2 more for LINE; rail 2 would cross it but is not selected. Lifting the selected rails by
# RAIL_LIFT keeps the counts and moves every hit.
RAILS = (((-2.0, 0.0, 0.0), (2.0, 0.0, 0.0)), ((-2.0, 0.0, -0.5), (-1.0, 0.0, -0.5)),
         ((-2.0, 0.1, 0.5), (2.0, 0.1, 0.5)))
RAILS_SELECTED = (0, 1)
EDIT_HITS = {"SEGMENT": {"Rails": 2}, "LINE": {"Rails": 4}}
RAIL_LIFT = 0.1
TOLERANCE = 1e-6  # markers against the hand-made geometry above, in metres
REDRAW = 0.3  # seconds between steps: enough for the window to redraw in between
PANEL_TIMEOUT = 10.0


class Run:
    def __init__(self, result_path, shots):
        self.result_path = pathlib.Path(result_path)
        self.shots = pathlib.Path(shots)
        self.result = {"blender": bpy.app.version_string, "checks": [], "screenshots": [],
                       "completed": False, "error": None}
        self.drawn = []  # (active object name, status line) per draw of the add-on's panel

    def check(self, name, ok, detail=""):
        self.result["checks"].append({"name": name, "ok": bool(ok), "detail": str(detail)})
        print(f"CONE_HITS_UI {'ok' if ok else 'FAILED'}: {name} {detail}", flush=True)

    def require(self, name, ok, detail=""):
        """check() for what the following steps build on: a failure ends the run here."""
        self.check(name, ok, detail)
        if not ok:
            raise AssertionError(f"{name} failed: {detail}")

    def write(self):
        self.result_path.write_text(json.dumps(self.result, indent=1))


def window_parts():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    return window, area, {r.type: r for r in area.regions}


def in_view3d(region_type="WINDOW"):
    """Context of the 3D View's main region (menus, Ctrl+Z) or of its sidebar (panel buttons)."""
    window, area, regions = window_parts()
    return bpy.context.temp_override(window=window, area=area, region=regions[region_type],
                                     screen=window.screen)


def call(op, execution="EXEC_DEFAULT", region_type="WINDOW", **props):
    """Runs an operator in the 3D View as the UI does; returns (result, its report lines).

    undo=True makes a Python call behave like a click, a key or the redo panel: Blender pushes
    the operator's undo step and keeps it for the redo panel (by default, from Python, neither
    happens, and then an undo or a redo called from Python pushes no step of its own either).
    Operators called from Python print their INFO and WARNING reports to sys.stdout (ERROR
    ones raise), which is where they are caught here."""
    out = io.StringIO()
    with in_view3d(region_type), contextlib.redirect_stdout(out):
        result = op(execution, True, **props)
    printed = out.getvalue()
    sys.stdout.write(printed)
    return result, [line for line in printed.splitlines() if line.startswith(("Info:", "Warn"))]


def click(window, x, y):
    """A left click at window pixel (x, y), as simulated input (--enable-event-simulate)."""
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)


def screenshot(run, name):
    """The 3D View area (header, toolbar, viewport, sidebar, redo panel) as name.png."""
    path = run.shots / f"{name}.png"
    call(bpy.ops.screen.screenshot_area, filepath=str(path))
    run.result["screenshots"].append(str(path))
    run.check(f"screenshot {name} saved", path.is_file() and path.stat().st_size > 0, path)


def build_scene():
    """The scene described at the top, selected, the mesh cone active, in clean view."""
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    with in_view3d():  # Add › Mesh › Cone with its defaults, without its redo panel
        bpy.ops.mesh.primitive_cone_add()
    cone = bpy.context.view_layer.objects.active
    cone.name = "Cone"
    collection = bpy.context.scene.collection.children[0]
    light = bpy.data.lights.new("Spot", "SPOT")
    light.spot_size = SPOT_SIZE
    spot = bpy.data.objects.new("Spot", light)
    spot.location = SPOT_AT
    mesh = bpy.data.meshes.new("Edges")
    mesh.from_pydata([p for edge in EDGES for p in edge], [(0, 1), (2, 3)], [])
    edges = bpy.data.objects.new("Edges", mesh)
    new = [spot, edges]
    for name, location in POINTERS.items():
        empty = bpy.data.objects.new(name, None)
        empty.empty_display_type = "SINGLE_ARROW"
        empty.location = location
        empty.rotation_euler = (0.0, math.pi / 2, 0.0)  # local Z onto world +X
        new.append(empty)
    for obj in new:
        collection.objects.link(obj)
    # Objects linked from Python join the view layer at its next update; only then can they be
    # selected.
    bpy.context.view_layer.update()
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj.name in SELECTED)
    bpy.context.view_layer.objects.active = bpy.data.objects["Cone"]
    _, area, _ = window_parts()
    view = area.spaces.active.region_3d
    view.view_location = (2.2, 0.0, 0.3)
    view.view_rotation = Euler((math.radians(70), 0.0, math.radians(20))).to_quaternion()
    view.view_distance = 10.0
    bpy.context.view_layer.update()


def snapshot():
    """What undo must restore: every object, its data, transform, selection, collections."""
    objects = {}
    for obj in bpy.context.scene.objects:
        data = obj.data
        objects[obj.name] = {
            "type": obj.type,
            "data": data.name if data else None,
            "vertices": len(data.vertices) if obj.type == "MESH" else None,
            "matrix": np.round(np.array(obj.matrix_world), 9).tolist(),
            "selected": obj.select_get(),
            "collections": sorted(c.name for c in obj.users_collection),
        }
    active = bpy.context.view_layer.objects.active
    return {"objects": objects, "collections": sorted(c.name for c in bpy.data.collections),
            "active": active.name if active else None}


def markers():
    """The add-on's markers (tagged objects) in the default collection."""
    collection = bpy.data.collections.get("Cone Hits")
    if collection is None:
        return []
    return [obj for obj in collection.objects if obj.get("cone_hits_marker") == 1]


def cone_distance(point, name):
    """Distance of a world point from the closed surface of the scene's cone `name`."""
    if name == "Cone":
        apex, axis, tan, height = np.array([0.0, 0, 1]), np.array([0.0, 0, -1]), 0.5, 2.0
    else:
        apex, axis, tan, height = np.array(SPOT_AT), np.array([0.0, 0, -1]), math.tan(
            SPOT_SIZE / 2), math.inf
    rel = point - apex
    h = rel @ axis
    r = np.linalg.norm(rel - h * axis)
    side = abs(r - h * tan) if 0 <= h <= height + TOLERANCE else math.inf
    base = abs(h - height) if r <= height * tan + TOLERANCE else math.inf
    return min(side, base)


def source_line(obj_name, index, lift=0.0):
    """(start, direction) of a source line in world space (lift: of the selected rails)."""
    if obj_name in ("Edges", "Rails"):
        start, end = (np.array(p) for p in (EDGES if obj_name == "Edges" else RAILS)[index])
        start[2] += lift
        end[2] += lift
        return start, end - start
    return np.array(POINTERS[obj_name]), np.array([1.0, 0.0, 0.0])


def check_markers(run, edge_mode, label, expected=None, lift=0.0):
    found = markers()
    per_source = {}
    worst_cone = worst_line = 0.0
    outside = []
    for obj in found:
        point = np.array(obj.matrix_world.translation)
        per_source[obj["source"]] = per_source.get(obj["source"], 0) + 1
        worst_cone = max(worst_cone, cone_distance(point, obj["cone"]))
        start, direction = source_line(obj["source"], obj["index"], lift)
        along = (point - start) @ direction / (direction @ direction)
        worst_line = max(worst_line, float(np.linalg.norm(start + along * direction - point)))
        low, high = RANGES["RAY"] if obj["source"] in POINTERS else RANGES[edge_mode]
        if not low - TOLERANCE <= along <= high + TOLERANCE:
            outside.append(obj.name)
    expected = expected or HITS_PER_SOURCE[edge_mode]
    run.check(f"{label}: markers per source", per_source == expected,
              f"{per_source} (expected {expected})")
    run.check(f"{label}: every marker on its cone", worst_cone < TOLERANCE,
              f"worst {worst_cone:.2e} m")
    run.check(f"{label}: every marker on its source line, within its range",
              worst_line < TOLERANCE and not outside, f"worst {worst_line:.2e} m, {outside}")
    run.check(f"{label}: markers carry cone, source, index, t, kind",
              all(all(k in obj for k in ("cone", "source", "index", "t", "kind")) for obj in found))


def redo_with_line_edges(run, prefix, marker_label, expected=None):
    """The redo panel of the last Cone Intersect, changed to edge_mode LINE: what the panel does
    when a property changes (set it on the last operator, undo its step, run it again)."""
    run.check(f"{prefix}redo panel shown", window_parts()[2]["HUD"].width > 1,
              f"HUD region {window_parts()[2]['HUD'].width} px wide")
    last = bpy.context.window_manager.operators[-1]
    run.require(f"{prefix}Cone Intersect is the operator the redo panel shows",
                last.bl_idname == "OBJECT_OT_cone_intersect", last.bl_idname)
    last.properties.edge_mode = "LINE"
    result, _ = call(bpy.ops.ed.undo_redo)
    run.check(f"{prefix}redo with edge_mode LINE finished", result == {"FINISHED"}, result)
    check_markers(run, "LINE", marker_label, expected)


def build_rails():
    """The edit-mode scene: "Rails" beside the mesh cone, both selected (Rails active), the
    rails RAILS_SELECTED and none of the cone's elements selected for edit mode."""
    mesh = bpy.data.meshes.new("Rails")
    mesh.from_pydata([p for rail in RAILS for p in rail], [(0, 1), (2, 3), (4, 5)], [])
    chosen = set(RAILS_SELECTED)
    for edge in mesh.edges:
        edge.select = edge.index in chosen
    for vertex in mesh.vertices:
        vertex.select = vertex.index // 2 in chosen
    rails = bpy.data.objects.new("Rails", mesh)
    bpy.context.scene.collection.children[0].objects.link(rails)
    cone = bpy.data.objects["Cone"].data
    for domain in (cone.vertices, cone.edges, cone.polygons):
        domain.foreach_set("select", np.zeros(len(domain), dtype=bool))
    bpy.context.view_layer.update()
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj.name in ("Cone", "Rails"))
    bpy.context.view_layer.objects.active = rails


def edit_snapshot():
    """snapshot() plus the mode and, per object in edit mode, its edit-mode vertices and its
    selected vertices and edges (read through bmesh: obj.data lags behind in edit mode)."""
    import bmesh

    state = snapshot()
    state["mode"] = bpy.context.mode
    with in_view3d():
        in_mode = list(bpy.context.objects_in_mode)
    state["edit meshes"] = {}
    for obj in in_mode:
        bm = bmesh.from_edit_mesh(obj.data)
        state["edit meshes"][obj.name] = {
            "co": np.round([v.co[:] for v in bm.verts], 6).tolist(),
            "selected vertices": [v.index for v in bm.verts if v.select],
            "selected edges": [e.index for e in bm.edges if e.select],
        }
    return state


def differences(before, after):
    """What differs between two edit_snapshot()s, for the check's detail."""
    names = set(before["objects"]) | set(after["objects"])
    changed = sorted(n for n in names if before["objects"].get(n) != after["objects"].get(n))
    meshes = sorted(n for n in set(before["edit meshes"]) | set(after["edit meshes"])
                    if before["edit meshes"].get(n) != after["edit meshes"].get(n))
    return (f"objects differing: {changed}; edit meshes differing: {meshes}; mode "
            f"{before['mode']} -> {after['mode']}; collections {after['collections']}")


def marker_places():
    return {m.name: np.round(np.array(m.matrix_world.translation), 6).tolist() for m in markers()}


def edit_mode_steps(run):
    """5. Edit mode: the operator on selected edges, its redo panel, and single-step undo."""
    build_rails()
    call(bpy.ops.ed.undo_push, message="Cone Hits UI test rails")
    yield REDRAW
    result, _ = call(bpy.ops.object.editmode_toggle, "INVOKE_DEFAULT")  # Tab
    with in_view3d():
        in_mode = sorted(o.name for o in bpy.context.objects_in_mode)
    run.require("Tab put the cone and the rails into multi-object edit mode",
                bpy.context.mode == "EDIT_MESH" and in_mode == ["Cone", "Rails"],
                f"{bpy.context.mode}, {in_mode}")
    yield REDRAW
    before = edit_snapshot()

    # From a menu the operator starts with the options it last ran with (LINE, spheres, from
    # the redo above): set edge_mode back, as a user would in the redo panel.
    result, reports = call(bpy.ops.object.cone_intersect, "INVOKE_DEFAULT", edge_mode="SEGMENT")
    hits = EDIT_HITS["SEGMENT"]["Rails"]
    run.check("edit mode: Cone Intersect finished", result == {"FINISHED"}, result)
    run.check("edit mode: Cone Intersect reports its counts",
              reports == [f"Info: {hits} hits from {len(RAILS_SELECTED)} lines on 1 cone"],
              reports)
    check_markers(run, "SEGMENT", "edit mode", EDIT_HITS["SEGMENT"])
    run.check("edit mode: only the selected edges are lines",
              {m["index"] for m in markers()} <= set(RAILS_SELECTED),
              sorted({m["index"] for m in markers()}))
    after_run = edit_snapshot()
    run.check("edit mode: still in edit mode with the same objects and selection",
              after_run["mode"] == "EDIT_MESH"
              and after_run["edit meshes"] == before["edit meshes"]
              and after_run["active"] == before["active"]
              and all(after_run["objects"][n]["selected"] == o["selected"]
                      for n, o in before["objects"].items()),
              differences(before, after_run))
    yield REDRAW

    redo_with_line_edges(run, "edit mode: ", "edit mode, after redo with edge_mode LINE",
                         EDIT_HITS["LINE"])
    redone = edit_snapshot()
    run.check("edit mode: redo kept edit mode, its objects and selection",
              redone["mode"] == "EDIT_MESH" and redone["edit meshes"] == before["edit meshes"],
              differences(before, redone))
    yield REDRAW

    result, _ = call(bpy.ops.ed.undo)
    run.check("edit mode: undo finished", result == {"FINISHED"}, result)
    yield REDRAW
    run.check("edit mode: one undo removed every marker", not markers(),
              [m.name for m in markers()])
    after = edit_snapshot()
    run.check("edit mode: undo restored the scene, mode and selection as they were",
              before == after, differences(before, after))

    # Undo must also restore markers that a second run only moved: run, lift the selected
    # rails (G Z 0.1), run again (the same markers refilled in place), then undo step by step.
    call(bpy.ops.object.cone_intersect, "INVOKE_DEFAULT", edge_mode="SEGMENT")
    first = marker_places()
    first_state = edit_snapshot()
    yield REDRAW
    call(bpy.ops.transform.translate, value=(0.0, 0.0, RAIL_LIFT), orient_type="GLOBAL")
    lifted = edit_snapshot()
    yield REDRAW
    call(bpy.ops.object.cone_intersect, "INVOKE_DEFAULT", edge_mode="SEGMENT")
    check_markers(run, "SEGMENT", "edit mode, run on the lifted rails", EDIT_HITS["SEGMENT"],
                  lift=RAIL_LIFT)
    second = marker_places()
    run.check("edit mode: the second run moved the markers", first.keys() == second.keys()
              and first != second, f"{first} -> {second}")
    yield REDRAW
    call(bpy.ops.ed.undo)
    yield REDRAW
    undone = edit_snapshot()
    run.check("edit mode: undo of the second run put the markers back where the first left them",
              marker_places() == first, f"{marker_places()} (expected {first})")
    run.check("edit mode: undo of the second run kept the lifted rails",
              undone == lifted, differences(lifted, undone))
    call(bpy.ops.ed.undo)
    yield REDRAW
    undone = edit_snapshot()
    run.check("edit mode: undo of the lift kept the first run's markers",
              undone == first_state and marker_places() == first, differences(first_state, undone))
    call(bpy.ops.ed.undo)
    yield REDRAW
    after = edit_snapshot()
    run.check("edit mode: undo of the first run removed every marker and restored the scene",
              not markers() and before == after, differences(before, after))

    # Mark as Cone, as the panel's button runs it, on the cone in edit mode: it changes only the
    # object's settings, which an edit-mesh undo step does not hold; one undo must take it back.
    bpy.context.view_layer.objects.active = bpy.data.objects["Cone"]
    call(bpy.ops.ed.undo_push, message="Cone Hits UI test: cone active")
    yield REDRAW
    marking = edit_snapshot()
    result, _ = call(bpy.ops.object.cone_hits_mark, "INVOKE_DEFAULT", "UI")
    run.check("edit mode: Mark as Cone turned the override on",
              result == {"FINISHED"} and bpy.data.objects["Cone"].cone_hits.is_cone, result)
    yield REDRAW
    call(bpy.ops.ed.undo)
    yield REDRAW
    after = edit_snapshot()
    run.check("edit mode: one undo took Mark as Cone back",
              not bpy.data.objects["Cone"].cone_hits.is_cone
              and after["mode"] == "EDIT_MESH" and after["edit meshes"] == marking["edit meshes"],
              f"is_cone {bpy.data.objects['Cone'].cone_hits.is_cone}; "
              f"{differences(marking, after)}")
    call(bpy.ops.object.editmode_toggle, "INVOKE_DEFAULT")
    run.check("Tab back to object mode", bpy.context.mode == "OBJECT", bpy.context.mode)


def panel_hook(run):
    panel = importlib.import_module(f"{MODULE}.addon.panel")

    def hook(self, context):
        # Runs right after the add-on's own draw(), in the same draw of the sidebar.
        obj = context.active_object
        run.drawn.append((obj.name if obj else None,
                          (panel.drawn_status(context, obj), panel.status_chars(context))))

    return hook


def wait_for_panel(run, active_name):
    """Redraws until the panel has drawn with active_name active; yields delays to the timer."""
    _, area, _ = window_parts()
    start = len(run.drawn)
    deadline = time.monotonic() + PANEL_TIMEOUT
    area.tag_redraw()
    while not any(name == active_name for name, _ in run.drawn[start:]):
        if time.monotonic() > deadline:
            return None
        yield REDRAW
    return next(drawn for name, drawn in reversed(run.drawn) if name == active_name)


def says(lines, summary, chars):
    """Whether the status labels say summary: its ", "-separated parts in order, each on
    labels of its own, wrapped at spaces only, no label longer than chars (but a single
    word)."""
    words = [word for part in summary.split(", ") for word in part.split(" ")]
    return ([word for line in lines for word in line.split(" ")] == words
            and len(lines) >= summary.count(", ") + 1
            and all(len(line) <= chars or " " not in line for line in lines))


def steps(run):
    window, area, regions = window_parts()
    prefs = bpy.context.preferences
    run.check("add-on enabled from the saved preferences", MODULE in prefs.addons)
    addon_file = pathlib.Path(importlib.import_module(MODULE).__file__)
    run.check("add-on loaded from the installed zip, not the repository",
              addon_file.parent.parent.name == "addons", addon_file)
    menus = [f.__module__ for f in getattr(bpy.types.VIEW3D_MT_object.draw, "_draw_funcs", [])]
    run.check("Object menu has the add-on's entry", f"{MODULE}.addon.operators" in menus, menus)

    build_scene()
    call(bpy.ops.ed.undo_push, message="Cone Hits UI test scene")
    before = snapshot()
    yield REDRAW

    # 2. The sidebar on the Cone Hits tab: wheel over the tab strip, as a user would, until the
    # add-on's panel draws (its tab is last; the wheel stops at the last tab).
    panel_cls = bpy.types.VIEW3D_PT_cone_hits
    run.check("panel registered in the sidebar's Cone Hits tab",
              (panel_cls.bl_space_type, panel_cls.bl_region_type, panel_cls.bl_category)
              == ("VIEW_3D", "UI", CATEGORY))
    hook = panel_hook(run)
    panel_cls.append(hook)
    area.spaces.active.show_region_ui = True
    yield REDRAW
    for _ in range(8):
        if run.drawn:
            break
        ui = regions["UI"]
        x, y = ui.x + ui.width - 12, ui.y + ui.height - 60
        window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        window.event_simulate(type="WHEELDOWNMOUSE", value="PRESS", x=x, y=y)
        yield REDRAW
    run.require("sidebar switched to the Cone Hits tab and the panel drew", run.drawn)

    lines, chars = yield from wait_for_panel(run, "Cone")
    run.check("status of the mesh cone, one short label per part", lines == EXPECTED_LINES
              and says(lines, EXPECTED_STATUS, chars), f"{lines} ({chars} characters a line)")
    cones = importlib.import_module(f"{MODULE}.addon.cones")
    for name in ("Spot", "Edges", "Cone"):
        bpy.context.view_layer.objects.active = bpy.data.objects[name]
        lines, chars = yield from wait_for_panel(run, name)
        try:
            sees = cones.read_cone(bpy.data.objects[name]).summary
        except cones.NotACone as exc:
            sees = f"not a cone ({exc})"
        run.check(f"status of {name} reads what the add-on sees, in short labels",
                  says(lines, sees, chars), f"{lines} (add-on: {sees!r}, {chars} a line)")
    yield REDRAW
    screenshot(run, "sidebar_panel")

    # 3. The operator as the Object menu runs it, then the redo panel, then Ctrl+Z.
    result, reports = call(bpy.ops.object.cone_intersect, "INVOKE_DEFAULT")
    hits = sum(HITS_PER_SOURCE["SEGMENT"].values())
    run.check("Cone Intersect finished", result == {"FINISHED"}, result)
    run.check("Cone Intersect reports its counts",
              reports == [f"Info: {hits} hits from {LINES} lines on {len(CONES)} cones"], reports)
    check_markers(run, "SEGMENT", "after Cone Intersect")
    yield REDRAW
    redo_with_line_edges(run, "", "after redo with edge_mode LINE")
    # Open the redo panel (a click on its header) and make the markers easier to see in the
    # screenshot with a second redo.
    hud = window_parts()[2]["HUD"]
    click(window, hud.x + 40, hud.y + hud.height // 2)
    last = bpy.context.window_manager.operators[-1]
    last.properties.display_type = "SPHERE"
    last.properties.display_size = 0.06
    call(bpy.ops.ed.undo_redo)
    run.check("second redo: markers drawn as spheres, still replaced, not doubled",
              len(markers()) == sum(HITS_PER_SOURCE["LINE"].values())
              and all(m.empty_display_type == "SPHERE" for m in markers()), len(markers()))
    yield REDRAW
    yield REDRAW
    screenshot(run, "markers")

    result, _ = call(bpy.ops.ed.undo)
    run.check("undo finished", result == {"FINISHED"}, result)
    yield REDRAW
    run.check("undo removed every marker", not markers(), [m.name for m in markers()])
    after = snapshot()
    changed = sorted(set(before["objects"]) ^ set(after["objects"])) or [
        name for name in before["objects"] if before["objects"][name] != after["objects"][name]]
    run.check("undo restored the scene as it was", before == after,
              f"objects differing: {changed}; collections {after['collections']}")

    # 4. Verify, as the sidebar's button runs it.
    result, reports = call(bpy.ops.object.cone_hits_verify, "INVOKE_DEFAULT", "UI")
    run.check("Verify finished", result == {"FINISHED"}, result)
    agree = [line for line in reports
             if line.startswith(f"Info: Raycast agrees: {hits} hits match the raycast on ")]
    run.check("Verify reports agreement on every hit", agree, reports)
    yield REDRAW

    yield from edit_mode_steps(run)
    run.result["completed"] = True


def main():
    args = sys.argv[sys.argv.index("--") + 1 :]
    if args[0] == "install":
        print("install:", bpy.ops.preferences.addon_install(filepath=args[1]))
        print("enable:", bpy.ops.preferences.addon_enable(module=MODULE))
        bpy.context.preferences.view.show_splash = False
        bpy.ops.wm.save_userpref()
        return
    run = Run(*args[1:3])
    run.shots.mkdir(parents=True, exist_ok=True)
    sequence = steps(run)

    def tick():
        try:
            return next(sequence)
        except StopIteration:
            pass
        except Exception:
            run.result["error"] = traceback.format_exc()
            print(run.result["error"], file=sys.stderr, flush=True)
        run.write()
        with in_view3d():
            bpy.ops.wm.quit_blender()
        return None

    bpy.app.timers.register(tick, first_interval=REDRAW)


main()

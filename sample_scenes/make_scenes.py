"""Write the sample scenes (small .blend files) into this folder, deterministically.

    blender --background --factory-startup --python sample_scenes/make_scenes.py -- [options]
    python sample_scenes/make_scenes.py [options]

The sample files are written by the OLDEST supported Blender, Debian's 3.4.1 (/usr/bin/blender):
every Blender reads files from older versions, but an older one cannot read (3.4 segfaults on)
files from a newer one. So any other Blender, or a Python with the bpy module (e.g.
~/.cache/cone-hits/bpy-4.5/bin/python), refuses to write into sample_scenes/ and only writes
elsewhere, with --output-dir DIR (for experiments, tests and --render). Every run builds the
same scenes from a factory-empty file and saves them uncompressed:

  stage.blend              three spot lights over a stage, laser beams (edges of "Lasers"), a
                           mesh cone "Pylon" (32 sides)
  degenerate_cases.blend   every degenerate case of the maths note as one labelled line (a
                           mesh object named after the case) against a mesh cone and, identically
                           placed, an exact analytic cone (a cone empty)
  transformed_cones.blend  mesh cones rotated, non-uniformly scaled, parented to a scaled and
                           rotated empty, and with rotation/scale/location applied; edges
                           ("Rails") and pointer empties aimed through each of them
  frustum_open_cone.blend  a capped frustum and an open cone (base not filled), pointer empties

--render OUT.png renders stage.blend with its hits (Workbench, headless) for the README; with
--no-build it renders the stage.blend already in --output-dir (default: this folder) and writes
nothing else, so any Blender or bpy can make the picture from the stored 3.4 file:

    blender --background --factory-startup --python sample_scenes/make_scenes.py
    ~/.cache/cone-hits/bpy-4.5/bin/python sample_scenes/make_scenes.py --no-build \\
        --render sample_scenes/stage.png

Expected results. Each scene stores what the checker must find:

    scene["cone_hits_expected"] = json.dumps({"<cone object name>": <analytic hit count>, ...})

The count is the number of analytic hits on that cone from every line source of the scene, read
as the operator reads them by default (edges are segments, empties rays along their local +Z):
the sum over lines of the solver's hit count, i.e. 2 for a crossing line, 1 for a touch
(TANGENT), 2 for a SEGMENT (its two ends). The numbers below come from the geometry as built
(each line is placed against its cone in the cone's own frame, where the hits are plain to
see; see the comments); build() then checks every count against addon.solver on the objects
as saved (32-bit vertices and matrices), and refuses to write a scene that disagrees.

The degenerate scene is exact although Blender stores 32-bit floats: the cones' and lines'
coordinates are small dyadic numbers (0.5, 1.5, ...), the mesh cone is Add > Mesh > Cone with 4
vertices snapped onto the unit circle, and the analytic cone is a cone empty (base radius = its
display size 1, apex 2 above), so nothing in them is rounded.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import bpy
import numpy as np
from mathutils import Matrix, Vector

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the repository root, for addon.solver (cross-check only)

from addon.solver import Cone, intersect  # noqa: E402

EXPECTED_KEY = "cone_hits_expected"
# The Blender (major, minor) that writes the files in this folder: the oldest one supported.
SAMPLE_BLENDER = (3, 4)
# The canonical cone of Add > Mesh > Cone (radius 1, depth 2): apex (0, 0, 1), base at z = -1.
CANONICAL = Cone.from_apex_base((0, 0, 1), (0, 0, -1), 1.0)


class Builder:
    """A factory-empty scene plus what it takes to check it: cones (name, local Cone, object)."""

    def __init__(self, name: str):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.name = name
        self.scene = bpy.context.scene
        self.cones: list[tuple[str, Cone, object]] = []

    def link(self, obj):
        self.scene.collection.objects.link(obj)
        return obj

    def mesh_cone(self, name, location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1), **options):
        bpy.ops.mesh.primitive_cone_add(location=location, rotation=rotation, **options)
        obj = bpy.context.object
        obj.scale = scale  # the operator's own scale option would go into the vertices
        obj.name = obj.data.name = name
        r1, r2 = options.get("radius1", 1.0), options.get("radius2", 0.0)
        depth = options.get("depth", 2.0)
        local = Cone.from_rings((0, 0, -depth / 2), r1, (0, 0, depth / 2), r2,
                                capped=options.get("end_fill_type", "NGON") != "NOTHING")
        self.cones.append((name, local, obj))
        return obj

    def spot(self, name, location, half_angle_deg):
        light = bpy.data.lights.new(name, "SPOT")
        light.spot_size = math.radians(2 * half_angle_deg)
        obj = self.link(bpy.data.objects.new(name, light))
        obj.location = location
        self.cones.append((name, Cone((0, 0, 0), (0, 0, -1), light.spot_size / 2), obj))
        return obj

    def cone_empty(self, name, location, size=1.0):
        obj = self.link(bpy.data.objects.new(name, None))
        obj.empty_display_type = "CONE"
        obj.empty_display_size = size
        obj.location = location
        self.cones.append((name, Cone.from_apex_base((0, 2 * size, 0), (0, 0, 0), size), obj))
        return obj

    def edges(self, name, segments):
        """One mesh object at the origin holding the segments [(start, end), ...] as edges."""
        verts = [v for seg in segments for v in seg]
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(verts, [(2 * i, 2 * i + 1) for i in range(len(segments))], [])
        return self.link(bpy.data.objects.new(name, mesh))

    def pointer(self, name, location, direction):
        """An arrow empty whose local +Z (the ray the operator casts) points along direction."""
        obj = self.link(bpy.data.objects.new(name, None))
        obj.empty_display_type = "SINGLE_ARROW"
        obj.location = location
        obj.rotation_mode = "QUATERNION"
        obj.rotation_quaternion = Vector(direction).to_track_quat("Z", "Y")
        return obj

    def solver_counts(self) -> dict[str, int]:
        """Hit counts per cone by addon.solver, from the objects as Blender stores them."""
        bpy.context.view_layer.update()
        origins, directions, t_max = [], [], []
        for obj in self.scene.objects:
            if any(obj is cone_obj for _, _, cone_obj in self.cones):
                continue
            m = np.array(obj.matrix_world)
            if obj.type == "MESH":
                co = np.array([m[:3, :3] @ v.co + m[:3, 3] for v in obj.data.vertices])
                for e in obj.data.edges:
                    a, b = e.vertices
                    origins.append(co[a])
                    directions.append(co[b] - co[a])
                    t_max.append(1.0)
            elif obj.type == "EMPTY":
                origins.append(m[:3, 3])
                directions.append(m[:3, 2])
                t_max.append(math.inf)
        counts = {}
        for name, local, obj in self.cones:
            inverse = np.linalg.inv(np.array(obj.matrix_world))
            o = np.array(origins) @ inverse[:3, :3].T + inverse[:3, 3]
            d = np.array(directions) @ inverse[:3, :3].T
            counts[name] = int(intersect(local, o, d, 0.0, np.array(t_max)).count.sum())
        return counts

    def check_meshes(self):
        """Every vertex of a mesh cone lies on the cone it was declared as (local space)."""
        for name, cone, obj in self.cones:
            if obj.type != "MESH":
                continue
            rel = np.array([v.co[:] for v in obj.data.vertices]) - cone.vertex
            h = rel @ cone.axis
            rho = np.linalg.norm(rel - h[:, None] * cone.axis, axis=1)
            if not np.allclose(rho, h * cone.slope, atol=1e-6):
                raise SystemExit(f"{self.name}: mesh {name} is not the cone {cone}")

    def save(self, out: pathlib.Path, expected: dict[str, int]) -> pathlib.Path:
        self.check_meshes()
        solved = self.solver_counts()
        if solved != expected:
            raise SystemExit(f"{self.name}: the solver finds {solved}, the scene was built for "
                             f"{expected}")
        self.scene[EXPECTED_KEY] = json.dumps(expected, sort_keys=True)
        path = out / f"{self.name}.blend"
        # Only the scene and what it uses (no screens, workspaces or preferences of the session
        # that made it): a few kB instead of ~400, and nothing but the scene to differ.
        bpy.data.libraries.write(str(path), {self.scene}, compress=False)
        return path


def local_to_world(obj, points):
    m = obj.matrix_world
    return [tuple(m @ Vector(p)) for p in points]


def stage(out):
    """Spots at height 4 pointing down (local -Z), lasers along X at fixed (y, z)."""
    b = Builder("stage")
    spots = [("Spot left", -2.0, 15.0), ("Spot centre", 0.0, 20.0), ("Spot right", 2.0, 25.0)]
    for name, x, half in spots:
        b.spot(name, (x, 0, 4), half)
    b.mesh_cone("Pylon", location=(0, 2, 0.5), radius1=0.5, depth=1.0)  # apex z=1, base z=0
    lasers = [(-5.0, 5.0, 0.0, 1.0), (-5.0, 5.0, 0.9, 2.0), (-5.0, 5.0, -0.5, 0.5),
              (-0.2, 0.2, 0.0, 1.0), (-5.0, 5.0, 2.0, 0.25)]  # (x0, x1, y, z)
    b.edges("Lasers", [((x0, y, z), (x1, y, z)) for x0, x1, y, z in lasers])
    # A horizontal line at (y, z) meets a vertical cone in the circle of its cross-section:
    # radius (apex z - z) tan(half-angle) for the spots, (1 - z) / 2 for the pylon. Two hits
    # where that circle reaches |y - centre y| and both chord ends lie within [x0, x1].
    # (name, axis x, axis y, apex z, lowest z, slope)
    cones = [(name, x, 0.0, 4.0, -math.inf, math.tan(math.radians(half)))
             for name, x, half in spots]
    cones.append(("Pylon", 0.0, 2.0, 1.0, 0.0, 0.5))
    expected = {}
    for name, cx, cy, apex_z, low_z, slope in cones:
        hits = 0
        for x0, x1, y, z in lasers:
            radius = (apex_z - z) * slope
            if low_z <= z <= apex_z and abs(y - cy) < radius:
                half_chord = math.sqrt(radius**2 - (y - cy) ** 2)
                hits += sum(x0 <= cx + s * half_chord <= x1 for s in (-1, 1))
        expected[name] = hits
    # By hand: every spot takes both ends of the chords at (0, 1) and (-0.5, 0.5); only the 25°
    # spot reaches y = 0.9 at z = 2 (radius 0.93); the short laser lies inside the centre beam
    # (no hit); the pylon is crossed only by the laser at y = 2, z = 0.25 (radius 0.375).
    assert expected == {"Spot left": 4, "Spot centre": 4, "Spot right": 6, "Pylon": 2}, expected
    return b.save(out, expected)


# The degenerate lines against CANONICAL (apex (0, 0, 1), axis -Z, slope 1/2, base radius 1 at
# z = -1, closed), each a segment with its hit count.
DEGENERATE = [
    # Touches the side at (0, 0.5, 0), perpendicular to the axis and to the generator there.
    ("perpendicular_tangent", (-2, 0.5, 0), (2, 0.5, 0), 1),
    # In the same tangent plane (spanned by (1, 0, 0) and the generator (0, 1, -2)), oblique.
    ("oblique_tangent", (-2, -0.5, 2), (2, 1.5, -2), 1),
    # Through the apex from outside the double cone: a touch at the vertex.
    ("through_vertex_outside", (-2, 0, 1), (2, 0, 1), 1),
    # Through the apex along the axis: enters at the vertex, leaves through the base centre.
    ("through_vertex_inside", (0, 0, 2), (0, 0, -2), 2),
    # On the generator through (0, 1, -1): a SEGMENT from the apex to the rim (2 ends).
    ("along_generator", (0, -0.5, 2), (0, 1.5, -2), 2),
    # Parallel to that generator through the axis point (0, 0, 0): one root on the side at
    # (0, -0.25, 0.5), then inside until it leaves through the base at (0, 0.5, -1).
    ("parallel_to_generator", (0, -1, 2), (0, 1, -2), 2),
    # Parallel to the generator inside its tangent plane, beside it: never meets the cone.
    ("parallel_beside_generator", (1, -0.5, 2), (1, 1.5, -2), 0),
    # In the base plane across the disk: a SEGMENT chord (2 ends).
    ("in_cap_plane", (-2, 0.5, -1), (2, 0.5, -1), 2),
    # In the base plane tangent to the rim at (0, 1, -1): a touch.
    ("rim_tangent_in_cap_plane", (-2, 1, -1), (2, 1, -1), 1),
    # Through the rim point (0, 1, -1) from below the base to outside the side: a touch.
    ("grazing_rim", (-1, 1, 0), (1, 1, -2), 1),
]


def degenerate_cases(out):
    b = Builder("degenerate_cases")
    mesh = b.mesh_cone("Mesh cone", location=(-3, 0, 0), vertices=4)
    # Blender's sin/cos leave the 4 ring vertices ~1e-8 off (0, +-1) and (+-1, 0): snap them.
    for v in mesh.data.vertices:
        v.co = tuple(round(c) for c in v.co)
    b.cone_empty("Analytic cone", location=(3, 0, 0))
    # The cone empty's own frame: apex (0, 2, 0), base radius 1 in the XZ plane, axis -Y; the
    # canonical (x, y, z) sits there at (x, z + 1, y). Every coordinate stays dyadic.
    segments = {}
    for label, start, end, _ in DEGENERATE:
        segments[f"mesh_{label}"] = [(x - 3, y, z) for x, y, z in (start, end)]
        segments[f"analytic_{label}"] = [(x + 3, z + 1, y) for x, y, z in (start, end)]
    for name, seg in segments.items():
        b.edges(name, [tuple(seg)])
    # The lines stay within 2 of their own cone's axis, 6 apart: none reaches the other cone.
    total = sum(count for *_, count in DEGENERATE)
    return b.save(out, {"Mesh cone": total, "Analytic cone": total})


# Per cone of transformed_cones: lines in the canonical cone's own frame, with their counts.
CANONICAL_LINES = [
    ((-2, 0, 0), (2, 0, 0), 2),  # across at z = 0 (radius 0.5): in and out
    ((0.2, 0, 2), (0.2, 0, -2), 2),  # down beside the axis: side at z = 0.6, out through base
    ((-2, 1.5, 0), (2, 1.5, 0), 0),  # beside it
]
# A ray from below the base, up along the axis 0.3 beside it: base, then side at z = 0.4.
POINTER = ((0.3, 0, -3), (0, 0, 1), 2)


def transformed_cones(out):
    b = Builder("transformed_cones")
    b.mesh_cone("Rotated", location=(0, 0, 0), rotation=(0.5, 0.3, 0.9))
    b.mesh_cone("Scaled", location=(9, 0, 0), rotation=(0, 0, 0.4), scale=(2, 0.5, 1.5))
    rig = b.link(bpy.data.objects.new("Rig", None))
    rig.location, rig.rotation_euler, rig.scale = (0, 9, 0), (0.3, 0, 0), (1.5, 1.5, 1.5)
    # The rig is an empty, so a line source too: its ray (+Z, tilted) passes x = 0, while the
    # child sits 3 to the side (radius 1.5 after the rig's scale).
    child = b.mesh_cone("Parented", rotation=(0, 0.6, 0), location=(2, 0, 0))
    child.parent = rig
    # Scaled along its axis only (a non-uniform scale across it would make it elliptic).
    applied = b.mesh_cone("Applied", location=(9, 9, 0), rotation=(0.7, 0.2, 0),
                          scale=(1.5, 1.5, 0.8))
    bpy.context.view_layer.update()
    frames = {name: obj.matrix_world.copy() for name, _, obj in b.cones}
    # Ctrl+A: the transform goes into the vertices; the analytic cone is then the canonical one
    # moved by the old matrix (the add-on has to fit it, axis and all, from the vertices).
    bpy.ops.object.select_all(action="DESELECT")
    applied.select_set(True)
    bpy.context.view_layer.objects.active = applied
    bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
    b.cones[-1] = ("Applied", _moved(CANONICAL, frames["Applied"]), applied)
    segments = []
    for name, m in frames.items():
        for start, end, _ in CANONICAL_LINES:
            segments.append(tuple(m @ Vector(p) for p in (start, end)))
        origin, direction, _ = POINTER
        b.pointer(f"Pointer {name}", m @ Vector(origin), m.to_3x3() @ Vector(direction))
    b.edges("Rails", segments)
    # t is invariant under the affine frame, so each cone sees its lines as the canonical
    # cone sees the canonical lines; the cones are 9 apart and no line reaches another one.
    per_cone = sum(count for *_, count in CANONICAL_LINES) + POINTER[2]
    return b.save(out, dict.fromkeys(frames, per_cone))


def _moved(cone: Cone, m: Matrix) -> Cone:
    """The image of a canonical (axis -Z) cone under m, which scales its local XY plane
    uniformly: apex and base centre map through m, the base radius scales like local X."""
    mm = np.array(m)
    apex = mm[:3, :3] @ cone.vertex + mm[:3, 3]
    base = mm[:3, :3] @ (cone.vertex + cone.height * cone.axis) + mm[:3, 3]
    ring = mm[:3, :3] @ np.array([1.0, 0.0, 0.0])
    return Cone.from_apex_base(apex, base, float(np.linalg.norm(ring)))


def frustum_open_cone(out):
    b = Builder("frustum_open_cone")
    # Frustum: radius 1 at z = -1, radius 0.5 at z = 1 (radius 0.75 at z = 0), both caps filled.
    b.mesh_cone("Frustum", radius1=1.0, radius2=0.5, depth=2.0)
    # Open cone at y = 5: apex (0, 5, 1), rim of radius 1 at z = -1, no base.
    b.mesh_cone("Open cone", location=(0, 5, 0), end_fill_type="NOTHING")
    pointers = [
        ("up_through_caps", (0.2, 0, -3), (0, 0, 1)),  # bottom cap, top cap: 2
        ("across_frustum", (-3, 0, 0), (1, 0, 0)),  # x = -0.75 and 0.75: 2
        ("over_frustum", (-3, 0, 1.5), (1, 0, 0)),  # above the top cap: 0
        ("away_from_frustum", (-3, 0, 0), (-1, 0, 0)),  # a ray pointing away: 0
        ("inside_frustum", (0, 0, 0), (1, 0, 0)),  # from inside, out at x = 0.75: 1
        ("up_through_open_base", (0.2, 5, -3), (0, 0, 1)),  # no base; side at z = 0.6: 1
        ("across_open_cone", (-3, 5, 0), (1, 0, 0)),  # x = -0.5 and 0.5: 2
        ("down_into_open_cone", (0, 5.1, 3), (0, 0, -1)),  # side at z = 0.8, out the base: 1
    ]
    for name, location, direction in pointers:
        b.pointer(name, location, direction)
    # Lines at y = 0 stay 4 away from the open cone (radius <= 1 at y = 5), and vice versa.
    return b.save(out, {"Frustum": 5, "Open cone": 4})


SCENES = [stage, degenerate_cases, transformed_cones, frustum_open_cone]


def refusal(out: pathlib.Path, version: tuple[int, ...]) -> str | None:
    """Why a Blender of this version may not write the scenes into out (None: it may)."""
    if pathlib.Path(out).resolve() != HERE or tuple(version[:2]) == SAMPLE_BLENDER:
        return None
    have, want = ".".join(map(str, version[:3])), ".".join(map(str, SAMPLE_BLENDER))
    return (f"make_scenes.py: refusing to write the sample scenes into {HERE} with Blender "
            f"{have}.\n  They are written by Blender {want}, the oldest supported one: a newer "
            f"Blender's files crash Blender {want} (every Blender reads older files). Use\n"
            f"    /usr/bin/blender --background --factory-startup --python {__file__}\n"
            f"  or pass --output-dir DIR (any other folder) for experiments and --render.")


def build(out: pathlib.Path) -> list[pathlib.Path]:
    reason = refusal(out, bpy.app.version)
    if reason:
        raise SystemExit(reason)
    out.mkdir(parents=True, exist_ok=True)
    return [make(out) for make in SCENES]


def render(blend: pathlib.Path, png: pathlib.Path, size=(640, 360)) -> None:
    """Render a scene with its hits in Workbench. The hit points come from addon.solve (what the
    operator marks); beams, lasers and hits get stand-in geometry, since lights, edges and
    empties do not render."""
    from addon.cones import split_selection
    from addon.lines import read_lines
    from addon.solve import solve

    bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False, use_scripts=False)
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cones, _, others = split_selection(scene.objects, depsgraph)
    hits = solve(cones, read_lines(others, depsgraph)[0]).points
    dress = bpy.data.collections.new("Dressing")
    scene.collection.children.link(dress)

    def add(obj, colour):
        obj.color = colour
        dress.objects.link(obj)

    for obj in scene.objects:
        if obj.type == "LIGHT" and obj.data.type == "SPOT":
            depth = obj.location.z
            bpy.ops.mesh.primitive_cone_add(vertices=64, radius1=depth * math.tan(
                obj.data.spot_size / 2), depth=depth, location=obj.location - Vector((0, 0,
                depth / 2)), end_fill_type="NOTHING")
            beam = bpy.context.object
            bpy.context.scene.collection.objects.unlink(beam)
            add(beam, (1.0, 0.85, 0.3, 0.25))
    for edge in scene.objects["Lasers"].data.edges:
        a, b = (scene.objects["Lasers"].data.vertices[i].co for i in edge.vertices)
        bpy.ops.mesh.primitive_cylinder_add(vertices=8, radius=0.015, depth=(b - a).length,
                                            location=(a + b) / 2)
        laser = bpy.context.object
        laser.rotation_mode = "QUATERNION"
        laser.rotation_quaternion = (b - a).to_track_quat("Z", "Y")
        bpy.context.scene.collection.objects.unlink(laser)
        add(laser, (1.0, 0.1, 0.1, 1.0))
    for point in hits:
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.06, location=tuple(point))
        dot = bpy.context.object
        bpy.context.scene.collection.objects.unlink(dot)
        add(dot, (0.1, 0.9, 0.2, 1.0))
    bpy.ops.mesh.primitive_plane_add(size=12)
    floor = bpy.context.object
    bpy.context.scene.collection.objects.unlink(floor)
    add(floor, (0.35, 0.35, 0.4, 1.0))
    scene.objects["Pylon"].color = (0.3, 0.5, 1.0, 1.0)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    dress.objects.link(camera)
    camera.location = (0, -12.5, 5.5)
    camera.rotation_euler = (math.radians(72), 0, 0)
    scene.camera = camera
    scene.render.engine = "BLENDER_WORKBENCH"
    # The file's colour management comes from the Blender that wrote it (3.4: Filmic). Render
    # with a factory scene's view transform of this Blender, as the picture always was: AgX
    # from Blender 4.0 on (3.4 has no AgX; its default is Filmic).
    scene.view_settings.view_transform = "AgX" if bpy.app.version >= (4, 0, 0) else "Filmic"
    shading = scene.display.shading
    shading.color_type = "OBJECT"
    shading.light = "STUDIO"
    shading.show_xray = False
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100
    scene.render.filepath = str(png)
    # No metadata (date, render time, the .blend's absolute path): the same pixels, same bytes.
    for name in dir(scene.render):
        if name.startswith("use_stamp_"):
            setattr(scene.render, name, False)
    bpy.ops.render.render(write_still=True)


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", "--out", dest="out", type=pathlib.Path, default=HERE,
                        metavar="DIR",
                        help="folder for the .blend files (default: this folder, which only "
                             f"Blender {'.'.join(map(str, SAMPLE_BLENDER))} may write)")
    parser.add_argument("--render", type=pathlib.Path, metavar="OUT.png",
                        help="also render stage.blend with its markers to this PNG")
    parser.add_argument("--no-build", action="store_true",
                        help="write no .blend: only render (--render) the stage.blend already "
                             "in --output-dir")
    args = parser.parse_args(argv)
    if args.no_build and not args.render:
        parser.error("--no-build only makes sense with --render")
    if not args.no_build:
        for path in build(args.out):
            print(f"wrote {path}")
    if args.render:
        render(args.out / "stage.blend", args.render.resolve())
        print(f"rendered {args.render}")


if __name__ == "__main__":
    if bpy.app.binary_path:  # a Blender binary keeps its own arguments; ours follow "--"
        main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
    else:  # a Python with the bpy module (whose binary_path is empty)
        main(sys.argv[1:])

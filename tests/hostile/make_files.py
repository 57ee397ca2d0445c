"""Build the batch checker's test files: good, failing, empty, hostile, broken.

    python tests/hostile/make_files.py OUT_DIR CANARY_PREFIX          (a Python with bpy)
    blender --background --factory-startup --python tests/hostile/make_files.py -- OUT_DIR CANARY

Each Blender builds its own files (a 4.x file can crash Blender 3.4). The scene in good.blend:
- "Cone": Add > Mesh > Cone defaults (apex (0, 0, 1), 32-gon base of radius 1 at z = -1);
- "Spot": a spot light at (5, 0, -3) turned to aim up (local -Z up), spot_size 40°: half-angle
  20°, an infinite cone that opens upwards (so the pointer's downward ray never meets it);
- "Lines": three edges. At height z the mesh cone's radius is (1 - z) / 2, so the edge along x
  at z = 0 through the axis crosses it twice (x = ±0.5), the one at z = -0.5, y = 0.2 twice
  (radius 0.75 > 0.2), and the one at z = 0.5, y = 0.9 misses (radius 0.25); the edge along x at
  z = 0 from x = 3.5 to 6.5 meets the spot's cone (radius 3 tan 20° = 1.09 around x = 5) twice,
  the others stay 2 away from its axis where its radius is at most 3.5 tan 20° = 1.27;
- "Pointer": an empty at (0.3, 0, 3) whose local +Z points down: its ray enters the side at
  radius 0.3 (z = 0.4) and leaves through the base (z = -1), two hits;
so scene["cone_hits_expected"] = {"Cone": 6, "Spot": 2}. failing.blend stores {"Cone": 5, ...}.
hostile.blend is good.blend plus a text block marked Register and a driver with a Python
expression (on the spot's energy), each writing CANARY_PREFIX + ".text" / ".driver" if run.
empty.blend holds only a cube (lines, no cone). truncated.blend is half of good.blend;
not_a_blend.blend is text.
"""

import json
import math
import os
import sys

import bpy

EXPECTED = {"Cone": 6, "Spot": 2}


def scene_with_cones():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_cone_add()
    bpy.context.object.name = "Cone"
    spot = bpy.data.objects.new("Spot", bpy.data.lights.new("Spot", "SPOT"))
    spot.data.spot_size = math.radians(40)
    spot.location = (5, 0, -3)
    spot.rotation_euler = (math.pi, 0, 0)
    scene.collection.objects.link(spot)
    mesh = bpy.data.meshes.new("Lines")
    mesh.from_pydata([(-3, 0, 0), (3, 0, 0), (-3, 0.2, -0.5), (3, 0.2, -0.5), (-3, 0.9, 0.5),
                      (3, 0.9, 0.5), (3.5, 0, 0), (6.5, 0, 0)],
                     [(0, 1), (2, 3), (4, 5), (6, 7)], [])
    lines = bpy.data.objects.new("Lines", mesh)
    collection = bpy.data.collections.new("Beams")
    scene.collection.children.link(collection)
    collection.objects.link(lines)
    pointer = bpy.data.objects.new("Pointer", None)
    pointer.location = (0.3, 0, 3)
    pointer.rotation_euler = (math.pi, 0, 0)
    scene.collection.objects.link(pointer)
    return scene


def save(path, scene, expected):
    if expected is not None:
        scene["cone_hits_expected"] = json.dumps(expected)
    bpy.ops.wm.save_as_mainfile(filepath=path)


def main(out, canary):
    os.makedirs(out, exist_ok=True)
    save(os.path.join(out, "good.blend"), scene_with_cones(), EXPECTED)
    save(os.path.join(out, "failing.blend"), scene_with_cones(), {**EXPECTED, "Cone": 5})
    scene = scene_with_cones()
    text = bpy.data.texts.new("register_canary.py")
    text.write(f"open({canary + '.text'!r}, 'w').write('the text block ran')\n")
    text.use_module = True
    curve = bpy.data.lights["Spot"].driver_add("energy")
    curve.driver.type = "SCRIPTED"
    curve.driver.expression = f"open({canary + '.driver'!r}, 'w').write('driver ran') * 0 + 100"
    save(os.path.join(out, "hostile.blend"), scene, EXPECTED)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    save(os.path.join(out, "empty.blend"), bpy.context.scene, None)
    with open(os.path.join(out, "good.blend"), "rb") as f:
        data = f.read()
    with open(os.path.join(out, "truncated.blend"), "wb") as f:
        f.write(data[: len(data) // 2])
    with open(os.path.join(out, "not_a_blend.blend"), "w") as f:
        f.write("This is a text file with a .blend name.\n")


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(*args)
    sys.stdout.flush()
    # A saved Python driver can make the bpy module hang in its exit handlers.
    os._exit(0)

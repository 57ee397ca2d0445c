"""Build the scenes the batch checker once got wrong without a word: disabled objects (also
ones that others depend on), a missing library (also a nested one), a library that lost an
object, a name shared by a local and a linked object or collection, a collection instance,
several scenes or view layers.

    python tests/hostile/make_tricky_files.py OUT_DIR                           (a Python with bpy)
    blender --background --factory-startup --python tests/hostile/make_tricky_files.py -- OUT_DIR

Each builds on make_files.scene_with_cones (good.blend's scene: expectations {"Cone": 6,
"Spot": 2}, of which the pointer empty's ray makes 2 of the cone's):
- disabled.blend: the pointer disabled in viewports, and a collection disabled in viewports
  holding an empty whose ray would cross the cone; "Lines" hidden with the eye icon, which is
  still checked. Expected {"Cone": 4, "Spot": 2}.
- depended_on.blend: plus three objects disabled in viewports that Blender still evaluates,
  since others depend on them: "Rig", an empty at (0.2, 0, -5) that is the pointer's parent;
  "Target", an empty at (-0.2, 0, -5), the target of a Copy Rotation constraint on "Lines"
  (it changes nothing: both are unrotated); "Cutter", an edge along x at z = 0.1, the operand
  of a Boolean modifier on "Block", a cube at (30, 0, 0) that it does not reach (12 edges, no
  hits). As lines they would add 6 hits on the cone (two each) and 2 on the spot (the rays
  along +Z enter its infinite cone high up). Expected as good.blend.
- instanced.blend: plus an empty instancing a collection that holds another cone; the empty,
  at (0.2, 0, -5), would cross the cone twice as a ray along +Z. Expected as good.blend.
- instancers.blend: plus, far off at x >= 100, where no line or cone of good.blend's reaches,
  three other kinds of instancer, each placing a cone that is in no collection of the scene:
  "Emitter", a plane with a hair particle system of 10 particles rendered as "HairCone";
  "Nodes", a plane whose Geometry Nodes put "NodeCone" on each of its 4 vertices as an
  instance; "Verts", a plane instancing its child "VertCone" (a cone empty far from every line,
  checked itself) at its 4 vertices. Expected as good.blend, with "VertCone": 0.
- drawn.blend: plus a poly curve "Laser" from (-3, 0, 0) to (3, 0, 0), which would cross the
  cone twice, bevelled, a text "Label" and a camera "Camera": no line sources (the first two
  are noted); and "Dots", a plane at x = 100 (4 edges that miss) whose Geometry Nodes output
  its mesh and a point per vertex. Expected as good.blend.
- two_scenes.blend: good.blend's scene "Layout", active, and an empty scene "Edit".
- background_set.blend: good.blend's scene, "Shot", whose background set is a scene "Env"
  holding "Set Beam", an edge across the cone (which the checker does not read).
- two_layers.blend: good.blend's scene with a second view layer "Lookdev", active, which
  excludes "Beams" (the first is still called "ViewLayer", as in a new file). Expected
  {"Cone": 2, "Spot": 0}: the pointer's hits.
- name_clash.blend: a local "Cone" at (5, 0, 0) and a linked "Cone" (64 sides, radius 2,
  depth 3, at the origin) from lib/asset_lib.blend, and "Beam", one edge along x at z = 0
  crossing both twice. Expected {"Cone": 2, "Cone [asset_lib.blend]": 2}.
- linked_set.blend: a cone, a collection "Set" linked from set/set.blend (an edge along x at
  z = 0: two hits) and a local collection also called "Set" (an edge at z = 5 that misses).
  Expected {"Cone": 2}.
- missing_library.blend: good.blend's scene plus an empty linked from gone/props.blend, which
  is deleted after saving.
- object_gone.blend: good.blend's scene plus an empty "Prop" linked from props/props.blend,
  which is then saved again holding only "Renamed": the library is there, the object is not.
- nested.blend: a cone and "Holder", linked from nest/outer.blend, whose mesh (an edge along x
  at z = 0, two hits) outer.blend links from nest/inner/beam.blend: a nested library.
  Expected {"Cone": 2}.
- unseen_cones.blend: "Beam", an edge along x at z = 0, and none of the cones that its stored
  expectation names: "Smooth" (Add › Mesh › Cone with a Subdivision Surface modifier), "Off"
  (a cone disabled in viewports), "Shelved" (a cone in a collection excluded from the view
  layer), "Flood" (a spot of 180°) and "Gone" (no object).
- nested_missing.blend: the same through nest/outer_gone.blend, whose mesh comes from
  nest/inner/gone.blend, which is deleted after saving.
"""

import math
import os
import sys

import bpy

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)  # a Blender binary does not put the repository on its import path

from tests import scenes  # noqa: E402
from tests.hostile.make_files import EXPECTED, scene_with_cones  # noqa: E402


def disabled(out):
    scene = scene_with_cones()
    off = bpy.data.collections.new("Off")
    scene.collection.children.link(off)
    stray = scenes.add_empty("Stray", location=(0.2, 0, -5))
    scenes.move_to_collection(stray, off)
    # Evaluated first, as a user's scene is: 3.4 then keeps the matrices it saves.
    bpy.context.view_layer.update()
    bpy.data.objects["Pointer"].hide_viewport = True
    off.hide_viewport = True
    bpy.data.objects["Lines"].hide_set(True)
    scenes.save(os.path.join(out, "disabled.blend"), {**EXPECTED, "Cone": 4})


def depended_on(out):
    scene_with_cones()
    pointer = bpy.data.objects["Pointer"]
    rig = scenes.add_empty("Rig", location=(0.2, 0, -5))
    pointer.parent = rig
    pointer.matrix_parent_inverse = rig.matrix_world.inverted()  # the pointer stays put
    target = scenes.add_empty("Target", location=(-0.2, 0, -5))
    bpy.data.objects["Lines"].constraints.new("COPY_ROTATION").target = target
    cutter = scenes.add_edges("Cutter", [(-3, 0, 0.1)], [(3, 0, 0.1)])
    bpy.ops.mesh.primitive_cube_add(location=(30, 0, 0))
    bpy.context.object.name = "Block"
    bpy.context.object.modifiers.new("Cut", "BOOLEAN").object = cutter
    bpy.context.view_layer.update()
    for obj in (rig, target, cutter):
        obj.hide_viewport = True
    scenes.save(os.path.join(out, "depended_on.blend"), EXPECTED)


def instanced(out):
    scene_with_cones()
    rig = bpy.data.collections.new("Rig")
    scenes.move_to_collection(scenes.add_cone("RigCone", location=(0, 0, 5)), rig)
    scenes.add_collection_instance("RigInstance", rig, location=(0.2, 0, -5))
    scenes.save(os.path.join(out, "instanced.blend"), EXPECTED)


def _plane(name, x):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(x, 0, 0), (x + 1, 0, 0), (x + 1, 1, 0), (x, 1, 0)], [], [(0, 1, 2, 3)])
    return scenes.link(bpy.data.objects.new(name, mesh))


def _unlinked_cone(name):
    cone = scenes.add_cone(name)
    bpy.context.scene.collection.objects.unlink(cone)
    # A particle system's instance object is no user of it: saved without one, it is dropped.
    cone.use_fake_user = True
    return cone


def _node_tree(obj, name):
    """A Geometry Nodes modifier on obj: (its tree, the group input node, the group output)."""
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    if hasattr(tree, "interface"):  # 4.0 on
        for in_out in ("INPUT", "OUTPUT"):
            tree.interface.new_socket("Geometry", in_out=in_out,
                                      socket_type="NodeSocketGeometry")
    else:
        tree.inputs.new("NodeSocketGeometry", "Geometry")
        tree.outputs.new("NodeSocketGeometry", "Geometry")
    obj.modifiers.new(name, "NODES").node_group = tree
    return tree, tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")


def _instancing_nodes(obj, instanced):
    """A Geometry Nodes modifier on obj putting instanced (as an instance) on each vertex."""
    tree, group_in, group_out = _node_tree(obj, "Instancing")
    info = tree.nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = instanced
    info.inputs["As Instance"].default_value = True
    on_points = tree.nodes.new("GeometryNodeInstanceOnPoints")
    tree.links.new(group_in.outputs[0], on_points.inputs["Points"])
    tree.links.new(info.outputs["Geometry"], on_points.inputs["Instance"])
    tree.links.new(on_points.outputs[0], group_out.inputs[0])


def points_beside_mesh(obj):
    """A Geometry Nodes modifier on obj that outputs its mesh and a point at each vertex: the
    depsgraph lists the points as an instance of obj itself, which places no object."""
    tree, group_in, group_out = _node_tree(obj, "Dots")
    points = tree.nodes.new("GeometryNodeMeshToPoints")
    join = tree.nodes.new("GeometryNodeJoinGeometry")
    tree.links.new(group_in.outputs[0], points.inputs["Mesh"])
    for source in (group_in.outputs[0], points.outputs[0]):
        tree.links.new(source, join.inputs[0])
    tree.links.new(join.outputs[0], group_out.inputs[0])


def instancers(out):
    scene_with_cones()
    emitter = _plane("Emitter", 100)
    settings = emitter.modifiers.new("Hair", "PARTICLE_SYSTEM").particle_system.settings
    settings.type, settings.count, settings.hair_length = "HAIR", 10, 0.1
    settings.render_type, settings.instance_object = "OBJECT", _unlinked_cone("HairCone")
    _instancing_nodes(_plane("Nodes", 110), _unlinked_cone("NodeCone"))
    verts = _plane("Verts", 120)
    child = scenes.add_empty("VertCone", display_type="CONE", size=0.1, location=(120, 5, 5))
    child.parent, verts.instance_type = verts, "VERTS"
    bpy.context.view_layer.update()
    scenes.save(os.path.join(out, "instancers.blend"), {**EXPECTED, "VertCone": 0})


def drawn(out):
    scene = scene_with_cones()
    curve = bpy.data.curves.new("Laser", "CURVE")
    curve.bevel_depth = 0.01  # a mesh of its own, which the depsgraph lists as an instance
    spline = curve.splines.new("POLY")
    spline.points.add(1)
    spline.points[0].co = (-3.0, 0.0, 0.0, 1.0)
    spline.points[1].co = (3.0, 0.0, 0.0, 1.0)
    for name, data in (("Laser", curve), ("Label", bpy.data.curves.new("Label", "FONT")),
                       ("Camera", bpy.data.cameras.new("Camera"))):
        scene.collection.objects.link(bpy.data.objects.new(name, data))
    points_beside_mesh(_plane("Dots", 100))
    bpy.context.view_layer.update()
    scenes.save(os.path.join(out, "drawn.blend"), EXPECTED)


def two_scenes(out):
    layout = scene_with_cones()
    layout.name = "Layout"
    bpy.data.scenes.new("Edit")
    bpy.context.window.scene = layout
    scenes.save(os.path.join(out, "two_scenes.blend"), EXPECTED)


def background_set(out):
    layout = scene_with_cones()
    layout.name = "Shot"
    env = bpy.data.scenes.new("Env")
    # A beam across the cone that the viewport shows in "Shot", through its background set.
    beam = scenes.add_edges("Set Beam", [(-3, 0, 0.2)], [(3, 0, 0.2)])
    layout.collection.objects.unlink(beam)
    env.collection.objects.link(beam)
    layout.background_set = env
    scenes.save(os.path.join(out, "background_set.blend"), EXPECTED)


def two_layers(out):
    scene = scene_with_cones()
    lookdev = scene.view_layers.new("Lookdev")
    lookdev.layer_collection.children["Beams"].exclude = True
    bpy.context.window.view_layer = lookdev
    scenes.save(os.path.join(out, "two_layers.blend"), {"Cone": 2, "Spot": 0})


def name_clash(out):
    library = os.path.join(out, "lib", "asset_lib.blend")
    os.makedirs(os.path.dirname(library), exist_ok=True)
    scenes.reset()
    scenes.add_cone("Cone", vertices=64, radius1=2, depth=3)
    scenes.save(library)
    scenes.reset()
    scenes.add_cone("Cone", location=(5, 0, 0))
    scenes.link_objects(library, "Cone")
    scenes.add_edges("Beam", [(-3, 0, 0)], [(8, 0, 0)])
    scenes.save(os.path.join(out, "name_clash.blend"),
                {"Cone": 2, "Cone [asset_lib.blend]": 2})


def linked_set(out):
    library = os.path.join(out, "set", "set.blend")
    os.makedirs(os.path.dirname(library), exist_ok=True)
    scenes.reset().collection.children.link(bpy.data.collections.new("Set"))
    scenes.move_to_collection(scenes.add_edges("SetBeam", [(-3, 0, 0)], [(3, 0, 0)]),
                              bpy.data.collections["Set"])
    scenes.save(library)
    scene = scenes.reset()
    scenes.add_cone("Cone")
    with bpy.data.libraries.load(library, link=True, relative=True) as (_, into):
        into.collections = ["Set"]
    scene.collection.children.link(into.collections[0])
    local = bpy.data.collections.new("Set")
    scene.collection.children.link(local)
    scenes.move_to_collection(scenes.add_edges("LocalBeam", [(-3, 0, 5)], [(3, 0, 5)]), local)
    scenes.save(os.path.join(out, "linked_set.blend"), {"Cone": 2})


def _linking_a_prop(out, folder, name):
    """out/NAME: the cones' scene with the empty "Prop" (a ray into the mesh cone) linked from
    out/FOLDER/props.blend, its expectations counting the prop's hits; returns the library."""
    library = os.path.join(out, folder, "props.blend")
    os.makedirs(os.path.dirname(library), exist_ok=True)
    scenes.reset()
    scenes.add_empty("Prop", location=(0.3, 0, 3), rotation=(math.pi, 0, 0))
    scenes.save(library)
    scene_with_cones()
    scenes.link_objects(library, "Prop")
    scenes.save(os.path.join(out, name), {**EXPECTED, "Cone": 8})
    return library


def missing_library(out):
    os.remove(_linking_a_prop(out, "gone", "missing_library.blend"))


def object_gone(out):
    library = _linking_a_prop(out, "props", "object_gone.blend")
    scenes.reset()
    scenes.add_empty("Renamed", location=(0.3, 0, 3), rotation=(math.pi, 0, 0))
    scenes.save(library)


def _nested(out, name, outer, inner):
    """out/name.blend linking "Holder" from outer, whose mesh outer links from inner."""
    outer, inner = os.path.join(out, "nest", outer), os.path.join(out, "nest", "inner", inner)
    os.makedirs(os.path.dirname(inner), exist_ok=True)
    scenes.reset()
    scenes.add_edges("Beam", [(-3, 0, 0)], [(3, 0, 0)])
    scenes.save(inner)
    scenes.reset()
    with bpy.data.libraries.load(inner, link=True, relative=True) as (_, into):
        into.meshes = ["Beam"]
    scenes.link(bpy.data.objects.new("Holder", into.meshes[0]))
    scenes.save(outer)
    scenes.reset()
    scenes.add_cone("Cone")
    scenes.link_objects(outer, "Holder")
    scenes.save(os.path.join(out, name), {"Cone": 2})
    return inner


def nested(out):
    _nested(out, "nested.blend", "outer.blend", "beam.blend")
    os.remove(_nested(out, "nested_missing.blend", "outer_gone.blend", "gone.blend"))


def unseen_cones(out):
    scenes.reset()
    scenes.add_cone("Smooth").modifiers.new("Subdivision", "SUBSURF")
    off = scenes.add_cone("Off", location=(5, 0, 0))
    shelf = bpy.data.collections.new("Shelf")
    bpy.context.scene.collection.children.link(shelf)
    scenes.move_to_collection(scenes.add_cone("Shelved", location=(10, 0, 0)), shelf)
    scenes.add_spot("Flood", spot_size=math.pi, location=(0, 0, 5))
    scenes.add_edges("Beam", [(-3, 0, 0)], [(13, 0, 0)])
    bpy.context.view_layer.update()
    off.hide_viewport = True
    bpy.context.view_layer.layer_collection.children["Shelf"].exclude = True
    scenes.save(os.path.join(out, "unseen_cones.blend"),
                {"Smooth": 2, "Off": 2, "Shelved": 2, "Flood": 0, "Gone": 1})


def main(out):
    os.makedirs(out, exist_ok=True)
    for build in (disabled, depended_on, instanced, instancers, drawn, two_scenes, background_set,
                  two_layers,
                  name_clash, linked_set, missing_library, object_gone, nested, unseen_cones):
        build(out)


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(*args)
    sys.stdout.flush()
    os._exit(0)

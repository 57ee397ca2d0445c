"""Shared bpy scene builders for the add-on tests (others may add functions, not change these)."""

import contextlib

import bpy
import numpy as np

from addon.lines import is_marker


@contextlib.contextmanager
def add_on_registered():
    """addon.register() for the duration (test modules wrap it in a module-scoped fixture)."""
    import addon

    addon.register()
    try:
        yield
    finally:
        addon.unregister()


def reset():
    """An empty scene in object mode."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def link(obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


def linked_back(collection, library):
    """collection written to the .blend file library, the scene reset, and the collection
    linked from there into the new scene: Blender's linked data, as an asset library gives."""
    name = collection.name
    bpy.data.libraries.write(library, {collection})
    reset()
    with bpy.data.libraries.load(library, link=True) as (_source, target):
        target.collections = [name]
    bpy.context.scene.collection.children.link(target.collections[0])
    return target.collections[0]


def add_cone(name="Cone", *, vertices=32, radius1=1.0, radius2=0.0, depth=2.0, fill="NGON",
             location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1), apply=False):
    """Add › Mesh › Cone with these options; apply=True bakes the transform (Ctrl+A)."""
    bpy.ops.mesh.primitive_cone_add(vertices=vertices, radius1=radius1, radius2=radius2,
                                    depth=depth, end_fill_type=fill, location=location,
                                    rotation=rotation)
    obj = bpy.context.active_object
    obj.name = name
    obj.scale = scale
    if apply:
        select(obj)
        bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
    bpy.context.view_layer.update()
    return obj


def add_edges(name, starts, ends, *, location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1)):
    """A mesh object of loose edges starts[i] -> ends[i] (local coordinates)."""
    starts, ends = np.asarray(starts, float).reshape(-1, 3), np.asarray(ends, float).reshape(-1, 3)
    n = len(starts)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(2 * n)
    mesh.vertices.foreach_set("co", np.stack([starts, ends], axis=1).astype(np.float32).ravel())
    mesh.edges.add(n)
    mesh.edges.foreach_set("vertices", np.arange(2 * n, dtype=np.int32))
    mesh.update()
    obj = link(bpy.data.objects.new(name, mesh))
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.view_layer.update()
    return obj


def add_spot(name="Spot", *, spot_size=0.7, location=(0, 0, 0), rotation=(0, 0, 0)):
    light = bpy.data.lights.new(name, "SPOT")
    light.spot_size = spot_size
    obj = link(bpy.data.objects.new(name, light))
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.view_layer.update()
    return obj


def add_empty(name="Empty", *, display_type="PLAIN_AXES", size=1.0, location=(0, 0, 0),
              rotation=(0, 0, 0), scale=(1, 1, 1)):
    obj = link(bpy.data.objects.new(name, None))
    obj.empty_display_type, obj.empty_display_size = display_type, size
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.view_layer.update()
    return obj


def select(*objects, active=None):
    """Exactly these objects selected, active the given one (default: the first)."""
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = active or (objects[0] if objects else None)


def edit_mode(*objects, select_edges=None):
    """Multi-object edit mode on objects; select_edges {object: edge indices} (default all)."""
    if bpy.context.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for obj in objects:
        if select_edges is not None and obj in select_edges:
            chosen = np.zeros(len(obj.data.edges), dtype=bool)
            chosen[list(select_edges[obj])] = True
            for domain in (obj.data.vertices, obj.data.polygons):
                domain.foreach_set("select", np.zeros(len(domain), dtype=bool))
            obj.data.edges.foreach_set("select", chosen)
    select(*objects)
    bpy.ops.object.mode_set(mode="EDIT")
    if select_edges is None:
        bpy.ops.mesh.select_all(action="SELECT")


def markers(collection="Cone Hits"):
    found = bpy.data.collections.get(collection)
    return [] if found is None else [obj for obj in found.objects if is_marker(obj)]


def save(path, expected=None):
    """Save the open file at path, with scene["cone_hits_expected"] = expected if given."""
    if expected is not None:
        import json

        bpy.context.scene["cone_hits_expected"] = json.dumps(expected)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def link_objects(library, *names):
    """Link these objects from the .blend file library into the scene; returns them."""
    with bpy.data.libraries.load(str(library), link=True, relative=True) as (_, into):
        into.objects = list(names)
    for obj in into.objects:
        link(obj)
    bpy.context.view_layer.update()
    return into.objects


def add_collection_instance(name, collection, *, location=(0, 0, 0)):
    """An empty instancing collection (Add › Collection Instance)."""
    obj = add_empty(name, location=location)
    obj.instance_type, obj.instance_collection = "COLLECTION", collection
    bpy.context.view_layer.update()
    return obj


def move_to_collection(obj, collection):
    """obj in collection only (a new collection that is in no scene: e.g. one to instance)."""
    for old in list(obj.users_collection):
        old.objects.unlink(obj)
    collection.objects.link(obj)

"""Markers at the hit points: one empty per hit, or one mesh of loose vertices for all of them.

Every marker object is tagged obj["cone_hits_marker"] = 1 (lines.MARKER_TAG); replacing and
clearing remove only tagged objects of the markers' collection, never a user's own, and the
tagged objects whose collection was deleted (strays()). Nothing here uses bpy.ops, so markers can
be made while meshes are in edit mode.
"""

import re
import uuid

import bpy
import numpy as np

from .lines import MARKER_TAG, is_marker
from .properties import DEFAULT_COLLECTION
from .solver import Kind

KIND_NAMES = {int(k): k.name for k in Kind}
# A markers' collection carries a random id, and each marker the id of the collection it was made
# in: deleting the collection in the Outliner moves its objects to the parent collection, and
# bpy.data.collections.remove() leaves them in none, so a marker must know its collection is gone
# to be found again. An id, not the name: a collection renamed to keep its markers is still
# theirs. Not an ID pointer: that would count as a user of the collection, which then never
# left the file once unlinked from every scene.
COLLECTION_ID = "cone_hits_markers"
MADE_IN = "cone_hits_collection"
# The suffix Blender appends to a name that is taken.
_SUFFIX = re.compile(r"\.\d{3,}$")


def _in_scene(collection, parent):
    return any(child == collection or _in_scene(collection, child) for child in parent.children)


def collection_name(name):
    """The markers' collection name: DEFAULT_COLLECTION when name is empty or blank (Blender
    would name a new collection "Collection", "Collection.001", ... and never find it again)."""
    return name if name and name.strip() else DEFAULT_COLLECTION


def stored_name(name):
    """name as Blender stores it in a new data-block: cut to the running Blender's ID name
    limit at a UTF-8 character boundary, as Blender cuts it. Looking up the uncut name would
    never find the collection made from it, and every run would make another one.

    The limit is read from ID.name's RNA buffer size (NUL included), which creates nothing and
    follows the Blender: 63 bytes up to 4.5, 255 from 5.0 (measured on 3.4, 4.2, 4.5 and 5.0).
    """
    return _cut(name, _name_limit())


def _name_limit():
    return bpy.types.ID.bl_rna.properties["name"].length_max - 1


def _cut(name, size):
    """name cut to size bytes of UTF-8 at a character boundary."""
    # Cut bytes of the valid UTF-8 of a str: "ignore" drops only a split last character.
    return name.encode("utf-8")[:size].decode("utf-8", errors="ignore")


def _marker_name(cone, source, k, limit):
    """The name "Hit CONE x SOURCE k" within Blender's name limit, the longer name cut.

    Blender would cut the end: the index k first, and the names that then coincide take .001
    suffixes, so no re-run would find its markers by name again (each renamed all of them)."""
    name = f"Hit {cone} x {source} {k}"
    over = len(name.encode("utf-8")) - limit
    if over <= 0:
        return name
    cone_size, source_size = len(cone.encode("utf-8")), len(source.encode("utf-8"))
    room = cone_size + source_size - over
    # Each keeps up to half the room, and the longer also what the shorter leaves of its half.
    if cone_size <= source_size:
        cone_size = min(cone_size, room // 2)
        source_size = room - cone_size
    else:
        source_size = min(source_size, room // 2)
        cone_size = room - source_size
    return f"Hit {_cut(cone, cone_size)} x {_cut(source, source_size)} {k}"


def ensure_collection(scene, name):
    """The scene's markers' collection called name (as Blender stores it: stored_name()),
    created and linked to the scene if it has none.

    Not another scene's: a run in a second scene linked the first one's collection into it and
    replaced that scene's markers with its own. A collection of that name in no scene (unlinked
    from its last one) is taken back, as it holds nobody else's markers."""
    collection = scene_collection(scene, name)
    if collection is None:
        collection = bpy.data.collections.get(stored_name(name))
        if (collection is None or not _editable(collection)
                or any(_in_scene(collection, other.collection) for other in bpy.data.scenes)):
            collection = bpy.data.collections.new(stored_name(name))  # NAME.001 if taken
        scene.collection.children.link(collection)
    if collection.get(COLLECTION_ID) is None:
        collection[COLLECTION_ID] = uuid.uuid4().hex
    return collection


def scene_collection(scene, name):
    """The markers' collection called name in scene's collection tree, or None: the one of that
    name, else one that ensure_collection made here while another scene held the name (Blender
    named it NAME.001, cutting NAME if the suffix did not fit its name limit)."""
    name = stored_name(name)
    mine = [c for c in _tree(scene.collection) if _editable(c)]
    for collection in mine:
        if collection.name == name:
            return collection
    limit = _name_limit()
    for collection in sorted(mine, key=lambda c: c.name):
        base = _SUFFIX.sub("", collection.name)
        if (collection.get(COLLECTION_ID) is not None and base != collection.name
                and (base == name or (name.startswith(base)
                                      and len(collection.name.encode("utf-8")) == limit))):
            return collection
    return None


def _editable(collection):
    """Whether objects can be linked into collection: not into a linked one, nor into a library
    override (Blender refuses both; a scene's override named "Cone Hits" made the run fail with a
    traceback after making its first marker, left in no collection)."""
    return collection.library is None and collection.override_library is None


def _tree(parent):
    """The collections in parent's tree, each once."""
    found, stack = [], list(parent.children)
    while stack:
        collection = stack.pop()
        if collection not in found:
            found.append(collection)
            stack.extend(collection.children)
    return found


def _layer_paths(layer, collection, excluded=False, hidden=False):
    """(excluded, hidden) for each place of collection in the layer collection tree."""
    excluded = excluded or layer.exclude
    hidden = hidden or layer.hide_viewport or layer.collection.hide_viewport
    if layer.collection == collection:
        yield excluded, hidden
    for child in layer.children:
        yield from _layer_paths(child, collection, excluded, hidden)


def unseen_reason(collection, view_layer):
    """Why objects of collection are not drawn in view_layer's viewports (it, or a collection
    it is in, is excluded or hidden), or None when they are."""
    places = list(_layer_paths(view_layer.layer_collection, collection))
    if not places or any(not excluded and not hidden for excluded, hidden in places):
        return None
    if all(excluded for excluded, _ in places):
        return "excluded from the view layer"
    return "hidden in the viewport"


def _local(obj):
    return obj.library is None and obj.override_library is None


def tagged(collection):
    """The add-on's markers in collection that this file holds: one linked from a library (or
    its override) is the library's, and Blender keeps no change to it. Refilled in place, a
    linked marker sat on the new hit until the file was saved, then on the library's again."""
    return [obj for obj in collection.objects if is_marker(obj) and _local(obj)]


def strays(scene):
    """The add-on's markers whose collection was deleted: those in scene (the Outliner moved
    them to the deleted collection's parents) and those in no collection at all
    (bpy.data.collections.remove()). Markers made before collections had ids are never strays."""
    live = {collection.get(COLLECTION_ID) for collection in bpy.data.collections}
    found = [obj for obj in bpy.data.objects if is_marker(obj) and _local(obj)
             and obj.get(MADE_IN) is not None and obj.get(MADE_IN) not in live]
    if not found:
        return []
    here = set(scene.objects)
    return [obj for obj in found if obj in here or not obj.users_collection]


def remove(objects) -> int:
    """Remove these markers and the meshes only they used; returns how many went."""
    meshes = {obj.data for obj in objects if obj.type == "MESH"}
    # One batch: removing objects one by one costs a scan of the whole file each.
    bpy.data.batch_remove(objects)
    bpy.data.batch_remove([mesh for mesh in meshes if mesh.users == 0])
    return len(objects)


def clear(collection, keep=()) -> int:
    """Remove the add-on's markers from collection, except keep; returns how many went."""
    keep = set(keep)
    return remove([obj for obj in tagged(collection) if obj not in keep])


# A new empty's values of what _renew resets.
_AT_REST = (("delta_location", (0.0, 0.0, 0.0)), ("delta_rotation_euler", (0.0, 0.0, 0.0)),
            ("delta_rotation_quaternion", (1.0, 0.0, 0.0, 0.0)), ("delta_scale", (1.0, 1.0, 1.0)))


def _renew(obj, in_view_layer):
    """An earlier marker made as a new one would be: what a user did to it (parent, constraints,
    keyframes or drivers, delta transforms, hiding, instancing) would keep the refilled marker
    off its new hit or out of sight. Replacing is removing and making again, done in place.

    Only what differs is written: a hiding flag written makes Blender resync the view layer at
    its next lookup, which made re-running over 10,000 markers take 18 s instead of 1 s."""
    if obj.parent is not None:
        obj.parent = None
    if len(obj.constraints):
        obj.constraints.clear()
    if obj.animation_data is not None:
        obj.animation_data_clear()
    for name, value in _AT_REST:
        if tuple(getattr(obj, name)) != value:
            setattr(obj, name, value)
    obj.matrix_basis.identity()
    if obj.instance_type != "NONE":
        obj.instance_type = "NONE"
    for flag in ("hide_viewport", "hide_render", "hide_select"):
        if getattr(obj, flag):
            setattr(obj, flag, False)
    # hide_get() is per view layer, and refused for an object outside it (excluded collection).
    if in_view_layer and obj.hide_get():
        obj.hide_set(False)


def add_empties(table, cones, batches, collection, display_type="PLAIN_AXES", display_size=0.05,
                reuse=()):
    """One empty per hit, named after its cone and source, carrying the hit's data.

    reuse: earlier empty markers to refill, the one of the same name first. Rewriting an
    empty is much cheaper than removing it and making a new one (Blender's removal of many
    evaluated objects is slow), which keeps re-runs and the redo panel fast.
    """
    cone_names = [c.obj_name for c in cones]
    source_names = [b.obj_name for b in batches]
    limit = _name_limit()
    names = [_marker_name(cone_names[c], source_names[b], k, limit)
             for k, (c, b) in enumerate(zip(table.cone, table.batch, strict=True))]
    by_name = {obj.name: obj for obj in reuse}
    for obj in reuse:
        # A marker Blender named "NAME.001" (NAME was taken: by a user's object, or a marker of
        # a renamed collection) is NAME's marker: renaming it to NAME only gets another suffix.
        # A wanted name ends in its index, never in such a suffix.
        by_name.setdefault(_SUFFIX.sub("", obj.name), obj)
    used = {by_name[name] for name in names if name in by_name}
    spare = [obj for obj in reuse if obj not in used]
    layer = {obj.as_pointer() for obj in bpy.context.view_layer.objects} if reuse else set()
    made_in = collection[COLLECTION_ID]
    made = []
    for k, name in enumerate(names):
        obj = by_name.get(name)
        if obj is not None and obj.name != name and name not in bpy.data.objects:
            obj.name = name  # its name is free again
        if obj is None and spare:
            obj = spare.pop()
            obj.name = name
        if obj is None:
            obj = bpy.data.objects.new(name, None)
            collection.objects.link(obj)
        else:
            _renew(obj, obj.as_pointer() in layer)
        obj.empty_display_type = display_type
        obj.empty_display_size = display_size
        obj.location = table.points[k]
        obj[MARKER_TAG] = 1
        obj[MADE_IN] = made_in
        obj["cone"] = cone_names[table.cone[k]]
        obj["source"] = source_names[table.batch[k]]
        obj["index"] = int(table.index[k])
        obj["t"] = float(table.t[k])
        obj["kind"] = KIND_NAMES[int(table.kind[k])]
        made.append(obj)
    return made


def _attribute(mesh, name, kind, values):
    attribute = mesh.attributes.new(name, kind, "POINT")
    attribute.data.foreach_set("value", values)


def add_vertices(table, cones, batches, collection, name="Cone Hits"):
    """One mesh object of loose vertices with point attributes t, kind, cone, source, index.

    cone and source are indices into the object's "cones" and "sources" name lists.
    """
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(table))
    mesh.vertices.foreach_set("co", table.points.astype(np.float32).ravel())
    _attribute(mesh, "t", "FLOAT", table.t.astype(np.float32))
    for attr, values in (("kind", table.kind), ("cone", table.cone), ("source", table.batch),
                         ("index", table.index)):
        _attribute(mesh, attr, "INT", values.astype(np.int32))
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj[MARKER_TAG] = 1
    obj[MADE_IN] = collection[COLLECTION_ID]
    obj["cones"] = [c.obj_name for c in cones]
    obj["sources"] = [b.obj_name for b in batches]
    collection.objects.link(obj)
    return obj

"""Line sources out of the scene: mesh edges and empties, in world space, as numpy batches.

Objects in edit mode give their selected edges (current edit-mode geometry); other meshes all
their edges (the evaluated mesh by default); empties one line through their origin along a local
axis. Markers this add-on made (tagged obj["cone_hits_marker"]) are never line sources.
"""

import math
import os
from collections import Counter
from dataclasses import dataclass

import numpy as np

EDGE_RANGES = {"SEGMENT": (0.0, 1.0), "RAY": (0.0, math.inf), "LINE": (-math.inf, math.inf)}
EMPTY_RANGES = {"RAY": (0.0, math.inf), "LINE": (-math.inf, math.inf)}
AXES = {"X": (0, 1.0), "Y": (1, 1.0), "Z": (2, 1.0), "-X": (0, -1.0), "-Y": (1, -1.0),
        "-Z": (2, -1.0)}
# Not "cone_hits": that is the per-object settings (Object.cone_hits), and before Blender 5.0
# registered properties and custom properties share one group, so a user's cone with settings
# would look tagged (and be skipped, and be deleted by Clear Markers).
MARKER_TAG = "cone_hits_marker"
# What collection instances are counted as (by read_lines, and in the no-cone error).
INSTANCES_SKIPPED = "collection instances (not expanded)"


def is_marker(obj) -> bool:
    """Whether obj is a marker this add-on made (tagged with the integer 1)."""
    return obj.get(MARKER_TAG) == 1


def library_path(library) -> str:
    """The absolute path of a linked library's file.

    Blender keeps every library's path relative to the main file, a nested one's too (a
    library linked through another): reading the parent, it rewrites the path stored there
    (seen on 3.4 and 4.5). Resolving it against the parent's folder would name a wrong file.
    """
    import bpy

    return os.path.normpath(bpy.path.abspath(library.filepath))


def library_missing(library) -> bool:
    """Whether a linked library's file could not be loaded."""
    missing = getattr(library, "is_missing", None)
    if missing is not None:
        return missing
    # Blender 3.4 has no ID.is_missing: look for the file.
    return not os.path.isfile(library_path(library))


# Where Blender 3.x keeps an ID's name and runtime tags: after five pointers (next, prev, newid,
# lib, asset_data), char name[66], short flag, int tag (DNA_ID.h); LIB_TAG_MISSING is bit 6.
_NAME_AT, _NAME_SIZE, _TAG_AT, _TAG_MISSING = 40, 66, 108, 1 << 6


def _tagged_missing(obj):
    """Before 4.0 (no ID.is_missing): whether Blender tagged obj as a placeholder when it read
    the file, read from the ID's memory as 4.0's is_missing reads it; None if the memory does
    not hold obj's name where the layout above puts it (an unknown Blender)."""
    import ctypes

    address = obj.as_pointer()
    name = ctypes.string_at(address + _NAME_AT, _NAME_SIZE).split(b"\0", 1)[0]
    if name[2:] != obj.name.encode("utf-8"):
        return None
    return bool(ctypes.c_int.from_address(address + _TAG_AT).value & _TAG_MISSING)


def is_placeholder(obj) -> bool:
    """Whether obj only stands in for linked data that could not be loaded: Blender makes an
    empty at the origin of each, which must be neither a cone nor a line.

    What counts is what Blender found when it read the file (ID.is_missing), not the library
    file now: an object gone from a library that still exists is a placeholder too, and one
    loaded before its library changed or went is not."""
    missing = getattr(obj, "is_missing", None)
    if missing is not None:
        return missing
    if obj.library is None:
        return False
    missing = _tagged_missing(obj)
    return library_missing(obj.library) if missing is None else missing


def placed_by(depsgraph, instancers) -> Counter:
    """How many objects each of instancers (names, name_full) places as instances (collection
    instances, particle systems, Geometry Nodes, vertex or face instancing): none of them is
    read as a cone or a line."""
    return Counter(instance.parent.original.name_full
                   for instance in depsgraph.object_instances
                   if instance.is_instance and instance.parent.original.name_full in instancers
                   and not _own_geometry(instance))


# persistent_id[1] of a dupli made at the top level of its object's duplis (Blender fills the
# ids of the levels above with INT_MAX).
_TOP_LEVEL = 2**31 - 1


def _own_geometry(instance) -> bool:
    """Whether a depsgraph "instance" is its object's own evaluated geometry of another type: a
    text's or a bevelled curve's mesh, the points a node tree outputs beside its mesh. The
    depsgraph lists those as instances of the object itself, at the top level; the object
    places nothing (a node tree's instances of geometry are one level down)."""
    return (instance.object.original == instance.parent.original
            and instance.persistent_id[1] == _TOP_LEVEL)


def is_collection_instance(obj) -> bool:
    """Whether obj is an empty instancing a collection: it places other objects, it is no
    pointer, and what it instances is not read."""
    return obj.type == "EMPTY" and obj.instance_type == "COLLECTION" and bool(
        obj.instance_collection)


@dataclass
class LineBatch:
    obj_name: str  # Object.name_full: a linked object may have a local one's name
    origins: np.ndarray  # (N, 3) float64, world
    directions: np.ndarray  # (N, 3) float64, world
    t_min: np.ndarray  # (N,)
    t_max: np.ndarray  # (N,)
    index: np.ndarray  # (N,) int64 edge index, -1 for an empty

    def __len__(self):
        return len(self.index)


def _edge_arrays(obj, depsgraph, evaluated):
    """(co (V,3) float64 local, edges (E,2), edge indices (E,)) of the edges to use."""
    if obj.mode == "EDIT":
        # total_edge_sel counts the edit mesh's selection: a mesh with none is not written
        # back (a cancelled run must leave obj.data as it was, and a big one costs its write).
        if obj.data.total_edge_sel == 0:
            return np.empty((0, 3)), np.empty((0, 2), dtype=np.int32), np.empty(0, dtype=np.int64)
        # Writes the edit-mode mesh back to obj.data so that foreach_get sees it (no per-edge
        # Python loop through bmesh); the object stays in edit mode.
        obj.update_from_editmode()
        co, edges, index = _arrays(obj.data, selected_only=True)
        key = obj.active_shape_key
        if key is not None and key != obj.data.shape_keys.reference_key:
            # Edit mode shows and edits the active shape key; written back, the mesh's own
            # vertices keep the reference key's positions, away from the edges on screen.
            co = _key_positions(key)
        return co, edges, index
    if evaluated and depsgraph is not None:
        evaluated_obj = obj.evaluated_get(depsgraph)
        try:
            return _arrays(evaluated_obj.to_mesh(), selected_only=False)
        finally:
            evaluated_obj.to_mesh_clear()
    return _arrays(obj.data, selected_only=False)


def _key_positions(key):
    """A shape key's vertex positions (n, 3) as float64."""
    co = np.empty(len(key.data) * 3, dtype=np.float32)
    key.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def vertices_and_edges(mesh):
    """A mesh's vertex coordinates (n, 3) as float64 and its edges (m, 2), by foreach_get."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    edges = np.empty(len(mesh.edges) * 2, dtype=np.int32)
    mesh.edges.foreach_get("vertices", edges)
    return co.reshape(-1, 3).astype(np.float64), edges.reshape(-1, 2)


def _arrays(mesh, selected_only):
    co, edges = vertices_and_edges(mesh)
    if selected_only:
        select = np.empty(len(mesh.edges), dtype=bool)
        mesh.edges.foreach_get("select", select)
        index = np.flatnonzero(select)
        edges = edges[index]
    else:
        index = np.arange(len(edges), dtype=np.int64)
    return co, edges, index


def _mesh_batch(obj, depsgraph, edge_mode, evaluated, skipped):
    co, edges, index = _edge_arrays(obj, depsgraph, evaluated)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    # Transform the vertices once (fewer than 2 per edge), then gather the edges' ends.
    world = co @ matrix[:3, :3].T + matrix[:3, 3]
    origins = world[edges[:, 0]]
    directions = world[edges[:, 1]]
    directions -= origins
    if np.isfinite(world).all():
        finite = np.ones(len(origins), dtype=bool)
    else:
        finite = np.isfinite(origins).all(axis=1) & np.isfinite(directions).all(axis=1)
    # Equal local ends give an exactly zero world direction; so does a singular matrix.
    nonzero = directions.any(axis=1)
    skipped["non-finite coordinates"] += int((~finite).sum())
    skipped["zero-length edges"] += int((finite & ~nonzero).sum())
    keep = finite & nonzero
    if not keep.all():
        origins, directions, index = origins[keep], directions[keep], index[keep]
    t_min, t_max = EDGE_RANGES[edge_mode]
    n = len(origins)
    return LineBatch(obj.name_full, origins, directions, np.full(n, t_min), np.full(n, t_max),
                     index.astype(np.int64))


def _empty_batch(obj, empty_mode, empty_axis, skipped):
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    column, sign = AXES[empty_axis]
    origin, direction = matrix[:3, 3], sign * matrix[:3, column]
    if not (np.isfinite(origin).all() and np.isfinite(direction).all()):
        skipped["non-finite coordinates"] += 1
        return None
    if not direction.any():
        skipped["zero-scale empties"] += 1
        return None
    t_min, t_max = EMPTY_RANGES[empty_mode]
    return LineBatch(obj.name_full, origin[None, :], direction[None, :], np.array([t_min]),
                     np.array([t_max]), np.array([-1], dtype=np.int64))


def read_lines(objects, depsgraph, *, edge_mode="SEGMENT", empty_mode="RAY", empty_axis="Z",
               evaluated=True):
    """Line batches (one per object with lines) and the skipped counts by reason.

    objects: the candidate line sources (the caller leaves out the cones); objects that are
    neither meshes nor empties, the add-on's own markers and placeholders of missing linked
    data are ignored. An empty that instances a collection is skipped and counted
    (is_collection_instance()).
    """
    if edge_mode not in EDGE_RANGES:
        raise ValueError(f"edge_mode must be one of {sorted(EDGE_RANGES)}, got {edge_mode!r}")
    if empty_mode not in EMPTY_RANGES:
        raise ValueError(f"empty_mode must be one of {sorted(EMPTY_RANGES)}, got {empty_mode!r}")
    if empty_axis not in AXES:
        raise ValueError(f"empty_axis must be one of {sorted(AXES)}, got {empty_axis!r}")
    skipped = Counter()
    batches = []
    for obj in objects:
        if is_marker(obj) or is_placeholder(obj):
            continue
        if obj.type == "MESH":
            batch = _mesh_batch(obj, depsgraph, edge_mode, evaluated, skipped)
        elif is_collection_instance(obj):
            skipped[INSTANCES_SKIPPED] += 1
            continue
        elif obj.type == "EMPTY":
            batch = _empty_batch(obj, empty_mode, empty_axis, skipped)
        else:
            continue
        if batch is not None and len(batch):
            batches.append(batch)
    return batches, {reason: count for reason, count in skipped.items() if count}

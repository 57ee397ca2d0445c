"""Blender's entry point for Cone Hits, both as an extension (4.2+) and as a legacy add-on.

The code lives in the ``addon`` package so that ``import addon`` works from the repository
root without this file; here Blender's register()/unregister() are only handed over to it.
The import is relative (the extensions platform forbids absolute self-imports and sys.path
edits) and happens inside the functions, so importing this file has no side effects.
"""

# Read only by Blender before 4.2 (the legacy install); 4.2+ reads blender_manifest.toml.
bl_info = {
    "name": "Cone Hits",
    "author": "Cone Hits developers",
    "version": (1, 0, 0),
    "blender": (3, 4, 0),
    "location": "3D View > Sidebar > Cone Hits, Object > Cone Intersect",
    "description": "Exact intersections of edges, rays and lines with cones",
    "category": "3D View",
}


def register():
    from . import addon

    addon.register()


def unregister():
    from . import addon

    addon.unregister()

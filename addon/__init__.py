"""Cone Hits: exact line-cone intersections in Blender.

Only wiring lives here. bpy is imported by the submodules that need it, and only when
register() runs, so `import addon.solver` works in a plain Python with numpy alone.
"""

import atexit
import importlib

# Registration order: properties first (operators and panel read them), panel last.
_MODULES = ("properties", "operators", "panel")


def _modules():
    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


_registered = False


def register():
    global _registered
    import bpy

    for module in _modules():
        module.register()
    _registered = True
    if not bpy.app.binary_path:
        # In bpy, the Python module (a script's `import addon; addon.register()`, or the
        # add-on's package imported by name): bpy 4.2 crashes and 4.5 hangs at the interpreter's
        # exit while a Python operator, panel or menu entry is registered. atexit runs this
        # before bpy's own exit handler (registered earlier, on import). Where Blender disables
        # the add-on at exit too, the second unregister() does nothing. Not in a Blender binary,
        # whose Python ends after Blender has freed what unregistering needs.
        atexit.register(unregister)


def unregister():
    global _registered
    atexit.unregister(unregister)
    if not _registered:
        return
    _registered = False
    for module in reversed(_modules()):
        module.unregister()

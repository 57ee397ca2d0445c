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


def register():
    import bpy

    for module in _modules():
        module.register()
    if not bpy.app.binary_path and "." not in __name__:
        # A script's `import addon; addon.register()` in bpy, the Python module: bpy 4.2
        # crashes and 4.5 hangs at the interpreter's exit while a Python operator, panel or menu
        # entry is registered. atexit runs this before bpy's own exit handler (registered
        # earlier, on import). Not for the installed add-on (a package inside Blender's module
        # of it), which Blender disables at exit itself, nor in a Blender binary.
        atexit.register(unregister)


def unregister():
    atexit.unregister(unregister)
    for module in reversed(_modules()):
        module.unregister()

"""Cone Hits: exact line-cone intersections in Blender.

Only wiring lives here. bpy is imported by the submodules that need it, and only when
register() runs, so `import addon.solver` works in a plain Python with numpy alone.
"""

import importlib

# Registration order: properties first (operators and panel read them), panel last.
_MODULES = ("properties", "operators", "panel")


def _modules():
    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()

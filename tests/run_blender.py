"""Run the test suite inside a real Blender binary.

    blender --background -noaudio --factory-startup --python-exit-code 1 \
        --python tests/run_blender.py -- [pytest args]

Arguments after "--" go to pytest (default: the tests folder); Blender exits with pytest's exit
code. The tests then import the bpy of that Blender instead of the PyPI module.
"""

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main():
    # Blender keeps its own arguments; everything after "--" is ours.
    args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    try:
        import pytest
    except ImportError:
        print(
            "run_blender.py: this Blender's Python has no pytest.\n"
            "  Debian's blender uses the system Python: apt-get install python3-pytest\n"
            "  (and python3-numpy python3-hypothesis python3-mpmath for the whole suite).\n"
            f"  Other Blenders: {sys.executable} -m pip install pytest hypothesis mpmath",
            file=sys.stderr,
        )
        sys.exit(2)
    # The tests import the add-on as `addon`, from the repository root.
    sys.path.insert(0, str(ROOT))
    sys.exit(pytest.main(args or [str(ROOT / "tests")]))


main()

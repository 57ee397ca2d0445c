"""The add-on as users get it: the extension zip (Blender 4.2+) and the legacy zip (Blender 3.4).

The zips come from `./run build` (the command the README gives), run with this test's Python,
and each install happens in a subprocess with a fresh, temporary user folder: Blender reads its
user paths from the environment at start-up, and a test must never touch a real user's Blender.
"""

import ast
import glob
import importlib.util
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import zipfile

import pytest
import tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
DEBIAN_BLENDER = "/usr/bin/blender"
RESULT = "CONE_HITS_RESULT "  # marks our line among Blender's own output
TIMEOUT = 300


def run(cmd, **kwargs):
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL, **kwargs
    )
    shown = " ".join("<script>" if "\n" in arg else arg for arg in cmd)
    assert proc.returncode == 0, (
        f"{shown} exited {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"
    )
    return proc


def result_of(proc):
    lines = [line for line in proc.stdout.splitlines() if line.startswith(RESULT)]
    assert lines, f"no result line\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"
    return json.loads(lines[-1][len(RESULT) :])


def clean_env(**extra):
    # Nothing from the caller's environment may lead Blender back to the repository's add-on.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env.update(extra)
    return env


def manifest():
    with MANIFEST.open("rb") as fh:
        return tomllib.load(fh)


def bl_info():
    tree = ast.parse((ROOT / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "bl_info" for t in node.targets
        ):
            return ast.literal_eval(node.value)
    raise AssertionError("root __init__.py has no bl_info")


def blender_ext_tool():
    """Blender's extension CLI, shipped inside the bpy wheel from 4.2 on."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.origin:
        return None
    pattern = os.path.join(os.path.dirname(spec.origin), "*/scripts/addons_core/bl_pkg/cli/")
    tools = glob.glob(pattern + "blender_ext.py")
    return tools[0] if tools else None


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    bpy = pytest.importorskip("bpy")
    if bpy.app.version < (4, 2, 0) or blender_ext_tool() is None:
        pytest.skip(
            f"Blender {bpy.app.version_string} has no extension tool (blender_ext.py, 4.2+); "
            "both zips are built and installed by the bpy 4.2+ legs"
        )
    out = tmp_path_factory.mktemp("dist")
    run(
        ["bash", str(ROOT / "run"), "build", "--output-dir", str(out)],
        env={**os.environ, "CONE_HITS_PYTHON": sys.executable},
    )
    version = manifest()["version"]
    return out / f"cone_hits-{version}.zip", out / f"cone_hits-{version}-legacy.zip"


def test_manifest_has_every_required_field():
    data = manifest()
    required = [
        "schema_version", "id", "version", "name", "tagline", "maintainer", "type",
        "blender_version_min", "license",
    ]
    assert [key for key in required if not data.get(key)] == []
    assert data["schema_version"] == "1.0.0"
    assert data["id"] == "cone_hits" and data["id"].isidentifier()
    assert re.fullmatch(r"\d+\.\d+\.\d+", data["version"])
    assert data["type"] == "add-on"
    assert len(data["tagline"]) <= 64 and not data["tagline"].endswith(".")
    assert tuple(map(int, data["blender_version_min"].split("."))) >= (4, 2, 0)
    assert data["license"] and all(lic.startswith("SPDX:") for lic in data["license"])
    # Blender rejects optional fields that are present but empty.
    assert [key for key, value in data.items() if value in ("", [], {})] == []


def test_manifest_pyproject_and_bl_info_agree_on_the_version():
    with (ROOT / "pyproject.toml").open("rb") as fh:
        pyproject = tomllib.load(fh)
    version = manifest()["version"]
    assert pyproject["project"]["version"] == version
    assert ".".join(map(str, bl_info()["version"])) == version


def test_bl_info_describes_the_legacy_install():
    info = bl_info()
    assert info["name"] == manifest()["name"]
    assert info["blender"] == (3, 4, 0)
    assert info["category"] == "3D View"
    assert info["location"] and info["description"]


def test_extension_zip_holds_only_the_add_on(zips):
    names = zipfile.ZipFile(zips[0]).namelist()
    assert {"blender_manifest.toml", "__init__.py", "addon/__init__.py"} <= set(names)
    extra = [
        name
        for name in names
        if name not in ("blender_manifest.toml", "__init__.py")
        and not (name.startswith("addon/") and name.endswith(".py"))
    ]
    assert extra == []
    assert [n for n in names if n.startswith(("tests/", "sample_scenes/", ".ci/"))] == []
    assert [n for n in names if "__pycache__" in n] == []


def test_extension_zip_leaves_out_whatever_else_the_checkout_holds(tmp_path):
    """The README's checker example writes report.json and report.xml into the repository root,
    its Slurm script logs/ and reports/: none of them may ship in the extension."""
    bpy = pytest.importorskip("bpy")
    if bpy.app.version < (4, 2, 0) or blender_ext_tool() is None:
        pytest.skip(f"Blender {bpy.app.version_string} has no extension tool (blender_ext.py)")
    tree = tmp_path / "checkout"
    shutil.copytree(ROOT / "addon", tree / "addon",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("run", "__init__.py", "blender_manifest.toml"):
        shutil.copy2(ROOT / name, tree / name)
    junk = ["report.json", "report.xml", "logs/check-1.out", "reports/part-1.json", "notes.txt",
            "addon/__pycache__/solver.cpython-311.pyc", "addon/scratch.txt"]
    for name in junk:
        (tree / name).parent.mkdir(parents=True, exist_ok=True)
        (tree / name).write_text("not the add-on")
    out = tmp_path / "dist"
    run(["bash", str(tree / "run"), "build", "--output-dir", str(out)],
        env={**os.environ, "CONE_HITS_PYTHON": sys.executable})
    names = zipfile.ZipFile(out / f"cone_hits-{manifest()['version']}.zip").namelist()
    wanted = ["__init__.py", "blender_manifest.toml"] + [
        path.relative_to(ROOT).as_posix() for path in (ROOT / "addon").rglob("*.py")
        if "__pycache__" not in path.parts
    ]
    assert sorted(names) == sorted(wanted)


def test_extension_zip_passes_blenders_validate(zips):
    run([sys.executable, blender_ext_tool(), "validate", str(zips[0])])


INSTALL_EXTENSION = """
import json, sys
import bpy

result = bpy.ops.extensions.package_install_files(
    filepath=sys.argv[1], repo="user_default", enable_on_install=True
)
bpy.ops.object.cone_intersect.get_rna_type()  # raises KeyError when it is not registered
operator = bpy.types.Operator.bl_rna_get_subclass_py("OBJECT_OT_cone_intersect")
print("CONE_HITS_RESULT " + json.dumps({
    "result": sorted(result),
    "module": operator.__module__,
    "file": sys.modules["bl_ext.user_default.cone_hits"].__file__,
    "addons": sorted(bpy.context.preferences.addons.keys()),
}))
"""


def test_extension_installs_in_a_fresh_user_folder_and_registers_the_operator(zips, tmp_path):
    user = tmp_path / "user"
    proc = run(
        [sys.executable, "-c", INSTALL_EXTENSION, str(zips[0])],
        cwd=tmp_path,  # away from the repository, whose `addon` must not be what registers
        env=clean_env(BLENDER_USER_RESOURCES=str(user)),
    )
    result = result_of(proc)
    assert result["result"] == ["FINISHED"]
    assert "bl_ext.user_default.cone_hits" in result["addons"]
    # Blender disables it at exit: nothing of it may be unregistered before that.
    assert "Traceback" not in proc.stderr, proc.stderr
    assert pathlib.Path(result["file"]).is_relative_to(user)
    assert result["module"].startswith("bl_ext.user_default.cone_hits.")


def test_legacy_zip_is_one_folder_with_bl_info_and_the_addon_package(zips):
    zf = zipfile.ZipFile(zips[1])
    names = zf.namelist()
    assert {"cone_hits/__init__.py", "cone_hits/addon/__init__.py"} <= set(names)
    assert [n for n in names if not (n.startswith("cone_hits/") and n.endswith(".py"))] == []
    assert [n for n in names if n.startswith("cone_hits/") and "/tests/" in n] == []
    assert zf.read("cone_hits/__init__.py") == (ROOT / "__init__.py").read_bytes()


INSTALL_LEGACY = """
import json, sys
import bpy

zip_path = sys.argv[sys.argv.index("--") + 1]
installed = bpy.ops.preferences.addon_install(filepath=zip_path)
enabled = bpy.ops.preferences.addon_enable(module="cone_hits")
bpy.ops.object.cone_intersect.get_rna_type()  # raises KeyError when it is not registered
import cone_hits
print("CONE_HITS_RESULT " + json.dumps({
    "result": sorted(installed | enabled),
    "file": cone_hits.__file__,
    "version": list(bpy.app.version),
}))
"""


@pytest.mark.skipif(not os.path.exists(DEBIAN_BLENDER), reason=f"needs {DEBIAN_BLENDER}")
def test_legacy_zip_installs_and_registers_the_operator_in_blender_3_4(zips, tmp_path):
    scripts = tmp_path / "scripts"
    proc = run(
        [
            DEBIAN_BLENDER, "--background", "--factory-startup", "-noaudio",
            "--python-exit-code", "1", "--python-expr", INSTALL_LEGACY, "--", str(zips[1]),
        ],
        cwd=tmp_path,
        env=clean_env(
            BLENDER_USER_SCRIPTS=str(scripts),
            BLENDER_USER_CONFIG=str(tmp_path / "config"),
            BLENDER_USER_DATAFILES=str(tmp_path / "datafiles"),
        ),
    )
    result = result_of(proc)
    assert result["result"] == ["FINISHED"]
    assert result["version"][:2] == [3, 4]
    assert pathlib.Path(result["file"]) == scripts / "addons" / "cone_hits" / "__init__.py"


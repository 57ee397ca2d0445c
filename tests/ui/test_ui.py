"""The add-on in a real Blender window: sidebar panel, menu entry, redo panel, undo, Verify.

Background-mode tests never draw a panel, show the redo panel or undo, so this one starts
Debian's Blender 3.4 with its full UI in a virtual screen (xvfb-run; Mesa draws it in
software), installs the legacy zip that `./run build` makes into a temporary user folder the way
a user does (Preferences › Install, Enable, Save Preferences), and lets tests/ui/drive_ui.py act
in the live window; see there for each step. The driver writes every check to a JSON file,
asserted here together with Blender's log (no Python traceback or error anywhere).

The screenshots go to a temporary folder printed by the test, or to $CONE_HITS_SCREENSHOTS:
`CONE_HITS_SCREENSHOTS=tests/ui/screenshots ./run test tests/ui` renews the README's pictures.
"""

import importlib.util
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DRIVER = pathlib.Path(__file__).with_name("drive_ui.py")
BLENDER = "/usr/bin/blender"
SCREEN = "-screen 0 1280x800x24"
INSTALL_TIMEOUT = 120
UI_TIMEOUT = 240  # a normal run takes ~15 s; a hung window must fail the test, not stall CI
# Blender prints Python errors (in a panel's draw, a menu, a timer) as tracebacks or
# "Error: ..." lines; its start-up and quit messages contain neither.
LOG_ERROR = re.compile(r"Traceback|Error|Exception")


def skip_reason():
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.binary_path:
        return ("running inside the Blender binary (tests/run_blender.py); the UI test starts "
                "its own Blender from the bpy-module legs")
    if shutil.which("xvfb-run") is None:
        return "needs xvfb-run for a virtual screen (apt-get install xvfb xauth)"
    if not os.path.exists(BLENDER):
        return f"needs Debian's Blender at {BLENDER} (apt-get install blender)"
    if importlib.util.find_spec("bpy") is None:
        return "./run build needs Blender's extension tool from a bpy 4.2+ module (./run test)"
    return None


SKIP = skip_reason()
pytestmark = [
    pytest.mark.bpy,
    pytest.mark.slow,
    pytest.mark.skipif(SKIP is not None, reason=SKIP or ""),
]


def blender_env(home):
    """Blender's user folders (preferences, add-ons) and temp files inside home, never the
    caller's; nothing from the caller's environment may lead Blender to the repository."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env.update(
        HOME=str(home),
        TMPDIR=str(home / "tmp"),
        BLENDER_USER_SCRIPTS=str(home / "scripts"),
        BLENDER_USER_CONFIG=str(home / "config"),
        BLENDER_USER_DATAFILES=str(home / "datafiles"),
    )
    (home / "tmp").mkdir(parents=True)
    return env


def run_blender(cmd, env, timeout):
    """(exit code, stdout + stderr) of cmd; on a hang, kills its whole process group (xvfb-run,
    Xvfb and Blender) and fails."""
    proc = subprocess.Popen(cmd, env=env, cwd=env["HOME"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"Blender hung: killed after {timeout} s\n--- log\n{out}")
    return proc.returncode, out


def legacy_zip(out):
    """The legacy add-on zip exactly as `./run build` makes it for users."""
    proc = subprocess.run(
        ["bash", str(ROOT / "run"), "build", "--output-dir", str(out)],
        env={**os.environ, "CONE_HITS_PYTHON": sys.executable}, capture_output=True, text=True,
        stdin=subprocess.DEVNULL, timeout=INSTALL_TIMEOUT,
    )
    assert proc.returncode == 0, f"./run build failed\n{proc.stdout}\n{proc.stderr}"
    (path,) = out.glob("*-legacy.zip")
    return path


def test_panel_operator_redo_undo_and_verify_work_in_a_live_window(tmp_path, capsys):
    shots = pathlib.Path(os.environ.get("CONE_HITS_SCREENSHOTS") or tmp_path / "screenshots")
    shots = shots if shots.is_absolute() else ROOT / shots
    with capsys.disabled():
        print(f"\nUI test screenshots: {shots}")
    env = blender_env(tmp_path / "home")
    archive = legacy_zip(tmp_path / "dist")

    code, log = run_blender(
        [BLENDER, "--background", "--factory-startup", "-noaudio", "--python-exit-code", "1",
         "--python", str(DRIVER), "--", "install", str(archive)],
        env, INSTALL_TIMEOUT,
    )
    assert code == 0, f"installing the add-on failed\n{log}"

    result_file = tmp_path / "result.json"
    code, log = run_blender(
        ["xvfb-run", "-a", "-s", SCREEN, BLENDER, "-noaudio", "--enable-event-simulate",
         "--python-exit-code", "1", "--python", str(DRIVER), "--", "drive", str(result_file),
         str(shots)],
        env, UI_TIMEOUT,
    )
    assert code == 0, f"Blender exited {code}\n--- log\n{log}"
    assert result_file.exists(), f"the driver wrote no result\n--- log\n{log}"
    result = json.loads(result_file.read_text())
    problems = [f"failed: {c['name']}: {c['detail']}" for c in result["checks"] if not c["ok"]]
    if result["error"]:
        problems.append(f"a step raised, ending the run:\n{result['error']}")
    elif not result["completed"]:
        problems.append("the driver stopped early")
    assert not problems, "\n".join(problems) + f"\n--- log\n{log}"
    errors = [line for line in log.splitlines() if LOG_ERROR.search(line)]
    assert not errors, "errors in Blender's log:\n" + "\n".join(errors) + f"\n--- log\n{log}"
    assert result["screenshots"], "no screenshot saved"

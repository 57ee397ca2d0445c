"""The batch checker's real command line on good, failing, broken and hostile files.

Every test runs the CLI in a subprocess, once per invocation that exists here:
- "python": `python -m addon.check` with this Python, when it has the bpy module;
- "blender": `blender --background --factory-startup --python addon/check.py --` with a real
  Blender binary ($BLENDER, else /usr/bin/blender: Debian's 3.4.1).
The test files are built by that same Blender (tests/hostile/make_files.py), in a temp folder.
"""

import gzip
import hashlib
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAKE_FILES = os.path.join(ROOT, "tests", "hostile", "make_files.py")
MAKE_TRICKY_FILES = os.path.join(ROOT, "tests", "hostile", "make_tricky_files.py")
CHECK_PY = os.path.join(ROOT, "addon", "check.py")
ROW_KEYS = {"path", "status", "error", "cones", "lines", "hits", "raycast_hits",
            "max_deviation", "tolerance", "grazing", "mismatches"}
SUMMARY_KEYS = {"files", "passed", "failed", "errors"}
TIMEOUT = 300


def _blender_binary():
    path = os.environ.get("BLENDER", "/usr/bin/blender")
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


def _inside_blender_binary():
    return "bpy" in sys.modules and bool(sys.modules["bpy"].app.binary_path)


def _python_has_bpy():
    probe = subprocess.run([sys.executable, "-c", "import importlib.util as u; "
                            "print(u.find_spec('bpy') is not None)"],
                           capture_output=True, text=True, timeout=60)
    return probe.stdout.strip() == "True"


class Invocation:
    """One way of running Blender code: the checker's CLI and the file builder."""

    def __init__(self, name):
        self.name = name
        if name == "python":
            self.check = [sys.executable, "-m", "addon.check"]
            self.script = [sys.executable]
            self.script_sep = []
        else:
            blender = _blender_binary()
            self.check = [blender, "--background", "--factory-startup", "--python", CHECK_PY,
                          "--"]
            self.script = [blender, "--background", "--factory-startup", "--python"]
            self.script_sep = ["--"]

    def run_script(self, script, *args, env=None):
        return subprocess.run([*self.script, script, *self.script_sep, *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=TIMEOUT, env=env)

    def run(self, *args, env=None, cwd=ROOT):
        return subprocess.run([*self.check, *map(str, args)], cwd=cwd, capture_output=True,
                              text=True, timeout=TIMEOUT, env=env)


def _invocation(name):
    if name == "python" and _inside_blender_binary():
        pytest.skip("pytest runs inside a Blender binary (its sys.executable is not it): the "
                    "python -m invocation is tested by pytest in a Python with bpy")
    if name == "python" and not _python_has_bpy():
        pytest.skip(f"{sys.executable} has no bpy module")
    if name == "blender" and not _blender_binary():
        pytest.skip("no Blender binary ($BLENDER or /usr/bin/blender)")
    return Invocation(name)


@pytest.fixture(scope="module", params=["python", "blender"])
def cli(request):
    return _invocation(request.param)


@pytest.fixture(scope="module")
def files(cli, tmp_path_factory):
    """The test files, built by the invocation's own Blender; the canary prefix beside them."""
    folder = tmp_path_factory.mktemp(f"check-{cli.name}")
    canary = str(folder / "canary")
    built = cli.run_script(MAKE_FILES, str(folder / "files"), canary)
    assert built.returncode == 0, built.stdout + built.stderr
    return folder / "files", canary


@pytest.fixture(scope="module")
def tricky(cli, tmp_path_factory):
    """The scenes of make_tricky_files.py, built by the invocation's own Blender."""
    folder = tmp_path_factory.mktemp(f"tricky-{cli.name}")
    built = cli.run_script(MAKE_TRICKY_FILES, str(folder))
    assert built.returncode == 0, built.stdout + built.stderr
    assert os.path.exists(folder / "name_clash.blend"), built.stdout + built.stderr
    return folder


def _report(path):
    with open(path, encoding="utf-8") as f:
        report = json.load(f)
    assert set(report) == {"files", "summary"}
    assert set(report["summary"]) == SUMMARY_KEYS
    for row in report["files"]:
        assert set(row) == ROW_KEYS, row
    return report


def _rows(report):
    return {os.path.basename(row["path"]): row for row in report["files"]}


def _canaries(canary):
    return [path for path in (canary + ".text", canary + ".driver") if os.path.exists(path)]


def test_good_file_passes_with_exact_json_keys(cli, files, tmp_path):
    folder, _ = files
    result = cli.run(folder / "good.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    report = _report(tmp_path / "r.json")
    assert report["summary"] == {"files": 1, "passed": 1, "failed": 0, "errors": 0}
    row = report["files"][0]
    assert (row["status"], row["error"], row["mismatches"]) == ("pass", None, [])
    assert (row["cones"], row["lines"], row["hits"], row["raycast_hits"]) == (2, 5, 8, 8)
    assert 0 < row["max_deviation"] <= row["tolerance"]
    assert "1 file in" in result.stdout and ": 1 passed, 0 failed, 0 errors" in result.stdout


def test_wrong_expectation_fails_naming_the_cone_in_json_and_junit(cli, files, tmp_path):
    folder, _ = files
    result = cli.run(folder / "failing.blend", folder / "good.blend", "--json",
                     tmp_path / "r.json", "--junit", tmp_path / "r.xml")
    assert result.returncode == 1, result.stdout + result.stderr
    rows = _rows(_report(tmp_path / "r.json"))
    assert rows["good.blend"]["status"] == "pass"
    failing = rows["failing.blend"]
    assert failing["status"] == "fail"
    assert [(m["check"], m["cone"], m["expected"], m["hits"]) for m in failing["mismatches"]] == [
        ("expected_hits", "Cone", 5, 6)]
    assert "FAIL: cone 'Cone' has 6 hits, expected 5" in result.stdout
    suite = ET.parse(tmp_path / "r.xml").getroot()
    cases = suite.findall(".//testcase")
    # One case per file and one per failing cone.
    assert len(cases) == 3
    failed = {(c.get("classname"), c.get("name")) for c in cases if c.find("failure") is not None}
    assert failed == {("cone_hits.check", failing["path"]), (failing["path"], "cone Cone")}
    assert suite.get("failures") == "2" and suite.get("errors") == "0"


def test_a_raycast_disagreement_fails_the_file_naming_cone_and_source(cli, files, tmp_path):
    folder, _ = files
    # The 32-gon's hits lie up to ~3.5e-3 from the true cone's: a millionth of the faceting
    # tolerance makes every compared hit a disagreement.
    result = cli.run(folder / "good.blend", "--tolerance-scale", "1e-6", "--json",
                     tmp_path / "r.json", "--junit", tmp_path / "r.xml")
    assert result.returncode == 1, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    raycast = [m for m in row["mismatches"] if m["check"] == "raycast"]
    assert {(m["cone"], m["source"]) for m in raycast} >= {("Cone", "Lines"), ("Cone", "Pointer")}
    assert all(m["out_of_tolerance"] > 0 and m["lines"] for m in raycast)
    assert "disagree with the raycast" in result.stdout
    names = {c.get("name") for c in ET.parse(tmp_path / "r.xml").getroot().iter("testcase")}
    assert "cone Cone" in names


def test_broken_inputs_are_error_rows_and_the_rest_is_still_checked(cli, files, tmp_path):
    folder, _ = files
    missing = tmp_path / "missing.blend"
    result = cli.run(folder / "truncated.blend", folder / "not_a_blend.blend", missing,
                     folder / "good.blend", "--json", tmp_path / "r.json", "--junit",
                     tmp_path / "r.xml")
    assert result.returncode == 2, result.stdout + result.stderr
    report = _report(tmp_path / "r.json")
    rows = _rows(report)
    assert rows["good.blend"]["status"] == "pass"
    assert rows["truncated.blend"]["status"] == "error"
    assert "Missing DNA block" in rows["truncated.blend"]["error"]
    assert "not supported" in rows["not_a_blend.blend"]["error"]
    assert rows["missing.blend"]["error"] == "no such file or folder"
    assert report["summary"] == {"files": 4, "passed": 1, "failed": 0, "errors": 3}
    errors = [c for c in ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
              if c.find("error") is not None]
    assert len(errors) == 3


def test_an_empty_file_is_an_error_saying_so(cli, tmp_path):
    (tmp_path / "empty.blend").write_bytes(b"")
    result = cli.run(tmp_path / "empty.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    assert _report(tmp_path / "r.json")["files"][0]["error"] == "empty file (0 bytes)"


def test_an_error_outranks_a_fail_in_the_exit_code(cli, files, tmp_path):
    folder, _ = files
    result = cli.run(folder / "failing.blend", folder / "truncated.blend")
    assert result.returncode == 2, result.stdout + result.stderr


def test_a_folder_means_every_blend_inside_and_recursive_its_subfolders(cli, files, tmp_path):
    folder, _ = files
    nested = tmp_path / "top"
    (nested / "sub").mkdir(parents=True)
    shutil.copy(folder / "good.blend", nested / "a.blend")
    shutil.copy(folder / "empty.blend", nested / "sub" / "b.blend")
    (nested / "notes.txt").write_text("not a scene")
    flat = cli.run(nested, "--json", tmp_path / "flat.json")
    deep = cli.run(nested, "--recursive", "--json", tmp_path / "deep.json")
    assert flat.returncode == deep.returncode == 0, flat.stdout + deep.stdout
    assert set(_rows(_report(tmp_path / "flat.json"))) == {"a.blend"}
    assert set(_rows(_report(tmp_path / "deep.json"))) == {"a.blend", "b.blend"}


def test_recursive_follows_links_to_folders_each_once_and_ends_on_a_loop(cli, files,
                                                                        tmp_path):
    # A pipeline's tree links in shot folders kept elsewhere: os.walk skipped them unsaid.
    folder, _ = files
    top, shot = tmp_path / "top", tmp_path / "elsewhere" / "shot"
    (top / "sub").mkdir(parents=True)
    shot.mkdir(parents=True)
    shutil.copy(folder / "good.blend", top / "a.blend")
    shutil.copy(folder / "good.blend", shot / "linked.blend")
    os.symlink(shot, top / "sub" / "shot")
    os.symlink(top, top / "sub" / "up")  # back up the tree: walked again, it would never end
    result = cli.run(top, "--recursive", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    assert [row["path"] for row in _report(tmp_path / "r.json")["files"]] == [
        str(top / "a.blend"), str(top / "sub" / "shot" / "linked.blend")]


def test_scene_without_cones_passes_with_zero_hits_and_a_note(cli, files, tmp_path):
    folder, _ = files
    result = cli.run(folder / "empty.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert (row["status"], row["cones"], row["hits"]) == ("pass", 0, 0)
    assert "no cones" in result.stdout


def test_collection_limits_the_line_sources_and_a_missing_one_is_an_error(cli, files, tmp_path):
    folder, _ = files
    # "Beams" holds only the edges: the pointer empty's two hits on the mesh cone drop out.
    beams = cli.run(folder / "good.blend", "--collection", "Beams", "--json", tmp_path / "b.json")
    row = _report(tmp_path / "b.json")["files"][0]
    assert (row["lines"], row["hits"]) == (4, 6)
    assert beams.returncode == 1  # the stored expectations count the pointer's hits too
    absent = cli.run(folder / "good.blend", "--collection", "Nope", "--json", tmp_path / "n.json")
    assert absent.returncode == 2
    assert "no collection named 'Nope'" in _report(tmp_path / "n.json")["files"][0]["error"]
    # The Outliner's top collection, which bpy.data.collections does not hold, is everything.
    scene = cli.run(folder / "good.blend", "--collection", "Scene Collection", "--json",
                    tmp_path / "s.json")
    everything = cli.run(folder / "good.blend", "--json", tmp_path / "all.json")
    assert scene.returncode == everything.returncode == 0, scene.stdout
    assert _report(tmp_path / "s.json") == _report(tmp_path / "all.json")


def test_line_options_change_what_is_solved(cli, files, tmp_path):
    folder, _ = files
    # As infinite lines, the edges at z = 0 (two of them), z = -0.5 and z = 0.5 all cross the
    # spot's upward cone (radius 1.09, 0.91 and 1.27 there, at |y| <= 0.9), and the two at z = 0
    # and the one at z = -0.5 the mesh cone: 2 * 4 + 2 * 3, plus the pointer's two.
    cli.run(folder / "good.blend", "--edge-mode", "LINE", "--json", tmp_path / "line.json")
    row = _report(tmp_path / "line.json")["files"][0]
    assert row["hits"] == 16
    assert {(m["cone"], m["hits"]) for m in row["mismatches"]} == {("Cone", 8), ("Spot", 8)}
    # Along its local X (world +X at z = 3) the pointer passes over the mesh cone's apex and
    # through the spot's cone (radius 6 tan 20° = 2.18 at z = 3, around x = 5).
    cli.run(folder / "good.blend", "--empty-axis", "X", "--json", tmp_path / "x.json")
    row = _report(tmp_path / "x.json")["files"][0]
    assert {(m["cone"], m["hits"]) for m in row["mismatches"]} == {("Cone", 4), ("Spot", 4)}


def test_hostile_file_runs_none_of_its_python(cli, files, tmp_path):
    folder, canary = files
    result = cli.run(folder / "hostile.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    assert _report(tmp_path / "r.json")["files"][0]["hits"] == 8
    assert "pass (its Python was not run (Driver " in result.stdout
    assert _canaries(canary) == []


def test_hostile_file_canary_is_live_when_scripts_are_trusted(cli, tmp_path):
    """The control: opened the trusting way, the same file does write both canaries."""
    canary = str(tmp_path / "control")
    # Its own copy of the files, so that its canaries cannot be mistaken for the checker's.
    assert cli.run_script(MAKE_FILES, str(tmp_path / "files"), canary).returncode == 0
    hostile = tmp_path / "files" / "hostile.blend"
    opener = tmp_path / "trusting_open.py"
    opener.write_text(
        "import os, sys, bpy\n"
        "bpy.context.preferences.filepaths.use_scripts_auto_execute = True\n"
        f"bpy.ops.wm.open_mainfile(filepath={str(hostile)!r}, use_scripts=True)\n"
        "bpy.context.view_layer.update()\n"
        "sys.stdout.flush()\n"
        "os._exit(0)\n")
    cli.run_script(str(opener))
    assert sorted(_canaries(canary)) == [canary + ".driver", canary + ".text"]


def _trusting_config(cli, tmp_path):
    """A Blender user config folder whose saved preferences trust every file's scripts."""
    config = tmp_path / "config"
    config.mkdir()
    env = dict(os.environ, BLENDER_USER_CONFIG=str(config))
    script = tmp_path / "trust.py"
    script.write_text(
        "import bpy\n"
        "bpy.context.preferences.filepaths.use_scripts_auto_execute = True\n"
        "bpy.ops.wm.save_userpref()\n")
    saved = subprocess.run([cli.check[0], "--background", "--python", str(script)], env=env,
                           capture_output=True, text=True, timeout=TIMEOUT)
    assert (config / "userpref.blend").exists(), saved.stdout + saved.stderr
    return env


def test_hostile_file_stays_inert_when_the_users_preferences_trust_scripts(cli, files,
                                                                           tmp_path):
    folder, canary = files
    hostile = str(folder / "hostile.blend")
    task = json.dumps({"index": 0, "path": hostile}) + "\n"
    options = json.dumps({"collection": None, "edge_mode": "SEGMENT", "empty_mode": "RAY",
                          "empty_axis": "Z", "proxy_sides": 256, "tolerance_scale": 1.0,
                          "marker_type": "EMPTY"})
    if cli.name == "python":
        # The checker's own file-opening code, in a process that trusts scripts beforehand.
        code = ("import bpy, json\n"
                "bpy.context.preferences.filepaths.use_scripts_auto_execute = True\n"
                "from addon.check import _worker\n"
                f"_worker(json.loads({options!r}), None)\n")
        result = subprocess.run([sys.executable, "-c", code], input=task, cwd=ROOT,
                                capture_output=True, text=True, timeout=TIMEOUT)
    else:
        env = _trusting_config(cli, tmp_path)
        control = subprocess.run([cli.check[0], "--background", hostile, "--python-expr",
                                  "import bpy; bpy.context.view_layer.update()"],
                                 env=env, capture_output=True, text=True, timeout=TIMEOUT)
        assert sorted(_canaries(canary)) == [canary + ".driver", canary + ".text"], (
            "control: these preferences should run the file's scripts\n" + control.stdout)
        for path in _canaries(canary):
            os.remove(path)
        # A checker process without --factory-startup, so it loads those preferences ...
        result = subprocess.run([cli.check[0], "--background", "--python", CHECK_PY, "--",
                                 "--worker", options], input=task, env=env, cwd=ROOT,
                                capture_output=True, text=True, timeout=TIMEOUT)
        # ... and the whole CLI too.
        full = subprocess.run([cli.check[0], "--background", "--python", CHECK_PY, "--",
                               hostile], env=env, cwd=ROOT, capture_output=True, text=True,
                              timeout=TIMEOUT)
        assert full.returncode == 0, full.stdout + full.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()
            if line.startswith("{") and '"path"' in line]
    assert [row["status"] for row in rows] == ["pass"], result.stdout + result.stderr
    assert _canaries(canary) == []


def test_write_expectations_writes_a_copy_that_passes_and_leaves_the_original(cli, files,
                                                                             tmp_path):
    folder, _ = files
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(folder / "failing.blend", work / "scene.blend")
    before = hashlib.sha256((work / "scene.blend").read_bytes()).hexdigest()
    result = cli.run(work / "scene.blend", "--write-expectations")
    assert result.returncode == 1, result.stdout + result.stderr  # checked against the old ones
    assert hashlib.sha256((work / "scene.blend").read_bytes()).hexdigest() == before
    assert sorted(os.listdir(work)) == ["scene.blend", "scene.expected.blend"]
    again = cli.run(work / "scene.expected.blend", "--json", tmp_path / "r.json")
    assert again.returncode == 0, again.stdout + again.stderr
    out = tmp_path / "out"
    cli.run(work / "scene.blend", "--write-expectations", "--output-dir", out)
    assert os.listdir(out) == ["scene.blend"]


def test_save_markers_writes_a_copy_with_one_marker_per_hit(cli, files, tmp_path):
    folder, _ = files
    before = hashlib.sha256((folder / "good.blend").read_bytes()).hexdigest()
    result = cli.run(folder / "good.blend", "--save-markers", tmp_path / "markers")
    assert result.returncode == 0, result.stdout + result.stderr
    assert hashlib.sha256((folder / "good.blend").read_bytes()).hexdigest() == before
    copy = tmp_path / "markers" / "good.blend"
    counter = tmp_path / "count.py"
    counter.write_text(
        "import os, sys, bpy\n"
        f"bpy.ops.wm.open_mainfile(filepath={str(copy)!r}, load_ui=False, use_scripts=False)\n"
        "c = bpy.data.collections['Cone Hits']\n"
        "print('MARKERS', sorted(o['cone'] for o in c.objects if o.get('cone_hits_marker') == 1))\n"
        "sys.stdout.flush()\n"
        "os._exit(0)\n")
    counted = cli.run_script(str(counter))
    assert "MARKERS " + str(["Cone"] * 6 + ["Spot"] * 2) in counted.stdout, counted.stdout
    # The markers are the add-on's own: checking the copy finds the same hits, no new lines.
    again = cli.run(copy, "--json", tmp_path / "r.json")
    assert again.returncode == 0
    assert _report(tmp_path / "r.json")["files"][0]["lines"] == 5


def test_jobs_and_isolate_give_the_rows_of_a_single_process(cli, files, tmp_path):
    folder, _ = files
    runs = {}
    for name, extra in {"one": ["--jobs", "1"], "two": ["--jobs", "2"],
                        "isolated": ["--jobs", "2", "--isolate"]}.items():
        result = cli.run(folder, "--json", tmp_path / f"{name}.json", *extra)
        assert result.returncode == 2, result.stdout + result.stderr
        runs[name] = _report(tmp_path / f"{name}.json")
        # The table lists the files in sorted order whatever the order they finished in.
        listed = [line.split()[0] for line in result.stdout.splitlines()
                  if line.startswith(str(folder))]
        assert listed == sorted(listed) and len(listed) == 6
        assert "[6/6 " in result.stderr  # progress, in the order the files finished
    assert runs["one"]["files"] == runs["two"]["files"] == runs["isolated"]["files"]


def test_shards_partition_the_files_and_merge_gives_the_one_run_report(cli, files, tmp_path):
    folder, _ = files
    whole = cli.run(folder, "--json", tmp_path / "all.json")
    shards = [cli.run(folder, "--shard", f"{k}/3", "--json", tmp_path / f"s{k}.json")
              for k in (1, 2, 3)]
    parts = [_report(tmp_path / f"s{k}.json")["files"] for k in (1, 2, 3)]
    assert sorted(len(p) for p in parts) == [2, 2, 2]
    merged = cli.run("merge", *(tmp_path / f"s{k}.json" for k in (1, 2, 3)), "--json",
                     tmp_path / "merged.json", "--junit", tmp_path / "merged.xml")
    everything = _report(tmp_path / "all.json")
    combined = _report(tmp_path / "merged.json")
    assert combined["summary"] == everything["summary"]
    assert [r["path"] for r in combined["files"]] == [r["path"] for r in everything["files"]]
    assert merged.returncode == whole.returncode == max(s.returncode for s in shards) == 2
    # More shards than files: the surplus ones are empty passes that merge to nothing.
    empty = cli.run(folder, "--shard", "9/9", "--json", tmp_path / "s9.json")
    assert empty.returncode == 0 and _report(tmp_path / "s9.json")["files"] == []
    # The same summary line, but for the time a merge does not know.
    assert merged.stdout.splitlines()[-1].split(":")[1] == (
        whole.stdout.splitlines()[-1].split(":")[1])
    ET.parse(tmp_path / "merged.xml")


def test_merge_counts_an_unreadable_report_as_an_error(cli, files, tmp_path):
    folder, _ = files
    cli.run(folder / "good.blend", "--json", tmp_path / "good.json")
    (tmp_path / "bad.json").write_text("{not json")
    merged = cli.run("merge", tmp_path / "good.json", tmp_path / "bad.json", tmp_path / "none",
                     "--json", tmp_path / "m.json")
    assert merged.returncode == 2
    assert _report(tmp_path / "m.json")["summary"] == {"files": 3, "passed": 1, "failed": 0,
                                                        "errors": 2}


def _plain_row(path, **changes):
    row = {"path": path, "status": "pass", "error": None, "cones": 1, "lines": 2, "hits": 2,
           "raycast_hits": 2, "max_deviation": 0.001, "tolerance": 0.002, "grazing": 0,
           "mismatches": []}
    return {**row, **changes}


def _report_text(rows):
    """A report's JSON as write_json writes it: its rows and their summary."""
    from addon import report

    return json.dumps({"files": rows, "summary": report.summary(rows)})


def test_merge_refuses_a_report_without_its_summary_or_with_another(tmp_path):
    # {"files": []}, any JSON with an empty list of that name, merged as a report of no files;
    # a status edited by hand merged unlike the report's own summary.
    from addon import check

    good = tmp_path / "good.json"
    good.write_text(_report_text([_plain_row("a.blend")]))
    empty, edited = tmp_path / "empty.json", tmp_path / "edited.json"
    empty.write_text('{"files": []}')
    edited.write_text(json.dumps({"files": [_plain_row("b.blend", status="error")],
                                  "summary": {"files": 1, "passed": 1, "failed": 0,
                                              "errors": 0}}))
    assert check.main(["merge", str(good), str(empty), str(edited), "--json",
                       str(tmp_path / "m.json")]) == 2
    rows = _report(tmp_path / "m.json")["files"]
    assert [row["path"] for row in rows] == ["a.blend", str(empty), str(edited)]
    for row in rows[1:]:
        assert "not a readable check report" in row["error"] and "summary" in row["error"]


def test_a_checker_process_that_closes_its_pipe_but_runs_on_is_killed(monkeypatch):
    # The run waited for such a process to end with no bound (its file's row never came).
    from addon import check

    monkeypatch.setattr(check, "EXIT_WAIT", 0.5)
    linger = "import os, sys, time; os.close(int(sys.argv[-1])); time.sleep(60)"
    worker = check._Worker([sys.executable, "-c", linger], dict(os.environ))
    start = time.monotonic()
    why = worker.death()
    assert time.monotonic() - start < 10
    assert why.startswith("it closed its result pipe but was still running 0.5 s later; "
                          "killed by SIGKILL"), why
    os.close(worker.fd)


def test_merge_takes_a_malformed_report_as_one_error_row(tmp_path):
    from addon import check

    good = tmp_path / "good.json"
    good.write_text(_report_text([_plain_row("a.blend")]))
    malformed = {
        "not_a_row": "[5]",
        "no_path": json.dumps([_plain_row(None)]),
        "bad_mismatch": json.dumps([_plain_row("b.blend", status="fail", mismatches=[{}])]),
        "text_count": json.dumps([_plain_row("c.blend", hits="2")]),
        "nan": json.dumps([_plain_row("d.blend", max_deviation=float("nan"))]),
        # A row saying both: json.load would keep the last one, a pass.
        "two_statuses": json.dumps([_plain_row("e.blend", status="error")])[:-2]
        + ', "status": "pass"}]',
        "too_deep": "[" * 100000,
    }
    for name, files in malformed.items():
        (tmp_path / f"{name}.json").write_text(f'{{"files": {files}}}')
    reports = [str(good), *(str(tmp_path / f"{name}.json") for name in malformed)]
    assert check.main(["merge", *reports, "--json", str(tmp_path / "m.json"), "--junit",
                       str(tmp_path / "m.xml")]) == 2
    rows = _report(tmp_path / "m.json")["files"]
    assert [row["path"] for row in rows] == ["a.blend", *reports[1:]]
    assert all("not a readable check report" in row["error"] for row in rows[1:]), rows
    ET.parse(tmp_path / "m.xml")


def test_merge_counts_a_file_in_overlapping_reports_once(tmp_path):
    from addon import check

    a, b, c = _plain_row("a.blend"), _plain_row("b.blend"), _plain_row("c.blend")
    failed_a = _plain_row("a.blend", status="fail", mismatches=[
        {"check": "expected_hits", "cone": "Cone", "message": "cone 'Cone' has 2 hits"}])
    # Each refused run is an error of its own, even with the same reason.
    refused = _plain_row(check.REFUSED, status="error", error="the run was refused: x")
    parts = {"p1": [a, b, refused], "p2": [b, c, refused], "p3": [failed_a]}
    for name, rows in parts.items():
        (tmp_path / f"{name}.json").write_text(_report_text(rows))
    reports = [str(tmp_path / f"{name}.json") for name in parts]
    assert check.main(["merge", *reports, reports[0], "--json", str(tmp_path / "m.json")]) == 2
    merged = _report(tmp_path / "m.json")
    assert [row["path"] for row in merged["files"]] == [
        "a.blend", "b.blend", "c.blend", check.REFUSED, check.REFUSED]
    assert merged["files"][0]["error"] == (
        f"the reports disagree about this file: {reports[0]}, {reports[2]}")
    assert merged["files"][1] == b and merged["files"][2] == c
    assert merged["summary"] == {"files": 5, "passed": 2, "failed": 0, "errors": 3}


def test_merge_lists_the_files_as_one_run_does(tmp_path):
    """Shards interleave the sorted list, and a glob takes part-10 before part-2: the merged
    rows come back in one run's order, the rows about reports after them, in the order given."""
    from addon import check

    names = [f"s/{name}.blend" for name in ("alpha", "beta", "delta", "gamma", "zeta")]
    parts = {"part-10": [names[1], names[4]], "part-2": [names[3], names[0]],
             "part-3": [names[2]]}
    for name, paths in parts.items():
        (tmp_path / f"{name}.json").write_text(
            _report_text([_plain_row(path) for path in paths]))
    reports = [str(tmp_path / f"{name}.json") for name in parts]
    broken = tmp_path / "part-0.json"
    broken.write_text("{")
    assert check.main(["merge", str(broken), *reports, "--json", str(tmp_path / "m.json")]) == 2
    rows = _report(tmp_path / "m.json")["files"]
    assert [row["path"] for row in rows] == [*names, str(broken)]


def test_merge_orders_relative_and_absolute_paths_as_one_run_does(cli, files, tmp_path):
    # One run sorts its files by absolute path; merge sorted the paths as written, so that
    # "./sample_scenes/stage.blend" came before "/tmp/.../good.blend" in the merged reports.
    folder, _ = files
    shutil.copy(folder / "good.blend", tmp_path / "good.blend")
    paths = [tmp_path / "good.blend", "./sample_scenes/stage.blend"]
    assert cli.run(*paths, "--json", tmp_path / "one.json").returncode == 0
    for k in (1, 2):
        shard = cli.run(*paths, "--shard", f"{k}/2", "--json", tmp_path / f"part-{k}.json")
        assert shard.returncode == 0, shard.stdout + shard.stderr
    merged = cli.run("merge", tmp_path / "part-1.json", tmp_path / "part-2.json", "--json",
                     tmp_path / "all.json")
    assert merged.returncode == 0, merged.stdout + merged.stderr
    one = _report(tmp_path / "one.json")
    assert _report(tmp_path / "all.json") == one
    # (By absolute path: in a clone under /tmp/ci the sample scene comes first.)
    assert [row["path"] for row in one["files"]] == sorted(map(str, paths), key=os.path.abspath)


def test_merge_counts_a_file_named_two_ways_once(cli, tmp_path):
    # Keyed by the path as written, "sample_scenes/stage.blend" in one report and
    # "./sample_scenes/stage.blend" in another made two files; one run over both names, one.
    for k, name in enumerate(("sample_scenes/stage.blend", "./sample_scenes/stage.blend")):
        assert cli.run(name, "--json", tmp_path / f"part-{k}.json").returncode == 0
    merged = cli.run("merge", tmp_path / "part-0.json", tmp_path / "part-1.json", "--json",
                     tmp_path / "all.json")
    assert merged.returncode == 0, merged.stdout + merged.stderr
    assert _report(tmp_path / "all.json")["summary"] == {"files": 1, "passed": 1, "failed": 0,
                                                         "errors": 0}


def test_a_timeout_of_inf_or_a_huge_one_is_no_limit(cli, files, tmp_path):
    folder, _ = files
    for timeout in ("inf", "1e12"):
        result = cli.run(folder / "good.blend", "--timeout", timeout, "--json", tmp_path / "r.json")
        assert result.returncode == 0, result.stdout + result.stderr
        assert _report(tmp_path / "r.json")["summary"]["passed"] == 1


def test_each_file_over_the_timeout_is_an_error_and_the_run_goes_on(cli, files, tmp_path):
    folder, _ = files
    result = cli.run(folder / "good.blend", folder / "empty.blend", "--timeout", "0.001",
                     "--jobs", "1", "--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml")
    assert result.returncode == 2
    rows = _report(tmp_path / "r.json")["files"]
    assert all("timed out after 0.001 s" in row["error"] for row in rows), rows
    # Each took the time until it was killed, not none.
    suite = ET.parse(tmp_path / "r.xml").getroot()
    assert [float(case.get("time")) >= 0.001 for case in suite.iter("testcase")] == [True] * 2


def _with_site_hook(tmp_path, source):
    """The environment for a checker whose processes run source as their sitecustomize (a site
    hook on PYTHONPATH, which both Blenders honour)."""
    hook = tmp_path / "site"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(source)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(hook), *filter(None, [os.environ.get("PYTHONPATH")])])}


# A site hook (sitecustomize on PYTHONPATH, as studios put on a network share) that hangs
# before a checker process reports ready; the checker itself (no --worker) is left alone. Both
# Blenders honour PYTHONPATH. With "first", only the first checker process to start hangs.
HANGING_SITECUSTOMIZE = """\
import os, sys, time
if "--worker" in sys.argv:
    try:
        if {only_first}:
            os.close(os.open({lock!r}, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        time.sleep(3600)
    except FileExistsError:
        pass
"""


@pytest.mark.parametrize("which", ["first", "every"])
def test_a_checker_process_that_hangs_while_starting_is_bounded(cli, files, tmp_path, which):
    """A process stuck before it takes a file holds none: it is killed after the start-up
    bound (--timeout, but never under 30 s) and another one is started; when starts keep
    failing, the files are error rows saying so, and the run ends."""
    folder, _ = files
    env = _with_site_hook(tmp_path, HANGING_SITECUSTOMIZE.format(
        only_first=which == "first", lock=str(tmp_path / "hung")))
    result = cli.run(folder / "good.blend", folder / "empty.blend", "--timeout", "10",
                     "--jobs", "1" if which == "first" else "2", "--json", tmp_path / "r.json",
                     env=env)
    rows = _report(tmp_path / "r.json")["files"]
    if which == "first":
        assert result.returncode == 0, result.stdout + result.stderr
        assert [row["status"] for row in rows] == ["pass", "pass"]
    else:
        assert result.returncode == 2, result.stdout + result.stderr
        assert [row["error"] for row in rows] == [
            "could not start a checker process (it did not start within 30 s; killed)"] * 2


# A site hook that makes every checker process print a lot and then die before it is ready.
DYING_SITECUSTOMIZE = """\
import os, sys
if "--worker" in sys.argv:
    for _ in range(1000):
        sys.stdout.write("noise " * 100 + "\\n")
    sys.stdout.write("the last words\\n")
    sys.stdout.flush()
    os._exit(3)
"""


def test_a_checker_process_that_dies_at_start_is_named_by_the_end_of_what_it_printed(
        cli, files, tmp_path):
    """Only the end of a dead process's log is read (600 kB here): its last line still names
    why it died."""
    folder, _ = files
    env = _with_site_hook(tmp_path, DYING_SITECUSTOMIZE)
    result = cli.run(folder / "good.blend", "--jobs", "1", "--json", tmp_path / "r.json",
                     env=env)
    assert result.returncode == 2, result.stdout + result.stderr
    (row,) = _report(tmp_path / "r.json")["files"]
    assert row["error"].startswith("could not start a checker process (exit code 3; it last "
                                   "printed: noise"), row["error"]
    assert row["error"].endswith("noise | the last words)"), row["error"]


def test_more_jobs_than_the_open_files_limit_allows_check_with_fewer_processes(
        cli, files, tmp_path):
    """Each checker process takes three file descriptors here: at a low limit, a --jobs that
    cannot all start runs with the processes that could, saying so (it crashed the run)."""
    import resource

    folder, _ = files
    many = tmp_path / "many"
    many.mkdir()
    for i in range(12):
        shutil.copy(folder / "good.blend", many / f"s{i:02d}.blend")

    def few_open_files():
        resource.setrlimit(resource.RLIMIT_NOFILE, (24, 24))

    result = subprocess.run([*cli.check, str(many), "--jobs", "12", "--json",
                             str(tmp_path / "r.json")], cwd=ROOT, capture_output=True,
                            text=True, timeout=TIMEOUT, preexec_fn=few_open_files)
    assert result.returncode == 0, result.stdout + result.stderr
    assert _report(tmp_path / "r.json")["summary"]["passed"] == 12
    assert "processes, not 12: another could not start (Too many open files)" in result.stderr


def test_sample_scenes_pass_with_the_table_the_readme_shows():
    """The README's main job: the checker over sample_scenes/ (written by Blender 3.4), as
    `./run check` runs it, printing the table the README says it prints (but its time)."""
    cli = _invocation("python")
    result = cli.run("sample_scenes/")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "4 passed" in result.stdout
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        readme = f.read()
    shown = readme.split("`./run check` prints:\n\n```\n", 1)[1].split("```", 1)[0]

    def untimed(table):
        return re.sub(r" in [0-9.]+ s:", " in T s:", table)

    assert untimed(result.stdout) == untimed(shown)


# A scheduler cancelling the job sends SIGTERM to the checker; Ctrl+C in a terminal sends
# SIGINT to the whole process group, the checker processes too (a Blender binary's own SIGINT
# handler would only print a notice and go on).
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "ctrl_c"])
def test_a_stopped_run_keeps_the_finished_rows_and_reports_the_rest_as_not_checked(
        cli, files, tmp_path, sig):
    folder, _ = files
    many = tmp_path / "many"
    many.mkdir()
    for i in range(40):
        shutil.copy(folder / "good.blend", many / f"s{i:02d}.blend")
    proc = subprocess.Popen([*cli.check, str(many), "--jobs", "1", "--json",
                             str(tmp_path / "r.json")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    for line in proc.stdout:
        if line.startswith(str(many)):  # the first finished row
            if sig == signal.SIGINT:
                os.killpg(proc.pid, sig)
            else:
                proc.send_signal(sig)
            break
    proc.stdout.read()
    assert proc.wait(timeout=TIMEOUT) == 2
    rows = _report(tmp_path / "r.json")["files"]
    assert len(rows) == 40
    statuses = [row["status"] for row in rows]
    assert statuses[0] == "pass" and statuses[-1] == "error"
    assert rows[-1]["error"] == "not checked: the run was interrupted"


# A site hook making the checker (not its checker processes) receive a signal while it lists
# the folder "slow", as a job cancelled while a large tree on a network share is listed.
SIGNAL_WHILE_LISTING = """\
import os, sys
if "--worker" not in sys.argv:
    scandir = os.scandir
    def listing(path="."):
        if os.path.basename(os.fspath(path)) == "slow":
            os.kill(os.getpid(), {sig})
        return scandir(path)
    os.scandir = listing
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "ctrl_c"])
def test_a_run_stopped_while_listing_its_files_replaces_the_earlier_runs_reports(
        cli, files, tmp_path, sig):
    folder, _ = files
    (tmp_path / "scenes" / "slow").mkdir(parents=True)
    shutil.copy(folder / "good.blend", tmp_path / "scenes" / "slow" / "a.blend")
    reports = ["--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml"]
    assert cli.run(tmp_path / "scenes", "--recursive", *reports).returncode == 0
    env = _with_site_hook(tmp_path, SIGNAL_WHILE_LISTING.format(sig=int(sig)))
    result = cli.run(tmp_path / "scenes", "--recursive", *reports, env=env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "the run was interrupted before it checked any file" in result.stderr
    rows = _report(tmp_path / "r.json")["files"]
    assert [(row["path"], row["status"]) for row in rows] == [("(run unfinished)", "error")]
    assert ET.parse(tmp_path / "r.xml").getroot().get("errors") == "1"


# The same, the signal coming as the table's header is printed: between the listing and the
# first file, where a stop ended in a traceback and left the placeholder reports.
SIGNAL_AT_THE_HEADER = """\
import os, sys
if "--worker" not in sys.argv:
    class Stopping:
        def __init__(self, stream):
            self._stream = stream
        def write(self, text):
            if text.startswith("file "):
                os.kill(os.getpid(), {sig})
            return self._stream.write(text)
        def __getattr__(self, name):
            return getattr(self._stream, name)
    sys.stdout = Stopping(sys.stdout)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "ctrl_c"])
def test_a_run_stopped_as_its_table_begins_reports_its_files_as_not_checked(
        cli, files, tmp_path, sig):
    folder, _ = files
    reports = ["--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml"]
    env = _with_site_hook(tmp_path, SIGNAL_AT_THE_HEADER.format(sig=int(sig)))
    result = cli.run(folder / "good.blend", *reports, env=env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    rows = _report(tmp_path / "r.json")["files"]
    assert [(row["status"], row["error"]) for row in rows] == [
        ("error", "not checked: the run was interrupted")]
    assert ET.parse(tmp_path / "r.xml").getroot().get("errors") == "1"


def test_a_run_killed_outright_leaves_no_earlier_runs_reports(cli, files, tmp_path):
    """SIGKILL (the OOM killer, a scheduler out of patience) gives no chance to write the
    reports at the end: those of the run before must not stand for this one's."""
    folder, _ = files
    many = tmp_path / "many"
    many.mkdir()
    for i in range(40):
        shutil.copy(folder / "good.blend", many / f"s{i:02d}.blend")
    reports = ["--json", str(tmp_path / "r.json"), "--junit", str(tmp_path / "r.xml")]
    assert cli.run(many / "s00.blend", *reports).returncode == 0
    proc = subprocess.Popen([*cli.check, str(many), "--jobs", "1", *reports], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    for line in proc.stdout:
        if line.startswith("file "):  # the table's header: the run has begun
            os.killpg(proc.pid, signal.SIGKILL)
            break
    proc.stdout.read()
    assert proc.wait(timeout=TIMEOUT) == -signal.SIGKILL
    rows = _report(tmp_path / "r.json")["files"]
    assert [(row["path"], row["status"]) for row in rows] == [("(run unfinished)", "error")]
    assert ET.parse(tmp_path / "r.xml").getroot().get("errors") == "1"
    # Merge counts each unfinished run, as each refused one.
    merged = cli.run("merge", tmp_path / "r.json", tmp_path / "r.json", "--json",
                     tmp_path / "m.json")
    assert merged.returncode == 2


# A site hook that makes each checker process leave its pid in a folder and hang at start.
HANGING_WITH_PID = """\
import os, sys, time
if "--worker" in sys.argv:
    open(os.path.join({folder!r}, str(os.getpid())), "w").close()
    time.sleep(3600)
"""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (nobody reaps it in some containers) has ended
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux's parent-death signal")
def test_a_run_killed_outright_leaves_no_checker_process_behind(cli, files, tmp_path):
    """Killed outright, the checker cannot stop its processes: they die with it (Linux's
    parent-death signal), even those hanging before any of our code ran in them."""
    folder, _ = files
    pids = tmp_path / "pids"
    pids.mkdir()
    env = _with_site_hook(tmp_path, HANGING_WITH_PID.format(folder=str(pids)))
    proc = subprocess.Popen([*cli.check, str(folder / "good.blend"), str(folder / "empty.blend"),
                             "--jobs", "2"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    started = []
    try:
        deadline = time.monotonic() + TIMEOUT
        while len(started) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
            started = [int(name) for name in os.listdir(pids)]
        assert len(started) == 2, "the checker processes did not start"
        proc.kill()  # the checker alone, not its process group
        proc.wait(timeout=TIMEOUT)
        deadline = time.monotonic() + 30
        while any(map(_alive, started)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(map(_alive, started))
    finally:
        proc.kill()
        for pid in filter(_alive, started):
            os.kill(pid, signal.SIGKILL)


def test_help_and_usage_errors(cli):
    shown = cli.run("--help")
    assert shown.returncode == 0
    for flag in ("--recursive", "--collection", "--edge-mode", "--empty-mode", "--empty-axis",
                 "--proxy-sides", "--tolerance-scale", "--write-expectations", "--save-markers",
                 "--json", "--junit", "--jobs", "--isolate", "--timeout", "--shard", "merge"):
        assert flag in shown.stdout
    # Both forms in the usage (merge was named only at the end of the help), and a glob of
    # shard reports, which merges a missing shard away, is not what the help suggests.
    assert re.search(r"^usage: .* FILE \.\.\.\n +.* merge REPORT\.json \.\.\.", shown.stdout,
                     re.MULTILINE), shown.stdout
    assert "part-*.json --json" not in shown.stdout
    # The report formats are part of the help: their key names are a public interface.
    for key in ('"files"', '"path"', '"status"', '"error"', '"cones"', '"lines"', '"hits"',
                '"raycast_hits"', '"max_deviation"', '"tolerance"', '"grazing"', '"mismatches"',
                '"summary"', '"passed"', '"failed"', '"errors"', "one per failing cone"):
        assert key in shown.stdout, key
    # One hanging file must not stall a run forever: --timeout has a default, and says so.
    assert "cannot stall the run (default 600;" in " ".join(shown.stdout.split())
    assert cli.run().returncode == 2
    assert cli.run("x.blend", "--shard", "3/2").returncode == 2
    # Refused before any file is checked, with the reason (not one error row per file, nor a
    # traceback from printing an infinite tolerance).
    for flags, reason in ((["--proxy-sides", "2"], "--proxy-sides: must be >= 3"),
                          (["--proxy-sides", "99999999999"], "--proxy-sides: must be <= 100000"),
                          (["--tolerance-scale", "inf"], "--tolerance-scale: must be finite"),
                          (["--collection", ""], "--collection: must not be empty")):
        refused = cli.run("x.blend", *flags)
        assert refused.returncode == 2 and reason in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr and "x.blend" not in refused.stdout


BIG_CONE = """\
import sys, bpy
out = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_cone_add(radius1=1e5, depth=2e5)
mesh = bpy.data.meshes.new("Beam")
mesh.from_pydata([(-3e5, 0, 0), (3e5, 0, 0)], [(0, 1)], [])
bpy.context.scene.collection.objects.link(bpy.data.objects.new("Beam", mesh))
bpy.ops.wm.save_as_mainfile(filepath=out)
"""


def test_a_tolerance_scale_too_large_for_any_tolerance_is_refused(cli, tmp_path):
    # A finite scale near the float limit made a large scene's tolerances infinite: the JSON
    # held the string "inf" (which merge refuses), and printing the row ended the run in a
    # traceback, the files not yet checked lost.
    script, scene = tmp_path / "big_cone.py", tmp_path / "big_cone.blend"
    script.write_text(BIG_CONE)
    built = cli.run_script(str(script), *([] if cli.script_sep else ["--"]), str(scene))
    assert built.returncode == 0, built.stdout + built.stderr
    refused = cli.run(scene, "--tolerance-scale", "1e308", "--json", tmp_path / "r.json")
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "--tolerance-scale: must be <= 1000000" in refused.stderr, refused.stderr
    assert "Traceback" not in refused.stderr
    assert _report(tmp_path / "r.json")["files"][0]["path"] == "(run refused)"
    # The largest scale taken still gives this scene a tolerance, a number.
    loosest = cli.run(scene, "--tolerance-scale", "1000000", "--json", tmp_path / "r.json")
    assert loosest.returncode == 0, loosest.stdout + loosest.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert row["hits"] == 2 and isinstance(row["tolerance"], float), row


# A failure in the raycast (out of memory with 10^11 proxy sides, which --proxy-sides now
# refuses; here a proxy of 256.5 sides, which only the API still takes) left its error row with
# hits 0, raycast hits 0 and grazing 0, read as measured.
FAILING_RAYCAST = """
import json, os, sys
sys.path.insert(0, os.getcwd())
from addon.check import check_file
options = {"collection": None, "edge_mode": "SEGMENT", "empty_mode": "RAY", "empty_axis": "Z",
           "tolerance_scale": 1.0, "marker_type": "EMPTY"}
rows = [check_file("sample_scenes/stage.blend", {**options, "proxy_sides": sides})
        for sides in (256, 256.5)]
print("ROWS" + json.dumps(rows))
sys.stdout.flush()
os._exit(0)
"""


def test_a_check_that_fails_midway_reports_null_for_what_it_did_not_measure(cli, tmp_path):
    script = tmp_path / "failing_raycast.py"
    script.write_text(FAILING_RAYCAST)
    done = cli.run_script(str(script))
    rows = json.loads(done.stdout.split("ROWS", 1)[1].splitlines()[0])
    good, failed = rows
    assert good["status"] == "pass" and good["hits"] > 0 and good["raycast_hits"] > 0
    assert failed["status"] == "error" and "checker failed" in failed["error"], failed
    # Counted and solved before the raycast failed: those numbers stand.
    assert (failed["cones"], failed["lines"], failed["hits"]) == (
        good["cones"], good["lines"], good["hits"])
    assert failed["raycast_hits"] is None and failed["grazing"] is None
    assert failed["max_deviation"] is None and failed["tolerance"] is None


def test_a_number_option_given_no_number_says_which_number_it_wants(cli):
    # Not "invalid parse value" (argparse names the parsing function).
    for flag, value, kind in (("--jobs", "abc", "int"), ("--proxy-sides", "2.5", "int"),
                              ("--tolerance-scale", "x", "float"), ("--timeout", "", "float")):
        refused = cli.run("x.blend", flag, value)
        assert refused.returncode == 2
        assert f"argument {flag}: invalid {kind} value: {value!r}" in refused.stderr, (
            refused.stderr)


def test_a_crash_on_one_file_costs_only_that_file(tmp_path):
    """Blender 3.4 segfaults reading a mesh written by Blender 4.x: a real crash to survive."""
    blender = _invocation("blender")
    modern = _invocation("python")
    made = modern.run_script(MAKE_FILES, str(tmp_path / "modern"), str(tmp_path / "c"))
    assert made.returncode == 0
    version = subprocess.run([blender.check[0], "--version"], capture_output=True, text=True,
                             timeout=60).stdout
    if not version.startswith("Blender 3."):
        pytest.skip(f"this Blender reads 4.x files ({version.splitlines()[0]})")
    old = tmp_path / "old"
    assert blender.run_script(MAKE_FILES, str(old), str(tmp_path / "c")).returncode == 0
    shutil.copy(tmp_path / "modern" / "good.blend", old / "crash.blend")
    result = blender.run(old / "crash.blend", old / "good.blend", old / "hostile.blend",
                         "--jobs", "1", "--json", tmp_path / "r.json")
    assert result.returncode == 2
    rows = _rows(_report(tmp_path / "r.json"))
    error = rows["crash.blend"]["error"]
    import bpy  # the "python" invocation above made sure this process has it

    if bpy.app.version >= (5, 0, 0):
        # 5.0 changed the file header: 3.4 refuses the file instead of crashing on it (the
        # crash itself is proven where the tests run under bpy 4.x).
        assert "not a blend file" in error
    else:
        assert "SIGSEGV" in error
    # Either alone would send the user looking for a broken file.
    assert error.endswith(f"; it was written by Blender {bpy.app.version[0]}."
                          f"{bpy.app.version[1]}, newer than this Blender "
                          f"{version.split()[1]}"), error
    assert rows["good.blend"]["status"] == rows["hostile.blend"]["status"] == "pass"


# Writes FILE's scene uncompressed to OUT and zstd-compressed to OUT_ZSTD, and prints the
# version of the Blender that did.
RESAVE = """\
import sys, bpy
path, out, out_zstd = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
bpy.ops.wm.save_as_mainfile(filepath=out, compress=False, copy=True)
bpy.ops.wm.save_as_mainfile(filepath=out_zstd, compress=True, copy=True)
print("version", *bpy.app.version)
"""


def test_a_file_from_a_newer_blender_says_which_blender_wrote_it(cli, files, tmp_path):
    """good.blend with its header saying a newer Blender wrote it (plain and gzip-compressed:
    Blender reads both) is checked, with a note; a newer file that Blender cannot read is an
    error naming the Blender that wrote it; a zstd-compressed file's writer is read too."""
    from addon import check

    folder, _ = files
    script = tmp_path / "resave.py"
    script.write_text(RESAVE)
    plain, compressed = tmp_path / "plain.blend", tmp_path / "zstd.blend"
    made = cli.run_script(str(script), *([] if cli.script_sep else ["--"]),
                          str(folder / "good.blend"), str(plain), str(compressed))
    version = next(line.split()[1:] for line in made.stdout.splitlines()
                   if line.startswith("version "))
    major_minor = (int(version[0]), int(version[1]))
    if major_minor >= (4, 5):
        # Its header in a small first frame, as is; 3.4 to 4.2 compress it with the rest.
        assert check._written_by(str(compressed)) == major_minor
    data = plain.read_bytes()
    found = check.BLEND_HEADER.match(data)
    digits = 1 if found[1] else 2
    future = data[:found.start(digits)] + b"9" * len(found[digits]) + data[found.end(digits):]
    (tmp_path / "future.blend").write_bytes(future)
    (tmp_path / "future_gzip.blend").write_bytes(gzip.compress(future))
    (tmp_path / "unreadable.blend").write_bytes(b"BLENDER17-01v9900" + bytes(256))
    result = cli.run(tmp_path / "future.blend", tmp_path / "future_gzip.blend",
                     tmp_path / "unreadable.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    rows = _rows(_report(tmp_path / "r.json"))
    this = "newer than this Blender " + ".".join(version)
    written = "9.99" if found[1] else "99.99"  # v999, or 5.0's v9999
    for name in ("future.blend", "future_gzip.blend"):
        assert rows[name]["status"] == "pass" and rows[name]["hits"] == 8, rows[name]
        assert f"{name}  " in result.stdout  # its row, and its note:
    assert result.stdout.count(f"pass (written by Blender {written}, {this})") == 2, (
        result.stdout)
    assert rows["unreadable.blend"]["error"].endswith(
        f"; it was written by Blender 99.0, {this}"), rows["unreadable.blend"]


def test_the_writer_of_a_zstd_file_is_read_whatever_its_first_block_holds(cli, files, tmp_path):
    """A zstd file whose first block codes its literals (Huffman: a file from 3.4 saved
    compressed by 4.5, or any one-frame zstd file) read as written by nobody: a newer one was
    checked without the note, and a crash of 3.4 on one went without its cause."""
    zstandard = pytest.importorskip("zstandard", reason="no zstandard here to write the file")
    from addon import check

    probe = tmp_path / "probe.py"
    probe.write_text("import importlib.util\n"
                     "print('zstandard:', importlib.util.find_spec('zstandard') is not None)\n")
    if "zstandard: True" not in cli.run_script(str(probe)).stdout:
        pytest.skip("the checker reads such a header through zstandard, which the bpy wheels "
                    "require, and this Blender's Python has none (Debian's Blender 3.4)")
    folder, _ = files
    script, plain = tmp_path / "resave.py", tmp_path / "plain.blend"
    script.write_text(RESAVE)  # uncompressed (5.0 compresses by default)
    made = cli.run_script(str(script), *([] if cli.script_sep else ["--"]),
                          str(folder / "good.blend"), str(plain), str(tmp_path / "zstd.blend"))
    assert made.returncode == 0, made.stdout + made.stderr
    data = plain.read_bytes()
    found = check.BLEND_HEADER.match(data)
    digits = 1 if found[1] else 2
    future = data[:found.start(digits)] + b"9" * len(found[digits]) + data[found.end(digits):]
    (tmp_path / "future_zstd.blend").write_bytes(zstandard.compress(future))
    result = cli.run(tmp_path / "future_zstd.blend", "--json", tmp_path / "r.json")
    written = "9.99" if found[1] else "99.99"
    assert f"written by Blender {written}, newer than this Blender" in result.stdout, (
        result.stdout + result.stderr)


def test_timeout_has_a_default():
    from addon.check import build_parser

    assert build_parser().parse_args(["x.blend"]).timeout == 600


EDIT_MODE_SAVER = """\
import os, sys, bpy
source, target = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
bpy.ops.wm.open_mainfile(filepath=source, load_ui=False, use_scripts=False)
lines = bpy.data.objects["Lines"]
for obj in bpy.context.view_layer.objects:
    obj.select_set(False)
bpy.context.view_layer.objects.active = lines
lines.select_set(True)
bpy.ops.object.mode_set(mode="EDIT")
bpy.ops.mesh.select_all(action="DESELECT")
bpy.ops.wm.save_as_mainfile(filepath=target)
print("SAVED IN", bpy.context.mode)
sys.stdout.flush()
os._exit(0)
"""


def test_a_file_saved_in_edit_mode_is_checked_with_all_its_edges(cli, files, tmp_path):
    """Such a file reopens in edit mode; the line reader would then see only the selected
    edges of the edited mesh (here none of them)."""
    folder, _ = files
    saver = tmp_path / "save_in_edit_mode.py"
    saver.write_text(EDIT_MODE_SAVER)
    edited = tmp_path / "edited.blend"
    saved = cli.run_script(str(saver), str(folder / "good.blend"), str(edited))
    assert "SAVED IN EDIT_MESH" in saved.stdout, saved.stdout + saved.stderr
    result = cli.run(edited, "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert (row["status"], row["lines"], row["hits"], row["raycast_hits"]) == ("pass", 5, 8, 8)


EXPECTATION_SETTER = """\
import os, sys, bpy
source, target = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
bpy.ops.wm.open_mainfile(filepath=source, load_ui=False, use_scripts=False)
if target.endswith("group.blend"):
    bpy.context.scene["cone_hits_expected"] = {"Cone": 6, "Spot": 2}  # a dict, not JSON text
elif target.endswith("deep.blend"):  # too deep for json.loads
    bpy.context.scene["cone_hits_expected"] = "[" * 100000
elif target.endswith("twice.blend"):  # the right count last: taking it would pass
    bpy.context.scene["cone_hits_expected"] = '{"Cone": 5, "Spot": 2, "Cone": 6}'
else:
    bpy.context.scene["cone_hits_expected"] = '{"Cone": "six"}'
bpy.ops.wm.save_as_mainfile(filepath=target)
sys.stdout.flush()
os._exit(0)
"""


def test_write_expectations_repairs_an_unreadable_stored_expectation(cli, files, tmp_path):
    """The row is still an error (what is stored is broken), but the copy is written: it is
    how the expectation gets repaired. The markers copy keeps what the scene held."""
    folder, _ = files
    setter = tmp_path / "set_expectation.py"
    setter.write_text(EXPECTATION_SETTER)
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for name in ("deep.blend", "group.blend", "text.blend"):
        made = cli.run_script(str(setter), str(folder / "good.blend"), str(scenes / name))
        assert made.returncode == 0, made.stdout + made.stderr
    result = cli.run(scenes, "--write-expectations", "--output-dir", tmp_path / "fixed",
                     "--save-markers", tmp_path / "markers", "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    rows = _report(tmp_path / "r.json")["files"]
    assert [row["status"] for row in rows] == ["error"] * 3
    assert all("is not a JSON" in row["error"] for row in rows), rows
    fixed = cli.run(tmp_path / "fixed", "--json", tmp_path / "fixed.json")
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert _report(tmp_path / "fixed.json")["summary"]["passed"] == 3
    assert cli.run(tmp_path / "markers", "--json", tmp_path / "markers.json").returncode == 2
    assert [row["status"] for row in _report(tmp_path / "markers.json")["files"]] == [
        "error"] * 3


def test_a_cone_named_twice_in_the_stored_expectation_is_an_error_that_can_be_repaired(
        cli, files, tmp_path):
    folder, _ = files
    setter = tmp_path / "set_expectation.py"
    setter.write_text(EXPECTATION_SETTER)
    twice = tmp_path / "scenes" / "twice.blend"
    twice.parent.mkdir()
    made = cli.run_script(str(setter), str(folder / "good.blend"), str(twice))
    assert made.returncode == 0, made.stdout + made.stderr
    result = cli.run(twice, "--write-expectations", "--output-dir", tmp_path / "fixed",
                     "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert row["status"] == "error"
    assert row["error"] == "scene['cone_hits_expected'] gives the cone 'Cone' twice (5 and 6)"
    fixed = cli.run(tmp_path / "fixed", "--json", tmp_path / "fixed.json")
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr


def test_odd_file_names_are_reported_and_printed_without_an_error(cli, files, tmp_path):
    """A name that is not UTF-8 (byte 0xff) and one with an escape character, printed to a
    strict UTF-8 stdout: every output shows them, escaped, and nothing is lost."""
    folder, _ = files
    odd = tmp_path / "odd"
    odd.mkdir()
    bad_bytes = os.fsdecode(b"bad\xffname.blend")
    escape = "esc\x1b[31mred.blend"
    for name in (bad_bytes, escape):
        shutil.copy(folder / "good.blend", odd / name)
    env = dict(os.environ, PYTHONIOENCODING="utf-8:strict")
    result = cli.run(odd, "--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml", env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    rows = _rows(_report(tmp_path / "r.json"))
    assert set(rows) == {"bad\\xffname.blend", escape}
    assert all(row["status"] == "pass" and row["hits"] == 8 for row in rows.values()), rows
    assert "bad\\xffname.blend" in result.stdout and "esc\\x1b[31mred.blend" in result.stdout
    assert "\x1b" not in result.stdout
    names = {os.path.basename(c.get("name"))
             for c in ET.parse(tmp_path / "r.xml").getroot().iter("testcase")}
    assert names == {"bad\\xffname.blend", "esc\\x1b[31mred.blend"}


def test_names_that_differ_only_by_characters_xml_cannot_hold_stay_apart_in_every_report(
        cli, files, tmp_path):
    """XML 1.0 cannot hold most control characters, even escaped: in the JUnit XML they are
    spelled out as the table spells them (\\x01), so that "a\x01.blend", "a\x02.blend" and
    "a.blend" are three test cases, not one name thrice; the JSON holds the names exactly."""
    folder, _ = files
    odd = tmp_path / "odd"
    odd.mkdir()
    names = ["a\x01.blend", "a\x02.blend", "a.blend", "b\x7f.blend", "b.blend"]
    for name in names:
        shutil.copy(folder / "good.blend", odd / name)
    result = cli.run(odd, "--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml")
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(_rows(_report(tmp_path / "r.json"))) == sorted(names)
    spelled = ["a\\x01.blend", "a\\x02.blend", "a.blend", "b\\x7f.blend", "b.blend"]
    cases = ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
    assert sorted(os.path.basename(c.get("name")) for c in cases) == sorted(spelled)
    table = [line.split()[0] for line in result.stdout.splitlines() if ".blend " in line]
    assert sorted(os.path.basename(path) for path in table) == sorted(spelled), result.stdout


def test_progress_prints_odd_file_names_escaped_one_line_each(cli, files, tmp_path):
    folder, _ = files
    names = ["esc\x1b[31mred.blend", "new\nline.blend", "a.blend", "b.blend", "c.blend"]
    for name in names:
        shutil.copy(folder / "good.blend", tmp_path / name)
    result = cli.run(tmp_path, "--jobs", "1")
    assert result.returncode == 0, result.stdout + result.stderr
    progress = [line for line in result.stderr.splitlines() if line.startswith("[")]
    assert len(progress) == len(names), result.stderr
    assert "\x1b" not in result.stderr
    assert any("esc\\x1b[31mred.blend: pass" in line for line in progress), progress
    assert any("new\\nline.blend: pass" in line for line in progress), progress


def test_line_separators_and_bidi_controls_in_names_are_spelled_out(cli, files, tmp_path):
    # U+2028 ends a line for splitlines() and log viewers; U+202E shows the rest of the row,
    # its status too, right to left.
    folder, _ = files
    names = ["line\u2028sep.blend", "para\u2029sep.blend", "rlo\u202eeulb.blend",
             "isolate\u2067x.blend", "b.blend"]
    for name in names:
        shutil.copy(folder / "good.blend", tmp_path / name)
    result = cli.run(tmp_path, "--jobs", "1", "--json", tmp_path / "r.json", "--junit",
                     tmp_path / "r.xml")
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(_rows(_report(tmp_path / "r.json"))) == sorted(names)  # the JSON as they are
    spelled = ["line\\u2028sep.blend", "para\\u2029sep.blend", "rlo\\u202eeulb.blend",
               "isolate\\u2067x.blend", "b.blend"]
    table = [line.split()[0] for line in result.stdout.splitlines() if ".blend " in line]
    assert sorted(os.path.basename(path) for path in table) == sorted(spelled), result.stdout
    progress = [line for line in result.stderr.splitlines() if line.startswith("[")]
    assert len(progress) == len(names), result.stderr
    cases = ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
    assert sorted(os.path.basename(c.get("name")) for c in cases) == sorted(spelled)


def test_the_table_aligns_names_of_wide_and_combining_characters(cli, files, tmp_path):
    import unicodedata

    folder, _ = files
    # Japanese takes two terminal columns a character, a combining accent (as macOS writes
    # names) none.
    for name in ("日本語のシーン.blend", "cafe\u0301.blend", "plain_longer_name.blend"):
        shutil.copy(folder / "good.blend", tmp_path / name)
    result = cli.run(tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr

    def columns(text):
        return sum(2 if unicodedata.east_asian_width(c) == "W" else
                   0 if unicodedata.combining(c) else 1 for c in text)

    rows = [line for line in result.stdout.splitlines() if ".blend " in line]
    assert len(rows) == 3, result.stdout
    # Where the cones column ends, in columns: the same on every row, and on the header's.
    ends = {columns(line[:line.index(" 2 ") + 2]) for line in rows}
    header = next(line for line in result.stdout.splitlines() if line.startswith("file "))
    assert ends == {columns(header[:header.index("cones") + 5])}, result.stdout


def test_a_folder_that_cannot_be_listed_is_an_error_row(tmp_path, monkeypatch):
    from addon import check

    (tmp_path / "locked").mkdir()
    (tmp_path / "locked" / "scene.blend").write_bytes(b"")
    (tmp_path / "open.blend").write_bytes(b"")
    scandir = os.scandir

    def refusing(path="."):
        if os.path.basename(os.fspath(path)) == "locked":
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return scandir(path)

    # Root may list any folder, so the refusal is made up rather than set with chmod.
    monkeypatch.setattr(os, "scandir", refusing)
    files, errors = check._expand([str(tmp_path)], recursive=True)
    assert files == [str(tmp_path / "open.blend")]
    assert [(row["path"], row["error"]) for row in errors] == [
        (str(tmp_path / "locked"), "folder cannot be read (Permission denied)")]


def test_a_recursive_listing_stats_each_folder_and_file_once(tmp_path, monkeypatch):
    # On a network share each stat is a round trip: each folder's path resolved component by
    # component (realpath), twice, made a deep tree's listing several times slower.
    from addon import check

    deep = tmp_path.joinpath(*"abcdefgh")
    deep.mkdir(parents=True)
    (deep / "x.blend").write_bytes(b"")
    stats = []

    def counting(real):
        def call(path, *args, **kwargs):
            stats.append(path)
            return real(path, *args, **kwargs)
        return call

    for name in ("stat", "lstat"):
        monkeypatch.setattr(os, name, counting(getattr(os, name)))
    files, errors = check._expand([str(tmp_path)], recursive=True)
    assert files == [str(deep / "x.blend")] and errors == []
    # Once each: the argument (a folder?), the folders (tmp_path and its 8), the file.
    assert len(stats) <= 1 + 9 + 1, stats


def test_the_reports_are_written_even_when_printing_fails(tmp_path, monkeypatch):
    from addon import check, report

    def broken_row(self, row):
        raise OSError("stdout is gone")

    monkeypatch.setattr(report.Table, "row", broken_row)
    missing = str(tmp_path / "missing.blend")
    assert check.main([missing, "--json", str(tmp_path / "r.json"), "--junit",
                       str(tmp_path / "r.xml")]) == 2
    rows = _report(tmp_path / "r.json")["files"]
    assert [(row["path"], row["error"]) for row in rows] == [(missing, "no such file or folder")]
    ET.parse(tmp_path / "r.xml")


def _header_then_close(process):
    """Reads process's stdout up to the table's header (a Blender binary's banner comes first),
    then closes it, as `| head` does; returns the header ("" if it never came)."""
    line = process.stdout.readline()
    while line and not line.startswith("file "):
        line = process.stdout.readline()
    process.stdout.close()
    return line


def test_a_reader_that_stops_early_costs_neither_the_check_nor_the_reports(cli, files, tmp_path):
    # `... | head -1`: the table's header is read, then the pipe is closed; every row is
    # printed after that (the first one needs a checker process), into a closed pipe.
    folder, _ = files
    paths = [folder / name for name in ("good.blend", "empty.blend", "failing.blend")]
    process = subprocess.Popen([*cli.check, *map(str, paths), "--json", str(tmp_path / "r.json")],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    line = _header_then_close(process)
    stderr = process.communicate(timeout=TIMEOUT)[1]
    assert line.startswith("file ")
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr
    report = _report(tmp_path / "r.json")
    assert report["summary"] == {"files": 3, "passed": 2, "failed": 1, "errors": 0}
    assert process.returncode == 1, stderr  # the failing file's exit code, not a crash's


def test_a_reader_of_stdout_and_stderr_that_stops_early_costs_nothing(cli, files, tmp_path):
    # `... 2>&1 | head -1`: from PROGRESS_FROM files on, progress lines go to stderr, the same
    # closed pipe; each file must still be checked and reported.
    folder, _ = files
    for i in range(5):
        shutil.copy(folder / "good.blend", tmp_path / f"good{i}.blend")
    process = subprocess.Popen([*cli.check, *sorted(map(str, tmp_path.glob("*.blend"))),
                                "--jobs", "1", "--json", str(tmp_path / "r.json")],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    line = _header_then_close(process)
    process.wait(timeout=TIMEOUT)
    assert line.startswith("file ")
    report = _report(tmp_path / "r.json")
    assert report["summary"] == {"files": 5, "passed": 5, "failed": 0, "errors": 0}, report
    assert process.returncode == 0


def test_a_closed_stderr_costs_nothing(cli, files, tmp_path):
    # `2>&-`: Python then has no sys.stderr at all; progress goes there from PROGRESS_FROM files.
    folder, _ = files
    for i in range(5):
        shutil.copy(folder / "good.blend", tmp_path / f"good{i}.blend")
    result = subprocess.run([*cli.check, str(tmp_path), "--jobs", "1", "--json",
                             str(tmp_path / "r.json")], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, timeout=TIMEOUT, preexec_fn=lambda: os.close(2))
    report = _report(tmp_path / "r.json")
    assert report["summary"] == {"files": 5, "passed": 5, "failed": 0, "errors": 0}, report
    assert result.returncode == 0 and "Traceback" not in result.stdout, result.stdout


def test_a_run_with_stdin_stdout_and_stderr_all_closed_checks_its_files(cli, files, tmp_path):
    # `<&- >&- 2>&-` (a daemon's job): the pipe a checker process sends its rows on took
    # descriptor 2, which the process's own stderr then replaced, and the run waited for ever.
    folder, _ = files
    proc = subprocess.Popen(
        [*cli.check, folder / "good.blend", folder / "failing.blend", "--timeout", "1",
         "--json", tmp_path / "r.json"], cwd=ROOT, start_new_session=True,
        preexec_fn=lambda: [os.close(fd) for fd in (0, 1, 2)])
    try:
        code = proc.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise
    rows = _rows(_report(tmp_path / "r.json"))
    assert (rows["good.blend"]["status"], rows["failing.blend"]["status"]) == ("pass", "fail"), (
        rows)
    assert code == 1


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_output_onto_a_full_disk_costs_neither_the_check_nor_the_reports(cli, files, tmp_path):
    folder, _ = files
    for i in range(5):
        shutil.copy(folder / "good.blend", tmp_path / f"good{i}.blend")
    for stdout, stderr in ((subprocess.DEVNULL, "full"), ("full", subprocess.DEVNULL)):
        with open("/dev/full", "w") as full:
            result = subprocess.run(
                [*cli.check, str(tmp_path), "--jobs", "1", "--json", str(tmp_path / "r.json")],
                cwd=ROOT, timeout=TIMEOUT, stdout=full if stdout == "full" else stdout,
                stderr=full if stderr == "full" else stderr)
        report = _report(tmp_path / "r.json")
        assert report["summary"] == {"files": 5, "passed": 5, "failed": 0, "errors": 0}, report
        assert result.returncode == 0


def test_checker_processes_start_when_the_package_has_another_name(cli, files, tmp_path):
    """Installed as vendor.cone_hits on an import path set up at run time, not as addon."""
    if cli.name != "python":
        pytest.skip("the Blender binary runs the checker as a file already")
    folder, _ = files
    shutil.copytree(os.path.join(ROOT, "addon"), tmp_path / "vendor" / "cone_hits",
                    ignore=shutil.ignore_patterns("__pycache__"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = ("import sys\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "from vendor.cone_hits.check import main\n"
            f"sys.exit(main([{str(folder / 'good.blend')!r}, '--json', 'r.json']))\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert _report(elsewhere / "r.json")["files"][0]["hits"] == 8


def test_objects_disabled_in_viewports_are_left_out_in_every_blender(cli, tricky, tmp_path):
    """Not evaluated, they have no trustworthy matrix_world (4.x loads the identity, 3.4 the
    saved one): the disabled pointer and the empty of the disabled collection are neither
    lines nor cones, and the eye-hidden "Lines" is still checked."""
    result = cli.run(tricky / "disabled.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert (row["status"], row["cones"], row["lines"], row["hits"]) == ("pass", 2, 4, 6)
    assert "skipped 2 objects disabled in viewports" in result.stdout


def test_disabled_objects_that_others_depend_on_are_left_out_too(cli, tricky, tmp_path):
    """A disabled parent, constraint target or Boolean cutter is evaluated (the objects that
    depend on it need it), but it is no more part of the scene than any disabled object."""
    result = cli.run(tricky / "depended_on.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    # The 12 edges of "Block", which its Boolean leaves a cube, are lines; the cutter is not.
    assert (row["status"], row["cones"], row["lines"], row["hits"]) == ("pass", 2, 17, 8)
    assert "skipped 3 objects disabled in viewports" in result.stdout


def test_a_failing_file_keeps_its_note(cli, tricky, tmp_path):
    """What was left out may be why a file fails: the note is shown beside the FAIL too."""
    result = cli.run(tricky / "disabled.blend", "--tolerance-scale", "1e-6", "--junit",
                     tmp_path / "r.xml")
    assert result.returncode == 1, result.stdout + result.stderr
    row = next(line for line in result.stdout.splitlines() if "disabled.blend" in line)
    assert "FAIL: " in row and row.endswith("(skipped 2 objects disabled in viewports)"), row
    case = next(c for c in ET.parse(tmp_path / "r.xml").iter("testcase")
                if c.get("classname") == "cone_hits.check")
    assert case.find("failure") is not None
    assert case.find("system-out").text == "skipped 2 objects disabled in viewports"


def test_a_missing_linked_library_is_an_error_naming_it(cli, files, tricky, tmp_path):
    folder, _ = files
    result = cli.run(tricky / "missing_library.blend", folder / "good.blend", "--json",
                     tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    rows = _rows(_report(tmp_path / "r.json"))
    assert rows["good.blend"]["status"] == "pass"
    error = rows["missing_library.blend"]["error"]
    assert error.startswith("linked library not found: //gone/props.blend ("), error
    assert os.path.normpath(tricky / "gone" / "props.blend") in error


def test_nested_libraries_are_found_where_blender_looks_and_a_missing_one_is_named(
        cli, tricky, tmp_path):
    """Blender keeps a nested library's path relative to the main file, not to the library
    that links it: resolved against that one's folder (nest/nest/inner/...) it was missing."""
    result = cli.run(tricky / "nested.blend", tricky / "nested_missing.blend", "--json",
                     tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    rows = _rows(_report(tmp_path / "r.json"))
    assert (rows["nested.blend"]["status"], rows["nested.blend"]["hits"]) == ("pass", 2)
    gone = os.path.normpath(tricky / "nest" / "inner" / "gone.blend")
    assert rows["nested_missing.blend"]["error"] == (
        f"linked library not found: //nest/inner/gone.blend ({gone})")


def test_a_linked_object_its_library_no_longer_holds_is_an_error(cli, tricky, tmp_path):
    """Blender 3.4 has no ID.is_missing and puts in a placeholder empty without a word: it
    must not become a line (a ray from the origin: a hit on each cone) in any Blender."""
    result = cli.run(tricky / "object_gone.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    assert _report(tmp_path / "r.json")["files"][0]["error"] == (
        "linked objects missing from their libraries: Prop [props.blend]")


def test_a_linked_object_named_like_a_local_one_is_raycast_and_counted_as_itself(
        cli, tricky, tmp_path):
    """The expectations name the linked cone "Cone [asset_lib.blend]" (Object.name_full)."""
    result = cli.run(tricky / "name_clash.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert (row["status"], row["cones"], row["hits"], row["raycast_hits"]) == ("pass", 2, 4, 4)
    # Both cones are held to their own meshes: the 64-gon of radius 2, the 32-gon of radius 1.
    failing = cli.run(tricky / "name_clash.blend", "--tolerance-scale", "1e-6", "--json",
                      tmp_path / "tight.json")
    assert failing.returncode == 1
    raycast = [m for m in _report(tmp_path / "tight.json")["files"][0]["mismatches"]
               if m["check"] == "raycast"]
    assert sorted((m["cone"], m["sides"]) for m in raycast) == [
        ("Cone", 32), ("Cone [asset_lib.blend]", 64)]


def test_collection_picks_a_linked_collection_by_its_full_name(cli, tricky, tmp_path):
    """A local "Set" and a linked "Set [set.blend]": the full name picks the linked one, the
    plain name is ambiguous (an error naming both), not silently the local one."""
    linked = cli.run(tricky / "linked_set.blend", "--collection", "Set [set.blend]", "--json",
                     tmp_path / "linked.json")
    assert linked.returncode == 0, linked.stdout + linked.stderr
    row = _report(tmp_path / "linked.json")["files"][0]
    assert (row["status"], row["lines"], row["hits"]) == ("pass", 1, 2)
    plain = cli.run(tricky / "linked_set.blend", "--collection", "Set", "--json",
                    tmp_path / "plain.json")
    assert plain.returncode == 2, plain.stdout + plain.stderr
    assert _report(tmp_path / "plain.json")["files"][0]["error"] == (
        "collection name 'Set' is ambiguous: give one of 'Set', 'Set [set.blend]'")


def test_an_expected_cone_that_is_none_fails_saying_why(cli, tricky, tmp_path):
    result = cli.run(tricky / "unseen_cones.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 1, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    why = {m["cone"]: m["message"].removeprefix(
        f"cone {m['cone']!r} is expected ({m['expected']} hits) but is not a cone in the scene ")
        for m in row["mismatches"]}
    assert why == {
        "Smooth": "(vertices are not on one or two rings around an axis)",
        "Off": "(disabled in viewports)",
        "Shelved": "(not in the view layer: in an excluded collection or not in this scene)",
        "Flood": "(not an acute cone (spot size 180°))",
        "Gone": "(no object has that name)",
    }
    assert "but is not a cone in the scene (disabled in viewports)" in result.stdout


def test_collection_instances_are_not_lines_and_are_noted(cli, tricky, tmp_path):
    result = cli.run(tricky / "instanced.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    assert (row["cones"], row["lines"], row["hits"]) == (2, 5, 8)
    assert "skipped 1 collection instances (not expanded)" in result.stdout


def test_objects_that_particles_nodes_or_vertex_instancing_place_are_said_to_be_unchecked(
        cli, tricky, tmp_path):
    """Like a collection instance's, the cones they place are not checked (the operator does
    not read them either): the row says so, rather than passing on fewer cones unsaid."""
    result = cli.run(tricky / "instancers.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    # Cone, Spot, VertCone; Lines (4), Pointer, the planes of Emitter and Verts (4 each).
    assert (row["cones"], row["lines"], row["hits"]) == (3, 13, 8)
    assert ("pass (not checked: 18 instanced objects (made by Emitter, Nodes, Verts; "
            "instances are not expanded))") in result.stdout


def test_a_collection_instance_outside_the_collection_checked_is_still_noted(cli, tricky,
                                                                             tmp_path):
    # The cones come from the whole scene, the instance's cone too, were it read.
    result = cli.run(tricky / "instanced.blend", "--collection", "Beams")
    assert "(not checked: 1 instanced object (made by RigInstance; instances are not " \
        "expanded))" in result.stdout, result.stdout + result.stderr


def test_curves_and_texts_are_said_to_be_no_lines_and_place_no_instances(cli, tricky, tmp_path):
    """A beam drawn as a curve is no line source: the row says it was left out, rather than
    passing on fewer lines unsaid (a camera, which nobody means as a line, goes unmentioned).
    The meshes of a bevelled curve and a text, and points a node tree outputs beside its mesh,
    are listed by the depsgraph as instances of their own object: they were noted as
    instanced objects left unchecked."""
    result = cli.run(tricky / "drawn.blend", "--json", tmp_path / "r.json")
    assert result.returncode == 0, result.stdout + result.stderr
    row = _report(tmp_path / "r.json")["files"][0]
    good = cli.run(tricky / "two_scenes.blend", "--json", tmp_path / "good.json")
    assert good.returncode == 0, good.stdout + good.stderr
    good_row = _report(tmp_path / "good.json")["files"][0]
    # Dots' 4 edges miss; its points, the curve's and the text's meshes are no instances.
    assert (row["cones"], row["lines"], row["hits"]) == (
        good_row["cones"], good_row["lines"] + 4, good_row["hits"])
    assert ("pass (skipped 1 curve objects (not meshes or empties); skipped 1 text objects "
            "(not meshes or empties))") in result.stdout
    assert "camera" not in result.stdout


def test_a_file_with_several_scenes_names_the_one_checked(cli, tricky):
    result = cli.run(tricky / "two_scenes.blend")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "pass (checked only the active scene 'Layout' of 2)" in result.stdout


def test_objects_of_a_background_set_are_named_as_not_checked(cli, tricky):
    # The viewport shows the set's beam crossing the cone; the pass said nothing of it.
    result = cli.run(tricky / "background_set.blend")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "not checked: 1 object of the background set 'Env'" in result.stdout, result.stdout


def test_no_lines_in_a_collection_out_of_the_view_layer_says_so(cli, tricky):
    # "no lines in the scene" sent the user looking for lines that are there, in a collection
    # the view layer checked excludes.
    result = cli.run(tricky / "two_layers.blend", "--collection", "Beams")
    assert ("nothing to check: no lines in collection 'Beams' (its objects are not in view "
            "layer 'Lookdev': excluded or disabled in viewports)") in result.stdout
    result = cli.run(tricky / "two_scenes.blend", "--collection", "Scene Collection")
    assert "nothing to check" not in result.stdout


def test_a_file_is_checked_in_the_view_layer_it_was_saved_in_and_says_which(cli, tricky,
                                                                           tmp_path):
    # Opened without its UI, a file took the view layer named like the one of the file opened
    # before it in the process (first the startup's "ViewLayer"), and which one was not said.
    shutil.copy(tricky / "two_scenes.blend", tmp_path / "a.blend")
    shutil.copy(tricky / "two_layers.blend", tmp_path / "b.blend")
    for files in ([tricky / "two_layers.blend"], [tmp_path / "a.blend", tmp_path / "b.blend"]):
        result = cli.run(*files, "--jobs", "1")
        assert result.returncode == 0, result.stdout + result.stderr
        assert "pass (checked only the view layer 'Lookdev' of 2)" in result.stdout


def test_a_folder_takes_regular_blend_files_of_any_case_and_reports_the_others(cli, files,
                                                                              tmp_path):
    folder, _ = files
    scan = tmp_path / "scan"
    scan.mkdir()
    shutil.copy(folder / "good.blend", scan / "UPPER.BLEND")
    shutil.copy(folder / "good.blend", scan / "backup.blend1")
    os.mkfifo(scan / "fifo.blend")  # opening it would block a checker until the timeout
    os.symlink(scan / "nowhere.blend", scan / "broken.blend")
    os.symlink(scan / "UPPER.BLEND", scan / "link.blend")
    os.link(scan / "UPPER.BLEND", scan / "hard.blend")
    # Given again, directly and by other spellings of their paths, each is still one row.
    result = cli.run(scan, scan / "fifo.blend", f"{scan}/./fifo.blend", scan / "broken.blend",
                     tmp_path / "gone.blend", f"{tmp_path}//gone.blend", "--timeout", "60",
                     "--json", tmp_path / "r.json")
    assert result.returncode == 2, result.stdout + result.stderr
    report = _report(tmp_path / "r.json")
    errors = sorted((os.path.basename(r["path"]), r["error"]) for r in report["files"]
                    if r["status"] == "error")
    assert errors == [("broken.blend", "broken symbolic link"),
                      ("fifo.blend", "not a regular file"),
                      ("gone.blend", "no such file or folder")]
    # link.blend and hard.blend are UPPER.BLEND again: checked once, under its first name in
    # the sorted list.
    assert [os.path.basename(r["path"]) for r in report["files"] if r["status"] == "pass"] == [
        "UPPER.BLEND"]


def test_copies_onto_an_input_or_onto_each_other_refuse_the_run(cli, files, tmp_path):
    folder, _ = files
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(folder / "good.blend", work / "scene.blend")
    # A copy left by an earlier run is an input now: its new copy would replace it.
    shutil.copy(folder / "good.blend", work / "scene.expected.blend")
    before = {name: hashlib.sha256((work / name).read_bytes()).hexdigest()
              for name in os.listdir(work)}
    out = tmp_path / "out"
    runs = {
        "expectations onto an input": ["--write-expectations"],
        "markers onto an input": ["--save-markers", work],
        "two copies onto one file": ["--write-expectations", "--output-dir", out,
                                     "--save-markers", out],
        "a report onto an input": ["--json", work / "scene.blend"],
    }
    for what, flags in runs.items():
        result = cli.run(work, *flags)
        assert result.returncode == 2, (what, result.stdout + result.stderr)
        message = [line for line in result.stderr.splitlines() if ": error: " in line]
        assert len(message) == 1 and "nothing was checked" in message[0], (what, result.stderr)
        assert "file " not in result.stdout, what  # no table: nothing was checked
    assert "would overwrite the input " + str(work / "scene.expected.blend") in cli.run(
        work, "--write-expectations").stderr
    # The hint names only the option that collided.
    for flags, hint in ((["--write-expectations"], "elsewhere: --output-dir DIR)"),
                        (["--save-markers", work], "elsewhere: --save-markers DIR)"),
                        (["--json", work / "scene.blend"], "(give --json another path)")):
        message = [line for line in cli.run(work, *flags).stderr.splitlines()
                   if ": error: " in line]
        assert len(message) == 1 and message[0].endswith(hint), (flags, message)
    assert {name: hashlib.sha256((work / name).read_bytes()).hexdigest()
            for name in os.listdir(work)} == before
    assert not out.exists()


def _refused_reports(tmp_path, reason):
    """The JSON and JUnit reports of a refused run: one error row each, giving the reason."""
    rows = _report(tmp_path / "r.json")["files"]
    assert [(row["path"], row["status"]) for row in rows] == [("(run refused)", "error")]
    assert rows[0]["error"].startswith("the run was refused: ") and reason in rows[0]["error"]
    suite = ET.parse(tmp_path / "r.xml").getroot()
    assert (suite.get("tests"), suite.get("errors")) == ("1", "1")


def test_a_refused_run_replaces_the_reports_of_the_run_before(cli, files, tmp_path):
    """Left in place, a good run's reports would make a refused run look like a pass to CI and
    to merge."""
    folder, _ = files
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(folder / "good.blend", work / "scene.blend")
    reports = ["--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml"]
    nothing = tmp_path / "nothing"
    nothing.mkdir()
    refusals = {
        "would overwrite the input": [work, "--save-markers", work],
        "no .blend files to check": [nothing],
        "--output-dir is where --write-expectations writes": [work, "--output-dir",
                                                              tmp_path / "out"],
        "--save-markers: the path is empty": [work, "--save-markers", ""],
    }
    for reason, flags in refusals.items():
        assert cli.run(work, *reports).returncode == 0
        result = cli.run(*flags, *reports)
        assert result.returncode == 2, (reason, result.stdout + result.stderr)
        assert reason in result.stderr, (reason, result.stderr)
        _refused_reports(tmp_path, reason)
        merged = cli.run("merge", tmp_path / "r.json")
        assert merged.returncode == 2 and "the run was refused: " in merged.stdout, reason
    # A report that would replace an input is not written, not even to say why.
    before = hashlib.sha256((work / "scene.blend").read_bytes()).hexdigest()
    assert cli.run(work, "--junit", work / "scene.blend").returncode == 2
    assert hashlib.sha256((work / "scene.blend").read_bytes()).hexdigest() == before


def test_a_command_line_that_argparse_refuses_replaces_the_reports_too(cli, files, tmp_path):
    """A job array task given --shard 0/16 (array indices from 0) must not leave part-0's old
    report, or none at all, for merge to take: its slice would drop out unnoticed."""
    folder, _ = files
    scene = tmp_path / "scene.blend"
    shutil.copy(folder / "good.blend", scene)
    reports = ["--json", tmp_path / "r.json", "--junit", tmp_path / "r.xml"]
    refusals = {
        "need 1 <= K <= N, got '0/16'": [scene, "--shard", "0/16"],
        "argument --jobs: must be > 0": [scene, "--jobs", "0"],
        "invalid choice: 'ALL'": [scene, "--edge-mode", "ALL"],
        "unrecognized arguments: --frobnicate": [scene, "--frobnicate"],
    }
    for reason, flags in refusals.items():
        assert cli.run(scene, *reports).returncode == 0
        result = cli.run(*flags, *reports)
        assert result.returncode == 2 and reason in result.stderr, (reason, result.stderr)
        _refused_reports(tmp_path, reason)
    assert cli.run(scene, *reports).returncode == 0
    shutil.copy(tmp_path / "r.json", tmp_path / "part.json")
    merged = cli.run("merge", tmp_path / "part.json", "--frobnicate", *reports)
    assert merged.returncode == 2
    _refused_reports(tmp_path, "unrecognized arguments: --frobnicate")
    # Never onto a file that the command line names: it may be an input.
    before = hashlib.sha256(scene.read_bytes()).hexdigest()
    assert cli.run(scene, "--shard", "0/2", "--junit", scene).returncode == 2
    assert hashlib.sha256(scene.read_bytes()).hexdigest() == before


def test_a_copy_that_cannot_be_written_is_refused_early_or_named_in_its_row(cli, files,
                                                                             tmp_path):
    folder, _ = files
    for sub in ("a", "b"):
        (tmp_path / "in" / sub).mkdir(parents=True)
        shutil.copy(folder / "good.blend", tmp_path / "in" / sub / "scene.blend")
    (tmp_path / "file").write_text("a file where a folder should be")
    for flags in (["--save-markers", tmp_path / "file" / "markers"],
                  ["--write-expectations", "--output-dir", tmp_path / "file"]):
        result = cli.run(tmp_path / "in", "--recursive", *flags)
        assert result.returncode == 2
        assert f"{tmp_path / 'file'} is not a folder" in result.stderr, result.stderr
        assert "scene.blend" not in result.stdout  # refused before checking anything
    # A folder in the way of one copy only: that file's row says so, the other is written.
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "a").write_text("in the way")
    result = cli.run(tmp_path / "in", "--recursive", "--save-markers", tmp_path / "out",
                     "--json", tmp_path / "r.json")
    assert result.returncode == 2
    rows = _report(tmp_path / "r.json")["files"]
    assert rows[0]["error"].startswith(
        f"could not write the copy {tmp_path / 'out' / 'a' / 'scene.blend'}: "), rows[0]
    assert rows[1]["status"] == "pass" and (tmp_path / "out" / "b" / "scene.blend").exists()


def test_a_copy_onto_a_read_only_file_is_its_files_error_and_leaves_it_as_it_was(
        cli, files, tmp_path):
    # As for a report: Blender's save writes a new file and renames it over the old one.
    folder, _ = files
    scene = tmp_path / "in" / "scene.blend"
    scene.parent.mkdir()
    shutil.copy(folder / "good.blend", scene)
    for target, flags in ((tmp_path / "in" / "scene.expected.blend", ["--write-expectations"]),
                          (tmp_path / "out" / "scene.blend", ["--save-markers",
                                                              tmp_path / "out"])):
        target.parent.mkdir(exist_ok=True)
        target.write_text("kept")
        target.chmod(0o444)
        result = cli.run(scene, *flags, "--json", tmp_path / "r.json")
        assert result.returncode == 2, result.stdout + result.stderr
        assert _report(tmp_path / "r.json")["files"][0]["error"] == (
            f"could not write the copy {target}: it is a read-only file (left as it is)")
        assert target.read_text() == "kept"


def test_empty_paths_are_usage_errors(cli, files, tmp_path):
    folder, _ = files
    good = folder / "good.blend"
    for flags in ([good, "--json", ""], [good, "--junit", ""], [good, "--save-markers", ""],
                  [good, "--write-expectations", "--output-dir", ""],
                  ["merge", tmp_path / "x.json", "--json", ""]):
        result = cli.run(*flags)
        assert result.returncode == 2, (flags, result.stdout + result.stderr)
        errors = [line for line in result.stderr.splitlines() if ": error: " in line]
        flag = next(f for f in flags if str(f).startswith("--") and f != "--write-expectations")
        kind = "file" if flag in ("--json", "--junit") else "folder"
        assert len(errors) == 1 and errors[0].endswith(
            f": error: {flag}: the path is empty (give a {kind})"), (flags, result.stderr)
        assert "file " not in result.stdout  # nothing was checked
    assert not (folder / "good.expected.blend").exists()


def test_report_paths_that_cannot_be_written_are_refused_before_the_run(cli, files, tmp_path):
    folder, _ = files
    (tmp_path / "a_file").write_text("")
    for flags in (["--json", tmp_path], ["--junit", tmp_path / "a_file" / "r.xml"]):
        result = cli.run(folder / "good.blend", *flags)
        assert result.returncode == 2, result.stdout + result.stderr
        assert "Traceback" not in result.stderr
        errors = [line for line in result.stderr.splitlines() if ": error: " in line]
        assert len(errors) == 1 and str(flags[1]) in errors[0], result.stderr
        assert "file " not in result.stdout  # nothing was checked
    # A folder that does not exist yet is made, as before (a job array's reports/part-K.json).
    made = cli.run(folder / "good.blend", "--json", tmp_path / "new" / "r.json")
    assert made.returncode == 0 and _report(tmp_path / "new" / "r.json")["files"]


def test_a_read_only_report_is_refused_before_the_run_and_left_as_it_was(cli, files, tmp_path):
    """A report someone made read-only (mode 0444, in a folder that can be written, where the
    write-and-rename of a report would replace it) is a usage error and stays as it was, also
    for root, who may write any file; merge refuses it too."""
    folder, _ = files
    kept = tmp_path / "r.json"
    kept.write_text("kept\n")
    kept.chmod(0o444)
    for flags in ([folder / "good.blend", "--json", kept, "--junit", tmp_path / "r.xml"],
                  ["merge", tmp_path / "x.json", "--json", kept]):
        result = cli.run(*flags)
        assert result.returncode == 2, result.stdout + result.stderr
        errors = [line for line in result.stderr.splitlines() if ": error: " in line]
        assert len(errors) == 1 and errors[0].endswith(
            f": error: --json {kept}: is a read-only file (it is left as it is)"), result.stderr
        assert "file " not in result.stdout  # nothing was checked
        assert kept.read_text() == "kept\n" and (kept.stat().st_mode & 0o777) == 0o444
    assert not (tmp_path / "r.xml").exists()


def test_a_report_made_read_only_during_the_run_is_an_error_and_left_as_it_was(tmp_path):
    from addon import report

    rows = [report.error_row("x.blend", "no such file or folder")]
    for name, write in (("r.json", report.write_json), ("r.xml", report.write_junit)):
        kept = tmp_path / name
        kept.write_text("kept\n")
        kept.chmod(0o444)
        with pytest.raises(PermissionError, match="read-only"):
            write(str(kept), rows)
        assert kept.read_text() == "kept\n"
        assert not list(tmp_path.glob("*.partial"))


def test_a_report_into_a_pipe_or_a_device_is_written_into_it_not_renamed_over_it(cli, files,
                                                                                 tmp_path):
    """--json FIFO, --junit /dev/stdout (here a link to it, as /dev/stdout is: as root, the
    write-and-rename of a report replaced the real one, and /dev/full or /dev/null, with a
    regular file). Written into, once: no "(run unfinished)" report first."""
    folder, _ = files
    fifo = tmp_path / "r.json"
    os.mkfifo(fifo)
    stdout = tmp_path / "stdout"
    os.symlink("/proc/self/fd/1", stdout)
    read = []
    reader = threading.Thread(target=lambda: read.append(fifo.read_text()), daemon=True)
    reader.start()
    result = cli.run(folder / "good.blend", "--json", fifo, "--junit", stdout)
    reader.join(timeout=10)
    assert result.returncode == 0, result.stdout + result.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.readlink(stdout) == "/proc/self/fd/1"
    assert read and json.loads(read[0])["summary"]["passed"] == 1, read
    xml = result.stdout[result.stdout.index("<?xml"):]
    assert ET.fromstring(xml.split("\n", 1)[1]).get("tests") == "1"


def test_a_report_path_that_is_a_link_writes_the_file_it_leads_to(cli, files, tmp_path):
    """--json latest.json, a link to reports/run-7.json (as a CI's "latest" link is): the
    write-and-rename made the link a file of its own, and the file it led to kept the previous
    run's report."""
    folder, _ = files
    (tmp_path / "reports").mkdir()
    target = tmp_path / "reports" / "run-7.json"
    target.write_text("previous run\n")
    link = tmp_path / "latest.json"
    os.symlink(target, link)
    result = cli.run(folder / "good.blend", "--json", link)
    assert result.returncode == 0, result.stdout + result.stderr
    assert os.path.islink(link) and os.readlink(link) == str(target)
    assert _report(target)["summary"]["passed"] == 1
    assert not list(tmp_path.glob("**/*.partial"))
    # A link through /proc: --json /dev/stdout with stdout redirected to a file. Renamed over
    # (the file behind the link is the report), the file open as stdout was replaced: the
    # report went to the new file and the table to a deleted one, or /dev/stdout itself.
    through = tmp_path / "stdout"
    os.symlink("/proc/self/fd/1", through)
    out = tmp_path / "out.txt"
    with open(out, "w") as stdout:
        run = subprocess.run([*cli.check, str(folder / "good.blend"), "--json", str(through)],
                             cwd=ROOT, stdout=stdout, stderr=subprocess.PIPE, text=True,
                             timeout=TIMEOUT)
        inode = os.fstat(stdout.fileno()).st_ino
    assert run.returncode == 0, run.stderr
    assert os.stat(out).st_ino == inode and os.readlink(through) == "/proc/self/fd/1"
    # From its start, as a shell's > writes it: what the process prints after it lands past.
    text = out.read_text(errors="replace")
    report, _ = json.JSONDecoder().raw_decode(text, text.index("{"))
    assert report["summary"]["passed"] == 1, text


def test_a_report_that_fails_to_write_costs_neither_the_other_nor_a_traceback(cli, files,
                                                                            tmp_path):
    folder, _ = files
    # Valid up front, but the JSON report's temporary file cannot be made at the end.
    (tmp_path / "r.json.partial").mkdir()
    result = cli.run(folder / "good.blend", "--json", tmp_path / "r.json", "--junit",
                     tmp_path / "r.xml")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "could not write the JSON report to " + str(
        tmp_path / "r.json") in errors[0], result.stderr
    assert "1 passed" in result.stdout
    assert ET.parse(tmp_path / "r.xml").getroot().get("tests") == "1"
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("missing", ["bpy", "numpy"])
def test_a_python_without_bpy_or_numpy_is_told_how_to_run_the_checker(missing, tmp_path):
    """The checker processes are the checker's own Python: without bpy each file was an error
    row ending in "No module named 'bpy'", without numpy the run was a traceback. Hiding the
    module (sys.modules[name] = None makes it unimportable) stands for a plain system Python."""
    if _inside_blender_binary():
        pytest.skip("a Blender binary always has both")
    out = tmp_path / "report.json"
    hide = (f"import runpy, sys; sys.modules[{missing!r}] = None; "
            f"sys.argv = ['check', 'sample_scenes', '--json', {str(out)!r}]; "
            "runpy.run_module('addon.check', run_name='__main__')")
    result = subprocess.run([sys.executable, "-c", hide], cwd=ROOT, capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert result.returncode == 2, result.stdout + result.stderr
    assert f"has no {missing} module" in result.stderr
    assert "blender --background --python addon/check.py" in result.stderr
    assert "Traceback" not in result.stderr
    if missing == "bpy":  # numpy is needed to read the options, before any report is named
        assert [(row["path"], row["error"][:20]) for row in _report(out)["files"]] == [
            ("(run refused)", "the run was refused:")]


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raising KeyboardInterrupt in this process, as in a plain Python (inside a Blender
    binary its own handler would only note it)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)


@pytest.mark.parametrize("write", ["write_json", "write_junit"])
@pytest.mark.parametrize("when", ["before_the_rename", "while_removing_a_failed_one"])
def test_a_second_ctrl_c_while_a_report_is_written_leaves_no_partial_file(
        tmp_path, monkeypatch, ctrl_c_raises, write, when):
    """The first Ctrl+C stopped the run, which is writing its reports: a second one, a real
    SIGINT sent to this process twice just before the rename of REPORT.partial (or during its
    removal after the rename failed: a folder in the way), comes after the report is whole (or
    gone), as the KeyboardInterrupt it was, and leaves no REPORT.partial behind."""
    from addon import report

    rows = [report.error_row("x.blend", "not checked: the run was interrupted")]
    target = tmp_path / "r.out"
    name = "replace" if when == "before_the_rename" else "remove"
    if name == "remove":
        (target / "inside").mkdir(parents=True)  # os.replace cannot put a file over it
    real = getattr(os, name)

    def interrupted(*args):
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)
        return real(*args)

    monkeypatch.setattr(os, name, interrupted)
    with pytest.raises(KeyboardInterrupt):
        getattr(report, write)(str(target), rows)
    monkeypatch.undo()
    assert os.listdir(tmp_path) == ["r.out"]
    if name == "remove":
        assert os.listdir(target) == ["inside"]
    elif write == "write_json":
        assert json.loads(target.read_text(encoding="utf-8"))["files"] == [
            report.public(rows[0])]
    else:
        assert ET.parse(target).getroot().get("errors") == "1"


# Writes a JSON report to argv[1] with SIGINT at its default action (a Blender binary's, once the
# run's handlers are gone), a real SIGINT arriving just before the rename.
DEFAULT_ACTION_WRITER = """\
import os, signal, sys
sys.path.insert(0, sys.argv[2])
from addon import report
signal.signal(signal.SIGINT, signal.SIG_DFL)
replace = os.replace
def interrupted(*args):
    os.kill(os.getpid(), signal.SIGINT)
    return replace(*args)
os.replace = interrupted
report.write_json(sys.argv[1], [report.error_row("x.blend", "not checked")])
print("not killed")
"""


def test_a_ctrl_c_that_kills_the_writer_comes_after_the_report_is_whole(tmp_path):
    target = tmp_path / "r.json"
    result = subprocess.run([sys.executable, "-c", DEFAULT_ACTION_WRITER, str(target), ROOT],
                            capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == -signal.SIGINT, result.stdout + result.stderr
    assert os.listdir(tmp_path) == ["r.json"]
    assert [row["path"] for row in _report(target)["files"]] == ["x.blend"]


# Saves SOURCE's scene at TARGET with the operator's markers of two earlier runs: one into
# "Old Hits", a collection then deleted as the Outliner deletes one (its objects move to the
# scene's collection), and one into "Cone Hits" (whose names, taken, end in .001).
EARLIER_MARKERS = """\
import os, sys, bpy
root, source, target = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
sys.path.insert(0, root)
import addon
addon.register()
bpy.ops.wm.open_mainfile(filepath=source, load_ui=False, use_scripts=False)
for obj in bpy.context.view_layer.objects:
    obj.select_set(True)
scene = bpy.context.scene
for collection in ("Old Hits", "Cone Hits"):
    assert bpy.ops.object.cone_intersect(collection=collection) == {"FINISHED"}
    for obj in bpy.context.view_layer.objects:
        obj.select_set(not obj.get("cone_hits_marker"))
old = bpy.data.collections["Old Hits"]
for obj in old.objects:
    scene.collection.objects.link(obj)
bpy.data.collections.remove(old)
print("MARKERS", sum(obj.get("cone_hits_marker") == 1 for obj in bpy.data.objects))
bpy.ops.wm.save_as_mainfile(filepath=target)
sys.stdout.flush()
os._exit(0)
"""

# Prints the add-on's markers of the file at argv: (name, the collections holding it).
MARKER_LISTER = """\
import os, sys, bpy
path = sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else sys.argv[1]
bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
print("MARKERS", sorted((obj.name, sorted(c.name for c in obj.users_collection))
                        for obj in bpy.data.objects if obj.get("cone_hits_marker") == 1))
sys.stdout.flush()
os._exit(0)
"""


def _markers(cli, tmp_path, path):
    lister = tmp_path / "list_markers.py"
    lister.write_text(MARKER_LISTER)
    listed = cli.run_script(str(lister), str(path))
    line = next((line for line in listed.stdout.splitlines() if line.startswith("MARKERS ")),
                None)
    assert line is not None, listed.stdout + listed.stderr
    return eval(line.removeprefix("MARKERS "))  # a list of tuples, printed by repr


def test_save_markers_replaces_an_earlier_runs_markers_and_strays_as_the_operator_does(
        cli, files, tmp_path):
    """The copy holds one marker per hit, each in "Cone Hits" under its own name: the markers
    of earlier runs, in that collection or left in the scene by a deleted one, are replaced,
    not kept beside the new ones (which took .001 names)."""
    folder, _ = files
    maker = tmp_path / "earlier_markers.py"
    maker.write_text(EARLIER_MARKERS)
    marked = tmp_path / "scenes" / "marked.blend"
    marked.parent.mkdir()
    made = cli.run_script(str(maker), ROOT, str(folder / "good.blend"), str(marked))
    assert "MARKERS 16" in made.stdout, made.stdout + made.stderr
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    shutil.copy(folder / "good.blend", fresh / "marked.blend")
    for scenes, out in ((marked.parent, "markers"), (fresh, "fresh_markers")):
        result = cli.run(scenes / "marked.blend", "--save-markers", tmp_path / out)
        assert result.returncode == 0, result.stdout + result.stderr
    wanted = _markers(cli, tmp_path, tmp_path / "fresh_markers" / "marked.blend")
    assert len(wanted) == 8 and all(places == ["Cone Hits"] for _, places in wanted), wanted
    assert _markers(cli, tmp_path, tmp_path / "markers" / "marked.blend") == wanted


def test_a_name_spelling_an_escape_stays_apart_from_the_character_it_spells(cli, files,
                                                                         tmp_path):
    """The table, the progress lines and the JUnit XML spell a control character out (\\x01):
    "a\\x01.blend" written with a backslash is another file, so its backslash is spelled \\\\
    there. The byte escape of a name that is not UTF-8 (\\x85) keeps its one backslash, and the
    control character U+0085 is spelled \\u0085 beside it. The JSON holds each name as it did."""
    folder, _ = files
    names = ["a\x01.blend", "a\\x01.blend", "d\x85.blend", os.fsdecode(b"d\x85.blend"),
             "e.blend"]
    for name in names:
        shutil.copy(folder / "good.blend", tmp_path / name)
    result = cli.run(tmp_path, "--jobs", "1", "--json", tmp_path / "r.json", "--junit",
                     tmp_path / "r.xml")
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(_rows(_report(tmp_path / "r.json"))) == sorted(
        ["a\x01.blend", "a\\x01.blend", "d\x85.blend", "d\\x85.blend", "e.blend"])
    spelled = sorted(["a\\x01.blend", "a\\\\x01.blend", "d\\u0085.blend", "d\\x85.blend",
                      "e.blend"])
    cases = ET.parse(tmp_path / "r.xml").getroot().iter("testcase")
    assert sorted(os.path.basename(case.get("name")) for case in cases) == spelled
    table = [line.split()[0] for line in result.stdout.splitlines() if ".blend " in line]
    assert sorted(os.path.basename(path) for path in table) == spelled, result.stdout
    progress = [line.rsplit(": ", 1)[0] for line in result.stderr.splitlines()
                if line.startswith("[")]
    assert sorted(os.path.basename(path) for path in progress) == spelled, result.stderr


def test_a_windows_path_keeps_its_backslashes_and_a_cone_name_still_spells_them(monkeypatch):
    """On Windows a backslash is the path separator (and no file name holds one, nor a control
    character): doubled, every path of the table and the JUnit XML would read wrong. A cone's
    name is no path, so its backslash is still spelled out there."""
    from addon import report

    windows = "C:\\scenes\\a.blend"
    assert report.printable_name(windows, path=True) == "C:\\\\scenes\\\\a.blend"
    assert report.printable_name("Cone\\x01") == "Cone\\\\x01"
    monkeypatch.setattr(os, "sep", "\\")
    assert report.printable_name(windows, path=True) == windows
    assert report.printable_name("Cone\\x01") == "Cone\\\\x01"
    assert report.printable_name("C:\\a\x01.blend", path=True) == "C:\\a\\x01.blend"

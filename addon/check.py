"""The batch scene checker: every cone of every .blend, solved exactly and held to the raycast.

    python -m addon.check [options] FILE.blend|DIR ...          (a Python with the bpy module)
    blender --background --factory-startup --python addon/check.py -- [options] FILE.blend|DIR ...
    python -m addon.check merge REPORT.json ... [--json ALL.json] [--junit ALL.xml]

Both invocations take the same options and print the same table; exit code 0 when every file
passes, 1 when any fails, 2 when any is an error (an error outranks a fail; bad usage is 2 too).

Per file, in its active scene: the cones are the objects addon.cones.read_cone accepts (mesh
cones, spots, cone empties, marked objects); the line sources are all other meshes and empties
of the view layer (or only those in --collection), read as the operator reads them (the same
split_selection / read_lines / solve code). Objects disabled in viewports (their own monitor
icon, or one on every collection holding them) are left out, even when another object's
parent, constraint or Boolean modifier makes Blender evaluate them; so are collection
instances, and what any instancer places (a collection instance, particles, Geometry Nodes):
instances are not expanded, as the operator does not read them; each is a note. A file with
linked libraries that cannot be found, or linked objects that their libraries no longer hold,
is an error. Objects are named by Object.name_full (a linked one carries its library:
"Cone [lib.blend]"), in the counts and expectations too.
The analytic hits are compared with Blender's mesh raycast through addon.raycast.verify_pairs
(its faceting-aware tolerance, times --tolerance-scale; spots, cone empties and marked cones
against a proxy of --proxy-sides sides), and their counts per cone with the scene's stored
expectations, if any:

    scene["cone_hits_expected"] = '{"<cone object name>": <hit count>, ...}'   (a JSON string)

where a hit is one marker the operator would make (a crossing or a touch is one, a line lying on
the surface two: its finite ends). A file passes when the raycast agrees (grazing lines aside)
and the counts match; a scene without cones or lines passes with zero hits and a note.

Files are never modified. Copies, each written with save_as_mainfile(copy=True):
- --save-markers DIR: the scene plus its markers (collection "Cone Hits"), at DIR/<path>;
- --write-expectations: the scene with scene["cone_hits_expected"] set to the counts just found,
  at <file>.expected.blend beside the original, or at OUTPUT_DIR/<path> with --output-dir;
where <path> is the file's path relative to the deepest folder holding all the files checked
(before sharding, so shards agree). A copy or report that would land on any file checked, or
two that would land on one file, refuse the run before anything is checked (exit code 2), as do
report paths that cannot be written or empty paths. A refused run, and one that finds no .blend
file, still writes --json and --junit when their paths are usable: one error row, path
"(run refused)", with the reason, so that no earlier run's reports are taken for its own.

Safety. Every file is opened in a separate checker process (--jobs of them, each checks many
files in turn; --isolate: a fresh process per file) with
open_mainfile(load_ui=False, use_scripts=False), after switching the auto-run preference off,
and Blender workers start with --factory-startup --disable-autoexec: no text block, driver or
other Python stored in a file runs, whatever the user's preferences say. If a process crashes
or exceeds --timeout (default 600 s), only the file it was on becomes an error row; the others
go on. A process that does not start within --timeout (but at least 30 s) is killed and
another started; after two such failures in a row, with no working process left, the files
not yet checked are error rows "could not start a checker process (...)". Missing,
unreadable, truncated and non-.blend files, broken symbolic links and FIFOs or devices are
error rows with the reason. In folders, names ending in .blend in any
case are taken (not .blend1 backups).

Scale. --shard K/N checks every N-th file of the sorted list starting at the K-th (1 <= K <= N),
so N independent jobs (a Slurm array, Flamenco, Deadline) split any file list the same way;
`merge` adds their JSON reports up to the report and exit code of one big run.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
THIS_FILE = os.path.join(HERE, "check.py")

if __name__ == "__main__" and not __package__:
    # Run as a file (blender --python addon/check.py, or a checker process): import this module
    # again as part of its package, whatever that package is called, so that its relative
    # imports work, and run it from there. A plain Python put this file's folder first on
    # sys.path: its modules are the package's, not top-level ones.
    if sys.path and os.path.abspath(sys.path[0] or os.curdir) == HERE:
        del sys.path[0]
    sys.path.insert(0, ROOT)
    import importlib

    sys.exit(importlib.import_module(os.path.basename(HERE) + ".check").main())

import argparse  # noqa: E402 - after the bootstrap above
import collections  # noqa: E402
import contextlib  # noqa: E402
import gzip  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import selectors  # noqa: E402
import signal  # noqa: E402
import stat  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
import zlib  # noqa: E402

from . import report  # noqa: E402

EXPECTED_KEY = "cone_hits_expected"
# Progress goes to stderr from this many files on (below it the table itself is progress).
PROGRESS_FROM = 5
# Raycast disagreements listed per (cone, source) pair in a report; the counts cover them all.
MAX_LINES_LISTED = 10
# How much of a dead checker process's output goes into its file's error reason.
LOG_LINES, LOG_CHARS = 3, 400
# Bytes read from the end of a dead process's log for those lines: a file that made Blender
# print gigabytes must not be read into memory whole.
LOG_TAIL = 1 << 16
# Seconds a checker process that closed its result pipe gets to end before it is killed: one
# still running then (hung in an exit handler, say) would otherwise stall the run for ever.
EXIT_WAIT = 10.0
# Seconds a file may take (--timeout): a file that hangs Blender must not stall a run forever.
DEFAULT_TIMEOUT = 600.0
# The most sides --proxy-sides takes (see build_parser).
PROXY_SIDES_MAX = 100_000
# The largest --tolerance-scale. A scale near the float limit made a large scene's tolerances
# infinite, which JSON cannot hold; a million facet gaps are already 75 radii on the default 256
# sides (5e-4 of the radius on the most, 100,000).
TOLERANCE_SCALE_MAX = 1_000_000
# Seconds a checker process may take to start (import bpy or start Blender, register the
# add-on) when --timeout is shorter: a process that hangs before taking any file (a site hook
# on a dead network share) must not stall the run either, but a tiny --timeout bounds a file's
# check, and starting Blender on a loaded machine can take tens of seconds.
MIN_STARTUP = 30.0
# The longest single wait for the checker processes, in seconds (see _Pool._wait).
MAX_WAIT = 3600.0
# The path of the one error row of the reports of a run refused before checking anything.
REFUSED = "(run refused)"
# The path of the one error row that a run's reports hold until it writes its own: a run killed
# outright (SIGKILL, the OOM killer) then leaves this, not an earlier run's reports.
UNFINISHED = "(run unfinished)"
# Rows that stand for a run, not a file: merge keeps each one.
RUN_ROWS = (REFUSED, UNFINISHED)
# The start of a .blend file, naming the Blender version that wrote it: "BLENDER-v405"
# (pointer size, endianness, version 4.5) and from 5.0 "BLENDER17-01v0500" (header size,
# format 1, endianness, version 5.0).
BLEND_HEADER = re.compile(rb"BLENDER(?:[-_][vV](\d{3})|\d\d-\d\d[vV](\d{4}))")
GZIP_MAGIC, ZSTD_MAGIC = b"\x1f\x8b", b"\x28\xb5\x2f\xfd"


HELP_DESCRIPTION = """\
Check .blend files. In each file's scene, every cone (mesh cone, spot light, cone empty, or an
object marked as a cone) is intersected exactly with every line source (mesh edges, empties)
that is not a cone, as the Cone Intersect operator would; the hits are compared with Blender's
mesh raycast (faceting-aware tolerance; near-tangent lines count as "grazing", not failures) and
their number per cone with the counts stored in the scene, if any:
    scene["cone_hits_expected"] = '{"<cone object name>": <hit count>, ...}'
A file passes when both agree; a scene without cones or lines passes with a note.

Exit code: 0 all files pass, 1 a file fails, 2 a file could not be checked (an error outranks
a fail; usage errors are 2 too). Files are opened with their scripts disabled and never
modified, in Blender processes apart from this one: a crash costs only the file it was on."""

HELP_EPILOG = """\
copies (never over a file checked, nor over each other):
  --save-markers DIR      DIR/<path> with the markers in collection "Cone Hits"
  --write-expectations    <file>.expected.blend, or OUTPUT_DIR/<path> with --output-dir
  <path>: the file's path below the deepest folder that holds all the files checked.

reports (stdout: one row per file and a summary; progress on stderr from {progress} files on):
  --json PATH   {{"files": [{{"path", "status": "pass" | "fail" | "error", "error", "cones",
                "lines", "hits", "raycast_hits", "max_deviation", "tolerance", "grazing",
                "mismatches": [...]}}], "summary": {{"files", "passed", "failed", "errors"}}}}
  --junit PATH  one test case per file, and one per failing cone
  A refused run writes both as one error row "(run refused)" saying why.

many files:
  {prog} --shard K/N ... --json part-K.json     (K = 1..N, e.g. a Slurm array task)
  {prog} merge part-1.json ... part-N.json --json all.json [--junit all.xml]
  The merged rows (in one run's order), summary and exit code are those of one run over all
  the files (without its notes). Name every shard's report: one that is missing is an error
  row, while a glob (part-*.json) would merge the others into a pass."""


class Interrupted(Exception):
    """SIGTERM (a scheduler cancelling the job) or Ctrl+C: report what is done and stop."""


def _in_blender_binary() -> bool:
    bpy = sys.modules.get("bpy")
    return bpy is not None and bool(bpy.app.binary_path)


def _command_line() -> list[str]:
    if _in_blender_binary():
        # Blender keeps its own arguments; the script's come after "--".
        return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    return sys.argv[1:]


def _no_module(name: str) -> str:
    return (f"this Python ({sys.executable}) has no {name} module: run the checker with a "
            "Python that has the bpy wheel (./run check makes one: ~/.cache/cone-hits/bpy-4.5/"
            "bin/python), or in Blender: blender --background --python addon/check.py -- FILES")


def _prog() -> str:
    if _in_blender_binary():
        return "blender --background --factory-startup --python addon/check.py --"
    return "python -m addon.check"


# ------------------------------------------------------------------------------ command line


def _shard(text: str) -> tuple[int, int]:
    try:
        k, n = (int(part) for part in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected K/N, got {text!r}") from None
    if not 1 <= k <= n:
        raise argparse.ArgumentTypeError(f"need 1 <= K <= N, got {text!r}")
    return k, n


def _positive(kind, *, least=None, most=None, finite=False):
    """A parser of numbers > 0 (in [least, most] when given; finite ones only when finite)."""

    def parse(text):
        value = kind(text)
        # First: "inf" is not finite rather than too large.
        if finite and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if least is not None and not value >= least:
            raise argparse.ArgumentTypeError(f"must be >= {least}, got {text!r}")
        if most is not None and not value <= most:
            raise argparse.ArgumentTypeError(f"must be <= {most}, got {text!r}")
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        return value

    parse.__name__ = kind.__name__  # argparse's "invalid int value", not "invalid parse value"
    return parse


def _name(text):
    """A non-empty name: --collection "" would otherwise quietly mean every collection."""
    if not text:
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def _cores() -> int:
    # The cores this process may run on: a batch scheduler (Slurm, cgroups) may grant fewer
    # than the machine has.
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that remembers why it refused a command line (see main)."""

    failure: str | None = None

    def error(self, message):
        self.failure = message
        super().error(message)


class _ReportFinder(argparse.ArgumentParser):
    """Finds --json and --junit in a command line that the real parser refused, quietly."""

    def error(self, message):
        raise ValueError(message)


def build_parser() -> argparse.ArgumentParser:
    # The operator's own tables, so the flags cannot drift from what read_lines accepts.
    from .lines import AXES, EDGE_RANGES, EMPTY_RANGES

    parser = _Parser(
        prog=_prog(), formatter_class=argparse.RawDescriptionHelpFormatter,
        # (The second form in the usage too: it was named only at the end of the help.)
        usage="%(prog)s [options] FILE ...\n       %(prog)s merge REPORT.json ... [--json PATH] "
              "[--junit PATH]",
        description=HELP_DESCRIPTION,
        epilog=HELP_EPILOG.format(prog=_prog(), progress=PROGRESS_FROM))
    parser.add_argument("files", nargs="*", metavar="FILE",
                        help=".blend files, or folders: every .blend inside (see --recursive)")
    parser.add_argument("--recursive", action="store_true",
                        help="folders: also the .blend files in their subfolders (and in "
                        "the folders that symbolic links lead to, each once)")
    parser.add_argument("--collection", metavar="NAME", type=_name,
                        help="line sources only from this collection and the ones inside it "
                        "(cones from the whole scene); a linked one also as \"NAME "
                        "[LIBRARY.blend]\"; \"Scene Collection\" is the scene's own; a file "
                        "without it, or with several of that name, is an error")
    parser.add_argument("--edge-mode", choices=tuple(EDGE_RANGES), default="SEGMENT",
                        help="a mesh edge is the segment, a ray from its first vertex through "
                        "the second, or the infinite line (default SEGMENT)")
    parser.add_argument("--empty-mode", choices=tuple(EMPTY_RANGES), default="RAY",
                        help="an empty is a ray along its axis or the whole line (default RAY)")
    parser.add_argument("--empty-axis", choices=tuple(AXES), default="Z",
                        help="the empty's local axis (default Z)")
    # A polygon has 3 sides at least (else every file's check fails on its own); past some
    # 10,000 the rounding of the proxy's 32-bit vertices outweighs its faceting (4.9 / N^2 of
    # the radius), and a billion ran out of memory in every file (a million took 1 GB). An
    # infinite tolerance scale has no tolerance to print or report, nor has a finite one that
    # overflows it (1e308 times a tolerance of 100 m).
    parser.add_argument("--proxy-sides", type=_positive(int, least=3, most=PROXY_SIDES_MAX),
                        default=256, metavar="N",
                        help="sides of the proxy mesh that spots, cone empties and marked cones "
                        f"are raycast against (default 256, at most {PROXY_SIDES_MAX:,})")
    parser.add_argument("--tolerance-scale",
                        type=_positive(float, most=TOLERANCE_SCALE_MAX, finite=True),
                        default=1.0, metavar="S", help="multiply the raycast tolerance "
                        f"(default 1, at most {TOLERANCE_SCALE_MAX:,})")
    parser.add_argument("--write-expectations", action="store_true",
                        help="write a copy of each file with the counts found as its stored "
                        "expectations (FILE.expected.blend, or under --output-dir)")
    parser.add_argument("--output-dir", metavar="DIR",
                        help="where --write-expectations puts its copies (same relative layout)")
    parser.add_argument("--save-markers", metavar="DIR",
                        help="write a copy of each file with its markers added into DIR")
    parser.add_argument("--marker-type", choices=("EMPTY", "VERTICES"), default="EMPTY",
                        help="markers of --save-markers: one empty per hit or one vertex mesh")
    parser.add_argument("--json", metavar="PATH", help="write the JSON report here")
    parser.add_argument("--junit", metavar="PATH", help="write JUnit XML here")
    parser.add_argument("--jobs", type=_positive(int), default=_cores(), metavar="N",
                        help="checker processes in parallel (default: the cores this process "
                        f"may use, here {_cores()})")
    parser.add_argument("--isolate", action="store_true",
                        help="a fresh checker process for each file")
    parser.add_argument("--timeout", type=_positive(float), default=DEFAULT_TIMEOUT,
                        metavar="SECONDS",
                        help="a file taking longer is an error (its process is killed), so "
                        "that one hanging file cannot stall the run (default "
                        f"{DEFAULT_TIMEOUT:g}; inf: no limit); a checker process gets as long, "
                        f"but at least {MIN_STARTUP:g} s, to start")
    parser.add_argument("--shard", type=_shard, metavar="K/N",
                        help="check only the K-th of N interleaved slices of the sorted files")
    # The checker processes this one starts (see _Worker); not for users.
    parser.add_argument("--worker", metavar="OPTIONS_JSON", help=argparse.SUPPRESS)
    parser.add_argument("--result-fd", type=int, help=argparse.SUPPRESS)
    return parser


def build_merge_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=_prog() + " merge",
        description="Combine JSON reports (e.g. of --shard runs) into one: same summary and "
        "exit code as one run over all their files, the rows in the order one run lists them "
        "(by path), without notes. A file in several reports counts once (an error when they "
        "disagree about it); a report that cannot be read counts as an error row.")
    parser.add_argument("reports", nargs="+", metavar="REPORT.json")
    parser.add_argument("--json", metavar="PATH", help="write the combined JSON report here")
    parser.add_argument("--junit", metavar="PATH", help="write combined JUnit XML here")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = _command_line() if argv is None else argv
    try:
        merge = argv[:1] == ["merge"]
        parser = build_merge_parser() if merge else build_parser()
        try:
            args = parser.parse_args(argv[1:] if merge else argv)
        except SystemExit:
            if parser.failure:
                _refuse_command_line(argv, parser.failure)
            raise
        if merge:
            return _merge(args)
        if args.worker is not None:
            return _worker(json.loads(args.worker), args.result_fd)
        return _check(args)
    except SystemExit as exc:  # argparse: --help is 0, bad usage 2
        return exc.code if isinstance(exc.code, int) else 2
    except ModuleNotFoundError as exc:
        # numpy, which the options already need, missing from this Python: how to run the
        # checker, not a traceback.
        report.say(sys.stderr, f"{_prog()}: error: {_no_module(exc.name)}\n")
        return 2
    except Exception:
        # Blender's --python exits 0 after an uncaught exception: never let one through.
        traceback.print_exc()
        return 2


# ---------------------------------------------------------------------------------- the files


def _expand(arguments: list[str], recursive: bool) -> tuple[list[str], list[dict]]:
    """(the .blend files, error rows for the arguments and folder entries that are not).

    One error row per absolute path, however many arguments lead to it (a folder and a file in
    it, "x" and "./x"): a run's summary counts each broken input once."""
    files, errors = [], {}
    for argument in arguments:
        if os.path.isdir(argument):
            # Symbolic links to folders are followed (a shot folder linked into the tree is
            # part of it: os.walk left it out without a word), each folder once, so that a
            # link back up the tree ends.
            listed = set()
            # A folder that cannot be listed (no permission, a stale network mount) is an error
            # row: os.walk would skip it silently, and its files with it.
            for folder, subfolders, names in os.walk(argument, onerror=lambda exc: _error(
                    errors, exc.filename, f"folder cannot be read ({exc.strerror})"),
                    followlinks=True):
                identity = _identity(folder)
                if identity in listed:
                    subfolders.clear()
                    continue
                listed.add(identity)
                subfolders.sort()
                # Any case (SCENE.BLEND from a Windows share), but not the .blend1 backups.
                for name in sorted(n for n in names if n.lower().endswith(".blend")):
                    _take(os.path.join(folder, name), files, errors)
                if not recursive:
                    break
        elif os.path.lexists(argument):
            _take(argument, files, errors)
        else:
            _error(errors, argument, "no such file or folder")
    return files, list(errors.values())


def _error(errors: dict, path: str, reason: str) -> None:
    errors.setdefault(os.path.abspath(path), report.error_row(path, reason))


def _take(path: str, files: list[str], errors: dict) -> None:
    """path into files if it is a regular file (or a link to one), else an error row: opening
    a FIFO or a device would block its checker process until the timeout."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        _error(errors, path, "broken symbolic link")
        return
    except OSError as exc:
        _error(errors, path, f"cannot be read ({exc.strerror})")
        return
    if stat.S_ISREG(mode):
        files.append(path)
    else:
        _error(errors, path, "not a regular file")


def _unique_sorted(files: list[str]) -> list[str]:
    """Each file once, under its first name in the sorted list: names that are links to one
    file (symbolic or hard ones) are that file, checked once."""
    # Sorted by absolute path, so that every shard of a job array sees the same list.
    seen, unique = set(), []
    for path in sorted(files, key=os.path.abspath):
        key = _identity(path)
        if key not in seen:
            seen.add(key)
            unique.append(path)
    return unique


def _copy_paths(files: list[str], args) -> dict[str, dict]:
    """Per file, where its copies go (see the module docstring)."""
    if not files or not (args.save_markers or args.write_expectations):
        return {}
    base = os.path.commonpath([os.path.dirname(os.path.abspath(p)) for p in files])
    paths = {}
    for path in files:
        relative = os.path.relpath(os.path.abspath(path), base)
        paths[path] = {
            "markers": os.path.abspath(os.path.join(args.save_markers, relative))
            if args.save_markers else None,
            "expectations": (os.path.abspath(os.path.join(args.output_dir, relative))
                             if args.output_dir else
                             os.path.splitext(os.path.abspath(path))[0] + ".expected.blend")
            if args.write_expectations else None,
        }
    return paths


# ---------------------------------------------------------------------------- the main process


def _check(args) -> int:
    problem = _report_path_problem(args)
    if problem:
        return _refuse(problem)
    started = time.monotonic()
    # SIGTERM: a scheduler cancelling the job; SIGINT: Ctrl+C, which a Blender binary's own
    # handler would only note, checking on for hours, and a second Ctrl+C would kill it
    # before any report is written. Caught from the start: listing a large tree on a network
    # share takes a while, and a job cancelled meanwhile died leaving the previous run's
    # reports in place, which merge and CI then took for this run's.
    previous = {sig: signal.signal(sig, _raise_interrupted)
                for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            prepared = _prepare(args)
        except Interrupted:
            _restore_signals(previous)
            return _refuse_interrupted(args)
        if isinstance(prepared, int):
            return prepared
        return _check_files(args, *prepared, started=started, previous=previous)
    finally:
        _restore_signals(previous)


def _restore_signals(previous: dict) -> None:
    for sig, handler in previous.items():
        # None: a handler that Python did not install (Blender's), which cannot be put back.
        signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def _prepare(args) -> tuple[list, dict] | int:
    """The run's (items, copies): (absolute path, path, error row or None) of each file of
    this shard, and where each file's copies go; or the exit code of a refused run."""
    files, missing = _expand(args.files, args.recursive)
    files = _unique_sorted(files)
    problem = _usage_problem(args)
    if problem:
        return _refuse(problem, args, files)
    if not _in_blender_binary() and importlib.util.find_spec("bpy") is None:
        # The checker processes are this Python: each file would be an error row that says
        # only "No module named 'bpy'".
        return _refuse(_no_module("bpy"), args, files)
    copies = _copy_paths(files, args)
    # Before any file is opened: a copy written over a file that another checker process is
    # reading, or two copies over each other, would silently corrupt the run.
    problem = _output_collision(files, copies, args)
    if problem:
        return _refuse(problem, args, files)
    # Missing paths are part of the list too: a shard owns them and reports them once.
    items = sorted([(os.path.abspath(p), p, None) for p in files]
                   + [(os.path.abspath(r["path"]), r["path"], r) for r in missing],
                   key=lambda item: item[0])
    if not items:
        return _refuse("no .blend files to check", args, files)
    if args.shard:
        k, n = args.shard
        items = items[k - 1::n]
        if not items:
            # More shards than files: this one has nothing to do, which is not a failure.
            report.say(sys.stderr, f"shard {k}/{n}: no files in this slice\n")
            return 0 if _write_reports(args, []) else 2
    unfinished = [report.error_row(UNFINISHED, "the run did not finish: it was killed before "
                                   "it could write its reports")]
    for path, write in ((args.json, report.write_json), (args.junit, report.write_junit)):
        # Not into a pipe or a device: its reader would take it for the run's report.
        if path and not report.is_stream(path):
            with contextlib.suppress(OSError):  # said at the end, when the reports are written
                write(path, unfinished)
    return items, copies


def _check_files(args, items, copies, *, started, previous) -> int:
    rows: list[dict | None] = [row for _, _, row in items]
    table, printed, finished = None, 0, 0

    def done(index, row):
        nonlocal printed, finished
        rows[index] = row
        finished += 1
        if len(rows) >= PROGRESS_FROM:
            # Through say(): `2>&1 | head` closes this pipe too, and the run must go on.
            # The path as the table prints it: a newline or an escape sequence in a name must
            # not break the progress lines or act on the terminal.
            report.say(sys.stderr, f"[{finished}/{len(rows)} {time.monotonic() - started:.0f} s] "
                       f"{report.printable_name(row['path'], path=True)}: {row['status']}\n")
        # Rows in the order of the file list, each as soon as those before it are done.
        while table is not None and printed < len(rows) and rows[printed] is not None:
            table.row(rows[printed])
            printed += 1

    options = {key: getattr(args, key) for key in (
        "collection", "edge_mode", "empty_mode", "empty_axis", "proxy_sides", "tolerance_scale",
        "marker_type")}
    try:
        # All of it under the one handler of a stop, the table's header too (a Ctrl+C while
        # it printed ended in a traceback).
        try:
            tasks = collections.deque(
                {"index": i, "path": os.path.abspath(path), "display": path,
                 **copies.get(path, {})}
                for i, (_, path, row) in enumerate(items) if row is None)
            table = report.Table([path for _, path, _ in items], sys.stdout)
            for index, row in enumerate(list(rows)):
                if row is not None:
                    done(index, row)
            _Pool(options, args.jobs, args.isolate, args.timeout).run(tasks, done)
        except (Interrupted, KeyboardInterrupt):
            for i, row in enumerate(rows):
                if row is None:
                    done(i, report.error_row(items[i][1], "not checked: the run was interrupted"))
        if table is not None:
            table.summary(rows, time.monotonic() - started)
    finally:
        # A second Ctrl+C while a report is written then acts as the user's own handler would.
        _restore_signals(previous)
        # Whatever went wrong above (even printing a row), the finished rows are reported.
        rows = [row if row is not None else report.error_row(
            items[i][1], "not checked: the checker failed") for i, row in enumerate(rows)]
        written = _write_reports(args, rows)
    return max(report.exit_code(rows), 0 if written else 2)


def _raise_interrupted(signum, frame):
    raise Interrupted


def _refuse(message: str, args=None, files=()) -> int:
    """A usage error found before checking anything: one line, exit code 2.

    Given the arguments, the reports are written too, as one error row saying why, unless
    writing them would replace an input or both are one file: a previous run's reports left in
    place would be taken (by `merge`, by CI) for this run's."""
    report.say(sys.stderr, f"{_prog()}: error: {message}\n")
    if args is not None and _reports_writable(args, files):
        _write_reports(args, [report.error_row(REFUSED, f"the run was refused: {message}")])
    return 2


def _refuse_command_line(argv: list[str], message: str) -> None:
    """The reports of a command line that argparse refused (it has said why): replaced by one
    error row, as _refuse does, so that no earlier run's are taken for this one's -- a job
    array task given --shard 0/16 must not leave its slice out of the merge unnoticed. Written
    only where they surely are reports: not onto a file the command line names, nor a .blend."""
    finder = _ReportFinder(add_help=False)
    finder.add_argument("--json")
    finder.add_argument("--junit")
    try:
        found, rest = finder.parse_known_args(argv)
    except ValueError:
        return
    if _report_path_problem(found) is None and _surely_reports(found, rest):
        _write_reports(found, [report.error_row(REFUSED, f"the run was refused: {message}")])


def _refuse_interrupted(args) -> int:
    """Ctrl+C or SIGTERM before any file was checked (while a large tree was listed): one line
    and, as for a refused run, the reports as one error row, so that the previous run's are
    not taken for this one's."""
    message = "the run was interrupted before it checked any file"
    report.say(sys.stderr, f"{_prog()}: error: {message}\n")
    if _surely_reports(args, args.files):
        _write_reports(args, [report.error_row(UNFINISHED, message)])
    return 2


def _surely_reports(args, arguments: list[str]) -> bool:
    """Whether --json and --junit can be written without knowing the files checked: neither
    is a .blend (what a folder gives), nor a file that arguments name, nor both one file."""
    for path in (args.json, args.junit):
        if path and any(name.lower().endswith(".blend")
                        for name in (path, os.path.realpath(path))):
            return False
    return _reports_writable(args, [argument for argument in arguments
                                    if os.path.isfile(argument)])


def _reports_writable(args, files) -> bool:
    inputs = {_identity(path) for path in files}
    reports = [_identity(path) for path in (args.json, args.junit) if path]
    return inputs.isdisjoint(reports) and len(set(reports)) == len(reports)


def _usage_problem(args) -> str | None:
    """What makes the arguments unusable, past what argparse checks (None when they are fine)."""
    if not args.files:
        return "no files given"
    for flag, path in (("--save-markers", args.save_markers), ("--output-dir", args.output_dir)):
        if path == "":
            return f"{flag}: the path is empty (give a folder)"
        problem = path and _folder_problem(path)
        if problem:
            # Else every file's copy fails on its own, after its whole check.
            return f"{flag} {path}: {problem}"
    if args.output_dir and not args.write_expectations:
        return "--output-dir is where --write-expectations writes: give both"
    return None


def _report_path_problem(args) -> str | None:
    """Why --json or --junit could not be written, found before the run rather than after it.

    A missing folder is fine when it can be made (the report writer creates it, as a job
    array's first task writing reports/part-1.json expects): the nearest existing one counts.
    """
    for flag, path in (("--json", args.json), ("--junit", args.junit)):
        if path is None:
            continue
        if path == "":
            # Else a report that is silently not written (and a "folder" that is the parent of
            # the current one).
            return f"{flag}: the path is empty (give a file)"
        if os.path.isdir(path):
            return f"{flag} {path}: is a folder, not a file"
        if report.read_only(path):
            return f"{flag} {path}: is a read-only file (it is left as it is)"
        if report.is_stream(path):
            continue  # written into: its folder (/dev) need not be writable
        problem = _folder_problem(os.path.dirname(os.path.abspath(path)))
        if problem:
            return f"{flag} {path}: {problem}"
    return None


def _folder_problem(folder: str) -> str | None:
    """Why files cannot be written in folder (None when they can): the nearest existing path
    at or above it counts, since the missing folders are made."""
    folder = os.path.abspath(folder)
    while not os.path.lexists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        return f"{folder} is not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"cannot write in {folder} (permission denied)"
    return None


def _identity(path: str):
    """Which file path names, to compare paths by: its (st_dev, st_ino) when it exists, so that
    all names of one file (hard links, symbolic links) are one; else the path with its
    symbolic links resolved, where a new file would be made."""
    # stat() follows the links itself: realpath() takes a stat per component of the path,
    # round trips that made listing a deep tree on a network share several times slower.
    try:
        info = os.stat(path)
    except OSError:
        return os.path.realpath(path)
    return info.st_dev, info.st_ino


def _output_collision(files: list[str], copies: dict, args) -> str | None:
    """Why the outputs (copies and reports) cannot all be written: one would replace an input,
    or two would be written to the same file. All files count, not only this shard's: the
    other shards read theirs at the same time.

    An output at another name of an input's file counts as that input. Both writers (Blender's
    save and the report writer) write a temporary file and rename it to the path, so a link
    there is replaced, not written through; but an input named through a symbolic link to that
    path would then read the new file, and a copy named after an input is a mistake anyway."""
    inputs = {_identity(path): path for path in files}
    outputs = [("--json", args.json, "give --json another path"),
               ("--junit", args.junit, "give --junit another path")]
    for path, targets in copies.items():
        for kind, flag, hint in (
                ("markers", "--save-markers", "write the copies elsewhere: --save-markers DIR"),
                ("expectations", "--write-expectations",
                 "write the copies elsewhere: --output-dir DIR")):
            if targets[kind]:
                outputs.append((f"the {flag} copy of {path}", targets[kind], hint))
    written = {}
    for what, target, hint in outputs:
        if target is None:
            continue
        key = _identity(target)
        if key in inputs:
            return (f"{what} would overwrite the input {inputs[key]}; nothing was checked "
                    f"({hint})")
        if key in written:
            return (f"{what} and {written[key]} would both be written to {target}; nothing "
                    "was checked")
        written[key] = what
    return None


def _write_reports(args, rows) -> bool:
    """Write --json and --junit; one that fails is a one-line error and does not stop the
    other (returns whether both were written)."""
    ok = True
    for path, write, what in ((args.json, report.write_json, "JSON report"),
                              (args.junit, report.write_junit, "JUnit XML")):
        if not path:
            continue
        try:
            write(path, rows)
        except OSError as exc:
            report.say(sys.stderr, f"{_prog()}: error: could not write the {what} to {path}: "
                       f"{exc.strerror or exc}\n")
            ok = False
    return ok


def _merge(args) -> int:
    problem = _report_path_problem(args)
    if problem:
        return _refuse(problem)
    # Rows about reports (unreadable ones, refused or unfinished runs) apart from the files'.
    rows, about, first, disputed, taken = [], [], {}, set(), set()
    for path in args.reports:
        if _identity(path) in taken:
            continue  # one report given twice (by a glob and by name) is read once
        taken.add(_identity(path))
        try:
            read = report.read_json(path)
        except (OSError, ValueError) as exc:
            about.append(report.error_row(path, f"not a readable check report: {exc}"))
            continue
        for row in read:
            # A file in several reports (overlapping shards, `merge reports/*.json` that takes
            # the last merge's all.json too) is one file of the run, as in one run over them
            # all; reports that disagree about it leave no way to tell which is right. Each
            # refused or unfinished run stays an error of its own.
            if row["path"] in RUN_ROWS:
                about.append(row)
                continue
            # (By absolute path, as the rows are sorted below: "./a.blend" in one report and
            # "a.blend" in another are one file, which one run over both names checks once.)
            key = os.path.abspath(row["path"])
            seen = first.get(key)
            if seen is None:
                first[key] = (len(rows), path)
                rows.append(row)
            elif seen[0] not in disputed and _differ(rows[seen[0]], row):
                disputed.add(seen[0])
                rows[seen[0]] = report.error_row(
                    row["path"], f"the reports disagree about this file: {seen[1]}, {path}")
    # One run lists its files sorted by absolute path; shards interleave that list (and a glob
    # takes part-10 before part-2), so the files' rows are put back in that order (sorted as
    # written, "./scenes/a.blend" came before "/shots/b.blend"), those about reports after
    # them in the order given.
    rows.sort(key=lambda row: os.path.abspath(row["path"]))
    rows += about
    table = report.Table([row["path"] for row in rows], sys.stdout)
    for row in rows:
        table.row(row)
    table.summary(rows)
    written = _write_reports(args, rows)
    return max(report.exit_code(rows), 0 if written else 2)


def _differ(row, other) -> bool:
    """Whether two reports' rows of one file say different things (its name aside)."""
    return {**row, "path": None} != {**other, "path": None}


def _worker_command(options: dict) -> tuple[list[str], dict]:
    """How to start a checker process like this one (same Blender or same Python)."""
    env = dict(os.environ)
    if _in_blender_binary():
        import bpy

        command = [bpy.app.binary_path, "--background", "--factory-startup",
                   "--disable-autoexec", "-noaudio", "--python-exit-code", "2",
                   "--python", THIS_FILE, "--"]
    else:
        # This file, not `-m <package>.check`: its bootstrap finds the package wherever it
        # lies and whatever it is called (an import path set up at run time is not inherited).
        command = [sys.executable, THIS_FILE]
    return [*command, "--worker", json.dumps(options)], env


def _dying_with_this_process():
    """A preexec_fn binding a checker process to this one with Linux's parent-death signal:
    a checker killed outright (SIGKILL, the OOM killer) would leave processes hanging on a
    file or at start-up. Set between fork and exec, it covers a hang before any of our code
    runs in the new process. None where there is no prctl (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def bind():
        prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
        if os.getppid() != parent:  # this process died before the call: nothing would tell
            os._exit(1)

    return bind


class _Worker:
    """One checker process: tasks go in as JSON lines on its stdin, results come back as JSON
    lines on a pipe of their own (Blender prints to stdout, which goes to a log)."""

    def __init__(self, command, env):
        read_fd, write_fd = os.pipe()
        log = None
        try:
            # Not one of 0, 1, 2, which this process may have been started without (`<&- >&-
            # 2>&-`): the new process's stdin, stdout and stderr would replace its end of the
            # pipe, its rows would go to its log, and the run would wait for them for ever.
            if write_fd <= 2:
                import fcntl  # POSIX, as pass_fds is

                write_fd, low = fcntl.fcntl(write_fd, fcntl.F_DUPFD_CLOEXEC, 3), write_fd
                os.close(low)
            log = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the process
            self.proc = subprocess.Popen(
                [*command, "--result-fd", str(write_fd)], stdin=subprocess.PIPE, stdout=log,
                stderr=subprocess.STDOUT, pass_fds=(write_fd,), env=env, cwd=ROOT,
                preexec_fn=_dying_with_this_process())
        except BaseException:
            # Out of file descriptors or processes: the run goes on with the workers it has
            # (see _Pool.run), so this one must leave nothing open.
            os.close(read_fd)
            if log is not None:
                log.close()
            raise
        finally:
            os.close(write_fd)
        self.log = log
        self.fd = read_fd
        self.buffer = b""
        self.ready = False
        self.blender = None  # its Blender's version, once ready
        self.task = None
        self.since = time.monotonic()  # when it started, then when it got its file
        self.timed_out = False

    def send(self, task):
        self.task, self.since = task, time.monotonic()
        # If it died, the end of its result pipe reports that.
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.write((json.dumps(task) + "\n").encode())
            self.proc.stdin.flush()

    def close_input(self):
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.close()

    def messages(self, data: bytes):
        self.buffer += data
        *lines, self.buffer = self.buffer.split(b"\n")
        return [json.loads(line) for line in lines if line.strip()]

    def death(self) -> str:
        """Why the process ended, with the last lines it printed (on one line)."""
        try:
            code = self.proc.wait(EXIT_WAIT)
            lingered = ""
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
            lingered = f"it closed its result pipe but was still running {EXIT_WAIT:g} s later; "
        size = self.log.seek(0, os.SEEK_END)
        self.log.seek(max(0, size - LOG_TAIL))
        lines = [" ".join(line.split()) for line in
                 self.log.read().decode(errors="replace").splitlines() if line.strip()]
        self.log.close()
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        tail = " | ".join(lines[-LOG_LINES:])[-LOG_CHARS:]
        return lingered + how + (f"; it last printed: {tail}" if tail else "")


class _Pool:
    """Up to `jobs` workers; each gets the next file when it has sent the last one's row."""

    def __init__(self, options, jobs, isolate, timeout):
        self.command, self.env = _worker_command(options)
        self.jobs, self.isolate, self.timeout = jobs, isolate, timeout
        self.startup = max(timeout, MIN_STARTUP)

    def _deadline(self, worker) -> float | None:
        """When worker is overdue: --timeout after it got its file, the start-up bound after
        it started if it is not ready yet; None when it is waiting for nothing (or killed)."""
        if worker.timed_out:
            return None
        if worker.task:
            return worker.since + self.timeout
        if not worker.ready:
            return worker.since + self.startup
        return None

    def _wait(self, workers) -> float | None:
        """How long to wait for a worker: until the nearest deadline, if any."""
        deadlines = [d for d in map(self._deadline, workers) if d is not None]
        if not deadlines:
            return None
        # Capped: the selector takes no wait as long as --timeout inf (no limit) or 1e12.
        return min(max(0.0, min(deadlines) - time.monotonic()), MAX_WAIT)

    def run(self, tasks: collections.deque, done) -> None:
        selector = selectors.DefaultSelector()
        workers: list[_Worker] = []
        failed_starts = 0  # since a process last became ready

        def give_up(why):
            while tasks:
                task = tasks.popleft()
                done(task["index"], report.error_row(
                    task["display"], f"could not start a checker process ({why})"))

        def start() -> bool:
            try:
                worker = _Worker(self.command, self.env)
            except OSError as exc:
                # Too many open files or processes (a --jobs beyond the limits): fewer
                # processes check the files; with none left, no file can be checked.
                why = f"{exc.strerror or exc}"
                if not workers:
                    give_up(why)
                else:
                    report.say(sys.stderr, f"{_prog()}: note: checking with {len(workers)} "
                               f"processes, not {self.jobs}: another could not start ({why})\n")
                return False
            selector.register(worker.fd, selectors.EVENT_READ, worker)
            workers.append(worker)
            return True

        def feed(worker):
            if tasks:
                worker.send(tasks.popleft())
            if self.isolate or not tasks:
                worker.close_input()  # the worker ends after its last row

        def ended(worker):
            nonlocal failed_starts
            selector.unregister(worker.fd)
            os.close(worker.fd)
            workers.remove(worker)
            why = worker.death()
            if worker.timed_out:
                why = (f"timed out after {self.timeout:g} s; killed" if worker.task else
                       f"it did not start within {self.startup:g} s; killed")
            if worker.task:
                row = report.error_row(
                    worker.task["display"],
                    f"the checker process ended while checking this file ({why})"
                    + _newer_writer(worker.task["path"], worker.blender, "; it was "))
                # The time it took (JUnit's): a file that timed out after 600 s took 600 s.
                row["_seconds"] = time.monotonic() - worker.since
                done(worker.task["index"], row)
            if not worker.ready:
                failed_starts += 1
                # Two starts in a row failed (no bpy, a broken add-on, a start-up that hangs)
                # and no working process is left to take the files: nor will the next one
                # come up, and restarting for ever would never end the run.
                if failed_starts >= 2 and not any(w.ready for w in workers):
                    give_up(why)
            if tasks and len(workers) < self.jobs:
                start()

        try:
            for _ in range(min(self.jobs, len(tasks))):
                if not start():
                    break
            while workers:
                for key, _ in selector.select(timeout=self._wait(workers)):
                    worker = key.data
                    data = os.read(worker.fd, 1 << 16)
                    if not data:
                        ended(worker)
                        continue
                    for message in worker.messages(data):
                        if message.get("ready"):
                            worker.ready, worker.blender = True, tuple(message["blender"])
                            failed_starts = 0
                            feed(worker)
                            continue
                        task, worker.task = worker.task, None
                        done(task["index"], message)
                        if not self.isolate:
                            feed(worker)
                now = time.monotonic()
                for worker in workers:
                    deadline = self._deadline(worker)
                    if deadline is not None and now >= deadline:
                        worker.timed_out = True
                        worker.proc.kill()  # its pipe's end then reports the file
                    elif not tasks and not worker.ready and worker.proc.poll() is None:
                        # Still starting with no file left for it: it holds none, and one that
                        # hangs would keep the run waiting for its start-up bound.
                        worker.proc.kill()
        finally:
            for worker in workers:
                worker.proc.kill()
                worker.proc.wait()
                os.close(worker.fd)
                worker.log.close()


# ------------------------------------------------------------------------------ the worker


def _worker(options: dict, result_fd: int | None) -> int:
    """Check the files named on stdin (JSON tasks) and send one JSON row each to result_fd.

    Ends with os._exit: a bpy module that loaded certain files can hang in its exit handlers,
    and everything worth keeping has been sent by then.
    """
    out = os.fdopen(result_fd if result_fd is not None else sys.stdout.fileno(), "w",
                    encoding="utf-8", closefd=result_fd is not None)
    import bpy

    _distrust_scripts(bpy)
    from . import register

    register()
    out.write(json.dumps({"ready": True, "blender": list(bpy.app.version)}) + "\n")
    out.flush()
    tasks = (json.loads(line) for line in sys.stdin if line.strip())
    for task in tasks:
        row = check_file(task["path"], options, display=task.get("display"),
                         markers=task.get("markers"), expectations=task.get("expectations"))
        out.write(json.dumps(row, allow_nan=False) + "\n")
        out.flush()
    out.close()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _distrust_scripts(bpy):
    prefs = bpy.context.preferences.filepaths
    # use_scripts=False on every open is the guard; the preference is switched off as well so
    # that nothing that reloads a file with the preference's default can run a script.
    prefs.use_scripts_auto_execute = False
    # Copies are written next to other files: no FILE.blend1 backups of a previous copy.
    prefs.save_version = 0


class CheckError(Exception):
    """A file that cannot be checked (its row becomes an error with this reason)."""


def check_file(path: str, options: dict, *, display: str | None = None,
               markers: str | None = None, expectations: str | None = None) -> dict:
    """The report row of one file (needs bpy; replaces the open file)."""
    import bpy

    row = report.new_row(display or path)
    started = time.perf_counter()
    try:
        if not os.access(path, os.R_OK):
            raise CheckError("not readable (permission denied)")
        if os.path.getsize(path) == 0:
            # A copy that failed halfway: Blender's "File format is not supported" would send
            # the user to its format.
            raise CheckError("empty file (0 bytes)")
        bpy.context.preferences.filepaths.use_scripts_auto_execute = False
        newer = _newer_writer(path, bpy.app.version)
        try:
            _open(bpy, path)
        except RuntimeError as exc:
            raise CheckError(_blender_message(exc) + (f"; it was {newer}" if newer else "")
                             ) from None
        _leave_edit_mode(bpy)
        _check_scene(bpy, row, options, markers, expectations, path)
        if newer and row["status"] != "error":
            # Read, but maybe not all of it: Blender warns of loss of data in such a file.
            row["_note"] = "; ".join(filter(None, (newer, row["_note"])))
    except CheckError as exc:
        row.update(status="error", error=str(exc))
    except Exception as exc:
        traceback.print_exc()  # into the worker's log, for whoever debugs the checker
        row.update(status="error", error=f"checker failed: {type(exc).__name__}: {exc}")
    row["_seconds"] = time.perf_counter() - started
    return report.clean(row)


def _newer_writer(path: str, blender, prefix: str = "") -> str:
    """"written by Blender X.Y, newer than this Blender A.B.C" (after prefix) when the file's
    header names a newer Blender than blender (a version tuple), else "": a newer file can
    crash an older Blender (4.x files crash 3.4) or be refused as "not a blend file" (5.0's),
    which alone would send the user looking for a broken file."""
    written = _written_by(path)
    if written is None or blender is None or written <= tuple(blender[:2]):
        return ""
    return (f"{prefix}written by Blender {written[0]}.{written[1]}, newer than this Blender "
            + ".".join(map(str, blender)))


def _written_by(path: str) -> tuple[int, int] | None:
    """The (major, minor) version of the Blender that wrote the .blend file at path, from its
    header, also in a gzip or zstd compressed file; None when it cannot be told."""
    try:
        with open(path, "rb") as f:
            start = f.read(64)
        if start.startswith(GZIP_MAGIC):
            with gzip.open(path) as f:
                start = f.read(32)
        elif start.startswith(ZSTD_MAGIC):
            start = _zstd_start(path, start)
    # A broken file is for Blender to name (gzip.BadGzipFile is an OSError; IndexError: a
    # zstd frame cut short).
    except (OSError, EOFError, zlib.error, IndexError):
        return None
    found = BLEND_HEADER.match(start)
    if not found:
        return None
    version = int(found[1] or found[2])
    return version // 100, version % 100


def _zstd_start(path: str, data: bytes) -> bytes:
    """The first bytes of the zstd-compressed file at path, whose first 64 are data: through
    the zstandard module, which the bpy wheels require, where there is one; else as far as
    _zstd_raw_start can tell without decoding (Python has no zstd before 3.14). A file from
    3.4 saved compressed by 4.5 codes the header's bytes in its first block, so that 4.5 took
    a 5.0 file for none newer, and 3.4 crashed on a 4.5 one without saying why."""
    try:
        import zstandard
    except ImportError:
        return _zstd_raw_start(data)
    try:
        with open(path, "rb") as f, zstandard.ZstdDecompressor().stream_reader(
                f, read_across_frames=True) as reader:
            return reader.read(32)
    except zstandard.ZstdError:  # a broken file, for Blender to name
        return b""


def _zstd_raw_start(data: bytes) -> bytes:
    """The first bytes of what a zstd frame holds, if its first block keeps them as they are:
    a raw block, or a compressed one whose literals are raw, as in the small first frame that
    Blender 4.5 and 5.0 write (the first bytes of a frame are always literals: there is
    nothing before them to repeat). Else b"": 3.4 to 4.2 compress the header with what
    follows (no supported Blender is older than they are)."""
    descriptor = data[4]
    single, sizes = descriptor >> 5 & 1, (0, 2, 4, 8)[descriptor >> 6]
    at = 5 + (1 - single) + (0, 1, 2, 4)[descriptor & 3] + (sizes or single)
    block = int.from_bytes(data[at:at + 3], "little")
    at += 3
    if block >> 1 & 3 == 0:  # a raw block
        return data[at:]
    if block >> 1 & 3 != 2 or data[at] & 3 != 0:  # not compressed, or literals not raw
        return b""
    return data[at + (1, 2, 1, 3)[data[at] >> 2 & 3]:]


# A view layer name that no file is expected to hold (see _open).
_NO_VIEW_LAYER = f"Cone Hits checker {os.getpid()}: none"


def _open(bpy, path):
    """Open path without its UI, in the view layer it was saved in.

    Without the file's UI, Blender keeps the window's view layer when the file's scene has one
    of that name, and only else takes the file's own: every file was checked in the view layer
    named like that of the file opened before it in the same process (or the startup's
    "ViewLayer"), so that one file's result depended on which files a checker process had
    opened, and a --jobs or --shard run could disagree with another on it."""
    window = bpy.context.window
    layer = window.view_layer if window is not None else None
    if layer is not None:
        # (The file it is renamed in is closed now, never saved: nothing to restore.)
        layer.name = _NO_VIEW_LAYER
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)


def _leave_edit_mode(bpy):
    """A file saved in edit mode opens in it, even with load_ui=False, and the line reader then
    takes only the selected edges of the mesh being edited: check every edge, in object mode."""
    if bpy.context.mode == "OBJECT":
        return
    view_layer = bpy.context.view_layer
    active = view_layer.objects.active
    try:
        if bpy.ops.object.mode_set.poll():
            bpy.ops.object.mode_set(mode="OBJECT")
        elif active is not None and hasattr(bpy.context, "temp_override"):
            with bpy.context.temp_override(active_object=active, object=active):
                bpy.ops.object.mode_set(mode="OBJECT")
        elif active is not None:
            bpy.ops.object.mode_set({"active_object": active, "object": active}, mode="OBJECT")
    except RuntimeError as exc:
        raise CheckError(f"saved in {bpy.context.mode} mode, which could not be left: "
                         f"{_blender_message(exc)}") from None
    if bpy.context.mode != "OBJECT":
        raise CheckError(f"saved in {bpy.context.mode} mode, which could not be left")


def _blender_message(exc: RuntimeError) -> str:
    # "Error: Loading "x" failed: Failed to read blend file "x": Missing DNA block\n"
    text = " ".join(str(exc).split())
    return text.removeprefix("Error: ") or "Blender could not read the file"


def _check_scene(bpy, row, options, markers_path, expectations_path, path):
    import numpy as np

    from .cones import DRAWN_TYPES, not_lines, split_selection
    from .lines import read_lines
    from .raycast import verify_pairs
    from .solve import solve

    _refuse_missing_links(bpy)
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    objects = list(bpy.context.view_layer.objects)
    names = _enabled_in_viewports(bpy.context.view_layer)
    enabled = [obj for obj in objects if obj.name_full in names]
    cones, bad, others = split_selection(enabled, depsgraph)
    where = "in the scene"
    if options.get("collection"):
        collection = _collection(bpy, scene, options["collection"])
        members = {obj.name_full for obj in collection.all_objects}
        others = [obj for obj in others if obj.name_full in members]
        where = f"in collection {collection.name_full!r}"
        if members and not members & names:
            # Its lines are there, only not checked: "no lines" sent the user to look for them.
            where += (f" (its objects are not in view layer {bpy.context.view_layer.name!r}: "
                      "excluded or disabled in viewports)")
    batches, skipped = read_lines(others, depsgraph, edge_mode=options["edge_mode"],
                                  empty_mode=options["empty_mode"],
                                  empty_axis=options["empty_axis"])
    skipped = collections.Counter(skipped) + not_lines(
        obj for obj in others if obj.type in DRAWN_TYPES)
    try:
        expected, unreadable = _expectations(scene), None
    except CheckError as exc:
        # Still an error, but after the copies: --write-expectations is how it gets repaired.
        expected, unreadable = None, exc
    notes = []
    if len(bpy.data.scenes) > 1:
        # Only the scene the file opens in is checked: say which, so that a wrong one is seen.
        notes.append(f"checked only the active scene {scene.name!r} of {len(bpy.data.scenes)}")
    notes += _background_note(scene)
    if len(scene.view_layers) > 1:
        # Likewise its view layer (the one it was saved in), which decides what is excluded.
        notes.append(f"checked only the view layer {bpy.context.view_layer.name!r} of "
                     f"{len(scene.view_layers)}")
    if len(enabled) < len(objects):
        notes.append(f"skipped {len(objects) - len(enabled)} objects disabled in viewports")
    notes += [f"skipped cone {text}" for text in bad]
    if bpy.app.autoexec_fail:
        # Blender noticed Python in the file that would have run if scripts were trusted.
        notes.append(f"its Python was not run ({bpy.app.autoexec_fail_message[:80]})")
    notes += [f"skipped {count} {reason}" for reason, count in sorted(skipped.items())]
    notes += _instances_note(depsgraph, names)
    row.update(cones=len(cones), lines=sum(len(b) for b in batches))
    counts = {c.obj_name: 0 for c in cones}
    table = None
    # Each number is set once it is measured: should the raycast fail (out of memory with a
    # huge --proxy-sides), the error row keeps null, not a 0 that reads as measured.
    if cones and batches:
        table = solve(cones, batches)
        row["hits"] = len(table)
        per_cone = np.bincount(table.cone, minlength=len(cones))
        counts = {c.obj_name: int(n) for c, n in zip(cones, per_cone, strict=True)}
        results = verify_pairs(cones, batches, depsgraph, hits=table,
                               proxy_sides=options["proxy_sides"],
                               tolerance_scale=options["tolerance_scale"])
        _raycast_summary(row, results)
    else:
        row.update(hits=0, raycast_hits=0, grazing=0)
        notes.insert(0, "nothing to check: " + (
            "no cones in the scene" if not cones else f"no lines {where}"))
    if expected is not None:
        unseen = [name for name in expected if name not in counts]
        row["mismatches"] += _count_mismatches(
            counts, expected, _why_not_cones(bpy, unseen, objects, names, depsgraph))
    if row["mismatches"]:
        row["status"] = "fail"
    row["_note"] = "; ".join(notes) or None
    if expectations_path:
        _save_copy(bpy, path, expectations_path, scene, counts=counts)
    if markers_path:
        _save_copy(bpy, path, markers_path, scene, hits=(table, cones, batches),
                   marker_type=options["marker_type"])
    if unreadable is not None:
        raise unreadable


def _background_note(scene) -> list[str]:
    """The note on the objects of the scene's background set (and its set's set), if any: the
    viewport shows them, but like the operator (which cannot select them) the checker does not
    read them, and a beam there crossing a cone read "pass" without a word."""
    sets, seen = [], {scene.name_full}
    while scene.background_set is not None and scene.background_set.name_full not in seen:
        scene = scene.background_set
        seen.add(scene.name_full)
        sets.append(scene)
    count = sum(len(s.objects) for s in sets)
    if not count:
        return []
    names = ", ".join(repr(s.name_full) for s in sets)
    return [f"not checked: {count} object{'s' if count != 1 else ''} of the background "
            f"set{'s' if len(sets) > 1 else ''} {names}"]


def _instances_note(depsgraph, enabled: set[str]) -> list[str]:
    """The note on the objects that instancers place (collection instances, particle systems,
    Geometry Nodes, vertex and face instancing), if any: the operator does not read them, so
    neither does the checker (a stored count is a count of the operator's markers), and a cone
    or line among them is not checked. Said, so that a pass is not taken for theirs."""
    from .lines import placed_by

    made = placed_by(depsgraph, enabled)
    if not made:
        return []
    count, names = sum(made.values()), sorted(made)
    listed = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return [f"not checked: {count} instanced object{'s' if count != 1 else ''} (made by "
            f"{listed}; instances are not expanded)"]


def _collection(bpy, scene, name):
    """The collection --collection NAME names: the one of that name (as Blender stored it, cut
    to its ID name limit), else the one whose name_full it is ("Set [set.blend]": a linked one,
    which a local one may share a name with), else the scene's own collection, which the
    Outliner shows by its name ("Scene Collection") but bpy.data.collections does not hold.
    A name that several collections share is an error naming them: picking one would check
    other lines than the user meant."""
    from . import markers

    stored = markers.stored_name(name)
    named = [c for c in bpy.data.collections if c.name == stored]
    if len(named) > 1:
        raise CheckError(f"collection name {name!r} is ambiguous: give one of "
                         + ", ".join(repr(c.name_full) for c in named))
    if not named:
        named = [c for c in bpy.data.collections if c.name_full == name]
    if not named and name == scene.collection.name:
        named = [scene.collection]
    if not named:
        raise CheckError(f"no collection named {name!r}")
    return named[0]


def _enabled_in_viewports(view_layer) -> set[str]:
    """The name_full of each object enabled in viewports: its own monitor icon on, and in a
    collection reached from the scene's master collection through collections that are
    neither disabled in viewports nor excluded from the view layer.

    Whether the depsgraph evaluates an object is no test: Blender evaluates a disabled object
    that another one depends on (a parent, a constraint target, a Boolean modifier's cutter),
    and such helpers are not part of the scene as the viewport shows it. A disabled object
    that is not evaluated has no trustworthy matrix_world either (the identity after loading
    in 4.x, the saved one in 3.4). Hidden objects (the eye icon: hide_get(), a layer
    collection's hide_viewport) are enabled and checked."""
    names, stack = set(), [view_layer.layer_collection]
    while stack:
        layer = stack.pop()
        names.update(obj.name_full for obj in layer.collection.objects if not obj.hide_viewport)
        stack.extend(child for child in layer.children
                     if not child.exclude and not child.collection.hide_viewport)
    return names


def _refuse_missing_links(bpy):
    """A file whose linked libraries (or objects in them) cannot be loaded has placeholders
    in their place: an error, since what it shows is not the scene."""
    from .lines import library_missing, library_path

    libraries = []
    for library in bpy.data.libraries:
        if library_missing(library):
            where = library_path(library)
            libraries.append(library.filepath + (f" ({where})" if where != library.filepath
                                                 else ""))
    if libraries:
        raise CheckError("linked librar" + ("y" if len(libraries) == 1 else "ies")
                         + " not found: " + ", ".join(libraries))
    objects = _missing_linked_objects(bpy)
    if objects:
        raise CheckError("linked objects missing from their libraries: " + ", ".join(objects))


def _missing_linked_objects(bpy) -> list[str]:
    """The name_full of each linked object that its library (a file that exists) no longer
    holds, e.g. renamed or deleted there since the file linked it."""
    from .lines import library_path

    linked = [obj for obj in bpy.data.objects if obj.library is not None]
    if "is_missing" in bpy.types.ID.bl_rna.properties:
        return [obj.name_full for obj in linked if obj.is_missing]
    # Blender 3.4 has no ID.is_missing, and says nothing: such an object becomes a placeholder
    # empty at the origin, which would be checked as a line. Ask each library which objects it
    # holds; load() without a request reads only the names, linking and running nothing.
    held, missing = {}, []
    for obj in linked:
        path = library_path(obj.library)
        if path not in held:
            try:
                with bpy.data.libraries.load(path) as (data_from, _):
                    held[path] = set(data_from.objects)
            except OSError as exc:
                raise CheckError(f"linked library cannot be read: {obj.library.filepath} "
                                 f"({path}): {exc}") from None
        if obj.name not in held[path]:
            missing.append(obj.name_full)
    return missing


def _expectations(scene):
    text = scene.get(EXPECTED_KEY)
    if text is None:
        return None
    try:
        expected = json.loads(text, object_pairs_hook=report.without_repeats)
    except report.RepeatedKey as exc:
        # Which of the two counts was meant cannot be told.
        raise CheckError(f"scene[{EXPECTED_KEY!r}] gives the cone {exc.key!r} twice "
                         f"({exc.first!r} and {exc.last!r})") from None
    except (TypeError, ValueError, RecursionError) as exc:  # RecursionError: nested too deep
        raise CheckError(f"scene[{EXPECTED_KEY!r}] is not a JSON string: {exc}") from None
    if not (isinstance(expected, dict)
            and all(isinstance(v, int) and not isinstance(v, bool) for v in expected.values())):
        raise CheckError(f"scene[{EXPECTED_KEY!r}] is not a JSON object of cone names to hit "
                         "counts")
    return expected


def _why_not_cones(bpy, wanted, objects, enabled: set[str], depsgraph) -> dict[str, str]:
    """Why each of the names in wanted (expected cones that the scene has no cone of) is none:
    the fit's or the type's reason, disabled, not in the view layer, no such object. A cone
    that a modifier or an edit made no cone is checked as lines, and its count's mismatch alone
    would not say so."""
    from .cones import NotACone, read_cone

    in_layer = {obj.name_full: obj for obj in objects}
    in_file = {obj.name_full for obj in bpy.data.objects}
    why = {}
    for name in wanted:
        obj = in_layer.get(name)
        if obj is None:
            why[name] = ("not in the view layer: in an excluded collection or not in this scene"
                         if name in in_file else "no object has that name")
        elif name not in enabled:
            why[name] = "disabled in viewports"
        else:
            try:
                read_cone(obj, depsgraph)
            except NotACone as exc:
                why[name] = str(exc)
    return why


def _count_mismatches(counts: dict, expected: dict, why: dict) -> list[dict]:
    """One mismatch per cone whose count differs from its expectation; why: name -> why an
    expected cone is not one (_why_not_cones)."""
    mismatches = []
    for name in sorted(set(counts) | set(expected)):
        found, wanted = counts.get(name), expected.get(name)
        if found == wanted:
            continue
        if found is None:
            message = f"cone {name!r} is expected ({wanted} hits) but is not a cone in the scene"
            if name in why:
                message += f" ({why[name]})"
        elif wanted is None:
            message = f"cone {name!r} has {found} hits and no stored expectation"
        else:
            message = f"cone {name!r} has {found} hits, expected {wanted}"
        mismatches.append({"check": "expected_hits", "cone": name, "expected": wanted,
                           "hits": found, "message": message})
    return mismatches


def _raycast_summary(row, results):
    row["raycast_hits"] = sum(r.raycast_hits for r in results)
    row["grazing"] = sum(r.grazing for r in results)
    compared = [r for r in results if r.matched or r.out_of_tolerance]
    if compared:
        worst = max(compared, key=lambda r: r.max_deviation)
        row["max_deviation"], row["tolerance"] = worst.max_deviation, worst.tolerance
    for r in results:
        if r.ok:
            continue
        bad = len(r.mismatches)
        row["mismatches"].append({
            "check": "raycast", "cone": r.cone, "source": r.source, "sides": r.sides,
            "matched": r.matched, "out_of_tolerance": r.out_of_tolerance,
            "unmatched_analytic": r.unmatched_analytic, "unmatched_raycast": r.unmatched_raycast,
            "max_deviation": r.max_deviation, "tolerance": r.tolerance,
            "worst_ratio": r.worst_ratio, "lines": r.mismatches[:MAX_LINES_LISTED],
            "message": f"cone {r.cone!r} x {r.source!r}: {bad} of {r.lines} lines disagree "
            f"with the raycast ({r.out_of_tolerance} hits out of tolerance, "
            f"{r.unmatched_analytic} analytic and {r.unmatched_raycast} raycast hits "
            "unmatched)"})


def _save_copy(bpy, original, target, scene, *, counts=None, hits=None, marker_type="EMPTY"):
    """Write a copy of the open file at target with the expectations or the markers added.

    The expectations are put back as they were afterwards, so that the markers copy written
    next has the scene's own. The markers replace the add-on's earlier ones, as the operator's
    Replace does, and stay in the open file (written last, and the next file checked replaces
    the open one)."""
    if os.path.exists(target) and os.path.samefile(target, original):
        raise CheckError(f"refusing to overwrite the original with a copy: {target}")
    if report.read_only(target):
        # Blender's save renames a new file over it, which the folder's permission allows.
        raise CheckError(f"could not write the copy {target}: it is a read-only file (left as "
                         "it is)")
    try:
        os.makedirs(os.path.dirname(target), exist_ok=True)
    except OSError as exc:
        raise CheckError(f"could not write the copy {target}: {exc.strerror or exc} "
                         f"({exc.filename})") from None
    from . import markers
    from .properties import DEFAULT_COLLECTION

    if counts is not None:
        previous = scene.get(EXPECTED_KEY)
        # A group or array property (a broken expectation) is a view into the scene, freed
        # once replaced: keep a copy to put back.
        if hasattr(previous, "to_dict"):
            previous = previous.to_dict()
        elif hasattr(previous, "to_list"):
            previous = previous.to_list()
        scene[EXPECTED_KEY] = json.dumps(counts, sort_keys=True)
        _save(bpy, target)
        if previous is None:
            del scene[EXPECTED_KEY]
        else:
            scene[EXPECTED_KEY] = previous
        return
    table, cones, batches = hits
    collection = markers.ensure_collection(scene, DEFAULT_COLLECTION)
    # As the operator's Replace: the strays of a deleted collection first, as they hold the
    # names the new markers take (which would end in .001 beside them).
    markers.remove(markers.strays(scene))
    markers.clear(collection)
    if table is not None and len(table):
        if marker_type == "VERTICES":
            markers.add_vertices(table, cones, batches, collection)
        else:
            markers.add_empties(table, cones, batches, collection)
    _save(bpy, target)


def _save(bpy, target):
    try:
        bpy.ops.wm.save_as_mainfile(filepath=target, copy=True)
    except RuntimeError as exc:  # a full disk, a folder in the way
        raise CheckError(f"could not write the copy {target}: {_blender_message(exc)}") from None


if __name__ == "__main__":
    sys.exit(main())

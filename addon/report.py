"""The batch checker's reports: the text table, the JSON report and JUnit XML (no bpy).

A row is one checked file, a dict with exactly the keys of ROW_KEYS (the JSON format is public):

    path, status ("pass" | "fail" | "error"), error (reason or None), cones, lines, hits,
    raycast_hits, max_deviation, tolerance, grazing, mismatches (list of dicts, each naming its
    "cone" and the "check" that failed: "expected_hits" or "raycast")

plus private keys starting with "_" that only the text and JUnit outputs use (_note: what was
left out, or why there was nothing to check; _seconds: time spent on the file). They are left
out of the JSON, so a merged report (read back from JSON) simply has no notes or times.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import signal
import stat
import threading
import unicodedata
import xml.etree.ElementTree as ET

ROW_KEYS = ("path", "status", "error", "cones", "lines", "hits", "raycast_hits",
            "max_deviation", "tolerance", "grazing", "mismatches")
STATUSES = ("pass", "fail", "error")
# An error outranks a fail: a file that could not be checked may hide any number of wrong
# answers, so CI must see "broken input" before "wrong answer".
EXIT_CODES = {"pass": 0, "fail": 1, "error": 2}
# What XML 1.0 does not allow in a document at all (not even escaped): most C0 controls,
# surrogates and the non-characters U+FFFE, U+FFFF.
XML_FORBIDDEN = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
# Control characters made visible in the text table (a terminal would act on them), with the
# line and paragraph separators, which Python's splitlines() and log viewers take for line
# ends, and the bidirectional formatting characters, which show the rest of a row (its
# numbers, its status) reversed or reordered.
INVISIBLE = "\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u2028-\u202e\u2066-\u2069"
CONTROL = re.compile(f"[{INVISIBLE}]")
# What printable_name() spells out: those characters and a backslash, but not the one
# starting the \xff of a byte that is not UTF-8 (displayable(): always 80 to ff, lower case).
NAME_SPELLED = re.compile(f"[{INVISIBLE}]|\\\\(?!x[89a-f][0-9a-f])")


def displayable(text: str) -> str:
    """text (a file name, or a message quoting one) as printable Unicode: the bytes of a name
    that are not UTF-8 (Python holds them as lone surrogates) become backslash escapes such as
    \\xff, so the text can be written to any UTF-8 stream, JSON or XML without an error."""
    try:
        data = os.fsencode(text)
    except UnicodeEncodeError:
        data = text.encode("utf-8", "surrogatepass")
    return data.decode("utf-8", "backslashreplace")


def new_row(path: str) -> dict:
    return {"path": displayable(path), "status": "pass", "error": None, "cones": None,
            "lines": None, "hits": None, "raycast_hits": None, "max_deviation": None,
            "tolerance": None, "grazing": None, "mismatches": []}


def error_row(path: str, reason: str) -> dict:
    row = new_row(path)
    row.update(status="error", error=displayable(reason))
    return row


def summary(rows: list[dict]) -> dict:
    count = {status: sum(row["status"] == status for row in rows) for status in STATUSES}
    return {"files": len(rows), "passed": count["pass"], "failed": count["fail"],
            "errors": count["error"]}


def exit_code(rows: list[dict]) -> int:
    return max((EXIT_CODES[row["status"]] for row in rows), default=0)


# ---------------------------------------------------------------------------------------- JSON


def public(row: dict) -> dict:
    return {key: row[key] for key in ROW_KEYS}


def write_json(path: str, rows: list[dict]) -> None:
    report = {"files": [public(row) for row in rows], "summary": summary(rows)}
    _write_atomically(path, json.dumps(report, indent=1, allow_nan=False) + "\n")


def read_json(path: str) -> list[dict]:
    """The rows of a report written by write_json (ValueError when it is not one)."""
    with open(path, encoding="utf-8") as f:
        try:
            report = json.load(f, object_pairs_hook=without_repeats)
        except RecursionError:
            raise ValueError(f"{path}: nested too deeply to be a report") from None
    if not isinstance(report, dict) or not isinstance(report.get("files"), list):
        raise ValueError(f"{path}: not a cone-hits check report (no 'files' list)")
    rows = report["files"]
    for row in rows:
        problem = _row_problem(row)
        if problem:
            raise ValueError(f"{path}: {problem}: {row!r:.200}")
    # Every report has its summary, which counts its rows: {"files": []} alone (any JSON with
    # an empty list of that name) merged as a report of no files, and a hand-edited status
    # would merge unlike what the report's own summary says.
    counted = summary(rows)
    if report.get("summary") != counted:
        raise ValueError(f"{path}: its 'summary' {report.get('summary')!r:.200} is not that of "
                         f"its files {counted}")
    return rows


class RepeatedKey(ValueError):
    """A JSON object giving one key twice, which json.load would take silently, keeping the
    last value (a report row saying "error", then "pass", would merge as a pass)."""

    def __init__(self, key, first, last):
        super().__init__(f"the key {key!r} is given twice ({first!r} and {last!r})")
        self.key, self.first, self.last = key, first, last


def without_repeats(pairs: list) -> dict:
    """json.load's object_pairs_hook refusing a key given twice (RepeatedKey)."""
    seen = {}
    for key, value in pairs:
        if key in seen:
            raise RepeatedKey(key, seen[key], value)
        seen[key] = value
    return seen


def _row_problem(row) -> str | None:
    """What makes row no row of a report (None when it is one): the table and the JUnit XML
    format every field, so a hand-edited or foreign report must fail here, as one error row,
    not with a traceback halfway through the merge."""
    if not isinstance(row, dict):
        return "a row is not an object"
    missing = [key for key in ROW_KEYS if key not in row]
    if missing:
        return f"a row lacks {missing}"
    if not isinstance(row["path"], str) or row["status"] not in STATUSES:
        return "a row lacks a path or a valid status"
    if not (row["error"] is None or isinstance(row["error"], str)):
        return "a row's error is not a string"
    for key in ("cones", "lines", "hits", "raycast_hits", "grazing", "max_deviation",
                "tolerance"):
        value = row[key]
        # json.load takes NaN and Infinity, which write_json (strict JSON) would refuse.
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not (value is None or (number and math.isfinite(value))):
            return f"a row's {key} is not a finite number"
    if (row["max_deviation"] is None) != (row["tolerance"] is None):
        return "a row has one of max_deviation and tolerance"
    if not isinstance(row["mismatches"], list) or not all(
            isinstance(m, dict) and isinstance(m.get("cone"), str)
            and isinstance(m.get("message"), str) for m in row["mismatches"]):
        return "a row's mismatches are not a list of objects with a cone and a message"
    return None


def read_only(path: str) -> bool:
    """Whether path is an existing file that is not to be written: this process may not write
    it, or its mode gives nobody write permission (0444). The rename of _write_atomically
    needs only the folder's permission, and root may write any file: a report that someone
    made read-only would be replaced."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (mode & 0o222 and os.access(path, os.W_OK))


def is_stream(path: str) -> bool:
    """Whether path leads to something that is neither a file nor a folder, a device or a pipe
    (/dev/null, a FIFO), or is or links through a name of /dev or /proc (/dev/stdout ->
    /proc/self/fd/1, also when stdout is redirected to a file): a report is written into it."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) or _through_system_names(path)


def _through_system_names(path: str) -> bool:
    # Renamed over, a file open in this process (its stdout) would be replaced by another, and
    # what it prints after would go to a deleted file; for root, /dev/stdout itself would.
    for _ in range(40):  # the kernel's limit on links followed
        path = os.path.abspath(path)
        if path.startswith(("/dev/", "/proc/")):
            return True
        if not os.path.islink(path):
            return False
        path = os.path.join(os.path.dirname(path), os.readlink(path))
    return False


def _write_atomically(path: str, text: str) -> None:
    if read_only(path):
        raise PermissionError(errno.EACCES, "it is a read-only file (left as it is)", path)
    if is_stream(path):
        # As a shell's > does: a file renamed over /dev/stdout (a link) or /dev/null would
        # replace it, for root, and no one else may write in /dev.
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
        return
    # The file a symbolic link leads to is the report: renamed over, the link would become a
    # file of its own, and the place it pointed to would keep the previous run's report.
    path = os.path.realpath(path)
    # A reader (a CI step, a merge of shards) never sees half a report.
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    partial = f"{path}.partial"
    with _interrupts_held():
        try:
            with open(partial, "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(partial, path)
        except BaseException:
            # A full disk or a folder in the way: leave no half-written report behind.
            with contextlib.suppress(OSError):
                os.remove(partial)
            raise


@contextlib.contextmanager
def _interrupts_held():
    """SIGINT and SIGTERM held back while the block runs, then delivered as they would have
    been (KeyboardInterrupt, the checker's Interrupted, or death by the signal).

    The reports are written after a first Ctrl+C stopped the run: a second one, landing
    between the write and the rename or in the removal of a failed write, left REPORT.partial
    behind, and under SIG_DFL (a Blender binary's, once the run's handlers are gone) it killed
    the process before anything could remove it. Not around a write into a pipe: one without
    a reader blocks, and Ctrl+C must still end that."""
    if threading.current_thread() is not threading.main_thread():
        yield  # Python runs signal handlers in the main thread only: none can land here
        return
    caught = []
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        # None: a handler that Python did not install (Blender's), which cannot be put back;
        # nor does it raise in Python code.
        if signal.getsignal(sig) is not None:
            previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)


# ---------------------------------------------------------------------------------------- text

HEADER = ("file", "cones", "lines", "hits", "max dev / tol", "grazing", "status")


def _number(value) -> str:
    return "-" if value is None else str(value)


def _deviation(row: dict) -> str:
    if row["max_deviation"] is None:
        return "-"
    return f"{row['max_deviation']:.1e} / {row['tolerance']:.1e}"


def _status(row: dict) -> str:
    if row["status"] == "error":
        return f"error: {row['error']}"
    # A fail keeps its note too: what was left out (a disabled object, say) may be its cause.
    note = f" ({row['_note']})" if row.get("_note") else ""
    if row["status"] == "fail":
        return f"FAIL: {'; '.join(m['message'] for m in row['mismatches'][:3])}" + (
            f" (+{len(row['mismatches']) - 3} more)" if len(row["mismatches"]) > 3 else "") + note
    return "pass" + note


def say(stream, text: str) -> bool:
    """Write text to stream (stdout, stderr) and flush it; False when it cannot be written.

    A reader that closed the pipe (`... | head`, `2>&1 | head`), or a log on a full disk, costs
    neither the check nor the reports: the stream's descriptor then leads to os.devnull, so
    that later writes (and the interpreter's last flush of what is still buffered) go nowhere
    instead of failing.
    stream None: Python's sys.stderr when the process was started with it closed (2>&-)."""
    if stream is None:
        return False
    try:
        try:
            stream.write(text)
        except UnicodeEncodeError:
            # A stream that cannot take every character (PYTHONIOENCODING=ascii, a C locale).
            encoding = getattr(stream, "encoding", None) or "ascii"
            stream.write(text.encode(encoding, "backslashreplace").decode(encoding))
        stream.flush()
    except OSError:  # BrokenPipeError, or ENOSPC / EIO from a file
        with contextlib.suppress(AttributeError, OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, stream.fileno())
            os.close(devnull)
        return False
    return True


class Table:
    """Rows printed as they come, with columns sized for the longest file name."""

    def __init__(self, paths: list[str], stream):
        self.width = max([len(HEADER[0]), *(_columns(printable_name(p, path=True))
                                            for p in paths)])
        self.stream = stream
        self._line(HEADER)

    def _line(self, cells):
        file, cones, lines, hits, deviation, grazing, status = cells
        file += " " * (self.width - _columns(file))
        self._write(f"{file}  {cones:>5}  {lines:>7}  {hits:>6}  "
                    f"{deviation:>17}  {grazing:>7}  {printable(status)}\n")

    def _write(self, text: str) -> None:
        if self.stream is not None and not say(self.stream, text):
            self.stream = None

    def row(self, row: dict) -> None:
        self._line((printable_name(row["path"], path=True), _number(row["cones"]),
                    _number(row["lines"]), _number(row["hits"]), _deviation(row),
                    _number(row["grazing"]), _status(row)))

    def summary(self, rows: list[dict], seconds: float | None = None) -> None:
        s = summary(rows)
        took = f" in {seconds:.1f} s" if seconds is not None else ""
        files = "1 file" if s["files"] == 1 else f"{s['files']} files"
        errors = "1 error" if s["errors"] == 1 else f"{s['errors']} errors"
        self._write(f"{files}{took}: {s['passed']} passed, {s['failed']} failed, {errors}\n")


def _columns(text: str) -> int:
    """The terminal columns text takes: two for a wide character (CJK, most emoji), none for a
    combining or formatting one. len() counted characters, so the columns after a Japanese
    name, or one whose accents are combining marks (as macOS writes file names), were off."""
    return sum(0 if unicodedata.combining(c) or unicodedata.category(c) in ("Me", "Mn", "Cf")
               else 2 if unicodedata.east_asian_width(c) in "WF" else 1 for c in text)


def printable(text: str) -> str:
    # One line per file, and nothing a terminal would act on (an escape sequence in a name).
    return CONTROL.sub(_spelled_out, displayable(text))


def printable_name(name: str, *, path: bool = False) -> str:
    """name (a file's path, a cone's name) as the table, the progress lines and the JUnit XML
    show it: printable, and told apart from every other name as far as the JSON tells them
    apart. A control character is spelled as Python spells it (\\x01, \\n; \\u0085 from U+0080
    on, as \\x85 is the byte escape of displayable()), and so a backslash is spelled \\\\, but
    for the one starting a byte escape: "a\\x01.blend" written with a backslash is another file
    than the one with the control character. Not in a path on Windows, where a backslash is the
    separator (doubled, every path would read wrong) and no file name holds one or a control
    character."""
    if path and os.sep == "\\":
        return printable(name)
    return NAME_SPELLED.sub(_name_spelled_out, displayable(name))


def _spelled_out(match) -> str:
    # As Python spells it in a string: \x01, \n, \uffff.
    return match[0].encode("unicode_escape").decode("ascii")


def _name_spelled_out(match) -> str:
    if "\x80" <= match[0] <= "\x9f":
        return f"\\u{ord(match[0]):04x}"
    return _spelled_out(match)


# --------------------------------------------------------------------------------------- JUnit


def write_junit(path: str, rows: list[dict], name: str = "cone-hits check") -> None:
    """One test case per file (classname "cone_hits.check") and one per failing cone of a file
    (classname: the file), so a CI's test view lists both the broken files and the cones.

    Their names are the table's (printable_name()): control characters spelled out, so that
    names differing only by one (which XML cannot hold, or a CI's view would not show) stay
    apart."""
    suite = ET.Element("testsuite", name=name)
    cases = failures = errors = 0
    total_time = 0.0
    for row in rows:
        seconds = row.get("_seconds") or 0.0
        total_time += seconds
        case = ET.SubElement(suite, "testcase", classname="cone_hits.check",
                             name=printable_name(row["path"], path=True), time=f"{seconds:.3f}")
        cases += 1
        if row["status"] == "error":
            errors += 1
            ET.SubElement(case, "error", message=row["error"] or "error", type="error").text = (
                row["error"])
        elif row["status"] == "fail":
            failures += 1
            messages = [m["message"] for m in row["mismatches"]]
            ET.SubElement(case, "failure", message=messages[0] if messages else "fail",
                          type="fail").text = "\n".join(messages)
        if row["status"] != "error" and row.get("_note"):
            ET.SubElement(case, "system-out").text = row["_note"]
        by_cone: dict[str, list[dict]] = {}
        for mismatch in row["mismatches"]:
            by_cone.setdefault(mismatch["cone"], []).append(mismatch)
        for cone, mismatches in by_cone.items():
            cone_case = ET.SubElement(suite, "testcase",
                                      classname=printable_name(row["path"], path=True),
                                      name=f"cone {printable_name(cone)}", time="0")
            ET.SubElement(cone_case, "failure", message=mismatches[0]["message"],
                          type="fail").text = "\n".join(
                json.dumps(m, sort_keys=True) for m in mismatches)
            cases += 1
            failures += 1
    suite.set("tests", str(cases))
    suite.set("failures", str(failures))
    suite.set("errors", str(errors))
    suite.set("skipped", "0")
    suite.set("time", f"{total_time:.3f}")
    root = ET.Element("testsuites", name=name, tests=str(cases), failures=str(failures),
                      errors=str(errors), time=f"{total_time:.3f}")
    root.append(suite)
    for element in root.iter():
        element.text = _xml(element.text)
        for key, value in element.attrib.items():
            element.set(key, _xml(value))
    text = ET.tostring(root, encoding="unicode")
    _write_atomically(path, '<?xml version="1.0" encoding="UTF-8"?>\n' + text + "\n")


def _xml(text):
    # ElementTree escapes &, < and quotes but writes any character: spell out those that XML
    # forbids (dropped, "a\x01" and "a\x02" would both read "a").
    return None if text is None else XML_FORBIDDEN.sub(_spelled_out, displayable(text))


def clean(value):
    """value with numpy scalars made plain and non-finite floats made strings ("inf", "nan"):
    strict JSON has no infinities, and a t on an unbounded line can be one."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return displayable(value)
    return value

"""Benchmark of the batch checker: 50 small scenes, --jobs 1 against --jobs 2 (medians).

    python tests/bench_check.py [--files 50] [--repeat 3] [--blender /usr/bin/blender]

(python: one with the bpy module.) Without --blender the checker runs as `python -m
addon.check` with this Python; with it, inside that Blender binary. The scenes are copies of
tests/hostile/make_files.py's good.blend (a 32-sided mesh cone, a spot, four edges, an empty),
built by the same Blender. Prints the median wall time of each --jobs setting over --repeat
runs, files per second, and the speed-up of 2 jobs over 1.
"""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAKE_FILES = os.path.join(ROOT, "tests", "hostile", "make_files.py")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--blender", help="a Blender binary to run the checker in")
    args = parser.parse_args()
    if args.blender:
        build = [args.blender, "--background", "--factory-startup", "--python", MAKE_FILES, "--"]
        check = [args.blender, "--background", "--factory-startup", "--python",
                 os.path.join(ROOT, "addon", "check.py"), "--"]
    else:
        build = [sys.executable, MAKE_FILES]
        check = [sys.executable, "-m", "addon.check"]
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([*build, os.path.join(tmp, "made"), os.path.join(tmp, "canary")],
                       check=True, capture_output=True, timeout=300)
        scenes = os.path.join(tmp, "scenes")
        os.mkdir(scenes)
        for i in range(args.files):
            shutil.copy(os.path.join(tmp, "made", "good.blend"),
                        os.path.join(scenes, f"scene_{i:03d}.blend"))
        medians = {}
        for jobs in (1, 2):
            times = []
            for _ in range(args.repeat):
                start = time.perf_counter()
                result = subprocess.run([*check, scenes, "--jobs", str(jobs)], cwd=ROOT,
                                        capture_output=True, text=True, timeout=900)
                times.append(time.perf_counter() - start)
                if result.returncode != 0:
                    sys.exit(f"the check failed (exit {result.returncode}):\n{result.stdout}")
            medians[jobs] = statistics.median(times)
            print(f"--jobs {jobs}: median {medians[jobs]:.2f} s over {args.repeat} runs "
                  f"({args.files / medians[jobs]:.1f} files/s)")
    # On a shared machine the other processes decide how much a second job can gain.
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"speed-up of --jobs 2 over --jobs 1: {medians[1] / medians[2]:.2f}x "
          f"({os.cpu_count()} cores, load average {load})")


if __name__ == "__main__":
    main()

"""Speed and memory of addon.solver.intersect against the baselines issue 2 names.

    python tests/bench_solver.py [--quick]      (from the repository root; ./run bench)

For 1M random rays against one cone it prints lines per second (median of several runs) and the
ratio to intersect on the infinite cone, for: intersect on an infinite cone, a capped frustum and
an open finite cone; a per-line pure-Python loop over the same maths; the bare quadratic in
numpy without error bounds or case analysis (a floor for intersect); a plain C loop (compiled
here with cc -O2, called through ctypes); and mathutils' BVHTree.ray_cast (first hit only) on a
32- and a 256-sided closed mesh cone when bpy imports. Then the peak memory that tracemalloc sees
during intersect for 1M and 10M lines, beside the size of the output arrays: the difference is
the workspace, which the issue bounds by 64 MB whatever N. --quick is a smoke run (small N).

The rays start on a sphere of radius 4 around Blender's default cone (apex (0, 0, 1), base of
radius 1 at z = -1) and aim at random points of a box slightly larger than it, so a realistic
mix of them hits and misses. Slow baselines run on a prefix of the same rays and are
extrapolated per line; the "hits" column (rays with at least one hit) shows they did the same job.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script, sys.path[0] is tests/
    sys.path.insert(0, str(ROOT))

from addon.solver import Cone, intersect  # noqa: E402

APEX = (0.0, 0.0, 1.0)
BASE = (0.0, 0.0, -1.0)
ANGLE = math.atan(0.5)  # radius 1 over height 2
INFINITE = Cone(APEX, np.subtract(BASE, APEX), ANGLE)
CAPPED_FRUSTUM = Cone.from_rings(BASE, 1.0, (0.0, 0.0, 0.0), 0.5)
OPEN_CONE = Cone.from_apex_base(APEX, BASE, 1.0, capped=False)
CAPPED_CONE = Cone.from_apex_base(APEX, BASE, 1.0)  # what the mesh cones approximate
WORKSPACE_LIMIT = 64 * 2**20

ROW_NAMES = (
    "intersect, infinite cone",
    "intersect, capped frustum",
    "intersect, open finite cone",
    "pure Python loop, infinite cone",
    "bare numpy, no error bounds, inf",
    "C loop -O2, 1 thread, infinite cone",
    "C loop -O2, 2 threads, infinite cone",
    "BVHTree.ray_cast, 32-sided cone",
    "BVHTree.ray_cast, 256-sided cone",
)


@dataclass(frozen=True)
class Sizes:
    lines: int  # rays for intersect and the C loop
    python_lines: int  # prefix for the pure-Python loop
    bvh_lines: int  # prefix for BVHTree.ray_cast
    repeats: int  # runs of the fast candidates
    slow_repeats: int  # runs of the slow ones
    memory_lines: tuple[int, ...]


FULL = Sizes(1_000_000, 20_000, 100_000, 5, 3, (1_000_000, 10_000_000))
QUICK = Sizes(20_000, 1_000, 2_000, 2, 1, (10_000, 100_000))


@dataclass
class Row:
    name: str
    rate: float | None = None  # lines per second, median
    hits: float | None = None  # fraction of the rays with at least one hit
    note: str = ""


def make_rays(n: int, seed: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """n rays (t in [0, inf)) from a sphere of radius 4 towards a box around the cone."""
    rng = np.random.default_rng(seed)
    origins = rng.normal(size=(n, 3))
    origins *= 4.0 / np.linalg.norm(origins, axis=1, keepdims=True)
    targets = rng.uniform(-1.25, 1.25, size=(n, 3))
    return origins, targets - origins


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def hit_fraction(count) -> float:
    return float(np.count_nonzero(np.asarray(count) > 0)) / len(count)


# --- 2. the pure-Python loop -----------------------------------------------------------------

def python_loop(cone: Cone, origins, directions, t_min=0.0, t_max=math.inf):
    """Per-line scalar version of the case table for an infinite single-nappe cone.

    A baseline, not a solver: exact comparisons with 0 and no error bounds, so unlike intersect
    it gets lines tangent to, through the vertex of, along or parallel to a generator wrong after
    rounding (and ignores case 6, generator lines, entirely); fine for random lines.
    Takes lists of 3-tuples of floats and returns (t0, t1) per line, None where absent.
    """
    vx, vy, vz = cone.vertex.tolist()
    ax, ay, az = cone.axis.tolist()
    k2 = cone.slope * cone.slope
    out = []
    for (px, py, pz), (dx, dy, dz) in zip(origins, directions, strict=True):
        ex, ey, ez = px - vx, py - vy, pz - vz
        g0 = ax * ex + ay * ey + az * ez
        g1 = ax * dx + ay * dy + az * dz
        qx, qy, qz = ex - g0 * ax, ey - g0 * ay, ez - g0 * az
        ux, uy, uz = dx - g1 * ax, dy - g1 * ay, dz - g1 * az
        c2 = k2 * g1 * g1 - (ux * ux + uy * uy + uz * uz)
        c1 = k2 * g1 * g0 - (ux * qx + uy * qy + uz * qz)
        c0 = k2 * g0 * g0 - (qx * qx + qy * qy + qz * qz)
        if c2 != 0.0:
            disc = c1 * c1 - c0 * c2
            if disc < 0.0:  # case 1
                roots = ()
            elif disc == 0.0:  # case 2
                roots = (-c1 / c2,)
            else:  # case 3
                q = -(c1 + math.copysign(math.sqrt(disc), c1))
                ra, rb = q / c2, c0 / q
                roots = (ra, rb) if ra <= rb else (rb, ra)
        elif c1 != 0.0:  # case 4
            roots = (-c0 / (2.0 * c1),)
        else:  # cases 5 and 6
            roots = ()
        kept = [r for r in roots if g0 + g1 * r >= 0.0 and t_min <= r <= t_max]
        out.append((kept[0] if kept else None, kept[1] if len(kept) > 1 else None))
    return out


# --- 2b. the same maths in numpy, without error bounds or case analysis ----------------------

def _cone_form(u, v, k2, out, scratch):
    """k^2 u_z v_z - u_x v_x - u_y v_y (the cone's quadratic form, axis z) into out."""
    np.multiply(u[2], v[2], out=out)
    out *= k2
    for i in (0, 1):
        np.multiply(u[i], v[i], out=scratch)
        out -= scratch


def bare_numpy(cone: Cone, origins, directions, t_min=0.0, t_max=math.inf, chunk=16384):
    """What numpy costs for the bare quadratic, as a floor for intersect: per chunk of rows,
    coefficients, discriminant, both roots, nappe and t-range, every result into a reused
    scratch row (no temporaries), for a cone whose axis is +-z (the benchmark's). Exact
    comparisons and no error bounds, like the C loop; returns the hit counts."""
    assert abs(cone.axis[2]) == 1.0, "the floor is written for an axis along z"
    n = len(origins)
    count = np.empty(n, dtype=np.int8)
    v, k2, up = cone.vertex, cone.slope**2, cone.axis[2]
    w = np.empty((10, chunk + 8))  # padded: rows a multiple of 4 kB apart alias in the CPU
    ok = np.empty((3, chunk), dtype=bool)
    for s in range(0, n, chunk):
        p, d = origins[s:s + chunk], directions[s:s + chunk]
        m = len(p)
        x, y, z, dz, c0, c1, c2, sq, r, a = (row[:m] for row in w)
        hit, tmp, other = (row[:m] for row in ok)
        np.subtract(p[:, 0], v[0], out=x)
        np.subtract(p[:, 1], v[1], out=y)
        np.subtract(p[:, 2], v[2], out=z)
        z *= up  # heights along the axis
        np.multiply(d[:, 2], up, out=dz)
        dx, dy = d[:, 0], d[:, 1]
        _cone_form((dx, dy, dz), (dx, dy, dz), k2, c2, a)
        _cone_form((dx, dy, dz), (x, y, z), k2, c1, a)
        _cone_form((x, y, z), (x, y, z), k2, c0, a)
        np.multiply(c1, c1, out=sq)
        np.multiply(c0, c2, out=a)
        sq -= a
        with np.errstate(invalid="ignore"):
            np.sqrt(sq, out=sq)  # NaN where delta < 0: no root
        for sign, out in ((-1.0, hit), (1.0, other)):
            np.multiply(sq, sign, out=r)
            r -= c1
            r /= c2
            np.multiply(r, dz, out=a)
            a += z
            np.greater_equal(a, 0.0, out=out)  # on the upper nappe
            np.greater_equal(r, t_min, out=tmp)
            out &= tmp
            np.less_equal(r, t_max, out=tmp)
            out &= tmp
        np.add(hit.view(np.int8), other.view(np.int8), out=count[s:s + m])
    return count


# --- 3. the plain compiled loop --------------------------------------------------------------

C_SOURCE = r"""
#include <math.h>

/* The straightforward scalar quadratic per line, infinite single-nappe cone: coefficients,
   discriminant, stable roots, nappe and t-range check. Exact comparisons, no error bounds. */
void cone_loop(long n, const double *o, const double *d, const double *v, const double *a,
               double k2, double t_lo, double t_hi, double *t, signed char *count)
{
    for (long i = 0; i < n; ++i) {
        const double *p = o + 3 * i, *q = d + 3 * i;
        double ex = p[0] - v[0], ey = p[1] - v[1], ez = p[2] - v[2];
        double g0 = a[0] * ex + a[1] * ey + a[2] * ez;
        double g1 = a[0] * q[0] + a[1] * q[1] + a[2] * q[2];
        double qx = ex - g0 * a[0], qy = ey - g0 * a[1], qz = ez - g0 * a[2];
        double ux = q[0] - g1 * a[0], uy = q[1] - g1 * a[1], uz = q[2] - g1 * a[2];
        double c2 = k2 * g1 * g1 - (ux * ux + uy * uy + uz * uz);
        double c1 = k2 * g1 * g0 - (ux * qx + uy * qy + uz * qz);
        double c0 = k2 * g0 * g0 - (qx * qx + qy * qy + qz * qz);
        double r[2];
        int m = 0, nr = 0;
        if (c2 != 0.0) {
            double disc = c1 * c1 - c0 * c2;
            if (disc >= 0.0) {
                double s = sqrt(disc);
                double qq = -(c1 + copysign(s, c1));
                double ra = qq / c2, rb = qq != 0.0 ? c0 / qq : ra;
                if (ra > rb) { double tmp = ra; ra = rb; rb = tmp; }
                r[0] = ra; r[1] = rb;
                nr = disc > 0.0 ? 2 : 1;
            }
        } else if (c1 != 0.0) {
            r[0] = -c0 / (2.0 * c1);
            nr = 1;
        }
        double out[2] = {NAN, NAN};
        for (int j = 0; j < nr; ++j)
            if (g0 + g1 * r[j] >= 0.0 && r[j] >= t_lo && r[j] <= t_hi)
                out[m++] = r[j];
        t[2 * i] = out[0];
        t[2 * i + 1] = out[1];
        count[i] = (signed char)m;
    }
}
"""


def build_c_loop(workdir: Path):
    """Compile C_SOURCE into workdir and return a callable, or the reason why not."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return "no C compiler (cc) found"
    src, lib = workdir / "cone_loop.c", workdir / "cone_loop.so"
    src.write_text(C_SOURCE)
    result = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(lib), str(src), "-lm"],
                            capture_output=True, text=True)
    if result.returncode != 0:
        return f"{cc} failed: {result.stderr.strip()[:200]}"
    func = ctypes.CDLL(str(lib)).cone_loop  # ctypes releases the GIL during the call
    doubles = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
    func.argtypes = [ctypes.c_long, doubles, doubles, doubles, doubles, ctypes.c_double,
                     ctypes.c_double, ctypes.c_double, doubles,
                     np.ctypeslib.ndpointer(np.int8, flags="C_CONTIGUOUS")]
    func.restype = None

    def run(cone: Cone, origins, directions, t_min=0.0, t_max=math.inf, threads=1):
        n = len(origins)
        t = np.empty((n, 2))
        count = np.empty(n, dtype=np.int8)
        bounds = np.linspace(0, n, threads + 1).astype(int)

        def part(i):
            s, e = bounds[i], bounds[i + 1]
            func(e - s, origins[s:e], directions[s:e], cone.vertex, cone.axis,
                 cone.slope**2, t_min, t_max, t[s:e], count[s:e])

        if threads == 1:
            part(0)
        else:
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(part, range(threads)))
        return t, count

    return run


# --- 4. BVHTree.ray_cast on mesh cones -------------------------------------------------------

def mesh_cone(sides: int) -> tuple[np.ndarray, list]:
    """A closed mesh cone like Blender's Add > Mesh > Cone: apex, ring, n-gon base."""
    phi = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.column_stack([np.sin(phi), np.cos(phi), np.full(sides, BASE[2])])
    verts = np.vstack([APEX, ring])
    sides_ = [(0, 1 + i, 1 + (i + 1) % sides) for i in range(sides)]
    base = [tuple(range(sides, 0, -1))]
    return verts, sides_ + base


def bvh_first_hits(tree, origins, directions) -> int:
    """Cast each ray once (first hit); returns the number of rays that hit."""
    ray_cast = tree.ray_cast
    hits = 0
    for o, d in zip(origins, directions, strict=True):
        if ray_cast(o, d)[0] is not None:
            hits += 1
    return hits


# --- 5. memory -------------------------------------------------------------------------------

def traced_peak(cone: Cone, origins, directions) -> tuple[int, int]:
    """(peak bytes traced during intersect, bytes of its output arrays); inputs pre-allocated."""
    already = tracemalloc.is_tracing()  # e.g. python -X tracemalloc: leave it running
    if not already:
        tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        hits = intersect(cone, origins, directions, 0.0, math.inf)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        if not already:
            tracemalloc.stop()
    return peak - before, hits.t.nbytes + hits.count.nbytes + hits.kind.nbytes


def mib(n_bytes: float) -> str:
    return f"{n_bytes / 2**20:.1f} MB"


# --- the run ---------------------------------------------------------------------------------

def machine_summary() -> str:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    load = f", load {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else ""
    return (f"{os.cpu_count()} cores ({usable} usable{load}), {platform.machine()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}")


def format_table(rows: list[Row]) -> str:
    base = rows[0].rate
    width = max(len(r.name) for r in rows)
    lines = [f"{'name':<{width}}  {'lines/s (median)':>16}  {'vs intersect (inf)':>18}  "
             f"{'hits':>6}", "-" * (width + 48)]
    for r in rows:
        if r.rate is None:
            lines.append(f"{r.name:<{width}}  skipped: {r.note}")
            continue
        ratio = r.rate / base
        ratio_s = f"{ratio:.3f}x" if ratio < 0.1 else f"{ratio:.2f}x"
        hits = f"{100 * r.hits:5.1f}%" if r.hits is not None else ""
        lines.append(f"{r.name:<{width}}  {r.rate:>16,.0f}  {ratio_s:>18}  {hits:>6}"
                     + (f"  {r.note}" if r.note else ""))
    return "\n".join(lines)


def run_speed(sizes: Sizes, workdir: Path) -> list[Row]:
    origins, directions = make_rays(sizes.lines)
    rows = []
    for name, cone in zip(ROW_NAMES[:3], (INFINITE, CAPPED_FRUSTUM, OPEN_CONE), strict=True):
        hits = intersect(cone, origins, directions, 0.0, math.inf)  # also warms up
        seconds = median_time(lambda c=cone: intersect(c, origins, directions, 0.0, math.inf),
                              sizes.repeats)
        rows.append(Row(name, sizes.lines / seconds, hit_fraction(hits.count)))
    reference = intersect(INFINITE, origins, directions, 0.0, math.inf).count

    # The Python loop gets its input as lists of float tuples, made outside the timing.
    n_py = sizes.python_lines
    o_list = [tuple(x) for x in origins[:n_py].tolist()]
    d_list = [tuple(x) for x in directions[:n_py].tolist()]
    result = python_loop(INFINITE, o_list, d_list)
    seconds = median_time(lambda: python_loop(INFINITE, o_list, d_list), sizes.slow_repeats)
    count = [(a is not None) + (b is not None) for a, b in result]
    agree = np.mean(np.array(count) == reference[:n_py])
    rows.append(Row(ROW_NAMES[3], n_py / seconds, hit_fraction(count),
                    f"(on {n_py:,} rays; counts agree with intersect on {100 * agree:.2f}%)"))

    count = bare_numpy(INFINITE, origins, directions)
    seconds = median_time(lambda: bare_numpy(INFINITE, origins, directions), sizes.repeats)
    agree = np.mean(count == reference)
    rows.append(Row(ROW_NAMES[4], sizes.lines / seconds, hit_fraction(count),
                    f"(counts agree with intersect on {100 * agree:.2f}%)"))

    c_loop = build_c_loop(workdir)
    for name, threads in zip(ROW_NAMES[5:7], (1, 2), strict=True):
        if isinstance(c_loop, str):
            rows.append(Row(name, note=c_loop))
            continue
        _, count = c_loop(INFINITE, origins, directions, threads=threads)
        seconds = median_time(lambda th=threads: c_loop(INFINITE, origins, directions,
                                                        threads=th), sizes.repeats)
        agree = np.mean(count == reference)
        rows.append(Row(name, sizes.lines / seconds, hit_fraction(count),
                        f"(counts agree with intersect on {100 * agree:.2f}%)"))

    try:
        import bpy  # noqa: F401  (the bpy wheel provides mathutils once bpy is imported)
        from mathutils import Vector
        from mathutils.bvhtree import BVHTree
    except ImportError as exc:
        rows += [Row(name, note=f"bpy/mathutils not importable ({exc})")
                 for name in ROW_NAMES[7:]]
        return rows
    n_bvh = sizes.bvh_lines
    # Vectors made outside the timing: the loop measures ray_cast calls, not conversions.
    o_vec = [Vector(x) for x in origins[:n_bvh].tolist()]
    d_vec = [Vector(x) for x in directions[:n_bvh].tolist()]
    capped = intersect(CAPPED_CONE, origins[:n_bvh], directions[:n_bvh], 0.0, math.inf).count
    for name, sides in zip(ROW_NAMES[7:], (32, 256), strict=True):
        verts, polys = mesh_cone(sides)
        tree = BVHTree.FromPolygons(verts.tolist(), polys)
        n_hit = bvh_first_hits(tree, o_vec, d_vec)
        seconds = median_time(lambda t=tree: bvh_first_hits(t, o_vec, d_vec), sizes.slow_repeats)
        rows.append(Row(name, n_bvh / seconds, n_hit / n_bvh,
                        f"(on {n_bvh:,} rays; capped cone: {100 * hit_fraction(capped):.1f}%)"))
    return rows


def run_memory(sizes: Sizes) -> list[str]:
    lines = [f"{'intersect memory (tracemalloc)':<36}  {'peak':>9}  {'outputs':>9}  "
             f"{'workspace':>9}  (limit {mib(WORKSPACE_LIMIT)})"]
    for n in sizes.memory_lines:
        origins, directions = make_rays(n, seed=3)
        # Lines through the apex are all left to the exact tiers: the pool they wait in is
        # bounded too.
        to_apex = np.subtract(APEX, origins)
        for label, cone, dirs in (("infinite", INFINITE, directions),
                                  ("capped frustum", CAPPED_FRUSTUM, directions),
                                  ("through the apex", CAPPED_CONE, to_apex)):
            peak, outputs = traced_peak(cone, origins, dirs)
            work = peak - outputs
            verdict = "ok" if work <= WORKSPACE_LIMIT else "EXCEEDS"
            lines.append(f"{f'{n:,} lines, {label}':<36}  {mib(peak):>9}  {mib(outputs):>9}  "
                         f"{mib(work):>9}  {verdict}")
        del origins, directions, to_apex
    return lines


def main(argv=None) -> list[Row]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small N: a smoke run")
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    print(machine_summary())
    print(f"{sizes.lines:,} rays (t >= 0) against one cone; intersect and C loop: median of "
          f"{sizes.repeats} runs, Python loop and BVHTree: median of {sizes.slow_repeats} runs "
          f"on a prefix, extrapolated per line.")
    with tempfile.TemporaryDirectory(prefix="bench_solver_") as workdir:
        rows = run_speed(sizes, Path(workdir))
    print()
    print(format_table(rows))
    print()
    print("\n".join(run_memory(sizes)))
    sys.stdout.flush()
    return rows


if __name__ == "__main__":
    main()

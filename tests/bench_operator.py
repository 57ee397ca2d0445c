"""Speed of bpy.ops.object.cone_intersect (a benchmark script, not a test).

    python tests/bench_operator.py [--repeat 3]

Prints medians, as ratios within this one run:
1. 1M edges x 1 cone, VERTICES markers, against Blender just reading those edges' coordinates
   (foreach_get of vertex co and edge vertices), plus the peak memory above Blender's own;
2. 10,000 EMPTY markers;
3. 100 cones x 100k edges (most pairs culled by the bounding test).
"""

import argparse
import pathlib
import resource
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import bpy

from tests import scenes


def median_time(run, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def random_edges(name, n, low, high, length, seed):
    rng = np.random.default_rng(seed)
    starts = rng.uniform(low, high, size=(n, 3))
    return scenes.add_edges(name, starts, starts + rng.normal(size=(n, 3)) * length)


def read_coordinates(obj):
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    edges = np.empty(len(mesh.edges) * 2, dtype=np.int32)
    mesh.edges.foreach_get("vertices", edges)


def million_edges(repeat):
    scenes.reset()
    cone = scenes.add_cone()
    edges = random_edges("Edges", 1_000_000, -3, 3, 1.0, 1)
    scenes.select(cone, edges)
    before = peak_mb()
    operator = median_time(lambda: bpy.ops.object.cone_intersect(marker_type="VERTICES"), repeat)
    memory = peak_mb() - before
    reading = median_time(lambda: read_coordinates(edges), repeat)
    hits = len(scenes.markers()[0].data.vertices)
    print(f"1M edges x 1 cone, VERTICES: {operator:.3f} s ({hits} hits); foreach_get of the "
          f"coordinates {reading:.3f} s; ratio {operator / reading:.1f}x; peak memory "
          f"+{memory:.0f} MB")


def ten_thousand_empties(repeat):
    """Fresh markers, and a second run replacing them (Blender's batch_remove of 10,000
    depsgraph-evaluated objects dominates that one)."""
    fresh, replace = [], []
    for _ in range(repeat):
        scenes.reset()
        cone = scenes.add_cone()
        rng = np.random.default_rng(2)
        # 5,000 horizontal segments through the cone's middle: 2 hits each.
        y, z = rng.uniform(-0.2, 0.2, 5000), rng.uniform(-0.5, 0.5, 5000)
        edges = scenes.add_edges("Edges", np.stack([np.full(5000, -3), y, z], 1),
                                 np.stack([np.full(5000, 3), y, z], 1))
        scenes.select(cone, edges)
        fresh.append(median_time(lambda: bpy.ops.object.cone_intersect(marker_type="EMPTY"), 1))
        replace.append(median_time(lambda: bpy.ops.object.cone_intersect(marker_type="EMPTY"), 1))
    count = len(scenes.markers())
    seconds = statistics.median(fresh)
    print(f"10,000 EMPTY markers: {seconds:.3f} s ({count} markers, "
          f"{seconds / count * 1e6:.0f} us each); run again replacing them: "
          f"{statistics.median(replace):.3f} s")


def hundred_cones(repeat):
    scenes.reset()
    cones = [scenes.add_cone(f"Cone {i}", location=(4 * (i % 10), 4 * (i // 10), 0))
             for i in range(100)]
    edges = random_edges("Edges", 100_000, (-2, -2, -2), (38, 38, 2), 0.5, 3)
    scenes.select(edges, *cones)
    seconds = median_time(lambda: bpy.ops.object.cone_intersect(marker_type="VERTICES"), repeat)
    hits = len(scenes.markers()[0].data.vertices)
    print(f"100 cones x 100k edges, VERTICES: {seconds:.3f} s ({hits} hits, "
          f"{100 * 100_000 / seconds / 1e6:.0f} M line-cone pairs/s)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None)
    import addon

    addon.register()
    print(f"Blender {bpy.app.version_string}, median of {args.repeat}")
    million_edges(args.repeat)
    ten_thousand_empties(args.repeat)
    hundred_cones(args.repeat)
    addon.unregister()


if __name__ == "__main__":
    main()

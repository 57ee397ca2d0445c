"""The solver benchmark (tests/bench_solver.py) runs end to end; its numbers are not judged here."""

import numpy as np

from tests import bench_solver


def test_quick_bench_prints_every_row_and_the_memory_table(capsys):
    rows = bench_solver.main(["--quick"])
    out = capsys.readouterr().out

    assert [row.name for row in rows] == list(bench_solver.ROW_NAMES)
    table = out.splitlines()
    for name in bench_solver.ROW_NAMES:
        assert any(line.startswith(name + " ") for line in table), name
    assert rows[0].rate is not None and "1.00x" in out  # intersect is the reference row
    assert "numpy " in out and " cores " in out
    for n in bench_solver.QUICK.memory_lines:
        assert f"{n:,} lines, infinite" in out
        assert f"{n:,} lines, capped frustum" in out
        assert f"{n:,} lines, through the apex" in out


def test_the_workspace_of_intersect_is_bounded_whatever_the_number_of_lines():
    # Generic rays (the lean tier) and rays through the apex (all left to the exact tiers).
    # The exact tiers run on the rows pooled across chunks, their temporaries in proportion
    # to the pool (some 0.8 MB per million generic rays) until it holds a chunk's worth: tenfold
    # the lines may add up to 1 MB, no more.
    for cone, to_apex in ((bench_solver.INFINITE, False), (bench_solver.CAPPED_CONE, True)):
        work = []
        for n in (40_000, 400_000):
            origins, directions = bench_solver.make_rays(n, seed=5)
            if to_apex:
                directions = np.subtract(bench_solver.APEX, origins)
            peak, outputs = bench_solver.traced_peak(cone, origins, directions)
            work.append(peak - outputs)
        assert work[1] <= work[0] + 2**20, (cone, to_apex, work)


def test_the_bare_numpy_floor_does_the_same_job_on_generic_rays():
    # A floor is only a floor if it answers the same question: hit counts of random rays.
    origins, directions = bench_solver.make_rays(50_000, seed=7)
    floor = bench_solver.bare_numpy(bench_solver.INFINITE, origins, directions, chunk=4096)
    exact = bench_solver.intersect(bench_solver.INFINITE, origins, directions, 0.0, np.inf)
    assert np.mean(floor == exact.count) > 0.9999

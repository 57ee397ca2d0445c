"""The solver benchmark (tests/bench_solver.py) runs end to end; its numbers are not judged here."""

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

"""solve(): every (batch, cone) pair in the cone's local frame, culled by a bounding test, hits
in flat world-space arrays; merge() of close hits. Pure numpy: no bpy needed."""

import math

import numpy as np
import pytest

from addon.cones import SceneCone
from addon.lines import LineBatch
from addon.solve import HitTable, _close_pairs, merge, solve
from addon.solver import Cone, Kind, intersect


def scene_cone(cone, matrix=None, name="Cone"):
    return SceneCone(name, "MARKED", cone, np.eye(4) if matrix is None else matrix, None, None, "")


def batch(origins, directions, t_min=0.0, t_max=1.0, name="Edges"):
    origins = np.asarray(origins, float).reshape(-1, 3)
    n = len(origins)
    return LineBatch(name, origins, np.asarray(directions, float).reshape(-1, 3),
                     np.full(n, t_min), np.full(n, t_max), np.arange(n, dtype=np.int64))


def similarity(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = 1.7 * q
    m[:3, 3] = rng.normal(size=3) * 5
    return m


def random_lines(n, seed, spread=3.0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * spread, rng.normal(size=(n, 3)) * spread


def test_similarity_transformed_cone_gives_the_world_cones_hits():
    local = Cone((0, 0, 1), (0, 0, -1), math.atan(0.5), height=2.0)
    m = similarity(1)
    world = Cone(m[:3, :3] @ local.vertex + m[:3, 3], m[:3, :3] @ local.axis, local.angle,
                 height=2.0 * 1.7)
    o, d = random_lines(2000, 2)
    o = o + m[:3, 3]
    table = solve([scene_cone(local, m)], [batch(o, d, -math.inf, math.inf)])
    want = intersect(world, o, d)
    rows, ends = np.nonzero(np.isfinite(want.t))
    assert len(table) == len(rows) > 100
    np.testing.assert_allclose(table.t, want.t[rows, ends], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(table.points, want.points[rows, ends], atol=1e-9)
    assert table.index.tolist() == rows.tolist()
    assert table.pairs.tolist() == [[len(rows)]] and table.lines == 2000


def test_non_uniform_scale_and_shear_keep_t_and_put_points_on_the_local_cone():
    local = Cone((0, 0, 0), (0, 0, 1), 0.4, height=3.0, h_min=0.5, capped=False)
    m = np.array([[2.0, 0.3, 0, 1], [0, 0.5, 0.2, -2], [0.1, 0, 3.0, 4], [0, 0, 0, 1]])
    o, d = random_lines(3000, 3)
    o = o + m[:3, 3]
    table = solve([scene_cone(local, m)], [batch(o, d, -math.inf, math.inf)])
    inverse = np.linalg.inv(m)
    want = intersect(local, o @ inverse[:3, :3].T + inverse[:3, 3], d @ inverse[:3, :3].T)
    assert len(table) == int(np.isfinite(want.t).sum()) > 100
    np.testing.assert_allclose(table.t, want.t[np.isfinite(want.t)])
    p = table.points @ inverse[:3, :3].T + inverse[:3, 3]
    rho = np.linalg.norm(p[:, :2], axis=1)
    np.testing.assert_allclose(rho, p[:, 2] * local.slope, atol=1e-9)
    assert ((p[:, 2] >= 0.5 - 1e-9) & (p[:, 2] <= 3.0 + 1e-9)).all()


def test_culled_pairs_lose_no_hit():
    cones = [scene_cone(Cone((x, 0, 1), (0, 0, -1), 0.5, height=2.0), name=f"C{x}")
             for x in range(0, 40, 4)]
    starts = np.random.default_rng(4).uniform((-2, -2, -2), (42, 2, 2), size=(5000, 3))
    ends = starts + np.random.default_rng(5).normal(size=(5000, 3))
    table = solve(cones, [batch(starts, ends - starts)])
    for ci, sc in enumerate(cones):
        want = intersect(sc.cone, starts, ends - starts, 0.0, 1.0)
        assert table.pairs[ci, 0] == int(np.isfinite(want.t).sum()) > 0
        np.testing.assert_allclose(np.sort(table.t[table.cone == ci]),
                                   np.sort(want.t[np.isfinite(want.t)]))


def test_a_batch_far_from_a_finite_cone_is_not_solved():
    far = batch([(100.0, 0, 0)], [(1.0, 0, 0)])
    table = solve([scene_cone(Cone((0, 0, 1), (0, 0, -1), 0.5, height=2.0))], [far])
    assert len(table) == 0 and table.pairs.tolist() == [[0]]


def test_segment_on_a_generator_marks_both_finite_ends_and_ray_from_vertex_its_start():
    cone = Cone((0, 0, 0), (0, 0, 1), math.atan(0.5), height=2.0, capped=False)
    along = batch([(0, 0, 0)], [(0.5, 0, 1)], 0.0, 10.0)
    table = solve([scene_cone(cone)], [along])
    assert table.kind.tolist() == [Kind.SEGMENT, Kind.SEGMENT]
    np.testing.assert_allclose(table.t, [0.0, 2.0], atol=1e-12)
    infinite = Cone((0, 0, 0), (0, 0, 1), math.atan(0.5))
    table = solve([scene_cone(infinite)], [batch([(0, 0, 0)], [(0.5, 0, 1)], -1.0, math.inf)])
    assert table.kind.tolist() == [Kind.SEGMENT] and table.t.tolist() == [0.0]


def test_tangent_line_marks_its_touch_point():
    cone = Cone((0, 0, 0), (0, 0, 1), math.atan(0.5))
    table = solve([scene_cone(cone)], [batch([(0.5, -3, 1)], [(0, 1, 0)], -math.inf, math.inf)])
    assert table.kind.tolist() == [Kind.TANGENT]
    np.testing.assert_allclose(table.points, [(0.5, 0, 1)], atol=1e-7)


def test_every_cone_meets_every_batch_and_the_table_says_which():
    cones = [scene_cone(Cone((0, 0, 0), (0, 0, 1), 0.5), name="A"),
             scene_cone(Cone((0, 0, 10), (0, 0, -1), 0.5), name="B")]
    batches = [batch([(-5, 0, 2)], [(1, 0, 0)], -math.inf, math.inf, "L1"),
               batch([(-5, 0, 8), (-5, 0, 2)], [(1, 0, 0)] * 2, -math.inf, math.inf, "L2")]
    table = solve(cones, batches)
    assert table.pairs.tolist() == [[2, 4], [2, 4]]
    rows = zip(table.cone.tolist(), table.batch.tolist(), table.index.tolist(), strict=True)
    assert sorted(rows) == sorted(
        [(0, 0, 0)] * 2 + [(0, 1, 0)] * 2 + [(0, 1, 1)] * 2 + [(1, 0, 0)] * 2 + [(1, 1, 0)] * 2
        + [(1, 1, 1)] * 2)


def test_many_small_batches_solved_together_give_each_pairs_own_hits_in_order():
    """Thousands of empties or small meshes are as many batches, solved in packs: each pair's
    hits must be what solving it alone gives, in batch and line order, whatever the packing
    (tiny batches, empty ones, big ones between them, rays beside segments, far ones)."""
    from addon import solve as solve_module

    rng = np.random.default_rng(8)
    sizes = [1, 0, 3, solve_module._SMALL, 2, 1, 0, solve_module._SMALL + 5, *[1] * 300, 7]
    batches = []
    for bi, n in enumerate(sizes):
        starts = rng.uniform(-6, 6, size=(n, 3)) + (60.0 if bi % 7 == 3 else 0.0)
        ray = bi % 3 == 0
        batches.append(batch(starts, rng.normal(size=(n, 3)) * 3, 0.0,
                             math.inf if ray else 1.0, f"L{bi}"))
    cones = [scene_cone(Cone((0, 0, 1), (0, 0, -1), 0.5, height=2.0), similarity(1), "A"),
             scene_cone(Cone((1, 0, 0), (0, 1, 0), 0.3), similarity(2), "B"),
             scene_cone(Cone((0, 0, 0), (0, 0, 1), 0.7, height=3.0, h_min=1.0, capped=False),
                        name="C")]
    table = solve(cones, batches)
    assert len(solve_module._packs(batches)) < 10  # (else this tests nothing new)
    for ci, sc in enumerate(cones):
        for bi, b in enumerate(batches):
            alone = solve([sc], [b])
            mine = (table.cone == ci) & (table.batch == bi)
            assert table.pairs[ci, bi] == len(alone) == mine.sum()
            np.testing.assert_array_equal(table.t[mine], alone.t)
            np.testing.assert_array_equal(table.kind[mine], alone.kind)
            np.testing.assert_array_equal(table.index[mine], alone.index)
            np.testing.assert_array_equal(table.points[mine], alone.points)
    key = np.stack([table.cone, table.batch, table.index])
    assert (np.diff(key[0] * 10**9 + key[1] * 10**5 + key[2]) >= 0).all()
    assert table.pairs.sum() > 100 and table.lines == sum(sizes)


def test_no_batches_or_cones_give_an_empty_table():
    assert len(solve([], [batch([(0, 0, 0)], [(1, 0, 0)])])) == 0
    assert len(solve([scene_cone(Cone((0, 0, 0), (0, 0, 1), 0.5))], [])) == 0


def test_merge_joins_close_hits_of_one_cone_only():
    cones = [scene_cone(Cone((0, 0, 0), (0, 0, 1), 0.5), name="A"),
             scene_cone(Cone((0, 0, 0.001), (0, 0, 1), 0.5), name="B")]
    lines = batch([(-5, 0, 2), (-5, 0.001, 2), (-5, 0.002, 2)], [(1, 0, 0)] * 3, -math.inf,
                  math.inf)
    table = solve(cones, [lines])
    assert len(table) == 12
    merged = merge(table, 0.0015)  # chained: 0 - 0.001 - 0.002 are one cluster per rim point
    assert len(merged) == 4
    assert sorted(merged.cone.tolist()) == [0, 0, 1, 1]
    left = merged.points[(merged.cone == 0) & (merged.points[:, 0] < 0)]
    np.testing.assert_allclose(left[:, 1], [0.001], atol=1e-12)
    assert len(merge(table, 0.0)) == 12
    assert len(merge(table, 1e-4)) == 12


@pytest.mark.parametrize("distance", [0.05, 0.3])
def test_merge_makes_one_marker_per_chain_of_close_hits(distance):
    cone = Cone((0, 0, 0), (0, 0, 1), 0.5)
    o, d = random_lines(400, 7, spread=1.0)
    table = solve([scene_cone(cone)], [batch(o, d, -math.inf, math.inf)])
    merged = merge(table, distance)
    # Brute force single linkage: connected components of the "closer than" graph.
    close = np.linalg.norm(table.points[:, None] - table.points[None], axis=2) < distance
    label = np.arange(len(table))
    for _ in range(len(table)):
        label = np.where(close, label[None, :], len(table)).min(axis=1)
    groups = np.unique(label)
    assert 0 < len(merged) == len(groups) < len(table)
    means = np.array([table.points[label == g].mean(axis=0) for g in groups])
    np.testing.assert_allclose(merged.points, means, atol=1e-12)


def hit_table(points, cone):
    """A HitTable of the given points (t, index: the row), for merge()."""
    n = len(points)
    rows = np.arange(n)
    return HitTable(np.asarray(points, float), rows.astype(float), np.zeros(n, np.int64),
                    np.asarray(cone, np.int64), np.zeros(n, np.int64), rows,
                    np.zeros((2, 1), np.int64), n)


@pytest.fixture(scope="module")
def many_hits():
    rng = np.random.default_rng(5)
    return hit_table(rng.uniform(-2, 2, size=(20_000, 3)), rng.integers(0, 2, 20_000))


def test_a_tiny_merge_distance_keeps_every_hit_and_finds_no_pair(many_hits):
    # floor(points / 1e-30) overflowed int64: every hit in one cell, all pairs compared.
    from addon import solve as solve_module

    cells = solve_module._cells(many_hits.points, 1e-30)
    assert cells.min() >= 0 and cells.max() <= 2**40
    assert len(np.unique(cells, axis=0)) == len(many_hits)  # one hit per cell
    i, _j = _close_pairs(many_hits, 1e-30)
    assert len(i) == 0
    merged = merge(many_hits, 1e-30)
    assert len(merged) == len(many_hits)
    np.testing.assert_array_equal(merged.points, many_hits.points)


def test_a_huge_merge_distance_makes_one_marker_per_cone_from_few_pairs(many_hits):
    i, j = _close_pairs(many_hits, 1e6)
    assert len(i) < len(many_hits)  # enough to chain each cone's hits, not all pairs
    assert (many_hits.cone[i] == many_hits.cone[j]).all()
    merged = merge(many_hits, 1e6)
    assert merged.cone.tolist() == [0, 1]
    for c in (0, 1):
        mine = many_hits.cone == c
        np.testing.assert_allclose(merged.points[c], many_hits.points[mine].mean(axis=0))
        assert merged.index[c] == np.flatnonzero(mine)[0]


def test_identical_hits_merge_at_any_tiny_distance():
    table = hit_table([(1.0, 2.0, 3.0), (1.0, 2.0, 3.0), (1.0, 2.0, 3.5)], [0, 0, 0])
    assert len(merge(table, 1e-30)) == 2
    assert len(merge(table, 0.6)) == 1


def test_a_merged_hit_keeps_its_first_hits_t_kind_and_index():
    table = hit_table([(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (5.0, 0.0, 0.0)], [0, 0, 0])
    table.kind[:] = [2, 1, 1]
    merged = merge(table, 0.2)
    assert len(merged) == 2
    np.testing.assert_allclose(merged.points[0], [0.05, 0, 0])
    assert (merged.t[0], merged.kind[0], merged.index[0]) == (0.0, 2, 0)
    assert "first hit" in merge.__doc__
    pytest.importorskip("bpy")
    from addon.properties import MERGE_DESCRIPTION

    assert "t, kind, source and index of the group's first hit" in MERGE_DESCRIPTION


def _single_linkage(points, cone, distance):
    """Brute force: each hit's lowest row over the chains of the "closer than" graph."""
    close = ((np.linalg.norm(points[:, None] - points[None], axis=2) < distance)
             & (cone[:, None] == cone[None]))
    label = np.arange(len(points))
    while True:
        new = np.where(close, label[None, :], len(points)).min(axis=1)
        if np.array_equal(new, label):
            return label
        label = new


def _labels(table, i, j):
    from addon import solve as solve_module

    return solve_module._components(len(table), i, j)


def _blobs(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 1, size=(6, 3))
    points = np.concatenate([c + rng.normal(size=(400, 3)) * 0.05 for c in centres])
    return hit_table(points, rng.integers(0, 2, len(points)))


def _lattice():
    # Each point of a grid of spacing 0.125 (exact in binary) three times: the copies are close,
    # neighbours are exactly the merge distance apart (not closer than it), or just closer.
    grid = np.stack(np.meshgrid(*[np.arange(8) * 0.125] * 3, indexing="ij"), -1).reshape(-1, 3)
    return hit_table(np.repeat(grid, 3, axis=0), np.zeros(3 * len(grid), np.int64))


def _gapped():
    # Along x, merge distance 1 (cliques 0.577 wide): dense clusters A, B and C in cells 0, 2
    # and 4. A and B are joined only by hits that come last in their cells (x = 0.55, 1.2), so
    # a large pair of cells is searched; B and C are candidates with no close pair at all.
    rng = np.random.default_rng(2)

    def cluster(x0, extra):
        bulk = np.column_stack([x0 + rng.uniform(0, 0.05, 200), rng.uniform(0, 0.01, (200, 2))])
        return np.concatenate([bulk, np.array([[x, 0.005, 0.005] for x in extra]).reshape(-1, 3)])

    points = np.concatenate([cluster(0.0, [0.55]), cluster(1.5, [1.2]), cluster(2.6, [])])
    return hit_table(points, np.zeros(len(points), np.int64))


@pytest.mark.parametrize("path", ["neighbour", "clique", "merge"])
@pytest.mark.parametrize("case", [("blobs", 0.02), ("blobs", 0.06), ("blobs", 0.15),
                                  ("lattice", 0.125), ("lattice", 0.125 * 1.0000001),
                                  ("gapped", 1.0)])
def test_every_pairing_gives_the_groups_of_brute_force_single_linkage(case, path):
    from addon import solve as solve_module

    name, distance = case
    table = {"blobs": lambda: _blobs(11), "lattice": _lattice, "gapped": _gapped}[name]()
    expected = _single_linkage(table.points, table.cone, distance)
    if path == "neighbour":
        got = _labels(table, *solve_module._neighbour_pairs(
            table, distance, solve_module._cells(table.points, distance)))
    elif path == "clique":
        got = _labels(table, *solve_module._clique_pairs(
            table, distance, distance * solve_module._CLIQUE, table.points.min(axis=0)))
    else:
        got = _labels(table, *solve_module._close_pairs(table, distance))
        merged = merge(table, distance)
        assert len(merged) == len(np.unique(expected))
    np.testing.assert_array_equal(got, expected)
    if name == "lattice":
        assert len(np.unique(expected)) == (512 if distance == 0.125 else 1)
    if name == "gapped":
        assert len(np.unique(expected)) == 2


def test_a_dense_cloud_is_chained_by_about_one_pair_per_hit():
    # 50,000 hits, merge distance a third of their extent: every pair of cells of that size
    # would compare ~4e8 pairs; cliques take a star each and one close pair per joined cell.
    rng = np.random.default_rng(4)
    table = hit_table(rng.uniform(0, 1, size=(50_000, 3)), np.zeros(50_000, np.int64))
    i, j = _close_pairs(table, 0.3)
    assert len(i) < 2 * len(table)
    assert np.all(np.linalg.norm(table.points[i] - table.points[j], axis=1) < 0.3)
    merged = merge(table, 0.3)
    assert len(merged) == 1
    np.testing.assert_allclose(merged.points[0], table.points.mean(axis=0))

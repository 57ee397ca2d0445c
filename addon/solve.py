"""Every (line batch, cone) pair solved in the cone's local frame, gathered in flat arrays.

The lines are mapped into the cone's object space with the inverse of matrix_world (float64):
there the cone is the circular one read_cone() found, whatever the object's scale, shear or
parents, and the parameter t of each line is unchanged by the affine map. So the hit points are
evaluated on the original world-space lines at the local t (no round trip through the inverse).
"""

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .solver import intersect


@dataclass
class HitTable:
    points: np.ndarray  # (H, 3) world
    t: np.ndarray  # (H,) on the source line
    kind: np.ndarray  # (H,) solver Kind values
    cone: np.ndarray  # (H,) index into the cones
    batch: np.ndarray  # (H,) index into the batches
    index: np.ndarray  # (H,) edge index, -1 for an empty
    pairs: np.ndarray  # (C, B) number of hits per (cone, batch)
    lines: int  # lines solved against each cone (all batches)

    def __len__(self):
        return len(self.t)

    def take(self, rows, points=None):
        return HitTable(self.points[rows] if points is None else points, self.t[rows],
                        self.kind[rows], self.cone[rows], self.batch[rows], self.index[rows],
                        self.pairs, self.lines)


def _bounding_sphere(scene_cone):
    """World centre and radius around a finite cone; None for an infinite one."""
    cone = scene_cone.cone
    if not math.isfinite(cone.height):
        return None
    half = (cone.height - cone.h_min) / 2
    centre = cone.vertex + cone.axis * (cone.h_min + half)
    # Padded: a line touching the rim touches this tight sphere too, and rounding must not cull
    # it (culling is only a shortcut; a slightly wider sphere just solves a few more lines).
    radius = math.hypot(half, cone.height * cone.slope) * (1 + 1e-6)
    matrix = scene_cone.matrix_world
    stretch = np.linalg.svd(matrix[:3, :3], compute_uv=False)[0]
    return matrix[:3, :3] @ centre + matrix[:3, 3], radius * stretch


# Batches of fewer lines than this are solved in packs of up to _PACK lines: a scene of
# thousands of empties or small meshes is as many batches, and a call per (cone, batch) cost a
# hundred times its solve. A bigger batch is its own pack: copying it would gain nothing.
_SMALL = 1 << 12
_PACK = 1 << 16


@dataclass
class Lines:
    """The lines of several batches in one set of arrays."""

    origins: np.ndarray  # (N, 3) world
    directions: np.ndarray
    t_min: np.ndarray  # (N,)
    t_max: np.ndarray
    index: np.ndarray  # (N,) edge index, -1 for an empty
    batch: np.ndarray  # (N,) index into all the batches


def stack_lines(batches, ids=None) -> Lines:
    """The batches' lines stacked in their order; ids: the batches' indices among all the
    batches (default: their positions in batches)."""
    def flat(name):  # one batch (the operator's usual case: one mesh) is used without a copy
        columns = [getattr(b, name) for b in batches]
        return columns[0] if len(columns) == 1 else np.concatenate(columns)

    ids = np.arange(len(batches)) if ids is None else ids
    return Lines(*(flat(n) for n in ("origins", "directions", "t_min", "t_max", "index")),
                 np.repeat(ids, [len(b) for b in batches]))


@dataclass
class _Pack(Lines):
    """Lines of consecutive batches with each line's world box (unbounded for a ray or a line)
    and the pack's, for the culling."""

    lo: np.ndarray  # (N, 3)
    hi: np.ndarray
    box_lo: np.ndarray  # (3,); +inf for no lines, which no sphere reaches
    box_hi: np.ndarray


def _packs(batches) -> list[_Pack]:
    """The batches in packs, in their order (each cone's hits come in the order of its batches
    and their lines)."""
    packs, group, size = [], [], 0
    for bi, batch in enumerate([*batches, None]):
        small = batch is not None and len(batch) < _SMALL
        if small:
            group.append(bi)
            size += len(batch)
        if group and (size >= _PACK or not small):
            packs.append(_pack([batches[i] for i in group], group))
            group, size = [], 0
        if batch is not None and not small:
            packs.append(_pack([batch], [bi]))
    return packs


def _pack(batches, ids) -> _Pack:
    lines = stack_lines(batches, ids)
    finite = (np.isfinite(lines.t_min) & np.isfinite(lines.t_max))[:, None]
    with np.errstate(invalid="ignore"):  # inf * 0 on the unbounded lines, replaced below
        a = lines.origins + lines.t_min[:, None] * lines.directions
        b = lines.origins + lines.t_max[:, None] * lines.directions
    lo = np.where(finite, np.minimum(a, b), -np.inf)
    hi = np.where(finite, np.maximum(a, b), np.inf)
    return _Pack(**vars(lines), lo=lo, hi=hi, box_lo=lo.min(axis=0, initial=np.inf),
                 box_hi=hi.max(axis=0, initial=-np.inf))


def _outside(lo, hi, centre):
    """Squared distances from centre to the boxes [lo, hi] (rows; unbounded sides: 0)."""
    # At most one of the two terms is positive per coordinate.
    gap = np.maximum(lo - centre, 0.0)
    gap += np.maximum(centre - hi, 0.0)
    return np.einsum("...i,...i->...", gap, gap)


def _candidates(sphere, pack):
    """Lines of the pack whose box reaches the sphere (None: all of them)."""
    if sphere is None:
        return None  # an infinite cone
    centre, radius = sphere
    if _outside(pack.box_lo, pack.box_hi, centre) > radius**2:
        return np.empty(0, dtype=np.int64)
    if not np.isfinite(pack.lo).any():
        return None  # rays or lines only: no box to test
    return np.flatnonzero(_outside(pack.lo, pack.hi, centre) <= radius**2)


def to_local(matrix_world: np.ndarray, origins: np.ndarray, directions: np.ndarray):
    """World lines in an object's local frame (float64; t is unchanged by the affine map)."""
    inverse = np.linalg.inv(matrix_world)
    return _apply(inverse, origins, True), _apply(inverse, directions, False)


def _apply(matrix, rows, translate):
    """matrix (4, 4) applied to rows (n, 3), written out rather than a BLAS product, whose
    rounding depends on how many rows it gets: an edge has the same local line, and so the same
    hits, whatever is solved with it. Returned as the transpose of contiguous (3, n) rows, the
    layout the solver reads columns from."""
    out = np.empty((3, len(rows)))
    scratch = np.empty(len(rows))
    for i in range(3):
        np.multiply(rows[:, 0], matrix[i, 0], out=out[i])
        for j in (1, 2):
            np.multiply(rows[:, j], matrix[i, j], out=scratch)
            out[i] += scratch
        if translate:
            out[i] += matrix[i, 3]
    return out.T


def solve(cones, batches) -> HitTable:
    """All hits of all batches with all cones (SceneCone / LineBatch lists)."""
    packs = _packs(batches)
    pairs = np.zeros((len(cones), len(batches)), dtype=np.int64)
    parts = []
    for ci, scene_cone in enumerate(cones):
        sphere = _bounding_sphere(scene_cone)
        for pack in packs:
            rows = _candidates(sphere, pack)
            if rows is not None and len(rows) == 0:
                continue
            some = slice(None) if rows is None else rows
            origins, directions = pack.origins[some], pack.directions[some]
            hits = intersect(scene_cone.cone,
                             *to_local(scene_cone.matrix_world, origins, directions),
                             pack.t_min[some], pack.t_max[some])
            # SEGMENT ends may be +-inf (a ray along a generator): only finite ends are hits.
            line, end = np.nonzero(np.isfinite(hits.t))
            t = hits.t[line, end]
            points = origins[line] + t[:, None] * directions[line]
            source = line if rows is None else rows[line]
            batch = pack.batch[source]
            pairs[ci] += np.bincount(batch, minlength=len(batches))
            parts.append((points, t, hits.kind[line], np.full(len(t), ci), batch,
                          pack.index[source]))
    if not parts:
        parts = [(np.empty((0, 3)), *(np.empty(0),) * 2, *(np.empty(0, dtype=np.int64),) * 3)]
    points, t, kind, cone, batch, index = (np.concatenate(col) for col in zip(*parts, strict=True))
    return HitTable(points, t, kind.astype(np.int64), cone.astype(np.int64),
                    batch.astype(np.int64), index.astype(np.int64), pairs,
                    sum(len(b) for b in batches))


_NEIGHBOURS = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)])


def _hash(cone, cells):
    # Collisions only cost extra candidate pairs: every pair is checked by cone and distance.
    return (cone * 73856093) ^ (cells[:, 0] * 19349663) ^ (cells[:, 1] * 83492791) ^ (
        cells[:, 2] * 2654435761)


# Cells are never finer than this fraction of the hits' extent: cell coordinates stay far below
# the int64 range whatever the merge distance (floor(points / 1e-30) would overflow).
FINEST_CELL = 2.0**-40
# Candidate pairs are gathered at most this many at a time (bounded memory).
CHUNK = 1 << 22
# A cloud is dense when the hits of its cells of size distance make more than this many pairs
# per hit: comparing all of them would be quadratic (_clique_pairs instead).
_SPARSE = 32
# Cells of this times the distance are cliques: their diagonal is distance / 1.001, a margin far
# above the rounding of cell coordinates (at most 2**40 cells across, ulps of 1e-4 cell).
_CLIQUE = 1.0 / (math.sqrt(3.0) * 1.001)
# The other cells of such a grid that can hold a hit closer than distance to one in cell 0 are
# those up to two away on each axis; one of each pair of opposite offsets is enough.
_FORWARD = np.array([o for o in itertools.product(range(-2, 3), repeat=3) if o > (0, 0, 0)])
# Hits of each cell compared first with those of its neighbours (all of a small cell).
_SAMPLE = 4
# Two cliques with more hit pairs than this are searched for one close pair, _BLOCK at a time.
_DENSE = 4096
_BLOCK = 1 << 16


def _star(table):
    """(first hit of its cone, hit) for every other hit: each cone's hits as one group."""
    order = np.lexsort((np.arange(len(table)), table.cone))
    cones = table.cone[order]
    return _stars(order, np.flatnonzero(np.r_[True, cones[1:] != cones[:-1]]))


def _stars(order, starts):
    """(first row of its group, row) for every other row, the groups being the runs of order
    that begin at starts."""
    first = np.repeat(order[starts], np.diff(np.r_[starts, len(order)]))
    keep = first != order
    return first[keep], order[keep]


def _ranges(starts, counts):
    """(k, position) for every position of the ranges starts[k] .. starts[k] + counts[k] - 1."""
    owner = np.repeat(np.arange(len(counts)), counts)
    offset = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, starts[owner] + offset


def _cells(points, distance):
    """Integer grid cells of size distance (at least FINEST_CELL of the extent) from the lowest
    corner of points: coordinates in [0, 2**40], never an int64 overflow."""
    lo = points.min(axis=0)
    cell = max(distance, float((points.max(axis=0) - lo).max()) * FINEST_CELL)
    return np.floor((points - lo) / cell).astype(np.int64)


def _close_pairs(table, distance):
    """(i, j): hits of the same cone closer than distance, enough of them to chain every group.

    When the whole bounding box is shorter than distance, every hit of a cone is close to every
    other: one pair per hit instead of all. A sparse cloud compares the hits of neighbouring
    cells of size distance; a dense one (where that would be most of all pairs) goes through
    cells that are cliques (_clique_pairs)."""
    lo = table.points.min(axis=0)
    span = table.points.max(axis=0) - lo
    if distance > float(np.linalg.norm(span)):
        return _star(table)
    cells = _cells(table.points, distance)
    _, sizes = np.unique(np.column_stack([table.cone, cells]), axis=0, return_counts=True)
    dense = (sizes.astype(float) ** 2).sum() > _SPARSE * len(table)
    cell = distance * _CLIQUE
    if dense and cell >= float(span.max()) * FINEST_CELL:
        return _clique_pairs(table, distance, cell, lo)
    return _neighbour_pairs(table, distance, cells)


def _neighbour_pairs(table, distance, cells):
    """Close pairs among the hits of neighbouring cells of size distance (all of them)."""
    keys = _hash(table.cone, cells)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    found_i, found_j = [], []
    for offset in _NEIGHBOURS:
        probe = _hash(table.cone, cells + offset)
        lo_rows = np.searchsorted(sorted_keys, probe, "left")
        counts = np.searchsorted(sorted_keys, probe, "right") - lo_rows
        ends = np.cumsum(counts)
        start = 0
        while start < len(table):
            # Rows start:stop hold at most CHUNK candidates (or one row, however many).
            stop = max(start + 1, int(np.searchsorted(ends, ends[start] - counts[start] + CHUNK,
                                                      "right")))
            rows = np.arange(start, min(stop, len(table)))
            owner, position = _ranges(lo_rows[rows], counts[rows])
            i, j = rows[owner], order[position]
            keep = (i < j) & (table.cone[i] == table.cone[j])
            i, j = i[keep], j[keep]
            close = np.linalg.norm(table.points[i] - table.points[j], axis=1) < distance
            found_i.append(i[close])
            found_j.append(j[close])
            start = rows[-1] + 1
    return np.concatenate(found_i), np.concatenate(found_j)


def _clique_pairs(table, distance, cell, lo):
    """Close pairs that chain every group of a dense cloud, in about linear time.

    In cells of size distance / (sqrt(3) 1.001) every two hits are closer than distance: each
    cell's hits are joined by a star. Two cells up to two apart may hold close hits: their first
    few hits are compared; of the pairs of cells that leaves apart, a small one compares all its
    hits, a large one looks for one close pair, block by block, while the two are not joined."""
    n = len(table)
    cells = np.floor((table.points - lo) / cell).astype(np.int64)
    keys = np.column_stack([table.cone, cells])
    order = np.lexsort(keys.T[::-1])
    sorted_keys = keys[order]
    fresh = np.r_[True, (sorted_keys[1:] != sorted_keys[:-1]).any(axis=1)]
    starts = np.flatnonzero(fresh)
    sizes = np.diff(np.r_[starts, n])
    group = np.empty(n, dtype=np.int64)
    group[order] = np.cumsum(fresh) - 1
    star_i, star_j = _stars(order, starts)
    found_i, found_j = [star_i], [star_j]

    a, b = _neighbour_cells(sorted_keys[starts])
    # First the first few hits of each cell against those of the other: that joins nearly every
    # pair of cells of a dense cloud. Then all the hits of the pairs not joined yet.
    sample = np.minimum(sizes, _SAMPLE)
    i, j = _pairs_between(table.points, order, starts, sample, a, b, distance)
    found_i.append(i)
    found_j.append(j)
    joined = _components(len(starts), group[i], group[j])
    left = (joined[a] != joined[b]) & ((sizes[a] > _SAMPLE) | (sizes[b] > _SAMPLE))
    a, b = a[left], b[left]
    small = sizes[a] * sizes[b] <= _DENSE
    i, j = _pairs_between(table.points, order, starts, sizes, a[small], b[small], distance)
    found_i.append(i)
    found_j.append(j)
    # The dense pairs, joined as they are found (a union-find over the cells).
    cross = np.concatenate(found_i[1:]), np.concatenate(found_j[1:])
    parent = _components(len(starts), group[cross[0]], group[cross[1]]).tolist()

    def root(g):
        while parent[g] != g:
            parent[g] = parent[parent[g]]
            g = parent[g]
        return g

    for ga, gb in zip(a[~small].tolist(), b[~small].tolist(), strict=True):
        ra, rb = root(ga), root(gb)
        if ra == rb:
            continue
        pair = _first_close_pair(table.points, order[starts[ga]:starts[ga] + sizes[ga]],
                                 order[starts[gb]:starts[gb] + sizes[gb]], distance)
        if pair is not None:
            parent[max(ra, rb)] = min(ra, rb)
            found_i.append(np.array([pair[0]]))
            found_j.append(np.array([pair[1]]))
    return np.concatenate(found_i), np.concatenate(found_j)


def _neighbour_cells(cell_keys):
    """(a, b): cells (rows of cell_keys: cone, x, y, z) of one cone with b = a + an offset of
    _FORWARD. Found by hash, kept only where the keys match exactly."""
    cone, cells = cell_keys[:, 0], cell_keys[:, 1:]
    hashes = _hash(cone, cells)
    order = np.argsort(hashes, kind="stable")
    sorted_hashes = hashes[order]
    found_a, found_b = [], []
    for offset in _FORWARD:
        target = cells + offset
        probe = _hash(cone, target)
        left = np.searchsorted(sorted_hashes, probe, "left")
        a, position = _ranges(left, np.searchsorted(sorted_hashes, probe, "right") - left)
        b = order[position]
        exact = (cone[b] == cone[a]) & (cells[b] == target[a]).all(axis=1)
        found_a.append(a[exact])
        found_b.append(b[exact])
    return np.concatenate(found_a), np.concatenate(found_b)


def _pairs_between(points, order, starts, sizes, a, b, distance):
    """Close pairs among all pairs of hits of cells a[k] and b[k], CHUNK candidates at a time."""
    count = sizes[a] * sizes[b]
    ends = np.cumsum(count)
    found_i, found_j = [np.empty(0, dtype=np.int64)], [np.empty(0, dtype=np.int64)]
    start = 0
    while start < len(a):
        stop = max(start + 1, int(np.searchsorted(ends, ends[start] - count[start] + CHUNK,
                                                  "right")))
        k = np.arange(start, min(stop, len(a)))
        owner, local = _ranges(np.zeros(len(k), dtype=np.int64), count[k])
        pair = k[owner]
        width = sizes[b[pair]]
        i = order[starts[a[pair]] + local // width]
        j = order[starts[b[pair]] + local % width]
        close = np.linalg.norm(points[i] - points[j], axis=1) < distance
        found_i.append(i[close])
        found_j.append(j[close])
        start = k[-1] + 1
    return np.concatenate(found_i), np.concatenate(found_j)


def _first_close_pair(points, rows_a, rows_b, distance):
    """A pair of the two cells' hits closer than distance (rows), or None; _BLOCK at a time."""
    other = points[rows_b]
    step = max(1, _BLOCK // len(rows_b))
    for start in range(0, len(rows_a), step):
        rows = rows_a[start:start + step]
        close = np.linalg.norm(points[rows][:, None, :] - other[None, :, :], axis=2) < distance
        hit = np.flatnonzero(close)
        if hit.size:
            return int(rows[hit[0] // len(rows_b)]), int(rows_b[hit[0] % len(rows_b)])
    return None


def _components(n, i, j):
    """The connected components of n nodes joined by the pairs (i, j): each node's lowest."""
    labels = np.arange(n)
    while True:
        low = np.minimum(labels[i], labels[j])
        new = labels.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]
        if np.array_equal(new, labels):
            return labels
        labels = new


def merge(table: HitTable, distance: float) -> HitTable:
    """Hits of the same cone closer than distance (chained) become one, at their mean.

    A merged hit sits at the mean of its group but keeps the t, kind, batch and index of the
    group's first hit (lowest row): t is that hit's parameter on its own line, not the mean's.
    """
    if distance <= 0.0 or len(table) < 2:
        return table
    labels = _components(len(table), *_close_pairs(table, distance))
    first, group = np.unique(labels, return_inverse=True)
    size = np.bincount(group)
    mean = np.stack([np.bincount(group, table.points[:, k]) for k in range(3)], axis=1)
    return table.take(first, mean / size[:, None])

"""Every (line batch, cone) pair solved in the cone's local frame, gathered in flat arrays.

The lines are mapped into the cone's object space with the inverse of matrix_world (float64):
there the cone is the circular one read_cone() found, whatever the object's scale, shear or
parents, and the parameter t of each line is unchanged by the affine map. So the hit points are
evaluated on the original world-space lines at the local t (no round trip through the inverse).
"""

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


def _bounds(batch):
    """Per-line world AABB of the finite lines (unbounded ones: never culled), and the batch's."""
    if np.isfinite(batch.t_min).all() and np.isfinite(batch.t_max).all():
        a = batch.origins + batch.t_min[:, None] * batch.directions
        b = batch.origins + batch.t_max[:, None] * batch.directions
        lo, hi = np.minimum(a, b), np.maximum(a, b)
    else:
        lo = np.full(batch.origins.shape, -np.inf)
        hi = np.full(batch.origins.shape, np.inf)
    return lo, hi, lo.min(axis=0, initial=np.inf), hi.max(axis=0, initial=-np.inf)


def _candidates(sphere, bounds):
    """Rows whose AABB reaches the sphere (all rows when the cone is infinite)."""
    if sphere is None:
        return None
    centre, radius = sphere
    lo, hi, batch_lo, batch_hi = bounds
    if not (np.isfinite(batch_lo).all() and np.isfinite(batch_hi).all()):
        return None
    outside = np.maximum(batch_lo - centre, 0) + np.maximum(centre - batch_hi, 0)
    if outside @ outside > radius**2:
        return np.empty(0, dtype=np.int64)
    # At most one of the two terms is positive per coordinate.
    gap = np.maximum(lo - centre, 0.0)
    gap += np.maximum(centre - hi, 0.0)
    return np.flatnonzero(np.einsum("ij,ij->i", gap, gap) <= radius**2)


def to_local(matrix_world: np.ndarray, origins: np.ndarray, directions: np.ndarray):
    """World lines in an object's local frame (float64; t is unchanged by the affine map)."""
    inverse = np.linalg.inv(matrix_world)
    return origins @ inverse[:3, :3].T + inverse[:3, 3], directions @ inverse[:3, :3].T


def solve(cones, batches) -> HitTable:
    """All hits of all batches with all cones (SceneCone / LineBatch lists)."""
    pairs = np.zeros((len(cones), len(batches)), dtype=np.int64)
    parts = []
    bounds = [_bounds(b) for b in batches]
    for ci, scene_cone in enumerate(cones):
        sphere = _bounding_sphere(scene_cone)
        for bi, (batch, box) in enumerate(zip(batches, bounds, strict=True)):
            rows = _candidates(sphere, box)
            if rows is None:
                rows = slice(None)
            elif len(rows) == 0:
                continue
            origins, directions = batch.origins[rows], batch.directions[rows]
            hits = intersect(scene_cone.cone,
                             *to_local(scene_cone.matrix_world, origins, directions),
                             batch.t_min[rows], batch.t_max[rows])
            # SEGMENT ends may be +-inf (a ray along a generator): only finite ends are hits.
            line, end = np.nonzero(np.isfinite(hits.t))
            t = hits.t[line, end]
            points = origins[line] + t[:, None] * directions[line]
            pairs[ci, bi] = len(t)
            parts.append((points, t, hits.kind[line], np.full(len(t), ci), np.full(len(t), bi),
                          batch.index[rows][line]))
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


def _star(table):
    """(first hit of its cone, hit) for every other hit: each cone's hits as one group."""
    order = np.lexsort((np.arange(len(table)), table.cone))
    cones = table.cone[order]
    starts = np.flatnonzero(np.r_[True, cones[1:] != cones[:-1]])
    first = np.repeat(order[starts], np.diff(np.r_[starts, len(order)]))
    keep = first != order
    return first[keep], order[keep]


def _cells(points, distance):
    """Integer grid cells of size distance (at least FINEST_CELL of the extent) from the lowest
    corner of points: coordinates in [0, 2**40], never an int64 overflow."""
    lo = points.min(axis=0)
    cell = max(distance, float((points.max(axis=0) - lo).max()) * FINEST_CELL)
    return np.floor((points - lo) / cell).astype(np.int64)


def _close_pairs(table, distance):
    """(i, j): hits of the same cone closer than distance, enough of them to chain every group.

    Hits closer than distance are found in a grid of cells of that size (relative to the
    lowest corner, at least FINEST_CELL of the extent). When the whole bounding box is shorter
    than distance, every hit of a cone is close to every other: one pair per hit instead of all.
    """
    lo = table.points.min(axis=0)
    span = table.points.max(axis=0) - lo
    if distance > float(np.linalg.norm(span)):
        return _star(table)
    cells = _cells(table.points, distance)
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
            n = counts[rows]
            i = np.repeat(rows, n)
            within = np.arange(len(i)) - np.repeat(np.cumsum(n) - n, n)
            j = order[np.repeat(lo_rows[rows], n) + within]
            keep = (i < j) & (table.cone[i] == table.cone[j])
            i, j = i[keep], j[keep]
            close = np.linalg.norm(table.points[i] - table.points[j], axis=1) < distance
            found_i.append(i[close])
            found_j.append(j[close])
            start = rows[-1] + 1
    return np.concatenate(found_i), np.concatenate(found_j)


def merge(table: HitTable, distance: float) -> HitTable:
    """Hits of the same cone closer than distance (chained) become one, at their mean.

    A merged hit sits at the mean of its group but keeps the t, kind, batch and index of the
    group's first hit (lowest row): t is that hit's parameter on its own line, not the mean's.
    """
    if distance <= 0.0 or len(table) < 2:
        return table
    i, j = _close_pairs(table, distance)
    labels = np.arange(len(table))
    while True:
        low = np.minimum(labels[i], labels[j])
        new = labels.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    first, group = np.unique(labels, return_inverse=True)
    size = np.bincount(group)
    mean = np.stack([np.bincount(group, table.points[:, k]) for k in range(3)], axis=1)
    return table.take(first, mean / size[:, None])

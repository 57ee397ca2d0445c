"""Blender's own mesh raycast as an independent reference for the analytic solver.

Needs bpy / mathutils (import it lazily from code that must also run without Blender).

    from addon import raycast
    results = raycast.verify(bpy.context)                   # the selection, as the operator sees it
    results = raycast.verify(objects, depsgraph, proxy_sides=256, tolerance_scale=1.0,
                             edge_mode="SEGMENT", empty_mode="RAY", empty_axis="Z")
    for r in results:                                       # one PairResult per (cone, line source)
        print(r.cone, r.source, r.ok, r.matched, r.max_deviation, r.tolerance, r.grazing)

verify(objects_or_context, depsgraph=None, *, proxy_sides=256, tolerance_scale=1.0, **line_options)
    objects: any iterable of objects, or a bpy Context (its selected objects, those in edit mode,
    and its depsgraph). Split as the operator splits them (addon.cones.split_selection): usable
    cones are cones, unusable ones and markers are skipped, the others line sources
    (read_lines() with the operator's options edge_mode / empty_mode / empty_axis / evaluated).
    Analytic hits come from addon.solve.solve(), the operator's own code path. Returns
    list[PairResult], one per (cone, line batch) pair, in cone order then batch order.
    verify_pairs() does the same for cones and batches the caller has already read (the batch
    checker), optionally with its own HitTable.

The pieces, usable on their own:
- Caster: all hits of many lines with one mesh, through ONE reused BVHTree in object space.
  Caster.from_object(obj, depsgraph) (the evaluated mesh with its modifiers, in edit mode too:
  the mesh read_cone() fits) or Caster.from_polygons(vertices, polygons).
  cast(origins, directions, t_min, t_max) returns RayHits: the sorted parameters t on the
  caller's own lines (not distances), per line.
- proxy_polygons(cone, sides, height): the inscribed polygon mesh of an analytic cone. Spots,
  cone empties and marked cones are cast against it. It goes straight into a BVHTree, so no mesh
  datablock is ever created and none can be left behind. cast_proxy(cone, sides, origins,
  directions, t_min, t_max): the RayHits of lines with it; an infinite cone's proxies come in
  height classes, each cast by the lines that reach into it (a proxy's noise grows with its size).
- compare(...): analytic hits against RayHits for one pair, aware that the mesh is an inscribed
  polygon (see "Tolerance and grazing" below); compare_sources(...) the same for the stacked
  lines of several sources at once, one result per source (verify_pairs: one call per cone).

How all hits are found. The tree normalises directions and only takes finite distances, so each
line is first clipped (in float64) to the mesh's bounding sphere: infinite lines and rays become
a finite stretch starting on the sphere, which also moves far-away origins close to the mesh
before they are rounded to mathutils' 32-bit floats. Casting starts there; after every hit at
distance d the next cast starts STEP (2^-21 of the mesh's coordinate size, a few float32 ulps)
past it, from a fresh float64 origin on the line, with the remaining distance; t = t_start +
d / |D|. Duplicates: a line meets a face's plane once, so a face that reports a second hit on
the same line is dropped (a long thin face's hits are noisy by far more than STEP along the
line: restarted past one, the tree finds the same crossing again, even past the next one). A
line through a shared edge or vertex is reported once per face there, at t values that differ
by float32 noise (more for oblique hits on thin faces). Along a line a closed or convex mesh is
alternately entered and left, so a hit whose face points the same way (sign of normal .
direction) as the previous hit, within the two faces' noise (face_noise, at least MERGE) over
|cos(incidence)| of it, is that hit again and is dropped. Genuinely distinct close hits (in and
out at a rim, a corner cut off) face opposite ways and are kept however close they are.

Tolerance and grazing. A mesh cone with n sides is an inscribed polygon: its surface lies
between the true cone and the "inner" cone of slope tan(theta) cos(pi/n) (same apex, axis and
caps; the radial gap at radius r is r (1 - cos(pi/n))). Both bound convex solids nested around the
polygon's solid, so where a line enters (or leaves) all three, the polygon's hit lies between
the true cone's t and the inner cone's t. The tolerance of each hit is therefore
|t_true - t_inner| -- to first order gap cos(theta) / (|cos(incidence)| |D|), the formula the
issue names, but exact for caps (no gap: tolerance 0 there), rims and steep lines -- plus
float32 noise, times tolerance_scale, reported in world units. The noise is 16 + n / (2 pi
sin(theta)) float32 ulps of the mesh's size (the 32-bit ray-triangle test loses accuracy on long
thin faces, and a side face is that much longer than wide; a hit on a thinner face, as a
frustum's with an edge on its small ring, has that face's face_noise), plus, for a mesh cone,
how far its vertices lie from the fitted cone (fit_residual: the fit accepts an apex off the
axis within its tolerance, and near the apex the gap is no margin), over |cos(incidence)| from the
raycast's face normal (a height over the face, so that much along the line; the polygon's
crossing may lie at either end of [t_true, t_inner], so the gap does not cover it).
A line is "grazing" -- compared with neither side, counted in PairResult.grazing -- when the
solver on the true and on the inner cone disagree (different hit counts: the line passes through
the gap band, so the polygon may honestly hit or miss), when either reports TANGENT or SEGMENT
(a touch, a line along a generator or in a cap plane: the raycast of a line lying on or touching
the surface is ill-defined; SEGMENT results are thus never compared, only counted as grazing),
when a hit lies within the noise band of a finite end of the line's range (an edge ending on
the surface), when such an end lies in the gap band itself or within the noise band of it (an
edge of a dense mesh may lie wholly in it, crossing the polygon but neither cone; an edge of a
wire copy of the mesh runs along the polygon's own edge a hair outside the true cone and past
its rims, crossing no cone, not even the grown one below), when the line passes an open cone's
open end within the rim's facet band (there the true surface can be crossed just past the rim
and the polygon just before it), or when it passes within the noise band (16 times the noise
above, as a length) of the apex, lies that close to a cap plane (or an open end's plane)
across the disk, or passes that close outside the true surface (it crosses the cone grown by
that band, but not the true one): there the gap is zero (at the apex, on the caps, along the
polygon's edges, which lie on the true cone) and the polygon's 32-bit vertices alone decide, so
a line built through the apex, in a cap plane or tangent, a hair off it once stored in 32 bits,
may clip the true cone in a chord of ulps, cross it twice near the rim or just miss it, where
the polygon is missed or touched at an edge; or when it crosses the true cone but never gets
the noise itself (a height over the faces, not 16 times it) deep inside the inner cone, which
the polygon's solid contains (it misses the inner cone shrunk by the noise): a generator
stored in 32 bits, a hair inside from rim to rim, crosses the side at 1e-5 rad, where the
polygon's faces, known to their noise, may be crossed anywhere along the line or not at all,
while a line that gets deeper passes below every face by more than its noise and crosses it.
Everything else must agree: equal counts are paired in order and each pair must be within its
tolerance; unequal counts are matched nearest-first within tolerance and the rest are unmatched
on their side -- unless the raycast is to blame for all of the rest, and the line is grazing:
an analytic hit left over where the line passes within the noise band of a mesh vertex, with
no raycast hit within its tolerance (the 32-bit test is not watertight, and a line through a
vertex, such as a beam along the axis through a fanned cap's centre, can slip between all the
faces there; one beside a raycast hit another took is a crossing reported twice, and no more
such hits than the raycast has fewer than the true cone: a slip costs the raycast a crossing,
so a hit beyond the cone's count is the solver's), a raycast
hit left over on a face whose plane the line lies in to within the noise across the mesh (the
test then divides noise by noise, and reports hits beside the face: an edge on the floor a cone
stands on, beside its base).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .solve import solve, stack_lines, to_local
from .solver import Cone, Kind, intersect

__all__ = [
    "Caster",
    "PairResult",
    "RayHits",
    "cast_proxy",
    "compare",
    "compare_sources",
    "proxy_polygons",
    "verify",
    "verify_pairs",
]

# Restart step after a hit, and the band in which a hit facing the same way as the previous one
# is a duplicate, as fractions of the mesh's coordinate size (see the docstring).
STEP = 2.0**-21
MERGE = 2.0**-12
# One float32 ulp, relative: mesh vertices, ray origins and the tree's arithmetic are 32-bit.
ULP = 2.0**-24
# The bands of what is grazing are the noise over this |cos(incidence)|, and below it the merge
# band stops growing (a crossing that shallow is a face's noise long along the line).
COS_FLOOR = 1.0 / 16.0
# Proxies of infinite cones reach this far past the highest point the lines need, in classes
# of heights this factor apart, at most this many (see cast_proxy).
PROXY_MARGIN = 1.25
HEIGHT_CLASS = 4.0
HEIGHT_CLASSES = 8


@dataclass(frozen=True)
class RayHits:
    """Raycast hits of N lines, flat and sorted by (line, t).

    line (H,): the line of each hit; t (H,): parameter on the caller's line; normal (H, 3):
    object-space face normal; count (N,): hits per line; start (N,): offset of each line's hits;
    ulp: one float32 ulp of the mesh's coordinates (object-space length), the unit of its noise;
    (N,) when the lines were cast against meshes of different sizes (cast_proxy); vertices
    (V, 3): the mesh's vertices (all the proxies' for cast_proxy), where a ray may slip between
    the faces (see compare_sources), or None if unknown; noise (H,): the face_noise of each
    hit's face, in ulps, or None if unknown.
    """

    line: np.ndarray
    t: np.ndarray
    normal: np.ndarray
    count: np.ndarray
    start: np.ndarray
    ulp: float | np.ndarray
    vertices: np.ndarray | None = None
    noise: np.ndarray | None = None

    def of(self, i: int) -> slice:
        """The slice of line i's hits in the flat arrays."""
        return slice(self.start[i], self.start[i] + self.count[i])


class Caster:
    """All hits of lines with one triangle mesh, in that mesh's own (object) space."""

    def __init__(self, vertices, triangles):
        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        self.tree = BVHTree.FromPolygons(vertices.tolist(), triangles.tolist(),
                                         all_triangles=True)
        self.centre = (lo + hi) / 2
        # Padded so that a hit on the sphere itself (a vertex on it) is still inside the stretch.
        radius = float(np.linalg.norm(vertices - self.centre, axis=1).max())
        self.size = radius + float(np.abs(self.centre).max())
        self.radius = radius + 4 * STEP * self.size
        self.face_noise = face_noise(vertices, triangles)
        self.vertices = vertices

    @classmethod
    def from_polygons(cls, vertices, polygons) -> Caster:
        """Convex polygons (the proxies' quads and caps), fanned into triangles."""
        tris = [(p[0], p[k], p[k + 1]) for p in polygons for k in range(1, len(p) - 1)]
        return cls(vertices, tris)

    @classmethod
    def from_object(cls, obj, depsgraph) -> Caster:
        """The evaluated mesh of obj (modifiers applied), in edit mode too: the mesh read_cone()
        fitted. (BVHTree.FromObject gives an empty tree in edit mode, FromBMesh the edit mesh
        without its modifiers.)"""
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            verts = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
            mesh.vertices.foreach_get("co", verts)
            mesh.calc_loop_triangles()
            tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
            mesh.loop_triangles.foreach_get("vertices", tris)
        finally:
            evaluated.to_mesh_clear()
        return cls(verts, tris)

    def cast(self, origins, directions, t_min=-math.inf, t_max=math.inf) -> RayHits:
        """All hits of X(t) = origins + t directions, t in [t_min, t_max] (object space)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        n = len(o)
        lo, hi = _per_line(t_min, t_max, n)
        with np.errstate(all="ignore"):
            length = np.linalg.norm(d, axis=1)
            w = o - self.centre
            t_close = -np.einsum("ij,ij->i", w, d) / length**2
            miss = np.linalg.norm(w + t_close[:, None] * d, axis=1)
            half = np.sqrt(self.radius**2 - miss**2) / length
            first = np.maximum(lo, t_close - half)
            last = np.minimum(hi, t_close + half)
            ok = (np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1) & (length > 0)
                  & (miss <= self.radius) & (first <= last))
        step = STEP * self.size
        lines, ts, normals, noises = [], [], [], []
        ray_cast = self.tree.ray_cast
        for i in np.flatnonzero(ok):
            size, t, end = length[i], first[i], last[i]
            unit = Vector(d[i] / size)
            previous = None  # (t, n.u, noise) of this line's last kept hit
            seen = set()  # the faces that reported a hit on this line
            while t <= end:
                loc, normal, face, dist = ray_cast(Vector(o[i] + t * d[i]), unit,
                                                   (end - t) * size)
                if loc is None:
                    break
                t_hit = t + dist / size
                t = t_hit + step / size
                if face in seen:
                    # A line meets a face's plane once: a restart within that face's noise
                    # along the line (a long thin face's is far larger than the step) found
                    # the same crossing again, possibly past a hit it was noisier than.
                    continue
                seen.add(face)
                facing = normal.dot(unit)
                noise = self.face_noise[face]
                if previous is not None and (previous[1] > 0) == (facing > 0):
                    # A closed or convex mesh alternates entering and leaving along a line, so a
                    # hit facing like the previous one is that hit again, from a neighbour at a
                    # shared edge or vertex, within the two reports' noise along the line.
                    cos_inc = max(min(abs(facing), abs(previous[1])), COS_FLOOR)
                    band = max(MERGE, ULP * (noise + previous[2])) * self.size / cos_inc
                    if (t_hit - previous[0]) * size <= band:
                        continue
                previous = (t_hit, facing, noise)
                lines.append(i)
                ts.append(t_hit)
                normals.append(normal[:])
                noises.append(noise)
        line = np.array(lines, dtype=np.int64)
        count = np.bincount(line, minlength=n).astype(np.int64)
        start = np.concatenate(([0], np.cumsum(count)[:-1])).astype(np.int64)
        return RayHits(line, np.array(ts, dtype=np.float64),
                       np.array(normals, dtype=np.float64).reshape(-1, 3), count, start,
                       ULP * self.size, self.vertices, np.array(noises, dtype=np.float64))


def _per_line(t_min, t_max, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The range ends, scalars or (n,), as (n,) float64 arrays (views of a scalar)."""
    return (np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,)),
            np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n,)))


def face_noise(vertices, triangles) -> np.ndarray:
    """The float32 noise of a raycast hit on each triangle, in ulps of the mesh's size.

    The 32-bit ray-triangle test loses accuracy on long thin faces, by up to about half their
    aspect ratio in ulps (measured on Blender's cones; see compare_sources): 16 ulps plus the
    longest edge squared over twice the area, which is n / (2 pi sin(theta)) for a cone's side.
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]
    edges = corners[:, [1, 2, 0]] - corners
    longest = np.einsum("ijk,ijk->ij", edges, edges).max(axis=1)
    twice_area = np.linalg.norm(np.cross(edges[:, 0], edges[:, 1]), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # A degenerate face is never hit (the test's determinant is zero there).
        return 16 + np.where(twice_area > 0, longest / twice_area, 0.0)


def proxy_polygons(cone: Cone, sides: int, height: float | None = None):
    """Vertices (V, 3) and polygons of the n-gon mesh inscribed in cone, in the cone's space.

    Ring vertex i sits at angle 2 pi i / n in the cone's frame. height: where to end an infinite
    cone (required then); that end stays open, since the true cone has no cap there.
    """
    if sides < 3:
        raise ValueError(f"a proxy needs at least 3 sides, got {sides}")
    top = cone.height if math.isfinite(cone.height) else height
    if top is None or not (math.isfinite(top) and top > cone.h_min):
        raise ValueError(f"an infinite cone's proxy needs a finite height > h_min, got {height!r}")
    u, v, axis = cone.frame
    phi = 2 * np.pi * np.arange(sides) / sides
    around = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v

    def ring(h):
        return cone.vertex + h * axis + h * cone.slope * around

    base = list(range(sides))
    if cone.h_min > 0:
        verts = np.vstack([ring(top), ring(cone.h_min)])
        polys = [(i, (i + 1) % sides, sides + (i + 1) % sides, sides + i) for i in base]
        if cone.capped:
            polys.append(tuple(sides + i for i in base))
    else:
        verts = np.vstack([ring(top), cone.vertex[None, :]])
        polys = [(i, (i + 1) % sides, sides) for i in base]
    if cone.capped and math.isfinite(cone.height):
        # Wound against the side faces (which run i -> i + 1 along this ring), so that every
        # normal points out: Caster.cast tells entering from leaving by the normal's side.
        polys.append(tuple(reversed(base)))
    return verts, polys


@dataclass
class PairResult:
    """Analytic hits of one (cone, line source) pair against the raycast.

    Lengths are world-space. matched: pairs within tolerance; out_of_tolerance: pairs outside it;
    unmatched_*: hits left without a partner; grazing: lines not compared (see module docstring).
    max_deviation: the largest distance of a paired analytic hit from its raycast hit, and
    tolerance: that pair's tolerance; worst_ratio: the largest deviation / tolerance of any pair
    (ok needs it <= 1). deviations, tolerances: per pair. mismatches: one dict per failing line.
    """

    cone: str
    source: str
    sides: int
    lines: int
    analytic_hits: int = 0
    raycast_hits: int = 0
    matched: int = 0
    out_of_tolerance: int = 0
    unmatched_analytic: int = 0
    unmatched_raycast: int = 0
    grazing: int = 0
    max_deviation: float = 0.0
    tolerance: float = 0.0
    worst_ratio: float = 0.0
    deviations: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tolerances: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mismatches: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.out_of_tolerance or self.unmatched_analytic or self.unmatched_raycast)

    def as_dict(self) -> dict:
        """JSON-ready summary (without the per-pair arrays)."""
        return {
            "cone": self.cone, "source": self.source, "sides": self.sides, "lines": self.lines,
            "ok": self.ok, "analytic_hits": self.analytic_hits, "raycast_hits": self.raycast_hits,
            "matched": self.matched, "out_of_tolerance": self.out_of_tolerance,
            "unmatched_analytic": self.unmatched_analytic,
            "unmatched_raycast": self.unmatched_raycast, "grazing": self.grazing,
            "max_deviation": self.max_deviation, "tolerance": self.tolerance,
            "worst_ratio": self.worst_ratio, "mismatches": self.mismatches,
        }


def inner_cone(cone: Cone, sides: int) -> Cone:
    """The largest cone inside every n-gon inscribed in cone: same apex, axis and caps."""
    return Cone(cone.vertex, cone.axis, math.atan(cone.slope * math.cos(math.pi / sides)),
                height=cone.height, h_min=cone.h_min, capped=cone.capped)


def compare(cone: Cone, sides: int, origins, directions, t_min, t_max, analytic_line,
            analytic_points, ray: RayHits, *, matrix=None, tolerance_scale: float = 1.0,
            names: tuple[str, str] = ("", ""), index=None, residual: float = 0.0) -> PairResult:
    """Compare analytic hit points with raycast hits for N lines and one cone.

    Everything in the cone's object space: cone, the lines (origins/directions (N, 3), t_min/t_max
    scalars or (N,)), analytic_points (H, 3) on lines analytic_line (H,), ray (Caster.cast of the
    same lines against the n-sided mesh). matrix (4, 4): object to world, for world-space lengths.
    names: (cone name, source name); index (N,): edge index per line, for the mismatch report.
    residual: how far the mesh lies from cone (fit_residual), object space; part of the noise.
    """
    n = len(np.asarray(origins).reshape(-1, 3))
    return compare_sources(cone, sides, origins, directions, t_min, t_max, analytic_line,
                           analytic_points, ray, matrix=matrix, tolerance_scale=tolerance_scale,
                           cone_name=names[0], sources=[(names[1], n)], index=index,
                           residual=residual)[0]


def compare_sources(cone: Cone, sides: int, origins, directions, t_min, t_max, analytic_line,
                    analytic_points, ray: RayHits, *, matrix=None, tolerance_scale: float = 1.0,
                    cone_name: str = "", sources=(), index=None,
                    residual: float = 0.0) -> list[PairResult]:
    """compare() for the lines of several sources at once, one PairResult per source.

    sources: (source name, number of its lines) in the order their lines are stacked in;
    a mismatch's "line" counts from its own source's first line. One call per cone, not per
    (cone, source) pair: the per-call cost of the solver and of numpy, times a few hundred
    cones and thousands of line objects, would exceed any per-file timeout.
    """
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n = len(o)
    lo, hi = _per_line(t_min, t_max, n)
    linear = np.eye(3) if matrix is None else np.asarray(matrix, dtype=np.float64)[:3, :3]
    a_line = np.asarray(analytic_line, dtype=np.int64).reshape(-1)
    a_pts = np.asarray(analytic_points, dtype=np.float64).reshape(-1, 3)
    length = np.linalg.norm(d, axis=1)
    world_length = np.linalg.norm(d @ linear.T, axis=1)
    with np.errstate(all="ignore"):
        a_t = np.einsum("ij,ij->i", a_pts - o[a_line], d[a_line]) / length[a_line] ** 2
    order = np.lexsort((a_t, a_line))
    a_line, a_pts, a_t = a_line[order], a_pts[order], a_t[order]
    a_count = np.bincount(a_line, minlength=n)
    a_start = np.concatenate(([0], np.cumsum(a_count)[:-1]))
    sizes = np.array([size for _, size in sources], dtype=np.int64)
    if sizes.sum() != n:
        raise ValueError(f"sources hold {sizes.sum()} lines, not the {n} given")
    first_line = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    group = np.repeat(np.arange(len(sizes)), sizes)
    a_hits = np.bincount(group[a_line], minlength=len(sizes))
    r_hits = np.bincount(group[ray.line], minlength=len(sizes))

    outer = intersect(cone, o, d, lo, hi)
    # Measured on Blender's cones (n = 8..1024, half-angles 0.1..1.2): the 32-bit ray-triangle
    # test loses accuracy on long thin faces, up to about half their aspect ratio in ulps; a side
    # face is ~ n / (2 pi sin(theta)) times longer than wide.
    noise_len = np.broadcast_to(
        ray.ulp * (16 + sides / (2 * math.pi * math.sin(cone.angle))) + residual, (n,))
    ray_ulp = np.broadcast_to(ray.ulp, (n,))
    ray_size = ray_ulp / ULP  # the mesh's size, per line
    inner = intersect(inner_cone(cone, sides), o, d, lo, hi)
    results = [PairResult(cone_name, name, sides, int(size), analytic_hits=int(a),
                          raycast_hits=int(r))
               for (name, size), a, r in zip(sources, a_hits, r_hits, strict=True)]
    deviations, tolerances = [[] for _ in results], [[] for _ in results]
    rim = _through_open_rim(cone, sides, o, d, lo, hi)
    at_apex, in_cap, end_in_gap = (np.zeros(n, dtype=bool) for _ in range(3))
    grown, deep = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    for level in np.unique(noise_len):  # one, but one per proxy height class for a spot
        mine = np.flatnonzero(noise_len == level)
        om, dm, lm, hm = o[mine], d[mine], lo[mine], hi[mine]
        # The facet gap vanishes at the apex and in the cap planes, where the polygon and the
        # cone meet; there the polygon's 32-bit vertices alone decide (as a line a hair off a
        # shared vertex does), so lines that pass that close are grazing too.
        feature_band = level / COS_FLOOR
        at_apex[mine] = _near_apex(cone, om, dm, lm, hm, feature_band)
        end_in_gap[mine] = _end_in_gap(cone, sides, om, dm, lm, hm, feature_band)
        in_cap[mine] = _in_cap_plane(cone, om, dm, lm, hm, feature_band)
        grown[mine] = intersect(_grown_cone(cone, feature_band), om, dm, lm, hm).count
        # A depth, so the faces' noise as a height: 16 times it left 3% of the lines that hit
        # random scenes' cones unchecked (chords a few noise bands deep, mostly near a spot
        # proxy's apex, where a dropped hit went unseen).
        shrunk = _shrunk_cone(inner_cone(cone, sides), level)
        if shrunk is not None:
            deep[mine] = intersect(shrunk, om, dm, lm, hm).count
    busy = (a_count > 0) | (ray.count > 0) | (outer.count > 0) | (inner.count > 0)
    for i in np.flatnonzero(busy):
        g = group[i]
        result = results[g]
        ta = a_t[a_start[i]:a_start[i] + a_count[i]]
        pa = a_pts[a_start[i]:a_start[i] + a_count[i]]
        tr, nr = ray.t[ray.of(i)], ray.normal[ray.of(i)]
        t_out = outer.t[i, :outer.count[i]]
        t_in = inner.t[i, :inner.count[i]]
        band = noise_len[i] / (length[i] * COS_FLOOR)
        ends = [e for e in (lo[i], hi[i]) if math.isfinite(e)]
        near_end = any(abs(t - e) <= band for t in (*t_out, *tr) for e in ends)
        if (outer.kind[i] in (Kind.TANGENT, Kind.SEGMENT, Kind.INVALID)
                or inner.kind[i] in (Kind.TANGENT, Kind.SEGMENT)
                or len(t_out) != len(t_in) or near_end or rim[i] or end_in_gap[i]
                or at_apex[i] or in_cap[i] or grown[i] != len(t_out)
                or deep[i] != len(t_out)):
            result.grazing += 1
            continue
        gap = np.abs(t_out - t_in)
        cos_inc = np.abs(nr @ d[i]) / (np.linalg.norm(nr, axis=1) * length[i])
        # The noise is a height over the face, so noise / cos along the line, on a side as on a
        # cap: the facet gap does not cover it, since the polygon's own crossing may lie at
        # either end of [t_true, t_inner] (a line a hair off a generator crosses a side at
        # 1e-5 rad, and noise / 16 there is 1e-3 of what the raycast may be off by).
        # A frustum's side triangles with an edge on its small ring are thinner than a cone's,
        # by up to the ratio of the rings (a 512-sided one of ratio 0.15: 6 times, and so its
        # hits' noise), so each hit has at least its own face's noise.
        face = noise_len[i] if ray.noise is None else np.maximum(
            noise_len[i], ray_ulp[i] * ray.noise[ray.of(i)] + residual)
        with np.errstate(divide="ignore"):
            noise = face / (length[i] * cos_inc)
        pr = o[i] + tr[:, None] * d[i]

        def pair(j, k, pa=pa, pr=pr, ta=ta, t_out=t_out, gap=gap, noise=noise, i=i):
            """Deviation and tolerance of analytic hit j against raycast hit k (world)."""
            # The j-th hit's own gap while there are as many as the true cone's: the nearest
            # true hit's would let a wrong hit moved toward the other one take that one's gap,
            # larger on a line crossing a 3-sided cone near its rim.
            if len(gap) == len(ta):
                near = gap[j]
            else:
                near = gap[np.argmin(np.abs(t_out - ta[j]))] if len(gap) else 0.0
            tol = tolerance_scale * (near + noise[k]) * world_length[i]
            return float(np.linalg.norm(linear @ (pa[j] - pr[k]))), tol

        bad = False
        if len(ta) == len(tr):
            for j in range(len(ta)):
                dev, tol = pair(j, j)
                deviations[g].append(dev)
                tolerances[g].append(tol)
                if dev <= tol:
                    result.matched += 1
                else:
                    result.out_of_tolerance += 1
                    bad = True
        else:
            # Nearest pairs first over all of them, not in the analytic hits' order: a wrong
            # extra hit would take an honest one's partner, leaving that one unmatched.
            free, lost, paired = set(range(len(tr))), set(range(len(ta))), []
            for j, k in sorted(((j, k) for j in range(len(ta)) for k in range(len(tr))),
                               key=lambda jk: abs(tr[jk[1]] - ta[jk[0]])):
                if j in lost and k in free:
                    dev, tol = pair(j, k)
                    if dev <= tol:
                        lost.remove(j)
                        free.remove(k)
                        paired.append((dev, tol))
            # A hit left over within tolerance of a raycast hit another took is one crossing
            # reported twice, at a vertex or not (a 1024-sided cone's rim vertices are closer
            # than the band: every hit there is at one); only one with none near can have
            # slipped through. And only as many as the raycast lacks: the line is not grazing,
            # so the polygon is crossed as often as the true cone, and a slip costs the raycast
            # a crossing; a hit beyond the cone's count (the same crossing reported twice, a
            # few tolerances apart, beside a rim vertex) is the solver's.
            slipped = len(lost) <= max(len(t_out) - len(tr), 0) and all(
                not any(dev <= tol for dev, tol in (pair(j, k) for k in range(len(tr))))
                and _at_vertex(ray.vertices, o[i], d[i], ta[j], band) for j in lost)
            if slipped and all(cos_inc[k] * ray_size[i] <= noise_len[i] for k in free):
                # What is left is the raycast's own failing, not the solver's: Blender's
                # ray-triangle test is not watertight, so a line through a vertex (the centre
                # of a fanned cap, crossed by a beam along the axis: a third of such lines)
                # can slip between all the faces there; and a line lying in a face's plane
                # (an edge on the floor a cone stands on, beside its base) gets hits anywhere
                # along that face's box, the test dividing noise by noise: so steep that across
                # the mesh it leaves the plane by no more than the noise (a crossing at 1e-3
                # rad of a slender cone's side is no such line, and its count is checked).
                result.grazing += 1
                continue
            for dev, tol in paired:
                deviations[g].append(dev)
                tolerances[g].append(tol)
            result.matched += len(paired)
            result.unmatched_analytic += len(lost)
            result.unmatched_raycast += len(free)
            bad = True
        if bad:
            line = int(i - first_line[g])
            result.mismatches.append({
                "line": line, "index": int(index[i]) if index is not None else line,
                "analytic_t": [float(x) for x in ta], "raycast_t": [float(x) for x in tr],
                "exact_t": [float(x) for x in t_out]})
    for result, devs, tols in zip(results, deviations, tolerances, strict=True):
        result.deviations = np.array(devs)
        result.tolerances = np.array(tols)
        if devs:
            ratio = result.deviations / np.maximum(result.tolerances, np.finfo(float).tiny)
            worst = int(np.argmax(result.deviations))
            result.max_deviation = float(result.deviations[worst])
            result.tolerance = float(result.tolerances[worst])
            result.worst_ratio = float(ratio.max())
    return results


def _at_vertex(vertices, o, d, t, band: float) -> bool:
    """Whether the line o + s d passes within band (in t, times |d| a length) of a vertex
    near its point at t. Every vertex lies on the true cone (a ring on the side, a cap's centre,
    the apex), so a hit there is at the vertex: one a facet gap away is not excused by it."""
    if vertices is None or not len(vertices):
        return False
    length = math.sqrt(d @ d)
    w = vertices - o
    s = w @ d / length**2
    off = np.linalg.norm(w - np.outer(s, d), axis=1)
    return bool(np.any((off <= band * length) & (np.abs(s - t) <= band)))


def _end_in_gap(cone: Cone, sides: int, o, d, lo, hi, band: float) -> np.ndarray:
    """Lines with a finite end inside the facet gap (inside the true cone, outside the inner)
    or within band (a length) of it.

    Such an end may lie on either side of the polygon. Mostly the two cones' hit counts differ
    then too, but not for an edge lying wholly in the gap (a short edge of a dense mesh near
    the surface): neither cone is crossed, while the polygon between them may well be. Nor for
    an edge along the polygon's own edge (a wire copy of the mesh cone, 32-bit vertices apart):
    a hair outside the true cone and past its rims, it crosses none of the cones, not even the
    grown one, which holds it whole, while the raycast finds the faces it runs along.
    """
    found = np.zeros(len(o), dtype=bool)
    cos_n = math.cos(math.pi / sides)
    for end in (lo, hi):
        finite = np.isfinite(end)
        with np.errstate(all="ignore"):
            rel = o + np.where(finite, end, 0.0)[:, None] * d - cone.vertex
        h = rel @ cone.axis
        rho = np.linalg.norm(rel - np.outer(h, cone.axis), axis=1)
        radius = h * cone.slope
        found |= (finite & (h >= cone.h_min - band) & (h <= cone.height + band)
                  & (rho >= radius * cos_n * (1 - 1e-6) - band)
                  & (rho <= radius * (1 + 1e-6) + band))
    return found


def _grown_cone(cone: Cone, band: float) -> Cone:
    """The cone whose surface lies band (a length) outside cone's, side and caps.

    The polygon's edges (the generators through ring vertices) and rim lie on the true cone,
    where the gap is zero: a line that passes that close outside the true cone, as a tangent
    line stored in 32 bits may, can touch such an edge. It crosses this cone, not the true one.
    """
    back = band / math.sin(cone.angle)
    h_min = max(cone.h_min + back - band, 0.0) if cone.h_min > 0 else 0.0
    return Cone(cone.vertex - back * cone.axis, cone.axis, cone.angle,
                height=cone.height + back + band, h_min=h_min, capped=cone.capped)


def _shrunk_cone(cone: Cone, band: float) -> Cone | None:
    """The cone whose surface lies band (a length) inside cone's, side and caps; None if
    nothing is left of it.

    A line that never gets the faces' noise deep inside the inner cone, as a generator stored
    in 32 bits may not (lying a hair inside the true cone from rim to rim), runs within that
    noise of the polygon's faces: the raycast may cross them anywhere along that stretch, or
    not at all. One that does passes that far below every face, which the inner cone lies
    under, and crosses it.
    """
    ahead = band / math.sin(cone.angle)
    height = cone.height - ahead - band
    h_min = max(cone.h_min + band - ahead, 0.0) if cone.h_min > 0 else 0.0
    if not height > h_min:
        return None
    return Cone(cone.vertex + ahead * cone.axis, cone.axis, cone.angle, height=height,
                h_min=h_min, capped=cone.capped)


def _near_apex(cone: Cone, o, d, lo, hi, band: float) -> np.ndarray:
    """Lines passing within band (a length) of the apex of a cone that has one (h_min 0).

    Every side face meets there and the faceting gap is zero: a line through the apex, as its
    32-bit copy passes a hair to one side, clips the true cone in a chord of ulps or misses it,
    while the raycast hits the shared vertex once, twice or not at all.
    """
    if cone.h_min > 0:
        return np.zeros(len(o), dtype=bool)
    w = o - cone.vertex
    with np.errstate(all="ignore"):
        t = np.clip(-np.einsum("ij,ij->i", w, d) / np.einsum("ij,ij->i", d, d), lo, hi)
        return np.linalg.norm(w + t[:, None] * d, axis=1) <= band


def _in_cap_plane(cone: Cone, o, d, lo, hi, band: float) -> np.ndarray:
    """Lines within band (a length) of a cap plane (or an open end's plane) across its disk.

    Such a line, made in the plane and stored in 32 bits, runs a hair above or below it: the
    true cone is then missed or crossed twice near the rim, and the polygon's cap, itself flat
    only to its vertices' ulps, independently so. Over the stretch of the line within the
    disk's radius (padded by band) its height is linear, so both ends of it must be in band.
    """
    found = np.zeros(len(o), dtype=bool)
    w = o - cone.vertex
    g0, g1 = w @ cone.axis, d @ cone.axis
    w_p, d_p = w - np.outer(g0, cone.axis), d - np.outer(g1, cone.axis)
    qa = np.einsum("ij,ij->i", d_p, d_p)
    qb = np.einsum("ij,ij->i", w_p, d_p)
    for plane in (cone.height, cone.h_min):
        if plane <= 0 or not math.isfinite(plane):
            continue
        radius = plane * cone.slope * (1 + 1e-6) + band
        with np.errstate(all="ignore"):
            root = np.sqrt(qb**2 - qa * (np.einsum("ij,ij->i", w_p, w_p) - radius**2))
            first = np.maximum((-qb - root) / qa, lo)
            last = np.minimum((-qb + root) / qa, hi)
            found |= ((first <= last) & (np.abs(g0 + first * g1 - plane) <= band)
                      & (np.abs(g0 + last * g1 - plane) <= band))
    return found


def _through_open_rim(cone: Cone, sides: int, o, d, lo, hi) -> np.ndarray:
    """Lines that pass an open cone's rim plane inside the rim's facet band.

    The nesting argument fails at an open end: there the true surface may be crossed above the
    rim (no hit) while the polygon is crossed just below it, so such lines are grazing.
    """
    rim = np.zeros(len(o), dtype=bool)
    if cone.capped:
        return rim
    g0 = (o - cone.vertex) @ cone.axis
    g1 = d @ cone.axis
    for plane in (cone.h_min, cone.height):
        if plane <= 0 or not math.isfinite(plane):
            continue
        with np.errstate(all="ignore"):
            t = (plane - g0) / g1
            rel = o + t[:, None] * d - cone.vertex
            rho = np.linalg.norm(rel - np.outer(rel @ cone.axis, cone.axis), axis=1)
        radius = plane * cone.slope
        rim |= ((t >= lo) & (t <= hi) & (rho >= radius * math.cos(math.pi / sides) * (1 - 1e-6))
                & (rho <= radius * (1 + 1e-6)))
    return rim


def proxy_heights(cone: Cone, origins, directions, t_min, t_max) -> np.ndarray:
    """How high the proxy of an infinite cone must reach for each line (N,), before the margin.

    Past the line's analytic hits (true cone), its finite ends and its point nearest the apex,
    so that the raycast is not limited to where the solver found something; NaN for a line
    with none of them finite (an invalid one, which is not cast).
    """
    n = len(origins)
    t_lo, t_hi = _per_line(t_min, t_max, n)
    hits = intersect(cone, origins, directions, t_lo, t_hi)
    rel = origins - cone.vertex
    with np.errstate(all="ignore"):
        near = -np.einsum("ij,ij->i", rel, directions) / np.einsum("ij,ij->i", directions,
                                                                    directions)
        heights = [(hits.points - cone.vertex) @ cone.axis, (rel + near[:, None] * directions)
                   @ cone.axis]
        heights += [np.where(np.isfinite(t), (rel + t[:, None] * directions) @ cone.axis, np.nan)
                    for t in (t_lo, t_hi)]
        heights = np.abs(np.column_stack(heights))
    need = np.where(np.isfinite(heights), heights, -np.inf).max(axis=1)
    return np.where(need > -np.inf, np.maximum(need, cone.h_min), np.nan)


def cast_proxy(cone: Cone, sides: int, origins, directions, t_min=-math.inf,
               t_max=math.inf) -> RayHits:
    """All hits of the lines with the n-sided proxy of cone (Caster.cast on proxy_polygons).

    A proxy's 32-bit noise, part of every tolerance, scales with its size. An infinite cone's
    proxy is therefore one of several, HEIGHT_CLASS apart in height, each cast by the lines whose
    proxy_heights it covers (with PROXY_MARGIN): one proxy tall enough for the farthest line
    would loosen the check of every hit near the apex. RayHits.ulp is then per line.
    """
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n = len(o)
    lo, hi = _per_line(t_min, t_max, n)
    if math.isfinite(cone.height):
        return Caster.from_polygons(*proxy_polygons(cone, sides)).cast(o, d, lo, hi)
    need = proxy_heights(cone, o, d, lo, hi)
    top = float(np.nanmax(need, initial=0.0))
    if not top > 0:
        top = 1.0  # every line through the apex only: any proxy will do
    with np.errstate(all="ignore"):
        # Class k covers the needs in (top / HEIGHT_CLASS^(k+1), top / HEIGHT_CLASS^k]; an
        # invalid line goes with the tallest, below the last class all go into it.
        k = np.floor(np.log(top / need) / math.log(HEIGHT_CLASS))
    k = np.clip(np.nan_to_num(k, nan=0.0, posinf=HEIGHT_CLASSES - 1), 0,
                HEIGHT_CLASSES - 1).astype(np.int64)
    parts = []
    for cls in np.unique(k):
        rows = np.flatnonzero(k == cls)
        height = max(PROXY_MARGIN * top / HEIGHT_CLASS**cls, 2 * cone.h_min)
        caster = Caster.from_polygons(*proxy_polygons(cone, sides, height))
        parts.append((rows, caster.cast(o[rows], d[rows], lo[rows], hi[rows])))
    return _merge_hits(n, parts)


def _merge_hits(n: int, parts) -> RayHits:
    """One RayHits of n lines from the RayHits of disjoint subsets of them: (rows, hits)."""
    line = np.concatenate([rows[r.line] for rows, r in parts])
    # Stable: each line's hits come from one part, already sorted by t.
    order = np.argsort(line, kind="stable")
    ulp = np.zeros(n)
    for rows, r in parts:
        ulp[rows] = r.ulp
    count = np.bincount(line, minlength=n).astype(np.int64)
    start = np.concatenate(([0], np.cumsum(count)[:-1])).astype(np.int64)
    return RayHits(line[order], np.concatenate([r.t for _, r in parts])[order],
                   np.vstack([r.normal for _, r in parts])[order], count, start, ulp,
                   np.vstack([r.vertices for _, r in parts]),
                   np.concatenate([r.noise for _, r in parts])[order])


def verify_pairs(cones, batches, depsgraph, *, hits=None, proxy_sides: int = 256,
                 tolerance_scale: float = 1.0) -> list[PairResult]:
    """Raycast check of every (SceneCone, LineBatch) pair; hits: addon.solve's HitTable for them
    (computed here when None). Mesh cones are cast against their own evaluated mesh, the others
    against a proxy of proxy_sides sides."""
    table = solve(cones, batches) if hits is None else hits
    if not batches:
        return []
    # All sources' lines stacked, each cone cast and compared once (see compare_sources).
    lines = stack_lines(batches)
    t_min, t_max, index = lines.t_min, lines.t_max, lines.index
    # A hit names its line by (batch, edge index): one integer key per line finds its row.
    span = int(index.max()) + 2
    line_key = lines.batch * span + index + 1
    sources = [(b.obj_name, len(b)) for b in batches]
    results = []
    for ci, sc in enumerate(cones):
        origins, directions = to_local(sc.matrix_world, lines.origins, lines.directions)
        if sc.source == "MESH":
            caster = Caster.from_object(sc.obj, depsgraph)
            sides = sc.sides
            residual = fit_residual(sc.cone, caster.vertices)
            ray = caster.cast(origins, directions, t_min, t_max)
        else:
            sides = proxy_sides
            residual = 0.0  # a proxy's vertices are the cone's own, to float32 rounding
            ray = cast_proxy(sc.cone, sides, origins, directions, t_min, t_max)
        inverse = np.linalg.inv(sc.matrix_world)
        mine = table.cone == ci
        rows = _rows(line_key, table.batch[mine] * span + table.index[mine] + 1)
        points = table.points[mine] @ inverse[:3, :3].T + inverse[:3, 3]
        results += compare_sources(
            sc.cone, sides, origins, directions, t_min, t_max, rows, points, ray,
            matrix=sc.matrix_world, tolerance_scale=tolerance_scale, cone_name=sc.obj_name,
            sources=sources, index=index, residual=residual)
    return results


def fit_residual(cone: Cone, vertices) -> float:
    """How far the mesh's vertices lie from the surface of the cone fitted to them.

    The fit accepts vertices up to its tolerance off a true cone (a merged apex 1e-5 off the
    axis), and the polygon is then inscribed in the fitted cone only to that: near the apex,
    where the facet gap vanishes, it is the whole difference between mesh and cone. Distances
    are measured in the half-plane (height, radius) to the cone's outline: its side and caps.
    """
    rel = np.asarray(vertices, dtype=np.float64).reshape(-1, 3) - cone.vertex
    h = rel @ cone.axis
    rho = np.linalg.norm(rel - np.outer(h, cone.axis), axis=1)
    points = np.column_stack([h, rho])
    lo, hi = (cone.h_min, cone.h_min * cone.slope), (cone.height, cone.height * cone.slope)
    outline = [(lo, hi)]
    if cone.capped:
        outline += [((cone.height, 0.0), hi)] + ([((cone.h_min, 0.0), lo)] if cone.h_min > 0
                                                  else [])
    best = np.full(len(points), np.inf)
    for a, b in outline:
        a, b = np.asarray(a), np.asarray(b)
        along = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - a - along[:, None] * (b - a), axis=1))
    return float(best.max(initial=0.0))


def _rows(line_key: np.ndarray, hit_key: np.ndarray) -> np.ndarray:
    """Rows of the lines for the keys of their hits (each line's key is its own)."""
    order = np.argsort(line_key, kind="stable")
    return order[np.searchsorted(line_key[order], hit_key)]


def verify(objects, depsgraph=None, *, proxy_sides: int = 256, tolerance_scale: float = 1.0,
           **line_options) -> list[PairResult]:
    """Raycast check of the cones among objects against the line sources among them.

    objects: an iterable of objects, or a bpy Context (then its selected objects and those in
    edit mode and, unless given, its evaluated depsgraph). They are split as Cone Intersect
    splits them (addon.cones.split_selection). line_options go to addon.lines.read_lines
    (edge_mode, empty_mode, empty_axis, evaluated).
    """
    from .cones import selection_sources, split_selection
    from .lines import read_lines

    if hasattr(objects, "selected_objects"):
        depsgraph = depsgraph or objects.evaluated_depsgraph_get()
        objects = selection_sources(objects)
    if depsgraph is None:
        import bpy

        depsgraph = bpy.context.evaluated_depsgraph_get()
    # As the operator sees them: markers left out, unusable cones neither cones nor lines.
    cones, _bad, others = split_selection(objects, depsgraph)
    batches, _skipped = read_lines(others, depsgraph, **line_options)
    return verify_pairs(cones, batches, depsgraph, proxy_sides=proxy_sides,
                        tolerance_scale=tolerance_scale)

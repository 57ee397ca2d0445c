"""Exact intersections of lines, rays and segments with single-nappe circular cones.

Pure numpy: nothing here imports bpy or mathutils, so the maths can be used and tested anywhere.

    from addon.solver import Cone, Kind, intersect
    cone = Cone(vertex=(0, 0, 1), axis=(0, 0, -1), angle=math.atan(0.5), height=2.0)
    hits = intersect(cone, origins, directions, t_min=0.0, t_max=1.0)   # segments P..P+D

Set-up
------
Line X(t) = P + t D, t in [t_min, t_max]. Cone: vertex V, unit axis a pointing into the cone,
half-angle theta, slope k = tan(theta), heights h(X) = a.(X - V) kept in [h_min, height].

Each line is re-based on a point of its own, with D normalised: t = (s0 + tau) / |D|, so tau is
a length. The base is first the point closest to V, then the extremum of F below (the midpoint
of a chord, the touch point of a tangent), where c1 = 0 and delta = -c0 c2: a line whose origin
is 1e6 away, or one crossing a needle cone (where delta is ~k^2 of c1^2 at any other base), does
not turn the quadratic into a difference of huge numbers. Lines nearly parallel to a generator
keep the first base (their extremum is far away), and so does any line whose delta does not
cancel there (a chord wide against its midpoint's distance: measured from a far midpoint, the
near root would be the difference of two long lengths). In the cone's orthonormal frame (u, v, a),
with q = X(tau=0) - V = (x0, y0, z0), d = (dx, dy, dz):

    F(tau) = k^2 h(tau)^2 - rho(tau)^2 = c2 tau^2 + 2 c1 tau + c0      (rho: distance to the axis)
    c2 = k^2 dz^2 - (dx^2 + dy^2),  c1 = k^2 dz z0 - (dx x0 + dy y0),  c0 = k^2 z0^2 - (x0^2 + y0^2)

F >= 0 is the solid double cone; the mirror nappe (h < 0) never belongs to the cone. Working with
the frame's x, y instead of |q|^2 - (a.q)^2 avoids that cancellation, and k instead of cos^2(theta)
keeps half-angles down to 1e-9 (cos^2 rounds to 1 there).

Case table (delta = c1^2 - c0 c2); the code refers to these numbers:
  1. c2 != 0, delta < 0:  no real root, no intersection.
  2. c2 != 0, delta = 0:  double root tau = -c1/c2.  c2 < 0: tangent to the double cone, or through
                          the vertex from outside (a touch either way); c2 > 0: through the vertex
                          from inside (the line enters the nappe there).
  3. c2 != 0, delta > 0:  two roots, stably q = -(c1 + sign(c1) sqrt(delta)), q/c2 and c0/q.
                          c2 < 0: both on one nappe, the line enters and leaves;
                          c2 > 0: one per nappe, the line is inside a half-line of the upper nappe.
  4. c2 = 0, c1 != 0:     parallel to a generator: one root tau = -c0 / (2 c1).
  5. c2 = c1 = 0, c0 != 0: parallel to a generator and beside it: no intersection.
  6. c2 = c1 = c0 = 0:    the line is a generator line: its h >= 0 half lies on the surface.
(The 2000 write-up prints -c2/(2c1) in case 4 and "c2 != 0" in case 5; both are wrong.)

Decisions before numbers: every "= 0" above is a predicate "|x| <= E_x", where E_x is a
first-order bound on the error of x caused by rounding of the inputs (a few ulps of every
coordinate, of the direction and of k) and of the arithmetic, built from the sizes of the terms
that make up x. So a line built to be tangent, to lie on a generator or to run parallel to one is
classified as such although its float inputs are off by an ulp, and nothing is ever compared with
an absolute epsilon. The same bounds give each root an error estimate, which decides whether two
boundary points are one (a graze), and whether a root sits on the end of a segment.

Capped cones are closed solids: the solid is convex, so {t : X(t) in solid} is one interval J =
(interval of the infinite single-nappe solid) & (slab h_min <= h <= height); its finite ends are
the hits, unless J is a single point (TANGENT: a side tangent, the vertex touched from outside, a
rim grazed) or lies on the surface (SEGMENT: a generator, or a chord across a cap). The line's own
range then clips J; an end made by the clipping alone is not a hit. Open cones (capped=False) are
the lateral surface only: the hits are the roots whose height is in range.

Tiers
-----
Lines are solved in chunks of rows. A lean tier (_lean) answers every row that is clear of all
the thresholds above: two roots or none, no root near the vertex, a rim, a cap plane or an end
of the range, each by a margin far above the rounding of either tier. That is nearly every row
of a real batch, in some ninety branch-free numpy calls per chunk. The rows it leaves (and any
with unusual input) are pooled across chunks and go to the exact tiers: the coefficients and
their error bounds for every line, which settle the certain misses (case 1, or outside a
finite cone's bounding sphere), then the case table and the hits for the remaining lines,
compacted. Each tier is a function of the row alone, so a line gets the same answer alone or
among millions; tests/test_solver_tiers.py holds the lean tier to the exact tiers' answers on
lines built at every threshold.
"""

from __future__ import annotations

import math
import reprlib  # messages quote a bad value shortened, not a million-row list whole
from enum import IntEnum

import numpy as np

__all__ = ["Cone", "Hits", "Kind", "intersect"]

_EPS = float(np.finfo(np.float64).eps)
_E_D = 4.0 * _EPS  # error of a unit direction's frame coordinates: a few ulps
# Every error bound below is a first-order estimate; this factor covers what first order leaves
# out (constants of the arithmetic, inputs that are the result of a few float operations, e.g. a
# tangent line built with sin/cos and a rotation) without reaching real near-degenerate geometry.
_SAFETY = 32.0
# Rows per chunk: large enough that numpy's per-call overhead is small against the work, small
# enough that the temporaries stay in the L2 cache and the workspace is bounded (some 20 MB at
# most: the exact tiers' pool holds up to a chunk of rows) whatever the number of lines.
# (Threads over chunks were measured too: with some ninety short numpy calls per chunk in the
# lean tier, 150 in the exact ones, they contend for the GIL, and two were slower than one on
# this 2-core machine.)
_CHUNK = 16384
# The exact tiers square heights: from about 1.3e154 (the root of the largest float) the squares
# overflow, and lines through the apex of a cone that tall came back NONE. A finite height is
# at most this (math.inf is the infinite cone); Blender's 32-bit lengths stay far below it.
_MAX_HEIGHT = 1e150


class Kind(IntEnum):
    """What a line has in common with a cone (one value per line)."""

    NONE = 0  #: no common point in the line's range
    CROSSING = 1  #: isolated points where the line enters or leaves the cone (or crosses it, open)
    TANGENT = 2  #: one touch point without entering: side tangent, vertex from outside, rim graze
    SEGMENT = 3  #: the line lies on the surface for t in [t[0], t[1]] (generator or cap chord)
    INVALID = 4  #: zero direction, non-finite origin or direction; NaN, reversed or empty t-range


def _floats(value, name: str, *, bools: bool = True) -> np.ndarray:
    """value as float64, refusing what numpy would turn into numbers silently: a string ("1.5",
    ["0", "0", "1"]), None (NaN, which made every row INVALID instead of an error) and complex
    values (whose imaginary part it drops with a warning), also among other numbers in a list
    ([0, None], which numpy holds as objects); and bools, where bools is False. An int too large
    for a float (10**400, held as an object) is refused too, rather than raising OverflowError.
    A masked array's masked entries are missing: NaN (an INVALID row, a non-finite parameter),
    not the numbers numpy would read from under the mask."""
    if value is None or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be numbers, got {reprlib.repr(value)}")
    try:
        arr = np.asarray(value)
        if (arr.dtype.kind not in ("biufO" if bools else "iufO")
                or (arr.dtype.kind == "O" and not all(_real(item, bools) for item in arr.flat))):
            raise TypeError(arr.dtype)
        arr = arr.astype(np.float64, copy=False)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be numbers, got {reprlib.repr(value)}") from exc
    if np.ma.is_masked(value):
        arr = np.where(np.ma.getmaskarray(value), np.nan, arr)
    return arr


def _real(item, bools: bool) -> bool:
    return not (item is None or isinstance(item, (str, bytes, complex, np.complexfloating))
                or (not bools and isinstance(item, (bool, np.bool_))))


def _vector(value, name: str) -> np.ndarray:
    try:
        # A copy: a float64 array would otherwise be the caller's own (reshape makes a view), and a
        # cone keeps its vertex, whose later change would leave the frame derived from it stale.
        vec = _floats(value, name).reshape(-1).copy()
    except ValueError as exc:
        raise ValueError(f"{name} must be a 3-vector of numbers, "
                         f"got {reprlib.repr(value)}") from exc
    if vec.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {np.shape(value)}")
    if not np.isfinite(vec).all():
        raise ValueError(f"{name} must be finite, got {vec.tolist()}")
    return vec


def _number(value, name: str) -> float:
    # A bool is refused: Cone(vertex, axis, angle, height, True) meant capped, not h_min = 1.
    try:
        arr = _floats(value, name, bools=False)
        if arr.size != 1:
            raise ValueError(arr.shape)
    except ValueError as exc:
        raise ValueError(f"{name} must be a number, got {reprlib.repr(value)}") from exc
    return float(arr.reshape(()))


def _flag(value, name: str) -> bool:
    # bool("no") is True and bool(None) False: only a truth value (or 0 and 1) says which.
    if isinstance(value, np.ndarray) and value.shape == ():  # as angles and heights may be
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, np.integer))
                                               and value in (0, 1)):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {reprlib.repr(value)}")


class Cone:
    """A single-nappe right circular cone, solid (capped) or only its lateral surface (open).

    vertex: the apex; axis: any non-zero finite vector from the apex into the cone (normalised
    here); angle: the half-angle in radians, 0 < angle < pi/2; height: distance along the axis
    from the apex to the base (math.inf: the infinite nappe); h_min: in [0, height), the height of
    the top cap of a frustum (0: a full cone); capped: the caps (the disks at h_min > 0 and at a
    finite height) belong to the surface, i.e. the cone is a closed solid.

    The attributes (vertex, axis, angle, slope, height, h_min, capped) are read-only: the solver
    works from quantities derived from them here, which an assignment would leave stale.
    """

    __slots__ = ("_angle", "_axis", "_capped", "_frame", "_h_min", "_height", "_perm", "_signs",
                 "_slope", "_sphere", "_vertex", "_vertex_frame", "_vertex_size")

    def __init__(self, vertex, axis, angle, height=math.inf, h_min=0.0, capped=True):
        vertex = _vector(vertex, "vertex")
        axis = _vector(axis, "axis")
        # Scale before the norm so that tiny or huge axis vectors normalise without under/overflow.
        big = np.abs(axis).max()
        if big == 0.0:
            raise ValueError("axis must be a non-zero vector")
        axis = axis / big
        axis = axis / math.sqrt(float(axis @ axis))
        angle = _number(angle, "angle")
        if not (0.0 < angle < math.pi / 2):
            raise ValueError(f"angle (the half-angle) must be in (0, pi/2) radians, got {angle!r}")
        height = _number(height, "height")
        h_min = _number(h_min, "h_min")
        if math.isnan(height) or height <= 0.0 or height == -math.inf:
            raise ValueError(f"height must be positive (math.inf: infinite), got {height!r}")
        if _MAX_HEIGHT < height < math.inf:
            raise ValueError(f"height must be at most {_MAX_HEIGHT:g} (math.inf: infinite), "
                             f"got {height!r}")
        if not math.isfinite(h_min) or h_min < 0.0:
            raise ValueError(f"h_min must be finite and >= 0, got {h_min!r}")
        if h_min >= height:
            raise ValueError(f"height must be greater than h_min, got height={height!r}, "
                             f"h_min={h_min!r}")
        self._vertex = vertex
        self._axis = axis
        self._angle = angle
        self._slope = math.tan(angle)
        self._height = height
        self._h_min = h_min
        self._capped = _flag(capped, "capped")
        self._frame = frame = _frame(axis)
        # A frame of signed unit vectors (axis along a coordinate axis) is a permutation.
        self._perm = self._signs = None
        if np.count_nonzero(frame) == 3 and (np.abs(frame).max(axis=1) == 1.0).all():
            self._perm = np.abs(frame).argmax(axis=1)
            self._signs = frame[np.arange(3), self._perm]
        self._vertex_frame = frame @ vertex
        self._vertex_size = float(np.abs(self._vertex_frame).sum())
        self._sphere = None
        if math.isfinite(height):
            # The smallest sphere about the axis through both rims (or the base rim alone).
            k2 = self.slope * self.slope
            centre = min((1.0 + k2) * (height + h_min) / 2.0, height)
            self._sphere = (centre, math.sqrt(k2 * height * height + (height - centre) ** 2))
        self._freeze()

    def _freeze(self) -> None:
        for arr in (self._vertex, self._axis, self._frame, self._vertex_frame):
            arr.flags.writeable = False

    # Pickling and copy.deepcopy rebuild the arrays writeable: the copy is frozen as the original
    # is. Protocol 2's reduction (every slot, a subclass's own too, and its __dict__ if any)
    # serves protocols 0 and 1 too, which refuse a class with __slots__ on their own.
    def __reduce_ex__(self, protocol):
        return super().__reduce_ex__(max(protocol, 2))

    def __setstate__(self, state) -> None:
        attrs, slots = state if isinstance(state, tuple) else (state, None)
        for name, value in {**(attrs or {}), **(slots or {})}.items():
            setattr(self, name, value)
        self._freeze()

    @classmethod
    def from_rings(cls, centre1, radius1, centre2, radius2, capped=True) -> Cone:
        """The cone or frustum through two coaxial circles (as Blender's cone: radius1 at one end,
        radius2 at the other, either may be 0, not both equal)."""
        return cls._from_rings(centre1, radius1, centre2, radius2, capped,
                               ("centre1", "radius1", "centre2", "radius2"))

    @classmethod
    def from_apex_base(cls, apex, base_centre, radius, capped=True) -> Cone:
        """The finite cone with its apex, the centre of its base disk and the base radius."""
        return cls._from_rings(base_centre, radius, apex, 0.0, capped,
                               ("base_centre", "radius", "apex", None))

    @classmethod
    def _from_rings(cls, centre1, radius1, centre2, radius2, capped, names) -> Cone:
        """from_rings(), its messages naming the caller's parameters (names: of the four, None
        for a radius the caller does not give)."""
        c1, c2 = _vector(centre1, names[0]), _vector(centre2, names[2])
        r1, r2 = _number(radius1, names[1]), _number(radius2, names[3])
        capped = _flag(capped, "capped")  # here, not as a cone the rings cannot make below
        for r, name in ((r1, names[1]), (r2, names[3])):
            if not (r >= 0.0 and math.isfinite(r)):
                raise ValueError(f"{name} must be finite and >= 0, got {r!r}")
        given = ", ".join(f"{name}={r!r}" for r, name in ((r1, names[1]), (r2, names[3])) if name)
        if r1 < r2:
            c1, c2, r1, r2 = c2, c1, r2, r1
        if r1 == 0.0:
            # (from_apex_base has one radius: "radii" is not a word of its own.)
            raise ValueError(f"{names[1]} must be > 0: a cone needs a base of non-zero radius"
                             if names[3] is None else
                             "radii are both 0: a cone needs a base of non-zero radius")
        if r1 == r2:
            raise ValueError("equal radii make a cylinder, not a cone")
        span = c1 - c2
        # hypot, not the root of span @ span: that underflows to 0 for centres 1e-170 apart and
        # overflows for centres 1e160 apart, which are valid cones.
        depth = math.hypot(*span)
        if depth == 0.0:
            raise ValueError(f"{names[0]} and {names[2]} must differ: the circles share a centre")
        # Similar triangles: the apex lies beyond the small circle at r2 / (r1 - r2) of the depth.
        vertex = c2 - span * (r2 / (r1 - r2))
        height = depth * (r1 / (r1 - r2))  # (depth * r1 first would overflow sooner)
        try:
            return cls(vertex, span, math.atan2(r1 - r2, depth), height=height,
                       h_min=height - depth if r2 > 0.0 else 0.0, capped=capped)
        except ValueError as exc:
            # Each parameter is fine, but the cone they make is not one in float64 (a half-angle
            # that rounds to pi/2 or to 0, a height beyond the largest, centres whose difference
            # overflows): say so in the caller's terms, not as an angle or axis never given.
            raise ValueError(f"{given} with {names[0]} and {names[2]} {depth!r} apart make no "
                             f"cone in float64: {exc}") from exc

    @property
    def vertex(self) -> np.ndarray:
        """The apex (read-only array)."""
        return self._vertex

    @property
    def axis(self) -> np.ndarray:
        """The unit axis from the apex into the cone (read-only array)."""
        return self._axis

    @property
    def angle(self) -> float:
        """The half-angle, radians."""
        return self._angle

    @property
    def slope(self) -> float:
        """tan(angle): the radius per unit of height."""
        return self._slope

    @property
    def height(self) -> float:
        """Distance from the apex to the base along the axis (math.inf: infinite)."""
        return self._height

    @property
    def h_min(self) -> float:
        """Height of a frustum's small cap (0: a full cone)."""
        return self._h_min

    @property
    def capped(self) -> bool:
        """Whether the caps belong to the surface (a closed solid)."""
        return self._capped

    @property
    def frame(self) -> np.ndarray:
        """Rows u, v, axis: the orthonormal frame the solver works in (read-only)."""
        return self._frame

    def __repr__(self) -> str:
        return (f"Cone(vertex={self.vertex.tolist()}, axis={self.axis.tolist()}, "
                f"angle={self.angle!r}, height={self.height!r}, h_min={self.h_min!r}, "
                f"capped={self.capped!r})")


def _frame(axis: np.ndarray) -> np.ndarray:
    """Rows u, v, a: an orthonormal frame whose third row is the axis."""
    # Cross with the coordinate axis least aligned with a: the result is never near zero.
    helper = np.zeros(3)
    helper[np.argmin(np.abs(axis))] = 1.0
    u = np.cross(axis, helper)
    u /= math.sqrt(float(u @ u))
    v = np.cross(axis, u)
    return np.array([u, v, axis])


class Hits:
    """The result of intersect() for N lines.

    t (N, 2): parameters on each line, ascending, NaN where absent; count (N,): how many entries
    of t are valid (a SEGMENT has 2: its ends, possibly +-inf); kind (N,): Kind values;
    points (N, 2, 3): origins + t * directions, NaN where absent (computed on first use, from
    the arrays given to intersect(), which are kept rather than copied); the end of a SEGMENT
    at t = +-inf is no point: its coordinates are +-inf, and NaN where the direction is 0.
    """

    __slots__ = ("_directions", "_origins", "_points", "count", "kind", "t")

    def __init__(self, t, count, kind, origins, directions):
        self.t = t
        self.count = count
        self.kind = kind
        self._origins = origins
        self._directions = directions
        self._points = None

    def __reduce_ex__(self, protocol):
        # Pickle's protocols 0 and 1 refuse a class with __slots__; protocol 2's reduction (every
        # slot) serves them too, as for Cone.
        return super().__reduce_ex__(max(protocol, 2))

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            # In place: origins + t * directions would hold a second (N, 2, 3) array for the
            # product (0.5 GB more at 10M lines). The sum is the same either way round.
            with np.errstate(invalid="ignore"):
                points = np.multiply(self.t[:, :, None], self._directions[:, None, :])
                points += self._origins[:, None, :]
            self._points = points
        return self._points

    def __len__(self) -> int:
        return len(self.count)

    def __repr__(self) -> str:
        kinds = np.bincount(self.kind, minlength=len(Kind))
        summary = ", ".join(f"{k.name}={kinds[k]}" for k in Kind if kinds[k])
        return f"Hits(N={len(self)}, {summary or 'empty'})"


def _lines(value, name: str) -> np.ndarray:
    try:
        arr = _floats(value, name)
    except ValueError as exc:
        raise ValueError(f"{name} must be an array of numbers of shape (3,) or (N, 3)") from exc
    if arr.shape == (3,):
        arr = arr[None, :]
    elif arr.shape == (0,):  # an empty list: no lines
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    return arr


def _range(value, n: int, name: str) -> np.ndarray:
    try:
        arr = _floats(value, name)
    except ValueError as exc:
        raise ValueError(f"{name} must be a number or an array of N numbers, got "
                         f"{reprlib.repr(value)}") from exc
    if arr.ndim == 0:
        return np.broadcast_to(arr, (n,))  # a view: no memory per line
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    return arr


def intersect(cone: Cone, origins, directions, t_min=-math.inf, t_max=math.inf) -> Hits:
    """Intersect the lines X(t) = origins + t * directions, t in [t_min, t_max], with a cone.

    origins, directions: shape (3,) or (N, 3) (a (3,) one is shared by all rows); directions of
    any non-zero length. t_min, t_max: scalars or (N,) arrays (segments 0..1, rays 0..inf).
    Default: the whole line. Rows with a zero direction, a NaN (or masked) or infinite origin or
    direction, or a NaN, reversed or empty range ([inf, inf] or [-inf, -inf] holds no real t),
    and rows with a hit whose t overflows (a direction of subnormal length), come back as
    Kind.INVALID with count 0; they never raise and never disturb other rows.
    """
    return _intersect(cone, origins, directions, t_min, t_max)


def _intersect(cone, origins, directions, t_min, t_max, lean=True) -> Hits:
    """intersect(); lean=False sends every row to the exact tiers (tests compare the two)."""
    if not isinstance(cone, Cone):
        raise ValueError(f"cone must be a Cone, got {type(cone).__name__}")
    p = _lines(origins, "origins")
    d = _lines(directions, "directions")
    if len(p) != len(d):
        if len(p) == 1:
            p = np.broadcast_to(p, d.shape)
        elif len(d) == 1:
            d = np.broadcast_to(d, p.shape)
        else:
            raise ValueError(f"origins and directions differ in length: {len(p)} vs {len(d)}")
    n = len(p)
    lo = _range(t_min, n, "t_min")
    hi = _range(t_max, n, "t_max")

    # Every row is written by one of the tiers: no need to fill these first.
    t = np.empty((n, 2))
    count = np.empty(n, dtype=np.int8)
    kind = np.empty(n, dtype=np.int8)
    with np.errstate(all="ignore"):
        if not lean:
            for start in range(0, n, _CHUNK):
                sl = slice(start, start + _CHUNK)
                _solve(cone, p[sl], d[sl], lo[sl], hi[sl], t[sl], count[sl], kind[sl])
            return Hits(t, count, kind, p, d)
        # The rows the lean tier leaves are pooled across chunks, so that the exact tiers (some
        # 150 numpy calls whatever the number of rows) run on full chunks too.
        pending, n_pending = [], 0
        work = _lean_workspace(min(n, _CHUNK))
        for start in range(0, n, _CHUNK):
            sl = slice(start, start + _CHUNK)
            rest = _lean(cone, p[sl], d[sl], lo[sl], hi[sl], t[sl], count[sl], kind[sl], work)
            if rest.size:
                pending.append(rest + start)
                n_pending += rest.size
            if n_pending >= _CHUNK or (pending and start + _CHUNK >= n):
                _solve_rows(cone, p, d, lo, hi, t, count, kind, np.concatenate(pending))
                pending, n_pending = [], 0
    return Hits(t, count, kind, p, d)


def _solve_rows(cone, p, d, t_lo, t_hi, out_t, out_count, out_kind, rows) -> None:
    """The exact tiers for the given rows (at most two chunks' worth), gathered and put back."""
    for start in range(0, rows.size, _CHUNK):
        idx = rows[start:start + _CHUNK]
        sub_t = np.empty((idx.size, 2))
        sub_count = np.empty(idx.size, dtype=np.int8)
        sub_kind = np.empty(idx.size, dtype=np.int8)
        # (Indexing, not take(): take() copies a broadcast scalar range to full length first.)
        _solve(cone, p[idx], d[idx], t_lo[idx], t_hi[idx], sub_t, sub_count, sub_kind)
        out_t[idx] = sub_t
        out_count[idx] = sub_count
        out_kind[idx] = sub_kind


def _to_frame(cone: Cone, rows: np.ndarray, out=None, scratch=None) -> np.ndarray:
    """Rows (n, 3) in the cone's frame, as contiguous rows (3, n) (into out if given; scratch:
    another (3, n) for the products of a general frame).

    Written out rather than a BLAS product, whose rounding depends on the batch size: a line gets
    the same answer alone or among millions. An axis-aligned cone (the usual case in an object's
    local space) only permutes and flips coordinates, which is exact and cheap."""
    out = np.empty((3, len(rows))) if out is None else out
    if cone._perm is not None:
        for i in range(3):
            np.multiply(rows[:, cone._perm[i]], cone._signs[i], out=out[i])
        return out
    frame = cone._frame
    scratch = np.empty_like(out) if scratch is None else scratch
    np.multiply(frame[:, 0:1], rows[:, 0], out=out)
    for j in (1, 2):
        np.multiply(frame[:, j:j + 1], rows[:, j], out=scratch)
        out += scratch
    return out


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot products of two (3, n) arrays (faster than a reduction over axis 0)."""
    out = a[0] * b[0]
    out += a[1] * b[1]
    out += a[2] * b[2]
    return out


# The lean tier. Nearly every line of a real batch is far from every threshold of the case table:
# two clear roots, or a clear miss. For those the answer needs neither the error bounds of each
# coefficient nor the case analysis, only some ninety numpy calls per chunk without a branch
# (np.where on a mixed mask costs as much as ten additions, so the selections are min/max and NaN
# arithmetic). A row is accepted only where a margin far above both tiers' rounding separates it
# from every threshold it is tested against; the other rows go to the exact tiers.
#
# The direction is not normalised (tau is the caller's t), and the base is the extremum
# tau* = -c1/c2 of F on the line, computed from the raw origin: there c1 vanishes up to the
# rounding of the base point, which the exact tiers treat as an input error too, so the roots are
# +-sqrt(-c0/c2). The bounds are homogeneous in lengths: with l = |q| (base point to vertex),
# lam = |D| and size = l + 2 (|tau*| lam + |V|_1 + cone size), and kappa = 1 + k^2 bounding the
# gradients of F, delta = -c0 c2 is off by less than tol kappa^2 lam^2 l size, and a root by
# tol kappa (l + r lam)(size + r lam) / sqrt(delta), r the root's distance from the base; that
# term also bounds the rounding of t = tau* + tau (sqrt(delta) <= kappa lam (l + r lam)), and
# twice it times lam the error of the root's height.
_LEAN_TOL = 2.0**12 * _EPS
_LEAN_BIG = 1e300  # a finite stand-in for an infinite error, so that it can be multiplied by 0
_LEAN_FLOATS = 24  # scratch rows of the lean tier (see _lean)
_LEAN_MASKS = 6


def _lean_workspace(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch rows for the lean tier, made once per intersect() and reused by every chunk: with
    dozens of arrays alive, a fresh 128 kB temporary costs numpy several times the arithmetic
    written into it (about 3 MB whatever the number of lines). The rows are 64 bytes further
    apart than their length: rows a multiple of 4 kB apart alias in the CPU's check of loads
    against pending stores, which made a division twice and the whole tier 6% slower here."""
    return np.empty((_LEAN_FLOATS, n + 8))[:, :n], np.empty((_LEAN_MASKS, n), dtype=bool)


def _lean(cone: Cone, p, d, t_lo, t_hi, out_t, out_count, out_kind, work) -> np.ndarray:
    """Solve the rows of a chunk that are clear of every threshold; return the others' indices.

    Every intermediate lives in a row of the workspace; the comments name what each holds."""
    n = len(p)
    w, masks = work[0][:, :n], work[1][:, :n]
    k2 = cone.slope * cone.slope
    kappa = 1.0 + k2
    tol = _LEAN_TOL
    q, f, s = w[0:3], w[3:6], w[6:9]  # s: three scratch rows, or one (3, n) block
    c2, nd, base, sq, half, ell, lam, size, e_t, e_h = w[9:19]
    s1, s2, s3 = s
    accept, two, miss, hit_lo, hit_hi, m = masks
    _lean_frame(cone, p, cone.vertex, q, s)
    _lean_frame(cone, d, None, f, s)
    x, y, z = q
    dx, dy, dz = f

    np.multiply(dz, dz, out=s1)
    np.multiply(dx, dx, out=s2)
    np.multiply(dy, dy, out=s3)
    s2 += s3  # rho_D^2
    np.multiply(s1, k2, out=c2)
    c2 -= s2
    np.add(s2, s1, out=nd)  # |D|^2
    np.multiply(dx, x, out=s1)  # -c1 = dx x + dy y - k^2 dz z
    np.multiply(dy, y, out=s2)
    s1 += s2
    np.multiply(dz, z, out=s2)
    s2 *= k2
    s1 -= s2
    np.divide(s1, c2, out=base)  # tau*: the base point is q + tau* D
    np.multiply(f, base, out=s)
    q += s

    np.multiply(z, z, out=s1)
    np.multiply(x, x, out=s2)
    np.multiply(y, y, out=s3)
    s2 += s3  # rho^2
    np.multiply(s1, k2, out=s3)
    s3 -= s2  # c0
    np.add(s2, s1, out=ell)
    np.sqrt(ell, out=ell)  # |q|
    np.multiply(s3, c2, out=s1)
    np.negative(s1, out=s1)  # delta (kept in s1 until the tests below)
    np.sqrt(s1, out=sq)  # NaN where delta < 0: only rows accepted as misses use no root
    np.abs(c2, out=s2)
    np.divide(sq, s2, out=half)  # the roots are tau = +-half
    np.multiply(nd, 1e-3 * kappa, out=s3)
    np.greater(s2, s3, out=accept)  # not nearly parallel to a generator
    np.greater(nd, 1e-200, out=m)  # squares of the direction neither under- nor overflow
    accept &= m
    np.less(nd, 1e200, out=m)
    accept &= m
    if t_lo.strides == (0,) and t_hi.strides == (0,):  # one range for all rows
        if not t_lo[0] < t_hi[0]:
            accept[:] = False
    else:
        np.less(t_lo, t_hi, out=m)
        accept &= m

    np.sqrt(nd, out=lam)
    # size here is l + |tau*| lam + |V|_1 + cone size, at least half the size of the notes
    # above: the constants below make up for it.
    np.abs(base, out=size)
    size *= lam
    size += cone._vertex_size + cone.h_min + (cone.height if math.isfinite(cone.height) else 0.0)
    size += ell
    np.multiply(nd, ell, out=s2)
    s2 *= size
    s2 *= 2.0 * tol * kappa * kappa  # error of delta
    np.greater(s1, s2, out=two)
    np.negative(s2, out=s2)
    np.less(s1, s2, out=miss)
    np.multiply(half, lam, out=s2)  # reach: how far the roots are from the base
    np.add(ell, s2, out=e_t)
    s2 += size
    # Error of a root in t: size + reach is at least half the sum of the notes, and twice that
    # again, so that lam times it is the error of the root's height.
    e_t *= s2
    e_t /= sq
    e_t *= 4.0 * tol * kappa
    np.multiply(e_t, lam, out=e_h)
    dh = np.multiply(half, dz, out=s2)  # the roots' heights are z -+ dh

    # (An infinite scalar end of the range holds no hit and needs no test.)
    ends = [end for end in (t_lo, t_hi) if not (end.strides == (0,) and math.isinf(end[0]))]
    if cone.capped and (math.isfinite(cone.height) or cone.h_min > 0.0):  # it has a cap
        lo, hi, e_j = _lean_solid(cone, z, dz, dh, c2, half, e_t, e_h, lam, size, base, two,
                                  hit_lo, hit_hi, m, w[19:24], s1, s3)
        for end in ends:
            _lean_clear(lo, hi, end, e_j, s1, s3, m)
            two &= m
    else:
        # The roots are t = tau* -+ half.
        adh = np.abs(dh, out=s3)
        if cone.h_min:
            z -= cone.h_min  # heights from h_min from here on
        _lean_clear_pair(z, adh, 0.0, e_h, s1, m)
        two &= m
        np.greater(z, dh, out=hit_lo)
        np.add(z, dh, out=s1)
        np.greater(s1, 0.0, out=hit_hi)
        if math.isfinite(cone.height):
            top = cone.height - cone.h_min
            _lean_clear_pair(z, adh, top, e_h, s1, m)
            two &= m
            np.add(dh, top, out=s1)
            np.less(z, s1, out=m)
            hit_lo &= m
            np.subtract(top, dh, out=s1)
            np.less(z, s1, out=m)
            hit_hi &= m
        for end in ends:
            _lean_clear_pair(base, half, end, e_t, s1, m)
            two &= m
        lo = np.subtract(base, half, out=s2)
        hi = np.add(base, half, out=s3)
    for end in ends:
        (np.greater if end is t_lo else np.less)(lo, end, out=m)
        hit_lo &= m
        (np.greater if end is t_lo else np.less)(hi, end, out=m)
        hit_hi &= m
    # (No mask by two: a miss's roots are NaN, so neither end of it is a hit.)
    two |= miss
    accept &= two

    # t = (lo, hi), (lo, NaN), (hi, NaN) or (NaN, NaN): fmin skips a NaN.
    nan_lo = _nan_unless(hit_lo, e_h)
    lo += nan_lo
    hi += _nan_unless(hit_hi, e_t)
    np.fmin(lo, hi, out=out_t[:, 0])
    hi += nan_lo
    out_t[:, 1] = hi
    np.add(hit_lo.view(np.int8), hit_hi.view(np.int8), out=out_count)
    np.logical_or(hit_lo, hit_hi, out=out_kind.view(bool))  # 0: NONE, 1: CROSSING
    np.logical_not(accept, out=accept)
    return np.flatnonzero(accept)


def _lean_frame(cone: Cone, rows, origin, out, scratch) -> None:
    """Rows (n, 3) minus origin, in the cone's frame, into out (3, n) (scratch: another (3, n)).

    A permutation frame only gathers columns; the signs of u and v are left out, as the lean tier
    uses x and y only in x^2, y^2, x dx and y dy."""
    if cone._perm is None:
        _to_frame(cone, rows, out, scratch)
        if origin is not None:
            out -= cone._vertex_frame[:, None]
        return
    # One strided pass per coordinate, with the origin and the sign of w folded in: the values
    # of a copy, a subtraction and a negation (but for the sign of a zero height, which nothing
    # below depends on).
    for i, j in enumerate(cone._perm):
        column, flip = rows[:, j], i == 2 and cone._signs[2] < 0.0
        if origin is None:
            (np.negative if flip else np.positive)(column, out=out[i])
        elif flip:
            np.subtract(origin[j], column, out=out[i])
        else:
            np.subtract(column, origin[j], out=out[i])


def _lean_clear(a, b, level, err, gap, other, out) -> None:
    """out = whether both a and b are more than err from level (a scalar or an array).

    An infinite a or b at the same infinite level (a half-line's end and an unbounded range) has
    a NaN gap and counts as clear: it is never a hit. fmin keeps the other gap."""
    np.subtract(a, level, out=gap)
    np.abs(gap, out=gap)
    np.subtract(b, level, out=other)
    np.abs(other, out=other)
    np.fmin(gap, other, out=gap)
    np.less_equal(gap, err, out=out)
    np.logical_not(out, out=out)


def _lean_clear_pair(centre, radius, level, err, gap, out) -> None:
    """out = whether both centre - radius and centre + radius (radius >= 0) are more than err
    from level: the nearer one is ||centre - level| - radius| from it."""
    if np.ndim(level) or level != 0.0:
        np.subtract(centre, level, out=gap)
        np.abs(gap, out=gap)
    else:
        np.abs(centre, out=gap)
    gap -= radius
    np.abs(gap, out=gap)
    np.greater(gap, err, out=out)


_ZERO_UNLESS = np.array([np.nan, 0.0])


def _nan_unless(mask, out):
    """0 where mask, NaN elsewhere, into out (np.where on a mixed mask is several times slower,
    a conversion and a division 30% slower than this lookup)."""
    return np.take(_ZERO_UNLESS, mask.view(np.uint8), out=out, mode="clip")


def _lean_solid(cone, z, dz, dh, c2, half, e_t, e_h, lam, size, base, two, solid, solid_hi, m,
                rows, s1, s2):
    """Capped cone with a cap: J = (solid nappe's interval) & slab. Returns its ends in t and
    their error; sets solid (solid_hi) where the lower (upper) end is a hit before the line's
    range is applied; clears two where a threshold is near.

    Worked with the line flipped where dz < 0 (tau' = sign(dz) tau), so that the height rises
    with tau': the nappe's interval is then [sign(c2) half, ...): the chord [-half, half] when
    c2 < 0 (empty when its midpoint is below the vertex), the half-line [half, inf) when c2 > 0;
    and the slab is [h_min - z, height - z] / |dz|."""
    lo, hi, adz, sa, sb = rows
    # Both roots must be clear of the cap heights (h_min = 0: of the vertex), whether or not
    # they bound the interval: a root at the vertex makes a touch, not a miss.
    np.abs(dh, out=s2)
    for level in (cone.h_min, cone.height):
        _lean_clear_pair(z, s2, level, e_h, s1, m)
        two &= m
    np.abs(dz, out=adz)
    np.copysign(half, c2, out=lo)
    # hi = -lo + (inf where c2 > 0; -inf below the vertex, no chord; else 0).
    c2inf = np.multiply(c2, np.inf, out=s1)
    np.maximum(z, c2inf, out=hi)
    hi *= np.inf
    np.minimum(hi, 0.0, out=hi)
    np.maximum(c2inf, 0.0, out=s1)
    hi += s1
    hi -= lo
    inv = np.divide(1.0, adz, out=adz)  # 1 / |dz| (inf where the line is level)
    np.subtract(cone.h_min, z, out=sa)
    sa *= inv
    np.subtract(cone.height, z, out=sb)
    sb *= inv
    # Each end of J is a root (error e_t) or a cap crossing (error of (h - z) / |dz|), where
    # the crossing is beyond the root; e_lo goes to dh's row, e_hi to e_h's, both used up.
    np.multiply(lam, _LEAN_TOL, out=s2)
    size *= 2.0 * _LEAN_TOL  # (its last use; twice the half size)
    e_lo = _lean_cap_error(sa, lo, np.greater, inv, s2, size, e_t, m, s1, dh)
    e_hi = _lean_cap_error(sb, hi, np.less, inv, s2, size, e_t, m, s1, e_h)
    np.maximum(lo, sa, out=lo)
    np.minimum(hi, sb, out=hi)
    e_lo += e_hi
    width = np.subtract(hi, lo, out=s1)
    np.abs(width, out=s2)
    np.greater(s2, e_lo, out=m)
    two &= m
    np.greater(width, 0.0, out=solid)
    # Back to the caller's t: t = sign(dz) tau' + tau*.
    sdz = np.copysign(1.0, dz, out=s1)
    lo *= sdz
    lo += base
    hi *= sdz
    hi += base
    np.minimum(lo, hi, out=sa)
    np.maximum(lo, hi, out=sb)
    # The infinite end of a half-line is no hit (a finite range end is tested by the caller).
    np.copyto(solid_hi, solid)
    np.isfinite(sa, out=m)
    solid &= m
    np.isfinite(sb, out=m)
    solid_hi &= m
    return sa, sb, e_lo


def _lean_cap_error(s, end, beyond, inv_adz, lam_tol, size_tol, e_t, m, scratch, out):
    """Error of one end of J, into out: e_t, plus that of the cap crossing s where s is beyond
    the root's end of the interval (tol (|s| lam + size) / |dz|, finite)."""
    beyond(s, end, out=m)
    np.abs(s, out=out)
    out *= lam_tol
    out += size_tol
    out *= inv_adz
    np.minimum(out, _LEAN_BIG, out=out)
    np.copyto(scratch, m)
    out *= scratch
    out += e_t
    return out


class _Rows:
    """The per-line quantities that the second stage needs, for a subset of the lines."""

    __slots__ = ("c0", "c1", "c2", "disc", "dz", "e_p", "err0", "err1", "err2", "err_disc",
                 "length", "m0", "m1", "m2", "s0", "t_hi", "t_lo", "z0")

    def take(self, idx) -> _Rows:
        sub = _Rows()
        for name in self.__slots__:
            setattr(sub, name, getattr(self, name)[idx])
        return sub


def _solve(cone, p, d, t_lo, t_hi, out_t, out_count, out_kind) -> None:
    """Stage 1, every line: coefficients, error bounds, and the lines that certainly miss (case
    1, or a finite cone's bounding sphere). Stage 2 (_finish) solves the others, compacted."""
    k2 = cone.slope * cone.slope
    pf = _to_frame(cone, p)
    df = _to_frame(cone, d)
    vf = cone._vertex_frame

    norm2 = _dot3(df, df)
    valid = (np.isfinite(pf).all(axis=0) & np.isfinite(df).all(axis=0)
             & (t_lo <= t_hi)  # also False where either bound is NaN
             & (t_lo < np.inf) & (t_hi > -np.inf))  # [inf, inf] holds no real t
    extreme = valid & ~((norm2 > 1e-290) & (norm2 < 1e290))
    big = None
    if extreme.any():
        # Direction lengths far from 1: scale by the largest component first, so that the
        # squared norm neither under- nor overflows (a zero direction becomes NaN: invalid).
        big = np.abs(df[:, extreme]).max(axis=0)
        df[:, extreme] /= big
        norm2[extreme] = _dot3(df[:, extreme], df[:, extreme])
    valid &= norm2 > 0.0
    length = np.sqrt(norm2)
    df /= length
    if big is not None:
        length[extreme] *= big
    dx, dy, dz = df

    # Input error model: every coordinate is off by a few ulps of the largest magnitude that went
    # into it (the origin, the vertex, the shifts); direction coordinates by a few ulps of 1.
    e_p = np.abs(pf[0])
    e_p += np.abs(pf[1])
    e_p += np.abs(pf[2])
    e_p += cone._vertex_size

    rel = pf  # pf is not needed any more: work in place
    rel -= vf[:, None]
    s0 = -_dot3(rel, df)
    rel += s0 * df
    rho_d2 = dx * dx + dy * dy
    kdz = k2 * dz
    kdzdz = kdz * dz
    c2 = kdzdz - rho_d2
    m2 = kdzdz + rho_d2
    # Re-base once more, on the extremum of F (the chord's midpoint, the touch point of a
    # tangent), where delta = c1^2 - c0 c2 would cancel at the first base: there c1 = 0 and
    # delta = -c0 c2 has no cancellation left. Near the vertex of a needle cone, delta is ~k^2
    # of c1^2 at the first base, below rounding for k ~ 1e-9. Lines nearly parallel to a
    # generator keep the first base: their extremum is far away. So do lines whose chord (or
    # miss) is wide against the extremum's distance (|delta| >= c1^2 / 4 here): from a far
    # midpoint the near root would be a difference of two long lengths (a line 1e-4 rad off a
    # generator, tilted out of its tangent plane, lost 1e-7 of its near crossing).
    x0, y0, z0 = rel
    c1 = kdz * z0 - (dx * x0 + dy * y0)
    c0 = k2 * z0 * z0 - (x0 * x0 + y0 * y0)
    cancels = np.abs(c1 * c1 - c0 * c2) < 0.25 * (c1 * c1)
    shift = np.where((np.abs(c2) >= 1e-4 * m2) & cancels, -c1 / c2, 0.0)
    s0 += shift
    rel += shift * df
    x0, y0, z0 = rel

    e_p += np.abs(s0)
    e_p += np.abs(shift)
    e_p *= 4.0 * _EPS

    rho_q2 = x0 * x0 + y0 * y0
    dxx = dx * x0
    dyy = dy * y0
    kdz0 = kdz * z0
    c1 = kdz0 - (dxx + dyy)
    kz0 = k2 * z0
    c0 = kz0 * z0 - rho_q2
    disc = c1 * c1 - c0 * c2
    # First-order error bounds: the derivative of each coefficient w.r.t. the coordinates times
    # their errors, plus a few ulps of the magnitudes summed in it (m_i), scaled by _SAFETY.
    m1 = np.abs(kdz0) + np.abs(dxx) + np.abs(dyy)
    m0 = kz0 * z0 + rho_q2
    grad_d = k2 * np.abs(dz) + np.sqrt(rho_d2)
    grad_q = np.abs(kz0) + np.sqrt(rho_q2)
    err2 = _SAFETY * (2.0 * grad_d * _E_D + 4.0 * _EPS * m2)
    err1 = _SAFETY * (grad_d * e_p + grad_q * _E_D + 4.0 * _EPS * m1)
    err0 = _SAFETY * (2.0 * grad_q * e_p + 4.0 * _EPS * m0)
    abs_c2 = np.abs(c2)
    abs_c0 = np.abs(c0)
    err_disc = (2.0 * np.abs(c1) * err1 + abs_c2 * err0 + abs_c0 * err2
                + err1 * err1 + err0 * err2
                + _SAFETY * 4.0 * _EPS * (c1 * c1 + abs_c0 * abs_c2))
    valid &= np.isfinite(err_disc)
    # Case 1 (and case 5 needs c1, c0 tests: left to stage 2, it is rare). A c2 within its error
    # always passes: err_disc holds |c0| err2, which bounds c0 c2 there, and c1^2 >= 0.
    busy = valid & (disc >= -err_disc)
    if cone._sphere is not None:
        # Outside the bounding sphere of a finite cone, with a margin far above rounding.
        centre, radius = cone._sphere
        gap = z0 - centre
        along = gap * dz + dxx + dyy  # (q - centre) . d
        near2 = rho_q2 + gap * gap
        far2 = near2 - along * along
        wide = radius * (1.0 + 1e-6)  # (wide ** 2 raises OverflowError, from 1.3e154)
        busy &= far2 <= wide * wide + 1e3 * e_p * radius + 1e-12 * near2

    out_kind[:] = np.where(valid, Kind.NONE, Kind.INVALID)
    out_count[:] = 0
    out_t[:] = np.nan
    idx = np.flatnonzero(busy)
    if idx.size == 0:
        return
    rows = _Rows()
    rows.c0, rows.c1, rows.c2, rows.disc = c0, c1, c2, disc
    rows.dz, rows.z0 = dz, z0
    rows.e_p, rows.err0, rows.err1, rows.err2, rows.err_disc = e_p, err0, err1, err2, err_disc
    rows.m0, rows.m1, rows.m2 = m0, m1, m2
    rows.length, rows.s0, rows.t_lo, rows.t_hi = length, s0, t_lo, t_hi
    sub = rows.take(idx)
    kind, res0, res1 = _finish(cone, sub)
    count = (~np.isnan(res0)).astype(np.int8) + (~np.isnan(res1)).astype(np.int8)
    # Back to the caller's parameter; hits found within their error of a range end are put on it.
    t0 = (sub.s0 + res0) / sub.length
    t1 = (sub.s0 + res1) / sub.length
    # A point at a finite distance whose t overflows (a direction of subnormal length): no
    # float is its answer, and an infinite t would read as a segment's open end.
    lost = (np.isfinite(res0) & ~np.isfinite(t0)) | (np.isfinite(res1) & ~np.isfinite(t1))
    kind[lost] = Kind.INVALID
    count[lost] = 0
    t0[lost] = t1[lost] = np.nan
    out_t[idx, 0] = np.clip(t0, sub.t_lo, sub.t_hi)
    out_t[idx, 1] = np.clip(t1, sub.t_lo, sub.t_hi)
    out_count[idx] = count
    out_kind[idx] = kind


def _finish(cone: Cone, g: _Rows):
    """Stage 2: the case table, and the hits, for lines that may meet the cone.

    Returns kind, and the two hit parameters as lengths from each line's base point (NaN where
    absent)."""
    k = cone.slope
    k2 = k * k
    e_d = _E_D
    c0, c1, c2, disc = g.c0, g.c1, g.c2, g.disc
    dz, z0 = g.dz, g.z0
    e_p, err0, err1, err2, err_disc = g.e_p, g.err0, g.err1, g.err2, g.err_disc
    m0, m1, m2, s0, length = g.m0, g.m1, g.m2, g.s0, g.length
    # The error of a height compared with a level: the point's, and the ulps of the height
    # there, which are the level's own (not the tallest level's: a decision at the apex or the
    # small cap of a cone 1e4 tall was made to ulps of 1e4, and a needle's tip lost its width).
    def err_len(level):
        return _SAFETY * (e_p + 4.0 * _EPS * (np.abs(z0) + level))

    has_top = math.isfinite(cone.height)
    err_v = err_len(0.0)
    err_bottom = err_len(cone.h_min)
    err_top = err_len(cone.height) if has_top else err_bottom

    zero2 = np.abs(c2) <= err2
    zero1 = np.abs(c1) <= err1
    zero0 = np.abs(c0) <= err0
    generator = zero2 & zero1 & zero0  # case 6
    linear = zero2 & ~zero1  # case 4 (case 5 is zero2 & zero1 & ~zero0: nothing)
    quad = ~zero2
    two = quad & (disc > err_disc)  # case 3
    # Case 2: stage 1 passed on only delta >= -err_disc. (c2 > 0 with delta < 0 cannot happen
    # exactly: such a line crosses from nappe to nappe, so it passes the vertex; a negative delta
    # there is rounding, and the vertex root is the answer.)
    double = quad & ~two

    grad_scale = 2.0 * k * math.sqrt(1.0 + k2)

    def f_at(tau):
        """F at X(tau), from the coefficients (err_f bounds its error)."""
        return c0 + tau * (2.0 * c1 + c2 * tau)

    def err_f(tau):
        """Error bound of F at the root X(tau): the inputs' errors act through the gradient of
        F there, |grad F| = 2 k sqrt(1 + k^2) |h| on the surface, which vanishes at the vertex,
        so a root near the vertex stays on its nappe; the coefficients' own rounding acts
        through their sizes."""
        abs_tau = np.abs(tau)
        return _SAFETY * (grad_scale * np.abs(z0 + tau * dz) * (e_p + abs_tau * e_d)
                          + 4.0 * _EPS * (m0 + abs_tau * (2.0 * m1 + abs_tau * m2)))

    sq = np.sqrt(np.where(two, disc, 0.0))
    qq = -(c1 + np.copysign(sq, c1))
    ra, rb = qq / c2, c0 / qq
    r1, r2 = np.minimum(ra, rb), np.maximum(ra, rb)
    r_dbl = -c1 / c2
    r_lin = -c0 / (2.0 * c1)
    e_r1 = err_f(r1) / (2.0 * sq)
    e_r2 = err_f(r2) / (2.0 * sq)
    e_dbl = (err1 + np.abs(r_dbl) * err2) / np.abs(c2)
    e_lin = grown = np.zeros_like(c1)
    if linear.any():
        e_lin = err_f(r_lin) / (2.0 * np.abs(c1))
        grown = e_lin - err_f(np.zeros_like(r_lin)) / (2.0 * np.abs(c1))
    # A case-4 root whose error grows, from the base to the root, by more than that distance is
    # no root: within its error c1 may be 0 as well (case 5, the line beside a generator, or 6,
    # on it), and a crossing put there could be anywhere (h = 2.5e8 on a cone of height 1, once
    # its error widened the height test). The error it would have at the base, the base point's
    # own, does not count: a root at the base is no less a root (from 45 degrees on, a line
    # parallel to a generator can pass the surface at its point nearest the vertex; judged by
    # its whole error, the root there was vague and the line a generator).
    vague = linear & ~(grown <= np.abs(r_lin))
    if vague.any():
        zero1 = zero1 | vague
        generator = zero2 & zero1 & zero0
        linear = linear & ~vague

    def height_ok(tau, e_tau):
        """Whether h(tau) is in [h_min, height], within the error of h and of tau itself."""
        h = z0 + tau * dz
        tol = _SAFETY * np.abs(tau) * e_d + np.abs(dz) * e_tau
        return (h >= cone.h_min - (err_bottom + tol)) & (h <= cone.height + (err_top + tol))

    # In range of the line's own t, with the root's error; t-range converted to tau (a length).
    tau_lo = g.t_lo * length - s0
    tau_hi = g.t_hi * length - s0

    def in_range(tau, e_tau):
        return (tau >= tau_lo - e_tau) & (tau <= tau_hi + e_tau)

    # The generator's vertex root and its half-line on the upper nappe (case 6).
    tau_v = -z0 / dz
    e_v = err_v / np.abs(dz)
    up = dz > 0.0
    # A double root at the vertex (the line passes through it: F = -rho^2 there is within its
    # error, and rho within the point's own, of 0) is better placed by the vertex's parameter
    # when that is better known: -c1/c2 is far off when c2 is small (a line through the apex
    # close to a generator), and a segment ending short of the apex would take the touch.
    at_vertex = double & (e_v < e_dbl)
    if at_vertex.any():
        f_v = f_at(tau_v)
        off = err_v + _SAFETY * np.abs(tau_v) * e_d  # (err_f is first order: 0 at the vertex)
        at_vertex &= np.abs(f_v) <= err_f(tau_v) + off * off
        r_dbl = np.where(at_vertex, tau_v, r_dbl)
        e_dbl = np.where(at_vertex, e_v, e_dbl)

    # Slab h_min <= h <= height as an interval of tau (with errors), and whether the line lies in
    # a cap plane. "Perpendicular" is judged over the widest cap: the line is in a plane when its
    # height changes by less than the height tolerance across that disk.
    inf = np.inf
    has_bottom = cone.h_min > 0.0
    n = len(z0)
    if has_top or has_bottom:
        cap_h = cone.height if has_top else cone.h_min
        diameter = 2.0 * k * cap_h
        rise = np.abs(dz) * diameter
        perp = rise <= err_len(cap_h) + _SAFETY * e_d * diameter
        # ... but only near a cap plane, or level within the direction's own error: elsewhere
        # the crossings (h - z0) / dz below are well defined (a steep line 1e20 away, whose
        # height error dwarfs the disk, was taken for a level one and missed the cone).
        near_cap = np.abs(dz) <= _SAFETY * e_d
        for level, err, present in ((cone.height, err_top, has_top),
                                    (cone.h_min, err_bottom, has_bottom)):
            if present:
                near_cap |= np.abs(z0 - level) <= err + rise
        perp &= near_cap
        inside = (z0 >= cone.h_min - err_bottom) & (z0 <= cone.height + err_top)
        cap_plane = perp & (((np.abs(z0 - cone.height) <= err_top) if has_top else False)
                            | ((np.abs(z0 - cone.h_min) <= err_bottom) if has_bottom else False))
        sa = (cone.h_min - z0) / dz if has_bottom else np.where(up, -inf, inf)
        sb = (cone.height - z0) / dz if has_top else np.where(up, inf, -inf)
        e_sa = (err_bottom + _SAFETY * np.abs(sa) * e_d) / np.abs(dz) if has_bottom else 0.0
        e_sb = (err_top + _SAFETY * np.abs(sb) * e_d) / np.abs(dz) if has_top else 0.0
        s_lo = np.where(perp, np.where(inside, -inf, inf), np.where(up, sa, sb))
        s_hi = np.where(perp, np.where(inside, inf, -inf), np.where(up, sb, sa))
        es_lo = np.where(perp, 0.0, np.where(up, e_sa, e_sb))
        es_hi = np.where(perp, 0.0, np.where(up, e_sb, e_sa))
    else:
        s_lo = np.full(n, -inf)
        s_hi = np.full(n, inf)
        es_lo = es_hi = 0.0
        cap_plane = np.zeros(n, dtype=bool)

    # A side tangent whose touch is computed beyond a cap plane, by more than the errors of both,
    # may still graze that cap's rim: where the line crosses the plane it can be within rounding
    # of the surface (the touch of a tangent is only known to ~sqrt(eps), its error as a number,
    # -c1/c2, is far smaller). The touch is then that crossing, when F there is within its error
    # of 0.
    r_touch, e_touch = r_dbl, e_dbl
    if has_top or has_bottom:
        beyond = double & (c2 < 0.0) & ((r_dbl < s_lo - (es_lo + e_dbl))
                                        | (r_dbl > s_hi + (es_hi + e_dbl)))
        if beyond.any():
            at_cap = np.clip(r_dbl, s_lo, s_hi)
            f_cap = f_at(at_cap)
            # (A level line outside the slab has no crossing: at_cap is infinite there.)
            graze = beyond & np.isfinite(at_cap) & (np.abs(f_cap) <= err_f(at_cap))
            r_touch = np.where(graze, at_cap, r_dbl)
            e_touch = np.where(graze, np.where(at_cap == s_lo, es_lo, es_hi), e_dbl)

    # c2 > 0 (the line runs from nappe to nappe): a double root is where it passes the vertex,
    # on the upper nappe; found below the vertex (within the disc's error, not the height's)
    # it is the vertex itself.
    below = double & (c2 > 0.0) & (z0 + r_dbl * dz < 0.0)
    r_up = np.where(below, tau_v, r_dbl)
    e_up = np.where(below, e_v, e_dbl)

    if cone.capped or not (has_top or has_bottom):
        # J: the infinite solid's interval [c_lo, c_hi] (NaN where empty), then the slab.
        # Case 3 first (nearly every line here), then the rare cases over it.
        neg2 = c2 < 0.0
        upper_chord = z0 + r_dbl * dz > 0.0  # c2 < 0: the chord's midpoint is on the nappe
        c_lo = np.where(neg2, np.where(upper_chord, r1, np.nan), np.where(up, r2, -inf))
        c_hi = np.where(neg2, r2, np.where(up, inf, r1))
        ec_lo = np.where(neg2 | ~up, e_r1, e_r2)
        ec_hi = np.where(neg2 | up, e_r2, e_r1)
        rare = ~two
        if rare.any():
            half_lo = np.where(up, 0.0, -inf)  # adding these turns a root into its half-line
            half_hi = np.where(up, inf, 0.0)
            lin_up = c1 * dz > 0.0  # the F >= 0 side of a case-4 root runs up the upper nappe
            # On the upper nappe within the height's error: that of -c1/c2, or, near the vertex,
            # that of the vertex's own parameter when it is smaller (a double root known only
            # to far more, a line hugging the side near the apex, is no touch on the mirror).
            touch = z0 + r_dbl * dz >= -(err_v + _SAFETY * np.abs(r_dbl) * e_d
                                         + np.abs(dz) * np.fmin(e_dbl, e_v))
            cases = [(generator, tau_v + half_lo, tau_v + half_hi, e_v),
                     (linear & lin_up, np.where(c1 > 0.0, r_lin, -inf),
                      np.where(c1 > 0.0, inf, r_lin), e_lin),
                     (double & neg2 & touch, r_touch, r_touch, e_touch),
                     (double & ~neg2, r_up + half_lo, r_up + half_hi, e_up)]
            c_lo[rare] = np.nan
            for mask, lo_, hi_, err_ in cases:
                np.copyto(c_lo, lo_, where=mask)
                np.copyto(c_hi, hi_, where=mask)
                np.copyto(ec_lo, err_, where=mask)
                np.copyto(ec_hi, err_, where=mask)
        slab_lo = s_lo > c_lo
        j_lo = np.where(slab_lo, s_lo, c_lo)
        e_lo = np.where(slab_lo, es_lo, ec_lo)
        slab_hi = s_hi < c_hi
        j_hi = np.where(slab_hi, s_hi, c_hi)
        e_hi = np.where(slab_hi, es_hi, ec_hi)
        e_j = e_lo + e_hi

        solid = ~np.isnan(c_lo) & (j_hi >= j_lo - e_j)
        # (A touch of the side or of the vertex has c_lo = c_hi: a J of one point at most.)
        point = solid & (j_hi - j_lo <= e_j)
        on_surface = solid & ~point & (generator | cap_plane)
        crossing = solid & ~point & ~on_surface

        hit_lo = crossing & np.isfinite(j_lo) & in_range(j_lo, e_lo)
        hit_hi = crossing & np.isfinite(j_hi) & in_range(j_hi, e_hi)
        kind = np.where(hit_lo | hit_hi, np.int8(Kind.CROSSING), np.int8(Kind.NONE))
        res0 = np.where(hit_lo, j_lo, np.where(hit_hi, j_hi, np.nan))
        res1 = np.where(hit_lo & hit_hi, j_hi, np.nan)

        special = point | on_surface
        if special.any():
            # The touch is in both ends' error intervals: the middle of their overlap leans to
            # the better known end (a tangent's touch rather than the crossing of a cap plane
            # by a nearly level line, known to a height's error / |dz| only), and it is in the
            # range if that overlap meets the range (so a segment stopping well short of such a
            # touch does not take it for its end).
            low = np.maximum(j_lo - e_lo, j_hi - e_hi)
            high = np.minimum(j_lo + e_lo, j_hi + e_hi)
            mid = 0.5 * (low + high)
            e_mid = np.maximum(0.5 * (high - low), 0.0)
            plain = ~(np.isfinite(mid) & np.isfinite(e_mid))
            mid = np.where(plain, 0.5 * (j_lo + j_hi), mid)
            e_mid = np.where(plain, e_j, e_mid)
            touch_hit = point & in_range(mid, e_mid)
            kind[touch_hit] = Kind.TANGENT
            res0[touch_hit] = mid[touch_hit]

            # An end the line's range clips is exact: only the ends of J that remain carry
            # their errors (a short segment across the base of a near-flat cone, whose far rim
            # is known to ~1e-2, is not one point).
            e_seg = (np.where(tau_lo > j_lo, 0.0, e_lo)
                     + np.where(tau_hi < j_hi, 0.0, e_hi))
            _put_segments(kind, res0, res1, on_surface, np.maximum(j_lo, tau_lo),
                          np.minimum(j_hi, tau_hi), e_seg)
    else:
        # Open finite cone: roots on the lateral surface with their height in range.
        kind = np.zeros(n, dtype=np.int8)
        res0 = np.full(n, np.nan)
        res1 = np.full(n, np.nan)
        # Case 6: the generator's upper half, within the slab and the line's range. Each end
        # has the error of what makes it: the vertex, a cap plane (crossed along a generator,
        # known to err / |dz|: far worse than the vertex on a near-flat cone, so that a segment
        # from the apex to a frustum's small rim was cut short of it, or past it), the range
        # (exact); where the ends meet, the single point is the better known one.
        v_lo = tau_v + np.where(up, 0.0, -inf)
        v_hi = tau_v + np.where(up, inf, 0.0)
        a = np.maximum(v_lo, s_lo)
        e_a = np.where(s_lo > v_lo, es_lo, e_v)
        e_a = np.where(tau_lo > a, 0.0, e_a)
        a = np.maximum(a, tau_lo)
        b = np.minimum(v_hi, s_hi)
        e_b = np.where(s_hi < v_hi, es_hi, e_v)
        e_b = np.where(tau_hi < b, 0.0, e_b)
        b = np.minimum(b, tau_hi)
        _put_segments(kind, res0, res1, generator, a, b, e_a + e_b, at_hi=e_b < e_a)

        lin_hit = linear & height_ok(r_lin, e_lin) & in_range(r_lin, e_lin)
        kind[lin_hit] = Kind.CROSSING
        res0[lin_hit] = r_lin[lin_hit]

        r_touch = np.where(c2 > 0.0, r_up, r_touch)
        e_touch = np.where(c2 > 0.0, e_up, e_touch)
        # A touch is reported on the slab: one let in by its own large error where the line
        # meets the slab, not a tenth of the cone beyond it (within the error of the slab's
        # end, a nearly level line's, it stays where it is better known); a level line outside
        # the slab (its clipped touch infinite) has none.
        on_slab = np.clip(r_touch, s_lo - es_lo, s_hi + es_hi)
        dbl_hit = (double & np.isfinite(on_slab) & height_ok(r_touch, e_touch)
                   & in_range(r_touch, e_touch))
        kind[dbl_hit] = np.where(c2[dbl_hit] < 0.0, Kind.TANGENT, Kind.CROSSING)
        res0[dbl_hit] = on_slab[dbl_hit]

        # c2 > 0: one root per nappe, exactly; the lower one is the mirror's, however close to
        # the vertex (on a near-flat cone it is within the height tolerance of 0 far from it).
        first_lower = (z0 + r1 * dz) < (z0 + r2 * dz)
        mirror1 = (c2 > 0.0) & first_lower
        mirror2 = (c2 > 0.0) & ~first_lower
        hit1 = two & ~mirror1 & height_ok(r1, e_r1) & in_range(r1, e_r1)
        hit2 = two & ~mirror2 & height_ok(r2, e_r2) & in_range(r2, e_r2)
        any_hit = hit1 | hit2
        kind[any_hit] = Kind.CROSSING
        res0[any_hit] = np.where(hit1, r1, r2)[any_hit]
        both = hit1 & hit2
        res1[both] = r2[both]

    return kind, res0, res1


def _put_segments(kind, res0, res1, on_surface, lo, hi, tol, at_hi=None) -> None:
    """Lines lying on the surface over [lo, hi], already clipped to their own range: a SEGMENT,
    or one CROSSING where the clipping leaves a single point (at lo, or at hi where at_hi), or
    nothing where it leaves none."""
    hit = on_surface & (hi >= lo - tol)
    single = hit & (hi - lo <= tol)
    kind[hit] = np.where(single[hit], Kind.CROSSING, Kind.SEGMENT)
    res0[hit] = lo[hit]
    if at_hi is not None:
        put = single & at_hi
        res0[put] = hi[put]
    res1[hit & ~single] = hi[hit & ~single]

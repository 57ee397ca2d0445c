"""Exact intersections of lines, rays and segments with single-nappe circular cones.

Pure numpy: nothing here imports bpy or mathutils, so the maths can be used and tested anywhere.

    from addon.solver import Cone, Kind, intersect
    cone = Cone(vertex=(0, 0, 1), axis=(0, 0, -1), angle=math.atan(0.5), height=2.0)
    hits = intersect(cone, origins, directions, t_min=0.0, t_max=1.0)   # segments P..P+D

Set-up
------
Line X(t) = P + t D, t in [t_min, t_max]. Cone: vertex V, unit axis a pointing into the cone,
half-angle theta, slope k = tan(theta), heights h(X) = a.(X - V) kept in [h_min, height].

Each line is first re-based on its point closest to V, with D normalised: t = (s0 + tau) / |D|.
tau is then a length and the closest point is small when the line passes near the cone, so a line
whose origin is 1e6 away does not turn the quadratic below into a difference of huge numbers.
In the cone's orthonormal frame (u, v, a), with q = X(tau=0) - V = (x0, y0, z0), d = (dx, dy, dz):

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
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from enum import IntEnum

import numpy as np

__all__ = ["Cone", "Hits", "Kind", "intersect"]

_EPS = float(np.finfo(np.float64).eps)
# Every error bound below is a first-order estimate; this factor covers what first order leaves
# out (constants of the arithmetic, inputs that are the result of a few float operations, e.g. a
# tangent line built with sin/cos and a rotation) without reaching real near-degenerate geometry.
_SAFETY = 32.0
# Rows per chunk: the ~50 temporaries of a chunk stay inside the L2 cache, and the workspace is
# bounded (a few MB per thread) whatever the number of lines.
_CHUNK = 8192


class Kind(IntEnum):
    """What a line has in common with a cone (one value per line)."""

    NONE = 0  #: no common point in the line's range
    CROSSING = 1  #: isolated points where the line enters or leaves the cone (or crosses it, open)
    TANGENT = 2  #: one touch point without entering: side tangent, vertex from outside, rim graze
    SEGMENT = 3  #: the line lies on the surface for t in [t[0], t[1]] (generator or cap chord)
    INVALID = 4  #: zero, NaN or infinite origin or direction, or a NaN / reversed t-range


def _vector(value, name: str) -> np.ndarray:
    try:
        vec = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}") from exc
    if vec.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {np.shape(value)}")
    if not np.isfinite(vec).all():
        raise ValueError(f"{name} must be finite, got {vec.tolist()}")
    return vec


def _number(value, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc


class Cone:
    """A single-nappe right circular cone, solid (capped) or only its lateral surface (open).

    vertex: the apex; axis: any non-zero finite vector from the apex into the cone (normalised
    here); angle: the half-angle in radians, 0 < angle < pi/2; height: distance along the axis
    from the apex to the base (math.inf: the infinite nappe); h_min: in [0, height), the height of
    the top cap of a frustum (0: a full cone); capped: the caps (the disks at h_min > 0 and at a
    finite height) belong to the surface, i.e. the cone is a closed solid.
    """

    __slots__ = ("_frame", "angle", "axis", "capped", "h_min", "height", "slope", "vertex")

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
        if not math.isfinite(h_min) or h_min < 0.0:
            raise ValueError(f"h_min must be finite and >= 0, got {h_min!r}")
        if h_min >= height:
            raise ValueError(f"height must be greater than h_min, got height={height!r}, "
                             f"h_min={h_min!r}")
        self.vertex = vertex
        self.axis = axis
        self.angle = angle
        self.slope = math.tan(angle)
        self.height = height
        self.h_min = h_min
        self.capped = bool(capped)
        self._frame = _frame(axis)
        for arr in (self.vertex, self.axis, self._frame):
            arr.flags.writeable = False

    @classmethod
    def from_rings(cls, centre1, radius1, centre2, radius2, capped=True) -> Cone:
        """The cone or frustum through two coaxial circles (as Blender's cone: radius1 at one end,
        radius2 at the other, either may be 0, not both equal)."""
        c1, c2 = _vector(centre1, "centre1"), _vector(centre2, "centre2")
        r1, r2 = _number(radius1, "radius1"), _number(radius2, "radius2")
        if not (r1 >= 0.0 and r2 >= 0.0 and math.isfinite(r1) and math.isfinite(r2)):
            raise ValueError(f"radii must be finite and >= 0, got {radius1!r}, {radius2!r}")
        if r1 < r2:
            c1, c2, r1, r2 = c2, c1, r2, r1
        if r1 == r2:
            raise ValueError("equal radii make a cylinder, not a cone")
        span = c1 - c2
        depth = math.sqrt(float(span @ span))
        if depth == 0.0:
            raise ValueError("the two circles must not share a centre")
        # Similar triangles: the apex lies beyond the small circle at r2 / (r1 - r2) of the depth.
        vertex = c2 - span * (r2 / (r1 - r2))
        height = depth * r1 / (r1 - r2)
        return cls(vertex, span, math.atan2(r1 - r2, depth), height=height,
                   h_min=height - depth if r2 > 0.0 else 0.0, capped=capped)

    @classmethod
    def from_apex_base(cls, apex, base_centre, radius, capped=True) -> Cone:
        """The finite cone with its apex, the centre of its base disk and the base radius."""
        return cls.from_rings(base_centre, radius, apex, 0.0, capped=capped)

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
    points (N, 2, 3): origins + t * directions, NaN where absent (computed on first use).
    """

    __slots__ = ("_directions", "_origins", "_points", "count", "kind", "t")

    def __init__(self, t, count, kind, origins, directions):
        self.t = t
        self.count = count
        self.kind = kind
        self._origins = origins
        self._directions = directions
        self._points = None

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            with np.errstate(invalid="ignore"):
                self._points = (self._origins[:, None, :]
                                + self.t[:, :, None] * self._directions[:, None, :])
        return self._points

    def __len__(self) -> int:
        return len(self.count)

    def __repr__(self) -> str:
        kinds = np.bincount(self.kind, minlength=len(Kind))
        summary = ", ".join(f"{k.name}={kinds[k]}" for k in Kind if kinds[k])
        return f"Hits(N={len(self)}, {summary or 'empty'})"


def _lines(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers of shape (3,) or (N, 3)") from exc
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    return arr


def _range(value, n: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number or an array of N numbers") from exc
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    return arr


def intersect(cone: Cone, origins, directions, t_min=-math.inf, t_max=math.inf) -> Hits:
    """Intersect the lines X(t) = origins + t * directions, t in [t_min, t_max], with a cone.

    origins, directions: shape (3,) or (N, 3) (a (3,) one is shared by all rows); directions of
    any non-zero length. t_min, t_max: scalars or (N,) arrays (segments 0..1, rays 0..inf).
    Rows with a zero, NaN or infinite origin or direction, or a NaN or reversed range, come back
    as Kind.INVALID with count 0; they never raise and never disturb other rows.
    """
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

    t = np.full((n, 2), np.nan)
    count = np.zeros(n, dtype=np.int8)
    kind = np.zeros(n, dtype=np.int8)
    chunks = [slice(s, min(s + _CHUNK, n)) for s in range(0, n, _CHUNK)]

    def run(sl: slice) -> None:
        _solve_chunk(cone, p[sl], d[sl], lo[sl], hi[sl], t[sl], count[sl], kind[sl])

    workers = min(len(chunks), os.cpu_count() or 1)
    if workers > 1:
        # numpy releases the GIL inside its loops, so chunks run truly in parallel.
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(run, chunks))
    else:
        for sl in chunks:
            run(sl)
    return Hits(t, count, kind, p, d)


def _to_frame(frame: np.ndarray, rows: np.ndarray) -> np.ndarray:
    out = frame[:, 0:1] * rows[:, 0]
    out += frame[:, 1:2] * rows[:, 1]
    out += frame[:, 2:3] * rows[:, 2]
    return out


def _solve_chunk(cone: Cone, p, d, t_lo, t_hi, out_t, out_count, out_kind) -> None:
    with np.errstate(all="ignore"):
        _solve(cone, p, d, t_lo, t_hi, out_t, out_count, out_kind)


def _solve(cone, p, d, t_lo, t_hi, out_t, out_count, out_kind) -> None:
    k = cone.slope
    k2 = k * k
    frame = cone._frame
    # Frame coordinates as contiguous rows (3, n). Written out rather than a BLAS product, whose
    # rounding depends on the batch size: a line gets the same answer alone or among millions.
    pf = _to_frame(frame, p)
    df = _to_frame(frame, d)
    vf = _to_frame(frame, cone.vertex[None, :])[:, 0]

    big = np.abs(df).max(axis=0)
    valid = (np.isfinite(pf).all(axis=0) & np.isfinite(df).all(axis=0) & (big > 0.0)
             & (t_lo <= t_hi))  # also False where either bound is NaN
    # Normalise with a pre-scale so that direction lengths far from 1 neither under- nor overflow.
    df /= big
    norm = np.sqrt((df * df).sum(axis=0))
    df /= norm
    length = big * norm
    dx, dy, dz = df

    rel = pf - vf[:, None]
    s0 = -(rel * df).sum(axis=0)
    rel += s0 * df
    rho_d2 = dx * dx + dy * dy
    kdz = k2 * dz
    c2 = kdz * dz - rho_d2
    # Re-base once more, on the extremum of F (the chord's midpoint, the touch point of a
    # tangent): there c1 = 0 and delta = -c0 c2 has no cancellation left. Near the vertex of a
    # needle cone, delta is ~k^2 of c1^2 at the first base, below rounding for k ~ 1e-9. Lines
    # nearly parallel to a generator keep the first base: their extremum is far away.
    x0, y0, z0 = rel
    shift = np.where(np.abs(c2) >= 1e-4 * (kdz * dz + rho_d2),
                     -(kdz * z0 - (dx * x0 + dy * y0)) / c2, 0.0)
    s0 += shift
    rel += shift * df
    x0, y0, z0 = rel

    # Input error model: every coordinate is off by a few ulps of the largest magnitude that went
    # into it (the origin, the vertex, the shifts); direction coordinates by a few ulps of 1.
    e_d = 4.0 * _EPS
    e_p = 4.0 * _EPS * (np.abs(pf).sum(axis=0) + np.abs(vf).sum() + np.abs(s0) + np.abs(shift))

    rho_q2 = x0 * x0 + y0 * y0
    dot_xy = dx * x0 + dy * y0
    c1 = kdz * z0 - dot_xy
    kz0 = k2 * z0
    c0 = kz0 * z0 - rho_q2
    # First-order error bounds: the derivative of each coefficient w.r.t. the coordinates times
    # their errors, plus a few ulps of the magnitudes summed in it (m_i), scaled by _SAFETY.
    m2 = kdz * dz + rho_d2
    m1 = np.abs(kdz * z0) + np.abs(dx * x0) + np.abs(dy * y0)
    m0 = kz0 * z0 + rho_q2
    grad_d = k2 * np.abs(dz) + np.sqrt(rho_d2)
    grad_q = np.abs(kz0) + np.sqrt(rho_q2)
    err2 = _SAFETY * (2.0 * grad_d * e_d + 4.0 * _EPS * m2)
    err1 = _SAFETY * (grad_d * e_p + grad_q * e_d + 4.0 * _EPS * m1)
    err0 = _SAFETY * (2.0 * grad_q * e_p + 4.0 * _EPS * m0)
    # An error in the length of a coordinate (used for heights): the point, the heights' own ulps.
    h_scale = cone.h_min + (cone.height if math.isfinite(cone.height) else 0.0)
    err_len = _SAFETY * (e_p + 4.0 * _EPS * (np.abs(z0) + h_scale))

    zero2 = np.abs(c2) <= err2
    zero1 = np.abs(c1) <= err1
    zero0 = np.abs(c0) <= err0
    disc = c1 * c1 - c0 * c2
    err_disc = (2.0 * np.abs(c1) * err1 + np.abs(c2) * err0 + np.abs(c0) * err2
                + err1 * err1 + err0 * err2
                + _SAFETY * 4.0 * _EPS * (c1 * c1 + np.abs(c0 * c2)))
    valid &= np.isfinite(c0) & np.isfinite(c1) & np.isfinite(c2) & np.isfinite(err_disc)

    generator = zero2 & zero1 & zero0  # case 6
    linear = zero2 & ~zero1  # case 4 (case 5 is zero2 & zero1 & ~zero0: nothing)
    quad = ~zero2
    two = quad & (disc > err_disc)  # case 3
    double = quad & ~two & ((np.abs(disc) <= err_disc) | (c2 > 0.0))  # case 2
    # (c2 > 0 with delta < 0 cannot happen exactly: such a line crosses from nappe to nappe, so
    # it passes the vertex; a negative delta there is rounding, and the vertex root is the answer.)

    def err_f(tau):
        """Error bound of F at the point X(tau) of the surface: the inputs' errors act through
        the gradient of F there, which vanishes at the vertex, so a root near the vertex stays
        on its nappe; the coefficients' own rounding acts through their sizes."""
        grad = 2.0 * np.sqrt(k2 * k2 * (z0 + tau * dz) ** 2 + (x0 + tau * dx) ** 2
                             + (y0 + tau * dy) ** 2)
        return _SAFETY * (grad * (e_p + np.abs(tau) * e_d)
                          + 4.0 * _EPS * (m0 + 2.0 * np.abs(tau) * m1 + tau * tau * m2))

    sq = np.sqrt(np.where(two, disc, 0.0))
    qq = -(c1 + np.copysign(sq, c1))
    ra, rb = qq / c2, c0 / qq
    r1, r2 = np.minimum(ra, rb), np.maximum(ra, rb)
    r_dbl = -c1 / c2
    r_lin = -c0 / (2.0 * c1)
    e_r1 = err_f(r1) / (2.0 * sq)
    e_r2 = err_f(r2) / (2.0 * sq)
    e_dbl = (err1 + np.abs(r_dbl) * err2) / np.abs(c2)
    e_lin = err_f(r_lin) / (2.0 * np.abs(c1))

    def height_ok(tau, e_tau):
        """Whether h(tau) is in [h_min, height], within the error of h and of tau itself."""
        h = z0 + tau * dz
        tol = err_len + _SAFETY * np.abs(tau) * e_d + np.abs(dz) * e_tau
        return (h >= cone.h_min - tol) & (h <= cone.height + tol)

    # In range of the line's own t, with the root's error; t-range converted to tau (a length).
    tau_lo = t_lo * length - s0
    tau_hi = t_hi * length - s0

    def in_range(tau, e_tau):
        return (tau >= tau_lo - e_tau) & (tau <= tau_hi + e_tau)

    # The generator's vertex root and its half-line on the upper nappe (case 6).
    tau_v = -z0 / dz
    e_v = err_len / np.abs(dz)
    up = dz > 0.0

    # Slab h_min <= h <= height as an interval of tau (with errors), and whether the line lies in
    # a cap plane. "Perpendicular" is judged over the widest cap: the line is in a plane when its
    # height changes by less than the height tolerance across that disk.
    inf = np.inf
    has_top = math.isfinite(cone.height)
    has_bottom = cone.h_min > 0.0
    n = len(z0)
    if has_top or has_bottom:
        cap_h = cone.height if has_top else cone.h_min
        diameter = 2.0 * k * cap_h
        perp = np.abs(dz) * diameter <= err_len + _SAFETY * e_d * diameter
        inside = (z0 >= cone.h_min - err_len) & (z0 <= cone.height + err_len)
        cap_plane = perp & (((np.abs(z0 - cone.height) <= err_len) if has_top else False)
                            | ((np.abs(z0 - cone.h_min) <= err_len) if has_bottom else False))
        sa = (cone.h_min - z0) / dz if has_bottom else np.where(up, -inf, inf)
        sb = (cone.height - z0) / dz if has_top else np.where(up, inf, -inf)
        e_sa = (err_len + _SAFETY * np.abs(sa) * e_d) / np.abs(dz) if has_bottom else 0.0
        e_sb = (err_len + _SAFETY * np.abs(sb) * e_d) / np.abs(dz) if has_top else 0.0
        s_lo = np.where(perp, np.where(inside, -inf, inf), np.where(up, sa, sb))
        s_hi = np.where(perp, np.where(inside, inf, -inf), np.where(up, sb, sa))
        es_lo = np.where(perp, 0.0, np.where(up, e_sa, e_sb))
        es_hi = np.where(perp, 0.0, np.where(up, e_sb, e_sa))
    else:
        s_lo = np.full(n, -inf)
        s_hi = np.full(n, inf)
        es_lo = es_hi = 0.0
        cap_plane = np.zeros(n, dtype=bool)

    kind = np.zeros(n, dtype=np.int8)
    res0 = np.full(n, np.nan)
    res1 = np.full(n, np.nan)

    if cone.capped or not (has_top or has_bottom):
        # J: the infinite solid's interval [c_lo, c_hi] (NaN where empty), then the slab.
        neg2 = c2 < 0.0
        half_lo = np.where(up, 0.0, -inf)  # adding these turns a root into its half-line
        half_hi = np.where(up, inf, 0.0)
        lin_up = c1 * dz > 0.0  # the F >= 0 side of a case-4 root runs up the upper nappe
        lin_lo = np.where(c1 > 0.0, r_lin, -inf)
        lin_hi = np.where(c1 > 0.0, inf, r_lin)
        upper_chord = z0 + r_dbl * dz > 0.0  # case 3, c2 < 0: midpoint of the chord
        touch = z0 + r_dbl * dz >= -(err_len + _SAFETY * np.abs(r_dbl) * e_d
                                     + np.abs(dz) * e_dbl)
        c_lo = np.select(
            [generator, linear & lin_up, two & neg2 & upper_chord, two & ~neg2,
             double & neg2 & touch, double & ~neg2],
            [tau_v + half_lo, lin_lo, r1, np.where(up, r2, -inf), r_dbl, r_dbl + half_lo],
            np.nan)
        c_hi = np.select(
            [generator, linear & lin_up, two & neg2 & upper_chord, two & ~neg2,
             double & neg2 & touch, double & ~neg2],
            [tau_v + half_hi, lin_hi, r2, np.where(up, inf, r1), r_dbl, r_dbl + half_hi],
            np.nan)
        ec_lo = np.select([generator, linear, two & neg2, two], [e_v, e_lin, e_r1, e_r2],
                          e_dbl)
        ec_hi = np.select([generator, linear, two & neg2, two], [e_v, e_lin, e_r2, e_r1],
                          e_dbl)
        slab_lo = s_lo > c_lo
        j_lo = np.where(slab_lo, s_lo, c_lo)
        e_lo = np.where(slab_lo, es_lo, ec_lo)
        slab_hi = s_hi < c_hi
        j_hi = np.where(slab_hi, s_hi, c_hi)
        e_hi = np.where(slab_hi, es_hi, ec_hi)
        e_j = e_lo + e_hi

        solid = ~np.isnan(c_lo) & (j_hi >= j_lo - e_j)
        point = solid & ((double & neg2) | (j_hi - j_lo <= e_j))
        on_surface = solid & ~point & (generator | cap_plane)
        crossing = solid & ~point & ~on_surface

        mid = 0.5 * (j_lo + j_hi)
        touch_hit = point & in_range(mid, e_j)
        kind[touch_hit] = Kind.TANGENT
        res0[touch_hit] = mid[touch_hit]

        a = np.maximum(j_lo, tau_lo)
        b = np.minimum(j_hi, tau_hi)
        seg_hit = on_surface & (b >= a - e_j)
        seg_point = seg_hit & (b - a <= e_j)
        kind[seg_hit] = np.where(seg_point[seg_hit], Kind.CROSSING, Kind.SEGMENT)
        res0[seg_hit] = a[seg_hit]
        res1[seg_hit & ~seg_point] = b[seg_hit & ~seg_point]

        hit_lo = crossing & np.isfinite(j_lo) & in_range(j_lo, e_lo)
        hit_hi = crossing & np.isfinite(j_hi) & in_range(j_hi, e_hi)
        first = np.where(hit_lo, j_lo, j_hi)
        any_hit = hit_lo | hit_hi
        kind[any_hit] = Kind.CROSSING
        res0[any_hit] = first[any_hit]
        both = hit_lo & hit_hi
        res1[both] = j_hi[both]
    else:
        # Open finite cone: roots on the lateral surface with their height in range.
        a = np.maximum(tau_v + np.where(up, 0.0, -inf), s_lo)  # case 6: generator & slab
        b = np.minimum(tau_v + np.where(up, inf, 0.0), s_hi)
        a = np.maximum(a, tau_lo)
        b = np.minimum(b, tau_hi)
        seg_hit = generator & (b >= a - e_v)
        seg_point = seg_hit & (b - a <= e_v)
        kind[seg_hit] = np.where(seg_point[seg_hit], Kind.CROSSING, Kind.SEGMENT)
        res0[seg_hit] = a[seg_hit]
        res1[seg_hit & ~seg_point] = b[seg_hit & ~seg_point]

        lin_hit = linear & height_ok(r_lin, e_lin) & in_range(r_lin, e_lin)
        kind[lin_hit] = Kind.CROSSING
        res0[lin_hit] = r_lin[lin_hit]

        dbl_hit = double & height_ok(r_dbl, e_dbl) & in_range(r_dbl, e_dbl)
        kind[dbl_hit] = np.where(c2[dbl_hit] < 0.0, Kind.TANGENT, Kind.CROSSING)
        res0[dbl_hit] = r_dbl[dbl_hit]

        hit1 = two & height_ok(r1, e_r1) & in_range(r1, e_r1)
        hit2 = two & height_ok(r2, e_r2) & in_range(r2, e_r2)
        any_hit = hit1 | hit2
        kind[any_hit] = Kind.CROSSING
        res0[any_hit] = np.where(hit1, r1, r2)[any_hit]
        both = hit1 & hit2
        res1[both] = r2[both]

    count = (~np.isnan(res0)).astype(np.int8) + (~np.isnan(res1)).astype(np.int8)
    # Back to the caller's parameter; hits found within their error of a range end are put on it.
    t0 = np.clip((s0 + res0) / length, t_lo, t_hi)
    t1 = np.clip((s0 + res1) / length, t_lo, t_hi)
    kind[~valid] = Kind.INVALID
    count[~valid] = 0
    t0[~valid] = np.nan
    t1[~valid] = np.nan
    out_t[:, 0] = t0
    out_t[:, 1] = t1
    out_count[:] = count
    out_kind[:] = kind

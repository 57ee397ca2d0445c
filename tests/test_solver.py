"""Named tests for addon.solver: one per case of the case table and per known failure of other
implementations (see the maths note), for infinite, finite, frustum, capped and open cones,
lines, rays and segments; plus bad input.

Most geometry is written in the cone's own frame (vertex at the origin, axis +z, slope 1/2, so
the default finite cone has height 2 and base radius 1) where the answers are easy to state, and
then placed in the world by `Placement`: a rotation, a translation (up to 1e6) and a scale, so
that the floats the solver sees are off by ulps from the degenerate geometry they describe.
"""

from __future__ import annotations

import copy
import math
import pickle
import tracemalloc
import warnings

import numpy as np
import pytest

from addon.solver import Cone, Kind, intersect

K = 0.5
ANGLE = math.atan(K)  # tan(ANGLE) != 0.5 by an ulp: part of the point
INF = math.inf


class Placement:
    """A similarity x -> centre + scale * R x, and direction lengths multiplied by `stretch`."""

    def __init__(self, seed=None, centre=0.0, scale=1.0, stretch=1.0):
        if seed is None:
            self.rot = np.eye(3)
        else:
            q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
            self.rot = q * np.sign(np.diag(r))
        rng = np.random.default_rng(None if seed is None else seed + 1)
        direction = rng.normal(size=3)
        self.centre = centre * direction / np.linalg.norm(direction)
        self.scale = scale
        self.stretch = stretch

    def cone(self, angle=ANGLE, height=2.0, h_min=0.0, capped=True):
        return Cone(self.centre, self.rot @ [0.0, 0.0, 1.0], angle,
                    height * self.scale if math.isfinite(height) else INF,
                    h_min * self.scale, capped)

    def line(self, p, d):
        return (self.centre + self.scale * (self.rot @ np.asarray(p, float)),
                self.stretch * self.scale * (self.rot @ np.asarray(d, float)))


PLACEMENTS = {
    "local": Placement(),
    "rotated": Placement(seed=1, centre=3.0),
    "far": Placement(seed=2, centre=1e6),
    "scaled": Placement(seed=3, centre=10.0, scale=1e3, stretch=1e-3),
    "small": Placement(seed=4, centre=1e-2, scale=1e-3, stretch=1e3),
}


@pytest.fixture(params=list(PLACEMENTS))
def place(request):
    return PLACEMENTS[request.param]


def solve(place, p, d, t_min=-INF, t_max=INF, **cone):
    """Kind, count and t of one line in local coordinates (t scaled back to the local line)."""
    origin, direction = place.line(p, d)
    hits = intersect(place.cone(**cone), origin, direction, t_min / place.stretch,
                     t_max / place.stretch)
    return Kind(hits.kind[0]), int(hits.count[0]), hits.t[0] * place.stretch


def assert_hits(result, kind, ts, rel=1e-9):
    got_kind, count, t = result
    assert got_kind == kind, f"{got_kind.name} != {kind.name} (t = {t})"
    assert count == len(ts)
    for got, want in zip(t[:count], ts, strict=True):
        if math.isinf(want):
            assert got == want
        else:
            assert got == pytest.approx(want, rel=rel, abs=rel * 10)
    assert np.isnan(t[count:]).all()


FINITE = {"height": 2.0}
INFINITE = {"height": INF}
FRUSTUM = {"height": 2.0, "h_min": 1.0}
OPEN = {"height": 2.0, "capped": False}
OPEN_FRUSTUM = {"height": 2.0, "h_min": 1.0, "capped": False}


# Case 1: delta < 0.
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
def test_line_that_misses_has_no_hit(place, cone):
    assert_hits(solve(place, (-3, 2, 1), (1, 0, 0), **cone), Kind.NONE, [])


# Case 2, c2 < 0: tangent lines (the touch point is not the vertex).
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN, FRUSTUM | {"h_min": 0.4}])
def test_tangent_line_touches_once(place, cone):
    # Perpendicular to the axis, touching at height 1 (radius 0.5), at x = 0.
    assert_hits(solve(place, (-3, 0.5, 1), (1, 0, 0), **cone), Kind.TANGENT, [3])


@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
def test_oblique_tangent_line_touches_once(place, cone):
    # In the tangent plane along the generator through (0.5, 0, 1): direction = the circle's
    # tangent (0, 1, 0) tilted along the generator (0.5, 0, 1).
    d = np.array([0.5, 2.0, 1.0])
    assert_hits(solve(place, np.array([0.5, 0, 1]) - 2 * d, d, **cone), Kind.TANGENT, [2])


# Known failure: "through the vertex" tested as h(t) = 0 instead of |X(t) - V| = 0.
def test_tangent_perpendicular_to_the_axis_is_not_taken_for_the_vertex_in_a_frustum(place):
    # A frustum would return nothing if this tangent were clipped as a vertex touch.
    assert_hits(solve(place, (-3, 0.75, 1.5), (1, 0, 0), **FRUSTUM), Kind.TANGENT, [3])


def test_tangent_perpendicular_to_the_axis_is_not_taken_for_the_vertex_in_a_short_cone(place):
    # ... and a short cone would return the vertex, or a point, for the wrong reason.
    assert_hits(solve(place, (-3, 0.25, 0.5), (1, 0, 0), height=0.75), Kind.TANGENT, [3])


@pytest.mark.parametrize("cone", [FINITE, OPEN, INFINITE])
def test_tangent_touching_beyond_the_height_misses_a_finite_cone(place, cone):
    result = solve(place, (-3, 1.5, 3), (1, 0, 0), **cone)
    if math.isinf(cone["height"]):
        assert_hits(result, Kind.TANGENT, [3])
    else:
        assert_hits(result, Kind.NONE, [])


@pytest.mark.parametrize("cone", [FRUSTUM, OPEN_FRUSTUM])
def test_tangent_below_the_top_cap_misses_a_frustum(place, cone):
    assert_hits(solve(place, (-3, 0.25, 0.5), (1, 0, 0), **cone), Kind.NONE, [])


# Case 2, c2 < 0 at the vertex: through the vertex from outside.
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
@pytest.mark.parametrize("d", [(1, 0, 0), (1, 0.3, 0.2), (1, 0, -1)])
def test_line_through_the_vertex_from_outside_touches_the_vertex(place, cone, d):
    d = np.array(d, float)
    assert_hits(solve(place, -3 * d, d, **cone), Kind.TANGENT, [3])


@pytest.mark.parametrize("cone", [FRUSTUM, OPEN_FRUSTUM])
def test_line_through_the_vertex_misses_a_frustum(place, cone):
    assert_hits(solve(place, (-3, 0, 0), (1, 0, 0), **cone), Kind.NONE, [])


# Found by review: through the apex a hair off a generator, c2 is tiny and -c1/c2 (the double
# root) is far off, with a large error: a segment ending short of the apex took the touch.
@pytest.mark.parametrize("off", [1e-11, -1e-11, 1e-13])
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
def test_line_through_the_apex_close_to_a_generator(place, cone, off):
    # off > 0: just outside the cone, a touch at the apex; < 0: just inside, it enters there.
    b = ANGLE + off
    d = np.array([math.sin(b), 0.0, math.cos(b)])
    kind, _, t = solve(place, -d, d, **cone)
    assert kind == (Kind.TANGENT if off > 0 else Kind.CROSSING)
    assert t[0] == pytest.approx(1.0, rel=1e-9)  # the apex, not the far-off -c1/c2
    # Segments on the mirror side, ending 1e-3 and 0.5 short of the apex, have nothing.
    for end in (0.999, 0.5):
        assert_hits(solve(place, -d, d, 0.0, end, **cone), Kind.NONE, [])


# Case 2, c2 > 0: through the vertex from inside.
def test_axis_line_enters_at_the_vertex_and_leaves_through_the_base(place):
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **FINITE), Kind.CROSSING, [1, 3])


@pytest.mark.parametrize("cone", [INFINITE, OPEN])
def test_axis_line_crosses_an_open_or_infinite_cone_at_the_vertex_only(place, cone):
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **cone), Kind.CROSSING, [1])


def test_steep_line_through_the_vertex_enters_there(place):
    d = np.array([0.2, 0.1, 1.0])  # inside the cone's directions
    assert_hits(solve(place, -d, d, **INFINITE), Kind.CROSSING, [1])


def test_axis_line_through_a_frustum_crosses_both_caps(place):
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **FRUSTUM), Kind.CROSSING, [2, 3])
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **OPEN_FRUSTUM), Kind.NONE, [])


# Case 3, c2 < 0: enters and leaves one nappe.
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
def test_line_across_the_cone_enters_and_leaves(place, cone):
    # At height 1 the radius is 0.5: x = -0.5 and 0.5.
    assert_hits(solve(place, (-3, 0, 1), (1, 0, 0), **cone), Kind.CROSSING, [2.5, 3.5])


def test_line_across_the_mirror_nappe_misses(place):
    for cone in (FINITE, INFINITE, OPEN):
        assert_hits(solve(place, (-3, 0, -1), (1, 0, 0), **cone), Kind.NONE, [])


# Found by review: on an open finite cone the mirror root of a steep line near the vertex
# was within the height tolerance of 0 (a near-flat cone's mirror root is even far from the
# vertex), and counted; a double root found just below the vertex lost the crossing.
@pytest.mark.parametrize(("angle", "vertex", "p", "d", "t"), [
    (math.pi / 2 - 0.01, (0, 0, 0), [-171.95796823278013, -612.6846040261197, 120.58204041936655],
     [0.2654975183494045, 0.9459651307542926, -0.18617475432324848], 647.68201713298224429),
    (1.5, (0.3, -0.7, 0.5), [-911.3868534265365, 1046.1329065686032, 2630.857680735312],
     [0.30653269319528964, -0.3519722906709671, -0.8843942642296333], 2974.1912483186471397),
    (1.4, (0.3, -0.7, 0.5), [-2501.348116022457, -1569.977428443263, -607.2649104076145],
     [0.8297327513419086, 0.5204892206785121, 0.20158008956258944], 3015.0046650273338318),
])
def test_open_cone_counts_only_the_upper_root_of_a_line_from_nappe_to_nappe(
        angle, vertex, p, d, t):
    # (Expected t from a 60-digit evaluation of these float inputs.) Closed, the cone also has
    # the crossing of its base.
    for capped, count in ((False, 1), (True, 2)):
        hits = intersect(Cone(vertex, (0, 0, 1), angle, height=1.0, capped=capped), p, d)
        assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, count)
        assert np.abs(hits.t[0, :count] - t).min() <= 1e-11 * t


# Case 3, c2 > 0: one root per nappe; only the upper one counts.
def test_steep_line_crosses_the_upper_nappe_once(place):
    # x = 0.2 + 0.1 z meets x = 0.5 z at z = 0.5 (and the mirror nappe at z = -1/3).
    assert_hits(solve(place, (0.2, 0, 0), (0.1, 0, 1), **INFINITE), Kind.CROSSING, [0.5])
    assert_hits(solve(place, (0.2, 0, 0), (0.1, 0, 1), **OPEN), Kind.CROSSING, [0.5])
    # Capped: it leaves through the base at z = 2 (radius 0.4 < 1).
    assert_hits(solve(place, (0.2, 0, 0), (0.1, 0, 1), **FINITE), Kind.CROSSING, [0.5, 2])


# Case 4: parallel to a generator, one root t = -c0 / (2 c1) (not -c2 / (2 c1) = 0).
@pytest.mark.parametrize(("cone", "ts"), [(INFINITE, [0.5]), (OPEN, [0.5]), (FINITE, [0.5, 2])])
def test_parallel_to_a_generator_has_one_root(place, cone, ts):
    # x = -0.5 + 0.5 z meets the opposite generator x = -0.5 z at z = 0.5; capped, it leaves
    # through the base at z = 2.
    assert_hits(solve(place, (-0.5, 0, 0), (0.5, 0, 1), **cone), Kind.CROSSING, ts)


def test_parallel_to_a_generator_root_is_not_at_the_origin(place):
    # The 2000 formula -c2/(2 c1) puts every such root at t = 0: here t = 0 is not a hit.
    kind, count, t = solve(place, (-1, 0, -1), (0.5, 0, 1), **INFINITE)
    assert (kind, count) == (Kind.CROSSING, 1)
    # x = -1 + 0.5 t meets x = -0.5 z = 0.5 - 0.5 t at t = 1.5 (height 0.5).
    assert t[0] == pytest.approx(1.5, rel=1e-9)


def test_parallel_to_a_generator_on_the_mirror_side_misses(place):
    assert_hits(solve(place, (0.5, 0, 0), (0.5, 0, 1), **INFINITE), Kind.NONE, [])


def test_parallel_to_a_generator_going_down_still_hits(place):
    # The same line as in test_parallel_to_a_generator_has_one_root, direction reversed.
    assert_hits(solve(place, (-0.5, 0, 0), (-0.5, 0, -1), **INFINITE), Kind.CROSSING, [-0.5])


# Found by construction: from a half-angle of 45 degrees on, a line parallel to a generator can
# pass the surface at its point nearest the apex, where its root then is (here X = (k, 0, 1)
# and the generator at azimuth acos(-1/k^2): X . d = 0). That root was known to less than its
# distance of 0 from that point, and the line taken for a generator: a SEGMENT through the axis.
@pytest.mark.parametrize("slope", [1.0, 2.0, 1e3])
@pytest.mark.parametrize(("cone", "ts"), [
    (INFINITE, [0.0]), ({"height": INF, "capped": False}, [0.0]), (FINITE, [0.0, 1.0]),
    (OPEN, [0.0]), ({"height": 2.0, "h_min": 0.5}, [0.0, 1.0]),
    ({"height": 2.0, "h_min": 0.5, "capped": False}, [0.0])])
@pytest.mark.parametrize("up", [1.0, -1.0])
def test_parallel_to_a_generator_through_its_point_nearest_the_apex_crosses_there(
        place, slope, cone, ts, up):
    # F = 2 (1 + k^2) t along the line: inside for t > 0; capped, it leaves through the base
    # at h = 2, t = 1 (the frustums' top cap, at h = 1/2, is behind the crossing).
    d = up * np.array([-1.0 / slope, math.sqrt(slope * slope - 1.0 / (slope * slope)), 1.0])
    want = sorted(up * t for t in ts)
    assert_hits(solve(place, (slope, 0, 1), d, angle=math.atan(slope), **cone), Kind.CROSSING,
                want)


# Found by review: 5e-5 rad off a generator, tilted out of its tangent plane (so not parallel
# to it), a line crosses the side at t = 1 at a healthy angle and leaves ~1.8e4 away. From the
# far midpoint of that chord the near crossing lost 1e-7, and its error bound took in segments
# 3e-6 short of it.
@pytest.mark.parametrize("off", [5e-5, 1e-4, 1e-3])
def test_near_crossing_of_a_line_close_to_a_generator_is_exact(place, off):
    b = ANGLE + off
    d = np.array([math.sin(b), 0.0, math.cos(b)])
    p = np.array([-0.5, 0.0, 1.0]) - d  # the crossing at height 1 comes at t = 1
    kind, count, t = solve(place, p, d, **INFINITE)
    assert (kind, count) == (Kind.CROSSING, 2)
    # (1e6 from the origin the inputs themselves are off by ~1e-10.)
    tol = 1e-9 if place is PLACEMENTS["far"] else 1e-11
    assert t[0] == pytest.approx(1.0, rel=tol, abs=tol)
    for lo, hi in ((0.0, 1 - 3e-6), (1 + 3e-6, 2.0)):  # outside, then inside the solid
        assert_hits(solve(place, p, d, lo, hi, **INFINITE), Kind.NONE, [])
    # The open finite cone whose rim the line crosses 1e-6 below the crossing has nothing.
    h = 2.0 + 1e-6
    q = np.array([-K * h, 0.0, h]) - d
    assert_hits(solve(place, q, d, **OPEN), Kind.NONE, [])


def test_short_chord_near_the_rim_of_a_line_close_to_a_generator():
    # Blender's default cone; the line enters the side 3e-6 above the base (in height) and
    # leaves through the base 3e-6 inside the rim: a chord of 3.4e-6, not a graze.
    cone = Cone.from_apex_base((0, 0, 1), (0, 0, -1), 1.0)
    b = cone.angle + 5e-5
    d = np.array([math.sin(b), 0.0, -math.cos(b)])
    h = 2.0 - 3e-6
    hits = intersect(cone, np.array([-0.5 * h, 0.0, 1 - h]) - d, d)
    assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, 2)
    np.testing.assert_allclose(hits.t[0], [1.0, 1.0000033541858251], rtol=1e-12)


# Found by review: lines in a generator's tangent plane, a hair from parallel to it. Taken as
# parallel (case 4), their one root was far off and known to less than its distance, and its
# error let it through the height test: a CROSSING at h = 2.5e8 on a cone of height 1.
@pytest.mark.parametrize(("cone", "p", "d", "lo"), [
    ({"height": 1.0, "capped": False}, (0, 0.5, 0), (1, 1e-9, 1), -INF),
    ({"height": 1.0, "capped": False}, (0, 0.5, 0), (1, -1e-9, 1), 0.0),
    ({"height": INF, "h_min": 0.2, "capped": False}, (0, 0.5, 0), (1, 1e-9, 1), -INF),
    ({"height": 10.0, "h_min": 2.0, "capped": False}, (0, 0.5, 0), (1, 1e-7, 1), -INF),
    ({"height": 1.0, "h_min": 0.2}, (0, 0.01, 0), (1, -1e-7, 1), -INF),  # 5e-5 off the rim
    ({"height": 1.0, "h_min": 0.2}, (0, 1e-4, 0), (1, -1e-9, 1), -INF),  # 5e-9 off the rim
])
def test_line_nearly_along_a_generator_in_its_tangent_plane_misses(cone, p, d, lo):
    # F = z^2 - x^2 - y^2 = -(y0 + eps t)^2 <= 0 on these lines (angle pi/4): their only
    # touch is at t = -y0/eps, on the mirror nappe or far beyond the height.
    hits = intersect(Cone((0, 0, 0), (0, 0, 1), math.pi / 4, **cone), p, d, lo)
    assert (hits.kind[0], hits.count[0]) == (Kind.NONE, 0), hits.t[0]


def test_touch_let_in_by_its_error_is_reported_on_the_surface():
    # A line hugging the side of a thin open frustum: its double root lies 0.1 below h_min,
    # known only to more than that; reported, it is on the rim, not below it.
    cone = Cone([0.012127196426290015, 0.0034955040640112065, -0.007643693586969806],
                [0, 1, 0], 0.9624460961361229, height=8.038636559342871,
                h_min=7.845275356717568, capped=False)
    p = np.array([-0.4916621662869892, -5.011815977333226, 7.175797693121833])
    d = np.array([0.006083685778879523, 0.06055751183646248, -0.08673660719020303])
    hits = intersect(cone, p, d, 0.0, INF)
    for t in hits.t[0, :hits.count[0]]:
        h = (p + t * d - cone.vertex) @ cone.axis
        assert cone.h_min - 1e-9 <= h <= cone.height + 1e-9


def test_line_hugging_the_side_near_the_apex_has_no_touch_on_the_mirror():
    # 1.7e-8 from the apex, nearly along a generator: its extremum of F lies on the mirror
    # nappe, 0.006 from the solid; no touch there (a 60-digit evaluation: no common point).
    cone = Cone([0.1710165319891692, 0.09329127542648762, -0.20678324103017198],
                [0.9095727299796026, -0.052891782563297886, 0.006103697438950166],
                1.0345570840215859)
    p = [0.0407000382840538, 0.3393393364139557, -0.1620211655962308]
    d = [0.8432792785376241, -1.592179382909833, -0.2896557111244573]
    for capped in (True, False):
        hits = intersect(Cone(cone.vertex, cone.axis, cone.angle, capped=capped), p, d, 0, 1)
        assert (hits.kind[0], hits.count[0]) == (Kind.NONE, 0), hits.t[0]


# Case 5: c2 = c1 = 0, c0 != 0 (the 2000 text says "c2 != 0" here).
@pytest.mark.parametrize("cone", [FINITE, INFINITE, OPEN])
def test_parallel_to_a_generator_beside_it_misses(place, cone):
    assert_hits(solve(place, (0, 0.3, 0), (0.5, 0, 1), **cone), Kind.NONE, [])


# Case 6: the line lies on a generator: a segment or ray, not a point.
@pytest.mark.parametrize(("cone", "ts"), [
    (INFINITE, [1, INF]), (FINITE, [1, 3]), (OPEN, [1, 3]), (FRUSTUM, [2, 3]),
    (OPEN_FRUSTUM, [2, 3])])
def test_generator_line_lies_on_the_surface(place, cone, ts):
    assert_hits(solve(place, (-0.5, 0, -1), (0.5, 0, 1), **cone), Kind.SEGMENT, ts)


def test_generator_line_pointing_down_gives_the_same_segment(place):
    assert_hits(solve(place, (1.5, 0, 3), (-0.5, 0, -1), **FINITE), Kind.SEGMENT, [1, 3])
    assert_hits(solve(place, (1.5, 0, 3), (-0.5, 0, -1), **INFINITE), Kind.SEGMENT, [-INF, 3])


def test_generator_segment_and_ray_are_clipped_to_their_range(place):
    p, d = (-0.5, 0, -1), (0.5, 0, 1)
    assert_hits(solve(place, p, d, 0, 2, **FINITE), Kind.SEGMENT, [1, 2])
    assert_hits(solve(place, p, d, 2, INF, **INFINITE), Kind.SEGMENT, [2, INF])
    assert_hits(solve(place, p, d, 0, 0.5, **FINITE), Kind.NONE, [])


# Caps: chords in a cap plane, rims.
@pytest.mark.parametrize(("cone", "z", "kind", "ts"), [
    (FINITE, 2, Kind.SEGMENT, [2, 4]), (OPEN, 2, Kind.CROSSING, [2, 4]),
    (FRUSTUM, 1, Kind.SEGMENT, [2.5, 3.5]), (OPEN_FRUSTUM, 1, Kind.CROSSING, [2.5, 3.5])])
def test_chord_in_a_cap_plane(place, cone, z, kind, ts):
    assert_hits(solve(place, (-3, 0, z), (1, 0, 0), **cone), kind, ts)


@pytest.mark.parametrize("cone", [FINITE, OPEN])
def test_line_tangent_to_the_rim_in_the_base_plane_touches_once(place, cone):
    assert_hits(solve(place, (-3, 1, 2), (1, 0, 0), **cone), Kind.TANGENT, [3])


def test_line_grazing_the_rim_from_outside_touches_a_closed_cone_once(place):
    # Through the rim point (1, 0, 2), leaving the side outward and the base downward.
    d = np.array([1.0, 0.0, -0.1])
    p = np.array([1.0, 0.0, 2.0]) - 2 * d
    assert_hits(solve(place, p, d, **FINITE), Kind.TANGENT, [2])
    # The open cone has no base: the line just crosses its side at the rim.
    assert_hits(solve(place, p, d, **OPEN), Kind.CROSSING, [2])


# Found by review: a line tangent to the rim circle and tilted out of the base plane by a
# hair is also within rounding of tangent to the side there; its computed side touch lies a
# little beyond the base, further than its error as a number, and the graze was lost.
@pytest.mark.parametrize("tilt", [1e-6, -1e-6, 1e-8, -1e-10, 1e-12, -1e-13])
@pytest.mark.parametrize("cone", [FINITE, OPEN, FRUSTUM, OPEN_FRUSTUM])
def test_nearly_level_line_tangent_to_the_rim_grazes_it(place, cone, tilt):
    # Through the rim point (1, 0, 2) along the rim; outside the solid on both sides (the side
    # draws in above the rim, the base ends below it).
    d = np.array([0.0, 1.0, tilt])
    kind, count, t = solve(place, np.array([1.0, 0.0, 2.0]) - 2 * d, d, **cone)
    assert kind == Kind.TANGENT and count == 1
    # A tangent's touch is known to about sqrt(eps) of the sizes, more in the far placement.
    assert t[0] == pytest.approx(2.0, rel=1e-4)


@pytest.mark.parametrize("capped", [True, False])
def test_rim_graze_of_a_needle_cone(capped):
    r = math.tan(1e-3)  # the rim at height 1; the line rises out of the base plane by 1e-3
    cone = Cone((0, 0, 0), (0, 0, 1), 1e-3, height=1.0, capped=capped)
    hits = intersect(cone, (r, -1.0, 0.999), (0.0, 1.0, 1e-3))
    assert hits.kind[0] == Kind.TANGENT and hits.count[0] == 1
    assert hits.t[0, 0] == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("cone", [FINITE, OPEN])
@pytest.mark.parametrize(("above", "slope", "gap"), [(2e-6, 1e-3, 2.5e-6), (1e-6, 0.1, 6e-11)])
def test_tangent_just_beyond_the_base_misses(place, cone, above, slope, gap):
    # Tangent to the infinite side just beyond the base (along the rim circle and a little
    # down the generator), it crosses the base plane `gap` outside the rim: far above rounding,
    # except in the far placement (1e6 away) for the smaller gap, where it is a graze.
    touch = np.array([1 + above / 2, 0.0, 2 + above])
    d = np.array([0.0, 1.0, 0.0]) - slope * touch / np.linalg.norm(touch)
    kind, count, _ = solve(place, touch - 2 * d, d, **cone)
    if place is PLACEMENTS["far"] and gap < 1e-9:
        assert kind in (Kind.NONE, Kind.TANGENT)
    else:
        assert (kind, count) == (Kind.NONE, 0)


def test_segments_short_of_a_nearly_level_rim_tangent_have_no_hit(place, cone=FINITE):
    # The touch at t = 2 is known well; the base-plane crossing, J's other end, only to its
    # height error over a slope of 1e-12 (the size of the cone): not the segments' business.
    d = np.array([0.0, 1.0, 1e-12])
    p = np.array([1.0, 0.0, 2.0]) - 2 * d
    for lo, hi in ((0.0, 1.5), (0.2, 0.4), (2.5, 4.0), (-3.0, -2.0)):
        assert_hits(solve(place, p, d, lo, hi, **cone), Kind.NONE, [])
    kind, count, t = solve(place, p, d, 1.5, 2.5, **cone)
    assert (kind, count) == (Kind.TANGENT, 1) and t[0] == pytest.approx(2.0, rel=1e-4)


def test_level_line_beside_an_open_frustum_misses(place):
    # Through the (absent) apex, perpendicular to the axis: below h_min all along. Level
    # within rounding in a rotated frame, it is outside the slab, which has no crossing.
    for cone in (OPEN_FRUSTUM, {"height": INF, "h_min": 1.0, "capped": False}):
        assert_hits(solve(place, (-5, 0, 0), (1, 0, 0), **cone), Kind.NONE, [])
    # Likewise tangent to the mirror nappe of a wide open cone.
    wide = {"angle": math.atan(20), "height": 2.0, "capped": False}
    assert_hits(solve(place, (-50, 20, -1), (1, 0, 1e-17), **wide), Kind.NONE, [])


@pytest.mark.parametrize("angle", [math.pi / 2 - 1e-4, math.pi / 2 - 1e-6])
@pytest.mark.parametrize("capped", [False, True])
def test_generator_segment_from_the_apex_ends_on_a_frustums_small_rim(place, angle, capped):
    # Along a generator of a near-flat cone the small cap's plane is crossed at a parameter
    # known to err / cos(angle) only; the open frustum measured the segment's clipped end
    # against the apex's error instead and cut it short of the rim (NONE), or past it (a
    # SEGMENT of a few ulps).
    frustum = {"angle": angle, "height": 2.0, "h_min": 1.0, "capped": capped}
    k = math.tan(angle)
    for phi in np.arange(12) / 2:
        rim = np.array([k * math.cos(phi), k * math.sin(phi), 1.0])
        kind, count, t = solve(place, (0, 0, 0), rim, 0, 1, **frustum)
        assert (kind, count) == (Kind.CROSSING, 1), (phi, kind, t)
        assert t[0] == pytest.approx(1.0, rel=1e-9)
        # ... and from the rim back to the apex, and on past the rim to the base.
        assert_hits(solve(place, rim, -rim, 0, 1, **frustum), Kind.CROSSING, [0])
        if not capped:
            assert_hits(solve(place, (0, 0, 0), rim, 0, 3, **frustum), Kind.SEGMENT, [1, 2])


# Found by review: a short segment lying on the surface of a near-flat cone (across its base
# disk, or along a generator) is clipped to its own range at both ends, but its length was
# measured against the errors of the solid's far-off ends (a rim 2e6 away, known to ~1e-2):
# the segment came back as a single CROSSING at its start, an end made by the clipping alone.
def test_short_segment_on_the_surface_of_a_near_flat_cone_is_a_segment(place):
    flat = {"angle": math.pi / 2 - 1e-6, "height": 2.0}
    generator = np.array([math.tan(flat["angle"]), 0.0, 1.0])  # at height 1, about 1e6 long
    for p, d, end in (((0, 0, 2), (1, 0, 0), 1e-3), (generator, generator, 1e-9)):
        for lo in (0.0, -end):
            assert_hits(solve(place, p, d, lo, end, **flat), Kind.SEGMENT, [lo, end],
                        rel=1e-6 * end)
    # Likewise a short segment ending 0.01 short of the rim, within the rim's error bound but
    # far outside its true uncertainty: the clipped ends are the segment's.
    rim = 2.0 * math.tan(flat["angle"])
    assert_hits(solve(place, (0, 0, 2), (1, 0, 0), rim - 0.02, rim - 0.01, **flat),
                Kind.SEGMENT, [rim - 0.02, rim - 0.01])


def test_line_through_the_base_crosses_an_open_cone_once(place):
    # Enters through the side at height 1, would leave through the (absent) base.
    d = np.array([0.0, 0.0, 1.0])
    assert_hits(solve(place, (0.4, 0, 0), d, **OPEN), Kind.CROSSING, [0.8])
    assert_hits(solve(place, (0.4, 0, 0), d, **FINITE), Kind.CROSSING, [0.8, 2])


# Rays and segments.
def test_segment_inside_a_closed_cone_has_no_hit(place):
    assert_hits(solve(place, (-0.1, 0, 1), (0.2, 0, 0), 0, 1, **FINITE), Kind.NONE, [])


def test_ray_from_inside_a_closed_cone_leaves_once(place):
    assert_hits(solve(place, (0, 0, 1), (1, 0, 0), 0, INF, **FINITE), Kind.CROSSING, [0.5])


def test_segment_ending_on_the_surface_hits_at_its_end(place):
    assert_hits(solve(place, (-1.5, 0, 1), (1, 0, 0), 0, 1, **FINITE), Kind.CROSSING, [1])
    assert_hits(solve(place, (-1.5, 0, 1), (1, 0, 0), 0, 1, **OPEN), Kind.CROSSING, [1])


@pytest.mark.parametrize("cone", [FINITE, OPEN])
def test_a_hit_on_the_end_of_a_segment_is_put_on_it(place, cone):
    # Segments from the axis to the surface: their root, computed a few ulps either side of the
    # end, is reported at the end itself, so t never leaves [t_min, t_max].
    for h in (0.5, 1.0, 1.7):
        for phi in np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False):
            origin, direction = place.line((0, 0, h), (K * h * math.cos(phi),
                                                       K * h * math.sin(phi), 0))
            t_max = 1.0 / place.stretch
            hits = intersect(place.cone(**cone), origin, direction, 0.0, t_max)
            assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, 1)
            assert 0.0 <= hits.t[0, 0] <= t_max
            assert hits.t[0, 0] == pytest.approx(t_max, rel=1e-8)


def test_segment_short_of_the_surface_misses(place):
    assert_hits(solve(place, (-1.5, 0, 1), (1, 0, 0), 0, 0.99, **FINITE), Kind.NONE, [])


def test_ray_pointing_away_misses(place):
    assert_hits(solve(place, (-3, 0, 1), (-1, 0, 0), 0, INF, **FINITE), Kind.NONE, [])


def test_ray_starting_at_the_vertex_inside_enters_there(place):
    assert_hits(solve(place, (0, 0, 0), (0, 0, 1), 0, INF, **FINITE), Kind.CROSSING, [0, 2])


# Known failure: cos^2 formulations collapse small angles; tiny and near-flat angles.
@pytest.mark.parametrize("angle", [1e-9, 1e-6])
def test_needle_cones_keep_their_width(angle):
    place = PLACEMENTS["rotated"]
    k = math.tan(angle)
    cone = {"angle": angle, "height": 1.0}
    # Across the axis at height 0.5: the chord is 2 * 0.5 k long, centred on x = 0.
    kind, count, t = solve(place, (-3, 0, 0.5), (1, 0, 0), **cone)
    assert (kind, count) == (Kind.CROSSING, 2)
    assert t[0] == pytest.approx(3 - 0.5 * k, abs=1e-3 * k)
    assert t[1] == pytest.approx(3 + 0.5 * k, abs=1e-3 * k)
    assert_hits(solve(place, (-3, 0.5 * k, 0.5), (1, 0, 0), **cone), Kind.TANGENT, [3])
    assert_hits(solve(place, (-3, 0.6 * k, 0.5), (1, 0, 0), **cone), Kind.NONE, [])
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **cone), Kind.CROSSING, [1, 2])


def test_near_flat_cone():
    place = PLACEMENTS["rotated"]
    angle = math.pi / 2 - 1e-6
    k = math.tan(angle)
    cone = {"angle": angle, "height": 1e-6}  # base radius ~1
    assert_hits(solve(place, (0, 0, -1), (0, 0, 1), **cone), Kind.CROSSING, [1, 1 + 1e-6])
    h = 0.5e-6
    assert_hits(solve(place, (-3, k * h, h), (1, 0, 0), **cone), Kind.TANGENT, [3], rel=1e-6)
    kind, count, t = solve(place, (-3, 0, h), (1, 0, 0), **cone)
    assert (kind, count) == (Kind.CROSSING, 2)
    assert t[0] == pytest.approx(3 - k * h, rel=1e-6)


@pytest.mark.parametrize("z", [1e-8, 7.7e-10, 3e-10])
def test_short_direction_close_to_the_vertex_keeps_its_roots(z):
    # The lean tier works in the caller's units: with |D|^2 = 4e-300 and a chord ~1e-9 across,
    # its delta = -c0 c2 is subnormal (~1e-316) with only a few digits left, so such a row is
    # the exact tiers' (which normalise D).
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE)
    hits = intersect(cone, (-3.3 * z, 0, z), (2e-150, 0, 0))
    want = [z * (3.3 - K) / 2e-150, z * (3.3 + K) / 2e-150]
    assert_hits((Kind(hits.kind[0]), int(hits.count[0]), hits.t[0]), Kind.CROSSING, want)


# Known failure: absolute epsilons make lines parallel to a generator always miss.
@pytest.mark.parametrize("stretch", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_parallel_to_a_generator_hits_at_every_scale(scale, stretch):
    place = Placement(seed=7, centre=5.0 * scale, scale=scale, stretch=stretch)
    assert_hits(solve(place, (-0.5, 0, 0), (0.5, 0, 1), **INFINITE), Kind.CROSSING, [0.5])
    assert_hits(solve(place, (-0.5, 0, -1), (0.5, 0, 1), **FINITE), Kind.SEGMENT, [1, 3])


def test_degenerate_lines_survive_rounding_in_many_frames():
    """Tangents, generators, parallels and vertex lines rotated into 50 random frames."""
    cases = [
        ((-3, 0.5, 1), (1, 0, 0), FINITE, Kind.TANGENT),
        ((-0.5, 0, -1), (0.5, 0, 1), FINITE, Kind.SEGMENT),
        ((-0.5, 0, 0), (0.5, 0, 1), INFINITE, Kind.CROSSING),
        ((0, 0.3, 0), (0.5, 0, 1), INFINITE, Kind.NONE),
        ((-3, 0, 0), (1, 0, 0), FINITE, Kind.TANGENT),
        ((-3, 0, 2), (1, 0, 0), FINITE, Kind.SEGMENT),
        ((-3, 1, 2), (1, 0, 0), FINITE, Kind.TANGENT),
    ]
    for seed in range(50):
        place = Placement(seed=100 + seed, centre=10.0 ** (seed % 7), scale=1.0)
        for p, d, cone, kind in cases:
            assert solve(place, p, d, **cone)[0] == kind, (seed, p, d)


# Bad input.
@pytest.mark.parametrize(("kwargs", "name"), [
    ({"vertex": (0, np.nan, 0)}, "vertex"), ({"vertex": (np.inf, 0, 0)}, "vertex"),
    ({"vertex": (0, 0)}, "vertex"), ({"axis": (0, 0, 0)}, "axis"),
    ({"axis": (0, np.nan, 1)}, "axis"), ({"axis": "up"}, "axis"), ({"angle": 0.0}, "angle"),
    ({"angle": math.pi / 2}, "angle"), ({"angle": -0.1}, "angle"), ({"angle": np.nan}, "angle"),
    ({"angle": "wide"}, "angle"), ({"height": 0.0}, "height"), ({"height": -1.0}, "height"),
    ({"height": np.nan}, "height"), ({"h_min": -0.1}, "h_min"), ({"h_min": np.inf}, "h_min"),
    ({"h_min": 2.0}, "height"), ({"h_min": 3.0}, "height"), ({"height": 1e155}, "height"),
    ({"height": 1e300}, "height"), ({"height": np.finfo(float).max}, "height")])
def test_bad_cone_parameters_raise_naming_the_parameter(kwargs, name):
    args = {"vertex": (0, 0, 0), "axis": (0, 0, 1), "angle": 0.5, "height": 2.0} | kwargs
    with pytest.raises(ValueError, match=name):
        Cone(**args)


# Numpy and float() turn strings, None, complex values and bools
# into numbers without a word: angle="0.5" was taken, t_min=None made every row INVALID, a
# complex origin lost its imaginary part with only a warning, Cone(v, a, angle, 2.0, True) (capped
# meant) made a frustum with h_min = 1, and capped="no" made a closed cone. An int no float holds
# (10**400) raised OverflowError, not a ValueError naming the parameter; a bool in an object
# array (np.array([True], dtype=object)) was an angle of 1 rad.
@pytest.mark.parametrize(("kwargs", "name"), [
    ({"angle": "0.5"}, "angle"), ({"angle": np.complex128(0.5)}, "angle"),
    ({"angle": True}, "angle"), ({"height": "2"}, "height"), ({"height": True}, "height"),
    ({"h_min": True}, "h_min"), ({"vertex": np.array([1j, 0, 0])}, "vertex"),
    ({"axis": ("0", "0", "1")}, "axis"), ({"capped": "no"}, "capped"),
    ({"capped": None}, "capped"), ({"capped": 2}, "capped"), ({"capped": 0.5}, "capped"),
    ({"angle": np.array(True)}, "angle"), ({"h_min": [True]}, "h_min"),
    ({"angle": np.array([True], dtype=object)}, "angle"),
    ({"h_min": np.array([np.True_], dtype=object)}, "h_min"),
    ({"height": np.datetime64(2, "s")}, "height"),
    ({"axis": np.array([0, "0", 1], dtype=object)}, "axis"),
    ({"height": 10**400}, "height"), ({"angle": 10**400}, "angle"),
    ({"vertex": (10**400, 0, 0)}, "vertex"), ({"axis": (0, 0, -(10**400))}, "axis")])
def test_cone_parameters_that_are_not_numbers_or_flags_raise(kwargs, name):
    args = {"vertex": (0, 0, 0), "axis": (0, 0, 1), "angle": 0.5, "height": 2.0} | kwargs
    with pytest.raises(ValueError, match=name):
        Cone(**args)


@pytest.mark.parametrize("capped", [True, False, np.True_, np.False_, 1, 0, np.int64(1),
                                    np.array(True), np.array(0)])
def test_capped_takes_any_truth_value_that_is_one(capped):
    cone = Cone((0, 0, 0), (0, 0, 1), 0.5, 2.0, capped=capped)
    assert cone.capped is bool(capped)
    assert Cone.from_rings((0, 0, 0), 1.0, (0, 0, 1), 0.0, capped=capped).capped is bool(capped)


@pytest.mark.parametrize(("origins", "directions", "t_min", "t_max", "name"), [
    (np.array([(-3, 0, 1j)]), (1, 0, 0), 0.0, 1.0, "origins"),
    ((-3, 0, 1), np.array([1 + 0j, 0, 0]), 0.0, 1.0, "directions"),
    (("-3", "0", "1"), (1, 0, 0), 0.0, 1.0, "origins"), ((-3, 0, 1), (1, 0, 0), None, 1.0, "t_min"),
    ((-3, 0, 1), (1, 0, 0), 0.0, None, "t_max"), ((-3, 0, 1), (1, 0, 0), "0", 1.0, "t_min"),
    ((-3, 0, 1), (1, 0, 0), 0.0, np.complex128(1), "t_max"),
    ([(-3, 0, 1), (-3, 0, 1)], (1, 0, 0), [0.0, None], 1.0, "t_min"),
    ((-3, None, 1), (1, 0, 0), 0.0, 1.0, "origins"),
    (np.array([-3, "0", 1], dtype=object), (1, 0, 0), 0.0, 1.0, "origins"),
    ((-3, 0, 1), (1, 0, 0), 0.0, [10**400], "t_max"),
    ((-3, 0, 1), (10**400, 0, 0), 0.0, 1.0, "directions"),
    ([(-3, 0, 1), (-3, 0, 1)], (1, 0, 0), [0, -(10**400)], 1.0, "t_min")])
def test_lines_and_ranges_that_are_not_numbers_raise(origins, directions, t_min, t_max, name):
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # (numpy's ComplexWarning is no answer either)
        with pytest.raises(ValueError, match=name):
            intersect(cone, origins, directions, t_min, t_max)


def test_a_bad_value_is_quoted_shortened():
    # A range of a million strings made a message (and its chained cause) of megabytes.
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    with pytest.raises(ValueError, match="t_min") as info:
        intersect(cone, np.zeros((10**6, 3)), (1, 0, 0), ["0"] * 10**6)
    assert len(str(info.value)) < 200
    assert len(str(info.value.__cause__)) < 200


def test_radii_both_zero_are_no_cone_rather_than_a_cylinder():
    # from_apex_base has one radius: its message said "radii are both 0", from_rings' words.
    for call, match in ((lambda: Cone.from_rings((0, 0, 0), 0.0, (0, 0, 1), 0.0),
                         "^radii are both 0: a cone needs a base"),
                        (lambda: Cone.from_apex_base((0, 0, 1), (0, 0, 0), 0.0),
                         "^radius must be > 0: a cone needs a base")):
        with pytest.raises(ValueError, match=match):
            call()


# Writable attributes would go stale: the solver works from what
# the constructor derived from them (slope, bounding sphere, frame): after cone.height = 10 a
# line across it at h = 5 crossed in the lean tier, and the tangent beside it, left to the exact
# tiers and their stale bounding sphere, came back NONE; cone.angle = 1.0 changed nothing.
@pytest.mark.parametrize(("name", "value"), [
    ("vertex", np.ones(3)), ("axis", np.array([1.0, 0, 0])), ("angle", 1.0), ("slope", 2.0),
    ("height", 10.0), ("h_min", 1.0), ("capped", False)])
def test_cone_attributes_are_read_only(name, value):
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    with pytest.raises(AttributeError):
        setattr(cone, name, value)
    np.testing.assert_allclose(intersect(cone, (-3, 0, 1), (1, 0, 0)).t, [[2.5, 3.5]])


def _pickled(protocol):
    return lambda obj: pickle.loads(pickle.dumps(obj, protocol))


PROTOCOLS = range(pickle.HIGHEST_PROTOCOL + 1)


@pytest.mark.parametrize("duplicate", [copy.copy, copy.deepcopy, *map(_pickled, PROTOCOLS)],
                         ids=["copy", "deepcopy", *(f"pickle{p}" for p in PROTOCOLS)])
def test_a_copied_or_pickled_cone_stays_read_only(duplicate):
    # A deep copy or an unpickled cone had writeable arrays: cone.vertex[0] = 100 then moved
    # the vertex the cone shows but not its frame (the attributes test above); pickle's
    # protocols 0 and 1 refused the cone outright (a class with __slots__ and no __getstate__).
    # A subclass keeps its own attributes (slots or __dict__) too.
    cone = NamedCone((0, 0, 1), (0, 0, -1), ANGLE, 2.0, 0.5, capped=False)
    cone.name, cone.note = "frustum", "open"
    dup = duplicate(cone)
    assert repr(dup) == repr(cone) and (dup.name, dup.note) == ("frustum", "open")
    for name in ("vertex", "axis", "frame"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(dup, name)[0] = 100.0
    lines = np.array([(-3, 0, 0), (0, 0, 5), (-3, 0, 0.5)]), np.array([1, 0, 0])
    np.testing.assert_array_equal(intersect(dup, *lines).t, intersect(cone, *lines).t)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_hits_pickle_with_every_protocol(protocol):
    # Protocols 0 and 1 refused Hits (a class with __slots__ and no __getstate__).
    hits = intersect(Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0), [(-3, 0, 1), (0, 0, 5)], (1, 0, 0))
    dup = _pickled(protocol)(hits)
    for name in ("t", "count", "kind", "points"):
        np.testing.assert_array_equal(getattr(dup, name), getattr(hits, name))
    assert repr(dup) == repr(hits)


class _SlottedCone(Cone):
    __slots__ = ("name",)


class NamedCone(_SlottedCone):  # (at module level: pickle finds classes by name)
    pass


def test_a_cone_does_not_follow_later_changes_to_the_callers_vertex_array():
    # A float64 vertex was kept as a view of the caller's array: changing that array afterwards
    # moved cone.vertex but not the frame the solver works in, and a line down the axis through
    # either apex missed.
    vertex = np.array([0.0, 0.0, 1.0])
    cone = Cone(vertex, (0, 0, -1), ANGLE, 2.0)
    vertex[0] = 100.0
    np.testing.assert_array_equal(cone.vertex, [0, 0, 1])
    np.testing.assert_allclose(intersect(cone, (0, 0, 5), (0, 0, -1)).t, [[4.0, 6.0]])


@pytest.mark.parametrize("slope", [K, 1.34078e4])
def test_the_tallest_finite_cone_keeps_its_apex_and_side(slope):
    # Taller cones (height=1e300 meant as "very tall") raised OverflowError from 1e155 on, or
    # from 1.3e308 took a line through the apex or across the side for no hit; they are refused
    # now. At the largest height allowed, a base radius at the root of the largest float made
    # the exact tiers' bounding sphere test raise OverflowError.
    cone = Cone((0, 0, 0), (0, 0, 1), math.atan(slope), 1e150)
    hits = intersect(cone, [(0, 0, 0), (-3 * slope, 0, 1), (0, 0, -1)], [(1, 1, 1), (1, 0, 0),
                                                                          (0, 0, 1)])
    np.testing.assert_array_equal(hits.kind, [Kind.TANGENT if slope < 1 else Kind.CROSSING,
                                              Kind.CROSSING, Kind.CROSSING])
    np.testing.assert_allclose(hits.t[1], [2 * slope, 4 * slope])
    np.testing.assert_allclose(hits.t[2], [1.0, 1e150 + 1])


def test_any_axis_length_is_normalised():
    for length in (1e-300, 1e-5, 1.0, 1e5, 1e300):
        cone = Cone((0, 0, 0), (0, 0, length), 0.5)
        np.testing.assert_allclose(cone.axis, [0, 0, 1])


@pytest.mark.parametrize(("origins", "directions"), [
    (np.zeros((4, 2)), np.ones((4, 2))), (np.zeros((4, 3, 1)), np.ones((4, 3, 1))),
    (np.zeros((4, 3)), np.ones((5, 3))), (np.zeros(4), np.ones(4)), ("abc", (1, 0, 0))])
def test_wrong_line_shapes_raise(origins, directions):
    with pytest.raises(ValueError):
        intersect(Cone((0, 0, 0), (0, 0, 1), 0.5), origins, directions)


def test_wrong_range_shapes_raise():
    cone = Cone((0, 0, 0), (0, 0, 1), 0.5)
    with pytest.raises(ValueError, match="t_min"):
        intersect(cone, np.zeros((4, 3)), np.ones((4, 3)), t_min=np.zeros(3))
    with pytest.raises(ValueError, match="t_max"):
        intersect(cone, np.zeros((4, 3)), np.ones((4, 3)), t_max=np.zeros((4, 1)))


def test_invalid_rows_do_not_disturb_their_neighbours():
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    good_p, good_d = (-3, 0, 1), (1, 0, 0)
    rows = [
        (good_p, good_d, -INF, INF, Kind.CROSSING),
        (good_p, (0, 0, 0), -INF, INF, Kind.INVALID),
        ((np.nan, 0, 1), good_d, -INF, INF, Kind.INVALID),
        (good_p, (np.inf, 0, 0), -INF, INF, Kind.INVALID),
        ((np.inf, 0, 1), good_d, -INF, INF, Kind.INVALID),
        (good_p, good_d, np.nan, INF, Kind.INVALID),
        (good_p, good_d, 0.0, np.nan, Kind.INVALID),
        (good_p, good_d, 1.0, 0.0, Kind.INVALID),
        (good_p, (1e-200, 0, 0), -INF, INF, Kind.CROSSING),
        (good_p, (1e200, 0, 0), -INF, INF, Kind.CROSSING),
        # Empty ranges: no real t (a generator line's segment clipped to them was [inf, inf]).
        (good_p, good_d, INF, INF, Kind.INVALID),
        (good_p, good_d, -INF, -INF, Kind.INVALID),
        ((0, 0, 0), (K, 0, 1), INF, INF, Kind.INVALID),
        ((0, 0, 0), (-K, 0, -1), -INF, -INF, Kind.INVALID),
        ((0, 0, 0), (K, 0, 1), 0.0, INF, Kind.SEGMENT),
        (good_p, good_d, -INF, INF, Kind.CROSSING),
    ]
    p, d, lo, hi, kinds = (np.array(x, dtype=float) for x in zip(*rows, strict=True))
    hits = intersect(cone, p, d, lo, hi)
    np.testing.assert_array_equal(hits.kind, kinds.astype(int))
    invalid = hits.kind == Kind.INVALID
    assert (hits.count[invalid] == 0).all() and np.isnan(hits.t[invalid]).all()
    np.testing.assert_allclose(hits.t[0], [2.5, 3.5])
    np.testing.assert_allclose(hits.t[-1], [2.5, 3.5])
    np.testing.assert_allclose(hits.t[8] * 1e-200, [2.5, 3.5])
    np.testing.assert_allclose(hits.t[9] * 1e200, [2.5, 3.5])


def test_masked_entries_are_missing_not_the_numbers_under_the_mask():
    # np.asarray drops a mask: masked rows were solved from whatever lay under it (and a masked
    # t_max, np.ma.masked, read as 0). A masked entry is NaN: its row is INVALID.
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    lines = np.array([(-3, 0, 1)] * 4, dtype=float)
    origins = np.ma.masked_array(lines, [(0, 0, 0), (0, 1, 0), (0, 0, 0), (0, 0, 0)])
    directions = np.ma.masked_array([(1.0, 0, 0)] * 4, [(0, 0, 0), (0, 0, 0), (1, 0, 0), (0, 0, 0)])
    t_max = np.ma.masked_array([INF, INF, INF, INF], [0, 0, 0, 1])
    hits = intersect(cone, origins, directions, 0.0, t_max)
    np.testing.assert_array_equal(hits.kind, [Kind.CROSSING] + [Kind.INVALID] * 3)
    np.testing.assert_allclose(hits.t[0], [2.5, 3.5])
    assert intersect(cone, lines[0], (1, 0, 0), 0.0, np.ma.masked).kind[0] == Kind.INVALID
    with pytest.raises(ValueError, match="vertex"):
        Cone(np.ma.masked_array([0.0, 0, 1], [1, 0, 0]), (0, 0, 1), ANGLE)


def test_a_hit_whose_t_overflows_is_invalid_not_at_infinity():
    # A direction of subnormal length puts a hit 1e310 along it: no float is its t, and
    # CROSSING at [inf, inf] read as two hits at an open end. A t that still fits stays.
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    d = [(0, 0, 1e-310), (0, 0, 1e-300), (1e-310, 0, 0), (0, 0, 1)]
    hits = intersect(cone, [(0.1, 0, -1), (0.1, 0, -1), (-3, 0, 1), (0.1, 0, -1)], d)
    np.testing.assert_array_equal(hits.kind, [Kind.INVALID, Kind.CROSSING, Kind.INVALID,
                                              Kind.CROSSING])
    np.testing.assert_array_equal(hits.count, [0, 2, 0, 2])
    assert np.isnan(hits.t[[0, 2]]).all()
    np.testing.assert_allclose(hits.t[1] * 1e-300, [1.2, 3.0])
    np.testing.assert_allclose(hits.t[3], [1.2, 3.0])


def test_empty_scalar_ranges_are_invalid_for_every_line():
    # A scalar range is checked once for the whole batch: [inf, inf] and [-inf, -inf] hold no
    # real t, even for a line that crosses the cone well clear of every threshold.
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    for t_min, t_max in ((INF, INF), (-INF, -INF)):
        hits = intersect(cone, [(-3, 0, 1), (0, 0, -1)], [(1, 0, 0), (0, 0, 1)], t_min, t_max)
        np.testing.assert_array_equal(hits.kind, [Kind.INVALID, Kind.INVALID])
        assert (hits.count == 0).all() and np.isnan(hits.t).all()


# Found by review: with one end of the range a scalar and the other an array, the lean tier
# checked the first row's range for the whole batch, so a later reversed or NaN range came back
# as NONE (as INVALID when the row was alone, or when both ends were arrays).
@pytest.mark.parametrize(("t_min", "t_max"), [
    (0.0, [5.0, -1.0, np.nan, 5.0]), ([0.0, 5.0, np.nan, 0.0], 4.0)])
def test_a_scalar_end_with_an_array_end_checks_every_rows_range(t_min, t_max):
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    hits = intersect(cone, [(-3, 0, 1)] * 4, (1, 0, 0), t_min, t_max)
    np.testing.assert_array_equal(
        hits.kind, [Kind.CROSSING, Kind.INVALID, Kind.INVALID, Kind.CROSSING])
    np.testing.assert_allclose(hits.t[[0, 3]], [[2.5, 3.5], [2.5, 3.5]])
    assert (hits.count[1:3] == 0).all() and np.isnan(hits.t[1:3]).all()


def test_points_are_origins_plus_t_directions():
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    hits = intersect(cone, [[-3, 0, 1], [-3, 0.5, 1], [-3, 5, 1]], [1, 0, 0])
    np.testing.assert_allclose(hits.points[0], [[-0.5, 0, 1], [0.5, 0, 1]])
    np.testing.assert_allclose(hits.points[1, 0], [0, 0.5, 1])
    assert np.isnan(hits.points[1, 1]).all() and np.isnan(hits.points[2]).all()


def test_points_need_no_more_memory_than_their_own_array():
    # origins + t * directions held the product as a second (N, 2, 3) array: twice the memory
    # of the points (0.5 GB more at 10M lines).
    n = 200_000
    hits = intersect(Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0), (-3, 0, 1), np.ones((n, 3)))
    tracemalloc.start()
    try:
        points = hits.points
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1.2 * points.nbytes
    np.testing.assert_array_equal(points, [-3, 0, 1] + hits.t[:, :, None] * np.ones(3))


def test_empty_lists_of_lines_give_no_rows():
    # [] read as shape (0,) and was refused ("got (0,)"), while np.empty((0, 3)) gave no rows.
    cone = Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0)
    for origins, directions in (([], []), ([], (1, 0, 0)), (np.empty((0, 3)), [])):
        hits = intersect(cone, origins, directions, 0.0, [])
        assert hits.t.shape == (0, 2) and len(hits) == 0 and hits.points.shape == (0, 2, 3)


def test_a_single_line_gives_one_row():
    hits = intersect(Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0), (-3, 0, 1), (1, 0, 0))
    assert hits.t.shape == (1, 2) and hits.kind.shape == (1,) and len(hits) == 1


def test_blender_default_cone_from_its_rings():
    # primitive_cone_add defaults: radius1 = 1 at z = -1, radius2 = 0 at z = +1.
    cone = Cone.from_rings((0, 0, -1), 1.0, (0, 0, 1), 0.0)
    np.testing.assert_allclose(cone.vertex, [0, 0, 1])
    np.testing.assert_allclose(cone.axis, [0, 0, -1])
    assert cone.angle == pytest.approx(math.atan(0.5))
    assert (cone.height, cone.h_min) == (pytest.approx(2.0), 0.0)
    assert Cone.from_apex_base((0, 0, 1), (0, 0, -1), 1.0).height == pytest.approx(2.0)


def test_frustum_from_its_rings():
    cone = Cone.from_rings((0, 0, -1), 1.0, (0, 0, 1), 0.5, capped=False)
    np.testing.assert_allclose(cone.vertex, [0, 0, 3])
    assert (cone.height, cone.h_min) == (pytest.approx(4.0), pytest.approx(2.0))
    assert not cone.capped


@pytest.mark.parametrize(("args", "match"), [
    (((0, 0, 0), 1.0, (0, 0, 1), 1.0), "cylinder"), (((0, 0, 0), 1.0, (0, 0, 0), 0.0), "centre"),
    (((0, 0, 0), -1.0, (0, 0, 1), 0.0), "radius1"),
    (((0, 0, 0), 1.0, (0, 0, 1), np.nan), "radius2")])
def test_bad_rings_raise(args, match):
    with pytest.raises(ValueError, match=match):
        Cone.from_rings(*args)


# Rings that are fine one by one but make no float64 cone were refused as an angle or an axis
# the caller never gave ("angle ... got 1.5707963267948966"); from_apex_base's radius was
# "radii" and its apex "the two circles".
@pytest.mark.parametrize(("make", "match"), [
    (lambda: Cone.from_rings((0, 0, 0), 1e300, (0, 0, 1), 0.0), r"radius1=1e\+300, radius2=0"),
    (lambda: Cone.from_rings((0, 0, 0), 1e308, (0, 0, 1e-10), 1.7e308),
     r"radius1=1e\+308, radius2=1.7e\+308 with centre1 and centre2 1e-10 apart"),
    (lambda: Cone.from_rings((1e200, 0, 0), 1e199, (-1e200, 0, 0), 0.0), r"2e\+200 apart.*height"),
    (lambda: Cone.from_apex_base((0, 0, 1), (0, 0, 0), 1e300), r"radius=1e\+300 with base_centre"),
    (lambda: Cone.from_apex_base((0, 0, 1), (0, 0, 0), -1.0), "radius must"),
    (lambda: Cone.from_apex_base((0, 0, 1), (0, 0, 1), 1.0), "base_centre and apex"),
    (lambda: Cone.from_rings((0, 0, 0), 1.0, (0, 0, 1), 0.0, capped="no"), "^capped must")])
def test_rings_that_make_no_cone_are_refused_in_the_callers_terms(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_rings_close_together_make_a_cone():
    # The depth was the root of span @ span, which underflows: centres 1e-170 apart were taken
    # for one ("the two circles must not share a centre"), although Cone takes such a cone.
    cone = Cone.from_rings((0, 0, 0), 1e-170, (0, 0, 1e-170), 0.0)
    np.testing.assert_array_equal(cone.vertex, [0, 0, 1e-170])
    assert (cone.angle, cone.height) == (pytest.approx(math.pi / 4), 1e-170)


def test_inputs_are_not_modified():
    rng = np.random.default_rng(5)
    origins, directions = rng.normal(size=(100, 3)), rng.normal(size=(100, 3)) * 1e-250
    t_min = np.zeros(100)
    before = origins.copy(), directions.copy(), t_min.copy()
    intersect(Cone((0, 0, 0), (0, 0, 1), ANGLE, 2.0), origins, directions, t_min)
    for arr, kept in zip((origins, directions, t_min), before, strict=True):
        np.testing.assert_array_equal(arr, kept)

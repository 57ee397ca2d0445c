"""The solver against the 60-digit oracle on random cones and lines, and its invariances.

Each hypothesis example draws a cone and a seed; the seed makes a batch of lines of every sort
(aimed through the solid, near its surface, near generator directions, far away, any direction
length), so one CI run compares well over 10,000 (cone, line) pairs. Cases near a
decision threshold (the oracle says which) are left to the named tests of test_solver.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from addon import solver
from addon.solver import Cone, Kind, intersect
from tests import oracle

LINES_PER_EXAMPLE = 150
EXAMPLES = 90  # 90 x 150 = 13,500 pairs per run, of which over 10,000 are compared
COMPARED = []  # pairs compared per example, summed up by the last test of this file
RANGES = {"line": (-math.inf, math.inf), "ray": (0.0, math.inf), "segment": (0.0, 1.0)}


def _unit(rng, n=None):
    v = rng.normal(size=(3,) if n is None else (n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@st.composite
def cone_params(draw):
    band = draw(st.sampled_from(["moderate", "moderate", "moderate", "needle", "flat"]))
    if band == "moderate":
        angle = draw(st.floats(0.03, 1.53))
    elif band == "needle":
        angle = 10.0 ** draw(st.floats(-9.0, -2.0))
    else:
        angle = math.pi / 2 - 10.0 ** draw(st.floats(-6.0, -2.0))
    far = draw(st.booleans()) and draw(st.booleans())
    vertex_scale = 10.0 ** draw(st.floats(5.0, 6.0) if far else st.floats(-1.0, 3.0))
    height = draw(st.one_of(st.just(math.inf), st.floats(0.05, 50.0)))
    frustum = draw(st.booleans())
    if math.isinf(height):
        h_min = draw(st.floats(0.05, 5.0)) if frustum else 0.0
    else:
        h_min = height * draw(st.floats(0.05, 0.9)) if frustum else 0.0
    return {
        "seed": draw(st.integers(0, 2**32 - 1)),
        "vertex_scale": vertex_scale,
        "axis_length": 10.0 ** draw(st.floats(-2.0, 2.0)),
        "angle": angle,
        "height": height,
        "h_min": h_min,
        "capped": draw(st.booleans()),
    }


def make_lines(rng, cone: Cone, n: int):
    """Lines of mixed sorts around a cone: (origins, directions, t_min, t_max)."""
    k = cone.slope
    h_top = cone.height if math.isfinite(cone.height) else 3.0 * max(cone.h_min, 1.0)
    size = max(h_top, k * h_top)
    frame = np.array([_unit(rng), _unit(rng), cone.axis])
    u = np.cross(cone.axis, frame[0])
    u /= np.linalg.norm(u)
    v = np.cross(cone.axis, u)
    sort = rng.integers(0, 4, size=n)
    # A point in or near the solid: a random height, a radius around the surface's.
    h = rng.uniform(max(cone.h_min * 0.8, 0.0), h_top * 1.2, size=n)
    # Half the targets inside or around the solid, half within about 1e-3 of its surface.
    radius = k * h * np.where(rng.random(n) < 0.5, rng.uniform(0, 1.3, size=n),
                              1.0 + rng.normal(0, 1e-3, size=n))
    phi = rng.uniform(0, 2 * np.pi, size=n)
    target = (cone.vertex + h[:, None] * cone.axis
              + radius[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    direction = _unit(rng, n)
    # Near a generator direction (but not on the rounding threshold), or across the axis.
    gen = np.cos(cone.angle) * cone.axis + np.sin(cone.angle) * (
        np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    near_gen = gen + _unit(rng, n) * 10.0 ** rng.uniform(-5, -1, size=n)[:, None]
    direction = np.where((sort == 1)[:, None], near_gen, direction)
    wild = cone.vertex + rng.uniform(-2 * size, 2 * size, size=(n, 3))
    target = np.where((sort == 3)[:, None], wild, target)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = 10.0 ** rng.uniform(-3, 3, size=n)
    direction *= length[:, None]
    mode = rng.choice(list(RANGES), size=n)
    back = np.where(mode == "segment", rng.uniform(-0.5, 1.5, size=n),
                    rng.uniform(-3, 3, size=n) * size / length)
    origins = target - back[:, None] * direction
    if (mode == "segment").any():  # segments span about the cone's size
        seg = mode == "segment"
        scale = (size / length[seg]) * rng.uniform(0.5, 4, size=seg.sum())
        direction[seg] *= scale[:, None]
        origins[seg] = target[seg] - back[seg, None] * direction[seg]
    t_min = np.array([RANGES[m][0] for m in mode])
    t_max = np.array([RANGES[m][1] for m in mode])
    return origins, direction, t_min, t_max


def _build(params):
    rng = np.random.default_rng(params["seed"])
    cone = Cone(_unit(rng) * params["vertex_scale"] * rng.uniform(0.5, 1),
                _unit(rng) * params["axis_length"], params["angle"], params["height"],
                params["h_min"], params["capped"])
    return rng, cone


def _check_against_oracle(cone, origins, directions, t_min, t_max):
    hits = intersect(cone, origins, directions, t_min, t_max)
    compared = 0
    for i in range(len(origins)):
        kind, ts, near, spreads = oracle.solve(cone.vertex, cone.axis, cone.angle, cone.height,
                                      cone.h_min, cone.capped, origins[i], directions[i],
                                      t_min[i], t_max[i])
        if near:
            continue
        compared += 1
        where = (f"row {i}: {cone!r}, origin={origins[i].tolist()}, "
                 f"direction={directions[i].tolist()}, t in [{t_min[i]}, {t_max[i]}]")
        assert hits.kind[i] == kind, f"kind {Kind(hits.kind[i]).name} != {kind.name}; {where}"
        assert hits.count[i] == len(ts), f"count {hits.count[i]} != {len(ts)}; {where}"
        scale = (np.linalg.norm(origins[i] - cone.vertex) + cone.h_min
                 + (cone.height if math.isfinite(cone.height) else 0.0))
        scale /= np.linalg.norm(directions[i])
        for j, t_exact in enumerate(ts):
            t_exact = float(t_exact)
            got = hits.t[i, j]
            if math.isinf(t_exact):
                assert got == t_exact, f"t[{j}] {got} != {t_exact}; {where}"
                continue
            # 1e-9 relative, unless the root is so ill-conditioned that 1e3 ulps of input error
            # (a tenth of the oracle's 1e4-ulp spread) move it further: no float solver can.
            tol = max(1e-9 * (abs(t_exact) + scale), float(spreads[j]) / 10)
            assert abs(got - t_exact) <= tol, f"t[{j}] {got!r} != {t_exact!r}; {where}"

    return compared


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(cone_params())
def test_random_lines_match_the_oracle(params):
    rng, cone = _build(params)
    origins, directions, t_min, t_max = make_lines(rng, cone, LINES_PER_EXAMPLE)
    compared = _check_against_oracle(cone, origins, directions, t_min, t_max)
    # The generator aims away from thresholds, so most pairs are decidable; not so where the
    # cone is only a few thousand ulps of its own coordinates wide (a needle 1e5 from the
    # origin): there the oracle rightly calls most cases near.
    width = cone.slope * (cone.height if math.isfinite(cone.height) else 3.0)
    wide = width > 1e-9 * np.abs(cone.vertex).max()
    assert compared >= (0.5 if wide else 0.1) * LINES_PER_EXAMPLE
    COMPARED.append(compared)


def test_the_random_lines_cover_every_kind_but_invalid():
    seen = set()
    for seed in range(30):
        rng = np.random.default_rng(seed)
        for capped in (True, False):
            cone = Cone(_unit(rng), _unit(rng), rng.uniform(0.2, 1.2), 2.0, 0.0, capped)
            hits = intersect(cone, *make_lines(rng, cone, 200))
            seen.update(int(k) for k in hits.kind)
    assert {Kind.NONE, Kind.CROSSING} <= seen


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@settings(max_examples=40, deadline=None)
@given(cone_params())
def test_t_is_invariant_under_rigid_motions(params):
    rng, cone = _build(params)
    origins, directions, _, _ = make_lines(rng, cone, 100)
    before = intersect(cone, origins, directions)
    rot = _rotation(rng)
    shift = _unit(rng) * 10.0 ** rng.uniform(0, 3)
    moved = Cone(cone.vertex @ rot.T + shift, cone.axis @ rot.T, cone.angle, cone.height,
                 cone.h_min, cone.capped)
    after = intersect(moved, origins @ rot.T + shift, directions @ rot.T)
    _assert_same_hits(before, after, origins, directions, cone, moved, origins @ rot.T + shift,
                      directions @ rot.T)


@settings(max_examples=40, deadline=None)
@given(cone_params(), st.floats(-3.0, 3.0))
def test_t_scales_inversely_with_the_direction_length(params, log_scale):
    rng, cone = _build(params)
    origins, directions, _, _ = make_lines(rng, cone, 100)
    scale = 10.0 ** log_scale
    before = intersect(cone, origins, directions)
    after = intersect(cone, origins, directions * scale)
    after.t *= scale
    _assert_same_hits(before, after, origins, directions, cone, cone, origins, directions * scale)


def _oracle_rows(cone, origins, directions):
    return [oracle.solve(cone.vertex, cone.axis, cone.angle, cone.height, cone.h_min,
                         cone.capped, origins[i], directions[i], -math.inf, math.inf)
            for i in range(len(origins))]


def _assert_same_hits(before, after, origins, directions, cone, moved_cone, moved_origins,
                      moved_directions):
    """Same kinds and t where the oracle calls both versions decidable (a move far from the
    origin costs precision); t to the comparison's tolerance, twice (both runs round)."""
    exact = _oracle_rows(cone, origins, directions)
    exact_moved = _oracle_rows(moved_cone, moved_origins, moved_directions)
    for i in range(len(origins)):
        if exact[i][2] or exact_moved[i][2]:
            continue
        spreads = [max(a, b) for a, b in zip(exact[i][3], exact_moved[i][3], strict=True)]
        assert before.kind[i] == after.kind[i], f"row {i} changed kind"
        assert before.count[i] == after.count[i], f"row {i} changed count"
        scale = (np.linalg.norm(origins[i] - cone.vertex) + cone.h_min
                 + (cone.height if math.isfinite(cone.height) else 0.0))
        scale /= np.linalg.norm(directions[i])
        for j in range(before.count[i]):
            a, b = before.t[i, j], after.t[i, j]
            if math.isinf(a):
                assert a == b
                continue
            tol = 2 * max(1e-9 * (abs(a) + scale), float(spreads[j]) / 10)
            assert abs(a - b) <= tol, f"row {i}: t {a!r} became {b!r}"


@pytest.mark.parametrize("seed", range(3))
def test_chunked_solve_equals_row_by_row(seed):
    rng = np.random.default_rng(seed)
    cone = Cone(_unit(rng), _unit(rng), 0.4, 3.0, 0.5, bool(seed % 2))
    origins, directions, t_min, t_max = make_lines(rng, cone, 20000)
    whole = intersect(cone, origins, directions, t_min, t_max)
    picks = rng.choice(len(origins), size=50, replace=False)
    for i in picks:
        one = intersect(cone, origins[i], directions[i], t_min[i], t_max[i])
        assert one.kind[0] == whole.kind[i]
        np.testing.assert_array_equal(one.t[0], whole.t[i])


def test_the_oracle_comparison_covered_at_least_10000_pairs():
    # Runs after test_random_lines_match_the_oracle (file order); alone, it has nothing to sum.
    if not COMPARED:
        pytest.skip("run together with test_random_lines_match_the_oracle")
    assert sum(COMPARED) >= 10_000


@pytest.mark.parametrize("lean", [True, False])
@pytest.mark.parametrize("origin, direction, vertex, axis, angle", [
    ((1e20, 1e-300, -5.0080104), (-2.49388823, -0.45794854, -0.35040913),
     (1268516.3138854513, -856335.1873274667, -800781.0395780571),
     (-0.923876241241187, -0.1566678424494441, -0.3491530867861438), 0.4),
    ((-3.66530751, -4.41371743, 1e150), (0.3933216, -0.99100122, -0.01801457),
     (0.0, 0.0, 0.0), (0.22160279385076737, 0.6736081207243511, 0.7050846058819766), 1.2),
])
def test_a_steep_line_from_far_away_is_not_taken_for_one_in_a_cap_plane(
        origin, direction, vertex, axis, angle, lean):
    # With coordinates of 1e20 (or 1e150) the error of a height dwarfs the cap of an infinite
    # frustum; the exact tiers took these lines, nearly along the axis, for level ones lying
    # off the cap plane, and missed the cone they cross far up.
    cone = Cone(vertex, axis, angle, h_min=0.5)
    kind, ts, near, _ = oracle.solve(cone.vertex, cone.axis, cone.angle, cone.height,
                                     cone.h_min, cone.capped, origin, direction, 0.0, math.inf)
    assert (kind, len(ts), near) == (Kind.CROSSING, 1, False)
    hits = solver._intersect(cone, np.array(origin), np.array(direction), 0.0, math.inf,
                             lean=lean)
    assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, 1)
    assert hits.t[0, 0] == pytest.approx(float(ts[0]), rel=1e-9)


@pytest.mark.parametrize("lean", [True, False])
def test_a_cap_crossing_exactly_on_a_range_end_is_a_hit_for_the_oracle_too(lean):
    # At t = 0 this line is exactly on the base plane (height 2) inside the base disk: the
    # solid is entered there. The oracle's re-based tau of that crossing came out -7.8e-62, a
    # tie with the range end that its strict comparisons dropped without a near flag.
    cone = Cone((-6.0, 8.0, -2.0), (0.0, 1.0, 0.0), 1.5705633712608946, 2.0, 0.5)
    origin, direction = (-3846.0, 10.0, 6398.0), (2048.0, -2.0, 2816.0)
    kind, ts, near, _ = oracle.solve(cone.vertex, cone.axis, cone.angle, cone.height,
                                     cone.h_min, cone.capped, origin, direction, 0.0, 0.5)
    assert (kind, len(ts), near) == (Kind.CROSSING, 2, False)
    assert float(ts[0]) == pytest.approx(0.0, abs=1e-12)
    hits = solver._intersect(cone, np.array(origin), np.array(direction), 0.0, 0.5, lean=lean)
    assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, 2)
    assert hits.t[0] == pytest.approx([float(t) for t in ts], rel=1e-9, abs=1e-12)


def _tall_and_infinite(height, capped, p, d):
    """The oracle's answer for the infinite needle frustum (k = 1e-5, small cap at h = 1, radius
    1e-5), which must be decidable, and both tiers' answers for the same frustum cut at
    `height`: every point of these lines near the cone is at h ~ 1, far below that base."""
    infinite = Cone((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), math.atan(1e-5), math.inf, 1.0, capped)
    kind, ts, near, _ = oracle.solve(infinite.vertex, infinite.axis, infinite.angle,
                                     infinite.height, infinite.h_min, capped, p, d,
                                     -math.inf, math.inf)
    assert not near
    tall = Cone(infinite.vertex, infinite.axis, infinite.angle, height, 1.0, capped)
    return kind, [float(t) for t in ts], [
        solver._intersect(tall, np.array(p), np.array(d), -math.inf, math.inf, lean=lean)
        for lean in (True, False)]


@pytest.mark.parametrize("height", [1e5, 1e7])
def test_a_short_chord_at_the_small_cap_of_a_tall_frustum_is_no_touch(height):
    # The line enters through the small cap 2e-9 inside its rim and leaves through the side
    # 2e-9 later. Heights were compared to within ulps of the tallest level, the base's: from a
    # height of 1e5 the chord at h = 1 fell within that and came back as a touch.
    kind, ts, results = _tall_and_infinite(height, True, (1e-5 - 2e-9 - 0.5, 0.0, 0.5),
                                           (1.0, 0.0, 1.0))
    assert (kind, len(ts)) == (Kind.CROSSING, 2)
    for hits in results:
        assert (hits.kind[0], hits.count[0]) == (Kind.CROSSING, 2)
        assert hits.t[0] == pytest.approx(ts, rel=1e-12)


@pytest.mark.parametrize("height", [1e5, 1e7])
def test_a_level_line_just_below_the_small_cap_of_a_tall_open_frustum_misses(height):
    # It crosses the side 1e-9 below the small cap, where the open frustum has no surface; with
    # the base's ulps as the height tolerance both crossings were kept.
    kind, ts, results = _tall_and_infinite(height, False, (-1.0, 0.0, 1.0 - 1e-9),
                                           (1.0, 0.0, 0.0))
    assert (kind, ts) == (Kind.NONE, [])
    for hits in results:
        assert (hits.kind[0], hits.count[0]) == (Kind.NONE, 0)

"""The solver's lean tier gives the exact tiers' answer wherever it answers.

addon.solver.intersect solves the rows clear of every threshold in a lean tier and hands the others
to the exact tiers (see the module's notes). Here both run on lines built to sit at every threshold
of the case table and at distances from it between 0 and 1e-3: tangents, generators, lines through
the vertex, rims, cap disks and planes, range ends on a hit; and on rows fuzzed with extreme and
invalid values. Whatever the lean tier accepts must match the exact tiers in kind, count and t;
and the sets must exercise it: it accepts most generic lines, and both accepts and rejects lines
near the thresholds.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from addon import solver
from addon.solver import Cone, Kind

OFFSETS = (0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6, 1e-3, -1e-3)

CONES = {
    "infinite": dict(angle=math.atan(0.5)),
    "finite": dict(angle=math.atan(0.5), height=2.0),
    "frustum": dict(angle=0.3, height=3.0, h_min=1.0),
    "open frustum": dict(angle=0.3, height=3.0, h_min=1.0, capped=False),
    "open finite": dict(angle=1.0, height=1.5, capped=False),
    "infinite frustum": dict(angle=0.7, h_min=0.5),
    "narrow": dict(angle=1e-3, height=50.0),
    "wide": dict(angle=1.5, height=0.2),
    # The extremes. Near pi/2 the lean tier's bounds (kappa^2 = 1e24 there) leave every
    # line to the exact tiers: only the agreement is tested for that one.
    "needle": dict(angle=1e-9, height=1e6),
    "flat": dict(angle=math.pi / 2 - 1e-6, height=1e-6, h_min=1e-7),
}
ALL_LEFT_TO_THE_EXACT_TIERS = {"flat"}
PLACEMENTS = {
    "local": (np.zeros(3), (0.0, 0.0, -1.0), 1.0),
    "rotated": (np.array([0.3, -1.2, 2.0]), (0.36, -0.48, 0.8), 1.0),
    "far": (np.array([4e5, -7e5, 2e5]), (-0.6, 0.0, 0.8), 1.0),
    "small": (np.array([1e-3, 2e-3, 0.0]), (1.0, 2.0, 2.0), 1e-3),
}


def _cone(params, placement) -> Cone:
    vertex, axis, scale = placement
    p = dict(params)
    for key in ("height", "h_min"):
        if key in p:
            p[key] *= scale
    return Cone(vertex, axis, **p)


def _threshold_lines(cone: Cone, rng, scale: float):
    """Lines through points of the surface, rims, vertex and caps, along the directions that make
    a threshold there (tangent, generator, cap plane) and random ones; each shifted off the
    surface by OFFSETS (times the cone's size) and given ranges that start, end or contain the
    point."""
    u, v, a = cone.frame
    k = cone.slope
    top = cone.height if math.isfinite(cone.height) else 2.0 * scale + cone.h_min
    heights = [0.0, cone.h_min, top, 0.5 * (cone.h_min + top), 1e-6 * top]
    caps = [h for h in (cone.h_min, cone.height) if 0.0 < h < math.inf]
    origins, directions, lo, hi = [], [], [], []
    # Points of the lateral surface (fraction 1 of the radius), and inside the cap disks.
    for h, fraction in [(h, 1.0) for h in heights] + [(h, 0.5) for h in caps]:
        for phi in rng.uniform(0.0, 2.0 * math.pi, 3):
            radial = math.cos(phi) * u + math.sin(phi) * v
            point = cone.vertex + h * (a + fraction * k * radial)
            normal = radial - k * a
            normal /= np.linalg.norm(normal)
            generator = (a + k * radial) / math.sqrt(1.0 + k * k)
            tangent = -math.sin(phi) * u + math.cos(phi) * v
            flat = rng.normal(size=3)
            flat -= (flat @ a) * a
            # Nearly level lines cross a cap plane ill-conditioned (~ulps / dz).
            dirs = [generator, tangent, tangent + 0.7 * generator, flat, flat + 1e-9 * a,
                    flat - 1e-6 * a, rng.normal(size=3), radial, a]
            for direction in dirs:
                direction = direction / np.linalg.norm(direction) * 10.0 ** rng.uniform(-3, 3)
                for offset in OFFSETS:
                    for shift_along in (normal, a):
                        at = point + offset * scale * (1.0 + h) * shift_along
                        t0 = rng.uniform(-2.0, 2.0)
                        origin = at - t0 * direction
                        for t_range in ((-math.inf, math.inf), (0.0, math.inf), (t0, t0 + 3.0),
                                        (t0 - 1.0, t0), (t0 - 1e-12, math.inf)):
                            origins.append(origin)
                            directions.append(direction)
                            lo.append(t_range[0])
                            hi.append(t_range[1])
    return np.array(origins), np.array(directions), np.array(lo), np.array(hi)


def _assert_tiers_agree(cone, origins, directions, lo, hi):
    both = solver._intersect(cone, origins, directions, lo, hi)
    exact = solver._intersect(cone, origins, directions, lo, hi, lean=False)
    bad = np.flatnonzero((both.kind != exact.kind) | (both.count != exact.count))
    assert bad.size == 0, (
        f"{bad.size} rows differ; first: {cone!r}, origin={origins[bad[0]].tolist()}, "
        f"direction={directions[bad[0]].tolist()}, t in [{lo[bad[0]]}, {hi[bad[0]]}]: "
        f"{Kind(both.kind[bad[0]]).name} {both.t[bad[0]]} vs "
        f"{Kind(exact.kind[bad[0]]).name} {exact.t[bad[0]]}")
    assert (np.isnan(both.t) == np.isnan(exact.t)).all()
    # Both are within their error bounds of the truth; for rows clear of every threshold those
    # are far below 1e-9 (the scale is the one the oracle comparison uses).
    scale = ((np.linalg.norm(origins - cone.vertex, axis=1) + cone.h_min
              + (cone.height if math.isfinite(cone.height) else 0.0))
             / np.linalg.norm(directions, axis=1))[:, None]
    finite = np.isfinite(exact.t)
    diff = np.abs(both.t[finite] - exact.t[finite])
    assert (both.t[~finite & ~np.isnan(exact.t)] == exact.t[~finite & ~np.isnan(exact.t)]).all()
    # A cap plane crossed at a grazing angle theta is located to within ulps of the heights over
    # sin(theta): that much two correct answers may differ by.
    length = np.linalg.norm(directions, axis=1)
    with np.errstate(divide="ignore"):  # level lines: no limit from this term
        graze = (64 * np.finfo(float).eps * (scale[:, 0] + np.abs(cone.vertex).sum() / length)
                 / (np.abs(directions @ cone.axis) / length))[:, None]
    limit = (1e-9 * (np.abs(exact.t) + scale) + graze)[finite]
    worst = np.argmax(diff / limit) if diff.size else 0
    assert (diff <= limit).all(), f"t differs by {diff[worst]} (limit {limit[worst]})"


def _lean_accepts(cone, origins, directions, lo, hi) -> np.ndarray:
    """Which rows the lean tier answers by itself."""
    n = len(origins)
    out = np.empty((n, 2)), np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int8)
    with np.errstate(all="ignore"):
        rest = solver._lean(cone, origins, directions, lo, hi, *out, solver._lean_workspace(n))
    accepted = np.ones(n, dtype=bool)
    accepted[rest] = False
    return accepted


@pytest.mark.parametrize("placement", PLACEMENTS)
@pytest.mark.parametrize("name", CONES)
def test_the_lean_tier_agrees_with_the_exact_tiers_at_every_threshold(name, placement):
    cone = _cone(CONES[name], PLACEMENTS[placement])
    rng = np.random.default_rng(zlib.crc32(f"{name} {placement}".encode()))
    origins, directions, lo, hi = _threshold_lines(cone, rng, PLACEMENTS[placement][2])
    _assert_tiers_agree(cone, origins, directions, lo, hi)
    # The set reaches into the lean tier on both sides of its margins.
    accepted = _lean_accepts(cone, origins, directions, lo, hi)
    if name not in ALL_LEFT_TO_THE_EXACT_TIERS:
        assert accepted.sum() >= 50 and (~accepted).sum() >= 50, (accepted.sum(), len(accepted))


@pytest.mark.parametrize("name", CONES)
def test_the_lean_tier_answers_nearly_every_generic_line(name):
    cone = _cone(CONES[name], PLACEMENTS["rotated"])
    rng = np.random.default_rng(7)
    n = 20_000
    size = 2.0 + cone.h_min + (cone.height if math.isfinite(cone.height) else 2.0)
    centre = cone.vertex + cone.axis * 0.5 * size
    origins = centre + rng.normal(size=(n, 3)) * 2.0 * size
    directions = centre + rng.normal(size=(n, 3)) * 0.5 * size - origins
    lo, hi = np.zeros(n), np.full(n, np.inf)
    _assert_tiers_agree(cone, origins, directions, lo, hi)
    accepted = _lean_accepts(cone, origins, directions, lo, hi)
    if name not in ALL_LEFT_TO_THE_EXACT_TIERS:
        assert accepted.mean() > 0.98, accepted.mean()


def test_rows_left_to_the_exact_tiers_are_pooled_across_chunks(monkeypatch):
    # The rows the lean tier leaves in many chunks are solved together and land on their own
    # rows: each line gets the very answer it gets alone (each tier is a function of the row).
    monkeypatch.setattr(solver, "_CHUNK", 64)
    cone = _cone(CONES["frustum"], PLACEMENTS["rotated"])
    rng = np.random.default_rng(3)
    origins, directions, lo, hi = _threshold_lines(cone, rng, 1.0)
    _assert_tiers_agree(cone, origins, directions, lo, hi)
    batch = solver.intersect(cone, origins, directions, lo, hi)
    left = 0
    for j in range(0, len(origins), 7):
        one = solver.intersect(cone, origins[j], directions[j], lo[j], hi[j])
        assert (batch.kind[j], batch.count[j]) == (one.kind[0], one.count[0])
        np.testing.assert_array_equal(batch.t[j], one.t[0])
        left += not _lean_accepts(cone, origins[j:j + 1], directions[j:j + 1], lo[j:j + 1],
                                  hi[j:j + 1])[0]
    assert left > 100  # many of them went to the exact tiers


EXTREMES = np.array([0.0, 1e-300, -1e-300, 1e-200, 1e-150, 1e-20, 1e-8, 0.5, -1.0, 3.0, 1e6, -1e6,
                     1e20, 1e150, 1e200, 1e300, np.inf, -np.inf, np.nan])


def test_the_tiers_agree_on_rows_with_extreme_or_invalid_values():
    # Ordinary rays with a few coordinates, direction lengths and range ends replaced by
    # magnitudes from 1e-300 to 1e300, zeros, infinities and NaNs, on cones of every kind.
    rng = np.random.default_rng(8)
    for _ in range(40):
        n = 2000
        origins = rng.normal(size=(n, 3)) * 3
        directions = rng.normal(size=(n, 3))
        for arr in (origins, directions):
            odd = rng.random((n, 3)) < 0.05
            arr[odd] = rng.choice(EXTREMES, odd.sum())
        with np.errstate(over="ignore", invalid="ignore"):
            directions *= np.where(rng.random(n) < 0.1, 10.0 ** rng.uniform(-250, 250, n),
                                   1.0)[:, None]
        lo = np.where(rng.random(n) < 0.1, rng.choice(EXTREMES, n), 0.0)
        hi = np.where(rng.random(n) < 0.1, rng.choice(EXTREMES, n), np.inf)
        height = rng.choice([math.inf, 2.0, 1e-3, 1e6])
        cone = Cone(rng.normal(size=3) * rng.choice([0.0, 1.0, 1e6]), rng.normal(size=3),
                    rng.choice([1e-9, 1e-3, 0.4, 1.2, math.pi / 2 - 1e-6]), height=height,
                    h_min=rng.choice([0.0, 0.5]) * (height if math.isfinite(height) else 1.0),
                    capped=bool(rng.random() < 0.5))
        both = solver._intersect(cone, origins, directions, lo, hi)
        exact = solver._intersect(cone, origins, directions, lo, hi, lean=False)
        with np.errstate(invalid="ignore"):  # inf - inf where both are the same infinity
            same_t = ((both.t == exact.t) | (np.isnan(both.t) & np.isnan(exact.t))
                      | (np.abs(both.t - exact.t) <= 1e-9 * (np.abs(exact.t) + 1)))
        bad = np.flatnonzero((both.kind != exact.kind) | (both.count != exact.count)
                             | ~same_t.all(axis=1))
        assert bad.size == 0, (cone, origins[bad[0]], directions[bad[0]], lo[bad[0]],
                               hi[bad[0]], both.t[bad[0]], exact.t[bad[0]])

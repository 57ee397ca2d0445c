"""The mesh-cone fit on vertex arrays (no bpy): every Add › Mesh › Cone variant in any pose is
recognised with its exact cone, and anything else is refused with a reason."""

import math

import numpy as np
import pytest

from addon.conefit import NotACone, fit_cone
from addon.solver import Cone, Kind, intersect


def cone_mesh(n=32, radius1=1.0, radius2=0.0, depth=2.0, fill="NGON"):
    """Vertices, edges and per-edge face counts laid out like Blender's Add › Mesh › Cone."""
    verts, edges, faces = [], [], []

    def ring(radius, z):
        if radius == 0.0:
            verts.append((0.0, 0.0, z))
            return [len(verts) - 1]
        phi = 2 * np.pi * np.arange(n) / n
        start = len(verts)
        verts.extend(zip(radius * np.sin(phi), radius * np.cos(phi), np.full(n, z), strict=True))
        return list(range(start, start + n))

    rings = [ring(radius1, -depth / 2), ring(radius2, depth / 2)]
    filled = fill != "NOTHING"
    for idx in rings:
        if len(idx) > 1:
            edges += [(idx[i], idx[(i + 1) % n]) for i in range(n)]
            faces += [2 if filled else 1] * n
    a, b = rings
    edges += [(a[i % len(a)], b[i % len(b)]) for i in range(n)]
    faces += [2] * n
    if fill == "TRIFAN":
        for idx, z in zip(rings, (-depth / 2, depth / 2), strict=True):
            if len(idx) > 1:
                verts.append((0.0, 0.0, z))
                edges += [(len(verts) - 1, i) for i in idx]
                faces += [2] * n
    return np.array(verts), np.array(edges), np.array(faces)


def posed(verts, seed=0, offset=(3.0, -40.0, 7.0), scale=1.7):
    """A random rotation, uniform scale and move baked in, stored as float32 (Ctrl+A)."""
    q = np.random.default_rng(seed).normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    out = (scale * verts @ rot.T + offset).astype(np.float32)
    return out.astype(np.float64), rot


VARIANTS = [(r1, r2) for r1, r2 in ((1.0, 0.0), (0.0, 1.5), (2.0, 0.5), (0.3, 3.0))]


@pytest.mark.parametrize("fill", ["NGON", "TRIFAN", "NOTHING"])
@pytest.mark.parametrize("radii", VARIANTS, ids=str)
@pytest.mark.parametrize("n", [3, 4, 7, 32, 512])
def test_every_add_cone_variant_fits_exactly_after_applied_transforms(n, radii, fill):
    r1, r2 = radii
    depth, scale = 2.5, 1.7
    verts, edges, faces = cone_mesh(n, r1, r2, depth, fill)
    moved, rot = posed(verts, seed=n, scale=scale)
    fit = fit_cone(moved, edges, faces)
    assert fit.sides == n
    assert fit.capped == (fill != "NOTHING")
    assert fit.angle == pytest.approx(math.atan2(abs(r1 - r2), depth), rel=1e-6)
    big, small = max(r1, r2), min(r1, r2)
    height = scale * depth * big / (big - small)
    assert fit.height == pytest.approx(height, rel=1e-6)
    assert fit.h_min == pytest.approx(height * small / big, rel=1e-6, abs=1e-6)
    assert fit.radius == pytest.approx(scale * big, rel=1e-6)
    towards_small = np.sign(r1 - r2) * rot[:, 2]  # ring 2 sits at +z
    np.testing.assert_allclose(fit.axis, -towards_small, atol=1e-6)


@pytest.mark.parametrize("n, radii, depth, fill", [
    (5, (1.516657188276003, 0.0), 0.010108724454641026, "NGON"),  # slope 150
    (6, (12.228815491799319, 0.11351147379837531), 0.026161281172216815, "NGON"),  # slope 463
    (113, (36.53513093197622, 0.0), 0.02058544557709133, "TRIFAN"),  # slope 1775
])
def test_a_flat_cone_keeps_its_rings_in_its_cap_planes(n, radii, depth, fill):
    # From random scenes, stored as float32 as Blender stores them: the apex-to-centre direction
    # of a cone far wider than high is off by ulps / height, which tilts the cap by ulps times
    # the slope at the rim (25 ulps for the first); the rings' own plane is known to ulps.
    verts, edges, faces = cone_mesh(n, *radii, depth, fill)
    stored = verts.astype(np.float32).astype(np.float64)
    fit = fit_cone(stored, edges, faces)
    ulp = np.spacing(np.float32(np.abs(stored).max()))
    heights = (stored - fit.vertex) @ fit.axis
    rings = [heights[np.isclose(stored[:, 2], z) & (np.hypot(*stored[:, :2].T) > 0)]
             for z in (-depth / 2, depth / 2)]
    big = 0 if radii[0] > radii[1] else 1
    assert np.abs(rings[big] - fit.height).max() <= 2 * ulp
    if radii[1 - big] > 0:
        assert np.abs(rings[1 - big] - fit.h_min).max() <= 2 * ulp
    np.testing.assert_allclose(fit.axis, [0, 0, -1 if big == 0 else 1], atol=1e-7)


@pytest.mark.parametrize("n, radius2", [(7, 0.0), (31, 0.0), (33, 0.4)])
def test_a_line_in_the_plane_of_a_base_ring_lies_across_its_cap(n, radius2):
    # A cone standing on z = 0 (Add › Mesh › Cone moved up by half its depth and applied,
    # Geometry Nodes' Mesh Cone) holds its base ring in z = 0 to the last bit, but an odd
    # number of sides puts the ring's mean ulps off the axis: the apex-to-mean direction tilted
    # the cap through z = 0, and edges on the ground across the base crossed it mid-base or
    # missed the cone.
    verts, edges, faces = cone_mesh(n, 1.0, radius2)
    stored = (verts + np.array([0.0, 0.0, 1.0])).astype(np.float32).astype(np.float64)
    assert (stored[:n, 2] == 0.0).all()
    fit = fit_cone(stored, edges, faces)
    cone = Cone(fit.vertex, fit.axis, fit.angle, fit.height, fit.h_min, fit.capped)
    y = np.linspace(-0.8, 0.8, 9)
    origins = np.stack([np.full(9, -3.0), y, np.zeros(9)], axis=1)
    directions = np.stack([np.full(9, 6.1), np.full(9, 0.01), np.zeros(9)], axis=1)
    hits = intersect(cone, origins, directions, 0.0, 1.0)
    assert (hits.kind == Kind.SEGMENT).all()
    # The chord's ends are on the base's rim (the polygon's vertices are within 1e-7 of it).
    np.testing.assert_allclose(np.hypot(*hits.points[..., :2].T), 1.0, atol=1e-6)


@pytest.mark.parametrize("n", [3, 4, 5, 8])
@pytest.mark.parametrize("offset", [0.0, 1000.0])
def test_a_slender_cone_of_few_sides_keeps_its_axis_in_32_bits(n, offset):
    # A plane through 3 rounded points fits them exactly, and through 4 nearly: their spread
    # about it said the ring's normal was known exactly, and the axis took it alone, 100 times
    # worse than the apex-to-centre direction of a slender cone (the rim moved 1e-5 of 0.1).
    rng = np.random.default_rng(n)
    verts, edges, faces = cone_mesh(n, 0.1, 0.0, 10.0)
    worst = 0.0
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        stored = (verts @ q.T + offset).astype(np.float32).astype(np.float64)
        axis = fit_cone(stored, edges, faces).axis
        truth = q @ np.array([0.0, 0.0, -1.0])
        worst = max(worst, float(np.linalg.norm(np.cross(axis, truth))))
    # The apex's and the centre's own rounding over the height: a few ulps of the coordinates.
    ulp = float(np.spacing(np.float32(offset + 10.0)))
    assert worst * 10.0 < 8.0 * ulp


def test_default_cone_has_blenders_apex_and_axis():
    fit = fit_cone(*cone_mesh())
    np.testing.assert_allclose(fit.vertex, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(fit.axis, [0, 0, -1], atol=1e-12)
    assert (fit.height, fit.h_min, fit.radius) == pytest.approx((2.0, 0.0, 1.0))


def test_cone_with_isotropic_vertex_covariance_is_still_found():
    # For one depth the covariance of the vertices is a multiple of the identity, so its
    # eigenvectors say nothing about the axis; the ring-plane candidates must find it.
    def spread(depth):
        v = cone_mesh(8, 1.0, 0.0, depth)[0]
        w = np.linalg.eigvalsh(np.cov(v.T))
        return w[2] - w[0] if abs(w[2] - w[1]) > abs(w[1] - w[0]) else w[0] - w[2]

    lo, hi = 0.1, 10.0
    assert np.sign(spread(lo)) != np.sign(spread(hi))
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if np.sign(spread(mid)) == np.sign(spread(lo)) else (lo, mid)
    verts, edges, faces = cone_mesh(8, 1.0, 0.0, lo)
    assert np.ptp(np.linalg.eigvalsh(np.cov(verts.T))) < 1e-9
    fit = fit_cone(posed(verts, seed=3)[0], edges, faces)
    assert fit.angle == pytest.approx(math.atan2(1.0, lo), rel=1e-6)


def refuses(reason, verts, edges, faces):
    with pytest.raises(NotACone, match=reason):
        fit_cone(verts, edges, faces)


@pytest.mark.parametrize("which", [0, 5, 32])
def test_one_vertex_moved_by_1e_3_of_the_size_is_not_a_cone(which):
    verts, edges, faces = cone_mesh()
    # The apex (32) moved along the axis is just a taller cone; sideways it is oblique.
    for direction in np.eye(3)[:2] if which == 32 else np.eye(3):
        bent = verts.copy()
        bent[which] += 2e-3 * direction
        with pytest.raises(NotACone):
            fit_cone(bent, edges, faces)


@pytest.mark.parametrize(("moved", "coordinate", "step", "reason"), [
    ([5], 2, 3e-5, "a vertex lies"), ([0], 2, -3e-5, "a vertex lies"),
    ([5, 6], 2, 3e-5, "two vertices lie"), ([32], 0, 3e-5, "a vertex lies")],
    ids=["ring vertex up", "ring vertex down", "two ring vertices up", "apex sideways"])
def test_a_vertex_moved_just_past_the_tolerance_is_named_as_off_its_ring(moved, coordinate, step,
                                                                         reason):
    verts, edges, faces = cone_mesh()
    # 3e-5 is twice the tolerance of this cone (4e-6 of its size and extent): a ring vertex
    # moved along the axis, or the apex sideways, stands at a height of its own, on either
    # side of its ring (the other ring vertices, checked first, would say "not regular").
    bent = verts.copy()
    bent[moved, coordinate] += step
    refuses(f"^{reason} off the rings and the axis$", bent, edges, faces)


def test_float32_noise_far_from_the_origin_is_still_a_cone():
    verts, edges, faces = cone_mesh(64, 1.0, 0.25)
    fit = fit_cone(posed(verts, seed=9, offset=(1000.0, -2000.0, 500.0))[0], edges, faces)
    assert fit.sides == 64


@pytest.mark.parametrize("fill", ["NGON", "TRIFAN", "NOTHING"])
@pytest.mark.parametrize(("radii", "offset"), [
    ((1e-4, 1e-4 / 3), (3.0, -7.0, 11.0)),  # a 0.1 mm frustum 13 m out
    ((0.01, 0.003), (300.0, 0.0, 900.0)),  # 1 cm, about a kilometre out
    ((1.0, 1e-5), (0.0, 0.0, 0.0)),  # radius 2 not quite 0: a frustum with a needle's end
], ids=["0.1mm far", "1cm very far", "tiny radius2"])
def test_a_small_ring_within_the_tolerance_of_the_axis_is_still_a_ring(radii, offset, fill):
    # 32-bit storage far from the origin makes the tolerance larger than the small ring: its
    # vertices read as "extra vertices on the axis" and the frustum as no cone at all.
    r1, r2 = radii
    verts, edges, faces = cone_mesh(32, r1, r2, 2 * r1, fill)
    moved, rot = posed(verts, seed=4, offset=offset, scale=1.0)
    fit = fit_cone(moved, edges, faces)
    assert (fit.sides, fit.capped) == (32, fill != "NOTHING")
    assert fit.angle == pytest.approx(math.atan2(r1 - r2, 2 * r1), rel=1e-3)
    assert fit.radius == pytest.approx(r1, rel=1e-3)
    assert fit.h_min > 0.0
    np.testing.assert_allclose(fit.axis, -rot[:, 2], atol=1e-3)  # big ring 1 at -z


def test_cylinder_is_not_a_cone():
    refuses("cylinder", *cone_mesh(16, 1.0, 1.0))


def test_a_cone_mirrored_onto_itself_is_not_called_a_cylinder_alone():
    # Mirror Z about the centre puts each apex on the other cone's base centre: two rings of
    # equal radii, which the message called "a cylinder" and nothing else.
    verts, edges, faces = cone_mesh(16)
    mirrored = np.vstack([verts, verts * [1.0, 1.0, -1.0]])
    refuses("mirrored", mirrored, np.vstack([edges, edges + len(verts)]),
            np.concatenate([faces, faces]))


def test_non_uniform_scale_applied_makes_it_elliptic_not_a_cone():
    verts, edges, faces = cone_mesh()
    refuses("not", verts * [1.0, 1.3, 1.0], edges, faces)


def test_twisted_frustum_is_not_a_cone():
    verts, edges, faces = cone_mesh(12, 1.0, 0.5)
    c, s = math.cos(0.1), math.sin(0.1)
    top = verts[:, 2] > 0
    verts[top, :2] = verts[top, :2] @ np.array([[c, -s], [s, c]]).T
    refuses("twisted", verts, edges, faces)


def _swap_edge(edges, old, new):
    """edges with the edge old (a vertex pair, either way round) replaced by new."""
    edges = edges.copy()
    row = np.flatnonzero((np.sort(edges, axis=1) == sorted(old)).all(axis=1))
    assert len(row) == 1
    edges[row[0]] = new
    return edges


# The vertices alone made the cone: an edge turned across two side triangles (Rotate Edge)
# keeps every vertex where it was, but the side then cuts the cone short, and hits were marked
# on a surface the mesh does not have.
def test_a_frustum_whose_side_edge_turned_into_a_cap_chord_is_not_a_cone():
    n = 12
    verts, edges, faces = cone_mesh(n, 1.0, 0.5)
    bottom, top = list(range(n)), list(range(n, 2 * n))
    turned = _swap_edge(edges, (bottom[0], top[0]), (top[n - 1], top[1]))
    refuses("side faces do not join every ring vertex to the other ring", verts, turned, faces)


def test_a_frustum_side_edge_across_two_steps_is_not_a_cone():
    n = 12
    verts, edges, faces = cone_mesh(n, 1.0, 0.5)
    skewed = np.vstack([edges, [(0, n + 2)]])
    refuses("side faces join ring vertices that are not neighbours", verts, skewed,
            np.append(faces, 2))
    # Triangulated sides (diagonals one step round, either way) are the frustum still.
    for turn in (1, -1):
        diagonals = [(i, n + (i + turn) % n) for i in range(n)]
        fit = fit_cone(verts, np.vstack([edges, diagonals]), np.append(faces, [2] * n))
        assert fit.sides == n and fit.h_min > 0


def test_a_cone_whose_apex_edge_turned_into_a_base_chord_is_not_a_cone():
    n = 12
    verts, edges, faces = cone_mesh(n, 1.0, 0.0)
    turned = _swap_edge(edges, (0, n), (n - 1, 1))
    refuses("side faces do not join every ring vertex to the apex", verts, turned, faces)


def test_flat_polygon_is_not_a_cone():
    verts, edges, faces = cone_mesh(8, 1.0, 0.0)
    verts[8] = (0.0, 0.0, -1.0)  # the apex (after the 8 ring vertices) pulled into the base
    refuses("flat|axis", verts, edges, faces)


def test_base_only_partly_open_is_not_a_cone():
    verts, edges, faces = cone_mesh(8, 1.0, 0.0, fill="NGON")
    faces = faces.copy()
    faces[0] = 1  # one base edge lost its base face
    refuses("partly", verts, edges, faces)


def test_wire_cone_without_faces_is_not_a_cone():
    verts, edges, faces = cone_mesh(8)
    refuses("no faces", verts, edges, np.zeros_like(faces))


def test_degenerate_vertex_sets_are_not_cones():
    refuses("fewer than 4", np.zeros((3, 3)), np.zeros((0, 2), int), np.zeros(0, int))
    refuses("coincide", np.ones((5, 3)), np.zeros((0, 2), int), np.zeros(0, int))
    verts, edges, faces = cone_mesh(8)
    verts[2, 0] = np.nan
    refuses("non-finite", verts, edges, faces)


def test_random_point_cloud_is_not_a_cone():
    verts = np.random.default_rng(1).normal(size=(200, 3))
    refuses("rings", verts, np.zeros((0, 2), int), np.zeros(0, int))

"""Recognise a right circular cone or frustum in mesh vertices (pure numpy, no bpy).

What Add › Mesh › Cone makes, in any orientation (Ctrl+A bakes rotation, scale and location
into the vertices), is: one or two rings of n >= 3 vertices, each a regular n-gon in a plane
across the axis, the two aligned vertex for vertex, plus up to three vertices ON the axis (the
apex when one radius is 0, and a centre per base for end_fill_type TRIFAN). So:

1. The centroid of all vertices lies on the axis (a regular polygon's centroid is its centre).
2. The axis direction is an eigenvector of the vertices' covariance (the set is symmetric
   under rotation by 2π/n about the axis, so the covariance is too). When the covariance is
   isotropic any direction is an eigenvector; then a ring's plane normal is tried as well: ring
   vertices share their distance from the centroid, so each equal-distance group is a ring
   candidate.
3. For a candidate axis every vertex is either on the axis or on a ring: the rings are checked
   for being planar, circular, regular and aligned, within a tolerance made for 32-bit vertex
   storage (a few float32 ulps of the coordinates) yet far below real deformation.
4. The cone is then measured from the ring centres and the apex (float64 means of float32 data).

The polygon is inscribed: the cone's base radius is the ring's circumradius.
"""

from dataclasses import dataclass

import numpy as np

# float32 keeps ~6e-8 of each coordinate; applied transforms add a few roundings. 4e-6 of
# (size + distance from the origin) is ~30 ulps, far below a deformation of 1e-3 of the size.
RELATIVE_TOLERANCE = 4e-6
# More sides than this is no modelling cone; rejecting early keeps big line meshes cheap.
MAX_VERTICES = 2 * 65536 + 2


class NotACone(Exception):
    """The object is not a cone; str(exc) says why."""


class BadCone(NotACone):
    """The object is a cone the add-on cannot use (flat spot, singular transform...)."""


@dataclass
class ConeFit:
    vertex: np.ndarray  # apex, local space (beyond the small ring for a frustum)
    axis: np.ndarray  # unit, from the apex into the cone
    angle: float  # half-angle, radians
    height: float  # apex to the large base
    h_min: float  # apex to the small base (0 for a full cone)
    radius: float  # large base radius (circumradius of its ring)
    sides: int
    capped: bool


def _clusters(values, tol):
    """Labels grouping sorted-adjacent values closer than tol (1-D single linkage)."""
    order = np.argsort(values, kind="stable")
    breaks = np.diff(values[order]) > tol
    labels = np.empty(len(values), dtype=np.int64)
    labels[order] = np.concatenate(([0], np.cumsum(breaks)))
    return labels


def _candidate_axes(d, tol):
    """Unit directions worth trying as the axis, the most likely first."""
    w, vecs = np.linalg.eigh(d.T @ d)
    # The axis eigenvalue is the one apart from the (equal) pair.
    if w[1] - w[0] >= w[2] - w[1]:
        candidates = [vecs[:, 0], vecs[:, 2], vecs[:, 1]]
    else:
        candidates = [vecs[:, 2], vecs[:, 0], vecs[:, 1]]
    dist = np.linalg.norm(d, axis=1)
    labels = _clusters(dist, tol)
    for label in range(labels.max() + 1):
        group = d[labels == label]
        if len(group) >= 3:
            centred = group - group.mean(axis=0)
            candidates.append(np.linalg.svd(centred, full_matrices=False)[2][-1])
    return candidates


def _ring_angles(radial, axis):
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return np.arctan2(radial @ e2, radial @ e1)


def _check_ring(h, rho, phi, tol):
    """Raise unless the ring is planar, circular and a regular polygon; return its phase."""
    n = len(h)
    if np.ptp(h) > tol:
        raise NotACone("a ring is not planar")
    radius = rho.mean()
    if np.abs(rho - radius).max() > tol:
        raise NotACone("a ring is not circular")
    steps = np.diff(np.sort(phi), append=np.sort(phi)[0] + 2 * np.pi)
    if np.abs(steps - 2 * np.pi / n).max() * radius > tol:
        raise NotACone("a ring is not a regular polygon")
    return np.exp(1j * n * phi).mean()


def _blurred_ring(h, rho, on_axis, tol):
    """on_axis without the vertices of a ring narrower than tol.

    Such a ring (the small end of a small frustum far from the origin, where 32-bit storage
    makes tol larger than its radius) is within tol of the axis. Add › Mesh › Cone puts at most
    one vertex on the axis at a height (the apex or a base centre): three or more at one
    height are a ring, and one of them is a centre when they are one more than the other ring.
    """
    axis_rows = np.flatnonzero(on_axis)
    if len(axis_rows) < 3:
        return on_axis
    groups = _clusters(h[axis_rows], tol)
    counts = np.bincount(groups)
    if counts.max() < 3:
        return on_axis
    others = int((~on_axis).sum())
    on_axis = on_axis.copy()
    for group in np.flatnonzero(counts >= 3):
        rows = axis_rows[groups == group]
        if len(rows) == others + 1:
            rows = rows[rows != rows[np.argmin(rho[rows])]]
        on_axis[rows] = False
    return on_axis


def _fit_axis(v, c, axis, tol):
    """The cone structure for one candidate axis: (rings, axis points) or NotACone."""
    d = v - c
    h = d @ axis
    radial = d - h[:, None] * axis
    rho = np.linalg.norm(radial, axis=1)
    on_axis = _blurred_ring(h, rho, rho <= tol, tol)
    ring_rows = np.flatnonzero(~on_axis)
    if len(ring_rows) == 0:
        raise NotACone("all vertices lie on a line")
    labels = _clusters(h[ring_rows], tol)
    if labels.max() > 1:
        raise NotACone("vertices are not on one or two rings around an axis")
    fewest = np.bincount(labels).min()
    if fewest < 3:
        # Add › Mesh › Cone makes rings of 3 or more: these are vertices moved off their ring
        # (or the apex off the axis) by more than the tolerance. Said before the other ring is
        # checked, which lacks them (and would read as "not a regular polygon").
        raise NotACone(("a vertex lies" if fewest == 1 else "two vertices lie")
                       + " off the rings and the axis")
    phi = _ring_angles(radial[ring_rows], axis)
    rings, phases = [], []
    for label in range(labels.max() + 1):
        rows = ring_rows[labels == label]
        sel = labels == label
        phases.append(_check_ring(h[rows], rho[rows], phi[sel], tol))
        rings.append(rows)
    if len(rings) == 2:
        if len(rings[0]) != len(rings[1]):
            raise NotACone("the two rings have different vertex counts")
        n = len(rings[0])
        # The twist is how far the small ring's vertices are turned from their places: its
        # angle (phase / n) times the small radius. Times a larger radius, the angle noise of
        # a small ring (its vertices' noise / its radius) read as a twist.
        small_radius = min(rho[rows].mean() for rows in rings)
        if abs(phases[0] - phases[1]) * small_radius / n > tol:
            raise NotACone("the two rings are twisted against each other")
        if abs(rho[rings[0]].mean() - rho[rings[1]].mean()) <= tol:
            # (Mirror Z on a cone about its centre makes such rings too: each apex on the other
            # cone's base centre.)
            raise NotACone("two rings of equal radii (a cylinder, or a cone mirrored onto "
                           "itself), not a cone")
    ring_heights = [h[rows].mean() for rows in rings]
    axis_rows = np.flatnonzero(on_axis)
    centres = {}
    apex = []
    for row in axis_rows:
        near = [i for i, hr in enumerate(ring_heights) if abs(h[row] - hr) <= tol]
        if near and near[0] not in centres:
            centres[near[0]] = row
        else:
            apex.append(row)
    if len(rings) == 1 and len(apex) != 1:
        raise NotACone("a flat polygon, no apex" if not apex else "extra vertices on the axis")
    if len(rings) == 2 and apex:
        raise NotACone("extra vertices on the axis")
    return rings, apex


def _ring_plane(ring, rounding):
    """(centre, unit normal, the mean square error of the vertices' heights over their plane,
    the variance of their distances from the centre) of a ring's vertices.

    A ring whose vertices share one coordinate bit for bit (a cone standing on z = 0, or on any
    level of its unturned frame) lies in that coordinate plane exactly: its normal is that axis
    with no error. Otherwise the heights' spread is divided by the degrees of freedom the plane
    leaves (a plane through 3 points fits them exactly, and 4 leave one), and never counted below
    32-bit rounding (rounding: its square), which a few points can hide."""
    centre = ring.mean(axis=0)
    centred = ring - centre
    exact = np.flatnonzero(np.ptp(ring, axis=0) == 0.0)
    if exact.size:
        normal = np.zeros(3)
        normal[exact[0]] = 1.0
        heights, spread = np.zeros(len(ring)), 0.0
    else:
        normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
        heights = centred @ normal
        free = len(ring) - 3
        spread = max(float(heights @ heights) / free if free else 0.0, rounding)
    radial = np.linalg.norm(centred - heights[:, None] * normal, axis=1)
    return centre, normal, spread, float(np.var(radial))


def _axis(along, normal, radius, along_spread, plane_spread):
    """The axis from along (apex to base centre, or between the ring centres) and the normal of
    the (large) ring, weighted by how well each is known.

    Both come from 32-bit vertices: along's direction is off by its ends' error / its length,
    the normal by the ring's heights over its plane / its radius, and each error is measured:
    along_spread is the variance of the rings' vertex distances from their centres (a centre
    off by e spreads them by about e; for an apex only 32-bit rounding), plane_spread the mean
    square error of the ring's heights over its plane (see _ring_plane). A flat cone's along
    alone tilts its cap by ulps times the slope at the rim (a cone of slope 150 missed its own
    cap by 25 ulps); and a ring whose vertices lie in one plane to the last bit (a cone
    standing on z = 0) has that plane for its cap, to the last bit, however far its mean lies
    from the axis (ulps, for an odd number of sides or a turn applied in 32 bits): an edge on
    the ground across the base lies across the cap, where a cap tilted by ulps was crossed
    mid-base or missed.
    """
    length = float(np.linalg.norm(along))
    normal = normal if normal @ along >= 0 else -normal
    # along / length and normal weighted by the inverses of their squared errors.
    axis = along * length * plane_spread + normal * radius**2 * along_spread
    return axis / np.linalg.norm(axis)


def _measure(v, rings, apex):
    """Cone parameters from ring centres and the apex, in float64."""
    # An apex (or a centre) stored in 32 bits is off by up to half an ulp of its coordinates.
    rounding = (0.5 * np.spacing(np.float32(np.abs(v).max()))) ** 2
    planes = [_ring_plane(v[rows], rounding) for rows in rings]
    centres = [plane[0] for plane in planes]
    if apex:
        vertex = v[apex[0]]
        _, normal, plane_spread, radial_spread = planes[0]
        radius = float(np.linalg.norm(v[rings[0]] - centres[0], axis=1).mean())
        axis = _axis(centres[0] - vertex, normal, radius, radial_spread + rounding, plane_spread)
        height = float((centres[0] - vertex) @ axis)
        return vertex, axis, float(np.arctan2(radius, height)), height, 0.0, radius
    radii = [float(np.linalg.norm(v[rows] - ctr, axis=1).mean()) for rows, ctr in
             zip(rings, centres, strict=True)]
    big, small = (0, 1) if radii[0] > radii[1] else (1, 0)
    towards_small = _axis(centres[small] - centres[big], planes[big][1], radii[big],
                          planes[big][3] + planes[small][3] + rounding, planes[big][2])
    length = float((centres[small] - centres[big]) @ towards_small)
    height = radii[big] * length / (radii[big] - radii[small])
    vertex = centres[big] + height * towards_small
    angle = float(np.arctan2(radii[big] - radii[small], length))
    return vertex, -towards_small, angle, height, height - length, radii[big]


def _check_sides(v, c, axis, rings, apex, edges):
    """Raise unless the side's edges are a cone's: each ring vertex joined to the apex, or to
    the other ring, and there only to vertices at most one step around the axis away.

    The vertices alone do not make the cone: an edge turned (Rotate Edge) across two side
    triangles keeps them all where they were, but the faces then cut the cone short, and hits
    were marked on a surface the mesh does not have."""
    a, b = edges.T
    if len(rings) == 1:
        ring = rings[0]
        joined = np.concatenate([b[a == apex[0]], a[b == apex[0]]])
        if not np.isin(ring, joined).all():
            raise NotACone("side faces do not join every ring vertex to the apex")
        return
    ring_of = np.full(len(v), -1)
    ring_of[rings[0]], ring_of[rings[1]] = 0, 1
    across = (ring_of[a] >= 0) & (ring_of[b] >= 0) & (ring_of[a] != ring_of[b])
    if not np.isin(np.concatenate(rings), edges[across]).all():
        raise NotACone("side faces do not join every ring vertex to the other ring")
    d = v - c
    phi = _ring_angles(d - np.outer(d @ axis, axis), axis)
    turn = np.abs(np.angle(np.exp(1j * (phi[a[across]] - phi[b[across]]))))
    # (The rings are aligned, not twisted: a side edge turns by 0 or by one step.)
    if np.any(turn > 1.5 * 2 * np.pi / len(rings[0])):
        raise NotACone("side faces join ring vertices that are not neighbours")


def _capped(rings, edges, edge_faces):
    """True for a closed surface, False when exactly the ring edges are open."""
    if len(edge_faces) == 0 or edge_faces.max() == 0:
        raise NotACone("no faces")
    if edge_faces.max() > 2:
        raise NotACone("non-manifold edges")
    if edge_faces.min() == 0:
        raise NotACone("loose edges")
    open_edges = edges[edge_faces == 1]
    if len(open_edges) == 0:
        return True
    ring_vertices = np.concatenate(rings)
    if len(open_edges) == len(ring_vertices) and np.array_equal(
        np.unique(open_edges), np.unique(ring_vertices)
    ):
        return False
    raise NotACone("a base is only partly filled")


def _weld(v, edges, edge_faces):
    """Vertices with identical coordinates as one vertex, and the edges they then share as one
    edge using the faces of all of them.

    Edge Split (the modifier or the operator), Rip and imports that give every face its own
    vertices copy the coordinates bit for bit: the surface is the same cone, only its seams
    are cut in the data (each side an edge of one face, which would read as an open base).
    """
    # + 0.0 turns -0.0 into 0.0: np.unique compares the rows' bytes.
    unique, inverse = np.unique(v + 0.0, axis=0, return_inverse=True)
    if len(unique) == len(v):
        return v, edges, edge_faces
    ends = np.sort(inverse.reshape(-1)[edges], axis=1)
    if (ends[:, 0] == ends[:, 1]).any():
        raise NotACone("zero-length edges")
    welded, which = np.unique(ends, axis=0, return_inverse=True)
    faces = np.bincount(which.reshape(-1), weights=edge_faces, minlength=len(welded))
    return unique, welded, faces.astype(np.int64)


def fit_cone(verts, edges, edge_faces):
    """Fit a cone to a mesh.

    verts (V, 3) local coordinates; edges (E, 2) vertex indices; edge_faces (E,) the number of
    faces using each edge. Vertices at the same coordinates count as one (_weld). Returns a
    ConeFit or raises NotACone(reason).
    """
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    if len(v) < 4:
        raise NotACone("fewer than 4 vertices")
    if len(v) > MAX_VERTICES:
        raise NotACone("too many vertices for a cone")
    if not np.isfinite(v).all():
        raise NotACone("non-finite vertex coordinates")
    size = float(np.linalg.norm(np.ptp(v, axis=0)))
    if size == 0.0:
        raise NotACone("all vertices coincide")
    v, edges, edge_faces = _weld(v, np.asarray(edges, dtype=np.int64).reshape(-1, 2),
                                 np.asarray(edge_faces, dtype=np.int64).reshape(-1))
    if len(v) < 4:
        raise NotACone("fewer than 4 distinct vertices")
    # Said before the rings are looked for: a stray vertex read as "not on one or two rings".
    if len(edges) and len(np.unique(edges)) < len(v):
        raise NotACone("loose vertices")
    tol = RELATIVE_TOLERANCE * (size + float(np.abs(v).max()))
    c = v.mean(axis=0)
    d = v - c
    if len(np.unique(_clusters(np.linalg.norm(d, axis=1), tol))) > 5:
        raise NotACone("vertices are not on one or two rings around an axis")
    first_error = None
    for axis in _candidate_axes(d, tol):
        try:
            rings, apex = _fit_axis(v, c, axis / np.linalg.norm(axis), tol)
            break
        except NotACone as exc:
            first_error = first_error or exc
    else:
        raise first_error
    _check_sides(v, c, axis / np.linalg.norm(axis), rings, apex, edges)
    capped = _capped(rings, edges, edge_faces)
    vertex, axis, angle, height, h_min, radius = _measure(v, rings, apex)
    return ConeFit(vertex, axis, angle, height, h_min, radius, len(rings[0]), capped)

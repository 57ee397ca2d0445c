"""A high-precision reference for the solver, written independently of it.

Float inputs are taken as exact and everything is computed with mpmath at 60 digits, so rounding
plays no part in its decisions (a quantity is zero when it is below 1e-45 of its scale). It finds
the solid's interval differently from the solver: instead of intersecting intervals it collects
every boundary point (lateral roots in the height range, cap crossings inside their disks) and,
the solid being convex, takes their hull.

`solve` returns (kind, ts, near, spreads): kind a Kind value, ts the sorted hit parameters (two
for a SEGMENT), near=True when some decision was close to flipping (within 1e-10 of the
quantity's scale, or within what about 1e4 ulps of error in the float inputs can move it), and
for each t its spread: how far those 1e4 ulps move it (its conditioning; 0 for a range end).
A float solver may honestly decide near cases either way, so the random comparison skips them;
the named tests in test_solver.py pin down the exactly degenerate ones.
"""

from __future__ import annotations

import math

import mpmath as mp

from addon.solver import Kind

mp.mp.dps = 60
_ZERO = mp.mpf("1e-45")
_NEAR = mp.mpf("1e-10")
_ULPS = mp.mpf("1e-12")  # about 1e4 ulps of a float64


def _vec(v):
    return [mp.mpf(float(x)) for x in v]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a):
    return mp.sqrt(_dot(a, a))


def _bound(t):
    return mp.mpf(float(t)) if math.isfinite(t) else (mp.inf if t > 0 else -mp.inf)


class _Near:
    """Zero tests that also record when a value is merely small."""

    def __init__(self):
        self.flag = False

    def zero(self, value, scale, slack=0) -> bool:
        if abs(value) <= _ZERO * scale:
            return True
        if abs(value) <= _NEAR * scale + slack:
            self.flag = True
        return False

    def close(self, a, b, scale, slack=0) -> None:
        if mp.isfinite(a) and mp.isfinite(b) and a != b:
            self.zero(a - b, scale, slack)


def solve(vertex, axis, angle, height, h_min, capped, origin, direction, t_min, t_max):
    near = _Near()
    V, P, D = _vec(vertex), _vec(origin), _vec(direction)
    a = _vec(axis)
    a = [x / _norm(a) for x in a]
    k = mp.tan(mp.mpf(float(angle)))
    k2 = k * k
    H = mp.inf if math.isinf(height) else mp.mpf(float(height))
    hm = mp.mpf(float(h_min))
    lo_t, hi_t = _bound(t_min), _bound(t_max)

    # Parameters are measured from a base point on the line (t = s + tau), an exact
    # re-parametrisation chosen so that the scales below describe the geometry, not where P
    # happens to be: the point closest to the vertex, then the extremum of F (as the solver).
    dd = _dot(D, D)
    nd = mp.sqrt(dd)
    rel = [P[i] - V[i] for i in range(3)]
    s = -_dot(rel, D) / dd
    g1 = _dot(a, D)
    Dp = [D[i] - g1 * a[i] for i in range(3)]
    c2 = k2 * g1 * g1 - _dot(Dp, Dp)
    m2 = k2 * g1 * g1 + _dot(Dp, Dp)

    def coefficients(base):
        rel_ = [P[i] - V[i] + base * D[i] for i in range(3)]
        g0_ = _dot(a, rel_)
        qp_ = [rel_[i] - g0_ * a[i] for i in range(3)]
        return rel_, g0_, qp_, k2 * g1 * g0_ - _dot(Dp, qp_)

    rel, g0, qp, c1 = coefficients(s)
    c0 = k2 * g0 * g0 - _dot(qp, qp)
    # As the solver: the extremum only where the chord (or miss) is narrow against its
    # distance; from a far extremum the spreads below would blow up a well-conditioned root.
    if abs(c2) >= mp.mpf("1e-4") * m2 and abs(c1 * c1 - c0 * c2) < c1 * c1 / 4:
        s -= c1 / c2
        rel, g0, qp, c1 = coefficients(s)
    c0 = k2 * g0 * g0 - _dot(qp, qp)
    m1 = abs(k2 * g1 * g0) + abs(_dot(Dp, qp))
    m0 = k2 * g0 * g0 + _dot(qp, qp)
    # What ~1e4 ulps of the float inputs can move: lengths (lam), directions (mu, per unit).
    lam = _ULPS * (_norm(P) + _norm(V) + abs(s) * nd)
    mu = _ULPS * nd
    grad_d = k2 * abs(g1) + _norm(Dp)
    grad_q = k2 * abs(g0) + _norm(qp)
    e2 = 2 * grad_d * mu
    e1 = grad_d * lam + grad_q * mu
    e0 = 2 * grad_q * lam
    size = _norm(rel) + hm + (H if mp.inf != H else 0)
    t_size = size / nd

    def h(tau):
        return g0 + tau * g1

    def rho(tau):
        return _norm([qp[i] + tau * Dp[i] for i in range(3)])

    def tau_close(x, y):
        near.close(x, y, t_size, lam / nd + spreads.get(x, 0) + spreads.get(y, 0))

    spreads = {}  # root -> how far 1e4 ulps of input error can move it (its conditioning)

    def conditioned(tau, spread):
        spreads[tau] = spread
        return tau

    def lateral(tau, slope):
        return conditioned(tau, (e0 + 2 * abs(tau) * e1 + tau * tau * e2) / abs(slope))

    # Lateral roots (tau, is_double) on the upper nappe; `generator` when the line lies on it.
    roots = []
    generator = False
    c2_zero = near.zero(c2, m2, e2)
    if c2_zero:
        if near.zero(c1, m1, e1):
            generator = near.zero(c0, m0, e0)
        else:
            roots.append((lateral(-c0 / (2 * c1), 2 * c1), False))
    else:
        disc = c1 * c1 - c0 * c2
        e_disc = 2 * abs(c1) * e1 + abs(c2) * e0 + abs(c0) * e2 + e1 * e1 + e0 * e2
        if near.zero(disc, abs(c1) * m1 + abs(c2) * m0 + abs(c0) * m2, e_disc):
            roots.append((conditioned(-c1 / c2, (e1 + abs(c1 / c2) * e2) / abs(c2)), True))
        elif disc > 0:
            sq = mp.sqrt(disc)
            roots.extend([(lateral((-c1 - sq) / c2, 2 * sq), False),
                          (lateral((-c1 + sq) / c2, 2 * sq), False)])
    # A decision about a root also moves with the root itself: its spread, times how fast the
    # quantity changes along the line.
    def moved(tau, rate):
        return spreads.get(tau, 0) * rate

    upper = []
    for tau, dbl in roots:
        ht = h(tau)
        near.zero(ht, size, lam + moved(tau, abs(g1)))  # which nappe a root near the vertex is on
        if ht >= 0 or abs(ht) <= _ZERO * size:
            upper.append((tau, dbl))

    def in_heights(tau):
        ht = h(tau)
        slack = lam + moved(tau, abs(g1))
        near.close(ht, hm, size, slack)
        if mp.inf != H:
            near.close(ht, H, size, slack)
        return hm - _ZERO * size <= ht <= H + _ZERO * size

    tau_lo, tau_hi = (lo_t - s) * 1, (hi_t - s) * 1

    def in_range(tau):
        tau_close(tau, tau_lo)
        tau_close(tau, tau_hi)
        slack = _ZERO * t_size
        return tau_lo - slack <= tau <= tau_hi + slack

    def result(kind, taus):
        return kind, [tau + s for tau in taus], near.flag, [spreads.get(t, 0) for t in taus]

    def clip_segment(ta, tb):
        ta, tb = max(ta, tau_lo), min(tb, tau_hi)
        tau_close(ta, tb)
        if tb < ta - _ZERO * t_size:
            return result(Kind.NONE, [])
        if tb <= ta + _ZERO * t_size:
            return result(Kind.CROSSING, [ta])
        return result(Kind.SEGMENT, [ta, tb])

    if generator:
        # The h >= 0 half of the generator line, within the heights.
        ends = [(max(hm, mp.mpf(0)) - g0) / g1,
                (H - g0) / g1 if mp.inf != H else (mp.inf if g1 > 0 else -mp.inf)]
        for end in ends:
            conditioned(end, (lam + abs(end) * mu) / abs(g1))
        return clip_segment(min(ends), max(ends))

    if not capped:
        hits, kinds = [], []
        for tau, dbl in upper:
            if in_heights(tau) and in_range(tau):
                hits.append(tau)
                kinds.append(Kind.TANGENT if dbl and c2 < 0 else Kind.CROSSING)
        return result(kinds[0] if hits else Kind.NONE, sorted(hits))

    # Solid: its boundary points, and whether it runs off to infinity along the line.
    cands = [tau for tau, _ in upper if in_heights(tau)]
    chord = None
    caps = ([hm] if hm > 0 else []) + ([H] if mp.inf != H else [])
    flat = near.zero(g1, nd, mu)  # parallel to the cap planes
    for hc in caps:
        if flat:
            near.close(g0, hc, size, lam)
            if g0 == hc:  # in the cap plane: the chord of the disk
                chord = [tau for tau, _ in upper]
            continue
        tau = (hc - g0) / g1
        conditioned(tau, (lam + abs(tau) * mu) / abs(g1))
        r = rho(tau)
        near.close(r, k * hc, size, lam + moved(tau, nd))
        if r <= k * hc:
            cands.append(tau)
    if chord is not None and len(chord) == 2 and chord[0] != chord[1]:
        return clip_segment(min(chord), max(chord))
    if not cands:
        return result(Kind.NONE, [])
    lo, hi = min(cands), max(cands)
    if mp.inf == H and ((not c2_zero and c2 > 0) or (c2_zero and c1 * g1 > 0)):
        lo, hi = (lo, mp.inf) if g1 > 0 else (-mp.inf, hi)
    tau_close(lo, hi)
    if hi - lo <= _ZERO * t_size:
        return result(Kind.TANGENT, [lo]) if in_range(lo) else result(Kind.NONE, [])
    hits = [tau for tau in (lo, hi) if mp.isfinite(tau) and in_range(tau)]
    return result(Kind.CROSSING if hits else Kind.NONE, hits)

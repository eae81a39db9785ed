"""Narrow phase of the contact-dynamics engine: gaps, normals and contact points of two grains.

Conventions (those of the store): for a pair (i, j) the normal n points from j to i, the gap g
is the distance between the two surfaces along n (negative: interpenetration), and the contact
point is the middle of the two surface points. Polygons are convex, counter-clockwise, given by
their lab-frame vertices ``wv[grain, k]`` (k < nv[grain]; the slots from nv[grain] to ``vmax``
repeat vertex 0); the outward normal of edge a → b is (b − a)ᵀ turned clockwise,
((b − a)_y, −(b − a)_x)/|b − a|.

- disk–disk: g = |x_i − x_j| − R_i − R_j, n = (x_i − x_j)/|x_i − x_j|; one point.
- polygon–disk: signed distance of the disk's centre to the polygon (closest point on the
  boundary, or the least-deep edge when the centre is inside); one point.
- polygon–polygon, by separating axes: the separation along the outward normal of an edge is the
  least signed distance of the other polygon's vertices to it; the edge of largest separation
  over both polygons is the *reference* edge (for convex polygons its separation is minus the
  penetration depth when they overlap, and a lower bound of the distance when they do not). The
  *incident* edge of the other polygon is the one whose normal is most opposed to the reference
  normal; it is clipped to the reference edge's extent. Each clipped end within the alert
  distance is a contact point: one point (vertex–edge) or two (edge–edge, e.g. a face resting
  flat), slot 0 the one first along the tangent ẑ × n. Degenerate cases: polygon j's edge is
  the reference only if it separates more than i's by a relative tolerance (no swap under a
  rotation of round-off size); two clipped ends closer than 1e-3 (R_i + R_j) are one point (a
  vertex at an edge's end); an empty clipping (corner facing corner, still apart) falls back to
  the closest features, one point at their exact distance.
- grain–wall: a disk gives one point; a polygon its two vertices nearest the wall (each kept
  if within the alert distance).
"""

import taichi as ti

BIG = 1e300
REFERENCE_TOL = 1e-6  # relative tolerance (× R_i + R_j) of the reference edge's choice
MERGE_TOL = 1e-3  # two contact points closer than this (× R_i + R_j) are one


@ti.func
def cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def edge_normal(a, b):
    e = b - a
    return ti.Vector([e[1], -e[0]]) / e.norm()


@ti.func
def disk_disk(xi, ri, xj, rj):
    d = xi - xj
    dist = d.norm()
    n = ti.Vector([1.0, 0.0])
    if dist > 0.0:
        n = d / dist
    g = dist - ri - rj
    return n, xj + (rj + 0.5 * g) * n, g


@ti.func
def polygon_disk(wv: ti.template(), wn: ti.template(), p, nvp, c, r):
    """Polygon p against a disk of centre c, radius r: (normal from the polygon to the disk,
    contact point, gap). ``wn[p, k]``: the outward unit normal of edge k (``edge_normal``)."""
    smax = -BIG
    kmax = 0
    for k in range(nvp):
        a = wv[p, k]
        s = (c - a).dot(wn[p, k])
        if s > smax:
            smax = s
            kmax = k
    n = wn[p, kmax]
    q = c - smax * n
    g = smax - r
    if smax > 0.0:  # centre outside: the closest boundary point
        best = BIG
        for k in range(nvp):
            a = wv[p, k]
            e = wv[p, (k + 1) % nvp] - a
            t = ti.min(ti.max((c - a).dot(e) / e.dot(e), 0.0), 1.0)
            y = a + t * e
            d2 = (c - y).dot(c - y)
            if d2 < best:
                best = d2
                q = y
        dist = ti.sqrt(best)
        n = (c - q) / dist
        g = dist - r
    return n, q + 0.5 * g * n, g


@ti.func
def max_separation(wv: ti.template(), wn: ti.template(), a, nva, b, cutoff, vmax: ti.template()):
    """Largest separation of polygon b from an edge of polygon a: (separation, edge). Stops at
    the first edge that separates them by more than ``cutoff`` (the pair is then apart, whatever
    the other edges give). The least distance of b's vertices runs over all ``vmax`` slots,
    unrolled: the slots past b's last vertex hold copies of vertex 0 (``place_vertices``), which
    leave the minimum as it is (measured: the narrow phase of the Tab. II polygons 0.85× the
    time of a loop over b's own vertices)."""
    best = -BIG
    kbest = 0
    for k in range(nva):
        p = wv[a, k]
        nk = wn[a, k]
        s = BIG
        for m in ti.static(range(vmax)):
            s = ti.min(s, (wv[b, m] - p).dot(nk))
        if s > best:
            best = s
            kbest = k
        if best > cutoff:
            break
    return best, kbest


@ti.func
def _clip(c1, c2, d1, d2):
    """Keep the part of segment c1–c2 where the signed distance d ≥ 0 (d1, d2 at its ends);
    returns (c1, c2, non-empty)."""
    ok = 1
    a = c1
    b = c2
    if d1 < 0.0 and d2 < 0.0:
        ok = 0
    elif d1 < 0.0:
        a = c1 + (c2 - c1) * (d1 / (d1 - d2))
    elif d2 < 0.0:
        b = c2 + (c1 - c2) * (d2 / (d2 - d1))
    return a, b, ok


@ti.func
def _closest_on_edges(wv: ti.template(), p, nvp, q, nvq):
    """Closest pair of points between the vertices of p and the edges of q: (distance², point
    on p, point on q)."""
    best = BIG
    a_best = wv[p, 0]
    b_best = wv[q, 0]
    for m in range(nvp):
        v = wv[p, m]
        for k in range(nvq):
            a = wv[q, k]
            e = wv[q, (k + 1) % nvq] - a
            t = ti.min(ti.max((v - a).dot(e) / e.dot(e), 0.0), 1.0)
            y = a + t * e
            d2 = (v - y).dot(v - y)
            if d2 < best:
                best = d2
                a_best = v
                b_best = y
    return best, a_best, b_best


@ti.func
def polygon_polygon(wv: ti.template(), wn: ti.template(), i, nvi, j, nvj, scale, cutoff, vmax: ti.template()):
    """Polygons i and j: (number of points 0–2, normal from j to i, point 0, point 1, gap 0,
    gap 1). ``scale`` (a length of the pair, R_i + R_j) sets the tolerances.

    - Reference edge: the edge of largest separation, polygon i's unless j's separates more by
      ``REFERENCE_TOL`` × scale (a relative tolerance: two faces nearly parallel do not swap
      roles under a rotation of round-off size).
    - Points: the clipped ends of the incident edge, in the order of their coordinate along the
      tangent t = ẑ × n (slots that do not depend on which polygon is the reference); two ends
      closer than ``MERGE_TOL`` × scale are one point (the deeper one): a vertex at an edge's end.
    - An empty clipping (corner facing corner) falls back to the closest features: one point,
      the exact distance, the normal along the closest-point direction.
    - A pair an edge separates by more than ``cutoff`` has no point (cnt 0), found without the
      rest (their distance is at least that separation); below it, the answer does not depend on
      ``cutoff``.
    """
    sa, ka = max_separation(wv, wn, i, nvi, j, cutoff, vmax)
    sb, kb = -BIG, 0
    if sa <= cutoff:
        sb, kb = max_separation(wv, wn, j, nvj, i, cutoff, vmax)
    cnt = 0
    nrm = ti.Vector([1.0, 0.0])
    c1 = wv[i, 0]
    c2 = c1
    g1, g2 = BIG, BIG
    if ti.max(sa, sb) <= cutoff:
        rp, nvr, kr, iq, nvq = i, nvi, ka, j, nvj
        flip = -1.0  # normal from j to i = flip · reference normal (outward of the reference)
        if sb > sa + REFERENCE_TOL * scale:
            rp, nvr, kr, iq, nvq = j, nvj, kb, i, nvi
            flip = 1.0
        p1 = wv[rp, kr]
        p2 = wv[rp, (kr + 1) % nvr]
        length = (p2 - p1).norm()
        tr = (p2 - p1) / length
        nr = ti.Vector([tr[1], -tr[0]])
        dmin = BIG
        ki = 0
        for k in range(nvq):
            d = wn[iq, k].dot(nr)
            if d < dmin:
                dmin = d
                ki = k
        q1 = wv[iq, ki]
        q2 = wv[iq, (ki + 1) % nvq]
        e1, e2, ok1 = _clip(q1, q2, (q1 - p1).dot(tr), (q2 - p1).dot(tr))
        c1, c2, ok2 = _clip(e1, e2, length - (e1 - p1).dot(tr), length - (e2 - p1).dot(tr))
        g1 = (c1 - p1).dot(nr)
        g2 = (c2 - p1).dot(nr)
        nrm = flip * nr
        cnt = 2 * ok1 * ok2
        if cnt == 0 and ti.max(sa, sb) > 0.0:  # corner facing corner, apart: the closest features
            da, pa, qa = _closest_on_edges(wv, i, nvi, j, nvj)  # pa on i, qa on j
            db, pb, qb = _closest_on_edges(wv, j, nvj, i, nvi)  # pb on j, qb on i
            pi, pj = pa, qa
            if db < da:
                pi, pj = qb, pb
            d = pi - pj
            dist = d.norm()
            if dist > 0.0:
                nrm = d / dist
                cnt = 1
                g1 = dist
                c1 = pj + 0.5 * d
                g2 = BIG
                c2 = c1
        else:
            c1 = c1 - 0.5 * g1 * nr
            c2 = c2 - 0.5 * g2 * nr
            if (c2 - c1).norm() < MERGE_TOL * scale:
                cnt = 1
                if g2 < g1:
                    c1, g1 = c2, g2
                g2 = BIG
            else:
                tng = ti.Vector([-nrm[1], nrm[0]])
                if (c2 - c1).dot(tng) < 0.0:  # slot order along the tangent
                    c1, c2 = c2, c1
                    g1, g2 = g2, g1
    return cnt, nrm, c1, c2, g1, g2

"""Numba core of the greedy reduction: an incremental constrained Delaunay triangulation that
owns the data points (after Garland & Heckbert 1995, Fogleman's hmm, Mapbox's delatin).

This is the one complicated module of leafsurf; everything else calls it through
:class:`leafsurf.fitting.reduce.Reducer`. What it does, in order:

* **Exact predicates.** Vertex coordinates are integers on a ``2**20`` grid over the leaf
  (see :mod:`leafsurf._tol`), so ``orient`` is exact in int64 and ``incircle`` is exact through a
  float filter with a 3-limb integer fallback. Regular grids (co-circular, collinear points) are
  therefore handled without crashes or wrong topology.
* **Triangles** ``tv[t] = (v0, v1, v2)`` counter-clockwise (vertex ids are data point ids),
  ``tn[t, k]`` the neighbour across the edge opposite ``v_k`` (-1 outside the domain), ``tc[t, k]``
  whether that edge is constrained (the outline). Constrained edges are never flipped, so no
  triangle ever bridges two lobes.
* **Ownership.** Every data point that is not a vertex belongs to one triangle (linked lists
  ``head[t]``, ``nxt[p]``): inside it, or, for points outside the current outline polygon (the
  outline is simplified, so a few margin points lie outside it), attached to the nearest boundary
  edge whose outer side they are on; their error is measured at their projection onto that edge,
  and inserting one grows the outline by a triangle (unless that would make the outline cross
  itself: then the point is *blocked* for good and only reported).
* **Errors.** Each triangle caches the worst point it owns and its error; a max-heap with lazy
  invalidation (version stamps) gives the next point to insert. Ties go to the lowest point id.
* **Insertion** splits a triangle (or an edge, when the point is exactly on one) and restores
  the Delaunay property by Lawson flips; only the triangles so created or changed are re-scanned.
  With a metric (``S[S_METRIC]``, one tensor per point) the flip test is the in-circle test after
  the linear map that makes the mean tensor of the pair's four vertices the identity (float,
  not exact; at most ``METRIC_FLIPS`` flips per insertion, since a varying metric could make
  flips cycle).
  With the 'mean' cross-boundary rule a Clough-Tocher patch depends only on its own triangle's
  vertex values and gradients, and the vertex gradients are estimated from the raw data (fixed
  per point), so exactly the changed triangles need re-scanning for CUB too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._ct_kernels import ct_control_points_mean, ct_eval

SHIFT = 21
MASK = (1 << SHIFT) - 1

LIN = 0
CUB = 1

RULE_MAX = 0
RULE_RMS = 1
RULE_P99 = 2

# indices into the scalar state array S (int64) and F (float64)
S_NTRI = 0
S_NVERT = 1
S_HEAP = 2
S_STAMP = 3
S_ABOVE = 4
S_STEPS = 5
S_NBND = 6
S_METRIC = 7
#: most flips per insertion under a metric (a varying metric could make flips cycle)
METRIC_FLIPS = 64
F_SSE = 0
F_THR = 1


# --------------------------------------------------------------------------- predicates
@njit(cache=True, inline="always")
def orient(ax, ay, bx, by, cx, cy):
    """Sign of the signed area of (a, b, c): +1 counter-clockwise, -1 clockwise, 0 collinear.
    Exact for integer coordinates below 2**21 in magnitude."""
    d = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if d > 0:
        return 1
    if d < 0:
        return -1
    return 0


@njit(cache=True, inline="always")
def _split(a):
    hi = a >> SHIFT
    return hi, a - (hi << SHIFT)


@njit(cache=True)
def _incircle_exact(al, bc, bl, ca, cl, ab):
    s2 = 0
    s1 = 0
    s0 = 0
    for i in range(3):
        if i == 0:
            x, y = al, bc
        elif i == 1:
            x, y = bl, ca
        else:
            x, y = cl, ab
        x1, x0 = _split(x)
        y1, y0 = _split(y)
        s2 += x1 * y1
        s1 += x1 * y0 + x0 * y1
        s0 += x0 * y0
    c = s0 >> SHIFT
    s0 -= c << SHIFT
    s1 += c
    c = s1 >> SHIFT
    s1 -= c << SHIFT
    s2 += c
    if s2 > 0:
        return 1
    if s2 < 0:
        return -1
    if s1 != 0 or s0 != 0:
        return 1
    return 0


@njit(cache=True)
def incircle(ax, ay, bx, by, cx, cy, dx, dy):
    """+1 if d is strictly inside the circumcircle of counter-clockwise (a, b, c), -1 outside,
    0 on it. Exact for integer coordinates in [0, 2**20]."""
    adx = ax - dx
    ady = ay - dy
    bdx = bx - dx
    bdy = by - dy
    cdx = cx - dx
    cdy = cy - dy
    bc = bdx * cdy - bdy * cdx
    ca = cdx * ady - cdy * adx
    ab = adx * bdy - ady * bdx
    al = adx * adx + ady * ady
    bl = bdx * bdx + bdy * bdy
    cl = cdx * cdx + cdy * cdy
    det = float(al) * float(bc) + float(bl) * float(ca) + float(cl) * float(ab)
    perm = float(al) * abs(float(bc)) + float(bl) * abs(float(ca)) + float(cl) * abs(float(ab))
    if abs(det) > 1e-12 * perm:
        return 1 if det > 0 else -1
    return _incircle_exact(al, bc, bl, ca, cl, ab)


@njit(cache=True, inline="always")
def _on_segment(ax, ay, bx, by, px, py):
    """p (known collinear with a, b) lies on the closed segment ab."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@njit(cache=True)
def segments_touch(ax, ay, bx, by, cx, cy, dx, dy):
    """Closed segments ab and cd intersect (exact)."""
    o1 = orient(ax, ay, bx, by, cx, cy)
    o2 = orient(ax, ay, bx, by, dx, dy)
    o3 = orient(cx, cy, dx, dy, ax, ay)
    o4 = orient(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    if o1 == 0 and _on_segment(ax, ay, bx, by, cx, cy):
        return True
    if o2 == 0 and _on_segment(ax, ay, bx, by, dx, dy):
        return True
    if o3 == 0 and _on_segment(cx, cy, dx, dy, ax, ay):
        return True
    if o4 == 0 and _on_segment(cx, cy, dx, dy, bx, by):
        return True
    return False


# --------------------------------------------------------------------------- evaluation
@njit(cache=True)
def _project_on_edge(ax, ay, bx, by, px, py):
    ex = bx - ax
    ey = by - ay
    ll = ex * ex + ey * ey
    t = ((px - ax) * ex + (py - ay) * ey) / ll
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    return ax + t * ex, ay + t * ey


@njit(cache=True)
def tri_patch(method, t, tv, fx, fy, fz, gx, gy):
    """Triangle t's vertices (3, 2) and patch coefficients: the plane (3,) for LIN
    (value = c0 + c1 x + c2 y), the 19 Clough-Tocher ordinates ('mean' rule) for CUB."""
    p = np.empty((3, 2))
    z = np.empty(3)
    g = np.empty((3, 2))
    for j in range(3):
        v = tv[t, j]
        p[j, 0] = fx[v]
        p[j, 1] = fy[v]
        z[j] = fz[v]
        g[j, 0] = gx[v]
        g[j, 1] = gy[v]
    if method == CUB:
        return p, ct_control_points_mean(p, z, g)
    d1x = p[1, 0] - p[0, 0]
    d1y = p[1, 1] - p[0, 1]
    d2x = p[2, 0] - p[0, 0]
    d2y = p[2, 1] - p[0, 1]
    det = d1x * d2y - d1y * d2x
    a = ((z[1] - z[0]) * d2y - (z[2] - z[0]) * d1y) / det
    b = ((z[2] - z[0]) * d1x - (z[1] - z[0]) * d2x) / det
    c = np.empty(3)
    c[0] = z[0] - a * p[0, 0] - b * p[0, 1]
    c[1] = a
    c[2] = b
    return p, c


@njit(cache=True, inline="always")
def patch_eval(method, p, c, x, y):
    if method == CUB:
        return ct_eval(p, c, x, y)
    return c[0] + c[1] * x + c[2] * y


# --------------------------------------------------------------------------- heap
@njit(cache=True, inline="always")
def _better(e1, p1, e2, p2):
    return e1 > e2 or (e1 == e2 and p1 < p2)


@njit(cache=True)
def _sift_up(he, hp, ht, hv, i):
    while i > 0:
        parent = (i - 1) >> 1
        if _better(he[i], hp[i], he[parent], hp[parent]):
            he[i], he[parent] = he[parent], he[i]
            hp[i], hp[parent] = hp[parent], hp[i]
            ht[i], ht[parent] = ht[parent], ht[i]
            hv[i], hv[parent] = hv[parent], hv[i]
            i = parent
        else:
            break


@njit(cache=True)
def heap_compact(S, he, hp, ht, hv, tver):
    """Drop the stale entries and rebuild the heap in place (at most one entry per triangle
    is current, so this always makes room when the heap is twice the triangle capacity)."""
    m = 0
    for i in range(S[S_HEAP]):
        if hv[i] == tver[ht[i]]:
            he[m] = he[i]
            hp[m] = hp[i]
            ht[m] = ht[i]
            hv[m] = hv[i]
            _sift_up(he, hp, ht, hv, m)
            m += 1
    S[S_HEAP] = m


@njit(cache=True)
def heap_push(S, he, hp, ht, hv, tver, err, p, t, ver):
    if S[S_HEAP] == len(he):
        heap_compact(S, he, hp, ht, hv, tver)
    i = S[S_HEAP]
    S[S_HEAP] = i + 1
    he[i] = err
    hp[i] = p
    ht[i] = t
    hv[i] = ver
    _sift_up(he, hp, ht, hv, i)


@njit(cache=True)
def heap_pop(S, he, hp, ht, hv):
    n = S[S_HEAP] - 1
    S[S_HEAP] = n
    he[0] = he[n]
    hp[0] = hp[n]
    ht[0] = ht[n]
    hv[0] = hv[n]
    i = 0
    while True:
        l = 2 * i + 1
        r = l + 1
        best = i
        if l < n and _better(he[l], hp[l], he[best], hp[best]):
            best = l
        if r < n and _better(he[r], hp[r], he[best], hp[best]):
            best = r
        if best == i:
            break
        he[i], he[best] = he[best], he[i]
        hp[i], hp[best] = hp[best], hp[i]
        ht[i], ht[best] = ht[best], ht[i]
        hv[i], hv[best] = hv[best], hv[i]
        i = best


@njit(cache=True)
def heap_top_valid(S, he, hp, ht, hv, tver):
    """Drop stale entries; return the index 0 entry's validity (False if the heap is empty)."""
    while S[S_HEAP] > 0:
        if hv[0] == tver[ht[0]]:
            return True
        heap_pop(S, he, hp, ht, hv)
    return False


# --------------------------------------------------------------------------- topology
@njit(cache=True, inline="always")
def _set_tri(tv, tn, tc, t, a, b, c, na, nb, nc, ca, cb, cc):
    tv[t, 0] = a
    tv[t, 1] = b
    tv[t, 2] = c
    tn[t, 0] = na
    tn[t, 1] = nb
    tn[t, 2] = nc
    tc[t, 0] = ca
    tc[t, 1] = cb
    tc[t, 2] = cc


@njit(cache=True, inline="always")
def _replace_nb(tn, u, old, new):
    if u >= 0:
        for i in range(3):
            if tn[u, i] == old:
                tn[u, i] = new
                return


@njit(cache=True, inline="always")
def _index_of(tn, u, t):
    for i in range(3):
        if tn[u, i] == t:
            return i
    return -1


@njit(cache=True)
def _mark(S, F, t, tstamp, touched, ntouched, tsse, tcnt):
    """Add triangle t to the set re-scanned after this insertion; take its statistics out
    of the running totals (the re-scan puts them back)."""
    if tstamp[t] == S[S_STAMP]:
        return ntouched
    tstamp[t] = S[S_STAMP]
    touched[ntouched] = t
    F[F_SSE] -= tsse[t]
    tsse[t] = 0.0
    S[S_ABOVE] -= tcnt[t]
    tcnt[t] = 0
    return ntouched + 1


@njit(cache=True, inline="always")
def _take(head, t):
    """Detach and return triangle t's point list."""
    q = head[t]
    head[t] = -1
    return q


@njit(cache=True, inline="always")
def _contains(ix, iy, tv, t, x, y):
    a = tv[t, 0]
    b = tv[t, 1]
    c = tv[t, 2]
    return (orient(ix[a], iy[a], ix[b], iy[b], x, y) >= 0
            and orient(ix[b], iy[b], ix[c], iy[c], x, y) >= 0
            and orient(ix[c], iy[c], ix[a], iy[a], x, y) >= 0)


@njit(cache=True)
def _spread(q, cand, nc, split_a, ix, iy, tv, tn, head, nxt, owner, side, oedge, pool, npool):
    """Give the points of list q to the candidate triangles ``cand[:nc]`` that replaced their
    old triangle: inside points to the candidate containing them, outside points to the
    candidate that now holds their boundary edge. Points whose edge was split (it started at
    ``split_a``) or that no candidate takes go to the pool, re-attached at the end."""
    while q >= 0:
        nq = nxt[q]
        dest = -1
        dk = -1
        if side[q] < 0:
            for j in range(nc):
                c = cand[j]
                if _contains(ix, iy, tv, c, ix[q], iy[q]):
                    dest = c
                    break
        elif oedge[q] != split_a:
            e = oedge[q]
            for j in range(nc):
                c = cand[j]
                for k in range(3):
                    if tn[c, k] < 0 and tv[c, (k + 1) % 3] == e:
                        dest = c
                        dk = k
                if dest >= 0:
                    break
        if dest < 0:
            pool[npool] = q
            npool += 1
        else:
            _link(q, dest, dk, head, nxt, owner, side)
        q = nq
    return npool


@njit(cache=True, inline="always")
def _flip(tv, tn, tc, t, k, u, ku):
    """Flip the edge between t = (p, a, b) (p = tv[t, k]) and u = (d, b, a) (d = tv[u, ku]):
    afterwards t = (p, a, d) and u = (p, d, b)."""
    p = tv[t, k]
    a = tv[t, (k + 1) % 3]
    b = tv[t, (k + 2) % 3]
    d = tv[u, ku]
    n_bp = tn[t, (k + 1) % 3]
    c_bp = tc[t, (k + 1) % 3]
    n_pa = tn[t, (k + 2) % 3]
    c_pa = tc[t, (k + 2) % 3]
    n_ad = tn[u, (ku + 1) % 3]
    c_ad = tc[u, (ku + 1) % 3]
    n_db = tn[u, (ku + 2) % 3]
    c_db = tc[u, (ku + 2) % 3]
    _set_tri(tv, tn, tc, t, p, a, d, n_ad, u, n_pa, c_ad, False, c_pa)
    _set_tri(tv, tn, tc, u, p, d, b, n_db, n_bp, t, c_db, c_bp, False)
    _replace_nb(tn, n_ad, u, t)
    _replace_nb(tn, n_bp, t, u)


@njit(cache=True)
def _incircle_metric(p, a, b, d, ix, iy, mt):
    """The incircle test of d against (p, a, b) after the linear map that makes the mean of
    the four points' metric tensors (m11, m12, m22) the identity (float; > 0: d inside)."""
    m11 = 0.25 * (mt[p, 0] + mt[a, 0] + mt[b, 0] + mt[d, 0])
    m12 = 0.25 * (mt[p, 1] + mt[a, 1] + mt[b, 1] + mt[d, 1])
    m22 = 0.25 * (mt[p, 2] + mt[a, 2] + mt[b, 2] + mt[d, 2])
    # Cholesky M = L L^T; map x -> L^T x
    l11 = np.sqrt(m11)
    l21 = m12 / l11
    l22 = np.sqrt(max(m22 - l21 * l21, 1e-300))
    ox = float(ix[p])
    oy = float(iy[p])
    ax_ = float(ix[a]) - ox
    ay_ = float(iy[a]) - oy
    bx_ = float(ix[b]) - ox
    by_ = float(iy[b]) - oy
    dx_ = float(ix[d]) - ox
    dy_ = float(iy[d]) - oy
    # transformed (p at the origin)
    au = l11 * ax_ + l21 * ay_
    av = l22 * ay_
    bu = l11 * bx_ + l21 * by_
    bv = l22 * by_
    du = l11 * dx_ + l21 * dy_
    dv = l22 * dy_
    # incircle of (0, A, B) at D, counter-clockwise orientation (the map keeps it)
    a2 = au * au + av * av
    b2 = bu * bu + bv * bv
    d2 = du * du + dv * dv
    return -(au * (bv * d2 - b2 * dv) - av * (bu * d2 - b2 * du) + a2 * (bu * dv - bv * du))


@njit(cache=True)
def _legalize(p, S, F, ix, iy, mt, tv, tn, tc, stack, nstack, tstamp, touched, ntouched,
              head, nxt, owner, side, oedge, pool, npool, tsse, tcnt):
    """Lawson flips of the edges opposite the new vertex p, from a stack of triangles
    (``S[S_METRIC]``: Delaunay under the local metric ``mt``, at most ``METRIC_FLIPS``
    flips)."""
    cand = np.empty(2, np.int64)
    metric = S[S_METRIC] > 0
    budget = METRIC_FLIPS
    while nstack > 0:
        nstack -= 1
        t = stack[nstack]
        k = 0
        while tv[t, k] != p:
            k += 1
        if tc[t, k]:
            continue
        u = tn[t, k]
        if u < 0:
            continue
        a = tv[t, (k + 1) % 3]
        b = tv[t, (k + 2) % 3]
        ku = _index_of(tn, u, t)
        d = tv[u, ku]
        if metric:
            o1 = orient(ix[p], iy[p], ix[d], iy[d], ix[a], iy[a])
            o2 = orient(ix[p], iy[p], ix[d], iy[d], ix[b], iy[b])
            if o1 == 0 or o2 == 0 or o1 == o2 or budget <= 0:
                continue
            sc = _incircle_metric(p, a, b, d, ix, iy, mt)
            if sc <= 0:
                continue
            budget -= 1
        elif incircle(ix[p], iy[p], ix[a], iy[a], ix[b], iy[b], ix[d], iy[d]) <= 0:
            continue
        ntouched = _mark(S, F, u, tstamp, touched, ntouched, tsse, tcnt)
        qt = _take(head, t)
        qu = _take(head, u)
        _flip(tv, tn, tc, t, k, u, ku)
        cand[0] = t
        cand[1] = u
        npool = _spread(qt, cand, 2, -1, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                        pool, npool)
        npool = _spread(qu, cand, 2, -1, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                        pool, npool)
        stack[nstack] = t
        nstack += 1
        stack[nstack] = u
        nstack += 1
    return ntouched, npool


# --------------------------------------------------------------------------- boundary
@njit(cache=True)
def _nearest_boundary_edge(p, ix, iy, fx, fy, bverts, nb, bnext):
    """Start vertex of the nearest boundary edge that has p strictly on its outer side."""
    best = -1
    bestd = np.inf
    px = fx[p]
    py = fy[p]
    for j in range(nb):
        a = bverts[j]
        b = bnext[a]
        if orient(ix[a], iy[a], ix[b], iy[b], ix[p], iy[p]) >= 0:
            continue
        qx, qy = _project_on_edge(fx[a], fy[a], fx[b], fy[b], px, py)
        d = (qx - px) ** 2 + (qy - py) ** 2
        if d < bestd or (d == bestd and a < best):
            bestd = d
            best = a
    return best


@njit(cache=True)
def _outside_insert_ok(p, a, b, ix, iy, bverts, nb, bnext, bprev):
    """Triangle (b, a, p) outside boundary edge a->b keeps the outline simple."""
    pxi = ix[p]
    pyi = iy[p]
    for j in range(nb):
        q = bverts[j]
        if q == a or q == b:
            continue
        # a boundary vertex inside or on the new triangle (b, a, p), which is CCW
        o1 = orient(ix[b], iy[b], ix[a], iy[a], ix[q], iy[q])
        o2 = orient(ix[a], iy[a], pxi, pyi, ix[q], iy[q])
        o3 = orient(pxi, pyi, ix[b], iy[b], ix[q], iy[q])
        if o1 >= 0 and o2 >= 0 and o3 >= 0:
            return False
        w = bnext[q]
        # edges not incident to a or b must not touch the new edges a-p, p-b
        if w != a and w != b:
            if segments_touch(ix[a], iy[a], pxi, pyi, ix[q], iy[q], ix[w], iy[w]):
                return False
            if segments_touch(pxi, pyi, ix[b], iy[b], ix[q], iy[q], ix[w], iy[w]):
                return False
    # the edges next to a and b, which share a vertex with the new triangle
    # (ap, a) would pass through the new triangle iff it reaches its opposite side p-b
    ap = bprev[a]
    if segments_touch(ix[ap], iy[ap], ix[a], iy[a], pxi, pyi, ix[b], iy[b]):
        return False
    bn = bnext[b]
    if segments_touch(ix[b], iy[b], ix[bn], iy[bn], ix[a], iy[a], pxi, pyi):
        return False
    return True


@njit(cache=True)
def _update_boundary_tris(touched, ntouched, tv, tn, btri, bnext, bprev):
    for j in range(ntouched):
        t = touched[j]
        for k in range(3):
            if tn[t, k] < 0:
                a = tv[t, (k + 1) % 3]
                b = tv[t, (k + 2) % 3]
                btri[a] = t
                bnext[a] = b
                bprev[b] = a


# --------------------------------------------------------------------------- scanning
@njit(cache=True, inline="always")
def _link(p, t, k, head, nxt, owner, side):
    """Put point p in triangle t's list: inside it (k = -1) or outside its edge k."""
    owner[p] = t
    side[p] = k
    nxt[p] = head[t]
    head[t] = p


@njit(cache=True)
def _attach_outside_point(p, ix, iy, fx, fy, tv, head, nxt, owner, side, oedge, bverts, nb,
                          bnext, btri):
    """Attach a point outside the outline to its nearest boundary edge; returns the edge's
    triangle."""
    e = _nearest_boundary_edge(p, ix, iy, fx, fy, bverts, nb, bnext)
    t = btri[e]
    oedge[p] = e
    k = 0
    for kk in range(3):
        if tv[t, (kk + 1) % 3] == e:
            k = kk
    _link(p, t, k, head, nxt, owner, side)
    return t


@njit(cache=True)
def _assign(p, touched, ntouched, ix, iy, tv, tn, head, nxt, owner, side, oedge,
            fx, fy, bverts, nb, bnext, btri):
    """Give point p to the touched triangle containing it, else to its boundary edge."""
    for j in range(ntouched):
        t = touched[j]
        if _contains(ix, iy, tv, t, ix[p], iy[p]):
            _link(p, t, -1, head, nxt, owner, side)
            return t
    return _attach_outside_point(p, ix, iy, fx, fy, tv, head, nxt, owner, side, oedge, bverts,
                                 nb, bnext, btri)


@njit(cache=True)
def _scan(method, t, S, F, tv, fx, fy, fz, gx, gy, head, nxt, side, blocked, perr,
          tsse, tcnt, terr, tworst, rank):
    """Errors of every point of triangle t; cache the worst non-blocked one."""
    thr = F[F_THR]
    tp, coef = tri_patch(method, t, tv, fx, fy, fz, gx, gy)
    worst = -1
    werr = -1.0
    sse = 0.0
    cnt = 0
    p = head[t]
    while p >= 0:
        k = side[p]
        if k < 0:
            x = fx[p]
            y = fy[p]
        else:
            a = tv[t, (k + 1) % 3]
            b = tv[t, (k + 2) % 3]
            x, y = _project_on_edge(fx[a], fy[a], fx[b], fy[b], fx[p], fy[p])
        e = abs(fz[p] - patch_eval(method, tp, coef, x, y))
        perr[p] = e
        sse += e * e
        if e > thr:
            cnt += 1
        if not blocked[p] and (e > werr or (e == werr and rank[p] < rank[worst])):
            werr = e
            worst = p
        p = nxt[p]
    tsse[t] = sse
    tcnt[t] = cnt
    F[F_SSE] += sse
    S[S_ABOVE] += cnt
    terr[t] = werr
    tworst[t] = worst


# --------------------------------------------------------------------------- insertion
@njit(cache=True)
def _unlink(head, nxt, t, p):
    """Remove point p from triangle t's list."""
    q = head[t]
    if q == p:
        head[t] = nxt[p]
        return
    while q >= 0:
        if nxt[q] == p:
            nxt[q] = nxt[p]
            return
        q = nxt[q]


@njit(cache=True, inline="always")
def _new_tri(S, tstamp, touched, ntouched):
    t = S[S_NTRI]
    S[S_NTRI] += 1
    tstamp[t] = S[S_STAMP]
    touched[ntouched] = t
    return t, ntouched + 1


@njit(cache=True)
def _insert(p, method, S, F, ix, iy, fx, fy, fz, gx, gy, tv, tn, tc, head, nxt, owner, side,
            oedge, blocked, is_vertex, perr, tsse, tcnt, terr, tworst, tver, tstamp, touched,
            pool, stack, bverts, bnext, bprev, btri, he, hp, ht, hv, rank, mt):
    """Insert data point p as a vertex; re-scan what changed. Returns False if p was blocked.

    Point ids here are internal (the points are stored in a space-filling-curve order for
    memory locality); ``rank[p]`` is the caller's id, used for ties and in the heap."""
    S[S_STAMP] += 1
    ntouched = 0
    npool = 0
    nstack = 0
    cand = np.empty(4, np.int64)
    t = owner[p]
    ntouched = _mark(S, F, t, tstamp, touched, ntouched, tsse, tcnt)
    _unlink(head, nxt, t, p)
    if side[p] >= 0:
        # outside the outline: grow the domain by triangle (b, a, p) on edge a->b
        a = oedge[p]
        b = bnext[a]
        if not _outside_insert_ok(p, a, b, ix, iy, bverts, S[S_NBND], bnext, bprev):
            blocked[p] = True
        else:
            q = _take(head, t)
            k = 0
            for kk in range(3):
                if tv[t, (kk + 1) % 3] == a:
                    k = kk
            nt, ntouched = _new_tri(S, tstamp, touched, ntouched)
            _set_tri(tv, tn, tc, nt, b, a, p, -1, -1, t, True, True, False)
            tn[t, k] = nt
            tc[t, k] = False
            bverts[S[S_NBND]] = p
            S[S_NBND] += 1
            cand[0] = t
            npool = _spread(q, cand, 1, a, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                            pool, npool)
            stack[nstack] = nt
            nstack += 1
    else:
        on = -1
        for k in range(3):
            a = tv[t, (k + 1) % 3]
            b = tv[t, (k + 2) % 3]
            if orient(ix[a], iy[a], ix[b], iy[b], ix[p], iy[p]) == 0:
                on = k
        if on < 0:
            q = _take(head, t)
            a = tv[t, 0]
            b = tv[t, 1]
            c = tv[t, 2]
            na = tn[t, 0]
            nb = tn[t, 1]
            nc = tn[t, 2]
            ca = tc[t, 0]
            cb = tc[t, 1]
            cc = tc[t, 2]
            t1, ntouched = _new_tri(S, tstamp, touched, ntouched)
            t2, ntouched = _new_tri(S, tstamp, touched, ntouched)
            _set_tri(tv, tn, tc, t, a, b, p, t1, t2, nc, False, False, cc)
            _set_tri(tv, tn, tc, t1, b, c, p, t2, t, na, False, False, ca)
            _set_tri(tv, tn, tc, t2, c, a, p, t, t1, nb, False, False, cb)
            _replace_nb(tn, na, t, t1)
            _replace_nb(tn, nb, t, t2)
            cand[0] = t
            cand[1] = t1
            cand[2] = t2
            npool = _spread(q, cand, 3, -1, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                            pool, npool)
            stack[nstack] = t
            stack[nstack + 1] = t1
            stack[nstack + 2] = t2
            nstack += 3
        else:
            k = on
            c = tv[t, k]
            a = tv[t, (k + 1) % 3]
            b = tv[t, (k + 2) % 3]
            u = tn[t, k]
            cab = tc[t, k]
            n_ca = tn[t, (k + 2) % 3]   # opposite b: edge (c, a)
            c_ca = tc[t, (k + 2) % 3]
            n_bc = tn[t, (k + 1) % 3]   # opposite a: edge (b, c)
            c_bc = tc[t, (k + 1) % 3]
            q = _take(head, t)
            t1, ntouched = _new_tri(S, tstamp, touched, ntouched)
            if u >= 0:
                ntouched = _mark(S, F, u, tstamp, touched, ntouched, tsse, tcnt)
                qu = _take(head, u)
                ku = _index_of(tn, u, t)
                d = tv[u, ku]
                n_db = tn[u, (ku + 2) % 3]  # u = (d, b, a): opposite a is edge (d, b)
                c_db = tc[u, (ku + 2) % 3]
                n_ad = tn[u, (ku + 1) % 3]  # opposite b is edge (a, d)
                c_ad = tc[u, (ku + 1) % 3]
                u0, ntouched = _new_tri(S, tstamp, touched, ntouched)
                # t side: T0 = (c, a, p) in t, T1 = (c, p, b) in t1
                _set_tri(tv, tn, tc, t, c, a, p, u0, t1, n_ca, cab, False, c_ca)
                _set_tri(tv, tn, tc, t1, c, p, b, u, n_bc, t, cab, c_bc, False)
                # u side: U1 = (d, b, p) in u, U0 = (d, p, a) in u0
                _set_tri(tv, tn, tc, u, d, b, p, t1, u0, n_db, cab, False, c_db)
                _set_tri(tv, tn, tc, u0, d, p, a, t, n_ad, u, cab, c_ad, False)
                _replace_nb(tn, n_bc, t, t1)
                _replace_nb(tn, n_ad, u, u0)
                cand[0] = t
                cand[1] = t1
                cand[2] = u
                cand[3] = u0
                npool = _spread(q, cand, 4, -1, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                                pool, npool)
                npool = _spread(qu, cand, 4, -1, ix, iy, tv, tn, head, nxt, owner, side,
                                oedge, pool, npool)
                stack[nstack] = u
                stack[nstack + 1] = u0
                nstack += 2
            else:
                _set_tri(tv, tn, tc, t, c, a, p, -1, t1, n_ca, True, False, c_ca)
                _set_tri(tv, tn, tc, t1, c, p, b, -1, n_bc, t, True, c_bc, False)
                _replace_nb(tn, n_bc, t, t1)
                bverts[S[S_NBND]] = p
                S[S_NBND] += 1
                cand[0] = t
                cand[1] = t1
                npool = _spread(q, cand, 2, a, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                                pool, npool)
            stack[nstack] = t
            stack[nstack + 1] = t1
            nstack += 2
    if blocked[p]:
        # nothing changed but p's status: give it back to t, re-scanned without it as a
        # candidate
        nxt[p] = head[t]
        head[t] = p
    else:
        is_vertex[p] = True
        perr[p] = 0.0
        owner[p] = -1
        S[S_NVERT] += 1
        ntouched, npool = _legalize(p, S, F, ix, iy, mt, tv, tn, tc, stack, nstack, tstamp,
                                    touched, ntouched, head, nxt, owner, side, oedge, pool,
                                    npool, tsse, tcnt)
        _update_boundary_tris(touched, ntouched, tv, tn, btri, bnext, bprev)
    for j in range(npool):
        q = pool[j]
        if q == p:
            continue
        t = _assign(q, touched, ntouched, ix, iy, tv, tn, head, nxt, owner, side, oedge,
                    fx, fy, bverts, S[S_NBND], bnext, btri)
        # an outside point may land on an untouched triangle's edge: re-scan that one too
        ntouched = _mark(S, F, t, tstamp, touched, ntouched, tsse, tcnt)
    for j in range(ntouched):
        tt = touched[j]
        tver[tt] += 1
        _scan(method, tt, S, F, tv, fx, fy, fz, gx, gy, head, nxt, side, blocked, perr,
              tsse, tcnt, terr, tworst, rank)
        if tworst[tt] >= 0:
            heap_push(S, he, hp, ht, hv, tver, terr[tt], rank[tworst[tt]], tt, tver[tt])
    return not blocked[p]


# --------------------------------------------------------------------------- set-up
@njit(cache=True)
def ear_clip(ring, ix, iy, tv, tn, tc):
    """Triangulate the simple CCW polygon ``ring`` (vertex ids) by ear clipping with exact
    predicates, then make it constrained Delaunay by Lawson flips. Returns the number of
    triangles, or -1 if no ear could be found (the polygon is not simple)."""
    m = len(ring)
    prev = np.empty(m, np.int64)
    nextv = np.empty(m, np.int64)
    for i in range(m):
        prev[i] = (i - 1) % m
        nextv[i] = (i + 1) % m
    alive = np.ones(m, np.bool_)
    left = m
    nt = 0
    i = 0
    guard = 0
    while left > 3:
        guard += 1
        if guard > 4 * m * m + 10:
            return -1
        ip = prev[i]
        inn = nextv[i]
        a = ring[ip]
        b = ring[i]
        c = ring[inn]
        ear = orient(ix[a], iy[a], ix[b], iy[b], ix[c], iy[c]) > 0
        if ear:
            j = nextv[inn]
            while j != ip:
                q = ring[j]
                if (orient(ix[a], iy[a], ix[b], iy[b], ix[q], iy[q]) >= 0
                        and orient(ix[b], iy[b], ix[c], iy[c], ix[q], iy[q]) >= 0
                        and orient(ix[c], iy[c], ix[a], iy[a], ix[q], iy[q]) >= 0):
                    ear = False
                    break
                j = nextv[j]
        if ear:
            tv[nt, 0] = a
            tv[nt, 1] = b
            tv[nt, 2] = c
            nt += 1
            alive[i] = False
            nextv[ip] = inn
            prev[inn] = ip
            left -= 1
            guard = 0
            i = ip
        else:
            i = inn
    i = 0
    while not alive[i]:
        i += 1
    a = ring[prev[i]]
    b = ring[i]
    c = ring[nextv[i]]
    if orient(ix[a], iy[a], ix[b], iy[b], ix[c], iy[c]) <= 0:
        return -1
    tv[nt, 0] = a
    tv[nt, 1] = b
    tv[nt, 2] = c
    nt += 1
    _build_adjacency(nt, tv, tn, tc)
    # Lawson flips to the constrained Delaunay triangulation
    changed = True
    while changed:
        changed = False
        for t in range(nt):
            for k in range(3):
                u = tn[t, k]
                if u < 0 or tc[t, k]:
                    continue
                p = tv[t, k]
                a = tv[t, (k + 1) % 3]
                b = tv[t, (k + 2) % 3]
                ku = _index_of(tn, u, t)
                d = tv[u, ku]
                if incircle(ix[p], iy[p], ix[a], iy[a], ix[b], iy[b], ix[d], iy[d]) > 0:
                    if (orient(ix[p], iy[p], ix[a], iy[a], ix[d], iy[d]) <= 0
                            or orient(ix[p], iy[p], ix[d], iy[d], ix[b], iy[b]) <= 0):
                        continue
                    _flip(tv, tn, tc, t, k, u, ku)
                    changed = True
    return nt


@njit(cache=True)
def _build_adjacency(nt, tv, tn, tc):
    """Neighbours by matching directed edges (O(m^2): only for the small initial polygon)."""
    for t in range(nt):
        for k in range(3):
            tn[t, k] = -1
            tc[t, k] = True
    for t in range(nt):
        for k in range(3):
            a = tv[t, (k + 1) % 3]
            b = tv[t, (k + 2) % 3]
            for u in range(nt):
                if u == t:
                    continue
                for j in range(3):
                    if tv[u, (j + 1) % 3] == b and tv[u, (j + 2) % 3] == a:
                        tn[t, k] = u
                        tc[t, k] = False


@njit(cache=True)
def distribute(n, nt, ix, iy, tv, is_vertex, head, nxt, owner, side):
    """Initial ownership: each non-vertex point to the first initial triangle containing it
    (bounding-box filtered brute force: the initial triangulation is small). Points in no
    triangle get owner -1 and are attached to the boundary afterwards."""
    bx0 = np.empty(nt, np.int64)
    bx1 = np.empty(nt, np.int64)
    by0 = np.empty(nt, np.int64)
    by1 = np.empty(nt, np.int64)
    for t in range(nt):
        a = tv[t, 0]
        b = tv[t, 1]
        c = tv[t, 2]
        bx0[t] = min(ix[a], ix[b], ix[c])
        bx1[t] = max(ix[a], ix[b], ix[c])
        by0[t] = min(iy[a], iy[b], iy[c])
        by1[t] = max(iy[a], iy[b], iy[c])
    for p in range(n - 1, -1, -1):
        owner[p] = -1
        if is_vertex[p]:
            continue
        x = ix[p]
        y = iy[p]
        for t in range(nt):
            if x < bx0[t] or x > bx1[t] or y < by0[t] or y > by1[t]:
                continue
            if _contains(ix, iy, tv, t, x, y):
                _link(p, t, -1, head, nxt, owner, side)
                break


@njit(cache=True)
def attach_outside(n, ix, iy, fx, fy, tv, is_vertex, head, nxt, owner, side, oedge,
                   bverts, nb, bnext, btri):
    """Initial ownership of the points no initial triangle contains."""
    for p in range(n - 1, -1, -1):
        if not is_vertex[p] and owner[p] < 0:
            _attach_outside_point(p, ix, iy, fx, fy, tv, head, nxt, owner, side, oedge,
                                  bverts, nb, bnext, btri)


@njit(cache=True)
def scan_all(method, nt, S, F, tv, fx, fy, fz, gx, gy, head, nxt, side, blocked, perr,
             tsse, tcnt, terr, tworst, tver, he, hp, ht, hv, rank):
    for t in range(nt):
        _scan(method, t, S, F, tv, fx, fy, fz, gx, gy, head, nxt, side, blocked, perr,
              tsse, tcnt, terr, tworst, rank)
        if tworst[t] >= 0:
            heap_push(S, he, hp, ht, hv, tver, terr[t], rank[tworst[t]], t, tver[t])


# --------------------------------------------------------------------------- the loop
@njit(cache=True)
def done(S, F, he, hp, ht, hv, tver, rule, n, max_vertices):
    """The stop rule: the chosen error measure is within the threshold, the budget is spent,
    or no point can be inserted any more."""
    if S[S_NVERT] >= max_vertices:
        return True
    if not heap_top_valid(S, he, hp, ht, hv, tver):
        return True
    thr = F[F_THR]
    if rule == RULE_MAX:
        return he[0] <= thr
    if rule == RULE_RMS:
        return np.sqrt(max(F[F_SSE], 0.0) / n) <= thr
    return S[S_ABOVE] <= int(np.floor(0.01 * n))


@njit(cache=True)
def run(nsteps, k, method, rule, max_vertices, S, F, ix, iy, fx, fy, fz, gx, gy, tv, tn, tc,
        head, nxt, owner, side, oedge, blocked, is_vertex, perr, tsse, tcnt, terr, tworst,
        tver, tstamp, touched, pool, stack, bverts, bnext, bprev, btri, he, hp, ht, hv,
        order, hist_n, hist_max, hist_rms, nhist, rank, inv, mt):
    """Up to ``nsteps`` greedy steps (each inserts up to ``k`` points chosen at its start).
    Records the vertex count, max and RMS error after every step. Returns the new ``nhist``."""
    n = len(fx)
    picked = np.empty(k, np.int64)
    for _ in range(nsteps):
        if done(S, F, he, hp, ht, hv, tver, rule, n, max_vertices):
            break
        npick = 0
        # pop up to k distinct, current candidates
        while npick < k and heap_top_valid(S, he, hp, ht, hv, tver):
            p = inv[hp[0]]
            heap_pop(S, he, hp, ht, hv)
            dup = False
            for j in range(npick):
                if picked[j] == p:
                    dup = True
            if not dup:
                picked[npick] = p
                npick += 1
            if S[S_NVERT] + npick >= max_vertices:
                break
        for j in range(npick):
            p = picked[j]
            if is_vertex[p] or blocked[p]:
                continue
            ok = _insert(p, method, S, F, ix, iy, fx, fy, fz, gx, gy, tv, tn, tc, head, nxt,
                         owner, side, oedge, blocked, is_vertex, perr, tsse, tcnt, terr,
                         tworst, tver, tstamp, touched, pool, stack, bverts, bnext, bprev,
                         btri, he, hp, ht, hv, rank, mt)
            if ok:
                order[S[S_STEPS]] = p
                S[S_STEPS] += 1
        hist_n[nhist] = S[S_NVERT]
        hist_max[nhist] = he[0] if heap_top_valid(S, he, hp, ht, hv, tver) else 0.0
        hist_rms[nhist] = np.sqrt(max(F[F_SSE], 0.0) / n)
        nhist += 1
    return nhist

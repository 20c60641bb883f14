"""Rays in any direction through an instanced canopy: a two-level bounding volume hierarchy.

A BVH over each prototype's triangles in its own frame, and one over the instances' world
bounding boxes; a ray reaching an instance is carried into the prototype's frame by the
inverse of the instance's affine transform (its direction unnormalized, so the ray
parameter ``t`` is the world one) and traced through the prototype's BVH. Memory is the
prototypes' triangles and trees, and two 3x4 matrices and a box per instance: the 57
million world triangles of the 50,000-leaf canopy are never made. This is the engine of
``scatter=True`` with ``engine='instanced'`` (:mod:`~leafsurf.canopy.scatter`); embreex,
the Embree binding, has no instancing.

Trees: median split of the centroids along the widest axis, at most ``LEAF_SIZE`` items in
a leaf node. Triangles: Moller-Trumbore, hits with ``t > 0``, both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["InstancedBVH", "build", "cast"]

LEAF_SIZE = 4
_STACK = 64                     # depth of a tree of 2**64 items


@numba.njit(cache=True)
def _tree(lo, hi, leaf_size):  # pragma: no cover - compiled
    """BVH of boxes [lo, hi] ((n, 3) each): node boxes (N, 3) x 2, ``first`` (left child of
    an inner node, first item of a leaf node), ``count`` (0 for inner nodes), and the item
    order (n,) the leaf nodes index."""
    n = lo.shape[0]
    cap = max(2 * n, 1)
    nlo = np.empty((cap, 3))
    nhi = np.empty((cap, 3))
    first = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    order = np.arange(n)
    cen = 0.5 * (lo + hi)
    st_node = np.empty(cap, np.int64)
    st_a = np.empty(cap, np.int64)
    st_b = np.empty(cap, np.int64)
    n_nodes = 1
    top = 0
    st_node[0], st_a[0], st_b[0] = 0, 0, n
    if n == 0:
        nlo[0] = np.inf
        nhi[0] = -np.inf
        return nlo[:1], nhi[:1], first[:1], count[:1], order
    while top >= 0:
        node, a, b = st_node[top], st_a[top], st_b[top]
        top -= 1
        blo = np.full(3, np.inf)
        bhi = np.full(3, -np.inf)
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for j in range(a, b):
            i = order[j]
            for c in range(3):
                blo[c] = min(blo[c], lo[i, c])
                bhi[c] = max(bhi[c], hi[i, c])
                clo[c] = min(clo[c], cen[i, c])
                chi[c] = max(chi[c], cen[i, c])
        nlo[node] = blo
        nhi[node] = bhi
        ext = chi - clo
        axis = int(np.argmax(ext))
        if b - a <= leaf_size or ext[axis] <= 0.0:
            first[node], count[node] = a, b - a
            continue
        seg = order[a:b].copy()
        key = cen[seg, axis]
        order[a:b] = seg[np.argsort(key)]
        mid = (a + b) // 2
        left = n_nodes
        n_nodes += 2
        first[node], count[node] = left, 0
        top += 1
        st_node[top], st_a[top], st_b[top] = left, a, mid
        top += 1
        st_node[top], st_a[top], st_b[top] = left + 1, mid, b
    return nlo[:n_nodes], nhi[:n_nodes], first[:n_nodes], count[:n_nodes], order


@numba.njit(inline="always")
def _entry(lo, hi, node, ox, oy, oz, ix, iy, iz, tmax):  # pragma: no cover - compiled
    """Ray parameter where the ray enters the node's box, inf if it misses it before
    ``tmax``."""
    t1 = (lo[node, 0] - ox) * ix
    t2 = (hi[node, 0] - ox) * ix
    tmin_, tmax_ = min(t1, t2), max(t1, t2)
    t1 = (lo[node, 1] - oy) * iy
    t2 = (hi[node, 1] - oy) * iy
    tmin_, tmax_ = max(tmin_, min(t1, t2)), min(tmax_, max(t1, t2))
    t1 = (lo[node, 2] - oz) * iz
    t2 = (hi[node, 2] - oz) * iz
    tmin_, tmax_ = max(tmin_, min(t1, t2)), min(tmax_, max(t1, t2))
    tmin_ = max(tmin_, 0.0)
    if tmax_ >= tmin_ and tmin_ <= tmax:
        return tmin_
    return np.inf


@numba.njit(inline="always")
def _inv(x):  # pragma: no cover - compiled
    return 1.0 / x if x != 0.0 else 1e300


@numba.njit(inline="always")
def _push_children(lo, hi, a, stack, dist, top, ox, oy, oz, ix, iy, iz, best
                   ):  # pragma: no cover - compiled
    """Push the children ``a`` and ``a + 1`` of an inner node that the ray enters (before
    ``best``) onto ``stack``/``dist``, the nearer one last (popped first); the new top."""
    ea = _entry(lo, hi, a, ox, oy, oz, ix, iy, iz, best)
    eb = _entry(lo, hi, a + 1, ox, oy, oz, ix, iy, iz, best)
    if ea > eb:
        a, ea, eb = a + 1, eb, ea
        b = a - 1
    else:
        b = a + 1
    if eb < np.inf:
        top += 1
        stack[top], dist[top] = b, eb
    if ea < np.inf:
        top += 1
        stack[top], dist[top] = a, ea
    return top


@numba.njit(parallel=True, cache=True)
def _cast(origins, directions, tris, p_lo, p_hi, p_first, p_count, p_order, p_root,
          inst_proto, inst_inv, t_lo, t_hi, t_first, t_count, t_order
          ):  # pragma: no cover - compiled
    r = origins.shape[0]
    hit_inst = np.full(r, -1, np.int64)
    hit_tri = np.full(r, -1, np.int64)
    hit_t = np.full(r, np.inf)
    for k in numba.prange(r):
        ox, oy, oz = origins[k, 0], origins[k, 1], origins[k, 2]
        dx, dy, dz = directions[k, 0], directions[k, 1], directions[k, 2]
        ix, iy, iz = _inv(dx), _inv(dy), _inv(dz)
        best = np.inf
        bi = -1
        bt = -1
        stack = np.empty(_STACK, np.int64)
        pstack = np.empty(_STACK, np.int64)
        dist = np.empty(_STACK)
        pdist = np.empty(_STACK)
        top = -1
        e = _entry(t_lo, t_hi, 0, ox, oy, oz, ix, iy, iz, best)
        if e < np.inf:
            top = 0
            stack[0] = 0
            dist[0] = e
        while top >= 0:
            node = stack[top]
            if dist[top] > best:
                top -= 1
                continue
            top -= 1
            if t_count[node] == 0:            # near child popped first
                top = _push_children(t_lo, t_hi, t_first[node], stack, dist, top,
                                     ox, oy, oz, ix, iy, iz, best)
                continue
            for j in range(t_first[node], t_first[node] + t_count[node]):
                inst = t_order[j]
                m = inst_inv[inst]
                # the ray in the prototype's frame
                lx = m[0, 0] * ox + m[0, 1] * oy + m[0, 2] * oz + m[0, 3]
                ly = m[1, 0] * ox + m[1, 1] * oy + m[1, 2] * oz + m[1, 3]
                lz = m[2, 0] * ox + m[2, 1] * oy + m[2, 2] * oz + m[2, 3]
                ex = m[0, 0] * dx + m[0, 1] * dy + m[0, 2] * dz
                ey = m[1, 0] * dx + m[1, 1] * dy + m[1, 2] * dz
                ez = m[2, 0] * dx + m[2, 1] * dy + m[2, 2] * dz
                jx, jy, jz = _inv(ex), _inv(ey), _inv(ez)
                p = inst_proto[inst]
                root = p_root[p]
                ptop = -1
                e = _entry(p_lo, p_hi, root, lx, ly, lz, jx, jy, jz, best)
                if e < np.inf:
                    ptop = 0
                    pstack[0] = root
                    pdist[0] = e
                while ptop >= 0:
                    pn = pstack[ptop]
                    if pdist[ptop] > best:
                        ptop -= 1
                        continue
                    ptop -= 1
                    if p_count[pn] == 0:
                        ptop = _push_children(p_lo, p_hi, root + p_first[pn], pstack, pdist,
                                              ptop, lx, ly, lz, jx, jy, jz, best)
                        continue
                    for q in range(p_first[pn], p_first[pn] + p_count[pn]):
                        t = p_order[q]
                        ax, ay, az = tris[t, 0, 0], tris[t, 0, 1], tris[t, 0, 2]
                        e1x, e1y, e1z = tris[t, 1, 0] - ax, tris[t, 1, 1] - ay, tris[t, 1, 2] - az
                        e2x, e2y, e2z = tris[t, 2, 0] - ax, tris[t, 2, 1] - ay, tris[t, 2, 2] - az
                        px = ey * e2z - ez * e2y
                        py = ez * e2x - ex * e2z
                        pz = ex * e2y - ey * e2x
                        det = e1x * px + e1y * py + e1z * pz
                        if det == 0.0:
                            continue
                        inv = 1.0 / det
                        sx, sy, sz = lx - ax, ly - ay, lz - az
                        u = (sx * px + sy * py + sz * pz) * inv
                        if u < 0.0 or u > 1.0:
                            continue
                        qx = sy * e1z - sz * e1y
                        qy = sz * e1x - sx * e1z
                        qz = sx * e1y - sy * e1x
                        v = (ex * qx + ey * qy + ez * qz) * inv
                        if v < 0.0 or u + v > 1.0:
                            continue
                        tt = (e2x * qx + e2y * qy + e2z * qz) * inv
                        if 0.0 < tt < best:
                            best, bi, bt = tt, inst, t
        hit_inst[k], hit_tri[k], hit_t[k] = bi, bt, best
    return hit_inst, hit_tri, hit_t


@dataclass(eq=False)
class InstancedBVH:
    """The two trees of an :class:`~leafsurf.canopy._instanced.InstancedScene` (make one
    with :func:`build`), and each prototype triangle's unit normal in its frame."""

    scene: object
    p_lo: np.ndarray
    p_hi: np.ndarray
    p_first: np.ndarray
    p_count: np.ndarray
    p_order: np.ndarray
    p_root: np.ndarray
    inst_inv: np.ndarray
    t_lo: np.ndarray
    t_hi: np.ndarray
    t_first: np.ndarray
    t_count: np.ndarray
    t_order: np.ndarray
    normals: np.ndarray

    @property
    def nbytes(self) -> int:
        """Memory of the trees and matrices, bytes (the prototypes' triangles apart)."""
        return sum(getattr(self, f).nbytes for f in (
            "p_lo", "p_hi", "p_first", "p_count", "p_order", "p_root", "inst_inv", "t_lo",
            "t_hi", "t_first", "t_count", "t_order", "normals"))


def _world_boxes(sc, plo, phi) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box of each instance from its prototype's box's 8 corners."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    lo, hi = plo[sc.inst_proto], phi[sc.inst_proto]                  # (k, 3)
    pts = lo[:, None, :] + corners[None] * (hi - lo)[:, None, :]     # (k, 8, 3)
    w = np.einsum("kij,kcj->kci", sc.inst_m[:, :, :3], pts) + sc.inst_m[:, None, :, 3]
    return w.min(axis=1), w.max(axis=1)


def build(sc) -> InstancedBVH:
    """The :class:`InstancedBVH` of an InstancedScene (prototype trees, then the instance
    tree)."""
    tris = sc.proto_tris
    start = sc.proto_start
    parts = {k: [] for k in ("lo", "hi", "first", "count", "order")}
    roots = []
    n_nodes = 0
    plo = np.zeros((len(start) - 1, 3))
    phi = np.zeros((len(start) - 1, 3))
    for p in range(len(start) - 1):
        t = tris[start[p]:start[p + 1]]
        if len(t) == 0:                 # never reached: its instances are left out below
            t = np.zeros((1, 3, 3))
        lo, hi = t.min(axis=1), t.max(axis=1)
        nlo, nhi, first, count, order = _tree(np.ascontiguousarray(lo), np.ascontiguousarray(hi),
                                              LEAF_SIZE)
        roots.append(n_nodes)
        n_nodes += len(nlo)
        plo[p], phi[p] = nlo[0], nhi[0]
        parts["lo"].append(nlo)
        parts["hi"].append(nhi)
        # leaf nodes index triangles: p_order holds global triangle ids, first is the
        # position in the concatenated order
        leaf = count > 0
        first = first.copy()
        first[leaf] += start[p]
        parts["first"].append(first)
        parts["count"].append(count)
        parts["order"].append((order + start[p])[:start[p + 1] - start[p]])
    m = sc.inst_m
    lin = np.linalg.inv(m[:, :, :3])
    inv = np.concatenate([lin, -np.einsum("kij,kj->ki", lin, m[:, :, 3])[:, :, None]], axis=2)
    wlo, whi = _world_boxes(sc, plo, phi)
    valid = np.flatnonzero(np.diff(start)[sc.inst_proto] > 0)      # prototypes with triangles
    t_lo, t_hi, t_first, t_count, t_order = _tree(np.ascontiguousarray(wlo[valid]),
                                                  np.ascontiguousarray(whi[valid]), 1)
    t_order = valid[t_order]
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    nrm = np.cross(e1, e2)
    nrm /= np.where(np.linalg.norm(nrm, axis=1, keepdims=True) > 0,
                    np.linalg.norm(nrm, axis=1, keepdims=True), 1.0)
    return InstancedBVH(sc, np.concatenate(parts["lo"]), np.concatenate(parts["hi"]),
                        np.concatenate(parts["first"]), np.concatenate(parts["count"]),
                        np.concatenate(parts["order"]), np.asarray(roots, np.int64),
                        np.ascontiguousarray(inv), t_lo, t_hi, t_first, t_count, t_order, nrm)


def cast(bvh: InstancedBVH, origins: np.ndarray, directions: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hits of rays: (instance (r,) int, -1 for a miss; hit point (r, 3) world;
    unit world normal of the triangle hit (r, 3); prototype triangle (r,) int)."""
    sc = bvh.scene
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.ascontiguousarray(directions, dtype=np.float64)
    inst, tri, t = _cast(o, d, sc.proto_tris, bvh.p_lo, bvh.p_hi, bvh.p_first, bvh.p_count,
                         bvh.p_order, bvh.p_root, sc.inst_proto, bvh.inst_inv, bvh.t_lo,
                         bvh.t_hi, bvh.t_first, bvh.t_count, bvh.t_order)
    hit = inst >= 0
    loc = np.where(hit[:, None], o + np.where(hit, t, 0.0)[:, None] * d, np.nan)
    # normals transform by the inverse transpose of the linear part
    n = np.zeros((len(o), 3))
    ih, th = inst[hit], tri[hit]
    nl = bvh.normals[th]
    nw = np.einsum("kji,kj->ki", bvh.inst_inv[ih, :, :3], nl)
    nw /= np.linalg.norm(nw, axis=1, keepdims=True)
    n[hit] = nw
    return inst, loc, n, tri

"""Write a 1,000-plant x 50-leaf canopy (50,000 leaves of 5 shapes) as an instanced USD
PointInstancer and as flattened meshes; print times, file sizes and their ratios.

Run from the repository root::

    python benchmarks/bench_canopy.py [--plants 1000] [--leaves 50] [--out DIR]

Leaf shapes are 5 synthetic blades of ~200 triangles each; leaves follow a phyllotaxis
(137.5 degree divergence, rising insertion, random inclination and size) on plants laid out in
rows with random rotations.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from leafsurf.canopy.scene import from_interpretations, layout
from leafsurf.canopy.usd import read_usd_canopy_triangles, write_usd_canopy

from _results import write_results


def blade(length: float, width: float, bend: float, nu: int = 21, nv: int = 6) -> trimesh.Trimesh:
    """A leaf in the L-Py surface frame: base at the origin, midrib +z, upper side +x."""
    s, t = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="ij")
    s, t = s.ravel(), t.ravel()
    half = 0.5 * width * np.sin(np.pi * (0.05 + 0.9 * s ** 0.7))
    y = (2 * t - 1) * half
    pts = np.column_stack([bend * length * s ** 2, y, length * s])
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.vstack([np.column_stack([a.ravel(), d.ravel(), c.ravel()]),
                       np.column_stack([a.ravel(), c.ravel(), b.ravel()])])
    return trimesh.Trimesh(pts, faces, process=False)


def build(n_plants: int, n_leaves: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    protos = [blade(0.3 + 0.1 * k, 0.05 + 0.01 * k, 0.1 * (k - 2)) for k in range(5)]
    plants = []
    for _ in range(n_plants):
        frames = []
        for j in range(n_leaves):
            m = np.eye(4)
            m[:3, :3] = Rotation.from_euler(
                "zy", [137.5 * j, rng.uniform(30, 80)], degrees=True).as_matrix()
            m[:3, 3] = (0, 0, 0.03 * j)
            frames.append((m, int(rng.integers(5)), rng.uniform(0.6, 1.2, 3)))
        plants.append(frames)
    pos, rot = layout(n_plants, spacing=0.2, row_spacing=0.75, rows=max(1, n_plants // 40))
    return from_interpretations(
        [[f[0] for f in p] for p in plants], protos, positions=pos, rotations=rot,
        prototype=lambda m, it=iter([f[1] for p in plants for f in p]): next(it),
        scale=lambda m, it=iter([f[2] for p in plants for f in p]): next(it),
        stems=[[((0, 0, 0), (0, 0, 0.03 * n_leaves), 0.01)]] * n_plants, units="m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=1000)
    ap.add_argument("--leaves", type=int, default=50)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="bench_canopy_")
    os.makedirs(out, exist_ok=True)
    t = time.perf_counter()
    canopy = build(args.plants, args.leaves)
    print(f"canopy: {len(canopy):,} leaves of {len(canopy.prototypes)} shapes, "
          f"{canopy.n_triangles:,} triangles (built in {time.perf_counter() - t:.1f} s)")
    rows = {}
    for label, kw in [("instanced", {}), ("flattened", {"flatten": True})]:
        path = os.path.join(out, f"canopy_{label}.usdc")
        t = time.perf_counter()
        write_usd_canopy(path, canopy, **kw)
        dt = time.perf_counter() - t
        t = time.perf_counter()
        tris, _ = read_usd_canopy_triangles(path)
        dr = time.perf_counter() - t
        rows[label] = (dt, os.path.getsize(path), dr)
        print(f"{label:10s} write {dt:6.2f} s   size {rows[label][1] / 1e6:8.2f} MB   "
              f"read back {dr:5.2f} s ({len(tris):,} triangles)")
    (ti, si, _), (tf, sf, _) = rows["instanced"], rows["flattened"]
    print(f"flattened / instanced: time x{tf / ti:.1f}, size x{sf / si:.1f}")
    write_results(
        "bench_canopy", "Canopies: USD PointInstancer against flattened meshes",
        ["USD file", "write (s)", "size (MB)", "read back (s)"],
        [[label, f"{dt:.2f}", f"{size / 1e6:.2f}", f"{dr:.2f}"]
         for label, (dt, size, dr) in rows.items()],
        notes=f"{len(canopy):,} leaves ({args.plants:,} plants x {args.leaves}) of "
              f"{len(canopy.prototypes)} shapes, {canopy.n_triangles:,} triangles, written by "
              "`leafsurf.canopy.usd.write_usd_canopy` and read back.",
        extra=f"Flattened / instanced: time x{tf / ti:.1f}, size x{sf / si:.1f}.")
    print(f"files in {out}")


if __name__ == "__main__":
    main()

"""Mitsuba 3 as an independent reference for :mod:`leafsurf.canopy.light` (tests and
benchmarks only).

* Direct light: Mitsuba's own ray intersector (its BVH, not Embree's) casts the same parallel
  rays; per leaf, the count of first hits.
* Scattered light: Mitsuba's path tracer with an ``irradiancemeter`` on each leaf, leaves a
  Lambertian reflector-transmitter (a small Python BSDF: Mitsuba 3 has no diffuse
  transmitter), the soil a Lambertian ``diffuse`` square. The sun is a ``directional``
  emitter: a delta light, which a sensor's own rays never meet, so the meters measure the
  light scattered onto each leaf (the direct beam is the first check's). A meter sees one
  side: the scene is rendered again with every leaf's faces flipped for the other side.

The ``scalar_rgb`` variant is used: the LLVM variants need a matching system libLLVM.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
import trimesh

VARIANT = "scalar_rgb"


def _mi():
    import mitsuba as mi
    mi.set_variant(VARIANT)
    if "leafsurf_leaf" not in _REGISTERED:
        mi.register_bsdf("leafsurf_leaf", lambda props: _leaf_bsdf(mi)(props))
        _REGISTERED.add("leafsurf_leaf")
    return mi


_REGISTERED: set = set()
_CLASS: dict = {}


def _leaf_bsdf(mi):
    if "leaf" in _CLASS:
        return _CLASS["leaf"]
    import drjit as dr

    class LeafBSDF(mi.BSDF):
        """Lambertian reflectance r on the incident side, transmittance t through."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.r = props.get("reflectance", 0.1)
            self.t = props.get("transmittance", 0.05)
            flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
                     | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide)
            self.m_components = [flags]
            self.m_flags = flags

        def _lobe(self, si, wo):
            same = mi.Frame3f.cos_theta(si.wi) * mi.Frame3f.cos_theta(wo) > 0
            return dr.select(same, self.r, self.t)

        def sample(self, ctx, si, sample1, sample2, active=True):
            s = self.r + self.t
            refl = sample1 * s < self.r
            local = mi.warp.square_to_cosine_hemisphere(sample2)
            side = dr.select(mi.Frame3f.cos_theta(si.wi) >= 0, 1.0, -1.0)
            side = side * dr.select(refl, 1.0, -1.0)
            bs = mi.BSDFSample3f()
            bs.wo = mi.Vector3f(local.x, local.y, local.z * side)
            bs.pdf = local.z * dr.inv_pi * dr.select(refl, self.r, self.t) / s
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+dr.select(refl, mi.BSDFFlags.DiffuseReflection,
                                                   mi.BSDFFlags.DiffuseTransmission))
            bs.sampled_component = 0
            return bs, mi.Spectrum(s)

        def eval(self, ctx, si, wo, active=True):
            return mi.Spectrum(self._lobe(si, wo) * dr.inv_pi
                               * dr.abs(mi.Frame3f.cos_theta(wo)))

        def pdf(self, ctx, si, wo, active=True):
            return (self._lobe(si, wo) / (self.r + self.t) * dr.inv_pi
                    * dr.abs(mi.Frame3f.cos_theta(wo)))

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def to_string(self):
            return f"LeafBSDF[r={self.r}, t={self.t}]"

    _CLASS["leaf"] = LeafBSDF
    return LeafBSDF


def _write(mesh: trimesh.Trimesh, path: str, flip: bool = False) -> str:
    faces = np.asarray(mesh.faces)[:, ::-1] if flip else np.asarray(mesh.faces)
    trimesh.Trimesh(mesh.vertices, faces, process=False).export(path)
    return path


def first_hits(meshes, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Per mesh, how many of the parallel rays (origins (k, 3), one direction) hit it first."""
    mi = _mi()
    with tempfile.TemporaryDirectory() as tmp:
        d = {"type": "scene"}
        for i, m in enumerate(meshes):
            d[f"leaf{i:05d}"] = {"type": "ply", "filename": _write(m, os.path.join(
                tmp, f"{i}.ply"))}
        scene = mi.load_dict(d)
    index = {s.id(): int(s.id()[4:]) for s in scene.shapes()}
    counts = np.zeros(len(meshes), dtype=np.int64)
    v = mi.Vector3f(*map(float, direction))
    for o in np.asarray(origins, dtype=float):
        si = scene.ray_intersect(mi.Ray3f(mi.Point3f(*o), v))
        if si.is_valid():
            counts[index[si.shape.id()]] += 1
    return counts


def scattered_flux(meshes, toward_sun: np.ndarray, *, reflectance: float,
                   transmittance: float, soil: float, soil_size: float = 100.0,
                   spp: int = 4096, max_depth: int = 64, seed: int = 0) -> np.ndarray:
    """Per mesh, the scattered flux reaching it (both sides), for a sun of irradiance 1
    normal to its beam (so in units² of the meshes). ``soil`` 0: no soil (black)."""
    mi = _mi()
    areas = np.array([m.area for m in meshes])
    total = np.zeros(len(meshes))
    h = soil_size / 2
    ground = trimesh.Trimesh([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]],
                             [[0, 1, 2], [0, 2, 3]], process=False)
    with tempfile.TemporaryDirectory() as tmp:
        for flip in (False, True):
            d = {"type": "scene", "integrator": {"type": "path", "max_depth": max_depth},
                 "sun": {"type": "directional", "irradiance": 1.0,
                         "direction": [-float(c) for c in toward_sun]}}
            if soil > 0:
                d["soil"] = {"type": "ply", "filename": _write(ground, os.path.join(tmp,
                                                                                   "s.ply")),
                             "bsdf": {"type": "diffuse", "reflectance": soil}}
            for i, m in enumerate(meshes):
                d[f"leaf{i:05d}"] = {
                    "type": "ply", "filename": _write(m, os.path.join(tmp, f"{i}{flip}.ply"),
                                                      flip),
                    "bsdf": {"type": "leafsurf_leaf", "reflectance": reflectance,
                             "transmittance": transmittance},
                    "sensor": {"type": "irradiancemeter", "id": f"meter{i:05d}",
                               "film": {"type": "hdrfilm", "width": 1, "height": 1,
                                        "rfilter": {"type": "box"}},
                               "sampler": {"type": "independent", "sample_count": spp,
                                           "seed": seed + i}}}
            scene = mi.load_dict(d)
            for k, sensor in enumerate(scene.sensors()):
                i = int(sensor.id()[5:])
                img = np.asarray(mi.render(scene, sensor=k, seed=seed + k + 1000 * flip))
                total[i] += float(img.ravel()[0]) * areas[i]
    return total

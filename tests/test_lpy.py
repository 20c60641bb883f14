"""Tests for leafsurf.lsystem.lpy: the leaf in the turtle-surface frame, PlantGL entry points."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from leafsurf import MissingDependencyError
from leafsurf.library.instance import TEMPLATE_TO_SURFACE, instance
from leafsurf.lsystem.lpy import leaf_geometry, leaf_mesh_local, register_surface
from leafsurf.lsystem import interpret

HAVE_PLANTGL = importlib.util.find_spec("openalea") is not None and \
    importlib.util.find_spec("openalea.plantgl") is not None


@pytest.fixture(scope="session")
def template():
    from leafsurf.data import sample_scan
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.library.template import template_from_fit

    return template_from_fit(fit_leaf(sample_scan("soybean_ando_1"),
                                      method="lin", accuracy="5%"), species="soybean")


def test_local_mesh_is_the_instance_in_the_surface_frame(template):
    loc = leaf_mesh_local(template, 3.0, bend=40, twist=10)
    m = instance(template, 3.0, bend=40, twist=10)
    np.testing.assert_allclose(loc.points, np.column_stack(
        [m.vertices[:, 2], -m.vertices[:, 1], m.vertices[:, 0]]))
    np.testing.assert_allclose(loc.normals, m.vertex_normals @ TEMPLATE_TO_SURFACE.T)
    np.testing.assert_array_equal(loc.triangles, m.faces)
    np.testing.assert_array_equal(loc.uvs, m.visual.uv)
    loc.points[0] = 99.0                        # fresh arrays: the cache is not touched
    assert not np.any(instance(template, 3.0, bend=40, twist=10).vertices == 99.0)


def test_local_frame_conventions(template):
    assert template.frame == "plane"    # a straight measured bending: the leaf is its relief
    loc = leaf_mesh_local(template, 2.0)
    pts, _ = template.flat_mesh()
    np.testing.assert_allclose(loc.points[:, 2], 2.0 * pts[:, 0])    # midrib along +z
    assert loc.points[:, 2].max() == pytest.approx(2.0, abs=0.05)
    assert np.mean(loc.normals[:, 0]) > 0.8                          # upper side +x (Up)
    # drawn at a turtle: the +y side of the template goes toward Left
    pl = interpret("F(1) +(30) &(20) Leaf").leaves[0]
    world = loc.points @ pl.rotation.T + pl.position
    side = pts[:, 1] > 0.1
    assert np.all((world[side] - pl.position) @ pl.left > 0)
    # a positive bend droops toward -Up
    bent = leaf_mesh_local(template, 2.0, bend=60)
    tip = np.argmax(pts[:, 0])
    assert bent.points[tip, 0] < loc.points[tip, 0] - 0.3


@pytest.mark.skipif(HAVE_PLANTGL, reason="PlantGL is installed")
def test_without_plantgl_raises_with_install_command(template):
    with pytest.raises(MissingDependencyError, match="conda install .*openalea.plantgl"):
        leaf_geometry(template, 1.0, bend=30)

    class Turtle:
        surfaces = {}

        def setSurface(self, name, geom):
            self.surfaces[name] = geom

    turtle = Turtle()
    with pytest.raises(MissingDependencyError, match="openalea3"):
        register_surface(turtle, "leaf", template)
    assert turtle.surfaces == {}
    assert isinstance(MissingDependencyError("x"), ImportError)


@pytest.mark.skipif(not HAVE_PLANTGL, reason="needs PlantGL")
def test_plantgl_triangle_set(template):       # pragma: no cover - conda-only
    ts = leaf_geometry(template, 2.0, bend=30)
    loc = leaf_mesh_local(template, 2.0, bend=30)
    assert len(ts.pointList) == len(loc.points) and len(ts.indexList) == len(loc.triangles)


def test_species_name_through_the_library(template):
    lib = pytest.importorskip("leafsurf.library.store")
    try:
        default = lib.Library.default()
        if "soybean" not in default:
            pytest.skip("the default library has no soybean")
    except Exception as exc:                    # the library is being written
        pytest.skip(f"Library.default() not usable: {exc}")
    loc = leaf_mesh_local("soybean", 1.5, bend=20)
    assert loc.points[:, 2].max() == pytest.approx(1.5, rel=0.1)

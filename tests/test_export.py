"""Exporters: write -> read round trips for every format, USD compliance, the .geom grammar,
name sanitizing, the writer registry and atomic writes."""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pxr import Gf, Sdf, Usd, UsdGeom
from trimesh.visual import TextureVisuals

import geom_grammar
from leafsurf import OptionError
from leafsurf._errors import LeafsurfError, MissingDependencyError
from leafsurf.export import (SceneItem, UnsupportedFormatError, _atomic_path, sanitize_name,
                             unique_names, write, writers)
from leafsurf.export.geom import PLANTGL_KEYWORDS, read_geom, write_geom
from leafsurf.export.mesh import Z_UP_TO_Y_UP, write_mesh
from leafsurf.export.usd import meters_per_unit, read_usd_meshes, read_usd_trimeshes, write_usd
from common import SHARED_DIR

EXAMPLES = SHARED_DIR / "plantgl-formats" / "geom-examples"
EXAMPLE_FILES = ["generated_by_Scene_save.geom", "leaf2.geom", "petal.geom", "triangleset.geom"]
NAME = re.compile(r"[a-zA-Z_][0-9a-zA-Z_]*\Z")


# --- fixtures ----------------------------------------------------------------------------------

def leaf_mesh(nu: int = 9, nv: int = 7, length: float = 7.123456789, width: float = 3.3,
              bend: float = 0.15) -> trimesh.Trimesh:
    """A leaf-like grid in the L-Py surface frame: base near the origin, midrib along +Z, width
    along ±Y, bent towards +X; UVs are (s along the midrib, t across), both in [0, 1]."""
    s, t = np.meshgrid(np.linspace(0.0, 1.0, nu), np.linspace(0.0, 1.0, nv), indexing="ij")
    s, t = s.ravel(), t.ravel()
    half = 0.5 * width * np.sin(np.pi * (0.06 + 0.88 * s ** 0.8))     # ovate, never zero
    y = (2 * t - 1) * half
    points = np.column_stack([bend * length * s ** 2 + 0.05 * y ** 2, y, length * s])
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.vstack([np.column_stack([a.ravel(), d.ravel(), c.ravel()]),   # CCW seen from +X
                       np.column_stack([a.ravel(), c.ravel(), b.ravel()])])
    mesh = trimesh.Trimesh(points, faces, process=False,
                           visual=TextureVisuals(uv=np.column_stack([s, t])))
    assert np.all(mesh.vertex_normals[:, 0] > 0.5)      # the upper side faces +X
    return mesh


@pytest.fixture
def leaf():
    return leaf_mesh()


@pytest.fixture
def scene():
    return [SceneItem("leaf-A (left)", leaf_mesh(), (0.1, 0.6, 0.2), 3),
            SceneItem("leaf_A__left_", leaf_mesh(7, 5, length=5.0, bend=-0.1), (0.9, 0.8, 0.1)),
            SceneItem("Shape", leaf_mesh(5, 4, length=2.5), id=11)]


def compliance_errors(path) -> list[str]:
    """Errors of ``UsdUtils.ComplianceChecker`` (arkit off), or, in usd-core releases that no
    longer ship it (26.x), of every registered ``UsdValidation`` validator (errors and warnings)."""
    from pxr import UsdUtils
    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker(arkit=False, skipARKitRootLayerCheck=False,
                                             rootPackageOnly=False, skipVariants=False,
                                             verbose=False)
        checker.CheckCompliance(str(path))
        return list(checker.GetErrors()) + list(checker.GetFailedChecks())
    from pxr import UsdValidation
    context = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    bad = (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn)
    return [e.GetErrorAsString() for e in context.Validate(Usd.Stage.Open(str(path)))
            if e.GetType() in bad]


def triangles_by_coords(mesh_or_tris) -> np.ndarray:
    tris = mesh_or_tris.triangles if isinstance(mesh_or_tris, trimesh.Trimesh) else mesh_or_tris
    return np.asarray(tris, dtype=np.float64)


# --- names -------------------------------------------------------------------------------------

def test_sanitize_name_gives_identifiers():
    for raw in ["leaf-1", "3rd leaf", "", "é", "a.b/c", "ok_name"]:
        assert NAME.match(sanitize_name(raw))
    assert sanitize_name("ok_name") == "ok_name"
    assert sanitize_name("leaf-1") == "leaf_1"


def test_unique_names_after_sanitizing():
    names = unique_names(["a-b", "a_b", "a b", "a_b_2"])
    assert len(set(names)) == 4 and all(NAME.match(n) for n in names)
    assert unique_names(["Shape", "True"], reserved=PLANTGL_KEYWORDS) == ["Shape_", "True_"]


def test_geom_names_sanitized_unique_and_not_keywords(tmp_path, scene):
    path = write_geom(tmp_path / "s.geom", scene)
    parsed = geom_grammar.parse_file(path)            # a '-' or a keyword name would fail here
    names = [o.name for o in parsed.objects]
    assert len(names) == len(set(names)) == 9
    assert all(NAME.match(n) and n not in PLANTGL_KEYWORDS for n in names)
    shapes = [o.name for o in parsed.objects if o.type == "Shape"]
    assert shapes == ["leaf_A__left_", "leaf_A__left__2", "Shape_"]
    assert "leaf-A" not in path.read_text()


# --- .geom -------------------------------------------------------------------------------------

@pytest.mark.parametrize("fname", EXAMPLE_FILES)
def test_grammar_parses_shared_examples(fname):
    parsed = geom_grammar.parse_file(EXAMPLES / fname)
    assert parsed.objects and not parsed.warnings


def test_grammar_rejects_what_plantgl_rejects():
    for bad in ["TriangleSet leaf-1 { PointList [<0,0,0>] IndexList [[0,0,0]] }",
                "TriangleSet Shape { PointList [<0,0,0>] }",           # keyword as a name
                "Shape s { Geometry later }  TriangleSet later { PointList [<0,0,0>] }",
                "TriangleSet t { IndexList [[0,-1,2]] }",
                "Material m { Ambient <256,0,0> }",
                "TriangleSet t { PointList [<1,2>] }",
                "TriangleSet t { PointList [<0,0,0>] }  Material t { }",
                "(# unterminated"]:
        with pytest.raises(geom_grammar.GeomSyntaxError):
            geom_grammar.parse(bad)
    assert geom_grammar.parse("TriangleSet { PointList [<0,0,0>] }").warnings   # unnamed


def test_read_geom_shared_examples():
    (ico,) = read_geom(EXAMPLES / "triangleset.geom")          # no Shape: named geometry
    assert (ico.name, ico.points.shape, ico.triangles.shape) == ("triangle_set", (12, 3), (20, 3))
    assert ico.material.ambient == (80, 80, 80) and ico.normals is None
    ast = geom_grammar.parse_file(EXAMPLES / "triangleset.geom").objects[0]
    np.testing.assert_array_equal(ico.points, ast.fields["PointList"])
    np.testing.assert_array_equal(ico.triangles, ast.fields["IndexList"])

    a, b = read_geom(EXAMPLES / "generated_by_Scene_save.geom")
    assert (a.name, a.id, b.name, b.id) == ("leaf_1", 1, "leaf_2", 2)
    assert a.material == ("leafgreen", (30, 120, 20), 1.0)
    np.testing.assert_array_equal(a.uvs, [[0.5, 0], [0, 0.5], [1, 0.5], [0.5, 1]])
    # leaf_2 = Translated <1,0,0> ( Oriented Primary <0,0,1> ( Scaled 2 ( leaf_A ) ) ):
    # local X -> +Z, Y -> +Y, Z -> X x Y... = -X; so the tip (0,0,1) lands at (1,0,0) - 2 X
    np.testing.assert_allclose(b.points, [[1, 0, 0], [0, -0.4, 0], [0, 0.4, 0], [-1, 0, 0]],
                               atol=1e-15)
    np.testing.assert_allclose(b.normals, [[0, 0, 1]] * 4, atol=1e-15)

    assert read_geom(EXAMPLES / "leaf2.geom") == []            # BezierPatch only
    assert read_geom(EXAMPLES / "petal.geom") == []


def test_geom_round_trip_is_exact(tmp_path, scene):
    path = write_geom(tmp_path / "scene.geom", scene)
    shapes = read_geom(path)
    assert [s.id for s in shapes] == [3, 1, 11]
    for item, shape in zip(scene, shapes):
        np.testing.assert_array_equal(shape.points, item.mesh.vertices)
        np.testing.assert_array_equal(shape.triangles, item.mesh.faces)
        np.testing.assert_array_equal(shape.normals, item.mesh.vertex_normals)
        np.testing.assert_array_equal(shape.uvs, item.mesh.visual.uv)
        assert shape.material.ambient == tuple(round(255 * c) for c in item.color)
        assert shape.material.diffuse == 1.0


def test_geom_output_checked_by_strict_grammar(tmp_path, scene):
    path = write_geom(tmp_path / "scene.geom", scene)
    parsed = geom_grammar.parse_file(path)
    assert not parsed.warnings
    assert [o.type for o in parsed.objects] == ["TriangleSet", "Material", "Shape"] * 3
    for item, ts in zip(scene, parsed.objects[::3]):           # independent of read_geom
        np.testing.assert_array_equal(ts.fields["PointList"], item.mesh.vertices)
        np.testing.assert_array_equal(ts.fields["IndexList"], item.mesh.faces)
        np.testing.assert_array_equal(ts.fields["NormalList"], item.mesh.vertex_normals)
        np.testing.assert_array_equal(ts.fields["TexCoordList"], item.mesh.visual.uv)
        assert "CCW" not in ts.fields                          # default, left out like Printer
    shape = parsed.objects[2]
    assert shape.fields["Id"] == 3
    assert shape.fields["Geometry"].target is parsed.objects[0]
    assert shape.fields["Appearance"].target is parsed.objects[1]


def test_geom_precision_option(tmp_path, leaf):
    exact = write_geom(tmp_path / "exact.geom", leaf)
    short = write_geom(tmp_path / "short.geom", leaf, precision=6)
    assert short.stat().st_size < exact.stat().st_size
    (s,) = read_geom(short)
    np.testing.assert_allclose(s.points, leaf.vertices, rtol=1e-5, atol=1e-5)
    assert not np.array_equal(s.points, leaf.vertices)         # 6 digits are lossy
    geom_grammar.parse_file(short)
    with pytest.raises(ValueError, match="precision"):
        write_geom(tmp_path / "bad.geom", leaf, precision=0)


def test_geom_rejects_bad_meshes(tmp_path, leaf):
    bad = trimesh.Trimesh(leaf.vertices * np.nan, leaf.faces, process=False)
    with pytest.raises(ValueError, match="non-finite"):
        write_geom(tmp_path / "x.geom", bad)
    with pytest.raises(ValueError, match="at least one"):
        write_geom(tmp_path / "x.geom", [])
    with pytest.raises(ValueError, match="color"):
        write_geom(tmp_path / "x.geom", [SceneItem("a", leaf, (0, 0, 2))])
    assert list(tmp_path.iterdir()) == []


# --- USD ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_usd_compliant_and_round_trip(tmp_path, scene, suffix):
    path = write_usd(tmp_path / f"scene{suffix}", scene, meters_per_unit="mm")
    assert compliance_errors(path) == []
    head = path.read_bytes()[:8]
    assert head.startswith(b"#usda") if suffix == ".usda" else head == b"PXR-USDC"
    meshes = read_usd_meshes(path)
    assert [p for p, _ in meshes] == ["/leaves/leaf_A__left_", "/leaves/leaf_A__left__2",
                                      "/leaves/Shape"]
    for item, (_, tris) in zip(scene, meshes):                # float32 points
        np.testing.assert_allclose(tris, triangles_by_coords(item.mesh), rtol=1e-6, atol=1e-6)


def test_usd_stage_contents(tmp_path, leaf):
    path = write_usd(tmp_path / "leaf.usda", SceneItem("leaf", leaf, (0.25, 0.5, 0.75)),
                     meters_per_unit=0.01)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/leaves")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/leaves/leaf"))
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(mesh.GetNormalsAttr().Get(), leaf.vertex_normals, atol=1e-6)
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.vertex
    assert st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
    np.testing.assert_allclose(st.Get(), leaf.visual.uv, atol=1e-7)
    np.testing.assert_allclose(mesh.GetDisplayColorAttr().Get(), [(0.25, 0.5, 0.75)])
    np.testing.assert_allclose(mesh.GetExtentAttr().Get(), leaf.bounds, rtol=1e-6)
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * len(leaf.faces)


def test_compliance_check_is_not_vacuous(tmp_path):
    """A stage without upAxis / metersPerUnit / defaultPrim must be reported."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    UsdGeom.Mesh.Define(stage, "/m")
    stage.GetRootLayer().Save()
    assert compliance_errors(tmp_path / "bare.usda")


def test_read_usd_meshes_applies_transforms(tmp_path, leaf):
    path = write_usd(tmp_path / "leaf.usda", leaf)
    stage = Usd.Stage.Open(str(path))
    root = UsdGeom.Xformable(stage.GetPrimAtPath("/leaves"))
    root.AddTranslateOp().Set(Gf.Vec3d(10, -2, 3))
    root.AddRotateZOp().Set(90.0)
    stage.GetRootLayer().Save()
    ((_, tris),) = read_usd_meshes(path)
    rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    expected = triangles_by_coords(leaf) @ rot.T + [10, -2, 3]
    np.testing.assert_allclose(tris, expected, rtol=1e-6, atol=1e-5)


def test_meters_per_unit():
    assert meters_per_unit("mm") == 0.001
    assert meters_per_unit("CM") == 0.01
    assert meters_per_unit("m") == 1.0
    assert meters_per_unit("in") == meters_per_unit("inches") == 0.0254
    assert meters_per_unit("millimetres") == 0.001
    assert meters_per_unit(None) == meters_per_unit("unitless") == 1.0
    # (an unknown name was read as metres, with a warning only)
    with pytest.raises(LeafsurfError, match="units: 'furlong' is not a known length unit"):
        meters_per_unit("furlong")
    from leafsurf import units

    with pytest.warns(UserWarning, match="not a known length unit"):
        assert units.meters_per_unit("furlong", strict=False) == 1.0


def test_unit_table_is_usds():
    """leafsurf.units (no pxr) has USD's sizes for every unit USD names; plant models use
    the same table, strictly."""
    from pxr import UsdGeom

    from leafsurf import LeafsurfError
    from leafsurf.canopy.plants import PlantModel
    from leafsurf.units import UNITS

    usd = {"nm": "nanometers", "um": "micrometers", "mm": "millimeters", "cm": "centimeters",
           "m": "meters", "km": "kilometers", "in": "inches", "ft": "feet", "yd": "yards"}
    for key, name in usd.items():
        assert UNITS[key] == pytest.approx(getattr(UsdGeom.LinearUnits, name), rel=1e-15)
    assert PlantModel("m", None, "soybean", units="cm").meters_per_unit == 0.01
    with pytest.raises(LeafsurfError, match="model m: units: 'furlong' is not a known"):
        PlantModel("m", None, "soybean", units="furlong").meters_per_unit


def test_usd_options_checked(tmp_path, leaf):
    with pytest.raises(ValueError, match="up_axis"):
        write_usd(tmp_path / "x.usda", leaf, up_axis="X")
    with pytest.raises(ValueError, match="meters_per_unit"):
        write_usd(tmp_path / "x.usda", leaf, meters_per_unit=-1.0)
    path = write_usd(tmp_path / "y.usda", leaf, up_axis="Y")
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert compliance_errors(path) == []
    # the geometry is turned Y-up (z along +y), and reads back Z-up as it was
    (mesh,) = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    pts = np.asarray(mesh.GetPointsAttr().Get(), float)
    np.testing.assert_allclose(pts, leaf.vertices @ np.array([[1, 0, 0], [0, 0, -1],
                                                              [0, 1, 0]]), atol=1e-5)
    (back,) = read_usd_trimeshes(path)
    np.testing.assert_allclose(back.triangles, leaf.triangles, atol=1e-5)


# --- trimesh formats ---------------------------------------------------------------------------

@pytest.mark.parametrize("suffix, atol", [(".glb", 1e-6), (".ply", 1e-6), (".obj", 1e-9),
                                          (".stl", 1e-6)])
def test_mesh_formats_round_trip(tmp_path, leaf, suffix, atol):
    path = write_mesh(tmp_path / f"leaf{suffix}", leaf)
    back = trimesh.load(path, process=False, force="mesh")
    if suffix == ".glb":                       # glTF is Y-up: back to leafsurf's Z-up
        back.vertices = back.vertices @ Z_UP_TO_Y_UP
    if suffix != ".stl":                       # STL does not share vertices
        np.testing.assert_allclose(back.vertices, leaf.vertices, atol=atol)
        np.testing.assert_array_equal(back.faces, leaf.faces)
        np.testing.assert_allclose(back.visual.uv, leaf.visual.uv, atol=atol)
    np.testing.assert_allclose(back.triangles, leaf.triangles, atol=atol)


def test_glb_keeps_the_scene(tmp_path, scene):
    path = write_mesh(tmp_path / "scene.glb", scene)
    back = trimesh.load(path, process=False)
    assert isinstance(back, trimesh.Scene)
    assert sorted(back.geometry) == sorted(["leaf_A__left_", "leaf_A__left__2", "Shape"])
    for item, name in zip(scene, ["leaf_A__left_", "leaf_A__left__2", "Shape"]):
        g = back.geometry[name]
        np.testing.assert_allclose(g.vertices, item.mesh.vertices @ Z_UP_TO_Y_UP.T, atol=1e-6)
        np.testing.assert_array_equal(g.faces, item.mesh.faces)
        np.testing.assert_allclose(g.visual.material.baseColorFactor[:3],
                                   np.round(255 * np.array(item.color)), atol=1)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_single_mesh_formats_concatenate(tmp_path, scene, suffix):
    path = write_mesh(tmp_path / f"scene{suffix}", scene)
    back = trimesh.load(path, process=False, force="mesh")
    expected = np.vstack([triangles_by_coords(it.mesh) for it in scene])
    np.testing.assert_allclose(back.triangles, expected, atol=1e-6)
    assert sorted(os.listdir(tmp_path)) == [f"scene{suffix}"]  # no .mtl or temp left over


# --- registry ----------------------------------------------------------------------------------

def test_registry_lists_every_format():
    assert set(writers()) == {".geom", ".usda", ".usdc", ".usd", ".glb", ".ply", ".obj", ".stl"}
    assert all(isinstance(d, str) and d for d in writers().values())


@pytest.mark.parametrize("suffix", [".geom", ".usda", ".usdc", ".usd", ".glb", ".ply", ".obj",
                                    ".stl", ".GEOM"])
def test_write_dispatches_by_suffix(tmp_path, leaf, suffix):
    path = write(tmp_path / f"leaf{suffix}", leaf)
    assert path.stat().st_size > 0
    assert sorted(os.listdir(tmp_path)) == [f"leaf{suffix}"]


def test_unknown_suffix_lists_supported(tmp_path, leaf):
    with pytest.raises(UnsupportedFormatError, match=r"\.geom.*\.usdc") as info:
        write(tmp_path / "leaf.fbx", leaf)
    assert isinstance(info.value, LeafsurfError)
    with pytest.raises(UnsupportedFormatError, match="without a suffix"):
        write(tmp_path / "leaf", leaf)
    assert list(tmp_path.iterdir()) == []


# --- atomic writes -----------------------------------------------------------------------------

def test_failing_writer_leaves_no_file_and_no_temp(tmp_path):
    target = tmp_path / "out.usda"
    with pytest.raises(RuntimeError):
        with _atomic_path(target) as tmp:
            assert Path(tmp).parent == tmp_path and tmp.endswith(".usda")
            Path(tmp).write_text("half a layer")
            raise RuntimeError("writer failed")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path, leaf):
    for suffix in [".geom", ".usda", ".glb"]:
        target = write(tmp_path / f"old{suffix}", leaf)
        before = target.read_bytes()
        bad = [SceneItem("ok", leaf), SceneItem("bad", trimesh.Trimesh(
            np.full_like(leaf.vertices, np.inf), leaf.faces, process=False))]
        with pytest.raises(ValueError):
            write(target, bad)
        assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["old.geom", "old.glb", "old.usda"]


def test_usd_writer_checks_suffix_and_directory(tmp_path, leaf):
    """usd-core would write text to any suffix and create missing directories: refused."""
    with pytest.raises(ValueError, match="suffix"):
        write_usd(tmp_path / "x.txt", leaf)
    with pytest.raises(FileNotFoundError):
        write_usd(tmp_path / "missing" / "x.usda", leaf)
    assert list(tmp_path.iterdir()) == []


# --- PlantGL objects (PlantGL is conda-only, absent here) --------------------------------------

@pytest.mark.skipif(importlib.util.find_spec("openalea") is not None,
                    reason="openalea is installed: the missing-dependency path cannot run")
def test_plantgl_missing_gives_install_instruction(leaf):
    from leafsurf.export import plantgl
    for build in (lambda: plantgl.to_plantgl(leaf), lambda: plantgl.to_plantgl_scene([leaf]),
                  lambda: plantgl.to_plantgl_geometry(leaf)):
        with pytest.raises(MissingDependencyError,
                           match=re.escape("conda install -c conda-forge -c openalea3 "
                                           "openalea.plantgl")) as info:
            build()
        assert isinstance(info.value, ImportError)
    with pytest.raises(MissingDependencyError, match=re.escape("openalea3 openalea.lpy")):
        plantgl.import_lpy()


# --- units of the mesh formats -----------------------------------------------------------------

def _box_mm() -> trimesh.Trimesh:
    """A 120 x 40 x 2 mm box: a leaf-sized object."""
    return trimesh.creation.box(extents=(120.0, 40.0, 2.0))


@pytest.mark.parametrize("suffix, output_units, extents", [
    (".glb", None, (0.12, 0.002, 0.04)),          # glTF 2.0 is in metres and Y-up by its spec
    (".glb", "m", (0.12, 0.002, 0.04)),
    (".ply", None, (120.0, 40.0, 2.0)),           # no unit in the format: the items' own
    (".obj", "cm", (12.0, 4.0, 0.2)),             # ... or the ones asked for
    (".stl", "in", (120 / 25.4, 40 / 25.4, 2 / 25.4)),
])
def test_mesh_formats_are_written_in_their_units(tmp_path, suffix, output_units, extents):
    path = write_mesh(tmp_path / f"leaf{suffix}", _box_mm(), units="mm",
                      output_units=output_units)
    back = trimesh.load(path, force="mesh", process=False)
    np.testing.assert_allclose(back.extents, extents, rtol=1e-6)


def test_glb_scene_nodes_are_in_metres(tmp_path, scene):
    path = write_mesh(tmp_path / "scene.glb", scene, units="cm")
    back = trimesh.load(path, process=False)
    for item, name in zip(scene, ["leaf_A__left_", "leaf_A__left__2", "Shape"]):
        np.testing.assert_allclose(back.geometry[name].vertices,
                                   item.mesh.vertices @ Z_UP_TO_Y_UP.T / 100, atol=1e-7)


@pytest.mark.parametrize("suffix, units, output_units, message", [
    (".glb", "mm", "mm", "output_units: glTF is in metres by its specification"),
    (".ply", "furlong", None, "units: 'furlong' is not a known length unit"),
    (".ply", "mm", "parsec", "output_units: 'parsec' is not a known length unit"),
    (".stl", None, "mm", "output_units: 'mm' asked for, but the items' units are unknown"),
])
def test_mesh_units_errors_name_the_option(tmp_path, suffix, units, output_units, message):
    with pytest.raises(LeafsurfError, match=message):
        write_mesh(tmp_path / f"leaf{suffix}", _box_mm(), units=units, output_units=output_units)
    assert os.listdir(tmp_path) == []


def _leafsurf(*args, cwd):
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    return subprocess.run([sys.executable, "-m", "leafsurf", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(repo)})


def test_place_writes_glb_in_metres_and_says_the_units(tmp_path):
    """A 120 mm soybean leaf: 0.12 m in the .glb (it imported as 120 m in Blender before),
    mm in the .ply, cm when asked; the CLI says which."""
    got = {}
    for name, extra in [("leaf.glb", []), ("leaf.ply", []), ("leaf_cm.obj",
                                                              ["--output-units", "cm"])]:
        res = _leafsurf("place", "soybean", "--length", "120", "-o", name, *extra, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        got[name] = (res.stdout, trimesh.load(tmp_path / name, force="mesh").extents)
    assert got["leaf.glb"][0].rstrip().endswith("-> leaf.glb (in m)")
    assert got["leaf.ply"][0].rstrip().endswith("-> leaf.ply (in mm)")
    assert got["leaf_cm.obj"][0].rstrip().endswith("-> leaf_cm.obj (in cm)")
    mm = got["leaf.ply"][1]
    assert 100 < mm.max() <= 120.5                  # a 120 mm blade, bent by the template
    np.testing.assert_allclose(got["leaf.glb"][1], mm[[0, 2, 1]] / 1000, rtol=1e-5)  # Y-up
    np.testing.assert_allclose(got["leaf_cm.obj"][1], mm / 10, rtol=1e-6)


@pytest.mark.parametrize("output, units, message", [
    ("leaf.glb", "mm", "--output-units: glTF is in metres by its specification"),
    ("leaf.ply", "furlong", "--output-units: 'furlong' is not a known length unit"),
    ("leaf.usda", "m", "--output-units: only for .glb .ply .obj .stl"),
])
def test_place_bad_output_units(tmp_path, output, units, message):
    res = _leafsurf("place", "soybean", "--length", "120", "-o", output, "--output-units",
                    units, cwd=tmp_path)
    assert res.returncode == 1 and message in res.stderr and res.stdout == ""
    assert os.listdir(tmp_path) == []


def test_glb_is_y_up_so_a_flat_leaf_lies_flat(tmp_path):
    """glTF 2.0 is Y-up: a leaf lying flat (normals +z in leafsurf's Z-up frame) has its
    normals +Y in the .glb, and its length along x, its width along -z."""
    flat = trimesh.Trimesh([[0, 0, 0], [120, 0, 0], [60, 20, 0]], [[0, 1, 2]], process=False)
    path = write_mesh(tmp_path / "flat.glb", flat, units="mm")
    back = trimesh.load(path, process=False, force="mesh")
    np.testing.assert_allclose(back.face_normals, [[0, 1, 0]], atol=1e-7)
    np.testing.assert_allclose(back.vertices, [[0, 0, 0], [0.12, 0, 0], [0.06, 0, -0.02]],
                               atol=1e-7)


def test_write_takes_the_units_the_placed_leaf_carries(tmp_path):
    """``write`` has one ``units`` keyword for every format, and a placed leaf carries its
    template's units: the same call writes a USD stage in mm and a glTF in metres (a 120 mm
    leaf was 120 m long in the .glb, and ``meters_per_unit`` made the other writers fail with
    a raw TypeError)."""
    from leafsurf.export import items_units, write
    from leafsurf.library.store import Library

    leaf = Library.bundled().load("soybean", "soybean_ando_1").instance(120.0)
    assert items_units(leaf) == "mm"
    length_mm = leaf.extents[0]
    glb = trimesh.load(write(tmp_path / "leaf.glb", leaf), force="mesh", process=False)
    assert glb.extents[0] == pytest.approx(length_mm / 1000, rel=1e-6)
    stage = Usd.Stage.Open(str(write(tmp_path / "leaf.usdc", leaf)))
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1e-3)
    ply = trimesh.load(write(tmp_path / "leaf.ply", leaf, output_units="cm"), process=False)
    assert ply.extents[0] == pytest.approx(length_mm / 10, rel=1e-6)
    write(tmp_path / "leaf.geom", leaf, units="mm")              # PlantGL: no units
    # USD's own keyword still works; a keyword a writer does not take is named
    write(tmp_path / "old.usda", leaf, meters_per_unit="cm")
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "old.usda"))) == 0.01
    with pytest.raises(OptionError, match=r"meters_per_unit: not an option of the \.glb writer"
                                          r" \(it takes units, file_type, output_units\)"):
        write(tmp_path / "x.glb", leaf, meters_per_unit="mm")
    with pytest.raises(OptionError, match="units and meters_per_unit: give one of them"):
        write(tmp_path / "x.usdc", leaf, units="mm", meters_per_unit=0.001)
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.usdc").exists()


def test_leaves_in_different_units_are_converted_to_one(tmp_path):
    """A 120 mm leaf and a 5 in leaf in one file: each keeps its size (the inch leaf is
    converted to the first leaf's mm; the .glb in metres). They were written unscaled, the
    mm leaf 118.8 m long in the .glb and metersPerUnit 1 in the USD."""
    import leafsurf
    from leafsurf.export import write

    t = leafsurf.Library.bundled().templates("soybean")[0]
    assert t.units == "mm"
    a = t.instance(120.0)
    b = t.instance(5.0, copy=True)
    b.metadata["leafsurf"]["units"] = "in"
    items = [SceneItem("a", a), SceneItem("b", b)]
    write(tmp_path / "mixed.glb", items)
    glb = trimesh.load(tmp_path / "mixed.glb")
    ext = {name: g.extents for name, g in glb.geometry.items()}
    assert len(ext) == 2
    want = sorted([a.extents.max() * 1e-3, b.extents.max() * 0.0254])
    np.testing.assert_allclose(sorted(e.max() for e in ext.values()), want, rtol=1e-5)
    write(tmp_path / "mixed.usda", items)
    stage = Usd.Stage.Open(str(tmp_path / "mixed.usda"))
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1e-3)
    sizes = sorted(np.ptp(np.asarray(UsdGeom.Mesh(p).GetPointsAttr().Get()), axis=0).max()
                   for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    np.testing.assert_allclose(sizes, sorted([a.extents.max(), b.extents.max() * 25.4]),
                               rtol=1e-5)
    assert b.metadata["leafsurf"]["units"] == "in"          # the caller's mesh untouched
    # a mesh without units among meshes with units: its size is unknown, refused
    bare = trimesh.Trimesh(a.vertices.copy(), a.faces.copy(), process=False)
    with pytest.raises(LeafsurfError, match=r"different units \(mm, none\)"):
        write(tmp_path / "bare.glb", [a, bare])
    write(tmp_path / "bare.glb", [a, bare], units="mm")      # units given: as they are

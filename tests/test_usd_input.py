"""Light studies on USD stages written by other tools (authored here with usd-core, as a DCC
tool or a hand edit would write them): Y-up stages, PointInstancers with invisible
instances or time-sampled attributes, and broken ones, which are refused naming the file
and the prim."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from leafsurf import FormatError
from leafsurf.canopy.light import intercept
from leafsurf.canopy.usd import read_usd_canopy_triangles, write_leaf_primvar
from leafsurf.cli import main
from leafsurf.export.usd import read_usd_trimeshes

#: a unit square of two triangles in the z = 0 plane (Z-up), or y = 0 (Y-up: its normal +y)
SQUARE_Z = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


def _square(stage, path, *, y_up=False, at=None):
    mesh = UsdGeom.Mesh.Define(stage, path)
    pts = [(x, z, -y) for x, y, z in SQUARE_Z] if y_up else SQUARE_Z
    points = mesh.CreatePointsAttr()
    if at is None:
        points.Set(Vt.Vec3fArray([Gf.Vec3f(*p) for p in pts]))
    else:                                        # time samples only, no default value
        for time, dz in at:
            points.Set(Vt.Vec3fArray([Gf.Vec3f(x, y, z + dz) for x, y, z in pts]), time)
    mesh.CreateFaceVertexCountsAttr([3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 0, 2, 3])
    return mesh


def _stage(path, *, up="Z"):
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    return stage


def _instancer(stage, n=3, *, invisible=(), proto_indices=None, prototypes=True):
    """n squares side by side along x (1.5 apart), instances of one prototype."""
    UsdGeom.Xform.Define(stage, "/World")
    pi = UsdGeom.PointInstancer.Define(stage, "/World/leaves")
    if prototypes:
        _square(stage, "/World/leaves/prototypes/square")
        pi.CreatePrototypesRel().SetTargets(["/World/leaves/prototypes/square"])
    pi.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(1.5 * i, 0, 0) for i in range(n)]))
    pi.CreateProtoIndicesAttr([0] * n if proto_indices is None else proto_indices)
    pi.CreateIdsAttr(list(range(n)))
    if invisible:
        pi.CreateInvisibleIdsAttr(list(invisible))
    UsdGeom.PrimvarsAPI(pi).CreatePrimvar("leaf_id", Sdf.ValueTypeNames.IntArray,
                                          UsdGeom.Tokens.vertex).Set(list(range(10, 10 + n)))
    return pi


def test_y_up_stage_is_read_z_up(tmp_path):
    """A Y-up stage's leaf lies as it does in a Z-up one: a level square in either
    intercepts all of an overhead sun (it was read edge-on: 0 area)."""
    for up in ("Z", "Y"):
        stage = _stage(tmp_path / f"{up}.usda", up=up)
        _square(stage, "/leaf", y_up=up == "Y")
        stage.Save()
        (mesh,) = read_usd_trimeshes(tmp_path / f"{up}.usda")
        np.testing.assert_allclose(np.ptp(mesh.vertices, axis=0), [1, 1, 0], atol=1e-7)
        np.testing.assert_allclose(mesh.face_normals[:, 2], 1.0, atol=1e-7)
        res = intercept(mesh, sun=(90, 0), rays=4000)
        assert res.total == pytest.approx(1.0, abs=1e-6)


def test_point_instancer_with_invisible_and_time_sampled_instances(tmp_path):
    stage = _stage(tmp_path / "pi.usda")
    _instancer(stage, 3, invisible=[1])
    stage.Save()
    tris, labels = read_usd_canopy_triangles(tmp_path / "pi.usda")
    assert len(tris) == 4                                  # 2 visible squares
    assert sorted(set(labels.leaf_id.tolist())) == [10, 12]       # their own primvar rows
    assert sorted(set(tris[:, :, 0].min(axis=1).round(6).tolist())) == [0.0, 3.0]
    # the result goes back on the visible instances (NaN on the hidden one)
    out = write_leaf_primvar(tmp_path / "pi.usda", np.array([1.0, 2.0]), name="v",
                             output=tmp_path / "pi_v.usda")
    written = Usd.Stage.Open(str(out))
    v = np.asarray(UsdGeom.PrimvarsAPI(written.GetPrimAtPath("/World/leaves"))
                   .GetPrimvar("v").Get())
    assert v[0] == 1.0 and np.isnan(v[1]) and v[2] == 2.0
    # points with time samples only (as an animation exports them) are read at its start
    stage = _stage(tmp_path / "timed.usda")
    _square(stage, "/leaf", at=[(1.0, 0.5), (10.0, 2.0)])
    stage.SetStartTimeCode(1.0)
    stage.SetEndTimeCode(10.0)
    stage.Save()
    (mesh,) = read_usd_trimeshes(tmp_path / "timed.usda")
    np.testing.assert_allclose(mesh.vertices[:, 2], 0.5)


@pytest.mark.parametrize("build, message", [
    (lambda st: _instancer(st, 2, prototypes=False),
     "/World/leaves: a PointInstancer without prototypes"),
    (lambda st: _instancer(st, 2, proto_indices=[0, 7]),
     "/World/leaves: protoIndices has 7, not one of its 1 prototypes"),
    (lambda st: _instancer(st, 2, proto_indices=[0]),
     "/World/leaves: 1 protoIndices for 2 positions"),
    (lambda st: _square(st, "/leaf").CreateFaceVertexIndicesAttr([0, 1, 2, 0, 2, 9]),
     "/leaf: faceVertexIndices has 9, not a point of its 4"),
    (lambda st: _square(st, "/leaf").CreateFaceVertexCountsAttr([3, 4]),
     "/leaf: faceVertexCounts add up to 7 corners, faceVertexIndices has 6"),
    (lambda st: _square(st, "/leaf").CreatePointsAttr(Vt.Vec3fArray()),
     "/leaf: a Mesh with faces and no points"),
], ids=["no-prototypes", "proto-index", "proto-count", "index", "counts", "no-points"])
def test_broken_stages_are_refused_naming_file_and_prim(tmp_path, capsys, build, message):
    path = tmp_path / "bad.usda"
    stage = _stage(path)
    build(stage)
    stage.Save()
    reader = read_usd_canopy_triangles if "PointInstancer" in message or "proto" in message \
        else read_usd_trimeshes
    with pytest.raises(FormatError, match=f"^{path}: "):
        reader(path)
    assert main(["light", str(path), "--sun", "90,0", "--rays", "1000",
                 "-o", str(tmp_path / "l.csv")]) == 1
    err = capsys.readouterr().err
    assert f"{path}: " in err and message in err and "Traceback" not in err
    assert not (tmp_path / "l.csv").exists()


def test_light_on_placed_leaves_writes_back_and_warns_of_a_missing_unit(tmp_path, capsys):
    """--write-usd on a stage of plain leaf meshes (what 'leafsurf place' writes) puts the
    value on each mesh; a stage without metersPerUnit is said to be read in centimetres."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "two.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    _square(stage, "/a")
    m = _square(stage, "/b")
    m.AddTranslateOp().Set(Gf.Vec3d(3, 0, 0))
    stage.Save()
    assert main(["light", str(tmp_path / "two.usda"), "--sun", "90,0", "--rays", "2000",
                 "-o", str(tmp_path / "l.csv"), "--write-usd", str(tmp_path / "w.usda")]) == 0
    out = capsys.readouterr()
    assert "declares no metersPerUnit: USD's fallback, 0.01 m (centimetres)" in out.err
    assert "upAxis" not in out.err
    assert "2 leaves intercept" in out.out and (tmp_path / "l.csv").exists()
    w = Usd.Stage.Open(str(tmp_path / "w.usda"))
    for name in ("/a", "/b"):
        pv = UsdGeom.PrimvarsAPI(w.GetPrimAtPath(name)).GetPrimvar("relative_absorbed")
        assert pv.GetInterpolation() == UsdGeom.Tokens.constant
        assert np.asarray(pv.Get())[0] == pytest.approx(0.85, abs=0.02)   # (2000 rays)

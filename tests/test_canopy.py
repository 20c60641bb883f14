"""Canopies: layout, matrix decomposition, world triangles, USD PointInstancer (validated,
read back through ComputeInstanceTransformsAtTime), flattened USD, CARIBU .can and mesh
formats."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdGeom
from scipy.spatial.transform import Rotation

from leafsurf._errors import FormatError
from leafsurf.canopy.scene import (Canopy, Stems, decompose, from_interpretations, layout,
                             stem_mesh, write_canopy)
from leafsurf.canopy.caribu import decode_label, encode_label, read_can, write_can
from leafsurf.canopy.usd import read_usd_canopy_triangles, write_usd_canopy
from leafsurf.lsystem import interpret
from test_export import compliance_errors, leaf_mesh


def random_frames(rng, n):
    m = np.tile(np.eye(4), (n, 1, 1))
    m[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 30)).as_matrix()
    m[:, :3, 3] = rng.normal(scale=3.0, size=(n, 3))
    return list(m)


@pytest.fixture
def canopy() -> Canopy:
    """3 plants x 5 leaves of 2 shapes, non-uniform and mirrored scales, stems, 2 species."""
    rng = np.random.default_rng(7)
    protos = [leaf_mesh(), leaf_mesh(5, 4, length=2.5, bend=-0.2)]
    plants = [random_frames(rng, 5) for _ in range(3)]
    scales = iter([(1, 1, 1), (1.5, 0.5, 2.0), (-1, 1, 1), (0.3, 0.3, 0.3), (2, 1, 1)] * 3)
    pos, rot = layout(3, spacing=25.0, seed=3)
    stems = [[((0, 0, 0), (0, 0, 10), 0.4), ((0, 0, 10), (0, 1, 20), 0.3, 0.2)]] * 3
    return from_interpretations(plants, protos, positions=pos, rotations=rot,
                                prototype=lambda m: int(m[0, 3] > 0),
                                scale=lambda m: next(scales), species=["maize", "bean", "maize"],
                                stems=stems, prototype_names=["blade-a", "blade b"], units="cm")


# --- layout and the Canopy type --------------------------------------------------------------

def test_layout_rows_spacing_and_seeded_rotations():
    pos, rot = layout(10, rows=2, spacing=0.2, row_spacing=0.75, seed=1)
    assert pos.shape == (10, 3) and np.all(pos[:, 2] == 0)
    np.testing.assert_allclose(np.unique(pos[:, 1]), [-0.375, 0.375])
    np.testing.assert_allclose(np.diff(np.sort(pos[pos[:, 1] < 0, 0])), 0.2)
    np.testing.assert_allclose(pos[:, :2].mean(axis=0), 0, atol=1e-12)     # centred
    assert np.all((rot >= 0) & (rot < 2 * np.pi))
    np.testing.assert_array_equal(rot, layout(10, rows=2, seed=1)[1])
    assert not np.array_equal(rot, layout(10, rows=2, seed=2)[1])
    assert not layout(4, rotate=False)[1].any()
    given, _ = layout(2, positions=[[1, 2], [3, 4]])
    np.testing.assert_array_equal(given, [[1, 2, 0], [3, 4, 0]])
    with pytest.raises(ValueError, match="positions"):
        layout(3, positions=[[1, 2, 3]])


def test_decompose_rebuilds_rotation_and_nonuniform_scale():
    rng = np.random.default_rng(0)
    m = np.array(random_frames(rng, 50))
    s = rng.uniform(0.2, 3.0, (50, 3)) * rng.choice([-1, 1], (50, 3))
    m[:, :3, :3] = m[:, :3, :3] * s[:, None, :]
    t, q, scale = decompose(m)
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    rebuilt = r * scale[:, None, :]
    np.testing.assert_allclose(rebuilt, m[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(np.abs(scale), np.abs(s), rtol=1e-12)
    np.testing.assert_array_equal(t, m[:, :3, 3])
    sheared = np.eye(4)[None].copy()
    sheared[0, 0, 1] = 0.5
    with pytest.raises(ValueError, match=r"matrices\[0\].*shear"):
        decompose(sheared)


def test_world_triangles_compose_plant_frame_and_scale(canopy):
    tris, labels = canopy.world_triangles()
    assert tris.shape == (canopy.n_triangles, 3, 3)
    assert len(canopy) == 15 and set(labels.plant_id) == {0, 1, 2}
    k = 7                                                    # plant 1, leaf 2: mirrored
    assert (canopy.plant_id[k], canopy.leaf_id[k]) == (1, 2)
    proto = canopy.prototypes[canopy.proto_index[k]]
    m = canopy.matrix[k]
    expected = proto.triangles @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(tris[labels.instance == k], expected, rtol=0, atol=1e-13)
    assert np.linalg.det(m[:3, :3]) < 0
    flat, inst = canopy.flatten()
    np.testing.assert_allclose(flat.triangles, tris, atol=1e-12)
    np.testing.assert_array_equal(inst, labels.instance)
    assert set(labels.species) == {"maize", "bean"}


def test_from_interpretations_takes_lpy_turtle_output():
    run = interpret("F(2)[+(60)Leaf]F(1)[-(60)Leaf]", leaf_modules={"Leaf": ()})
    blade = leaf_mesh()
    pos, rot = layout(2, spacing=10.0, rotate=True, seed=0)
    c = from_interpretations([run.leaves] * 2, [blade], positions=pos, rotations=rot,
                             stems=[run.stems] * 2, scale=0.5)
    assert len(c) == 4 and len(c.stems) == 4
    # tip of each leaf: plant transform o turtle frame o scale applied to the template tip
    tip = blade.vertices[np.argmax(blade.vertices[:, 2])]
    c_rot = np.array([[np.cos(rot[1]), -np.sin(rot[1]), 0], [np.sin(rot[1]), np.cos(rot[1]), 0],
                      [0, 0, 1]])
    leaf = run.leaves[1]
    want = c_rot @ (leaf.position + leaf.rotation @ (0.5 * tip)) + pos[1]
    tris, lab = c.world_triangles()
    got = tris[lab.instance == 3].reshape(-1, 3)
    assert np.min(np.linalg.norm(got - want, axis=1)) < 1e-12
    np.testing.assert_allclose(c.stems.end[-1], c_rot @ run.stems[-1].end + pos[1])


def test_canopy_checks_its_arrays():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="proto_index"):
        Canopy([box], ["b"], [1], np.eye(4)[None], [0], [0], [0], ["x"])
    with pytest.raises(ValueError, match="matrix"):
        Canopy([box], ["b"], [0], np.eye(4), [0], [0], [0], ["x"])
    with pytest.raises(ValueError, match="prototype_names"):
        Canopy([box], [], [0], np.eye(4)[None], [0], [0], [0], ["x"])


def test_stem_mesh_is_a_frustum_of_the_right_size():
    stems = Stems.from_segments([((0, 0, 0), (0, 0, 2), 1.0, 0.5), ((1, 1, 1), (1, 1, 1), 1.0)])
    mesh, seg = stem_mesh(stems, sections=64)
    assert set(seg) == {0}                             # the zero-length segment is dropped
    lateral = np.pi * (1.0 + 0.5) * np.hypot(2.0, 0.5)
    assert mesh.area == pytest.approx(lateral, rel=2e-3)
    r = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])
    np.testing.assert_allclose(r[mesh.vertices[:, 2] == 0], 1.0)


# --- USD -------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
@pytest.mark.parametrize("precision, atol", [("both", 1e-4), ("half", 2e-2), ("float", 1e-4)])
def test_usd_canopy_valid_and_read_back(tmp_path, canopy, suffix, precision, atol):
    """(the default wrote half-precision orientations only: not unit quaternions, so USD's
    instance transforms scaled the leaves, their areas up to 0.13 % low; now the quatf
    orientations are written too, which USD reads first)"""
    path = write_usd_canopy(tmp_path / f"c{suffix}", canopy,
                            **({} if precision == "both" else
                               {"orientation_precision": precision}))
    assert compliance_errors(path) == []
    stage = Usd.Stage.Open(str(path))
    pi = UsdGeom.PointInstancer(stage.GetPrimAtPath("/canopy/leaves"))
    assert (pi.GetOrientationsAttr().HasAuthoredValue(),
            pi.GetOrientationsfAttr().HasAuthoredValue()) == {
        "both": (True, True), "half": (True, False), "float": (False, True)}[precision]
    tris, labels = read_usd_canopy_triangles(path)
    want, want_labels = canopy.world_triangles()
    np.testing.assert_allclose(tris, want, atol=atol)        # coordinates up to ~40 cm
    for got, exp in zip(labels, want_labels):
        np.testing.assert_array_equal(got, exp)
    if precision != "half":
        area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                    axis=1)
        area_want = 0.5 * np.linalg.norm(np.cross(want[:, 1] - want[:, 0],
                                                  want[:, 2] - want[:, 0]), axis=1)
        np.testing.assert_allclose(area.sum(), area_want.sum(), rtol=1e-6)


def test_usd_canopy_stage_is_instanced(tmp_path, canopy):
    path = write_usd_canopy(tmp_path / "c.usda", canopy)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01 and UsdGeom.GetStageUpAxis(stage) == "Z"
    pi = UsdGeom.PointInstancer(stage.GetPrimAtPath("/canopy/leaves"))
    assert pi and len(pi.GetProtoIndicesAttr().Get()) == 15
    targets = pi.GetPrototypesRel().GetTargets()
    assert [t.name for t in targets] == ["blade_a", "blade_b"]
    # prototypes are not drawn by themselves: hidden from the default traversal
    assert not any(p.IsA(UsdGeom.Mesh) and "prototypes" in str(p.GetPath())
                   for p in stage.Traverse())
    api = UsdGeom.PrimvarsAPI(pi)
    for name in ("plant_id", "leaf_id", "rank", "species"):
        pv = api.GetPrimvar(name)
        assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
        assert len(pv.ComputeFlattened()) == 15
    scales = np.asarray(pi.GetScalesAttr().Get())
    np.testing.assert_allclose(scales[1], (1.5, 0.5, 2.0))   # non-uniform scale kept
    assert scales[2, 0] == -1                                # mirrored leaf
    stems = UsdGeom.Mesh(stage.GetPrimAtPath("/canopy/stems"))
    assert stems and len(UsdGeom.PrimvarsAPI(stems).GetPrimvar("plant_id").Get()) == \
        len(stems.GetFaceVertexCountsAttr().Get())


def test_usd_canopy_flattened(tmp_path, canopy):
    path = write_usd_canopy(tmp_path / "flat.usdc", canopy, flatten=True)
    assert compliance_errors(path) == []
    stage = Usd.Stage.Open(str(path))
    assert not any(p.IsA(UsdGeom.PointInstancer) for p in stage.Traverse())
    tris, labels = read_usd_canopy_triangles(path)
    want, want_labels = canopy.world_triangles()
    np.testing.assert_allclose(tris, want, atol=1e-5)
    for got, exp in zip(labels, want_labels):
        np.testing.assert_array_equal(got, exp)


def test_flatten_refused_for_mesh_formats(tmp_path, canopy):
    """flatten is a USD writer's option: with a mesh or CARIBU suffix it was passed to a
    writer that does not take it (a raw TypeError); now refused naming USD, nothing
    written."""
    from leafsurf.export import UnsupportedFormatError

    for name in ("c.ply", "c.glb", "c.obj", "c.can"):
        with pytest.raises(UnsupportedFormatError, match=r"flatten: USD output only "
                           r"\(\.usda/\.usdc/\.usd\)"):
            write_canopy(tmp_path / name, canopy, flatten=True)
    assert list(tmp_path.iterdir()) == []


def test_usd_canopy_options_checked(tmp_path, canopy):
    with pytest.raises(ValueError, match="orientation_precision"):
        write_usd_canopy(tmp_path / "c.usda", canopy, orientation_precision="double")
    with pytest.raises(ValueError, match="suffix"):
        write_usd_canopy(tmp_path / "c.abc", canopy)
    assert list(tmp_path.iterdir()) == []


# --- CARIBU .can ------------------------------------------------------------------------------

def test_can_labels_follow_caribu():
    # graphtal-generated CARIBU example line label: species 1, plant 1, leaf, element 2
    assert [int(a[0]) for a in decode_label("100001001002")] == [1, 1, 1, 2]
    assert encode_label(12, 345, 1, 7).tolist() == ["1200345001007"]
    with pytest.raises(ValueError, match="plant"):
        encode_label(1, 100000, 1, 1)


def test_can_round_trip(tmp_path, canopy):
    path = write_can(tmp_path / "c.can", canopy)
    can = read_can(path)
    tris, labels = canopy.world_triangles()
    leaves = can.is_leaf
    np.testing.assert_array_equal(can.triangles[leaves], tris)        # repr: exact
    np.testing.assert_array_equal(can.plant_id[leaves], labels.plant_id)
    np.testing.assert_array_equal(can.leaf_id[leaves], labels.leaf_id)
    np.testing.assert_array_equal(can.species[leaves], labels.species)
    stems, _ = stem_mesh(canopy.stems, sections=6)
    assert (~leaves).sum() == len(stems.faces)
    assert set(can.element[~leaves]) == {1, 2} and set(can.optical_id) == {1, 2}
    # the format CARIBU's own reader expects: label 3rd field, 9 coordinates last
    line = next(l for l in path.read_text().splitlines() if l.startswith("p"))
    fields = line.split()
    assert fields[:2] == ["p", "1"] and fields[3] == "3" and len(fields) == 13


def test_can_reader_errors_name_the_line(tmp_path):
    bad = tmp_path / "bad.can"
    bad.write_text("# ok\np 1 100001001001 3 0 0 0 1 0 0 0 1\n")
    with pytest.raises(FormatError, match="line 2"):
        read_can(bad)


# --- mesh formats -----------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".glb", ".ply"])
def test_write_canopy_mesh_formats(tmp_path, canopy, suffix):
    path = write_canopy(tmp_path / f"c{suffix}", canopy)
    back = trimesh.load(path, force="mesh", process=False)
    stems, _ = stem_mesh(canopy.stems)
    assert len(back.faces) == canopy.n_triangles + len(stems.faces)
    # glTF is in metres (the canopy is in cm); PLY in the canopy's own units
    scale = 0.01 if suffix == ".glb" else 1.0
    assert back.area == pytest.approx((canopy.leaf_areas().sum() + stems.area) * scale ** 2,
                                      rel=1e-5)
    if suffix == ".ply":                                     # one mesh, leaves first
        tris, _ = canopy.world_triangles()
        np.testing.assert_allclose(back.triangles[:len(tris)], tris, atol=1e-4)


def test_write_canopy_ply_in_the_units_asked_for(tmp_path, canopy):
    path = write_canopy(tmp_path / "c.ply", canopy, output_units="m")
    back = trimesh.load(path, force="mesh", process=False)
    tris, _ = canopy.world_triangles()
    np.testing.assert_allclose(back.triangles[:len(tris)], tris / 100, atol=1e-6)


def test_can_with_too_many_leaves_in_a_plant_is_refused_before_writing(tmp_path):
    blade = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    frames = []
    for k in range(1000):
        m = np.eye(4)
        m[2, 3] = k
        frames.append(m)
    big = from_interpretations([frames], [blade], positions=[[0, 0, 0]], species="maize")
    path = tmp_path / "deep" / "big.can"
    with pytest.raises(ValueError, match=r"big.can: CARIBU labels hold at most 999 leaves "
                       r"in one plant .* plant 0 has 1000; give fewer leaves per plant"):
        write_can(path, big)
    assert not path.parent.exists()
    from leafsurf.canopy.caribu import can_label_problem
    assert can_label_problem(from_interpretations([frames[:999]], [blade],
                                                  positions=[[0, 0, 0]])) is None


def test_reprs_are_one_short_line(canopy):
    """(a canopy's repr listed every prototype and matrix: 11,000 characters; a species
    mean's 30,000)"""
    from leafsurf.canopy.light import intercept
    from leafsurf.library.store import Library, species_mean

    mean = species_mean(Library.bundled()["soybean"])
    res = intercept(canopy, sun=(90, 0), rays=20_000)
    for obj, start in ((canopy, "<Canopy 15 leaves of 2 shapes"), (canopy.stems, "<Stems "),
                       (mean, "<MeanTemplate 'soybean' of 4 templates: length 45.71"),
                       (res, "<LightResult 15 leaves intercept")):
        text = repr(obj)
        assert text.startswith(start) and "\n" not in text and len(text) < 200, text


def test_layout_and_canopy_check_their_arguments():
    """(layout('3') was taken as 3 plants, rows=2.5 as 2; Canopy(units='parsec') was stored
    and read as metres when written)"""
    from leafsurf import OptionError

    with pytest.raises(OptionError, match="n_plants: expected an integer >= 1, got '3'"):
        layout("3")
    with pytest.raises(OptionError, match="rows: expected an integer >= 1, got 2.5"):
        layout(4, rows=2.5)
    box = trimesh.creation.box()
    with pytest.raises(OptionError, match="units: 'parsec' is not a length unit"):
        from_interpretations([[np.eye(4)]], [box], positions=np.zeros((1, 3)), units="parsec")
    assert from_interpretations([[np.eye(4)]], [box], positions=np.zeros((1, 3)),
                                units="millimetres").units == "mm"

"""Tests of leafsurf.scans.cloud (reading and writing scans) and leafsurf._atomic."""

from __future__ import annotations

import gzip
import io
import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import plyfile
import pytest

from leafsurf._atomic import atomic_write
from leafsurf._errors import LeafsurfError, ScanReadError
from leafsurf.scans.cloud import (FORMATS, MIN_POINTS, READERS, WRITERS, PointCloud,
                                  check_scan_points, formats, read_scan, write_scan)
from leafsurf.scans.synthetic import synthetic_leaf
from common import SCAN_DIR

SCANS = SCAN_DIR
#: point counts from SOURCES.md
SCAN_COUNTS = {
    "soybean_ando_1.xyz": 3471, "soybean_ando_2.xyz": 5987, "soybean_ando_3.xyz": 3290,
    "soybean_ando_4.xyz": 3665, "sugarbeet_ando_1.xyz": 7344, "sugarbeet_ando_2.xyz": 2266,
    "sugarbeet_ando_3.xyz": 3008, "sugarbeet_ando_4.xyz": 2410,
}
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def leaf() -> np.ndarray:
    """A cupped synthetic leaf, (200, 3) float, with coordinates that are not round numbers."""
    return synthetic_leaf("ovate", "cupped", n=200, noise=0.01, seed=3).points * 1.7 + 0.123


def text_of(rows, sep=" ", fmt="%.17g") -> str:
    return "".join(sep.join(fmt % v for v in r) + "\n" for r in rows)


# --------------------------------------------------------------------------------------------
# real scans
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(SCAN_COUNTS))
def test_reads_every_shared_scan(name):
    cloud = read_scan(SCANS / name, units="mm")
    assert cloud.points.shape == (SCAN_COUNTS[name], 3)
    assert cloud.points.dtype == np.float64
    assert cloud.units == "mm" and cloud.source == str(SCANS / name)
    assert cloud.columns == (0, 1, 2)
    # the leaves are a few cm across (SOURCES.md: 41 x 28 mm up to 95 mm)
    assert 20 < cloud.extent.max() < 120
    ref = np.loadtxt(SCANS / name)
    np.testing.assert_array_equal(cloud.points, ref)


def test_units_default_unknown():
    assert read_scan(SCANS / "soybean_ando_1.xyz").units is None


def test_reads_many_lines(tmp_path):
    """A 200,000-line text scan reads exactly (numpy's C parser; its speed is a benchmark's
    business, not a timed assertion's)."""
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200_000, 6)) * 50
    path = tmp_path / "big.xyz"
    np.savetxt(path, pts, fmt="%.6f")
    cloud = read_scan(path)
    assert len(cloud) == 200_000
    np.testing.assert_allclose(cloud.points, pts[:, :3], atol=1e-6)


# --------------------------------------------------------------------------------------------
# PointCloud
# --------------------------------------------------------------------------------------------

def test_pointcloud_is_immutable_and_does_not_freeze_the_callers_array(leaf):
    mine = leaf.copy()
    cloud = PointCloud(mine, units="mm")
    assert mine.flags.writeable                       # the caller's array is untouched
    with pytest.raises(ValueError):
        cloud.points[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cloud.units = "m"                             # frozen dataclass
    mine[0, 0] = 99.0
    assert cloud.points[0, 0] != 99.0


def test_pointcloud_derived_values(leaf):
    cloud = PointCloud(leaf, units="mm", source="x.xyz")
    np.testing.assert_allclose(cloud.extent, np.ptp(leaf, axis=0))
    np.testing.assert_allclose(cloud.bounds, [leaf.min(0), leaf.max(0)])
    np.testing.assert_allclose(cloud.centroid, leaf.mean(0))
    sub = cloud.subset(np.arange(10))
    assert len(sub) == 10 and sub.units == "mm" and sub.source == "x.xyz"
    assert "200 points" in repr(cloud)


@pytest.mark.parametrize("bad", [np.zeros((5, 2)), np.zeros(3), [[0, 0, np.nan]]])
def test_pointcloud_rejects_bad_arrays(bad):
    with pytest.raises(ValueError, match="points"):
        PointCloud(bad)


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

def test_registry_lists_every_extension():
    fm = formats()
    assert set(fm) == {"text", "ply", "pcd", "npy", "las"}
    assert fm["text"] == (".xyz", ".txt", ".csv", ".asc")
    assert set(READERS) == {e for exts in fm.values() for e in exts}
    assert set(WRITERS) == {e for exts in formats(writable=True).values() for e in exts}
    assert "las" not in formats(writable=True)
    assert all(f.description for f in FORMATS.values())


def test_format_override_and_case_insensitive_extension(tmp_path, leaf):
    path = tmp_path / "scan.dat"
    path.write_text(text_of(leaf))
    for fmt in ("text", ".xyz", "xyz"):
        np.testing.assert_array_equal(read_scan(path, format=fmt).points, leaf)
    upper = tmp_path / "SCAN.XYZ"
    upper.write_text(text_of(leaf))
    np.testing.assert_array_equal(read_scan(upper).points, leaf)
    with pytest.raises(ValueError, match="format.*'text'"):
        read_scan(path, format="obj")


# --------------------------------------------------------------------------------------------
# round trips
# --------------------------------------------------------------------------------------------

WRITE_CASES = [("a.xyz", True), ("a.txt", True), ("a.csv", True), ("a.asc", True),
               ("a.npy", True), ("a.ply", True), ("a.ply", False), ("a.pcd", True),
               ("a.pcd", False)]


@pytest.mark.parametrize("name, binary", WRITE_CASES)
def test_write_read_round_trip_is_exact(tmp_path, leaf, name, binary):
    path = tmp_path / name
    write_scan(path, PointCloud(leaf, units="mm"), binary=binary)
    back = read_scan(path)
    np.testing.assert_array_equal(back.points, leaf)
    assert back.source == str(path)
    assert os.listdir(tmp_path) == [name]             # no temporary file left behind


def test_ply_keeps_units_in_a_comment(tmp_path, leaf):
    path = tmp_path / "a.ply"
    write_scan(path, PointCloud(leaf, units="mm"))
    assert read_scan(path).units == "mm"
    assert read_scan(path, units="m").units == "m"    # the argument wins


def _ply_with_comment(path, points, comment):
    vertex = np.empty(len(points), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    for i, c in enumerate("xyz"):
        vertex[c] = points[:, i]
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")],
                    comments=[comment]).write(str(path))


def test_file_units_are_checked_and_keyed_like_the_argument(tmp_path, leaf):
    """Units a PLY comment declares go through the check ``units=`` does: spelled out they
    are keyed ('mm'); a name that is no length unit is refused naming the file and the
    comment (it was stored, then refused by load_fit). (PLY comments are ASCII.)"""
    for comment, key in [("units millimetres", "mm"), ("units microns", "um"),
                         ("units MM", "mm")]:
        path = tmp_path / "a.ply"
        _ply_with_comment(path, leaf, comment)
        assert read_scan(path).units == key
    path = tmp_path / "px.ply"
    _ply_with_comment(path, leaf, "units px")
    with pytest.raises(ScanReadError) as err:
        read_scan(path)
    assert str(err.value).startswith(f"{path}: units 'px' (from the PLY header's comment "
                                     "'units px') is not a length unit leafsurf knows")
    assert "units='mm'" in str(err.value)
    assert read_scan(path, units="millimetre").units == "mm"      # the argument wins
    with pytest.raises(ValueError, match=r"units: 'px' is not a length unit"):
        read_scan(tmp_path / "a.ply", units="px")


def test_pointcloud_units_are_checked_and_keyed(leaf):
    assert PointCloud(leaf, units="Millimetres").units == "mm"
    assert PointCloud(leaf, units="\u03bcm").units == "um"
    assert PointCloud(leaf, units="").units is None
    with pytest.raises(ValueError, match=r"units: 'px' is not a length unit \(one of nm"):
        PointCloud(leaf, units="px")


def test_ply_upper_case_xyz_and_missing_properties_listed(tmp_path, leaf):
    """``X Y Z`` properties are read when they are the only ones of their name in any case;
    a vertex element without them is refused listing the properties it has."""
    def ply(path, names):
        vertex = np.empty(len(leaf), dtype=[(n, "f8") for n in names])
        for i, n in enumerate(names[:3]):
            vertex[n] = leaf[:, i]
        plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(path))
        return path

    np.testing.assert_array_equal(read_scan(ply(tmp_path / "u.ply", ["X", "Y", "Z"])).points,
                                  leaf)
    np.testing.assert_array_equal(
        read_scan(ply(tmp_path / "m.ply", ["x", "y", "Z", "X"])).points, leaf)  # exact wins
    with pytest.raises(ScanReadError, match=r"lacks properties x, y, z \(it has a, b, c\)"):
        read_scan(ply(tmp_path / "abc.ply", ["a", "b", "c"]))
    with pytest.raises(ScanReadError, match=r"lacks property z \(it has x, y, z2, Zq\)"):
        read_scan(ply(tmp_path / "z.ply", ["x", "y", "z2", "Zq"]))


@pytest.mark.parametrize("text", [True, False])
def test_ply_written_by_plyfile_with_extra_properties(tmp_path, leaf, text):
    n = len(leaf)
    vertex = np.empty(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "f4"),
                                ("ny", "f4"), ("nz", "f4"), ("red", "u1")])
    for i, c in enumerate("xyz"):
        vertex[c] = leaf[:, i]
    vertex["nz"] = 1.0
    vertex["red"] = 200
    face = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    ply = plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex"),
                           plyfile.PlyElement.describe(face, "face")], text=text)
    path = tmp_path / "mesh.ply"
    ply.write(str(path))
    back = read_scan(path)
    np.testing.assert_array_equal(back.points, leaf.astype("f4").astype("f8"))


def _pcd_bytes(rec: np.ndarray, fields, sizes, types, counts, data: str, *,
               width=None, height=1) -> bytes:
    """A PCD file written by hand, independently of leafsurf's writer."""
    n = len(rec)
    width = n if width is None else width
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
            f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
            f"TYPE {' '.join(types)}\nCOUNT {' '.join(map(str, counts))}\n"
            f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
            f"DATA {data}\n").encode()
    if data == "binary":
        return head + rec.tobytes()
    if data == "binary_compressed":           # PCL's layout: field after field, one LZF block
        import lzf

        raw = b"".join(np.ascontiguousarray(rec[name]).tobytes() for name in rec.dtype.names)
        packed = lzf.compress(raw)
        return head + np.array([len(packed), len(raw)], "<u4").tobytes() + packed
    rows = []
    for r in rec:
        vals = []
        for name in rec.dtype.names:
            v = np.atleast_1d(r[name])
            vals += [repr(float(x)) if np.issubdtype(v.dtype, np.floating) else str(int(x))
                     for x in v]
        rows.append(" ".join(vals))
    return head + ("\n".join(rows) + "\n").encode()


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_with_mixed_fields_as_pcl_writes_it(tmp_path, leaf, data):
    """float32 x y z after other fields, a packed rgb, a 2-vector: typical PCL output."""
    n = len(leaf)
    rec = np.zeros(n, dtype=[("i", "<u2"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                             ("rgb", "<u4"), ("uv", "<f4", (2,))])
    rec["i"] = np.arange(n)
    for k, c in enumerate("xyz"):
        rec[c] = leaf[:, k]
    rec["rgb"] = 0x00FF8800
    rec["uv"] = 0.5
    path = tmp_path / "cloud.pcd"
    path.write_bytes(_pcd_bytes(rec, ["intensity", "x", "y", "z", "rgb", "uv"],
                                [2, 4, 4, 4, 4, 4], ["U", "F", "F", "F", "U", "F"],
                                [1, 1, 1, 1, 1, 2], data))
    back = read_scan(path)
    np.testing.assert_array_equal(back.points, leaf.astype("f4").astype("f8"))


@pytest.mark.parametrize("encoding", ["BINARY_COMPRESSED", "BINARY", "ASCII"])
def test_real_scan_as_pypcd4_writes_it(tmp_path, encoding):
    """A real scan written by another PCD implementation (pypcd4, which compresses with
    liblzf as PCL does) reads back exactly."""
    from pypcd4 import Encoding, PointCloud as Pcd

    pts = np.loadtxt(SCAN_DIR / "soybean_ando_1.xyz")
    path = tmp_path / "soybean_ando_1.pcd"
    Pcd.from_xyz_points(pts.astype("f4")).save(path, encoding=getattr(Encoding, encoding))
    assert ("binary_compressed" in path.read_bytes()[:400].decode("latin-1").lower()) == (
        encoding == "BINARY_COMPRESSED")
    # (its ascii prints 10 decimals)
    np.testing.assert_allclose(read_scan(path).points, pts.astype("f4").astype("f8"), rtol=0,
                               atol=0 if encoding != "ASCII" else 1e-10)


def test_compressed_pcd_without_the_codec_says_what_to_install(tmp_path, leaf, monkeypatch):
    rec = np.zeros(len(leaf), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    path = tmp_path / "c.pcd"
    path.write_bytes(_pcd_bytes(rec, ["x", "y", "z"], [4, 4, 4], ["F", "F", "F"], [1, 1, 1],
                                "binary_compressed"))
    monkeypatch.setitem(sys.modules, "lzf", None)          # as if python-lzf were missing
    with pytest.raises(ScanReadError, match=r"pip install python-lzf \(or leafsurf\[pcd\]\)"):
        read_scan(path)


def test_organised_pcd_drops_nan_points(tmp_path, leaf):
    """PCL marks "no return" pixels of an organised cloud with NaN; they are not points."""
    rec = np.zeros(len(leaf), dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    for k, c in enumerate("xyz"):
        rec[c] = leaf[:, k]
    rec["x"][::4] = np.nan
    path = tmp_path / "organised.pcd"
    path.write_bytes(_pcd_bytes(rec, ["x", "y", "z"], [8, 8, 8], ["F", "F", "F"], [1, 1, 1],
                                "binary", width=20, height=10))
    back = read_scan(path)
    mask = np.ones(len(leaf), bool)
    mask[::4] = False
    np.testing.assert_array_equal(back.points, leaf[mask])


def test_csv_with_header_and_extra_columns(tmp_path, leaf):
    """Like the Ando et al. soybean files: x y z, normals, colour, one more value."""
    extra = np.column_stack([leaf, np.ones((len(leaf), 3)), np.full((len(leaf), 3), 128.0),
                             np.arange(len(leaf))])
    path = tmp_path / "leaf.csv"
    path.write_text("x,y,z,nx,ny,nz,r,g,b,label\n" + text_of(extra, sep=","))
    cloud = read_scan(path)
    np.testing.assert_array_equal(cloud.points, leaf)
    assert cloud.columns == (0, 1, 2)


@pytest.mark.parametrize("columns", [(3, 4, 5), (5, 0, 2)])
def test_columns_option_picks_xyz(tmp_path, leaf, columns):
    table = np.column_stack([leaf + 7.0, leaf[:, ::-1] * 3])   # 6 columns
    path = tmp_path / "leaf.txt"
    path.write_text(text_of(table))
    cloud = read_scan(path, columns=columns)
    np.testing.assert_array_equal(cloud.points, table[:, list(columns)])
    assert cloud.columns == columns
    npy = tmp_path / "leaf.npy"
    np.save(npy, table)
    np.testing.assert_array_equal(read_scan(npy, columns=columns).points, table[:, list(columns)])


@pytest.mark.parametrize("layout", ["tabs", "crlf", "bom", "blank-lines", "two-header-lines",
                                    "comma-space", "no-final-newline", "cloudcompare",
                                    "semicolons", "cr-only", "comment-lines"])
def test_text_layouts(tmp_path, leaf, layout):
    body = text_of(leaf)
    if layout == "tabs":
        body = text_of(leaf, sep="\t")
    elif layout == "crlf":
        body = body.replace("\n", "\r\n")
    elif layout == "bom":
        body = "\ufeff" + body
    elif layout == "blank-lines":
        lines = body.splitlines()
        body = "\n\n" + "\n\n".join(lines) + "\n  \n"
    elif layout == "two-header-lines":
        body = "leaf scan, soybean\nx y z\n" + body
    elif layout == "comma-space":
        body = text_of(leaf, sep=", ")
    elif layout == "no-final-newline":
        body = body.rstrip("\n")
    elif layout == "cloudcompare":
        body = "//X Y Z\n" + body
    elif layout == "semicolons":                 # a spreadsheet's CSV in many locales
        body = "x;y;z\n" + text_of(leaf, sep="; ")
    elif layout == "cr-only":                    # classic Mac OS line ends
        body = body.replace("\n", "\r")
    elif layout == "comment-lines":              # '#' lines among the data (merged scans)
        lines = body.splitlines()
        body = "\n".join(["# part 1", *lines[:7], "  # part 2", *lines[7:]]) + "\n"
    path = tmp_path / "leaf.asc"
    path.write_text(body, encoding="utf-8", newline="")
    np.testing.assert_array_equal(read_scan(path).points, leaf)


@pytest.mark.parametrize("header, order, columns", [
    ("id,x,y,z", None, (1, 2, 3)),           # an index first: it read id, x, y as x, y, z
    ("z,y,x", [2, 1, 0], (2, 1, 0)),          # it was read mirrored, silently
    ("# X Y Z nx", None, (0, 1, 2)),
    ("label;Z;Y;X", [3, 2, 1, 0], (3, 2, 1)),
])
def test_header_naming_x_y_z_picks_the_columns(tmp_path, leaf, header, order, columns):
    """A header line naming x, y and z (any case) says which columns they are; --columns
    still wins."""
    if header.startswith("id"):
        table = np.column_stack([np.arange(len(leaf)), leaf])
    elif header.startswith("#"):
        table = np.column_stack([leaf, np.ones(len(leaf))])
    elif header.startswith("label"):
        table = np.column_stack([np.ones(len(leaf)), leaf[:, ::-1]])
    else:
        table = leaf[:, order]
    sep = ";" if ";" in header else ("," if "," in header else " ")
    path = tmp_path / "leaf.csv"
    path.write_text(header + "\n" + text_of(table, sep=sep))
    cloud = read_scan(path)
    np.testing.assert_array_equal(cloud.points, leaf)
    assert cloud.columns == columns
    np.testing.assert_array_equal(read_scan(path, columns=(0, 1, 2)).points, table[:, :3])


@pytest.mark.parametrize("layout", ["class-name-last", "ids-first", "ids-first-named",
                                    "quoted", "trailing-comma"])
def test_other_columns_may_hold_anything(tmp_path, leaf, layout):
    """Only the x, y, z columns must be numbers: a class name in a 4th column was 'line 2:
    non-numeric field', ids like p0 first with --columns 1,2,3 'no numeric data after 201
    header line(s)'; spreadsheet quotes around numbers read too."""
    body = text_of(leaf, sep=",").splitlines()
    columns = None
    if layout == "class-name-last":
        text = "x,y,z,class\n" + "".join(f"{b},leaf\n" for b in body)
    elif layout == "ids-first":
        text = "".join(f"p{i},{b}\n" for i, b in enumerate(body))
        columns = (1, 2, 3)
    elif layout == "ids-first-named":
        text = "id,x,y,z\n" + "".join(f"p{i},{b}\n" for i, b in enumerate(body))
    elif layout == "quoted":
        text = '"x","y","z"\n' + "".join(
            ",".join(f'"{v}"' for v in b.split(",")) + "\n" for b in body)
    else:
        text = "".join(f"{b},\n" for b in body)
    path = tmp_path / "leaf.csv"
    path.write_text(text)
    np.testing.assert_array_equal(read_scan(path, columns=columns).points, leaf)


def test_x_y_z_fields_still_checked_when_other_columns_are_not_numbers(tmp_path, leaf):
    rows = [f"{b},leaf" for b in text_of(leaf[:20], sep=",").splitlines()]
    rows[5] = "1.0,abc,3.0,leaf"
    path = tmp_path / "leaf.csv"
    path.write_text("x,y,z,class\n" + "\n".join(rows) + "\n")
    with pytest.raises(ScanReadError, match=r"leaf.csv, line 7: non-numeric field 'abc' "
                                            r"\(field 2\)"):
        read_scan(path)
    rows[5] = "1.0,2.0,3.0"
    path.write_text("x,y,z,class\n" + "\n".join(rows) + "\n")
    with pytest.raises(ScanReadError, match=r"line 7: 3 fields, expected 4"):
        read_scan(path)


def test_organ_label_column_is_said_to_be_ignored(tmp_path, leaf):
    """A header column or PLY property named like an organ label and holding a few
    labels (a labelled plant) warns that a fit of one leaf ignores it and points to library
    build; one label, a per-point index and ordinary extra columns do not."""
    import warnings

    from leafsurf import NotOneLeafWarning

    organs = np.repeat([0, 1, 2], [70, 70, 60])
    path = tmp_path / "plant.txt"
    path.write_text("# x y z label\n" + text_of(np.column_stack([leaf, organs])))
    with pytest.warns(NotOneLeafWarning, match=r"plant.txt: its header's column 3 \(0-based\), "
                      r"'label', holds 3 distinct values, as organ labels would, which a fit "
                      r"of one leaf ignores: .* fit each leaf with "
                      r"leafsurf.library.build.build_library"):
        np.testing.assert_array_equal(read_scan(path).points, leaf)
    path.write_text("x y z class\n" + "".join(f"{r} {'stem' if o else 'leaf'}\n" for r, o in
                                                zip(text_of(leaf).splitlines(), organs)))
    with pytest.warns(NotOneLeafWarning, match=r"'class', holds 2 distinct values"):
        read_scan(path)
    vertex = np.empty(len(leaf), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"),
                                        ("instance", "i4")])
    for i, c in enumerate("xyz"):
        vertex[c] = leaf[:, i]
    vertex["instance"] = organs
    ply = tmp_path / "plant.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(ply))
    with pytest.warns(NotOneLeafWarning, match=r"its vertex property 'instance' holds 3"):
        read_scan(ply)
    for header, extra in [("x y z label", np.ones(len(leaf))),        # one organ
                          ("x y z label", np.arange(len(leaf))),      # a point index
                          ("x y z nx", organs)]:
        path.write_text(header + "\n" + text_of(np.column_stack([leaf, extra])))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            read_scan(path)


def test_decimal_commas_are_a_clear_error(tmp_path, leaf):
    """Semicolon-separated with decimal commas: not guessed at, refused naming the line."""
    path = tmp_path / "leaf.csv"
    path.write_text(text_of(leaf[:5], sep=";") + "1,5;2,5;3,5\n")
    with pytest.raises(ScanReadError, match=r"leaf.csv, line 6: non-numeric field '1,5'"):
        read_scan(path)


def test_las_round_trip(tmp_path, leaf):
    laspy = pytest.importorskip("laspy")
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([1e-4, 1e-4, 1e-4])
    header.offsets = leaf.min(axis=0)
    las = laspy.LasData(header)
    las.x, las.y, las.z = leaf[:, 0], leaf[:, 1], leaf[:, 2]
    path = tmp_path / "leaf.las"
    las.write(str(path))
    back = read_scan(path)
    np.testing.assert_allclose(back.points, leaf, atol=1e-4)


def test_las_without_laspy_says_how_to_install(tmp_path, leaf):
    """A child interpreter in which ``import laspy`` fails, as when it is not installed."""
    path = tmp_path / "leaf.las"
    path.write_bytes(b"LASF")
    code = ("import sys; sys.modules['laspy'] = None\n"
            "from leafsurf.scans.cloud import read_scan\n"
            "from leafsurf._errors import MissingDependencyError\n"
            "try:\n    read_scan(sys.argv[1])\n"
            "except MissingDependencyError as e:\n"
            "    print('MDE', isinstance(e, ImportError), e)\n")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                         text=True, env=env, timeout=60)
    assert out.stdout.startswith("MDE True"), out.stderr
    assert "pip install leafsurf[las]" in out.stdout and "pip install laspy" in out.stdout


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------

GOOD = [f"{i * 0.5} {(i % 4) * 0.7} {0.01 * i * i}" for i in range(20)]   # 20 valid lines


def lines(*rows: str) -> str:
    return "\n".join(rows) + "\n"


BAD_TEXT = [
    # id, content, message fragment, 1-based line (None: no line)
    ("empty", "", "empty file", None),
    ("whitespace-only", " \n\n\t\n", "empty file", None),
    ("header-only", "x y z\nnx ny nz\n", "no numeric data after 2 header line", None),
    ("non-numeric", lines(*GOOD[:4], "1.0 abc 3.0", *GOOD[4:]), "non-numeric field 'abc' "
     "(field 2)", 5),
    ("non-numeric-after-header", lines("x y z", *GOOD[:9], "1 2 3e", *GOOD[9:]),
     "non-numeric field '3e'", 11),
    ("underscore-number", lines(*GOOD[:2], "1_000 2 3", *GOOD[2:]), "non-numeric", 3),
    ("empty-csv-field", lines(*[g.replace(" ", ",") for g in GOOD[:6]], "1,,3",
                              *[g.replace(" ", ",") for g in GOOD[6:]]), "empty field", 7),
    ("two-columns", lines(*["1 2", "3 4"] * 10), "only 2 column(s)", 1),
    ("two-columns-after-header", lines("x y", *["1 2", "3 4"] * 10), "only 2 column(s)", 2),
    ("inconsistent-columns", lines(*GOOD[:3], "1 2 3 4", *GOOD[3:]),
     "4 fields, expected 3", 4),
    ("inconsistent-after-blank", lines(*GOOD[:3], "", "", "1 2", *GOOD[3:]),
     "2 fields, expected 3", 6),
    ("non-numeric-after-comments", lines(*GOOD[:3], "# more", *GOOD[3:6], "1 x 2", *GOOD[6:]),
     "non-numeric field 'x'", 8),
    ("nan-after-comments", lines(*GOOD[:3], "# more", "#", *GOOD[3:6], "1 nan 3", *GOOD[6:]),
     "non-finite", 9),
    ("nan", lines(*GOOD[:6], "1 nan 3", *GOOD[6:]), "non-finite", 7),
    ("inf-after-blank-lines", lines(*GOOD[:2], "", *GOOD[2:9], "-inf 1 2", *GOOD[9:]),
     "non-finite", 11),
    ("too-few-points", lines(*GOOD[:MIN_POINTS - 1]), f"needs at least {MIN_POINTS}", None),
    ("coincident", lines(*["1.5 2.5 3.5"] * 30), "coincide", None),
    ("collinear", lines(*[f"{t} {2 * t + 1} {-t}" for t in range(30)]), "collinear", None),
]


@pytest.mark.parametrize("content, fragment, line",
                         [c[1:] for c in BAD_TEXT], ids=[c[0] for c in BAD_TEXT])
def test_bad_text_names_file_and_line(tmp_path, content, fragment, line):
    path = tmp_path / "bad.xyz"
    path.write_text(content)
    with pytest.raises(ScanReadError) as err:
        read_scan(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    assert fragment in msg
    assert err.value.path == str(path) and err.value.line == line
    assert (f", line {line}:" in msg) == (line is not None)


@pytest.mark.parametrize("encode, fragment", [
    (lambda text: gzip.compress(text.encode()), "gzip-compressed file: decompress it"),
    (lambda text: text.encode("utf-16"), "UTF-16 text: save it as UTF-8"),
    (lambda text: text.encode() + b"\x00\x01", "binary data (NUL bytes)"),
    (lambda text: text.replace("e+", "D+").replace("e-", "D-").encode(),
     "Fortran D exponent (1.257302210933932962D-01)"),
], ids=["gzip", "utf-16", "nul", "fortran-d"])
def test_not_plain_text_says_what_it_is(tmp_path, encode, fragment):
    """Files a text reader can't read are named for what they are, not "no numeric data"."""
    path = tmp_path / "scan.xyz"
    buf = io.StringIO()
    np.savetxt(buf, np.random.default_rng(0).normal(size=(30, 3)), fmt="%.18e")
    path.write_bytes(encode("x y z\n" + buf.getvalue()))
    with pytest.raises(ScanReadError, match=re.escape(fragment)):
        read_scan(path)


def test_sample_name_in_python_says_where_samples_are():
    with pytest.raises(ScanReadError, match=r"in Python it is leafsurf.data.sample_scan\(NAME\)"):
        read_scan("sample:soybean_ando_1")


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ScanReadError, match="no such file") as err:
        read_scan(tmp_path / "nope.xyz")
    assert str(tmp_path / "nope.xyz") in str(err.value)
    folder = tmp_path / "dir.xyz"
    folder.mkdir()
    with pytest.raises(ScanReadError, match="directory"):
        read_scan(folder)
    folder = tmp_path / "scans"                  # no extension: still said to be a folder
    folder.mkdir()
    with pytest.raises(ScanReadError, match="scans: is a directory, not a scan file"):
        read_scan(folder)


@pytest.mark.parametrize("name", ["scan.obj", "scan"])
def test_unknown_extension_lists_supported(tmp_path, name):
    path = tmp_path / name
    path.write_text(lines(*GOOD))
    with pytest.raises(ScanReadError) as err:
        read_scan(path)
    msg = str(err.value)
    assert str(path) in msg and "unknown scan format" in msg
    for ext in READERS:
        assert ext in msg


def test_columns_beyond_the_file(tmp_path):
    path = tmp_path / "a.xyz"
    path.write_text(lines("x y z", *GOOD))
    with pytest.raises(ScanReadError, match=r"line 2: columns=\(0, 1, 3\).*only 3 column"):
        read_scan(path, columns=(0, 1, 3))


@pytest.mark.parametrize("columns", [(0, 1), (0, 0, 1), (-1, 0, 1)])
def test_malformed_columns_argument(tmp_path, columns):
    path = tmp_path / "a.xyz"
    path.write_text(lines(*GOOD))
    with pytest.raises(ValueError, match="columns"):
        read_scan(path, columns=columns)


def test_columns_only_for_text_and_npy(tmp_path, leaf):
    path = tmp_path / "a.ply"
    write_scan(path, leaf)
    with pytest.raises(ValueError, match="columns"):
        read_scan(path, columns=(0, 1, 2))


def _pcd_head(data="ascii", fields="x y z", n=20, size="4 4 4", types="F F F"):
    return (f"VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {types}\nCOUNT 1 1 1\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")


BAD_BINARY = [
    ("a.ply", b"this is not a ply file\n", "not a readable PLY", None),
    ("a.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
              b"end_header\n1 2\n3 4\n", "lacks property z", None),
    ("a.ply", b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
              b"end_header\n", "no 'vertex' element", None),
    ("a.pcd", b"", "empty file", None),
    ("a.pcd", _pcd_head("binary_compressed").encode() + b"\0" * 4, "no size words", None),
    ("a.pcd", _pcd_head("binary_compressed").encode()
     + np.array([10, 200], "<u4").tobytes() + b"\0" * 10, "200 bytes uncompressed, but 20 "
     "points of 12 bytes are 240", None),
    ("a.pcd", _pcd_head("binary_compressed").encode()
     + np.array([50, 240], "<u4").tobytes() + b"\0" * 10, "truncated: 10 bytes for a block "
     "of 50", None),
    ("a.pcd", _pcd_head("binary_compressed").encode()
     + np.array([12, 240], "<u4").tobytes() + b"\xff" * 12, "corrupt", None),
    ("a.pcd", _pcd_head("binary").encode() + b"\0" * 100, "truncated", None),
    ("a.pcd", b"VERSION 0.7\nFIELDS x y z\n", "ends before its DATA line", 3),
    ("a.pcd", b"VERSION 0.7\nFOO 1\nDATA ascii\n", "unknown PCD header entry 'FOO'", 2),
    ("a.pcd", _pcd_head(fields="x y intensity").encode() + b"1 2 3\n" * 20,
     "no field(s) z", None),
    ("a.pcd", (_pcd_head() + lines(*GOOD[:5], "1 2", *GOOD[5:])).encode(),
     "2 fields, expected 3", 16),
    ("a.pcd", (_pcd_head() + lines(*GOOD[:5], "1 q 2", *GOOD[5:])).encode(),
     "non-numeric field 'q'", 16),
    ("a.pcd", (_pcd_head(n=25) + lines(*GOOD)).encode(), "declares 25 points, found 20",
     None),
    ("a.pcd", _pcd_head("binary", size="4 4 4", types="F F X").encode() + b"\0" * 240,
     "unsupported TYPE/SIZE", None),
    ("a.npy", b"\x93NUMPY garbage", "not a readable .npy", None),
    ("a.las", b"not a las file at all" * 20, "not a readable LAS", None),
]


@pytest.mark.parametrize("name, content, fragment, line", BAD_BINARY,
                         ids=[f"{c[0]}-{c[2][:25]}" for c in BAD_BINARY])
def test_bad_binary_files(tmp_path, name, content, fragment, line):
    if name.endswith(".las"):
        pytest.importorskip("laspy")
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ScanReadError) as err:
        read_scan(path)
    assert str(err.value).startswith(str(path))
    assert fragment in str(err.value)
    assert err.value.line == line


@pytest.mark.parametrize("array, fragment", [
    (np.zeros((20, 2)), "(n, >=3) array"),
    (np.array(["a", "b"]), "numeric"),
    (np.full((20, 3), 1.0), "coincide"),
    (np.random.default_rng(0).normal(size=(40, 3)) * 1e-4 + 1e6, "subtract an offset"),
    (np.column_stack([np.arange(20.0)] * 3), "collinear"),
    (np.vstack([np.eye(3)] * 4) * [1, 1, np.nan], "non-finite"),
])
def test_bad_npy(tmp_path, array, fragment):
    path = tmp_path / "a.npy"
    np.save(path, array)
    with pytest.raises(ScanReadError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        read_scan(path)


def test_npy_header_larger_than_the_file(tmp_path, leaf):
    """A .npy header claiming (10**11, 3) float64 in a small file is refused naming the
    file, before any allocation (it was a bare 'out of memory')."""
    path = tmp_path / "huge.npy"
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": (10**11, 3)})
        fh.write(np.ascontiguousarray(leaf).tobytes())
    with pytest.raises(ScanReadError) as err:
        read_scan(path)
    assert str(err.value).startswith(f"{path}: the .npy header declares an array of shape "
                                     "(100000000000, 3) and dtype float64 (2,400,000,000,000 "
                                     f"bytes), but the file holds {leaf.nbytes:,} bytes")
    np.save(path, leaf)                     # the same data with its true header reads
    np.testing.assert_array_equal(read_scan(path).points, leaf)


def test_errors_are_leafsurf_errors():
    assert issubclass(ScanReadError, LeafsurfError)


def test_write_refuses_unwritable_formats(tmp_path, leaf):
    with pytest.raises(ValueError, match="cannot write.*'.obj'"):
        write_scan(tmp_path / "a.obj", leaf)
    with pytest.raises(ValueError, match="cannot write 'las'"):
        write_scan(tmp_path / "a.dat", leaf, format="las")
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------------------------
# atomic writing
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mode, payload", [("w", "text ✓\n"), ("wb", b"\x00\x01binary")])
def test_atomic_write_writes(tmp_path, mode, payload):
    path = tmp_path / "out"
    with atomic_write(path, mode) as fh:
        fh.write(payload)
        assert not path.exists()                  # nothing visible until the block ends
    got = path.read_text(encoding="utf-8") if mode == "w" else path.read_bytes()
    assert got == payload
    assert os.listdir(tmp_path) == ["out"]


class Boom(Exception):
    pass


@pytest.mark.parametrize("existed", [False, True])
def test_atomic_write_failure_leaves_nothing(tmp_path, existed):
    path = tmp_path / "out.json"
    if existed:
        path.write_text('{"old": 1}')
    with pytest.raises(Boom):
        with atomic_write(path) as fh:
            json.dump({"new": 2}, fh)
            raise Boom
    if existed:
        assert json.loads(path.read_text()) == {"old": 1}
        assert os.listdir(tmp_path) == ["out.json"]
    else:
        assert os.listdir(tmp_path) == []


def test_atomic_write_failed_scan_write_leaves_old_file(tmp_path, leaf):
    path = tmp_path / "a.xyz"
    write_scan(path, leaf)
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_scan(path, np.zeros((4, 2)))        # rejected before anything is written
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["a.xyz"]


def test_atomic_write_permissions(tmp_path):
    new = tmp_path / "new"
    with atomic_write(new) as fh:
        fh.write("x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~mask
    old = tmp_path / "old"
    old.write_text("x")
    old.chmod(0o640)
    with atomic_write(old) as fh:
        fh.write("y")
    assert stat.S_IMODE(old.stat().st_mode) == 0o640 and old.read_text() == "y"


def test_atomic_write_bad_mode(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(tmp_path / "x", "a"):
            pass
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------------------------
# extreme coordinates: said at reading time, naming the file, the point and what is wrong
# --------------------------------------------------------------------------------------------

needs_scans = pytest.mark.skipif(not (SCANS / "soybean_ando_1.xyz").is_file(),
                                 reason=f"the shared scans are not at {SCANS}")


def _extreme(kind: str) -> np.ndarray:
    pts = np.loadtxt(SCANS / "soybean_ando_1.xyz")
    if kind == "outlier":
        pts[5] = 1e300
    elif kind == "huge":
        pts = pts * 1e300
    else:
        pts = pts * 1e-300
    return pts


EXTREME = {
    # before: "all 3471 points are collinear"
    "outlier": (r"line 6: 1 point\(s\) lie more than 1e\+06 times the scan's size \(1\d\.\d "
                r"scan units\) from the others, first point 5 at \(1e\+300, 1e\+300, 1e\+300\)"),
    # before: scipy's "floating point overflow ... value of p", without the file
    "huge": r"line \d+: coordinates up to 1.28e\+302 \(point \d+\), beyond the 1e\+12",
    # before: "need at least 3 points for a reference plane, got 1"
    "tiny": r"the scan spans only 3.1e-299 scan units \(x 3.03e-299, y 3.1e-299, z 2.6e-299\), "
            r"less than the 1e-12",
}


@needs_scans
@pytest.mark.parametrize("kind", sorted(EXTREME))
def test_extreme_coordinates_are_diagnosed_when_read(tmp_path, kind):
    path = tmp_path / "leaf.xyz"
    np.savetxt(path, _extreme(kind))
    with pytest.raises(ScanReadError, match=EXTREME[kind]) as err:
        read_scan(path)
    assert str(err.value).startswith(f"{path}")
    # the binary formats say the same (without a line)
    npy = tmp_path / "leaf.npy"
    np.save(npy, _extreme(kind))
    with pytest.raises(ScanReadError, match=EXTREME[kind].split(": ", 1)[-1]) as err:
        read_scan(npy)
    assert err.value.path == str(npy) and err.value.line is None


@needs_scans
@pytest.mark.parametrize("kind", sorted(EXTREME))
def test_extreme_arrays_are_diagnosed_before_fitting(kind):
    from leafsurf.fitting.fit import fit_leaf

    with pytest.raises(ScanReadError, match=EXTREME[kind].split(": ", 1)[-1]):
        fit_leaf(_extreme(kind))


@needs_scans
def test_extreme_scan_through_the_cli(tmp_path):
    np.savetxt(tmp_path / "leaf.xyz", _extreme("outlier"))
    res = subprocess.run([sys.executable, "-m", "leafsurf", "fit", "leaf.xyz", "-o", "f.json",
                          "--report", "r.png"], cwd=tmp_path, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 1
    assert res.stderr.startswith("leafsurf: error: leaf.xyz, line 6: 1 point(s) lie more")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["leaf.xyz"]


def test_far_point_in_a_small_scan_is_named():
    pts = synthetic_leaf(n=60, seed=2).points
    pts[17] = [1e9, 0.0, 0.0]
    with pytest.raises(ScanReadError, match=r"first point 17 at \(1e\+09, 0, 0\)"):
        check_scan_points(pts)
    # a point 1000 times off is a stray the cleaning removes, not a corrupt value
    pts[17] = [1e5, 0.0, 0.0]
    assert check_scan_points(pts) is pts


def test_atomic_write_names_the_file_asked_for(tmp_path):
    """A missing folder, or one that is a file: the error names the file asked for (it
    named the temporary '.f.json.pid<pid>.<random>.tmp') and, when missing, the folder."""
    target = tmp_path / "no" / "such" / "f.json"
    with pytest.raises(FileNotFoundError) as exc:
        with atomic_write(target) as fh:
            fh.write("x")
    assert exc.value.filename == str(target)
    assert str(exc.value) == f"[Errno 2] no folder {target.parent}: '{target}'"
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError) as exc:
        with atomic_write(tmp_path / "file" / "f.json") as fh:
            fh.write("x")
    assert exc.value.filename == str(tmp_path / "file" / "f.json") and ".tmp" not in str(exc.value)

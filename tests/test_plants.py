"""Plant models and canopies: the .lpy reader against real L-Py runs, the examples' two forms
describe the same plant, canopies of leafsurf leaves, and the CLI commands around them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common import SHARED_DIR
from leafsurf.lsystem import LSystemError, format_lstring, interpret, read_lpy
from leafsurf.canopy.plants import build_canopy, grow, load_model, plot_canopy

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "lsystem_examples"
REF = SHARED_DIR / "lpy-reference"
MODELS = ["soybean_shoot", "sugarbeet_rosette", "soybean_rows", "maize"]


def _png_ok(path: Path) -> None:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.std(img[..., :3])) > 0.01


@pytest.mark.parametrize("model", ["basic", "branching", "phyllotaxis", "rosette"])
def test_read_lpy_derives_what_lpy_derived(model):
    ref = json.loads((REF / f"{model}.reference.json").read_text())
    assert format_lstring(read_lpy(REF / f"{model}.lpy").derive()) == ref["lstring"]


def test_read_lpy_frames_match_lpy():
    ref = json.loads((REF / "phyllotaxis.reference.json").read_text())
    leaves = interpret(read_lpy(REF / "phyllotaxis.lpy").derive()).leaves
    assert len(leaves) == len(ref["leaves"])
    for got, want in zip(leaves, ref["leaves"]):
        for key in ("position", "heading", "left", "up"):
            np.testing.assert_allclose(getattr(got, key), want[key], atol=1e-9)


def test_read_lpy_errors(tmp_path):
    with pytest.raises(LSystemError, match="no such"):
        read_lpy(tmp_path / "missing.lpy")
    bad = tmp_path / "block.lpy"
    bad.write_text("Axiom: A\nderivation length: 1\nproduction:\nA >> B < C :\n    produce B\n"
                   "endlsystem\n")
    with pytest.raises(LSystemError, match="line 4: cannot read the contexts"):
        read_lpy(bad)
    noax = tmp_path / "noaxiom.lpy"
    noax.write_text("x = 1\n")
    with pytest.raises(LSystemError, match="Axiom"):
        read_lpy(noax)
    # a malformed successor or axiom is reported with its file and line
    for text, line in (("Axiom: A\nderivation length: 2\nproduction:\nA --> A[+\n", 4),
                       ("Axiom: A[\nderivation length: 2\nproduction:\nA --> AB\n", 1)):
        bad.write_text(text)
        with pytest.raises(LSystemError, match=rf"block\.lpy, line {line}: unbalanced bracket"):
            read_lpy(bad)


def test_read_lpy_extern_parameters():
    a = read_lpy(EXAMPLES / "soybean_shoot.lpy", {"AGE": 3})
    assert a.derivation_length == 3


@pytest.mark.parametrize("name", MODELS)
def test_examples_lpy_and_python_describe_the_same_plant(name):
    lpy, py = load_model(EXAMPLES / f"{name}.lpy"), load_model(EXAMPLES / f"{name}.py")
    assert (lpy.species, lpy.units) == (py.species, py.units)
    for age in (0, 1, 4, 11):
        assert format_lstring(lpy.lsystem(age).derive()) == format_lstring(py.lsystem(age).derive())
    a, b = grow(lpy, 6), grow(py, 6)
    assert len(a.leaves) == len(b.leaves) > 0
    for x, y in zip(a.leaves, b.leaves):
        np.testing.assert_allclose(x.matrix, y.matrix, atol=1e-12)
        assert x.params == y.params


@pytest.mark.parametrize("name", MODELS)
def test_examples_have_a_header_saying_how_to_run(name):
    text = (EXAMPLES / f"{name}.lpy").read_text()
    head = text.split("extern(")[0]
    assert "Run it" in head and "leafsurf canopy" in head and "lpy " in head


def test_shoot_leaves_grow_and_droop_with_age():
    it = grow(EXAMPLES / "soybean_shoot.py", 10)
    assert len(it.leaves) == 10
    length = [lf.params["length"] for lf in it.leaves]
    bend = [lf.params["bend"] for lf in it.leaves]
    # the first leaf is the oldest: longest and most drooped
    assert length == sorted(length, reverse=True) and bend == sorted(bend, reverse=True)
    assert length[0] > 4 * length[-1]


@pytest.fixture(scope="module")
def rosette_canopy():
    return build_canopy(EXAMPLES / "sugarbeet_rosette.py", plants=4, rows=2, spacing=0.4,
                        age=8, seed=3)


def test_canopy_of_templates(rosette_canopy):
    c = rosette_canopy
    assert len(c) == 4 * 8
    assert set(c.plant_id.tolist()) == {0, 1, 2, 3}
    assert set(c.species.tolist()) == {"sugar beet"}
    assert len(c.prototypes) <= len(c)
    tris, lab = c.world_triangles()
    assert np.isfinite(tris).all() and len(tris) == c.n_triangles
    # leaves are scaled to their blade length: area grows with length squared
    areas = c.leaf_areas()
    assert areas.max() > 2 * areas.min() > 0
    # seeded: the same canopy twice
    again = build_canopy(EXAMPLES / "sugarbeet_rosette.py", plants=4, rows=2, spacing=0.4,
                         age=8, seed=3)
    np.testing.assert_allclose(again.world_triangles()[0], tris)


def test_canopy_usd_round_trip(rosette_canopy, tmp_path):
    from leafsurf.canopy.scene import write_canopy
    from leafsurf.canopy.usd import read_usd_canopy_triangles

    path = write_canopy(tmp_path / "c.usdc", rosette_canopy)
    tris, lab = read_usd_canopy_triangles(path)
    want, _ = rosette_canopy.world_triangles()
    assert len(tris) == len(want)
    np.testing.assert_allclose(np.sort(tris.reshape(-1)), np.sort(want.reshape(-1)), atol=0.05)


def test_canopy_preview_png(rosette_canopy, tmp_path):
    plot_canopy(tmp_path / "c.png", rosette_canopy)
    _png_ok(tmp_path / "c.png")


def test_preview_coarsening_keeps_leaves_whole(rosette_canopy, tmp_path):
    """Over its triangle budget the preview coarsens each leaf (vertex clustering) instead of
    dropping triangles at random, which drew a maize canopy as scattered dots: the coarse
    canopy keeps its area and its outline (few boundary edges more than the original)."""
    import trimesh

    from leafsurf.canopy.plants import _preview_triangles, cluster_triangles

    tris, lab = rosette_canopy.world_triangles()
    budget = len(tris) // 5
    coarse, idx = _preview_triangles(tris, budget)
    assert len(coarse) <= budget and len(coarse) > budget // 4
    area = lambda t: 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]),
                                          axis=1).sum()
    assert area(coarse) == pytest.approx(area(tris), rel=0.05)
    # every plant is still there, with its share of the area
    for pid in np.unique(lab.plant_id):
        a0 = area(tris[lab.plant_id == pid])
        assert area(coarse[lab.plant_id[idx] == pid]) == pytest.approx(a0, rel=0.08)
    # no holes: boundary edges of the merged soup grow by far less than random dropping
    def boundary(t):
        m = trimesh.Trimesh(t.reshape(-1, 3), np.arange(t.size // 3).reshape(-1, 3))
        m.merge_vertices(digits_vertex=6)
        return len(trimesh.grouping.group_rows(m.edges_sorted, require_count=1))
    assert boundary(coarse) < 1.5 * boundary(tris)
    with pytest.raises(ValueError, match="cell"):
        cluster_triangles(tris, 0.0)
    plot_canopy(tmp_path / "c.png", rosette_canopy, max_triangles=budget)
    _png_ok(tmp_path / "c.png")


def test_bad_model(tmp_path):
    from leafsurf import LeafsurfError

    with pytest.raises(LeafsurfError, match="no such plant model"):
        load_model(tmp_path / "none.py")
    p = tmp_path / "m.py"
    p.write_text("X = 1\n")
    with pytest.raises(LeafsurfError, match="lsystem"):
        load_model(p)


def test_bundled_library():
    from leafsurf.library.store import Library

    lib = Library.default()
    assert lib.species() == ["maize", "soybean", "sugar beet"]
    for sp in ("soybean", "sugar beet"):
        ts = lib[sp]
        assert len(ts) == 4
        for t in ts:
            assert "MIT" in t.license and "Ando" in t.attribution
            assert t.units == "mm" and t.method == "cub"
    for t in lib["maize"]:                    # the expanded blades of the maize seedling
        assert "MIT" in t.license and "Chebrolu" in t.attribution
        assert t.units == "mm" and t.method == "cub" and t.petiole_length == 0
        assert t.source.startswith("maize_4dplantreg_0313_leaf")


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "leafsurf.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_cli_place_canopy_light(tmp_path):
    r = _cli("place", "soybean", "--length", 120, "--bend", 40, "-o", tmp_path / "leaf.usda",
             "--png", tmp_path / "leaf.png")
    assert r.returncode == 0, r.stderr
    from leafsurf.export.usd import read_usd_meshes

    (name, tris), = read_usd_meshes(tmp_path / "leaf.usda")
    assert len(tris) > 100
    _png_ok(tmp_path / "leaf.png")
    # light on one placed leaf: its stage's mesh is the one leaf
    r = _cli("light", tmp_path / "leaf.usda", "--sun", "90,0", "--rays", 20000,
             "-o", tmp_path / "leaf_light.csv")
    assert r.returncode == 0, r.stderr
    head, row = (tmp_path / "leaf_light.csv").read_text().splitlines()
    area, hit = (float(v) for v in row.split(",")[5:7])
    assert 0 < hit < area                          # a bent leaf shades part of itself
    r = _cli("place", "sugar beet", "--length", 150, "--bend", 60, "-o", tmp_path / "leaf.geom")
    assert r.returncode == 0, r.stderr
    assert "TriangleSet" in (tmp_path / "leaf.geom").read_text()
    r = _cli("canopy", EXAMPLES / "soybean_shoot.lpy", "--plants", 4, "--rows", 2,
             "--spacing", 0.3, "--age", 6, "-o", tmp_path / "c.usdc", "--png", tmp_path / "c.png")
    assert r.returncode == 0, r.stderr
    _png_ok(tmp_path / "c.png")
    r = _cli("light", tmp_path / "c.usdc", "--sun", "60,180", "--rays", 20000,
             "-o", tmp_path / "light.csv", "--png", tmp_path / "light.png")
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "light.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 6
    _png_ok(tmp_path / "light.png")


def _clean_error(capsys, argv, *words):
    """``leafsurf argv`` (in process: an uncaught exception fails the test) exits 1 with a
    one-line message naming ``words``."""
    from leafsurf.cli import main

    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert err.startswith("leafsurf: error: ") and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


def test_cli_errors_write_nothing(tmp_path, capsys):
    def check(*argv_and_words):
        *argv, words = argv_and_words
        _clean_error(capsys, argv, *words)

    check("place", "no such species", "--length", 1, "-o", tmp_path / "x.usda",
          ["'no such species'", "known: 'maize', 'soybean', 'sugar beet'"])
    check("place", "soybean", "--template", "nope", "--length", 1, "-o", tmp_path / "x.usda",
          ["'nope'", "soybean_ando_1"])
    check("guide", "wheat", "-n", 10, "-o", tmp_path / "g.csv", ["'wheat'"])
    check("guide", "soybean", "-n", 10, "--length", -1, "-o", tmp_path / "g.csv",
          ["length", "-1"])
    check("library", "show", "wheat", "-o", tmp_path / "m.png", ["'wheat'"])
    # reading commands do not create a library where there is none
    check("library", "list", "--library", tmp_path / "nolib", ["nolib", "no such leaf library"])
    check("canopy", tmp_path / "missing.lpy", "-o", tmp_path / "c.usdc", ["missing.lpy"])
    check("canopy", EXAMPLES / "soybean_shoot.py", "--age", 0, "-o", tmp_path / "c.usdc",
          ["soybean_shoot at age 0", "no Leaf modules"])
    check("light", tmp_path / "missing.usdc", "--sun", "60,0", "-o", tmp_path / "l.csv",
          ["missing.usdc", "no such file"])
    (tmp_path / "junk.usda").write_text("not a USD layer\n")
    check("light", tmp_path / "junk.usda", "--sun", "60,0", "-o", tmp_path / "l.csv",
          ["junk.usda", "not a USD stage"])
    (tmp_path / "empty.usda").write_text("#usda 1.0\n")
    check("light", tmp_path / "empty.usda", "--sun", "60,0", "-o", tmp_path / "l.csv",
          ["empty.usda", "no leaves"])
    # figures are PNG, and units must be ones the exports can convert: refused before any
    # work (a 'report.pdf' got PNG bytes; '--units furlong' was stored, then read as metres)
    check("fit", "sample:soybean_ando_1", "--report", tmp_path / "r.pdf",
          ["--report", "r.pdf", ".png"])
    check("library", "show", "soybean", "-o", tmp_path / "m.svg", ["-o", "m.svg"])
    check("place", "soybean", "--length", 1, "-o", tmp_path / "x.usda", "--png",
          tmp_path / "x.jpg", ["--png", "x.jpg"])
    check("fit", "sample:soybean_ando_1", "--units", "furlong", "-o", tmp_path / "f.json",
          ["--units", "'furlong'", "mm"])
    check("library", "add", "sample:soybean_ando_1", "--species", "x", "--library",
          tmp_path / "lib", "--units", "parsec", ["'parsec'"])
    # a file is no library (was "[Errno 17] File exists")
    (tmp_path / "empty.usda").write_text("#usda 1.0\n")
    check("library", "list", "--library", tmp_path / "empty.usda", ["empty.usda", "a file"])
    # a new library is made only once every scan is fitted
    check("library", "add", tmp_path / "missing.xyz", "--species", "x", "--library",
          tmp_path / "lib", ["missing.xyz"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.usda", "junk.usda"]
    # and through the installed command, as a user runs it
    r = _cli("place", "no such species", "--length", 1, "-o", tmp_path / "x.usda")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith("leafsurf: error: no species 'no such species'")


def test_cli_library_and_guide(tmp_path):
    lib = tmp_path / "lib"
    r = _cli("library", "add", "sample:soybean_ando_1", "--species", "soybean", "--method", "lin",
             "--accuracy", "5%", "--library", lib)
    assert r.returncode == 0, r.stderr
    r = _cli("library", "list", "--library", lib, "--json")
    rows = json.loads(r.stdout)
    assert [x["name"] for x in rows] == ["soybean_ando_1"]
    r = _cli("library", "show", "soybean", "-o", tmp_path / "mean.png")
    assert r.returncode == 0, r.stderr
    _png_ok(tmp_path / "mean.png")
    r = _cli("guide", "soybean", "-n", 20, "--length", 60, "-o", tmp_path / "g.csv",
             "--figure", tmp_path / "g.png")
    assert r.returncode == 0, r.stderr
    lines = (tmp_path / "g.csv").read_text().splitlines()
    assert len(lines) == 21 and "x_mm" in lines[0]
    _png_ok(tmp_path / "g.png")


def test_model_that_places_its_plants_gets_a_plant_id_each():
    from leafsurf.lsystem import parse_lstring
    from leafsurf.canopy.plants import plant_groups

    g = plant_groups(parse_lstring("F[@M(1,0,0)FLeaf(1,0)][+F]Leaf(2,0)[@M(2,0,0)[F]Leaf(3,0)]",
                                   names={"Leaf"}))
    # the two placed plants are 0 and 1; what no branch places is one more plant, 2
    assert g.tolist() == [2, 0, 0, 0, 0, 0, 2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 1, 1]
    assert plant_groups(parse_lstring("F[+F]Leaf(1,0)", names={"Leaf"})).tolist() == [0] * 6
    c = build_canopy(EXAMPLES / "soybean_rows.py", plants=1, age=4)
    assert np.bincount(c.plant_id).tolist() == [4] * 6
    # each plant's leaves sit around its own base (150 mm apart, rows 450 mm apart)
    tris, lab = c.world_triangles()
    centres = np.array([tris[lab.plant_id == p].reshape(-1, 3)[:, :2].mean(axis=0)
                        for p in range(6)])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    assert d[~np.eye(6, dtype=bool)].min() > 100


def test_maize_is_distichous_with_leaves_by_rank():
    """maize.py: successive leaves turned by 180 degrees about the stem, blade lengths and
    insertion angles set by rank (rank 1 the lowest), every blade arching more with age."""
    assert load_model(EXAMPLES / "maize.py").aspect == load_model(EXAMPLES / "maize.lpy").aspect
    it = grow(EXAMPLES / "maize.py", 8)
    assert len(it.leaves) == 8
    heads = np.array([lf.heading for lf in it.leaves])
    side = heads[:, :2] / np.linalg.norm(heads[:, :2], axis=1, keepdims=True)
    # alternate sides: each leaf's horizontal heading opposite to the one below
    np.testing.assert_allclose(np.einsum("ij,ij->i", side[1:], side[:-1]), -1.0, atol=1e-9)
    length = [lf.params["length"] for lf in it.leaves]
    assert length == sorted(length) and length[0] < 0.6 * length[-1]
    elevation = np.degrees(np.arcsin(heads[:, 2]))
    assert np.all(np.diff(elevation) > 0)              # upper leaves more erect
    bend = [lf.params["bend"] for lf in it.leaves]
    assert bend == sorted(bend, reverse=True)          # the oldest arches most

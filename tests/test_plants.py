"""Plant models and canopies: the .lpy reader against real L-Py runs, the examples' two forms
describe the same plant, canopies of leafsurf leaves, and the CLI commands around them."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common import SHARED_DIR
from common import refused_in_one_line as _clean_error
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


def test_build_canopy_takes_a_library_directory_and_checks_its_counts():
    from leafsurf.library.store import bundled_library_path

    c = build_canopy(EXAMPLES / "soybean_shoot.py", plants=1, age=3,
                     library=str(bundled_library_path()))
    assert len(c) == 3 and set(c.species) == {"soybean"}
    for kw, match in ((dict(plants=2.5), "plants: expected an integer >= 1, got 2.5"),
                      (dict(plants=0), "plants: expected an integer >= 1, got 0"),
                      (dict(plants=2, rows=1.5), "rows: expected an integer >= 1")):
        with pytest.raises(ValueError, match=match):
            build_canopy(EXAMPLES / "soybean_shoot.py", age=3, **kw)
    with pytest.raises(TypeError, match="library: expected a Library or a library's dir"):
        build_canopy(EXAMPLES / "soybean_shoot.py", plants=1, age=3, library=5)
    with pytest.raises(ValueError, match="age: expected an integer >= 0, got 2.5"):
        grow(EXAMPLES / "soybean_shoot.py", 2.5)
    from leafsurf.canopy.scene import layout

    for bad in (float("nan"), float("inf"), 0.0):
        with pytest.raises(ValueError, match="spacing: expected a positive finite number"):
            layout(4, spacing=bad)


def test_lpy_model_code_runs_once_per_derivation(tmp_path, capsys):
    """Reading a .lpy model for its names is its first derivation's reading: a model that
    prints prints once for a canopy at its own age; a later or other-age derivation reads
    the model afresh (the same L-string as the first)."""
    path = tmp_path / "shoot.lpy"
    path.write_text('print("model code ran")\n' + (EXAMPLES / "soybean_shoot.lpy").read_text())
    model = load_model(path)
    first = format_lstring(model.lsystem(model.age()).derive())
    assert capsys.readouterr().out.count("model code ran") == 1
    assert format_lstring(model.lsystem(model.age()).derive()) == first
    model.lsystem(3).derive()
    assert capsys.readouterr().out.count("model code ran") == 2
    build_canopy(load_model(path), plants=1)
    assert capsys.readouterr().out.count("model code ran") == 1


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


@pytest.mark.parametrize("leaf, words", [
    ('("size", "bend")', ["LEAF: the Leaf module's parameters ('size', 'bend') do not name "
                          "'length'"]),
    ('"length"', ["LEAF: expected a tuple of the names of the Leaf module's parameters",
                  "got 'length'"]),
    ('("length", 3)', ["LEAF: expected a tuple", "got ('length', 3)"]),
    ('("length", "length")', ["LEAF: a parameter is named twice"]),
])
def test_py_model_leaf_names_checked_when_it_loads(tmp_path, capsys, leaf, words):
    """A LEAF without 'length' gave every leaf a length of 1 unit, silently, and
    LEAF = "length" was read as its letters; both are refused when the model loads, naming
    the file and the line of LEAF, and nothing is written."""
    from leafsurf.lsystem.errors import ModelFileError

    model = tmp_path / "m.py"
    model.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n"
                     f"LEAF = {leaf}\n\ndef lsystem(age=1):\n"
                     "    return LSystem('F(10) Leaf(30, 10)', names={'Leaf'})\n")
    with pytest.raises(ModelFileError) as info:
        load_model(model)
    assert info.value.path == str(model) and info.value.line == 3
    assert str(info.value).startswith(f"{model}, line 3: LEAF: ")
    assert all(w in str(info.value) for w in words), str(info.value)
    _clean_error(capsys, ["canopy", model, "-o", tmp_path / "c.usdc"], "m.py, line 3: LEAF",
                 *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.py"]
    model.write_text(model.read_text().replace(f"LEAF = {leaf}", 'LEAF = ["length", "x"]'))
    assert load_model(model).leaf_params == ("length", "x")


def test_py_rule_that_does_not_fit_its_module_names_the_rule(tmp_path, capsys):
    """A rule for A(n) meeting A (no parameter) was a raw TypeError without a line; it is the
    model's error at the line of the rule's function, naming the module. A TypeError inside
    a rule's body is still reported at its own line."""
    from leafsurf.lsystem import ModelRunError

    model = tmp_path / "arity.py"
    model.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n\n"
                     "def lsystem(age=2):\n"
                     "    ls = LSystem('A F', derivation_length=age, names={'A', 'Leaf'})\n\n"
                     "    @ls.production('A')\n    def apex(n):\n"
                     "        return [('F', 1), ('A', n + 1)]\n\n    return ls\n")
    with pytest.raises(ModelRunError) as info:
        grow(model)
    err = info.value
    assert err.path == str(model) and err.line in (8, 9), str(err)
    assert "the production rule for A, apex(n), does not take the module A, which has no " \
        "parameter" in str(err)
    _clean_error(capsys, ["lsystem", "derive", model], f"arity.py, line {err.line}",
                 "apex(n)", "module A")
    model.write_text(model.read_text().replace("'A F'", "'A(0) F'").replace(
        "('A', n + 1)", "('A', n + 'x')"))
    with pytest.raises(ModelRunError, match=r"arity\.py, line 10: .*TypeError"):
        grow(model)


def test_unknown_species_names_the_model_and_its_species_line(tmp_path, capsys):
    """A species the library does not have was refused without the model or its line; the
    message names both (models.md), for .lpy and .py models, before anything is grown."""
    from leafsurf.lsystem.errors import ModelFileError

    lpy = tmp_path / "oak.lpy"
    lpy.write_text("module Leaf\nSPECIES = 'oak'\nAxiom: F Leaf(10, 0)\n"
                   "derivation length: 0\nendlsystem\n")
    py = tmp_path / "oak.py"
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES, UNITS = 'oak', 'mm'\n\n"
                  "def lsystem(age=1):\n    return LSystem('F Leaf(10, 0)')\n")
    for model in (lpy, py):
        with pytest.raises(ModelFileError) as info:
            build_canopy(model)
        assert info.value.path == str(model) and info.value.line == 2
        assert str(info.value).startswith(f"{model}, line 2: SPECIES: no species 'oak' in the "
                                          "library ")
        assert "(known: 'maize', 'soybean', 'sugar beet')" in str(info.value)
        _clean_error(capsys, ["canopy", model, "-o", tmp_path / "c.usdc"],
                     f"{model.name}, line 2: SPECIES: no species 'oak'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["oak.lpy", "oak.py"]


def test_surface_leaves_are_placed_like_leaf_modules(tmp_path, capsys):
    """~('soy', l) after register_surface(context(), 'soy', 'soybean', bend=30) was dropped
    by grow and canopy ('the L-string has no Leaf modules'); it is a leaf of the model's
    species, l long (the scale times the registered length), bent by the registered bend,
    at the frame Leaf(l, 30) gets. What a canopy cannot place is refused naming the model,
    the module and its line."""
    from leafsurf.lsystem.errors import ModelFileError

    head = ("extern(AGE=3)\nSPECIES = 'soybean'\n"
            "from leafsurf.lsystem.lpy import register_surface\n"
            "register_surface(context(), 'soy', 'soybean', bend=30, length=2)\n"
            "module A, Leaf\nAxiom: A\nderivation length: AGE\nproduction:\n")
    surf = tmp_path / "surf.lpy"
    surf.write_text(head + "A --> F(10) [ &(50) ~('soy', 15) ] /(137.5) A\nendlsystem\n")
    leaf = tmp_path / "leaf.lpy"
    leaf.write_text(head + "A --> F(10) [ &(50) Leaf(30, 30) ] /(137.5) A\nendlsystem\n")
    got, want = grow(surf).leaves, grow(leaf).leaves
    assert len(got) == 3 and [p.params for p in got] == [{"length": 30.0, "bend": 30}] * 3
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.matrix, b.matrix)
    a, b = build_canopy(surf, plants=2, seed=1), build_canopy(leaf, plants=2, seed=1)
    np.testing.assert_allclose(a.matrix, b.matrix)
    assert a.prototype_names == b.prototype_names
    cases = [("~('other', 15)", 9, "no surface 'other' is registered (registered: 'soy')"),
             ("~('soy', -1)", 9, "the scale must be a finite number > 0, got -1"),
             ("~l", None, "no surface 'l' is registered")]     # cpfg's one-letter form
    for succ, line, message in cases:
        surf.write_text(head + f"A --> F(10) [ &(50) {succ} ] A\nendlsystem\n")
        with pytest.raises(ModelFileError) as info:
            grow(surf)
        assert info.value.line == line and "module 3 (~" in str(info.value), str(info.value)
        assert message in str(info.value)
    surf.write_text(head.replace("bend=30", "twist=20") + "A --> F ~('soy', 1) A\nendlsystem\n")
    with pytest.raises(ModelFileError, match=r"registered with twist=\.\.\.: a canopy places "
                       r"~ leaves with their length and bend only"):
        grow(surf)
    surf.write_text(head.replace("'soy', 'soybean'", "'soy', 'maize'")
                    + "A --> F ~('soy', 1) A\nendlsystem\n")
    _clean_error(capsys, ["canopy", surf, "-o", tmp_path / "c.usdc"], "surf.lpy, line 9",
                 "the surface 'soy' is 'maize', not the model's SPECIES 'soybean'")
    assert not list(tmp_path.glob("*.usdc"))
    py = tmp_path / "surf.py"                  # no context() to register in: Leaf is the way
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n"
                  "def lsystem(age=1):\n    ls = LSystem([('A', 0)], derivation_length=age)\n"
                  "    ls.production('A')(lambda n: [('F', 9), ('~', 'soy', 2.0), ('A', n)])\n"
                  "    return ls\n")
    _clean_error(capsys, ["canopy", py, "-o", tmp_path / "c.usdc"], "surf.py, line 5: module",
                 "a .py model draws its leaves as Leaf(length, bend) modules; surfaces (~) "
                 "are registered and drawn in .lpy models")


def test_surfaces_of_an_lpy_run_are_the_ones_its_code_registers(tmp_path):
    """Where L-Py is installed, grow derives an ``.lpy`` model with L-Py and reads the
    registered surfaces from leafsurf's own run of the model's code
    (``_LpyDerivation.surfaces``, no L-Py in it): those of ``register_surface`` at the given
    age, and none for a model leafsurf's reader refuses (L-Py then derives it alone)."""
    from leafsurf.canopy.plants import _LpyDerivation

    model = tmp_path / "surf.lpy"
    model.write_text("extern(AGE=3)\nfrom leafsurf.lsystem.lpy import register_surface\n"
                     "if AGE > 2:\n    register_surface(context(), 'soy', 'soybean', bend=30)\n"
                     "module A\nAxiom: A\nderivation length: AGE\nproduction:\n"
                     "A --> F A\nendlsystem\n")
    run = _LpyDerivation(str(model), 3)
    template, options = run.surfaces["soy"]
    assert list(run.surfaces) == ["soy"] and options["bend"] == 30
    assert template == "soybean"                 # the species, resolved when placed
    assert _LpyDerivation(str(model), 1).surfaces == {}
    refused = tmp_path / "refused.lpy"
    refused.write_text("import openalea.plantgl.all as pgl\n"
                       "pgl.Polyline2D(pgl.Point2Array([(0, 0), (1, 0)])).getPointAt(5)\n"
                       "Axiom: F\nderivation length: 1\nproduction:\nendlsystem\n")
    assert _LpyDerivation(str(refused), 1).surfaces == {}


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
    assert row.split(",")[4] == "soybean"          # the placed leaf's species, from its stage
    assert "1 leaf intercepts" in r.stdout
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


def test_cli_errors_write_nothing(tmp_path, capsys):
    def check(*argv_and_words):
        *argv, words = argv_and_words
        _clean_error(capsys, argv, *words)

    check("place", "no such species", "--length", 1, "-o", tmp_path / "x.usda",
          ["'no such species'", "known: 'maize', 'soybean', 'sugar beet'"])
    check("place", "soybean", "--template", "nope", "--length", 1, "-o", tmp_path / "x.usda",
          ["'nope'", "soybean_ando_1"])
    check("guide", "wheat", "-n", 10, "-o", tmp_path / "g.csv", ["'wheat'"])
    # (guide --length -1 is a usage error, as place's: test_guide.py)
    check("library", "show", "wheat", "-o", tmp_path / "m.png", ["'wheat'"])
    # reading commands do not create a library where there is none
    check("library", "list", "--library", tmp_path / "nolib", ["nolib", "no such leaf library"])
    check("canopy", tmp_path / "missing.lpy", "-o", tmp_path / "c.usdc", ["missing.lpy"])
    check("canopy", EXAMPLES / "soybean_shoot.py", "--age", 0, "-o", tmp_path / "c.usdc",
          ["soybean_shoot.py at age 0", "no Leaf modules"])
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
    # L-Py's second names are the same modules (SB is '[', MoveTo '@M')
    alias = parse_lstring("SB MoveTo(1,0,0) F EB SB MoveTo(2,0,0) F EB", names={"Leaf"})
    assert plant_groups(alias).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    from leafsurf.canopy.plants import plant_bases
    assert plant_bases(alias, plant_groups(alias)).tolist() == [[1, 0, 0], [2, 0, 0]]
    c = build_canopy(EXAMPLES / "soybean_rows.py", plants=1, age=4)
    assert np.bincount(c.plant_id).tolist() == [4] * 6
    # each plant's leaves sit around its own base (150 mm apart, rows 450 mm apart)
    tris, lab = c.world_triangles()
    centres = np.array([tris[lab.plant_id == p].reshape(-1, 3)[:, :2].mean(axis=0)
                        for p in range(6)])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    assert d[~np.eye(6, dtype=bool)].min() > 100


def test_py_model_with_lpy_aliases_places_its_plants_like_the_canonical_one(tmp_path, capsys):
    """soybean_rows.py written with L-Py's alternative names (SB/EB for [ ], MoveTo for @M)
    collapsed to one plant and turned the model's rows; it gives the same canopy as the
    canonical spelling, and derives the string L-Py prints."""
    from leafsurf.cli import main

    text = (EXAMPLES / "soybean_rows.py").read_text()
    want = '["[", ("@M", x, y, 0), ("/", turn), ("_", 2), ("A", 0), "]"]'
    assert want in text
    alias = tmp_path / "rows_alias.py"
    alias.write_text(text.replace(want, '["SB", ("MoveTo", x, y, 0), ("RollL", turn), '
                                        '("IncWidth", 2), ("A", 0), "EB"]'))
    ref = build_canopy(EXAMPLES / "soybean_rows.py", plants=1, age=3)
    got = build_canopy(alias, plants=1, age=3)
    assert sorted(set(got.plant_id.tolist())) == list(range(6))
    np.testing.assert_array_equal(got.plant_id, ref.plant_id)
    np.testing.assert_allclose(got.matrix, ref.matrix, atol=1e-12)
    assert main(["lsystem", "derive", str(alias), "--age", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("[@M(0,0,0)/(12)_(2)F(18)") and "MoveTo" not in out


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
    # every blade arches 12 degrees more each step, up to 100 degrees for blades of 400 mm
    # and longer, less for the short lowest ones (which stay above the soil)
    bend = [lf.params["bend"] for lf in it.leaves]
    cap = [100 * min(1.0, n / 400) for n in length]
    assert bend == pytest.approx([min(25 + 12 * (7 - k), c) for k, c in enumerate(cap)])
    older = [lf.params["bend"] for lf in grow(EXAMPLES / "maize.py", 9).leaves[:8]]
    assert all(b1 >= b0 for b0, b1 in zip(bend, older)) and older != bend


# ----------------------------------------------------------------------------- user testing

_INTERP_PY = '''from leafsurf.lsystem import LSystem
SPECIES = "soybean"
UNITS = "mm"


def lsystem(age=3):
    ls = LSystem([("A", 0)], derivation_length=age, names={"A", "I", "Leaf"})

    @ls.production("A")
    def a(n):
        return [("I", 20), "[", ("&", 60), ("Leaf", 30.0, 0), "]", ("/", 180), ("A", n + 1)]

    @ls.interpretation("I")
    def i(l):
        return [("F", l)]
    return ls
'''
_INTERP_LPY = """extern(AGE=3)
SPECIES = 'soybean'
module A, I, Leaf
Axiom: A(0)
derivation length: AGE
production:
A(n) --> I(20) [ &(60) Leaf(30.0, 0) ] /(180) A(n+1)
interpretation:
I(l) --> F(l)
endlsystem
"""


def test_py_and_lpy_models_apply_their_interpretation_rules_alike(tmp_path):
    """The interpretation rules of a .py model are drawn as an .lpy's are (they were ignored:
    every leaf at the origin): the two forms of one model give the same leaf frames, in
    grow() and in the canopy."""
    py, lpy = tmp_path / "interp.py", tmp_path / "interp.lpy"
    py.write_text(_INTERP_PY)
    lpy.write_text(_INTERP_LPY)
    a, b = grow(py), grow(lpy)                          # both at their own default age, 3
    assert [lf.position[2] for lf in a.leaves] == pytest.approx([20, 40, 60])
    for x, y in zip(a.leaves, b.leaves):
        for key in ("position", "heading", "left", "up"):
            np.testing.assert_allclose(getattr(x, key), getattr(y, key), atol=1e-12)
        assert x.index == y.index and x.params == y.params
    ca, cb = build_canopy(py, plants=2), build_canopy(lpy, plants=2)
    np.testing.assert_allclose(ca.matrix, cb.matrix, atol=1e-9)


def test_lpy_settings_are_the_models_evaluated_names(tmp_path):
    """SPECIES, UNITS and ASPECT of an .lpy are what its code makes them (an extern, a tuple
    assignment, an expression); a missing SPECIES or a bad value is refused with the file
    (and the line where it is set), as for .py models."""
    from leafsurf.lsystem import ModelFileError

    body = "module Leaf\nAxiom: F(10) Leaf(50, 0)\nderivation length: AGE\nproduction:\n"
    cases = {"extern(AGE=1, SPECIES='maize', UNITS='cm')\n": ("maize", "cm", None, 1),
             "AGE = 0\nSPECIES, UNITS = 'maize', 'cm'\nASPECT = 0.05 * 2\n":
                 ("maize", "cm", 0.1, 0)}       # no AGE extern: its derivation length
    for k, (head, (species, units, aspect, age)) in enumerate(cases.items()):
        path = tmp_path / f"m{k}.lpy"
        path.write_text(head + body)
        model = load_model(path)
        assert (model.species, model.units, model.aspect) == (species, units, aspect)
        assert model.age() == age and model.path == str(path)
    bad = tmp_path / "bad.lpy"
    for head, words in (("", ["bad.lpy: no SPECIES"]),
                        ("SPECIES = 3\n", ["bad.lpy, line 1: SPECIES", "got 3"]),
                        ("SPECIES = 'soybean'\n\nUNITS = 'parsec'\n",
                         ["bad.lpy, line 3: UNITS", "'parsec'"]),
                        ("SPECIES = 'soybean'\nASPECT = 7\n", ["bad.lpy, line 2: ASPECT"])):
        bad.write_text(head + body.replace("AGE", "1"))
        with pytest.raises(ModelFileError) as info:
            load_model(bad)
        assert all(w in str(info.value) for w in words), str(info.value)


_BAD_LEAVES = [
    ("-50, 0", "length must be a finite number > 0, got -50"),
    ("0, 0", "length must be a finite number > 0, got 0"),
    ("float('nan'), 0", "length must be a finite number > 0, got nan"),
    ("'long', 0", "length must be a finite number > 0, got 'long'"),
    ("5, float('inf')", "bend must be a finite number of degrees, at most 360 either way, "
                        "got inf"),
    ("20, 400", "bend must be a finite number of degrees, at most 360 either way, got 400"),
    ("5", "Leaf takes 2 parameters (length, bend), got 1"),
    ("1e9, 0", "length 1e+09 mm is over the limit of 30000 mm (30 m); raise it with "
               "LEAFSURF_LIMIT_LEAF_LENGTH"),
]


@pytest.mark.parametrize("args, message", _BAD_LEAVES, ids=[a for a, _ in _BAD_LEAVES])
def test_bad_leaf_parameters_name_the_model_and_the_leaf(tmp_path, capsys, args, message):
    model = tmp_path / "lv.lpy"
    model.write_text("SPECIES = 'soybean'\nmodule Leaf\nAxiom: F(10) Leaf(20, 0) F(5) "
                     f"Leaf({args})\nderivation length: 0\nproduction:\nendlsystem\n")
    with pytest.raises(LSystemError) as info:
        grow(model)
    assert str(info.value).startswith(f"{model}: leaf 2 (module 3, Leaf(")
    assert message in str(info.value)
    _clean_error(capsys, ["canopy", model, "-o", tmp_path / "c.usdc"], "leaf 2 (module 3",
                 message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lv.lpy"]


def test_leaf_length_limit_from_the_environment(tmp_path, monkeypatch):
    model = tmp_path / "long.py"
    model.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n"
                     "UNITS = 'cm'\n\ndef lsystem(age):\n"
                     "    return LSystem('F(10) Leaf(300, 0)')\n")
    assert len(grow(model, 1).leaves) == 1                 # 3 m: within the default 30 m
    monkeypatch.setenv("LEAFSURF_LIMIT_LEAF_LENGTH", "2")
    with pytest.raises(LSystemError, match=r"long\.py: leaf 1 .*length 300 cm is over the "
                       r"limit of 200 cm \(2 m\)"):
        grow(model, 1)


def test_leaves_below_the_ground_warn(tmp_path, capsys):
    """A leaf reaching below z = 0 is a warning from the API and one line on stderr from the
    command (the canopy is still written)."""
    from leafsurf.canopy.plants import BelowGroundWarning, below_ground
    from leafsurf.cli import main

    model = tmp_path / "down.lpy"
    model.write_text("SPECIES = 'soybean'\nmodule Leaf\nAxiom: F(5) [ &(170) Leaf(40, 0) ] "
                     "F(50) [ &(30) Leaf(40, 0) ]\nderivation length: 0\nproduction:\n"
                     "endlsystem\n")
    with pytest.warns(BelowGroundWarning, match=r"down\.lpy at age 0: 2 of 4 leaves reach "
                      r"below the ground \(z = 0\), down to z = -3\d\.\d mm"):
        canopy = build_canopy(model, plants=2)
    n, z = below_ground(canopy)
    assert n == 2 and -40 < z < -30
    assert main(["canopy", str(model), "-o", str(tmp_path / "c.usdc")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("leafsurf: warning: ") and err.count("\n") == 1, err
    assert "1 of 2 leaves reach below the ground" in err
    assert (tmp_path / "c.usdc").exists()


def test_turtle_warnings_name_the_model_in_one_line_each(tmp_path, capsys):
    """The turtle's warnings (an invalid width, colour) were raw Python warnings pointing at
    leafsurf's turtle.py; they name the model, the line and the module, once per kind, and
    the command prints each as one 'leafsurf: warning:' line."""
    from leafsurf.cli import main
    from leafsurf.lsystem import TurtleWarning

    model = tmp_path / "warn.lpy"
    model.write_text("SPECIES = 'soybean'\nmodule Leaf, A\nAxiom: A\nderivation length: 1\n"
                     "production:\nA --> _(-3) ;(100) ;(200) F Leaf(20, 0)\nendlsystem\n")
    with pytest.warns(TurtleWarning) as record:
        grow(model)
    messages = [str(w.message) for w in record if issubclass(w.category, TurtleWarning)]
    assert messages == [
        f"{model}, line 6: module 0 (_(-3)): invalid width -3.0 (must be positive); width "
        "stays 0.1",
        f"{model}, line 6: module 1 (;(100)): invalid colour 100 (maximum is 6); colour stays "
        "1 (and 1 more module like it)"]
    assert main(["canopy", str(model), "-o", str(tmp_path / "c.usdc")]) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == [f"leafsurf: warning: {m}" for m in messages], err
    assert "turtle.py" not in err and (tmp_path / "c.usdc").exists()


@pytest.mark.parametrize("name", MODELS)
def test_bundled_models_stay_above_the_ground(name):
    """At their documented ages (their own default ages; the README's maize canopy) no leaf
    of the bundled examples reaches below the ground."""
    from leafsurf.canopy.plants import below_ground

    for suffix in (".lpy", ".py"):
        canopy = build_canopy(EXAMPLES / f"{name}{suffix}", plants=2, rows=1)
        assert below_ground(canopy) == (0, 0.0), (name, suffix)
    if name == "maize":
        canopy = build_canopy(EXAMPLES / "maize.lpy", plants=6, rows=2, spacing=0.5,
                              row_spacing=0.75, age=10)
        assert len(canopy) == 60 and below_ground(canopy) == (0, 0.0)


def test_canopy_age_defaults_to_the_models_own(tmp_path, capsys):
    """Without --age a canopy grows to the model's extern(AGE=...) default (lsystem(age=...)
    for .py models, else 10), and the messages say the age used."""
    from leafsurf.cli import main

    lpy = tmp_path / "young.lpy"
    lpy.write_text("extern(AGE=2)\nSPECIES = 'soybean'\nmodule A, Leaf\nAxiom: A\n"
                   "derivation length: AGE\nproduction:\nA --> F(10) [ &(40) Leaf(20, 0) ] "
                   "/(137.5) A\nendlsystem\n")
    assert len(build_canopy(lpy)) == 2
    assert main(["canopy", str(lpy), "-o", str(tmp_path / "c.usdc")]) == 0
    assert capsys.readouterr().out.startswith("young at age 2: 1 copy of the model, 2 leaves")
    py = tmp_path / "young.py"
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                  "def lsystem(age=3):\n    return LSystem('A', derivation_length=age, "
                  "productions={'A': lambda: 'F(10)[&(40)Leaf(20,0)]/(137.5)A'})\n")
    assert len(grow(py).leaves) == 3
    py.write_text(py.read_text().replace("age=3", "age"))
    assert load_model(py).age() == 10 and len(grow(py).leaves) == 10
    _clean_error(capsys, ["canopy", lpy, "--age", 0, "-o", tmp_path / "d.usdc"],
                 "young.lpy at age 0: the L-string has no Leaf modules")


def test_turtle_refusal_names_the_model_its_line_and_spelling(tmp_path, capsys):
    """A turtle module leafsurf does not draw is refused naming the model file, the line that
    writes it and the name the model uses (Elasticity, not L-Py's canonical @Ts)."""
    from leafsurf.lsystem import ModelTurtleError

    model = tmp_path / "trop.lpy"
    model.write_text("extern(AGE=3)\nSPECIES='soybean'\nmodule A, Leaf\n"
                     "Axiom: @Tp(0,0,-1) Elasticity(0.2) A\nderivation length: AGE\n"
                     "production:\nA --> F(10) [ &(45) Leaf(20, 0) ] /(137.5) A\nendlsystem\n")
    with pytest.raises(ModelTurtleError) as info:
        grow(model)
    assert info.value.path == str(model) and info.value.line == 4
    assert str(info.value).startswith(f"{model}, line 4: the turtle module Elasticity(0.2): "
                                      "tropism is not implemented")
    _clean_error(capsys, ["canopy", model, "-o", tmp_path / "c.usdc"], "line 4",
                 "Elasticity(0.2)")


def test_dollar_is_refused_naming_the_model(tmp_path, capsys):
    """'$' was drawn as nothing (a leaf then sat at the wrong frame, silently): L-Py 3 has no
    turtle '$' (its GetModule is a pattern-matching module; the roll to vertical is @v), so a
    .py model's '$' and an .lpy's are refused with the model and the line."""
    from leafsurf.lsystem import ModelTurtleError

    py = tmp_path / "dollar.py"
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                  "def lsystem(age=0):\n"
                  "    return LSystem([('F', 10), ('&', 30), ('$',), ('Leaf', 20, 0)])\n")
    with pytest.raises(ModelTurtleError) as info:
        grow(py)
    assert info.value.path == str(py) and info.value.line == 5
    assert "roll to vertical is @v" in str(info.value)
    lpy = tmp_path / "dollar.lpy"
    lpy.write_text("SPECIES = 'soybean'\nmodule Leaf\nAxiom: F(10) &(30) $ Leaf(20, 0)\n"
                   "derivation length: 0\nendlsystem\n")
    _clean_error(capsys, ["canopy", lpy, "-o", tmp_path / "c.usdc"], "dollar.lpy, line 3",
                 "GetModule '$'", "@v (RollToVert)")
    # @v is L-Py's roll to vertical: Left horizontal after it
    lpy.write_text(lpy.read_text().replace("$", "@v"))
    assert abs(grow(lpy).leaves[0].left[2]) < 1e-12


_BAD_TURTLE = [
    ("F('a') Leaf(20, 0)", "module 0 (F('a')): parameter 1 must be a number, got 'a'"),
    ("@R(0, 0, 0) Leaf(20, 0)", "module 0 (@R(0,0,0)): heading vector is null"),
    ("+(float('inf')) F Leaf(20, 0)", "module 0 (+(inf)): parameter 1 must be a finite "
                                      "number, got inf"),
    ("F(1e308) F(1e308) Leaf(20, 0)", "module 1 (F(1e+308)): the turtle's position [ 0.  0. "
                                      "inf] is not finite"),
]


@pytest.mark.parametrize("succ, message", _BAD_TURTLE, ids=[m for m, _ in _BAD_TURTLE])
def test_turtle_errors_name_the_model_the_module_and_its_line(tmp_path, capsys, succ,
                                                             message):
    """What the turtle cannot draw (a parameter that is not a finite number, a null @R, a
    position past the floating-point range) was a bare message ('F: parameter 1 must be a
    number', 'placement.matrix: 9 non-finite value(s)') naming neither the model nor the
    line; it is MODEL, line L: module N (NAME): why, for .lpy and .py models alike."""
    from leafsurf.lsystem.errors import ModelFileError

    lpy = tmp_path / "bad.lpy"
    lpy.write_text("SPECIES = 'soybean'\nmodule Leaf, A\nAxiom: A\nderivation length: 1\n"
                   f"production:\nA --> {succ}\nendlsystem\n")
    with pytest.raises(ModelFileError) as info:
        grow(lpy)
    assert info.value.path == str(lpy) and info.value.line == 6
    assert str(info.value).startswith(f"{lpy}, line 6: {message}"), str(info.value)
    _clean_error(capsys, ["canopy", lpy, "-o", tmp_path / "c.usdc"], "bad.lpy, line 6",
                 message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.lpy"]
    py = tmp_path / "bad.py"
    axiom = succ.replace("float('inf')", "1e999")        # inf as a literal of an L-string
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                  f"def lsystem(age=1):\n    return LSystem({axiom!r}, names={{'Leaf'}})\n")
    with pytest.raises(ModelFileError, match=r"bad\.py(, line 5)?: module \d \(") as info:
        grow(py)
    assert message.split(": ", 1)[1] in str(info.value)


def test_copies_of_a_multi_plant_model_keep_its_rows():
    """Each copy of soybean_rows (six plants in two rows along x) keeps the rows along x:
    its plants turn about their own bases, not the copy about its first plant."""
    canopy = build_canopy(EXAMPLES / "soybean_rows.lpy", plants=2, age=3, spacing=2)
    bases = np.array([canopy.matrix[canopy.plant_id == p][:, :2, 3].mean(axis=0)
                      for p in range(12)])
    for copy in range(2):
        rows = bases[6 * copy:6 * copy + 6].reshape(2, 3, 2)
        np.testing.assert_allclose(rows[..., 1], rows[:, :1, 1].repeat(3, axis=1), atol=1e-9)
        np.testing.assert_allclose(np.diff(rows[..., 0], axis=1), 150.0, atol=1e-9)
        np.testing.assert_allclose(rows[1, 0] - rows[0, 0], [0.0, 450.0], atol=1e-9)


def test_more_rows_than_plants_is_refused(tmp_path, capsys):
    with pytest.raises(LSystemError.__mro__[1], match=r"rows=5: more rows than plants "
                       r"\(plants=3\)"):
        build_canopy(EXAMPLES / "soybean_shoot.py", plants=3, rows=5)
    _clean_error(capsys, ["canopy", EXAMPLES / "soybean_shoot.py", "--plants", 3, "--rows", 5,
                          "-o", tmp_path / "c.usdc"], "--rows 5: more rows than plants",
                 "--plants 3")
    assert not list(tmp_path.iterdir())


def test_rows_are_as_many_as_asked_and_share_the_plants_evenly():
    """(``rows=3`` for 4 plants gave 2 rows, 6 for 7 gave 4, 4 for 5 gave 3, silently:
    each row took ceil(plants / rows) plants and the last rows stayed empty)"""
    from leafsurf.canopy.scene import layout

    for n, rows, counts in ((4, 3, [2, 1, 1]), (7, 6, [2, 1, 1, 1, 1, 1]),
                            (5, 4, [2, 1, 1, 1]), (10, None, [3, 3, 2, 2]),
                            (10, 2, [5, 5]), (9, None, [3, 3, 3])):
        pos, _ = layout(n, rows=rows, spacing=2.0, row_spacing=3.0, rotate=False)
        ys, per = np.unique(pos[:, 1], return_counts=True)
        assert per.tolist() == counts, (n, rows)
        np.testing.assert_allclose(np.diff(ys), 3.0)
        np.testing.assert_allclose(ys.mean(), 0.0, atol=1e-12)      # centred
        # every row starts at the grid's first station, 2 apart along it
        first = [pos[pos[:, 1] == y, 0].min() for y in ys]
        np.testing.assert_allclose(first, first[0])
        for y in ys:
            np.testing.assert_allclose(np.diff(pos[pos[:, 1] == y, 0]), 2.0)
    with pytest.raises(ValueError, match=r"rows: expected 1 to 3 \(the number of plants\)"):
        layout(3, rows=4)


def test_a_stand_too_large_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    """(``--spacing 1e300`` wrote a USD of inf positions with exit 0; ``spacing=-1``
    was named as -1000.0, after the conversion to millimetres)"""
    from leafsurf import LimitError, OptionError

    with pytest.raises(OptionError, match=r"spacing=-1: expected a positive finite number, "
                       r"got -1$"):
        build_canopy(EXAMPLES / "soybean_shoot.py", plants=4, spacing=-1)
    with pytest.raises(LimitError, match=r"row_spacing=20000 x 1 gaps between rows = 20000 m: "
                       r".* LEAFSURF_LIMIT_STAND_SIZE=20000"):
        build_canopy(EXAMPLES / "soybean_shoot.py", plants=4, row_spacing=2e4)
    _clean_error(capsys, ["canopy", EXAMPLES / "soybean_shoot.py", "--plants", 2,
                          "--spacing", "1e300", "-o", tmp_path / "c.usdc"],
                 "--spacing 1e+300 x 1 gaps between rows = 1e+300 m",
                 "LEAFSURF_LIMIT_STAND_SIZE")
    assert not list(tmp_path.iterdir())
    monkeypatch.setenv("LEAFSURF_LIMIT_STAND_SIZE", "30000")
    canopy = build_canopy(EXAMPLES / "soybean_shoot.py", plants=4, row_spacing=2e4, age=3)
    assert np.ptp(canopy.matrix[:, 1, 3]) == pytest.approx(2e7, rel=1e-3)  # mm

def test_maize_stops_at_its_tassel():
    """maize makes 20 leaves, then its apex is the tassel: an old plant keeps 20 leaves of
    positive lengths (its quadratic length by rank went below zero after rank 21)."""
    for suffix in (".lpy", ".py"):
        it = grow(EXAMPLES / f"maize{suffix}", 40)
        assert len(it.leaves) == 20 and min(lf.params["length"] for lf in it.leaves) == 120


def test_py_model_over_a_limit_names_its_line(tmp_path):
    """LSystem(max_depth=10**6) in a .py model is over the max_depth limit (the .lpy
    'maximum depth:' one): refused as a LimitError at the model's line (it named no file)."""
    from leafsurf import LimitError
    from leafsurf.canopy.plants import load_model

    src = (ROOT / "lsystem_examples" / "soybean_shoot.py").read_text()
    assert 'names={"A", "Leaf"})' in src
    model = tmp_path / "deep.py"
    model.write_text(src.replace('names={"A", "Leaf"})', 'names={"A", "Leaf"}, max_depth=10**6)'))
    line = next(i for i, text in enumerate(src.splitlines(), 1) if "LSystem(" in text)
    with pytest.raises(LimitError, match=rf"^{re.escape(str(model))}, line {line}: "
                       r"lsystem\(3\): max_depth 1,000,000: .*LEAFSURF_LIMIT_MAX_DEPTH") as info:
        load_model(model).lsystem(3)
    assert info.value.limit == "max_depth"


def test_loading_a_py_model_writes_nothing_beside_it(tmp_path, monkeypatch):
    """A .py model is compiled and run, not imported: no __pycache__ folder appears in the
    user's model folder (even where Python writes bytecode)."""
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    model = tmp_path / "shoot.py"
    model.write_text((ROOT / "lsystem_examples" / "soybean_shoot.py").read_text())
    assert len(grow(load_model(model)).leaves) > 0
    assert sorted(os.listdir(tmp_path)) == ["shoot.py"]


def test_a_failed_canopy_leaves_no_new_folders(tmp_path, capsys, monkeypatch):
    """(-o's missing folders were made before the work; a failure after that, e.g. in the
    writer, left them behind empty)"""
    import leafsurf.canopy.scene as scene
    from leafsurf.cli import main

    def failing(path, canopy, **kw):
        raise OSError(28, "No space left on device", str(path))

    (tmp_path / "kept").mkdir()
    argv = ["canopy", str(EXAMPLES / "soybean_shoot.py"), "--plants", "1", "--age", "3"]
    with monkeypatch.context() as m:
        m.setattr(scene, "write_canopy", failing)
        assert main(argv + ["-o", str(tmp_path / "kept" / "new" / "deep" / "c.usdc")]) == 1
    assert "No space left on device" in capsys.readouterr().err
    assert [p.name for p in tmp_path.rglob("*")] == ["kept"]
    # a command that succeeds keeps the folders it made
    assert main(argv + ["-o", str(tmp_path / "made" / "c.usdc")]) == 0
    assert (tmp_path / "made" / "c.usdc").is_file()

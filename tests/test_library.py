"""Tests for leafsurf.library.store: the on-disk layout and round trips, name allocation, concurrent
writers (real processes), and the species mean (identity, mirror symmetry, linearity in the
relief, the real soybean and sugar beet means), on the eight shared scans."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import textwrap
import time
from dataclasses import replace

import numpy as np
import pytest

from leafsurf import FormatError, LeafsurfError, NotFoundError
from leafsurf.library.store import (AlreadyStoredWarning, Library, add_scans, half_widths,
                                    library_rows, plot_mean, relief_at, scan_key, species_mean,
                                    species_slug)
from leafsurf.library.template import LeafTemplate, load_template
from common import SCAN_DIR as _SCANS

#: one xdist worker runs this module and test_guide (both use real_leaves' eight fits)
pytestmark = pytest.mark.xdist_group("library_fits")

SCANS = {"soybean": [f"soybean_ando_{i}" for i in range(1, 5)],
         "sugar beet": [f"sugarbeet_ando_{i}" for i in range(1, 5)]}
SCAN_DIR = str(_SCANS)


@functools.lru_cache(maxsize=None)
def real_leaves() -> dict:
    """name -> (fit, template) for the eight shared scans (LIN, 5 %, blade only); built once
    per test session (shared with test_guide)."""
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.library.template import template_from_fit

    out = {}
    for species, names in SCANS.items():
        for name in names:
            fit = fit_leaf(f"{SCAN_DIR}/{name}.xyz", method="lin", accuracy="5%",
                           blade_only=True)
            out[name] = (fit, template_from_fit(fit, species=species))
    return out


def templates_of(species: str) -> list[LeafTemplate]:
    return [real_leaves()[n][1] for n in SCANS[species]]


@pytest.fixture(scope="session")
def full_library(tmp_path_factory) -> Library:
    lib = Library(tmp_path_factory.mktemp("lib") / "leaves")
    for species in SCANS:
        for t in templates_of(species):
            lib.add(t)
    return lib


def same_template(a: LeafTemplate, b: LeafTemplate) -> bool:
    return json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)


def mirrored(t: LeafTemplate) -> LeafTemplate:
    """The template reflected about its midrib (t -> -t), still counter-clockwise."""
    v = t.vertices * [1, -1, 1]
    g = None if t.gradients is None else t.gradients * [1, -1]
    return replace(t, vertices=v, triangles=t.triangles[:, [0, 2, 1]], gradients=g,
                   outline=(t.outline * [1, -1])[::-1].copy(),
                   midrib=t.midrib * [1, -1, 1], twist=-t.twist)


# ---------------------------------------------------------------------------- layout
def test_layout_and_round_trip(full_library):
    lib = full_library
    assert lib.species() == ["soybean", "sugar beet"]
    assert len(lib) == 2 and list(lib) == ["soybean", "sugar beet"]
    assert lib.n_templates == 8
    assert "soybean" in lib and "Sugar Beet" in lib and "sugar_beet" in lib
    assert "maize" not in lib and 3 not in lib
    assert lib.names("sugar beet") == SCANS["sugar beet"]
    for species, names in SCANS.items():
        got = lib[species]
        assert len(got) == 4
        for name, t in zip(names, got):
            assert same_template(t, real_leaves()[name][1])
    # the files, readable without leafsurf
    root = lib.root
    manifest = json.loads((root / "library.json").read_text())
    assert manifest == {"format": "leafsurf-library", "version": 1}
    assert json.loads((root / "sugar-beet" / "_species.json").read_text()) == {
        "species": "sugar beet"}
    d = json.loads((root / "soybean" / "soybean_ando_3.json").read_text())
    assert d["format"] == "leafsurf-template" and d["species"] == "soybean"
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def test_keyerror_lists_species(full_library):
    with pytest.raises(KeyError, match="soybean.*sugar beet") as exc:
        full_library["maize"]
    # a KeyError for mapping users, a LeafsurfError for the CLI, printed as its message
    assert isinstance(exc.value, LeafsurfError) and isinstance(exc.value, NotFoundError)
    assert str(exc.value).startswith("no species 'maize' in the library ")
    with pytest.raises(KeyError, match="soybean_ando_1"):
        full_library.load("soybean", "nope")
    assert full_library.get("maize") is None


def test_name_allocation_and_overwrite(tmp_path):
    lib = Library(tmp_path / "lib")
    t = templates_of("soybean")[0]
    assert [lib.add(t) for _ in range(3)] == ["soybean_ando_1", "soybean_ando_1-2",
                                              "soybean_ando_1-3"]
    assert lib.add(replace(t, source=None)) == "leaf"
    assert lib.add(t, name="mine") == "mine"
    with pytest.raises(LeafsurfError, match="overwrite"):
        lib.add(t, name="mine")
    t2 = templates_of("soybean")[1]
    assert lib.add(t2, name="mine", overwrite=True) == "mine"
    assert same_template(lib.load("soybean", "mine"), t2)
    with pytest.raises(ValueError, match="name"):
        lib.add(t, name="../escape")
    with pytest.raises(ValueError, match="name"):
        lib.add(t, name="_species")
    with pytest.raises(TypeError):
        lib.add(t.to_dict())
    # species differing in case share a directory (and the first name)
    lib.add(replace(t, species="SoyBean"))
    assert lib.species() == ["soybean"] and len(lib["soybean"]) == 6


def test_missing_and_foreign_libraries(tmp_path):
    with pytest.raises(LeafsurfError, match="no such leaf library"):
        Library(tmp_path / "absent", create=False)
    assert not (tmp_path / "absent").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "library.json").write_text(json.dumps({"format": "leafsurf-library",
                                                  "version": 99}))
    with pytest.raises(FormatError, match="version 99"):
        Library(bad)
    (bad / "library.json").write_text("{not json")
    with pytest.raises(FormatError):
        Library(bad)
    assert species_slug("Sugar beet (B. vulgaris)") == "sugar-beet-b-vulgaris"
    with pytest.raises(ValueError):
        species_slug("  ")


def test_default_library_exists_or_says_why():
    try:
        lib = Library.default()
    except LeafsurfError as exc:
        assert "bundled" in str(exc)
    else:
        # the per-user library (a temporary one in the tests: conftest.py) reads the bundled
        assert [x.root.name for x in lib.also] == ["templates"]
        assert lib.also[0].root == Library.bundled().root
        for species in lib:
            assert all(isinstance(t, LeafTemplate) for t in lib[species])


# ---------------------------------------------------------------------------- concurrency
WRITER = textwrap.dedent("""
    import sys, time
    from leafsurf.library.store import Library
    from leafsurf.library.template import load_template
    root, src, start, tag = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
    t = load_template(src)
    lib = Library(root)
    while time.time() < start:
        time.sleep(0.001)
    for i in range(5):
        print(lib.add(t), flush=True)
""")


def test_concurrent_writers_lose_nothing(tmp_path):
    """Four processes add five templates each, at the same moment, to one new library with
    the same default name: 20 distinct names, 20 complete files."""
    t = templates_of("sugar beet")[1]
    src = tmp_path / "one.json"
    t.save(src)
    root = tmp_path / "shared"          # not created yet: the writers race to create it
    start = time.time() + 4.0
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(root), str(src), str(start),
                               str(k)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for k in range(4)]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err
    names = [n for out, _ in outs for n in out.split()]
    assert len(names) == 20 and len(set(names)) == 20
    lib = Library(root)
    assert sorted(lib.names("sugar beet")) == sorted(names)
    assert set(names) == {"sugarbeet_ando_2"} | {f"sugarbeet_ando_2-{k}" for k in range(2, 21)}
    for got in lib["sugar beet"]:
        assert same_template(got, t)
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


# ---------------------------------------------------------------------------- the mean
def test_mean_of_copies_is_the_template():
    t = templates_of("soybean")[0]
    m = species_mean([t, t, t])
    wl, wr = half_widths(t.outline, m.s)
    np.testing.assert_allclose(m.width_left, wl)
    np.testing.assert_allclose(m.width_right, wr)
    assert m.width_left_std.max() < 1e-12 and m.width_right_std.max() < 1e-12
    assert np.nanmax(m.relief_std) < 1e-12 and m.length_std == 0
    # the grid samples the template's own relief
    S, T = m.grid_st()
    h = relief_at(t, np.column_stack([S.ravel(), T.ravel()])).reshape(S.shape)
    np.testing.assert_allclose(m.relief, h, atol=1e-12)
    # and the mean template reproduces the grid at its nodes and the half-widths (up to the
    # triangulation's snapping of the nodes, ~1e-6 blade lengths)
    mt = m.template
    np.testing.assert_allclose(relief_at(mt, np.column_stack([S.ravel(), T.ravel()])),
                               m.relief.ravel(), atol=1e-5)
    l2, r2 = half_widths(mt.outline, m.s[1:-1])
    np.testing.assert_allclose(l2, m.width_left[1:-1], atol=1e-5)
    np.testing.assert_allclose(r2, m.width_right[1:-1], atol=1e-5)
    assert mt.length == pytest.approx(t.length)
    # the mean's blade area is close to the template's (the grid cuts the outline's corners)
    assert mt.area == pytest.approx(t.area, rel=0.05)


def test_mean_with_mirror_is_symmetric():
    t = templates_of("sugar beet")[0]
    m = species_mean([t, mirrored(t)])
    np.testing.assert_allclose(m.width_left, m.width_right, atol=1e-12)
    np.testing.assert_allclose(m.relief, m.relief[:, ::-1], atol=1e-9)
    np.testing.assert_allclose(m.width_left_std, m.width_right_std, atol=1e-12)


def test_mean_is_linear_in_the_relief():
    t = templates_of("soybean")[1]
    t2 = replace(t, vertices=t.vertices * [1, 1, 3])
    m1, m = species_mean([t]), species_mean([t, t2])
    np.testing.assert_allclose(m.relief, 2 * m1.relief, atol=1e-9)
    np.testing.assert_allclose(m.relief_std, np.abs(m1.relief), atol=1e-9)


def _placed_midrib(t: LeafTemplate, s: np.ndarray) -> np.ndarray:
    """(k, 3) the midrib of ``t`` placed with its own bending (bending='keep')."""
    return t.bend_points(np.column_stack([s, 0 * s, np.asarray(t(s, 0 * s), float)]))


def test_mean_keeps_the_bending_of_midrib_frame_templates():
    # a midrib-frame template keeps its arch in its midrib curve, not in the relief: the mean
    # of that one template places like it (it was a flat leaf, z -1..1.7 against -59.9..0.3)
    bundled = Library.bundled()
    ts = {t.source: t for t in bundled.templates("sugar beet")}
    droop = ts["sugarbeet_ando_2.xyz"]
    assert droop.frame == "midrib"
    m1 = species_mean([droop]).template
    assert m1.frame == "midrib"
    a, b = droop.instance(100.0).vertices, m1.instance(100.0).vertices
    np.testing.assert_allclose(a.min(axis=0), b.min(axis=0), atol=0.5)
    np.testing.assert_allclose(a.max(axis=0), b.max(axis=0), atol=0.5)
    s = np.linspace(0.05, 0.95, 10)
    np.testing.assert_allclose(_placed_midrib(m1, s), _placed_midrib(droop, s), atol=5e-3)
    # the mean of the four (two plane-frame arches in the relief, two drooping midribs)
    # carries their average arch: its placed midrib's height is the mean of theirs
    every = bundled.templates("sugar beet")
    m = species_mean(every).template
    s = np.linspace(0.05, 0.7, 9)                 # every leaf reaches 0.7
    z = np.array([_placed_midrib(t, s)[:, 2] for t in every])
    zm = _placed_midrib(m, s)[:, 2]
    np.testing.assert_allclose(zm - zm[0], (z - z[:, :1]).mean(axis=0), atol=0.03)
    assert zm[-1] - zm[0] < -0.1                 # it droops (the flat mean rose by 0.07)
    # a mean of plane-frame templates stays plane-frame and straight
    soy = species_mean(bundled.templates("soybean")).template
    assert soy.frame == "plane" and np.allclose(soy.midrib[:, 1:], 0)


@pytest.mark.parametrize("species", list(SCANS))
def test_species_mean_of_real_leaves(full_library, species, tmp_path):
    ts = full_library[species]
    m = species_mean(ts)
    widths = np.array([half_widths(t.outline, m.s) for t in ts])
    assert np.all(m.width_left <= widths[:, 0].max(axis=0) + 1e-12)
    assert np.all(m.width_left >= widths[:, 0].min(axis=0) - 1e-12)
    assert m.width_left_std.max() > 0 and np.nanmax(m.relief_std) > 0
    assert m.count.max() == 4
    assert np.all(m.count[1:-1, :] >= 3)          # every leaf reaches 0 < s < 1 but one
    mt = full_library.mean(species)
    assert same_template(mt, m.template)
    assert mt.method == "lin" and mt.species == species
    assert mt.frame == ("plane" if all(t.frame == "plane" for t in ts) else "midrib")
    assert mt.stats["n_templates"] == 4 and len(mt.stats["mean"]["relief_std"]) == len(m.s)
    lengths = [t.length for t in ts]
    assert mt.length == pytest.approx(np.mean(lengths))
    # a proper template: evaluable inside its outline, a mesh, a file round trip
    assert np.isfinite(mt(0.5, 0.0))
    assert len(mt.mesh().faces) == len(mt.triangles)
    mt.save(tmp_path / "mean.json")
    assert same_template(load_template(tmp_path / "mean.json"), mt)
    png = tmp_path / "mean.png"
    plot_mean(full_library, species, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    plot_mean(ts, species, tmp_path / "mean2.png")


def _without_scan_key(t: LeafTemplate) -> LeafTemplate:
    return replace(t, stats={k: v for k, v in t.stats.items() if k != "scan_key"})


def test_add_scans_and_rows(tmp_path):
    lib = Library(tmp_path / "lib")
    scan = f"{SCAN_DIR}/sugarbeet_ando_2.xyz"
    same, names = add_scans(lib, [scan], "sugar beet", method="lin", accuracy="5%")
    assert same is lib
    assert names == ["sugarbeet_ando_2"]
    stored = lib.load("sugar beet", names[0])
    assert stored.stats["scan_key"] == scan_key(scan, {"method": "lin", "accuracy": 0.05})
    assert same_template(_without_scan_key(stored), real_leaves()[names[0]][1])
    rows = library_rows(lib)
    assert len(rows) == 1 and rows[0]["name"] == names[0] and rows[0]["species"] == "sugar beet"
    assert rows[0]["n_vertices"] == len(real_leaves()[names[0]][1].vertices)
    # the same scan with the same options again (also given twice, the accuracy spelled
    # otherwise): not fitted, not stored again, said so; its name is the stored template's
    with pytest.warns(AlreadyStoredWarning, match="already in the library as "
                      "sugar beet/sugarbeet_ando_2") as rec:
        _, again = add_scans(lib, [scan, scan], "sugar beet", method="lin", accuracy=0.05)
    assert again == names * 2 and len(rec) == 2
    assert lib.names("sugar beet") == names
    # all scans are fitted before any is added: a bad one leaves the library as it was
    before = sorted(p.relative_to(lib.root) for p in lib.root.rglob("*"))
    with pytest.raises(LeafsurfError, match="missing.xyz"):
        add_scans(lib, [f"{SCAN_DIR}/soybean_ando_1.xyz", tmp_path / "missing.xyz"],
                  "soybean", accuracy="5%")
    assert sorted(p.relative_to(lib.root) for p in lib.root.rglob("*")) == before
    # a path: a new library is made only once every scan has been fitted
    new = tmp_path / "new" / "lib"
    with pytest.raises(LeafsurfError, match="missing.xyz"):
        add_scans(new, [tmp_path / "missing.xyz"], "soybean")
    assert not new.exists()
    made, names = add_scans(new, [f"{SCAN_DIR}/sugarbeet_ando_2.xyz"], "sugar beet",
                            method="lin", accuracy="5%")
    assert made.root == new and made.species() == ["sugar beet"] and names == [names[0]]
    again, _ = add_scans(str(new), [], "sugar beet")             # an existing one is opened
    assert again.names("sugar beet") == names


def test_add_scans_under_the_libraries_spelling_of_the_species(tmp_path):
    lib = Library(tmp_path / "lib")
    scan = f"{SCAN_DIR}/sugarbeet_ando_2.xyz"
    add_scans(lib, [scan], "sugar beet", method="lin", accuracy="5%")
    with pytest.warns(AlreadyStoredWarning, match="already in the library as sugar beet/"):
        add_scans(lib, [scan], "Sugar Beet", method="lin", accuracy="5%")
    assert lib.species() == ["sugar beet"] and lib.species_named("SUGAR-beet") == "sugar beet"
    assert lib.species_named("maize") == "maize"


def test_add_scans_checks_the_species_and_the_library_before_fitting(tmp_path):
    """A bad species name or a library that cannot be written is refused before any scan
    is read (the scan here does not exist: fitting first would have said so), and nothing is
    created."""
    missing = tmp_path / "missing.xyz"
    with pytest.raises(ValueError, match=r"species: '!!!' has no letters or digits"):
        add_scans(tmp_path / "lib", [missing], "!!!")
    with pytest.raises(LeafsurfError, match="cannot write the leaf library /proc/leaflib"):
        add_scans("/proc/leaflib", [missing], "soybean")
    (tmp_path / "afile").write_text("")
    with pytest.raises(LeafsurfError, match="afile/lib: .*afile is not a directory"):
        add_scans(tmp_path / "afile" / "lib", [missing], "soybean")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_add_defaults_are_the_cli_defaults():
    import inspect

    from leafsurf.cli import build_parser
    from leafsurf.library.store import templates_from_scans

    args = build_parser().parse_args(["library", "add", "x.xyz", "--species", "soybean"])
    sig = inspect.signature(templates_from_scans).parameters
    assert (sig["method"].default, sig["accuracy"].default) == (args.method, args.accuracy)
    assert (args.method, args.accuracy) == ("cub", "1%")


def test_scan_key_fills_the_options_defaults(tmp_path):
    """The CLI passes rule='denoised', frame='auto' explicitly, Python leaves them out: one
    key, so a scan added by either is 'not stored again' by the other."""
    from leafsurf.cli import main

    scan = f"{SCAN_DIR}/soybean_ando_4.xyz"
    assert scan_key(scan, {}) == scan_key(scan, {"rule": "denoised", "frame": "auto",
                                                 "method": "cub", "accuracy": 0.01,
                                                 "units": None})
    assert scan_key(scan, {}) != scan_key(scan, {"rule": "max"})
    root = tmp_path / "lib"
    assert main(["library", "add", scan, "--species", "soy", "--library", str(root),
                 "--units", "mm", "--method", "lin", "--accuracy", "5%"]) == 0
    with pytest.warns(AlreadyStoredWarning, match="already in the library as soy/"):
        _, names = add_scans(root, [scan], "soy", units="mm", method="lin", accuracy="5%")
    assert Library(root).names("soy") == names == ["soybean_ando_4"]
    # a keyword given as fit_leaf's default leaves the key as it is (a keyword fit_leaf
    # gains later does not change every key)
    assert scan_key(scan, {"clean": True}) == scan_key(scan, {})
    # a template an earlier CLI add stored under the options as given (rule, frame in
    # the key) is still found
    from leafsurf.library.store import _scan_keys

    path = Library(root).path("soy", "soybean_ando_4")
    doc = json.loads(path.read_text())
    given = {"rule": "denoised", "frame": "auto", "units": "mm", "method": "lin",
             "accuracy": "5%"}
    canonical, legacy = _scan_keys(scan, given)
    assert canonical == doc["stats"]["scan_key"] != legacy
    doc["stats"]["scan_key"] = legacy
    path.write_text(json.dumps(doc))
    with pytest.warns(AlreadyStoredWarning, match="already in the library as soy/"):
        _, names = add_scans(root, [scan], "soy", **given)
    assert Library(root).names("soy") == names == ["soybean_ando_4"]


def test_a_bundled_scan_is_not_stored_again_beside_its_bundled_template(tmp_path):
    """The bundled templates carry no scan key, but their source is the sample scan's name:
    adding the sample to your own library under the bundled species is a note, not a second
    copy the species mean counts twice (it made a mean of 5 from 4 scans)."""
    from leafsurf.data import sample_scan

    lib = Library(tmp_path / "own", create="on_write", also=(Library.bundled(),))
    for scan in (sample_scan("sugarbeet_ando_2"), f"{SCAN_DIR}/sugarbeet_ando_2.xyz"):
        with pytest.warns(AlreadyStoredWarning, match="already in the bundled library as "
                          "sugar beet/sugarbeet_ando_2"):
            made, names = add_scans(lib, [scan], "Sugar Beet", units="mm")
        assert made is None and names == ["sugarbeet_ando_2"]
    assert not (tmp_path / "own").exists()
    assert lib.mean("sugar beet").stats["n_templates"] == 4


ADDER = textwrap.dedent("""
    import sys, time
    from leafsurf.library.store import add_scans
    root, scan, start = sys.argv[1], sys.argv[2], float(sys.argv[3])
    time.sleep(max(0.0, start - time.time()))
    print(add_scans(root, [scan], "soy", method="lin", accuracy="5%")[1][0])
""")


def test_concurrent_adds_of_one_scan_store_it_once(tmp_path):
    """Two processes add the same scan at the same moment: both fit it, but the 'already
    stored' check is made again under the library's lock, so it is stored once."""
    root = tmp_path / "lib"
    start = time.time() + 5.0
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    procs = [subprocess.Popen([sys.executable, "-c", ADDER, str(root),
                               f"{SCAN_DIR}/soybean_ando_4.xyz", str(start)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err
    assert [o.strip() for o, _ in outs] == ["soybean_ando_4"] * 2
    assert Library(root).names("soy") == ["soybean_ando_4"]
    assert any("stored meanwhile by another writer" in err for _, err in outs)


def test_a_file_where_the_species_folder_would_be_is_refused_before_the_fit(tmp_path,
                                                                            full_library):
    """A file named as the species' folder: refused naming it before any scan is read (the
    scan here is missing), no leftover temporaries; ``library list`` names it."""
    from leafsurf.cli import main

    lib = Library(tmp_path / "lib")
    lib.add(full_library.load("soybean", "soybean_ando_1"))
    (lib.root / "tomato").write_text("hello")
    before = sorted(p.name for p in lib.root.iterdir())
    with pytest.raises(LeafsurfError, match=r"lib/tomato: a file where the folder of species "
                       "'Tomato' would be"):
        add_scans(lib, [tmp_path / "missing.xyz"], "Tomato")
    with pytest.raises(LeafsurfError, match="a file where the folder"):
        lib.add(replace(full_library.load("soybean", "soybean_ando_1"), species="tomato"))
    assert sorted(p.name for p in lib.root.iterdir()) == before
    errors: list = []
    assert [r["name"] for r in library_rows(lib, errors=errors)] == ["soybean_ando_1"]
    assert len(errors) == 1 and "lib/tomato: a file where the folder of species" in errors[0]
    assert main(["library", "list", "--library", str(lib.root)]) == 1


def test_a_library_inside_another_is_refused(tmp_path, full_library):
    from leafsurf.library.store import bundled_library_path

    outer = Library(tmp_path / "outer")
    outer.add(full_library.load("soybean", "soybean_ando_1"))
    t = full_library.load("sugar beet", "sugarbeet_ando_1")
    for inner in (outer.root / "tomato", outer.root / "soybean" / "deeper",
                  bundled_library_path() / "mine"):
        with pytest.raises(LeafsurfError, match="inside the leaf library .*a library cannot "
                           "be made inside another"):
            add_scans(inner, [tmp_path / "missing.xyz"], "soy")
        with pytest.raises(LeafsurfError, match="inside the leaf library"):
            Library(inner, create="on_write").add(t)
        assert not inner.exists()
    assert outer.species() == ["soybean"] and not outer.problems()


def test_a_slug_named_folder_without_species_file_is_not_a_species(tmp_path, full_library):
    """(a folder of fit files named 'fits' was listed as a species and its files read as
    templates, though a library needs a species folder with a _species.json)"""
    lib = Library(tmp_path / "lib")
    lib.add(full_library.load("soybean", "soybean_ando_1"))
    (lib.root / "fits").mkdir()
    (lib.root / "fits" / "a.json").write_text("{}")
    assert lib.species() == ["soybean"] and "fits" not in lib and len(lib) == 1
    errors: list = []
    assert len(library_rows(lib, errors=errors)) == 1
    assert errors == [f"{lib.root / 'fits'}: not a species folder, ignored (it has no "
                      "_species.json: leafsurf makes one in every species folder it writes)"]
    with pytest.raises(LeafsurfError, match="fits: a folder without _species.json"):
        add_scans(lib, [tmp_path / "missing.xyz"], "fits")
    bare = tmp_path / "bare"
    (bare / "fits").mkdir(parents=True)
    with pytest.raises(LeafsurfError, match="not a leaf library"):
        Library(bare, create=False)


def test_a_scan_without_units_is_refused_into_a_species_with_units(tmp_path, full_library):
    """(it was stored, and then every mean of the species failed: show, guide, place)"""
    from leafsurf import SkippedScanWarning

    t = full_library.load("soybean", "soybean_ando_1")
    lib = Library(tmp_path / "lib")
    lib.add(replace(t, units="mm"))
    scan = f"{SCAN_DIR}/soybean_ando_4.xyz"
    with pytest.raises(LeafsurfError, match=r"soybean_ando_4.xyz: fitted without units, but "
                       r"the templates of species 'soybean' are in mm"):
        add_scans(lib, [scan], "soybean", method="lin", accuracy="5%")
    with pytest.warns(SkippedScanWarning, match="fitted without units"):
        _, names = add_scans(lib, [scan], "soybean", method="lin", accuracy="5%",
                             errors="skip")
    assert names == [None] and lib.names("soybean") == ["soybean_ando_1"]
    # a species already mixed (files written by hand): the mean names the unitless files
    lib.add(t, name="bare")
    with pytest.raises(LeafsurfError, match=r"templates without units \(\S*lib/soybean/"
                       r"bare.json\) cannot be averaged with its templates in mm"):
        lib.mean("soybean")


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(relief=5), "'relief' must be an object"),
    (lambda d: d.update(bending=None), "'bending' must be an object"),
    (lambda d: d["bending"].update(midrib=[[0.0, 0.0, 0.0]] * len(d["bending"]["s"])),
     "bending.midrib: samples 0 and 1 coincide"),
    (lambda d: d["bending"].update(s=d["bending"]["s"][::-1]),
     "bending.s: the midrib's arc lengths must increase"),
    (lambda d: d["bending"].update(s=[x + 5 for x in d["bending"]["s"]]),
     "the midrib must start at the origin"),
    (lambda d: d.update(frame="banana"), "frame 'banana' is not one of 'plane', 'midrib'"),
    (lambda d: d.update(species=5), "species: expected a non-empty string, got 5"),
    (lambda d: d["relief"].update(triangles=[[a + 0.5 for a in t]
                                             for t in d["relief"]["triangles"]]),
     r"relief.triangles: expected whole numbers"),
    (lambda d: d["relief"].update(triangles=[[0, 0, 1]] + d["relief"]["triangles"]),
     r"relief.triangles: 1 degenerate \(zero-area\) triangle"),
    (lambda d: d["relief"].update(vertices=[v[:2] for v in d["relief"]["vertices"]]),
     r"relief.vertices: expected shape \(n, 3\), got \(\d+, 2\)"),
    (lambda d: d["relief"].update(gradients=[1, 2, 3]),
     r"relief.gradients: expected shape \(n, 2\), got \(3,\)"),
    (lambda d: d.update(length=1e300), r"length: 1e\+300 is not in \(0, 1e\+12\]"),
    (lambda d: d.update(width=0), r"width: 0.0 is not in"),
    (lambda d: d.update(area=1e308), "area: 1e[+]308 is over"),
    (lambda d: d["bending"].update(twist=[1e10] * len(d["bending"]["twist"])),
     "bending.twist: values up to 1e[+]10; a twist is in radians"),
    (lambda d: d.update(rank=0), "rank: expected an integer >= 1, got 0"),
    (lambda d: d.update(label=2.7), "label: expected an integer, got 2.7"),
    (lambda d: d.update(label=True), "label: expected an integer, got true"),
    (lambda d: d.update(width_profile=[]), "width_profile: need at least 2 rows"),
    (lambda d: d.update(units="furlong"), "units: 'furlong' is not a length unit"),
    (lambda d: d.update(accuracy=-1), r"accuracy: -1.0 is not a fraction of the z-range"),
    (lambda d: d.update(stats=[]), r"stats: expected an object"),
    (lambda d: d.update(metadata={"day": [3]}), r"metadata: 'day' must be a string or a "
     "number"),
    (lambda d: d.update(source=3), "source: expected a non-empty string or null, got 3"),
])
def test_a_corrupt_template_is_a_format_error_naming_its_file(tmp_path, change, message):
    """(a relief or bending that is not an object raised a bare TypeError; a midrib of
    zeros 'SVD did not converge' when placed, without the file; a frame, species, unit or
    rank of the wrong kind, float triangle indices (truncated), a flat list of vertices
    (reshaped), a huge length (inf coordinates when placed) or a degenerate triangle were
    accepted and failed later or never)"""
    d = Library.bundled().load("soybean", "soybean_ando_1").to_dict()
    change(d)
    path = tmp_path / "leaf.json"
    path.write_text(json.dumps(d))
    with pytest.raises(FormatError, match=f"{path}: malformed template: .*{message}"):
        load_template(path)


def test_a_directory_or_dangling_link_named_json_is_not_a_template(tmp_path, full_library):
    """(a folder 'dir.json' or a link to nothing in a species folder was listed as a template
    and then 'not found', and list stopped listing the good ones)"""
    lib = Library(tmp_path / "lib")
    lib.add(full_library.load("soybean", "soybean_ando_1"))
    (lib.root / "soybean" / "dir.json").mkdir()
    (lib.root / "soybean" / "ghost.json").symlink_to(tmp_path / "nowhere.json")
    assert lib.names("soybean") == ["soybean_ando_1"] and len(lib["soybean"]) == 1
    errors: list = []
    assert [r["name"] for r in library_rows(lib, errors=errors)] == ["soybean_ando_1"]
    assert errors == [f"{lib.root / 'soybean' / 'dir.json'}: not a template file (a directory), "
                      "ignored",
                      f"{lib.root / 'soybean' / 'ghost.json'}: not a template file (a link to "
                      "nothing), ignored"]


def test_cli_expands_the_tilde_of_library(tmp_path, monkeypatch, capsys):
    """``--library=~/x`` (which the shell does not expand) is your home's x, not ./~/x."""
    from leafsurf.cli import main

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    assert main(["library", "add", f"{SCAN_DIR}/soybean_ando_4.xyz", "--species", "soy",
                 "--library=~/mylib", "--method", "lin", "--accuracy", "5%"]) == 0
    assert Library(tmp_path / "home" / "mylib", create=False).names("soy") == ["soybean_ando_4"]
    assert not (tmp_path / "~").exists()
    capsys.readouterr()
    assert main(["library", "list", "--library=~/mylib", "--json"]) == 0
    assert [r["name"] for r in json.loads(capsys.readouterr().out)] == ["soybean_ando_4"]


def test_library_add_checks_accuracy_once_before_reading_scans(tmp_path):
    """(a bad --accuracy was each scan's error, after reading it, in Python's wording)"""
    from leafsurf import OptionError

    res = subprocess.run([sys.executable, "-m", "leafsurf", "library", "add", "missing1.xyz",
                          "missing2.xyz", "--species", "soy", "--library", "lib",
                          "--accuracy=200%"], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        "leafsurf: error: --accuracy: must be in (0, 100%], got '200%'"]
    assert not (tmp_path / "lib").exists()
    with pytest.raises(OptionError, match="accuracy: must be in"):
        add_scans(tmp_path / "lib", [tmp_path / "missing.xyz"], "soy", accuracy="200%",
                  errors="skip")
    with pytest.raises(OptionError, match="units: 'furlong' is not a length unit"):
        add_scans(tmp_path / "lib", [tmp_path / "missing.xyz"], "soy", units="furlong")


def test_a_species_keeps_the_librarys_spelling(tmp_path, capsys):
    """Library.add into an existing species folder, and the CLI's line, use the library's
    name for it ('soy-BEAN' into 'Soy bean' printed '(soy-BEAN)' and stored a second
    spelling inside the folder)."""
    from leafsurf.cli import main

    t = Library.bundled().load("soybean", "soybean_ando_1")
    lib = Library(tmp_path / "lib")
    lib.add(replace(t, species="Soy bean"))
    lib.add(replace(t, species="SOY-BEAN"))
    assert lib.species() == ["Soy bean"]
    assert {x.species for x in lib["soy bean"]} == {"Soy bean"}
    assert lib.mean("soy bean").species == "Soy bean"
    capsys.readouterr()
    assert main(["library", "add", f"{SCAN_DIR}/soybean_ando_4.xyz", "--species", "soy-BEAN",
                 "--library", str(lib.root), "--units", "mm", "--method", "lin",
                 "--accuracy", "5%"]) == 0
    assert capsys.readouterr().out.strip().endswith("soy-bean/soybean_ando_4.json (Soy bean)")
    # into your own library, a species of the bundled one takes the bundled spelling
    own = Library(tmp_path / "own", create="on_write", also=(Library.bundled(),))
    own.add(replace(t, species="SOYBEAN"), name="mine")
    assert json.loads((own.root / "soybean" / "_species.json").read_text()) == {
        "species": "soybean"}
    assert own.load("soybean", "mine").species == "soybean"


def test_show_makes_no_folder_when_the_mean_fails_and_list_of_a_missing_library(tmp_path,
                                                                                capsys):
    from leafsurf.cli import main

    t = Library.bundled().load("soybean", "soybean_ando_1")
    lib = Library(tmp_path / "lib")
    lib.add(t)
    lib.add(replace(t, units=None), name="bare")          # the mean cannot be made
    out = tmp_path / "out" / "a" / "mean.png"
    assert main(["library", "show", "soybean", "--library", str(lib.root), "-o",
                 str(out)]) == 1
    assert "bare.json" in capsys.readouterr().err and not (tmp_path / "out").exists()
    # a reading command refuses a missing library (docs/library.md says so) and lists an
    # empty one as empty
    assert main(["library", "list", "--library", str(tmp_path / "nope")]) == 1
    assert "nope: no such leaf library" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["library", "list", "--library", str(tmp_path / "empty"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


def test_bundled_library_refuses_writes(monkeypatch):
    bundled = Library.bundled()
    before = sorted(p.relative_to(bundled.root) for p in bundled.root.rglob("*"))
    t = bundled.load("soybean", "soybean_ando_1")
    for lib in (bundled, Library(bundled.root, create=False), Library(bundled.root)):
        assert lib.read_only
        with pytest.raises(LeafsurfError, match="the bundled leaf library is read-only"):
            lib.add(t, name="written")
    monkeypatch.setenv("LEAFSURF_LIBRARY", str(bundled.root))
    with pytest.raises(LeafsurfError, match="read-only"):
        Library.default().add(t)
    with pytest.raises(LeafsurfError, match="read-only"):
        add_scans(Library.default(), ["missing.xyz"], "soybean")
    assert sorted(p.relative_to(bundled.root) for p in bundled.root.rglob("*")) == before


def test_unexpandable_library_variable_is_an_error(monkeypatch):
    from leafsurf.library.store import user_library_path

    monkeypatch.setenv("LEAFSURF_LIBRARY", "~no_such_user_leafsurf/x")
    with pytest.raises(LeafsurfError, match=r"\$LEAFSURF_LIBRARY: cannot expand"):
        user_library_path()


def test_what_a_library_directory_is(tmp_path, full_library):
    """A library directory holds library.json or a species folder, or nothing; a folder that
    is not named by a species slug is reported by name and the rest listed; a species
    without templates is named when its templates are needed."""
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("x")
    with pytest.raises(LeafsurfError, match="notes: not a leaf library"):
        Library(tmp_path / "notes", create=False)
    with pytest.raises(LeafsurfError, match="notes: not a leaf library"):
        Library(tmp_path / "notes")
    (tmp_path / "empty").mkdir()
    assert len(Library(tmp_path / "empty", create=False)) == 0
    lib = Library(tmp_path / "lib")
    lib.add(full_library.load("soybean", "soybean_ando_1"))
    (lib.root / "Bean").mkdir()
    lib.add(full_library.load("soybean", "soybean_ando_2"))
    (lib.root / "Bean" / "x.json").write_bytes((lib.root / "soybean" /
                                                "soybean_ando_1.json").read_bytes())
    assert lib.species() == ["soybean"]
    errors: list = []
    rows = library_rows(lib, errors=errors)
    assert [r["name"] for r in rows] == ["soybean_ando_1", "soybean_ando_2"]
    assert len(errors) == 1 and f"{lib.root / 'Bean'}: not a species folder" in errors[0]
    assert "'bean'" in errors[0]
    empty = lib.root / "emptysp"
    empty.mkdir()
    (empty / "_species.json").write_text('{"species": "emptysp"}')
    assert lib["emptysp"] == []
    for call in (lambda: lib.templates("emptysp"), lambda: lib.mean("emptysp")):
        with pytest.raises(NotFoundError, match="species 'emptysp' has no templates"):
            call()


def test_mean_of_templates_in_different_units(tmp_path):
    """Lengths are converted to the most common unit before they are averaged; templates
    without units are not averaged with templates in units."""
    mm = [replace(t, units="mm") for t in templates_of("soybean")]
    ref = species_mean(mm)
    mixed = [mm[0], replace(mm[1], units="cm", length=mm[1].length / 10), mm[2],
             replace(mm[3], units="millimetre")]
    m = species_mean(mixed)
    assert m.template.units == "mm"
    assert m.length == pytest.approx(ref.length) and m.length_std == pytest.approx(ref.length_std)
    in_cm = species_mean(mixed, units="cm")
    assert in_cm.length == pytest.approx(ref.length / 10)
    with pytest.raises(LeafsurfError, match="templates without units .* cannot be averaged"):
        species_mean([mm[0], replace(mm[1], units=None)])
    assert species_mean([replace(t, units=None) for t in mm]).template.units is None


def test_mean_units_must_be_a_length_unit():
    """(species_mean(..., units='furlong') relabelled the mean in furlongs)"""
    from leafsurf import OptionError

    ts = Library.bundled().templates("soybean")
    for bad in ("furlong", "px", 3):
        with pytest.raises(OptionError, match=f"units: {bad!r} is not a length unit"):
            species_mean(ts, units=bad)
    with pytest.raises(OptionError, match="furlong"):
        Library.bundled().mean("soybean", units="furlong")
    m = species_mean(ts, units="millimetres")
    assert m.template.units == "mm" and m.length == pytest.approx(species_mean(ts).length)
    assert species_mean(ts, units="cm").length == pytest.approx(m.length / 10)
    with pytest.raises(LeafsurfError, match="'cm' asked for the mean, but its templates have "
                       "no units"):
        species_mean([replace(t, units=None) for t in ts], units="cm")


def test_template_from_fit_needs_a_species_name():
    from leafsurf.library.template import template_from_fit

    fit = real_leaves()["soybean_ando_1"][0]
    for bad in (None, "!!!", ""):
        with pytest.raises(ValueError, match="species"):
            template_from_fit(fit, species=bad)
    with pytest.raises(TypeError, match="fit: expected a LeafFit"):
        template_from_fit("leaf.fit.json", species="soybean")


def test_template_from_a_fit_file_says_what_it_needs(tmp_path):
    """A plane-frame fit read back from its file has no points to find the midrib from: the
    error says so and names the scan to fit again (a fresh fit of it normalizes)."""
    from leafsurf import FittingError
    from leafsurf.fitting.fit import load_fit
    from leafsurf.library.template import template_from_fit

    fit = real_leaves()["soybean_ando_1"][0]
    assert type(fit.frame).__name__ == "PlaneFrame"
    fit.save(tmp_path / "a.fit.json")
    with pytest.raises(FittingError, match=r"read from a fit file \(load_fit\) has none; fit "
                       r"the scan \(.*soybean_ando_1.xyz\) again"):
        template_from_fit(load_fit(tmp_path / "a.fit.json"), species="soybean")


@pytest.mark.parametrize("species", ["maize", "soybean", "sugar beet"])
def test_bundled_mean_base_at_origin_and_previewed_whole(species):
    """The species mean of the bundled templates has its base at the origin and its midrib
    along +x, as every template (``leafsurf place maize --template mean --png`` drew its x axis
    from ~60 mm: the preview centred its cube on the vertices' mean, which a mesh denser at
    one end pulls off, leaving the base outside the axes)."""
    from leafsurf.canopy.plants import _cube_limits
    from leafsurf.library.instance import instance

    mean = Library.bundled().mean(species)
    assert mean.outline[:, 0].min() == pytest.approx(0.0, abs=1e-9)
    assert mean.outline[:, 0].max() == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(mean.midrib[0], 0.0, atol=1e-12)
    m = instance(mean, 600.0, bend=60)
    # (a drooping mean's blade edges at the base lean back by a few 1e-4 mm of 600 mm)
    assert m.vertices[:, 0].min() == pytest.approx(0.0, abs=1e-3)
    base = m.vertices[np.argmin(m.vertices[:, 0])]
    assert abs(base[1]) < 0.3 * 600 and abs(base[2]) < 0.05 * 600
    lo, hi = _cube_limits(m.vertices)
    assert np.all(lo <= m.vertices.min(axis=0)) and np.all(hi >= m.vertices.max(axis=0))
    np.testing.assert_allclose(hi - lo, np.ptp(m.vertices, axis=0).max())


def test_cli_names_the_empty_species_and_the_bad_folder(tmp_path, full_library, capsys):
    """``place``/``show`` of a species without templates name it (exit 1, nothing written);
    ``library list`` lists the good rows and names a folder that is not a species folder."""
    from leafsurf.cli import main

    lib = Library(tmp_path / "lib")
    lib.add(full_library.load("soybean", "soybean_ando_1"))
    (lib.root / "emptysp").mkdir()
    (lib.root / "emptysp" / "_species.json").write_text('{"species": "emptysp"}')
    (lib.root / "Bean").mkdir()
    out = tmp_path / "out"
    for argv in (["place", "emptysp", "--length", "5", "-o", str(out / "es.ply")],
                 ["library", "show", "emptysp", "-o", str(out / "es.png")]):
        assert main([*argv, "--library", str(lib.root)]) == 1
        assert "species 'emptysp' has no templates" in capsys.readouterr().err
    assert not out.exists()
    assert main(["library", "list", "--library", str(lib.root)]) == 1
    res = capsys.readouterr()
    assert "soybean_ando_1" in res.out and f"{lib.root / 'Bean'}: not a species folder" in res.err
    assert main(["place", "soybean", "--library", str(lib.root), "--length", "1e300", "-o",
                 str(out / "big.ply")]) == 1
    assert "--length: 1e+300 leaf size is over the limit" in capsys.readouterr().err
    assert not (out / "big.ply").exists()


def test_the_mean_of_two_species_is_refused(full_library):
    """(a soybean and a sugar beet template made a 'soybean' mean of both)"""
    soy = full_library.load("soybean", "soybean_ando_1")
    beet = full_library.load("sugar beet", "sugarbeet_ando_1")
    with pytest.raises(LeafsurfError, match=r"species_mean: templates of 2 species \('soybean', "
                       r"'sugar beet'\)"):
        species_mean([soy, beet])
    assert species_mean([soy, replace(soy, species="Soybean")]).template.species == "soybean"


def test_a_template_read_twice_is_one_object_until_its_file_changes(tmp_path, full_library):
    """(every lib[...] read the files again: new objects, so the instances' cache, keyed
    by template, never served a second lib['soybean'][0].instance(...))"""
    lib = Library(tmp_path / "lib")
    t = full_library.load("soybean", "soybean_ando_1")
    lib.add(t)
    first = lib.load("soybean", "soybean_ando_1")
    assert lib["soybean"][0] is first
    lib.add(replace(t, petiole_length=0.25), name="soybean_ando_1", overwrite=True)
    again = lib.load("soybean", "soybean_ando_1")
    assert again is not first and again.petiole_length == 0.25

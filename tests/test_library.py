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
from leafsurf.library.store import (Library, add_scans, half_widths, library_rows, plot_mean,
                              relief_at, species_mean, species_slug)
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
    assert mt.method == "lin" and mt.species == species and mt.frame == "plane"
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


def test_add_scans_and_rows(tmp_path):
    lib = Library(tmp_path / "lib")
    same, names = add_scans(lib, [f"{SCAN_DIR}/sugarbeet_ando_2.xyz"], "sugar beet",
                            accuracy="5%")
    assert same is lib
    assert names == ["sugarbeet_ando_2"]
    assert same_template(lib.load("sugar beet", names[0]), real_leaves()[names[0]][1])
    rows = library_rows(lib)
    assert len(rows) == 1 and rows[0]["name"] == names[0] and rows[0]["species"] == "sugar beet"
    assert rows[0]["n_vertices"] == len(real_leaves()[names[0]][1].vertices)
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
                            accuracy="5%")
    assert made.root == new and made.species() == ["sugar beet"] and names == [names[0]]
    again, _ = add_scans(str(new), [], "sugar beet")             # an existing one is opened
    assert again.names("sugar beet") == names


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
    assert m.vertices[:, 0].min() == pytest.approx(0.0, abs=1e-6)
    base = m.vertices[np.argmin(m.vertices[:, 0])]
    assert abs(base[1]) < 0.3 * 600 and abs(base[2]) < 0.05 * 600
    lo, hi = _cube_limits(m.vertices)
    assert np.all(lo <= m.vertices.min(axis=0)) and np.all(hi >= m.vertices.max(axis=0))
    np.testing.assert_allclose(hi - lo, np.ptp(m.vertices, axis=0).max())

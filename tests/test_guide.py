"""Tests for leafsurf.library.guide: the digitising guide of a species (greedy reduction of the species
mean), its CSV and figure, the map of a fit's points into its template frame, and the seed's
claim checked on held-back soybean scans."""

from __future__ import annotations

import csv
import functools
from dataclasses import replace

import numpy as np
import pytest
import shapely

from test_library import SCAN_DIR, SCANS, real_leaves, templates_of

from leafsurf import LeafsurfError
from leafsurf.library.guide import (GUIDE_CLASSES, classify, digitising_guide, guide_from_template,
                            holdout_errors, lateral_from_u, lin_rms_through,
                            nearest_unique, plot_guide, points_in_template_frame,
                            relative_width, write_guide_csv)
from leafsurf.library.store import Library, relief_at, species_mean

N = 30

#: one xdist worker runs this module and test_library: both use test_library's real_leaves
#: (eight fits) and this module's library_leaves (eight more), each fitted once per process
pytestmark = pytest.mark.xdist_group("library_fits")


@pytest.fixture(scope="module")
def soy_mean():
    return species_mean(templates_of("soybean")).template


@pytest.fixture(scope="module")
def soy_guide(soy_mean):
    return guide_from_template(soy_mean, N, length=50.0)


# ---------------------------------------------------------------------------- the guide
def test_guide_rows(soy_mean, soy_guide):
    rows = soy_guide
    assert [r.rank for r in rows] == list(range(1, N + 1))
    assert {r.kind for r in rows} <= set(GUIDE_CLASSES)
    assert {r.kind for r in rows} == set(GUIDE_CLASSES)      # soybean uses all three
    # the initial points come first: base, widest right, tip, widest left, on the outline
    init = [r for r in rows if r.initial]
    assert rows[: len(init)] == init and len(init) == 4
    assert all(r.kind == "outline" for r in init)
    assert (init[0].s, init[0].t) == pytest.approx((0.0, 0.0), abs=1e-5)
    assert (init[2].s, init[2].t) == pytest.approx((1.0, 0.0), abs=1e-5)
    assert init[1].t == pytest.approx(soy_mean.outline[:, 1].min(), abs=0.011)
    assert init[3].t == pytest.approx(soy_mean.outline[:, 1].max(), abs=0.011)
    st = np.array([[r.s, r.t] for r in rows])
    assert len(np.unique(st, axis=0)) == N
    poly = shapely.Polygon(soy_mean.outline)
    assert np.all(shapely.distance(poly, shapely.points(st)) < 1e-5)
    for r in rows:
        assert (r.x_mm, r.y_mm) == pytest.approx((50 * r.s, 50 * r.t))
        assert -1 <= r.u <= 1
        assert r.h == pytest.approx(float(relief_at(soy_mean, np.array([[r.s, r.t]]))[0]),
                                    abs=1e-5)
    np.testing.assert_allclose(lateral_from_u(soy_mean.outline, st[:, 0],
                                              [r.u for r in rows]), st[:, 1], atol=1e-5)


def test_guide_is_greedy_prefix(soy_mean, soy_guide):
    """The guide is the reduction's insertion order: a shorter guide is its prefix."""
    short = guide_from_template(soy_mean, 12, length=50.0)
    assert short == soy_guide[:12]
    no_mm = guide_from_template(soy_mean, 12)
    assert all(r.x_mm is None and r.y_mm is None for r in no_mm)
    assert [(r.s, r.t, r.kind) for r in no_mm] == [(r.s, r.t, r.kind) for r in short]
    with pytest.raises(ValueError, match="n: at least 4"):
        guide_from_template(soy_mean, 3)


def test_flat_leaf_needs_only_its_initial_points():
    t = templates_of("soybean")[0]
    flat = replace(t, vertices=t.vertices * [1, 1, 0])
    rows = guide_from_template(species_mean([flat]).template, N)
    assert len(rows) == 4 and all(r.initial for r in rows)
    assert all(r.h == 0 for r in rows)


def test_digitising_guide_from_library_or_templates(tmp_path, soy_guide):
    lib = Library(tmp_path / "lib")
    for sp in SCANS:
        for t in templates_of(sp):
            lib.add(t)
    a = digitising_guide(lib, "soybean", N, length=50.0)
    b = digitising_guide([real_leaves()[n][1] for n in real_leaves()], "soybean", N,
                         length=50.0)
    assert a == b == soy_guide
    beet = digitising_guide(lib, "sugar beet", 20)
    assert len(beet) == 20
    with pytest.raises(KeyError, match="soybean"):
        digitising_guide(lib, "maize")
    with pytest.raises(LeafsurfError, match="maize"):
        digitising_guide(templates_of("soybean"), "maize")


def test_classify():
    square = np.array([[0, -0.5], [1, -0.5], [1, 0.5], [0, 0.5]], float)
    pts = np.array([[0.5, 0.49], [0.5, 0.0], [0.5, 0.015], [0.5, 0.2], [0.01, 0.0]])
    assert classify(pts, square) == ["outline", "midrib", "midrib", "blade", "outline"]
    assert classify(pts, square, outline_tol=0.0, midrib_tol=0.001)[1:3] == ["midrib",
                                                                             "blade"]
    np.testing.assert_allclose(relative_width(square, pts), [0.98, 0, 0.03, 0.4, 0])


def test_guide_csv_and_figure(tmp_path, soy_mean, soy_guide):
    path = tmp_path / "guide.csv"
    write_guide_csv(path, soy_guide)
    with open(path, newline="") as fh:
        got = list(csv.DictReader(fh))
    # the fits have no units: the columns x, y are in the scans' units
    assert soy_mean.units is None
    assert list(got[0]) == ["rank", "s", "t", "u", "x", "y", "class", "h", "initial"]
    assert len(got) == N
    for row, r in zip(got, soy_guide):
        assert int(row["rank"]) == r.rank and row["class"] == r.kind
        assert float(row["x"]) == pytest.approx(r.x_mm, abs=1e-3)
        assert float(row["s"]) == pytest.approx(r.s, abs=1e-5)
        assert row["initial"] == str(int(r.initial))
    write_guide_csv(tmp_path / "plain.csv", guide_from_template(soy_mean, 5))
    header = (tmp_path / "plain.csv").read_text().splitlines()[0]
    assert header == "rank,s,t,u,class,h,initial"
    # the columns are named by the template's unit (they were x_mm, y_mm whatever it was)
    for units, head in (("mm", "x_mm,y_mm"), ("inch", "x_in,y_in"), ("cm", "x_cm,y_cm")):
        rows = guide_from_template(replace(soy_mean, units=units), 5, length=5.0)
        assert {r.units for r in rows} == {units}
        write_guide_csv(tmp_path / "u.csv", rows)
        header = (tmp_path / "u.csv").read_text().splitlines()[0]
        assert header == f"rank,s,t,u,{head},class,h,initial"
    png = tmp_path / "guide.png"
    plot_guide(png, soy_mean, soy_guide)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


# ---------------------------------------------------------------------------- checking tools
@pytest.mark.parametrize("name", [n for names in SCANS.values() for n in names])
def test_points_in_template_frame(name):
    """The fitted points mapped into the template frame sit on the template's relief with
    exactly the fit's RMS error (plane and midrib frames)."""
    fit, t = real_leaves()[name]
    p = points_in_template_frame(fit, t)
    assert p.shape == fit.data.shape
    r = p[:, 2] - relief_at(t, p[:, :2] / t.length) * t.length
    assert np.sqrt(np.mean(r ** 2)) == pytest.approx(fit.stats["rms_error"], rel=1e-5)


def test_nearest_unique_and_lin_rms():
    xy = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.52, 0.5]], float)
    assert nearest_unique(xy, [[0.5, 0.5], [0.5, 0.5], [0.9, 0.1]]).tolist() == [4, 5, 1]
    plane = xy @ [2.0, -1.0] + 0.5
    # a plane is reproduced (up to the snapping of (x, y), ~1e-6 of the extent)
    assert lin_rms_through(xy, plane, [0, 1, 2, 3], []) == pytest.approx(0, abs=1e-5)
    bump = plane + np.array([0, 0, 0, 0, 1.0, 1.0])
    e0 = lin_rms_through(xy, bump, [3, 2, 1, 0], [])          # either orientation
    assert e0 == pytest.approx(np.sqrt(2 / 6), abs=1e-5)
    assert lin_rms_through(xy, bump, [0, 1, 2, 3], [4]) < e0


# ---------------------------------------------------------------------------- the seed's claim
@functools.lru_cache(maxsize=None)
def library_leaves(species: str = "soybean") -> dict:
    """Name -> (fit, template) made as the bundled library's are (CUB at 1 %): the guide a
    user gets comes from those templates."""
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.library.template import template_from_fit

    out = {}
    for name in SCANS[species]:
        fit = fit_leaf(f"{SCAN_DIR}/{name}.xyz", method="cub", accuracy="1%", blade_only=True)
        out[name] = (fit, template_from_fit(fit, species=species))
    return out


@functools.lru_cache(maxsize=None)
def holdouts(n: int = N, mapping: str = "u", species: str = "soybean") -> dict:
    """Held-back scan of ``species`` -> holdout_errors with the mean of the other three."""
    names = SCANS[species]
    leaves = library_leaves(species)
    out = {}
    for held in names:
        fit, t = leaves[held]
        train = [leaves[o][1] for o in names if o != held]
        out[held] = holdout_errors(train, fit, t, n, mapping=mapping, seeds=range(5))
    return out


def _table(res: dict) -> str:
    lines = [f"{'held back':16s} {'guide':>7s} {'random':>7s} {'even':>7s} {'oracle':>7s}"]
    for k, r in res.items():
        lines.append(f"{k:16s} {r['guide']:7.3f} {r['random_mean']:7.3f} {r['even']:7.3f} "
                     f"{r['oracle']:7.3f}")
    return "\n".join(lines)


@pytest.mark.parametrize("mapping", ["u", "t"])
def test_holdout_numbers(mapping):
    """The check runs on every held-back soybean leaf and its numbers are sane: RMS errors in
    mm, well below the leaf's z-range, and the points after the initial ring help (on
    average for the guide: on one leaf they can land where they do not)."""
    res = holdouts(N, mapping)
    print(f"\nsoybean, N = {N}, mapping {mapping!r}, RMS error (mm) over all points:\n"
          + _table(res))
    for held, r in res.items():
        assert r["n"] == N and r["n_ring"] == 4
        for key in ("guide", "even", "random_mean", "oracle"):
            assert 0 < r[key] < 0.25 * r["z_range"]
        for key in ("even", "random_mean", "oracle"):
            assert r[key] < 0.9 * r["ring_only"]
    assert (np.mean([r["guide"] for r in res.values()])
            < 0.9 * np.mean([r["ring_only"] for r in res.values()]))


def test_more_guide_points_fit_better():
    g = [np.mean([r["guide"] for r in holdouts(n, "u").values()]) for n in (10, 30, 60)]
    assert g[0] > g[1] > g[2]


def _means(res: dict) -> dict:
    return {k: float(np.mean([r[k] for r in res.values()]))
            for k in ("guide", "random_mean", "even", "oracle")}


@pytest.mark.parametrize("species", ["soybean", "sugar beet"])
def test_guide_beats_random_points(species):
    """Half of the seed's claim: N guide points fit a held-back leaf better than N random
    points (mean over the four held-back leaves; measured soybean 1.28 vs 1.43 mm, sugar
    beet 0.74 vs 0.92 mm). (Sugar beet against even spacing: 0.89 vs 0.84 mm at N = 20,
    0.74 vs 0.71 at 30, 0.651 vs 0.649 at 40, 0.614 vs 0.613 at 50: not a result.)"""
    m = _means(holdouts(N, "u", species))
    assert m["guide"] < 0.95 * m["random_mean"]


@pytest.mark.xfail(strict=True, reason=(
    "the other half of the seed's claim does not hold on the four soybean scans: with N = 30 "
    "and the guide followed relative to each leaf's margin (mapping 'u'), mean RMS over the "
    "held-back leaves was guide 1.28 mm vs evenly spaced 1.11 mm (random 1.43 mm) at the "
    "time of writing; the oracle (the max-error greedy on the held-back leaf's own surface) "
    "got 0.94 mm, so knowing the leaf would help, but the species mean does not describe "
    "it: soybean_ando_3 and _4 are ragged, partly missing blades that no simple axis centres "
    "(their outlines span t = -0.55..0.43 and -0.22..0.74 about the main-axis chord; axes "
    "from the base to the farthest outline point or through the centroid do no better), so "
    "the mean mixes misaligned leaves, and on "
    "soybean_ando_4 the guide's error is 2.0x that of even spacing (1.37 vs 0.69 mm); guides "
    "from the individual leaves' reductions come closer (1.12 mm) but not beyond the spread "
    "of their k-means restarts (benchmarks/explore_guides.py)"))
def test_guide_beats_evenly_spaced_points():
    """The seed's claim in full: better than N evenly spaced points as well."""
    m = _means(holdouts(N, "u"))
    assert m["guide"] < m["even"]


def test_more_locations_than_the_mean_surface_has_are_refused(soy_mean):
    with pytest.raises(ValueError, match=r"n: at most \d+ \(the points the mean surface is "
                       "sampled at"):
        guide_from_template(soy_mean, 100_000)


def test_guide_option_errors_are_usage_errors_as_place_s(tmp_path, capsys):
    """``guide --length -3`` is an option error as ``place --length -3`` is: exit 2, the
    option named, nothing written."""
    from leafsurf.cli import main

    for argv in (["guide", "soybean", "--length", "-3", "-o", str(tmp_path / "g.csv")],
                 ["place", "soybean", "--length", "-3", "-o", str(tmp_path / "p.ply")]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert "argument --length: expected a positive number" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []

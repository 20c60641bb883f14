"""Tests of leafsurf.scans.clean: duplicates, detached fragments, statistical outliers, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from leafsurf.scans.clean import (CleanReport, clean, duplicate_mask, fragment_mask, median_spacing,
                            outlier_mask)
from leafsurf.scans.cloud import PointCloud, read_scan
from leafsurf.scans.synthetic import synthetic_leaf
from common import SCAN_DIR

SCANS = SCAN_DIR
ALL_SCANS = sorted(p.name for p in SCANS.glob("*.xyz"))


@pytest.fixture(scope="module")
def grid_leaf() -> np.ndarray:
    """A cupped ovate leaf sampled on a square grid (spacing about 0.9 units), (m, 3)."""
    return synthetic_leaf("ovate", "cupped", n=2000, grid=True).points


def spacing_of(pts: np.ndarray) -> float:
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def normal_extent(pts: np.ndarray, normal: np.ndarray | None = None) -> float:
    """Extent of ``pts`` along ``normal`` (default: the normal of their best-fit plane)."""
    if normal is None:
        normal = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][2]
    return float(np.ptp(pts @ normal))


def brute_components(pts: np.ndarray, radius: float) -> np.ndarray:
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts),) * 2)
    return connected_components(graph, directed=False)[1]


# --------------------------------------------------------------------------------------------
# median_spacing
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("step", [0.001, 0.5, 250.0])
def test_median_spacing_of_a_grid_is_its_step(step):
    g = np.mgrid[0:20, 0:15, 0:1].reshape(3, -1).T * step + [3.0, -2.0, 7.0]
    assert median_spacing(g) == pytest.approx(step, rel=1e-9)


def test_median_spacing_ignores_exact_duplicates(grid_leaf):
    doubled = np.vstack([grid_leaf, grid_leaf, grid_leaf[:100]])
    assert median_spacing(doubled) == pytest.approx(median_spacing(grid_leaf), rel=1e-12)
    assert median_spacing(PointCloud(grid_leaf)) == median_spacing(grid_leaf)


@pytest.mark.parametrize("pts", [np.zeros((0, 3)), np.ones((1, 3)), np.ones((5, 3))])
def test_median_spacing_needs_two_distinct_points(pts):
    with pytest.raises(ValueError, match="2 distinct"):
        median_spacing(pts)


# --------------------------------------------------------------------------------------------
# duplicates
# --------------------------------------------------------------------------------------------

def test_exact_duplicates_keep_the_first(grid_leaf):
    n = len(grid_leaf)
    pts = np.vstack([grid_leaf, grid_leaf[[5, 9, 5]]])
    keep = duplicate_mask(pts)
    assert keep[:n].all() and not keep[n:].any()
    # the first occurrence in input order wins
    swapped = np.vstack([grid_leaf[[5]], grid_leaf])
    keep = duplicate_mask(swapped)
    assert keep[0] and not keep[6] and keep.sum() == n


def test_near_duplicates_closer_than_the_fraction(grid_leaf):
    s = spacing_of(grid_leaf)
    n = len(grid_leaf)
    near = grid_leaf[:20] + [0.01 * s, 0.0, 0.0]        # 1 % of the spacing: duplicates
    far = grid_leaf[20:40] + [0.0, 0.0, 0.2 * s]       # 20 %: real points
    pts = np.vstack([grid_leaf, near, far])
    keep = duplicate_mask(pts)
    assert keep[:n].all()
    assert not keep[n:n + 20].any()
    assert keep[n + 20:].all()
    # near=0 removes only exact duplicates
    assert duplicate_mask(pts, near=0.0).all()
    assert duplicate_mask(pts, near=0.5).sum() == n


def test_near_duplicate_chain_is_greedy_in_input_order():
    """a - b - c with |ab| = |bc| = 0.03 s < 0.05 s < |ac|: b goes (near kept a), c stays
    (its only near neighbour, b, is gone)."""
    base = synthetic_leaf(n=300, grid=True).points
    s = spacing_of(base)
    a = base[0]
    chain = np.array([a + [0.03 * s, 0, 0], a + [0.06 * s, 0, 0]])
    keep = duplicate_mask(np.vstack([base, chain]), spacing=s)
    assert keep[:len(base)].all()
    assert keep[-2:].tolist() == [False, True]


# --------------------------------------------------------------------------------------------
# fragments
# --------------------------------------------------------------------------------------------

def test_detached_cluster_is_removed(grid_leaf):
    rng = np.random.default_rng(4)
    cluster = rng.normal(size=(60, 3)) * 0.5 + grid_leaf.max(axis=0) + [15.0, 0.0, 0.0]
    pts = np.vstack([grid_leaf, cluster])
    keep = fragment_mask(pts)
    assert keep[:len(grid_leaf)].all() and not keep[len(grid_leaf):].any()


def test_keep_fraction_keeps_both_halves_of_a_split_leaf(grid_leaf):
    left = grid_leaf[grid_leaf[:, 0] < 25.0]
    right = grid_leaf[grid_leaf[:, 0] >= 25.0] + [10.0, 0.0, 0.0]   # a 10-unit scan gap
    pts = np.vstack([left, right])
    only_largest = fragment_mask(pts)
    assert only_largest.sum() == max(len(left), len(right))
    assert fragment_mask(pts, keep_fraction=0.2).all()


def test_fragment_linking_matches_the_full_radius_graph():
    """A dense blob within the link radius of a sparse sheet: every blob point's nearest
    neighbours are in the blob, so only the exact second pass can join the two."""
    rng = np.random.default_rng(7)
    g = np.mgrid[0:30, 0:30, 0:1].reshape(3, -1).T * 1.0
    blob = rng.normal(size=(80, 3)) * 0.01 + [30.5, 10.0, 0.0]    # 1.5 from the edge x=29
    lone = np.array([[50.0, 50.0, 0.0]])
    pts = np.vstack([g, blob, lone])
    for factor in (1.4, 1.6, 3.0):                               # spacing is 1.0
        ref = brute_components(pts, factor)
        sizes = np.bincount(ref)
        expected = sizes[ref] == sizes.max()
        got = fragment_mask(pts, radius_factor=factor, spacing=1.0)
        np.testing.assert_array_equal(got, expected)
    assert fragment_mask(pts, radius_factor=1.6, spacing=1.0)[len(g):-1].all()
    assert not fragment_mask(pts, radius_factor=1.4, spacing=1.0)[len(g):-1].any()


def test_fragment_mask_invariant_under_rigid_motion(grid_leaf):
    rng = np.random.default_rng(1)
    pts = np.vstack([grid_leaf, rng.normal(size=(30, 3)) + [90.0, 0.0, 0.0],
                     rng.normal(size=(5, 3)) * 0.2 + [0.0, 0.0, 30.0]])
    moved = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).apply(pts) + [1e3, -5e2, 42.0]
    np.testing.assert_array_equal(fragment_mask(pts), fragment_mask(moved))
    np.testing.assert_array_equal(outlier_mask(pts), outlier_mask(moved))


# --------------------------------------------------------------------------------------------
# outliers
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["pcl", "mad"])
def test_stray_points_are_outliers_and_the_blade_is_not(grid_leaf, method):
    rng = np.random.default_rng(5)
    lo, hi = grid_leaf.min(axis=0), grid_leaf.max(axis=0)
    stray = rng.uniform(lo, hi, size=(15, 3)) + [0.0, 0.0, 10.0]     # 10 units off the blade
    pts = np.vstack([grid_leaf, stray])
    keep = outlier_mask(pts, method=method)
    assert keep[:len(grid_leaf)].all()
    assert not keep[len(grid_leaf):].any()


def test_floor_protects_the_margin_of_a_clean_leaf(grid_leaf):
    """Without the floor, mean + 3 sd trims the margin of a perfectly clean leaf."""
    assert outlier_mask(grid_leaf).all()
    assert not outlier_mask(grid_leaf, floor=0.0).all()


def test_outlier_method_is_checked(grid_leaf):
    with pytest.raises(ValueError, match="method.*'pcl', 'mad'"):
        outlier_mask(grid_leaf, method="ransac")


def test_tiny_inputs():
    assert outlier_mask(np.zeros((1, 3))).tolist() == [True]
    assert fragment_mask(np.zeros((1, 3))).tolist() == [True]
    assert duplicate_mask(np.zeros((2, 3))).tolist() == [True, False]
    assert duplicate_mask(np.zeros((0, 3))).shape == (0,)


# --------------------------------------------------------------------------------------------
# clean() and its report
# --------------------------------------------------------------------------------------------

def test_clean_report(grid_leaf):
    n = len(grid_leaf)
    pts = np.vstack([grid_leaf, grid_leaf[:4], grid_leaf.mean(0) + [0, 0, 50.0],
                     grid_leaf.max(0) + [0, 0, 5.0] + np.eye(3)[:2] * 0.1])
    cloud = PointCloud(pts, units="mm", source="leaf.xyz")
    out, rep = clean(cloud)
    assert isinstance(rep, CleanReport)
    assert [s.name for s in rep.steps] == ["duplicates", "fragments", "outliers"]
    assert [s.removed for s in rep.steps] == [4, 3, 0]
    assert rep.n_input == len(pts) and rep.n_output == len(out) == n and rep.removed == 7
    np.testing.assert_array_equal(out.points, pts[rep.keep])
    assert out.units == "mm" and out.source == "leaf.xyz"
    text = str(rep)
    assert text.splitlines()[0].startswith(f"cleaning leaf.xyz: {len(pts)} -> {n} points")
    assert "4 exact" in text and "2 detached piece(s) of 2, 1 points" in text and "mm" in text
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["removed"] == 7 and d["steps"][1]["params"]["radius_factor"] == 4.0
    assert d["steps"][1]["params"]["dropped_sizes"] == [2, 1]
    assert d["spacing"] == pytest.approx(median_spacing(grid_leaf))


def test_clean_steps_can_be_switched_off(grid_leaf):
    pts = np.vstack([grid_leaf, grid_leaf[:4]])
    out, rep = clean(pts, duplicates=False, outliers=False, fragments=False)
    assert len(out) == len(pts) and rep.removed == 0
    assert all(not s.enabled and s.removed == 0 and "skipped" in s.reason for s in rep.steps)
    out, rep = clean(pts, fragments=False, outliers=False)
    assert rep.steps[0].removed == 4 and len(out) == len(grid_leaf)


def test_clean_passes_options_to_the_steps(grid_leaf):
    far = grid_leaf[:30] + [0.0, 0.0, 3.0]           # a parallel sheet 3 units above
    pts = np.vstack([grid_leaf, far])
    s = median_spacing(grid_leaf)
    _, rep = clean(pts, radius_factor=2.0 / s)      # link radius 2 < 3: the sheet goes
    assert rep.steps[1].removed == 30
    _, rep = clean(pts, radius_factor=4.0 / s, method="mad", k=6, n_sigma=4.0, near=0.01)
    assert rep.steps[1].removed == 0
    assert rep.steps[2].params["k"] == 6 and rep.steps[0].params["near"] == 0.01
    with pytest.raises(TypeError, match="unknown option.*radius\\b"):
        clean(pts, radius=1.0)


# --------------------------------------------------------------------------------------------
# real scans
# --------------------------------------------------------------------------------------------

def test_soybean_ando_4_stray_points_removed():
    """Stray points stretch soybean_ando_4 along its plane normal from about 14 to 125 mm."""
    cloud = read_scan(SCANS / "soybean_ando_4.xyz", units="mm")
    normal = np.linalg.svd(cloud.points - cloud.centroid, full_matrices=False)[2][2]
    before = normal_extent(cloud.points, normal)
    out, rep = clean(cloud)
    after_same = normal_extent(out.points, normal)
    after_own = normal_extent(out.points)
    assert before > 100.0                                   # measured 124.8 mm
    assert before / after_same > 5.0 and before / after_own > 5.0   # measured 9.2
    assert rep.removed < 0.01 * len(cloud)                  # measured 4 of 3665
    worst = np.argmax(np.abs((cloud.points - cloud.centroid) @ normal))
    assert not rep.keep[worst]


def test_soybean_ando_2_detached_cluster_removed_blade_kept():
    """SOURCES.md: a small detached cluster about 30 mm from the blade. It is two pieces,
    46 points around (15.2, 3.6, 128.3) and 11 around (-18.3, -18.4, 123.9), both more than
    4 mm from the blade."""
    cloud = read_scan(SCANS / "soybean_ando_2.xyz", units="mm")
    pts = cloud.points
    in_a = np.linalg.norm(pts - [15.2, 3.6, 128.3], axis=1) < 4.5
    in_b = np.linalg.norm(pts - [-18.3, -18.4, 123.9], axis=1) < 3.0
    assert (in_a.sum(), in_b.sum()) == (46, 11)
    cluster = in_a | in_b
    blade = ~cluster
    gap = cKDTree(pts[blade]).query(pts[cluster])[0].min()
    assert gap > 4.0                                         # measured 4.23 mm
    assert np.linalg.norm(pts[in_a].mean(0) - pts[blade].mean(0)) > 25.0
    out, rep = clean(cloud)
    assert not rep.keep[cluster].any()
    assert rep.keep[blade].mean() > 0.99                     # measured 5925 of 5930
    assert rep.steps[1].removed >= 57


@pytest.mark.parametrize("name", ALL_SCANS)
def test_cleaning_real_scans_is_gentle(name):
    """On every shared scan the defaults remove little (measured at most 2.4 %,
    sugarbeet_ando_2, whose thin sparse petiole goes) and leave essentially one piece (on
    sugarbeet_ando_4 the outlier step takes the sparse points bridging a 42-point strip of
    the margin, which is why fragments are removed *before* outliers: the strip stays)."""
    cloud = read_scan(SCANS / name)
    out, rep = clean(cloud)
    assert rep.removed < 0.03 * len(cloud)
    if name.startswith(("soybean_ando", "sugarbeet_ando")):
        assert rep.steps[0].removed == 0                     # no duplicates in these files
    else:
        # the 4dplantreg files repeat a few float32 points (maize leaf1: 115 exact, 25 near
        # duplicates of 86,050)
        assert rep.steps[0].removed < 0.002 * len(cloud)
    labels = brute_components(out.points, 4.0 * rep.spacing)
    sizes = np.bincount(labels)
    assert sizes.max() > 0.97 * len(out)


# --------------------------------------------------------------------------------------------
# the shared neighbour query (one tree and one query for every step) against the plain paths
# --------------------------------------------------------------------------------------------

def _steps_one_by_one(pts: np.ndarray, near=0.05, radius_factor=4.0, keep_fraction=1.0,
                      k=8) -> np.ndarray:
    """The cleaning as its three public steps, each with its own tree and query (the
    duplicates by scipy's ``query_pairs``), the spacing of the input: the keep-mask."""
    spacing = median_spacing(pts)
    index = np.arange(len(pts))
    index = index[duplicate_mask(pts, near=near, spacing=spacing)]
    index = index[fragment_mask(pts[index], radius_factor=radius_factor, spacing=spacing,
                                keep_fraction=keep_fraction)]
    index = index[outlier_mask(pts[index], k=k)]
    keep = np.zeros(len(pts), bool)
    keep[index] = True
    return keep


@pytest.mark.parametrize("name", ["maize_4dplantreg_0313_leaf3", "soybean_ando_2",
                                  "sugarbeet_ando_1", "tomato_4dplantreg_0306_cotyledonA"])
@pytest.mark.parametrize("opts", [{}, {"near": 0.5}, {"radius_factor": 1.2, "keep_fraction": 0.0}])
def test_shared_query_keeps_the_rows_of_the_separate_steps(name, opts):
    """Every step removes points on some of these (up to 2,547 duplicates with near=0.5,
    fragments at radius 1.2): the shared query, cut down after each step, gives the same
    rows as three separate trees; and the report's lists are a fresh query of the cleaned
    cloud (distances bit for bit, indices up to neighbours at equal distances)."""
    pts = read_scan(SCANS / f"{name}.xyz").points
    cloud, report = clean(pts, **opts)
    np.testing.assert_array_equal(report.keep, _steps_one_by_one(pts, **opts))
    d0, i0 = cKDTree(cloud.points).query(cloud.points, k=14)   # (14: ties with the 14th)
    d1, i1 = report.knn
    np.testing.assert_array_equal(d1, d0[:, :13])
    swapped = np.flatnonzero((i1 != i0[:, :13]).any(axis=1))
    tied = np.flatnonzero((np.diff(d0, axis=1) == 0).any(axis=1))
    assert np.all(np.isin(swapped, tied))


def test_shared_query_of_a_large_cloud_with_duplicates_and_fragments():
    """Above the grid-order threshold (30,000 points in random order), with near-duplicates,
    a detached cluster and strays: the same rows as the separate steps."""
    rng = np.random.default_rng(5)
    leaf = synthetic_leaf("ovate", "cupped", n=30_000, noise=0.02, seed=2).points
    dup = leaf[rng.choice(len(leaf), 300, replace=False)] + rng.normal(size=(300, 3)) * 1e-4
    blob = rng.normal(size=(200, 3)) * 0.2 + leaf.max(axis=0) + 5.0
    stray = leaf[rng.choice(len(leaf), 20)] + [0.0, 0.0, 3.0]
    pts = np.vstack([leaf, dup, blob, stray])[rng.permutation(len(leaf) + 520)]
    cloud, report = clean(pts)
    assert report.steps[0].removed >= 290 and report.steps[1].removed >= 200
    np.testing.assert_array_equal(report.keep, _steps_one_by_one(pts))
    np.testing.assert_array_equal(report.knn[0], cKDTree(cloud.points).query(cloud.points, k=13)[0])


def test_fragment_components_equal_scipys_labels():
    """The union-find labels are scipy's connected_components labels of the radius graph,
    numbered alike (by each component's smallest index), on a sheet with detached pieces."""
    from leafsurf.scans.clean import _components

    rng = np.random.default_rng(3)
    g = np.mgrid[0:40, 0:40, 0:1].reshape(3, -1).T * 1.0
    pieces = [rng.normal(size=(m, 3)) * 0.3 + c for m, c in
              ((50, [60, 5, 0]), (7, [-20, 0, 0]), (1, [0, 80, 0]), (300, [20, 20, 9]))]
    pts = np.vstack([pieces[0], g, *pieces[1:]])[rng.permutation(1600 + 358)]
    for radius in (1.0, 1.5, 4.0):
        np.testing.assert_array_equal(_components(pts, radius), brute_components(pts, radius))


def _float32_utm_ply(path) -> str:
    """soybean_ando_1 in metres at UTM offsets, stored as float32 (as many exporters do):
    x keeps 2 distinct values, the cleaning's duplicates leave a line."""
    import plyfile

    pts = np.loadtxt(SCAN_DIR / "soybean_ando_1.xyz") * 1e-3 + [500000.0, 4649776.0, 120.0]
    vertex = np.empty(len(pts), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    for i, c in enumerate("xyz"):
        vertex[c] = pts[:, i]
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(path))
    return str(path)


def test_cleaning_failure_names_float32_precision_and_the_option(tmp_path, capsys):
    """What the cleaning left is a line because float32 at 4.65e6 m is 0.5 m apart: said,
    with the way out in the caller's words (clean=False in Python, --no-clean in the CLI);
    float32 coordinates near the origin are not blamed."""
    from leafsurf import FittingError
    from leafsurf.cli import main
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.scans.cloud import float32_note

    path = _float32_utm_ply(tmp_path / "utm.ply")
    with pytest.raises(FittingError) as err:
        fit_leaf(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: after cleaning (2450 of 3471 points removed): all 1021 "
                          "points are collinear")
    assert "the coordinates are float32 values (about 7 significant digits), which 4.65e+06 " \
           "from the origin are 0.5 apart" in msg
    assert msg.endswith("; try clean=False") and "--no-clean" not in msg
    assert main(["fit", path]) == 1
    err = capsys.readouterr().err
    assert "float32 values" in err and err.rstrip().endswith("; try --no-clean")
    assert "clean=False" not in err
    near = np.loadtxt(SCAN_DIR / "soybean_ando_1.xyz").astype(np.float32).astype(float)
    assert float32_note(near) == "" and float32_note(near[:, [0, 0, 0]]) == ""


def test_too_few_points_message_mentions_cleaning_only_when_it_ran(tmp_path):
    from leafsurf import FittingError
    from leafsurf.fitting.fit import fit_leaf

    pts = np.loadtxt(SCAN_DIR / "soybean_ando_1.xyz")[::115][:12]
    with pytest.raises(FittingError, match=r"only \d+ points to fit \(after the outline\)"):
        fit_leaf(pts, clean=False)
    with pytest.raises(FittingError, match=r"only \d+ points to fit \(after cleaning and the "
                                           r"outline\)"):
        fit_leaf(pts)


def test_step_options_of_the_wrong_kind_are_named(grid_leaf):
    """(n_sigma=-1 or keep_fraction=2 were used as given; k='a' failed in int()'s words)"""
    from leafsurf import OptionError

    for kw, message in ((dict(n_sigma=-1), "n_sigma: expected a finite number > 0, got -1"),
                        (dict(k="a"), "k: expected an integer >= 1, got 'a'"),
                        (dict(keep_fraction=2), r"keep_fraction: expected a finite number in "
                         r"\[0, 1\], got 2"),
                        (dict(near=-1.0), "near: expected a finite number >= 0, got -1.0"),
                        (dict(floor="x"), "floor: expected a number, got 'x'")):
        with pytest.raises(OptionError, match=message):
            clean(grid_leaf, **kw)

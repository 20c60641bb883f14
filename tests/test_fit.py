"""Tests of leafsurf.fitting.fit: the whole pipeline on the shared scans, the fit file, the mesh.

Every height-field scan fits at 5 % and 1 % with LIN and CUB within its bound (checked
independently by evaluating the saved surface at the fitted points), the folded sugar beets
are refused, the fit interpolates its vertices, and the fit file round-trips exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json

import numpy as np
import pytest

from common import (FOLDED_SCANS, HEIGHT_FIELD_SCANS, SCAN_DIR, default_fit, leaf_in_3d,
                    random_rotation, scan_path)
from leafsurf import FittingError, FormatError, LeafsurfError, OptionError, read_scan
from leafsurf.fitting.fit import FIT_VERSION, LeafFit, fit_leaf, load_fit, merge_duplicates, parse_accuracy
from leafsurf.scans.cloud import PointCloud


#: fit_leaf is gaining a ``frame=`` option (plane or midrib); ask for the plane where it exists
PLANE = {"frame": "plane"} if "frame" in inspect.signature(fit_leaf).parameters else {}
#: the seed's pipeline: plane frame, maximum error over the raw points
SEED = {"rule": "max", **PLANE}


@functools.lru_cache(maxsize=None)
def _fit(name, method, accuracy, initial=None):
    return fit_leaf(scan_path(name), method=method, accuracy=accuracy, initial=initial,
                    **SEED)


def _data_errors(fit: LeafFit) -> np.ndarray:
    """|z - f(x, y)| of the fitted points, from the fit's own (rebuilt) surface (points
    outside its triangulation at their projection onto it)."""
    d = fit.data
    return np.abs(d[:, 2] - fit(d[:, 0], d[:, 1]))


# --------------------------------------------------------------------------- the shared scans
@pytest.mark.parametrize("accuracy", ["5%", "1%"])
@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("name", HEIGHT_FIELD_SCANS)
def test_height_field_scans_fit_within_accuracy(name, method, accuracy):
    fit = _fit(name, method, accuracy)
    s = fit.stats
    acc = parse_accuracy(accuracy)
    assert s["converged"]
    assert s["z_range"] == pytest.approx(np.ptp(fit.data[:, 2]))
    assert s["threshold"] == pytest.approx(acc * s["z_range"])
    assert s["n_initial"] == fit.n_initial >= 3
    assert s["n_initial"] < s["n_points"] < s["n_scan_points"] == len(fit.data)
    e = _data_errors(fit)
    # the fit is defined at every fitted point (those outside its triangulation measured at
    # their projection onto it) and its errors there are the fit's statistics
    assert np.isfinite(e).all()
    assert np.sqrt(np.mean(e ** 2)) == pytest.approx(s["rms_error"], rel=1e-2)
    # the bound, for every point (only those the triangulation covers if some outer points
    # could not be inserted)
    d = fit.data
    covered = np.isfinite(fit.surface(d[:, 0], d[:, 1]))
    assert np.count_nonzero(~covered) <= s["n_outside"]
    assert np.max(e if s["n_blocked"] == 0 else e[covered]) / s["z_range"] <= acc * (1 + 1e-9)
    if s["n_blocked"] == 0:
        assert s["max_error"] <= s["threshold"]
    assert s["rms_error"] > 0 and s["p99_error"] <= s["max_error"]
    assert fit.method == method and fit.accuracy == acc and fit.rule == "max"


def test_finer_accuracy_needs_more_points():
    for name in HEIGHT_FIELD_SCANS:
        for method in ("lin", "cub"):
            assert _fit(name, method, "1%").n_points > _fit(name, method, "5%").n_points


@pytest.mark.parametrize("name", FOLDED_SCANS)
def test_folded_scans_raise(name):
    with pytest.raises(FittingError, match="folds") as info:
        fit_leaf(scan_path(name), accuracy="5%", **PLANE)
    assert name in str(info.value)


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("name", ["soybean_ando_1", "sugarbeet_ando_1"])
def test_fit_is_exact_at_every_vertex(name, method):
    fit = _fit(name, method, "1%")
    v = fit.vertices
    np.testing.assert_allclose(fit(v[:, 0], v[:, 1]), v[:, 2], rtol=0,
                               atol=1e-12 * fit.stats["z_range"])
    np.testing.assert_allclose(fit(v[:, :2]), v[:, 2], rtol=0, atol=1e-12 * fit.stats["z_range"])


def test_vertices_are_scan_rows():
    fit = _fit("soybean_ando_4", "lin", "5%")
    scan = read_scan(scan_path("soybean_ando_4")).points
    got = fit.to_scan(fit.vertices)
    ref = scan[fit.vertex_source_index]
    dist = np.linalg.norm(got - ref, axis=1)
    # same point up to the 2**-20 snapping of (x, y) (and the mean height of merged duplicates)
    assert np.median(dist) < 1e-5 * np.ptp(scan, axis=0).max()
    assert dist.max() < fit.extra["spacing"]
    assert len(np.unique(fit.vertex_source_index)) == fit.n_points


def test_triangles_are_ccw_and_index_vertices():
    fit = _fit("soybean_ando_3", "cub", "5%")
    t = fit.triangles
    assert t.min() == 0 and t.max() == fit.n_points - 1
    p = fit.vertices[t, :2]
    cross = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    assert np.all(cross > 0)
    assert fit.gradients.shape == (fit.n_points, 2) and np.isfinite(fit.gradients).all()
    assert _fit("soybean_ando_3", "lin", "5%").gradients is None


# --------------------------------------------------------------------------- fit file
@pytest.mark.parametrize("method", ["lin", "cub"])
def test_save_load_round_trip(tmp_path, method):
    fit = _fit("soybean_ando_1", method, "5%")
    path = tmp_path / "leaf.json"
    fit.save(path)
    back = load_fit(path)
    for name in ("vertices", "triangles", "vertex_source_index", "outline"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fit, name))
        assert getattr(back, name).dtype == getattr(fit, name).dtype
    if method == "cub":
        np.testing.assert_array_equal(back.gradients, fit.gradients)
    else:
        assert back.gradients is None
    for name in ("origin", "axes", "singular_values"):
        np.testing.assert_array_equal(getattr(back.frame, name), getattr(fit.frame, name))
    for name in ("n_points", "max_error", "rms_error", "p99_n_points", "p99_error"):
        np.testing.assert_array_equal(getattr(back.history, name), getattr(fit.history, name))
    assert back.stats == fit.stats
    assert (back.method, back.rule, back.accuracy, back.n_initial, back.units, back.source) == \
        (fit.method, fit.rule, fit.accuracy, fit.n_initial, fit.units, fit.source)
    assert back.cleaning == fit.cleaning and back.extra == fit.extra
    # the same surface, in the frame and in scan coordinates
    rng = np.random.default_rng(0)
    lo, hi = fit.outline.min(axis=0), fit.outline.max(axis=0)
    q = rng.uniform(lo, hi, size=(3000, 2))
    np.testing.assert_array_equal(back(q[:, 0], q[:, 1]), fit(q[:, 0], q[:, 1]))
    assert np.isfinite(fit(q[:, 0], q[:, 1])).sum() > 1000
    np.testing.assert_array_equal(back.to_scan(back.vertices), fit.to_scan(fit.vertices))
    # saving again gives the same file
    path2 = tmp_path / "again.json"
    back.save(path2)
    assert json.loads(path2.read_text()) == json.loads(path.read_text())


@pytest.fixture(scope="module")
def fit_dict():
    return _fit("soybean_ando_1", "lin", "5%").to_dict()


def _write(tmp_path, obj, name="f.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def test_load_other_version(tmp_path, fit_dict):
    p = _write(tmp_path, {**fit_dict, "version": FIT_VERSION + 1})
    with pytest.raises(FormatError, match=rf"version {FIT_VERSION + 1}") as info:
        load_fit(p)
    assert str(p) in str(info.value)


@pytest.mark.parametrize("content", [{"a": 1}, [1, 2, 3], {"format": "leafsurf-template", "version": 1}])
def test_load_non_fit_json(tmp_path, content):
    with pytest.raises(FormatError, match="not a leafsurf fit file"):
        load_fit(_write(tmp_path, content))


@pytest.mark.parametrize("field", ["triangles", "vertices", "frame", "n_initial", "history"])
def test_load_missing_field(tmp_path, fit_dict, field):
    d = dict(fit_dict)
    del d[field]
    with pytest.raises(FormatError, match=rf"missing field\(s\) {field}"):
        load_fit(_write(tmp_path, d))


def test_load_malformed_and_missing(tmp_path, fit_dict):
    with pytest.raises(FormatError, match="not JSON"):
        load_fit(_write(tmp_path, "{not json"))
    with pytest.raises(FormatError, match="no such file"):
        load_fit(tmp_path / "absent.json")
    d = dict(fit_dict)
    d["history"] = {"n_points": [1]}
    with pytest.raises(FormatError, match="malformed fit file: no field 'max_error'"):
        load_fit(_write(tmp_path, d))


@pytest.mark.parametrize("change, message", [
    ({"method": "quad"}, "method 'quad' is not one of lin, cub"),
    ({"triangles": [[0, 1, 10 ** 6]]}, "triangles index vertices outside 0"),
    ({"method": "cub", "gradients": None}, r"a CUB fit needs gradients of shape \("),
    ({"n_initial": 1}, "n_initial 1 is not in 3"),
    ({"units": "furlong"}, "units 'furlong' is not a length unit"),
    ("null vertex", r"non-finite \(null, NaN or inf\) vertex coordinates"),
    ("short axes", r"frame: axes of shape \(1, 3\), expected a finite 3 x 3 matrix"),
    ("skew axes", "frame: axes are not orthonormal"),
])
def test_a_fit_file_that_contradicts_itself_fails_when_read(tmp_path, fit_dict, change,
                                                            message):
    """Not later, at the first evaluation, with a message about arrays."""
    if isinstance(change, str):
        d = json.loads(json.dumps(fit_dict))
        if change == "null vertex":
            d["vertices"][0][2] = None
        else:
            d["frame"]["axes"] = ([[1, 0, 0]] if change == "short axes"
                                  else [[1, 0, 0], [1, 1, 0], [0, 0, 1]])
        change = d
    with pytest.raises(FormatError, match=f"f.json: malformed fit file: {message}"):
        load_fit(_write(tmp_path, {**fit_dict, **change}))



@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(frame=5), r"frame: expected an object \(JSON \{...\}\), got 5"),
    (lambda d: d["frame"].update(kind="cone"), "frame: unknown kind 'cone'"),
    (lambda d: d.update(triangles=[[a + 0.5 for a in t] for t in d["triangles"]]),
     "triangles: expected whole numbers"),
    (lambda d: d.update(triangles=[[0, 0, 1]] + d["triangles"]),
     r"triangles: 1 degenerate \(zero-area\) triangle"),
    (lambda d: d.update(vertices=[v[:2] for v in d["vertices"]]),
     r"vertices: expected shape \(n, 3\), got \(\d+, 2\)"),
    (lambda d: d.update(vertex_source_index=[i + 0.5 for i in d["vertex_source_index"]]),
     "vertex_source_index: expected whole numbers"),
    (lambda d: d.update(n_initial=3.7), "n_initial: expected an integer, got 3.7"),
    (lambda d: d.update(accuracy="1%"), 'accuracy: expected a number, got "1%"'),
    (lambda d: d.update(accuracy=-1), r"accuracy -1.0 is not a fraction of the z-range"),
    (lambda d: d.update(outline=d["outline"][:2]), "outline: need at least 3 points"),
    (lambda d: d["vertices"][0].__setitem__(0, 1e308), r"vertex coordinates up to 1e\+308"),
    (lambda d: d["history"].update(n_points=[1]), "history: n_points, max_error and rms_error"),
    (lambda d: d.update(stats=[]), "stats: expected an object"),
])
def test_a_fit_file_of_wrong_types_or_shapes_fails_when_read(tmp_path, fit_dict, change,
                                                            message):
    """(a flat list of vertices was reshaped, float indices truncated, a huge coordinate or
    a degenerate triangle accepted and failing at the first use, a frame that is no object
    a raw AttributeError)"""
    d = json.loads(json.dumps(fit_dict))
    change(d)
    with pytest.raises(FormatError, match=f"f.json: malformed fit file: {message}"):
        load_fit(_write(tmp_path, d))

# --------------------------------------------------------------------------- mesh
MESHES = [("lin", None), ("lin", 2), ("cub", None), ("cub", 3)]
def test_lin_mesh_is_the_triangulation_in_scan_coordinates():
    import trimesh

    fit = _fit("soybean_ando_1", "lin", "5%")
    mesh = fit.mesh()
    assert isinstance(mesh, trimesh.Trimesh)
    np.testing.assert_array_equal(mesh.faces, fit.triangles)
    np.testing.assert_allclose(mesh.vertices, fit.to_scan(fit.vertices), atol=1e-12)
    assert mesh.area == pytest.approx(_surface_area(fit), rel=1e-9)
    scan = read_scan(scan_path("soybean_ando_1")).points
    np.testing.assert_allclose(mesh.bounds, [scan.min(axis=0), scan.max(axis=0)],
                               atol=0.05 * np.ptp(scan, axis=0).max())


@pytest.mark.parametrize("method, resolution", MESHES)
def test_mesh_vertices_lie_on_the_surface(method, resolution):
    fit = _fit("soybean_ando_1", method, "5%")
    mesh = fit.mesh(resolution=resolution)
    r = resolution or (1 if method == "lin" else 4)
    assert len(mesh.faces) == r * r * len(fit.triangles)
    v = mesh.vertices[np.isfinite(mesh.vertices).all(axis=1)]
    local = fit.frame.to_local(v)
    h = fit(local[:, 0], local[:, 1])
    ok = np.isfinite(h)
    assert ok.mean() > 0.95
    np.testing.assert_allclose(local[ok, 2], h[ok], atol=1e-9 * fit.stats["z_range"])
    # the rest fell a rounding outside the outline (they are on it)
    import shapely
    bnd = shapely.Polygon(fit.outline).exterior
    hull = shapely.MultiPolygon([shapely.Polygon(t) for t in fit.vertices[fit.triangles, :2]]).boundary
    d = shapely.distance(hull, shapely.points(local[~ok, :2]))
    assert np.all(d < 1e-9 * bnd.length)


@pytest.mark.parametrize("method, resolution", MESHES)
def test_mesh_has_no_nan_vertices(method, resolution):
    """Regression: subdivision points on outline edges fell a rounding outside the
    triangulation and came out NaN (46 of 52050 vertices, CUB 5 % of soybean_ando_1)."""
    fit = _fit("soybean_ando_1", method, "5%")
    mesh = fit.mesh(resolution=resolution)
    assert np.isfinite(mesh.vertices).all()
    assert np.isfinite(mesh.area)
    # a cubic bulges a little beyond its triangles' plane: a few % more area
    assert mesh.area == pytest.approx(_surface_area(fit), rel=0.02 if method == "lin" else 0.05)


def _surface_area(fit):
    p = fit.to_scan(fit.vertices)[fit.triangles]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()


# --------------------------------------------------------------------------- initial points
@pytest.mark.parametrize("initial", [17, "17", ("count", 17)])
def test_initial_by_count(initial):
    fit = fit_leaf(scan_path("soybean_ando_1"), accuracy="5%", initial=initial, **SEED)
    assert fit.n_initial == 17 and fit.stats["n_initial"] == 17
    assert fit.stats["converged"]


def test_initial_by_user_indices():
    first = _fit("soybean_ando_4", "lin", "5%")
    rows = first.vertex_source_index[: first.n_initial].tolist()
    again = fit_leaf(scan_path("soybean_ando_4"), method="cub", accuracy="1%", initial=rows, **SEED)
    assert again.n_initial == first.n_initial
    np.testing.assert_array_equal(again.vertex_source_index[: again.n_initial], rows)
    np.testing.assert_allclose(again.vertices[: again.n_initial], first.vertices[: first.n_initial])
    # in reverse (clockwise) order too: the ring is re-oriented
    rev = fit_leaf(scan_path("soybean_ando_4"), accuracy="5%", initial=rows[::-1], **SEED)
    assert rev.n_initial == first.n_initial
    assert set(rev.vertex_source_index[: rev.n_initial].tolist()) == set(rows)


def test_initial_indices_not_in_the_fit():
    rows = _fit("soybean_ando_4", "lin", "5%").vertex_source_index[:10].tolist()
    # a row past the end of the file is named as such, before any work
    with pytest.raises(OptionError, match=r"\[10000000\] are not rows of the scan \(it has "):
        fit_leaf(scan_path("soybean_ando_4"), accuracy="5%", initial=rows + [10 ** 7])
    # a row of the file that the fit merged away (an exact duplicate of row 0)
    points = read_scan(scan_path("soybean_ando_4")).points
    doubled = np.vstack([points, points[:1]])
    with pytest.raises(FittingError, match="not among the fitted points"):
        fit_leaf(doubled, accuracy="5%", initial=rows[:3] + [len(points)])
    with pytest.raises(ValueError, match="initial"):
        fit_leaf(scan_path("soybean_ando_4"), accuracy="5%", initial="many")


# --------------------------------------------------------------------------- accuracy
@pytest.mark.parametrize("bad", ["0%", "150%", "abc", 0, -0.1, 1.5, "", "nan"])
def test_bad_accuracy(bad):
    with pytest.raises(ValueError, match="accuracy"):
        parse_accuracy(bad)
    with pytest.raises(ValueError, match="accuracy"):
        fit_leaf(scan_path("soybean_ando_1"), accuracy=bad)


@pytest.mark.parametrize("value, expected", [("1%", 0.01), ("0.01", 0.01), (0.01, 0.01),
                                             (" 5 % ".replace(" ", ""), 0.05), ("100%", 1.0),
                                             (0.25, 0.25), ("30%", 0.3)])
def test_parse_accuracy(value, expected):
    assert parse_accuracy(value) == pytest.approx(expected)


@pytest.mark.parametrize("bare, percent", [("0.5", "50%"), ("1", "100%"), (1, "100%"),
                                           ("5", "500%")])
def test_a_bare_accuracy_that_reads_as_a_percentage_is_refused(bare, percent):
    """``--accuracy 1`` would be 100 % of the z-range (a fraction): a user who typed it
    meant 1 %, so it is refused with both readings spelled out."""
    with pytest.raises(ValueError, match=f"would be {percent}; write '{bare}%'"):
        parse_accuracy(bare)


def test_bad_method_and_rule():
    with pytest.raises(ValueError, match="method"):
        fit_leaf(scan_path("soybean_ando_1"), method="spline")
    with pytest.raises(ValueError, match="rule"):
        fit_leaf(scan_path("soybean_ando_1"), rule="mean")


# --------------------------------------------------------------------------- synthetic leaves
@pytest.mark.parametrize("rule", ["rms", "p99"])
def test_other_rules_on_a_scan(rule):
    fit = fit_leaf(scan_path("soybean_ando_1"), accuracy="1%", rule=rule, **PLANE)
    s = fit.stats
    assert s["converged"]
    assert s[f"{rule}_error"] <= s["threshold"]
    assert fit.n_points < _fit("soybean_ando_1", "lin", "1%").n_points


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("height", ["cupped", "grooved", "saddle"])
def test_synthetic_leaf_in_scanner_frame(height, method):
    rng = np.random.default_rng(4)
    pts = leaf_in_3d("ovate", height, 3000, seed=6, rotation=random_rotation(rng), offset=[5, 5, 5])
    fit = fit_leaf(pts, method=method, accuracy="1%", units="mm", **SEED)
    s = fit.stats
    assert s["converged"] and fit.units == "mm"
    e = _data_errors(fit)
    assert np.nanmax(e) <= s["threshold"] * (1 + 1e-9)
    # the fitted mesh lies on the leaf: every mesh vertex is a (snapped) scan point for LIN
    if method == "lin":
        v = fit.mesh().vertices
        d = np.min(np.linalg.norm(v[:, None, :] - pts[fit.vertex_source_index][None, :, :], axis=2), axis=1)
        assert d.max() < 1e-4


@pytest.mark.parametrize("method", ["lin"])
def test_lin_on_a_tilted_plane_needs_no_insertion(method):
    """Regression: a planar leaf's z-range in its own frame is rounding noise, so the
    threshold has a floor (tol.degenerate x extent) instead of keeping most points."""
    pts = leaf_in_3d("ovate", "tilted", 3000, seed=2)
    fit = fit_leaf(pts, method=method, accuracy="1%", initial="tol:0", **SEED)
    assert fit.stats["n_outside"] == 0
    assert fit.n_points == fit.n_initial


def test_flat_leaf_in_its_plane_needs_no_insertion():
    pts = leaf_in_3d("ovate", "flat", 3000, seed=2)
    fit = fit_leaf(pts, accuracy="1%", initial="tol:0", **SEED)
    assert fit.n_points == fit.n_initial


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("shape", ["flat", "tilted"])
def test_exactly_planar_leaf_with_the_default_rule(method, shape):
    """Regression: a leaf with z exactly 0 (z-range 0, noise 0) divided by zero in the
    denoiser, and the compact fit's reweighting turned an exact fit's zero residuals into
    NaN weights. Default rule: the ring alone, no error."""
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(300, 2)) * [20.0, 8.0]
    z = np.zeros(300) if shape == "flat" else 0.3 * xy[:, 0] - 0.1 * xy[:, 1] + 2.0
    fit = fit_leaf(np.column_stack([xy, z]), method=method, accuracy="1%")
    assert fit.n_points == fit.n_initial
    assert fit.stats["max_error"] <= 1e-9 * 40
    assert fit.extra["noise"]["sigma"] <= 1e-9 * 40


@pytest.mark.parametrize("factor", [1e-3, 1e-6])
def test_fit_does_not_depend_on_the_scan_units(factor):
    """A scan in metres (or km) fits as in mm. Regression: HiGHS's tolerances are absolute
    (1e-7), so the LIN fit's linear programs on heights ~1e-5 needed 218 points instead of
    125; they are scaled to unit size now (approximate.lp_scale)."""
    from leafsurf import read_scan

    ref = default_fit("soybean_ando_1", "lin")
    pts = read_scan(scan_path("soybean_ando_1")).points * factor
    fit = fit_leaf(pts, method="lin", accuracy="1%")
    assert fit.n_points == ref.n_points
    assert fit.stats["rms_3d_over_spacing"] == pytest.approx(
        ref.stats["rms_3d_over_spacing"], rel=0.01)


def test_merge_duplicates_takes_mean_height():
    xy = np.array([[0.0, 0], [1, 0], [0, 1], [1, 0], [1, 1e-13]])
    z = np.array([1.0, 2, 3, 4, 6])
    mxy, mz, first = merge_duplicates(xy, z)
    np.testing.assert_array_equal(first, [0, 1, 2])
    np.testing.assert_allclose(mz, [1.0, 4.0, 3.0])
    np.testing.assert_array_equal(mxy, xy[[0, 1, 2]])


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_leaf_with_duplicated_points_fits(method):
    """Repeated coordinates (exact copies, and same (x, y) with another height) are merged to
    their mean height before the triangulation; the fit neither crashes nor loses the leaf."""
    from leafsurf.scans.synthetic import synthetic_leaf

    leaf = synthetic_leaf("lobed", "cupped", n=3000, grid=True, seed=1)
    pts = leaf.points
    rng = np.random.default_rng(0)
    dup = pts[rng.choice(len(pts), 600, replace=False)]
    other = dup[:300].copy()
    other[:, 2] += 0.05
    scan = np.vstack([pts, dup, other])
    fit = fit_leaf(scan, method=method, accuracy="1%", rule="max", clean=False, frame="plane")
    assert fit.stats["greedy_converged"]
    # the exact copies merge; a copy 0.05 higher in the scan's z is a hair off in the leaf's
    # own (tilted) frame and stays a point of its own
    assert fit.extra["n_merged"] >= 600
    assert len(pts) <= fit.stats["n_scan_points"] <= len(pts) + 300


@pytest.mark.parametrize("initial, why", [
    ("tol:-1", "tolerance >= 0"), ("tol:", "no tolerance number"), ("0", "at least 3"),
    (("count", 2), "at least 3"), (("tolerance", float("nan")), "finite"),
    (("count", None), "no count number"), (True, "not one of its forms"),
    ([4, 7], "fewer than 3"), ({"a": 1}, "not one of its forms")])
def test_bad_initial_points_are_refused_before_the_work(initial, why):
    """``initial`` is checked up front: an OptionError naming the option and what is wrong
    (these raised a bare ValueError from the outline's simplification, found by
    tests/test_properties.py)."""
    from leafsurf._errors import OptionError
    from leafsurf.fitting.fit import parse_initial

    with pytest.raises(OptionError, match=f"initial: .*{why}"):
        parse_initial(initial)
    with pytest.raises(OptionError, match="initial: "):
        fit_leaf(np.zeros((2, 3)), initial=initial)     # (no scan could be fitted: not read)


def test_the_fit_is_a_scipy_style_callable_over_its_whole_outline():
    """``fit(x, y)``, ``fit((x, y))`` (scipy's tuple) and ``fit(xy)`` agree; between the
    triangulation and the outline (the margin the initial ring cuts off) the height is the
    triangulation's boundary's, NaN only outside the outline; the repr is one line."""
    fit = _fit("soybean_ando_1", "cub", "1%")
    x, y = fit.data[:, 0], fit.data[:, 1]
    z = fit(x, y)
    np.testing.assert_array_equal(fit((x, y)), z)
    np.testing.assert_array_equal(fit(fit.data[:, :2]), z)
    assert fit((x[:2], y[:2])).shape == (2,)
    margin = np.isnan(fit.surface(x, y))
    assert margin.any() and np.isfinite(z).all()
    far = fit.outline.max(axis=0) + 10 * np.ptp(fit.outline, axis=0)
    assert np.isnan(fit(*far))
    with pytest.raises(ValueError, match="must be \\(x, y\\)"):
        fit((x, y, x))
    text = repr(fit)
    assert "\n" not in text and len(text) < 200 and f"{fit.n_points} points" in text


def test_a_second_leaf_dropped_by_the_cleaning_is_reported():
    """Two real leaves in one scan, 200 mm apart: the cleaning keeps the larger as the leaf
    and drops the other (3,008 points) as a detached piece, which is said (a stray patch,
    at most 0.9 % of the kept points on the shared scans, is not)."""
    from leafsurf import DetachedPieceWarning
    from leafsurf.scans.cloud import read_scan

    soy = read_scan(scan_path("soybean_ando_1")).points
    beet = read_scan(scan_path("sugarbeet_ando_3")).points
    beet = beet - beet.mean(axis=0) + soy.mean(axis=0) + [200.0, 0.0, 0.0]
    with pytest.warns(DetachedPieceWarning, match=r"1 detached piece\(s\) of 3008 points "
                                                  r"\(the leaf kept has 3466\)"):
        fit = fit_leaf(np.vstack([soy, beet]), accuracy="5%", rule="max")
    assert fit.stats["n_scan_points"] == 3466
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", DetachedPieceWarning)
        fit_leaf(scan_path("soybean_ando_2"), accuracy="5%", rule="max", frame="plane")


@pytest.mark.parametrize("units, expected", [("MM", "mm"), ("millimetres", "mm"), (None, None)])
def test_units_are_stored_by_their_key(units, expected):
    assert _fit_units(units) == expected


@pytest.mark.parametrize("bad", ["parsec", "bananas", 5])
def test_a_units_that_is_no_length_unit_is_refused_before_the_work(bad):
    with pytest.raises(ValueError, match=r"units: .* is not a length unit \(one of nm, um, mm"):
        fit_leaf(scan_path("soybean_ando_4"), units=bad, accuracy="5%", rule="max")


def test_a_fit_of_a_pointcloud_or_a_file_keeps_keyed_units(tmp_path):
    """Units from a PointCloud or a file are keyed and checked as ``units=`` is: a fit never
    carries a name load_fit would refuse, and a fit file's spelled-out units read keyed."""
    cloud = read_scan(scan_path("soybean_ando_4"))
    with pytest.raises(ValueError, match="units: 'px' is not a length unit"):
        fit_leaf(PointCloud(cloud.points, units="px"), accuracy="5%", rule="max")
    fit = fit_leaf(PointCloud(cloud.points, units="millimetres"), accuracy="5%", rule="max")
    assert fit.units == "mm"
    path = tmp_path / "f.json"
    fit.save(path)
    doc = json.loads(path.read_text())
    doc["units"] = "Millimetres"
    path.write_text(json.dumps(doc))
    assert load_fit(path).units == "mm"


def test_accuracy_floor_is_the_command_lines(monkeypatch):
    """fit_leaf refuses an accuracy under the limit min_accuracy, as fit --accuracy does
    (it ran, interpolating the noise point by point), before the work; raised, it goes on."""
    from leafsurf import LimitError

    pts = read_scan(scan_path("soybean_ando_4")).points
    with pytest.raises(LimitError, match=r"accuracy=1e-09: under the floor of 0.0001 .*"
                       r"LEAFSURF_LIMIT_MIN_ACCURACY=1e-09"):
        fit_leaf(pts, accuracy=1e-9)
    monkeypatch.setenv("LEAFSURF_LIMIT_MIN_ACCURACY", "1e-6")
    assert fit_leaf(pts[::10], accuracy="0.001%", rule="max").accuracy == pytest.approx(1e-5)


def test_fit_arrays_are_read_only_copies(tmp_path):
    """LeafFit is frozen and so are its arrays: an in-place edit would leave the cached
    surface describing the old vertices. Arrays given to it are copied (the caller's stay
    writeable); the fit still pickles, saves and loads, read-only after each."""
    import pickle

    fit = fit_leaf(scan_path("soybean_ando_4"), accuracy="5%", rule="max")
    for name in ("vertices", "triangles", "vertex_source_index", "outline", "data"):
        arr = getattr(fit, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0
    mine = np.array(fit.vertices)
    copy = dataclasses.replace(fit, vertices=mine)
    assert mine.flags.writeable and copy.vertices is not mine
    mine[:, 2] += 1.0                        # the caller's edit does not reach the fit
    np.testing.assert_array_equal(copy.vertices, fit.vertices)
    xy = fit.data[:50, :2]
    for back in (pickle.loads(pickle.dumps(fit)), _saved_and_loaded(fit, tmp_path)):
        assert not back.vertices.flags.writeable and not back.triangles.flags.writeable
        np.testing.assert_allclose(back(xy[:, 0], xy[:, 1]), fit(xy[:, 0], xy[:, 1]))


def _saved_and_loaded(fit, tmp_path):
    fit.save(tmp_path / "f.json")
    return load_fit(tmp_path / "f.json")


def test_a_scan_mostly_beyond_the_outline_warns():
    """A labelled plant of four organs fitted as one leaf: 57 % of its points lie beyond
    the outline of the surface fitted. That is said (NotOneLeafWarning), not presumed to be
    sparse strips; the shared single-leaf scans (up to 12 % on sugarbeet_ando_4) do not
    warn."""
    import warnings

    from leafsurf import NotOneLeafWarning
    from leafsurf.fitting.fit import BEYOND_OUTLINE, beyond_outline

    plant = SCAN_DIR.parent / "plant-scans" / "tomato_4dplantreg_0305_labelled.txt"
    with pytest.warns(NotOneLeafWarning) as caught:
        fit = fit_leaf(plant)
    n, share = beyond_outline(fit)
    assert (n, round(share, 3)) == (14072, 0.568) and share > BEYOND_OUTLINE
    msgs = [str(w.message) for w in caught if w.category is NotOneLeafWarning]
    assert any(m.startswith(f"{plant}: 14072 of 24760 points (56.8%) lie beyond the outline")
               and "the scan may not be one leaf (several organs" in m for m in msgs), msgs
    with warnings.catch_warnings():
        warnings.simplefilter("error", NotOneLeafWarning)
        fit = fit_leaf(scan_path("sugarbeet_ando_4"))
    assert 0.1 < beyond_outline(fit)[1] < BEYOND_OUTLINE


def _fit_units(units):
    return fit_leaf(scan_path("soybean_ando_4"), units=units, accuracy="5%", rule="max").units


# --------------------------------------------------------------------------- the fit as an object
@pytest.mark.parametrize("method", ["lin", "cub"])
def test_mesh_is_its_own_and_says_its_units(method, tmp_path):
    """fit.mesh()'s arrays are new (editing them leaves the fit), it carries the fit's units
    (which export.write then declares: a mm leaf was written as metres), and an unknown
    frame is refused."""
    from pxr import Usd, UsdGeom

    from leafsurf.export import write

    fit = fit_leaf(scan_path("soybean_ando_1"), method=method, accuracy="5%", units="mm")
    vertices, triangles = fit.vertices.copy(), fit.triangles.copy()
    for frame in ("scan", "local"):
        mesh = fit.mesh(frame=frame)
        assert mesh.metadata["leafsurf"]["units"] == "mm"
        mesh.vertices[:, 2] += 10
        mesh.faces[:] = mesh.faces[:, ::-1]
    np.testing.assert_array_equal(fit.vertices, vertices)
    np.testing.assert_array_equal(fit.triangles, triangles)
    write(tmp_path / "fit.usda", fit.mesh())
    stage = Usd.Stage.Open(str(tmp_path / "fit.usda"))
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.001)
    with pytest.raises(ValueError, match="frame: 'bogus' is not one of"):
        fit.mesh(frame="bogus")


def test_fit_pickles_after_it_was_evaluated():
    """An evaluated fit (its point-location structure built) still pickles, for a worker
    process, and the copy evaluates the same."""
    import pickle

    fit = fit_leaf(scan_path("soybean_ando_1"), method="cub", accuracy="5%")
    q = fit.data[:50, :2]
    z = fit(q)
    again = pickle.loads(pickle.dumps(fit))
    np.testing.assert_array_equal(again(q), z)


def test_progress_must_be_callable():
    with pytest.raises(OptionError, match="progress: expected a callable"):
        fit_leaf(scan_path("soybean_ando_1"), accuracy="5%", progress=5)



def test_array_scans_take_columns_and_refuse_what_they_cannot_use():
    """columns= picks x, y, z out of a wider array (it was ignored); complex points and a
    base of the wrong shape are refused by name, whatever the frame."""
    points = read_scan(scan_path("soybean_ando_4")).points
    wide = np.column_stack([np.arange(len(points)), points])
    a = fit_leaf(points, accuracy="5%", **SEED)
    b = fit_leaf(wide, columns=[1, 2, 3], accuracy="5%", **SEED)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    for bad in ([0, 1], [1, 1, 2], "1,2,3"):
        with pytest.raises(OptionError, match="columns: expected 3 distinct non-negative"):
            fit_leaf(wide, columns=bad, accuracy="5%")
    with pytest.raises(LeafsurfError, match=r"asks for column 9 \(0-based\) but there are "
                       r"only 4 column"):
        fit_leaf(wide, columns=[1, 2, 9], accuracy="5%")
    with pytest.raises(OptionError, match="scan: complex-valued points"):
        fit_leaf(points.astype(complex), accuracy="5%")
    with pytest.raises(ValueError, match=r"base: expected shape \(3,\)"):
        fit_leaf(points, accuracy="5%", base=[1, 2])


def test_fit_frame_and_history_are_read_only_also_pickled():
    """(fit.frame.origin[:] += 100 moved fit.mesh(): the frame's and history's arrays were
    writeable though the fit is documented frozen); the stats dict stays a plain dict."""
    import pickle

    fit = _fit("soybean_ando_1", "lin", "5%")
    verts = fit.mesh_arrays()[0]
    for f in (fit, pickle.loads(pickle.dumps(fit))):
        arrays = {**{f"frame.{n}": getattr(f.frame, n) for n in ("origin", "axes",
                                                                  "singular_values")},
                  **{f"history.{n}": getattr(f.history, n) for n in f.history._ARRAYS},
                  **{n: getattr(f, n) for n in LeafFit._ARRAYS if getattr(f, n) is not None}}
        for name, arr in arrays.items():
            assert not arr.flags.writeable, name
            with pytest.raises(ValueError, match="read-only"):
                arr[...] = 0
        np.testing.assert_array_equal(f.mesh_arrays()[0], verts)
        one = f.to_scan(f.vertices[3])
        assert one.shape == (3,)
        np.testing.assert_allclose(one, verts[3], rtol=0, atol=1e-9)
    assert isinstance(fit.stats, dict) and "max_error" in fit.stats


def test_fit_docstrings_name_every_attribute_and_the_return():
    """LeafFit's docstring lists every field (data, rule, accuracy, ... were missing) and
    the stats keys a fit has; fit_leaf says what it returns and that base takes 'auto'."""
    from numpydoc.docscrape import ClassDoc, FunctionDoc

    doc = ClassDoc(LeafFit)
    listed = {n.strip() for p in doc["Attributes"] for n in p.name.split(",")}
    assert {f.name for f in dataclasses.fields(LeafFit)} <= listed
    fit = _fit("soybean_ando_1", "lin", "5%")
    text = " ".join(" ".join(p.desc) for p in doc["Attributes"] if p.name == "stats")
    for key in ("max_error", "rms_error", "p99_error", "threshold", "z_range"):
        assert f"``{key}``" in text and key in fit.stats, key
    fdoc = FunctionDoc(fit_leaf)
    assert [r.type for r in fdoc["Returns"]] == ["LeafFit"]
    assert "'auto'" in next(p.type for p in fdoc["Parameters"] if p.name == "base")
    for meth in (LeafFit.to_dict, LeafFit.from_dict):
        assert meth.__doc__, meth.__name__


def test_a_fit_s_parts_compare_by_identity():
    """(a frame, midrib, history or outline compared with == raised numpy's 'truth value of
    an array is ambiguous'; they are not hashable by value either)"""
    import copy

    fit = _fit("soybean_ando_1", "lin", "5%")
    for part in (fit.frame, fit.history):
        assert part == part and part != copy.deepcopy(part)
        assert len({part, part}) == 1


def test_switches_must_be_true_or_false():
    """(clean='no' was taken as True: a non-empty string)"""
    scan = SCAN_DIR / "soybean_ando_1.xyz"
    for kw, message in ((dict(clean="no"), "clean: expected True or False, got 'no'"),
                        (dict(creases=0), "creases: expected True or False, got 0"),
                        (dict(approximate=1), "approximate: expected True or False or None")):
        with pytest.raises(OptionError, match=message):
            fit_leaf(scan, **kw)

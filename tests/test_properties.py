"""Property-based tests (hypothesis) of the readers and the fit: whatever the input, the
result is a scan / a fit or a :class:`~leafsurf._errors.LeafsurfError` with a message, never
another exception and never a runaway.

* any byte string as a scan file, under each format's suffix;
* any (n, 3) array of points (n bounded; any float64, NaN, inf and huge values included);
* any value of each option of ``fit_leaf`` (accuracy, method, rule, frame, initial, k,
  max_points, units, columns) on a small synthetic leaf.

Sizes are bounded (files of at most 2 kB, at most 120 points, a 300-point leaf), so an
example's run time is bounded by the fit's own limits; hypothesis' ``deadline`` catches one
that is not. With ``CI`` set the examples are derandomized (the same on every run).
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis is not installed "
                                 "(pip install hypothesis; it is in the 'test' extra)")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

from leafsurf._errors import LeafsurfError  # noqa: E402
from leafsurf.fitting.fit import fit_leaf  # noqa: E402
from leafsurf.scans.cloud import PointCloud, READERS, read_scan  # noqa: E402
from leafsurf.scans.synthetic import synthetic_leaf  # noqa: E402

_COMMON = dict(deadline=30_000, suppress_health_check=[HealthCheck.too_slow,
                                                        HealthCheck.function_scoped_fixture])
settings.register_profile("ci", derandomize=True, database=None, print_blob=True, **_COMMON)
settings.register_profile("dev", database=None, **_COMMON)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def _ends_well(call):
    """Run ``call()``: its result, or None after a LeafsurfError with a message. Any other
    exception fails the test (hypothesis shows the example)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # warnings are allowed; errors must be ours
        try:
            return call()
        except LeafsurfError as exc:
            assert str(exc).strip(), f"{type(exc).__name__} without a message"
            return None


# --------------------------------------------------------------------------- scan files
def _scan_bytes():
    """Byte strings: arbitrary ones, and ones that start like a real file of some format."""
    prefixes = st.sampled_from([
        b"", b"1 2 3\n", b"x,y,z\n", b"ply\nformat ascii 1.0\nelement vertex 3\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n",
        b"ply\nformat binary_little_endian 1.0\nelement vertex 12\nproperty double x\n"
        b"property double y\nproperty double z\nend_header\n",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 12\n"
        b"HEIGHT 1\nPOINTS 12\nDATA binary\n",
        b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (12, 3), }",
        b"LASF"])
    return st.builds(lambda p, b: p + b, prefixes, st.binary(max_size=2048))


@settings(max_examples=20)
@given(data=_scan_bytes(), suffix=st.sampled_from(sorted(READERS)))
def test_any_bytes_as_a_scan_file(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("scan") / f"scan{suffix}"
    path.write_bytes(data)
    cloud = _ends_well(lambda: read_scan(path))
    if cloud is not None:
        assert isinstance(cloud, PointCloud) and len(cloud) >= 10
        assert np.isfinite(cloud.points).all()


@settings(max_examples=25)
@given(text=st.lists(st.lists(st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400),
    st.sampled_from(["", "nan", "1e999", "0x10", "1_0", "−1", "١"])), min_size=0, max_size=5),
    max_size=40), sep=st.sampled_from([" ", ",", ";", "\t"]))
def test_any_text_table_as_a_scan_file(tmp_path_factory, text, sep):
    path = tmp_path_factory.mktemp("scan") / "scan.csv"
    path.write_text("\n".join(sep.join(map(str, row)) for row in text), encoding="utf-8")
    cloud = _ends_well(lambda: read_scan(path))
    if cloud is not None:
        assert np.isfinite(cloud.points).all()


# --------------------------------------------------------------------------- arrays of points
_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
_SCALE = st.sampled_from([1e-300, 1e-12, 1e-3, 1.0, 1e3, 1e12, 1e300])


@settings(max_examples=12)
@given(points=hnp.arrays(np.float64, st.tuples(st.integers(0, 120), st.just(3)),
                         elements=_ANY_FLOAT))
def test_any_array_of_points(points):
    _ends_well(lambda: fit_leaf(points, max_points=60))


@settings(max_examples=10)
@given(n=st.integers(0, 120), scale=_SCALE, offset=_SCALE, seed=st.integers(0, 2**16),
       flat=st.booleans())
def test_any_scaled_cloud_of_points(n, scale, offset, seed, flat):
    """Random clouds at every scale and offset, flat or not (the far corners of float64)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * [1.0, 0.7, 0.0 if flat else 0.2] * scale + offset
    _ends_well(lambda: fit_leaf(pts, max_points=60))


# --------------------------------------------------------------------------- fit_leaf options
@pytest.fixture(scope="module")
def small_leaf() -> PointCloud:
    return PointCloud(synthetic_leaf("ovate", "cupped", n=300, noise=0.05, seed=4).points,
                      units="mm")


_ANY_VALUE = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                       st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                       st.lists(st.integers(-5, 400), max_size=4))
OPTIONS = {
    "accuracy": st.one_of(_ANY_VALUE, st.sampled_from(["1%", "0.5%", "50%", "100%", "1e-9%",
                                                       "-1%", "nan%", "%", 0.05, 1e-300])),
    "method": st.one_of(_ANY_VALUE, st.sampled_from(["lin", "cub", "LIN"])),
    "rule": st.one_of(_ANY_VALUE, st.sampled_from(["denoised", "max", "rms", "p99"])),
    "frame": st.one_of(_ANY_VALUE, st.sampled_from(["auto", "plane", "midrib"])),
    "initial": st.one_of(_ANY_VALUE, st.sampled_from(["auto", "tol:0.5", "tol:x", "tol:-1",
                                                      "12", "0", ("count", 5),
                                                      ("tolerance", -1.0), (1, 2, 3)])),
    "k": st.one_of(_ANY_VALUE, st.integers(1, 50)),
    "max_points": st.one_of(_ANY_VALUE, st.integers(0, 400)),
    "units": st.one_of(_ANY_VALUE, st.sampled_from(["mm", "m", "furlong", ""])),
    "columns": st.one_of(_ANY_VALUE, st.sampled_from([(0, 1, 2), (2, 1, 0), (0, 0, 1),
                                                      (0, 1, 5)])),
}


@settings(max_examples=30)
@given(options=st.fixed_dictionaries({}, optional=OPTIONS))
def test_any_option_values_of_fit_leaf(small_leaf, options):
    fit = _ends_well(lambda: fit_leaf(small_leaf, **options))
    if fit is not None:
        assert fit.n_points >= 3 and math.isfinite(fit.stats["max_error"])

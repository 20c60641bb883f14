"""Tests for leafsurf.fitting._chebyshev: the exact solver of the decimation's small minimax
programs gives HiGHS's optimum (never worse, certified by its dual bound) on the programs of a
real scan's fit, on tied and rank-deficient programs, and the known Chebyshev errors."""

from __future__ import annotations

import numpy as np
import pytest

from leafsurf.fitting._chebyshev import chebyshev_fit
from leafsurf.fitting.approximate import minimax_values


def _agrees_with_highs(A, b, scale):
    """chebyshev_fit's answer against HiGHS's: the same optimum, ``lower <= optimum <=
    upper`` with the gap at rounding level; ``scale``: the size the errors are judged at."""
    got = chebyshev_fit(A, b)
    assert got is not None
    x, upper, lower = got
    e_highs = minimax_values(A, b)[1]
    assert upper == pytest.approx(float(np.abs(b - A @ x).max()), abs=1e-12 * scale)
    assert upper <= e_highs + 1e-10 * scale          # never worse than HiGHS's feasible answer
    assert lower <= e_highs + 1e-12 * scale          # a true lower bound
    assert upper - lower <= 1e-8 * scale              # certified optimal
    return upper, e_highs


def _dense(cols, weights, k):
    """The (n, k) matrix of fixed-width sparse rows (see chebyshev_rows)."""
    A = np.zeros((len(cols), k))
    i, j = np.nonzero(cols >= 0)
    np.add.at(A, (i, cols[i, j]), weights[i, j])
    return A


@pytest.fixture(scope="module")
def real_programs():
    """The local programs the decimation of soybean_ando_1 (LIN, 1 %) decides, recorded as
    the fit runs them (each still answered by the real solver): (A dense, b, threshold,
    the rows as given to chebyshev_rows, the decision)."""
    import leafsurf.fitting.decimate as dec
    from leafsurf.fitting.fit import fit_leaf

    from common import scan_path

    seen = []
    solve = dec._exact_refuses

    def record(cols, weights, rhs, k, group, x0, threshold):
        got = solve(cols, weights, rhs, k, group, x0, threshold)
        seen.append((_dense(cols, weights, k), rhs.copy(), threshold,
                     (cols.copy(), weights.copy(), group.copy(), x0.copy()), got))
        return got

    mp = pytest.MonkeyPatch()
    mp.setattr(dec, "_exact_refuses", record)
    try:
        fit_leaf(scan_path("soybean_ando_1"), method="lin", accuracy="1%")
    finally:
        mp.undo()
    return seen


def test_equals_highs_on_a_real_fits_programs(real_programs):
    assert len(real_programs) > 200
    gaps = []
    for A, b, threshold, *_ in real_programs:
        upper, e_highs = _agrees_with_highs(A, b, threshold)
        gaps.append((e_highs - upper) / threshold)
    # HiGHS stops within its tolerance of the optimum; the exact solver at it
    assert np.median(np.abs(gaps)) < 1e-9
    assert max(gaps) < 1e-4


def test_row_generation_gives_the_full_programs_answer(real_programs):
    """chebyshev_rows on the decimation's real programs: run to the end, the optimum of
    chebyshev_fit over all rows (certified); stopped early as the decimation stops it, the
    same refusals as the full program's lower bound gives."""
    from leafsurf.fitting._chebyshev import chebyshev_rows

    assert len(real_programs) > 200
    refused = 0
    for A, b, threshold, (cols, weights, group, x0), decided in real_programs:
        full = chebyshev_fit(A, b)
        got = chebyshev_rows(cols, weights, b, A.shape[1], group=group, x0=x0)
        assert got is not None and full is not None
        x, upper, lower, rounds = got
        assert upper == pytest.approx(float(np.abs(b - A @ x).max()), abs=1e-12 * threshold)
        assert upper == pytest.approx(full[1], abs=1e-9 * threshold)
        assert lower <= full[1] + 1e-12 * threshold and upper - lower <= 1e-7 * threshold
        limit = threshold * (1 - 1e-4)
        assert decided == (full[2] > limit)
        refused += decided
    assert refused > 100


def test_row_generation_on_many_rows():
    """A piecewise-linear minimax fit on 20,000 noisy rows of 3 entries (a LIN fit's shape):
    the same optimum as the simplex over all rows and as HiGHS, from a subset of them."""
    from scipy.sparse import csr_matrix

    from leafsurf.fitting._chebyshev import chebyshev_rows

    rng = np.random.default_rng(3)
    n, k = 20_000, 40
    cols = np.sort(rng.choice(k, (n, 3)), axis=1)
    cols[:, 1] = np.where(cols[:, 1] == cols[:, 0], -1, cols[:, 1])
    w = rng.dirichlet(np.ones(3), n)
    b = np.sin(cols.clip(0) @ [0.1, 0.2, 0.3]) + 0.05 * rng.normal(size=n)
    A = csr_matrix(_dense(cols, w, k))
    x, upper, lower, rounds = chebyshev_rows(cols, w, b, k, group=cols[:, 0].clip(0))
    full = chebyshev_fit(A, b)
    assert upper == pytest.approx(full[1], rel=1e-10) and lower <= full[1] * (1 + 1e-12)
    assert upper == pytest.approx(minimax_values(A, b)[1], rel=1e-6)
    assert rounds > 1
    # stopped early: a refusal is certified, an acceptance checked on every row
    assert chebyshev_rows(cols, w, b, k, refuse_above=0.5 * upper)[2] > 0.5 * upper
    x, up, *_ = chebyshev_rows(cols, w, b, k, accept_below=2 * upper)
    assert up <= 2 * upper and up == pytest.approx(float(np.abs(b - A @ x).max()), rel=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_equals_highs_on_tied_and_rank_deficient_programs(seed):
    """Barycentric-like sparse rows rounded to a coarse grid (ties everywhere: degenerate
    vertices), integer targets, a zero column (an unknown no row depends on) and a repeated
    one (rank-deficient)."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        n, k = int(rng.integers(3, 300)), int(rng.integers(1, 25))
        A = np.round(rng.random((n, k)) * (rng.random((n, k)) < 3.0 / k), 1)
        b = np.round(rng.normal(size=n) * 5) + 20.0
        if k > 2:
            A[:, 0] = 0.0
            A[:, 2] = A[:, 1]
        _agrees_with_highs(A, b, float(np.abs(b).max()))


def test_known_chebyshev_errors():
    # a constant: half the range, at the mid-range
    b = np.array([3.0, -1.0, 7.0, 2.0])
    x, upper, lower = chebyshev_fit(np.ones((4, 1)), b)
    assert x[0] == pytest.approx(3.0)
    assert upper == pytest.approx(4.0) and lower == pytest.approx(4.0)
    # the best line to t^2 on [0, 1]: error 1/8 (equioscillation at 0, 1/2, 1)
    t = np.linspace(0.0, 1.0, 201)
    x, upper, lower = chebyshev_fit(np.column_stack([np.ones_like(t), t]), t ** 2)
    assert upper == pytest.approx(0.125, abs=1e-14) and lower == pytest.approx(0.125, abs=1e-13)
    np.testing.assert_allclose(x, [-0.125, 1.0], atol=1e-13)
    # exact data: error 0 (any scale), and a program with no unknowns
    A = np.random.default_rng(0).random((30, 4))
    x, upper, _ = chebyshev_fit(A, 1e-3 * (A @ [1.0, -2.0, 0.5, 3.0]))
    assert upper <= 1e-17
    assert chebyshev_fit(np.zeros((3, 0)), np.array([1.0, -2.0, 0.5]))[1:] == (2.0, 2.0)


def test_iteration_cap_gives_none():
    rng = np.random.default_rng(1)
    A, b = rng.random((200, 10)), rng.normal(size=200)
    assert chebyshev_fit(A, b, max_iterations=3) is None
    assert chebyshev_fit(A, b) is not None


@pytest.fixture(scope="module")
def compact_runs():
    """soybean_ando_1 (LIN, 1 %) fitted twice: as it runs (the bisection of the compact fit
    decided by the exact solver, its programs recorded), and with every step asked of HiGHS
    (the exact decision withheld), as before."""
    import leafsurf.fitting._chebyshev as cheb
    import leafsurf.fitting.fit as fit_mod

    from common import scan_path

    seen = []
    solve = cheb.chebyshev_rows

    def record(cols, weights, b, k, **kw):
        got = solve(cols, weights, b, k, **kw)
        if len(b) > 1000 and k > 50:                   # (the prefix programs)
            seen.append((cols.copy(), weights.copy(), np.array(b), k, kw, got))
        return got

    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(cheb, "chebyshev_rows", record)
        exact = fit_mod.fit_leaf(scan_path("soybean_ando_1"), method="lin", accuracy="1%")
        mp.undo()
        mp.setattr(fit_mod, "_lin_prefix_exact", lambda *a, **k: (None, None))
        highs = fit_mod.fit_leaf(scan_path("soybean_ando_1"), method="lin", accuracy="1%")
    finally:
        mp.undo()
    return seen, exact, highs


def test_equals_highs_on_the_compact_fits_sparse_programs(compact_runs):
    """The bisection's programs (thousands of rows, 100-220 unknowns, all of the scan's
    points): solved by row generation to the end, HiGHS's optimum over all rows (never
    worse), certified; stopped early as the bisection stops it, the same decision."""
    from scipy.sparse import csr_matrix

    from leafsurf.fitting._chebyshev import chebyshev_rows

    seen, exact, _ = compact_runs
    assert len(seen) >= 5
    threshold = exact.stats["threshold"]
    for cols, weights, b, k, kw, got in seen:
        assert got is not None                       # solved, not handed back to HiGHS
        A = csr_matrix(_dense(cols, weights, k))
        x, upper, lower, rounds = chebyshev_rows(cols, weights, b, k, group=kw["group"],
                                                 x0=kw["x0"])
        assert rounds >= 2
        e_highs = minimax_values(A, b)[1]
        assert upper <= e_highs + 1e-10 * threshold
        assert lower <= e_highs + 1e-12 * threshold and upper - lower <= 1e-8 * threshold
        if got[2] > kw["refuse_above"]:                # refused: so is the optimum
            assert lower > kw["refuse_above"]
        elif got[1] <= kw["accept_below"]:             # accepted: checked on every row
            assert got[1] == pytest.approx(float(np.abs(b - A @ got[0]).max()), rel=1e-12)
        else:                                          # neither: solved to the end
            assert got[1] == pytest.approx(upper, rel=1e-9)


def test_compact_fit_decided_exactly_keeps_highs_points(compact_runs):
    """The same selected points and vertex values as the bisection asked of HiGHS alone."""
    _, exact, highs = compact_runs
    assert exact.extra["compact"] and highs.extra["compact"]
    np.testing.assert_array_equal(exact.vertex_source_index, highs.vertex_source_index)
    np.testing.assert_array_equal(exact.triangles, highs.triangles)
    np.testing.assert_allclose(exact.vertices, highs.vertices, rtol=0, atol=1e-12)


def test_large_prefixes_of_many_points_are_decided_exactly_with_the_same_fit(monkeypatch):
    """Above EXACT_MAX_VERTICES the exact solver decides a prefix where the points are many
    for its vertices (n^3 <= EXACT_ROWS_FACTOR x points), and the compact fit is the one
    HiGHS alone gives. (The limit lowered to 100 so that a 10,000-point leaf's prefixes are
    in that regime: the real maize leaf1's, of 495-718 vertices over 85,511 points, take a
    minute.)"""
    import leafsurf.fitting.fit as fit_mod
    from leafsurf.scans.synthetic import synthetic_leaf

    pts = synthetic_leaf("ovate", "cupped", n=10_000, noise=0.02, seed=3).points
    monkeypatch.setattr(fit_mod, "EXACT_MAX_VERTICES", 100)
    decided = []
    exact = fit_mod._lin_prefix_exact

    def record(red, n, xy, *args):
        got = exact(red, n, xy, *args)
        decided.append((n, len(xy), got[0] is not None))
        return got

    monkeypatch.setattr(fit_mod, "_lin_prefix_exact", record)
    fit = fit_mod.fit_leaf(pts, method="lin", accuracy="0.2%")
    big = [(n, rows, ok) for n, rows, ok in decided if n > 100]
    assert big and all(n ** 3 <= fit_mod.EXACT_ROWS_FACTOR * rows for n, rows, _ in big)
    # decided there (a prefix whose optimum is within the margin of the threshold is handed
    # on to HiGHS: 3 of these 10)
    assert sum(ok for *_, ok in big) >= len(big) // 2
    monkeypatch.setattr(fit_mod, "_lin_prefix_exact", lambda *a, **k: (None, None))
    highs = fit_mod.fit_leaf(pts, method="lin", accuracy="0.2%")
    np.testing.assert_array_equal(fit.vertices, highs.vertices)
    np.testing.assert_array_equal(fit.triangles, highs.triangles)

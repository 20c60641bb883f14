"""Tests for leafsurf.fitting._highs: HiGHS through highspy gives what scipy.optimize.linprog
gives (the same model: with the same HiGHS the same answer to the bit) on the real programs
of LIN fits, in all three forms of the least-absolute-error program, and the same status
where there is no optimum."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog as scipy_linprog

import leafsurf.fitting._highs as highs
from leafsurf.fitting import fit as fit_mod

from common import scan_path

#: the scipy method of each solver
METHOD = {None: "highs", "simplex": "highs-ds", "ipm": "highs-ipm"}


def _scipy(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, *, bounds, solver=None,
           max_iterations=None):
    """The same program by scipy's linprog."""
    return scipy_linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                         method=METHOD[solver],
                         options={} if max_iterations is None else {"maxiter": max_iterations})


def _same_highs() -> bool:
    """Whether highspy's HiGHS is the one scipy bundles (then the answers are scipy's to the
    bit; another version's may differ at rounding level)."""
    import highspy
    from scipy.optimize._highspy import _core

    version = ("HIGHS_VERSION_MAJOR", "HIGHS_VERSION_MINOR", "HIGHS_VERSION_PATCH")
    return all(getattr(highspy, v, None) == getattr(_core, v, -1) for v in version)


def _same(args, kwargs, got):
    """Whether ``got`` (leafsurf's answer) is scipy's: the same status, values and prices to
    the bit with the same HiGHS, else within 1e-11 (the programs' heights are scaled to
    about 1, and the optimum of the least-absolute-error programs is unique)."""
    ref = _scipy(*args, **kwargs)
    if ref.status != got.status:
        return False
    if got.status != 0:
        return got.x is None
    pairs = [(ref.x, got.x), (ref.eqlin.marginals, got.eq_marginals)]
    if _same_highs():
        return all(np.array_equal(a, b) for a, b in pairs)
    return all(a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-11) for a, b in pairs)


class _Recorder:
    """Wraps a function of a module, keeping each call's arguments and answer."""

    def __init__(self, module, name):
        self.module, self.name, self.calls = module, name, []
        self.solve = getattr(module, name)

    def __call__(self, *args, **kwargs):
        got = self.solve(*args, **kwargs)
        self.calls.append((args, kwargs, got))
        return got


@pytest.fixture(scope="module")
def recorded():
    """The LIN fits of two shared scans at 1 %, with every linear program they solve (each
    answered by HiGHS through highspy) and the least-absolute-error programs they pose."""
    programs = _Recorder(highs, "linprog")
    lae = _Recorder(fit_mod, "_least_absolute_error")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(highs, "linprog", programs)
        mp.setattr(fit_mod, "_least_absolute_error", lae)
        for name in ("soybean_ando_1", "sugarbeet_ando_3"):
            fit_mod.fit_leaf(scan_path(name), method="lin", accuracy="1%")
    return programs.calls, lae.calls


def test_real_fits_programs_have_scipys_answers(recorded):
    """The programs of two real LIN fits (minimax programs of 300-3,300 rows, the least-
    absolute-error dual): status, values and prices scipy's."""
    programs, _ = recorded
    assert len(programs) > 40
    assert {kw.get("solver") for _, kw, _ in programs} == {None, "simplex"}
    assert all(got.status == 0 for _, _, got in programs)
    assert all(_same(a, kw, got) for a, kw, got in programs)


@pytest.mark.parametrize("form", ["dual", "standard", "inequality"])
def test_least_absolute_error_forms_have_scipys_answers(recorded, form):
    """Each form of the least-absolute-error program (the dual by the dual simplex, the
    standard form by the interior point method and crossover, the inequality form by HiGHS's
    choice) on the programs the real fits pose: scipy's answer (that the forms agree is
    tests/test_band_lp.py's)."""
    _, lae = recorded
    assert len(lae) == 2
    for (A, target, band), _, _ in lae:
        with pytest.MonkeyPatch.context() as mp:
            programs = _Recorder(highs, "linprog")
            mp.setattr(highs, "linprog", programs)
            status, values = fit_mod._LAE_FORMS[form](A, target, band)
        assert status == 0 and len(programs.calls) == 1 and _same(*programs.calls[0])
        assert np.abs(target - A @ values).max() <= band * (1 + 1e-9)


def _minimax_program(rows: int, unknowns: int, seed: int = 0):
    """A random minimax program in inequality form (unknowns x and the error e)."""
    rng = np.random.default_rng(seed)
    A = sp.csc_array(rng.random((rows, unknowns)))
    e = np.ones((rows, 1))
    a_ub = sp.vstack([sp.hstack([A, -e]), sp.hstack([-A, -e])]).tocsc()
    b = rng.random(rows)
    return (np.r_[np.zeros(unknowns), 1.0],
            dict(A_ub=a_ub, b_ub=np.r_[b, -b], bounds=np.tile([-np.inf, np.inf],
                                                               (unknowns + 1, 1))))


@pytest.mark.parametrize("case, status", [
    # x <= -1 with x >= 0
    ((np.ones(1), dict(A_ub=sp.csc_array([[1.0]]), b_ub=[-1.0], bounds=[[0.0, np.inf]])), 2),
    # minimise -x with -x <= 0 only
    ((-np.ones(1), dict(A_ub=sp.csc_array([[-1.0]]), b_ub=[0.0],
                        bounds=[[-np.inf, np.inf]])), 3),
    # a minimax program of 400 points stopped after one iteration
    ((_minimax_program(400, 12)[0], dict(_minimax_program(400, 12)[1], max_iterations=1)), 1),
])
def test_no_optimum_gets_scipys_status(case, status):
    """Infeasible (2), unbounded (3) and out of iterations (1), as scipy numbers them, with
    no values."""
    c, kwargs = case
    got = highs.linprog(c, **kwargs)
    assert got.status == status == _scipy(c, **kwargs).status
    assert got.x is None and got.eq_marginals is None

"""Issue 20 item 5, pose apart from shape: the arch of a plane-frame template's midrib (kept in
its relief) is bending, so ``bending='remove'`` straightens it, a factor scales it, and
``bend``, ``twist`` and ``curl`` act on a straight, untwisted leaf; ``'keep'`` keeps the arch
in the leaf's own plane. On a synthetic arched, V-folded strap with known shape (fitted from
noisy points, plane frame) and on the bundled maize templates."""

from __future__ import annotations

import numpy as np
import pytest

from leafsurf.fitting.fit import fit_leaf
from leafsurf.library.instance import _deform, _midrib_height, instance
from leafsurf.library.template import template_from_fit

#: the synthetic strap: 100 x 14, V-folded (height 0.3 |y|), arched by ARCH sin(pi x / 100)
#: (a higher arch of so narrow a strap has its best-fit plane edge-on)
ARCH = 8.0


def _arched_strap_height(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    return ARCH * np.sin(np.pi * x / 100.0) + 0.3 * np.abs(y)


def _true_midrib_length() -> float:
    """Arc length of the true midrib (x, 0, ARCH sin(pi x / 100)) over the blade, units of
    the blade length (the chord, 100)."""
    x = np.linspace(0.0, 100.0, 20001)
    z = ARCH * np.sin(np.pi * x / 100.0)
    return float(np.hypot(np.diff(x), np.diff(z)).sum() / 100.0)


@pytest.fixture(scope="module")
def strap():
    """Template of the arched strap: 3000 points with noise 0.1 (0.9 % of the z-range), LIN
    at 2 %, plane frame (the arch stays in the relief, as in the maize templates)."""
    from leafsurf.scans.synthetic import strap_outline, synthetic_leaf

    leaf = synthetic_leaf(strap_outline(100.0, 14.0), _arched_strap_height, n=3000,
                          noise=0.1, seed=5)
    fit = fit_leaf(leaf.points, method="lin", accuracy="2%", frame="plane")
    return template_from_fit(fit, species="strap")


def _midrib(t, n=201, **kw):
    """Positions (n, 3) of the midrib points (s, 0, h0(s)), s in [0, 1], placed with the
    blade (template frame, unit length), and their s."""
    s = np.linspace(0.0, 1.0, n)
    mid = np.column_stack([s, 0 * s, _midrib_height(t, s)])
    pts, _ = t.flat_mesh(resolution=2 if t.method == "cub" else None)
    a = dict(bend=0.0, twist=0.0, curl=0.0, profile="uniform", bending="keep", width_scale=1.0)
    a.update({k: np.radians(v) if k in ("bend", "twist", "curl") else v for k, v in kw.items()})
    xyz, _ = _deform(t, np.vstack([pts, mid]), **a)
    return s, xyz[len(pts):]


def _length(m):
    return float(np.linalg.norm(np.diff(m, axis=0), axis=1).sum())


def _line_deviation(s, m, lo=0.0):
    """Largest distance of the points with s >= lo from their least-squares line."""
    q = m[s >= lo]
    c = q.mean(axis=0)
    d = np.linalg.svd(q - c)[2][0]
    return float(np.linalg.norm((q - c) - np.outer((q - c) @ d, d), axis=1).max())


def _chord_deviation(m):
    """Largest distance of the points from the chord between the first and the last."""
    d = (m[-1] - m[0]) / np.linalg.norm(m[-1] - m[0])
    q = m - m[0]
    return float(np.linalg.norm(q - np.outer(q @ d, d), axis=1).max())


def _turn(s, m, a=(0.02, 0.06), b=(0.94, 0.98)):
    """Angle (degrees) between the midrib's chords over the s windows a and b."""
    def chord(lo, hi):
        v = m[np.searchsorted(s, hi)] - m[np.searchsorted(s, lo)]
        return v / np.linalg.norm(v)
    return float(np.degrees(np.arccos(np.clip(chord(*a) @ chord(*b), -1.0, 1.0))))


def test_synthetic_arched_strap_remove_straightens_the_arch(strap):
    t = strap
    assert t.frame == "plane" and np.all(t.midrib[:, 1:] == 0)     # the arch is in the relief
    s, keep = _midrib(t)
    L = _length(keep)
    # the measured arch (8 % of the length high) and its length, against the truth
    assert 0.07 <= _chord_deviation(keep) <= 0.09
    assert L == pytest.approx(_true_midrib_length(), rel=0.01)
    # 'keep': the arch in the leaf's own plane (x, z)
    assert np.abs(keep[:, 1]).max() <= 0.02 * L
    # 'remove': a straight midrib of the same length, the blade's area kept
    _, flat = _midrib(t, bending="remove")
    assert _line_deviation(s, flat) <= 0.01 * L
    assert _length(flat) == pytest.approx(L, rel=1e-3)
    # (LIN: refined, as the deformation is applied at the vertices)
    assert instance(t, 1.0, bending="remove", resolution=4).area == pytest.approx(
        instance(t, 1.0, resolution=4).area, rel=0.005)
    # a twist turns the sections about that straight midrib: it stays on its line
    _, tw = _midrib(t, bending="remove", twist=45)
    assert _line_deviation(s, tw) <= 0.02 * L
    # a bend of 60 degrees bends the straight leaf by 60 degrees in its own plane
    _, b60 = _midrib(t, bending="remove", bend=60)
    assert np.abs(b60[:, 1]).max() <= 0.02 * L
    assert _turn(s, b60) == pytest.approx(60 * 0.92, abs=2.0)     # windows 0.92 L apart
    assert _turn(s, flat) < 2.0
    # a factor scales the arch: 0.5 halves its height, 0 is 'remove'
    _, half = _midrib(t, bending=0.5)
    assert _chord_deviation(half) == pytest.approx(0.5 * _chord_deviation(keep), rel=0.1)
    np.testing.assert_allclose(instance(t, 1.0, bending=0.0).vertices,
                               instance(t, 1.0, bending="remove").vertices, atol=1e-12)


def test_template_mesh_remove_is_the_straightened_instance(strap):
    from leafsurf.library.store import Library

    for t in [strap] + list(Library.bundled()["maize"]):
        res = 4 if t.method == "cub" else None
        m = t.mesh(bending="remove", resolution=res)
        np.testing.assert_allclose(m.vertices, instance(t, 1.0, bending="remove").vertices,
                                   atol=1e-12)
        # the relief's own points map to the same places one by one
        pts, _ = t.flat_mesh(resolution=res)
        np.testing.assert_allclose(t.bend_points(pts[:50], bending="remove"), m.vertices[:50],
                                   atol=2e-3)


def test_bundled_maize_remove_gives_a_straight_midrib_that_bends_in_its_plane():
    """The bundled maize templates (plane frame, the arch in the relief): 'remove' straightens
    the midrib (<= 1 % of its length from a line, the squared base included: its fill is
    linear, with no overshoot), keeps its length (1e-3; its sampled polyline, wiggles
    of the crease included, to 1.5e-3) and area (0.5 %); a 45 degree twist keeps it on its
    line, a 60 degree bend turns it by 60 degrees in its plane, and 'keep' has it in the
    leaf's plane."""
    from leafsurf.library.store import Library

    for t in Library.bundled()["maize"]:
        s, keep = _midrib(t)
        L = _length(keep)
        assert np.abs(keep[:, 1]).max() <= 0.02 * L
        _, flat = _midrib(t, bending="remove")
        assert _line_deviation(s, flat) <= 0.01 * L, t.source
        assert _length(flat) == pytest.approx(L, rel=1.5e-3)
        assert instance(t, 1.0, bending="remove").area == pytest.approx(
            instance(t, 1.0).area, rel=0.005)
        _, tw = _midrib(t, bending="remove", twist=45)
        assert _line_deviation(s, tw) <= 0.02 * L
        _, b60 = _midrib(t, bending="remove", bend=60)
        assert np.abs(b60[:, 1]).max() <= 0.02 * L
        turn = _turn(s, b60, (0.05, 0.09), (0.91, 0.95))         # clear of the base
        assert turn == pytest.approx(60 * 0.86, abs=3.0), t.source


def _plane_deviation(m):
    """Largest distance of the points from their least-squares plane."""
    q = m - m.mean(axis=0)
    return float(np.abs(q @ np.linalg.svd(q)[2][2]).max())


def test_every_bundled_template_keeps_its_arch_in_its_own_plane():
    """Issue 20 item 5 on the whole bundled library: under ``'keep'`` with nothing asked for,
    every template's midrib stays in the leaf's own (x, z) plane, within 2 % of its length
    sideways (measured: 0 on all ten; the two midrib-frame sugar beets as first built, with
    the scanner's pose kept, swung 54 and 46 % sideways with 51 degrees of twist), and a
    midrib-frame template records the pose that was taken out."""
    from leafsurf.library.store import Library

    lib = Library.bundled()
    for sp in lib.species():
        for t in lib[sp]:
            s, keep = _midrib(t)
            L = _length(keep)
            assert np.abs(keep[:, 1]).max() <= 0.02 * L, t.source
            assert _plane_deviation(keep) <= 0.02 * L, t.source
            assert np.all(t.midrib[:, 1] == 0) and np.all(t.twist == 0), t.source
            if t.frame == "midrib":
                pose = t.stats["scan_pose"]
                assert pose["sideways"] > 0.02 and pose["twist_degrees"] > 10, t.source


def test_midrib_length_is_the_placed_midribs_length_under_every_bending():
    """``LeafTemplate.midrib_length``: the arc of the midrib with its relief's arch, which
    'keep', 'remove' and a 60 degree bend all keep (to the spine discretization), in units
    of ``length`` (the chord of a plane-frame template; measured 0.9996-1.126 on the bundled
    templates, 1.0 to 4e-4 on the midrib-frame sugarbeet_ando_2)."""
    from leafsurf.library.store import Library

    lib = Library.bundled()
    got = []
    for sp in lib.species():
        for t in lib[sp]:
            s, a = t.midrib_arch
            k = (s >= 0) & (s <= 1)
            sa = np.column_stack([s[k], 0 * s[k], a[k]])
            for kw in ({}, {"bending": "remove"}, {"bending": "remove", "bend": np.radians(60)}):
                opts = dict(bend=0.0, twist=0.0, curl=0.0, profile="uniform", bending="keep",
                            width_scale=1.0)
                opts.update(kw)
                pts, _ = t.flat_mesh(resolution=2 if t.method == "cub" else None)
                xyz, _ = _deform(t, np.vstack([pts, sa]), **opts)
                placed = _length(xyz[len(pts):])
                assert placed == pytest.approx(t.midrib_length, rel=2e-3), (t.source, kw)
            got.append(t.midrib_length)
    assert 1.0 <= min(got) + 1e-3 and max(got) <= 1.13

"""Turbid-medium theory and the random canopies that follow it: the checks of the ray caster.

A canopy of small leaves placed independently at random in a layer, with leaf area index
``LAI`` and leaf inclinations from a distribution ``f``, lets a beam from zenith angle theta
through with probability ``exp(-G(theta) LAI / cos theta)`` (Monsi & Saeki 1953), where
Ross' G-function ``G(theta) = int f(theta_l) psi(theta, theta_l) d theta_l`` is the mean
projection of unit leaf area on the plane normal to the beam (Ross 1981, *The radiation
regime and architecture of plant stands*, ch. 2; leaf azimuths uniform). The inclination
distributions are de Wit's (1965): 'spherical' ``sin t``, 'planophile'
``2/pi (1 + cos 2t)``, 'erectophile' ``2/pi (1 - cos 2t)``, and 'horizontal' (all t = 0).

:func:`random_layer` builds such a canopy of square leaves, and ``rows`` of it a clumped one
(the same leaves in strips), which must not follow the theory.

Examples
--------
>>> round(G("spherical", 30.0), 6), round(G("horizontal", 60.0), 6)
(0.5, 0.5)
>>> round(float(gap_fraction(1.0, 0.5, 0.0)), 6)
0.606531
"""

from __future__ import annotations

import numpy as np
import trimesh

from .._validate import check_choice

__all__ = ["LADS", "G", "gap_fraction", "inclination_density", "sample_inclinations",
           "random_layer", "MAX_LAYER_LEAVES"]

LADS = ("spherical", "planophile", "erectophile", "horizontal")
MAX_LAYER_LEAVES = 2_000_000


def inclination_density(lad: str, t: np.ndarray) -> np.ndarray:
    """de Wit's leaf inclination density at inclinations ``t`` (radians, 0 = horizontal
    leaf), integrating to 1 over [0, pi/2] ('horizontal' has none: a point mass at 0)."""
    check_choice(lad, "lad", LADS[:3])
    t = np.asarray(t, dtype=float)
    if lad == "spherical":
        return np.sin(t)
    sign = 1.0 if lad == "planophile" else -1.0
    return 2 / np.pi * (1 + sign * np.cos(2 * t))


def _psi(zenith: float, t: np.ndarray) -> np.ndarray:
    """Mean |cos| between the beam and leaf normals of inclination t, azimuths uniform."""
    ct, cl = np.cos(zenith), np.cos(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (1 / np.tan(zenith)) * (1 / np.tan(t))
    x = np.where(np.isfinite(x), x, np.inf)
    out = ct * cl
    deep = np.abs(x) < 1
    phi = np.arccos(np.clip(x[deep], -1, 1))
    out[deep] = ct * cl[deep] * (1 + 2 / np.pi * (np.tan(phi) - phi))
    return out


def G(lad: str, zenith_deg: float, *, n: int = 20_001) -> float:
    """Ross' G-function of a leaf inclination distribution at a beam zenith angle (degrees).

    Numerical integration over ``n`` inclinations (midpoint rule; error below 1e-8).
    """
    check_choice(lad, "lad", LADS)
    z = np.radians(float(zenith_deg))
    if lad == "horizontal":
        return float(np.cos(z))
    t = (np.arange(n) + 0.5) * (np.pi / 2 / n)
    return float(np.sum(inclination_density(lad, t) * _psi(z, t)) * (np.pi / 2 / n))


def gap_fraction(lai, g, zenith_deg):
    """``exp(-G LAI / cos(zenith))``: the probability a beam crosses a turbid layer."""
    return np.exp(-np.asarray(g) * np.asarray(lai) / np.cos(np.radians(zenith_deg)))


def sample_inclinations(lad: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` inclinations (radians) drawn from the distribution (inverse of its CDF)."""
    check_choice(lad, "lad", LADS)
    if lad == "horizontal":
        return np.zeros(n)
    t = np.linspace(0, np.pi / 2, 4097)
    mid = 0.5 * (t[1:] + t[:-1])
    cdf = np.concatenate([[0.0], np.cumsum(inclination_density(lad, mid) * np.diff(t))])
    return np.interp(rng.random(n), cdf / cdf[-1], t)


def _square() -> trimesh.Trimesh:
    v = [[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]]
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def random_layer(lai: float, lad: str, *, width: float = 6.0, leaf: float = 0.1,
                 height: float = 0.5, rows: tuple[float, float] | None = None,
                 seed: int = 0):
    """A layer of square leaves at random: positions uniform, azimuths uniform,
    inclinations from ``lad``.

    Parameters
    ----------
    lai : float
        Leaf area index over the ``width x width`` ground square ``[0, width]²``.
    lad : {'spherical', 'planophile', 'erectophile', 'horizontal'}
    width : float
        Side of the ground square, units.
    leaf : float
        Side of a leaf, units.
    height : float
        Leaf centres in ``[leaf, leaf + height]`` (above z = 0).
    rows : (period, fill), optional
        Clumped: leaf centres only in strips ``x mod period < fill * period`` (same leaf
        area, so the strips are denser by ``1 / fill``).
    seed : int

    Returns
    -------
    Canopy
        One square prototype, one instance per leaf (``units=None``).
    """
    from .scene import Canopy
    check_choice(lad, "lad", LADS)
    n = int(round(lai * width * width / (leaf * leaf)))
    if not (1 <= n <= MAX_LAYER_LEAVES):
        raise ValueError(f"lai: {n} leaves, expected 1 to {MAX_LAYER_LEAVES}")
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, width, n), rng.uniform(0, width, n),
                           leaf + rng.uniform(0, height, n)])
    if rows is not None:
        period, fill = rows
        x = rng.uniform(0, width * fill, n)
        pos[:, 0] = np.floor(x / (period * fill)) * period + np.mod(x, period * fill)
    incl = sample_inclinations(lad, n, rng)
    az = rng.uniform(0, 2 * np.pi, n)
    spin = rng.uniform(0, 2 * np.pi, n)
    from scipy.spatial.transform import Rotation
    rot = Rotation.from_euler("zxz", np.column_stack([az, incl, spin])).as_matrix()
    m = np.tile(np.eye(4), (n, 1, 1))
    m[:, :3, :3] = rot * leaf
    m[:, :3, 3] = pos
    z = np.zeros(n, dtype=np.int64)
    return Canopy([_square()], ["leaf"], z, m, z, np.arange(n), np.arange(n),
                  np.full(n, lad))

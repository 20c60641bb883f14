"""The report figure of a fit (matplotlib, rendered to PNG).

Panels: all scan points; the selected points with the initial ones in bold; the reduced
triangulation coloured by mean vertex height; the fitted surface in scan coordinates (x, y, z
with units); the fitted surface shaded in a green scale with a colour bar of its height; the
error against the number of points, the greedy search's (maximum, RMS, 99th percentile, of an
interpolating surface; the maximum is not monotone) and the kept fit's own error in its stop
rule's measure at the points it kept; the fit's frame, noise, errors and size in words.
A flat leaf (z-range 0) has its errors drawn in scan units instead of % of the z-range.
"""

from __future__ import annotations

import os

import numpy as np

from .._atomic import save_png

__all__ = ["plot_fit", "report_figure"]

#: scan names longer than this get a line of their own in the first panel's title
_TITLE_NAME_CHARS = 24


def plot_fit(fit, path: str | os.PathLike, *, points: np.ndarray | None = None,
             dpi: int = 110) -> None:
    """Render the report of ``fit`` (:class:`leafsurf.fitting.fit.LeafFit`) to a PNG at ``path``
    (written atomically).

    Parameters
    ----------
    points : (n, 3) float, optional
        All scan points in the fitting frame (drawn in the first panel); the selected points
        are drawn if not given.
    dpi : int
        Resolution of the PNG (the figure is 20 x 9 inches).
    """
    import matplotlib.pyplot as plt

    fig = report_figure(fit, points=points)
    try:
        save_png(fig, path, dpi=dpi)
    finally:
        plt.close(fig)


def report_figure(fit, *, points: np.ndarray | None = None):
    """The report of ``fit`` as a matplotlib Figure (Agg backend), for :func:`plot_fit` or a
    caller's own saving; see the module docstring for its panels.

    Parameters
    ----------
    points : (n, 3) float, optional
        All scan points in the fitting frame; the fit's data points if not given.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LightSource, Normalize
    from matplotlib.tri import Triangulation as MplTri

    v = fit.vertices
    title = os.path.basename(fit.source) if fit.source else "leaf"
    fig = plt.figure(figsize=(20, 9), constrained_layout=True)
    gs = fig.add_gridspec(2, 4)
    midrib = type(fit.frame).__name__ == "MidribFrame"
    names = ("s", "t") if midrib else ("x", "y")
    u = f" ({fit.units})" if fit.units else ""
    outline = np.vstack([fit.outline, fit.outline[:1]])

    ax = fig.add_subplot(gs[0, 0])
    pts = points if points is not None else (fit.data if fit.data is not None else v)
    ax.scatter(pts[:, 0], pts[:, 1], s=1, c="0.4", lw=0)
    ax.plot(outline[:, 0], outline[:, 1], "-", c="tab:red", lw=0.8)
    # (a long scan name on a line of its own: the panel is a quarter of the figure wide)
    sep = "\n" if len(title) > _TITLE_NAME_CHARS else ": "
    ax.set_title(f"{title}{sep}{fit.stats['n_scan_points']} scan points and outline"
                 + (" (straightened)" if midrib else ""), fontsize=10 if midrib else None)
    _axes(ax, u, names)

    ax = fig.add_subplot(gs[0, 1])
    ax.triplot(v[:, 0], v[:, 1], fit.triangles, c="0.8", lw=0.4)
    ax.scatter(v[fit.n_initial:, 0], v[fit.n_initial:, 1], s=4, c="tab:blue", lw=0,
               label=f"inserted ({fit.n_points - fit.n_initial})")
    ax.scatter(v[:fit.n_initial, 0], v[:fit.n_initial, 1], s=28, c="k", lw=0,
               label=f"initial ({fit.n_initial})")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{fit.n_points} selected points ({fit.method.upper()}, "
                 f"{100 * fit.accuracy:g}% {fit.rule})")
    _axes(ax, u, names)

    ax = fig.add_subplot(gs[0, 2])
    zc = v[fit.triangles, 2].mean(axis=1)
    tpc = ax.tripcolor(MplTri(v[:, 0], v[:, 1], fit.triangles), facecolors=zc, cmap="viridis",
                       edgecolors="w", lw=0.2)
    fig.colorbar(tpc, ax=ax, shrink=0.8, label=f"mean vertex height{u}")
    ax.set_title(f"{len(fit.triangles)} triangles, coloured by height")
    _axes(ax, u, names)

    ax = fig.add_subplot(gs[0, 3], projection="3d")
    mesh = fit.mesh(resolution=2 if fit.curved_between_vertices else None)
    p = mesh.vertices
    ax.plot_trisurf(p[:, 0], p[:, 1], p[:, 2], triangles=mesh.faces, color="tab:green",
                    linewidth=0.1, edgecolor="0.3", alpha=0.9, shade=True)
    if fit.data is not None:
        raw = fit.to_scan(fit.data)[:: max(1, len(fit.data) // 1500)]
        ax.scatter(raw[:, 0], raw[:, 1], raw[:, 2], s=1, c="k", alpha=0.3)
    span = np.ptp(p, axis=0).max() / 2
    c = p.mean(axis=0)
    ax.set_xlim(c[0] - span, c[0] + span)
    ax.set_ylim(c[1] - span, c[1] + span)
    ax.set_zlim(c[2] - span, c[2] + span)
    ax.set_xlabel(f"x{u}")
    ax.set_ylabel(f"y{u}")
    ax.set_zlabel(f"z{u}")
    ax.set_box_aspect(None, zoom=0.85)               # room for the z label
    ax.set_title("fitted surface in scan coordinates", y=0.93)   # (3D axes: close to the box)

    ax = fig.add_subplot(gs[1, 0:2])
    x0, y0 = fit.outline.min(axis=0)
    x1, y1 = fit.outline.max(axis=0)
    n = 400
    gx, gy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, int(n * (y1 - y0) / (x1 - x0)) + 2))
    h = fit(gx, gy)
    dx = (x1 - x0) / (n - 1)
    lo, hi = _height_limits(h)
    cmap = plt.get_cmap("Greens")
    norm = Normalize(lo, hi)
    with np.errstate(invalid="ignore", divide="ignore"):     # a flat leaf: no relief to shade
        shade = LightSource(azdeg=315, altdeg=40).shade_rgb(
            cmap(norm(np.nan_to_num(h, nan=lo))), np.nan_to_num(h, nan=lo), vert_exag=1.0,
            dx=dx, dy=dx, blend_mode="soft")
    shade = np.nan_to_num(shade, nan=1.0)
    shade[np.isnan(h)] = 1.0
    ax.imshow(shade, origin="lower", extent=(x0, x1, gy[0, 0], gy[-1, 0]), interpolation="bilinear")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.8,
                 label=f"{'h' if midrib else 'z'}, height in the fitting frame{u}")
    ax.set_title("fitted surface, shaded")
    _axes(ax, u, names)

    ax = fig.add_subplot(gs[1, 2])
    _error_panel(ax, fit, u)

    ax = fig.add_subplot(gs[1, 3])
    ax.axis("off")
    st = fit.stats
    noise = fit.extra.get("noise", {})
    reason = fit.extra.get("frame_reason", type(fit.frame).__name__)
    lines = [reason if reason.startswith(("plane frame", "midrib frame")) else f"frame: {reason}"]
    if midrib:
        lines.append(f"base: {fit.frame.midrib.base_reason}")
    un = f" {fit.units}" if fit.units else ""
    pct = noise.get("rms_percent")
    pct = f" ({pct:.2f}% of z-range)" if pct is not None and np.isfinite(pct) else ""
    lines += [
        f"noise estimate: RMS {noise.get('rms', float('nan')):.3g}{un}{pct}, robust sigma "
        f"{noise.get('sigma', float('nan')):.3g}{un}"
        + (f"; locally noisier on {100 * noise['noisier_share']:.0f}%"
           if noise.get("noisier_share") else ""),
        f"vertical error (raw points): max {st.get('max_error', float('nan')):.3g}{un}, "
        f"RMS {st.get('rms_error', float('nan')):.3g}{un}, "
        f"p99 {st.get('p99_error', float('nan')):.3g}{un}",
    ]
    if "max_error_denoised" in st:
        lines.append(f"max error vs denoised surface: {st['max_error_denoised']:.3g}{un}")
    if "rms_3d" in st:
        lines.append(f"3D distance to surface: RMS {st['rms_3d']:.3g}{un}, max "
                     f"{st['max_3d']:.3g}{un} (median spacing {st['median_spacing_3d']:.3g}{un})")
    lines.append(f"{st['n_points']} of {st['n_scan_points']} points "
                 f"({100 * st['n_points'] / st['n_scan_points']:.1f}%)")
    import textwrap

    ax.text(0, 1, "\n".join(textwrap.fill(t, 54) for t in lines), va="top", fontsize=9,
            family="monospace", transform=ax.transAxes)
    return fig


def _height_limits(h: np.ndarray) -> tuple[float, float]:
    """Colour range of the shaded panel: the finite heights' range, widened to a unit
    around a flat leaf's single height so that the colour bar has a span."""
    finite = h[np.isfinite(h)]
    if not len(finite):
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if hi - lo <= 1e-12 * max(1.0, abs(lo)):
        return lo - 0.5, lo + 0.5
    return lo, hi


#: the greedy's curve and the kept fit's marker for each stop rule: (history attribute,
#: stats key of the kept fit's error in the same measure, label)
_RULE_MEASURE = {"denoised": ("max_error", "max_error_denoised", "max vs denoised surface"),
                 "max": ("max_error", "max_error", "max"),
                 "rms": ("rms_error", "rms_error", "RMS"),
                 "p99": ("p99_error", "p99_error", "99th pct")}


def _error_panel(ax, fit, u: str) -> None:
    """Error against the number of points: the greedy search's curves (an interpolating
    surface at each step), the stop threshold, and the kept fit's own error in its stop
    rule's measure at the number of points it kept (its approximating vertex values make it
    lower than the interpolating curve there). In % of the z-range, or in scan units for a
    flat leaf (z-range 0)."""
    hist = fit.history
    st = fit.stats
    zr = float(st["z_range"])
    if zr > 0:
        scale, ylabel, line = 100.0 / zr, "vertical error, % of z-range", 100 * fit.accuracy
        fmt = "{:.2g}%"
    else:
        scale, ylabel, line = 1.0, f"vertical error{u} (flat leaf: z-range 0)", st["threshold"]
        fmt = "{:.2g}" + (f" {fit.units}" if fit.units else "")
    ax.plot(hist.n_points, scale * hist.max_error, c="tab:red", lw=0.8, alpha=0.6,
            label="greedy: max")
    ax.plot(hist.n_points, scale * hist.rms_error, c="tab:blue", lw=0.8, alpha=0.6,
            label="greedy: RMS")
    ax.plot(hist.p99_n_points, scale * hist.p99_error, "o-", c="tab:green", ms=2, lw=0.8,
            alpha=0.6, label="greedy: 99th pct")
    ax.axhline(line, c="k", ls=":", lw=0.8, label=f"accuracy ({fmt.format(line)})")
    _, key, what = _RULE_MEASURE.get(fit.rule, _RULE_MEASURE["max"])
    kept = st.get(key, st.get("rule_error"))
    values = [scale * hist.max_error, scale * hist.rms_error, scale * hist.p99_error, [line]]
    if kept is not None and np.isfinite(kept):
        ax.axvline(fit.n_points, c="0.4", ls="--", lw=0.8)
        ax.plot([fit.n_points], [scale * kept], "*", c="k", ms=13, zorder=5,
                label=f"kept fit ({fit.n_points} points): {what} {fmt.format(scale * kept)}")
        values.append([scale * kept])
    positive = np.concatenate([np.asarray(v, float).ravel() for v in values])
    positive = positive[np.isfinite(positive) & (positive > 0)]
    if len(positive) and positive.max() > positive.min():
        ax.set_yscale("log")
    ax.set_xlabel("number of points")
    ax.set_ylabel(ylabel)
    ax.set_title("error against number of points (greedy search, and the kept fit)")
    ax.legend(fontsize=8)


def _axes(ax, u: str, names=("x", "y")) -> None:
    ax.set_aspect("equal")
    ax.set_xlabel(f"{names[0]}{u}")
    ax.set_ylabel(f"{names[1]}{u}")

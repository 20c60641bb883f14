"""
Fit a bundled scan
==================

Fit a real sugar beet leaf scan (1,824 points, bundled with leafsurf) with the Clough-Tocher
(CUB) surface to 5 % of its z-range, look at what the fit kept, and draw its report.

The same from the command line::

    leafsurf fit sample:sugarbeet_ando_4 --method cub --accuracy 5% --units mm \\
        -o leaf.fit.json --report leaf.png
"""

# %%
# The fit
# -------
# ``fit_leaf`` reads, cleans and fits the scan. This leaf folds over its least-squares
# plane, so the default ``frame='auto'`` fits it in the curvilinear midrib frame.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import leafsurf
from leafsurf.data import sample_scan
from leafsurf.fitting.report import plot_fit

fit = leafsurf.fit_leaf(sample_scan("sugarbeet_ando_4"), method="cub", accuracy="5%",
                        units="mm")
print(type(fit.frame).__name__, "-", fit.n_points, "points kept of",
      fit.stats["n_scan_points"])
print(fit.extra["frame_reason"])
noise = fit.extra["noise"]
print(f"noise RMS: {noise['rms']:.2f} mm ({noise['rms_percent']:.1f} % of the z-range)")

# %%
# The fit is a scipy-style callable in the fitting frame, NaN outside the outline.
z = fit(fit.data[:5, 0], fit.data[:5, 1])
print(z)

# %%
# The report
# ----------
# ``plot_fit`` (``--report``) writes the report figure: the scan and its outline, the
# selected points, the triangulation, the surface in scan coordinates, the shaded surface,
# and the error against the number of points.
out = Path(tempfile.mkdtemp())
plot_fit(fit, out / "report.png")
plt.figure(figsize=(9, 6))
plt.imshow(plt.imread(out / "report.png"))
plt.axis("off")
plt.show()

"""
Build a species library from scans
==================================

Fit two bundled sugar beet scans into normalized leaf templates, add them to a new library
folder, and draw the species mean with its spread.

The same from the command line::

    leafsurf library add sample:sugarbeet_ando_2 sample:sugarbeet_ando_4 \\
        --species "sugar beet" --method lin --accuracy 5% --units mm --library my_library
    leafsurf library list --library my_library
    leafsurf library show "sugar beet" --library my_library -o mean.png
"""

# %%
# Fit and add
# -----------
# ``add_scans`` fits every scan first (:func:`~leafsurf.fitting.fit.fit_leaf`), normalizes
# each into a :class:`~leafsurf.library.template.LeafTemplate` (base at the origin, midrib
# along +x from 0 to 1) and only then writes them, atomically.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from leafsurf.data import sample_scan
from leafsurf.library.store import add_scans, plot_mean

folder = Path(tempfile.mkdtemp()) / "my_library"
lib, names = add_scans(folder, [sample_scan("sugarbeet_ando_2"), sample_scan("sugarbeet_ando_4")],
                       "sugar beet", method="lin", accuracy="5%", units="mm")
print(names)
for t in lib["sugar beet"]:
    print(f"{t.source}: blade {t.length:.1f} {t.units} long, {t.width:.1f} wide, "
          f"{len(t.vertices)} vertices")

# %%
# The library on disk: one folder per species, one JSON file per template.
print(sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*.json")))

# %%
# The species mean
# ----------------
# The mean outline with a +-1 sd band of the half-widths, the mean relief h(s, t) and its
# standard deviation, in units of the blade length.
plot_mean(lib, "sugar beet", folder / "mean.png")
plt.figure(figsize=(9, 4))
plt.imshow(plt.imread(folder / "mean.png"))
plt.axis("off")
plt.show()

"""
An L-system canopy to USD, and its light
========================================

Grow the ``soybean_rows`` model (six soybean plants in two rows, placed by the L-system
itself, with leaves from the bundled library), write it as a USD PointInstancer, read it back
and compute the light each leaf intercepts under a 60-degree sun.

The same from the command line::

    leafsurf canopy lsystem_examples/soybean_rows.py --plants 1 --age 10 -o rows.usdc --png rows.png
    leafsurf light rows.usdc --sun 60,180 -o light.csv --png light.png
"""

# %%
# The plant model
# ---------------
# A plant model is a Python file defining ``SPECIES``, ``UNITS``, ``LEAF`` and
# ``lsystem(age)`` (see :doc:`/models`), or an ``.lpy`` file.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import leafsurf
from leafsurf.canopy.light import plot_light
from leafsurf.canopy.plants import build_canopy
from leafsurf.canopy.usd import write_usd_canopy

model = Path(leafsurf.__file__).resolve().parents[1] / "lsystem_examples" / "soybean_rows.py"
canopy = build_canopy(model, plants=1, age=10)
print(f"{len(canopy)} leaves of {len(canopy.prototypes)} shapes, units: {canopy.units}")

# %%
# USD
# ---
# Every distinct leaf shape once, as a prototype of a ``UsdGeom.PointInstancer``; stems as
# meshes. The file is read back with usd-core.
from pxr import Usd, UsdGeom  # noqa: E402

out = Path(tempfile.mkdtemp())
write_usd_canopy(out / "rows.usdc", canopy)
stage = Usd.Stage.Open(str(out / "rows.usdc"))
instancers = [p for p in stage.Traverse() if p.IsA(UsdGeom.PointInstancer)]
print(instancers[0].GetPath(), len(UsdGeom.PointInstancer(instancers[0]).GetProtoIndicesAttr().Get()),
      "instances; metersPerUnit", UsdGeom.GetStageMetersPerUnit(stage))

# %%
# Light
# -----
# Parallel rays from a sun 60 degrees above the horizon, from the south; the result holds
# each leaf's intercepted fraction and the canopy's.
result = leafsurf.intercept(canopy, sun=(60, 180), rays=40_000)
print(f"canopy interception: {result.total:.3f}")
plot_light(out / "light.png", canopy, result, size=(600, 600))
plt.figure(figsize=(6, 6))
plt.imshow(plt.imread(out / "light.png"))
plt.axis("off")
plt.show()

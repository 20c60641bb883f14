"""The flat module names of earlier leafsurf versions, kept importable.

``import leafsurf.fit`` or ``from leafsurf.lpy import leaf_geometry`` (as ``.lpy`` models
written for those versions do) load the module at its place in the stage subpackages and
register it under the old name too. leafsurf's own code uses the new names only.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys

#: old name -> module now
MOVED = {
    "leafsurf.scan": "leafsurf.scans.cloud", "leafsurf.clean": "leafsurf.scans.clean",
    "leafsurf.synthetic": "leafsurf.scans.synthetic",
    **{f"leafsurf.{m}": f"leafsurf.fitting.{m}" for m in (
        "frame", "midrib", "outline", "triangulation", "interpolate", "reduce", "denoise",
        "approximate", "decimate", "fit", "report", "table", "_tin", "_ct_kernels",
        "_simplify")},
    "leafsurf.template": "leafsurf.library.template", "leafsurf.guide": "leafsurf.library.guide",
    "leafsurf.instance": "leafsurf.library.instance", "leafsurf.lpy": "leafsurf.lsystem.lpy",
    "leafsurf.plants": "leafsurf.canopy.plants", "leafsurf.light": "leafsurf.canopy.light",
    "leafsurf.export.usd_canopy": "leafsurf.canopy.usd",
    "leafsurf.export.caribu": "leafsurf.canopy.caribu",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.machinery.ModuleSpec(fullname, self)
        return None

    def create_module(self, spec):
        module = importlib.import_module(MOVED[spec.name])
        self._spec = module.__spec__           # the import system overwrites it next
        return module

    def exec_module(self, module):
        # keep the module's own spec: with the alias's, its relative imports would warn
        # (__package__ != __spec__.parent) and pickle would name the old module
        module.__spec__ = self._spec


if not any(isinstance(f, _Alias) for f in sys.meta_path):
    sys.meta_path.append(_Alias())

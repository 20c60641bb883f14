"""The L-system side of leafsurf: read L-strings, run L-Py's turtle, write L-systems in Python.

Plain Python (numpy only): L-Py and PlantGL are not needed.

- :func:`parse_lstring` reads a bracketed, parametric L-string (as L-Py prints it) into
  :class:`Module` objects; :func:`format_lstring` prints modules back exactly as L-Py does.
- :func:`interpret` runs the turtle and returns an :class:`Interpretation`: a
  :class:`LeafPlacement` (position and Heading/Left/Up frame, world coordinates) for each leaf
  module and a :class:`StemSegment` for each ``F``; frames match L-Py's to ~1e-15.
- :class:`LSystem` is a parametric L-system written in Python (axiom, productions,
  decomposition and interpretation rules as functions); :func:`read_lpy` runs an ``.lpy``
  file (L-Py's language: multi-line rules, contexts, groups, decomposition, ``Start``/``End``...)
  without L-Py: :mod:`~leafsurf.lsystem.lpysource` translates the text,
  :mod:`~leafsurf.lsystem.engine` applies the rules, :mod:`~leafsurf.lsystem.lpyruntime` is the
  namespace with L-Py's names.
- :mod:`leafsurf.lsystem.lpy` is the adapter for L-Py models: ``leaf_geometry`` and
  ``register_surface`` put library leaves into PlantGL shapes (imported on use; it alone needs
  :mod:`leafsurf.library`).

May import: :mod:`leafsurf.library` (the adapter only), :mod:`leafsurf.export` and the core
modules.
"""

from .lstring import (MODULE_ALIASES, TURTLE_MODULE_NAMES, LStringSyntaxError,
                      LSystemError, Module, format_lstring, parse_lstring)
from .errors import (LpySyntaxError, LSystemSizeError, ModelFileError, ModelRunError,
                     UnsupportedConstructError)
from .parametric import LSystem
from .lpyfile import LpyLSystem, read_lpy
from .turtle import (Interpretation, LeafPlacement, ModelTurtleError, StemSegment,
                     TurtleModuleError, TurtleWarning, UnsupportedModuleError, interpret)

__all__ = [
    "parse_lstring",
    "format_lstring",
    "interpret",
    "LSystem",
    "read_lpy",
    "Module",
    "Interpretation",
    "LeafPlacement",
    "StemSegment",
    "LSystemError",
    "LStringSyntaxError",
    "UnsupportedModuleError",
    "ModelTurtleError",
    "TurtleModuleError",
    "TurtleWarning",
    "LpyLSystem",
    "ModelFileError",
    "LpySyntaxError",
    "UnsupportedConstructError",
    "ModelRunError",
    "LSystemSizeError",
    "TURTLE_MODULE_NAMES",
    "MODULE_ALIASES",
]

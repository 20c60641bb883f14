"""The namespace a model's Python code runs in: the names L-Py gives it.

``produce`` / ``nproduce`` (as translated by :mod:`leafsurf.lsystem.lpysource`),
``getIterationNb``, ``useGroup``, ``getGroup``, ``Stop``, ``forward``, ``backward``,
``isForward``,
``Lstring``, ``extern``, ``context()`` (with ``context.turtle.setSurface``, ``context[name]``,
``context.options``), the functions of :mod:`math`, and, for the ``INITIALISATION`` section
written by L-Py's editor, its scalars, functions and curves: PlantGL's curves and
``QuantisedFunction`` are evaluated as PlantGL does (:mod:`leafsurf.lsystem.pglcurves`); other
PlantGL objects (materials, patches) are stand-ins that refuse to be evaluated or printed
(:class:`PlantGLStandIn`).
"""

from __future__ import annotations

import builtins
import math
from typing import Any, Mapping

from .errors import UnsupportedConstructError
from .lpysource import FILLED_QUERIES
from .lstring import Module, format_lstring
from .pglcurves import CURVE_NAMES, PLANTGL_TYPES

__all__ = ["LpyRuntime", "Lstring", "PlantGLStandIn"]


class Lstring(list):
    """An L-string as L-Py's ``Lstring``: a list of :class:`Module` printed as L-Py prints
    it; made from text (``Lstring('F(1)A')``) or from modules."""

    def __init__(self, value: Any = (), names=()):
        self.names = frozenset(names)
        super().__init__(self._modules(value))

    def _modules(self, value: Any) -> list[Module]:
        """Modules of ``value``: L-string text (parsed with the model's declared names),
        modules, or ``(name, args)`` tuples."""
        if isinstance(value, str):
            from .lpysource import parse_lpy

            value = parse_lpy(value, self.names)
        elif isinstance(value, Module):
            value = [value]
        from .lpysource import canonical

        return [canonical(Module(m[0], tuple(m[1])) if isinstance(m, tuple) else m, self.names)
                for m in value]

    # L-Py's Lstring takes text where it takes modules: ``lstring += 'B'``,
    # ``lstring.append('A(1)')``, ``lstring == 'BSA'`` (compared module by module)
    def __iadd__(self, other):
        self.extend(self._modules(other))
        return self

    def __add__(self, other):
        return Lstring(list(self) + self._modules(other), self.names)

    def __radd__(self, other):
        return Lstring(self._modules(other) + list(self), self.names)

    def append(self, value) -> None:
        self.extend(self._modules(value))

    def insert(self, index, value) -> None:
        self[index:index] = self._modules(value)

    def __eq__(self, other):
        if isinstance(other, str):
            other = self._modules(other)
        return list.__eq__(self, other)

    def __ne__(self, other):
        return not self == other

    __hash__ = None

    def __str__(self) -> str:
        return format_lstring(self)

    __repr__ = __str__


#: L-Py functions a model may call that the reader does not implement: calling one is
#: refused at the line of the call (not a NameError)
_REFUSED_FUNCTIONS = (
    "InLeftContext", "inLeftContext", "InRightContext", "inRightContext",
    "InNewLeftContext", "inNewLeftContext", "InNewRightContext", "inNewRightContext",
    "Lsystem", "DiscardNewString", "isDiscardedNewString", "getModule", "ModuleClass",
)


class _RefusedName:
    """A stand-in for L-Py's function or class ``name``: calling it or asking it anything
    is refused (at the model's line), not a NameError."""

    def __init__(self, name: str, what: str = "L-Py's function {}()"):
        object.__setattr__(self, "_what", what.format(name))

    def _refuse(self, *args, **kwargs):
        raise UnsupportedConstructError(self._what, None, None)

    __call__ = _refuse
    __len__ = __iter__ = __getitem__ = __bool__ = _refuse

    def __getattr__(self, key):
        if key.startswith("__"):
            raise AttributeError(key)
        self._refuse()


def _refused_function(name: str) -> _RefusedName:
    return _RefusedName(name)


#: what ``End(lstring, scene)`` / ``EndEach(lstring, scene)`` is given: the scene needs
#: PlantGL, so using it (its length, its shapes) is refused; a hook that ignores it runs
SCENE_STAND_IN = _RefusedName("", "the scene given to End / EndEach (it needs PlantGL)")


class PlantGLStandIn:
    """A PlantGL object made without PlantGL (in the ``INITIALISATION`` section or the
    model's code): kept so the code runs (a material handed to the turtle, a curve put in the
    namespace) but refused as soon as the model computes with it or prints it, since
    PlantGL's numbers cannot be promised."""

    def __init__(self, kind: str, *args, **kwargs):
        object.__setattr__(self, "_kind", kind)
        object.__setattr__(self, "name", kwargs.get("name", ""))
        object.__setattr__(self, "_where", (None, None))

    def _refuse(self, what: str):
        path, line = self._where
        label = f"{self._kind} {self.name!r}" if self.name else self._kind
        raise UnsupportedConstructError(
            f"{what} the PlantGL {label}", path, line,
            "PlantGL is not installed: leafsurf's reader keeps PlantGL objects (curves, "
            "vectors, materials) only where the model does not compute with them")

    def __setattr__(self, key, value):
        object.__setattr__(self, key, value)

    def __getattr__(self, key):
        if key.startswith("__"):
            raise AttributeError(key)
        self._refuse(f"using '.{key}' of")

    def __call__(self, *args, **kwargs):
        self._refuse("evaluating")

    def __repr__(self):
        self._refuse("printing")

    __str__ = __repr__

    def __iter__(self):
        self._refuse("iterating over")


def _refusing(what: str):
    def method(self, *args, **kwargs):
        self._refuse(what)
    return method


for _name in ("__float__", "__int__", "__index__", "__bool__", "__len__", "__getitem__",
              "__add__", "__radd__", "__sub__", "__rsub__", "__mul__", "__rmul__",
              "__truediv__", "__rtruediv__", "__neg__", "__abs__", "__lt__", "__le__",
              "__gt__", "__ge__", "__eq__", "__ne__"):
    setattr(PlantGLStandIn, _name, _refusing(f"using ({_name.strip('_')})"))
del _name


_PLANTGL_TYPES: tuple[type, ...] = ()


def check_parameters(items: list, queries: bool = False) -> list:
    """``items`` (``(name, args)`` of a successor or an axiom), refused if a module parameter
    is a PlantGL object (a curve, a vector, a material...): L-Py prints PlantGL's text for it in
    the L-string and its turtle draws it (``SetGuide(curve, length)``), which leafsurf does not
    promise; with ``queries`` (the model's rules query the turtle), so is a query module that
    L-Py would fill with a vector (``?P`` without parameters). Called from the model's line
    that makes the modules, so the refusal names it. L-Py's ``newmodule(name, ...)`` (``new``)
    whose name is computed is made here."""
    from .lpysource import NEW_MODULE, new_module

    global _PLANTGL_TYPES
    if not _PLANTGL_TYPES:
        _PLANTGL_TYPES = (PlantGLStandIn, *PLANTGL_TYPES)
    if any(isinstance(item, tuple) and item and item[0] in NEW_MODULE for item in items):
        items = [new_module(item[0], tuple(item[1]))
                 if isinstance(item, tuple) and item and item[0] in NEW_MODULE else item
                 for item in items]
    for item in items:
        args = item[1] if isinstance(item, tuple) else getattr(item, "args", ())
        if queries and (not args or len(args) == 1 and not isinstance(args[0], (int, float))):
            name = item[0] if isinstance(item, tuple) else item.name
            if name in FILLED_QUERIES:
                raise UnsupportedConstructError(
                    f"the query module {name} with {'no parameter' if not args else 'a '}"
                    f"{'' if not args else type(args[0]).__name__}", None, None,
                    "L-Py fills it with a PlantGL Vector3; give it three parameters: "
                    f"{name}(x, y, z)")
        for a in args:
            if isinstance(a, _PLANTGL_TYPES):
                kind = getattr(a, "_kind", None) or type(a).__name__
                name = a.__dict__.get("name") if hasattr(a, "__dict__") else ""
                label = f"{kind} {name!r}" if name else kind
                module = item[0] if isinstance(item, tuple) else item.name
                raise UnsupportedConstructError(
                    f"the PlantGL {label} as a parameter of the module {module!r}",
                    None, None, "L-Py prints PlantGL's text for it in the L-string and its "
                    "turtle draws it; leafsurf evaluates curves (getPointAt, "
                    "QuantisedFunction) but neither prints nor draws them")
    return items


class _StandInModule:
    """``openalea.plantgl.all`` (and ``.math``) inside the INITIALISATION section without
    PlantGL: every name is a stand-in constructor."""

    #: what ``from openalea.plantgl.all import *`` gives: the curves evaluated without
    #: PlantGL and stand-ins for the objects models commonly make
    __all__ = sorted(set(CURVE_NAMES) | {
        "Material", "Color3", "Color4", "Texture2D", "ImageTexture", "NurbsPatch",
        "BezierPatch", "TriangleSet", "QuadSet", "FaceSet", "Shape", "Scene", "Sphere",
        "Cylinder", "Cone", "Disc", "Box", "Frustum", "Translated", "Scaled", "Oriented",
        "AxisRotated", "EulerRotated", "Group", "Extrusion", "Swung", "Revolution",
        "Paraboloid", "Tapered", "Transformed", "ElevationGrid", "AmapSymbol", "PointSet",
        "Text", "Font", "AsymmetricHull", "ExtrudedHull", "Mesh", "Polyline2D",
        "Color4Array", "Color3Array"})

    def __init__(self, where):
        self._where = where

    def __getattr__(self, kind):
        if kind.startswith("__"):
            raise AttributeError(kind)
        if kind in CURVE_NAMES:
            return CURVE_NAMES[kind]

        def make(*args, **kwargs):
            obj = PlantGLStandIn(kind, *args, **kwargs)
            object.__setattr__(obj, "_where", self._where)
            return obj
        return make


class _Turtle:
    """What a model may ask of the turtle before drawing: surfaces and materials are
    recorded (leafsurf's own leaves are placed at the leaf modules)."""

    def __init__(self):
        self.surfaces: dict[str, Any] = {}
        #: the options :func:`leafsurf.lsystem.lpy.register_surface` gave each surface it
        #: registered (``length``, ``library``, ``bend``...): what a canopy places at ``~``
        self.surface_options: dict[str, dict] = {}
        self.materials: dict[int, Any] = {}

    def setSurface(self, name, geometry):
        self.surfaces[name] = geometry

    def setMaterial(self, index, material):
        self.materials[int(index)] = material

    def __getattr__(self, key):
        if key.startswith("__"):
            raise AttributeError(key)
        return lambda *a, **k: None            # setColorList, setWidth... change no string


#: L-Py's options (``context.options.setSelection(name, value)``) that change the derived
#: string, with the values the reader follows; another value is refused
_OPTION_VALUES = {
    "Early return when no matching": (0, 1),   # 0: a step without a match does not end it
    "String matching": (1,),                    # 1: as an axial tree (contexts skip branches)
    "Module inheritance": (0,),
    "Module matching": (2,),                    # *args and argument value constraints
    "Axiom decomposition": (0,),
}


class _Options:
    """L-Py's editor options: the few that change the derived string are kept (see
    ``_OPTION_VALUES``), the others (optimisation, display...) change no string."""

    def __init__(self):
        self.early_return = True

    def setSelection(self, name, value, *args, **kwargs):
        if name in _OPTION_VALUES:
            if value not in _OPTION_VALUES[name]:
                raise UnsupportedConstructError(f"the option {name!r} set to {value!r}")
            if name == "Early return when no matching":
                self.early_return = bool(value)
        return None

    def __getattr__(self, key):
        if key.startswith("__"):
            raise AttributeError(key)
        return lambda *a, **k: None


class ReaderContext:
    """``context()``: the model's namespace as a mapping, with a ``turtle`` and ``options``.
    ``leafsurf_reader`` tells :func:`leafsurf.lsystem.lpy.register_surface` it runs without
    L-Py (the surface is recorded, not built)."""

    leafsurf_reader = True

    def __init__(self, namespace: dict):
        self._ns = namespace
        self.turtle = _Turtle()
        self.options = _Options()
        self.animation_timestep = None

    def __getitem__(self, key):
        return self._ns[key]

    def __setitem__(self, key, value):
        self._ns[key] = value

    def __contains__(self, key):
        return key in self._ns

    def get(self, key, default=None):
        return self._ns.get(key, default)


class LpyRuntime:
    """State of one model's run: the namespace, the ``nproduce`` buffer, the iteration number,
    the active rule group.

    Parameters
    ----------
    path : str
        The model file (for messages).
    parameters : mapping
        Values of the model's ``extern(...)`` parameters.
    names : set of str
        Declared module names (for ``Lstring('...')``).
    """

    def __init__(self, path: str, parameters: Mapping[str, Any], names=(),
                 queries: bool = False):
        self.path = path
        self.queries = queries
        self.parameters = dict(parameters)
        self.used_parameters: set[str] = set()
        self.names = set(names)
        self.buffer: list = []
        self.iteration = 0
        self.group = 0
        self.stopped = False
        self.forward = True
        self.namespace: dict[str, Any] = {}
        self.context = ReaderContext(self.namespace)
        self._build()

    def _build(self) -> None:
        ns = self.namespace
        for k in dir(math):
            if not k.startswith("_"):
                ns[k] = getattr(math, k)
        ns.update({
            "__name__": "__lpy__", "__file__": self.path,
            "__lpy_produce__": self.produce, "__lpy_nproduce__": self.nproduce,
            "__lpy_check__": self.check,
            "nproduce": self.nproduce_lstring, "getIterationNb": self.get_iteration,
            "useGroup": self.use_group, "getGroup": lambda: self.group,
            "Stop": self.stop, "forward": self.set_forward, "isForward": lambda: self.forward,
            "backward": self.backward, "extern": self.extern, "context": self.get_context,
            "execContext": self.get_context,
            "Lstring": lambda value=(): Lstring(value, self.names),
            "AxialTree": lambda value=(): Lstring(value, self.names),
        })
        for name in _REFUSED_FUNCTIONS:
            ns.setdefault(name, _refused_function(name))
        ns["__builtins__"] = dict(vars(builtins), __import__=self._import)

    # ----------------------------------------------------------------- L-Py's names
    def produce(self, items: list) -> list:
        out = self.buffer + check_parameters(items, self.queries)
        self.buffer = []
        return out

    def nproduce(self, items: list) -> None:
        self.buffer.extend(check_parameters(items, self.queries))

    def check(self, items: list) -> list:
        return check_parameters(items, self.queries)

    def nproduce_lstring(self, value) -> None:
        """``nproduce(lstring)`` called as a function (L-Py allows both forms)."""
        self.buffer.extend(Lstring(value, self.names))

    def clear(self) -> None:
        self.buffer = []

    def take_buffer(self) -> list | None:
        """What was ``nproduce``-d since the last :meth:`clear` (emptied), or None if nothing."""
        out, self.buffer = self.buffer, []
        return out or None

    def get_iteration(self) -> int:
        return self.iteration

    def use_group(self, group) -> None:
        self.group = int(group)

    def stop(self) -> None:
        self.stopped = True

    def backward(self) -> None:
        self.forward = False

    def set_forward(self) -> None:
        self.forward = True

    def extern(self, **kw) -> None:
        for k, v in kw.items():
            self.namespace[k] = self.parameters.get(k, v)
            self.used_parameters.add(k)

    def get_context(self) -> ReaderContext:
        return self.context

    def _import(self, name, globals=None, locals=None, fromlist=(), level=0):
        if name == "openalea.plantgl.all" or name.startswith("openalea.plantgl"):
            try:
                return builtins.__import__(name, globals, locals, fromlist, level)
            except ImportError:
                mod = _StandInModule((self.path, None))
                if fromlist:
                    return mod
                root = type("openalea", (), {})()
                root.plantgl = type("plantgl", (), {})()
                root.plantgl.all = mod
                root.plantgl.math = mod
                return root
        if name == "openalea.lpy" or name.startswith("openalea.lpy."):
            try:
                return builtins.__import__(name, globals, locals, fromlist, level)
            except ImportError:
                raise UnsupportedConstructError(f"'import {name}' in the model", self.path,
                                                None, "it needs L-Py itself") from None
        return builtins.__import__(name, globals, locals, fromlist, level)


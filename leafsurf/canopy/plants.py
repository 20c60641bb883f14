"""Whole plants and canopies from L-system models, with leafsurf leaves at the leaf symbols.

A *plant model* is an L-system that grows with age and names its leaves ``Leaf(length, bend)``
(length in the model's units, bend in degrees of droop). It is either

* a plain-Python file defining ``lsystem(age) -> leafsurf.lsystem.LSystem`` and the constants
  ``SPECIES`` (a species of the leaf library) and ``UNITS`` (e.g. ``'mm'``), as in
  ``lsystem_examples/*.py``, or
* an ``.lpy`` file with ``extern(AGE=...)`` whose code defines ``SPECIES`` (and optionally
  ``UNITS``, ``ASPECT``; read from the model's names once its code has run): run by L-Py when
  it is installed (its string read with the module names the model declares), otherwise by
  :func:`leafsurf.lsystem.lpyfile.read_lpy` (L-Py's language; ``docs/lpy_support.md`` lists
  what it supports and refuses).

Both apply their interpretation rules before leafsurf's turtle draws the string (except to
the ``Leaf`` modules). Without an age a model grows to its own default
(:meth:`PlantModel.age`). Every ``Leaf`` is checked before a leaf is made
(:func:`check_leaves`), and leaves reaching below the ground warn
(:class:`BelowGroundWarning`).

A model's own failure (a syntax error, an exception in a rule or in ``lsystem(age)``) is one
:class:`~leafsurf.lsystem.errors.ModelRunError` naming the model file and its line; a
derivation stops at the module limit (:func:`leafsurf.lsystem.errors.max_modules_limit`).

:func:`grow` derives the model at an age and interprets it with leafsurf's turtle (L-Py's
frames); :func:`build_canopy` places plants on a layout, each leaf an instance of a template of
the species (chosen per leaf, seeded), bent as the model asks, with every distinct leaf shape
once as a prototype (bends are rounded to ``bend_step`` degrees so a canopy has few shapes).
"""

from __future__ import annotations

import importlib.util
import os
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .._errors import LeafsurfError
from ..units import UNITS, meters_per_unit, unit_key

__all__ = ["PlantModel", "load_model", "grow", "build_canopy", "plant_groups", "plant_bases",
           "check_leaves", "leaf_length_limit", "below_ground", "BelowGroundWarning",
           "plot_canopy", "cluster_triangles", "plot_mesh", "UNIT_METERS", "DEFAULT_AGE"]

#: metres per unit of the length units a model may declare (the table of leafsurf.units)
UNIT_METERS = UNITS


@dataclass(frozen=True)
class PlantModel:
    """An L-system plant model.

    Attributes
    ----------
    name : str
    lsystem : callable
        ``lsystem(age) -> LSystem``.
    species : str
        Species of its leaves in the leaf library.
    units : str
        Length unit of the model (``'mm'``, ``'cm'``, ``'m'``).
    leaf_params : tuple of str
        Names of the ``Leaf`` module's parameters.
    """

    name: str
    lsystem: Callable
    species: str
    units: str = "mm"
    leaf_params: tuple[str, ...] = ("length", "bend")
    #: maximum blade width over blade length of its leaves (``ASPECT`` in the model), None:
    #: the templates' own (a grass model sets it: the library's blades may be seedlings')
    aspect: float | None = None
    #: the model file (for messages)
    path: str | None = None
    #: the age the model grows to when none is given: an ``.lpy``'s ``extern(AGE=...)``
    #: default, a ``.py``'s default of ``lsystem(age=...)``; None: :data:`DEFAULT_AGE`
    default_age: int | None = None

    @property
    def path_is_lpy(self) -> bool:
        """Whether the model is an ``.lpy`` file (its lsystem is read from L-Py's text)."""
        return getattr(self.lsystem, "lpy", False)

    @property
    def meters_per_unit(self) -> float:
        return meters_per_unit(self.units, strict=True, what=f"model {self.name}: units")

    @property
    def where(self) -> str:
        """The model as messages name it: its file, else its name."""
        return self.path or self.name

    def age(self, age: int | None = None) -> int:
        """``age``, or the model's own default (:attr:`default_age`, else
        :data:`DEFAULT_AGE`) when it is None."""
        if age is None:
            return DEFAULT_AGE if self.default_age is None else int(self.default_age)
        from .._validate import check_count

        return check_count(age, "age", minimum=0)


#: the age of a model that declares none (no ``extern(AGE=...)``, no default of ``age``)
DEFAULT_AGE = 10


def _setting_line(text: str, name: str) -> int | None:
    """The first line of ``text`` (1-based) that assigns or declares ``name``, or None."""
    pat = re.compile(rf"(?<![\w.'\"]){name}\s*(=|,)|^\s*\(?\s*{name}\b")
    for k, raw in enumerate(text.split("\n"), 1):
        code = raw.split("#", 1)[0]
        if pat.search(code):
            return k
    return None


def _setting_error(path: str, text: str, name: str, message: str):
    from ..lsystem.errors import ModelFileError

    return ModelFileError(f"{name}: {message}", path, _setting_line(text, name))


def _aspect(value, path: str, text: str = "") -> float | None:
    """A model's ``ASPECT``: None, or a number in (0, 2]."""
    if value is None:
        return None
    try:
        a = float(value) if not isinstance(value, (bool, str)) else float("nan")
    except (TypeError, ValueError):
        a = float("nan")
    if not 0 < a <= 2:
        raise _setting_error(path, text, "ASPECT", "the maximum blade width over length must "
                             f"be a number in (0, 2], got {value!r}")
    return a


_MISSING = object()


def _settings(get: Callable[[str], object], path: str, text: str) -> dict:
    """The checked ``SPECIES``, ``UNITS`` (default ``'mm'``) and ``ASPECT`` of a model whose
    evaluated names ``get(name)`` gives (``_MISSING`` when the model does not define it)."""
    species = get("SPECIES")
    if species is _MISSING:
        from ..lsystem.errors import ModelFileError

        raise ModelFileError("no SPECIES: a plant model names the species of its leaves in "
                             "the leaf library (SPECIES = 'soybean')", path)
    if not isinstance(species, str) or not species.strip():
        raise _setting_error(path, text, "SPECIES", "expected the name of a species of the "
                             f"leaf library (a string), got {species!r}")
    units = get("UNITS")
    units = "mm" if units is _MISSING else units
    if not isinstance(units, str) or unit_key(units) not in UNITS:
        raise _setting_error(path, text, "UNITS", f"expected one of {', '.join(UNITS)}, got "
                             f"{units!r}")
    aspect = get("ASPECT")
    return {"species": species, "units": units,
            "aspect": _aspect(None if aspect is _MISSING else aspect, path, text)}


def _py_default_age(fn: Callable, path: str) -> int | None:
    """The default of a ``.py`` model's ``lsystem(age=...)``, or None."""
    import inspect

    try:
        params = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):
        return None
    if not params or params[0].default is params[0].empty:
        return None
    return _checked_age(params[0].default, path, "the default of lsystem(age)")


def _checked_age(value, path: str, what: str) -> int:
    from ..lsystem.errors import ModelFileError

    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not np.isfinite(value) or value != int(value) or value < 0:
        raise ModelFileError(f"{what} must be a whole number >= 0, got {value!r}", path)
    return int(value)


def _load_py(path: str, name: str) -> PlantModel:
    from ..lsystem.errors import model_error
    from ..lsystem.lpyfile import _read_text

    spec = importlib.util.spec_from_file_location(f"leafsurf_model_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    try:
        # (compiled here rather than by spec.loader.exec_module, which would write a
        # __pycache__ folder beside the user's model)
        with open(path, "rb") as fh:
            exec(compile(fh.read(), path, "exec"), mod.__dict__)
    except LeafsurfError:
        raise
    except Exception as exc:  # noqa: BLE001 - the model's own error, with its line
        raise model_error(exc, path, "the model failed to load") from None
    if not callable(getattr(mod, "lsystem", None)):
        raise LeafsurfError(f"{path}: a plant model defines lsystem(age) and SPECIES")
    text = _read_text(path)
    settings = _settings(lambda key: getattr(mod, key, _MISSING), path, text)
    return PlantModel(name, _guarded(mod.lsystem, path), settings["species"],
                      settings["units"], _leaf_names(getattr(mod, "LEAF", _MISSING), path,
                                                     text),
                      settings["aspect"], path, _py_default_age(mod.lsystem, path))


def _leaf_names(value, path: str, text: str) -> tuple[str, ...]:
    """A ``.py`` model's ``LEAF``: a tuple or list of distinct parameter names (strings)
    among which ``length`` (required: a leaf is placed at its length); default
    ``('length', 'bend')``."""
    if value is _MISSING:
        return ("length", "bend")
    example = "LEAF = ('length', 'bend')"
    if not isinstance(value, (tuple, list)) or not all(isinstance(v, str) for v in value):
        raise _setting_error(path, text, "LEAF", "expected a tuple of the names of the Leaf "
                             f"module's parameters ({example}), got {value!r}")
    if "length" not in value:
        raise _setting_error(path, text, "LEAF", f"the Leaf module's parameters {tuple(value)}"
                             " do not name 'length': a leaf is placed at its length "
                             f"({example})")
    if len(set(value)) != len(value):
        raise _setting_error(path, text, "LEAF", f"a parameter is named twice in {value!r}")
    return tuple(value)


def _lpy_names(path: str) -> tuple[Callable[[str], object], int | None, bool, object]:
    """(``get(name)`` of the ``.lpy`` model's evaluated names, its default age, whether it
    has an ``AGE`` extern, the L-system read by leafsurf's reader or None): its code run by
    leafsurf's reader (or by L-Py when the reader refuses the model and L-Py is installed).
    The default age is the ``AGE`` extern's default, else the model's ``derivation length:``
    (its age is then its number of steps)."""
    from ..lsystem.errors import UnsupportedConstructError
    from ..lsystem.lpyfile import read_lpy

    try:
        lsys = read_lpy(path)
    except UnsupportedConstructError as exc:
        try:
            from openalea.lpy import Lsystem  # noqa: PLC0415 - optional, conda-only
        except ImportError:
            raise exc from None
        return _lpy_context_names(Lsystem, path)
    ns = lsys._first.runtime.namespace
    if "AGE" in lsys.externs:
        return (lambda key: ns.get(key, _MISSING)), _checked_age(
            ns["AGE"], path, "the AGE extern's default"), True, lsys
    return (lambda key: ns.get(key, _MISSING)), lsys.derivation_length, False, lsys


def _lpy_context_names(lsystem_class, path: str):
    """:func:`_lpy_names` by L-Py itself."""
    from ..lsystem.errors import model_error

    try:
        lsys = lsystem_class(path)
        ctx = lsys.context()
    except Exception as exc:  # noqa: BLE001 - L-Py's error in the model, one message
        raise model_error(exc, path, "reading the model with L-Py") from None

    def get(key):
        try:
            return ctx[key]
        except Exception:  # noqa: BLE001 - L-Py's context raises its own error for a miss
            return _MISSING
    age = get("AGE")
    if age is _MISSING:
        return get, getattr(lsys, "derivationLength", None), False, None
    return get, _checked_age(age, path, "the AGE extern's default"), True, None


def _load_lpy(path: str, name: str) -> PlantModel:
    from ..lsystem.lpyfile import _read_text

    text = _read_text(path)
    get, default_age, has_age, first = _lpy_names(path)
    settings = _settings(get, path, text)
    # the L-system read for the names is the first derivation's, where it is the one
    # _lpy_lsystem would read again (L-Py not installed; the default AGE): the model's code
    # then runs once (its prints print once), and later derivations read it afresh
    unused = [first] if first is not None and not _lpy_installed() else []

    def lsys(age: int, _path=path):
        if unused and (not has_age or age == default_age):
            read = unused.pop()
            return read if has_age else _Steps(read, age)
        unused.clear()
        return _lpy_lsystem(_path, age, has_age)

    lsys.lpy = True
    return PlantModel(name, lsys, settings["species"], settings["units"],
                      aspect=settings["aspect"], path=path, default_age=default_age)


def load_model(path: str | os.PathLike) -> PlantModel:
    """Read a plant model from a ``.py`` or ``.lpy`` file (see the module docstring).

    Raises
    ------
    leafsurf.lsystem.errors.ModelRunError
        The model's code fails (a syntax error, an exception): one message with the file, the
        line in it and the error.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise LeafsurfError(f"{path}: no such plant model")
    name = os.path.splitext(os.path.basename(path))[0]
    if path.endswith(".py"):
        return _load_py(path, name)
    if path.endswith(".lpy"):
        return _load_lpy(path, name)
    raise LeafsurfError(f"{path}: a plant model is a .py or .lpy file")


class _GuardedLSystem:
    """A ``.py`` model's L-system whose ``derive`` reports the model's errors with its line."""

    def __init__(self, lsystem, path: str):
        self._lsystem, self._path = lsystem, path

    def derive(self, *args, **kwargs):
        from ..lsystem.errors import model_error

        try:
            return self._lsystem.derive(*args, **kwargs)
        except LeafsurfError as exc:
            raise _with_path(exc, self._path) from None
        except Exception as exc:  # noqa: BLE001
            raise model_error(exc, self._path, "deriving the model's L-system") from None

    def homomorphism(self, modules, keep=()):
        """The model's interpretation rules applied (``LSystem.homomorphism``), its errors
        reported as the model's; ``modules`` unchanged if the L-system has no such rules."""
        from ..lsystem.errors import model_error

        fn = getattr(self._lsystem, "homomorphism", None)
        if not callable(fn):
            return list(modules)
        try:
            return fn(modules, keep=keep)
        except LeafsurfError as exc:
            raise _with_path(exc, self._path) from None
        except Exception as exc:  # noqa: BLE001
            raise model_error(exc, self._path, "in an interpretation rule") from None

    def __getattr__(self, key):
        return getattr(self._lsystem, key)


def _with_path(exc: LeafsurfError, path: str) -> LeafsurfError:
    """``exc`` naming the model file ``path`` (a size limit or an L-string error of the
    model's derivation); an error that names its file already is returned as it is."""
    from ..lsystem.errors import LSystemSizeError, ModelFileError
    from ..lsystem.lstring import LSystemError

    if isinstance(exc, ModelFileError) or str(exc).startswith(path):
        return exc
    if isinstance(exc, LSystemSizeError):
        return LSystemSizeError(f"{path}: {exc}", limit=getattr(exc, "limit", None))
    if type(exc) is LSystemError:
        return LSystemError(f"{path}: {exc}")
    return exc


def _guarded(lsystem_fn: Callable, path: str) -> Callable:
    """``lsystem(age)`` of a ``.py`` model with its errors reported as the model's."""
    def lsystem(age: int):
        from ..lsystem.errors import ModelFileError, model_error

        try:
            result = lsystem_fn(age)
        except ModelFileError:
            raise                                   # (it names its file and line)
        except LeafsurfError as exc:
            # leafsurf's refusal of what the model asked for (LSystem(max_depth=10**6)):
            # the same error, at the model's line
            line = model_error(exc, path).line
            if line is not None:
                exc.args = (f"{path}, line {line}: lsystem({age}): {exc}", *exc.args[1:])
            raise
        except Exception as exc:  # noqa: BLE001
            raise model_error(exc, path, f"lsystem({age})") from None
        if not callable(getattr(result, "derive", None)):
            raise LeafsurfError(f"{path}: lsystem({age}) returned {type(result).__name__}, "
                                "not an L-system (an object with derive())")
        return _GuardedLSystem(result, path)

    lsystem.__wrapped__ = lsystem_fn
    return lsystem


class _LpyDerivation:
    """What :func:`grow` needs of an L-Py run: ``derive()`` giving the L-string, read with the
    module names the model declares (``module LeafR`` makes ``LeafR(80)`` one module)."""

    def __init__(self, path: str, age: int, steps: int | None = None):
        self.path, self.age, self.steps = path, age, steps

    def derive(self):
        from openalea.lpy import Lsystem  # noqa: PLC0415 - optional, conda-only

        from ..lsystem.lpyfile import declared_module_names, parse_lpy_lstring

        from ..lsystem.errors import model_error

        names = declared_module_names(self.path)
        try:
            lsys = Lsystem(self.path, {"AGE": self.age})
            text = str(lsys.derive() if self.steps is None else lsys.derive(self.steps))
        except LeafsurfError:
            raise
        except Exception as exc:  # noqa: BLE001 - L-Py's error in the model, one message
            raise model_error(exc, self.path, "deriving with L-Py") from None
        return parse_lpy_lstring(text, names)

    @property
    def surfaces(self) -> dict:
        """The surfaces the model registers (:attr:`LpyLSystem.surfaces`), as leafsurf's
        reader records them when it runs the model's code; {} when it refuses the model."""
        from ..lsystem.errors import UnsupportedConstructError
        from ..lsystem.lpyfile import read_lpy

        try:
            return read_lpy(self.path, {"AGE": self.age}).surfaces
        except UnsupportedConstructError:
            return {}


class _Steps:
    """An ``.lpy`` model without an ``AGE`` extern read by leafsurf: ``derive()`` runs
    ``steps`` derivation steps (the age is its number of steps, as in ``lsystem derive``)."""

    def __init__(self, lsys, steps: int):
        self._lsys, self._steps = lsys, steps

    def derive(self):
        return self._lsys.derive(self._steps)

    def __getattr__(self, key):
        return getattr(self._lsys, key)


def _lpy_installed() -> bool:
    try:
        import openalea.lpy  # noqa: F401 - optional, conda-only
    except ImportError:
        return False
    return True


def _lpy_lsystem(path: str, age: int, has_age: bool = True):
    """The derivation of ``.lpy`` model ``path`` at ``age``: its ``AGE`` extern if it has
    one, else ``age`` derivation steps."""
    if not _lpy_installed():
        from ..lsystem.lpyfile import read_lpy

        if has_age:
            return read_lpy(path, {"AGE": age})
        return _Steps(read_lpy(path), age)
    return _LpyDerivation(path, age, None if has_age else age)


def grow(model: PlantModel | str | os.PathLike, age: int | None = None):
    """Derive ``model`` at ``age`` and interpret it: a
    :class:`leafsurf.lsystem.Interpretation` (leaf placements with their ``length`` and
    ``bend`` parameters, and stem segments), model units.

    Parameters
    ----------
    model : PlantModel or path
    age : int, optional
        Default: the model's own (:meth:`PlantModel.age`: its ``extern(AGE=...)`` or
        ``lsystem(age=...)`` default, else :data:`DEFAULT_AGE`).

    Raises
    ------
    leafsurf.lsystem.errors.ModelFileError
        A ``Leaf`` module of the derived string has parameters leafsurf cannot draw (a
        length that is not a finite number > 0 or over the limit, a bend out of range, a
        wrong number of parameters): the model file, the leaf and its module.
    """
    return _grow(model, age)[0]


def _grow(model, age: int | None):
    """(interpretation, plant group of every module (see :func:`plant_groups`), the derived
    modules)."""
    from ..lsystem import interpret
    from ..lsystem.errors import LSystemSizeError, say_age
    from ..lsystem.turtle import (TurtleModuleError, UnsupportedModuleError,
                                  model_turtle_error, model_warnings)

    if not isinstance(model, PlantModel):
        model = load_model(model)
    age = model.age(age)
    if age < 0:
        raise ValueError(f"age: must be >= 0, got {age}")
    try:
        lsys = model.lsystem(age)
        modules = list(lsys.derive())
    except LSystemSizeError as exc:
        say_age(exc, age)
        raise
    drawn = modules
    if callable(getattr(lsys, "homomorphism", None)):   # the model's interpretation rules
        drawn = lsys.homomorphism(modules, keep={"Leaf", *SURFACE_MODULES})
    drawn = _surface_leaves(drawn, model, getattr(lsys, "surfaces", None) or {})
    check_leaves(drawn, model)
    try:
        with model_warnings(model.where):           # the turtle's warnings name the model
            result = interpret(drawn, leaf_modules={"Leaf": model.leaf_params})
    except (UnsupportedModuleError, TurtleModuleError) as exc:
        raise model_turtle_error(exc, model.where) from None
    return result, plant_groups(modules), modules


#: L-Py's surface modules, ``~('soy', 2)`` (``~s(2)``: a one-letter name) and
#: ``surface('soy', 2)``: a leaf where the model registered the surface's name with
#: :func:`leafsurf.lsystem.lpy.register_surface`
SURFACE_MODULES = ("~", "surface")
#: the options of ``register_surface`` a canopy places (``library`` only as None: the
#: canopy's library is ``--library``)
_SURFACE_OPTIONS = {"length", "bend", "library"}


def _surface_leaves(modules, model: PlantModel, surfaces: dict) -> list:
    """``modules`` with each surface module (``~('soy', 2)``) a ``Leaf`` of the model's
    parameters: ``length`` the scale times the surface's registered length, ``bend`` its
    registered bend (:func:`_surface_leaf`)."""
    out = None
    for k, m in enumerate(modules):
        if m.name in SURFACE_MODULES:
            if out is None:
                out = list(modules)
            out[k] = _surface_leaf(m, model, surfaces)
    return modules if out is None else out


def _surface_leaf(m, model: PlantModel, surfaces: dict):
    """The ``Leaf`` a canopy places at surface module ``m``: refused, naming the model, the
    module and its line, when its surface is not one that ``register_surface`` registered
    with the model's species, with options beyond ``length`` and ``bend``, or when its scale
    is not a finite number > 0."""
    from ..library.template import species_slug
    from ..lsystem import Module
    from ..lsystem.errors import ModelFileError
    from ..lsystem.turtle import _written

    spelling, line = _written(m.name, model.path)
    where = f"module {m.index} ({spelling}{str(m)[len(m.name):]})"

    def refuse(why: str):
        return ModelFileError(f"{where}: {why}", model.where, line)

    name = m.args[0] if m.args else None
    if not isinstance(name, str):
        raise refuse("a surface module names its surface first: ~('soy', 2)")
    if name not in surfaces and not model.path_is_lpy:
        # (register_surface registers in L-Py's context(): a plain-Python model has none)
        raise refuse(f"a .py model draws its leaves as Leaf({', '.join(model.leaf_params)}) "
                     "modules; surfaces (~) are registered and drawn in .lpy models")
    if name not in surfaces:
        known = ", ".join(repr(k) for k in sorted(surfaces)) or "none"
        raise refuse(f"no surface {name!r} is registered (registered: {known}); a canopy "
                     f"places a leaf at ~ where the model registers it with the species, "
                     f"register_surface(context(), {name!r}, {model.species!r})")
    template, options = surfaces[name]
    if not isinstance(template, str) or species_slug(template) != species_slug(model.species):
        raise refuse(f"the surface {name!r} is {template!r}, not the model's SPECIES "
                     f"{model.species!r}: a canopy places leaves of the model's species")
    extra = sorted(k for k in options if k not in _SURFACE_OPTIONS
                   or (k == "library" and options[k] is not None))
    if extra:
        raise refuse(f"the surface {name!r} is registered with {extra[0]}=...: a canopy "
                     "places ~ leaves with their length and bend only (the library is "
                     "--library)")
    scale = m.args[1] if len(m.args) > 1 else 1
    value = _number(scale)
    if value is None or not (np.isfinite(value) and value > 0):
        raise refuse(f"the scale must be a finite number > 0, got {scale!r}")
    values = {"length": value * float(options.get("length", 1.0)),
              "bend": options.get("bend", 0.0)}
    return Module("Leaf", tuple(values.get(p) for p in model.leaf_params), m.index)


def leaf_length_limit() -> float:
    """The longest leaf length a model may ask for, metres: the ``leaf_length`` limit of
    :mod:`leafsurf._limits` (``LEAFSURF_LIMIT_LEAF_LENGTH`` if set; a
    :class:`leafsurf.LimitError` when that is not a positive number)."""
    from .._limits import limit

    return limit("leaf_length")


def _number(value) -> float | None:
    """``value`` as a float if it is a real number (not a bool, not a string), else None."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)):
        return None
    try:
        return float(value)
    except OverflowError:
        return float("inf") if value > 0 else float("-inf")


def check_leaves(modules, model: PlantModel) -> None:
    """Refuse the first ``Leaf`` module of ``modules`` (a derived, interpreted string) whose
    parameters leafsurf cannot draw: one message naming the model file, the leaf (1-based,
    in string order), its module (position in the derived string) and the parameter.

    Parameters
    ----------
    modules : sequence of Module
    model : PlantModel
        Its ``leaf_params`` name the parameters (``length``, ``bend``), its units the
        length's.

    Raises
    ------
    leafsurf.lsystem.errors.ModelFileError
        A wrong number of parameters; a length that is not a finite number > 0 or is longer
        than :func:`leaf_length_limit`; a bend that is not a finite number within
        ``MAX_BEND`` degrees either way.
    LimitError
        ``LEAFSURF_LIMIT_LEAF_LENGTH`` is not a positive number.
    """
    from ..library.instance import MAX_BEND
    from ..lsystem.errors import LSystemSizeError, ModelFileError

    names = model.leaf_params
    if "length" not in names:
        raise ModelFileError(f"the Leaf module's parameters {tuple(names)} do not name "
                             "'length': a leaf is placed at its length", model.where)
    max_len = leaf_length_limit() / model.meters_per_unit
    n = 0
    for m in modules:
        if m.name != "Leaf":
            continue
        n += 1
        where = f"leaf {n} (module {m.index}, {m})"
        if len(m.args) != len(names):
            raise ModelFileError(f"{where}: Leaf takes {len(names)} parameters "
                                 f"({', '.join(names)}), got {len(m.args)}", model.where)
        params = dict(zip(names, m.args))
        if "length" in params:
            length = _number(params["length"])
            if length is None or not (np.isfinite(length) and length > 0):
                raise ModelFileError(f"{where}: length must be a finite number > 0, got "
                                     f"{params['length']!r}", model.where)
            if length > max_len:
                raise LSystemSizeError(
                    f"{model.where}: {where}: length {length:g} {model.units} is over the "
                    f"limit of {max_len:g} {model.units} ({leaf_length_limit():g} m); raise it "
                    f"with LEAFSURF_LIMIT_LEAF_LENGTH=<metres>", limit="leaf_length")
        if "bend" in params:
            bend = _number(params["bend"])
            if bend is None or not (np.isfinite(bend) and abs(bend) <= MAX_BEND):
                raise ModelFileError(f"{where}: bend must be a finite number of degrees, at "
                                     f"most {MAX_BEND:g} either way, got {params['bend']!r}",
                                     model.where)


def plant_groups(modules) -> np.ndarray:
    """Which plant each module belongs to, for models that place several plants themselves:
    every top-level branch that starts by moving the turtle (``[ @M(x, y, z) ...]``) is one
    plant, numbered in order from 0; modules outside such branches make one more plant after
    them (or plant 0 when no branch places a plant). L-Py's second names count as their
    modules (``SB``, ``MoveTo``: :func:`leafsurf.lsystem.lstring.canonical_name`).
    Returns (m,) int."""
    from ..lsystem.lstring import canonical_name

    names = [canonical_name(m.name) for m in modules]
    group = np.full(len(names), -1, np.int64)
    depth, current, count = 0, -1, 0
    for i, name in enumerate(names):
        if name == "[":
            if depth == 0 and i + 1 < len(names) and names[i + 1] == "@M":
                current, count = count, count + 1
            depth += 1
        group[i] = current
        if name == "]":
            depth -= 1
            if depth == 0:
                current = -1
    group[group < 0] = count
    return np.unique(group, return_inverse=True)[1].ravel()


#: bytes of memory a canopy takes per leaf, building and writing it (measured about 550
#: for the build of soybean_shoot canopies; the writers take as much again and more)
BYTES_PER_LEAF = 2048


def _check_stand(plants: int, rows: int | None, spacing: float,
                 row_spacing: float | None) -> None:
    """The spacings (metres) positive and the stand of :func:`leafsurf.canopy.scene.layout`
    within the ``stand_size`` limit, named as the caller gave them, before any work."""
    from .._errors import option_hint
    from .._limits import check_limit
    from .._validate import check_positive

    check_positive(spacing, option_hint("spacing", f"{spacing!r}"))
    if row_spacing is not None:
        check_positive(row_spacing, option_hint("row_spacing", f"{row_spacing!r}"))
    n_rows = int(np.ceil(np.sqrt(plants))) if rows is None else rows
    per_row = -(-plants // n_rows)
    along = spacing * (per_row - 1)
    check_limit("stand_size", along, what=f"{option_hint('spacing', f'{spacing:g}')} x "
                f"{per_row - 1} gaps in a row = {along:g} m")
    name, dy = ("spacing", spacing) if row_spacing is None else ("row_spacing", row_spacing)
    across = dy * (n_rows - 1)
    check_limit("stand_size", across, what=f"{option_hint(name, f'{dy:g}')} x "
                f"{n_rows - 1} gaps between rows = {across:g} m")


def build_canopy(model: PlantModel | str | os.PathLike, *, plants: int = 1,
                 rows: int | None = None, spacing: float = 0.5,
                 row_spacing: float | None = None, age: int | None = None, seed: int = 0,
                 library=None, resolution: int | None = 3, bend_step: float = 5.0,
                 progress: Callable[[int, int], None] | None = None):
    """A canopy of ``plants`` plants of ``model`` at ``age`` on rows.

    Parameters
    ----------
    rows : int, optional
        Number of rows (at most ``plants``); default about square.
    spacing, row_spacing : float
        Distance between plants in a row and between rows, **metres** (converted to the
        model's units).
    age : int, optional
        Default: the model's own (:meth:`PlantModel.age`: an ``.lpy``'s ``extern(AGE=...)``
        default or its ``derivation length:``, a ``.py``'s ``lsystem(age=...)`` default,
        else :data:`DEFAULT_AGE`).
    library : Library or path, optional
        Where the species' templates come from (a :class:`~leafsurf.library.store.Library`
        or its directory; default :meth:`Library.default`: the per-user library, searching
        the bundled one).
    resolution : int
        Refinement of CUB templates' triangles in the leaf meshes.
    bend_step : float
        Bends are rounded to this many degrees, so leaves share prototypes.
    progress : callable, optional
        ``progress(done, total)`` per plant.

    Raises
    ------
    LimitError
        More plants, or plants x leaves, than the limits of :mod:`leafsurf._limits`
        (``LEAFSURF_LIMIT_PLANTS``, ``LEAFSURF_LIMIT_LEAVES``), or more memory than the
        machine has available; checked before the plants are laid out and built.
    leafsurf.lsystem.errors.ModelFileError
        A leaf of the model cannot be drawn (:func:`check_leaves`, or its bend folds the
        template): the model file and the leaf.

    Warns
    -----
    BelowGroundWarning
        Leaves reach below the ground plane z = 0: how many and how far.

    Returns
    -------
    leafsurf.canopy.scene.Canopy
        World coordinates in the model's units (z up); leaves carry plant id, leaf id, rank
        (order of the leaf on its plant) and species. A model that places several plants
        itself (:func:`plant_groups`) gives each of them its own plant id; a copy of such a
        model keeps the model's layout of its plants (its origin at the copy's position)
        and turns each of its plants by the copy's angle about the plant's own base (its
        ``@M`` position), so the model's rows stay rows.
    """
    from .scene import from_interpretations, layout
    from ..library.store import Library

    from .._errors import option_hint
    from .._limits import check_limit, check_memory

    from .._validate import check_count

    plants = check_count(plants, "plants")
    if rows is not None:
        rows = check_count(rows, "rows")
    asked = option_hint("plants", str(plants))
    check_limit("plants", plants, what=asked)
    if rows is not None and rows > plants:
        raise LeafsurfError(f"{option_hint('rows', str(rows))}: more rows than plants "
                            f"({asked}); give at most {plants} rows")
    _check_stand(plants, rows, spacing, row_spacing)
    if not isinstance(model, PlantModel):
        model = load_model(model)
    age = model.age(age)
    if library is None:
        lib = Library.default()
    elif isinstance(library, Library):
        lib = library
    elif isinstance(library, (str, os.PathLike)):
        lib = Library(library, create=False)
    else:
        raise TypeError(f"library: expected a Library or a library's directory, got "
                        f"{type(library).__name__}")
    templates = _species_templates(lib, model)
    per_m = 1.0 / model.meters_per_unit
    pos, rot = layout(plants, rows=rows, spacing=spacing * per_m,
                      row_spacing=None if row_spacing is None else row_spacing * per_m,
                      seed=seed)
    interp, group, bases = _grow_groups(model, age)
    if not interp.leaves:
        raise LeafsurfError(f"{model.where} at age {age}: the L-string has no Leaf modules "
                            "(nor ~ of a surface register_surface registered), so there is "
                            "no leaf to place (grow it longer"
                            + ("; or declare 'module Leaf': as in L-Py, an undeclared name "
                               "is read one letter a module" if model.path_is_lpy else "")
                            + ")")
    n_leaves = plants * len(interp.leaves)
    what = f"{asked} of {model.name} at age {age} ({len(interp.leaves)} leaves each)"
    check_limit("leaves", n_leaves, what=what)
    check_memory(n_leaves * BYTES_PER_LEAF, what=f"{what}: {n_leaves} leaves")
    n_sub = len(bases)
    rng = np.random.default_rng(seed)
    protos: dict[tuple[int, float], int] = {}
    meshes, names = [], []
    plant_leaves = []          # one list per plant: layout copy x plant of the model
    for i in range(plants):
        leaves = [[] for _ in range(n_sub)]
        for n, leaf in enumerate(interp.leaves, 1):
            k = int(rng.integers(len(templates)))
            params = leaf.params or {}
            key = (k, round(float(params.get("bend", 0.0)) / bend_step) * bend_step)
            if key not in protos:
                meshes.append(_prototype(templates[k], key[1], model, n, leaf, resolution))
                names.append(f"{model.species.replace(' ', '_')}_{k}_bend{key[1]:g}")
                protos[key] = len(meshes) - 1
            matrix = np.array(leaf.matrix, dtype=float)
            matrix[:3, 3] -= bases[group[leaf.index]]
            leaves[group[leaf.index]].append(
                _PlacedLeaf(matrix, protos[key], float(params["length"])))
        plant_leaves.extend(leaves)
        if progress is not None:
            progress(i + 1, plants)
    stems = [[(st.start - bases[g], st.end - bases[g], st.radius, st.top_radius)
              for st in interp.stems if group[st.index] == g] for g in range(n_sub)]
    positions, rotations = _sub_plant_placement(pos, rot, bases)
    canopy = from_interpretations(
        plant_leaves, meshes, positions=positions, rotations=rotations,
        prototype=lambda p: p.prototype, scale=lambda p: p.length, species=model.species,
        prototype_names=names, stems=stems * plants, units=model.units)
    _warn_below_ground(canopy, model, age)
    return canopy


def _species_templates(lib, model: PlantModel) -> list:
    """The templates of the model's species in ``lib``; a species the library does not have
    is refused naming the model file and the line of its ``SPECIES``."""
    from .._errors import NotFoundError

    try:
        return lib[model.species]
    except NotFoundError as exc:
        if model.path is None:
            raise
        from ..lsystem.lpyfile import _read_text

        raise _setting_error(model.path, _read_text(model.path), "SPECIES",
                             str(exc).strip("'\"")) from None


def _grow_groups(model: PlantModel, age: int):
    """(interpretation, plant group of every module, (g, 3) base of every plant the model
    places itself: its ``@M`` position; the origin for the plant outside such branches)."""
    interp, group, modules = _grow(model, age)
    return interp, group, plant_bases(modules, group)


def plant_bases(modules, group: np.ndarray) -> np.ndarray:
    """The base of each plant of :func:`plant_groups`: the position its ``@M`` moves the
    turtle to (x, y, z), or the origin for the plant of the modules outside such branches.
    Returns (g, 3) float."""
    from ..lsystem.lstring import canonical_name

    n = int(group.max()) + 1 if len(group) else 1
    bases = np.zeros((n, 3))
    seen = set()
    for i, m in enumerate(modules):
        if canonical_name(m.name) == "@M" and i > 0 \
                and canonical_name(modules[i - 1].name) == "[" and group[i] not in seen:
            seen.add(group[i])
            args = [a for a in m.args[:3]]
            if len(args) == 1 and isinstance(args[0], (tuple, list, np.ndarray)):
                args = list(args[0])[:3]
            for k, a in enumerate(args):
                value = _number(a)
                bases[group[i], k] = 0.0 if value is None or not np.isfinite(value) else value
    return bases


def _sub_plant_placement(pos: np.ndarray, rot: np.ndarray, bases: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every plant of every copy of a model: copy ``i``
    puts the model's origin at ``pos[i]`` and turns each of its plants by ``rot[i]`` about
    the plant's own base ``bases[g]`` (the model's layout of its plants is kept)."""
    world = pos[:, None, :] + bases[None, :, :]
    return world.reshape(-1, 3), np.repeat(rot, len(bases))


def _prototype(template, bend: float, model: PlantModel, n: int, leaf, resolution):
    """The leaf mesh of ``template`` bent by ``bend`` degrees in the turtle's frame; a bend
    that folds the blade is refused naming the model and the leaf."""
    from ..library.instance import instance, to_turtle_frame
    from ..lsystem.errors import ModelFileError

    try:
        m = instance(template, 1.0, width=model.aspect, bend=bend, resolution=resolution)
    except (ValueError, LeafsurfError) as exc:
        raise ModelFileError(f"leaf {n} (module {leaf.index}, Leaf{tuple(leaf.args)}): "
                             f"{exc}", model.where) from None
    return to_turtle_frame(m)


class BelowGroundWarning(UserWarning):
    """Leaves of a canopy reach below the ground plane z = 0."""


def below_ground(canopy) -> tuple[int, float]:
    """(number of leaves with a point below z = 0, lowest z of a leaf point; 0.0 if none)
    of ``canopy`` (its prototypes' vertices under each leaf's matrix)."""
    lowest = np.zeros(len(canopy.matrix))
    for p, mesh in enumerate(canopy.prototypes):
        idx = np.flatnonzero(canopy.proto_index == p)
        if not len(idx):
            continue
        v = np.asarray(mesh.vertices, dtype=float)
        step = max(1, 5_000_000 // max(1, len(v)))
        for lo in range(0, len(idx), step):
            part = idx[lo:lo + step]
            m = canopy.matrix[part]
            z = m[:, 2, :3] @ v.T + m[:, 2, 3:4]
            lowest[part] = z.min(axis=1)
    below = lowest < 0
    return int(below.sum()), float(lowest.min()) if below.any() else 0.0


def _warn_below_ground(canopy, model: PlantModel, age: int) -> None:
    import warnings

    n, z = below_ground(canopy)
    if n:
        unit = f" {model.units}" if model.units else ""
        warnings.warn(f"{model.where} at age {age}: {n} of {len(canopy.matrix)} leaves reach "
                      f"below the ground (z = 0), down to z = {z:.3g}{unit}",
                      BelowGroundWarning, stacklevel=3)


@dataclass(frozen=True)
class _PlacedLeaf:
    """A leaf placement with its prototype and blade length (model units)."""

    matrix: np.ndarray
    prototype: int
    length: float


def cluster_triangles(tris: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Coarsen a triangle soup by vertex clustering (Rossignac & Borrel 1993).

    Every vertex moves to the mean of the vertices in its cube of side ``cell``; triangles
    whose corners fall into fewer than three distinct cubes vanish and repeated ones are
    kept once. Unlike dropping triangles at random this leaves no holes: each leaf stays a
    closed sheet, only coarser.

    Parameters
    ----------
    tris : (n, 3, 3) float array
        Triangles, in any length unit.
    cell : float
        Side of the clustering cubes, in the unit of ``tris`` (> 0).

    Returns
    -------
    coarse : (m, 3, 3) float array
        The kept triangles at their clustered corners.
    index : (m,) int array
        For each kept triangle, the index in ``tris`` of one triangle it stands for (to carry
        per-triangle labels such as the plant).
    """
    if not cell > 0:
        raise ValueError(f"cell: expected a positive size, got {cell!r}")
    v = tris.reshape(-1, 3)
    key = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, vid, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    vid = vid.ravel()
    centre = np.zeros((len(counts), 3))
    np.add.at(centre, vid, v)
    centre /= counts[:, None]
    corners = vid.reshape(-1, 3)
    ok = ((corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2])
          & (corners[:, 0] != corners[:, 2]))
    idx = np.flatnonzero(ok)
    _, first = np.unique(np.sort(corners[idx], axis=1), axis=0, return_index=True)
    idx = idx[np.sort(first)]
    return centre[corners[idx]], idx


def _preview_triangles(tris: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_triangles`` triangles standing for ``tris``: clustered ever coarser."""
    if len(tris) <= max_triangles:
        return tris, np.arange(len(tris))
    extent = float(np.ptp(tris.reshape(-1, 3), axis=0).max())
    cell = extent / 2000.0
    while True:
        coarse, idx = cluster_triangles(tris, cell)
        if len(coarse) <= max_triangles:
            return coarse, idx
        cell *= 1.4


def plot_canopy(path_png: str | os.PathLike, canopy, *, max_triangles: int = 60_000,
                dpi: int = 100) -> None:
    """A PNG preview of a canopy: leaves seen obliquely, coloured by plant (atomic write).

    Canopies of more than ``max_triangles`` triangles are drawn coarsened by
    :func:`cluster_triangles` (matplotlib's painter's algorithm slows down beyond that).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._atomic import save_png

    tris, lab = canopy.world_triangles()
    tris, keep = _preview_triangles(tris, max_triangles)
    plant = lab.plant_id[keep]
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    shade = 0.35 + 0.65 * np.abs(nrm[:, 2]) / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)
    base = np.array([0.13, 0.55, 0.13]) * (0.85 + 0.3 * ((plant % 5) / 5.0))[:, None]
    col = np.clip(base * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tris, facecolors=col, edgecolors="none"))
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(0.0, c[2] - r), c[2] + r)
    ax.view_init(elev=25, azim=-60)
    u = f" ({canopy.units})" if canopy.units else ""
    ax.set_xlabel(f"x{u}")
    ax.set_ylabel(f"y{u}")
    ax.set_zlabel(f"z{u}")
    n_pl = len(np.unique(canopy.plant_id))       # (plants: a model may place several)
    ax.set_title(f"{n_pl} plant{'' if n_pl == 1 else 's'}, {len(canopy)} leaves, "
                 f"{len(canopy.prototypes)} leaf shapes")
    save_png(fig, path_png, dpi=dpi)
    plt.close(fig)


def _cube_limits(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis limits (lo (3,), hi (3,)) of an equal-scaled 3D view holding every point: a cube
    of the points' largest extent centred on their bounding box (not on their mean, which a
    mesh denser at one end pulls off centre, leaving the other end outside the axes).

    Parameters
    ----------
    points : (n, 3) float
        Any units; the limits are in the same.
    """
    p = np.asarray(points, float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-12)
    return c - r, c + r


def plot_mesh(path_png: str | os.PathLike, mesh, *, title: str = "", dpi: int = 100) -> None:
    """A PNG preview of one leaf mesh (atomic write)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .._atomic import save_png

    p = mesh.vertices
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot_trisurf(p[:, 0], p[:, 1], p[:, 2], triangles=mesh.faces, color="tab:green",
                    linewidth=0.05, edgecolor="0.3", shade=True)
    lo, hi = _cube_limits(p)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_title(title)
    save_png(fig, path_png, dpi=dpi)
    plt.close(fig)

"""Run ``.lpy`` models without L-Py: :func:`read_lpy`.

The file is translated (:mod:`leafsurf.lsystem.lpysource`: sections, rules, Python blocks,
line numbers kept), its Python runs in one namespace that has L-Py's names
(:mod:`leafsurf.lsystem.lpyruntime`), and the rules are applied by
:mod:`leafsurf.lsystem.engine`. :meth:`LpyLSystem.derive` follows L-Py's ``Lsystem.derive``:
``Start()``, then for each step ``StartEach()``, the production rules of the active groups,
the decomposition passes (to ``maximum depth``), ``EndEach()``; then ``End()``. ``Start``,
``StartEach``, ``EndEach`` and ``End`` that take the L-string may return a new one. As in
L-Py, a step that applies no rule ends the derivation (``End`` is then not called), and so
does ``Stop()``.

Interpretation (homomorphism) rules do not change the derived string (L-Py's ``derive()``);
:meth:`LpyLSystem.homomorphism` applies them before leafsurf's turtle draws the string
(:meth:`LpyLSystem.interpret`, :func:`leafsurf.canopy.plants.grow`), except to the leaf
modules, which leafsurf draws itself with its own leaves. What the reader does not implement
is refused with :class:`~leafsurf.lsystem.errors.UnsupportedConstructError` naming the
construct and its line
(``docs/lpy_support.md`` has the table); a failure of the model's own code is one
:class:`~leafsurf.lsystem.errors.ModelRunError` naming the file and line.
"""

from __future__ import annotations

import inspect
import os
import warnings
from typing import Any, Mapping

import numpy as np

from .._errors import LeafsurfError
from .engine import Rule, RuleEngine, to_modules
from .._errors import LimitError
from .._limits import check_limit
from .errors import (LSystemSizeError, ModelFileError, UnsupportedConstructError,
                     check_steps, max_modules_limit, model_error)
from .lpyruntime import SCENE_STAND_IN, Lstring, LpyRuntime
from .lpysource import FILLED_QUERIES, LpyProgram, parse_lpy, translate
from .lstring import LSystemError, Module, format_lstring
from .turtle import (Turtle, TurtleModuleError, TurtleWarning, UnsupportedModuleError,
                     model_turtle_error, model_warnings)

__all__ = ["read_lpy", "LpyLSystem", "LPY_SECTIONS", "declared_module_names",
           "parse_lpy_lstring"]

LPY_SECTIONS = ("production:", "interpretation:", "homomorphism:", "decomposition:",
                "endlsystem")
_HOOKS = ("Start", "StartEach", "EndEach", "End")


def _read_text(path: str) -> str:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except FileNotFoundError:
        raise LSystemError(f"{path}: no such L-Py model") from None
    except UnicodeDecodeError as exc:
        raise LSystemError(f"{path}: not a text file (UTF-8): {exc.reason} at byte "
                           f"{exc.start}") from None
    except OSError as exc:
        raise LSystemError(f"{path}: cannot read the model: {exc.strerror or exc}") from None


def declared_module_names(path: str | os.PathLike) -> set[str]:
    """The module names an ``.lpy`` file declares (``module A, LeafR(l)``)."""
    path = os.fspath(path)
    return translate(_read_text(path), path).names


def parse_lpy_lstring(text: str, names) -> list[Module]:
    """Parse an L-string printed by L-Py for a model that declares ``names``, as L-Py reads
    it: declared names are matched first (longest first), so ``LeafR(80)`` of a model
    declaring ``LeafR`` is one module, not ``Leaf`` then ``R(80)``."""
    return parse_lpy(text, names)


class _Run:
    """One execution of the model's code: its runtime, namespace and rule engine."""

    def __init__(self, program: LpyProgram, parameters: Mapping[str, Any], max_modules):
        self.program = program
        self._warned_turn = False
        path = program.path
        self.runtime = rt = LpyRuntime(path, parameters, program.names,
                                       any(r.has_query for r in program.rules))
        ns = rt.namespace
        if program.init_code.strip():
            self._exec(program.init_code, "the INITIALISATION section")
            init = ns.get("__initialiseContext__")
            if callable(init):
                self._call(init, "__initialiseContext__", rt.context)
            for key in ("__functions__", "__curves__"):
                for item in ns.get(key, ()) or ():
                    if isinstance(item, (tuple, list)) and len(item) == 2:
                        ns.setdefault(item[0], item[1])   # context[name] (a function's
                        #   QuantisedFunction) was set by __initialiseContext__ itself
        self._exec(program.code, "the model's code")
        if program.guard_code:
            self._exec(program.guard_code, "the tests of the predecessors' parameters")
        if not program.has_axiom:
            raise LSystemError(f"{path}: no 'Axiom:' line")
        limit, how = max_modules_limit(max_modules)
        depth = {}
        for section in ("decomposition", "interpretation"):
            fn = ns.get(f"__lpy_depth_{section}__")
            if fn is not None:
                depth[section] = self._depth(fn, section)
        rules = [Rule(spec, ns[spec.function]) for spec in program.rules]
        self.engine = RuleEngine(rules, ignore=program.ignore, consider=program.consider,
                                 max_depth=depth, max_modules=limit, limit_text=how,
                                 before_call=rt.clear, leftover=rt.take_buffer,
                                 query_filler=self._fill_queries)
        length = ns.get("__lpy_derivation_length__")
        self.derivation_length = 1 if length is None else self._int(
            length, "'derivation length:'", minimum=0)
        #: the line of the model's 'derivation length:' statement (None without one)
        self.derivation_length_line = getattr(getattr(length, "__code__", None),
                                              "co_firstlineno", None)

    # ----------------------------------------------------------------- guarded calls
    def _fail(self, exc: Exception, what: str) -> Exception:
        if isinstance(exc, ModelFileError) and exc.line is None:
            line = model_error(exc, self.program.path).line
            if isinstance(exc, UnsupportedConstructError):
                return UnsupportedConstructError(exc.construct, self.program.path, line,
                                                 exc.hint)
            return type(exc)(exc.reason, self.program.path, line)
        if isinstance(exc, LeafsurfError):
            return exc
        return model_error(exc, self.program.path, what)

    def _exec(self, code: str, what: str) -> None:
        try:
            exec(compile(code, self.program.path, "exec"), self.runtime.namespace)
        except Exception as exc:  # noqa: BLE001 - the model's own error, with its line
            raise self._fail(exc, f"in {what}") from None

    def _call(self, fn, what: str, *args):
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001
            raise self._fail(exc, f"in {what}") from None

    def _int(self, fn, what: str, minimum: int | None = None) -> int:
        """The whole number ``fn()`` of the model's ``what`` (``derivation length:``,
        ``maximum depth:``), at least ``minimum``; else refused naming the file and the
        line of the statement (the line of ``fn``)."""
        value = self._call(fn, what)
        line = getattr(getattr(fn, "__code__", None), "co_firstlineno", None)
        at_least = "" if minimum is None else f" >= {minimum}"
        try:
            if isinstance(value, bool) or int(value) != value:
                raise ValueError
        except (TypeError, ValueError, OverflowError):
            raise ModelFileError(f"{what} must be a whole number{at_least}, got {value!r}",
                                 self.program.path, line) from None
        if minimum is not None and value < minimum:
            raise ModelFileError(f"{what} must be a whole number{at_least}, got {value!r}",
                                 self.program.path, line)
        return int(value)

    def _depth(self, fn, section: str) -> int:
        """The ``maximum depth:`` of the ``section`` rules: a whole number >= 1 within the
        ``max_depth`` limit (``LEAFSURF_LIMIT_MAX_DEPTH``), else refused naming the file and
        the line."""
        what = f"'maximum depth:' of the {section} rules"
        depth = self._int(fn, what, minimum=1)
        line = fn.__code__.co_firstlineno
        try:
            check_limit("max_depth", depth,
                        what=f"'maximum depth: {depth}' of the {section} rules")
        except LimitError as exc:
            raise LSystemSizeError(f"{self.program.path}, line {line}: {exc}",
                                   limit="max_depth") from None
        return depth

    def _hook(self, name: str, lstring: list[Module]) -> list[Module]:
        """Call the model's ``name`` function if it has one (with the L-string if it takes
        an argument); a returned L-string replaces the string, as in L-Py."""
        fn = self.runtime.namespace.get(name)
        if not callable(fn):
            return lstring
        try:
            nargs = len([p for p in inspect.signature(fn).parameters.values()
                         if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY,
                                                               p.POSITIONAL_OR_KEYWORD)])
        except (TypeError, ValueError):
            nargs = 0
        line = getattr(getattr(fn, "__code__", None), "co_firstlineno", None)
        if nargs >= 2 and name not in ("End", "EndEach"):
            raise UnsupportedConstructError(f"{name}(lstring, scene) (the scene needs PlantGL)",
                                            self.program.path, line)
        # L-Py hands the hook its string itself: what the hook changes in place (lstring +=,
        # lstring[k][j] = v) is the string afterwards, even when it returns nothing
        given = Lstring([Module(m.name, m.args, m.index) for m in lstring], self.program.names)
        args = [given, SCENE_STAND_IN][:nargs]
        result = self._call(fn, f"{name}()", *args)
        if isinstance(result, tuple) and len(result) >= 2 and name in ("EndEach", "End"):
            result = result[0]                  # (lstring, scene)
        if result is None:
            if nargs == 0 or list.__eq__(given, lstring):
                return lstring
            result = given
        if isinstance(result, str):
            result = parse_lpy(result, self.program.names)
        try:
            return _reindexed(to_modules(result, f"{name}()"))
        except (TypeError, LSystemError):
            raise ModelFileError(f"{name}() returned {type(result).__name__}, not an L-string",
                                 self.program.path, line) from None

    # ----------------------------------------------------------------- query modules
    def _fill_queries(self, s: list[Module], group: int) -> list[Module]:
        """``s`` with its query modules (``?P``, ``?H``, ``?U``, ``?L``, ``?R`` and their long
        names) set to the turtle's position or frame vector there, as L-Py does before a
        pass whose rules query (``Lsystem::__step``): the string is drawn by a fresh turtle
        after the interpretation rules (what they produce is drawn, not filled), and each
        query module of the string itself gets the vector's coordinates as its parameters
        (L-Py's ``ParamModule::_setValues``: ``x, y, z`` replace the first three, ``x, y``
        the first two, ``x`` a single number)."""
        with model_warnings(self.program.path):     # the turtle's warnings name the model
            return self._filled(s, group)

    def _filled(self, s: list[Module], group: int) -> list[Module]:
        """:meth:`_fill_queries` itself."""
        indexed = [m.with_index(k) for k, m in enumerate(s)]
        drawn = self.engine.homomorphism(indexed, group, ())
        turtle = Turtle()
        initial = turtle._state.copy()
        turned = False
        out = list(s)
        for m in drawn:
            kind = FILLED_QUERIES.get(m.name)
            if kind is None or m.index is None or indexed[m.index] is not m:
                try:
                    turtle.apply(m)
                except (UnsupportedModuleError, TurtleModuleError) as exc:
                    raise model_turtle_error(exc, self.program.path) from None
                if not turned and m.name not in ("F", "f", "[", "]"):
                    st = turtle._state
                    turned = not all(np.array_equal(getattr(st, k), getattr(initial, k))
                                     for k in ("heading", "left", "up"))
                continue
            st = turtle._state
            vec = -st.left if kind == "right" else getattr(st, kind)
            out[m.index] = Module(m.name, self._query_args(m, [float(c) for c in vec]),
                                  s[m.index].index)
            if turned and not self._warned_turn:
                self._warned_turn = True
                warnings.warn(
                    f"{self.program.path}: the query module {m.name} is filled after the "
                    "turtle turned: its parameters are leafsurf's turtle's, within 1e-13 of "
                    "L-Py's, and may differ from L-Py's in their last digits", TurtleWarning,
                    stacklevel=2)
        return out

    def _query_args(self, m: Module, v: list[float]) -> tuple:
        args = m.args
        if len(args) >= 3:
            return (v[0], v[1], v[2]) + tuple(args[3:])
        if len(args) == 2:
            return (v[0], v[1])
        if len(args) == 1 and isinstance(args[0], (int, float)):
            return (v[0],)
        raise UnsupportedConstructError(
            f"the query module {m.name} with {'no parameter' if not args else repr(args[0])}"
            " in the string", self.program.path, None,
            "L-Py fills it with a PlantGL Vector3; give it three parameters: "
            f"{m.name}(x, y, z)")

    # ----------------------------------------------------------------- derivation
    def axiom(self) -> list[Module]:
        """The axiom; an ``Axiom:`` block that ends without ``produce`` gives what it
        ``nproduce``-d, as in L-Py."""
        rt = self.runtime
        rt.clear()
        value = self._call(rt.namespace["__lpy_axiom__"], "the axiom")
        if value is None:
            value, rt.buffer = rt.buffer, []
        return to_modules(value, "the axiom")

    def derive(self, steps: int) -> list[Module]:
        """L-Py's ``Lsystem.derive``: ``Start``; then per step ``StartEach``, the production
        rules, the decomposition passes, ``EndEach``; the derivation ends early when a step
        applies no rule (and ``End`` is then not called, as in L-Py) or after ``Stop()``;
        ``End`` after the last step."""
        rt, engine = self.runtime, self.engine
        s = self.axiom()
        engine._check_size(len(s), "the axiom")
        rt.iteration = 0
        s = self._hook("Start", s)
        early_return = rt.context.options.early_return
        if (not self.program.rules or not s) and early_return:
            return _reindexed(self._hook("End", s) if steps == self.derivation_length else s)
        done, matching = 0, True
        while (matching or not early_return) and done < steps:
            rt.iteration = done
            s = self._hook("StartEach", s)
            step = f"{self.program.path}: derivation step {done + 1}"
            try:
                if engine.active("production", rt.group, rt.forward):
                    s, matching = engine.produce(s, rt.group, step, rt.forward)
                s, decomposed = engine.decompose(s, rt.group, step, rt.forward)
                matching = matching or decomposed
            except Exception as exc:  # noqa: BLE001
                raise self._fail(exc, f"at derivation step {done + 1}") from None
            s = self._hook("EndEach", s)
            if rt.stopped:
                break
            done += 1
        if done == steps:
            s = self._hook("End", s)
        return _reindexed(s)


def _reindexed(modules: list[Module]) -> list[Module]:
    return [m if m.index == k else m.with_index(k) for k, m in enumerate(modules)]


class LpyLSystem:
    """An ``.lpy`` model read by :func:`read_lpy`.

    Attributes
    ----------
    path : str
    names : set of str
        The module names it declares.
    derivation_length : int
        Its ``derivation length:`` (with the ``extern`` parameters given).
    externs : set of str
        The names its ``extern(...)`` calls declare.
    """

    def __init__(self, path: str, parameters: Mapping[str, Any] | None = None, *,
                 max_modules: int | None = None):
        self.path = os.fspath(path)
        self.parameters = dict(parameters or {})
        self.max_modules = max_modules
        self.program = translate(_read_text(self.path), self.path)
        self._first: _Run | None = _Run(self.program, self.parameters, max_modules)
        self.derivation_length = self._first.derivation_length
        self.externs = set(self._first.runtime.used_parameters)

    @property
    def names(self) -> set[str]:
        return set(self.program.names)

    @property
    def surfaces(self) -> dict[str, tuple]:
        """The surfaces the model registered with :func:`leafsurf.lsystem.lpy.register_surface`
        (or ``turtle.setSurface``) in its last derivation: name -> (template or species,
        options of ``register_surface``, ``{}`` for a plain ``setSurface``)."""
        run = getattr(self, "_last", None) or self._first
        if run is None:
            return {}
        turtle = run.runtime.context.turtle
        return {name: (value, dict(turtle.surface_options.get(name, {})))
                for name, value in turtle.surfaces.items()}

    @property
    def rules(self):
        """The rules as read (:class:`~leafsurf.lsystem.lpysource.RuleSpec`)."""
        return list(self.program.rules)

    def derive(self, derivation_length: int | None = None) -> list[Module]:
        """Derive the L-string as L-Py does (``derivation_length`` steps, default the
        model's); each module's ``index`` its position. The model's code runs afresh for each
        call after the first, so calls are independent."""
        run, self._first = self._first, None
        if run is None:
            run = _Run(self.program, self.parameters, self.max_modules)
        self._last = run
        n = run.derivation_length if derivation_length is None else int(derivation_length)
        if n < 0:
            raise LSystemError(f"derivation_length: must be >= 0, got {n}")
        line = run.derivation_length_line if derivation_length is None else None
        check_steps(n, f"{self.path}{'' if line is None else f', line {line}'}: "
                    "derivation length")
        run.derivation_length = n              # L-Py's derive(n) with n steps to the end
        return run.derive(n)

    def homomorphism(self, modules: list[Module], keep=("Leaf", "~", "surface")
                     ) -> list[Module]:
        """``modules`` (a string this model derived) with the model's interpretation rules
        applied as L-Py applies them before drawing (the group and the model's state of the
        last derivation), except to the modules named in ``keep``: the leaves leafsurf draws
        itself, whose rules draw PlantGL geometry. The result's modules keep the indices of
        the modules they come from."""
        run = getattr(self, "_last", None) or self._first
        if run is None:
            run = self._last = _Run(self.program, self.parameters, self.max_modules)
        try:
            return run.engine.homomorphism(modules, run.runtime.group, keep)
        except Exception as exc:  # noqa: BLE001
            raise run._fail(exc, "in an interpretation rule") from None

    def interpret(self, modules=None, **turtle_options):
        """Run leafsurf's turtle (:func:`leafsurf.lsystem.interpret`) on the derived string,
        after the interpretation rules (:meth:`homomorphism`; the leaf modules are left to
        leafsurf). A turtle module it does not draw is refused naming the model
        (:class:`~leafsurf.lsystem.ModelTurtleError`)."""
        from .turtle import _leaf_spec, interpret

        modules = self.derive() if modules is None else modules
        keep = set(_leaf_spec(turtle_options.get("leaf_modules")))
        turtle_options.setdefault("names", self.names)
        try:
            return interpret(self.homomorphism(modules, keep), **turtle_options)
        except (UnsupportedModuleError, TurtleModuleError) as exc:
            raise model_turtle_error(exc, self.path) from None

    def __str__(self) -> str:
        return format_lstring(self.derive())

    def __repr__(self) -> str:
        return f"LpyLSystem({self.path!r}, {len(self.program.rules)} rules)"


def read_lpy(path: str | os.PathLike, parameters: Mapping[str, Any] | None = None, *,
             max_modules: int | None = None) -> LpyLSystem:
    """Read an ``.lpy`` model (L-Py's language: see ``docs/lpy_support.md``).

    Parameters
    ----------
    path : path
        The model.
    parameters : mapping, optional
        Values for the model's ``extern(...)`` parameters, as ``Lsystem(path, parameters)``
        takes them in L-Py.
    max_modules : int, optional
        Limit on the modules of a derived string (default ``LEAFSURF_LIMIT_MODULES`` or
        1,000,000, lowered to what the machine's memory holds).

    Raises
    ------
    LpySyntaxError, UnsupportedConstructError, ModelRunError
        With the file and line: not L-Py's syntax, a construct the reader does not implement,
        the model's own code failed.
    """
    return LpyLSystem(os.fspath(path), parameters, max_modules=max_modules)


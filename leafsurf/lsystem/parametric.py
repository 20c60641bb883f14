"""Parametric L-systems written in plain Python, printing and interpreting like L-Py.

An :class:`LSystem` has an axiom, context-free productions keyed by module name, optional
decomposition and interpretation (homomorphism) rules, and a derivation length. A rule is a
Python function called with the module's parameters; it returns the replacement: a list whose
items are :class:`~leafsurf.lsystem.Module` objects, ``(name, *args)`` tuples or L-string
fragments (``'[&(50)'``), or one such item, or ``None`` when the rule does not apply (the
module is then kept, as when an L-Py rule ends without ``produce``). An empty list erases the
module.

Example: L-Py's

.. code-block:: text

    Axiom: A(0)
    derivation length: 10
    production:
    A(n) --> F(1.0 - 0.04*n) [ &(50) Leaf(1.0 + 0.3*n, 0.1*n) ] /(137.5) A(n+1)
    Leaf(l, b) --> Leaf(l * 1.1, b + 0.05)

is

>>> lsys = LSystem("A(0)", derivation_length=10)
>>> @lsys.production("A")
... def _(n):
...     return [("F", 1.0 - 0.04 * n), "[", ("&", 50), ("Leaf", 1.0 + 0.3 * n, 0.1 * n), "]",
...             ("/", 137.5), ("A", n + 1)]
>>> @lsys.production("Leaf")
... def _(l, b):
...     return ("Leaf", l * 1.1, b + 0.05)
>>> str(lsys)[:55]
'F(1.0)[&(50)Leaf(2.357947691000002,0.44999999999999996)'
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping, Sequence

from .._limits import check_limit
from .errors import LSystemSizeError, check_steps, max_modules_limit
from .lstring import MODULE_ALIASES, LSystemError, Module, format_lstring, parse_lstring
from .turtle import Interpretation, interpret

__all__ = ["LSystem"]

Rule = Callable[..., Any]


class LSystem:
    """A parametric, context-free L-system in Python.

    Parameters
    ----------
    axiom : str or sequence of Module / ``(name, *args)`` tuples
        The starting L-string.
    derivation_length : int, default 1
        Number of derivation steps of :meth:`derive`.
    productions, decompositions, interpretations : mapping of str to rule, optional
        Rules by module name; more can be added with the decorators :meth:`production`,
        :meth:`decomposition` and :meth:`interpretation`. A rule is a function of the module's
        parameters, or a constant replacement.
    max_depth : int, default 1
        Maximum recursion depth of decomposition and interpretation rules (L-Py's
        ``maximum depth:``), at most the ``max_depth`` limit (500;
        ``LEAFSURF_LIMIT_MAX_DEPTH``).
    names : iterable of str, optional
        Multi-character module names to recognise in string axioms and replacements (like
        L-Py's ``module`` declarations); the rule names are always added.
    max_modules : int, optional
        Limit on the modules of a derived string, checked as it grows (default
        ``LEAFSURF_LIMIT_MODULES`` or 1,000,000, lowered to what the machine's memory holds):
        :class:`~leafsurf.lsystem.errors.LSystemSizeError` past it.

    Notes
    -----
    Each derivation step applies the productions to every module in parallel, then the
    decomposition rules (recursively, up to ``max_depth``). Interpretation rules are applied
    only when interpreting (:meth:`interpret`) and do not change the derived string; the
    modules they produce keep the index of the module they replace, as in L-Py.
    Context-sensitive rules, guards other than returning ``None``, and stochastic rules are
    not supported. L-Py's second names of its predefined modules
    (:data:`~leafsurf.lsystem.lstring.MODULE_ALIASES`: ``MoveTo``, ``SB``/``EB``, ``Left``...)
    are its canonical modules, as in an ``.lpy`` model: ``("MoveTo", 1, 0, 0)`` is
    ``@M(1,0,0)`` (in the derived string, its printing, the plants a canopy finds), a rule for
    ``Left`` is one for ``+``.
    """

    def __init__(self, axiom: str | Sequence[Module | tuple], *, derivation_length: int = 1,
                 productions: Mapping[str, Rule] | None = None,
                 decompositions: Mapping[str, Rule] | None = None,
                 interpretations: Mapping[str, Rule] | None = None,
                 max_depth: int = 1, names: Iterable[str] = (),
                 max_modules: int | None = None):
        if int(derivation_length) < 0:
            raise ValueError(f"derivation_length: must be >= 0, got {derivation_length}")
        if int(max_depth) < 1:
            raise ValueError(f"max_depth: must be >= 1, got {max_depth}")
        check_limit("max_depth", int(max_depth), what=f"max_depth {int(max_depth):,}")
        self.derivation_length = int(derivation_length)
        self.max_depth = int(max_depth)
        self.productions: dict[str, Rule] = dict(productions or {})
        self.decompositions: dict[str, Rule] = dict(decompositions or {})
        self.interpretations: dict[str, Rule] = dict(interpretations or {})
        self._names = set(names)
        self._axiom = axiom
        self.max_modules = max_modules
        self._limit: tuple[int, str] = (0, "")
        self._parsed: dict[tuple[str, bool], list[Module]] = {}   # replacement strings read

    # --- rule registration
    def production(self, name: str) -> Callable[[Rule], Rule]:
        """Decorator registering a production for modules called ``name``."""
        return self._register(self.productions, name)

    def decomposition(self, name: str) -> Callable[[Rule], Rule]:
        """Decorator registering a decomposition rule for modules called ``name``."""
        return self._register(self.decompositions, name)

    def interpretation(self, name: str) -> Callable[[Rule], Rule]:
        """Decorator registering an interpretation (homomorphism) rule for ``name``."""
        return self._register(self.interpretations, name)

    @staticmethod
    def _register(table: dict[str, Rule], name: str) -> Callable[[Rule], Rule]:
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a module name, got {name!r}")

        def deco(fn: Rule) -> Rule:
            table[name] = fn
            return fn
        return deco

    # --- module coercion
    @property
    def names(self) -> set[str]:
        """Module names recognised when parsing strings: declared plus rule names."""
        return self._names | set(self.productions) | set(self.decompositions) | set(
            self.interpretations)

    def _canonical(self, m: Module) -> Module:
        """``m`` under L-Py's canonical name of its module class (``MoveTo`` is ``@M``,
        ``SB``/``EB`` are ``[``/``]``: :data:`~leafsurf.lsystem.lstring.MODULE_ALIASES`), as
        an ``.lpy`` model's modules are (also when ``names`` lists it, as declaring a
        predefined name in L-Py gives its predefined module)."""
        name = MODULE_ALIASES.get(m.name)
        if name is None:
            return m
        return Module(name, m.args, m.index)

    def _rules(self, table: Mapping[str, Rule], what: str) -> dict[str, Rule]:
        """``table`` keyed by canonical module names (a rule for ``Left`` is one for ``+``);
        rules for two names of one module are refused."""
        out: dict[str, Rule] = {}
        given: dict[str, str] = {}
        for name, rule in table.items():
            key = self._canonical(Module(name)).name
            if key in out:
                raise LSystemError(f"{what} rules for both {given[key]!r} and {name!r}: they "
                                   f"are L-Py's names of one module ({key!r})")
            out[key], given[key] = rule, name
        return out

    def _coerce(self, value: Any, *, where: str, fragment: bool) -> list[Module]:
        if value is None:
            return []
        if isinstance(value, str):
            key = (value, fragment)
            hit = self._parsed.get(key)
            if hit is None:
                hit = [self._canonical(m) for m in
                       parse_lstring(value, names=self.names, check_brackets=not fragment)]
                if len(self._parsed) < 10_000:
                    self._parsed[key] = hit
            return list(hit)
        if isinstance(value, Module):
            return [self._canonical(value)]
        if isinstance(value, tuple) and value and isinstance(value[0], str):
            return [self._canonical(Module(value[0], value[1:]))]
        if isinstance(value, (list, tuple)):
            out: list[Module] = []
            for item in value:
                if isinstance(item, (list,)) or (isinstance(item, tuple) and not (
                        item and isinstance(item[0], str))):
                    raise LSystemError(f"{where}: cannot use {item!r} as a module")
                out.extend(self._coerce(item, where=where, fragment=True))
            return out
        raise LSystemError(f"{where}: expected modules, (name, *args) tuples or an L-string, "
                           f"got {type(value).__name__}")

    @property
    def axiom(self) -> list[Module]:
        """The axiom as modules (indexed)."""
        return _reindex(self._coerce(self._axiom, where="axiom", fragment=False))

    # --- rewriting
    def _apply(self, modules: list[Module], table: Mapping[str, Rule], what: str,
               keep_index: bool) -> tuple[list[Module], bool]:
        out: list[Module] = []
        changed = False
        for m in modules:
            rule = table.get(m.name)
            if rule is None:
                out.append(m)
                continue
            rep = _call_rule(rule, m, what) if callable(rule) else rule
            if rep is None:
                out.append(m)
                continue
            new = self._coerce(rep, where=f"{what} rule for {m.name}{m.args}", fragment=True)
            if keep_index:
                new = [x.with_index(m.index) for x in new]
            out.extend(new)
            changed = True
            if len(out) > self._limit[0]:
                raise LSystemSizeError(f"{what} rule for {m.name}: the L-string grew past "
                                       f"{self._limit[0]:,} modules ({self._limit[1]})")
        return out, changed

    def _recursive(self, modules: list[Module], table: Mapping[str, Rule], what: str,
                   keep_index: bool) -> list[Module]:
        for _ in range(self.max_depth):
            if not table:
                break
            modules, changed = self._apply(modules, table, what, keep_index)
            if not changed:
                break
        return modules

    def derive(self, derivation_length: int | None = None) -> list[Module]:
        """Derive the L-string.

        Parameters
        ----------
        derivation_length : int, optional
            Number of steps; default :attr:`derivation_length`.

        Returns
        -------
        list of Module
            The derived L-string, each module's ``index`` its position.
        """
        n = self.derivation_length if derivation_length is None else int(derivation_length)
        check_steps(n)
        self._limit = max_modules_limit(self.max_modules)
        modules = self.axiom
        productions = self._rules(self.productions, "production")
        decompositions = self._rules(self.decompositions, "decomposition")
        for _ in range(n):
            modules, _changed = self._apply(modules, productions, "production", False)
            modules = self._recursive(modules, decompositions, "decomposition", False)
        _check_brackets(modules)
        return _reindex(modules)

    def homomorphism(self, modules: Sequence[Module], keep: Iterable[str] = ()
                     ) -> list[Module]:
        """``modules`` (a string this L-system derived) with its interpretation rules
        applied, as :meth:`interpret` draws them, except to the modules named in ``keep``
        (the leaves leafsurf draws itself); what a rule produces keeps the index of the
        module it replaces (as :meth:`leafsurf.lsystem.LpyLSystem.homomorphism`).

        Parameters
        ----------
        modules : sequence of Module
            A derived L-string.
        keep : iterable of str
            Module names left as they are.

        Returns
        -------
        list of Module
        """
        self._limit = max_modules_limit(self.max_modules)
        kept = {self._canonical(Module(k)).name for k in keep}
        table = {k: v for k, v in self._rules(self.interpretations, "interpretation").items()
                 if k not in kept}
        return self._recursive(_reindex(list(modules)), table, "interpretation", True)

    def interpret(self, modules: Sequence[Module] | None = None, **turtle_options
                  ) -> Interpretation:
        """Apply the interpretation rules, then run the turtle (:func:`interpret`).

        Parameters
        ----------
        modules : sequence of Module, optional
            An L-string to interpret; default :meth:`derive`.
        **turtle_options
            Passed to :func:`~leafsurf.lsystem.interpret` (``leaf_modules``, ``step``,
            ``angle``, ``width``, ...).
        """
        modules = self.derive() if modules is None else modules
        modules = self.homomorphism(modules)
        turtle_options.setdefault("names", self.names)
        return interpret(modules, **turtle_options)

    def __str__(self) -> str:
        """The derived L-string, printed as L-Py prints it."""
        return format_lstring(self.derive())

    def __repr__(self) -> str:
        return (f"LSystem(axiom={format_lstring(self.axiom)!r}, "
                f"derivation_length={self.derivation_length}, "
                f"productions={sorted(self.productions)})")


def _call_rule(rule: Rule, m: Module, what: str) -> Any:
    """``rule(*m.args)``; a rule whose parameters do not fit the module's (a rule for
    ``A(n)`` meeting ``A``) is a :class:`~leafsurf.lsystem.errors.ModelRunError` naming the
    file and line of the rule's function and the module, not a bare TypeError."""
    try:
        return rule(*m.args)
    except TypeError as exc:
        import inspect

        try:
            sig = inspect.signature(rule)
            sig.bind(*m.args)
        except TypeError as why:                # the module does not fit the rule
            from .errors import ModelRunError

            code = getattr(rule, "__code__", None)
            name = getattr(rule, "__name__", "rule")
            given = (f"{len(m.args)} parameter{'s' if len(m.args) != 1 else ''}"
                     if m.args else "no parameter")
            raise ModelRunError(
                f"the {what} rule for {m.name}, {name}{sig}, does not take the module {m}, "
                f"which has {given}: {why}",
                None if code is None else code.co_filename,
                None if code is None else code.co_firstlineno, exc) from None
        except ValueError:                      # no signature (a builtin): the rule's error
            pass
        raise


def _reindex(modules: list[Module]) -> list[Module]:
    return [m if m.index == k else m.with_index(k) for k, m in enumerate(modules)]


def _check_brackets(modules: Sequence[Module]) -> None:
    depth = 0
    for k, m in enumerate(modules):
        depth += (m.name == "[") - (m.name == "]")
        if depth < 0:
            raise LSystemError(f"derived L-string: ']' at module {k} without a matching '['")
    if depth:
        raise LSystemError(f"derived L-string: {depth} '[' never closed")

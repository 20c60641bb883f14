"""Run simple ``.lpy`` files without L-Py.

:func:`read_lpy` reads the common subset of L-Py's file syntax (``doc/user/filesyntax.rst``)
into a :class:`~leafsurf.lsystem.LSystem`:

* the Python code before ``Axiom:`` (constants, functions, ``extern(NAME=default)`` whose
  values ``parameters=`` overrides, ``module A, B`` declarations);
* ``Axiom:`` and ``derivation length:`` (Python expressions allowed in module arguments);
* ``production:`` rules written on one line, ``Pred(a, b) --> successor``, whose successor
  arguments are Python expressions of the predecessor's parameters and the globals.

Interpretation / homomorphism rules (which draw PlantGL geometry) are skipped: leafsurf
interprets the derived string itself (:func:`leafsurf.lsystem.interpret`), with its own leaves
at the ``Leaf`` modules. Anything else (rule blocks with ``produce``, context-sensitive or
stochastic rules, decomposition, groups) raises :class:`LSystemError` naming the line, rather
than deriving a different plant than L-Py would.
"""

from __future__ import annotations

import os
import re
from typing import Any, Mapping

from .lstring import LSystemError, Module, RawArg, parse_lstring
from .parametric import LSystem

__all__ = ["read_lpy", "LPY_SECTIONS"]

LPY_SECTIONS = ("production:", "interpretation:", "homomorphism:", "decomposition:",
                "endlsystem")
_RULE = re.compile(r"^\s*([A-Za-z_@~][\w@]*)\s*(\(([^)]*)\))?\s*-->\s*(.*?)\s*$")
_STOP = "###### INITIALISATION ######"


def _evaluator(template: list[Module], namespace: dict):
    """A function of parameter bindings giving the modules of ``template`` with every
    non-literal argument evaluated as Python."""
    code = [[compile(str(a), "<lpy>", "eval") if isinstance(a, RawArg) else None
             for a in m.args] for m in template]

    def build(bindings: Mapping[str, Any]) -> list[Module]:
        out = []
        for m, cs in zip(template, code):
            args = tuple(eval(c, namespace, dict(bindings)) if c is not None else a
                         for a, c in zip(m.args, cs))
            out.append(Module(m.name, args))
        return out

    return build


def read_lpy(path: str | os.PathLike, parameters: Mapping[str, Any] | None = None) -> LSystem:
    """Read an ``.lpy`` file (the subset in the module docstring) as an :class:`LSystem`.

    Parameters
    ----------
    path : path
        The model.
    parameters : mapping, optional
        Values for the model's ``extern(...)`` parameters, as ``Lsystem(path, parameters)``
        takes them in L-Py.
    """
    path = os.fspath(path)
    try:
        text = open(path, encoding="utf-8").read()
    except FileNotFoundError:
        raise LSystemError(f"{path}: no such L-Py model") from None
    text = text.split(_STOP)[0]
    params = dict(parameters or {})
    namespace: dict[str, Any] = {}

    def extern(**kw):
        for k, v in kw.items():
            namespace[k] = params.get(k, v)

    namespace["extern"] = extern
    header: list[str] = []
    names: set[str] = set()
    axiom = None
    length: Any = 1
    section = "header"
    rules: list[tuple[int, str]] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        stripped = line.strip()
        low = stripped.lower()
        if section == "header":
            if low.startswith("module ") or low.startswith("module\t"):
                names.update(n.strip().split("(")[0] for n in stripped[7:].split(","))
                continue
            if low.startswith("axiom:"):
                axiom = (lineno, stripped[6:].strip())
                section = "lsystem"
                continue
            if low.startswith("derivation length:"):
                length = (lineno, stripped.split(":", 1)[1].strip())
                continue
            header.append(raw)
            continue
        if low.startswith("derivation length:"):
            length = (lineno, stripped.split(":", 1)[1].strip())
            continue
        if low in LPY_SECTIONS:
            section = low
            if low == "endlsystem":
                break
            continue
        if not stripped:
            continue
        if low.startswith(("group ", "endgroup", "maximum depth:", "consider:", "ignore:")):
            raise LSystemError(f"{path}, line {lineno}: '{stripped}' is not supported")
        if section == "production:":
            rules.append((lineno, stripped))
        elif section == "decomposition:":
            raise LSystemError(f"{path}, line {lineno}: decomposition rules are not supported")
        # interpretation / homomorphism rules are skipped (see the module docstring)
    if axiom is None:
        raise LSystemError(f"{path}: no 'Axiom:' line")
    try:
        exec(compile("\n".join(header), path, "exec"), namespace)
    except Exception as exc:  # noqa: BLE001 - report the model's own error with its file
        raise LSystemError(f"{path}: the model's Python code failed: {exc!r}") from None
    if isinstance(length, tuple):
        length = eval(length[1], namespace)
    def parsed(lstring: str, lineno: int):
        try:
            return parse_lstring(lstring, names=names)
        except LSystemError as exc:            # the parser's message, with file and line
            raise LSystemError(f"{path}, line {lineno}: {exc}") from None

    productions = {}
    for lineno, rule in rules:
        m = _RULE.match(rule)
        if not m or rule.rstrip().endswith(":"):
            raise LSystemError(f"{path}, line {lineno}: only one-line rules 'Pred(args) --> "
                               f"successor' are supported, got {rule!r}")
        name, _, arglist, succ = m.groups()
        pnames = [a.strip() for a in (arglist or "").split(",") if a.strip()]
        build = _evaluator(parsed(succ, lineno), namespace)

        def rule_fn(*args, _build=build, _pnames=tuple(pnames), _name=name):
            if len(args) != len(_pnames):
                return None
            return _build(dict(zip(_pnames, args)))

        productions[name] = rule_fn
        names.add(name)
    ax = _evaluator(parsed(axiom[1], axiom[0]), namespace)({})
    return LSystem(ax, derivation_length=int(length), productions=productions, names=names)

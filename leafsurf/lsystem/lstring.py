"""Parse and print bracketed L-strings as L-Py prints them (``str(lstring)``) and cpfg writes them.

An L-string is a sequence of *modules*: a name, optionally followed by parenthesised arguments,
e.g. ``F(10)[+(30)Leaf(5,0.3)]/(137.5)F(8)``. Brackets ``[`` and ``]`` are modules too.

Module names are matched greedily against a set of known names (the L-Py turtle modules, the
default leaf module ``Leaf`` and any names you declare). An identifier that is directly followed
by ``(`` and cannot be split into known names is taken as one name (``Internode(3)``), so
undeclared parametric modules are read as a whole. Otherwise an unknown character is a
one-character module, as in L-Py (``AB`` is ``A`` then ``B``). When a printed string is ambiguous
(``FLeaf(1)`` could be one module), declare the names with ``names=``.

Printing follows L-Py: integers as ``str``, floats as Python ``repr`` (shortest round-trip form:
``0.96``, ``0.44999999999999996``, ``1.0``, ``1e-05``), strings quoted as Python ``repr``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

from .._errors import LeafsurfError

__all__ = [
    "Module",
    "LSystemError",
    "LStringSyntaxError",
    "TURTLE_MODULE_NAMES",
    "MODULE_ALIASES",
    "canonical_name",
    "parse_lstring",
    "format_lstring",
    "format_module",
    "format_arg",
]


class LSystemError(LeafsurfError):
    """An L-string or L-system cannot be read, derived or interpreted."""


class LStringSyntaxError(LSystemError):
    """An L-string is malformed (unbalanced brackets or parentheses, bad argument, ...).

    Parameters
    ----------
    message : str
        What is wrong.
    position : int
        0-based character position in the text where the problem is.
    text : str
        The L-string (used to show an excerpt around ``position``).
    """

    def __init__(self, message: str, position: int, text: str = ""):
        self.position = int(position)
        self.reason = message
        excerpt = ""
        if text:
            lo = max(0, position - 20)
            excerpt = f": ...{text[lo:position]}<<HERE>>{text[position:position + 20]}..."
        super().__init__(f"{message} at character {position}{excerpt}")


#: Names of the modules L-Py's turtle interprets (``src/cpp/predefinedmodules.cpp``), the
#: symbols used for branching, and their long aliases. Matched greedily (longest first).
TURTLE_MODULE_NAMES: frozenset[str] = frozenset({
    "[", "]", "F", "f", "nF", "+", "-", "^", "&", "/", "\\", "|", "_", "!", ";", ",", "~", "$",
    "%", "{", "}", ".", "=]",
    "@M", "@R", "@v", "@h", "@O", "@o", "@L", "@B", "@b", "@D", "@Di", "@Dd", "@g", "@Gc", "@Ge",
    "@Ts", "@Tp", "@2D", "@3D",
    "?P", "?H", "?U", "?L", "?R", "?F", "?I",
    "surface", "SB", "EB", "MoveTo", "MoveRel", "SetHead", "Left", "Right", "Up", "Down",
    "RollL", "RollR", "iRollL", "iRollR", "TurnAround", "RollToVert", "RollToHorizontal",
    "IncWidth", "DecWidth", "SetWidth", "IncColor", "DecColor", "SetColor", "Pinpoint",
    "PinpointRel", "LineTo", "OLineTo", "LineRel", "OLineRel", "EulerAngles", "Elasticity",
    "Tropism", "SetGuide", "EndGuide", "Sweep", "PositionOnGuide", "Frame", "Arrow", "Label",
    "Sphere", "Circle", "Box", "Quad", "PglShape", "SetScale", "MultScale", "DivScale",
    "StartGC", "EndGC", "BP", "EP", "PP", "SetContour", "SectionResolution",
    "GetPos", "GetHead", "GetUp", "GetLeft", "GetRight", "GetFrame",
    "LeftReflection", "UpReflection", "HeadingReflection",
    "StartScreenProjection", "EndScreenProjection", "InterpolateColors",
    "TextureScale", "TextureUScale", "TextureVScale", "TextureTranslation", "TextureRotation",
    "TextureTransformation", "TextureBaseColor", "InterpolateTextureBaseColors",
    "TextureVCoeff", "GetIterator",
})

#: L-Py's second names of its predefined modules (``ModuleClass(name, alias)`` in
#: ``src/cpp/predefinedmodules.cpp``, with the screen-projection, box and horizontal-roll
#: modules of L-Py 3.15): an alias is the same module class as its canonical name, so in
#: L-Py it matches the same rules, acts as the same bracket and prints under the canonical
#: name (``Left(30)`` is ``+(30)``).
MODULE_ALIASES: dict[str, str] = {
    "SB": "[", "EB": "]", "MoveTo": "@M", "SetHead": "@R", "Left": "+", "Right": "-",
    "Up": "^", "Down": "&", "RollL": "/", "RollR": "\\", "TurnAround": "|",
    "RollToVert": "@v", "RollToHorizontal": "@h", "IncWidth": "_", "DecWidth": "!",
    "IncColor": ";", "DecColor": ",", "Elasticity": "@Ts", "Tropism": "@Tp",
    "SetScale": "@D", "MultScale": "@Di", "DivScale": "@Dd", "Box": "@B", "Quad": "@b",
    "StartScreenProjection": "@2D", "EndScreenProjection": "@3D",
    "GetPos": "?P", "GetHead": "?H", "GetUp": "?U", "GetLeft": "?L", "GetRight": "?R",
    "GetFrame": "?F", "GetIterator": "?I", "StartGC": "@Gc", "EndGC": "@Ge", "BP": "{",
    "EP": "}", "PP": ".", "Sphere": "@O", "Circle": "@o", "Label": "@L", "PglShape": "@g",
    "TextureVCoeff": "TextureVScale",
}


def canonical_name(name: str) -> str:
    """The canonical name of an L-Py module name (``'Left'`` -> ``'+'``); other names are
    returned as they are (:data:`MODULE_ALIASES`)."""
    return MODULE_ALIASES.get(name, name)


#: Names known by default besides the turtle modules.
DEFAULT_EXTRA_NAMES: frozenset[str] = frozenset({"Leaf"})


@dataclass(frozen=True)
class Module:
    """One module of an L-string.

    Parameters
    ----------
    name : str
        Module name (``'F'``, ``'Leaf'``, ``'@M'``, ``'['``, ``'~'``, ...).
    args : tuple
        Parameters: ints, floats, strings, bools, or other Python values. A list is converted to
        a tuple.
    index : int or None
        Position of the module in its L-string, counting modules (not characters), 0-based.
        Not part of equality.

    Examples
    --------
    >>> str(Module('Leaf', (1.331, 0.15)))
    'Leaf(1.331,0.15)'
    >>> Module('F', [1]) == Module('F', (1,), index=7)
    True
    """

    name: str
    args: tuple = ()
    index: int | None = field(default=None, compare=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise LSystemError(f"module name must be a non-empty str, got {self.name!r}")
        if not isinstance(self.args, tuple):
            object.__setattr__(self, "args", tuple(self.args))

    def __str__(self) -> str:
        return format_module(self)

    def __getitem__(self, k):
        """Parameter ``k`` (L-Py's ``module[k]``)."""
        return self.args[k]

    def __setitem__(self, k, value) -> None:
        """Set parameter ``k`` (L-Py's ``module[k] = value``, as ``End`` / ``EndEach`` do on
        the string they are given; the module must not be shared with another string)."""
        args = list(self.args)
        args[k] = value
        object.__setattr__(self, "args", tuple(args))

    def with_index(self, index: int) -> "Module":
        """Return a copy of this module with ``index`` set."""
        return Module(self.name, self.args, index)


# ----------------------------------------------------------------------------- printing

def format_arg(value: Any) -> str:
    """Format one module parameter the way L-Py prints it.

    ``bool`` as ``True``/``False``, ``int`` as ``str``, ``float`` as ``repr`` (shortest string
    that round-trips, e.g. ``0.96``, ``0.44999999999999996``, ``1.0``), ``str`` as its quoted
    ``repr``; anything else with ``repr``. Numpy scalars are converted to Python scalars first.

    Examples
    --------
    >>> [format_arg(v) for v in (50, 1.0, 1.0 - 0.04 * 8, 'leaf', 1e-5)]
    ['50', '1.0', '0.6799999999999999', "'leaf'", '1e-05']
    """
    if hasattr(value, "item") and callable(value.item) and getattr(value, "shape", None) == ():
        value = value.item()
    if isinstance(value, RawArg):
        return str(value)
    if isinstance(value, (bool, int, float, str)):
        return repr(value)
    return repr(value)


def format_module(module: Module) -> str:
    """Format one module: its name, then ``(arg,arg,...)`` if it has parameters (no spaces)."""
    if not module.args:
        return module.name
    return module.name + "(" + ",".join(format_arg(a) for a in module.args) + ")"


def format_lstring(modules: Iterable[Module]) -> str:
    """Format modules as an L-string exactly as L-Py's ``str(lstring)`` does (no separators).

    Examples
    --------
    >>> format_lstring(parse_lstring('F(1) [ +(30) Leaf(2.0,0.5) ]'))
    'F(1)[+(30)Leaf(2.0,0.5)]'
    """
    return "".join(format_module(m) for m in modules)


# ----------------------------------------------------------------------------- parsing

class RawArg(str):
    """A module parameter that is not a Python literal, kept as its source text (e.g. ``x+1``)."""

    def __repr__(self) -> str:
        return f"RawArg({str.__repr__(self)})"


def _is_ident_start(c: str) -> bool:
    return c.isalpha() or c == "_"


def _is_ident_char(c: str) -> bool:
    return c.isalnum() or c == "_"


def _ident_run(text: str, i: int) -> str:
    j = i
    while j < len(text) and _is_ident_char(text[j]):
        j += 1
    return text[i:j]


class _NameMatcher:
    """Greedy longest-first matching of module names."""

    def __init__(self, names: Iterable[str], auto_names: bool):
        self.names = frozenset(names)
        self.by_first: dict[str, list[str]] = {}
        for n in self.names:
            self.by_first.setdefault(n[0], []).append(n)
        for lst in self.by_first.values():
            lst.sort(key=len, reverse=True)
        self.auto_names = auto_names

    def longest_known(self, text: str, i: int) -> str | None:
        for n in self.by_first.get(text[i], ()):
            if text.startswith(n, i):
                return n
        return None

    def splits_into_known(self, run: str) -> bool:
        """True if ``run`` is known names followed by at most one more letter."""
        j = 0
        while j < len(run):
            k = self.longest_known(run, j)
            if k is None:
                return len(run) - j == 1 and run[j].isalpha()
            j += len(k)
        return True

    def match(self, text: str, i: int) -> str:
        """Return the module name starting at ``text[i]`` (``text[i]`` is not whitespace)."""
        known = self.longest_known(text, i)
        if _is_ident_start(text[i]) and self.auto_names:
            run = _ident_run(text, i)
            paren = i + len(run) < len(text) and text[i + len(run)] == "("
            if paren and (known is None or len(known) < len(run)):
                if not self.splits_into_known(run):
                    return run
                return known if known is not None else text[i]
        return known if known is not None else text[i]


def _scan_parens(text: str, open_pos: int) -> tuple[list[tuple[str, int]], int]:
    """Split the argument list opened at ``text[open_pos] == '('``.

    Returns the arguments as ``(source, start_position)`` and the position after the closing
    parenthesis. Commas inside nested brackets or quotes do not split.
    """
    depth = 0
    i = open_pos + 1
    start = i
    args: list[tuple[str, int]] = []
    closers = {"(": ")", "[": "]", "{": "}"}
    stack: list[tuple[str, int]] = []
    while i < len(text):
        c = text[i]
        if c in "'\"":
            j = i + 1
            while j < len(text) and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            if j >= len(text):
                raise LStringSyntaxError("unterminated string in module arguments", i, text)
            i = j + 1
            continue
        if c in closers:
            stack.append((closers[c], i))
            depth += 1
        elif c in ")]}":
            if not stack:
                if c != ")":
                    raise LStringSyntaxError(f"unexpected {c!r} in module arguments", i, text)
                args.append((text[start:i], start))
                return args, i + 1
            want, at = stack.pop()
            if c != want:
                raise LStringSyntaxError(
                    f"{c!r} does not match {text[at]!r} opened at character {at}", i, text)
            depth -= 1
        elif c == "," and not stack:
            args.append((text[start:i], start))
            start = i + 1
        i += 1
    raise LStringSyntaxError("unbalanced parenthesis: '(' is never closed", open_pos, text)


def _parse_arg(src: str, pos: int, text: str) -> Any:
    s = src.strip()
    if not s:
        raise LStringSyntaxError("empty module argument", pos, text)
    try:
        return ast.literal_eval(s)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return RawArg(s)


def _parse_args(text: str, open_pos: int) -> tuple[tuple, int]:
    raw, end = _scan_parens(text, open_pos)
    if len(raw) == 1 and not raw[0][0].strip():
        return (), end  # "F()" has no parameter
    return tuple(_parse_arg(s, p, text) for s, p in raw), end


def parse_lstring(text: str, *, names: Iterable[str] = (), auto_names: bool = True,
                  default_names: bool = True, check_brackets: bool = True) -> list[Module]:
    """Parse an L-string into modules.

    Parameters
    ----------
    text : str
        The L-string, as printed by L-Py (``str(lstring)``) or written by cpfg. Whitespace
        between modules is ignored (so axioms written with spaces parse too).
    names : iterable of str, optional
        Extra module names to recognise (like L-Py's ``module A, Leaf`` declarations).
    auto_names : bool, default True
        Read an identifier directly followed by ``(`` as one module name when it cannot be
        split into known names followed by one letter (``Internode(3)``, but ``FLeaf(1)`` is
        ``F`` then ``Leaf(1)`` and ``FA(1)`` is ``F`` then ``A(1)``). With False only known
        names are longer than one character, as in L-Py.
    default_names : bool, default True
        Include :data:`TURTLE_MODULE_NAMES` and ``Leaf`` in the known names.
    check_brackets : bool, default True
        Require ``[`` and ``]`` to balance. False parses fragments such as ``'[&(50)'`` (used
        for the replacement strings of productions).

    Returns
    -------
    list of Module
        In order, each with ``index`` = its position counting modules.

    Raises
    ------
    LStringSyntaxError
        Unbalanced ``[``/``]`` or parentheses, an unterminated string, an empty argument; the
        error's ``position`` is the 0-based character position.

    Notes
    -----
    ``~l`` and ``~l(2)`` (cpfg surface shorthand: the one character after ``~`` is the surface
    name) are read as ``Module('~', ('l',))`` and ``Module('~', ('l', 2))``; ``~('leaf',2)``
    as ``Module('~', ('leaf', 2))``. Arguments are Python literals (``ast.literal_eval``);
    anything else (``x+1``, an object's repr) is kept as a :class:`RawArg` string.

    Examples
    --------
    >>> [str(m) for m in parse_lstring("F(10)[+(30)Leaf(5,0.3)]/(137.5)~l(2)")]
    ['F(10)', '[', '+(30)', 'Leaf(5,0.3)', ']', '/(137.5)', "~('l',2)"]
    """
    if not isinstance(text, str):
        raise TypeError(f"text: expected str, got {type(text).__name__}")
    known = set(names)
    if default_names:
        known |= TURTLE_MODULE_NAMES | DEFAULT_EXTRA_NAMES
    matcher = _NameMatcher(known, auto_names)
    modules: list[Module] = []
    open_brackets: list[int] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if c == ")":
            raise LStringSyntaxError("unbalanced parenthesis: ')' without '('", i, text)
        if c == "(":
            raise LStringSyntaxError("'(' without a module name", i, text)
        start = i
        if c == "~" and i + 1 < n and text[i + 1] != "(" and not text[i + 1].isspace():
            # cpfg shorthand: ~l(2) is surface 'l' at scale 2
            name, prefix_args = "~", (text[i + 1],)
            i += 2
        else:
            name, prefix_args = matcher.match(text, i), ()
            i += len(name)
        args: tuple = ()
        if i < n and text[i] == "(":
            args, i = _parse_args(text, i)
        args = prefix_args + args
        if not check_brackets:
            pass
        elif name == "[":
            open_brackets.append(start)
        elif name == "]":
            if not open_brackets:
                raise LStringSyntaxError("unbalanced bracket: ']' without '['", start, text)
            open_brackets.pop()
        modules.append(Module(name, args, len(modules)))
    if open_brackets:
        raise LStringSyntaxError("unbalanced bracket: '[' is never closed", open_brackets[-1], text)
    return modules


def as_modules(modules_or_text: str | Sequence[Module], **parse_kw) -> list[Module]:
    """Return ``modules_or_text`` as a list of modules, parsing it if it is text.

    Modules without an index get their position in the sequence; modules with one keep it (an
    interpretation rule's output keeps the index of the module it replaces, as in L-Py).
    """
    if isinstance(modules_or_text, str):
        return parse_lstring(modules_or_text, **parse_kw)
    out = []
    for k, m in enumerate(modules_or_text):
        if not isinstance(m, Module):
            raise TypeError(f"modules_or_text[{k}]: expected Module, got {type(m).__name__}")
        out.append(m if m.index is not None else m.with_index(k))
    return out

"""Read the text of an ``.lpy`` file: sections, rules, Python blocks, line numbers.

:func:`translate` turns L-Py's file syntax (``doc/user/filesyntax.rst``) into plain Python
with the **same line numbers** plus a description of the L-system (:class:`LpyProgram`):

* every rule becomes a function ``__lpy_rule_K__(params)`` defined on the rule's own line
  (a one-line rule ``pred --> succ`` returns its successor; a multi-line rule ``pred :`` keeps
  its Python body), its parameters those of the predecessor and its contexts in order;
* ``produce SUCC`` becomes ``return __lpy_produce__([...])`` and ``nproduce SUCC``
  ``__lpy_nproduce__([...])``, anywhere (rule bodies, functions of the header); a successor
  is a list of ``(name, (arg, ...))`` whose arguments are the Python expressions written;
* ``Axiom:``, ``derivation length:`` and ``maximum depth:`` become lambdas evaluated after
  the code ran (an ``Axiom:`` followed by an indented Python block is a function whose
  ``produce`` gives the axiom); ``module``, ``ignore:``, ``consider:``, ``group N:``,
  ``endgroup``, the section headers and ``endlsystem`` become blank lines.

So a traceback of the model's code points at the ``.lpy`` file's own lines. The rule engine
(:mod:`leafsurf.lsystem.engine`) runs the result. What this reader does not implement raises
:class:`~leafsurf.lsystem.errors.UnsupportedConstructError` naming the construct and its line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from .errors import LpySyntaxError, ModelRunError, UnsupportedConstructError
from .lstring import (MODULE_ALIASES, LSystemError, Module, RawArg, TURTLE_MODULE_NAMES,
                      parse_lstring)

__all__ = ["translate", "parse_lpy", "canonical", "LpyProgram", "RuleSpec", "PatternModule",
           "INIT_MARK", "SECTIONS"]

#: the line separating the model from L-Py's editor data (scalars, curves, materials)
INIT_MARK = "###### INITIALISATION ######"
SECTIONS = {"production:": "production", "decomposition:": "decomposition",
            "interpretation:": "interpretation", "homomorphism:": "interpretation"}
_PRODUCE = re.compile(r"(?<![\w.])(nproduce|produce)\b")
_GROUP = re.compile(r"^group\s*(.*?)\s*:$")
_IDENT = re.compile(r"^[A-Za-z_]\w*$")
#: Python's compound statements (not allowed after a rule header's colon on its line)
_COMPOUND = re.compile(r"^(if|for|while|try|with|def|class|elif|else)\b")
#: L-Py's GET_MODULE '$' (``predefinedmodules.cpp``: a pattern-matching module of L-Py 3,
#: not a turtle command): before a name it captures a module ('$A(a)' in a pattern) or
#: stands for the module a variable holds ('$a', also '$ a', in a successor)
_GET_MODULE = re.compile(r"\$")
#: why '$' is refused in a successor
_GET_MODULE_HINT = ("'$name' is the module a variable holds; '$' is not a turtle command in "
                    "L-Py 3: its roll to vertical is @v (RollToVert)")
#: a test on a predecessor's parameter: ``s == Any``, ``n > 0``
_CONDITION = re.compile(r"^([A-Za-z_]\w*)\s*(==|!=|<=|>=|<|>)\s*[^=].*$")
#: wraps a rule function with the tests of its predecessor's parameters: where they fail
#: the rule does not apply (L-Py's conditions in predecessors), the next rule is tried
_GUARD_CODE = ("def __lpy_guard__(rule, test): return (lambda *args: rule(*args) if "
               "test(*args) else None)")
#: L-Py's context tests called in a rule's body (not implemented)
_CONTEXT_CALL = re.compile(r"(?<![\w.])([Ii]n(?:New)?(?:Left|Right)Context)\s*\(")
#: L-system keywords written with blanks before their colon (``derivation length : 5``)
_SPACED_KEYWORD = re.compile(r"^(Axiom|derivation length|maximum depth|ignore|consider|"
                             r"production|decomposition|interpretation|homomorphism)\s+:",
                             re.IGNORECASE)
#: modules whose parameters L-Py fills by interpreting the string during the derivation
QUERY_MODULES = frozenset({"?P", "?H", "?U", "?L", "?R", "?F", "?I", "GetPos", "GetHead",
                           "GetUp", "GetLeft", "GetRight", "GetFrame"})
#: the query modules the reader fills from its turtle (their vector, L-Py's ``_setValues``)
FILLED_QUERIES = {"?P": "position", "GetPos": "position", "?H": "heading", "GetHead": "heading",
                  "?U": "up", "GetUp": "up", "?L": "left", "GetLeft": "left",
                  "?R": "right", "GetRight": "right"}


#: L-Py's pattern-matching modules (``ePatternMatching`` in predefinedmodules.cpp) that the
#: reader does not implement: refused in predecessors and contexts, with their feature
PATTERN_ONLY = {
    "x": "L-Py's repetition pattern x(...)", "all": "L-Py's repetition pattern all(...)",
    "repexp": "L-Py's repetition pattern repexp(...)",
    "or": "L-Py's alternative pattern or(...)", "||": "L-Py's alternative pattern ||(...)",
    "=]": "L-Py's exact closing bracket '=]'", "any": "L-Py's module 'any' (any module)",
    "GetModule": "L-Py's module capture 'GetModule'",
}


@dataclass(frozen=True)
class PatternModule:
    """One module of a rule's predecessor or context: ``name`` and its arguments, each
    ``('var', name)`` (binds the value), ``('const', value)`` (must be equal) or
    ``('star', name)`` (binds the tuple of all the arguments: ``A(*args)``)."""

    name: str
    args: tuple = ()

    @property
    def star(self) -> bool:
        return any(kind == "star" for kind, _ in self.args)


@dataclass
class RuleSpec:
    """A rule as read: where it is, what it matches, the function that makes its successor."""

    section: str                   # 'production', 'decomposition' or 'interpretation'
    group: int
    line: int
    text: str                      # the predecessor as written
    function: str                  # name of its function in the translated code
    predecessor: list[PatternModule]
    left: list[PatternModule] = field(default_factory=list)
    right: list[PatternModule] = field(default_factory=list)
    new_left: list[PatternModule] = field(default_factory=list)
    new_right: list[PatternModule] = field(default_factory=list)
    params: tuple[str, ...] = ()

    @property
    def contextual(self) -> bool:
        return bool(self.left or self.right or self.new_left or self.new_right)

    @property
    def has_query(self) -> bool:
        """Whether a query module (``?P``...) is in its predecessor or contexts: L-Py then
        interprets the string with its turtle before the pass that uses the rule."""
        return any(p.name in QUERY_MODULES for p in (self.new_left + self.left
                                                     + self.predecessor + self.right
                                                     + self.new_right))

    def applies(self, forward: bool) -> bool:
        """Whether the rule is used in a derivation in that direction (``<<`` forward only,
        ``>>`` backward only)."""
        return not (self.new_right if forward else self.new_left)


@dataclass
class LpyProgram:
    """An ``.lpy`` file translated: Python source (same lines) and the L-system's parts."""

    path: str
    code: str
    init_code: str                  # the INITIALISATION section ('' if none), same lines
    init_line: int                  # its first line in the file
    names: set[str]                 # declared module names
    rules: list[RuleSpec]
    has_axiom: bool
    ignore: set[str] = field(default_factory=set)
    consider: set[str] = field(default_factory=set)
    #: run after ``code``: wraps the rules whose predecessors test their parameters
    guard_code: str = ""


def parse_lpy(text: str, names, *, fragment: bool = False):
    """Read an L-string as L-Py does for a model declaring ``names``: declared and
    predefined (turtle) names are one module each, longest first; any other letter is a
    module of its own (``Internode(1)`` undeclared is ``I n t e r n o d e(1)``)."""
    names = set(names)
    modules = parse_lstring(text, names=names | TURTLE_MODULE_NAMES | NEW_MODULE,
                            default_names=False, auto_names=False,
                            check_brackets=not fragment)
    return [canonical(m, names) for m in modules]


#: L-Py's predefined module ``new`` (alias ``newmodule``): ``newmodule('B', 1)`` makes the
#: module named by its first parameter with the others, ``B(1)`` (``processConstruction``
#: in L-Py's ``module.cpp``)
NEW_MODULE = frozenset({"new", "newmodule"})


def new_module(name: str, args: tuple) -> tuple[str, tuple] | None:
    """``(name, args)`` of the module L-Py's ``new(...)`` / ``newmodule(...)`` makes (its
    first parameter the name, the rest the parameters), or None when ``name`` is not that
    module. A first parameter that is not a module name raises
    :class:`~leafsurf.lsystem.errors.ModelRunError` (the model's error, as in L-Py)."""
    if name not in NEW_MODULE:
        return None
    if not args or not isinstance(args[0], str) or not args[0].strip() \
            or any(c in args[0] for c in " \t\n(),"):
        got = "no parameter" if not args else repr(args[0])
        raise ModelRunError(f"{name}(...): its first parameter is the name of the module it "
                            f"makes (newmodule('B', 1) is B(1)), a string; got {got}")
    return args[0], tuple(args[1:])


def canonical(m: Module, declared=()) -> Module:
    """``m`` under L-Py's canonical name of its module class (``Left(30)`` is ``+(30)``,
    ``SB`` is ``[``: :data:`~leafsurf.lsystem.lstring.MODULE_ALIASES`), as L-Py reads,
    matches and prints it, also when the model declares the name (``module Left``: L-Py's
    ``ModuleClassTable::declare`` gives the predefined module that has it; ``declared`` is
    not used). ``newmodule('B', 1)`` (L-Py's ``new``) with its name written as a string is the
    module it makes, ``B(1)``."""
    if m.name in NEW_MODULE and m.args and isinstance(m.args[0], str) \
            and not isinstance(m.args[0], RawArg):
        name, args = new_module(m.name, m.args)
        m = Module(name, args, m.index)
    name = MODULE_ALIASES.get(m.name)
    if name is None:
        return m
    return Module(name, m.args, m.index)


def _strip_comment(line: str) -> str:
    """``line`` without a trailing ``# comment`` (quotes respected)."""
    quote = None
    for i, c in enumerate(line):
        if quote:
            if c == quote:
                quote = None
        elif c in "'\"":
            quote = c
        elif c == "#":
            return line[:i]
    return line


def _split_top(text: str, seps: tuple[str, ...], brackets: bool = True
               ) -> list[tuple[str, str]]:
    """Split ``text`` at the separators outside parentheses and quotes: [(sep_before, part)];
    with ``brackets=False`` square brackets (modules of a predecessor) do not nest."""
    parts, depth, quote, start, sep, i = [], 0, None, 0, "", 0
    opening, closing = ("([{", ")]}") if brackets else ("({", ")}")
    while i < len(text):
        c = text[i]
        if quote:
            quote = None if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c in opening:
            depth += 1
        elif c in closing and depth:
            depth -= 1
        elif depth == 0:
            hit = next((s for s in seps if text.startswith(s, i)), None)
            if hit:
                parts.append((sep, text[start:i]))
                sep, i = hit, i + len(hit)
                start = i
                continue
        i += 1
    parts.append((sep, text[start:]))
    return parts


class _Translator:
    def __init__(self, text: str, path: str):
        self.path = path
        body, mark, init = text.partition(INIT_MARK)
        self.lines = body.split("\n")
        self.init_code = ("\n" * len(self.lines) + init.split("\n", 1)[-1]
                          if mark and "\n" in init else "")
        self.init_line = len(self.lines) if mark else 0
        self.names = self._declared()
        self.known = self.names | TURTLE_MODULE_NAMES
        self.rules: list[RuleSpec] = []
        #: conditions of the parameters of the rule being read (``P(v, s == Any)``), and
        #: the code that guards each rule function with them (after the file's lines)
        self._conditions: list[str] = []
        self._guards: list[tuple[int, str]] = []
        self._filter_line = 0               # the line of the model's ignore: / consider:
        self.ignore: set[str] = set()
        self.consider: set[str] = set()
        self.has_axiom = False

    # ---------------------------------------------------------------- errors
    def unsupported(self, construct: str, line: int, hint: str = ""):
        return UnsupportedConstructError(construct, self.path, line, hint)

    def syntax(self, message: str, line: int):
        return LpySyntaxError(message, self.path, line)

    # ---------------------------------------------------------------- module names
    def _declared(self) -> set[str]:
        names: set[str] = set()
        self.scales: set[str] = set()
        for k, raw in enumerate(self.lines, 1):
            if re.match(r"^module\s", raw):
                names.update(self._module_decl(raw, k))
                if len(self.scales) > 1:
                    raise self.unsupported("modules of several scales (a multiscale "
                                           "L-system)", k)
        return names

    def _module_decl(self, raw: str, lineno: int) -> set[str]:
        """``module A, B(x, y): scale = 1, C`` -> {'A', 'B', 'C'}."""
        text = _strip_comment(raw)[len("module"):].strip()
        out = set()
        for _, part in _split_top(text, (",",)):
            part = part.strip()
            if not part:
                continue
            name = re.match(r"^([^\s(:]+)", part)
            rest = part[name.end():].strip() if name else part
            if rest.startswith("("):
                depth = 0
                for i, c in enumerate(rest):
                    depth += (c == "(") - (c == ")")
                    if depth == 0:
                        rest = rest[i + 1:].strip()
                        break
            if rest.startswith(":"):
                opt = rest[1:].strip().replace(" ", "")
                # base=A (module inheritance) matters only with L-Py's option 'Module
                # inheritance' enabled, which the reader refuses
                if opt and not re.match(r"^(scale=\d+|base=[A-Za-z_]\w*)$", opt):
                    raise self.unsupported(f"the module option {opt!r}", lineno)
                if opt:
                    self.scales.add(opt)
            elif rest and not rest.startswith("="):
                raise self.syntax(f"cannot read the module declaration {part!r}", lineno)
            if rest.startswith("="):
                raise self.unsupported("a module alias ('module A = B')", lineno)
            if not name:
                raise self.syntax(f"cannot read the module declaration {part!r}", lineno)
            out.add(name.group(1))
        return out

    # ---------------------------------------------------------------- L-strings
    def modules(self, text: str, lineno: int, *, fragment: bool = True):
        try:
            return parse_lpy(text, self.names, fragment=fragment)
        except LSystemError as exc:
            raise self.syntax(str(exc), lineno) from None

    def successor(self, text: str, lineno: int, *, balanced: bool = False) -> str:
        """Python expression of the list of ``(name, (args...))`` of successor ``text``
        (``balanced``: its brackets must balance, as in an axiom or a one-line rule)."""
        text = text.strip()
        if text in ("", "*"):
            return "[]"
        if _GET_MODULE.search(_without_arguments(text)):
            raise self.unsupported("L-Py's GetModule '$' in a successor or an axiom", lineno,
                                   _GET_MODULE_HINT)
        items = []
        for m in self.modules(text, lineno, fragment=not balanced):
            args = [str(a) if isinstance(a, RawArg) else repr(a) for a in m.args]
            if any(a.lstrip().startswith("*") for a in args):
                items.append(f"({m.name!r}, ({', '.join(args)},))")
            else:
                items.append(f"({m.name!r}, ({''.join(a + ', ' for a in args)}))")
        return "[" + ", ".join(items) + "]"

    def pattern(self, text: str, lineno: int, what: str) -> list[PatternModule]:
        out = []
        try:
            found = parse_lpy(text, self.names | set(PATTERN_ONLY), fragment=True)
        except LSystemError as exc:
            raise self.syntax(str(exc), lineno) from None
        for m in found:
            if m.name in PATTERN_ONLY and m.name not in self.names:
                raise self.unsupported(f"{PATTERN_ONLY[m.name]} ('{m}') in a {what}", lineno)
        for m in self.modules(text, lineno):
            args = []
            for a in m.args:
                if isinstance(a, RawArg):
                    s = str(a).strip()
                    if _IDENT.match(s):
                        args.append(("var", s))
                    elif s.startswith("**"):
                        raise self.unsupported(f"keyword parameters {s!r} in a {what}", lineno)
                    elif s.startswith("*") and _IDENT.match(s[1:].strip()):
                        args.append(("star", s[1:].strip()))
                    elif _CONDITION.match(s) and what == "predecessor":
                        # P(v, s == Any): binds s; the rule applies only where the test holds
                        name = _CONDITION.match(s).group(1)
                        args.append(("var", name))
                        self._conditions.append(f"({s})")
                    else:
                        raise self.unsupported(f"the condition {s!r} in a {what}", lineno,
                                               "test it in a multi-line rule's body instead")
                else:
                    args.append(("const", a))
            if m.name == "*":
                raise self.unsupported(f"the module '*' (any module) in a {what}", lineno)
            if not (m.name[0].isalpha() or m.name[0] == "_" or m.name in self.known):
                raise self.syntax(f"{m.name!r} is not a module name (in a {what})", lineno)
            out.append(PatternModule(m.name, tuple(args)))
        return out

    # ---------------------------------------------------------------- produce statements
    def python_line(self, line: str, lineno: int) -> str:
        """A line of Python with its ``produce`` / ``nproduce`` statement translated."""
        code = _strip_comment(line)
        if re.match(r"^\s*makestring\b", code):
            raise self.unsupported("L-Py's 'makestring' statement", lineno)
        call = _CONTEXT_CALL.search(code)
        if call and not _in_string(code[:call.start()]):
            # L-Py reads its argument as modules (InLeftContext(A(x), args)): refused here,
            # before Python reads A(x) as a call
            raise self.unsupported(f"L-Py's function {call.group(1)}()", lineno)
        m = None
        for cand in _PRODUCE.finditer(code):
            before = code[:cand.start()]
            if not before.strip() or before.rstrip().endswith(":"):
                if _in_string(before):
                    continue
                m = cand
                break
        if m is None:
            return line
        succ = code[m.end():]
        if m.group(1) == "nproduce" and succ.lstrip().startswith("("):
            return line                         # nproduce(lstring), the function
        if m.group(1) == "produce" and succ.strip().startswith("*") and succ.strip() != "*":
            raise self.unsupported("'produce' followed by something after '*'", lineno)
        expr = self.successor(succ, lineno)
        call = ("return __lpy_produce__(" if m.group(1) == "produce"
                else "__lpy_nproduce__(") + expr + ")"
        return code[:m.start()] + call

    # ---------------------------------------------------------------- the file
    def run(self) -> LpyProgram:
        out: list[str] = []
        section, group = None, 0
        in_body: RuleSpec | bool | None = None
        depth_seen: dict[str, int] = {}
        quote: str | None = None
        for lineno, raw in enumerate(self.lines, 1):
            code = _strip_comment(raw).rstrip()
            stripped = code.strip()
            low = stripped.lower()
            indented = bool(code) and code[0].isspace()
            # the lines of a triple-quoted string in the model's code are text, not L-Py
            if quote is not None:
                out.append(raw)
                if raw.count(quote) % 2 == 1:
                    quote = None
                continue
            if section is None and in_body is None:
                opened = _open_triple_quote(raw)
                if opened:
                    out.append(raw)
                    quote = opened
                    continue
            # a multi-line rule's body: indented lines (and blank lines) after its header
            if in_body is not None:
                if not stripped or indented:
                    out.append(self.python_line(raw, lineno) if stripped else "")
                    continue
                in_body = None
            if not stripped:
                out.append(raw if section is None else "")
                continue
            if indented:
                if section is not None:
                    raise self.syntax("an indented line outside a rule's body", lineno)
                out.append(self.python_line(raw, lineno))
                continue
            m = _SPACED_KEYWORD.match(stripped)
            if m:                               # L-Py reads 'derivation length : 5' too
                stripped = m.group(1) + ":" + stripped[m.end():]
                low = stripped.lower()
            directive = self.directive(stripped, low, lineno, section)
            if directive is not None:
                kind, value = directive
                if kind == "section":
                    section = value
                elif kind == "end":
                    section, group = None, 0
                elif kind == "group":
                    group = value
                elif kind == "depth":
                    if section not in ("decomposition", "interpretation"):
                        raise self.syntax("'maximum depth:' belongs to a decomposition: or "
                                          "interpretation: section", lineno)
                    if section in depth_seen:
                        raise self.syntax(f"a second 'maximum depth:' for the {section} rules "
                                          f"(the first is on line {depth_seen[section]})",
                                          lineno)
                    depth_seen[section] = lineno
                    out.append(f"__lpy_depth_{section}__ = lambda: ({value})")
                    continue
                elif kind == "code":
                    out.append(value)
                    continue
                elif kind == "axiom block":
                    if self._body_follows(lineno):
                        out.append("def __lpy_axiom__():")
                        in_body = True          # its Python body: produce gives the axiom
                    else:
                        out.append("__lpy_axiom__ = lambda: []")
                    continue
                out.append("")
                continue
            if section is None:
                out.append(self.python_line(raw, lineno))
                continue
            rule, line_code = self.rule(stripped, lineno, section, group)
            out.append(line_code)
            self.rules.append(rule)
            if stripped.endswith(":") and "-->" not in stripped:
                in_body = rule
        guards = ""
        if self._guards:                        # each on its rule's line (errors name it)
            lines = [_GUARD_CODE] + [""] * max(n for n, _ in self._guards)
            for n, code in self._guards:       # a rule comes after 'production:' (n >= 2)
                lines[n - 1] = code
            guards = "\n".join(lines)
        return LpyProgram(self.path, "\n".join(out), self.init_code, self.init_line,
                          self.names, self.rules, self.has_axiom, self.ignore, self.consider,
                          guards)

    def _body_follows(self, lineno: int) -> bool:
        """Whether the next non-blank line after ``lineno`` (1-based) is indented."""
        for raw in self.lines[lineno:]:
            code = _strip_comment(raw).rstrip()
            if code.strip():
                return code[0].isspace()
        return False

    def directive(self, stripped: str, low: str, lineno: int, section):
        """(kind, value) of an L-system line at column 0, or None for code / a rule."""
        if low in SECTIONS or low + ":" in SECTIONS:     # L-Py reads 'production' too
            return "section", SECTIONS.get(low) or SECTIONS[low + ":"]
        first = low.split(None, 1)[0] if low.split() else ""
        if first in ("undeclare", "lpyimport", "%pastefile", "%pastemodule"):
            raise self.unsupported(f"L-Py's directive {first!r}", lineno)
        if low == "endlsystem":
            return "end", None
        if low.startswith("module ") or low.startswith("module\t"):
            return "module", None
        if low.startswith("axiom:"):
            self.has_axiom = True
            if not stripped[len("axiom:"):].strip():
                return "axiom block", None
            expr = self.successor(stripped[len("axiom:"):], lineno, balanced=True)
            return "code", f"__lpy_axiom__ = lambda: __lpy_check__({expr})"
        if low.startswith("derivation length:"):
            value = stripped.split(":", 1)[1].strip()
            if not value:
                raise self.syntax("'derivation length:' without a value", lineno)
            return "code", f"__lpy_derivation_length__ = lambda: ({value})"
        if low.startswith("maximum depth:"):
            value = stripped.split(":", 1)[1].strip()
            if not value:
                raise self.syntax("'maximum depth:' without a value", lineno)
            return "depth", value
        if low.startswith(("ignore:", "consider:")):
            kind, _, value = stripped.partition(":")
            if self.rules or self._filter_line:
                # L-Py applies such a directive to the rules after it (test_consider_per_rule)
                raise self.unsupported(f"a second 'ignore:' / 'consider:', or one after rules "
                                       f"(the first is on line {self._filter_line})"
                                       if self._filter_line else
                                       "an 'ignore:' / 'consider:' after rules", lineno,
                                       "L-Py applies each to the rules that follow it")
            self._filter_line = lineno
            names = {m.name for m in self.modules(value, lineno)}
            (self.ignore if kind.lower() == "ignore" else self.consider).update(names)
            if self.ignore and self.consider:
                raise self.unsupported("'ignore:' and 'consider:' in one model", lineno)
            return "ignore", None
        m = _GROUP.match(stripped)
        if m:
            try:
                return "group", int(m.group(1))
            except ValueError:
                raise self.syntax(f"'group' takes a whole number, got {m.group(1)!r}",
                                  lineno) from None
        if low == "endgroup":
            return "group", 0
        if section is not None and low.startswith(("stochastic", "production stochastic")):
            raise self.unsupported(f"{stripped!r}", lineno)
        return None

    def rule(self, stripped: str, lineno: int, section: str, group: int, inline: str = ""):
        if "-static->" in stripped or re.search(r":\s*@static\b", stripped):
            raise self.unsupported("a static rule ('-static->', ': @static')", lineno)
        if "-->" in stripped:
            head, _, succ = stripped.partition("-->")
            one_line = True
        elif stripped.endswith(":"):
            head, succ, one_line = stripped[:-1], "", False
        elif len(_split_top(stripped, (":",))) == 2 and _split_top(stripped, (":",))[1][1].strip():
            # 'I : produce ;(1)F(2)': the body on the header's line (one simple statement)
            head, body = (p for _, p in _split_top(stripped, (":",)))
            if _COMPOUND.match(body.strip()):
                raise self.unsupported("a compound statement on a rule's header line", lineno,
                                       "put the rule's body on the lines below its header")
            return self.rule(head.strip() + ":", lineno, section, group, inline=body.strip())
        else:
            raise self.syntax(f"expected a rule 'predecessor --> successor' or "
                              f"'predecessor :' followed by its body, got {stripped!r}", lineno)
        head = head.strip()
        if not head:
            raise self.syntax("a rule without a predecessor", lineno)
        if len(_split_top(head, (":",))) > 1:
            raise self.unsupported("a condition in the rule's header ('pred : condition')",
                                   lineno, "test it in a multi-line rule's body")
        if _GET_MODULE.search(_without_arguments(head)):
            raise self.unsupported("L-Py's module capture '$A(a)' (GetModule '$') in a rule's "
                                   "pattern", lineno)
        parts = _split_top(head, ("<<", ">>", "<", ">"))
        if len(_split_top(head, ("<<", ">>", "<", ">"), brackets=False)) != len(parts):
            # a context sign after an open '[' ('F [ < A', '[ I(x) [ < I(y)')
            raise self.unsupported("a bracket in a left context", lineno)
        seps = [s for s, _ in parts[1:]]
        order = ["<<", "<", ">", ">>"]
        if len(set(seps)) != len(seps) or seps != sorted(seps, key=order.index):
            raise self.syntax(f"cannot read the contexts of the predecessor {head!r}", lineno)
        if "<<" in seps and ">>" in seps:
            raise self.unsupported("a rule with both new contexts '<<' and '>>'", lineno)
        new_left = left = right = new_right = []
        self._conditions = []
        texts = [p for _, p in parts]
        idx = 0
        if "<<" in seps:
            new_left = self.pattern(texts[idx], lineno, "context")
            idx += 1
        if "<" in seps:
            left = self.pattern(texts[idx], lineno, "context")
            idx += 1
        pred_text = texts[idx]
        predecessor = self.pattern(pred_text, lineno, "predecessor")
        if ">" in seps:
            idx += 1
            right = self.pattern(texts[idx], lineno, "context")
        if ">>" in seps:
            idx += 1
            new_right = self.pattern(texts[idx], lineno, "context")
        if not predecessor:
            raise self.syntax(f"the rule {head!r} has no predecessor module", lineno)
        for ctx in (left, new_left):
            if any(p.name in "[]" for p in ctx):
                raise self.unsupported("a bracket in a left context", lineno)
        if section == "interpretation" and (new_left or new_right):
            raise self.unsupported(f"a new context ('<<', '>>') in a {section} rule", lineno,
                                   "L-Py rewrites each module on its own there")
        if any(p.name in "[]" for p in predecessor):
            raise self.unsupported("a bracket in a rule's predecessor", lineno)
        for p in new_left + left + predecessor + right + new_right:
            if p.name in QUERY_MODULES and p.name not in FILLED_QUERIES:
                raise self.unsupported(f"the query module {p.name!r} in a rule", lineno,
                                       "leafsurf fills ?P, ?H, ?U, ?L and ?R (GetPos...) "
                                       "from its turtle, not the frame or the iterator")
            if p.name in QUERY_MODULES and section == "interpretation":
                raise self.unsupported(f"the query module {p.name!r} in an interpretation "
                                       "rule", lineno)
        params: list[str] = []
        for p in new_left + left + predecessor + right + new_right:
            for kind, v in p.args:
                if kind in ("var", "star"):
                    if v in params:
                        raise self.unsupported(f"the parameter name {v!r} twice in one rule",
                                               lineno)
                    params.append(v)
        fn = f"__lpy_rule_{len(self.rules)}__"
        if self._conditions:
            self._guards.append((lineno, f"{fn} = __lpy_guard__({fn}, lambda "
                                         f"{', '.join(params)}: "
                                         f"{' and '.join(self._conditions)})"))
        spec = RuleSpec(section, group, lineno, head, fn, predecessor, left, right, new_left,
                        new_right, tuple(params))
        sig = ", ".join(params)
        if one_line:
            expr = self.successor(succ, lineno, balanced=True)
            code = f"def {fn}({sig}): return __lpy_produce__({expr})"
        elif inline:
            code = f"def {fn}({sig}): " + self.python_line(inline, lineno)
        else:
            code = f"def {fn}({sig}):"
        return spec, code


def _without_arguments(text: str) -> str:
    """``text`` with what is inside parentheses and quotes removed (module names remain)."""
    out, depth, quote = [], 0, None
    for c in text:
        if quote:
            quote = None if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c == "(":
            depth += 1
        elif c == ")" and depth:
            depth -= 1
        elif depth == 0:
            out.append(c)
    return "".join(out)


def _open_triple_quote(line: str) -> str | None:
    """The triple quote a line of code opens and leaves open (``x = \"\"\"`` ...), or None."""
    code = line.split("#", 1)[0] if '"""' not in line and "'''" not in line else line
    for q in ('"""', "'''"):
        if code.count(q) % 2 == 1:
            return q
    return None


def _in_string(before: str) -> bool:
    return before.count("'") % 2 == 1 or before.count('"') % 2 == 1


def translate(text: str, path: str) -> LpyProgram:
    """Translate the text of ``.lpy`` file ``path`` (see the module docstring).

    Raises
    ------
    LpySyntaxError, UnsupportedConstructError
        With the file and line.
    """
    return _Translator(text, path).run()

"""The rule engine of L-Py models: matching with contexts, rule groups, decomposition depth.

It knows nothing of the ``.lpy`` text (that is :mod:`leafsurf.lsystem.lpysource`): it gets
:class:`Rule` objects (a :class:`~leafsurf.lsystem.lpysource.RuleSpec` and the Python function
making its successor) and rewrites lists of :class:`~leafsurf.lsystem.Module`.

Semantics (L-Py's): a production step rewrites the string left to right; at each module the
active rules are tried in order (those of the group chosen with ``useGroup``, then those of
group 0) and the first whose predecessor, contexts and function accept replaces the modules it
matched (a function returning ``None``, a rule without ``produce``, does not apply). A left
context looks back over ignored modules (``ignore:``; or those not in ``consider:``), over
whole branches ``[...]`` and out of the current branch; a right context looks forward over
ignored modules and whole branches, and stops at the end of the current branch. ``<<`` (new
left context) looks back in the string being produced. After ``backward()`` a step runs right
to left and ``>>`` (new right context) looks at the string produced on the right. After each
step the decomposition rules make passes over the string like a production step, at most
``maximum depth`` of them, until one applies no rule. A cut ``%`` drops itself and the rest of
its branch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

from .._limits import check_limit
from .errors import LSystemSizeError
from .lpysource import PatternModule, RuleSpec, canonical
from .lstring import LSystemError, Module

__all__ = ["Rule", "RuleEngine", "to_modules"]



@dataclass
class Rule:
    """A rule and the function giving its successor (a list of ``(name, args)``, or None)."""

    spec: RuleSpec
    function: Callable[..., Any]


def to_modules(value: Any, where: str) -> list[Module]:
    """Modules of what a rule or a hook returned: ``(name, args)`` pairs, Modules, or an
    L-string object (anything iterable of those), under L-Py's canonical names
    (:func:`~leafsurf.lsystem.lpysource.canonical`)."""
    out = []
    for item in value:
        if isinstance(item, Module):
            out.append(canonical(item))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            out.append(canonical(Module(item[0], tuple(item[1]))))
        else:
            raise LSystemError(f"{where}: cannot use {item!r} as a module")
    return out


def _bind(module: Module, pattern: PatternModule) -> list | None:
    """The values ``pattern`` binds in ``module``, or None if it does not match."""
    if module.name != pattern.name:
        return None
    args = module.args
    pargs = pattern.args
    if pattern.star:
        fixed = len(pargs) - 1
        if len(args) < fixed:
            return None
    elif len(args) != len(pargs):
        return None
    out = []
    for k, (kind, value) in enumerate(pargs):
        if kind == "var":
            out.append(args[k])
        elif kind == "const":
            if args[k] != value:
                return None
        else:                                   # *args: the rest, a list as in L-Py
            out.append(list(args[k:]))
            break
    return out


def _bracket_table(modules: Sequence[Module]) -> list[int]:
    """For each ``[`` the index of its ``]`` and for each ``]`` that of its ``[`` (-1 else)."""
    table = [-1] * len(modules)
    stack = []
    for k, m in enumerate(modules):
        if m.name == "[":
            stack.append(k)
        elif m.name == "]" and stack:
            o = stack.pop()
            table[o], table[k] = k, o
    return table


class RuleEngine:
    """Rewrites strings with a model's rules.

    Parameters
    ----------
    rules : sequence of Rule
        In the order of the file.
    ignore, consider : set of str
        Module names a context skips (``ignore:``), or the only ones it sees (``consider:``).
    max_depth : dict
        ``maximum depth`` of the 'decomposition' and 'interpretation' rules (default 1).
    max_modules : int
        Limit on the length of a derived string, checked as it grows.
    limit_text : str
        What the limit is and how to raise it (for the message).
    before_call : callable
        Called before each rule function (L-Py clears its ``nproduce`` buffer there).
    leftover : callable
        Called when a rule function returns None: the modules it ``nproduce``-d, which L-Py
        then takes as the successor (a body of only ``nproduce`` statements, as L-Py's
        ``share/examples/ex_lsystem5.lpy`` writes its successor), or None (nothing produced:
        the rule did not apply).
    query_filler : callable, optional
        ``query_filler(s, group)``: the string ``s`` with its query modules (``?P``...) set
        from the turtle; called before a pass whose active rules have a query module in
        their pattern, as L-Py interprets the string then.
    """

    def __init__(self, rules: Sequence[Rule], *, ignore=(), consider=(), max_depth=None,
                 max_modules: int = 1_000_000, limit_text: str = "",
                 before_call: Callable[[], None] = lambda: None,
                 leftover: Callable[[], list | None] = lambda: None,
                 query_filler: Callable[[list, int], list] | None = None):
        self.ignore = frozenset(ignore)
        self.consider = frozenset(consider)
        self.max_depth = {"decomposition": 1, "interpretation": 1, **(max_depth or {})}
        for section, depth in self.max_depth.items():
            if int(depth) < 1:
                raise LSystemError(f"maximum depth of the {section} rules: expected a whole "
                                   f"number >= 1, got {depth}")
            check_limit("max_depth", int(depth),
                        what=f"maximum depth of the {section} rules {int(depth):,}")
        self.max_modules = int(max_modules)
        self.limit_text = limit_text
        self.before_call = before_call
        self.leftover = leftover
        self.tables: dict[str, dict[int, dict[str, list[Rule]]]] = {}
        self.backward_tables: dict[str, dict[int, dict[str, list[Rule]]]] = {}
        for rule in rules:
            spec = rule.spec
            if spec.applies(True):
                self.tables.setdefault(spec.section, {}).setdefault(spec.group, {}).setdefault(
                    spec.predecessor[0].name, []).append(rule)
            if spec.applies(False):
                self.backward_tables.setdefault(spec.section, {}).setdefault(
                    spec.group, {}).setdefault(spec.predecessor[-1].name, []).append(rule)
        self.contextual = any(r.spec.contextual for r in rules)
        self.query_filler = query_filler
        self._query_rules = any(r.spec.has_query for r in rules)

    # ----------------------------------------------------------------- rule lookup
    def _candidates(self, section: str, group: int, name: str, forward: bool = True
                    ) -> list[Rule]:
        groups = (self.tables if forward else self.backward_tables).get(section)
        if not groups:
            return []
        first = groups.get(group, {}).get(name, [])
        if group == 0:
            return first
        return first + groups.get(0, {}).get(name, [])

    def active(self, section: str, group: int, forward: bool = True) -> bool:
        """Whether ``group`` (with group 0) has rules of ``section`` (L-Py skips an empty
        production pass: it then does not end the derivation)."""
        groups = (self.tables if forward else self.backward_tables).get(section, {})
        return bool(groups.get(group) or groups.get(0))

    def has_query(self, section: str, group: int, forward: bool = True) -> bool:
        """Whether the rules of ``section`` active for ``group`` (with group 0) in that
        direction have a query module (L-Py's ``__getRules(..., &hasQuery)``)."""
        if not self._query_rules:
            return False
        groups = (self.tables if forward else self.backward_tables).get(section, {})
        used = [groups.get(group, {})] + ([groups.get(0, {})] if group != 0 else [])
        return any(r.spec.has_query for table in used for rules in table.values()
                   for r in rules)

    def _queried(self, s, section: str, group: int, forward: bool):
        if self.query_filler is not None and self.has_query(section, group, forward):
            return self.query_filler(s, group)
        return s

    def _skip(self, name: str) -> bool:
        return name not in self.consider if self.consider else name in self.ignore

    # ----------------------------------------------------------------- contexts
    def _left(self, s, i: int, pattern, table) -> list | None:
        """Bind a left context ending before ``s[i]``; ``table`` the bracket table of ``s``
        (None: found on the fly, for the string being produced)."""
        j, out = i - 1, []
        for p in reversed(pattern):
            while j >= 0:
                name = s[j].name
                if name == "]":
                    j = (table[j] if table is not None else _open_of(s, j)) - 1
                elif name == "[" or self._skip(name):
                    j -= 1
                else:
                    break
            if j < 0:
                return None
            b = _bind(s[j], p)
            if b is None:
                return None
            out = b + out
            j -= 1
        return out

    def _right(self, s, j: int, pattern, table) -> list | None:
        n, out = len(s), []
        for p in pattern:
            if p.name == "[":
                while j < n and self._skip(s[j].name):
                    j += 1
                if j >= n or s[j].name != "[":
                    return None
                j += 1
                continue
            if p.name == "]":
                depth = 0
                while j < n:
                    name = s[j].name
                    if name == "[":
                        depth += 1
                    elif name == "]":
                        if depth == 0:
                            break
                        depth -= 1
                    j += 1
                if j >= n:
                    return None
                j += 1
                continue
            while j < n:
                name = s[j].name
                if name == "[":
                    j = (table[j] if table is not None else _close_of(s, j)) + 1
                elif self._skip(name):
                    j += 1
                else:
                    break
            if j >= n or s[j].name == "]":
                return None
            b = _bind(s[j], p)
            if b is None:
                return None
            out.extend(b)
            j += 1
        return out

    # ----------------------------------------------------------------- one rule
    def _try(self, rule: Rule, s, i: int, out, table, forward: bool = True) -> list | None:
        """Apply ``rule`` with its predecessor starting at ``s[i]``: its successor's modules,
        or None. ``out`` is the string being produced (forward: what is left of ``s[i]``;
        backward: what is right of it, as a view in string order)."""
        spec = rule.spec
        k = len(spec.predecessor)
        if i < 0 or i + k > len(s):
            return None
        values: list = []
        if spec.new_left:
            b = self._left(out, len(out), spec.new_left, None)
            if b is None:
                return None
            values += b
        if spec.left:
            b = self._left(s, i, spec.left, table)
            if b is None:
                return None
            values += b
        for off, p in enumerate(spec.predecessor):
            b = _bind(s[i + off], p)
            if b is None:
                return None
            values += b
        if spec.right:
            b = self._right(s, i + k, spec.right, table)
            if b is None:
                return None
            values += b
        if spec.new_right:
            b = self._right(out, 0, spec.new_right, None)
            if b is None:
                return None
            values += b
        self.before_call()
        result = rule.function(*values)
        if result is None:
            result = self.leftover()
        if result is None:
            return None
        return to_modules(result, f"the rule on line {spec.line}")

    def _check_size(self, n: int, step: str) -> None:
        if n > self.max_modules:
            raise LSystemSizeError(f"{step}: the L-string grew past {self.max_modules:,} "
                                   f"modules ({self.limit_text})")

    # ----------------------------------------------------------------- passes
    def produce(self, s: list[Module], group: int, step: str, forward: bool = True
                ) -> tuple[list[Module], bool]:
        """One production step: the new string and whether any rule applied."""
        return self.step(s, "production", group, step, forward)

    def step(self, s: list[Module], section: str, group: int, step: str,
             forward: bool = True) -> tuple[list[Module], bool]:
        """One pass of the ``section`` rules of ``group`` (and group 0) over ``s``, left to
        right: the new string and whether any rule applied. A cut ``%`` drops itself and the
        rest of its branch (up to its ``]``, or to the end of the string), as L-Py does."""
        if not forward:
            return self._step_backward(s, section, group, step)
        if section not in self.tables:
            return s, False
        s = self._queried(s, section, group, True)
        table = _bracket_table(s) if self.contextual else None
        out: list[Module] = []
        matched = False
        i, n = 0, len(s)
        while i < n:
            m = s[i]
            if m.name == "%":
                i = _end_of_branch(s, i)
                continue
            for rule in self._candidates(section, group, m.name):
                res = self._try(rule, s, i, out, table)
                if res is not None:
                    out.extend(res)
                    i += len(rule.spec.predecessor)
                    matched = True
                    break
            else:
                out.append(m)
                i += 1
            if len(out) > self.max_modules:
                self._check_size(len(out), step)
        return out, matched

    def _step_backward(self, s, section, group, step) -> tuple[list[Module], bool]:
        """A pass right to left (after L-Py's ``backward()``): a predecessor is matched
        ending at each module, and ``>>`` looks at the string already produced on the
        right."""
        if section not in self.backward_tables:
            return s, False
        s = self._queried(s, section, group, False)
        table = _bracket_table(s) if self.contextual else None
        rev: list[Module] = []                  # the new string, last module first
        view = _Reversed(rev)
        matched = False
        i = len(s) - 1
        while i >= 0:
            m = s[i]
            for rule in self._candidates(section, group, m.name, False):
                k = len(rule.spec.predecessor)
                res = self._try(rule, s, i - k + 1, view, table, False)
                if res is not None:
                    rev.extend(reversed(res))
                    i -= k
                    matched = True
                    break
            else:
                rev.append(m)
                i -= 1
            if len(rev) > self.max_modules:
                self._check_size(len(rev), step)
        rev.reverse()
        return rev, matched

    def homomorphism(self, s: list[Module], group: int, keep=frozenset()) -> list[Module]:
        """The interpretation (homomorphism) rules applied to ``s`` as L-Py does before
        drawing: each module rewritten recursively, at most ``maximum depth`` rules deep;
        what a rule produces keeps the index of the module it replaces. Modules named in
        ``keep`` (the leaves leafsurf draws itself) are left as they are."""
        out: list[Module] = []
        if self.active("interpretation", group):
            self._homomorphism(s, group, self.max_depth["interpretation"], frozenset(keep),
                               out, None)
            return out
        return list(s)

    def _homomorphism(self, s, group, depth, keep, out, index) -> None:
        """Rewrite ``s`` into ``out``, each successor rewritten again ``depth - 1`` levels
        deep; with a stack of the strings being rewritten (not Python recursion, so a deep
        ``maximum depth`` needs no deep call stack)."""
        table = _bracket_table(s) if self.contextual else None
        stack: list[tuple] = []            # (string, position, depth, index, table) to resume
        i = 0
        while True:
            if i >= len(s):
                if not stack:
                    return
                s, i, depth, index, table = stack.pop()
                continue
            m = s[i]
            if m.name == "%":
                i = _end_of_branch(s, i)
                continue
            res = None
            if m.name not in keep:
                for rule in self._candidates("interpretation", group, m.name):
                    res = self._try(rule, s, i, [], table)
                    if res is not None:
                        k = len(rule.spec.predecessor)
                        break
            at = m.index if index is None else index
            if res is None:
                out.append(m if index is None else m.with_index(at))
                i += 1
                continue
            i += k
            if depth > 1:
                stack.append((s, i, depth, index, table))
                s, i, depth, index = res, 0, depth - 1, at
                table = _bracket_table(s) if self.contextual else None
                continue
            out.extend(x.with_index(at) for x in res)
            if len(out) > self.max_modules:
                self._check_size(len(out), "interpretation rules")

    def decompose(self, s: list[Module], group: int, step: str, forward: bool = True
                  ) -> tuple[list[Module], bool]:
        """The decomposition passes after a production step: at most ``maximum depth``
        passes, until one applies no rule. Returns the string and whether any rule applied."""
        any_match = False
        for _ in range(self.max_depth["decomposition"]):
            s, matched = self.step(s, "decomposition", group, step, forward)
            if not matched:
                break
            any_match = True
        return s, any_match


def _end_of_branch(s, i: int) -> int:
    """Index of the ``]`` closing the branch that holds ``s[i]`` (``len(s)`` if none)."""
    depth = 0
    for k in range(i + 1, len(s)):
        name = s[k].name
        if name == "[":
            depth += 1
        elif name == "]":
            if depth == 0:
                return k
            depth -= 1
    return len(s)


class _Reversed:
    """A list built backwards, seen in string order (``view[0]`` is its last item)."""

    def __init__(self, items: list):
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, j: int):
        return self.items[len(self.items) - 1 - j]


def _close_of(s, j: int) -> int:
    """Index of the ``]`` matching the ``[`` at ``s[j]`` (``len(s) - 1`` if unmatched)."""
    depth = 0
    for k in range(j, len(s)):
        name = s[k].name
        if name == "[":
            depth += 1
        elif name == "]":
            depth -= 1
            if depth == 0:
                return k
    return len(s) - 1


def _open_of(s, j: int) -> int:
    """Index of the ``[`` matching the ``]`` at ``s[j]`` (0 if unmatched)."""
    depth = 0
    for k in range(j, -1, -1):
        name = s[k].name
        if name == "]":
            depth += 1
        elif name == "[":
            depth -= 1
            if depth == 0:
                return k
    return 0

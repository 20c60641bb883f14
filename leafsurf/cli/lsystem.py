"""``leafsurf lsystem derive``: the L-string of a model, printed as L-Py prints it."""

from __future__ import annotations

import contextlib
import json
import os
from typing import Iterator

from .._errors import LeafsurfError


@contextlib.contextmanager
def _module_limit(args) -> Iterator[None]:
    """While the command runs, ``--max-modules`` is the module limit of every derivation of
    this process (.py models too), and the messages name the option."""
    from ..lsystem.errors import set_module_limit

    if args.max_modules is not None and args.max_modules < 1:
        raise LeafsurfError(f"--max-modules: expected a positive number of modules, got "
                            f"{args.max_modules}")
    set_module_limit(args.max_modules, "--max-modules")
    try:
        yield
    finally:
        set_module_limit(None)


def _parameters(values) -> dict:
    """``-D NAME=VALUE`` options: Python literals, else strings."""
    import ast

    out = {}
    for item in values or ():
        name, sep, value = item.partition("=")
        if not sep or not name.isidentifier():
            raise LeafsurfError(f"-D: expected NAME=VALUE (an extern parameter of the model), "
                                f"got {item!r}")
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name] = value
    return out


def derive_model(path: str, age: int | None, parameters: dict):
    """(modules, steps, age) of the model at ``path``: an ``.lpy`` read by leafsurf
    (``--age`` is its ``AGE`` extern when it declares one, else the number of steps; age
    None: the model's own), or a ``.py`` plant model's ``lsystem(age)`` (age None: the
    default of its ``age`` argument, else 10). ``age`` in the result is the age used."""
    from ..lsystem.errors import LSystemSizeError, say_age

    if age is not None and age < 0:
        raise LeafsurfError(f"--age: must be >= 0, got {age}")
    try:
        return _derive(path, age, parameters)
    except LSystemSizeError as exc:
        if age is not None:
            say_age(exc, age)
        raise


def _derive(path: str, age: int | None, parameters: dict):
    """:func:`derive_model` after its checks."""
    if path.endswith(".lpy"):
        return _derive_lpy(path, age, parameters)
    if path.endswith(".py"):
        from ..canopy.plants import load_model

        if parameters:
            raise LeafsurfError(f"-D {next(iter(parameters))}=...: -D sets extern(...) "
                                "parameters of .lpy models; a .py model has none")
        if not os.path.exists(path):
            raise LeafsurfError(f"{path}: no such model")
        model = load_model(path)
        used = model.age(age)
        return list(model.lsystem(used).derive()), used, used
    if not os.path.exists(path):
        raise LeafsurfError(f"{path}: no such model")
    raise LeafsurfError(f"{path}: a model is an .lpy or .py file")


def _derive_lpy(path: str, age: int | None, parameters: dict):
    """:func:`derive_model` of an ``.lpy`` model; ``-D`` names must be its externs, and
    ``--age`` with ``-D AGE=...`` is refused."""
    from ..lsystem.lpyfile import read_lpy

    if age is not None and "AGE" in parameters:
        raise LeafsurfError(f"--age {age} and -D AGE={parameters['AGE']!r}: give the age "
                            "once")
    params = dict(parameters)
    if age is not None:
        params["AGE"] = age
    lsys = read_lpy(path, params)
    unknown = sorted(set(parameters) - lsys.externs)
    if unknown:
        known = ", ".join(sorted(lsys.externs)) or "none"
        raise LeafsurfError(f"-D {unknown[0]}: {path} has no extern parameter "
                            f"{unknown[0]!r} (its extern(...) parameters: {known})")
    has_age = "AGE" in lsys.externs
    steps = None if age is None or has_age else age
    modules = lsys.derive(steps)
    steps = lsys.derivation_length if steps is None else steps
    if has_age:
        used = params.get("AGE", lsys._last.runtime.namespace.get("AGE"))
    else:
        used = steps
    return modules, steps, used


def _cmd_derive(args) -> int:
    from ..lsystem import format_lstring

    import sys

    import warnings

    from ..lsystem.turtle import TurtleWarning
    from ._common import show_warnings

    with _module_limit(args), contextlib.redirect_stdout(sys.stderr), \
            warnings.catch_warnings(record=True) as caught:
        # what the model prints goes to stderr: not the string
        warnings.simplefilter("always", TurtleWarning)
        modules, steps, age = derive_model(args.model, args.age, _parameters(args.define))
    show_warnings(caught)                    # the turtle's (query modules): one line each
    text = format_lstring(modules)
    if args.json:
        print(json.dumps({"model": args.model, "age": age, "steps": steps,
                          "modules": len(modules),
                          "leaves": sum(m.name == "Leaf" for m in modules),
                          "lstring": text}))
    else:
        print(text)
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``leafsurf`` subparsers ``sub``."""
    lp = sub.add_parser("lsystem", help="L-system models: derive them as L-Py does")
    lsub = lp.add_subparsers(dest="lsystem_command", required=True)
    d = lsub.add_parser("derive", help="print a model's derived L-string exactly as L-Py "
                        "prints it (str(lsystem.derive())), to diff against L-Py's")
    d.add_argument("model", help="an .lpy model (L-Py's language) or a .py plant model")
    d.add_argument("--age", type=int, default=None, help="the model's AGE extern if it "
                   "declares one, else the number of derivation steps (default: the model's "
                   "own AGE or 'derivation length:'); a .py model's lsystem(age) (default: "
                   "its age argument's default, else 10)")
    d.add_argument("-D", "--define", action="append", metavar="NAME=VALUE",
                   help="an extern(...) parameter of the model (repeatable)")
    d.add_argument("--max-modules", type=int, default=None, help="limit on the modules of "
                   "the derived string (default 1,000,000; env LEAFSURF_LIMIT_MODULES)")
    d.add_argument("--json", action="store_true", help="one JSON object: model, age, steps, "
                   "modules, leaves, lstring")
    d.set_defaults(func=_cmd_derive)

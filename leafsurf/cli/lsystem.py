"""``leafsurf lsystem derive``: the L-string of a model, printed as L-Py prints it."""

from __future__ import annotations

import json
import os

from .._errors import LeafsurfError


def _limit_env(args) -> None:
    """``--max-modules`` reaches every derivation of this process (.py models too)."""
    if args.max_modules is not None:
        if args.max_modules < 1:
            raise LeafsurfError(f"--max-modules: expected a positive number of modules, got "
                                f"{args.max_modules}")
        os.environ["LEAFSURF_LIMIT_MODULES"] = str(args.max_modules)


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
    """(modules, steps) of the model at ``path``: an ``.lpy`` read by leafsurf (``--age`` is
    its ``AGE`` extern when it declares one, else the number of steps), or a ``.py`` plant
    model's ``lsystem(age)``."""
    if age is not None and age < 0:
        raise LeafsurfError(f"--age: must be >= 0, got {age}")
    if path.endswith(".lpy"):
        from ..lsystem.lpyfile import read_lpy

        params = dict(parameters)
        if age is not None:
            params.setdefault("AGE", age)
        lsys = read_lpy(path, params)
        steps = None if age is None or "AGE" in lsys.externs else age
        modules = lsys.derive(steps)
        return modules, lsys.derivation_length if steps is None else steps
    if path.endswith(".py"):
        from ..canopy.plants import load_model

        if age is None:
            raise LeafsurfError("--age: a .py plant model needs an age (lsystem(age))")
        if parameters:
            raise LeafsurfError("-D: parameters are extern values of .lpy models")
        model = load_model(path)
        return list(model.lsystem(age).derive()), age
    if not os.path.exists(path):
        raise LeafsurfError(f"{path}: no such model")
    raise LeafsurfError(f"{path}: a model is an .lpy or .py file")


def _cmd_derive(args) -> int:
    from ..lsystem import format_lstring

    import contextlib
    import sys

    _limit_env(args)
    with contextlib.redirect_stdout(sys.stderr):     # what the model prints: not the string
        modules, steps = derive_model(args.model, args.age, _parameters(args.define))
    text = format_lstring(modules)
    if args.json:
        print(json.dumps({"model": args.model, "age": args.age, "steps": steps,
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
                   "'derivation length:'); a .py model's lsystem(age)")
    d.add_argument("-D", "--define", action="append", metavar="NAME=VALUE",
                   help="an extern(...) parameter of the model (repeatable)")
    d.add_argument("--max-modules", type=int, default=None, help="limit on the modules of "
                   "the derived string (default 1,000,000; env LEAFSURF_LIMIT_MODULES)")
    d.add_argument("--json", action="store_true", help="one JSON object: model, age, steps, "
                   "modules, leaves, lstring")
    d.set_defaults(func=_cmd_derive)

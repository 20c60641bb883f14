"""leafsurf's reader of L-Py's language (``read_lpy``) against real L-Py runs, on small models
of each construct (``tests/lpy_models``: the L-string each must give and why, or the refusal),
and through the command line (``leafsurf lsystem derive``, ``leafsurf canopy``): a model's
errors are one message with the file and line, runaway models stop at the module limit.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from common import SHARED_DIR
from leafsurf import LeafsurfError
from leafsurf.lsystem import (LSystem, LSystemSizeError, ModelRunError,
                              TurtleWarning, UnsupportedConstructError, format_lstring,
                              interpret, read_lpy)
from leafsurf.lsystem.errors import max_modules_limit
from leafsurf.lsystem.lpyfile import declared_module_names, parse_lpy_lstring
from leafsurf.lsystem.lpysource import translate

ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = Path(__file__).resolve().parent / "lpy_models"
REFERENCE_DIR = SHARED_DIR / "lpy-reference"
REFERENCES = ["basic", "branching", "phyllotaxis", "rosette", "multiline", "groups", "context",
              "decomposition", "startend"]
FRAME_KEYS = ("position", "heading", "left", "up")


def _reference(name: str) -> dict:
    path = REFERENCE_DIR / f"{name}.reference.json"
    if not path.exists():
        pytest.skip(f"L-Py reference runs not found: {path} (../shared beside the checkout)")
    return json.loads(path.read_text())


def _meta(path: Path) -> dict:
    return dict(re.findall(r"^# (\w+): (.*)$", path.read_text(), re.M))


# ----------------------------------------------------------------------------- real L-Py runs

@pytest.mark.parametrize("name", REFERENCES)
def test_reference_models_derive_and_place_leaves_as_lpy(name, capsys):
    ref = _reference(name)
    lsys = read_lpy(REFERENCE_DIR / f"{name}.lpy")
    modules = lsys.derive()
    assert format_lstring(modules) == ref["lstring"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TurtleWarning)
        leaves = [p for p in lsys.interpret(modules).leaves if p.name == "Leaf"]
        plain = [p for p in interpret(modules).leaves if p.name == "Leaf"]
    assert [p.index for p in plain] == [p.index for p in leaves]   # no interpretation rules
    assert [p.index for p in leaves] == [e["index"] for e in ref["leaves"]]
    assert [list(p.args) for p in leaves] == [e["args"] for e in ref["leaves"]]
    for p, e in zip(leaves, ref["leaves"]):
        for key in FRAME_KEYS:
            np.testing.assert_allclose(getattr(p, key), e[key], rtol=0, atol=1e-9)
    if name == "startend":                      # End() ran once, after the five steps
        assert capsys.readouterr().out == "steps 5\n"


def test_derive_twice_gives_the_same_string():
    """Module-level state (startend's count) is fresh for each derivation."""
    lsys = read_lpy(REFERENCE_DIR / "startend.lpy") if REFERENCE_DIR.exists() else None
    if lsys is None:
        pytest.skip("no ../shared/lpy-reference")
    assert format_lstring(lsys.derive()) == format_lstring(lsys.derive())


# ----------------------------------------------------------------------------- own models

MODEL_FILES = sorted(MODELS_DIR.glob("*.lpy"))


@pytest.mark.parametrize("path", MODEL_FILES, ids=[p.stem for p in MODEL_FILES])
def test_construct_models(path):
    meta = _meta(path)
    params = json.loads(meta.get("parameters", "{}"))
    if meta.get("without") == "plantgl" and importlib.util.find_spec("openalea") is not None \
            and importlib.util.find_spec("openalea.plantgl") is not None:
        pytest.skip("PlantGL is installed: its objects are real, not refused")
    if "expect" in meta:
        modules = read_lpy(path, params).derive()
        assert format_lstring(modules) == meta["expect"], meta["why"]
        if "modules" in meta:
            assert len(modules) == int(meta["modules"])
        if "leaf_z" in meta:                    # drawn after the interpretation rules
            leaves = read_lpy(path, params).interpret().leaves
            assert [p.position[2] for p in leaves] == pytest.approx(
                [float(z) for z in meta["leaf_z"].split()])
            assert [p.index for p in leaves] == [i for i, m in enumerate(modules)
                                                 if m.name == "Leaf"]
        return
    kind = UnsupportedConstructError if "refuse" in meta else ModelRunError
    with pytest.raises(kind) as info:
        read_lpy(path, params).derive()
    err = info.value
    assert err.path == str(path) and err.line == int(meta["line"])
    assert re.search(meta.get("refuse") or meta["error"], str(err))
    assert str(err).startswith(f"{path}, line {meta['line']}: ")


def test_translation_keeps_the_lines():
    for path in MODEL_FILES + sorted(REFERENCE_DIR.glob("*.lpy")):
        if "refuse" in _meta(path):
            continue
        text = path.read_text()
        program = translate(text, str(path))
        body = text.split("###### INITIALISATION ######")[0]
        assert program.code.count("\n") == body.count("\n")


def test_declared_names_and_lpy_strings():
    """With L-Py, its printed string is read knowing the model's declared names."""
    names = declared_module_names(MODELS_DIR / "module_declaration.lpy")
    assert names == {"A", "LeafR"}
    got = parse_lpy_lstring("F(1)LeafR(80)A(2)", names)
    assert [(m.name, m.args) for m in got] == [("F", (1,)), ("LeafR", (80,)), ("A", (2,))]
    plain = parse_lpy_lstring("F(1)LeafR(80)", {"Leaf"})
    assert [m.name for m in plain] == ["F", "Leaf", "R"]      # what went wrong before


def test_context_and_register_surface_without_lpy(tmp_path):
    model = tmp_path / "soy.lpy"
    model.write_text("from leafsurf.lsystem.lpy import register_surface\n"
                     "register_surface(context(), 'soy', 'soybean')\n"
                     "module Leaf\nAxiom: F ~('soy', 2) Leaf(1, 0)\nderivation length: 1\n"
                     "production:\nLeaf(l, b) --> Leaf(l + 1, b)\nendlsystem\n")
    lsys = read_lpy(model)
    assert format_lstring(lsys.derive()) == "F~('soy',2)Leaf(2,0)"


def test_newmodule_makes_the_module_it_names(tmp_path):
    """newmodule('B', 1) / new('C') made modules literally named newmodule and new; they
    are L-Py's: the module named by the first parameter (a Leaf made so is placed), and a
    name that cannot be one is refused at its line."""
    from leafsurf.canopy.plants import grow
    from leafsurf.lsystem.errors import LpySyntaxError

    model = tmp_path / "newleaf.lpy"
    model.write_text("SPECIES = 'soybean'\nmodule Leaf\n"
                     "Axiom: F(10) newmodule('Leaf', 30, 10)\nderivation length: 0\n"
                     "endlsystem\n")
    assert format_lstring(read_lpy(model).derive()) == "F(10)Leaf(30,10)"
    leaves = grow(model).leaves
    assert len(leaves) == 1 and leaves[0].params == {"length": 30, "bend": 10}
    model.write_text("Axiom: F\nderivation length: 1\nproduction:\n"
                     "F --> F newmodule('A B', 1)\nendlsystem\n")
    with pytest.raises(LpySyntaxError) as info:
        read_lpy(model)
    assert info.value.line == 4 and "got 'A B'" in str(info.value)
    # declaring a predefined name gives L-Py's module of that name (moduleclass.cpp's
    # declare: 'Redeclaration of module'), so newmodule and Left stay L-Py's
    model.write_text("module newmodule, Left, A\nAxiom: newmodule('B', 1) Left(3) A\n"
                     "derivation length: 1\nproduction:\nLeft(a) --> Left(a + 1)\n"
                     "A --> newmodule('Left', 5)\nendlsystem\n")
    assert format_lstring(read_lpy(model).derive()) == "B(1)+(4)+(5)"


def test_examples_derive_through_the_reader():
    for path in sorted((ROOT / "lsystem_examples").glob("*.lpy")):
        modules = read_lpy(path, {"AGE": 3}).derive()
        assert any(m.name == "Leaf" for m in modules), path


# ----------------------------------------------------------------------------- limits

def test_module_limit_as_the_string_grows(tmp_path, monkeypatch):
    model = tmp_path / "expo.lpy"
    model.write_text("Axiom: A\nderivation length: 40\nproduction:\nA --> AA\nendlsystem\n")
    with pytest.raises(LSystemSizeError, match=r"step 10: .*past 1,000 modules.*--max-modules"):
        read_lpy(model, max_modules=1000).derive()
    monkeypatch.setenv("LEAFSURF_LIMIT_MODULES", "100")
    with pytest.raises(LSystemSizeError, match="from LEAFSURF_LIMIT_MODULES"):
        read_lpy(model).derive()
    lsys = LSystem("A", derivation_length=40, productions={"A": lambda: "AA"})
    with pytest.raises(LSystemSizeError, match="past 100 modules"):
        lsys.derive()
    monkeypatch.setenv("LEAFSURF_LIMIT_MODULES", "many")
    with pytest.raises(LeafsurfError, match="LEAFSURF_LIMIT_MODULES: expected a positive number"):
        lsys.derive()


def test_module_limit_is_lowered_to_the_memory():
    limit, text = max_modules_limit(10 ** 15)
    if not hasattr(os, "sysconf"):
        pytest.skip("no memory estimate on this platform")
    assert limit < 10 ** 15 and "memory available" in text


# ----------------------------------------------------------------------------- command line

def _cli(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "leafsurf.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
                          timeout=300)


def test_cli_derive_turtle_warnings_are_one_line_each(tmp_path):
    """The turtle drawing a querying model's string warns as the model's, one line a kind
    on stderr (they were raw Python warnings pointing at leafsurf's turtle.py)."""
    model = tmp_path / "qw.lpy"
    model.write_text("module A\nAxiom: ;(100) ;(200) F ?P(0, 0, 0) A\nderivation length: 1\n"
                     "production:\n?P(x, y, z) < A --> A\nendlsystem\n")
    run = _cli("lsystem", "derive", model)
    assert run.returncode == 0, run.stderr
    assert run.stdout == ";(100);(200)F?P(0.0,0.0,1.0)A\n"
    assert run.stderr.splitlines() == [
        f"leafsurf: warning: {model}, line 2: module 0 (;(100)): invalid colour 100 (maximum "
        "is 6); colour stays 1 (and 1 more module like it)"], run.stderr


def test_cli_derive_prints_lpy_string():
    ref = _reference("startend")
    run = _cli("lsystem", "derive", REFERENCE_DIR / "startend.lpy")
    assert run.returncode == 0, run.stderr
    assert run.stdout == ref["lstring"] + "\n"
    assert run.stderr == "steps 5\n"            # what the model prints goes to stderr
    run = _cli("lsystem", "derive", ROOT / "lsystem_examples" / "soybean_shoot.lpy",
               "--age", 3, "--json")
    out = json.loads(run.stdout)
    assert out["steps"] == 3 and out["leaves"] == 3 and out["lstring"].startswith("_(2)F(18)")


def test_cli_model_errors_are_one_message(tmp_path):
    """A failing model (.py or .lpy, syntax or runtime) ends in one line naming the file and
    the line and the error, exit 1, no traceback and no output file."""
    bad_py = tmp_path / "bad.py"
    bad_py.write_text("SPECIES = 'soybean'\n\ndef lsystem(age):\n    return 1 / 0\n")
    syntax_py = tmp_path / "syntax.py"
    syntax_py.write_text("SPECIES = 'soybean'\ndef lsystem(age)\n    pass\n")
    cases = [(["lsystem", "derive", MODELS_DIR / "error_in_rule.lpy"],
              "error_in_rule.lpy, line 9: .*ZeroDivisionError: division by zero"),
             (["canopy", MODELS_DIR / "error_syntax.lpy", "-o", tmp_path / "a.usda"],
              "error_syntax.lpy, line 6: .*SyntaxError"),
             (["canopy", bad_py, "-o", tmp_path / "b.usda"],
              r"bad.py, line 4: lsystem\(10\): ZeroDivisionError"),
             (["lsystem", "derive", syntax_py, "--age", 2],
              "syntax.py, line 2: .*SyntaxError: expected ':'")]
    for args, pattern in cases:
        run = _cli(*args)
        assert run.returncode == 1, (args, run.stderr)
        assert "Traceback" not in run.stderr and run.stderr.count("\n") == 1, run.stderr
        assert re.search(pattern, run.stderr), run.stderr
    assert not list(tmp_path.glob("*.usda"))


def test_cli_runaway_models_stop_at_the_limit(tmp_path):
    lpy = tmp_path / "expo.lpy"
    lpy.write_text("Axiom: A\nderivation length: 40\nproduction:\nA --> AA\nendlsystem\n")
    py = tmp_path / "expo.py"
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                  "def lsystem(age):\n    return LSystem('A', derivation_length=age, "
                  "productions={'A': lambda: 'AA'})\n")
    for args in (["lsystem", "derive", lpy, "--max-modules", 5000],
                 ["canopy", py, "--age", 40, "-o", tmp_path / "c.usda", "--max-modules", 5000]):
        run = _cli(*args)
        assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
        assert re.search(r"expo\.(lpy|py): .*past 5,000 modules.*raise it with --max-modules",
                         run.stderr), run.stderr
    assert not list(tmp_path.glob("*.usda"))


def test_py_model_errors_name_the_model_line(tmp_path):
    from leafsurf.canopy.plants import grow, load_model

    model = tmp_path / "rule.py"
    model.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                     "def grow_a(n):\n    return [('F', 1 / (n - 2)), ('A', n + 1)]\n\n"
                     "def lsystem(age):\n    return LSystem('A(0)', derivation_length=age, "
                     "productions={'A': grow_a})\n")
    with pytest.raises(ModelRunError, match=r"rule\.py, line 5: .*ZeroDivisionError"):
        grow(load_model(model), 5)
    model.write_text("SPECIES = 'soybean'\n\ndef lsystem(age):\n    return 3\n")
    with pytest.raises(LeafsurfError, match=r"lsystem\(2\) returned int"):
        grow(load_model(model), 2)


def test_derive_command_age_and_parameters():
    """``--age`` is the AGE extern where the model has one, else the number of steps;
    ``-D`` sets any extern."""
    from leafsurf.cli.lsystem import _parameters, derive_model

    shoot = str(ROOT / "lsystem_examples" / "soybean_shoot.lpy")
    modules, steps, age = derive_model(shoot, 2, {})
    assert steps == 2 and age == 2 and sum(m.name == "Leaf" for m in modules) == 2
    iteration = str(MODELS_DIR / "iteration_nb.lpy")
    assert format_lstring(derive_model(iteration, 2, {})[0]) == "F(0)F(1)A"
    params = _parameters(["N=3", "NAME=soy"])
    assert params == {"N": 3, "NAME": "soy"}
    extern = str(MODELS_DIR / "extern_parameters.lpy")
    assert format_lstring(derive_model(extern, None, {"N": 3})[0]) == "F(1)F(1)F(1)A(3)"
    # a -D name the model does not declare is refused, naming the model's externs
    with pytest.raises(LeafsurfError, match=r"-D NAME: .*extern_parameters.lpy has no extern "
                       r"parameter 'NAME' \(its extern\(\.\.\.\) parameters: N\)"):
        derive_model(extern, None, params)
    with pytest.raises(LeafsurfError, match="-D: expected NAME=VALUE"):
        _parameters(["3=N"])
    with pytest.raises(LeafsurfError, match="--age: must be >= 0"):
        derive_model(extern, -1, {})


def test_maximum_depth_and_derivation_length_name_the_file_and_line(tmp_path, monkeypatch):
    """'maximum depth:' past 500 and 'derivation length: -3' (or an AGE extern of -1) were
    refused without the file or the line ('maximum depth of the decomposition rules:
    expected 1 to 500', 'derivation_length: must be >= 0'); they name both, the depth is
    the max_depth limit (LEAFSURF_LIMIT_MAX_DEPTH raises it), and a deep interpretation
    needs no deep Python stack."""
    from leafsurf.lsystem.errors import ModelFileError

    deep = tmp_path / "deep.lpy"
    deep.write_text("Axiom: A\nderivation length: 1\nproduction:\ndecomposition:\n"
                    "maximum depth: 1000000\nA --> B\nendlsystem\n")
    with pytest.raises(LSystemSizeError, match=rf"^{re.escape(str(deep))}, line 5: 'maximum "
                       r"depth: 1000000' of the decomposition rules: .*limit of 500 .*"
                       r"LEAFSURF_LIMIT_MAX_DEPTH=1000000") as info:
        read_lpy(deep)
    assert info.value.limit == "max_depth"
    run = _cli("lsystem", "derive", deep)
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert f"{deep}, line 5: 'maximum depth: 1000000'" in run.stderr
    deep.write_text(deep.read_text().replace("1000000", "0"))
    with pytest.raises(ModelFileError, match=r"line 5: 'maximum depth:' of the decomposition "
                       r"rules must be a whole number >= 1, got 0"):
        read_lpy(deep)
    monkeypatch.setenv("LEAFSURF_LIMIT_MAX_DEPTH", "5000")
    levels = tmp_path / "levels.lpy"
    levels.write_text("module A, Leaf\nAxiom: A(0)\nderivation length: 0\ninterpretation:\n"
                      "maximum depth: 3000\nA(n) :\n  if n < 2999:\n    produce A(n + 1)\n"
                      "  produce Leaf(1, 0)\nendlsystem\n")
    lsys = read_lpy(levels)
    assert format_lstring(lsys.homomorphism(lsys.derive(), keep=())) == "Leaf(1,0)"
    monkeypatch.delenv("LEAFSURF_LIMIT_MAX_DEPTH")
    neg = tmp_path / "neg.lpy"
    neg.write_text("Axiom: A\nderivation length: -3\nproduction:\nA --> AB\nendlsystem\n")
    for path, params, line, got in ((neg, {}, 2, "-3"),
                                    (ROOT / "lsystem_examples" / "soybean_shoot.lpy",
                                     {"AGE": -1}, 16, "-1")):
        with pytest.raises(ModelFileError) as info:
            read_lpy(path, params)
        assert str(info.value) == (f"{path}, line {line}: 'derivation length:' must be a "
                                   f"whole number >= 0, got {got}")
    run = _cli("lsystem", "derive", ROOT / "lsystem_examples" / "soybean_shoot.lpy", "-D",
               "AGE=-1")
    assert run.returncode == 1 and "soybean_shoot.lpy, line 16: 'derivation length:'" in \
        run.stderr, run.stderr


def test_step_limit_before_the_work(monkeypatch):
    lsys = read_lpy(MODELS_DIR / "iteration_nb.lpy")
    with pytest.raises(LSystemSizeError, match="derivation length 200,000: more than the "
                       "limit of 100,000 .*LEAFSURF_LIMIT_STEPS"):
        lsys.derive(200_000)
    monkeypatch.setenv("LEAFSURF_LIMIT_STEPS", "2")
    with pytest.raises(LSystemSizeError, match="limit of 2 "):
        LSystem("A", derivation_length=3).derive()
    # the model's own length: the file and the line of its 'derivation length:'
    model = read_lpy(MODELS_DIR / "iteration_nb.lpy")
    with open(MODELS_DIR / "iteration_nb.lpy") as fh:
        line = next(i for i, text in enumerate(fh, 1) if text.startswith("derivation length"))
    with pytest.raises(LSystemSizeError, match=rf"iteration_nb.lpy, line {line}: "
                       r"derivation length 3: more than the limit of 2 "):
        model.derive()
    # an age asked for is named with the derivation length it gives, for either kind of model
    from leafsurf.canopy.plants import grow

    for name in ("maize.lpy", "maize.py"):
        with pytest.raises(LSystemSizeError, match=r"derivation length 3 at age 3: more than "
                           r"the limit of 2 derivation steps"):
            grow(ROOT / "lsystem_examples" / name, 3)
    maize = ROOT / "lsystem_examples" / "maize.lpy"
    line = next(i for i, text in enumerate(maize.read_text().splitlines(), 1)
                if text.startswith("derivation length"))
    run = _cli("lsystem", "derive", maize, "--age", "3", env={"LEAFSURF_LIMIT_STEPS": "2"})
    assert run.returncode == 1 and run.stderr.startswith("leafsurf: error: ") and \
        f"line {line}: derivation length 3 at age 3: more than the limit of 2" in run.stderr


def test_undeclared_leaf_is_named_in_the_canopy_error(tmp_path):
    from leafsurf.canopy.plants import build_canopy

    model = tmp_path / "noleaf.lpy"
    model.write_text("extern(AGE=3)\nSPECIES = 'soybean'\nmodule A\nAxiom: A\n"
                     "derivation length: AGE\nproduction:\nA --> F [ +(30) Leaf(10, 5) ] A\n"
                     "endlsystem\n")
    with pytest.raises(LeafsurfError, match="declare 'module Leaf'"):
        build_canopy(model, age=2)


def test_derive_command_names_its_options_and_the_age_used(tmp_path, capsys):
    """``--max-modules`` is named as the option (not as the environment variable it once set,
    nor does it outlive the command); ``--json`` gives the age used; ``--age`` with
    ``-D AGE`` and ``-D`` of a name the model does not declare are refused; a ``.py`` model's
    unbalanced string names the model."""
    from leafsurf.cli import main

    shoot = ROOT / "lsystem_examples" / "soybean_shoot.lpy"
    assert main(["lsystem", "derive", str(shoot), "--max-modules", "10"]) == 1
    err = capsys.readouterr().err
    assert "from --max-modules; raise it with --max-modules N" in err, err
    assert "from LEAFSURF_LIMIT_MODULES" not in err
    assert "from the default" in max_modules_limit()[1]       # the option is gone after it
    assert main(["lsystem", "derive", str(shoot), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["age"] == 12 and out["steps"] == 12           # the model's extern(AGE=12)
    for argv, words in ((["--age", "2", "-D", "AGE=4"], ["--age 2 and -D AGE=4", "once"]),
                        (["-D", "NOPE=3"], ["-D NOPE", "no extern parameter 'NOPE'",
                                            "parameters: AGE"])):
        assert main(["lsystem", "derive", str(shoot), *argv]) == 1
        err = capsys.readouterr().err
        assert err.startswith("leafsurf: error: ") and all(w in err for w in words), err
    py = tmp_path / "open.py"
    py.write_text("from leafsurf.lsystem import LSystem\nSPECIES = 'soybean'\n\n"
                  "def lsystem(age=2):\n    ls = LSystem('A', derivation_length=age)\n"
                  "    ls.production('A')(lambda: '[F A')\n    return ls\n")
    assert main(["lsystem", "derive", str(py), "--json"]) == 1
    assert f"{py}: derived L-string: 2 '[' never closed" in capsys.readouterr().err
    py.write_text(py.read_text().replace("'[F A'", "'F A'"))
    assert main(["lsystem", "derive", str(py), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["age"] == 2    # lsystem(age=2)'s default


def test_turtle_names_the_module_as_written():
    """A refused turtle module is named as the string writes it (``Elasticity``, L-Py's
    alias), not as leafsurf's turtle dispatches it (``@Ts``)."""
    from leafsurf.lsystem import UnsupportedModuleError, interpret

    with pytest.raises(UnsupportedModuleError, match=r"^Elasticity\(0\.2\) at module 1: "
                       "tropism is not implemented") as info:
        interpret("F(1) Elasticity(0.2) F(1)")
    assert info.value.module.name == "Elasticity" and info.value.module_index == 1


def test_reader_interpret_names_the_model_of_a_refused_turtle_module(tmp_path):
    model = tmp_path / "stretch.lpy"
    model.write_text("module Leaf\nAxiom: F(1)\nderivation length: 1\nproduction:\n"
                     "F(x) --> F(x) LineTo(0, 0, 5) Leaf(1, 0)\nendlsystem\n")
    from leafsurf.lsystem import ModelTurtleError

    with pytest.raises(ModelTurtleError, match=r"stretch\.lpy, line 5: the turtle module "
                       r"LineTo\(0,0,5\): not implemented in leafsurf's turtle"):
        read_lpy(model).interpret()

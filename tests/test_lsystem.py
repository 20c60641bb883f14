"""Tests of leafsurf.lsystem: L-string parsing, L-Py's turtle, plain-Python L-systems.

The reference data are real L-Py 3.15.1 / PlantGL 3.21.2 runs (../shared/lpy-reference).
"""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pytest

from leafsurf._errors import LeafsurfError
from leafsurf.lsystem import (LStringSyntaxError, LSystem, LSystemError, Module,
                              TurtleWarning, UnsupportedModuleError, format_lstring,
                              interpret, parse_lstring)
from leafsurf.lsystem import turtle as turtle_mod
from common import SHARED_DIR

REFERENCE_DIR = SHARED_DIR / "lpy-reference"
MODELS = ["basic", "branching", "phyllotaxis", "rosette"]
FRAME_KEYS = ("position", "heading", "left", "up")


def load_reference(model: str) -> dict:
    path = REFERENCE_DIR / f"{model}.reference.json"
    if not path.exists():
        pytest.skip(f"reference data not found: {path}")
    return json.loads(path.read_text())


def frame_error(leaves, reference_leaves) -> float:
    return max(float(np.abs(getattr(a, k) - np.asarray(b[k])).max())
               for a, b in zip(leaves, reference_leaves) for k in FRAME_KEYS)


def quiet_interpret(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TurtleWarning)
        return interpret(*args, **kw)


# ----------------------------------------------------------------------------- python models
# The two growing reference models, re-written with LSystem (compare with their .lpy files).

def phyllotaxis_lsystem() -> LSystem:
    lsys = LSystem("A(0)", derivation_length=10)

    @lsys.production("A")
    def _(n):
        return [("F", 1.0 - 0.04 * n), "[", ("&", 50), ("Leaf", 1.0 + 0.3 * n, 0.1 * n), "]",
                ("/", 137.5), ("A", n + 1)]

    @lsys.production("Leaf")
    def _(l, b):
        return ("Leaf", l * 1.1, b + 0.05)

    return lsys


def rosette_lsystem() -> LSystem:
    lsys = LSystem("F(0.2) R(0)", derivation_length=14)

    @lsys.production("R")
    def _(n):
        return [("/", 137.5), "[", ("&", 80 - 4 * n), ("Leaf", 2 + 0.2 * n, 0.6 - 0.03 * n),
                "]", ("F", 0.02), ("R", n + 1)]

    return lsys


PYTHON_MODELS = {"phyllotaxis": phyllotaxis_lsystem, "rosette": rosette_lsystem}


# ----------------------------------------------------------------------------- references

@pytest.mark.parametrize("model", MODELS)
def test_turtle_frames_match_lpy_reference(model):
    ref = load_reference(model)
    result = quiet_interpret(parse_lstring(ref["lstring"]))
    leaves = [leaf for leaf in result.leaves if leaf.name == "Leaf"]
    assert len(leaves) == len(ref["leaves"])
    for leaf, expected in zip(leaves, ref["leaves"]):
        assert leaf.index == expected["index"]
        assert list(leaf.args) == expected["args"]
        for key in FRAME_KEYS:
            np.testing.assert_allclose(getattr(leaf, key), expected[key], rtol=0, atol=1e-9,
                                       err_msg=f"{model} leaf {leaf.index} {key}")


@pytest.mark.parametrize("model", MODELS)
def test_degree_constant_is_plantgl_geom_rad(model, monkeypatch):
    """L-Py converts degrees with 0.01745329252: it reproduces the runs to rounding, pi/180 not."""
    ref = load_reference(model)
    err = frame_error(quiet_interpret(ref["lstring"]).leaves, ref["leaves"])
    assert err < 1e-13
    if model != "branching":  # branching has few rotations; its pi/180 error is only 5e-12
        monkeypatch.setattr(turtle_mod, "LPY_DEG_TO_RAD", math.pi / 180)
        assert frame_error(quiet_interpret(ref["lstring"]).leaves, ref["leaves"]) > 1e-11


@pytest.mark.parametrize("model", MODELS)
def test_reference_lstring_round_trips(model):
    ref = load_reference(model)
    assert format_lstring(parse_lstring(ref["lstring"])) == ref["lstring"]


@pytest.mark.parametrize("model", sorted(PYTHON_MODELS))
def test_python_lsystem_prints_lpy_string(model):
    ref = load_reference(model)
    assert str(PYTHON_MODELS[model]()) == ref["lstring"]


@pytest.mark.parametrize("model", sorted(PYTHON_MODELS))
def test_python_lsystem_frames_match_reference(model):
    ref = load_reference(model)
    leaves = [leaf for leaf in PYTHON_MODELS[model]().interpret().leaves if leaf.name == "Leaf"]
    assert [leaf.index for leaf in leaves] == [e["index"] for e in ref["leaves"]]
    assert [list(leaf.args) for leaf in leaves] == [e["args"] for e in ref["leaves"]]
    assert frame_error(leaves, ref["leaves"]) < 1e-9


def test_branching_width_and_colour_follow_lpy():
    ref = load_reference("branching")
    with pytest.warns(TurtleWarning, match="invalid width"):
        result = interpret(ref["lstring"])
    by_arg = {int(leaf.args[0]): leaf for leaf in result.leaves}
    # _(0.2) sets the width; '!' would make it 0.2 - 1 < 0, which PlantGL refuses
    assert all(leaf.width == 0.2 for leaf in result.leaves)
    # ';' inside the second branch: colour 1 -> 2; ',' on the main axis: 1 -> 0
    assert by_arg[3].color == 2
    assert [by_arg[k].color for k in (1, 2, 4, 5, 6, 7, 8)] == [1] * 7
    assert by_arg[9].color == 0
    assert result.stems[0].radius == 0.2 and result.stems[0].length == pytest.approx(2.0)


# ----------------------------------------------------------------------------- parser

def test_parse_multicharacter_names_and_arguments():
    text = ("F(10)[+(30)Leaf(5,0.3)]/(137.5)@M(1,-2.5,3e-2)@R(1,0,0,0,0,1)@v@h@Ts(0.1)@Tp"
            "~l~l(2)~('leaf',2)surface('leaf',2)nF(3,1)_(0.2)!;,|$X(-1.5E+2,'a b')")
    mods = parse_lstring(text)
    assert [m.name for m in mods] == [
        "F", "[", "+", "Leaf", "]", "/", "@M", "@R", "@v", "@h", "@Ts", "@Tp", "~", "~", "~",
        "surface", "nF", "_", "!", ";", ",", "|", "$", "X"]
    assert [m.index for m in mods] == list(range(len(mods)))
    assert mods[3].args == (5, 0.3) and isinstance(mods[3].args[0], int)
    assert mods[6].args == (1, -2.5, 0.03)
    assert mods[12].args == ("l",) and mods[13].args == ("l", 2)
    assert mods[14].args == ("leaf", 2) and mods[15].args == ("leaf", 2)
    assert mods[-1].args == (-150.0, "a b")


def test_parse_name_rules():
    # FLeaf(1) is F then the known Leaf; FA(1) is F then A(1); undeclared Internode(3) is one
    assert [m.name for m in parse_lstring("FLeaf(1)FA(1)Internode(3)AB")] == [
        "F", "Leaf", "F", "A", "Internode", "A", "B"]
    assert [m.name for m in parse_lstring("Apex(1)Apex", names=["Apex"])] == ["Apex", "Apex"]
    assert [m.name for m in parse_lstring("Ab(1)", auto_names=False)] == ["A", "b"]
    with pytest.raises(LStringSyntaxError, match="without a module name"):
        parse_lstring("F (1)")  # '(' must follow the name directly


def test_parse_keeps_non_literal_arguments_as_text():
    m = parse_lstring("A(x+1,[1,2],(3,4))")[0]
    assert m.args[0] == "x+1" and m.args[1] == [1, 2] and m.args[2] == (3, 4)
    assert format_lstring([m]) == "A(x+1,[1, 2],(3, 4))"


@pytest.mark.parametrize("text, position, what", [
    ("F[+F", 1, "never closed"),
    ("F]F", 1, "without '['"),
    ("F(1", 1, "never closed"),
    ("F(1))", 4, "without '('"),
    ("F(1,,2)", 4, "empty"),
    ("A('abc)", 2, "unterminated"),
    ("A([1,2)", 6, "does not match"),
])
def test_parse_errors_give_the_position(text, position, what):
    with pytest.raises(LStringSyntaxError, match=re.escape(what)) as info:
        parse_lstring(text)
    assert info.value.position == position
    assert isinstance(info.value, LeafsurfError)


def test_float_printing_is_python_repr():
    mods = [Module("F", (1.0 - 0.04 * 8,)), Module("A", (50, 1.0, 1e-05, "s", True))]
    assert format_lstring(mods) == "F(0.6799999999999999)A(50,1.0,1e-05,'s',True)"
    assert format_lstring([Module("F", (np.float64(0.96),))]) == "F(0.96)"


# ----------------------------------------------------------------------------- turtle

def leaf_frame(text: str, **kw):
    leaf = quiet_interpret(text + "Leaf", **kw).leaves[-1]
    return leaf.position, leaf.heading, leaf.left, leaf.up


def test_initial_frame_and_defaults():
    p, h, l, u = leaf_frame("F")
    np.testing.assert_array_equal(p, [0, 0, 1])
    np.testing.assert_array_equal(h, [0, 0, 1])
    np.testing.assert_array_equal(l, [0, -1, 0])
    np.testing.assert_array_equal(u, [1, 0, 0])
    p, h, *_ = leaf_frame("F+", step=2.0, angle=90.0)
    np.testing.assert_allclose(p, [0, 0, 2])
    np.testing.assert_allclose(h, [0, -1, 0], atol=1e-10)


def test_frame_stays_orthonormal_and_right_handed():
    rng = np.random.default_rng(0)
    ops = ["+", "-", "&", "^", "/", "\\", "|", "@v", "@h", "F", "f"]
    text = "".join(f"{rng.choice(ops)}({rng.uniform(-180, 180):.3f})" for _ in range(300))
    text = text.replace("@v(", "@v F(").replace("@h(", "@h F(").replace("|(", "| F(")
    for leaf in quiet_interpret(text.replace(")", ")Leaf", 50)).leaves:
        frame = np.array([leaf.heading, leaf.left, leaf.up])
        np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(np.cross(leaf.heading, leaf.left), leaf.up, atol=1e-9)


@pytest.mark.parametrize("a, b", [("+(35)", "-(35)"), ("&(35)", "^(35)"), ("/(35)", "\\(35)"),
                                  ("|", "|")])
def test_inverse_rotations_cancel(a, b):
    p, h, l, u = leaf_frame(f"&(20)/(10){a}{b}F")
    p0, h0, l0, u0 = leaf_frame("&(20)/(10)F")
    for x, y in ((p, p0), (h, h0), (l, l0), (u, u0)):
        np.testing.assert_allclose(x, y, atol=1e-9)


def test_roll_to_vertical_and_horizontal():
    _, h, l, u = leaf_frame("&(30)/(40)@v")
    assert abs(l[2]) < 1e-12 and u[2] > 0
    np.testing.assert_allclose(h, leaf_frame("&(30)/(40)")[1])
    _, h, l, u = leaf_frame("&(30)/(40)@h")
    assert abs(h[2]) < 1e-12
    np.testing.assert_allclose(np.cross(h, l), u, atol=1e-12)
    _, h, *_ = leaf_frame("&(30)@h(0.5)")  # half way from 30 deg off vertical to horizontal
    assert math.degrees(math.acos(h[2])) == pytest.approx(60.0)
    with pytest.raises(UnsupportedModuleError):
        interpret("@v(0.5)")


def test_set_heading_and_move_to():
    p, h, l, u = leaf_frame("F@M(1,2)@R(0,3,0,0,0,2)")
    np.testing.assert_array_equal(p, [1, 2, 0])
    np.testing.assert_allclose(h, [0, 1, 0])
    np.testing.assert_allclose(u, [0, 0, 1])
    np.testing.assert_allclose(l, [-1, 0, 0])
    _, h, *_ = leaf_frame("@R(1,1,0)")  # heading only: smallest rotation
    np.testing.assert_allclose(h, [2 ** -0.5, 2 ** -0.5, 0], atol=1e-12)
    with pytest.warns(TurtleWarning, match="re-orthogonalising"):
        interpret("@R(1,0,0,1,0,1)Leaf")
    with pytest.raises(LSystemError, match="null"):
        interpret("@R(0,0,0)")


def test_stems_width_nf_and_negative_f():
    r = quiet_interpret("_(0.5)F(2,0.25)F!F(-1)nF(2.5,1)nF(1,0.5,0.05)")
    radii = [(round(s.radius, 12), round(s.top_radius, 12)) for s in r.stems]
    assert radii[:3] == [(0.5, 0.25), (0.25, 0.25), (0.25, 0.25)]  # '!' refused: 0.25 - 1 < 0
    np.testing.assert_allclose(r.stems[2].end, [0, 0, 2], atol=1e-9)  # F(-1) draws backwards
    assert [round(s.length, 12) for s in r.stems[3:6]] == [1.0, 1.0, 0.5]
    assert [s.index for s in r.stems[3:6]] == [5, 5, 5]  # all drawn by the nF
    np.testing.assert_allclose([s.top_radius for s in r.stems[6:]], [0.15, 0.05])


def test_colour_limits_and_width_increment():
    r = quiet_interpret(";;;;;;;Leaf,(0)Leaf,Leaf_Leaf", width=0.5)
    assert [leaf.color for leaf in r.leaves] == [6, 0, 0, 0]
    assert r.leaves[-1].width == pytest.approx(1.5)


def test_leaf_modules_and_named_params():
    text = "F[+Leaf(1.5,0.2)]~l(2)surface('leaf',3)Flower(1)"
    r = quiet_interpret(text)
    assert [leaf.name for leaf in r.leaves] == ["Leaf", "~", "surface"]
    r = quiet_interpret(text, leaf_modules={"Leaf": ("length", "bend"), "Flower": None})
    assert [leaf.name for leaf in r.leaves] == ["Leaf", "Flower"]
    assert r.leaves[0].params == {"length": 1.5, "bend": 0.2} and r.leaves[1].params is None
    with pytest.raises(LSystemError, match="parameter"):
        interpret(text, leaf_modules={"Leaf": ("length",)})


def test_leaf_matrix_maps_local_axes_like_lpy():
    leaf = quiet_interpret("F(2)&(30)/(50)Leaf").leaves[0]
    local = np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]], float)  # x, y, z tips
    world = (leaf.matrix @ local.T).T[:, :3] - leaf.position
    np.testing.assert_allclose(world, [leaf.up, -leaf.left, leaf.heading], atol=1e-12)


def test_unsupported_modules_raise_clearly():
    for text in ("@Ts(0.2)F", "@D(2)F", "SetGuide(1,2)", "iRollL(10)"):
        with pytest.raises(UnsupportedModuleError) as info:
            interpret(text)
        assert isinstance(info.value, NotImplementedError)
    interpret("@Ts(0)@Tp(0,0,-1)F@O(1)Frame@L('x')")  # no-ops and drawing-only modules
    # '$' was read and silently ignored; in L-Py 3 it is GetModule, not a roll to vertical
    with pytest.raises(UnsupportedModuleError, match=r"\$ at module 2: '\$' is L-Py's "
                       r"GetModule .* its roll to vertical is @v"):
        interpret("F&(30)$Leaf(1)")


def test_turtle_refuses_what_it_cannot_draw_naming_the_module():
    """Bad parameters and non-finite frames are a TurtleModuleError naming the module and
    its position, raised where the frame would stop being finite (not later, at the
    canopy's matrices)."""
    from leafsurf.lsystem import TurtleModuleError

    cases = [("F('a')", 0, "parameter 1 must be a number, got 'a'"),
             ("F+(1e999)F", 1, "parameter 1 must be a finite number, got inf"),
             ("F(1e308)F(1e308)", 1, "the turtle's position [ 0.  0. inf] is not finite"),
             ("f(1e308)f(1e308)", 1, "is not finite"), ("@M(1,1e999,0)", 0, "finite"),
             ("@R(0,0,0)", 0, "heading vector is null"), (";(1e999)", 0, "finite number"),
             ("F]", 1, "without a matching '['")]
    for text, index, detail in cases:
        with pytest.raises(TurtleModuleError) as info:
            interpret(parse_lstring(text, check_brackets=False))
        err = info.value
        assert err.module_index == index and detail in err.detail, (text, str(err))
        assert str(err).startswith(f"module {index} ({err.module}): "), str(err)


def test_rigid_motion_invariance():
    a = quiet_interpret("F(1)[&(40)F(2)Leaf]/(70)F(1)Leaf").leaves
    b = quiet_interpret("@M(3,4,5)@R(0,1,0,1,0,0)F(1)[&(40)F(2)Leaf]/(70)F(1)Leaf").leaves
    # the second run starts from the frame H=(0,1,0), L=U x H=(0,0,1), U=(1,0,0) at (3,4,5)
    rot = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]]) @ np.linalg.inv(
        np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
    for x, y in zip(a, b):
        np.testing.assert_allclose(rot @ x.position + [3, 4, 5], y.position, atol=1e-9)
        np.testing.assert_allclose(rot @ x.heading, y.heading, atol=1e-9)
        np.testing.assert_allclose(rot @ x.up, y.up, atol=1e-9)


# ----------------------------------------------------------------------------- LSystem

def test_lsystem_rules_decomposition_and_interpretation():
    lsys = LSystem([("A", 2)], derivation_length=3, names=["Seg"])
    lsys.production("A")(lambda n: None if n == 0 else [("Seg", 1.0), "[+", ("A", n - 1), "]"])
    lsys.decomposition("Seg")(lambda l: "F(0.5)F(0.5)")
    lsys.interpretation("A")(lambda n: [("Leaf", n)])
    derived = lsys.derive()
    assert format_lstring(derived) == "F(0.5)F(0.5)[+F(0.5)F(0.5)[+A(0)]]"
    leaves = lsys.interpret().leaves
    assert len(leaves) == 1 and leaves[0].index == 8 and leaves[0].args == (0,)
    assert len(lsys.interpret().stems) == 4
    assert lsys.derive(0) == [Module("A", (2,))]


def test_python_lsystem_reads_lpy_aliases_as_their_canonical_modules():
    """A .py L-system took L-Py's second names (MoveTo, SB/EB, Left...) literally: its string
    printed MoveTo(...) where L-Py prints @M(...), and what compares names (the plants of a
    canopy) missed them. They are the canonical modules, as in an .lpy model."""
    lsys = LSystem([("SB",), ("MoveTo", 1, 2, 0), ("Left", 30), "A", ("EB",), "RollL(3)"],
                   derivation_length=1, names={"A"})
    lsys.production("Left")(lambda a: [("Right", a + 1), Module("SetHead", (0, 0, 1))])
    assert format_lstring(lsys.derive()) == "[@M(1,2,0)-(31)@R(0,0,1)A]/(3)"
    assert [m.name for m in lsys.axiom] == ["[", "@M", "+", "A", "]", "/"]
    # declared or not, as in L-Py (declaring a predefined name gives its module)
    assert format_lstring(LSystem([("Left", 30)], names={"Left"}).derive()) == "+(30)"
    both = LSystem("A", productions={"Left": "F", "+": "f"})
    with pytest.raises(LSystemError, match="rules for both 'Left' and '\\+'"):
        both.derive()


def test_lsystem_rejects_bad_replacements():
    lsys = LSystem("A", derivation_length=1)
    lsys.production("A")(lambda: 3.5)
    with pytest.raises(LSystemError, match="production rule for A"):
        lsys.derive()
    lsys.production("A")(lambda: "[F")
    with pytest.raises(LSystemError, match="never closed"):
        lsys.derive()

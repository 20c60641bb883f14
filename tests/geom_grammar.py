"""A strict checker of PlantGL's ``.geom`` grammar, for tests (independent of leafsurf's reader).

It follows ``scne_scanner.l`` and ``scne_parser.y`` of openalea/plantgl (see
../shared/plantgl-formats/FACTS.md): keywords are their own tokens (so an object named like a
keyword, or with a '-', is a syntax error, as in PlantGL), numbers carry no sign (unary minus is
an operator), ``Index3`` holds exactly three unsigned integers, ``Color3`` is ``<r,g,b>`` of
0-255 integers, a grey integer or a colour name, names must be declared *before* they are
referred to, and no name may be declared twice (one symbol table). Field names and value kinds
are checked for the types leafsurf writes or reads (TriangleSet, Material, Shape, Translated,
Scaled, Oriented, AxisRotated, BezierPatch); other types' fields are parsed generically.

>>> f = parse("TriangleSet t { PointList [<0,0,0>,<1,0,0>,<0,-1,1e-07>] IndexList [[0,1,2]] }")
>>> f.objects[0].fields["PointList"][2], f.warnings
((0.0, -1.0, 1e-07), [])
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

__all__ = ["parse", "parse_file", "GeomSyntaxError", "Node", "Ref", "GeomFile"]

TYPES = set("""Shape Inline AmapSymbol AsymmetricHull AxisRotated BezierCurve BezierCurve2D
BezierPatch Box Cone Cylinder Disc ElevationGrid EulerRotated ExtrudedHull Extrusion FaceSet
Frustum Group IFS NurbsCurve NurbsCurve2D NurbsPatch Oriented Paraboloid PointSet PointSet2D
Polyline Polyline2D QuadSet Revolution Swung Scaled ScreenProjected Sphere Tapered Translated
TriangleSet Text Font Material MonoSpectral MultiSpectral Texture2D Texture2DTransformation
ImageTexture""".split())
APPEARANCES = {"Material", "MonoSpectral", "MultiSpectral", "Texture2D", "ImageTexture"}
COLORS = {"Black", "White", "Red", "Green", "Blue", "Cyan", "Magenta", "Yellow"}
FIELDS = set("""Appearance Geometry Scene Angle AngleList Axis Azimuth BaseRadius BaseColor
BBoxCenter BBoxSize Bold Bottom BottomShape CCW CrossSection CtrlPointList CtrlPointMatrix
ColorList ColorIndexList ColorPerVertex Degree Depth GeometryList Elevation Family FileName
Filename FontStyle Height HeightList Horizontal Id Image IndexList InitialNormal Italic KnotList
KeepAspectRatio Mipmaping NegXHeight NegXRadius NegYHeight NegYRadius NormalList NormalIndexList
NormalPerVertex Orientation ParentId PointList Position PosXHeight PosXRadius PosYHeight
PosYRadius Primary Primitive Profile ProfileList Radius RepeatS RepeatT RotationCenter
RotationAngle Roll Scale ScreenCoordinates Secondary ShapeFactor Size Skeleton Slices Stacks
Stride String Solid Taper Top TopShape TopRadius Transfo Transformation TransfoList Translation
TexCoordList TexCoordIndexList UDegree UKnotList UStride VDegree Vertical VKnotList VStride
XSpacing YSpacing Width Ambient Diffuse Emission Filter Reflectance Shininess Specular
Transmittance Transparency AxisRotation EulerRotation BaseOrientation""".split())
KEYWORDS = TYPES | COLORS | FIELDS | {"True", "False", "Pi", "OX", "OY", "OZ"}

_GEOM_FIELD = {"Geometry": "geometry"}
#: value kinds of the fields of the types checked strictly
SCHEMA: dict[str, dict[str, str]] = {
    "TriangleSet": {"PointList": "vec3[]", "IndexList": "index3[]", "NormalPerVertex": "bool",
                    "NormalList": "vec3[]", "NormalIndexList": "index3[]",
                    "ColorPerVertex": "bool", "ColorList": "color4[]",
                    "ColorIndexList": "index3[]", "TexCoordList": "vec2[]",
                    "TexCoordIndexList": "index3[]", "CCW": "bool", "Solid": "bool",
                    "Skeleton": "geometry"},
    "Material": {"Ambient": "color3", "Diffuse": "real", "Specular": "color3",
                 "Emission": "color3", "Shininess": "real", "Transparency": "real"},
    "Shape": {"Id": "uint", "ParentId": "uint", "Geometry": "geometry",
              "Appearance": "appearance"},
    "Translated": {"Translation": "vec3", **_GEOM_FIELD},
    "Scaled": {"Scale": "vec3", **_GEOM_FIELD},
    "Oriented": {"Primary": "vec3", "Secondary": "vec3", **_GEOM_FIELD},
    "AxisRotated": {"Axis": "vec3", "Angle": "real", **_GEOM_FIELD},
    "BezierPatch": {"UDegree": "uint", "VDegree": "uint", "UStride": "uint", "VStride": "uint",
                    "CCW": "bool", "CtrlPointMatrix": "vecmatrix"},
}


class GeomSyntaxError(ValueError):
    """The text is not valid PlantGL .geom (message gives the line)."""


@dataclass
class Ref:
    name: str
    target: "Node"


@dataclass
class Node:
    type: str
    name: str | None
    fields: dict[str, Any] = field(default_factory=dict)
    line: int = 0


@dataclass
class GeomFile:
    objects: list[Node]
    symbols: dict[str, Node]
    warnings: list[str]


_SCAN = re.compile(r"""
    (?P<block>\(\#) | (?P<comment>\#[^\n]*) | (?P<nl>\n) | (?P<ws>[ \t\r]+)
  | (?P<real>[0-9]*\.[0-9]+(?:[eE][-+]?[0-9]+)? | [0-9]+\.?[eE][-+]?[0-9]+ | [0-9]+\.)
  | (?P<int>[0-9]+)
  | (?P<word>[a-zA-Z_][0-9a-zA-Z_]*)
  | (?P<file>"[^"\t\n]*")
  | (?P<punct>[?,;{}\[\]<>()"+\-*/])
""", re.VERBOSE)


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out, pos, line = [], 0, 1
    while pos < len(text):
        m = _SCAN.match(text, pos)
        if not m:
            raise GeomSyntaxError(f"line {line}: unmatched character {text[pos]!r}")
        kind, tok = m.lastgroup, m.group()
        if kind == "block":                    # (# ... #), where #) is one or more '#' then ')'
            end = re.compile(r"#+\)").search(text, m.end())
            if not end:
                raise GeomSyntaxError(f"line {line}: unexpected end in comment")
            tok, pos = text[pos:end.end()], end.end()
        else:
            pos = m.end()
        if kind == "word":
            kind = "keyword" if tok in KEYWORDS else "name"
        if kind not in ("block", "comment", "nl", "ws"):
            out.append((kind, tok, line))
        line += tok.count("\n")
    return out


class _Parser:
    def __init__(self, text: str):
        self.toks = _tokens(text)
        self.i = 0
        self.symbols: dict[str, Node] = {}
        self.warnings: list[str] = []

    # tokens
    def peek(self, k=0):
        j = self.i + k
        if j < len(self.toks):
            return self.toks[j]
        return ("eof", "", self.toks[-1][2] if self.toks else 1)

    def fail(self, msg):
        raise GeomSyntaxError(f"line {self.peek()[2]}: {msg}, at {self.peek()[1]!r}")

    def expect(self, text):
        if self.peek()[:2] != ("punct", text):
            self.fail(f"expected {text!r}")
        self.i += 1

    # file and objects
    def file(self) -> GeomFile:
        objects = []
        while self.peek()[0] != "eof":
            node = self.object()
            if node.name is None and node.type != "Shape":
                self.warnings.append(f"line {node.line}: Object is unnamed, cannot record it "
                                     f"({node.type})")
            objects.append(node)
        return GeomFile(objects, self.symbols, self.warnings)

    def object(self) -> Node:
        kind, typ, line = self.peek()
        if kind != "keyword" or typ not in TYPES:
            self.fail("expected an object type")
        self.i += 1
        name = None
        if self.peek()[0] == "name":
            name = self.peek()[1]
            self.i += 1
        elif self.peek()[1] != "{":
            self.fail("expected a name or '{' (names are [a-zA-Z_][0-9a-zA-Z_]*, not keywords)")
        self.expect("{")
        node = Node(typ, name, {}, line)
        if typ == "Shape" and self.peek()[0] == "name":        # Shape { geom [, app] }
            node.fields["Geometry"] = self.ref("geometry")
            if self.peek()[1] == ",":
                self.i += 1
                node.fields["Appearance"] = self.ref("appearance")
        else:
            schema = SCHEMA.get(typ)
            while self.peek()[1] != "}":
                kind, fname, _ = self.peek()
                if kind != "keyword" or fname not in FIELDS:
                    self.fail(f"expected a field of {typ}")
                if schema is not None and fname not in schema:
                    self.fail(f"{typ} has no field {fname}")
                if fname in node.fields:
                    self.fail(f"field {fname} initialized twice")
                self.i += 1
                node.fields[fname] = self.value(schema[fname] if schema else "any")
        self.expect("}")
        if name is not None:
            if name in self.symbols:
                raise GeomSyntaxError(f"line {line}: object {name!r} already declared")
            self.symbols[name] = node
        return node

    def ref(self, category: str) -> Ref:
        kind, name, line = self.peek()
        if kind != "name":
            self.fail(f"expected the name of a declared {category}")
        if name not in self.symbols:
            raise GeomSyntaxError(f"line {line}: undeclared object {name!r}")
        target = self.symbols[name]
        is_app = target.type in APPEARANCES
        if (category == "appearance") != is_app:
            raise GeomSyntaxError(f"line {line}: {name!r} is a {target.type}, not a {category}")
        self.i += 1
        return Ref(name, target)

    # values
    def value(self, kind: str):
        tok = self.peek()
        if kind == "geometry":
            if tok[0] == "name":
                return self.ref("geometry")
            node = self.object()
            if node.type in APPEARANCES or node.type == "Shape":
                self.fail(f"{node.type} is not a geometry")
            return node
        if kind == "appearance":
            if tok[0] == "name":
                return self.ref("appearance")
            if tok[1] in APPEARANCES:
                return self.object()
            return self.color(3)
        if kind == "bool":
            if tok[1] not in ("True", "False"):
                self.fail("expected True or False")
            self.i += 1
            return tok[1] == "True"
        if kind == "uint":
            return self.uint()
        if kind == "real":
            return self.real()
        if kind == "color3":
            return self.color(3)
        if kind.startswith("vec") and not kind.endswith("]") and kind != "vecmatrix":
            return self.vector(int(kind[3]))
        if kind.endswith("[]"):
            item = kind[:-2]
            parse = {"vec3": lambda: self.vector(3), "vec2": lambda: self.vector(2),
                     "index3": self.index3, "color4": lambda: self.color(4)}[item]
            return self.array(parse)
        if kind == "vecmatrix":
            rows = self.array(lambda: self.array(self.vector))
            dims = {len(v) for row in rows for v in row}
            if len(dims) != 1 or dims - {3, 4} or len({len(r) for r in rows}) != 1:
                self.fail("a control point matrix needs rows of equal length of Vector3 or Vector4")
            return rows
        return self.any()

    def any(self):
        kind, tok, _ = self.peek()
        if tok == "<":
            return self.vector()
        if tok == "[":
            return self.array(self.any)
        if tok in ("True", "False"):
            self.i += 1
            return tok == "True"
        if tok in COLORS:
            self.i += 1
            return tok
        if kind == "file":
            self.i += 1
            return tok[1:-1]
        if tok in TYPES:
            return self.object()
        if kind == "name":
            return self.ref("appearance" if self.symbols.get(tok, Node("", "")).type
                            in APPEARANCES else "geometry")
        return self.real()

    def array(self, item):
        self.expect("[")
        if self.peek()[1] == "]":
            self.fail("arrays cannot be empty")
        out = [item()]
        while self.peek()[1] == ",":
            self.i += 1
            out.append(item())
        self.expect("]")
        return out

    def vector(self, dim: int | None = None):
        if self.peek()[1] in ("OX", "OY", "OZ") and dim in (None, 3):
            tok = self.peek()[1]
            self.i += 1
            return {"OX": (1.0, 0.0, 0.0), "OY": (0.0, 1.0, 0.0), "OZ": (0.0, 0.0, 1.0)}[tok]
        self.expect("<")
        out = [self.real()]
        while self.peek()[1] == ",":
            self.i += 1
            out.append(self.real())
        self.expect(">")
        if (dim is not None and len(out) != dim) or not 2 <= len(out) <= 4:
            self.fail(f"expected a Vector{dim or '2-4'}, got {len(out)} components")
        return tuple(out)

    def index3(self):
        self.expect("[")
        out = [self.uint()]
        for _ in range(2):
            self.expect(",")
            out.append(self.uint())
        self.expect("]")
        return tuple(out)

    def uint(self) -> int:
        kind, tok, _ = self.peek()
        if kind != "int":
            self.fail("expected an unsigned integer")
        self.i += 1
        return int(tok)

    def color(self, n: int):
        kind, tok, _ = self.peek()
        if tok in COLORS:
            self.i += 1
            return tok
        if tok == "<":
            self.i += 1
            out = [self.uchar()]
            for _ in range(n - 1):
                self.expect(",")
                out.append(self.uchar())
            self.expect(">")
            return tuple(out)
        return self.uchar()

    def uchar(self) -> int:
        v = self.integer()
        if not 0 <= v <= 255:
            self.fail(f"colour component {v} is not in 0-255")
        return v

    # Integer: + - * / of unsigned ints, unary signs, parentheses
    def integer(self) -> int:
        v = self._iterm()
        while self.peek()[1] in ("+", "-"):
            op = self.peek()[1]
            self.i += 1
            r = self._iterm()
            v = v + r if op == "+" else v - r
        return v

    def _iterm(self) -> int:
        v = self._ifactor()
        while self.peek()[1] in ("*", "/"):
            op = self.peek()[1]
            self.i += 1
            r = self._ifactor()
            v = v * r if op == "*" else int(v / r)
        return v

    def _ifactor(self) -> int:
        kind, tok, _ = self.peek()
        if tok in ("-", "+"):
            self.i += 1
            return -self._ifactor() if tok == "-" else self._ifactor()
        if tok == "(":
            self.i += 1
            v = self.integer()
            self.expect(")")
            return v
        return self.uint()

    # Real: RealAtom (uint, real, Pi = 180) with + - * /, unary signs, parentheses
    def real(self) -> float:
        v = self._rterm()
        while self.peek()[1] in ("+", "-"):
            op = self.peek()[1]
            self.i += 1
            r = self._rterm()
            v = v + r if op == "+" else v - r
        return v

    def _rterm(self) -> float:
        v = self._rfactor()
        while self.peek()[1] in ("*", "/"):
            op = self.peek()[1]
            self.i += 1
            r = self._rfactor()
            v = v * r if op == "*" else v / r
        return v

    def _rfactor(self) -> float:
        kind, tok, _ = self.peek()
        if tok in ("-", "+"):
            self.i += 1
            return -self._rfactor() if tok == "-" else self._rfactor()
        if tok == "(":
            self.i += 1
            v = self.real()
            self.expect(")")
            return v
        if tok == "Pi":
            self.i += 1
            return 180.0
        if kind in ("int", "real"):
            self.i += 1
            return float(tok)
        self.fail("expected a real number")


def parse(text: str) -> GeomFile:
    """Parse .geom text strictly; raise GeomSyntaxError on the first error."""
    return _Parser(text).file()


def parse_file(path) -> GeomFile:
    with open(path, encoding="utf-8") as fh:
        return parse(fh.read())

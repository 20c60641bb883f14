"""PlantGL's text scene format ``.geom``: a writer and a reader, with no PlantGL needed.

The writer follows PlantGL's ``Printer`` layout (geometry, then material, then shape, per
shape) but writes floats with enough digits to round-trip exactly (PlantGL itself prints 6
significant digits). The reader parses the generic syntax of ``scne_parser.y`` (objects
``Type Name { Field value ... }``, vectors ``<..>``, arrays ``[..]``, comments ``#`` and
``(# .. #)``, references by name, nested unnamed objects, arithmetic on reals) and returns the
TriangleSets of the scene's shapes, with Translated / Scaled / Oriented / AxisRotated applied.

Examples
--------
>>> import os, tempfile, trimesh
>>> box = trimesh.creation.box()
>>> path = os.path.join(tempfile.mkdtemp(), "box.geom")
>>> _ = write_geom(path, [SceneItem("my-box", box, id=7)])
>>> (shape,) = read_geom(path)
>>> shape.name, shape.id, bool((shape.points == box.vertices).all())
('my_box', 7, True)
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, NamedTuple

import numpy as np

from .._atomic import atomic_write
from .._errors import FormatError
from . import Items, SceneItem, as_items, mesh_arrays, unique_names

__all__ = ["write_geom", "read_geom", "GeomShape", "GeomMaterial", "format_geom",
           "plantgl_names", "color_to_material", "PLANTGL_KEYWORDS"]

# --- the language ------------------------------------------------------------------------------

#: object types of ``scne_scanner.l``
OBJECT_TYPES = frozenset("""
    Shape Inline AmapSymbol AsymmetricHull AxisRotated BezierCurve BezierCurve2D BezierPatch Box
    Cone Cylinder Disc ElevationGrid EulerRotated ExtrudedHull Extrusion FaceSet Frustum Group IFS
    NurbsCurve NurbsCurve2D NurbsPatch Oriented Paraboloid PointSet PointSet2D Polyline Polyline2D
    QuadSet Revolution Swung Scaled ScreenProjected Sphere Tapered Translated TriangleSet Text Font
    Material MonoSpectral MultiSpectral Texture2D Texture2DTransformation ImageTexture
    AxisRotation EulerRotation BaseOrientation Transfo Transformation""".split())

#: Color3 names and their values
COLOR_NAMES = {"Black": (0, 0, 0), "White": (255, 255, 255), "Red": (255, 0, 0),
               "Green": (0, 255, 0), "Blue": (0, 0, 255), "Cyan": (0, 255, 255),
               "Magenta": (255, 0, 255), "Yellow": (255, 255, 0)}

#: every word ``scne_scanner.l`` turns into a keyword token: an object named like one of these
#: cannot be parsed, so the writer never uses them as names.
PLANTGL_KEYWORDS = OBJECT_TYPES | frozenset(COLOR_NAMES) | frozenset("""
    Appearance Geometry Scene Angle AngleList Axis Azimuth BaseRadius BaseColor BBoxCenter
    BBoxSize Bold Bottom BottomShape CCW CrossSection CtrlPointList CtrlPointMatrix ColorList
    ColorIndexList ColorPerVertex Degree Depth GeometryList Elevation Family FileName Filename
    FontStyle Height HeightList Horizontal Id Image IndexList InitialNormal Italic KnotList
    KeepAspectRatio Mipmaping NegXHeight NegXRadius NegYHeight NegYRadius NormalList
    NormalIndexList NormalPerVertex Orientation ParentId PointList Position PosXHeight PosXRadius
    PosYHeight PosYRadius Primary Primitive Profile ProfileList Radius RepeatS RepeatT
    RotationCenter RotationAngle Roll Scale ScreenCoordinates Secondary ShapeFactor Size Skeleton
    Slices Stacks Stride String Solid Taper Top TopShape TopRadius TransfoList Translation
    TexCoordList TexCoordIndexList UDegree UKnotList UStride VDegree Vertical VKnotList VStride
    XSpacing YSpacing Width Ambient Diffuse Emission Filter Reflectance Shininess Specular
    Transmittance Transparency True False Pi OX OY OZ""".split())

#: PlantGL's Material defaults (``scenegraph/appearance/material.cpp``)
DEFAULT_AMBIENT = (80, 80, 80)
DEFAULT_DIFFUSE = 2.0


class GeomMaterial(NamedTuple):
    """A PlantGL Material: ``ambient`` (3,) int 0-255, ``diffuse`` a factor on ambient."""

    name: str | None
    ambient: tuple[int, int, int]
    diffuse: float


class GeomShape(NamedTuple):
    """One shape read from a ``.geom`` file, in the file's world frame.

    Attributes
    ----------
    name : str
        The Shape's name (the geometry's name for an unnamed Shape or a shapeless file).
    points : (n, 3) float
    triangles : (m, 3) int
    normals : (n, 3) float or None
        Per-vertex normals if the TriangleSet has them (not re-indexed): as written in the
        file, re-normalized only when a transform was applied. (PlantGL normalizes them.)
    uvs : (n, 2) float or None
        Per-vertex texture coordinates if present (not re-indexed).
    material : GeomMaterial or None
        None for appearances other than a Material.
    id : int or None
    """

    name: str
    points: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None
    uvs: np.ndarray | None
    material: GeomMaterial | None
    id: int | None


# --- writing -----------------------------------------------------------------------------------

def _float_formatter(precision: int | None):
    if precision is None:
        return repr                  # the shortest text that round-trips a double (<= 17 digits)
    if not 1 <= int(precision) <= 17:
        raise ValueError(f"precision: expected None or an int in [1, 17], got {precision!r}")
    spec = f".{int(precision)}g"
    return lambda x: format(x, spec)


def _array_block(field: str, rows: list[str]) -> list[str]:
    body = ", \n".join("        " + r for r in rows)
    return [f"    {field} [ ", body, "    ]"]


def color_to_material(color) -> tuple[tuple[int, int, int], float]:
    """Linear RGB in [0, 1] -> PlantGL ``(Ambient 0-255 ints, Diffuse factor)``.

    Diffuse is 1, so the diffuse colour equals the ambient one (PlantGL's default is 2).
    """
    ambient = tuple(int(round(255 * min(max(float(c), 0.0), 1.0))) for c in color)
    return ambient, 1.0


def plantgl_names(names: list[str]) -> list[tuple[str, str, str]]:
    """``(shape, geometry, material)`` names for shapes called ``names``: identifiers, never a
    PlantGL keyword, unique together (PlantGL has one symbol table for all objects).

    Examples
    --------
    >>> plantgl_names(["leaf-1", "leaf_1", "Shape"])[1:]  # doctest: +NORMALIZE_WHITESPACE
    [('leaf_1_2', 'leaf_1_2_mesh', 'leaf_1_2_material'),
     ('Shape_', 'Shape__mesh', 'Shape__material')]
    """
    taken: set[str] = set()
    shapes = unique_names(names, reserved=PLANTGL_KEYWORDS, taken=taken)
    out = []
    for s in shapes:
        g, m = unique_names([s + "_mesh", s + "_material"], reserved=PLANTGL_KEYWORDS, taken=taken)
        out.append((s, g, m))
    return out


def format_geom(items: Items, *, precision: int | None = None) -> str:
    """The ``.geom`` text for ``items`` (see :func:`write_geom`)."""
    items = as_items(items)
    fmt = _float_formatter(precision)
    digits = "exact (repr)" if precision is None else f"with {precision} significant digits"
    lines = [f"# PlantGL scene written by leafsurf.export.geom: {len(items)} shape(s), "
             f"floats {digits}.", ""]
    names = plantgl_names([it.name for it in items])
    for i, (item, (sname, gname, mname)) in enumerate(zip(items, names)):
        arr = mesh_arrays(item.mesh, f"items[{i}].mesh")
        vec = lambda row: "<" + ",".join(fmt(x) for x in row) + ">"
        lines.append(f"TriangleSet {gname} {{ ")
        lines += _array_block("PointList", [vec(p) for p in arr.points.tolist()])
        lines += _array_block("IndexList", ["[" + ",".join(map(str, t)) + "]"
                                            for t in arr.triangles.tolist()])
        lines += _array_block("NormalList", [vec(n) for n in arr.normals.tolist()])
        if arr.uvs is not None:
            lines += _array_block("TexCoordList", [vec(t) for t in arr.uvs.tolist()])
        lines += ["}", "", ""]
        ambient, diffuse = color_to_material(item.color)
        lines += [f"Material {mname} {{ ", "    Ambient <{},{},{}>".format(*ambient),
                  f"    Diffuse {fmt(diffuse)}", "}", "", ""]
        lines += [f"Shape {sname} {{ ", f"    Id  {item.id}", f"    Geometry  {gname}",
                  f"    Appearance  {mname}", "}", "", ""]
    return "\n".join(lines)


def write_geom(path: str | os.PathLike, items: Items, *, precision: int | None = None) -> Path:
    """Write leaf meshes as a PlantGL text scene.

    Per item: a named ``TriangleSet`` (PointList, IndexList, NormalList, TexCoordList if the
    mesh has UVs; CCW True and Solid False are PlantGL's defaults and left out), a ``Material``
    (``Ambient`` = colour as 0-255 ints, ``Diffuse 1``) and ``Shape NAME { Id n Geometry g
    Appearance m }``. Names are sanitized to ``[a-zA-Z_][0-9a-zA-Z_]*``, never a PlantGL keyword,
    and unique across the file (PlantGL has one symbol table; a '-' in a name crashes it):
    shape ``NAME``, geometry ``NAME_mesh``, material ``NAME_material``.

    Parameters
    ----------
    path : str or path-like
        Target file, written atomically.
    items : trimesh.Trimesh, SceneItem or sequence of them
        Coordinates in scene units, written as they are.
    precision : int or None
        Significant digits for floats; None (default) writes each double's shortest exact
        representation, so reading back gives the same bits. PlantGL's own writer uses 6.

    Returns
    -------
    pathlib.Path
    """
    text = format_geom(items, precision=precision)
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


# --- reading: tokens ---------------------------------------------------------------------------

_TOKEN = re.compile(r"""
    (?P<ws>[ \t\r\n]+)
  | (?P<block>\(\#)
  | (?P<line>\#[^\n]*)
  | (?P<cmd>:[A-Za-z]+)
  | (?P<number>(?:[0-9]*\.[0-9]+|[0-9]+\.?)(?:[eE][-+]?[0-9]+)?)
  | (?P<name>[a-zA-Z_][0-9a-zA-Z_]*)
  | (?P<string>"[^"\t\n]*")
  | (?P<punct>[{}\[\]<>(),;+\-*/])
""", re.VERBOSE)


class _Tok(NamedTuple):
    kind: str
    text: str
    line: int


def _tokenize(text: str, path: str) -> list[_Tok]:
    toks, pos, line = [], 0, 1
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise FormatError(f"{path}, line {line}: unexpected character {text[pos]!r}")
        kind, tok = m.lastgroup, m.group()
        if kind == "block":
            end = text.find("#)", m.end())
            if end < 0:
                raise FormatError(f"{path}, line {line}: unterminated (# comment")
            tok = text[pos:end + 2]
            pos = end + 2
        else:
            pos = m.end()
        if kind == "cmd":
            raise FormatError(f"{path}, line {line}: commands such as {tok} are not supported")
        if kind not in ("ws", "block", "line"):
            toks.append(_Tok(kind, tok, line))
        line += tok.count("\n")
    return toks


# --- reading: syntax ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Obj:
    type: str
    name: str | None
    fields: dict
    short: list                    # ``Shape { geom, mat }``


@dataclass(frozen=True)
class _Ref:
    name: str


class _Parser:
    def __init__(self, toks: list[_Tok], path: str):
        self.toks, self.i, self.path = toks, 0, path

    def error(self, msg: str):
        line = self.toks[min(self.i, len(self.toks) - 1)].line if self.toks else 1
        return FormatError(f"{self.path}, line {line}: {msg}")

    def peek(self, k: int = 0) -> _Tok | None:
        j = self.i + k
        return self.toks[j] if j < len(self.toks) else None

    def take(self, text: str | None = None, kind: str | None = None) -> _Tok:
        tok = self.peek()
        if tok is None:
            raise self.error(f"unexpected end of file (expected {text or kind})")
        if (text is not None and tok.text != text) or (kind is not None and tok.kind != kind):
            raise self.error(f"expected {text or kind}, got {tok.text!r}")
        self.i += 1
        return tok

    def file(self) -> list[_Obj]:
        objs = []
        while self.peek() is not None:
            objs.append(self.obj())
        return objs

    def obj(self) -> _Obj:
        typ = self.take(kind="name").text
        if typ not in OBJECT_TYPES:
            raise self.error(f"unknown object type {typ!r}")
        name = None
        if self.peek() is not None and self.peek().kind == "name":
            name = self.take().text
        self.take("{")
        fields, short = {}, []
        nxt = self.peek(1)
        if (typ == "Shape" and self.peek() is not None and self.peek().kind == "name"
                and self.peek().text not in PLANTGL_KEYWORDS
                and nxt is not None and nxt.text in (",", "}")):
            short.append(_Ref(self.take().text))
            if self.peek() is not None and self.peek().text == ",":
                self.take(",")
                short.append(_Ref(self.take(kind="name").text))
        while self.peek() is not None and self.peek().text != "}":
            field = self.take(kind="name").text
            if field in fields:
                raise self.error(f"field {field} given twice")
            fields[field] = self.value()
        self.take("}")
        return _Obj(typ, name, fields, short)

    def value(self) -> Any:
        tok = self.peek()
        if tok is None:
            raise self.error("unexpected end of file (expected a value)")
        if tok.text == "<":
            self.take("<")
            vals = [self.expr()]
            while self.peek() is not None and self.peek().text == ",":
                self.take(",")
                vals.append(self.expr())
            self.take(">")
            return tuple(vals)
        if tok.text == "[":
            self.take("[")
            vals = [self.value()]
            while self.peek() is not None and self.peek().text == ",":
                self.take(",")
                vals.append(self.value())
            self.take("]")
            return vals
        if tok.kind == "string":
            self.take()
            return tok.text[1:-1]
        if tok.kind == "name":
            if tok.text in OBJECT_TYPES:
                return self.obj()
            if tok.text in ("True", "False"):
                self.take()
                return tok.text == "True"
            if tok.text in COLOR_NAMES:
                self.take()
                return COLOR_NAMES[tok.text]
            if tok.text in ("OX", "OY", "OZ"):
                self.take()
                return {"OX": (1, 0, 0), "OY": (0, 1, 0), "OZ": (0, 0, 1)}[tok.text]
            if tok.text != "Pi":
                self.take()
                return _Ref(tok.text)
        return self.expr()

    # reals: + - * / with C precedence, unary signs, parentheses; Pi is 180 (degrees)
    def expr(self):
        val = self.term()
        while self.peek() is not None and self.peek().text in "+-":
            op, rhs = self.take().text, self.term()
            val = val + rhs if op == "+" else val - rhs
        return val

    def term(self):
        val = self.factor()
        while self.peek() is not None and self.peek().text in ("*", "/"):
            op, rhs = self.take().text, self.factor()
            if op == "*":
                val = val * rhs
            elif isinstance(val, int) and isinstance(rhs, int):
                val = int(val / rhs)
            else:
                val = val / rhs
        return val

    def factor(self):
        tok = self.take()
        if tok.text == "-":
            return -self.factor()
        if tok.text == "+":
            return self.factor()
        if tok.text == "(":
            val = self.expr()
            self.take(")")
            return val
        if tok.text == "Pi":
            return 180.0
        if tok.kind == "number":
            return int(tok.text) if tok.text.isdigit() else float(tok.text)
        self.i -= 1
        raise self.error(f"expected a number, got {tok.text!r}")


# --- reading: scene ----------------------------------------------------------------------------

_APPEARANCE_TYPES = frozenset({"Material", "MonoSpectral", "MultiSpectral", "Texture2D",
                               "ImageTexture"})


def _rotation(axis, angle_rad: float) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * k @ k


def _local_matrix(obj: _Obj) -> np.ndarray | None:
    """The 4x4 (column-vector) matrix of a transform node, or None if not supported."""
    m = np.eye(4)
    f = obj.fields
    if obj.type == "Translated":
        m[:3, 3] = f.get("Translation", (0, 0, 0))
    elif obj.type == "Scaled":
        s = f.get("Scale", (1, 1, 1))
        m[:3, :3] = np.diag([s] * 3 if np.isscalar(s) else s)
    elif obj.type == "Oriented":           # local X -> Primary, Y -> Secondary, Z -> P x S
        p = np.asarray(f.get("Primary", (1, 0, 0)), float)
        s = np.asarray(f.get("Secondary", (0, 1, 0)), float)
        p = p / np.linalg.norm(p)
        s = s - (s @ p) * p
        s = s / np.linalg.norm(s)
        m[:3, :3] = np.column_stack([p, s, np.cross(p, s)])
    elif obj.type == "AxisRotated":        # angle in degrees in the file
        m[:3, :3] = _rotation(f.get("Axis", (0, 0, 1)), math.radians(f.get("Angle", 0.0)))
    else:
        return None
    return m


class _Scene:
    def __init__(self, objs: list[_Obj], path: str):
        self.path = path
        self.symbols: dict[str, _Obj] = {}
        for o in objs:
            self._register(o)
        self.top = objs

    def _register(self, obj: _Obj):
        if obj.name is not None:
            if obj.name in self.symbols:
                raise FormatError(f"{self.path}: object {obj.name!r} declared twice")
            self.symbols[obj.name] = obj
        for v in obj.fields.values():
            for sub in _objects_in(v):
                self._register(sub)

    def resolve(self, value):
        if isinstance(value, _Ref):
            if value.name not in self.symbols:
                raise FormatError(f"{self.path}: undeclared object {value.name!r}")
            return self.symbols[value.name]
        return value

    def triangle_sets(self, geom, matrix: np.ndarray) -> Iterator[tuple[_Obj, np.ndarray]]:
        geom = self.resolve(geom)
        if not isinstance(geom, _Obj):
            return
        if geom.type == "TriangleSet":
            yield geom, matrix
        elif geom.type == "Group":
            for g in geom.fields.get("GeometryList", []):
                yield from self.triangle_sets(g, matrix)
        elif "Geometry" in geom.fields:
            local = _local_matrix(geom)
            if local is not None:
                yield from self.triangle_sets(geom.fields["Geometry"], matrix @ local)

    def material(self, app) -> GeomMaterial | None:
        app = self.resolve(app)
        if app is None:
            return GeomMaterial(None, DEFAULT_AMBIENT, DEFAULT_DIFFUSE)
        if isinstance(app, (tuple, int)):           # an inline Color3
            amb = (app,) * 3 if isinstance(app, int) else app
            return GeomMaterial(None, tuple(int(c) for c in amb), DEFAULT_DIFFUSE)
        if isinstance(app, _Obj) and app.type == "Material":
            amb = app.fields.get("Ambient", DEFAULT_AMBIENT)
            amb = (amb,) * 3 if isinstance(amb, int) else amb
            return GeomMaterial(app.name, tuple(int(c) for c in amb),
                                float(app.fields.get("Diffuse", DEFAULT_DIFFUSE)))
        return None


def _objects_in(value) -> Iterator[_Obj]:
    if isinstance(value, _Obj):
        yield value
    elif isinstance(value, list):
        for v in value:
            yield from _objects_in(v)


def _mesh_from(ts: _Obj, matrix: np.ndarray, path: str):
    f = ts.fields
    try:
        points = np.array(f["PointList"], dtype=np.float64).reshape(-1, 3)
        triangles = np.array(f["IndexList"], dtype=np.int64).reshape(-1, 3)
    except (KeyError, ValueError) as exc:
        raise FormatError(f"{path}: TriangleSet {ts.name!r}: bad or missing PointList/IndexList"
                          f" ({exc})") from None
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise FormatError(f"{path}: TriangleSet {ts.name!r}: index out of range")
    normals = uvs = None
    if ("NormalList" in f and f.get("NormalPerVertex", True)
            and f.get("NormalIndexList", f["IndexList"]) == f["IndexList"]):
        normals = np.array(f["NormalList"], dtype=np.float64).reshape(-1, 3)
        if len(normals) != len(points):
            normals = None
    if "TexCoordList" in f and f.get("TexCoordIndexList", f["IndexList"]) == f["IndexList"]:
        uvs = np.array(f["TexCoordList"], dtype=np.float64).reshape(-1, 2)
        if len(uvs) != len(points):
            uvs = None
    if not np.array_equal(matrix, np.eye(4)):
        lin = matrix[:3, :3]
        points = points @ lin.T + matrix[:3, 3]
        if normals is not None:                           # inverse transpose, row vectors
            normals = normals @ np.linalg.inv(lin)
            lengths = np.linalg.norm(normals, axis=1, keepdims=True)
            normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    if not f.get("CCW", True):
        triangles = triangles[:, ::-1].copy()
    return points, triangles, normals, uvs


def read_geom(path: str | os.PathLike) -> list[GeomShape]:
    """Read the TriangleSet shapes of a PlantGL text scene.

    As PlantGL does, a file with Shapes yields those Shapes (in file order), and a file with
    none yields each named top-level geometry with the default material. A shape's geometry
    may be a TriangleSet, a reference to one, or one under ``Translated``, ``Scaled``,
    ``Oriented``, ``AxisRotated`` or ``Group`` nodes; the transforms are applied (points, and
    normals by the inverse transpose). Shapes of other geometry (``BezierPatch``, ...) are left
    out. ``CCW False`` triangles are reversed so that all returned triangles are CCW.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    list of GeomShape
        ``(name, points, triangles, normals, uvs, material, id)`` tuples.

    Raises
    ------
    FormatError
        Syntax errors, unknown types, duplicate or undeclared names, bad arrays.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror})") from exc
    objs = _Parser(_tokenize(text, path), path).file()
    scene = _Scene(objs, path)
    shapes = [o for o in objs if o.type == "Shape"]
    if shapes:
        entries = []
        for o in shapes:
            geom = o.fields.get("Geometry", o.short[0] if o.short else None)
            app = o.fields.get("Appearance", o.short[1] if len(o.short) > 1 else None)
            entries.append((o.name, geom, app, o.fields.get("Id")))
    else:
        entries = [(o.name, o, None, None) for o in objs
                   if o.name is not None and o.type not in _APPEARANCE_TYPES]
    out = []
    for name, geom, app, sid in entries:
        for ts, matrix in scene.triangle_sets(geom, np.eye(4)):
            points, triangles, normals, uvs = _mesh_from(ts, matrix, path)
            out.append(GeomShape(name or ts.name or "", points, triangles, normals, uvs,
                                 scene.material(app), None if sid is None else int(sid)))
    return out

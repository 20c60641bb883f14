"""A plain-Python turtle that reproduces L-Py's (PlantGL's) interpretation of an L-string.

The turtle carries a position and an orthonormal frame of three unit vectors in world
coordinates: Heading (direction of growth), Left and Up, with ``heading x left = up``. It starts
at the origin with Heading (0,0,1), Up (1,0,0), Left (0,-1,0), width 0.1 and colour 1, like
``PglTurtle``. Angles are degrees; PlantGL converts them with its constant
``GEOM_RAD = 0.01745329252`` (not pi/180), which is what makes cos(60) come out as
0.4999999999970535 in L-Py: :data:`LPY_DEG_TO_RAD` does the same, and reproduces L-Py's frames
to about 1e-15.

Sign conventions (checked against L-Py 3.15.1 / PlantGL 3.21.2 runs in
``lpy-reference/*.reference.json``; all rotations right-handed):

===============  ===========================================================================
``+(a)`` ``-``   rotate Heading and Left by +a / -a about Up ("turn left" / "turn right")
``&(a)`` ``^``   rotate Heading and Up by +a / -a about Left ("pitch down" / "pitch up")
``/(a)`` ``\\``  rotate Left and Up by +a / -a about Heading ("roll left" / "roll right")
``|``            ``+(180)``
``[`` ``]``      push / pop the whole state (position, frame, width, colour)
``F(l[,r])``     draw a stem segment of length l (default ``step``) and move; the segment's
                 radius is the width, its top radius ``r`` (then the width becomes ``r``)
``f(l)``         move without drawing
``nF(l,dl[,r])`` ``F(dl)`` repeated ``int(l/dl)`` times, then the remainder; with ``r`` the
                 width goes linearly to ``r``
``@M(x,y,z)``    move to (missing coordinates are 0)
``@R(h[,u])``    ``@R(hx,hy,hz,ux,uy,uz)`` sets Heading and Up (Left = Up x Heading; Up is
                 re-orthogonalised, with a warning, if not orthogonal to Heading);
                 ``@R(hx,hy,hz)`` turns Heading onto h by the smallest rotation
``@v``           roll about Heading so that Left is horizontal: Left = Z x Heading (normed),
                 Up = Heading x Left
``@h``           rotate the frame about Heading x H' by the angle between Heading and its
                 horizontal projection H' (Heading ends horizontal)
``_`` ``!``      width + / - ``width_increment`` (1); with a parameter, set the width
``;`` ``,``      colour index + / - 1; with a parameter, set it. Out of [0, color_count) is
                 refused with a warning, as PlantGL does
===============  ===========================================================================

Modules the turtle does not know (``A``, ``Leaf``, user modules) leave it unchanged. Modules
that only draw (``@O``, ``@o``, ``@L``, ``Frame``, ``{``, ``}``, ``.``, ``@Gc``, ``@Ge``, ``?P``,
textures, ...) are ignored. Predefined modules that would change the frame or the step in ways
not verified against L-Py raise :class:`UnsupportedModuleError` rather than give silently wrong
frames: elasticity ``@Ts(e)`` with e > 0 (tropism), the scale modules ``@D``/``@Di``/``@Dd``,
guides and sweeps, ``iRollL``/``iRollR``, ``LineTo`` and friends, ``EulerAngles``, reflections,
``@2D``/``@3D``, ``@B``/``@b``, partial ``@v(alpha)`` with 0 < alpha < 1, ``nF`` with a
radius-variation function and ``SetColor(r,g,b)``; so is ``$``, which is L-Py 3's GetModule
(module capture), not cpfg's roll to vertical (L-Py's is ``@v``). ``@Tp`` (tropism
direction) and ``@Ts(0)`` are accepted: they have no effect while elasticity is 0.
"""

from __future__ import annotations

import contextlib
import re
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .errors import ModelFileError
from .lstring import MODULE_ALIASES, LSystemError, Module, as_modules

__all__ = [
    "LPY_DEG_TO_RAD",
    "GEOM_EPSILON",
    "DEFAULT_LEAF_MODULES",
    "UnsupportedModuleError",
    "ModelTurtleError",
    "TurtleModuleError",
    "model_turtle_error",
    "model_turtle_warnings",
    "model_warnings",
    "TurtleWarning",
    "LeafPlacement",
    "StemSegment",
    "Interpretation",
    "Turtle",
    "axis_rotation",
    "interpret",
]

#: PlantGL's degree-to-radian constant ``GEOM_RAD`` (``plantgl/math/util_math.h``). Using
#: ``pi/180`` instead changes the frames by up to ~1e-11 per rotation.
LPY_DEG_TO_RAD: float = 0.01745329252
#: PlantGL's small-length threshold, used for the same degenerate-case tests as PlantGL.
GEOM_EPSILON: float = 1e-10

#: Leaf modules recognised by default: ``Leaf`` and L-Py's surface modules ``~`` / ``surface``.
DEFAULT_LEAF_MODULES: Mapping[str, tuple[str, ...] | None] = {
    "Leaf": None, "~": None, "surface": None}

_INITIAL_HEADING = (0.0, 0.0, 1.0)
_INITIAL_LEFT = (0.0, -1.0, 0.0)
_INITIAL_UP = (1.0, 0.0, 0.0)
_VERTICAL = np.array([0.0, 0.0, 1.0])


class UnsupportedModuleError(LSystemError, NotImplementedError):
    """A predefined L-Py module whose effect on the turtle is not implemented (or not verified).

    Attributes
    ----------
    module : Module or None
        The module refused, as it was given (its name as written: ``Elasticity``, not
        ``@Ts``).
    module_index : int or None
        Its position in the string drawn.
    detail : str
        Why, without the module's name and position.
    """

    module: Module | None = None
    module_index: int | None = None

    @property
    def detail(self) -> str:
        return str(self.args[0] if self.args else "").split(": ", 1)[-1]


class ModelTurtleError(UnsupportedModuleError, ModelFileError):
    """:class:`UnsupportedModuleError` in a model's string, naming the model file (and the
    line where the module is written, when it can be known)."""


class TurtleModuleError(LSystemError):
    """A module the turtle cannot draw with the parameters it has: a parameter that is not a
    finite number, a null ``@R`` heading, a position past the floating-point range, a ``]``
    without its ``[``...

    Attributes
    ----------
    module : Module or None
        The module, as it was given.
    module_index : int or None
        Its position in the string drawn.
    detail : str
        What is wrong, without the module's name and position.
    """

    module: Module | None = None
    module_index: int | None = None
    detail: str = ""


def model_turtle_error(exc: UnsupportedModuleError | TurtleModuleError, path: str | None
                       ) -> ModelFileError:
    """The turtle's refusal ``exc`` of a module of model ``path``'s string: naming the model
    file, the module as the model writes it (``Elasticity(0.2)``, not L-Py's canonical
    ``@Ts(0.2)``), the line when one line of the model writes it, else its position in the
    derived string. A :class:`TurtleModuleError` (bad parameters) gives a
    :class:`~leafsurf.lsystem.errors.ModelFileError` ``MODEL[, line L]: module N (NAME):
    what``; an unsupported module a :class:`ModelTurtleError`."""
    if isinstance(exc, TurtleModuleError):
        module = exc.module
        if module is None:
            return ModelFileError(f"the turtle: {exc.detail or exc}", path, None)
        spelling, line = _written(module.name, path)
        shown = spelling + str(module)[len(module.name):]
        err = ModelFileError(f"module {exc.module_index} ({shown}): {exc.detail}", path, line)
        err.module, err.module_index = module, exc.module_index
        return err
    module = exc.module
    if module is None:
        return ModelTurtleError(f"a turtle module: {exc.detail}", path, None)
    spelling, line = _written(module.name, path)
    shown = spelling + str(module)[len(module.name):]
    where = f" (module {exc.module_index} of the derived string)" if line is None else ""
    err = ModelTurtleError(f"the turtle module {shown}{where}: {exc.detail}", path, line)
    err.module, err.module_index = module, exc.module_index
    return err


@contextlib.contextmanager
def model_warnings(path: str | None) -> Iterator[None]:
    """Within the block, the turtle's warnings (:class:`TurtleWarning`) are collected and,
    after it, issued again naming the model ``path``, once per kind of problem
    (:func:`model_turtle_warnings`); other warnings pass as they came."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TurtleWarning)
        yield
    turtle = [w for w in caught if isinstance(w.message, TurtleWarning)
              and w.message.module_index is not None]
    for w in caught:
        if not any(w is t for t in turtle):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for message in model_turtle_warnings([w.message for w in turtle], path):
        warnings.warn(TurtleWarning(message), stacklevel=3)


def model_turtle_warnings(caught: Sequence[TurtleWarning], path: str | None) -> list[str]:
    """The turtle's warnings ``caught`` while drawing model ``path``'s string, as messages
    naming it: ``MODEL[, line L]: module N (NAME): what``, the module as the model writes it
    and its line when one line writes it; one message per kind of problem (module and what,
    numbers aside), the first module's, with how many more there were."""
    groups: dict[tuple, list[TurtleWarning]] = {}
    for w in caught:
        name = None if w.module is None else w.module.name
        groups.setdefault((name, re.sub(r"[-+]?\d[\w.+-]*", "#", w.detail)), []).append(w)
    out = []
    for items in groups.values():
        w = items[0]
        where, line = path or "", None
        shown = ""
        if w.module is not None:
            spelling, line = _written(w.module.name, path)
            shown = f" ({spelling}{str(w.module)[len(w.module.name):]})"
        if where and line is not None:
            where += f", line {line}"
        more = (f" (and {len(items) - 1} more module{'s' if len(items) > 2 else ''} like it)"
                if len(items) > 1 else "")
        out.append((f"{where}: " if where else "")
                   + f"module {w.module_index}{shown}: {w.detail}{more}")
    return out


def _written(name: str, path: str | None) -> tuple[str, int | None]:
    """How the model file ``path`` writes the module ``name`` (its canonical name or one of
    L-Py's aliases of it) and the line, when that spelling is on one line only; else the
    spelling the file uses (``name`` if none or several) and None."""
    canonical = MODULE_ALIASES.get(name, name)
    spellings = [canonical] + [a for a, c in MODULE_ALIASES.items() if c == canonical]
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
    except (OSError, TypeError, UnicodeDecodeError):
        return name, None
    hits = []
    for spelling in spellings:
        pat = re.compile(r"(?<![\w@?])" + re.escape(spelling) + r"(?!\w)")
        hits.extend((spelling, k) for k, raw in enumerate(lines, 1)
                    if pat.search(raw.split("#", 1)[0]))
    if len(hits) == 1:
        return hits[0]
    spelled = {sp for sp, _ in hits}
    return (spelled.pop() if len(spelled) == 1 else name), None


class TurtleWarning(UserWarning):
    """The turtle refused an operation and went on, as PlantGL does (invalid width, colour,
    ...). Raised by the turtle with ``module``, ``module_index`` and ``detail`` attributes
    (what went wrong at which module); :func:`model_turtle_warnings` names the model."""

    module: Module | None = None
    module_index: int | None = None
    detail: str = ""


# ----------------------------------------------------------------------------- frame math

def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Right-handed rotation matrix about a unit ``axis`` by ``angle`` radians.

    Same expression as PlantGL's ``Matrix3::axisRotation`` (Rodrigues' formula), so results
    agree to rounding.

    Parameters
    ----------
    axis : (3,) float
        Unit vector.
    angle : float
        Radians; positive is counter-clockwise looking down ``axis`` towards the origin.

    Returns
    -------
    (3, 3) float
    """
    x, y, z = (float(v) for v in axis)
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    return np.array([
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ])


def _unit(v: np.ndarray) -> tuple[np.ndarray, float]:
    n = float(np.linalg.norm(v))
    return (v / n if n > 0 else v), n


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


# ----------------------------------------------------------------------------- outputs

@dataclass(frozen=True, eq=False)
class LeafPlacement:
    """Where and how the turtle places one leaf module.

    Attributes
    ----------
    position : (3,) float
        Turtle position, world coordinates (model units).
    heading, left, up : (3,) float
        Turtle frame, world unit vectors (``heading x left = up``).
    name : str
        Module name (``'Leaf'``, ``'~'``, ``'surface'``, ...).
    args : tuple
        Module parameters as in the L-string (for ``~``/``surface``: surface name, scale).
    params : dict or None
        ``args`` by name when a parameter-name spec was given for this module, else None.
    index : int
        Position of the module in the L-string, counting modules.
    width : float
        Turtle width (radius of the stem drawn by ``F``) at the leaf.
    color : int
        Turtle colour (material) index at the leaf.

    Notes
    -----
    L-Py draws a surface at this frame with local +X along Up, +Y along -Left and +Z along
    Heading (see :attr:`rotation`): a leaf template with its base at the origin, midrib along
    +Z and upper side facing +X lands as L-Py would draw it.
    """

    position: np.ndarray
    heading: np.ndarray
    left: np.ndarray
    up: np.ndarray
    name: str
    args: tuple
    params: dict | None
    index: int
    width: float
    color: int

    @cached_property
    def rotation(self) -> np.ndarray:
        """(3, 3) local-to-world rotation: columns Up, -Left, Heading (L-Py's surface mapping)."""
        return np.column_stack([self.up, -self.left, self.heading])

    @cached_property
    def matrix(self) -> np.ndarray:
        """(4, 4) local-to-world transform: :attr:`rotation` then translation to ``position``."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.position
        return m


@dataclass(frozen=True, eq=False)
class StemSegment:
    """One stem piece drawn by ``F`` (or one step of ``nF``): a cylinder or frustum.

    Attributes
    ----------
    start, end : (3,) float
        Axis end points, world coordinates.
    radius : float
        Radius at ``start`` (the turtle width, PlantGL's cylinder radius).
    top_radius : float
        Radius at ``end`` (``radius`` unless ``F(l, r)`` gave one).
    color : int
        Colour index.
    index : int
        Index of the module that drew it.
    """

    start: np.ndarray
    end: np.ndarray
    radius: float
    top_radius: float
    color: int
    index: int

    @property
    def length(self) -> float:
        """Segment length, model units."""
        return float(np.linalg.norm(self.end - self.start))


@dataclass(frozen=True)
class Interpretation:
    """Result of interpreting an L-string: the leaves placed and the stem segments drawn."""

    leaves: list[LeafPlacement] = field(default_factory=list)
    stems: list[StemSegment] = field(default_factory=list)


# ----------------------------------------------------------------------------- turtle

@dataclass
class _State:
    position: np.ndarray
    heading: np.ndarray
    left: np.ndarray
    up: np.ndarray
    width: float
    color: int
    elasticity: float = 0.0

    def copy(self) -> "_State":
        return _State(self.position.copy(), self.heading.copy(), self.left.copy(),
                      self.up.copy(), self.width, self.color, self.elasticity)


class Turtle:
    """PlantGL's turtle, as L-Py drives it, for the modules listed in :mod:`.turtle`.

    Parameters
    ----------
    step : float, default 1.0
        Length of ``F``/``f`` without a parameter (PlantGL ``default_step``).
    angle : float, default 60.0
        Degrees turned by ``+ - & ^ / \\`` without a parameter (``angle_increment``).
    width : float, default 0.1
        Initial width (stem radius).
    width_increment : float, default 1.0
        Change of width by ``_`` and ``!`` without a parameter.
    color : int, default 1
        Initial colour index.
    color_count : int, default 7
        Number of materials (``PglTurtle`` has 7 by default); ``;`` and ``,`` refuse indices
        outside ``[0, color_count)``.

    Attributes
    ----------
    position, heading, left, up : (3,) float
        Current position and frame, world coordinates.
    width : float
    color : int
    """

    def __init__(self, *, step: float = 1.0, angle: float = 60.0, width: float = 0.1,
                 width_increment: float = 1.0, color: int = 1, color_count: int = 7):
        self.step = abs(float(step))
        self.angle = abs(float(angle))
        self.width_increment = abs(float(width_increment))
        self.color_count = int(color_count)
        self._state = _State(np.zeros(3), np.array(_INITIAL_HEADING), np.array(_INITIAL_LEFT),
                             np.array(_INITIAL_UP), float(width), int(color))
        self._stack: list[_State] = []
        self.stems: list[StemSegment] = []
        self._index = -1
        self._module: Module | None = None

    # --- read access
    position = property(lambda self: self._state.position.copy())
    heading = property(lambda self: self._state.heading.copy())
    left = property(lambda self: self._state.left.copy())
    up = property(lambda self: self._state.up.copy())
    width = property(lambda self: self._state.width)
    color = property(lambda self: self._state.color)

    # --- structure
    def push(self) -> None:
        """Save the state (``[``)."""
        self._stack.append(self._state.copy())

    def pop(self) -> None:
        """Restore the last saved state (``]``)."""
        if not self._stack:
            raise LSystemError(f"']' at module {self._index} without a matching '['")
        self._state = self._stack.pop()

    # --- rotations (degrees)
    def _rotate(self, axis: np.ndarray, degrees: float, which: Sequence[str]) -> None:
        m = axis_rotation(axis, degrees * LPY_DEG_TO_RAD)
        for name in which:
            setattr(self._state, name, m @ getattr(self._state, name))

    def turn_left(self, degrees: float) -> None:
        """Rotate Heading and Left about Up by ``degrees`` (``+``)."""
        self._rotate(self._state.up.copy(), degrees, ("heading", "left"))

    def pitch_down(self, degrees: float) -> None:
        """Rotate Heading and Up about Left by ``degrees`` (``&``)."""
        self._rotate(self._state.left.copy(), degrees, ("heading", "up"))

    def roll_left(self, degrees: float) -> None:
        """Rotate Left and Up about Heading by ``degrees`` (``/``)."""
        self._rotate(self._state.heading.copy(), degrees, ("up", "left"))

    def transform(self, m: np.ndarray) -> None:
        """Apply the rotation matrix ``m`` to the three frame vectors."""
        s = self._state
        s.heading, s.left, s.up = m @ s.heading, m @ s.left, m @ s.up

    def tend_to(self, target: np.ndarray, strength: float = 1.0) -> None:
        """Turn Heading towards unit ``target`` by the smallest rotation (PlantGL ``_tendTo``)."""
        h = self._state.heading
        cp = np.cross(h, target)
        sinus = float(np.linalg.norm(cp))
        cosinus = float(np.dot(h, target))
        if sinus > GEOM_EPSILON:
            ang = float(np.arctan2(sinus, cosinus))
            self.transform(axis_rotation(cp / sinus, ang * strength))
        elif cosinus < GEOM_EPSILON:  # opposite: half turn about Up
            self.transform(axis_rotation(self._state.up.copy(), np.pi * strength))

    def roll_to_vertical(self, alpha: float = 1.0) -> None:
        """Roll about Heading so that Left is horizontal and Up points upwards (``@v``)."""
        if alpha <= 0.0:
            return
        if alpha < 1.0:
            raise UnsupportedModuleError(
                f"@v({alpha}) at module {self._index}: partial roll to vertical is not "
                "verified against L-Py; use @v or @v(1)")
        s = self._state
        left, n = _unit(np.cross(_VERTICAL, s.heading))
        s.left = left if n >= GEOM_EPSILON else np.array(_INITIAL_LEFT)
        s.up = np.cross(s.heading, s.left)

    def roll_to_horizontal(self, alpha: float = 1.0) -> None:
        """Rotate the frame so that Heading becomes horizontal (``@h``), by ``alpha`` of the way."""
        if alpha <= 0.0:
            return
        alpha = min(alpha, 1.0)
        h = self._state.heading
        nonhorizontal = float(np.dot(h, _VERTICAL))
        if abs(nonhorizontal) <= GEOM_EPSILON:
            return
        target, n = _unit(h - nonhorizontal * _VERTICAL)
        if n < GEOM_EPSILON:
            target = np.array([1.0, 0.0, 0.0])
        axis, _ = _unit(np.cross(h, target))
        self.transform(axis_rotation(axis, _angle_between(h, target) * alpha))

    def set_head(self, h: np.ndarray, u: np.ndarray | None = None) -> None:
        """Set Heading (and Up) from world vectors (``@R``); they need not be unit."""
        h, lh = _unit(np.asarray(h, dtype=float))
        if lh < GEOM_EPSILON:
            raise LSystemError(f"@R at module {self._index}: heading vector is null")
        if u is None:
            self.tend_to(h)
            return
        u, lu = _unit(np.asarray(u, dtype=float))
        if lu < GEOM_EPSILON:
            self._warn("up vector is null; only the heading is set")
            self.tend_to(h)
            return
        left, nl = _unit(np.cross(u, h))
        if nl < GEOM_EPSILON:
            raise LSystemError(f"@R at module {self._index}: heading and up are colinear")
        if abs(float(np.dot(h, u))) > GEOM_EPSILON:
            self._warn("re-orthogonalising the up vector")
            u = np.cross(h, left)
        s = self._state
        s.heading, s.up, s.left = h, u, left

    def _place(self, p: np.ndarray) -> np.ndarray:
        """``p`` as the new position, refused if it is not finite (a move past the
        floating-point range, ``F(1e308) F(1e308)``)."""
        if not np.isfinite(p).all():
            with np.printoptions(precision=4):
                raise LSystemError(f"module {self._index}: the turtle's position {p} is not "
                                   "finite (a move past the floating-point range)")
        self._state.position = p
        return p

    def move_to(self, p: np.ndarray) -> None:
        """Set the position (``@M``)."""
        self._place(np.asarray(p, dtype=float).copy())

    def shift(self, d: np.ndarray) -> None:
        """Add ``d`` to the position (``MoveRel``)."""
        with np.errstate(over="ignore", invalid="ignore"):
            p = self._state.position + np.asarray(d, dtype=float)
        self._place(p)

    # --- moves
    def move(self, length: float) -> None:
        """Move ``length`` along Heading without drawing (``f``)."""
        self._check_elasticity()
        with np.errstate(over="ignore", invalid="ignore"):
            p = self._state.position + self._state.heading * length
        self._place(p)

    def forward(self, length: float, top_radius: float | None = None) -> None:
        """Draw a segment of ``length`` along Heading and move (``F``).

        A negative length draws backwards (turn around, draw, turn around), as PlantGL does.
        """
        if length < -GEOM_EPSILON:
            self.turn_left(180.0)
            self.forward(-length, top_radius)
            self.turn_left(180.0)
            return
        if length <= 0:
            return
        self._check_elasticity()
        s = self._state
        if length > GEOM_EPSILON:
            top = s.width if top_radius is None or top_radius <= -GEOM_EPSILON else top_radius
            with np.errstate(over="ignore", invalid="ignore"):
                end = s.position + s.heading * length
            if not np.isfinite(end).all():
                self._place(end)                # refused: not finite
            self.stems.append(StemSegment(s.position.copy(), end.copy(), s.width, float(top),
                                          s.color, self._index))
            s.position = end
        if top_radius is not None and top_radius > -GEOM_EPSILON:
            self.set_width(top_radius)

    def forward_n(self, length: float, dl: float, radius: float | None = None) -> None:
        """``nF``: ``F(dl)`` ``int(length/dl)`` times, then the remainder (PlantGL ``nF``)."""
        if dl <= 0:
            raise LSystemError(f"nF at module {self._index}: step dl must be > 0, got {dl}")
        n_steps = int(length / dl) if length > 0 else 0
        rest = length - n_steps * dl
        if radius is None:
            for _ in range(n_steps):
                self.forward(dl)
            if rest > GEOM_EPSILON:
                self.forward(rest)
            return
        w = self._state.width
        dw = (radius - w) / length
        cw = w
        for _ in range(n_steps):
            cw += dw * dl
            self.forward(dl, cw)
        if rest > GEOM_EPSILON:
            self.forward(rest, radius)

    def _check_elasticity(self) -> None:
        if self._state.elasticity > GEOM_EPSILON:
            raise UnsupportedModuleError(
                f"module {self._index}: tropism (@Ts elasticity "
                f"{self._state.elasticity}) is not implemented")

    # --- width and colour
    def set_width(self, w: float) -> None:
        """Set the width; negative widths are refused with a warning (PlantGL ``setWidth``)."""
        if w > -GEOM_EPSILON:
            self._state.width = float(w)
        else:
            self._warn(f"invalid width {w} (must be positive); width stays "
                       f"{self._state.width}")

    def set_color(self, c: int) -> None:
        """Set the colour index; out of ``[0, color_count)`` is refused with a warning."""
        c = int(c)
        if 0 <= c < self.color_count:
            self._state.color = c
        else:
            self._warn(f"invalid colour {c} (maximum is {self.color_count - 1}); colour "
                       f"stays {self._state.color}")

    def set_elasticity(self, e: float) -> None:
        """Set elasticity (``@Ts``); any value > 0 raises :class:`UnsupportedModuleError`."""
        if e > GEOM_EPSILON:
            raise UnsupportedModuleError(
                f"@Ts({e}) at module {self._index}: tropism is not implemented (not verifiable "
                "against the L-Py reference runs); only @Ts(0) is accepted")
        self._state.elasticity = 0.0

    def _warn(self, detail: str) -> None:
        """A :class:`TurtleWarning` about the module being drawn: ``module N (NAME): detail``,
        with ``module``, ``module_index`` and ``detail`` attributes (for the messages that
        name the model)."""
        m = self._module
        w = TurtleWarning(f"module {self._index}" + ("" if m is None else f" ({m})")
                          + f": {detail}")
        w.module, w.module_index, w.detail = m, self._index, detail
        warnings.warn(w, stacklevel=4)

    # --- interpretation of one module
    def apply(self, module: Module) -> None:
        """Apply one module to the turtle (unknown modules are ignored)."""
        self._index = module.index if module.index is not None else self._index + 1
        self._module = module
        handler = _HANDLERS.get(_ALIASES.get(module.name, module.name))
        if handler is not None:
            try:
                handler(self, module.args)
            except UnsupportedModuleError as exc:
                if exc.module is not None:
                    raise
                err = UnsupportedModuleError(f"{module} at module {self._index}: "
                                             f"{exc.detail}")
                err.module, err.module_index = module, self._index
                raise err from None
            except TurtleModuleError:
                raise
            except (LSystemError, OverflowError, ValueError, TypeError) as exc:
                detail = str(exc).split(": ", 1)[-1] if isinstance(exc, LSystemError) \
                    else f"{type(exc).__name__}: {exc}"
                err = TurtleModuleError(f"module {self._index} ({module}): {detail}")
                err.module, err.module_index, err.detail = module, self._index, detail
                raise err from None


# ----------------------------------------------------------------------------- dispatch

def _real(args: tuple, k: int, module: str) -> float:
    v = args[k]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise LSystemError(f"{module}: parameter {k + 1} must be a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        x = float("inf")
    if not np.isfinite(x):
        raise LSystemError(f"{module}: parameter {k + 1} must be a finite number, got {v!r}")
    return x


def _vec3(args: tuple, module: str) -> np.ndarray:
    """Vector from 0-3 numbers (missing = 0) or one 3-sequence, as PlantGL's Vector3(x,y,z)."""
    if len(args) == 1 and isinstance(args[0], (tuple, list, np.ndarray)):
        v = np.asarray(args[0], dtype=float).reshape(3)
        if not np.isfinite(v).all():
            raise LSystemError(f"{module}: the vector must be finite numbers, got {args[0]!r}")
        return v
    v = np.zeros(3)
    for k in range(min(3, len(args))):
        v[k] = _real(args, k, module)
    return v


def _angle_op(method: str, sign: float) -> Callable[[Turtle, tuple], None]:
    def op(t: Turtle, args: tuple) -> None:
        a = t.angle if not args else _real(args, 0, "rotation")
        getattr(t, method)(sign * a)
    return op


def _F(t: Turtle, args: tuple) -> None:
    if not args:
        t.forward(t.step)
    elif len(args) == 1:
        t.forward(_real(args, 0, "F"))
    else:
        t.forward(_real(args, 0, "F"), _real(args, 1, "F"))


def _f(t: Turtle, args: tuple) -> None:
    t.move(t.step if not args else _real(args, 0, "f"))


def _nF(t: Turtle, args: tuple) -> None:
    if len(args) < 2:
        t._warn("missing argument (nF(length, dlength)); ignored")
        return
    if len(args) > 3:
        raise UnsupportedModuleError(
            f"nF at module {t._index}: a radius-variation function is not supported")
    radius = _real(args, 2, "nF") if len(args) == 3 else None
    t.forward_n(_real(args, 0, "nF"), _real(args, 1, "nF"), radius)


def _set_head(t: Turtle, args: tuple) -> None:
    n = len(args)
    if n == 0:
        t.set_head(np.array(_INITIAL_HEADING), np.array(_INITIAL_UP))
    elif n == 2 and isinstance(args[0], (tuple, list, np.ndarray)):
        t.set_head(np.asarray(args[0], float), np.asarray(args[1], float))
    elif n <= 3:
        t.set_head(_vec3(args, "@R"))
    else:
        t.set_head(_vec3(args[:3], "@R"), _vec3(args[3:6], "@R"))


def _pinpoint(t: Turtle, args: tuple) -> None:
    t.set_head(_vec3(args, "Pinpoint") - t._state.position)


def _width_op(sign: float) -> Callable[[Turtle, tuple], None]:
    def op(t: Turtle, args: tuple) -> None:
        if args:
            t.set_width(_real(args, 0, "width"))
        else:
            t.set_width(t.width + sign * t.width_increment)
    return op


def _color_op(sign: int) -> Callable[[Turtle, tuple], None]:
    def op(t: Turtle, args: tuple) -> None:
        if args:
            t.set_color(int(_real(args, 0, "colour")))
        else:
            t.set_color(t.color + sign)
    return op


def _set_width(t: Turtle, args: tuple) -> None:
    if not args:
        t._warn("missing argument; ignored")
    else:
        t.set_width(_real(args, 0, "SetWidth"))


def _set_color(t: Turtle, args: tuple) -> None:
    if len(args) == 1:
        t.set_color(int(_real(args, 0, "SetColor")))
    elif len(args) >= 2:
        raise UnsupportedModuleError(f"SetColor{args} at module {t._index}: custom colours "
                                     "are not supported, only material indices")


def _unsupported(name: str) -> Callable[[Turtle, tuple], None]:
    def op(t: Turtle, args: tuple) -> None:
        raise UnsupportedModuleError(
            f"{name} at module {t._index}: not implemented in leafsurf's turtle (its effect on "
            "the frame is not verified against L-Py)")
    return op


_HANDLERS: dict[str, Callable[[Turtle, tuple], None]] = {
    "[": lambda t, a: t.push(),
    "]": lambda t, a: t.pop(),
    "F": _F,
    "f": _f,
    "nF": _nF,
    "+": _angle_op("turn_left", 1.0),
    "-": _angle_op("turn_left", -1.0),
    "&": _angle_op("pitch_down", 1.0),
    "^": _angle_op("pitch_down", -1.0),
    "/": _angle_op("roll_left", 1.0),
    "\\": _angle_op("roll_left", -1.0),
    "|": lambda t, a: t.turn_left(180.0),
    "@M": lambda t, a: t.move_to(_vec3(a, "@M")),
    "MoveRel": lambda t, a: t.shift(_vec3(a, "MoveRel")),
    "@R": _set_head,
    "PinpointRel": lambda t, a: t.set_head(_vec3(a, "PinpointRel")),
    "Pinpoint": _pinpoint,
    "@v": lambda t, a: t.roll_to_vertical(1.0 if not a else _real(a, 0, "@v")),
    "@h": lambda t, a: t.roll_to_horizontal(1.0 if not a else _real(a, 0, "@h")),
    "_": _width_op(1.0),
    "!": _width_op(-1.0),
    "SetWidth": _set_width,
    ";": _color_op(1),
    ",": _color_op(-1),
    "SetColor": _set_color,
    "@Ts": lambda t, a: t.set_elasticity(0.0 if not a else _real(a, 0, "@Ts")),
    "@Tp": lambda t, a: None,
}
def _get_module(t: Turtle, args: tuple) -> None:
    raise UnsupportedModuleError(
        f"$ at module {t._index}: '$' is L-Py's GetModule (module capture in patterns), not a "
        "turtle command in L-Py 3 (predefinedmodules.cpp); its roll to vertical is @v "
        "(RollToVert)")


_HANDLERS["$"] = _get_module
for _name in ("@D", "@Di", "@Dd", "iRollL", "iRollR", "LineTo", "OLineTo", "LineRel",
              "OLineRel", "EulerAngles", "SetGuide", "EndGuide", "Sweep", "PositionOnGuide",
              "LeftReflection", "UpReflection", "HeadingReflection", "@2D", "@3D", "@B", "@b"):
    _HANDLERS[_name] = _unsupported(_name)

#: L-Py's aliases of its predefined modules (the same module classes)
_ALIASES: dict[str, str] = MODULE_ALIASES


# ----------------------------------------------------------------------------- interpret

def _leaf_spec(leaf_modules) -> dict[str, tuple[str, ...] | None]:
    if leaf_modules is None:
        return dict(DEFAULT_LEAF_MODULES)
    if isinstance(leaf_modules, str):
        return {leaf_modules: None}
    if isinstance(leaf_modules, Mapping):
        return {str(k): (None if v is None else tuple(v)) for k, v in leaf_modules.items()}
    return {str(k): None for k in leaf_modules}


def _named_params(m: Module, names: tuple[str, ...]) -> dict:
    if len(m.args) != len(names):
        raise LSystemError(
            f"{m.name} at module {m.index} has {len(m.args)} parameter(s) {m.args}, but "
            f"leaf_modules names {len(names)}: {names}")
    return dict(zip(names, m.args))


def interpret(modules_or_text: str | Sequence[Module], *,
              leaf_modules: Mapping[str, Iterable[str] | None] | Iterable[str] | None = None,
              step: float = 1.0, angle: float = 60.0, width: float = 0.1,
              width_increment: float = 1.0, color: int = 1, color_count: int = 7,
              names: Iterable[str] = ()) -> Interpretation:
    """Run L-Py's turtle over an L-string and collect the leaf frames and the stem segments.

    Parameters
    ----------
    modules_or_text : str or sequence of Module
        An L-string (parsed with :func:`~leafsurf.lsystem.parse_lstring`) or parsed modules.
    leaf_modules : mapping, iterable of str or None, optional
        Which module names are leaves. A mapping gives, per name, the parameter names (or
        None), e.g. ``{'Leaf': ('length', 'bend')}``: each placement then has
        ``params={'length': ..., 'bend': ...}``. Default: ``Leaf``, ``~`` and ``surface``,
        without parameter names. What is given replaces the default.
    step : float, default 1.0
        Length of ``F``/``f`` without a parameter.
    angle : float, default 60.0
        Degrees of ``+ - & ^ / \\`` without a parameter.
    width : float, default 0.1
        Initial width (stem radius), model units.
    width_increment : float, default 1.0
        Width change of ``_``/``!`` without a parameter.
    color : int, default 1
        Initial colour index.
    color_count : int, default 7
        Number of materials; ``;``/``,`` refuse indices outside ``[0, color_count)``.
    names : iterable of str, optional
        Extra module names for parsing text (see :func:`parse_lstring`). The leaf module names
        are always added.

    Returns
    -------
    Interpretation
        ``leaves``: one :class:`LeafPlacement` per leaf module, in string order (world
        coordinates); ``stems``: one :class:`StemSegment` per segment drawn.

    Raises
    ------
    LStringSyntaxError
        Malformed text.
    UnsupportedModuleError
        A predefined module whose effect is not implemented (see the module docstring).
    LSystemError
        Bad parameters (non-numeric angle, null ``@R`` heading, leaf parameter count not
        matching its names, ...).

    Examples
    --------
    >>> r = interpret("F(2)[+(90)Leaf(1)]", leaf_modules={'Leaf': ('length',)})
    >>> r.leaves[0].params, r.leaves[0].position.tolist(), len(r.stems)
    ({'length': 1}, [0.0, 0.0, 2.0], 1)
    """
    spec = _leaf_spec(leaf_modules)
    modules = as_modules(modules_or_text, names=set(names) | set(spec))
    turtle = Turtle(step=step, angle=angle, width=width, width_increment=width_increment,
                    color=color, color_count=color_count)
    leaves: list[LeafPlacement] = []
    for m in modules:
        if m.name in spec:
            pnames = spec[m.name]
            s = turtle._state
            leaves.append(LeafPlacement(
                s.position.copy(), s.heading.copy(), s.left.copy(), s.up.copy(), m.name,
                m.args, None if pnames is None else _named_params(m, pnames), m.index,
                s.width, s.color))
        else:
            turtle.apply(m)
    return Interpretation(leaves, list(turtle.stems))

"""Length units: their names and their size in metres.

One table for every place that converts units: USD's ``metersPerUnit``
(:mod:`leafsurf.export.usd`), plant models' ``UNITS`` (:mod:`leafsurf.canopy.plants`). The sizes are
those of ``pxr.UsdGeom.LinearUnits`` where USD has the unit (checked in the tests); this
module does not import pxr.

Examples
--------
>>> unit_key("Millimetres"), meters_per_unit("in")
('mm', 0.0254)
"""

from __future__ import annotations

import warnings

from ._errors import LeafsurfError, OptionError

__all__ = ["UNITS", "unit_key", "length_unit", "meters_per_unit"]

#: length units and their size in metres
UNITS: dict[str, float] = {
    "nm": 1e-9, "um": 1e-6, "mm": 0.001, "cm": 0.01, "dm": 0.1, "m": 1.0, "km": 1000.0,
    "in": 0.0254, "ft": 0.3048, "yd": 0.9144,
}
_ALIASES = {
    "micrometer": "um", "micron": "um",
    "\u00b5m": "um", "\u03bcm": "um",          # the micro sign, and the Greek mu of Unicode
    "millimeter": "mm", "millimetre": "mm",
    "centimeter": "cm", "centimetre": "cm", "decimeter": "dm", "decimetre": "dm", "meter": "m",
    "metre": "m", "kilometer": "km", "kilometre": "km", "inch": "in", "inches": "in",
    "foot": "ft", "feet": "ft", "yard": "yd", "nanometer": "nm", "nanometre": "nm",
}
#: names that mean "no unit declared"
_UNITLESS = ("", "unitless", "none", "unknown")


def unit_key(units: str | None) -> str | None:
    """The key of ``UNITS`` a unit name means (case-insensitive, spelled out or plural:
    'Millimetres' -> 'mm'); None for no unit (None, '', 'unitless'); the name itself,
    lower-cased, when it is not a known unit."""
    if units is None:
        return None
    key = str(units).strip().lower()
    if key in _UNITLESS:
        return None
    return _ALIASES.get(key, _ALIASES.get(key.rstrip("s"), key))


def length_unit(units, name: str = "units") -> str | None:
    """``units`` as its :data:`UNITS` key (:func:`unit_key`: 'Millimetres' -> 'mm', 'µm' or
    'μm' -> 'um'), None for no unit; :class:`~leafsurf.OptionError` naming ``name`` for
    anything that is not a length unit (a typo would otherwise be stored with a fit and its
    templates, and read as metres where they are converted).

    Examples
    --------
    >>> length_unit("millimetres"), length_unit(None)
    ('mm', None)
    >>> length_unit("px")
    Traceback (most recent call last):
    ...
    leafsurf._errors.OptionError: units: 'px' is not a length unit (one of nm, um, mm, cm, dm, m, km, in, ft, yd, or spelled out)
    """
    if units is None:
        return None
    key = unit_key(units) if isinstance(units, str) else ""
    if key is not None and key not in UNITS:
        raise OptionError(f"{name}: {units!r} is not a length unit (one of "
                          f"{', '.join(UNITS)}, or spelled out)")
    return key


def meters_per_unit(units: str | None, *, strict: bool = True, what: str = "units") -> float:
    """Metres per unit of a length unit name.

    No unit (None, '', 'unitless') gives 1.0. An unknown name raises
    :class:`leafsurf.LeafsurfError` naming ``what`` (a typo is not read as metres), or with
    ``strict=False`` warns and gives 1.0.
    """
    key = unit_key(units)
    if key is None:
        return 1.0
    if key not in UNITS:
        msg = f"{what}: {units!r} is not a known length unit ({', '.join(UNITS)})"
        if strict:
            raise LeafsurfError(msg)
        warnings.warn(msg + "; taking 1 unit = 1 m", UserWarning, stacklevel=2)
        return 1.0
    return UNITS[key]

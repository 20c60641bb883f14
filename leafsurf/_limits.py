"""Limits on every size a user controls, checked before the work starts.

One table, :data:`LIMITS`; each limit is raised (or lowered) with an environment variable
``LEAFSURF_LIMIT_<NAME>`` (e.g. ``LEAFSURF_LIMIT_TRIANGLES=50000000``), which is what the
messages say. Nothing here imports numpy, so the command line can check its options before
it loads anything heavy.

Examples
--------
>>> check_limit("triangles", 1000, what="--resolution 4: 1000 triangles")
1000
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ._errors import LimitError

__all__ = ["LIMITS", "Limit", "limit", "check_limit", "check_floor", "available_memory",
           "check_memory"]


@dataclass(frozen=True)
class Limit:
    """One limit: its default and what it bounds (for the messages)."""

    name: str
    default: float
    meaning: str

    @property
    def env(self) -> str:
        """The environment variable that overrides the default."""
        return f"LEAFSURF_LIMIT_{self.name.upper()}"


#: name -> Limit. Defaults are sized so that a run within them fits in about 1 GB of memory
#: and minutes, not hours, on one core.
LIMITS = {lim.name: lim for lim in (
    Limit("triangles", 5_000_000, "triangles in one leaf mesh (place --resolution)"),
    Limit("plants", 100_000, "plants in one canopy (canopy --plants)"),
    Limit("stand_size", 10_000.0, "metres of a canopy's stand of rows, along or across "
          "them (canopy --spacing x plants in a row, --row-spacing x rows)"),
    Limit("leaves", 500_000, "leaves in one canopy (plants x leaves per plant)"),
    Limit("fit_points", 200_000, "points a fit may select (fit --max-points, -k)"),
    Limit("modules", 1_000_000, "modules of one derived L-string (lsystem derive, canopy: "
          "--max-modules)"),
    Limit("steps", 100_000, "derivation steps of one L-system (lsystem derive --age, canopy "
          "--age)"),
    Limit("max_depth", 500, "passes of a model's decomposition rules per step, or levels "
          "of its interpretation rules (.lpy 'maximum depth:', LSystem(max_depth=...))"),
    Limit("leaf_size", 1e6, "blade length or width of one leaf, template units (place "
          "--length, --width; Template.instance)"),
    Limit("leaf_length", 30.0, "length of one leaf a plant model asks for, metres (canopy, "
          "grow; 30 m is longer than any leaf, the raffia palm's 25 m included)"),
    Limit("labels", 10_000, "distinct labels in one labelled plant file (library build; "
          "more: is --label-column the organ label?)"),
    Limit("rays", 50_000_000, "rays traced for the light a canopy intercepts (light --rays)"),
    Limit("sky_directions", 5_000, "directions of one discretized sky (light --sky-n)"),
    Limit("min_accuracy", 1e-4, "smallest fit accuracy, as a fraction of the z-range "
          "(fit --accuracy, fit_leaf(accuracy=...); below it the fit interpolates the "
          "scanner's noise point by point)"),
    Limit("memory_fraction", 0.8, "share of the machine's available memory one command may "
          "plan to use"),
)}


def limit(name: str) -> float:
    """The current value of limit ``name``: ``LEAFSURF_LIMIT_<NAME>`` if set, else its
    default.

    Raises
    ------
    LimitError
        The environment variable is not a positive number.
    """
    lim = LIMITS[name]
    text = os.environ.get(lim.env)
    if text is None or not text.strip():
        return lim.default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise LimitError(f"{lim.env}: expected a positive number, got {text!r}")
    return value


def _whole(value: float) -> bool:
    """A whole number small enough to print in full (not 1e300's 301 digits)."""
    return 1 <= value < 1e15 and value == int(value)


def _fmt(value: float) -> str:
    return f"{value:,.0f}" if _whole(value) else f"{value:g}"


def _env_value(value: float) -> str:
    """``value`` as an environment variable takes it (no thousands separators)."""
    return str(int(value)) if _whole(value) else f"{value:g}"


def check_limit(name: str, value: float, *, what: str) -> float:
    """Return ``value`` if it is within limit ``name``, else raise :class:`LimitError`
    saying ``what`` asked for it, the limit and how to raise it.

    Parameters
    ----------
    name : str
        A key of :data:`LIMITS`.
    value : float
        The size asked for (same unit as the limit: a count).
    what : str
        The request as the user made it, e.g. ``"--resolution 100000"``.
    """
    cap = limit(name)
    if value > cap:
        lim = LIMITS[name]
        raise LimitError(f"{what}: {_fmt(value)} {lim.name.replace('_', ' ')} is over the "
                         f"limit of {_fmt(cap)} {lim.meaning}; to go on, raise it with "
                         f"{lim.env}={_env_value(value)}", limit=name)
    return value


def check_floor(name: str, value: float, *, what: str, shown: str | None = None) -> float:
    """Return ``value`` if it is at least limit ``name`` (a floor), else raise
    :class:`LimitError` saying the floor and how to lower it. ``shown``: the floor as the
    user writes it (default ``f"{floor:g}"``)."""
    floor = limit(name)
    if value < floor:
        lim = LIMITS[name]
        raise LimitError(f"{what}: under the floor of {shown or f'{floor:g}'} for the "
                         f"{lim.meaning}; to go on, lower it with {lim.env}={value:g}",
                         limit=name)
    return value


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation: ``MemAvailable`` of /proc/meminfo
    (Linux), else the free physical pages (``os.sysconf``); None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(estimate: float, *, what: str) -> float:
    """Raise :class:`LimitError` when ``estimate`` bytes exceed the ``memory_fraction`` limit
    of :func:`available_memory` (nothing is checked when that is unknown)."""
    avail = available_memory()
    if avail is None:
        return estimate
    share = limit("memory_fraction")
    if estimate > share * avail:
        lim = LIMITS["memory_fraction"]
        raise LimitError(f"{what}: needs about {estimate / 2**30:.3g} GiB of memory, over "
                         f"{100 * share:g} % of the {avail / 2**30:.3g} GiB this machine has "
                         f"available; make it smaller, or raise the share with "
                         f"{lim.env}=1", limit="memory_fraction")
    return estimate

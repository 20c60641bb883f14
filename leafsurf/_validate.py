"""Input checks at the API boundary: one helper per kind of check, naming the parameter."""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from ._errors import OptionError


def check_array(value, name: str, shape: Sequence[int | None], *, dtype=np.float64,
                finite: bool = True) -> np.ndarray:
    """Return ``value`` as an array of ``shape`` (``None`` = any length), or raise OptionError (a ValueError).

    The message names the parameter, the expected and the received shape, e.g.
    ``points: expected shape (n, 3), got (10, 2)``.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise OptionError(f"{name}: expected an array of numbers, got {value!r:.60}") from None
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) \
        + ("," if len(shape) == 1 else "") + ")"
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise OptionError(f"{name}: expected shape {want}, got {tuple(arr.shape)}")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise OptionError(f"{name}: {bad} non-finite value(s) (NaN or inf)")
    return arr


def check_choice(value: str, name: str, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise OptionError listing them."""
    choices = tuple(choices)
    if value not in choices:
        raise OptionError(f"{name}: {value!r} is not one of {', '.join(map(repr, choices))}")
    return value


def check_resolution(value) -> int | None:
    """A mesh resolution: None (the default) or an integer >= 1 (``True`` is not one)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) \
            or value != int(value) or int(value) < 1:
        raise OptionError(f"resolution: expected an integer >= 1, got {value!r}")
    return int(value)


def check_positive(value, name: str) -> float:
    """``value`` as a positive finite float, or OptionError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise OptionError(f"{name}: expected a positive finite number, got {value!r}")
    return v


def check_number(value, name: str) -> float:
    """``value`` (a real number, numpy's too, 0-d; not a bool or string) as a float, or
    OptionError naming ``name``."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or np.ndim(value) != 0:
        raise OptionError(f"{name}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{name}: expected a number, got {value!r}") from None


def check_flag(value, name: str, *, none: bool = False) -> bool | None:
    """``value`` as a bool: True or False (numpy's too; None too where ``none``), not a
    string or a number ('no' would be true); else OptionError naming ``name``."""
    if value is None and none:
        return None
    if not isinstance(value, (bool, np.bool_)):
        raise OptionError(f"{name}: expected True or False{' or None' if none else ''}, got "
                          f"{value!r}")
    return bool(value)


def check_count(value, name: str, *, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``: an integer (numpy's too), not a bool, float or
    string; else OptionError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise OptionError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise OptionError(f"{name}: expected an integer >= {minimum}, got {int(value)}")
    return int(value)


class FrozenArrays:
    """Base of the frozen dataclasses whose ``__post_init__`` makes their arrays read-only
    (:func:`freeze_arrays`): unpickled arrays are writeable again, so unpickling runs
    ``__post_init__`` once more."""

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__post_init__()


def freeze_arrays(obj, names: Iterable[str], dtypes: dict | None = None) -> None:
    """Make the array attributes ``names`` of a frozen dataclass ``obj`` read-only (None
    left as is): an array that already is read-only is kept, a writeable one (the caller's)
    replaced by a read-only copy, so that the caller's array stays the caller's and an
    in-place edit cannot leave what ``obj`` cached from it stale. ``dtypes``: name ->
    dtype to convert to."""
    for name in names:
        value = getattr(obj, name)
        if value is None:
            continue
        arr = np.asarray(value, dtype=(dtypes or {}).get(name))
        if arr.flags.writeable:
            arr = arr.copy()
            arr.flags.writeable = False
        object.__setattr__(obj, name, arr)

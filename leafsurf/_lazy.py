"""Lazy public names for a package (the habit of scikit-image's ``lazy_loader``).

``__getattr__, __dir__, __all__ = attach(__name__, {"module": ["name", ...]})`` in a package's
``__init__`` makes ``package.name`` import ``package.module`` on first use. ``import leafsurf``
and ``leafsurf --help`` then load no numpy, scipy, numba or pxr until a name needs them, and a
subpackage's ``__init__`` never imports a sibling it does not use.
"""

from __future__ import annotations

import importlib
from typing import Callable


def attach(package: str, submodules: dict[str, list[str]]
           ) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package``, whose public ``names`` live in the
    given ``submodules`` (relative names, e.g. ``"fitting.fit"``)."""
    where = {name: module for module, names in submodules.items() for name in names}
    exported = sorted(where)

    def __getattr__(name: str) -> object:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value          # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return exported

    return __getattr__, __dir__, exported

"""Data shipped with leafsurf: real leaf scans (MIT, Ando, Ozasa & Guo 2021; see
``scans/README.md``) and the bundled species leaf library."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .._errors import NotFoundError

__all__ = ["sample_scans", "sample_scan"]


def _scans_dir() -> Path:
    return Path(str(resources.files(__package__) / "scans"))


def sample_scans() -> dict[str, Path]:
    """Name -> path of every bundled scan (e.g. ``'soybean_ando_1'``)."""
    return {p.stem: p for p in sorted(_scans_dir().glob("*.xyz"))}


def sample_scan(name: str = "soybean_ando_1") -> Path:
    """Path of one bundled scan; :class:`~leafsurf.NotFoundError` (a KeyError) lists the names
    if it is not one of them."""
    scans = sample_scans()
    if name not in scans:
        raise NotFoundError(f"no bundled scan {name!r}; bundled: {', '.join(scans)}")
    return scans[name]

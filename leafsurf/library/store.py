"""Species leaf libraries: normalized leaf templates collected per species, and species means.

On-disk layout (readable without leafsurf)
------------------------------------------
A library is a directory::

    <root>/
        library.json                  {"format": "leafsurf-library", "version": 1}
        .lock                         lock file (filelock) taken by writers
        <species-slug>/
            _species.json             {"species": "<species name as given>"}
            <name>.json               one leaf template (see :mod:`leafsurf.library.template`)
            ...

A directory is a library if it holds ``library.json`` or at least one species folder (a
subfolder with ``_species.json``); an empty directory is an empty library, a missing one a
new library for writing (``create=True`` or ``'on_write'``; ``create=False``, as the CLI's
reading commands open it, refuses it); any other directory is refused (:class:`LeafsurfError`), for reading and writing. A subfolder
whose name is not a species slug (``Bean``) is not a species folder: readers leave it out and
:meth:`Library.problems` names it. The bundled library is read-only: every write to it is
refused, however it is opened (:meth:`Library.check_writable`).

There is **no index**: the templates of a species are the ``*.json`` files of its directory
(``_species.json`` and names starting with ``.`` or ``_`` excepted), listed in name order.
The species slug is the species name lower-cased with every run of characters other than
``a-z``, ``0-9`` replaced by ``-`` (``'sugar beet'`` -> ``sugar-beet``); ``_species.json``
keeps the name as first given, so species whose names differ only in case or punctuation
share a directory (and the first name). Template names match ``[A-Za-z0-9][A-Za-z0-9._-]*``.

Concurrency: every file is written atomically (a temporary file in the same directory,
fsync'ed, renamed onto its name: :func:`leafsurf._atomic.atomic_write`), so a reader sees a
template either completely or not at all, without locking. Writers (:meth:`Library.add`) take
``<root>/.lock`` while they create a species directory, allocate a free name and write the
file, so two processes adding at once never pick the same name and nothing is lost. Without
an index there is nothing else to keep consistent.

Species mean
------------
:func:`species_mean` puts the templates of a species on a common domain, s in [0, 1] along
the midrib and the relative width u = t / w(s) in [-1, 1] (w = the template's left half-width
for t >= 0 and its right half-width for t < 0, measured on its outline), averages the left and
right half-widths and the relief h(s, u) and returns them with their standard deviations
(:class:`MeanTemplate`), including the mean as an ordinary LIN :class:`LeafTemplate` whose
bending is the templates' mean bending (:func:`mean_bending`: a midrib-frame template's arch
is in its midrib curve, a plane-frame one's in its relief; the mean carries both).
Parts of an outline outside 0 <= s <= 1 (basal lobes behind the petiole attachment) are left
out; a template whose outline stops short of s = 1 counts as width 0 there and is left out
of the relief mean there.

Leaves by rank
--------------
Templates built from whole plants (:mod:`leafsurf.library.build`) know their rank on the plant
(1 the lowest leaf). :func:`rank_mean` is the mean of the templates of one rank, the spread
being across the plants; for a rank without templates between two ranks with some, the two
neighbouring ranks' means blended linearly (widths, relief, length and their standard
deviations, weight ``(r - r0) / (r1 - r0)``); beyond the ranks scanned, the nearest rank's
mean. ``template.stats['rank']`` says which (``{"rank", "from": [r0, r1], "weight"}``).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import atomic_write, save_png
from .._errors import FormatError, LeafsurfError, NotFoundError, SkippedScanWarning
from .._validate import check_choice
from .template import LeafTemplate, load_template, species_slug

__all__ = ["Library", "MeanTemplate", "species_mean", "mean_units", "template_length",
           "AlreadyStoredWarning", "scan_key", "ADD_DEFAULTS", "rank_mean", "plot_ranks",
           "species_slug", "half_widths", "mean_bending", "plot_mean", "add_scans", "templates_from_scans", "library_rows", "LIBRARY_FORMAT",
           "LIBRARY_VERSION"]

LIBRARY_FORMAT = "leafsurf-library"
LIBRARY_VERSION = 1
_MANIFEST = "library.json"
_SPECIES_FILE = "_species.json"
_LOCK = ".lock"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
#: half-widths below this (units of the blade length) are 0 (:func:`half_widths`)
_ZERO_WIDTH = 1e-7
#: seconds a writer waits for the library lock before giving up
LOCK_TIMEOUT = 60.0


def _clean_name(text: str) -> str:
    """A template name from free text (a file stem): invalid characters -> '_'."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).lstrip("._-")
    return name or "leaf"


#: environment variable naming the per-user library (default: platformdirs' user data dir)
LIBRARY_ENV = "LEAFSURF_LIBRARY"


def user_library_path() -> Path:
    """Where ``leafsurf library add`` without ``--library`` writes: ``$LEAFSURF_LIBRARY``, or
    ``platformdirs.user_data_dir("leafsurf")/library`` (``~/.local/share/leafsurf/library`` on
    Linux). It need not exist yet."""
    env = os.environ.get(LIBRARY_ENV)
    if env:
        try:
            return Path(env).expanduser()
        except RuntimeError as exc:            # '~nouser/x': no such user's home
            raise LeafsurfError(f"${LIBRARY_ENV}: cannot expand {env!r} ({exc}); give the "
                                "library's path") from None
    from platformdirs import user_data_dir

    return Path(user_data_dir("leafsurf")) / "library"


def _is_species_dir(d: Path) -> bool:
    """A species folder: a directory named by a species slug (not starting with . or _)
    holding ``_species.json`` (as :meth:`Library._check_is_library` requires)."""
    if not d.is_dir() or d.name.startswith((".", "_")) or not (d / _SPECIES_FILE).is_file():
        return False
    try:
        return species_slug(d.name) == d.name
    except ValueError:
        return False


def _enclosing_library(root: Path) -> Path | None:
    """The leaf library (a directory with ``library.json``, a species folder's parent, or
    the bundled library) that ``root`` lies inside, if any."""
    try:
        here = root.expanduser().resolve()
    except (OSError, RuntimeError):
        here = root.absolute()
    for anc in here.parents:
        if (anc / _MANIFEST).is_file() or _is_bundled(anc):
            return anc
        if (anc / _SPECIES_FILE).is_file():
            return anc.parent
    return None


def _is_bundled(root: Path) -> bool:
    try:
        return root.resolve() == bundled_library_path().resolve()
    except (OSError, RuntimeError):
        return False


def _why_not_writable(root: Path) -> str | None:
    """Why a library at ``root`` could not be created or written (None if it can): the
    nearest existing directory of ``root`` (itself or an ancestor) is tried with a temporary
    file, removed at once."""
    import tempfile

    from .._atomic import temporary_prefix

    here = root.absolute()
    while not here.exists() and here != here.parent:
        here = here.parent
    if not here.is_dir():
        return f"{here} is not a directory"
    try:
        fd, tmp = tempfile.mkstemp(dir=here, prefix=temporary_prefix("probe"), suffix=".tmp")
    except OSError as exc:
        return f"{here}: {exc.strerror or exc}"
    os.close(fd)
    os.unlink(tmp)
    return None


def bundled_library_path() -> Path:
    """The bundled library (``leafsurf/data/templates``, the repository's ``templates/``)."""
    from importlib import resources

    return Path(str(resources.files("leafsurf.data") / "templates"))


#: templates read by :meth:`Library.load`: real path -> ((size, mtime_ns, inode), template);
#: the most recent LOADED_CACHE_SIZE files
_LOADED: "OrderedDict[str, tuple[tuple, LeafTemplate]]" = OrderedDict()
LOADED_CACHE_SIZE = 4096


def _load_cached(path: Path) -> LeafTemplate:
    """:func:`load_template` of ``path``, or the template read from it before if the file is
    unchanged (an atomic rewrite gives it another inode and time)."""
    real = os.path.realpath(path)
    st = os.stat(real)
    stamp = (st.st_size, st.st_mtime_ns, st.st_ino)
    hit = _LOADED.get(real)
    if hit is not None and hit[0] == stamp:
        _LOADED.move_to_end(real)
        return hit[1]
    template = load_template(path)
    _LOADED[real] = (stamp, template)
    if len(_LOADED) > LOADED_CACHE_SIZE:
        _LOADED.popitem(last=False)
    return template


class Library(Mapping):
    """A directory of leaf templates by species (layout in the module docstring).

    A read-only mapping species -> list of templates: ``len(lib)`` is the number of species,
    iteration yields the species names, ``species in lib`` tests one (by its slug, so case
    and punctuation do not matter). :meth:`add` writes.

    A library may also *search* read-only libraries after its own directory (``also``): it
    then shows their species and templates too (its own first; a template of the same name
    in its own directory hides theirs), and writes only into its own directory.
    :meth:`default` is the per-user library searching the bundled one.

    Parameters
    ----------
    path : str or path-like
        The library root.
    create : bool or 'on_write'
        Create the directory (and its ``library.json``) if missing; otherwise a missing
        directory raises :class:`LeafsurfError`. ``'on_write'``: a missing directory is an
        empty library until :meth:`add` creates it.
    also : sequence of Library
        Read-only libraries searched after this one.
    read_only : bool
        Refuse every write (:meth:`add`, :meth:`create`) with a :class:`LeafsurfError`.
        The bundled library is always read-only, however it is opened.

    Raises
    ------
    LeafsurfError
        ``path`` is a file, or a directory that is not empty and not a library (no
        ``library.json`` and no species folder, see the module docstring); or, without
        ``create``, missing.
    """

    def __init__(self, path: str | os.PathLike, *, create: bool | str = True,
                 also: Sequence["Library"] = (), read_only: bool = False):
        self.root = Path(path)
        self.also = tuple(also)
        self.read_only = bool(read_only) or _is_bundled(self.root)
        if self.root.exists() and not self.root.is_dir():
            raise LeafsurfError(f"{self.root}: not a leaf library (a library is a directory, "
                                "this is a file)")
        if not self.root.is_dir():
            if not create:
                raise LeafsurfError(f"{self.root}: no such leaf library (directory)")
            if create != "on_write":
                self.create()
        self._check_manifest()
        self._check_is_library()

    @classmethod
    def bundled(cls) -> "Library":
        """The bundled library, read by every :meth:`default` library."""
        path = bundled_library_path()
        if not path.is_dir():
            raise LeafsurfError(f"the bundled leaf library is not installed: {path} does not "
                                "exist (it should be the repository's templates/ directory)")
        return cls(path, create=False, read_only=True)

    @classmethod
    def default(cls) -> "Library":
        """The per-user library (:func:`user_library_path`, created on the first
        :meth:`add`) searching the bundled one (:meth:`bundled`), which it never writes."""
        bundled = cls.bundled()
        user = user_library_path()
        if user.resolve() == bundled.root.resolve():
            return bundled
        return cls(user, create="on_write", also=(bundled,))

    # ------------------------------------------------------------------ layout
    def _check_is_library(self) -> None:
        """A directory is a library if it holds ``library.json``, a species folder (a
        subfolder with ``_species.json``), or nothing (a new, empty library)."""
        if not self.root.is_dir() or (self.root / _MANIFEST).is_file():
            return
        entries = [e for e in self.root.iterdir() if not e.name.startswith(".")]
        if not entries or any((e / _SPECIES_FILE).is_file() for e in entries if e.is_dir()):
            return
        raise LeafsurfError(f"{self.root}: not a leaf library (no {_MANIFEST} and no species "
                            f"folder with a {_SPECIES_FILE}; a new library needs a missing or "
                            "empty directory)")

    def check_writable(self, species: str | None = None) -> None:
        """Raise :class:`LeafsurfError` saying why, if :meth:`add` could not write here:
        a read-only library (the bundled one), a directory inside another library (or the
        bundled one), or one that cannot be created or written (tried with a temporary
        file); with ``species``, also a file or a foreign folder where its species folder
        would be. Nothing is left behind."""
        if self.read_only:
            raise LeafsurfError(f"{self.root}: the bundled leaf library is read-only (never "
                                "written); add to your own library: --library DIR, or "
                                f"${LIBRARY_ENV}" if _is_bundled(self.root) else
                                f"{self.root}: this leaf library is opened read-only")
        outer = _enclosing_library(self.root)
        if outer is not None:
            raise LeafsurfError(f"{self.root}: inside the leaf library {outer}"
                                f"{' (the bundled one)' if _is_bundled(outer) else ''}; a "
                                "library cannot be made inside another (its folders would "
                                "be read as the outer one's species): give a directory "
                                "outside it")
        why = _why_not_writable(self.root)
        if why:
            raise LeafsurfError(f"cannot write the leaf library {self.root}: {why}")
        if species is not None:
            self._check_species_place(species)

    def _check_species_place(self, species: str) -> None:
        """:class:`LeafsurfError` if the folder of ``species`` cannot be made or used: a file
        (or a dangling link) of its name, or a folder of its name that is not a species
        folder (no ``_species.json``)."""
        d = self.root / species_slug(species)
        if d.is_symlink() and not d.exists() or d.exists() and not d.is_dir():
            raise LeafsurfError(f"{d}: a file where the folder of species {species!r} would "
                                "be; move it away, or add under another species name")
        if d.is_dir() and not (d / _SPECIES_FILE).is_file():
            raise LeafsurfError(f"{d}: a folder without {_SPECIES_FILE} where the folder of "
                                f"species {species!r} would be (not a species folder); move "
                                "it away, or add under another species name")

    def create(self) -> None:
        """Create the library's directory and ``library.json`` if missing
        (:class:`LeafsurfError` saying why it cannot; always for a read-only library)."""
        if self.read_only:
            self.check_writable()
        if self.root.is_dir() and (self.root / _MANIFEST).is_file():
            return
        self.check_writable()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LeafsurfError(f"cannot create the leaf library {self.root}: "
                                f"{exc.strerror or exc}") from None
        with self._lock():
            self._write_manifest()

    def _check_manifest(self) -> None:
        m = self.root / _MANIFEST
        if not m.exists():
            return
        try:
            d = json.loads(m.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise FormatError(f"{m}: not a leaf library manifest ({exc})") from None
        if not isinstance(d, dict) or d.get("format") != LIBRARY_FORMAT:
            raise FormatError(f"{m}: not a leafsurf library (format != {LIBRARY_FORMAT!r})")
        if d.get("version") != LIBRARY_VERSION:
            raise FormatError(f"{m}: unknown library version {d.get('version')!r}; this "
                              f"leafsurf reads version {LIBRARY_VERSION}")

    def _lock(self):
        from filelock import FileLock

        return FileLock(str(self.root / _LOCK), timeout=LOCK_TIMEOUT)

    def _roots(self) -> list[Path]:
        """This library's directory (if it exists) and the searched ones, in search order."""
        roots = [self.root] if self.root.is_dir() else []
        for lib in self.also:
            roots += [r for r in lib._roots() if r not in roots]
        return roots

    def _species_dirs(self) -> dict[str, Path]:
        """slug -> directory (the first in search order), for every species directory
        (folders whose name is not a slug are left out: :meth:`problems`)."""
        out: dict[str, Path] = {}
        for root in self._roots():
            for d in sorted(root.iterdir()):
                if _is_species_dir(d):
                    out.setdefault(d.name, d)
        return dict(sorted(out.items()))

    def problems(self) -> list[str]:
        """What in the libraries' directories is left out, one message each naming the
        folder: subfolders whose name is not a species slug (``Bean``: the species folder
        of 'Bean' is ``bean``) or that have no ``_species.json``, files named as a species
        folder would be, and ``*.json`` entries of species folders that are not files."""
        out = []
        for root in self._roots():
            for d in sorted(root.iterdir()):
                if d.name.startswith((".", "_")) or _is_species_dir(d):
                    continue
                try:
                    slug_named = species_slug(d.name) == d.name
                except ValueError:
                    slug_named = False
                if not d.is_dir():
                    if slug_named:
                        out.append(f"{d}: a file where the folder of species {d.name!r} "
                                   "would be, ignored (a species folder is a directory)")
                    continue
                if slug_named:
                    out.append(f"{d}: not a species folder, ignored (it has no "
                               f"{_SPECIES_FILE}: leafsurf makes one in every species folder "
                               "it writes)")
                    continue
                try:
                    hint = f"the folder of species {d.name!r} would be {species_slug(d.name)!r}"
                except ValueError:
                    hint = "it has no letters or digits"
                out.append(f"{d}: not a species folder, ignored (a species folder is named "
                           f"by its slug: lower case a-z, 0-9 and '-'; {hint})")
        for d in self._species_dirs().values():
            for p in sorted(d.glob("*.json")):
                if not p.name.startswith((".", "_")) and not p.is_file():
                    what = ("a directory" if p.is_dir() else
                            "a link to nothing" if p.is_symlink() and not p.exists() else
                            "not a regular file")
                    out.append(f"{p}: not a template file ({what}), ignored")
        return out

    def templates(self, species: str) -> list[LeafTemplate]:
        """The templates of a species, at least one (:class:`NotFoundError` naming the
        species and the library when it has none, or is unknown)."""
        ts = self[species]
        if not ts:
            raise NotFoundError(f"species {species!r} has no templates in the library "
                                f"{self._where()} (its folder "
                                f"{self._dirs_of(species)[0]} holds none)")
        return ts

    @staticmethod
    def _species_name(d: Path) -> str:
        try:
            return str(json.loads((d / _SPECIES_FILE).read_text(encoding="utf-8"))["species"])
        except (OSError, ValueError, KeyError, TypeError):
            return d.name

    def _dirs_of(self, species: str) -> list[Path]:
        """The species' directories, in search order (:class:`NotFoundError` if none)."""
        slug = species_slug(species)
        dirs = [r / slug for r in self._roots() if _is_species_dir(r / slug)]
        if not dirs:
            known = ", ".join(repr(s) for s in self.species()) or "none"
            raise NotFoundError(f"no species {species!r} in the library {self._where()} "
                                f"(known: {known})")
        return dirs

    def _where(self) -> str:
        return " + ".join(str(r) for r in [self.root, *(x.root for x in self.also)])

    def path(self, species: str, name: str) -> Path:
        """File of one template: the first in search order that exists, else where
        :meth:`add` would write it."""
        slug = species_slug(species)
        for r in self._roots():
            if (r / slug / f"{name}.json").is_file():
                return r / slug / f"{name}.json"
        return self.root / slug / f"{name}.json"

    def species_named(self, species: str) -> str:
        """The name ``species`` is stored under: that of the library's species with the same
        folder (:func:`species_slug`) whatever its spelling (``'Tomato'`` is a library's
        ``'tomato'``), else ``species`` itself."""
        d = self._species_dirs().get(species_slug(species))
        return species if d is None else self._species_name(d)

    # ------------------------------------------------------------------ reading
    def species(self) -> list[str]:
        """The species names, sorted by slug."""
        return [self._species_name(d) for d in self._species_dirs().values()]

    def names(self, species: str) -> list[str]:
        """Template names of a species, sorted (:class:`NotFoundError`, a KeyError, if unknown)."""
        return sorted({p.stem for d in self._dirs_of(species) for p in d.glob("*.json")
                       if not p.name.startswith((".", "_")) and p.is_file()})

    def load(self, species: str, name: str) -> LeafTemplate:
        """One template (:class:`NotFoundError`, a KeyError, if there is none of that name).

        A file read before and unchanged since (same size, modification time and inode) gives
        the same, immutable, template object again (:func:`_load_cached`), so that its
        instances' cache (:func:`leafsurf.library.instance.instance`) serves later calls."""
        p = self.path(species, name)
        if not p.is_file():
            raise NotFoundError(f"no template {name!r} for species {species!r} "
                                f"(there are: {', '.join(self.names(species))})")
        return _load_cached(p)

    def __getitem__(self, species: str) -> list[LeafTemplate]:
        return [self.load(species, n) for n in self.names(species)]

    def __iter__(self) -> Iterator[str]:
        return iter(self.species())

    def __len__(self) -> int:
        return len(self._species_dirs())

    def __contains__(self, species) -> bool:
        try:
            slug = species_slug(str(species))
        except ValueError:
            return False
        return any(_is_species_dir(r / slug) for r in self._roots())

    @property
    def n_templates(self) -> int:
        """Number of templates over all species."""
        return sum(len(self.names(s)) for s in self._species_dirs())

    def temporaries(self) -> list[Path]:
        """Leftovers of interrupted writes in this library's own directory: temporary files
        and species directories whose writer is gone
        (:func:`leafsurf._atomic.stale_in_directory`). Readers skip them; the next
        :meth:`add` removes them."""
        from .._atomic import stale_in_directory

        if not self.root.is_dir():
            return []
        dirs = [self.root] + [d for d in sorted(self.root.iterdir())
                              if d.is_dir() and not d.name.startswith((".", "_"))]
        return [Path(p) for d in dirs for p in stale_in_directory(d)]

    def __repr__(self) -> str:
        also = f", also={[str(x.root) for x in self.also]!r}" if self.also else ""
        return f"Library({str(self.root)!r}{also}, species={self.species()!r})"

    # ------------------------------------------------------------------ writing
    def add(self, template: LeafTemplate, *, name: str | None = None,
            overwrite: bool = False) -> str:
        """Store a template under its species, in this library's own directory; returns its
        name. Leftover temporaries of killed writers are removed first (:meth:`temporaries`).

        Parameters
        ----------
        template : LeafTemplate
        name : str, optional
            Default: the stem of ``template.source`` (or ``'leaf'``), with ``-2``, ``-3``, ...
            appended until free (also of the searched libraries' names). A given name is used
            as is.
        overwrite : bool
            Replace an existing template of the given ``name`` (otherwise that raises
            :class:`LeafsurfError`).
        """
        if not isinstance(template, LeafTemplate):
            raise TypeError(f"template: expected a LeafTemplate, got {type(template).__name__}")
        if name is not None and not _NAME_RE.match(name):
            raise ValueError(f"name: {name!r} must match {_NAME_RE.pattern}")
        self.create()
        with self._lock():
            return self._add_locked(template, name=name, overwrite=overwrite)

    def _add_locked(self, template: LeafTemplate, *, name: str | None,
                    overwrite: bool) -> str:
        """:meth:`add`'s work, the library created and its lock held by the caller."""
        slug = species_slug(template.species)
        self._check_species_place(template.species)
        self._remove_temporaries()
        self._write_manifest()
        d = self.root / slug
        # the species as its folder (here or in a searched library) names it, not as this
        # template spells it: one species, one name
        named = self.species_named(template.species)
        if template.species != named:
            from dataclasses import replace

            template = replace(template, species=named)
        if not d.is_dir():
            # built aside and renamed, so readers never see a species without its name
            tmp = self.root / f".{slug}.pid{os.getpid()}.new"
            if tmp.is_dir():                  # ours: a killed writer had our pid
                import shutil

                shutil.rmtree(tmp)
            tmp.mkdir()
            with atomic_write(tmp / _SPECIES_FILE) as fh:
                json.dump({"species": template.species}, fh)
            os.rename(tmp, d)
        taken = set(self.names(template.species))
        if name is None:
            stem = os.path.splitext(os.path.basename(template.source or ""))[0]
            base = _clean_name(stem) if stem else "leaf"
            name, k = base, 1
            while name in taken or (d / f"{name}.json").exists():
                k += 1
                name = f"{base}-{k}"
        elif (d / f"{name}.json").exists() and not overwrite:
            raise LeafsurfError(f"{d / (name + '.json')} exists; pass overwrite=True to "
                                "replace it")
        template.save(d / f"{name}.json")
        return name

    def _remove_temporaries(self) -> list[str]:
        from .._atomic import remove_paths

        return remove_paths(self.temporaries())

    def _write_manifest(self) -> None:
        m = self.root / _MANIFEST
        if not m.exists():
            with atomic_write(m) as fh:
                json.dump({"format": LIBRARY_FORMAT, "version": LIBRARY_VERSION}, fh)

    # ------------------------------------------------------------------ means
    def species_units(self, species: str, templates: Sequence[LeafTemplate] | None = None
                      ) -> dict[str | None, list[Path]]:
        """unit (:func:`leafsurf.units.unit_key`, None for none) -> the files of the
        species' templates in it (unreadable files left out). ``templates``: the species'
        templates as :meth:`templates` loaded them (one per name, in order), not read
        again."""
        from ..units import unit_key

        out: dict[str | None, list[Path]] = {}
        if species not in self:
            return out
        names = self.names(species)
        if templates is not None and len(templates) != len(names):
            templates = None                    # (the folder changed since: read it again)
        for i, name in enumerate(names):
            try:
                t = templates[i] if templates is not None else self.load(species, name)
            except LeafsurfError:
                continue
            out.setdefault(unit_key(t.units), []).append(self.path(species, name))
        return out

    def check_units(self, species: str, templates: Sequence[LeafTemplate] | None = None
                    ) -> None:
        """:class:`LeafsurfError` naming the template files when a species mixes templates
        without units with templates in units (their mean cannot be made); ``templates`` as
        for :meth:`species_units`."""
        units = self.species_units(species, templates)
        if None in units and len(units) > 1:
            bare = [str(p) for p in units[None]]
            have = ", ".join(sorted(k for k in units if k is not None))
            raise LeafsurfError(
                f"species {species!r}: templates without units ({', '.join(bare[:5])}"
                f"{', ...' if len(bare) > 5 else ''}) cannot be averaged with its templates in "
                f"{have}: their blade lengths are not comparable (refit them with --units, or "
                "move them to a species of their own)")

    def mean(self, species: str, *, rank: int | None = None, **options) -> LeafTemplate:
        """The species mean template (:func:`species_mean`; the spread is in its ``stats``);
        with ``rank``, the mean leaf of that rank on the plant (:func:`rank_mean`)."""
        templates = self.templates(species)
        self.check_units(species, templates)
        if rank is not None:
            return rank_mean(templates, rank, **options).template
        return species_mean(templates, **options).template


# ============================================================================ species mean
def half_widths(outline: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left (t >= 0) and right (t < 0) half-widths of a blade outline at stations ``s``.

    Parameters
    ----------
    outline : (b, 2) float
        Closed polygon in (s, t), units of the blade length.
    s : (j,) float

    Returns
    -------
    left, right : (j,) float
        ``max(0, max t)`` and ``max(0, -min t)`` over the cross-section of the blade at each
        s (0 where the line s = const misses it).
    """
    import shapely

    poly = shapely.Polygon(outline)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    lo = float(np.min(outline[:, 1])) - 1.0
    hi = float(np.max(outline[:, 1])) + 1.0
    lines = shapely.linestrings([[[si, lo], [si, hi]] for si in np.asarray(s, float)])
    left = np.zeros(len(lines))
    right = np.zeros(len(lines))
    for i, cut in enumerate(shapely.intersection(lines, poly)):
        if cut.is_empty:
            continue
        b = cut.bounds                       # (s0, t0, s1, t1)
        left[i] = max(0.0, b[3])
        right[i] = max(0.0, -b[1])
    # a cut through an outline's vertex (a pointed tip at s = 1) is a rounding error wide:
    # 0, so that the mean's grid nodes there coincide and are merged
    left[left < _ZERO_WIDTH] = 0.0
    right[right < _ZERO_WIDTH] = 0.0
    return left, right


def _boundary_edges(triangles: np.ndarray) -> np.ndarray:
    """(b, 2) vertex pairs of the edges used by exactly one triangle."""
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                triangles[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    return uniq[count == 1]


def relief_at(template: LeafTemplate, st: np.ndarray) -> np.ndarray:
    """The relief h at (s, t) points, also just outside the triangulated domain.

    Inside, ``template(st)``. A point outside (the reduced triangulation can be a little
    smaller than the outline; or rounding on the outline itself) takes the value at its
    nearest point on the triangulation's boundary (linear along the boundary edge), as the
    greedy reduction measures such points.

    Parameters
    ----------
    st : (n, 2) float, units of the blade length

    Returns
    -------
    (n,) float
    """
    st = np.asarray(st, float).reshape(-1, 2)
    h = np.asarray(template(st), float).reshape(-1)
    bad = ~np.isfinite(h)
    if bad.any():
        v = template.vertices
        e = _boundary_edges(template.triangles)
        a, b = v[e[:, 0]], v[e[:, 1]]
        d = b[:, :2] - a[:, :2]
        q = st[bad]
        rel = q[:, None, :] - a[None, :, :2]
        lam = np.clip(np.einsum("pek,ek->pe", rel, d) / np.maximum(np.einsum("ek,ek->e", d, d),
                                                                    1e-300), 0.0, 1.0)
        foot = a[None, :, :2] + lam[..., None] * d[None]
        k = np.argmin(np.sum((foot - q[:, None, :]) ** 2, axis=2), axis=1)
        lk = lam[np.arange(len(q)), k]
        h[bad] = (1 - lk) * a[k, 2] + lk * b[k, 2]
    return h


@dataclass(frozen=True, eq=False)
class MeanTemplate:
    """The mean of a species' templates on the normalized domain, with its spread.

    Attributes
    ----------
    species : str
    s : (j,) float
        Stations along the midrib, 0 (base) to 1 (tip), units of the blade length.
    u : (k,) float
        Relative widths, -1 (right margin) to 1 (left margin); t = u * width_left(s) for
        u >= 0 and u * width_right(s) for u < 0.
    width_left, width_right : (j,) float
        Mean half-widths (units of the blade length); a template contributes 0 where it
        does not reach s.
    width_left_std, width_right_std : (j,) float
        Their standard deviations over the templates (ddof=0).
    relief, relief_std : (j, k) float
        Mean and standard deviation (ddof=0) of h(s, u) over the templates that reach s
        (units of the blade length); NaN where none does.
    count : (j, k) int
        Number of templates averaged at each node.
    length, length_std : float
        Mean and standard deviation of the blade lengths, in ``template.units``.
    sources : list of str
        The templates' sources.
    template : LeafTemplate
        The mean as a LIN template: the (s, u) grid mapped to (s, t) with the mean
        half-widths, triangulated (constrained Delaunay) inside the mean outline.
    """

    species: str
    s: np.ndarray
    u: np.ndarray
    width_left: np.ndarray
    width_right: np.ndarray
    width_left_std: np.ndarray
    width_right_std: np.ndarray
    relief: np.ndarray
    relief_std: np.ndarray
    count: np.ndarray
    length: float
    length_std: float
    sources: list
    template: LeafTemplate

    def __repr__(self) -> str:
        units = f" {self.template.units}" if self.template.units else ""
        return (f"<MeanTemplate {self.species!r} of {len(self.sources)} templates: length "
                f"{self.length:.4g} +- {self.length_std:.3g}{units}, {len(self.s)} x "
                f"{len(self.u)} grid>")

    @property
    def outline(self) -> np.ndarray:
        """(b, 2) the mean outline in (s, t), counter-clockwise."""
        return self.template.outline

    def grid_st(self, width_left=None, width_right=None) -> tuple[np.ndarray, np.ndarray]:
        """(S, T), each (j, k): the (s, u) grid in (s, t) with the given (default: mean)
        half-widths."""
        wl = self.width_left if width_left is None else width_left
        wr = self.width_right if width_right is None else width_right
        return _grid_st(self.s, self.u, wl, wr)


def _grid_st(s, u, wl, wr) -> tuple[np.ndarray, np.ndarray]:
    S = np.repeat(np.asarray(s, float)[:, None], len(u), axis=1)
    T = np.where(u[None, :] >= 0, u[None, :] * np.asarray(wl)[:, None],
                 u[None, :] * np.asarray(wr)[:, None])
    return S, T


def _relief_grid(t: LeafTemplate, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(j, k) h of one template on the (s, u) grid; NaN at stations beyond its outline."""
    wl, wr = half_widths(t.outline, s)
    S, T = _grid_st(s, u, wl, wr)
    h = relief_at(t, np.column_stack([S.ravel(), T.ravel()])).reshape(S.shape)
    s0, s1 = float(t.outline[:, 0].min()), float(t.outline[:, 0].max())
    off = (s < s0 - 1e-9) | (s > s1 + 1e-9)
    h[off] = np.nan
    return h


def _mean_outline_ring(S: np.ndarray, T: np.ndarray) -> list[tuple[int, int]]:
    """Counter-clockwise boundary of the (j, k) grid: right margin (k = 0) base to tip, tip
    column, left margin (k = -1) tip to base, base column."""
    j, k = S.shape
    ring = [(a, 0) for a in range(j)]
    ring += [(j - 1, b) for b in range(1, k)]
    ring += [(a, k - 1) for a in range(j - 2, -1, -1)]
    ring += [(0, b) for b in range(k - 2, 0, -1)]
    return ring


#: most midrib samples a mean's bending keeps (more: resampled evenly over [0, 1])
_MAX_BEND_SAMPLES = 201


def _midrib_at(t: LeafTemplate, s: np.ndarray) -> np.ndarray:
    """(k, 3) a template's measured midrib at ``s``, continued straight along its end
    tangents beyond its samples (as :meth:`LeafTemplate.bend_points` does)."""
    bs, c = t.bend_s, t.midrib
    q = np.clip(s, bs[0], bs[-1])
    out = np.column_stack([np.interp(q, bs, c[:, j]) for j in range(3)])
    tan = t.frames[0]
    over = s - q
    return out + over[:, None] * np.where((over > 0)[:, None], tan[-1], tan[0])


def mean_bending(templates: Sequence[LeafTemplate],
                 weights: Sequence[float] | None = None) -> tuple[np.ndarray, ...]:
    """The (weighted) mean bending of templates: ``(bend_s (k,), midrib (k, 3), twist (k,))``.

    A plane-frame template's bending is a straight midrib (its arch is in its relief, which
    :func:`species_mean` averages); a midrib-frame one's arch is its midrib curve. Both are
    averaged here, segment by segment along s: each segment of the mean midrib points along
    the mean of the templates' segments and is as long as their mean length (so the mean of
    one template is its own midrib, and the mean midrib keeps the templates' arc length);
    the twist is the mean twist. ``bend_s``: the templates' own samples (their union, at most
    :data:`_MAX_BEND_SAMPLES`, else that many evenly over [0, 1]).
    """
    ts = list(templates)
    w = np.ones(len(ts)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    s = np.unique(np.concatenate([np.clip(t.bend_s, 0.0, 1.0) for t in ts] + [[0.0, 1.0]]))
    s = s[np.concatenate([[True], np.diff(s) > 1e-9])]     # (one sample of samples a
    s[-1] = 1.0                                              # rounding error apart)
    if len(s) > _MAX_BEND_SAMPLES:
        s = np.linspace(0.0, 1.0, _MAX_BEND_SAMPLES)
    seg = np.array([np.diff(_midrib_at(t, s), axis=0) for t in ts])          # (n, k-1, 3)
    d = np.einsum("n,nkj->kj", w, seg)
    length = np.einsum("n,nk->k", w, np.linalg.norm(seg, axis=2))
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(norm > 1e-12, d / np.maximum(norm, 1e-300), [1.0, 0.0, 0.0]) * length[:, None]
    start = np.einsum("n,nj->j", w, np.array([_midrib_at(t, s[:1])[0] for t in ts]))
    midrib = np.vstack([start, start + np.cumsum(d, axis=0)])
    twist = np.einsum("n,nk->k", w, np.array([np.interp(s, t.bend_s, t.twist) for t in ts]))
    return s, midrib, twist


def _grid_template(species: str, S, T, H, *, length: float, units, sources,
                   bending: tuple | None = None) -> LeafTemplate:
    """A LIN template on the mapped grid: nodes merged where they coincide (a zero
    half-width), the boundary of the grid as the outline, constrained Delaunay inside;
    ``bending`` = (bend_s, midrib, twist) (default: straight, untwisted)."""
    from .template import _width_profile
    from ..fitting.triangulation import triangulate

    j, k = S.shape
    pts = np.column_stack([S.ravel(), T.ravel()])
    key = np.round(pts / 1e-12).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    uniq = pts[first]
    hval = H.ravel()[first]
    ring_nodes = [inv[a * k + b] for a, b in _mean_outline_ring(S, T)]
    ring = [ring_nodes[0]]
    for r in ring_nodes[1:]:
        if r != ring[-1]:
            ring.append(r)
    if ring[-1] == ring[0]:
        ring.pop()
    ring = np.asarray(ring, np.int64)
    interior = np.setdiff1d(np.unique(inv), ring)
    tri = triangulate(uniq, ring, interior=interior)
    used = np.unique(tri.triangles)
    remap = np.full(len(uniq), -1, np.int64)
    remap[used] = np.arange(len(used))
    st = tri.points[used]
    h = hval[used]
    if not np.all(np.isfinite(h)):
        from scipy.spatial import cKDTree

        ok = np.isfinite(h)
        _, near = cKDTree(st[ok]).query(st[~ok])
        h[~ok] = h[ok][near]
    outline = tri.points[ring]
    wp = _width_profile(outline)
    if bending is None:
        bend_s = np.linspace(0.0, 1.0, 21)
        bending = (bend_s, np.column_stack([bend_s, np.zeros(21), np.zeros(21)]), np.zeros(21))
    bend_s, midrib, twist = bending
    straight = (np.allclose(midrib[:, 1:], 0.0, atol=1e-9) and np.allclose(twist, 0.0)
                and np.allclose(midrib[:, 0], bend_s, atol=1e-9))
    tmpl = LeafTemplate(
        species=species, method="lin", vertices=np.column_stack([st, h]),
        triangles=remap[tri.triangles], gradients=None, bend_s=bend_s, midrib=midrib,
        twist=twist, outline=outline, width_profile=wp, area=0.0, length=float(length),
        width=float(wp[:, 1].max() * length), petiole_length=0.0, units=units,
        source=f"mean of {len(sources)} templates", accuracy=None, rule=None,
        frame="plane" if straight else "midrib")
    return tmpl


#: smallest mean half-width kept at a grid station, units of the blade length (smaller is 0)
MIN_HALF_WIDTH = 1e-6


def mean_units(templates: Sequence[LeafTemplate]) -> str | None:
    """The unit a mean of ``templates`` gives its length in: the most common of their units
    (:func:`leafsurf.units.unit_key`; a tie goes to the first template's), None when none
    has one.

    Raises
    ------
    LeafsurfError
        Templates with a unit mixed with templates without one (their lengths cannot be
        compared), or with a unit name :mod:`leafsurf.units` does not know; the message names
        them.
    """
    from ..units import UNITS, unit_key

    keys = [unit_key(t.units) for t in templates]
    if all(k is None for k in keys):
        return None
    bare = [t.source or t.species for t, k in zip(templates, keys) if k is None]
    if bare:
        raise LeafsurfError(f"templates without units ({', '.join(bare[:5])}"
                            f"{', ...' if len(bare) > 5 else ''}) cannot be averaged with "
                            "templates in units: their blade lengths are not comparable (refit "
                            "them with --units, or keep them in another species)")
    unknown = sorted({k for k in keys if k not in UNITS})
    if unknown and len(set(keys)) > 1:
        known = ", ".join(sorted(set(keys) - set(unknown)))
        raise LeafsurfError(f"unknown length unit(s) {', '.join(map(repr, unknown))} cannot be "
                            f"converted to average with templates in {known}")
    counts = {k: keys.count(k) for k in keys}
    return max(dict.fromkeys(keys), key=lambda k: counts[k])


def template_length(t: LeafTemplate, units: str | None) -> float:
    """A template's blade length in ``units`` (as it is when either has no unit)."""
    from ..units import UNITS, unit_key

    have, want = unit_key(t.units), unit_key(units)
    if have is None or want is None or have == want or have not in UNITS or want not in UNITS:
        return float(t.length)
    return float(t.length) * UNITS[have] / UNITS[want]


def species_mean(templates: Sequence[LeafTemplate], *, n_s: int = 41,
                 n_u: int = 21, units: str | None = None) -> MeanTemplate:
    """The mean leaf of a species and its spread (see the module docstring).

    Parameters
    ----------
    templates : sequence of LeafTemplate
        One species (the same :func:`~leafsurf.library.template.species_slug`: another is a
        :class:`LeafsurfError`; the first template's species names the mean).
    n_s, n_u : int
        Grid size along s in [0, 1] and u in [-1, 1] (``n_u`` odd, so u = 0, the midrib, is
        a grid line).
    units : str, optional
        The unit of the mean's length (and its spread): a length unit of
        :mod:`leafsurf.units` (:func:`leafsurf.units.length_unit`: another name is an
        :class:`~leafsurf.OptionError`; stored as its short name). Default
        :func:`mean_units`: the most common of the templates' units; the others' lengths
        are converted. Templates without units cannot be averaged with templates in units,
        nor given a unit (:class:`LeafsurfError`).

    Returns
    -------
    MeanTemplate
        The spread is also stored in ``template.stats['mean']`` (JSON lists), so a saved
        mean template keeps it.
    """
    from dataclasses import replace

    templates = list(templates)
    if not templates:
        raise LeafsurfError("species_mean: no templates")
    species = {species_slug(t.species): t.species for t in templates}
    if len(species) > 1:
        raise LeafsurfError(f"species_mean: templates of {len(species)} species "
                            f"({', '.join(map(repr, sorted(species.values())))}); a mean is of "
                            "one species")
    have = mean_units(templates)
    if units is not None:
        from ..units import length_unit

        units = length_unit(units, "units")
        if have is None and units is not None:
            raise LeafsurfError(f"units: {units!r} asked for the mean, but its templates have "
                                "no units (their lengths cannot be converted)")
    units = have if units is None else units
    if n_s < 3 or n_u < 3 or n_u % 2 == 0:
        raise ValueError(f"n_s, n_u: need n_s >= 3 and odd n_u >= 3, got {n_s}, {n_u}")
    s = np.linspace(0.0, 1.0, n_s)
    u = np.linspace(-1.0, 1.0, n_u)
    widths = np.array([half_widths(t.outline, s) for t in templates])      # (n, 2, j)
    reliefs = np.array([_relief_grid(t, s, u) for t in templates])          # (n, j, k)
    count = np.sum(np.isfinite(reliefs), axis=0)
    with warnings.catch_warnings():                # all-NaN nodes (no template) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        relief = np.nanmean(reliefs, axis=0)
        relief_std = np.nanstd(reliefs, axis=0)
    wl, wr = widths[:, 0].mean(axis=0), widths[:, 1].mean(axis=0)
    # a half-width below MIN_HALF_WIDTH is the outline touching the station (a tip vertex
    # a hair past s = 1): its grid nodes are one point, not a sliver the triangulation's
    # snapping would merge into duplicates
    wl, wr = (np.where(w < MIN_HALF_WIDTH, 0.0, w) for w in (wl, wr))
    wl_sd, wr_sd = widths[:, 0].std(axis=0), widths[:, 1].std(axis=0)
    lengths = np.array([template_length(t, units) for t in templates], float)
    sources = [t.source or "" for t in templates]
    S, T = _grid_st(s, u, wl, wr)
    species = templates[0].species
    tmpl = _grid_template(species, S, T, relief, length=float(lengths.mean()),
                          units=units, sources=sources, bending=mean_bending(templates))

    def lst(a):
        return np.where(np.isfinite(a), a, None).tolist()

    stats = {"n_templates": len(templates), "sources": sources,
             "length_std": float(lengths.std()),
             "mean": {"s": s.tolist(), "u": u.tolist(), "width_left": wl.tolist(),
                      "width_right": wr.tolist(), "width_left_std": wl_sd.tolist(),
                      "width_right_std": wr_sd.tolist(), "relief": lst(relief),
                      "relief_std": lst(relief_std), "count": count.tolist()}}
    tmpl = replace(tmpl, stats=stats)
    tmpl = replace(tmpl, area=float(tmpl.mesh().area))
    return MeanTemplate(species=species, s=s, u=u, width_left=wl, width_right=wr,
                        width_left_std=wl_sd, width_right_std=wr_sd, relief=relief,
                        relief_std=relief_std, count=count, length=float(lengths.mean()),
                        length_std=float(lengths.std()), sources=sources, template=tmpl)


# ============================================================================ by rank
def _mean_from_grids(species, s, u, wl, wr, wl_sd, wr_sd, relief, relief_std, count, *,
                     length, length_std, units, sources, extra,
                     bending=None) -> MeanTemplate:
    """A MeanTemplate (and its LIN template) from mean grids, as :func:`species_mean` makes
    them; ``extra`` goes into the template's stats, ``bending`` as in :func:`_grid_template`."""
    from dataclasses import replace

    S, T = _grid_st(s, u, wl, wr)
    tmpl = _grid_template(species, S, T, relief, length=float(length), units=units,
                          sources=sources, bending=bending)

    def lst(a):
        return np.where(np.isfinite(a), a, None).tolist()

    stats = {"n_templates": len(sources), "sources": sources, "length_std": float(length_std),
             "mean": {"s": s.tolist(), "u": u.tolist(), "width_left": wl.tolist(),
                      "width_right": wr.tolist(), "width_left_std": wl_sd.tolist(),
                      "width_right_std": wr_sd.tolist(), "relief": lst(relief),
                      "relief_std": lst(relief_std), "count": np.asarray(count).tolist()},
             **extra}
    tmpl = replace(tmpl, stats=stats)
    tmpl = replace(tmpl, area=float(tmpl.mesh().area))
    return MeanTemplate(species=species, s=s, u=u, width_left=wl, width_right=wr,
                        width_left_std=wl_sd, width_right_std=wr_sd, relief=relief,
                        relief_std=relief_std, count=np.asarray(count), length=float(length),
                        length_std=float(length_std), sources=sources, template=tmpl)


def _blend(a, b, w):
    """(1 - w) a + w b, taking the finite one where the other is NaN."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    out = (1 - w) * a + w * b
    return np.where(np.isnan(a), b, np.where(np.isnan(b), a, out))


def template_ranks(templates: Iterable[LeafTemplate]) -> dict[int, list[LeafTemplate]]:
    """rank -> the templates of that rank (those without a rank left out), by rank."""
    out: dict[int, list[LeafTemplate]] = {}
    for t in templates:
        if t.rank is not None:
            out.setdefault(int(t.rank), []).append(t)
    return dict(sorted(out.items()))


def rank_mean(templates: Sequence[LeafTemplate], rank: int, **options) -> MeanTemplate:
    """The mean leaf of one rank on the plant, with its spread across plants (see the module
    docstring: interpolated between the neighbouring ranks where there are no templates of
    ``rank``, the nearest rank's beyond those scanned).

    Parameters
    ----------
    templates : sequence of LeafTemplate
        One species; those without a rank are left out.
    rank : int
        1 the lowest leaf on the plant.
    **options
        ``n_s``, ``n_u`` of :func:`species_mean`.

    Raises
    ------
    LeafsurfError
        No template has a rank (they were not built from whole plants with a stem label), or
        ``rank`` < 1 (ValueError; a bool or a non-number: TypeError). A rank beyond those
        scanned warns (naming them) and gives the nearest scanned rank's mean.
    """
    from dataclasses import replace

    if isinstance(rank, (bool, np.bool_)) or not isinstance(rank, (int, float, np.integer,
                                                                    np.floating)):
        raise TypeError(f"rank: a leaf rank is an integer >= 1, got {rank!r}")
    if int(rank) != rank or rank < 1:
        raise ValueError(f"rank: a leaf rank is an integer >= 1, got {rank!r}")
    rank = int(rank)
    by_rank = template_ranks(templates)
    if not by_rank:
        raise LeafsurfError("rank: no template of this species has a rank (ranks come from "
                            "whole plants built with --stem-label: leafsurf library build)")
    if not min(by_rank) <= rank <= max(by_rank):
        near = min(by_rank) if rank < min(by_rank) else max(by_rank)
        warnings.warn(f"rank {rank}: outside the ranks scanned ({', '.join(map(str, by_rank))}"
                      f"): the mean of rank {near}, the nearest", UserWarning, stacklevel=3)
    options.setdefault("units", mean_units([t for ts in by_rank.values() for t in ts]))
    ranks = list(by_rank)
    lower = [r for r in ranks if r <= rank]
    upper = [r for r in ranks if r >= rank]
    r0 = lower[-1] if lower else upper[0]
    r1 = upper[0] if upper else lower[-1]
    m0 = species_mean(by_rank[r0], **options)
    if r0 == r1:
        m = m0
        info = {"rank": rank, "from": [r0], "weight": 0.0}
        return replace(m, template=replace(m.template, stats={**m.template.stats,
                                                               "rank": info}))
    m1 = species_mean(by_rank[r1], **options)
    w = (rank - r0) / (r1 - r0)
    return _mean_from_grids(
        m0.species, m0.s, m0.u, _blend(m0.width_left, m1.width_left, w),
        _blend(m0.width_right, m1.width_right, w), _blend(m0.width_left_std, m1.width_left_std, w),
        _blend(m0.width_right_std, m1.width_right_std, w), _blend(m0.relief, m1.relief, w),
        _blend(m0.relief_std, m1.relief_std, w), m0.count + m1.count,
        length=(1 - w) * m0.length + w * m1.length,
        length_std=(1 - w) * m0.length_std + w * m1.length_std,
        units=m0.template.units, sources=m0.sources + m1.sources,
        extra={"rank": {"rank": rank, "from": [r0, r1], "weight": w}},
        bending=mean_bending([m0.template, m1.template], [1 - w, w]))


def plot_ranks(lib_or_templates: "Library | Iterable[LeafTemplate]", species: str,
               path_png: str | os.PathLike, *, dpi: int = 120) -> dict[int, MeanTemplate]:
    """Figure of a species' leaves by rank: the mean outline of each rank scaled by its mean
    blade length, stacked from the lowest rank up, with the +-1 sd band of the half-widths;
    and the blade length by rank (mean +-1 sd across plants, each template a dot). Written
    atomically; returns rank -> mean."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ts = _templates_of(lib_or_templates, species)
    by_rank = template_ranks(ts)
    if not by_rank:
        raise LeafsurfError(f"{species}: no template has a rank (build the library from whole "
                            "plants with --stem-label)")
    units = mean_units([t for v in by_rank.values() for t in v])
    means = {r: species_mean(v, units=units) for r, v in by_rank.items()}
    fig = Figure(figsize=(12, 5))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2, 1]})
    cmap = colormaps["viridis"]
    step = max(2.2 * max(float(np.max(m.width_left + m.width_right)) * m.length
                         for m in means.values()), 1e-9)
    for i, (r, m) in enumerate(means.items()):
        c = cmap(i / max(len(means) - 1, 1))
        y0 = i * step
        L = m.length
        o = np.vstack([m.outline, m.outline[:1]]) * L
        ax.fill_between(m.s * L, y0 + (m.width_left - m.width_left_std) * L,
                        y0 + (m.width_left + m.width_left_std) * L, color=c, alpha=0.25, lw=0)
        ax.fill_between(m.s * L, y0 - (m.width_right - m.width_right_std) * L,
                        y0 - (m.width_right + m.width_right_std) * L, color=c, alpha=0.25, lw=0)
        ax.plot(o[:, 0], y0 + o[:, 1], color=c, lw=1.6)
        ax.text(-0.02 * step, y0, f"rank {r} (n = {len(by_rank[r])})", ha="right",
                va="center", fontsize=8)
    units = units or "scan units"
    ax.set_aspect("equal")
    ax.set_yticks([])
    ax.set_xlabel(f"along the midrib ({units})")
    ax.set_title(f"{species}: mean outline by rank (±1 sd)")
    rs = list(means)
    bx.errorbar(rs, [means[r].length for r in rs], yerr=[means[r].length_std for r in rs],
                fmt="o-", color="tab:green", capsize=3, label="mean ±1 sd")
    for r, v in by_rank.items():
        bx.plot([r] * len(v), [template_length(t, units) for t in v], ".", color="0.5")
    bx.set_xlabel("rank (1 = lowest leaf)")
    bx.set_ylabel(f"blade length ({units})")
    bx.set_xticks(rs)
    bx.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path_png, dpi=dpi)
    return means


# ============================================================================ figure
def _templates_of(lib_or_templates, species: str) -> list[LeafTemplate]:
    if isinstance(lib_or_templates, Library):
        return lib_or_templates.templates(species)
    ts = list(lib_or_templates)
    slug = species_slug(species)
    same = [t for t in ts if species_slug(t.species) == slug]
    return same or ts


def plot_mean(lib_or_templates: "Library | Iterable[LeafTemplate]", species: str,
              path_png: str | os.PathLike, *, dpi: int = 120,
              mean: MeanTemplate | None = None) -> MeanTemplate:
    """Figure of a species mean: the mean outline with a +-1 sd band of the half-widths
    (and each template's outline), the mean relief h(s, t) as an image with contours, and
    the relief's standard deviation. Axes in units of the blade length. Written atomically;
    returns the mean (``mean``: that of these templates, already made).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ts = _templates_of(lib_or_templates, species)
    m = species_mean(ts) if mean is None else mean
    fig = Figure(figsize=(13, 4.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    ax = axes[0]
    for t in ts:
        o = np.vstack([t.outline, t.outline[:1]])
        ax.plot(o[:, 0], o[:, 1], color="0.7", lw=0.6)
    ax.fill_between(m.s, m.width_left - m.width_left_std, m.width_left + m.width_left_std,
                    color="tab:green", alpha=0.3, lw=0, label="±1 sd")
    ax.fill_between(m.s, -(m.width_right - m.width_right_std),
                    -(m.width_right + m.width_right_std), color="tab:green", alpha=0.3, lw=0)
    o = np.vstack([m.outline, m.outline[:1]])
    ax.plot(o[:, 0], o[:, 1], color="tab:green", lw=1.8, label="mean outline")
    ax.axhline(0, color="0.4", lw=0.5, ls=":")
    ax.set_title(f"{m.species}: mean outline (n = {len(ts)})")
    ax.legend(loc="upper right", fontsize=8)
    S, T = m.grid_st()
    for ax, data, title, cmap in ((axes[1], m.relief, "mean relief h", "viridis"),
                                  (axes[2], m.relief_std, "relief sd", "magma")):
        pc = ax.pcolormesh(S, T, np.ma.masked_invalid(data), shading="gouraud", cmap=cmap)
        if np.isfinite(data).sum() > 4 and np.nanmax(data) > np.nanmin(data):
            ax.contour(S, T, np.ma.masked_invalid(data), levels=8, colors="k",
                       linewidths=0.5)
        ax.plot(o[:, 0], o[:, 1], color="k", lw=0.8)
        fig.colorbar(pc, ax=ax, shrink=0.8, label="units of blade length")
        ax.set_title(title)
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlabel("s (blade lengths)")
    axes[0].set_ylabel("t (blade lengths, + = left)")
    fig.tight_layout()
    save_png(fig, path_png, dpi=dpi)
    return m


# ============================================================================ CLI helpers
class AlreadyStoredWarning(UserWarning):
    """A scan given to :func:`add_scans` was not fitted: the same scan (its file's bytes)
    with the same options is already a template of the species, or was given twice. The
    message says which; ``path`` and ``name`` (the template it is) are kept."""

    def __init__(self, message: str, path: str, name: str | None):
        super().__init__(message)
        self.path = path
        self.name = name


#: the defaults of ``leafsurf library add`` (and of :func:`add_scans`)
ADD_DEFAULTS = {"method": "cub", "accuracy": "1%"}


def templates_from_scans(paths: Iterable[str | os.PathLike], species: str, *,
                         method: str = ADD_DEFAULTS["method"],
                         accuracy: float | str = ADD_DEFAULTS["accuracy"],
                         blade_only: bool = True, errors: str = "raise",
                         **fit_options) -> list[LeafTemplate | None]:
    """Fit each scan (:func:`leafsurf.fitting.fit.fit_leaf`) and normalize it into a template of
    ``species``, in the order of ``paths``. The defaults are those of ``leafsurf library
    add``: CUB, 1 %.

    Options go to ``fit_leaf``; ``base`` (if given) also to
    :func:`leafsurf.library.template.template_from_fit`.

    Parameters
    ----------
    errors : {'raise', 'skip'}
        A scan that cannot be read or fitted (a :class:`LeafsurfError`): raise at once
        (``'raise'``), or give None in its place and warn with a :class:`SkippedScanWarning`
        saying the scan and why (``'skip'``).
    """
    from ..fitting.fit import fit_leaf
    from .template import template_from_fit

    check_choice(errors, "errors", ("raise", "skip"))
    species_slug(species)
    out: list[LeafTemplate | None] = []
    for p in paths:
        try:
            fit = fit_leaf(p, method=method, accuracy=accuracy, blade_only=blade_only,
                           **fit_options)
            out.append(template_from_fit(fit, species=species, base=fit_options.get("base")))
        except LeafsurfError as exc:
            if errors == "raise":
                raise
            message = str(exc)
            if os.fspath(p) not in message:
                message = f"{os.fspath(p)}: {message}"
            warnings.warn(SkippedScanWarning(message, os.fspath(p), exc), stacklevel=2)
            out.append(None)
    return out


def normal_options(options: dict) -> dict:
    """Fit options as they enter the build key: ``accuracy`` as a fraction
    (:func:`leafsurf.fitting.fit.parse_accuracy`: ``'1%'`` and ``0.01`` are one option) and
    ``units`` as its :func:`leafsurf.units.unit_key` (``'millimetre'`` is ``'mm'``)."""
    from ..fitting.fit import parse_accuracy
    from ..units import unit_key

    out = dict(options)
    if out.get("accuracy") is not None:
        out["accuracy"] = float(parse_accuracy(out["accuracy"]))
    out["units"] = unit_key(out.get("units"))
    return out


def _fit_defaults() -> dict:
    """:func:`leafsurf.fitting.fit.fit_leaf`'s keyword defaults."""
    import inspect

    from ..fitting.fit import fit_leaf

    return {k: p.default for k, p in inspect.signature(fit_leaf).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _key_options(options: Mapping) -> dict:
    """The options a scan key hashes: :data:`ADD_DEFAULTS` and ``blade_only`` filled in,
    the others left out where they are ``fit_leaf``'s default (the CLI passes
    ``rule='denoised'``, ``frame='auto'``; Python leaves them out: one key), normalized as a
    build's (:func:`normal_options`). A keyword ``fit_leaf`` gains later leaves keys as
    they were."""
    defaults = _fit_defaults()
    given = {k: v for k, v in options.items()
             if k in ADD_DEFAULTS or k not in defaults
             or not (isinstance(v, (str, int, float, bool, type(None)))
                     and type(v) is type(defaults[k]) and v == defaults[k])}
    return normal_options({**ADD_DEFAULTS, "blade_only": True, **given})


def _scan_keys(path: str | os.PathLike, options: Mapping) -> tuple[str | None, str | None]:
    """:func:`scan_key`, and the key the same add stored before keys left out fit_leaf's
    defaults (the options as given): a library written then still knows its scans."""
    import hashlib

    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except (OSError, TypeError):
        return None, None
    keys = []
    try:
        for opts in (_key_options(options),
                     normal_options({**ADD_DEFAULTS, "blade_only": True, **options})):
            g = h.copy()
            g.update(json.dumps(opts, sort_keys=True, default=str).encode())
            keys.append(g.hexdigest())
    except ValueError:
        return None, None                 # (a bad option: the fit says so)
    return keys[0], keys[1]


def scan_key(path: str | os.PathLike, options: Mapping) -> str | None:
    """SHA-256 of a scan file's bytes and the fit options (:func:`_key_options`: those given
    as ``fit_leaf``'s default and those left out make one key); None when the file cannot
    be read (the fit then says why). Stored as ``stats['scan_key']`` by
    :func:`add_scans`."""
    return _scan_keys(path, options)[0]


def _stored_scan_keys(lib: Library, species: str) -> dict[str, str]:
    """scan key -> template name, for the species' templates added by :func:`add_scans`."""
    if species not in lib:
        return {}
    out: dict[str, str] = {}
    for name in lib.names(species):
        try:
            stats = json.loads(lib.path(species, name).read_text(encoding="utf-8")).get("stats")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(stats, dict) and isinstance(stats.get("scan_key"), str):
            out.setdefault(stats["scan_key"], name)
    return out


def _searched_copy(lib: Library, species: str, path: str | os.PathLike) -> str | None:
    """Where a library ``lib`` searches (the bundled one) already holds a template of
    ``species`` from this very scan: a bundled sample scan (same file name and bytes as
    :func:`leafsurf.data.sample_scans`' file) whose name is a searched template's source.
    Those templates carry no scan key; storing the scan again would count it twice in the
    species mean. Returns ``'<library>: <species>/<name>'`` or None."""
    from ..data import sample_scans

    p = Path(os.fspath(path))
    sample = sample_scans().get(p.stem)
    if sample is None or not p.is_file():
        return None
    try:
        if p.resolve() != sample.resolve() and p.read_bytes() != sample.read_bytes():
            return None
    except OSError:
        return None
    for other in lib.also:
        if species not in other:
            continue
        for name in other.names(species):
            try:
                source = other.load(species, name).source
            except LeafsurfError:
                continue
            if source and os.path.basename(source) == p.name:
                where = "the bundled library" if _is_bundled(other.root) else str(other.root)
                return f"{where} as {other.species_named(species)}/{name}"
    return None


def _check_species_units(lib: Library, species: str, paths: list, templates: list, *,
                         errors: str) -> list:
    """Templates with units going into a species whose templates have none, or the other
    way round, are refused (the species mean could not be made any more): raise, or (with
    ``errors='skip'``) None in their place and a :class:`SkippedScanWarning`."""
    from ..units import unit_key

    stored = set(lib.species_units(species)) if species in lib else set()
    have = stored | {unit_key(t.units) for t in templates if t is not None}
    if not (None in have and len(have) > 1):
        return templates
    # what the species is in: its stored templates' units, else the first new template's
    ref = stored or {unit_key(next(t for t in templates if t is not None).units)}
    unitless = ref == {None}
    out = []
    for p, t in zip(paths, templates):
        if t is not None and (unit_key(t.units) is None) != unitless:
            if unitless:
                why = (f"{os.fspath(p)}: fitted in {t.units}, but the templates of species "
                       f"{species!r} have no units")
            else:
                why = (f"{os.fspath(p)}: fitted without units, but the templates of species "
                       f"{species!r} are in {', '.join(sorted(k for k in ref if k))}")
            exc = LeafsurfError(why + ": their blade lengths could not be averaged (give "
                                "the scan's unit with --units, units= in Python, or use "
                                "another species)")
            if errors == "raise":
                raise exc
            warnings.warn(SkippedScanWarning(str(exc), os.fspath(p), exc), stacklevel=3)
            t = None
        out.append(t)
    return out


def _open_for_adding(lib: "Library | str | os.PathLike", species: str | None = None) -> Library:
    """``lib`` as a Library that can be written, also for ``species`` (checked now; a
    missing one is created only by the first :meth:`Library.add`)."""
    if not isinstance(lib, Library):
        lib = Library(Path(lib), create="on_write")
    lib.check_writable(species)
    return lib


def add_scans(lib: "Library | str | os.PathLike", paths: Iterable[str | os.PathLike],
              species: str, *, errors: str = "raise",
              **options) -> tuple[Library | None, list[str | None]]:
    """Fit the scans into templates (:func:`templates_from_scans`, same options and
    defaults: CUB, 1 %, as ``leafsurf library add``) and add them to ``lib``.

    Before any fitting, the species name and that the library can be written (created) are
    checked (:meth:`Library.check_writable`: a read-only library, such as the bundled one,
    or an unwritable place raise :class:`LeafsurfError`). A scan whose file (its bytes)
    was already added to the species with the same options (``stats['scan_key']``,
    :func:`scan_key`), or that is given twice, is not fitted again: its name is the stored
    template's, with an :class:`AlreadyStoredWarning`.

    With ``errors='raise'`` (the default) all are fitted before any is added, so a scan that
    cannot be fitted leaves the library as it was. With ``errors='skip'`` the scans that can
    be fitted are added, and each one that cannot gets None in the names and a
    :class:`SkippedScanWarning` with the reason. ``lib`` may be a path: an existing library
    there is opened (and checked) before any fitting, a missing one is created only once
    there is a template to add (with none, the library returned is None).

    Returns
    -------
    (Library or None, list of str or None)
        The library and the templates' names, in the order of ``paths``.
    """
    from dataclasses import replace

    from ..fitting.fit import parse_accuracy
    from ..units import length_unit

    check_choice(errors, "errors", ("raise", "skip"))
    species_slug(species)
    parse_accuracy(options.get("accuracy", ADD_DEFAULTS["accuracy"]))   # once, not per scan
    length_unit(options.get("units"), "units")
    lib = _open_for_adding(lib, species)
    species = lib.species_named(species)      # ('Soybean' into a library's 'soybean': that)
    paths = list(paths)
    both = [_scan_keys(p, options) for p in paths]
    keys = [k for k, _ in both]
    stored = _stored_scan_keys(lib, species) if lib.root.is_dir() else {}
    for (k, legacy) in both:               # a template stored under the earlier key
        if k is not None and k not in stored and legacy in stored:
            stored[k] = stored[legacy]
    first: dict[str, int] = {}
    todo: list[int] = []
    searched: dict[int, str] = {}
    for i, (p, k) in enumerate(zip(paths, keys)):
        copy = _searched_copy(lib, species, p)
        if copy is not None:
            searched[i] = copy
            warnings.warn(AlreadyStoredWarning(
                f"{os.fspath(p)}: this scan is already in {copy} (read with your own): not "
                "added again, so the species mean does not count it twice",
                os.fspath(p), copy.rsplit("/", 1)[-1]), stacklevel=2)
        elif k is not None and k in stored:
            warnings.warn(AlreadyStoredWarning(
                f"{os.fspath(p)}: already in the library as {species}/{stored[k]} (the same "
                "scan with the same options): not added again", os.fspath(p), stored[k]),
                stacklevel=2)
        elif k is not None and k in first:
            warnings.warn(AlreadyStoredWarning(
                f"{os.fspath(p)}: given twice (the same scan as {os.fspath(paths[first[k]])}): "
                "added once", os.fspath(p), None), stacklevel=2)
        else:
            if k is not None:
                first[k] = i
            todo.append(i)
    templates = templates_from_scans([paths[i] for i in todo], species, errors=errors,
                                     **options)
    templates = _check_species_units(lib, species, [paths[i] for i in todo], templates,
                                     errors=errors)
    names: list[str | None] = [searched[i].rsplit("/", 1)[-1] if i in searched
                               else stored.get(k) for i, k in enumerate(keys)]
    for i, t in zip(todo, templates):
        if t is None:
            continue
        if keys[i] is None:
            names[i] = lib.add(t)
            continue
        t = replace(t, stats={**t.stats, "scan_key": keys[i]})
        lib.create()
        with lib._lock():
            # checked again under the lock: another writer may have stored the scan while
            # this one fitted it
            now = _stored_scan_keys(lib, species).get(keys[i])
            if now is None:
                names[i] = lib._add_locked(t, name=None, overwrite=False)
        if now is not None:
            names[i] = now
            warnings.warn(AlreadyStoredWarning(
                f"{os.fspath(paths[i])}: stored meanwhile by another writer as "
                f"{species}/{now} (the same scan with the same options): not added again",
                os.fspath(paths[i]), now), stacklevel=2)
    for i, k in enumerate(keys):                  # the second of a scan given twice
        if names[i] is None and k is not None and k in first and first[k] != i:
            names[i] = names[first[k]]
    return (lib if lib.root.is_dir() else None), names


def library_rows(lib: Library, species: str | None = None, *,
                 errors: list | None = None) -> list[dict]:
    """One dict per template (for ``leafsurf library list/show``): species, name, source,
    method, n_vertices, length, width, units, area (blade lengths squared), aspect, and
    library (the directory its file is in: ``lib`` itself or one it searches, such as the
    bundled library) and bundled (whether that is the bundled library).

    ``errors``: a list to append the message of each template file that cannot be read (it
    names the file), and of each folder that is not a species folder
    (:meth:`Library.problems`), instead of raising :class:`FormatError` at the first (the
    folders are then left out without a word)."""
    rows = []
    if errors is not None and species is None:
        errors.extend(lib.problems())
    for sp in ([species] if species is not None else lib.species()):
        for name in lib.names(sp):
            try:
                t = lib.load(sp, name)
            except LeafsurfError as exc:             # (FormatError, or a file unreadable)
                if errors is None:
                    raise
                errors.append(str(exc))
                continue
            root = lib.path(sp, name).parent.parent
            rows.append({"species": t.species, "name": name, "source": t.source,
                         "method": t.method, "n_vertices": len(t.vertices),
                         "length": t.length, "width": t.width, "units": t.units,
                         "area": t.area, "aspect": t.aspect, "library": str(root),
                         "bundled": _is_bundled(root)})
    return rows

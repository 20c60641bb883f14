"""Sphinx configuration of the leafsurf docs.

Build:  python -m sphinx -W -b html docs docs/_build/html   (``pip install -e '.[docs]'``)

Generated at build time (not in git): the API pages ``api/*.rst`` from each subpackage's
``__all__`` (so the reference lists exactly the public names), their autosummary stubs
(``api/generated/``), the command reference ``cli_reference.md`` from
:func:`leafsurf.cli.build_parser`, and the gallery ``auto_examples/`` from ``examples/``.
The benchmarks page includes every ``benchmarks/results/*.md``.
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: the checkout; a copy of docs/ built elsewhere (as tests/test_docs.py does, so that a test
#: writes nothing into the checkout) names it in LEAFSURF_ROOT
ROOT = Path(os.environ.get("LEAFSURF_ROOT", HERE.parent)).resolve()
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))
os.environ.setdefault("MPLBACKEND", "Agg")

import leafsurf  # noqa: E402
from _cli_table import cli_reference  # noqa: E402

project = "leafsurf"
author = "leafsurf developers"
copyright = "leafsurf developers, MIT License"
release = version = leafsurf.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "examples/README.txt", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "auto_examples/*.md5",
                    "auto_examples/*.json"]
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]

# --------------------------------------------------------------------------- API reference
SUBPACKAGES = ("scans", "fitting", "library", "lsystem", "canopy", "export")
#: modules whose public names a subpackage's page lists too (not re-exported by the package)
EXTRA_MODULES = {"lsystem": ("lpy",)}
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False
add_module_names = False



def _targets(mod, relative_to: str | None = None) -> list[str]:
    """The public classes and functions of a subpackage by the dotted path where each is
    defined (``~leafsurf.scans.clean.clean``: a name can equal its module's), sorted by name."""
    out = []
    for n in sorted(mod.__all__, key=str.lower):
        obj = getattr(mod, n)
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue                                 # constants: described in their modules
        package = relative_to or mod.__name__
        if obj.__module__ != mod.__name__ and not obj.__module__.startswith(package):
            continue                                 # re-exported from elsewhere
        where = obj.__module__.removeprefix(package + ".")
        out.append(f"~{where}.{obj.__qualname__}" if where != package else
                   f"~{obj.__qualname__}")
    return out


def _api_pages() -> None:
    """Write ``api/NAME.rst`` for each subpackage: its docstring and an autosummary of its
    ``__all__`` (rewritten only when changed, so rebuilds stay incremental)."""
    api = HERE / "api"
    api.mkdir(exist_ok=True)
    for name in SUBPACKAGES:
        mod = importlib.import_module(f"leafsurf.{name}")
        title = f"leafsurf.{name}"
        lines = [title, "=" * len(title), "", f".. automodule:: leafsurf.{name}",
                 "   :no-members:", "", f".. currentmodule:: leafsurf.{name}", "",
                 ".. autosummary::", "   :toctree: generated", ""]
        lines += [f"   {t}" for t in _targets(mod)]
        for extra in EXTRA_MODULES.get(name, ()):
            sub = importlib.import_module(f"leafsurf.{name}.{extra}")
            lines += [f"   {t}" for t in _targets(sub, relative_to=mod.__name__)]
        text = "\n".join(lines) + "\n"
        path = api / f"{name}.rst"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def _cli_page() -> None:
    path = HERE / "cli_reference.md"
    text = cli_reference()
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_api_pages()
_cli_page()

# --------------------------------------------------------------------------- gallery
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    "write_computation_times": False,
}

# --------------------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = "leafsurf"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "navbar_align": "left",
}
html_show_sourcelink = False


# --------------------------------------------------------------------------- benchmarks
def _include_results(app, docname, source) -> None:
    """Append every ``benchmarks/results/*.md`` to the benchmarks page."""
    if docname != "benchmarks":
        return
    files = sorted((ROOT / "benchmarks" / "results").glob("*.md"))
    parts = [f"\n```{{include}} {Path(os.path.relpath(f, HERE)).as_posix()}\n```\n"
             for f in files]
    if not files:
        parts = ["\nNo results yet: run the scripts in `benchmarks/`.\n"]
    source[0] += "".join(parts)


def setup(app):
    app.connect("source-read", _include_results)

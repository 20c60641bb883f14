"""The docs: the README's command table is the parser's, and the Sphinx docs build with -W
(warnings are errors), gallery included, so a broken reference, docstring or example fails."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS))

from _cli_table import cli_rows, cli_table, readme_table  # noqa: E402


def test_readme_command_table_is_the_parser_s():
    """Regenerate with ``python docs/_cli_table.py --write``."""
    assert readme_table((ROOT / "README.md").read_text()) == cli_table(), (
        "README.md's command table differs from leafsurf.cli.build_parser(): run "
        "'python docs/_cli_table.py --write'")


def test_command_table_has_every_option():
    """Every option of every command (nested ones included) is in its row."""
    from _cli_table import _subcommands
    from leafsurf.cli import build_parser

    rows = {command: options for command, options, _ in cli_rows()}
    assert "`--library LIBRARY`" in rows["leafsurf library add SCANS..."]
    assert "`--units UNITS`" in rows["leafsurf fit SCAN"]
    nested = ("leafsurf library ", "leafsurf lsystem ")      # commands with subcommands
    by_command = {c.split(" ", 2)[1] if not c.startswith(nested) else
                  " ".join(c.split()[1:3]): o for c, o in rows.items()}
    n = 0
    for command, parser, _ in _subcommands(build_parser()):
        options = by_command[command.removeprefix("leafsurf ")]
        for action in parser._actions:
            if action.option_strings and "--help" not in action.option_strings:
                assert any(f"`{flag}" in options for flag in action.option_strings), (
                    command, action.option_strings)
                n += 1
    assert n > 50


@pytest.mark.slow
def test_sphinx_builds_without_warnings(tmp_path):
    pytest.importorskip("sphinx", reason="the docs extra is not installed: pip install -e '.[docs]'")
    for extension in ("pydata_sphinx_theme", "numpydoc", "myst_parser", "sphinx_gallery"):
        pytest.importorskip(extension, reason="the docs extra is not installed")
    # a copy of docs/, so that the build (API stubs, gallery) writes nothing into the checkout
    src = tmp_path / "docs"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns(
        "_build", "api", "auto_examples", "cli_reference.md", "__pycache__"))
    out = tmp_path / "html"
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT), LEAFSURF_ROOT=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(src), str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-6000:]
    for page in ("index", "fitting", "library", "placing", "models", "canopies", "formats",
                 "benchmarks", "contributing", "cli_reference", "api"):
        assert (out / f"{page}.html").is_file(), page
    for name in ("scans", "fitting", "library", "lsystem", "canopy", "export"):
        assert (out / "api" / f"{name}.html").is_file(), name
    assert (out / "api" / "generated" / "leafsurf.fitting.fit.fit_leaf.html").is_file()
    # the gallery ran: one rendered figure per example
    for example in ("plot_fit_scan", "plot_build_library", "plot_canopy_light"):
        assert (out / "auto_examples" / f"{example}.html").is_file(), example
        assert (out / "_images" / f"sphx_glr_{example}_001.png").stat().st_size > 10_000
    # every benchmark results file is on the benchmarks page
    page = (out / "benchmarks.html").read_text()
    for results in sorted((ROOT / "benchmarks" / "results").glob("*.md")):
        title = results.read_text().splitlines()[0].lstrip("# ").strip()
        assert title.split(":")[0] in page, results.name
    assert "leafsurf fit" in (out / "cli_reference.html").read_text()

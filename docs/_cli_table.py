"""The command table of README.md and the docs' command reference, made from the parser.

``python docs/_cli_table.py`` prints the README's table; ``python docs/_cli_table.py --write``
replaces it in README.md (between the ``<!-- cli-table -->`` markers). ``tests/test_docs.py``
checks that README.md holds exactly this table, so it cannot drift from
:func:`leafsurf.cli.build_parser`.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- cli-table -->", "<!-- /cli-table -->"


def _subcommands(parser: argparse.ArgumentParser, prefix: str = "leafsurf"):
    """(command words, parser, help) of every leaf command, in ``--help`` order."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                nested = [a for a in sub._actions if isinstance(a, argparse._SubParsersAction)]
                if nested:
                    yield from _subcommands(sub, f"{prefix} {name}")
                else:
                    yield f"{prefix} {name}", sub, helps.get(name) or ""


def _option(action: argparse.Action) -> str | None:
    """How one option reads in the table: ``--method lin|cub``, ``-o OUTPUT``, ``--json``."""
    if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
        return None
    if not action.option_strings:
        name = action.metavar or action.dest
        text = name.upper() + ("..." if action.nargs in ("+", "*") else "")
        return text
    flag = min(action.option_strings, key=len) if action.dest == "output" else max(
        action.option_strings, key=len)
    if action.nargs == 0:
        return flag
    if action.choices:
        value = "|".join(map(str, action.choices))
    else:
        value = action.metavar or action.dest.upper()
    more = "..." if action.nargs in ("+", "*") else ""
    return f"{flag} {value}{more}"


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def cli_rows(parser: argparse.ArgumentParser | None = None) -> list[tuple[str, str, str]]:
    """(command with its positional arguments, options, what it does) per command."""
    if parser is None:
        from leafsurf.cli import build_parser

        parser = build_parser()
    rows = []
    for command, sub, help_ in _subcommands(parser):
        positional = [_option(a) for a in sub._actions if not a.option_strings]
        options = [_option(a) for a in sub._actions if a.option_strings]
        rows.append((" ".join([command, *filter(None, positional)]),
                     " ".join(f"`{_md(o)}`" for o in options if o), help_))
    return rows


def cli_table(parser: argparse.ArgumentParser | None = None) -> str:
    """The README's command table (Markdown), every option of every command."""
    lines = ["| command | options | what it does |", "|---|---|---|"]
    lines += [f"| `{_md(c)}` | {o} | {_md(h)} |" for c, o, h in cli_rows(parser)]
    return "\n".join(lines) + "\n"


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The docs' command reference: each command's ``--help``, as argparse prints it."""
    if parser is None:
        from leafsurf.cli import build_parser

        parser = build_parser()
    out = ["# Command reference", "",
           "Every command's `--help`, generated from the parser (`leafsurf.cli.build_parser`). "
           "Errors are printed as `leafsurf: error: ...` and exit with 1 (2 for usage errors).",
           ""]
    import os

    os.environ.setdefault("COLUMNS", "96")
    for command, sub, help_ in _subcommands(parser):
        out += [f"## `{command}`", "", help_ + ("." if help_ and not help_.endswith(".") else ""),
                "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(out)


def readme_table(text: str) -> str:
    """The table between the markers in README text ('' when the markers are missing)."""
    m = re.search(re.escape(BEGIN) + r"\n(.*?)" + re.escape(END), text, re.S)
    return m.group(1) if m else ""


def main(argv: list[str]) -> int:
    table = cli_table()
    if "--write" not in argv:
        sys.stdout.write(table)
        return 0
    readme = ROOT / "README.md"
    text = readme.read_text()
    if BEGIN not in text:
        print("README.md has no <!-- cli-table --> markers", file=sys.stderr)
        return 1
    text = re.sub(re.escape(BEGIN) + r"\n.*?" + re.escape(END),
                  lambda _m: f"{BEGIN}\n{table}{END}", text, flags=re.S)
    readme.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

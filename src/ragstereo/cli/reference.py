"""``docs/cli.md``, the reference of every command and option, written from the parser itself.

    python -m ragstereo.cli.reference > docs/cli.md

A test regenerates it and compares, so the page cannot drift from the options the tool takes.
"""

from __future__ import annotations

import argparse

HEADER = """# Command-line reference

Every command of `ragstereo` and every option it takes, generated from the parser
(`python -m ragstereo.cli.reference > docs/cli.md`; a test checks that this page is current).
`ragstereo COMMAND --help` prints the same.
"""


def _flag(action: argparse.Action) -> str:
    names = ", ".join(f"`{name}`" for name in action.option_strings) or f"`{action.dest.upper()}`"
    if action.nargs == 0:
        return names
    if action.choices is not None:
        return f"{names} {{{'|'.join(str(c) for c in action.choices)}}}"
    metavar = action.metavar or (action.dest.upper() if action.option_strings else "")
    return f"{names} {metavar}".rstrip()


def _cell(text: str | None) -> str:
    return " ".join((text or "").split()).replace("|", "\\|").replace("%%", "%")


def _default(action: argparse.Action) -> str:
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or action.required:
        return ""
    return f"`{action.default}`"


def markdown() -> str:
    """The page: per command its description and a table of its arguments."""
    from ragstereo.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parts = [HEADER]
    for name, command in sub.choices.items():
        parts.append(f"\n## `ragstereo {name}`\n\n{_cell(command.description)}\n\n"
                     "| argument | default | what it does |\n|---|---|---|\n")
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            required = " (required)" if action.required and action.option_strings else ""
            parts.append(f"| {_cell(_flag(action))}{required} | {_default(action)} | {_cell(action.help)} |\n")
    return "".join(parts)


if __name__ == "__main__":
    print(markdown(), end="")

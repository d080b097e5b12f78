"""The ``ragstereo`` command line. The only place that sees every option, prints, and sets seeds.

Each module registers its commands with ``common.command``; the import order below is the order of
``ragstereo --help``."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from ragstereo.cli import data, train, runs, studies, inference, evaluate, export  # noqa: F401  (they register, in --help order)
from ragstereo.cli.common import COMMANDS, DISTRIBUTED_COMMANDS, load_stream, resolve_device
from ragstereo.core.launch import launch_environment
from ragstereo.cli.run_settings import resolve_preset

__all__ = ["build_parser", "main", "load_stream", "resolve_device", "resolve_preset"]


def build_parser() -> argparse.ArgumentParser:
    from ragstereo import __version__

    parser = argparse.ArgumentParser(prog="ragstereo", description="Continual stereo matching with "
                                     "Reusable Architecture Growth (RAG).")
    parser.add_argument("--version", action="version", version=f"ragstereo {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, configure, _) in COMMANDS.items():
        configure(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def os_error_text(exc: OSError) -> str:
    """One line for an OS error: ragstereo's own message, or the file and what went wrong with it."""
    if exc.filename is None:
        return str(exc)
    if isinstance(exc, FileExistsError):  # mkdir where a file stands
        return f"{exc.filename}: a file stands where a folder is needed"
    return f"{exc.filename}: {exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.command is None:
        parser.print_help()
        return 2
    _, _, run = COMMANDS[args.command]
    try:
        if args.command in DISTRIBUTED_COMMANDS:  # the others run in one process whatever the environment says
            launch = launch_environment()
            if launch["WORLD_SIZE"] > 1 and launch["RANK"] > 0:
                sys.stdout = open(os.devnull, "w")  # under torchrun only rank 0 speaks
        return run(args)
    except (ValueError, RuntimeError) as exc:  # FormatError, CheckpointError, FolderOwned, ... are ValueErrors
        print(f"ragstereo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a read-only folder, ...: the file and the cause, no traceback
        print(f"ragstereo {args.command}: error: {os_error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130

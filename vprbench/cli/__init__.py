"""The ``vprbench`` command line (also ``python -m vprbench``): a thin layer over plain
functions, one module per group of commands (:mod:`~vprbench.cli.run`,
:mod:`~vprbench.cli.check`, :mod:`~vprbench.cli.reports`, :mod:`~vprbench.cli.gate`,
:mod:`~vprbench.cli.catalog`, :mod:`~vprbench.cli.data`) over this small parser.

Errors the user can fix (bad protocol, unknown names, missing files) print one line
and no traceback. Exit codes (docs/cli.md has the same table):

====  =====================================================================
code  meaning
====  =====================================================================
0     success
1     ``vprbench gate`` found a regression
2     bad input or usage: protocol, option, file or folder (one line says which)
130   interrupted (Ctrl-C); finished cells are kept and a rerun resumes
====  =====================================================================
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Sequence
from typing import Any

from vprbench import __version__
from vprbench.cli import catalog, check, data, gate, reports
from vprbench.cli import run as run_command
from vprbench.cli.common import Builders, Help, example_text
from vprbench.errors import VPRBenchError, one_line

EXIT_CODES = """exit codes:
  0    success
  1    'vprbench gate' found a regression
  2    bad input or usage (protocol, option, file or folder; one line says which)
  130  interrupted (Ctrl-C); finished cells are kept and a rerun resumes"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vprbench",
        description="Robustness benchmark for omnidirectional visual place recognition.",
        epilog=example_text("vprbench run protocols/quickstart.yaml") + "\n\n" + EXIT_CODES,
        formatter_class=Help,
    )
    parser.add_argument("--version", action="version", version=f"vprbench {__version__}")

    # -q / -v work before or after the sub-command (vprbench -q run ... / run ... -q); the
    # sub-command's copies default to SUPPRESS so they never overwrite the main one's
    def loudness(p: argparse.ArgumentParser, default: Any) -> None:
        loud = p.add_mutually_exclusive_group()
        loud.add_argument(
            "-q", "--quiet", action="store_const", const=-1, dest="verbosity", default=default,
            help="print warnings and errors only (run.log keeps everything)",
        )  # fmt: skip
        loud.add_argument(
            "-v", "--verbose", action="store_const", const=1, dest="verbosity", default=default,
            help="also print debug lines (every stage of every cell)",
        )  # fmt: skip

    loudness(parser, None)
    verbosity = argparse.ArgumentParser(add_help=False)
    loudness(verbosity, argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help: str, example: str, *, extra: str = "") -> argparse.ArgumentParser:
        epilog = example_text(example) + (f"\n\n{extra}" if extra else "")
        return sub.add_parser(
            name, help=help, description=help, epilog=epilog, formatter_class=Help,
            parents=[verbosity],
        )  # fmt: skip

    cli = Builders(command)
    for group in (run_command, check, reports, gate, catalog, data):
        group.add(cli)
    return parser


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    for action in parser._subparsers._group_actions if parser._subparsers else []:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def _unknown_command(parser: argparse.ArgumentParser, argv: Sequence[str]) -> str | None:
    """A "did you mean" line when the first word is not a sub-command (None when it is)."""
    words = [a for a in argv if not a.startswith("-")]
    if not words or (
        argv[0].startswith("-") and argv[0] not in ("-q", "-v", "--quiet", "--verbose")
    ):
        return None
    commands = _commands(parser)
    if words[0] in commands:
        return None
    close = difflib.get_close_matches(words[0], commands, n=1)
    hint = f"; did you mean '{close[0]}'?" if close else f" (choose from {', '.join(commands)})"
    return f"vprbench: error: unknown command '{words[0]}'{hint}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:  # what a newcomer types first: the commands, not a usage error
        parser.print_help(sys.stderr)
        return 2
    unknown = _unknown_command(parser, argv)
    if unknown:
        print(unknown, file=sys.stderr)
        return 2
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help / --version (0) or a usage error (2)
        return int(exc.code or 0)
    from vprbench.runlog import configure_console

    configure_console(getattr(args, "verbosity", None) or 0)
    from vprbench.faults import os_error_line, sigterm_as_interrupt

    try:
        with sigterm_as_interrupt():
            return args.func(args)
    except VPRBenchError as exc:  # one line even if a message embeds a line break
        print(f"vprbench: error: {one_line(str(exc))}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # an environment fault outside the writers: still one line
        print(f"vprbench: error: {os_error_line(exc, doing='use')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        why = "terminated (SIGTERM)" if str(exc) == "SIGTERM" else "interrupted"
        print(f"vprbench: {why}; finished cells are kept and a rerun resumes", file=sys.stderr)
        return 143 if str(exc) == "SIGTERM" else 130


if __name__ == "__main__":
    sys.exit(main())

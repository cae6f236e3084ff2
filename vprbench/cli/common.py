"""What every command module of the CLI shares: loading a protocol, the help formatter,
and the builders of a sub-command and its common options."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


def load(args: argparse.Namespace) -> Any:
    """The protocol a command names, validated as ``run`` validates it."""
    from vprbench.validate import load_protocol

    return load_protocol(args.protocol, args.set, profile=args.profile)


class Help(argparse.RawDescriptionHelpFormatter):
    """A real default shown beside each option that has one and does not name it yet;
    examples in the epilog kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default in (None, False, [], argparse.SUPPRESS):
            return text
        return f"{text} (default: {default})"


def example_text(*lines: str) -> str:
    return "example:\n" + "\n".join(f"  {line}" for line in lines)


@dataclass
class Builders:
    """``command(name, help, example, extra=...)`` adds a sub-command; ``overrides(p)``
    adds ``--profile`` and ``--set``; ``folders(p)`` adds ``--results`` and ``--cache``."""

    command: Callable[..., argparse.ArgumentParser]

    @staticmethod
    def overrides(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--profile", help="apply the protocol's profiles.<NAME> (e.g. paper); renames the run"
        )
        p.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY.PATH=VALUE",
            help="override a protocol key (value parsed as YAML); may repeat",
        )

    @staticmethod
    def folders(p: argparse.ArgumentParser) -> None:
        p.add_argument("--results", help="results root (default: the protocol's outputs.dir)")
        p.add_argument("--cache", help="render/descriptor cache folder (default: RESULTS/cache)")

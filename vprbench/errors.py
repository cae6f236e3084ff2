"""Errors the CLI turns into one clear line and a non-zero exit code."""

import reprlib


class VPRBenchError(Exception):
    """Base class for user-facing errors (bad input, unknown names, missing files)."""

    exit_code = 1


class ProtocolError(VPRBenchError):
    """A protocol file (or an override) is invalid; raised before any work starts."""

    exit_code = 2


class RegistryError(VPRBenchError):
    """An unknown or colliding plug-in name."""

    exit_code = 2


class UsageError(VPRBenchError):
    """A command-line option has an impossible value."""

    exit_code = 2


def excerpt(value: object, limit: int = 60) -> str:
    """``str(value)`` cut to ``limit`` characters, so no error line echoes a huge input."""
    # reprlib bounds the work too: a YAML alias bomb's repr would take forever.
    text = value if isinstance(value, str) else reprlib.repr(value)
    if len(text) <= limit:
        return text
    return f"{text[: limit - 1]}… ({len(text)} characters)"

"""Errors the CLI turns into one clear line and a non-zero exit code."""

import reprlib


class VPRBenchError(Exception):
    """Base class for user-facing errors (bad input, unknown names, missing files).

    All exit 2 ("bad input or usage"): exit code 1 means only that a gate found a
    regression, so a script can tell the two apart.
    """

    exit_code = 2


class ProtocolError(VPRBenchError):
    """A protocol file (or an override) is invalid; raised before any work starts."""

    exit_code = 2


class RegistryError(VPRBenchError):
    """An unknown or colliding plug-in name."""

    exit_code = 2


class UsageError(VPRBenchError):
    """A command-line option has an impossible value."""

    exit_code = 2


class ResourceError(VPRBenchError, OSError):
    """The environment refused a write or a lock (disk full, read-only, not a directory).

    Also an OSError, so code that tolerates a failed optional write (a cache that only
    saves time) keeps doing so.
    """

    exit_code = 2


def one_line(text: str) -> str:
    """``text`` with line breaks and other unprintable characters escaped (``a\\nb``)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def excerpt(value: object, limit: int = 60) -> str:
    """``str(value)`` cut to ``limit`` characters, so no error line echoes a huge input.

    On one line (:func:`one_line`), whatever the input held.
    """
    # reprlib bounds the work too: a YAML alias bomb's repr would take forever.
    text = one_line(value if isinstance(value, str) else reprlib.repr(value))
    if len(text) <= limit:
        return text
    return f"{text[: limit - 1]}… ({len(text)} characters)"

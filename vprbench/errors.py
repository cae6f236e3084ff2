"""Errors the CLI turns into one clear line and a non-zero exit code."""


class VPRBenchError(Exception):
    """Base class for user-facing errors (bad input, unknown names, missing files).

    Exit code 2: exit code 1 means only "the gate found a regression".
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


class ResourceError(VPRBenchError):
    """The environment refused a write or a lock (disk full, read-only, not a directory)."""

    exit_code = 2

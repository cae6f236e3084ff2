"""Where a zoo model's weights file comes from: a path, or ``${VAR}`` naming one (torch-free).

A describer conf ``weights: ${VPRBENCH_COSPLACE_WEIGHTS}`` reads the path from that
environment variable, so one protocol (``protocols/zoo.yaml``) serves every machine; a
path given with ``--set`` replaces it. An unset or empty variable means "no weights":
the run matrix then lists the cell as skipped with the reason instead of failing
(:func:`missing_weights`), and building the describer raises.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def expand_weights(value: str | Path | None) -> Path | None:
    """``value`` with each ``${VAR}`` replaced by its environment value; None when nothing is left.

    >>> os.environ["VPRBENCH_DOCTEST_W"] = "/w/cosplace.pth"
    >>> expand_weights("${VPRBENCH_DOCTEST_W}")
    PosixPath('/w/cosplace.pth')
    >>> expand_weights("${VPRBENCH_UNSET_DOCTEST_W}") is None
    True
    """
    if value is None:
        return None
    text = _VAR.sub(lambda m: os.environ.get(m.group(1), ""), str(value)).strip()
    return Path(text).expanduser() if text else None


def missing_weights(name: str, conf: dict[str, Any] | None) -> str:
    """Why describer ``name`` has no weights file ('' when it has one or needs none).

    Only a conf whose ``weights`` names environment variables that are all unset counts
    as "not given"; a literal path that does not exist is an error at build time, not a
    skip, so a typo never passes silently.
    """
    value = (conf or {}).get("weights")
    if not isinstance(value, str) or not _VAR.search(value):
        return ""
    if expand_weights(value) is not None:
        return ""
    names = ", ".join(m.group(1) for m in _VAR.finditer(value))
    return f"describer '{name}' has no weights file ({names} not set; or --set its conf.weights)"


def weights_file_inputs(value: Any) -> dict[str, str] | None:
    """``build_inputs`` of a describer whose tensors all come from the local weights file
    ``value`` (its conf ``weights``): the file's sha256 and torch's version (its reader).
    None when ``value`` names no file: building the describer then says what is wrong."""
    from vprbench.describe.fingerprint import library_inputs
    from vprbench.seals import file_sha256

    path = expand_weights(value) if isinstance(value, (str, Path)) else None
    if path is None or not path.is_file():
        return None
    return {"weights": file_sha256(path), **library_inputs("torch")}


def weights_provenance(value: Any) -> dict[str, Any] | None:
    """Which checkpoint a conf ``weights`` names, for every result to record: as given
    (``${VAR}`` included), the resolved path, its size and its sha256. None when it names
    no file (the build says what is wrong)."""
    from vprbench.seals import file_sha256

    path = expand_weights(value) if isinstance(value, (str, Path)) else None
    if path is None or not path.is_file():
        return None
    path = path.resolve()
    return {
        "given": str(value),
        "path": str(path),
        "bytes": path.stat().st_size,
        "sha256": file_sha256(path),
    }

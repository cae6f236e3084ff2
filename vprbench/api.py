"""The Python entry point: run a protocol (an object or a YAML path) and get its results.

    >>> import vprbench
    >>> result = vprbench.run("protocols/quickstart.yaml", overrides=["localization.d=1.0"],
    ...                       results="/tmp/results")              # doctest: +SKIP
    >>> result.summary[["cell", "condition", "recall_at_1"]]       # doctest: +SKIP
    >>> result.queries.head(); result.out_dir                      # doctest: +SKIP

It is the same run as ``vprbench run``: the same results folder, ``run.log``, report and
folder rules (another protocol's folder is refused unless ``overwrite=True``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from vprbench.protocol import Protocol

if TYPE_CHECKING:
    from vprbench.run import RunResult

__all__ = ["run"]


def run(
    protocol_or_path: Protocol | str | Path,
    overrides: list[str] | None = None,
    *,
    results: str | Path | None = None,
    cache: str | Path | None = None,
    profile: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
) -> RunResult:
    """Run a protocol and return a :class:`~vprbench.run.RunResult`.

    ``protocol_or_path``: a :class:`~vprbench.protocol.Protocol` or a protocol YAML file.
    ``overrides``: ``"key.path=value"`` strings, as ``--set`` (value parsed as YAML).
    ``results``: the results root (default: the protocol's ``outputs.dir``); ``cache``:
    the render/descriptor cache (default ``<results>/cache``). ``profile``: apply the
    protocol's ``profiles.<name>``. The result has ``summary`` and ``queries``
    (DataFrames), ``out_dir`` (the results folder) and ``manifest``.
    """
    from vprbench.protocol import apply_overrides, apply_profile, load_protocol, parse_protocol
    from vprbench.run import run_protocol

    overrides = list(overrides or [])
    if isinstance(protocol_or_path, Protocol):
        source = "<protocol>"
        protocol = protocol_or_path
        if overrides or profile:
            raw = protocol.model_dump(mode="json")
            if profile:
                raw = apply_profile(raw, profile, source)
            protocol = parse_protocol(apply_overrides(raw, overrides, source), source)
        source = ""
    else:
        protocol = load_protocol(protocol_or_path, overrides, profile=profile)
        source = str(protocol_or_path)
    return run_protocol(
        protocol,
        overrides=overrides,
        results_root=Path(results) if results is not None else None,
        cache_dir=Path(cache) if cache is not None else None,
        progress=progress,
        source=source,
        profile=profile,
        overwrite=overwrite,
    )

"""Changes to a raw protocol before it is parsed: ``--set key.path=value`` overrides,
``profiles.<name>``, and reading a protocol file into a raw dict."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from vprbench.errors import ProtocolError, excerpt
from vprbench.protocol_input import MAX_DEPTH, load_yaml, read_text


def read_raw(
    path: Path, overrides: list[str] | None = None, profile: str | None = None
) -> dict[str, Any]:
    """A protocol file as a raw dict (bounded: see :mod:`vprbench.protocol_input`), with
    ``profile`` and then ``overrides`` applied; not yet validated."""
    source = str(path)
    raw = load_yaml(read_text(path, source), source)
    if raw is None:
        raise ProtocolError(f"{source}: empty protocol file")
    if isinstance(raw, dict):
        if profile:
            raw = apply_profile(raw, profile, source)
        raw = apply_overrides(raw, overrides or [], source)
    return raw


def apply_overrides(raw: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw protocol dict."""
    for item in overrides:
        key, sep, text = item.partition("=")
        shown = excerpt(item)
        if not sep or not key:
            raise ProtocolError(f"--set {shown!r}: expected KEY.PATH=VALUE")
        value = load_yaml(text, f"--set {shown!r}")
        _set_key(raw, key, value, f"--set {shown!r}", f" in {source}")
    return raw


def _set_key(raw: dict[str, Any], key: str, value: Any, where: str, suffix: str = "") -> None:
    """Set ``key.path`` (list items by index) in ``raw``; errors start with ``where``."""
    node: Any = raw
    parts = key.split(".")
    if len(parts) > MAX_DEPTH:
        raise ProtocolError(f"{where}: key path deeper than {MAX_DEPTH} levels")
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
            continue
        if not isinstance(node, dict):
            path = ".".join(parts[: depth + 1])
            raise ProtocolError(f"{where}: '{excerpt(path)}' is not a mapping{suffix}")
        node = node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list) and last.isdigit() and int(last) < len(node):
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        parent = ".".join(parts[:-1])
        raise ProtocolError(f"{where}: '{excerpt(parent)}' is not a mapping{suffix}")


def apply_profile(raw: dict[str, Any], profile: str, source: str) -> dict[str, Any]:
    """Apply the ``profiles.<profile>`` overrides (``key.path: value``) of a raw protocol."""
    profiles = raw.get("profiles") or {}
    if not isinstance(profiles, dict):
        raise ProtocolError(
            f"{source}: profiles: expected a mapping of profile name: overrides, got "
            f"{excerpt(profiles)}"
        )
    if profile not in profiles:
        known = ", ".join(excerpt(name) for name in sorted(profiles)) or "none"
        if len(known) > 300:
            known = f"{len(profiles)} profiles"
        raise ProtocolError(
            f"{source}: profiles: no profile '{excerpt(profile)}' (defined: {known})"
        )
    overrides = profiles[profile]
    where = f"{source}: profiles.{excerpt(profile)}"
    if not isinstance(overrides, dict):
        raise ProtocolError(f"{where}: expected a mapping of key.path: value")
    for key, value in overrides.items():
        if not key:
            raise ProtocolError(f"{where}: expected key.path keys, got an empty key")
        # a copy of the value as read (re-parsing its JSON text made 1e-05 a string)
        _set_key(raw, key, copy.deepcopy(value), f"{where}.{excerpt(key)}")
    raw["name"] = f"{raw.get('name', '')}-{profile}"
    return raw

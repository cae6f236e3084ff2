"""Weights files as tensor state dicts: reading them safely, and the key layouts of releases.

:func:`read_state_dict` reads a file as tensors only (``torch.load(weights_only=True)``,
never pickled code), unwrapped from training checkpoints and ``nn.DataParallel``;
a :class:`Layout` says how a release names a network's tensors, and
:func:`load_layouts` / :func:`match_layouts` check a file strictly against the layouts
a model declares, naming the first bad key in one line.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from vprbench.errors import VPRBenchError

__all__ = ["OWN", "Layout", "Rename", "load_layouts", "match_layouts", "read_state_dict"]

Rename = tuple[str, str | Callable[[re.Match[str]], str]]


def _load_error(exc: Exception) -> str:
    """The informative first sentence of a ``torch.load`` error (they span many lines)."""
    text = str(exc)
    found = re.search(r"WeightsUnpickler error:\s*(.+)", text)
    text = found.group(1) if found else text
    line = next((t.strip() for t in text.splitlines() if t.strip()), type(exc).__name__)
    return re.sub(r"\x1b\[[0-9;]*m", "", line).split(". ")[0]


def read_state_dict(path: Path, mmap: bool = False) -> dict[str, torch.Tensor]:
    """Read a tensor state dict (never pickled code), unwrapped, without the ``module.``
    segments that ``nn.DataParallel`` adds (``module.x``, a NetVLAD's ``encoder.module.x``).

    ``mmap``: map the file instead of reading it (its shapes are known, its values are
    read only if used), where the file's format allows it.
    """
    try:
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
        except Exception:  # an old (non-zip) format cannot be mapped: read it
            if not mmap:
                raise
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for bad or pickled files
        raise VPRBenchError(
            f"cannot read weights file '{path}' as a torch state dict: {_load_error(exc)}"
        ) from None
    # Lightning and training checkpoints hold the weights one level down.
    for wrapper in ("model_state_dict", "state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(wrapper), dict):
            obj = obj[wrapper]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise VPRBenchError(
            f"weights file '{path}' does not hold a state dict (a mapping of names to tensors)"
        )
    return {_unwrapped(str(k)): v for k, v in obj.items()}


def _unwrapped(key: str) -> str:
    """``key`` without nn.DataParallel's ``module.`` segments."""
    return re.sub(r"(^|\.)module\.", r"\1", key)


@dataclass(frozen=True)
class Layout:
    """How a released checkpoint names this network's tensors.

    ``renames`` map the network's own keys to the release's, first matching pattern wins
    (``re.sub`` on the whole key, count 1); ``ignore`` are key prefixes of the release
    that the network does not use (e.g. a norm the head skips). Identity renames: the
    harness's own layout (a saved :class:`ZooNet` state dict).
    """

    name: str
    renames: tuple[Rename, ...] = ()
    ignore: tuple[str, ...] = ()

    def official(self, key: str) -> str:
        for pattern, repl in self.renames:
            new, n = re.subn(pattern, repl, key, count=1)
            if n:
                return new
        return key


OWN = Layout("vprbench")


def _first_problem(got: Mapping[str, torch.Tensor], want: Mapping[str, tuple[int, ...]]) -> str:
    """'' when keys and shapes agree, else the first bad key (in ``want``'s order) and a count."""
    problems: list[str] = []
    for key, shape in want.items():
        if key not in got:
            problems.append(f"'{key}' is missing")
        elif tuple(got[key].shape) != shape:
            problems.append(f"'{key}' has shape {tuple(got[key].shape)}, expected {shape}")
    problems += [f"'{key}' is unexpected" for key in got if key not in want]
    if not problems:
        return ""
    more = f" ({len(problems)} bad keys in all)" if len(problems) > 1 else ""
    return f"first bad key {problems[0]}{more}"


def load_layouts(model: nn.Module, path: Path, layouts: tuple[Layout, ...], what: str) -> str:
    """Load ``path`` into ``model`` strictly in the best-matching layout; return its name.

    The layout sharing most key names with the file is checked key by key and shape by
    shape (in the release's names); any difference raises one line naming the first bad
    key, and nothing is loaded.
    """
    layout, got = match_layouts(model, read_state_dict(path), layouts, what, path)
    names = {layout.official(k): k for k in model.state_dict()}
    model.load_state_dict({names[k]: v for k, v in got.items()}, strict=True)
    return layout.name


def match_layouts(
    model: nn.Module,
    state: Mapping[str, torch.Tensor],
    layouts: tuple[Layout, ...],
    what: str,
    path: Path,
) -> tuple[Layout, dict[str, torch.Tensor]]:
    """The layout of ``layouts`` in which ``state`` is exactly ``model``'s (names and
    shapes; ``model`` may live on the meta device), and the tensors it uses; else one
    line naming the first bad key."""
    own = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    best: tuple[int, Layout, dict[str, str]] | None = None
    for layout in layouts:
        names = {layout.official(k): k for k in own}
        overlap = len(names.keys() & state.keys())
        if best is None or overlap > best[0]:
            best = (overlap, layout, names)
    assert best is not None
    overlap, layout, names = best
    if overlap == 0:
        options = ", ".join(lay.name for lay in layouts)
        first = next(iter(state), None)
        raise VPRBenchError(
            f"weights file '{path}' holds no key of {what} in any known layout ({options}); "
            f"first key: {first!r}"
        )
    got = {k: v for k, v in state.items() if not k.startswith(layout.ignore)}
    problem = _first_problem(got, {o: own[k] for o, k in names.items()})
    if problem:
        raise VPRBenchError(
            f"weights file '{path}' does not match {what} in the {layout.name} layout: {problem}"
        )
    return layout, got

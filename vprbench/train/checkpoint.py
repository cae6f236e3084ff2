"""Training checkpoints: their directory's key, the files, writing, reading, resuming.

Checkpoints: ``checkpoint_dir/step_XXXXXX.pt`` (XXXXXX = steps done), written atomically
(:func:`save_checkpoint`) every ``checkpoint_every`` steps of :func:`~vprbench.train.train`
and after the last; each holds the model and optimizer state dicts, the step, the RNG
state (:func:`rng_state`), the loss and ``w`` history, the run's config hash and who
trained it (:func:`trained_on`: the thread count and CPU model of each stretch of
steps), and a ``.sha256`` sidecar written after it. Calling :func:`~vprbench.train.train`
again with the same directory resumes from the last intact one (:func:`intact_checkpoints`; a
damaged one is removed); a different config is an error. Name the directory with
:func:`checkpoint_key` so different configurations never share one.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import torch
from torch import nn

from vprbench.errors import VPRBenchError
from vprbench.results import cpu_info, write_atomic
from vprbench.seals import (
    file_sha256,
    remove_with_sidecar,
    sidecar_damage,
    write_sidecar_digest,
)

__all__ = [
    "CHECKPOINT_RE",
    "CHECKPOINT_VERSION",
    "checkpoint_key",
    "checkpoints",
    "extend_trained_on",
    "intact_checkpoints",
    "load_checkpoint",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
    "trained_on",
]

CHECKPOINT_RE = re.compile(r"^step_(\d{6,})\.pt$")
#: Bumped when the checkpoint layout changes, so old checkpoints are not resumed.
CHECKPOINT_VERSION = 1


def checkpoint_key(config: dict[str, Any], data_fingerprint: str, seed: int) -> str:
    """sha256 hex of the training config, the training data's fingerprint and the seed.

    Use it (or a prefix) as the checkpoint directory name, so runs that differ in any
    of the three never resume each other. ``config`` must be JSON-serialisable (values
    that are not are hashed by ``str``).

        >>> checkpoint_key({"loss": "TL", "lr": 0.001}, "abc", 0)[:12]  # doctest: +SKIP
        '1f0c...'
    """
    payload = {"config": config, "data": data_fingerprint, "seed": seed}
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def checkpoints(checkpoint_dir: Path) -> list[Path]:
    """The ``step_XXXXXX.pt`` files of a directory, by step (empty when there is none)."""
    checkpoint_dir = Path(checkpoint_dir)
    if not checkpoint_dir.is_dir():
        return []
    found = [
        (int(m.group(1)), p)
        for p in checkpoint_dir.iterdir()
        if (m := CHECKPOINT_RE.match(p.name)) and p.is_file()
    ]
    return [p for _, p in sorted(found)]


def load_checkpoint(path: Path, model: nn.Module | None = None) -> dict[str, Any]:
    """Read a checkpoint written by :func:`train`; load its weights into ``model`` if given.

    A checkpoint whose ``.sha256`` sidecar does not match its bytes is refused.
    """
    damage = sidecar_damage(Path(path))
    if damage is not None and damage != "no checksum":
        raise VPRBenchError(f"cannot read checkpoint '{path}': {damage}")
    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for bad files
        raise VPRBenchError(f"cannot read checkpoint '{path}': {exc}") from None
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise VPRBenchError(
            f"'{path}' is not a vprbench training checkpoint (version {CHECKPOINT_VERSION})"
        )
    if model is not None:
        model.load_state_dict(state["model"])
    return state


def intact_checkpoints(checkpoint_dir: Path | None) -> tuple[list[Path], list[str]]:
    """:func:`checkpoints` of ``checkpoint_dir`` (none for None) that a run may resume from,
    and "name: why" of each damaged one found (and removed) at their end."""
    discarded: list[str] = []
    found = checkpoints(checkpoint_dir) if checkpoint_dir is not None else []
    while found and (damage := sidecar_damage(found[-1])) is not None:
        # never resume from a damaged checkpoint: drop it and go on from the one before
        discarded.append(f"{found[-1].name}: {damage}")
        remove_with_sidecar(found.pop())
    return found, discarded


def save_checkpoint(checkpoint_dir: Path, step: int, state: dict[str, Any]) -> None:
    """Write ``state`` as ``checkpoint_dir/step_XXXXXX.pt`` atomically, then its digest."""
    path = Path(checkpoint_dir) / f"step_{step:06d}.pt"
    digest: list[str] = []

    def write(tmp: Path) -> None:
        # through a file object, torch names the archive's folder "archive", not after the
        # temporary file, so one state always gives the same bytes
        with open(tmp, "wb") as f:
            torch.save(state, f)
        digest.append(file_sha256(tmp))  # of the bytes that are renamed into place

    write_atomic(path, write)
    # the digest goes last: a kill between the two leaves a checkpoint that is not used
    write_sidecar_digest(path, digest[0])


def rng_state(device: torch.device) -> dict[str, torch.Tensor]:
    state = {"cpu": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict[str, torch.Tensor], device: torch.device) -> None:
    torch.set_rng_state(state["cpu"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


#: what makes two trainings' float sums differ (a resumed training compares them)
TRAINED_ON_KEYS = ("threads", "cpu", "cpu_vector_extensions", "device")


def trained_on(step: int, device: torch.device) -> dict[str, Any]:
    """Who trains from ``step`` on: torch's intra-op thread count, the CPU model and its
    vector extensions, the device.

    Recorded because the thread count changes the order of float sums, and a training of
    thousands of steps amplifies those last bits into different weights (issue 23 saw one
    cell several points apart between 1 and 2 threads). The extensions too: two CPUs
    with the same model name ("AMD EPYC") but other extensions pick other kernels (one
    BH training 2.4 points of room accuracy apart, docs/experiments.md)."""
    cpu = cpu_info()
    return {
        "from_step": int(step),
        "threads": torch.get_num_threads(),
        "cpu": cpu["cpu"],
        "cpu_vector_extensions": cpu["cpu_vector_extensions"],
        "device": device.type,
    }


def extend_trained_on(
    history: list[dict[str, Any]], now: dict[str, Any], where: Any
) -> tuple[list[dict[str, Any]], str | None]:
    """``history`` of a resumed training with ``now`` appended when the machine changed,
    and the one line to log about it (None when it did not)."""
    if not history:
        return [now], None
    last = history[-1]
    if all(last.get(k) == now.get(k) for k in TRAINED_ON_KEYS):
        return history, None
    same_ext = last.get("cpu_vector_extensions") == now.get("cpu_vector_extensions")
    line = (
        f"train: resuming {where} at step {now['from_step']} with {now['threads']} "
        f"thread(s) on {now['cpu']}{'' if same_ext else ' with other vector extensions'} "
        f"({now['device']}); its earlier steps ran with "
        f"{last.get('threads')} on {last.get('cpu')} ({last.get('device')}), so the weights "
        "may differ from an uninterrupted training's"
    )
    return [*history, now], line

"""Turn a device string from a protocol or the command line into a ``torch.device``.

torch is imported inside the function so that importing this module stays cheap.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from vprbench.errors import VPRBenchError, excerpt

if TYPE_CHECKING:
    import torch

_DEVICE_RE = re.compile(r"^(cpu|cuda|mps)(:(\d+))?$")


def check_device_name(device: str) -> None:
    """The syntax of a device string (no hardware probed): a protocol's ``device`` is
    checked by validate, whether or not this machine has that device."""
    spec = device.strip().lower()
    if spec != "auto" and _DEVICE_RE.match(spec) is None:
        raise VPRBenchError(
            f"unknown device '{excerpt(device)}' (use 'auto', 'cpu', 'cuda', 'cuda:N' or 'mps')"
        )


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """Resolve ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"mps"`` to a torch device.

    ``"auto"`` picks CUDA when it is available and the CPU otherwise. Asking for an
    accelerator that is not there is an error rather than a silent CPU fallback, so a
    run never reports CPU timings as GPU ones.

        >>> resolve_device("cpu")
        device(type='cpu')
    """
    import torch

    if isinstance(device, torch.device):
        device = str(device)
    if not isinstance(device, str):
        raise VPRBenchError(f"device must be a string such as 'auto' or 'cuda:0', got {device!r}")
    spec = device.strip().lower()
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    match = _DEVICE_RE.match(spec)
    if match is None:
        raise VPRBenchError(
            f"unknown device '{device}' (use 'auto', 'cpu', 'cuda', 'cuda:N' or 'mps')"
        )
    kind, index = match.group(1), match.group(3)
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise VPRBenchError(f"device '{device}' requested but CUDA is not available")
        count = torch.cuda.device_count()
        if index is not None and int(index) >= count:
            raise VPRBenchError(f"device '{device}' requested but only {count} CUDA device(s)")
    elif kind == "mps" and not torch.backends.mps.is_available():
        raise VPRBenchError(f"device '{device}' requested but MPS is not available")
    return torch.device(spec)

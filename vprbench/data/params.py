"""What a file-based adapter reads from ``dataset.params``, and where it finds the files.

:class:`ImageParams` (the parameters every file-based adapter accepts; see
:mod:`vprbench.data.images`) and :func:`parse_params` (a misspelt key gets a "did you
mean"); :func:`resolve_root` and :func:`locate_environment` (the dataset root from the
parameter or an environment variable, then the environment's folder in it);
:func:`is_image_file` and :func:`list_folder` for scanning a layout.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from vprbench.errors import ProtocolError, RegistryError, VPRBenchError

__all__ = [
    "IMAGE_EXTENSIONS",
    "ImageParams",
    "is_image_file",
    "list_folder",
    "locate_environment",
    "parse_params",
    "resolve_root",
]

#: File name extensions taken to be images when a layout is scanned.
IMAGE_EXTENSIONS = frozenset(
    {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pnm"}
)


def is_image_file(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_EXTENSIONS and not path.name.startswith(".")


def list_folder(folder: Path, what: str = "folder") -> list[Path]:
    """The entries of ``folder``, sorted; an unreadable folder is one VPRBenchError line."""
    try:
        return sorted(Path(folder).iterdir())
    except OSError as exc:
        raise VPRBenchError(
            f"{folder}: cannot read this {what} ({exc.strerror or exc}); check its permissions"
        ) from None


class ImageParams(BaseModel):
    """The parameters every file-based adapter accepts (adapters subclass this)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    root: str | None = None
    size: tuple[Annotated[int, Field(ge=4, le=8192)], Annotated[int, Field(ge=4, le=16384)]] = (
        128,
        512,
    )
    on_bad_image: Literal["error", "skip"] = "error"
    check: Literal["header", "full"] = "header"
    cache: bool = True
    workers: int = Field(4, ge=1, le=64)


P = TypeVar("P", bound=BaseModel)


def _fields_at(model: type[BaseModel], loc: Sequence[Any]) -> list[str]:
    """Field names of the (nested) model that ``loc`` points into."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(current, "model_fields", {}).get(part)
        if field is None:
            return []
        args = getattr(field.annotation, "__args__", ()) or (field.annotation,)
        current = next((a for a in args if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if current is None:
            return []
    return list(getattr(current, "model_fields", {}))


def parse_params(model: type[P], params: Any) -> P:
    """Validate ``params`` against ``model``; errors are a ProtocolError "key: message"."""
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ProtocolError(f"expected a mapping of parameters (got {params!r})")
    try:
        return model.model_validate(params)
    except ValidationError as exc:
        errors = exc.errors()  # an unknown key explains a missing one (a misspelt name)
        err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
        loc = ".".join(str(p) for p in err["loc"]) or "<params>"
        if err["type"] == "extra_forbidden":
            fields = _fields_at(model, err["loc"])
            close = difflib.get_close_matches(str(err["loc"][-1]), fields, n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            msg = f"unknown parameter{hint} (known: {', '.join(fields)})"
        else:
            msg = err["msg"]
            if err["type"] != "missing" and "input" in err:
                msg += f" (got {err['input']!r})"
        raise ProtocolError(f"{loc}: {msg}") from None


def _how_to_point(env_var: str | None) -> str:
    how = "point at it with dataset.params.root (or --set dataset.params.root=PATH)"
    return how + (f" or the environment variable {env_var}" if env_var else "")


def resolve_root(
    value: str | None, env_var: str | None, dataset: str, holds: str, child: str | None = None
) -> Path:
    """The dataset root from the parameter, else from ``env_var``; it must be a folder.

    ``holds`` says what the root should hold and ``child`` which path in it is wanted
    (both only for the error message).
    """
    source = "dataset.params.root"
    if value is None and env_var:
        value = os.environ.get(env_var) or None
        source = f"environment variable {env_var}"
    if value is None:
        raise ProtocolError(
            f"root: no {dataset} root given (the folder that holds {holds}); "
            + _how_to_point(env_var)
        )
    root = Path(value).expanduser()
    if not root.is_dir():
        looked = root / child if child else root
        raise ProtocolError(
            f"root: {dataset} root {root} (from {source}) does not exist or is not a folder; "
            f"looked for {looked}; " + _how_to_point(env_var)
        )
    return root


def locate_environment(
    value: str | None,
    env_var: str | None,
    dataset: str,
    environment: str,
    known: Sequence[str],
    holds: str,
) -> Path:
    """``<root>/<environment>``: the root must exist, and the environment folder in it."""
    root = resolve_root(value, env_var, dataset, holds, environment)
    folder = root / environment
    if folder.is_dir():
        return folder
    found = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    close = difflib.get_close_matches(environment, found, n=1, cutoff=0.5) or (
        difflib.get_close_matches(environment, known, n=1, cutoff=0.5)
    )
    hint = f"; did you mean '{close[0]}'?" if close else ""
    raise RegistryError(
        f"no {dataset} environment '{environment}': looked for the folder {folder}{hint} "
        f"(found: {', '.join(found) or 'nothing'}); if the dataset is elsewhere, "
        + _how_to_point(env_var)
    )

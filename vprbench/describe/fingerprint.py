"""What a describer's fingerprint hashes besides its conf: the code it runs and its weights.

Both are derived by the harness, never asked of the plug-in, so a plug-in cannot forget
them:

- :func:`code_hash`: the code (comments, docstrings and layout left out) of the Python
  files the class depends on. For a plug-in, every ``.py`` file of the top-level
  package it lives in, or, for a single-module plug-in, the module and the modules of
  its folder that it imports (transitively). For a built-in, the
  ``vprbench`` modules its class hierarchy imports (transitively), so editing a helper
  such as ``describe/layers.py`` expires the descriptors of every model that uses it,
  while editing the report code expires nothing.
- :func:`tensor_hash`: sha256 of the names, dtypes, shapes and values of every parameter
  and buffer of a torch ``nn.Module``, recomputed only when a tensor changed (every
  in-place update, an optimizer step or ``load_state_dict``, bumps its ``_version``).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import sys
from pathlib import Path
from typing import Any

#: A package with more files than this is hashed through its imports only (a plug-in
#: that lives inside some huge package should not read all of it).
MAX_PACKAGE_FILES = 2000


def _module_file(root: Path, name: str) -> Path | None:
    """The file of module ``name`` under ``root`` (a ``sys.path``-style folder), if any."""
    parts = name.split(".")
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _stamp(path: Path) -> tuple[int, int]:
    """(mtime_ns, size): the key under which a file's parse is reused (0, 0: unreadable)."""
    try:
        st = path.stat()
    except OSError:
        return (0, 0)
    return (st.st_mtime_ns, st.st_size)


def _imported_names(path: Path, module: str) -> frozenset[str]:
    """Absolute names of the modules ``path`` (module ``module``) imports, statically."""
    return _imported_names_at(path, module, _stamp(path))


# The describers of one run share most of their files; each would parse them again.
# Keyed by the file's stamp, so an edited (and reloaded) module is read anew.
@functools.cache
def _imported_names_at(path: Path, module: str, stamp: tuple[int, int]) -> frozenset[str]:
    try:
        tree = ast.parse(path.read_bytes())
    except (OSError, SyntaxError, ValueError):
        return frozenset()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                base_parts = parts[: len(parts) - (node.level - 1)] if node.level > 1 else parts
                base = ".".join(base_parts)
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            if target:
                names.add(target)
                # ``from pkg import sub`` may name a submodule
                names.update(f"{target}.{alias.name}" for alias in node.names)
    return frozenset(names)


def _import_closure(root: Path, module: str, allowed: Any) -> list[Path]:
    """Files of ``module`` and of the modules under ``root`` it imports, transitively."""
    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen or not allowed(name):
            continue
        path = _module_file(root, name)
        if path is None:
            continue
        seen[name] = path
        todo.extend(_imported_names(path, name))
    return sorted(set(seen.values()))


def _source_root(module: str, path: Path) -> Path:
    """The ``sys.path`` folder ``module`` was imported from."""
    root = path.parent
    for _ in range(module.count(".") + (path.name == "__init__.py")):
        root = root.parent
    return root


def files_of(cls: type) -> list[Path]:
    """The source files :func:`code_hash` reads for ``cls`` (see the module docstring)."""
    files: set[Path] = set()
    for klass in cls.__mro__:
        if klass is object:
            continue
        module = klass.__module__
        try:
            source = inspect.getsourcefile(klass)
        except TypeError:  # a builtin or C extension class
            continue
        if not source:
            continue
        path = Path(source).resolve()
        root = _source_root(module, path)
        top = module.split(".")[0]
        if top == "vprbench":
            files.update(_import_closure(root, module, lambda n: n.split(".")[0] == "vprbench"))
            continue
        mod = sys.modules.get(top)
        package_dir = root / top
        if getattr(mod, "__path__", None) and package_dir.is_dir():
            found = sorted(p for p in package_dir.rglob("*.py") if "__pycache__" not in p.parts)
            if len(found) <= MAX_PACKAGE_FILES:
                files.update(p.resolve() for p in found)
                continue
        # A single module (or a huge package): it and what it imports from its folder.
        files.update(_import_closure(root, module, lambda n: n.split(".")[0] != "vprbench"))
        files.add(path)
    return sorted(files)


def _code_of(data: bytes) -> bytes:
    """The code of a Python file without comments, docstrings and layout.

    Reformatting a file or editing its documentation does not change what it computes,
    so it should not expire every cached descriptor and checkpoint of the models using
    it. A file that does not parse is hashed as it is.
    """
    try:
        tree = ast.parse(data)
    except (SyntaxError, ValueError):
        return data
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False).encode()


@functools.cache
def code_hash(cls: type) -> str:
    """sha256 over the code (:func:`_code_of`) of the files of :func:`files_of`.

    Cached per class for the process: the code that runs is the code imported at
    start, whatever happens to the files later.
    """
    digest = hashlib.sha256()
    for path in files_of(cls):
        code = _file_code(path)
        if code is None:
            continue
        digest.update(f"{path.name}|{len(code)}|".encode())
        digest.update(code)
    return digest.hexdigest()


def _file_code(path: Path) -> bytes | None:
    """:func:`_code_of` a file (None: unreadable); parsed once per version of the file."""
    return _file_code_at(path, _stamp(path))


@functools.cache
def _file_code_at(path: Path, stamp: tuple[int, int]) -> bytes | None:
    try:
        return _code_of(path.read_bytes())
    except OSError:
        return None


def library_inputs(*distributions: str, packages: tuple[str, ...] = ()) -> dict[str, str]:
    """The installed versions of ``distributions`` and the code of ``packages`` (import
    names, read from their files, not imported; code as :func:`code_hash` reads it), for
    a describer's ``build_inputs``."""
    import importlib.util
    from importlib import metadata

    out: dict[str, str] = {}
    for name in distributions:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "none"
    for name in packages:
        spec = importlib.util.find_spec(name)  # a top-level name: found, not imported
        if spec is None or not spec.origin:
            out[f"{name} code"] = "none"
            continue
        roots = [Path(r) for r in spec.submodule_search_locations or []]
        files = [(p.relative_to(r).as_posix(), p) for r in roots for p in sorted(r.rglob("*.py"))]
        digest = hashlib.sha256()
        for rel, path in files or [(Path(spec.origin).name, Path(spec.origin))]:
            code = _file_code(path) or b""
            digest.update(f"{rel}|{len(code)}|".encode() + code)
        out[f"{name} code"] = digest.hexdigest()
    return out


def _is_torch_module(obj: Any) -> bool:
    torch = sys.modules.get("torch")  # no torch imported: no torch model to hash
    return torch is not None and isinstance(obj, torch.nn.Module)


def tensor_hash(owner: Any, attr: str = "model") -> str:
    """sha256 of the parameters and buffers of ``owner.<attr>`` if it is an ``nn.Module``.

    Empty when there is no torch model. The hash is kept on ``owner`` with the tensors'
    identities and ``_version`` counters, so it is recomputed only after a change.
    """
    model = getattr(owner, attr, None)
    if not _is_torch_module(model):
        return ""
    import torch

    tensors = model.state_dict(keep_vars=True)
    stamp = tuple((k, id(t), t._version) for k, t in tensors.items())
    cache_attr = f"_vprbench_tensor_hash_{attr}"
    cached = owner.__dict__.get(cache_attr) if hasattr(owner, "__dict__") else None
    if cached is not None and cached[0] == stamp:
        return cached[1]
    digest = hashlib.sha256()
    for key in sorted(tensors):
        t = tensors[key].detach().cpu().contiguous()
        digest.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        # numpy has no bfloat16; a float32 copy holds the same values.
        digest.update((t.float() if t.dtype == torch.bfloat16 else t).numpy().tobytes())
    value = digest.hexdigest()
    if hasattr(owner, "__dict__"):
        owner.__dict__[cache_attr] = (stamp, value)
    return value

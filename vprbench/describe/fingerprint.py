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
import contextlib
import functools
import hashlib
import inspect
import sys
from pathlib import Path
from typing import Any

#: A package with more files than this is hashed through its imports only (a plug-in
#: that lives inside some huge package should not read all of it).
MAX_PACKAGE_FILES = 2000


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


@functools.cache
def _installation() -> tuple[tuple[Path, ...], tuple[Path, ...]]:
    """(the standard library's folders, the folders installed distributions live in)."""
    import site
    import sysconfig

    paths = sysconfig.get_paths()
    stdlib = {paths[k] for k in ("stdlib", "platstdlib") if k in paths}
    # the interpreter itself and what it ships beside the standard library
    prefixes = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix}
    stdlib.update(str(Path(p) / sub) for p in prefixes for sub in ("bin", "include", "lib"))
    stdlib.add(str(Path(sys.executable).resolve().parent))
    installed = {paths[k] for k in ("purelib", "platlib") if k in paths}
    with contextlib.suppress(AttributeError):  # virtualenv's old site.py lacks these
        installed.update(site.getsitepackages())
        installed.add(site.getusersitepackages())
    resolved = [tuple(sorted(Path(p).resolve() for p in group)) for group in (stdlib, installed)]
    return resolved[0], resolved[1]


def _under(path: Path, roots: tuple[Path, ...]) -> bool:
    return any(path == r or r in path.parents for r in roots)


def installation_file(path: Path) -> bool:
    """Whether ``path`` belongs to the Python installation: the standard library or an
    installed distribution (which count by name and version, not by their files)."""
    stdlib, installed = _installation()
    return _under(path, stdlib) or _under(path, installed)


@functools.cache
def _distributions() -> dict[str, list[str]]:
    from importlib import metadata

    return metadata.packages_distributions()


def _distribution_versions(top: str) -> dict[str, str] | None:
    """{distribution: version} of the installed distributions providing package ``top``."""
    names = _distributions().get(top)
    return library_inputs(*names) if names else None


def _find_module(name: str) -> Path | None:
    """The file module ``name`` is (or would be) imported from; found through the import
    system without importing anything. None: a builtin, frozen or missing module."""
    from importlib.machinery import PathFinder

    module = sys.modules.get(name)
    spec = getattr(module, "__spec__", None) if module is not None else None
    if spec is None:
        parts = name.split(".")
        spec = PathFinder.find_spec(parts[0])
        for i in range(1, len(parts)):
            parent = sys.modules.get(".".join(parts[:i]))
            locations = getattr(parent, "__path__", None) or (
                spec.submodule_search_locations if spec is not None else None
            )
            if not locations:
                return None
            spec = PathFinder.find_spec(".".join(parts[: i + 1]), list(locations))
    origin = getattr(spec, "origin", None)
    if spec is None or not spec.has_location or not origin:
        return None
    return Path(origin).resolve()


def code_closure(modules: Any) -> tuple[list[Path], dict[str, str]]:
    """(source files, {distribution: version}) of ``modules`` and of what they import,
    transitively, found through the import system (any folder on ``sys.path``).

    A module of the standard library counts for nothing (the Python version is
    recorded with every result); one of an installed distribution counts by the
    distribution's name and version, and is not followed further; any other module (a
    plug-in's, a helper's anywhere on ``sys.path``, vprbench's own) counts by its code,
    and its imports are followed. Within vprbench only vprbench modules are followed:
    a built-in's libraries are its declared build inputs.
    """
    stdlib_names = getattr(sys, "stdlib_module_names", frozenset())
    files: set[Path] = set()
    dists: dict[str, str] = {}
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        top = name.split(".")[0]
        if not top or top in sys.builtin_module_names or top in stdlib_names:
            continue
        path = _find_module(name)
        if path is None:
            continue
        inside = top == "vprbench"
        if not inside and installation_file(path):
            # a venv's standard-library folder holds its site-packages: ask that first
            found = _distribution_versions(top) if _under(path, _installation()[1]) else {}
            if found is not None:
                dists.update(found)
                continue  # else a module dropped into site-packages: by its code
        files.add(path)
        if path.suffix != ".py":
            continue
        names = _imported_names(path, name)
        if inside:
            names = frozenset(n for n in names if n.split(".")[0] == "vprbench")
        else:  # importing a.b.c runs a/__init__.py and a/b/__init__.py too
            parts = name.split(".")
            todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))
        todo.extend(names)
    return sorted(files), dict(sorted(dists.items()))


def _package_modules(module: str) -> list[str] | None:
    """Every module of the top-level package of ``module`` (None: not a package, or a
    huge one, which is then hashed through its imports only)."""
    top = module.split(".")[0]
    package_dir = getattr(sys.modules.get(top), "__path__", None)
    if not package_dir:
        return None
    root = Path(next(iter(package_dir))).resolve()
    found = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    if len(found) > MAX_PACKAGE_FILES:
        return None
    names = []
    for path in found:
        rel = path.relative_to(root).with_suffix("").parts
        rel = rel[:-1] if rel[-1] == "__init__" else rel
        names.append(".".join((top, *rel)))
    return names


def code_inputs(cls: type) -> tuple[list[Path], dict[str, str]]:
    """(files, distributions) :func:`code_hash` reads for ``cls`` (the module docstring)."""
    modules: set[str] = set()
    for klass in cls.__mro__:
        if klass is object:
            continue
        try:
            if not inspect.getsourcefile(klass):
                continue
        except TypeError:  # a builtin or C extension class
            continue
        module = klass.__module__
        modules.add(module)
        if module.split(".")[0] != "vprbench":
            modules.update(_package_modules(module) or [])
    return code_closure(sorted(modules))


def files_of(cls: type) -> list[Path]:
    """The source files :func:`code_hash` reads for ``cls``."""
    return code_inputs(cls)[0]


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
    """sha256 over the code (:func:`_code_of`) of the files of :func:`code_inputs`, and
    the names and versions of the installed distributions it imports.

    Cached per class for the process: the code that runs is the code imported at
    start, whatever happens to the files later.
    """
    return _digest(*code_inputs(cls))


def modules_code_hash(modules: Any, alone: Any = ()) -> str:
    """:func:`code_hash` for modules named, not a class (e.g. the training path's):
    ``modules`` with what they import, and the files of ``alone`` without what they
    import. Cached for the process as :func:`code_hash` is."""
    return _modules_code_hash(tuple(sorted(set(modules))), tuple(sorted(set(alone))))


@functools.cache
def _modules_code_hash(modules: tuple[str, ...], alone: tuple[str, ...]) -> str:
    files, dists = code_closure(modules)
    own = [p for p in map(_find_module, alone) if p is not None]
    return _digest(sorted(set(files) | set(own)), dists)


def _digest(files: list[Path], dists: dict[str, str]) -> str:
    digest = hashlib.sha256()
    for path in files:
        code = _file_code(path)
        if code is None:
            continue
        digest.update(f"{path.name}|{len(code)}|".encode())
        digest.update(code)
    for name, version in dists.items():
        digest.update(f"distribution|{name}|{version}|".encode())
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

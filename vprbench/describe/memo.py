"""Fingerprints of untrained describers, known without building them.

A run needs each describer's fingerprint (:meth:`~vprbench.describe.Describer.fingerprint`)
before anything else: it keys the descriptor cache and the tag of every finished cell.
For a network that means loading its weights and hashing its tensors, and importing
torch, a few seconds that a rerun of a finished run would spend on nothing else.

A describer class that can say what a freshly built instance depends on besides its
code and conf (:meth:`~vprbench.describe.Describer.build_inputs`: the digests of the
files it loads, the versions of the libraries that build it) gets its fingerprint
remembered in the cache, under a key made of all of that: class, version, resolved
conf, device, the code of the class (:func:`~vprbench.describe.fingerprint.code_hash`)
and those inputs. Any change to any of them is another key, so the describer is built
and hashed again. The value stored is the fingerprint of a describer actually built, so
it is the one a build would give. An entry is sealed; one that is damaged, edited or
filed under another key is not used (the describer is built, and the entry rewritten).

Declared inputs are not trusted to be all: the entry also lists every file the build
read (:mod:`vprbench.describe.reads`, e.g. a subclass's own weights file beside the
built-in's declared one) with its sha256, and an entry whose files are not all still
those bytes is not used either.

A class with no ``build_inputs`` (the default, and every plug-in that does not
declare them) is built every time, as before.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from vprbench.describe.fingerprint import code_hash
from vprbench.describe.reads import BUILD_READS
from vprbench.errors import VPRBenchError
from vprbench.results import write_json
from vprbench.seals import file_sha256, seal, unseal

log = logging.getLogger(__name__)

#: Bumped when what a key covers changes: entries of another version are not read.
MEMO_VERSION = 2
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def memo_key(cls: type, conf: Mapping[str, Any], device: str) -> str | None:
    """The key under which ``cls(conf, device)``'s fingerprint is remembered, or None
    when the class declares no build inputs (it must be built to be fingerprinted)."""
    inputs = cls.build_inputs(dict(conf))
    if inputs is None:
        return None
    payload = {
        "memo": MEMO_VERSION,
        "describer": f"{cls.__module__}.{cls.__qualname__}",
        "version": cls.version,
        "conf": dict(conf),
        "device": str(device),
        "code": code_hash(cls),
        "inputs": inputs,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class FingerprintMemo:
    """The remembered fingerprints of one cache folder (``<cache>/fingerprints/``)."""

    def __init__(self, cache_dir: Path | None) -> None:
        self.dir = None if cache_dir is None else Path(cache_dir) / "fingerprints"

    def fingerprint(
        self, cls: type, conf: Mapping[str, Any], device: str, build: Callable[[], Any]
    ) -> str:
        """The fingerprint of ``build()`` (a ``cls`` with ``conf`` on ``device``): the
        remembered one when its key is known here, else that of the built describer."""
        key = None
        if self.dir is not None:
            try:
                key = memo_key(cls, cls.check_conf(conf), device)
            except OSError:  # an unreadable weights file: the build says so, in one line
                key = None
        if key is not None:
            known = self._read(key)
            if known is not None:
                return known
        describer = build()
        fingerprint = describer.fingerprint()
        if key is not None:
            self._write(key, cls, fingerprint, describer.__dict__.get(BUILD_READS) or {})
        return fingerprint

    def clear(self) -> None:
        """Forget every remembered fingerprint (the folder goes too).

        Called while a failed run cleans up: a file that cannot go stays (a sound entry,
        and only a shortcut), so the run's own error is the one reported.
        """
        if self.dir is None or not self.dir.is_dir():
            return
        with contextlib.suppress(OSError):
            for path in self.dir.glob("*.json"):
                path.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # something else in it: not ours to remove
            self.dir.rmdir()

    def _path(self, key: str) -> Path:
        assert self.dir is not None
        return self.dir / f"{key}.json"

    def _read(self, key: str) -> str | None:
        path = self._path(key)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            log.warning("vprbench: fingerprint memo %s unreadable (%s); rebuilding", path, exc)
            return None
        problem = unseal(data)
        if problem is None and (data.get("key") != key or data.get("memo") != MEMO_VERSION):
            problem = "filed under another key"
        value = data.get("fingerprint") if problem is None else None
        if problem is None and not (isinstance(value, str) and _HEX64.match(value)):
            problem = "no fingerprint in it"
        if problem is None:
            problem = _changed_read(data.get("reads"))
        if problem is not None:
            log.warning("vprbench: fingerprint memo %s: %s; rebuilding", path, problem)
            return None
        return value

    def _write(self, key: str, cls: type, fingerprint: str, reads: dict[str, str]) -> None:
        entry = {
            "memo": MEMO_VERSION,
            "key": key,
            "describer": f"{cls.__module__}.{cls.__qualname__}",
            "fingerprint": fingerprint,
            "reads": reads,
        }
        try:
            write_json(self._path(key), seal(entry))
        except (OSError, VPRBenchError) as exc:  # a memo is only a shortcut
            log.warning("vprbench: fingerprint memo not written (%s)", exc)


def _changed_read(reads: Any) -> str | None:
    """Why the files a remembered build read are not what it read, or None."""
    if not isinstance(reads, dict):
        return "no list of the files its build read"
    for path, digest in reads.items():
        try:
            now = file_sha256(Path(path))
        except OSError:
            return f"{path}, read by its build, is unreadable now"
        if now != digest:
            return f"{path}, read by its build, has changed"
    return None

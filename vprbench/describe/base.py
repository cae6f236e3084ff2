"""Describer base classes (the plug-in contract) and the batched driver that feeds them.

A describer maps a batch of RGB panoramas, uint8 ``(N, H, W, 3)``, to global descriptors,
float32 ``(N, D)``, one unit-norm row per image. One subclass per method (hloc-style):
``default_conf`` is merged into the user's conf and unknown keys are errors.

The contract
------------
**Describer** (subclass :class:`Describer`):

- ``name: str`` (class attribute; defaults to the class name), ``version: int`` (bump
  when outputs change for an unchanged conf), ``default_conf: dict[str, Any]`` (every
  accepted conf key with its default; ``batch_size`` is inherited);
- ``__init__(conf: dict | None = None, device: str = "auto")`` calling ``super().__init__``;
- ``dim -> int`` (property), the descriptor length D;
- ``_describe(images: np.ndarray) -> np.ndarray``: uint8 ``(B, H, W, 3)`` -> ``(B, D)``.
- optional ``check_conf(conf) -> dict`` (classmethod): extra value checks that run at
  ``validate`` time without building the describer (no weights loaded), and
  ``check_files(conf)`` (classmethod): checks of the files the conf names, likewise.

**Trainable describer** (subclass :class:`TrainableDescriber`), also:

- ``model: torch.nn.Module``, the network fine-tuning updates in place; ``model(x)``
  gives ``(B, D)`` descriptors;
- ``preprocess(images: np.ndarray) -> torch.Tensor``: uint8 ``(B, H, W, 3)`` ->
  float ``(B, C, H', W')`` on ``torch_device``;
- ``torch_device: torch.device``, where ``model`` lives;
- ``batch_size: int`` (from the conf);
- for ``training.<stage>.freeze: k > 0``: ``model`` cut into units by
  :func:`vprbench.describe.freezing.freeze_units` (a ``backbone`` attribute's children, else the
  model's children); with ``cache_frozen`` (the default) also one of the layouts
  :func:`vprbench.describe.freezing.split_frozen` splits (an ``nn.Sequential``, or a ``backbone``
  ``nn.Sequential`` followed by an ``aggregation`` module).

``TrainableDescriber`` implements ``_describe`` as ``model(preprocess(images))`` in eval
mode. :func:`vprbench.describe.contract.trainability_problem` says in one line what a
class or instance misses. The harness derives the :meth:`Describer.fingerprint` (the
cache key of a describer's outputs) itself: class, version, conf, the code of the
plug-in's package or folder and every module it imports from outside the standard
library and installed distributions, a hash of ``model``'s actual tensors, and the
content of every file its ``__init__`` read (:mod:`vprbench.describe.reads`).
"""

from __future__ import annotations

import difflib
import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from tqdm import tqdm

from vprbench.describe.fingerprint import code_hash, tensor_hash
from vprbench.describe.reads import BUILD_READS, watched
from vprbench.errors import VPRBenchError, excerpt

Loader = Callable[[np.ndarray], np.ndarray]


def l2_normalize(x: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Row-wise L2 normalisation, ``x_i / max(||x_i||, eps)``.

    A zero row (an image with no signal, e.g. a constant image for ``raw``) stays zero
    instead of becoming NaN.
    """
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.maximum(norm, eps)).astype(np.float32, copy=False)


def check_images(images: Any, who: str, min_size: int = 1) -> np.ndarray:
    """Raise a VPRBenchError unless ``images`` is a uint8 ``(N, H, W, 3)`` array."""
    if not isinstance(images, np.ndarray):
        raise VPRBenchError(
            f"{who}: images must be a numpy array of shape (N, H, W, 3), "
            f"got {type(images).__name__}"
        )
    if images.ndim == 3 and images.shape[-1] == 3:
        raise VPRBenchError(
            f"{who}: images must have shape (N, H, W, 3), got {images.shape}; "
            "for a single image pass image[None]"
        )
    if images.ndim != 4 or images.shape[-1] != 3:
        raise VPRBenchError(
            f"{who}: images must have shape (N, H, W, 3) with 3 RGB channels, got {images.shape}"
        )
    if images.dtype != np.uint8:
        raise VPRBenchError(
            f"{who}: images must be uint8 in 0..255, got dtype {images.dtype} "
            "(convert with np.clip(x, 0, 255).astype(np.uint8))"
        )
    h, w = images.shape[1:3]
    if min(h, w) < min_size:
        raise VPRBenchError(f"{who}: images must be at least {min_size}x{min_size}, got {h}x{w}")
    return images


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"conf value {obj!r} is not JSON-serialisable")


class Describer:
    """Base class of global image describers.

    A subclass sets ``name`` and ``default_conf``, and implements ``dim`` and
    ``_describe`` (one validated batch -> ``(B, D)`` array). The base class merges and
    checks the conf, validates input, splits it into batches of ``conf["batch_size"]``
    and L2-normalizes the rows, so ``describe`` gives the same rows whatever the batch
    composition. ``device`` matters only to torch describers; handcrafted ones run on
    the CPU.

        >>> class Mean(Describer):
        ...     name = "mean"
        ...     dim = 3
        ...     def _describe(self, images):
        ...         return images.mean(axis=(1, 2))
        >>> Mean().describe(np.full((2, 4, 8, 3), 9, np.uint8)).shape
        (2, 3)
    """

    name: ClassVar[str] = ""
    #: Bump when the output for an unchanged conf changes, so cached descriptors expire.
    version: ClassVar[int] = 1
    default_conf: ClassVar[dict[str, Any]] = {"batch_size": 64}
    #: Smallest image side ``describe`` accepts.
    min_size: ClassVar[int] = 1

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not cls.__dict__.get("name"):
            cls.name = cls.__name__
        if "__init__" in cls.__dict__:  # every build notes the files it reads
            cls.__init__ = watched(cls.__dict__["__init__"])  # type: ignore[method-assign]

    @watched
    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        self.conf: dict[str, Any] = self.check_conf(conf)
        self.device = device
        self._int("batch_size")

    @classmethod
    def check_conf(cls, conf: Mapping[str, Any] | None) -> dict[str, Any]:
        """The conf merged into the defaults; unknown keys are errors with a did-you-mean.

        Cheap (nothing is built or loaded): ``validate`` calls it for every describer.
        Subclasses may extend it with value checks that need no weights.
        """
        defaults = cls.defaults()
        if conf is not None and not isinstance(conf, Mapping):
            raise VPRBenchError(
                f"describer '{cls.name}': conf must be a mapping, got {type(conf).__name__}"
            )
        conf = dict(conf or {})
        for key in conf:
            if key not in defaults:
                close = difflib.get_close_matches(str(key), defaults, n=1, cutoff=0.5)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                known = ", ".join(sorted(defaults))
                raise VPRBenchError(
                    f"describer '{cls.name}': unknown conf key '{excerpt(key)}'{hint} "
                    f"(known: {known})"
                )
        return {**defaults, **conf}

    @classmethod
    def check_files(cls, conf: Mapping[str, Any] | None) -> None:
        """Optional: checks of the files the conf names (e.g. a weights file: there, and
        holding this network) that need no build, so ``validate`` refuses what building
        would; raise a VPRBenchError. The default checks nothing."""

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """The full default conf, ``default_conf`` merged along the class hierarchy."""
        # Merge along the MRO so a user subclass that only lists its own keys still
        # inherits batch_size.
        merged: dict[str, Any] = {}
        for klass in reversed(cls.__mro__):
            merged.update(klass.__dict__.get("default_conf", {}))
        return merged

    def _conf_error(self, key: str, message: str) -> VPRBenchError:
        return VPRBenchError(
            f"describer '{self.name}': conf '{key}' {message}, got {excerpt(self.conf[key])}"
        )

    def _int(self, key: str, minimum: int = 1) -> int:
        value = self.conf[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self._conf_error(key, f"must be an integer >= {minimum}")
        return value

    def _size(self, key: str, minimum: int = 1) -> tuple[int, int]:
        """Read conf ``key`` as an ``(height, width)`` pair of integers >= ``minimum``."""
        value = self.conf[key]
        ok = isinstance(value, (list, tuple)) and len(value) == 2
        ok = ok and all(not isinstance(v, bool) and isinstance(v, int) for v in value)
        if not ok or min(value) < minimum:
            raise self._conf_error(key, f"must be [height, width], integers >= {minimum}")
        return int(value[0]), int(value[1])

    @property
    def dim(self) -> int:
        """Descriptor length D."""
        raise NotImplementedError

    @property
    def batch_size(self) -> int:
        return int(self.conf["batch_size"])

    def _describe(self, images: np.ndarray) -> np.ndarray:
        """Describe one validated batch ``(B, H, W, 3)`` uint8 -> ``(B, D)``."""
        raise NotImplementedError

    def describe(self, images: np.ndarray) -> np.ndarray:
        """Describe uint8 RGB images ``(N, H, W, 3)`` -> float32 ``(N, D)``, unit-norm rows."""
        images = check_images(images, f"describer '{self.name}'", self.min_size)
        n, dim = len(images), self.dim
        out = np.empty((n, dim), np.float32)
        for start in range(0, n, self.batch_size):
            batch = images[start : start + self.batch_size]
            desc = np.asarray(self._describe(batch))
            if desc.shape != (len(batch), dim):
                raise VPRBenchError(
                    f"describer '{self.name}' returned shape {desc.shape}, "
                    f"expected {(len(batch), dim)}"
                )
            out[start : start + len(batch)] = desc
        return l2_normalize(out)

    @classmethod
    def build_inputs(cls, conf: dict[str, Any]) -> dict[str, Any] | None:
        """Optional: what a describer built with the resolved ``conf`` depends on besides
        its class's code and the conf: digests of the files it loads, versions and code
        of the libraries that build it. Declared, they let a run know the fingerprint
        without building the describer (:mod:`vprbench.describe.memo`): a rerun of
        finished cells loads no network. They must cover everything the built tensors
        depend on; None (the default) builds the describer to fingerprint it.
        """
        return None

    def weights_hash(self) -> str:
        """Optional: a hash of state the harness cannot see (weights outside ``model``).

        Not needed for a torch ``model``: :meth:`fingerprint` hashes its tensors itself.
        """
        return ""

    def _fingerprint_conf(self) -> dict[str, Any]:
        # batch_size does not change the descriptors, so caches survive changing it.
        return {k: v for k, v in self.conf.items() if k != "batch_size"}

    def fingerprint(self) -> str:
        """sha256 hex of what determines the outputs: a cache key for descriptors and cells.

        Derived by the harness, not by the plug-in: class, ``version``, resolved conf,
        the code of the class (:func:`~vprbench.describe.fingerprint.code_hash`: its
        package or folder, or the ``vprbench`` modules it imports), the actual tensors of
        ``self.model`` when it is a torch module (so fine-tuning changes it), the
        content of every file read while it was built (:mod:`~vprbench.describe.reads`),
        and :meth:`weights_hash` for anything else a plug-in wants covered.
        """
        payload = {
            "describer": f"{type(self).__module__}.{type(self).__qualname__}",
            "version": self.version,
            "conf": self._fingerprint_conf(),
            "weights": self.weights_hash(),
            "tensors": tensor_hash(self),
            "code": code_hash(type(self)),
        }
        reads = self.__dict__.get(BUILD_READS)
        if reads:  # by content: the same weights moved elsewhere are the same describer
            payload["reads"] = sorted(reads.values())
        text = json.dumps(payload, sort_keys=True, default=_json_default)
        return hashlib.sha256(text.encode()).hexdigest()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.conf})"


class TrainableDescriber(Describer):
    """Base class of describers the harness can fine-tune (see the module docstring).

    A subclass builds ``self.model`` (an ``nn.Module`` giving ``(B, D)``) and sets
    ``self.torch_device`` in ``__init__``, and implements ``preprocess`` and ``dim``;
    ``_describe`` runs ``model(preprocess(images))`` in eval mode without gradients.

        >>> import torch
        >>> class Tiny(TrainableDescriber):
        ...     dim = 4
        ...     def __init__(self, conf=None, device="auto"):
        ...         super().__init__(conf, device)
        ...         self.torch_device = torch.device("cpu")
        ...         self.model = torch.nn.Sequential(
        ...             torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(), torch.nn.Linear(3, 4)
        ...         )
        ...     def preprocess(self, images):
        ...         return torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255
        >>> Tiny().describe(np.zeros((2, 8, 32, 3), np.uint8)).shape
        (2, 4)
    """

    #: The network fine-tuning updates in place (set in ``__init__``).
    model: Any
    #: The ``torch.device`` ``model`` and ``preprocess``'s output live on.
    torch_device: Any

    def preprocess(self, images: np.ndarray) -> Any:
        """uint8 ``(B, H, W, 3)`` RGB -> the model's float input tensor on ``torch_device``."""
        raise NotImplementedError

    def _describe(self, images: np.ndarray) -> np.ndarray:
        import torch

        was_training = self.model.training
        self.model.eval()  # BatchNorm running stats: rows independent of the batch
        try:
            with torch.inference_mode():
                from vprbench.describe.backend import forward, preprocess  # torch or ORT

                return forward(self, preprocess(self, images))
        finally:
            self.model.train(was_training)


def describe_images(
    describer: Describer,
    load_batch: Loader | np.ndarray,
    n: int | None = None,
    progress: bool = False,
    desc: str = "",
) -> np.ndarray:
    """Describe ``n`` images in batches of ``describer.batch_size`` -> float32 ``(n, D)``.

    ``load_batch`` is either the images themselves, ``(N, H, W, 3)`` uint8, or a function
    that takes an index array and returns those images, so a large set never has to be
    in memory at once (then ``n`` is required).

        >>> images = np.zeros((5, 16, 64, 3), np.uint8)
        >>> describe_images(describer, lambda idx: images[idx], n=5)  # doctest: +SKIP
    """
    if isinstance(load_batch, np.ndarray):
        images = load_batch
        if n is not None and n != len(images):
            raise VPRBenchError(f"describe_images: n={n} but {len(images)} images were given")
        n = len(images)

        def load(idx: np.ndarray) -> np.ndarray:
            return images[idx[0] : idx[-1] + 1]

    elif callable(load_batch):
        if n is None:
            raise VPRBenchError("describe_images: n is required when load_batch is a function")
        load = load_batch
    else:
        raise VPRBenchError(
            "describe_images: load_batch must be an image array or a function of an index "
            f"array, got {type(load_batch).__name__}"
        )
    if n < 0:
        raise VPRBenchError(f"describe_images: n must be >= 0, got {n}")

    out = np.empty((n, describer.dim), np.float32)
    step = describer.batch_size
    with tqdm(total=n, desc=desc or describer.name, unit="img", disable=not progress) as bar:
        for start in range(0, n, step):
            idx = np.arange(start, min(start + step, n))
            batch = load(idx)
            if not isinstance(batch, np.ndarray) or len(batch) != len(idx):
                got = len(batch) if isinstance(batch, np.ndarray) else type(batch).__name__
                raise VPRBenchError(
                    f"describe_images: the loader returned {got} for {len(idx)} indices"
                )
            out[start : start + len(idx)] = describer.describe(batch)
            bar.update(len(idx))
    return out

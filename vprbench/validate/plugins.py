"""The plug-in checks every command runs before any work (``validate``, ``plan``, ``run``).

:func:`vprbench.validate.parse_protocol` calls :func:`check_describers` and
:func:`check_trainable_cells`, so the three commands share one code path and
``validate`` cannot pass what ``run`` rejects:

- every describer is imported (a ``"module:attr"`` reference too) and must be a
  :class:`~vprbench.describe.Describer` subclass;
- its conf is checked against its declared defaults (``check_conf``: unknown keys are
  errors with a did-you-mean) without building it; a handcrafted describer (cheap: no
  weights) is also built on the CPU so its value checks run;
- every describer a loss other than ``none`` applies to (per stage, in the cells that
  run) must satisfy the trainable contract (:mod:`vprbench.describe.contract`); a
  class that declares ``model`` and ``torch_device`` is checked without building it.

- every perturbation level is bound to each environment's camera model
  (``EnvironmentInfo.camera``) and must be ready to run there (``check_ready``: a ``view``
  needs the panoramas' projection, and a pinhole or fisheye view of a cylinder their
  vertical FOV; :func:`check_perturbations`); one with a fixed output ``size`` must
  give every describer at least its ``min_size``; one that ``needs_panorama`` must not
  apply to queries of conditions the camera model lists as ``not_panoramic``;
- a ``sweep.suite`` protocol on the suite world whose pinned reference was made on
  another world (a renderer change) gets a loud warning: its run reports no CE until
  the reference is regenerated (:mod:`vprbench.suite.reference`).

Losses and perturbations are built by :mod:`vprbench.validate.names` (cheap). Each
check costs one import and one conf merge per distinct describer, so validation stays
linear in the size of the protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from vprbench.errors import RegistryError, VPRBenchError, excerpt

Fail = Callable[[str, str], None]


def _crash(name: str, exc: Exception) -> str:
    what = f"{type(exc).__name__}: {excerpt(str(exc), 120)}"
    return f"building describer '{excerpt(name)}' failed: {what}"


def describer_class(name: str) -> type:
    """The describer class ``name`` (registered or ``"module:attr"``) resolves to."""
    from vprbench.describe import DESCRIBERS

    return DESCRIBERS.get(name)  # RegistryError unless a Describer subclass


def check_describers(protocol: Any, fail: Fail) -> None:
    """Import every describer of ``protocol`` and check its conf (see the module docstring)."""
    from vprbench.describe.contract import claims_trainable

    checked: set[str] = set()
    for i, cell in enumerate(protocol.describers):
        for stage in ("coarse", "fine"):
            conf = getattr(cell, stage)
            path = f"describers.{i}.{stage}"
            if conf.label in checked:
                continue
            checked.add(conf.label)
            try:
                cls = describer_class(conf.name)
            except RegistryError as exc:
                fail(f"{path}.name", str(exc))
            try:
                cls.check_conf(conf.conf)
                cls.check_files(conf.conf)  # e.g. a zoo weights file: there, this network
                if not claims_trainable(cls):
                    cls(conf.conf, device="cpu")  # handcrafted: cheap, runs the value checks
            except VPRBenchError as exc:
                fail(f"{path}.conf", str(exc))
            except Exception as exc:  # a plug-in's own bug: still one line
                fail(f"{path}.conf", _crash(conf.name, exc))


def check_perturbations(protocol: Any, infos: Mapping[str, Any], fail: Fail) -> None:
    """Each perturbation level, bound to each environment's camera, can run there.

    ``infos``: environment -> :class:`~vprbench.data.places.EnvironmentInfo`. A run binds
    to ``PlaceSet.meta["camera"]``, which the adapters fill from the same camera model.
    """
    from vprbench.perturb import build_perturbation

    for i, axis in enumerate(protocol.sweep.perturbations):
        level_built = None
        for level in axis.levels:
            try:
                perturbation = level_built = build_perturbation(axis.name, level, **axis.params)
            except VPRBenchError:
                continue  # reported by vprbench.validate.names, with its context
            for env, info in infos.items():
                try:
                    perturbation.bind({"camera": info.camera}).check_ready()
                except VPRBenchError as exc:
                    fail(f"sweep.perturbations.{i}", f"level {level} on '{env}': {exc}")
            _check_output_size(protocol, perturbation, f"sweep.perturbations.{i}", fail)
        if level_built and level_built.needs_panorama:
            _check_panoramic_queries(protocol, axis, level_built, i, infos, fail)
    if protocol.sweep.suite:
        from vprbench.perturb.vprc_reference import warn_if_stale

        warn_if_stale(protocol)


def _check_panoramic_queries(
    protocol: Any, axis: Any, perturbation: Any, i: int, infos: Mapping[str, Any], fail: Fail
) -> None:
    """A camera view is rendered from panoramas: not from the queries of conditions whose
    images are crops already (360Loc's pinhole and fisheye queries)."""
    apply_to = axis.apply_to or perturbation.default_apply_to
    if apply_to not in ("queries", "both"):
        return
    for env, info in infos.items():
        flat = set((info.camera or {}).get("not_panoramic") or ())
        chosen = list(protocol.queries.conditions or info.conditions)
        bad = [c for c in chosen if c in flat]
        if bad:
            ok = [c for c in chosen if c not in flat] or ["(none)"]
            fail(
                "queries.conditions",
                f"the '{env}' queries of {', '.join(bad)} are not 360-degree panoramas, but "
                f"sweep.perturbations.{i} ({axis.name}) renders a camera view from one; "
                f"expected only panoramic query conditions with that axis ({', '.join(ok)})",
            )


def _check_output_size(protocol: Any, perturbation: Any, path: str, fail: Fail) -> None:
    """A perturbation with a fixed output size (a view's ``size``) gives every describer
    images it accepts (``Describer.min_size``), else the run would fail mid-sweep."""
    fixed = perturbation.output_shape((0, 0, 3))[:2]
    if fixed == (0, 0):
        return  # keeps the input's size
    for cell in protocol.describers:
        for stage in ("coarse", "fine"):
            conf = getattr(cell, stage)
            minimum = getattr(describer_class(conf.name), "min_size", 1)
            if min(fixed) < minimum:
                fail(
                    f"{path}.params.size",
                    f"{perturbation.name} output {fixed[0]}x{fixed[1]} is smaller than "
                    f"describer '{excerpt(conf.label)}' accepts; expected at least "
                    f"{minimum}x{minimum}",
                )


def check_trainable_cells(protocol: Any, matrix: Any, fail: Fail) -> None:
    """Every describer a fine-tuning loss applies to satisfies the trainable contract."""
    from vprbench.describe.contract import check_trainable, trainability_problem

    index = {id(cell): i for i, cell in enumerate(protocol.describers)}
    seen: set[tuple[str, str]] = set()
    for cell in matrix.cells:
        stages = ("coarse", "fine") if cell.hierarchical else ("fine",)
        for stage in stages:
            conf = getattr(cell.describers, stage)
            if cell.stage_loss(stage) == "none" or (stage, conf.label) in seen:
                continue
            seen.add((stage, conf.label))
            path = f"describers.{index.get(id(cell.describers), '?')}.{stage}"
            cls = describer_class(conf.name)
            problem = trainability_problem(cls)
            training = getattr(protocol.training, stage)
            plugin = not cls.__module__.startswith("vprbench.")
            if problem or (plugin and training.freeze):
                # ``model`` is set in __init__ without a declaration, or a plug-in's
                # freeze prefix needs its model: build it (on the CPU) and look.
                try:
                    describer = cls(conf.conf, device="cpu")
                except VPRBenchError as exc:
                    fail(f"{path}.conf", str(exc))
                except Exception as exc:
                    fail(f"{path}.conf", _crash(conf.name, exc))
                problem = check_trainable(describer, training.freeze, training.cache_frozen)
            if problem:
                fail(path, f"{problem} (loss {cell.losses.loss_id} fine-tunes its {stage} stage)")

"""The pinned reference of the suite: the untrained EfficientNet-Lite0 on the suite's world.

Its per-severity results (room accuracy and Recall@1, per query condition) are stored in
``vprbench/suite/_reference_vprc1.py`` so a user's run needs only its own model. They are
(re)computed with::

    python -m vprbench.suite.reference --results /tmp/vprc-ref --cache /tmp/vprc-cache

which runs ``protocols/vprc.yaml`` (its world must be :data:`vprbench.suite.SUITE_WORLD`)
with ``describers: [efficientnet-lite0]``, ONNX Runtime on one thread (pinned, so the
numbers do not depend on the machine's core count), and rewrites that module atomically.
The same code, world and package versions give the same file byte for byte (rows sorted,
keys sorted; nothing time- or machine-dependent is written). About 10 CPU-minutes on the
2-core machine here (``benchmarks/bench_suite.py``; README, VPR-C).

The module records the world it was made on: adapter, environment, world parameters,
renderer version and the dataset fingerprint (which hashes all three). Scoring uses the
reference only on a run's environment with that fingerprint
(:mod:`vprbench.suite.report`); :func:`reference_problem` says when the pinned reference
no longer matches the suite world (a renderer change), which validation, plan and run
print as a warning and the run's ``suite.md`` and manifest repeat.
"""

from __future__ import annotations

import argparse
import logging
import pprint
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vprbench.results import write_text
from vprbench.suite import PREFIX, SUITE, SUITE_WORLD, suite_axes

MODULE = Path(__file__).with_name("_reference_vprc1.py")
PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "vprc.yaml"
MODEL = "efficientnet-lite0"
BACKEND = {"backend": "onnxruntime", "threads": 1}
REGENERATE = "python -m vprbench.suite.reference --results DIR --cache DIR"
VERSIONS = ("albumentations", "opencv-python-headless", "torch", "onnxruntime", "numpy")

log = logging.getLogger(__name__)

try:
    from vprbench.suite._reference_vprc1 import REFERENCE
except ImportError:  # only before the first `python -m vprbench.suite.reference`
    REFERENCE: dict[str, Any] | None = None  # type: ignore[no-redef]


def _world_params(params: Mapping[str, Any]) -> dict[str, Any]:
    from vprbench.world import WorldParams

    return WorldParams.model_validate(dict(params)).model_dump()


def suite_world() -> dict[str, Any]:
    """The suite world now: its parameters (defaults filled), renderer version, fingerprint."""
    from vprbench.world import RENDERER_VERSION, get_world

    world = get_world(SUITE_WORLD["environment"], SUITE_WORLD["params"])
    return {
        "adapter": SUITE_WORLD["adapter"],
        "environment": SUITE_WORLD["environment"],
        "world_params": _world_params(SUITE_WORLD["params"]),
        "renderer_version": RENDERER_VERSION,
        "fingerprint": world.fingerprint(),
    }


def is_suite_world(adapter: str, environment: str, params: Mapping[str, Any]) -> bool:
    """Whether a protocol's dataset is the suite world (its parameters, defaults filled)."""
    if adapter != SUITE_WORLD["adapter"] or environment != SUITE_WORLD["environment"]:
        return False
    try:
        return _world_params(params) == _world_params(SUITE_WORLD["params"])
    except ValueError:  # invalid world parameters: reported by the adapter's own check
        return False


def reference_problem(reference: Mapping[str, Any] | None = None) -> str | None:
    """Why ``reference`` (default: the pinned one) cannot score the suite world now (None:
    it can)."""
    reference = REFERENCE if reference is None else reference
    if reference is None:
        return f"there is no pinned {SUITE} reference ({MODULE.name}); make it: {REGENERATE}"
    now = suite_world()
    if reference.get("fingerprint") == now["fingerprint"]:
        return None
    made_params = reference.get("world_params") or reference.get("dataset_params", {})
    made = (
        f"renderer version {reference.get('renderer_version', '1 (not recorded)')}, "
        f"{_size(made_params)}, fingerprint {str(reference.get('fingerprint'))[:12]}"
    )
    current = (
        f"renderer version {now['renderer_version']}, {_size(now['world_params'])}, "
        f"fingerprint {now['fingerprint'][:12]}"
    )
    return (
        f"the pinned {SUITE} reference ({MODULE.name}) was made on another world ({made}) "
        f"than the suite world ({current}): suite runs report no CE, only mRR, until it is "
        f"regenerated: {REGENERATE}"
    )


def _size(params: Mapping[str, Any]) -> str:
    keys = ("height", "width", "map_spacing", "query_spacing")
    h, w, m, q = (params.get(k, "?") for k in keys)
    return f"{h}x{w}, map every {m} m, queries every {q} m"


def stale_reference_warning(protocol: Any) -> str | None:
    """The warning for a ``sweep.suite`` protocol on the suite world when the pinned
    reference does not match that world (None otherwise)."""
    if not protocol.sweep.suite:
        return None
    environments = protocol.sweep.environments or [protocol.dataset.environment]
    adapter, params = protocol.dataset.adapter, protocol.dataset.params
    if not any(is_suite_world(adapter, env, params) for env in environments):
        return None
    return reference_problem()


def warn_if_stale(protocol: Any) -> str | None:
    """Log :func:`stale_reference_warning` (on stderr, without a handler) and return it."""
    message = stale_reference_warning(protocol)
    if message:
        log.warning("warning: %s", message)
    return message


def reference_from_run(summary: Any, manifest: dict[str, Any]) -> dict[str, Any]:
    """The reference record of a run of the suite protocol (its ``MODEL`` rows)."""
    rows = summary[
        (summary["model"] == MODEL) & summary["perturbation"].astype(str).str.startswith(PREFIX)
    ]
    if rows.empty:
        raise ValueError(f"the run has no {MODEL} suite cells")
    environments = manifest["dataset"]["environments"]
    (environment,) = rows["environment"].unique()
    keep = ["perturbation", "level", "condition", "n_queries", "room_accuracy", "recall_at_1"]
    records = [
        {k: (v.item() if hasattr(v, "item") else v) for k, v in r.items()}
        for r in rows[keep].to_dict("records")
    ]
    # one order whatever order the cells finished in: the file is the same byte for byte
    records.sort(key=lambda r: (r["perturbation"], r["level"], r["condition"]))
    params = manifest["dataset"]["params"]
    from vprbench.world import RENDERER_VERSION

    return {
        "suite": SUITE,
        "model": MODEL,
        "adapter": manifest["dataset"]["adapter"],
        "environment": str(environment),
        "fingerprint": environments[environment]["fingerprint"],
        "renderer_version": RENDERER_VERSION,
        "dataset_params": params,
        "world_params": _world_params(params),
        "describe": dict(BACKEND),
        "seed": int(rows["seed"].iloc[0]) if "seed" in rows else None,
        "versions": {k: _version(k) for k in VERSIONS},
        "command": REGENERATE,
        "rows": records,
    }


def _version(package: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def write_module(reference: dict[str, Any], path: Path = MODULE) -> Path:
    text = (
        f'"""Pinned reference of {SUITE}, written by `{REGENERATE}`; do not edit.\n\n'
        f"World: {reference['environment']} ({_size(reference['dataset_params'])}), renderer "
        f"version {reference['renderer_version']}, fingerprint {reference['fingerprint'][:12]}.\n"
        '"""\n\n'
        f"REFERENCE = {pprint.pformat(reference, width=99, sort_dicts=True)}\n"
    )
    return write_text(path, text)


def reference_protocol(path: Path | str = PROTOCOL) -> Any:
    """``protocols/vprc.yaml`` as the reference run: the reference model alone, the suite's
    axes listed (no ``sweep.suite``: this run is what CE is measured against, so it is not
    scored, nor warned about, against the stale reference it replaces), ONNX Runtime on
    one thread. Its world must be the suite world."""
    from vprbench.errors import ProtocolError, excerpt
    from vprbench.protocol_input import load_yaml, read_text
    from vprbench.validate import parse_protocol

    source = str(path)
    raw = load_yaml(read_text(Path(path), source), source)
    dataset = raw.get("dataset") if isinstance(raw, dict) else None
    if not isinstance(dataset, dict) or not is_suite_world(
        dataset.get("adapter", "synthetic"),
        dataset.get("environment", ""),
        dataset.get("params") or {},
    ):
        raise ProtocolError(
            f"{source}: dataset: expected the suite world {SUITE_WORLD} (the reference is "
            f"computed on it; vprbench/suite/__init__.py SUITE_WORLD), got {excerpt(dataset)}"
        )
    raw = {
        **raw,
        "name": "vprc-reference",
        "describers": [MODEL],
        "describe": dict(BACKEND),
        "sweep": {**(raw.get("sweep") or {}), "suite": None, "perturbations": suite_axes(SUITE)},
    }
    return parse_protocol(raw, source)


def make_reference(
    protocol: Any, results_root: Path, cache_dir: Path | None = None, source: str = ""
) -> dict[str, Any]:
    """Run ``protocol`` (see :func:`reference_protocol`) and return its reference record."""
    from vprbench.run import run_protocol

    result = run_protocol(
        protocol, results_root=results_root, cache_dir=cache_dir, progress=False, source=source
    )
    return reference_from_run(result.summary, result.manifest)


def main(argv: Sequence[str] | None = None) -> int:
    from vprbench.errors import VPRBenchError
    from vprbench.runlog import configure_console

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default=str(PROTOCOL))
    parser.add_argument("--results", required=True, help="results root of the reference run")
    parser.add_argument("--cache", help="descriptor / render cache folder")
    parser.add_argument("--out", default=str(MODULE), help="module to write")
    args = parser.parse_args(argv)
    configure_console()  # warnings and progress on stderr, as from the vprbench command
    try:
        protocol = reference_protocol(args.protocol)
        cache = Path(args.cache) if args.cache else None
        reference = make_reference(protocol, Path(args.results), cache, args.protocol)
    except VPRBenchError as exc:  # bad input: one line, exit 2, nothing written
        print(f"vprbench.suite.reference: error: {exc}", file=sys.stderr)
        return 2
    path = write_module(reference, Path(args.out))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

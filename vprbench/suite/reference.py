"""The pinned reference of the suite: the untrained EfficientNet-Lite0 on the suite's world.

Its per-severity results (room accuracy and Recall@1, per query condition) are stored in
``vprbench/suite/_reference_vprc1.py`` so a user's run needs only its own model; they
were computed once with::

    python -m vprbench.suite.reference --results /tmp/vprc-ref --cache /tmp/vprc-cache

which runs ``protocols/vprc.yaml`` (its pinned, reduced world: synth-office-a at 32x128,
map every 0.5 m, queries every 5 m) with ``describers: [efficientnet-lite0]`` and writes
that module. The stored dataset fingerprint ties the numbers to that world: a run on
another world or other world parameters gets no CE (see :mod:`vprbench.suite.report`).
"""

from __future__ import annotations

import argparse
import pprint
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vprbench.results import write_text
from vprbench.suite import PREFIX, SUITE

MODULE = Path(__file__).with_name("_reference_vprc1.py")
PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "vprc.yaml"
MODEL = "efficientnet-lite0"

try:
    from vprbench.suite._reference_vprc1 import REFERENCE
except ImportError:  # only before the first `python -m vprbench.suite.reference`
    REFERENCE: dict[str, Any] | None = None  # type: ignore[no-redef]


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
    return {
        "suite": SUITE,
        "model": MODEL,
        "environment": str(environment),
        "fingerprint": environments[environment]["fingerprint"],
        "dataset_params": manifest["dataset"]["params"],
        "versions": {
            k: manifest["versions"].get(k)
            for k in ("albumentations", "opencv-python-headless", "torch")
        },
        "rows": records,
    }


def write_module(reference: dict[str, Any], path: Path = MODULE) -> Path:
    text = (
        f'"""Pinned reference of {SUITE}, written by `python -m vprbench.suite.reference`; '
        'do not edit."""\n\n'
        f"REFERENCE = {pprint.pformat(reference, width=99, sort_dicts=True)}\n"
    )
    return write_text(path, text)


def main(argv: Sequence[str] | None = None) -> int:
    from vprbench.protocol import load_protocol
    from vprbench.run import run_protocol

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default=str(PROTOCOL))
    parser.add_argument("--results", required=True, help="results root of the reference run")
    parser.add_argument("--cache", help="descriptor / render cache folder")
    parser.add_argument("--out", default=str(MODULE), help="module to write")
    args = parser.parse_args(argv)
    overrides = [f"describers=[{MODEL}]", "name=vprc-reference"]
    protocol = load_protocol(args.protocol, overrides)
    result = run_protocol(
        protocol,
        overrides=overrides,
        results_root=Path(args.results),
        cache_dir=Path(args.cache) if args.cache else None,
        progress=False,
        source=args.protocol,
    )
    path = write_module(reference_from_run(result.summary, result.manifest), Path(args.out))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

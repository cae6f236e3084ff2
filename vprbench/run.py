"""Run a protocol: load places, describe, localize, score, write results.

    protocol -> data -> describe -> localize -> score -> report

Each finished cell's per-query records are stored under ``cells/`` as soon as the cell
ends, tagged with the protocol hash and dataset fingerprint; a rerun of the same
protocol (after a crash or Ctrl-C) skips those cells and ends with the same tables.
"""

from __future__ import annotations

import json
import re
import resource
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.data import ADAPTERS, PlaceSet, representatives, select
from vprbench.describe import Describer, build_describer, describe_images
from vprbench.localize import Prediction, localize_global, localize_hierarchical
from vprbench.metrics import CELL_KEYS, restore_strings, score_queries, summarize
from vprbench.protocol import CellConf, Protocol
from vprbench.report import plot_condition_bars, plot_qualitative_maps, summary_markdown
from vprbench.results import (
    git_commit,
    package_versions,
    read_table,
    write_json,
    write_table,
    write_text,
)

SUMMARY_COLUMNS = [
    "protocol",
    *CELL_KEYS,
    "condition",
    "n_queries",
    "room_accuracy",
    "recall_at_1",
    "recall_at_5",
    "mean_error_m",
    "median_error_m",
]


@dataclass
class RunResult:
    out_dir: Path
    summary: pd.DataFrame
    records: pd.DataFrame
    files: list[Path] = field(default_factory=list)
    skipped_cells: list[str] = field(default_factory=list)


def cell_slug(cell_id: str) -> str:
    """A file-name-safe, still readable form of a cell id."""
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", cell_id).strip("_")


class _Timer:
    def __init__(self) -> None:
        self.stages: dict[str, float] = {}

    def __call__(self, name: str) -> Any:
        timer = self

        class _Stage:
            def __enter__(self) -> None:
                self.start = time.perf_counter()

            def __exit__(self, *exc: object) -> None:
                timer.stages[name] = timer.stages.get(name, 0.0) + time.perf_counter() - self.start

        return _Stage()


def _peak_memory_mb() -> dict[str, float]:
    peak = {"cpu_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    try:
        import torch

        if torch.cuda.is_available():
            peak["cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    except ImportError:
        pass
    return peak


def _finished_cell(path: Path, tag: dict[str, Any]) -> pd.DataFrame | None:
    meta = path.with_suffix(".json")
    if not (path.exists() and meta.exists()):
        return None
    try:
        if json.loads(meta.read_text()).get("tag") != tag:
            return None
        return restore_strings(read_table(path))
    except (OSError, ValueError, pd.errors.ParserError):
        return None  # unreadable: recompute the cell


def _describe_all(
    describers: dict[str, Describer], images: np.ndarray, progress: bool
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
    """Describe every image once per distinct describer (shared by stages and cells)."""
    descriptors, info = {}, {}
    for label, describer in describers.items():
        start = time.perf_counter()
        descriptors[label] = describe_images(describer, images, progress=progress, desc=label)
        seconds = time.perf_counter() - start
        info[label] = {
            "fingerprint": describer.fingerprint(),
            "dim": int(descriptors[label].shape[1]),
            "images": len(images),
            "seconds": seconds,
            "ms_per_image": seconds / max(len(images), 1) * 1e3,
        }
    return descriptors, info


def _localize_cell(
    protocol: Protocol,
    cell: CellConf,
    places: PlaceSet,
    map_rows: pd.DataFrame,
    query_rows: pd.DataFrame,
    descriptors: dict[str, np.ndarray],
    reps: pd.DataFrame | None,
) -> pd.DataFrame:
    loc = protocol.localization
    n_map = len(map_rows)
    coarse, fine = descriptors[cell.coarse.label], descriptors[cell.fine.label]
    map_xy = map_rows[["x", "y"]].to_numpy(dtype=np.float64)
    depth = max(loc.k, 5)
    parts = []
    for condition in protocol.queries.conditions:
        mask = (query_rows["condition"] == condition).to_numpy()
        queries = query_rows[mask].reset_index(drop=True)
        q_index = n_map + np.flatnonzero(mask)
        prediction: Prediction
        if reps is not None:
            prediction = localize_hierarchical(
                coarse[q_index],
                fine[q_index],
                coarse[reps.index.to_numpy()],
                reps["room"].to_numpy(),
                fine[:n_map],
                map_rows["room"].to_numpy(),
                map_xy,
                h1=loc.h1,
                h2=loc.h2,
                confidence=loc.confidence.kind,
                temperature=loc.confidence.temperature,
                k=depth,
            )
        else:
            prediction = localize_global(fine[q_index], fine[:n_map], map_xy, k=depth)
        parts.append(score_queries(queries, map_rows, prediction, loc.d))
    records = pd.concat(parts, ignore_index=True)
    keys = {
        "cell": cell.cell_id,
        "describer_coarse": cell.coarse.label,
        "describer_fine": cell.fine.label,
        "loss_coarse": "none",
        "loss_fine": "none",
        "perturbation": "none",
        "level": 0,
        "train_size": "all",
        "environment": places.info.name,
    }
    return pd.concat([pd.DataFrame(keys, index=records.index), records], axis=1)


def run_protocol(
    protocol: Protocol,
    *,
    overrides: list[str] | None = None,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
    source: str = "",
) -> RunResult:
    """Run every cell of ``protocol`` and write its results folder; return the summary."""
    started = datetime.now(timezone.utc)
    timer = _Timer()
    out_dir = protocol.results_dir(results_root)
    cache_dir = cache_dir or (out_dir.parent / "cache")
    protocol_hash = protocol.hash()

    with timer("load"):
        adapter = ADAPTERS.get(protocol.dataset.adapter)
        places = adapter.load(
            protocol.dataset.environment, protocol.dataset.params, cache_dir, progress=progress
        )
        map_rows = select(
            places.table, "map", protocol.map.conditions, protocol.map.sequences, "map"
        )
        query_rows = select(
            places.table,
            "query",
            protocol.queries.conditions,
            protocol.queries.sequences,
            "queries",
        )
    # Building a describer is cheap next to describing; its fingerprint (code version,
    # conf, weights) goes into each cell's tag so a changed model is never resumed.
    confs = {c.label: c for cell in protocol.describers for c in (cell.coarse, cell.fine)}
    describers = {
        label: build_describer(conf.name, conf.conf, device=protocol.device)
        for label, conf in confs.items()
    }
    fingerprints = {label: d.fingerprint() for label, d in describers.items()}

    def tag_of(cell: CellConf) -> dict[str, Any]:
        return {
            "protocol_hash": protocol_hash,
            "dataset": places.fingerprint,
            "describers": [fingerprints[cell.coarse.label], fingerprints[cell.fine.label]],
        }

    done: dict[str, pd.DataFrame] = {}
    for cell in protocol.describers:
        path = out_dir / "cells" / f"{cell_slug(cell.cell_id)}.csv"
        finished = _finished_cell(path, tag_of(cell))
        if finished is not None:
            done[cell.cell_id] = finished
    pending = [cell for cell in protocol.describers if cell.cell_id not in done]

    describer_info: dict[str, Any] = {}
    if pending:
        np.random.seed(protocol.seed)
        try:
            import torch

            torch.manual_seed(protocol.seed)
        except ImportError:
            pass
        with timer("render"):
            images = places.load(pd.concat([map_rows, query_rows], ignore_index=True))
        needed = {c.label for cell in pending for c in (cell.coarse, cell.fine)}
        with timer("describe"):
            descriptors, describer_info = _describe_all(
                {label: d for label, d in describers.items() if label in needed}, images, progress
            )
        del images
        with timer("localize"):
            reps = None
            if protocol.localization.mode == "hierarchical":
                given = places.meta.get("representatives")
                reps = representatives(map_rows, places.room_centers, given)
            for cell in pending:
                records = _localize_cell(
                    protocol, cell, places, map_rows, query_rows, descriptors, reps
                )
                path = out_dir / "cells" / f"{cell_slug(cell.cell_id)}.csv"
                write_table(path, records)
                write_json(path.with_suffix(".json"), {"tag": tag_of(cell), "cell": cell.cell_id})
                done[cell.cell_id] = records

    with timer("report"):
        records = pd.concat([done[c.cell_id] for c in protocol.describers], ignore_index=True)
        summary = _summary(protocol, records, describer_info)
        files = _write_outputs(protocol, out_dir, summary, records, places, map_rows)

    manifest = {
        "protocol": protocol.model_dump(mode="json"),
        "protocol_hash": protocol_hash,
        "protocol_source": source,
        "overrides": list(overrides or []),
        "seeds": {
            "protocol": protocol.seed,
            "world": places.meta.get("world_params", {}).get("seed"),
        },
        "dataset": {
            "adapter": protocol.dataset.adapter,
            "environment": places.info.name,
            "fingerprint": places.fingerprint,
            "n_map": len(map_rows),
            "n_queries": {
                c: int((query_rows["condition"] == c).sum()) for c in protocol.queries.conditions
            },
            **places.meta,
        },
        "describers": describer_info,
        "cells_resumed": sorted(set(done) - {c.cell_id for c in pending}),
        "versions": package_versions(),
        "git": git_commit(),
        "started": started.isoformat(),
        "finished": datetime.now(timezone.utc).isoformat(),
        "stage_seconds": timer.stages,
        "peak_memory": _peak_memory_mb(),
    }
    files.append(write_json(out_dir / "manifest.json", manifest))
    return RunResult(out_dir, summary, records, files, manifest["cells_resumed"])


def _summary(
    protocol: Protocol, records: pd.DataFrame, describer_info: dict[str, Any]
) -> pd.DataFrame:
    summary = summarize(records, [*CELL_KEYS, "condition"], k=protocol.localization.k)
    summary.insert(0, "protocol", protocol.name)

    def ms(label: str) -> float:
        return describer_info.get(label, {}).get("ms_per_image", np.nan)

    # A query is described by the coarse and, when it differs, the fine describer.
    describe_ms = [
        ms(c) + (ms(f) if f != c else 0.0)
        for c, f in zip(summary["describer_coarse"], summary["describer_fine"], strict=True)
    ]
    summary["describe_ms_per_query"] = describe_ms
    summary["localization_ms_per_query"] = (
        summary["describe_ms_per_query"] + summary["search_ms_per_query"]
    )
    extra = [c for c in summary.columns if c not in SUMMARY_COLUMNS]
    return summary[SUMMARY_COLUMNS + extra]


def _write_outputs(
    protocol: Protocol,
    out_dir: Path,
    summary: pd.DataFrame,
    records: pd.DataFrame,
    places: PlaceSet,
    map_rows: pd.DataFrame,
) -> list[Path]:
    conditions = protocol.queries.conditions
    hierarchical = protocol.localization.mode == "hierarchical"
    files = [
        write_table(out_dir / "summary.csv", summary),
        write_table(out_dir / f"queries.{protocol.outputs.per_query}", records),
        write_text(
            out_dir / "summary.md",
            summary_markdown(
                summary,
                conditions,
                protocol.localization.d,
                hierarchical,
                f"{protocol.name} results",
            ),
        ),
    ]
    if protocol.outputs.plots:
        metrics = [("recall_at_1", f"Recall@1 (%) within {protocol.localization.d:g} m")]
        if hierarchical:
            metrics.insert(0, ("room_accuracy", "room retrieval accuracy (%)"))
        files.append(
            plot_condition_bars(summary, metrics, conditions, out_dir / "plots" / "bars.png")
        )
        for cell in protocol.describers:
            rows = records[records["cell"] == cell.cell_id]
            path = out_dir / "plots" / f"map_{cell_slug(cell.cell_id)}.png"
            files.append(
                plot_qualitative_maps(
                    rows, map_rows, conditions, path, cell.cell_id, places.draw_plan
                )
            )
    return files

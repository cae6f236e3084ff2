"""Describing speed per inference backend, thread count and allocator setting.

    python benchmarks/bench_backend.py [--describer efficientnet-lite0] [--images 32]
                                       [--size 128x512] [--threads 2] [--repeats 2]

Each row runs in its own process (glibc's allocator settings are per process), on the
same random images, after one warm-up batch (and, for ONNX Runtime, after the export):

- ``torch eager``: ``describer.describe`` in torch, glibc defaults;
- ``torch eager + no-mmap``: the same after :func:`vprbench.describe.backend.tune_allocator`
  (what ``vprbench run`` does);
- ``onnxruntime``: ``describer.describe`` through the ONNX Runtime backend, as a run does;
- ``bare onnxruntime loop``: ``session.run`` on preprocessed batches, nothing else
  (the best this machine does with these weights; the goal is describing within 1.2x).

Prints images/s (best of ``--repeats``) and the largest |difference| from eager.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

import numpy as np

MODES = ("torch", "torch+no-mmap", "onnxruntime", "bare-onnxruntime")
LABELS = {
    "torch": "torch eager",
    "torch+no-mmap": "torch eager + no-mmap",
    "onnxruntime": "onnxruntime",
    "bare-onnxruntime": "bare onnxruntime loop",
}


def child(args: argparse.Namespace) -> None:
    import torch

    from vprbench.describe import build_describer
    from vprbench.describe.backend import configure, forward, tune_allocator

    torch.set_num_threads(args.threads)
    if args.mode != "torch":
        tune_allocator()
    h, w = (int(v) for v in args.size.split("x"))
    images = np.random.default_rng(0).integers(0, 256, (args.images, h, w, 3), dtype=np.uint8)
    d = build_describer(args.describer, {}, device="cpu")
    reference = d.describe(images[: d.batch_size])
    if args.mode in ("onnxruntime", "bare-onnxruntime"):
        configure(d, "onnxruntime", args.cache, args.threads)
    warm = d.describe(images[: d.batch_size])  # warm-up (and export)
    diff = float(np.abs(warm - reference).max())
    if args.mode == "bare-onnxruntime":
        with torch.inference_mode():
            x = d.preprocess(images[: d.batch_size])
            forward(d, x)
        (session,) = [s for s in d._backend.sessions.values() if s is not None]
        batches = [
            d.preprocess(images[s : s + d.batch_size]).numpy()
            for s in range(0, len(images), d.batch_size)
        ]

        def run() -> None:
            for b in batches:
                session.run(None, {"images": b})

    else:

        def run() -> None:
            d.describe(images)

    best = float("inf")
    for _ in range(args.repeats):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    print(json.dumps({"img_s": args.images / best, "diff": diff}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--describer", default="efficientnet-lite0")
    parser.add_argument("--images", type=int, default=32)
    parser.add_argument("--size", default="128x512")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--mode", choices=MODES, help=argparse.SUPPRESS)
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode:
        child(args)
        return
    cache = tempfile.mkdtemp(prefix="vpr-onnx-")
    rows = []
    for mode in MODES:
        cmd = [sys.executable, __file__, "--mode", mode, "--cache", cache]
        for key in ("describer", "images", "size", "threads", "repeats"):
            cmd += [f"--{key}", str(getattr(args, key))]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append((mode, json.loads(out.strip().splitlines()[-1])))
    print(f"{args.describer}, {args.images} images at {args.size}, {args.threads} threads, "
          f"best of {args.repeats}")  # fmt: skip
    print()
    print("| backend | images/s | x torch eager | max abs diff from eager |")
    print("|---|--:|--:|--:|")
    base = rows[0][1]["img_s"]
    for mode, r in rows:
        print(f"| {LABELS[mode]} | {r['img_s']:.1f} | {r['img_s'] / base:.2f} | {r['diff']:.1e} |")


if __name__ == "__main__":
    main()

"""Training throughput (triplets per second) per backbone, resolution, freeze and cache.

    python benchmarks/bench_train.py [--quick] [--triplets 48] [--batch-size 8] [--threads 2]

For each backbone (EfficientNet-Lite0 with its packaged ImageNet weights; EigenPlaces
VGG16 with random He-initialised weights, when ``vprbench.describe.vgg16`` imports),
input size and ``freeze`` setting, trains a copy of the network with
:func:`vprbench.train.train` on ``--triplets`` random triplets over a pool of
``--images`` random images, after one warm-up step, with and without
``cache_frozen`` (where ``freeze > 0``). Columns:

- ``triplets/s``: the optimizer steps only (cache filling excluded), from the fastest
  step's wall time (every step does the same work; the others lost time to other load);
- ``x``: speed-up over ``freeze=0`` of the same backbone and size;
- ``triplets/CPU-s x threads``: the same from the step's process CPU time, an estimate
  of the rate with the cores to itself, when other processes load the machine;
- ``cache ms/img``, ``cache MB/1k img``: time and memory to cache one image's prefix;
- ``50k on 1k img (min)``: the estimated wall time of a paper-sized run (50,000 triplets
  over 1,000 images), cache filling included: where caching pays off.

``--quick``: 64x256 only and fewer freeze settings. Timings are wall-clock on a shared
machine: other processes make them noisy, so compare rows of one run.
"""

from __future__ import annotations

import argparse
import copy
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vprbench.describe import Describer, build_describer
from vprbench.losses import build_loss
from vprbench.train import freeze_units, train

SIZES = ((64, 256), (128, 512))
#: backbone -> (freeze settings, quick freeze settings)
FREEZES = {
    "efficientnet-lite0": ((0, 12, 16, 17), (0, 12, 16, 17)),  # 16: the shipped protocols
    # vgg16.FREEZE_THROUGH_BLOCK: 10 freezes conv blocks 1-2, 24 blocks 1-4 (EigenPlaces' own)
    "eigenplaces-vgg16": ((0, 10, 24), (0, 24)),
}
PAPER_TRIPLETS, PAPER_IMAGES = 50_000, 1_000


def efficientnet() -> Describer:
    return build_describer("efficientnet-lite0", {}, device="cpu")


def eigenplaces_vgg16(tmp: Path) -> Describer | None:
    """The describer with random weights saved to ``tmp``, or None while vgg16 is missing."""
    try:
        from vprbench.describe.vgg16 import EigenPlacesNet
    except ImportError:
        return None
    torch.manual_seed(0)
    net = EigenPlacesNet()
    for module in net.backbone:  # He init: PyTorch's default shrinks activations to ~0
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
    path = tmp / "eigenplaces_vgg16_random.pth"
    torch.save(net.state_dict(), path)
    return build_describer("eigenplaces-vgg16", {"weights": str(path)}, device="cpu")


def random_triplets(n: int, n_images: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rows of three distinct indices in ``[0, n_images)``."""
    return np.stack([rng.choice(n_images, 3, replace=False) for _ in range(n)])


def measure(
    describer: Describer,
    images: np.ndarray,
    triplets: np.ndarray,
    freeze: int,
    cache: bool,
    batch_size: int,
    threads: int,
) -> dict[str, float]:
    """Train a copy of the describer's network: one warm-up step, then the timed run.

    Rates come from the fastest step (wall clock) and the median step's process CPU time
    over ``threads``, not the run's mean, so load from other processes moves them less.
    """
    model = copy.deepcopy(describer.model)
    kw = {
        "batch_size": batch_size,
        "freeze": freeze,
        "cache_frozen": cache,
        "preprocess": describer.preprocess,
    }
    train(model, images, triplets[:batch_size], build_loss("TL"), **kw)
    stamps: list[tuple[float, float]] = []
    result = train(
        model, images, triplets[batch_size:], build_loss("TL"), **kw,
        callback=lambda step, loss: stamps.append((time.perf_counter(), time.process_time())),
    )  # fmt: skip
    wall, cpu = np.diff(np.array(stamps), axis=0).T  # seconds per step after the first
    n_cached = len(np.unique(triplets[batch_size:])) if cache else 0
    frozen = {id(p) for unit in freeze_units(model)[:freeze] for m in unit for p in m.parameters()}
    trainable = sum(p.numel() for p in model.parameters() if id(p) not in frozen)
    per_image = 1 / n_cached if n_cached else 0.0
    return {
        "rate": batch_size / float(np.min(wall)),
        "cpu_rate": batch_size * threads / float(np.median(cpu)),
        "cache_ms": 1000 * result.cache_seconds * per_image,
        "cache_mb": result.cache_bytes * per_image * PAPER_IMAGES / 1e6,
        "trainable_m": trainable / 1e6,
    }


def paper_minutes(m: dict[str, float]) -> float:
    """Estimated minutes for 50,000 triplets over 1,000 images, filling the cache included."""
    return (PAPER_TRIPLETS / m["rate"] + PAPER_IMAGES * m["cache_ms"] / 1000) / 60


def markdown(header: tuple[str, ...], rows: list[tuple[str, ...]], left: set[int]) -> str:
    """A Markdown table; columns in ``left`` left-aligned, the others right-aligned."""
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]

    def line(row: tuple[str, ...]) -> str:
        cells = [
            c.ljust(w) if i in left else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "| " + " | ".join(cells) + " |"

    rule = [":" + "-" * (w + 1) if i in left else "-" * (w + 1) + ":" for i, w in enumerate(widths)]
    return "\n".join([line(header), "|" + "|".join(rule) + "|", *map(line, rows)])


HEADER = (
    "backbone",
    "size",
    "freeze",
    "trainable M",
    "cache",
    "triplets/s",
    "x",
    "triplets/CPU-s x threads",
    "cache ms/img",
    "cache MB/1k img",
    "50k on 1k img (min)",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64x256 only, fewer settings")
    parser.add_argument("--triplets", type=int, default=48, help="timed triplets per setting")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--images", type=int, default=48, help="distinct images in the pool")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    if args.triplets < 2 * args.batch_size:
        parser.error("--triplets must cover at least two steps (2 x --batch-size)")
    torch.set_num_threads(args.threads)
    sizes = SIZES[:1] if args.quick else SIZES
    rng = np.random.default_rng(0)
    triplets = random_triplets(args.batch_size + args.triplets, args.images, rng)

    rows: list[tuple[str, ...]] = []
    began = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vprbench-bench-train-") as tmp:
        builders = {
            "efficientnet-lite0": efficientnet,
            "eigenplaces-vgg16": lambda: eigenplaces_vgg16(Path(tmp)),
        }
        for name, build in builders.items():
            describer = build()
            if describer is None:
                print(f"{name}: skipped (vprbench.describe.vgg16 does not import)")
                continue
            full, quick = FREEZES[name]
            for h, w in sizes:
                images = rng.integers(0, 256, (args.images, h, w, 3), dtype=np.uint8)
                base = None
                for freeze in quick if args.quick else full:
                    for cache in (False, True) if freeze > 0 else (False,):
                        m = measure(
                            describer, images, triplets, freeze, cache, args.batch_size,
                            args.threads,
                        )  # fmt: skip
                        base = base or m["rate"]
                        rows.append((
                            name,
                            f"{h}x{w}",
                            str(freeze),
                            f"{m['trainable_m']:.2f}",
                            "yes" if cache else "no",
                            f"{m['rate']:.1f}",
                            f"{m['rate'] / base:.1f}",
                            f"{m['cpu_rate']:.1f}",
                            f"{m['cache_ms']:.1f}" if cache else "-",
                            f"{m['cache_mb']:.0f}" if cache else "-",
                            f"{paper_minutes(m):.0f}",
                        ))  # fmt: skip
                        print(" | ".join(rows[-1]), flush=True)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"\n{args.triplets} timed triplets after a warm-up step, batch {args.batch_size}, "
        f"{args.images} random images, {args.threads} threads on {os.cpu_count()} CPUs, "
        f"{time.perf_counter() - began:.0f} s in all; load average at the end {load}\n"
    )
    print(markdown(HEADER, rows, left={0, 1, 4}))


if __name__ == "__main__":
    main()

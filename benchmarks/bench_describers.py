"""Throughput and memory of each built-in describer on panorama-sized images.

    python benchmarks/bench_describers.py [--n 64] [--size 128 512] [--repeats 3]

Describes ``n`` synthetic panoramas (smooth random colour fields with noise, so the
handcrafted describers see gradients) after a one-image warm-up and prints the best of
``repeats`` runs: images per second, ms per image, the descriptor length, the size the
network sees (zoo models resize a panorama to their input, see docs/models.md) and
the peak resident memory of a fresh process that built the describer and ran it. The
ViT models (salad, boq) run at the panorama's size rounded to 14 pixels (126x504).
Zoo models whose weights are not given (``eigenplaces-vgg16``, ``cosplace``, ...) run
with random weights in the harness's own layout, written to a temporary file: speed and
memory do not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from vprbench.describe import DESCRIBERS, build_describer, describe_images


def synthetic_panoramas(n: int, height: int, width: int, seed: int = 0) -> np.ndarray:
    """``n`` uint8 ``(height, width, 3)`` images: upsampled colour blobs plus pixel noise."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, height, width, 3), np.uint8)
    for i in range(n):
        low = rng.uniform(0, 255, (max(height // 16, 1), max(width // 16, 1), 3))
        smooth = cv2.resize(low.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)
        out[i] = np.clip(smooth + rng.normal(0, 12, smooth.shape), 0, 255).astype(np.uint8)
    return out


def _random_weights(name: str, directory: Path) -> dict[str, str]:
    """conf ``weights`` for a describer that needs a file: random tensors in its own layout."""
    import torch

    cls = DESCRIBERS.get(name)
    if "weights" not in cls.defaults() or name == "efficientnet-lite0" or name == "torchhub":
        return {}
    if name == "eigenplaces-vgg16":
        from vprbench.describe.vgg16 import EigenPlacesNet

        net = EigenPlacesNet()
    else:
        from vprbench.describe.base import Describer

        probe = cls.__new__(cls)  # conf checks and the network, without loading weights

        Describer.__init__(probe, {})
        probe.views = probe._views()
        probe.view_size = probe._view_size()
        net = probe.build_net()
    path = directory / f"{name}.pth"
    torch.save(net.state_dict(), path)
    return {"weights": str(path)}


def bench_conf(name: str, directory: Path, size: tuple[int, int]) -> dict[str, object]:
    """The conf a benchmark builds ``name`` with: random weights where it needs a file,
    and ViT models at the panorama's own ``size`` (rounded to the 14-pixel patch), not
    the 224x896 they resize to by default (a ViT-B at 1024 tokens takes minutes here)."""
    conf: dict[str, object] = dict(_random_weights(name, directory))
    inputs = getattr(DESCRIBERS.get(name), "inputs", None)
    if conf and inputs is not None and inputs.multiple == 14:
        conf["size"] = [size[0] // 14 * 14, size[1] // 14 * 14]
    return conf


def bench_one(name: str, args: argparse.Namespace) -> dict[str, object]:
    images = synthetic_panoramas(args.n, *args.size)
    with tempfile.TemporaryDirectory(prefix="bench-describers-") as tmp:
        conf = bench_conf(name, Path(tmp), args.size)
        describer = build_describer(name, conf, device=args.device)
        describer.describe(images[:1])  # warm-up: lazy init, allocator
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            describe_images(describer, images)
            best = min(best, time.perf_counter() - start)
    view = getattr(describer, "view_size", None) or tuple(args.size)
    return {
        "name": name,
        "rate": args.n / best,
        "dim": describer.dim,
        "batch": describer.batch_size,
        "view": f"{view[0]}x{view[1]}",
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,  # kB on Linux
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=64, help="images per timed run")
    parser.add_argument("--size", type=int, nargs=2, default=(128, 512), metavar=("H", "W"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="auto")
    parser.add_argument(
        "--describers", nargs="*", default=[n for n in DESCRIBERS.names() if n != "torchhub"]
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)  # internal: one describer, JSON out
    args = parser.parse_args()
    if args.one:
        print(json.dumps(bench_one(args.one, args)))
        return

    print(f"{args.n} images of {args.size[0]}x{args.size[1]}, best of {args.repeats} runs\n")
    print(
        f"{'describer':<22}{'images/s':>10}{'ms/image':>10}{'dim':>7}{'batch':>7}"
        f"{'input':>10}{'peak MB':>9}"
    )
    for name in args.describers:
        # A fresh process per describer, so the peak memory is that describer's own.
        cmd = [
            sys.executable,
            __file__,
            "--one",
            name,
            "--n",
            str(args.n),
            "--size",
            *map(str, args.size),
            "--repeats",
            str(args.repeats),
            "--device",
            args.device,
        ]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode:
            print(f"{name:<22}failed: {(out.stderr.strip().splitlines() or ['?'])[-1]}")
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rate = row["rate"]
        print(
            f"{name:<22}{rate:>10.1f}{1000 / rate:>10.2f}{row['dim']:>7}"
            f"{row['batch']:>7}{row['view']:>10}{row['peak_mb']:>9.0f}"
        )


if __name__ == "__main__":
    main()

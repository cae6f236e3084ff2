"""Throughput of each built-in describer on panorama-sized images.

    python benchmarks/bench_describers.py [--n 64] [--size 128 512] [--repeats 3]

Describes ``n`` synthetic panoramas (smooth random colour fields with noise, so the
handcrafted describers see gradients) after one warm-up batch and prints the best of
``repeats`` runs: images per second, ms per image and the descriptor length.
"""

from __future__ import annotations

import argparse
import time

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=64, help="images per timed run")
    parser.add_argument("--size", type=int, nargs=2, default=(128, 512), metavar=("H", "W"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--describers", nargs="*", default=DESCRIBERS.names())
    args = parser.parse_args()

    images = synthetic_panoramas(args.n, *args.size)
    print(f"{args.n} images of {args.size[0]}x{args.size[1]}, best of {args.repeats} runs\n")
    print(f"{'describer':<22}{'images/s':>10}{'ms/image':>10}{'dim':>7}{'batch':>7}")
    for name in args.describers:
        describer = build_describer(name, device=args.device)
        describer.describe(images[: describer.batch_size])  # warm-up: lazy init, allocator
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            describe_images(describer, images)
            best = min(best, time.perf_counter() - start)
        rate = args.n / best
        print(
            f"{name:<22}{rate:>10.1f}{1000 / rate:>10.2f}{describer.dim:>7}"
            f"{describer.batch_size:>7}"
        )


if __name__ == "__main__":
    main()

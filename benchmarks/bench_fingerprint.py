"""What knowing an untrained describer's fingerprint costs a run, built and remembered.

    python benchmarks/bench_fingerprint.py [--describer efficientnet-lite0] [--big-mb 350]

Each row runs in a fresh interpreter (``python -c``), as a new ``vprbench run`` would,
so no per-process cache helps it:

- ``sha256 weights``: :func:`vprbench.integrity.file_sha256` of the describer's weights
  file, and of a ``--big-mb`` MiB file of random bytes (the size of a ViT-B checkpoint):
  what declaring the file as a build input costs every run;
- ``memo key``: :func:`vprbench.describe.memo.memo_key` (the class's code hash, the
  libraries' versions and code, the weights' digest): what a run pays to look up a
  remembered fingerprint;
- ``remembered``: ``FingerprintMemo.fingerprint`` with the entry present (the key, one
  small read; no network built), and whether torch was imported;
- ``built``: the same with an empty memo (the describer built and its tensors hashed).

Prints one table: seconds of each, in its own process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

PROBE = """
import json, sys, time
from pathlib import Path
from vprbench.describe.memo import FingerprintMemo, memo_key
from vprbench.integrity import file_sha256
from vprbench.validate.plugins import describer_class
name, what, arg = sys.argv[1], sys.argv[2], sys.argv[3]
cls = describer_class(name)
conf = cls.check_conf({})
start = time.perf_counter()
if what == "sha256":
    file_sha256(Path(arg))
elif what == "key":
    memo_key(cls, conf, "auto")
else:  # remembered or built: a memo in folder ``arg``
    from vprbench.describe import build_describer
    FingerprintMemo(Path(arg)).fingerprint(
        cls, conf, "auto", lambda: build_describer(name, {}, device="cpu"))
print(json.dumps({"seconds": time.perf_counter() - start, "torch": "torch" in sys.modules}))
"""


def probe(describer: str, what: str, arg: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, describer, what, arg],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--describer", default="efficientnet-lite0")
    parser.add_argument("--big-mb", type=int, default=350, help="MiB of the large file")
    args = parser.parse_args()
    from vprbench.describe.efficientnet import default_weights_path

    weights = default_weights_path()
    rows = []
    with tempfile.TemporaryDirectory(prefix="vpr-fp-") as tmp:
        big = Path(tmp) / "big.bin"
        with big.open("wb") as f:
            for _ in range(args.big_mb):
                f.write(os.urandom(2**20))
        size = weights.stat().st_size / 2**20
        rows.append(
            (f"sha256 weights ({size:.1f} MiB)", probe(args.describer, "sha256", str(weights)))
        )
        rows.append((f"sha256 {args.big_mb} MiB", probe(args.describer, "sha256", str(big))))
        rows.append(("memo key", probe(args.describer, "key", "")))
        memo = Path(tmp) / "cache"
        rows.append(("built (empty memo)", probe(args.describer, "built", str(memo))))
        rows.append(("remembered", probe(args.describer, "remembered", str(memo))))
    print(f"{args.describer}: each row in a fresh interpreter")
    print()
    print("| step | seconds | torch imported |")
    print("|:--|--:|:--|")
    for label, out in rows:
        print(f"| {label} | {out['seconds']:.3f} | {'yes' if out['torch'] else 'no'} |")


if __name__ == "__main__":
    main()

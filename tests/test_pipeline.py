"""Prefetching, ordered thread maps, describe_stream and parallel image decoding."""

from __future__ import annotations

import gc
import re
import threading
import time
from pathlib import Path

import cv2
import joblib
import numpy as np
import pytest

from tests.test_adapters import damage_middle, logged_warning
from vprbench.data.folder import FOLDER
from vprbench.data.images import BadImageError, ImageReader, ImageRecord, _decode_all
from vprbench.describe import build_describer, describe_images
from vprbench.describe.stream import describe_stream
from vprbench.errors import VPRBenchError
from vprbench.perturb import build_perturbation
from vprbench.pipeline import effective_jobs, ordered_map, prefetch

WAIT = 5.0  # seconds: a generous bound for events that should happen at once


def prefetch_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "vprbench-prefetch"]


@pytest.fixture(autouse=True)
def no_thread_left_behind():
    yield
    assert prefetch_threads() == []


# ----------------------------------------------------------------------------- prefetch


def test_prefetch_yields_in_order_and_produces_one_ahead():
    started: list[int] = []
    next_started = threading.Event()

    def source():
        for i in range(5):
            started.append(i)
            if i == 1:
                next_started.set()
            yield i * 10

    got = []
    for item in prefetch(source(), depth=1):
        if item == 0:
            # While the consumer holds item 0 the thread produces item 1, and no further.
            assert next_started.wait(WAIT)
            time.sleep(0.05)
            assert started == [0, 1]
        got.append(item)
    assert got == [0, 10, 20, 30, 40]


def test_prefetch_depth_bounds_the_items_ahead():
    started: list[int] = []
    gen = prefetch(iter_recording(range(10), started), depth=3)
    assert next(gen) == 0
    deadline = time.monotonic() + WAIT
    while len(started) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert started == [0, 1, 2, 3]  # item 0 taken, 1..3 ahead
    assert list(gen) == list(range(1, 10))


def iter_recording(items, started):
    for item in items:
        started.append(item)
        yield item


def test_prefetch_reraises_the_producer_exception_at_its_position():
    boom = ValueError("broken batch 2")

    def source():
        yield "a"
        yield "b"
        raise boom

    got = []
    with pytest.raises(ValueError, match="broken batch 2") as info:
        for item in prefetch(source()):
            got.append(item)
    assert got == ["a", "b"] and info.value is boom


def test_prefetch_stops_the_thread_when_the_consumer_stops_early():
    closed = threading.Event()
    produced: list[int] = []

    def endless():
        try:
            i = 0
            while True:
                produced.append(i)
                yield i
                i += 1
        finally:
            closed.set()

    for item in prefetch(endless()):
        if item == 2:
            break  # the for loop drops the generator; CPython closes it at once
    gc.collect()
    assert closed.is_set() and prefetch_threads() == []
    assert len(produced) <= 4  # at most one ahead of the consumer, plus the one in flight

    gen = prefetch(endless())
    assert next(gen) == 0
    gen.close()  # explicit close returns only after the thread has finished
    assert prefetch_threads() == []
    prefetch(endless())  # never iterated: no thread is started at all
    assert prefetch_threads() == []


@pytest.mark.parametrize("depth", [0, -1, 1.5, True])
def test_prefetch_rejects_bad_depth(depth):
    with pytest.raises(VPRBenchError, match="depth must be an integer >= 1"):
        prefetch([1, 2], depth=depth)


# ----------------------------------------------------------------------------- ordered_map


def test_effective_jobs_follows_joblib():
    assert effective_jobs(1, 10) == 1 and effective_jobs(3, 10) == 3
    assert effective_jobs(8, 2) == 2 and effective_jobs(4, 0) == 1  # capped by the tasks
    assert effective_jobs(-1, 1000) == joblib.cpu_count()
    assert effective_jobs(-2, 1000) == max(joblib.cpu_count() - 1, 1)
    assert effective_jobs(-1000, 10) == 1
    for bad in (0, 2.0, False, None):
        with pytest.raises(VPRBenchError, match="n_jobs must be a non-zero integer"):
            effective_jobs(bad, 10)


@pytest.mark.parametrize("n_jobs", [1, 2, 4])
def test_ordered_map_results_in_order_and_first_error_by_position(n_jobs):
    def slow_square(i: int) -> int:
        time.sleep(0.02 * (5 - i))  # early items finish last
        return i * i

    assert list(ordered_map(slow_square, list(range(6)), n_jobs)) == [0, 1, 4, 9, 16, 25]

    def fails(i: int) -> int:
        if i == 1:
            time.sleep(0.1)  # the later failure (item 3) happens first in time
            raise ValueError("item 1")
        if i == 3:
            raise ValueError("item 3")
        return i

    got = []
    with pytest.raises(ValueError, match="item 1"):
        for value in ordered_map(fails, list(range(5)), n_jobs):
            got.append(value)
    assert got == [0]


# ----------------------------------------------------------------------------- describe_stream


def perturbing_loader(images: np.ndarray, calls: list[int] | None = None):
    noise = build_perturbation("gaussian_noise", 12)
    ids = [f"q{i}" for i in range(len(images))]

    def load(idx: np.ndarray) -> np.ndarray:
        if calls is not None:
            calls.append(int(idx[0]))
        return noise.apply_batch(images[idx], [ids[i] for i in idx], seed=7, n_jobs=2)

    return load


@pytest.mark.parametrize("n", [0, 1, 9, 12])
def test_describe_stream_equals_describe_images(n):
    images = np.random.default_rng(n).integers(0, 256, (n, 16, 64, 3), dtype=np.uint8)
    raw = build_describer("raw", {"size": [8, 32], "batch_size": 4})
    calls: list[int] = []
    got = describe_stream(raw, n, perturbing_loader(images, calls))
    ref = describe_images(raw, perturbing_loader(images), n=n)
    assert got.dtype == np.float32 and got.shape == (n, raw.dim)
    assert got.tobytes() == ref.tobytes()
    assert calls == list(range(0, n, 4))  # each batch loaded once, in order
    # and against the perturbed images described in one go
    if n:
        noisy = perturbing_loader(images)(np.arange(n))
        np.testing.assert_array_equal(got, raw.describe(noisy))


def test_describe_stream_raises_the_loader_exception_as_is():
    images = np.zeros((10, 16, 64, 3), np.uint8)
    raw = build_describer("raw", {"size": [8, 32], "batch_size": 4})
    boom = OSError("disk gone at image 4")

    def load(idx: np.ndarray) -> np.ndarray:
        if idx[0] >= 4:
            raise boom
        return images[idx]

    with pytest.raises(OSError, match="disk gone") as info:
        describe_stream(raw, 10, load)
    assert info.value is boom
    with pytest.raises(VPRBenchError, match="loader returned 1 for 4 indices"):
        describe_stream(raw, 10, lambda idx: images[:1])
    with pytest.raises(VPRBenchError, match="n must be an integer >= 0"):
        describe_stream(raw, -1, load)


# ----------------------------------------------------------------------------- decoding

SIZE = (8, 32)


def image_folder(root: Path) -> list[Path]:
    """Twelve PNG/JPEG files of two sizes; PNGs 0002 and 0008 with damaged data (header and
    end intact: only decoding finds them), 0005 not an image."""
    paths = []
    for i in range(12):
        path = root / "img" / f"{i:04d}.{'png' if i % 3 else 'jpg'}"
        path.parent.mkdir(parents=True, exist_ok=True)
        shape = (24, 96) if i % 2 else (40, 120)
        rgb = np.random.default_rng(i).integers(0, 256, (*shape, 3), dtype=np.uint8)
        assert cv2.imwrite(str(path), rgb)
        paths.append(path)
    for i in (2, 8):
        damage_middle(paths[i])
    paths[5].write_text("not an image")
    return paths


def opencv_reference(path: Path) -> np.ndarray:
    """Decode as the loader defines it: a JPEG at the largest reduction (1/8, 1/4, 1/2)
    that keeps it at least the working size, anything else in full; then resize."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if path.suffix == ".jpg":
        flags = {8: cv2.IMREAD_REDUCED_COLOR_8, 4: cv2.IMREAD_REDUCED_COLOR_4,
                 2: cv2.IMREAD_REDUCED_COLOR_2}  # fmt: skip
        full_h, full_w = bgr.shape[:2]
        for factor in (8, 4, 2):
            if -(-full_h // factor) >= SIZE[0] and -(-full_w // factor) >= SIZE[1]:
                bgr = cv2.imread(str(path), flags[factor])
                break
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return cv2.resize(rgb, SIZE[::-1], interpolation=cv2.INTER_AREA)


def test_read_many_is_the_same_for_1_and_2_workers(tmp_path):
    paths = image_folder(tmp_path)
    good = [p for i, p in enumerate(paths) if i not in (2, 5, 8)]
    reader = ImageReader(SIZE)
    one = reader.read_many(good, n_jobs=1)
    assert one.tobytes() == np.stack([opencv_reference(p) for p in good]).tobytes()
    for n_jobs in (2, -1, None):
        assert reader.read_many(good, n_jobs=n_jobs).tobytes() == one.tobytes()
    messages = set()
    for n_jobs in (1, 2, 4):
        with pytest.raises(BadImageError, match=r"0002\.png.*check=full") as info:
            reader.read_many(paths, n_jobs=n_jobs)
        messages.add(str(info.value))
    assert len(messages) == 1  # the first bad file in order, whatever the thread timing


def test_decode_all_reports_the_same_images_for_1_and_2_workers(tmp_path):
    paths = image_folder(tmp_path)
    recs = [ImageRecord(p.name, p, "s", "c", "map", "", 0.0, 0.0, 0.0) for p in paths]
    stats = [(k, k) for k in range(len(recs))]
    outcomes = []
    for n_jobs in (1, 2):
        bad: list[tuple[str, str]] = []

        def collect(rec: ImageRecord, why: str, bad=bad) -> None:
            bad.append((rec.id, why))

        kept, kept_stats = _decode_all(recs, stats, ImageReader(SIZE), collect, False, "t", n_jobs)
        outcomes.append(([r.id for r in kept], kept_stats, bad))
    assert outcomes[0] == outcomes[1]
    assert [b[0] for b in outcomes[0][2]] == ["0002.png", "0005.png", "0008.png"]


@pytest.mark.parametrize("on_bad_image", ["skip", "error"])
def test_folder_check_full_is_the_same_for_1_and_2_workers(tmp_path, on_bad_image):
    paths = image_folder(tmp_path / "mine")
    if on_bad_image == "error":  # leave out the text file, which the header check finds
        paths = [p for p in paths if p.name != "0005.png"]
    lines = [f"{p.relative_to(tmp_path / 'mine')},{i},0" for i, p in enumerate(paths)]
    (tmp_path / "mine" / "manifest.csv").write_text("path,x,y\n" + "\n".join(lines) + "\n")
    results = []
    for workers in (1, 2):
        params = {
            "root": str(tmp_path / "mine"),
            "size": list(SIZE),
            "check": "full",
            "cache": False,
            "on_bad_image": on_bad_image,
            "workers": workers,
        }
        if on_bad_image == "error":
            with pytest.raises(VPRBenchError) as info:
                FOLDER.load("mine", params, None)
            results.append(str(info.value))
            continue
        with logged_warning("skipped 3"):
            places = FOLDER.load("mine", params, None)
        images = places.load(places.table)
        results.append((places.table.to_csv(), places.meta["skipped_images"], images.tobytes()))
    assert results[0] == results[1]
    if on_bad_image == "error":
        assert re.search(r"img/0002\.png.*decode", results[0])  # by decoding, not the header
    else:  # the header check's finds first, then the decoding's, each in manifest order
        skipped = [s["id"] for s in results[0][1]]
        assert skipped == ["img/0005.png", "img/0002.png", "img/0008.png"]

"""ImageStore keeps small environments in memory and streams large ones."""

import numpy as np
import pandas as pd

from vprbench.data.store import ImageStore


class FakePlaces:
    """load(rows) -> one 2x3 image per row whose pixels encode the row's number."""

    def __init__(self):
        self.loaded = []

    def load(self, rows):
        self.loaded.append(list(rows["id"]))
        n = rows["id"].str.removeprefix("im").astype(int).to_numpy()
        return np.broadcast_to(n[:, None, None, None], (len(n), 2, 3, 3)).astype(np.uint8)


def rows(ids):
    return pd.DataFrame({"id": [f"im{i}" for i in ids]})


def test_small_environment_loads_once_and_keeps():
    places = FakePlaces()
    store = ImageStore(places, rows(range(6)))
    assert not store.streaming
    a, b = store(rows([4, 1])), store(rows([0]))
    assert places.loaded == [[f"im{i}" for i in range(6)]]
    assert a[:, 0, 0, 0].tolist() == [4, 1] and b[:, 0, 0, 0].tolist() == [0]
    assert store.width == 3 and len(places.loaded) == 1  # from the images it holds


def test_the_width_is_known_before_any_image_is_needed():
    # a cached run keys a level by whether it is the identity at this width
    places = FakePlaces()
    store = ImageStore(places, rows(range(6)))
    assert store.width == 3 and places.loaded == [["im0"]]  # one image, not the set
    assert ImageStore(places, rows([])).width is None


def test_large_environment_streams_only_the_rows_asked_for(monkeypatch):
    monkeypatch.setattr(ImageStore, "KEEP_MAX", 4)
    places = FakePlaces()
    store = ImageStore(places, rows(range(6)))
    assert store.streaming
    store.ensure()  # nothing to do: nothing is held
    assert places.loaded == []
    got = store(rows([5, 2]))
    assert places.loaded == [["im5", "im2"]]
    assert got[:, 0, 0, 0].tolist() == [5, 2] and store.width == 3
    # the same pixels the keeping store would give
    keep = ImageStore(FakePlaces(), rows(range(3)))
    np.testing.assert_array_equal(store(rows([2, 0])), keep(rows([2, 0])))

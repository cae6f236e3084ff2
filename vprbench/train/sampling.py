"""Triplet samplers over a map table: which (anchor, positive, negative) images to train on.

Both samplers take the map table of a :class:`~vprbench.data.places.PlaceSet` (columns
``room``, ``x``, ``y``; one row per image) and return row *positions* (``iloc``), an
int64 array ``(n, 3)`` of ``[anchor, positive, negative]``. They are deterministic in
``seed`` (``np.random.default_rng(seed)``) and vectorised.

- :func:`coarse_triplets` (room retrieval): anchor and positive from the same room,
  negative from another room, all at random (paper, Section 3).
- :func:`fine_triplets` (position): positive within ``r_pos`` metres of the anchor,
  negative farther than ``r_neg`` (0.4 m and 0.4 m in the paper). Rooms play no part:
  the fine stage is one model for the whole environment, so a room-less environment
  uses the same rule, and a positive may lie across a doorway.

    >>> import pandas as pd
    >>> table = pd.DataFrame({"room": ["a", "a", "b"], "x": [0.0, 0.1, 5.0], "y": [0.0] * 3})
    >>> coarse_triplets(table, 2, seed=0).tolist()  # doctest: +SKIP
    [[1, 0, 2], [0, 1, 2]]
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError

__all__ = ["coarse_triplets", "fine_triplets"]

#: Entries of the distance matrix computed at once (``_CHUNK // N`` rows of N): about
#: 32 MB of coordinate differences whatever the map's size.
_CHUNK = 2**21
#: Rejection-sampling rounds for negatives before drawing the rest exactly.
_REJECTION_ROUNDS = 32


def _check_n(n: int, who: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise VPRBenchError(f"{who}: n must be an integer >= 0, got {n!r}")
    return int(n)


def _columns(table: pd.DataFrame, columns: list[str], who: str) -> None:
    if not isinstance(table, pd.DataFrame):
        raise VPRBenchError(f"{who}: table must be a pandas DataFrame, got {type(table).__name__}")
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise VPRBenchError(f"{who}: table lacks column(s) {missing}")


def coarse_triplets(table: pd.DataFrame, n: int, seed: int) -> np.ndarray:
    """``n`` room triplets ``(n, 3)``: anchor and positive share a room, the negative does not.

    The anchor is uniform over images whose room holds at least two images; the positive
    uniform over the other images of its room; the negative uniform over all images of
    other rooms. Raises a VPRBenchError for an empty room label (a room-less image) or
    when no two rooms, or no room with two images, exist.
    """
    who = "coarse_triplets"
    n = _check_n(n, who)
    _columns(table, ["room"], who)
    rooms = table["room"]
    empty = rooms.isna() | (rooms.astype(str) == "")
    if empty.any():
        raise VPRBenchError(
            f"{who}: {int(empty.sum())} image(s) have no room label; coarse (room) triplets "
            "need rooms, a room-less environment trains the fine stage only"
        )
    codes, uniques = pd.factorize(rooms, sort=True)
    if len(uniques) < 2:
        raise VPRBenchError(f"{who}: need at least two rooms, got {list(uniques)}")
    order = np.argsort(codes, kind="stable")  # rows grouped by room
    size = np.bincount(codes, minlength=len(uniques))  # (R,)
    start = np.concatenate([[0], np.cumsum(size)[:-1]])  # (R,) first slot of each room
    rank = np.empty(len(codes), np.int64)
    rank[order] = np.arange(len(codes))  # slot of each row in `order`
    eligible = np.flatnonzero(size[codes] >= 2)
    if len(eligible) == 0:
        raise VPRBenchError(f"{who}: no room has two images, so no anchor has a positive")

    rng = np.random.default_rng(seed)
    anchor = eligible[rng.integers(0, len(eligible), n)]  # (n,)
    room = codes[anchor]
    # Positive: slot k of the room's other size-1 images, skipping the anchor's own slot.
    k = rng.integers(0, size[room] - 1)
    k = k + (k >= rank[anchor] - start[room])
    positive = order[start[room] + k]
    # Negative: slot k of the N - size images outside the room, skipping the room's block.
    k = rng.integers(0, len(codes) - size[room])
    k = k + size[room] * (k >= start[room])
    negative = order[k]
    return np.stack([anchor, positive, negative], axis=1).astype(np.int64)


def _neighbours(xy: np.ndarray, r_pos: float, r_neg: float) -> tuple[np.ndarray, ...]:
    """CSR lists of positives (``0 < index distance, d <= r_pos``) and counts within r_neg."""
    pos_rows, pos_cols = [], []
    near = np.empty(len(xy), np.int64)  # images (self included) within r_neg
    step = max(1, _CHUNK // max(len(xy), 1))
    for i0 in range(0, len(xy), step):
        d = np.linalg.norm(xy[i0 : i0 + step, None, :] - xy[None, :, :], axis=2)  # (c, N)
        rows = np.arange(i0, i0 + len(d))
        mask = d <= r_pos
        mask[rows - i0, rows] = False  # an image is not its own positive
        r, c = np.nonzero(mask)
        pos_rows.append(r + i0)
        pos_cols.append(c)
        near[rows] = (d <= r_neg).sum(axis=1)
    rows = np.concatenate(pos_rows)
    cols = np.concatenate(pos_cols)  # grouped by row, ascending: np.nonzero's order
    count = np.bincount(rows, minlength=len(xy))
    offset = np.concatenate([[0], np.cumsum(count)[:-1]])
    return cols, offset, count, near


def fine_triplets(
    table: pd.DataFrame, n: int, seed: int, r_pos: float = 0.4, r_neg: float = 0.4
) -> np.ndarray:
    """``n`` position triplets ``(n, 3)``: positive within ``r_pos`` m, negative beyond ``r_neg``.

    Distances are Euclidean in ``(x, y)``; "within" is ``d <= r_pos`` (the anchor itself
    excluded, a second image at the same spot included) and "beyond" is ``d > r_neg``.
    Anchors are uniform over the images with at least one positive and one negative
    (the others are skipped); positive and negative are uniform over the anchor's
    candidates. Raises a VPRBenchError when no image has a positive, e.g. a map sampled
    more coarsely than ``r_pos``.
    """
    who = "fine_triplets"
    n = _check_n(n, who)
    _columns(table, ["x", "y"], who)
    for name, r in (("r_pos", r_pos), ("r_neg", r_neg)):
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not r >= 0:
            raise VPRBenchError(f"{who}: {name} must be a number >= 0, got {r!r}")
    if r_neg < r_pos:
        raise VPRBenchError(
            f"{who}: r_neg ({r_neg}) < r_pos ({r_pos}) would let an image be both positive "
            "and negative"
        )
    xy = table[["x", "y"]].to_numpy(np.float64)  # (N, 2)
    if not np.isfinite(xy).all():
        raise VPRBenchError(f"{who}: x and y must be finite numbers")
    cols, offset, count, near = _neighbours(xy, float(r_pos), float(r_neg))
    far = len(xy) - near  # (N,) negatives per image
    eligible = np.flatnonzero((count > 0) & (far > 0))
    if len(eligible) == 0:
        spacing = "" if not (count > 0).any() else " (and those that have one have no negative)"
        raise VPRBenchError(
            f"{who}: no image has a positive within r_pos={r_pos} m{spacing}; the "
            f"{len(xy)} map images are too sparse for this radius"
        )

    rng = np.random.default_rng(seed)
    anchor = eligible[rng.integers(0, len(eligible), n)]  # (n,)
    positive = cols[offset[anchor] + rng.integers(0, count[anchor])]
    # Negatives: rejection sampling (most images are far from any anchor), then the few
    # left drawn exactly from their candidates so sampling always ends.
    negative = rng.integers(0, len(xy), n)
    for _ in range(_REJECTION_ROUNDS):
        bad = np.flatnonzero(np.linalg.norm(xy[negative] - xy[anchor], axis=1) <= r_neg)
        if len(bad) == 0:
            break
        negative[bad] = rng.integers(0, len(xy), len(bad))
    bad = np.flatnonzero(np.linalg.norm(xy[negative] - xy[anchor], axis=1) <= r_neg)
    for i in bad:
        candidates = np.flatnonzero(np.linalg.norm(xy - xy[anchor[i]], axis=1) > r_neg)
        negative[i] = candidates[rng.integers(0, len(candidates))]
    return np.stack([anchor, positive, negative], axis=1).astype(np.int64)

"""Scoring and summary metrics against values worked out by hand."""

import numpy as np
import pandas as pd
import pytest

from vprbench.localize import Prediction
from vprbench.metrics import score_queries, summarize


def _map():
    return pd.DataFrame(
        {"id": ["m0", "m1", "m2", "m3"], "x": [0.0, 1.0, 2.0, 3.0], "y": [0.0, 0.0, 0.0, 0.0]}
    )


def _queries():
    return pd.DataFrame(
        {
            "id": ["q0", "q1", "q2", "q3"],
            "sequence": "s",
            "condition": ["a", "a", "b", "b"],
            "room": ["r1", "r1", "r2", "r2"],
            "x": [0.1, 2.0, 3.2, 0.0],
            "y": [0.0, 0.4, 0.0, 3.0],
        }
    )


def _prediction():
    # top-1 map indices and ranked lists
    topk = np.array([[0, 1, 2], [0, 2, 1], [1, 2, 3], [3, -1, -1]])
    table = pd.DataFrame(
        {
            "room_pred": ["r1", "r2", "r2", "r2"],
            "room_pred2": ["", "r1", "", ""],
            "confidence1": [0.9, 0.4, 0.8, 0.7],
            "confidence2": [0.05, 0.3, 0.1, 0.2],
            "n_rooms_fine": [1, 2, 1, 1],
            "map_index": topk[:, 0],
            "x_est": _map()["x"].to_numpy()[topk[:, 0]],
            "y_est": 0.0,
            "search_ms": [1.0, 2.0, 3.0, 4.0],
        }
    )
    return Prediction(table, topk)


def test_score_queries_by_hand():
    rec = score_queries(_queries(), _map(), _prediction(), d=0.5)
    # errors: |0.1-0|=0.1; q1 at (2,0.4) est (0,0) -> sqrt(4.16); q2 (3.2,0) est (1,0) -> 2.2;
    # q3 (0,3) est (3,0) -> sqrt(18)
    np.testing.assert_allclose(rec["error_m"], [0.1, np.sqrt(4.16), 2.2, np.sqrt(18)])
    assert rec["correct"].tolist() == [True, False, False, False]
    # first map image within 0.5 m: q0 rank 1; q1 map 2 at 0.4 m is rank 2; q2 map 3 at
    # 0.2 m is rank 3; q3 none
    assert rec["first_correct_rank"].tolist() == [1, 2, 3, 0]
    assert rec["room_correct"].tolist() == [True, False, True, True]
    assert rec["room_in_fine"].tolist() == [True, True, True, True]
    assert rec["map_id"].tolist() == ["m0", "m0", "m1", "m3"]


def test_summarize_by_hand():
    rec = score_queries(_queries(), _map(), _prediction(), d=0.5)
    s = summarize(rec, ["condition"], k=2).set_index("condition")
    assert s.loc["a", "n_queries"] == 2
    assert s.loc["a", "room_accuracy"] == pytest.approx(50.0)
    assert s.loc["b", "room_accuracy"] == pytest.approx(100.0)
    assert s.loc["a", "recall_at_1"] == pytest.approx(50.0)
    assert s.loc["a", "recall_at_2"] == pytest.approx(100.0)
    assert s.loc["b", "recall_at_5"] == pytest.approx(50.0)
    assert s.loc["b", "recall_at_1"] == pytest.approx(0.0)
    assert s.loc["a", "median_error_m"] == pytest.approx((0.1 + np.sqrt(4.16)) / 2)
    assert s.loc["b", "mean_rooms_fine"] == pytest.approx(1.0)
    assert s.loc["a", "search_ms_per_query"] == pytest.approx(1.5)


def test_global_mode_leaves_room_accuracy_empty():
    pred = _prediction()
    pred.table["room_pred"] = ""
    pred.table["room_pred2"] = ""
    rec = score_queries(_queries(), _map(), pred, d=0.5)
    s = summarize(rec, ["condition"])
    assert s["room_accuracy"].isna().all()


def test_success_radius_is_strict():
    """The paper counts a query "at a distance lower than" d: an error of exactly d misses."""
    map_table = pd.DataFrame({"id": ["m0", "m1"], "x": [0.0, 0.25], "y": [0.0, 0.0]})
    # q0 lies 0.5 m from m0 (exactly d, in binary too) and 0.25 m from m1; q1 0.25 m from m0
    queries = pd.DataFrame(
        {"id": ["q0", "q1"], "sequence": "s", "condition": "a", "room": "r",
         "x": [0.5, 0.25], "y": [0.0, 0.0]}
    )  # fmt: skip
    topk = np.array([[0, 1], [0, 1]])
    table = pd.DataFrame(
        {"room_pred": "r", "room_pred2": "", "confidence1": 1.0, "confidence2": 0.0,
         "n_rooms_fine": 1, "map_index": [0, 0], "x_est": [0.0, 0.0], "y_est": 0.0,
         "search_ms": 1.0}
    )  # fmt: skip
    rec = score_queries(queries, map_table, Prediction(table, topk), d=0.5)
    assert rec["error_m"].tolist() == [0.5, 0.25]
    assert rec["correct"].tolist() == [False, True]
    # q0's first candidate (m0) is exactly d away, so its first hit is m1 at rank 2
    assert rec["first_correct_rank"].tolist() == [2, 1]

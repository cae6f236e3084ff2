import numpy as np
import pandas as pd
import pytest

from vprbench.data import COLUMNS, EnvironmentInfo, PlaceSet, representatives, select
from vprbench.errors import ProtocolError, VPRBenchError


def _table():
    rows = [
        # room A: positions around (0..2, 0..2); room B: (10..12, 0)
        ("a0", "map", "cloudy", "A", 0.0, 0.0),
        ("a1", "map", "cloudy", "A", 1.0, 1.1),
        ("a2", "map", "cloudy", "A", 2.0, 2.0),
        ("b0", "map", "cloudy", "B", 10.0, 0.0),
        ("b1", "map", "cloudy", "B", 11.0, 0.0),
        ("b2", "map", "cloudy", "B", 14.0, 0.0),
        ("q0", "query", "night", "A", 0.5, 0.5),
    ]
    df = pd.DataFrame(rows, columns=["id", "role", "condition", "room", "x", "y"])
    df["environment"] = "e"
    df["sequence"] = df["role"]
    df["yaw"] = 0.0
    df["source"] = df["id"]
    return df[COLUMNS]


def test_representative_closest_to_centroid():
    reps = representatives(select(_table(), "map", ["cloudy"], what="map"))
    # A: centroid (1, 1.033) -> a1; B: centroid (11.67, 0) -> b1 (0.67 m) beats b2 (2.33 m)
    assert reps["id"].tolist() == ["a1", "b1"]


def test_representative_uses_floor_plan_centre_when_known():
    reps = representatives(_table()[_table()["role"] == "map"], {"A": (0, 0), "B": (14, 0)})
    assert reps["id"].tolist() == ["a0", "b2"]


def test_given_representatives_take_precedence():
    table = _table()[_table()["role"] == "map"]
    reps = representatives(table, None, {"A": "a2", "B": "missing-id"})
    # A: the dataset's own choice; B: not in the map, so the centroid rule (b1)
    assert reps["id"].tolist() == ["a2", "b1"]


def test_select_empty_is_a_protocol_error():
    with pytest.raises(ProtocolError, match="no query images for conditions"):
        select(_table(), "query", ["sunny"])


def test_placeset_rejects_duplicate_ids():
    df = pd.concat([_table(), _table().iloc[:1]])
    with pytest.raises(VPRBenchError, match="appears twice"):
        PlaceSet(
            df,
            lambda rows: np.zeros((len(rows), 2, 2, 3), np.uint8),
            "f",
            EnvironmentInfo("e", ("cloudy",), True),
        )

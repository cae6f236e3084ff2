"""Fine-tuning inside a run: trained describers, checkpoints, selection, no retraining."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from vprbench import finetune
from vprbench.data import ADAPTERS
from vprbench.describe import build_describer
from vprbench.finetune import split_validation, validation_score
from vprbench.protocol import ValidationConf
from vprbench.run import run_protocol
from vprbench.validate import parse_protocol

WORLD = {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.0}
STAGE = {"triplets": 16, "batch_size": 4, "freeze": 17, "checkpoints": 2, "lr": 0.01}
TRAINED = {
    "name": "ft",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a", "params": WORLD},
    "queries": {"conditions": ["cloudy"]},
    "describers": ["efficientnet-lite0"],
    "losses": ["none", {"coarse": "TL", "fine": "CV_TL->LT"}],
    "training": {"coarse": STAGE, "fine": STAGE},
    "outputs": {"plots": False},
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("ft")
    result = run_protocol(parse_protocol(TRAINED), results_root=root, progress=False)
    return root, result


@pytest.mark.slow
def test_loss_columns_name_the_losses_and_baseline(trained):
    _, result = trained
    summary = result.summary
    single = summary[summary["mode"] == "global"]
    s = summary[summary["mode"] == "hierarchical"].set_index("loss_fine")
    assert s.loc["none", "loss_coarse"] == "none"
    assert s.loc["CV_TL->LT", "loss_coarse"] == "TL"
    assert s.loc["CV_TL->LT", "model"] == "efficientnet-lite0 TL/CV_TL->LT"
    # the paper's baseline: the untrained model, single-step
    assert single["model"].tolist() == ["efficientnet-lite0 single-step"]
    assert single["loss_fine"].tolist() == ["none"] and single["room_accuracy"].isna().all()
    assert set(summary["cell"]) == {
        "efficientnet-lite0 | loss=single-step",
        "efficientnet-lite0 | loss=none",
        "efficientnet-lite0 | loss=TL/CV_TL->LT",
    }


@pytest.mark.slow
def test_checkpoints_are_keyed_selected_and_pruned(trained):
    root, result = trained
    info = result.manifest["training"]
    assert len(info) == 2  # one coarse and one fine model
    for entry in info.values():
        folder = root / "ft" / "checkpoints" / entry["checkpoint_dir"].rsplit("/", 1)[-1]
        assert folder.name.startswith(entry["stage"] + "-")
        selection = json.loads((folder / "selection.json").read_text())
        assert selection["checkpoint"] == entry["checkpoint"]
        # validation scored both checkpoints; the chosen one and the last are kept
        assert set(selection["scores"]) == {"step_000002.pt", "step_000004.pt"}
        assert sorted(p.name for p in folder.glob("step_*.pt")) == sorted(
            set(selection["checkpoints"])
        )
        history = pd.read_csv(folder / "history.csv")
        assert list(history["step"]) == [1, 2, 3, 4] and history["loss"].notna().all()
        assert entry["n_validation_images"] > 0 and entry["triplets"] == 16
    fine = next(e for e in info.values() if e["stage"] == "fine")
    coarse = next(e for e in info.values() if e["stage"] == "coarse")
    # what each model trained with: Table 5's CV_TL->LT and Table 4's TL margins (the
    # paper parameter set), the protocol's explicit N = 4
    assert fine["loss_spec"] == {"name": "CV_TL->LT", "easy_margin": 0.5, "hard_margin": 0.5}
    assert coarse["loss_spec"] == {"name": "TL", "margin": 1.0}
    assert fine["batch_size"] == coarse["batch_size"] == 4 and fine["params"] == "paper"
    assert fine["training"]["batch_size"] == 4
    assert "latest" in fine["selection_rule"] and set(fine["validation_margins"]) == set(
        fine["validation_scores"]
    )
    # the world's own validation sequence picked the checkpoint, not held-out map images
    assert (
        fine["n_train_images"]
        == result.manifest["dataset"]["environments"]["synth-office-a"]["n_map"]
    )
    w = pd.read_csv(next((root / "ft" / "checkpoints").glob("fine-*")) / "history.csv")["w"]
    assert w.iloc[0] == 1.0 and w.iloc[-1] == 0.0  # the curriculum went from easy to hard
    assert fine["loss"] == "CV_TL->LT"


@pytest.mark.slow
def test_fine_tuning_changes_the_model_and_rerun_never_retrains(trained):
    root, first = trained
    s = first.summary[first.summary["mode"] == "hierarchical"].set_index("loss_fine")
    for cell in (root / "ft" / "cells").glob("*.csv"):
        cell.unlink()
    again = run_protocol(parse_protocol(TRAINED), results_root=root, progress=False)
    for entry in again.manifest["training"].values():
        assert entry["resumed_from"] == entry["steps"]  # loaded, not trained again
        assert entry["train_seconds"] < 1.0
    # the trained describer's descriptors are cached under its weights' fingerprint
    assert again.manifest["cache"]["described"] == 0
    cols = ["cell", "condition", "room_accuracy", "recall_at_1"]
    pd.testing.assert_frame_equal(again.summary[cols], first.summary[cols])
    fps = {e["fingerprint"] for e in again.manifest["training"].values()}
    untrained = build_describer("efficientnet-lite0", {}, device="cpu").fingerprint()
    assert len(fps) == 2 and untrained not in fps  # both stages moved off the ImageNet weights
    assert s.loc["none", "n_queries"] == s.loc["CV_TL->LT", "n_queries"]


@pytest.mark.slow
def test_a_resumed_run_still_names_who_trained_its_networks(trained):
    """Every cell finished before: the manifest's training block comes from the cells'
    sealed sidecars (the networks are not even loaded), not an empty {}."""
    root, first = trained
    again = run_protocol(parse_protocol(TRAINED), results_root=root, progress=False)
    assert sorted(again.manifest["cells_resumed"]) == sorted(set(first.summary["cell"]))
    assert again.manifest["training"].keys() == first.manifest["training"].keys()
    for name, entry in again.manifest["training"].items():
        before = first.manifest["training"][name]
        for key in ("checkpoint", "fingerprint", "trained_on", "loss_spec", "triplets"):
            assert entry[key] == before[key], (name, key)


def test_holdout_validation_is_every_kth_map_image_and_disjoint(tmp_path):
    places = ADAPTERS.get("synthetic").load("synth-office-a", WORLD, tmp_path)
    map_rows = places.table[places.table["role"] == "map"].reset_index(drop=True)
    holdout = ValidationConf(split="holdout", holdout_every=5)
    train, val = split_validation(map_rows, places, holdout)
    assert len(train) + len(val) == len(map_rows)
    assert not set(train["id"]) & set(val["id"])
    assert list(val["id"]) == list(map_rows["id"].iloc[2::5])
    train, val = split_validation(map_rows, places, ValidationConf(split="none"))
    assert len(train) == len(map_rows) and val.empty
    # auto: the world's validation sequence, like COLD's Validation set
    train, val = split_validation(map_rows, places, ValidationConf())
    assert len(train) == len(map_rows) and set(val["sequence"]) == {"validation"}
    assert set(val["condition"]) == {"cloudy"} and not set(val["id"]) & set(map_rows["id"])


def test_the_default_world_has_a_validation_sequence_worth_under_a_point_an_image():
    from vprbench.world import get_world

    table = get_world("synth-office-a", {"height": 32, "width": 128}).records()
    val = table[table["role"] == "validation"]
    assert len(val) > 100 and set(val["sequence"]) == {"validation"}
    maps = table[table["role"] == "map"]
    assert not set(zip(val["x"], val["y"], strict=True)) & set(
        zip(maps["x"], maps["y"], strict=True)
    )  # a separate trajectory, not map poses


@pytest.mark.slow
def test_single_step_cells_train_only_the_fine_model(tmp_path):
    raw = {
        **TRAINED,
        "name": "ft-open",
        "dataset": {"adapter": "synthetic", "environment": "synth-courtyard", "params": WORLD},
        "queries": {"conditions": ["day"]},
        "losses": [{"coarse": "TL", "fine": "TL"}],
    }
    result = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    assert [e["stage"] for e in result.manifest["training"].values()] == ["fine"]
    assert result.summary["room_accuracy"].isna().all()


def test_fine_radii_grow_only_on_a_map_sparser_than_r_pos():
    from vprbench.finetune import fine_radii
    from vprbench.protocol import StageTraining

    dense = pd.DataFrame({"x": [0.0, 0.25, 0.5, 0.75], "y": [0.0] * 4})
    sparse = pd.DataFrame({"x": [0.0, 2.0, 4.0, 6.0, 9.0], "y": [0.0] * 5})
    conf = StageTraining()
    assert fine_radii(dense, conf) == (0.4, 0.4)
    assert fine_radii(sparse, conf) == (3.0, 3.0)  # median spacing 2 m -> 1.5 x 2
    assert fine_radii(sparse, StageTraining(adapt_radius=False)) == (0.4, 0.4)


@pytest.mark.slow
def test_plan_sees_trained_models_and_their_cached_descriptors(trained):
    from vprbench.plan import plan_protocol

    root, _ = trained
    plan = plan_protocol(parse_protocol(TRAINED), results_root=root, measure=False)
    trained_models = [m for m in plan.models.values() if m.trained]
    assert len(trained_models) == 2 and all(m.status == "trained" for m in trained_models)
    assert plan.to_describe == 0 and plan.finished == 3  # the single-step twin too


def test_select_best_breaks_ties_on_margin_then_latest():
    from pathlib import Path

    from vprbench.finetune import select_best

    saved = [Path(f"step_{s:06d}.pt") for s in (10, 20, 30, 40)]
    # the score ties between 10, 20 and 30; the margin picks 20 (not the first)
    assert select_best(saved, [90.0, 90.0, 90.0, 80.0], [0.1, 0.3, 0.2, 0.9]) == 1
    # a tie on both goes to the latest of the tied ones
    assert select_best(saved, [90.0, 90.0, 90.0, 80.0], [0.2, 0.2, 0.2, 0.9]) == 2
    assert select_best(saved, [50.0, 60.0, 70.0, 80.0], [0.9, 0.9, 0.9, 0.0]) == 3


def test_fine_radii_spacing_matches_the_brute_force_nearest_neighbour():
    from vprbench.finetune import fine_radii
    from vprbench.protocol import StageTraining

    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 40, (300, 2))
    xy[5] = xy[6]  # two images at one spot: nearest neighbour at 0
    rows = pd.DataFrame({"x": xy[:, 0], "y": xy[:, 1]})
    # the full distance matrix, as fine_radii computed it before the k-d tree
    dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    np.fill_diagonal(dist, np.inf)
    spacing = float(np.median(dist.min(axis=1)))
    conf = StageTraining(r_pos=0.1, r_neg=0.1)
    assert spacing > 0.1
    assert fine_radii(rows, conf) == (1.5 * spacing, 1.5 * spacing)  # bit for bit


def brute_validation_score(stage, desc, train_rows, val_rows, room_centers, d):
    """The validation rule one query at a time, in plain Python (math.fsum dot products):
    coarse against the room representatives, fine against the training images of the
    query's own room (all of them when no image has a room)."""
    import math

    db, q = desc[: len(train_rows)], desc[len(train_rows) :]
    if stage == "coarse":
        refs = []
        for room, rows in train_rows.groupby("room", sort=True):
            cx, cy = room_centers[room]
            refs.append((rows.index[np.argmin(np.hypot(rows["x"] - cx, rows["y"] - cy))], room))
    else:
        refs = list(train_rows.index)
    roomless = (train_rows["room"] == "").all()
    hits, margins = [], []
    for i, (_, val) in enumerate(val_rows.iterrows()):
        scored = []
        for ref in refs:
            if stage == "fine" and not roomless and train_rows.at[ref, "room"] != val["room"]:
                continue  # the fine stage searches the query's own room only
            pos, ok = (
                (ref[0], ref[1] == val["room"])
                if stage == "coarse"
                else (ref, math.hypot(val["x"] - train_rows.at[ref, "x"],
                                      val["y"] - train_rows.at[ref, "y"]) < d)
            )  # fmt: skip
            sim = math.fsum(float(a) * float(b) for a, b in zip(q[i], db[pos], strict=True))
            scored.append((math.sqrt(max(2.0 - 2.0 * sim, 0.0)), ok))
        hits.append(bool(scored) and min(scored, key=lambda t: t[0])[1])
        right = [t for t, ok in scored if ok]
        wrong = [t for t, ok in scored if not ok]
        if right and wrong:
            margins.append(min(wrong) - min(right))
    return 100 * sum(hits) / len(hits), (sum(margins) / len(margins) if margins else 0.0)


@pytest.mark.parametrize("stage", ["coarse", "fine", "fine-roomless"])
def test_validation_score_a_block_at_a_time_equals_the_rule(stage, monkeypatch):
    """Against a per-query loop, in blocks of 1, 3 or all queries."""
    rng = np.random.default_rng(0)
    n_train, n_val = 60, 23
    rooms = np.array(["", "", ""] if stage == "fine-roomless" else ["a", "b", "c"])
    stage = stage.split("-")[0]
    table = pd.DataFrame(
        {
            "id": [f"i{n}" for n in range(n_train + n_val)],
            "room": rooms[rng.integers(0, 3, n_train + n_val)],
            "x": rng.uniform(0, 4, n_train + n_val),
            "y": rng.uniform(0, 4, n_train + n_val),
        }
    )
    train_rows = table.iloc[:n_train].reset_index(drop=True)
    val_rows = table.iloc[n_train:].reset_index(drop=True)
    desc = rng.normal(size=(n_train + n_val, 8))
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    centers = {"a": (1.0, 1.0), "b": (2.0, 3.0), "c": (3.0, 1.0)}

    class Places:
        room_centers = centers

    got = {}
    for per_block in (1, 3, n_val):
        refs = 3 if stage == "coarse" else n_train
        monkeypatch.setattr(finetune.validation, "SCORE_BUDGET_BYTES", 16 * refs * per_block)
        got[per_block] = validation_score(stage, desc, train_rows, val_rows, Places, 1.0)
    score, margin = brute_validation_score(stage, desc, train_rows, val_rows, centers, 1.0)
    for per_block in got:  # BLAS may round a one-row block's distances differently
        assert got[per_block][0] == score
        assert got[per_block][1] == pytest.approx(margin, abs=1e-12)


def _unit(degrees):
    angle = np.radians(np.asarray(degrees, dtype=np.float64))
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def test_fine_validation_is_recall_at_1_with_the_true_room_given():
    """A hand-computed case where global and in-room Recall@1 differ (d = 0.5 m).

    Training images t0 (room A, x 0, descriptor at 0 deg), t1 (B, x 5, 10 deg), t2 (A,
    x 1, 90 deg); validation v0 (A, x 0.1, 8 deg): nearest overall t1 (a miss, 4.9 m),
    nearest in A t0 (a hit); v1 (B, x 5.2, 12 deg): t1 either way (a hit); v2 (A, x 1.0,
    0 deg): t0 either way (a miss, 1 m). Global 1/3, in the true room 2/3.
    """
    train_rows = pd.DataFrame({"room": ["A", "B", "A"], "x": [0.0, 5.0, 1.0], "y": 0.0})
    val_rows = pd.DataFrame({"room": ["A", "B", "A"], "x": [0.1, 5.2, 1.0], "y": 0.0})
    desc = _unit([0, 10, 90, 8, 12, 0])
    score, margin = validation_score("fine", desc, train_rows, val_rows, None, 0.5)
    assert score == pytest.approx(200 / 3)
    # margins in the room (chord 2 sin(angle / 2) between unit descriptors): v0 t2 - t0 =
    # 2 sin 41 - 2 sin 4; v1 has no wrong candidate in B; v2 t0 - t2 = 0 - 2 sin 45
    chord = lambda deg: 2 * np.sin(np.radians(deg) / 2)  # noqa: E731
    assert margin == pytest.approx(((chord(82) - chord(8)) + (0 - chord(90))) / 2)
    # room-less: the whole map is searched, as the localizer's global mode does
    roomless = validation_score(
        "fine", desc, train_rows.assign(room=""), val_rows.assign(room=""), None, 0.5
    )
    assert roomless[0] == pytest.approx(100 / 3)
    assert finetune.fine_validation_kind(train_rows) == "Recall@1 with the true room given"
    assert "room-less" in finetune.fine_validation_kind(train_rows.assign(room=""))
    # a query whose room has no training image finds nothing there: a miss
    lost = val_rows.assign(room=["A", "B", "C"])
    assert validation_score("fine", desc, train_rows, lost, None, 0.5)[0] == pytest.approx(200 / 3)
    lost = val_rows.assign(room=["C", "B", "A"])
    assert validation_score("fine", desc, train_rows, lost, None, 0.5)[0] == pytest.approx(100 / 3)


def _spy_on_training(monkeypatch) -> list:
    """Record (map rows, triplets) of every training the fine-tuning hands the trainer."""
    import vprbench.train

    seen = []
    real_train = vprbench.train.train

    def spy(model, images, triplets, *args, **kwargs):
        seen.append((images.rows, np.asarray(triplets)))
        return real_train(model, images, triplets, *args, **kwargs)

    monkeypatch.setattr(vprbench.train, "train", spy)
    return seen


def _assert_inside_rooms(rows, triplets, r_pos, r_neg):
    room = rows["room"].to_numpy()
    assert (room[triplets[:, 0]] == room[triplets[:, 1]]).all()
    assert (room[triplets[:, 0]] == room[triplets[:, 2]]).all()
    xy = rows[["x", "y"]].to_numpy()
    gap = np.linalg.norm(xy[triplets[:, 0]] - xy[triplets[:, [1, 2]].T], axis=2)  # (2, T)
    assert (gap[0] <= r_pos).all() and (gap[1] > r_neg).all()
    return room


@pytest.mark.slow
def test_the_fine_stage_of_a_tiny_protocol_trains_inside_the_anchors_room(tmp_path, monkeypatch):
    """The triplets the fine stage hands the trainer, read back as map rows: anchor,
    positive and negative always share a room, every room with images takes part, and
    the manifest says how the model was validated and on what it trained."""
    seen = _spy_on_training(monkeypatch)
    stage = {**STAGE, "triplets": 90, "batch_size": 45}  # 2 steps, 2 checkpoints validated
    raw = {
        **TRAINED,
        "name": "ft-rooms",
        "losses": [{"coarse": "none", "fine": "TL"}],
        "training": {"fine": stage},
    }
    result = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    ((rows, triplets),) = seen  # the fine stage only: the coarse model is untrained
    (info,) = result.manifest["training"].values()
    assert len(triplets) == 90
    room = _assert_inside_rooms(rows, triplets, info["r_pos"], info["r_neg"])
    assert len(set(room)) == 9 and set(room[triplets[:, 0]]) == set(room)  # all rooms train
    assert info["training"]["sampler"] == "room"
    assert info["validation_score_kind"] == "Recall@1 with the true room given"
    assert info["trained_on"][0]["from_step"] == 0 and info["trained_on"][0]["threads"] >= 1
    assert len(info["validation_scores"]) == 2  # both checkpoints scored in their rooms

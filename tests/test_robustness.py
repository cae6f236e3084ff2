"""Robustness summaries against hand-computed trapezoids, drops and CE ratios; the
degradation figures drawn from them."""

from __future__ import annotations

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from vprbench.errors import VPRBenchError
from vprbench.report.degradation import (
    degradation_figure,
    degradation_panels,
    plot_degradation,
    plot_examples,
    plot_train_size,
    train_size_positions,
)
from vprbench.report.robustness import mean_ce, robustness_table

LEVELS = [0.0, 5.0, 10.0, 20.0]  # uneven on purpose: the trapezoid must use the values


def _rows(model, perturbation, levels, values, condition="cloudy", room=None, **keys):
    """Summary rows of one curve; room accuracy NaN unless given (global mode)."""
    room = [np.nan] * len(levels) if room is None else room
    base = {
        "environment": "env",
        "model": model,
        "perturbation": perturbation,
        "apply_to": "queries",
        "train_size": "all",
        "seed": 0,
        "condition": condition,
    }
    base.update(keys)
    return pd.DataFrame(
        [
            {**base, "level": lv, "recall_at_1": v, "room_accuracy": r}
            for lv, v, r in zip(levels, values, room, strict=True)
        ]
    )


def _summary(*frames):
    return pd.concat(frames, ignore_index=True)


def _one(table, **keys):
    rows = table
    for key, value in keys.items():
        rows = rows[rows[key] == value]
    assert len(rows) == 1, rows
    return rows.iloc[0]


@pytest.fixture
def sweep():
    return _summary(
        # errors 10, 20, 40, 60 -> (15*5 + 30*5 + 50*10) / 20 = 36.25
        _rows("m", "gaussian_noise", LEVELS, [90, 80, 60, 40], "cloudy"),
        # errors 20, 30, 50, 80 -> (25*5 + 40*5 + 65*10) / 20 = 48.75
        _rows("m", "gaussian_noise", LEVELS, [80, 70, 50, 20], "night"),
        # errors 20, 25, 50, 70 -> (22.5*5 + 37.5*5 + 60*10) / 20 = 45
        _rows("ref", "gaussian_noise", LEVELS, [80, 75, 50, 30], "cloudy"),
        # errors 20, 30, 50, 80 -> 48.75 (same as m at night)
        _rows("ref", "gaussian_noise", LEVELS, [80, 70, 50, 20], "night"),
    )


def test_trapezoid_on_uneven_levels(sweep):
    table = robustness_table(sweep)
    row = _one(table, model="m", condition="cloudy", metric="recall_at_1")
    assert row["auc_error"] == pytest.approx(36.25)
    assert row["clean"] == 90 and row["worst"] == 40 and row["clean_error"] == 10
    assert row["relative_drop"] == pytest.approx(50 / 90)
    assert (row["n_levels"], row["level_min"], row["level_max"]) == (4, 0.0, 20.0)


def test_nan_metric_rows_dropped(sweep):
    table = robustness_table(sweep)
    assert set(table["metric"]) == {"recall_at_1"}  # room accuracy NaN: global mode


def test_avg_condition_is_mean_over_conditions_per_level(sweep):
    table = robustness_table(sweep)
    # mean curve 85, 75, 55, 30 -> errors 15, 25, 45, 70 -> (20*5 + 35*5 + 57.5*10) / 20
    row = _one(table, model="m", condition="avg", metric="recall_at_1")
    assert row["auc_error"] == pytest.approx(42.5)
    assert row["clean"] == 85 and row["worst"] == 30
    assert row["relative_drop"] == pytest.approx(55 / 85)


def test_ce_of_reference_is_one(sweep):
    table = robustness_table(sweep, reference="ref")
    ref = table[table["model"] == "ref"]
    assert len(ref) == 3  # cloudy, night, avg
    np.testing.assert_allclose(ref["ce"], 1.0)
    np.testing.assert_allclose(ref["relative_ce"], 1.0)


def test_ce_against_hand_computed_ratio(sweep):
    table = robustness_table(sweep, reference="ref")
    cloudy = _one(table, model="m", condition="cloudy")
    assert cloudy["ce"] == pytest.approx(36.25 / 45)
    assert cloudy["relative_ce"] == pytest.approx((36.25 - 10) / (45 - 20))
    assert cloudy["reference"] == "ref"
    night = _one(table, model="m", condition="night")
    assert night["ce"] == pytest.approx(1.0)
    avg = _one(table, model="m", condition="avg")  # ref avg: (45 + 48.75) / 2
    assert avg["ce"] == pytest.approx(42.5 / 46.875)


def test_no_reference_gives_nan_ce(sweep):
    table = robustness_table(sweep)
    assert table["ce"].isna().all() and table["relative_ce"].isna().all()


def test_unknown_reference_lists_models(sweep):
    with pytest.raises(VPRBenchError, match=r"'nope'.*m, ref"):
        robustness_table(sweep, reference="nope")


def test_motion_blur_clean_level_is_the_smallest():
    # levels 1, 3, 5; errors 10, 30, 50 -> (20*2 + 40*2) / 4 = 30
    table = robustness_table(_rows("m", "motion_blur", [1, 3, 5], [90, 70, 50]))
    row = _one(table, condition="cloudy")
    assert row["auc_error"] == pytest.approx(30) and row["clean"] == 90


def test_single_level_is_its_error_and_zero_clean_drop_is_nan():
    summary = _summary(
        _rows("m", "none", [0], [90]),
        _rows("zero", "occlusion", [0, 10], [0, 0]),
    )
    table = robustness_table(summary)
    assert _one(table, model="m", condition="cloudy")["auc_error"] == pytest.approx(10)
    assert np.isnan(_one(table, model="zero", condition="cloudy")["relative_drop"])


def test_zero_reference_error_gives_nan_ce():
    summary = _summary(
        _rows("perfect", "occlusion", [0, 10], [100, 100]),
        _rows("m", "occlusion", [0, 10], [90, 80]),
    )
    table = robustness_table(summary, reference="perfect")
    row = _one(table, model="m", condition="cloudy")
    assert np.isnan(row["ce"]) and np.isnan(row["relative_ce"])


def test_room_accuracy_curve_kept_when_present():
    summary = _rows("m", "occlusion", [0, 10], [90, 80], room=[70, 50])
    table = robustness_table(summary)
    row = _one(table, condition="cloudy", metric="room_accuracy")
    assert row["auc_error"] == pytest.approx(40)  # errors 30, 50


def test_clean_row_with_apply_to_none_starts_every_curve():
    clean = _rows("m", "occlusion", [0], [90], apply_to="none")
    summary = _summary(
        clean,
        _rows("m", "occlusion", [10], [70], apply_to="queries"),
        _rows("m", "occlusion", [10], [50], apply_to="both"),
    )
    table = robustness_table(summary)
    queries = _one(table, apply_to="queries", condition="cloudy")
    both = _one(table, apply_to="both", condition="cloudy")
    assert queries["auc_error"] == pytest.approx(20) and both["auc_error"] == pytest.approx(30)
    assert "none" not in set(table["apply_to"])


def test_reference_with_one_train_size_serves_every_size():
    summary = _summary(
        _rows("ref", "occlusion", [0, 10], [80, 60]),  # errors 20, 40 -> 30
        _rows("m", "occlusion", [0, 10], [90, 70]),  # errors 10, 30 -> 20
        _rows("m", "occlusion", [0, 10], [80, 40], train_size="100"),  # 20, 60 -> 40
    )
    table = robustness_table(summary, reference="ref")
    assert _one(table, model="m", train_size="all", condition="cloudy")["ce"] == pytest.approx(
        20 / 30
    )
    assert _one(table, model="m", train_size="100", condition="cloudy")["ce"] == pytest.approx(
        40 / 30
    )


def test_duplicate_rows_are_an_error(sweep):
    with pytest.raises(VPRBenchError, match="several summary rows"):
        robustness_table(_summary(sweep, sweep))


def test_missing_columns_are_an_error(sweep):
    with pytest.raises(VPRBenchError, match="model"):
        robustness_table(sweep.drop(columns="model"))


def test_mean_ce_over_perturbations():
    summary = _summary(
        _rows("ref", "occlusion", [0, 10], [80, 60]),  # auc 30
        _rows("ref", "gaussian_noise", [0, 10], [90, 70]),  # auc 20
        _rows("ref", "none", [0], [90]),
        _rows("m", "occlusion", [0, 10], [90, 70]),  # auc 20 -> ce 2/3
        _rows("m", "gaussian_noise", [0, 10], [80, 60]),  # auc 30 -> ce 3/2
        _rows("m", "none", [0], [50]),  # left out of the mean
    )
    result = mean_ce(robustness_table(summary, reference="ref"))
    row = _one(result, model="m", condition="cloudy")
    assert row["mce"] == pytest.approx((2 / 3 + 3 / 2) / 2)
    assert row["n_perturbations"] == 2
    # relative: occlusion (20-10)/(30-20) = 1, noise (30-20)/(20-10) = 1
    assert row["relative_mce"] == pytest.approx(1.0)
    assert _one(result, model="ref", condition="avg")["mce"] == pytest.approx(1.0)


def test_mean_ce_is_nan_when_a_perturbation_has_none():
    summary = _summary(
        _rows("ref", "occlusion", [0, 10], [80, 60]),
        _rows("m", "occlusion", [0, 10], [90, 70]),
        _rows("m", "gaussian_noise", [0, 10], [80, 60]),  # no reference curve
    )
    row = _one(mean_ce(robustness_table(summary, reference="ref")), model="m", condition="cloudy")
    assert np.isnan(row["mce"])


# --- degradation figures --------------------------------------------------------------

SWEEPS = {"gaussian_noise": [0.0, 0.05, 0.2], "motion_blur": [1.0, 9.0, 31.0]}


def _sweep_summary(global_mode=False, seeds=(0,)):
    """2 perturbations x 3 levels x 2 conditions x 2 models; value = 90 - 20 * level index."""
    rows = []
    for model in ["cnn", "cnn TL/TL"]:
        for perturbation, levels in SWEEPS.items():
            for i, level in enumerate(levels):
                for condition in ["cloudy", "night"]:
                    for seed in seeds:
                        value = 90.0 - 20 * i - 10 * (condition == "night") + seed
                        room = np.nan if global_mode else value - 5
                        rows.append(
                            {
                                "environment": "env",
                                "model": model,
                                "perturbation": perturbation,
                                "level": level,
                                "apply_to": "queries",
                                "train_size": "all",
                                "seed": seed,
                                "condition": condition,
                                "room_accuracy": room,
                                "room_accuracy_ci_low": room - 2,
                                "room_accuracy_ci_high": room + 2,
                                "recall_at_1": value,
                                "recall_at_1_ci_low": value - 4,
                                "recall_at_1_ci_high": value + 3,
                            }
                        )
    return pd.DataFrame(rows)


def _is_png(path):
    image = mpimg.imread(path)
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and image.ndim == 3 and image.size > 0


@pytest.mark.slow
def test_one_degradation_figure_per_perturbation(tmp_path):
    paths = plot_degradation(_sweep_summary(), tmp_path / "plots")
    assert [p.name for p in paths] == [
        "degradation_env_gaussian_noise.png",
        "degradation_env_motion_blur.png",
    ]
    assert all(_is_png(p) for p in paths)


@pytest.mark.slow
def test_degradation_perturbation_filter(tmp_path):
    paths = plot_degradation(_sweep_summary(), tmp_path, perturbations=["motion_blur"])
    assert [p.name for p in paths] == ["degradation_env_motion_blur.png"]
    with pytest.raises(VPRBenchError, match=r"occlusion.*gaussian_noise, motion_blur"):
        plot_degradation(_sweep_summary(), tmp_path, perturbations=["occlusion"])


@pytest.mark.slow
def test_global_mode_has_only_the_fine_panel():
    hier = _sweep_summary()
    flat = _sweep_summary(global_mode=True)
    assert [c for c, _ in degradation_panels(hier)] == ["room_accuracy", "recall_at_1"]
    assert [c for c, _ in degradation_panels(flat)] == ["recall_at_1"]
    rows = flat[flat["perturbation"] == "motion_blur"]
    fig = degradation_figure(rows, "t", "level")
    assert len(fig.axes) == 2  # one fine panel per condition
    assert all("fine" in ax.get_title() for ax in fig.axes)
    plt.close(fig)


def test_degradation_lines_and_bands_follow_the_levels():
    rows = _sweep_summary()
    rows = rows[rows["perturbation"] == "motion_blur"]
    fig = degradation_figure(rows, "t", "level")
    # a row of (coarse, fine) panels per condition, as the paper's Figures 6-8
    coarse, fine, _, night_fine = fig.axes
    assert "cloudy" in fine.get_title() and "night" in night_fine.get_title()
    assert len(fine.lines) == 2 and len(night_fine.lines) == 2  # one per model
    assert len(fine.collections) == 2  # one CI band per line
    first = fine.lines[0]  # cloudy, first model
    np.testing.assert_allclose(first.get_xdata(), [1, 9, 31])  # actual levels, not ranks
    np.testing.assert_allclose(first.get_ydata(), [90, 70, 50])
    np.testing.assert_allclose(coarse.lines[0].get_ydata(), [85, 65, 45])
    assert first.get_color() != fine.lines[1].get_color()  # a colour per model
    plt.close(fig)


def test_level_labels_at_another_width_do_not_overlap():
    """Blur kernels 1, 3, 7, 11 px @ 512 at 256 columns: labels like "3 px @ 512 (1 px
    here)" on the actual level positions, where 1 and 3 sit close together."""
    from vprbench.perturb import build_perturbation

    levels = [1.0, 3.0, 7.0, 11.0]
    rows = _sweep_summary()
    rows = rows[rows["perturbation"] == "motion_blur"]
    rows = pd.concat(
        [
            rows[rows["level"] == old].assign(level=new)
            for old, new in zip([1.0, 9.0, 31.0, 31.0], levels, strict=True)
        ]
    )
    text = {
        lv: build_perturbation("motion_blur", lv, relative_to=512).level_text(256) for lv in levels
    }
    assert text[3.0] == "3 px @ 512 (1 px here)"
    fig = degradation_figure(rows, "t", "level", tick_text=text)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        labels = ax.get_xticklabels()
        assert [t.get_text() for t in labels][1] == "3 px @ 512\n(1 px here)"
        boxes = [t.get_window_extent(renderer) for t in labels]
        for a, b in itertools.pairwise(boxes):
            assert a.x1 < b.x0, "neighbouring tick labels overlap"
    plt.close(fig)


@pytest.mark.slow
def test_seeds_average_into_one_line():
    rows = _sweep_summary(seeds=(0, 2))
    rows = rows[(rows["perturbation"] == "gaussian_noise") & (rows["model"] == "cnn")]
    fig = degradation_figure(rows, "t", "level")
    fine = fig.axes[1]  # the first condition's
    assert len(fine.lines) == 1  # one model, seeds merged
    np.testing.assert_allclose(fine.lines[0].get_ydata(), [91, 71, 51])  # mean of +0, +2
    plt.close(fig)


def _size_summary(sizes):
    rows = []
    for size, value in sizes.items():
        for condition in ["cloudy", "night"]:
            rows.append(
                {
                    "environment": "env",
                    "model": "cnn TL/TL",
                    "perturbation": "none",
                    "level": 0.0,
                    "train_size": size,
                    "seed": 0,
                    "condition": condition,
                    "room_accuracy": value,
                    "recall_at_1": value - 5,
                    "recall_at_1_ci_low": value - 9,
                    "recall_at_1_ci_high": value - 1,
                }
            )
    return pd.DataFrame(rows)


@pytest.mark.slow
def test_train_size_plot(tmp_path):
    out = plot_train_size(_size_summary({"20": 50, "100": 70, "all": 85}), tmp_path / "ts.png")
    assert out == tmp_path / "ts.png" and _is_png(out)
    assert plot_train_size(_size_summary({"all": 85}), tmp_path / "one.png") is None
    assert not (tmp_path / "one.png").exists()


def test_train_size_positions():
    positions, (ticks, labels) = train_size_positions(["all", "20", "100"], map_size=None)
    assert positions == {"20": 20.0, "100": 100.0, "all": 180.0}  # one step of 80 right
    assert labels == ["20", "100", "all"] and ticks == [20.0, 100.0, 180.0]
    positions, (_, labels) = train_size_positions(["20", "all"], map_size=340)
    assert positions["all"] == 340.0 and labels[-1] == "all (340)"
    with pytest.raises(VPRBenchError, match="train_size"):
        train_size_positions(["all", "many"], map_size=None)


def test_examples_grid(tmp_path):
    gray = np.full((32, 128), 128, dtype=np.uint8)
    color = np.zeros((32, 128, 3), dtype=np.uint8)
    examples = {
        "gaussian_noise": [(0, color), (0.1, color), (0.2, color)],
        "occlusion": [(0, gray)],
    }
    out = plot_examples(examples, tmp_path / "examples.png")
    assert _is_png(out)
    with pytest.raises(VPRBenchError, match="uint8"):
        plot_examples({"x": [(1, color.astype(np.float32))]}, tmp_path / "bad.png")
    with pytest.raises(VPRBenchError):
        plot_examples({}, tmp_path / "empty.png")

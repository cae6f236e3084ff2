"""Stage timings: exclusive (nested stages pause the outer one) and adding up to the wall."""

import pytest

import vprbench.timing as timing


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_nested_stages_do_not_overlap_and_add_up(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(timing.time, "perf_counter", clock)
    t = timing.StageTimer()
    clock.now += 1.0  # 1 s in no stage
    with t("describe"):
        clock.now += 2.0
        with t("render"):
            clock.now += 5.0
        clock.now += 3.0
        with t("render"):
            clock.now += 0.5
    with t("localize"):
        clock.now += 0.25
    clock.now += 0.75
    totals = t.totals()
    assert totals == pytest.approx(
        {"describe": 5.0, "render": 5.5, "localize": 0.25, "other": 1.75}
    )
    assert sum(totals.values()) == pytest.approx(clock.now - 100.0)


def test_a_failing_stage_is_still_counted(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(timing.time, "perf_counter", clock)
    t = timing.StageTimer()
    with pytest.raises(RuntimeError), t("train"):
        clock.now += 2.0
        raise RuntimeError("boom")
    assert t.stages == {"train": 2.0}

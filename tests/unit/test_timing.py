import time

from ragstereo.core.timing import Clock
from ragstereo.core.timing import run_totals


def test_clock_counts_busy_cpu_and_not_sleep():
    clock = Clock()
    end = time.perf_counter() + 0.2
    while time.perf_counter() < end:
        pass
    time.sleep(0.2)
    spent = clock.read()
    assert 0.38 <= spent["wall"] < 2.0
    assert spent["cpu"] < spent["wall"] - 0.15  # the sleep is wall time only
    assert spent["steal"] is None or 0.0 <= spent["steal"] <= 1.0


def test_totals_weight_steal_by_wall_time_and_skip_incomplete_records():
    full = {"learn": [8.0, 2.0], "evaluate": [2.0, 0.0], "cpu": [15.0, 3.0], "steal": [0.5, 0.0]}
    assert run_totals(full) == {"total": 12.0, "cpu_total": 18.0, "steal_share": round(0.5 * 10 / 12, 4)}
    resumed = {"learn": [8.0, 2.0], "evaluate": [2.0, 0.0], "cpu": [3.0], "steal": [None]}
    assert run_totals(resumed) == {"total": 12.0, "cpu_total": None, "steal_share": None}



def test_steal_share_is_stolen_over_elapsed_ticks(monkeypatch):
    from ragstereo.core import timing

    ticks = iter([(5, 100), (15, 140), (15, 140), (15, 140)])
    monkeypatch.setattr(timing, "_cpu_jiffies", lambda: next(ticks))
    assert timing.Clock().read()["steal"] == 0.25
    assert timing.Clock().read()["steal"] == 0.0  # no tick elapsed: nothing stolen

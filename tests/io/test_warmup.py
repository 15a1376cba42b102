"""The first run's second compiling process (pipebot.io.warmup)."""

from __future__ import annotations

import numpy as np

from pipebot.core import _jit
from pipebot.io import run, warmup
from pipebot.io.cache import map_range_table
from pipebot.io.mission_file import load_mission, plan_loaded
from tests.conftest import MISSIONS


def test_no_second_process_when_the_kernels_are_cached():
    assert _jit.kernels_cached()  # (tests/conftest.py compiles them before the first test)
    w = warmup.start()
    assert not w.running
    assert w.wait() is None


def test_the_second_process_builds_the_warmup_world_and_exits_cleanly(monkeypatch):
    # a cold build seen as such: the process starts; with the cache warm it loads the tick loop
    # instead of compiling it, and must still run its mission through to a clean exit
    monkeypatch.setattr(_jit, "kernels_cached", lambda: False)
    w = warmup.start()
    assert w.wait() == 0


def test_the_warmup_mission_builds_a_world_side():
    warmup.compile_tick_loop()  # raises if the mission or the flat table were not valid


def test_the_table_made_while_warming_up_is_the_map_table(monkeypatch):
    plan = plan_loaded(load_mission(MISSIONS / "bend-90.yaml"))
    monkeypatch.setattr(_jit, "kernels_cached", lambda: False)
    table = run._map_table_warming_up(plan)
    ref = map_range_table(plan)
    np.testing.assert_array_equal(table.s_m, ref.s_m)
    np.testing.assert_array_equal(table.range_m, ref.range_m)

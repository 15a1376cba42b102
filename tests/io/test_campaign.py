from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import sys

import numpy as np
import pytest

from pipebot.errors import MissionError, PipebotError
from pipebot.io import campaign as cp

from ..conftest import MISSIONS

LAB = MISSIONS / "lab-14in-pipe.yaml"
OPTIONS = cp.RunOptions(n_particles=300)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PIPEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def lab_context():
    from pipebot.io.cache import map_range_table
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    text = LAB.read_text()
    plan = plan_loaded(load_mission_text(text, str(LAB)))
    return cp.WorkerContext(text, OPTIONS, map_range_table(plan), str(LAB))


@pytest.fixture(scope="module")
def inline_lab(lab_context):
    """Seeds 0-3 of the lab mission, run in this process."""
    return cp.run_campaign(lab_context, range(4), cp.InlineExecutor())


# ------------------------------------------------------------------------------ statistics


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (8, 10), (10, 10), (37, 200), (1, 1)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = cp.wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_interval_edges():
    z2 = cp.Z_95 ** 2
    # 0 of n: [0, z^2 / (n + z^2)]; n of n: its mirror image
    assert cp.wilson_interval(0, 10) == (0.0, pytest.approx(z2 / (10 + z2)))
    assert cp.wilson_interval(10, 10) == (pytest.approx(10 / (10 + z2)), 1.0)
    assert cp.wilson_interval(0, 0) is None
    # narrower with more runs at the same rate
    assert np.diff(cp.wilson_interval(50, 100)) < np.diff(cp.wilson_interval(5, 10))
    for bad in ((-1, 3), (4, 3), (0, -1)):
        with pytest.raises(ValueError, match="successes"):
            cp.wilson_interval(*bad)


def test_percentile_summary():
    values = [float(v) for v in range(1, 101)] + [None]
    p = cp.percentile_summary(values)
    # numpy's linear percentiles of 1..100: 1 + q/100 * 99
    assert p == {"n": 100, "p50": 50.5, "p90": 90.1, "p99": 99.01, "max": 100.0}
    assert cp.percentile_summary([None, None]) == {"n": 0, "p50": None, "p90": None, "p99": None,
                                                   "max": None}
    assert cp.percentile_summary([2.5]) == {"n": 1, "p50": 2.5, "p90": 2.5, "p99": 2.5, "max": 2.5}
    with pytest.raises(ValueError, match="non-finite"):
        cp.percentile_summary([1.0, math.inf])


def _summary(seed, success, failure=None, rmse=0.01, switch=(0.1, None), t_s=10.0, energy=0.5):
    return {"mission": "m", "mission_sha256": "h", "pipebot_version": "v", "localization": "particle_filter",
            "n_particles": 300, "seed": seed, "success": success, "failure": failure,
            "localization_rmse_m": rmse, "localization_max_error_m": 2 * rmse, "switch_errors_m": list(switch),
            "sim_time_s": t_s, "energy_wh": energy, "wrong_turns": 0 if success else 1,
            "final_distance_to_end_m": 0.35 if success else None}


def test_the_aggregate_counts_safe_stops_apart_from_wrong_turns():
    """Safe stops (map_mismatch, uncertain: no turn begun) and a turn begun far (a wrong turn) are counted
    apart: the second is the worse outcome."""
    stop = dict(_summary(1, False, "map_mismatch"), wrong_turns=0)
    unsure = dict(_summary(4, False, "uncertain"), wrong_turns=0)
    far = dict(_summary(2, False, "wrong_turn"), wrong_turns=2)
    agg = cp.aggregate([stop, far, _summary(3, True), unsure])
    assert agg["safe_stops"] == 2 and agg["runs_with_wrong_turns"] == 1 and agg["wrong_turns_total"] == 2


def test_aggregate_counts_and_percentiles():
    runs = [_summary(3, True, switch=(-0.4, 0.2), t_s=20.0), _summary(1, False, "lost", rmse=2.0, t_s=5.0),
            _summary(2, True, t_s=30.0), _summary(4, False, "wrong_turn", switch=(None, None)),
            _summary(6, False, "lost")]
    agg = cp.aggregate(runs, seeds=range(1, 8), interrupted=True, campaign={"executor": "inline"})
    assert agg["runs_requested"] == 7 and agg["runs_completed"] == 5 and agg["interrupted"]
    assert agg["seeds_missing"] == [5, 7] and agg["first_seed"] == 1 and agg["last_seed"] == 7
    s = agg["success"]
    assert s["count"] == 2 and s["rate"] == 0.4
    lo, hi = cp.wilson_interval(2, 5)
    assert s["ci95_low"] == pytest.approx(lo, abs=1e-6) and s["ci95_high"] == pytest.approx(hi, abs=1e-6)
    assert list(agg["failures"].items()) == [("lost", 2), ("wrong_turn", 1)]  # most frequent first
    m = agg["metrics"]
    # |switch error| over every configuration a run switched at; None (never reached) is left out
    assert m["abs_switch_error_m"]["n"] == 5 and m["abs_switch_error_m"]["max"] == 0.4
    assert m["localization_rmse_m"]["max"] == 2.0 and m["localization_max_error_m"]["max"] == 4.0
    assert m["sim_time_s"]["n"] == 5
    # mission time and energy: the successful runs only
    assert m["mission_time_s"] == cp.percentile_summary([20.0, 30.0])
    assert m["mission_energy_wh"]["n"] == 2 and m["final_distance_to_end_m"]["n"] == 2
    assert agg["campaign"] == {"executor": "inline"} and agg["wrong_turns_total"] == 3
    assert agg["runs_with_wrong_turns"] == 3 and agg["safe_stops"] == 0
    # order of the summaries does not matter
    assert cp.aggregate(runs[::-1], seeds=range(1, 8), interrupted=True,
                        campaign={"executor": "inline"}) == agg


def test_aggregate_of_nothing():
    agg = cp.aggregate([], seeds=[4, 5])
    assert agg["runs_completed"] == 0 and agg["seeds_missing"] == [4, 5]
    assert agg["success"]["rate"] is None and agg["success"]["ci95_low"] is None
    assert agg["metrics"]["localization_rmse_m"]["n"] == 0


def test_campaign_seeds():
    assert cp.campaign_seeds(7, 3) == (7, 8, 9)
    with pytest.raises(ValueError, match="n_runs"):
        cp.campaign_seeds(0, 0)
    with pytest.raises(ValueError, match="first_seed"):
        cp.campaign_seeds(-1, 2)
    assert cp.run_dir_name(123) == "seed-000123"


# ------------------------------------------------------------------------------- the runs


def test_run_once_is_a_function_of_text_seed_and_options(lab_context, inline_lab):
    text = lab_context.mission_text
    a = cp.run_summary(text, 2, OPTIONS, map_table=lab_context.map_table)
    b = cp.run_summary(text, 2, OPTIONS)  # table from the cache: the same numbers
    c = cp.run_summary(text, 3, OPTIONS, map_table=lab_context.map_table)
    assert cp.without_timing(a) == cp.without_timing(b)
    assert cp.without_timing(a) != cp.without_timing(c)
    assert a["seed"] == 2 and a["n_particles"] == 300
    # and equal to the campaign's run of that seed
    assert cp.without_timing(inline_lab.outputs[2].summary) == cp.without_timing(a)


def test_run_once_matches_a_direct_simulation(lab_context):
    from pipebot.core.loop.simulation import Simulation

    plan = cp.plan_from_text(lab_context.mission_text, lab_context.file)
    sim = Simulation(plan, seed=1, n_particles=300, mission_text=lab_context.mission_text,
                     map_table=lab_context.map_table)
    sim.run()
    direct = sim.result().summary
    out = cp.run_once(lab_context.mission_text, 1, cp.RunOptions(n_particles=300, keep_timeseries=True),
                      map_table=lab_context.map_table)
    assert cp.without_timing(out.summary) == cp.without_timing(direct)
    assert out.result is not None and out.result.truth_route is None  # routes are not shipped back
    assert len(out.result.columns["t_s"]) > 10 and out.result.events[-1].kind == "goal"
    assert cp.run_once(lab_context.mission_text, 1, OPTIONS, map_table=lab_context.map_table).result is None


def test_inline_campaign(inline_lab):
    r = inline_lab
    assert [o.seed for o in r.outputs] == [0, 1, 2, 3] and not r.interrupted
    assert r.executor == "inline" and r.workers == 1 and r.wall_time_s > 0
    assert all(s["success"] for s in r.summaries)
    assert len({s["localization_rmse_m"] for s in r.summaries}) == 4  # each seed its own noise


@pytest.mark.slow
def test_process_campaign_equals_inline_and_stops_on_ctrl_c(lab_context, inline_lab):
    """Two worker processes give the inline summaries; a Ctrl-C stops them and keeps what finished."""
    seen = []

    def on_result(out):
        seen.append(out.seed)
        if len(seen) == 2:
            raise KeyboardInterrupt

    r = cp.run_campaign(lab_context, range(40), cp.ProcessExecutor(2, workers_pay_s=0.0), on_result=on_result)
    assert r.interrupted and r.executor == "processes" and r.workers == 2
    assert len(r.outputs) == 2 and sorted(seen) == [o.seed for o in r.outputs]
    assert not multiprocessing.active_children()  # the workers are gone
    inline = {o.seed: o.summary for o in inline_lab.outputs}
    for o in r.outputs:
        if o.seed in inline:
            assert cp.without_timing(o.summary) == cp.without_timing(inline[o.seed])
    agg = cp.aggregate(r.summaries, seeds=r.seeds, interrupted=r.interrupted)
    assert agg["runs_completed"] == 2 and len(agg["seeds_missing"]) == 38 and agg["interrupted"]



def test_jobs_never_wait_for_a_worker_that_is_still_starting(lab_context, inline_lab, monkeypatch):
    """With --jobs 2 this process is one of the two slots: if the worker process never gets warm
    (here: its start-up never ends), every run is still done, by this process, and closing does
    not wait for the worker; the summaries are the inline ones."""
    started = []

    def never_ready(self, context):
        started.append(context)
        return [cf.Future()]  # a worker whose warm-up never completes

    monkeypatch.setattr(cp.ProcessExecutor, "_start_pool", never_ready)
    ex = cp.ProcessExecutor(2, workers_pay_s=0.0)
    r = cp.run_campaign(lab_context, range(3), ex)
    assert started and not r.interrupted and r.workers == 2 and ex.worker_ready_s == []
    inline = {o.seed: cp.without_timing(o.summary) for o in inline_lab.outputs}
    assert {o.seed: cp.without_timing(o.summary) for o in r.outputs} == {s: inline[s] for s in range(3)}


def test_a_run_goes_to_the_worker_once_it_is_warm(lab_context, inline_lab, monkeypatch):
    """A warm worker process takes runs beside this process: here this process's own warm-up is
    held until the worker is warm, so the first run goes to the worker; every summary is the inline
    one."""
    import time

    ex = cp.ProcessExecutor(2, workers_pay_s=0.0)
    warm = cp.warm_up

    def held_warm_up(context):
        deadline = time.monotonic() + 300
        while not ex.worker_ready_s and time.monotonic() < deadline:
            time.sleep(0.05)
        warm(context)

    monkeypatch.setattr(cp, "warm_up", held_warm_up)
    r = cp.run_campaign(lab_context, range(4), ex)
    assert len(ex.worker_ready_s) == 1 and ex.worker_ready_s[0] > 0
    inline = {o.seed: cp.without_timing(o.summary) for o in inline_lab.outputs}
    assert {o.seed: cp.without_timing(o.summary) for o in r.outputs} == {s: inline[s] for s in range(4)}
    assert not multiprocessing.active_children()


def test_a_campaign_too_short_for_a_worker_runs_here_alone(lab_context, inline_lab, monkeypatch):
    """Four lab runs are estimated at well under a second of compute (``estimated_compute_s``):
    --jobs 2 starts no worker process and runs them on this thread, as --jobs 1 does."""
    assert cp.estimated_compute_s(lab_context, 4) < cp.WORKERS_PAY_S
    monkeypatch.setattr(cp.ProcessExecutor, "_start_pool", lambda self, context: pytest.fail("a worker"))
    ex = cp.ProcessExecutor(2)
    r = cp.run_campaign(lab_context, range(4), ex)
    assert ex.workers_started == 0 and r.workers == 2 and not multiprocessing.active_children()
    inline = {o.seed: cp.without_timing(o.summary) for o in inline_lab.outputs}
    assert {o.seed: cp.without_timing(o.summary) for o in r.outputs} == inline
    # the estimate grows with the runs: 1000 of them would start the worker
    assert cp.estimated_compute_s(lab_context, 1000) > cp.WORKERS_PAY_S

def test_ctrl_c_inline_keeps_the_finished_runs(lab_context):
    calls = []

    def on_result(out):
        calls.append(out.seed)
        if len(calls) == 2:
            raise KeyboardInterrupt

    r = cp.run_campaign(lab_context, range(10, 20), cp.InlineExecutor(warm=False), on_result=on_result)
    assert r.interrupted and [o.seed for o in r.outputs] == [10, 11] and calls == [10, 11]


def test_a_failing_run_propagates(lab_context):
    bad = cp.WorkerContext("schema_version: 1\nname: x\nroute: []\n", OPTIONS, None)
    with pytest.raises(MissionError):
        cp.run_campaign(bad, [0, 1], cp.InlineExecutor(warm=False))
    with pytest.raises(ValueError, match="distinct"):
        cp.run_campaign(lab_context, [1, 1], cp.InlineExecutor(warm=False))


def test_executor_arguments():
    assert isinstance(cp.make_executor(jobs=1), cp.InlineExecutor)
    ex = cp.make_executor(jobs=3)
    assert isinstance(ex, cp.ProcessExecutor) and ex.workers == 3
    with pytest.raises(ValueError, match="jobs"):
        cp.ProcessExecutor(0)
    with pytest.raises(ValueError, match="start_method"):
        cp.ProcessExecutor(2, start_method="fork")
    with pytest.raises(ValueError, match="n_particles"):
        cp.RunOptions(n_particles=0)


def test_scheduler_without_distributed_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(PipebotError, match=r"pipebot\[dask\]") as exc:
        cp.make_executor(scheduler="tcp://127.0.0.1:8786")
    assert exc.value.exit_code == 2


def test_dask_campaign_equals_inline(lab_context, inline_lab):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=False, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = cp.run_campaign(lab_context, range(4), cp.DaskExecutor(cluster.scheduler_address))
    assert r.executor == "dask" and r.workers == 2 and not r.interrupted
    assert [cp.without_timing(s) for s in r.summaries] == [cp.without_timing(s) for s in inline_lab.summaries]


@pytest.mark.slow
def test_dask_campaign_on_worker_processes(lab_context, inline_lab):
    """Workers in their own processes: the context and the results cross a process boundary."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = cp.run_campaign(lab_context, range(4), cp.DaskExecutor(cluster.scheduler_address))
    assert [cp.without_timing(s) for s in r.summaries] == [cp.without_timing(s) for s in inline_lab.summaries]


def test_unreachable_scheduler_is_exit_2():
    pytest.importorskip("distributed")
    ex = cp.DaskExecutor("tcp://127.0.0.1:1", timeout_s=0.5)
    with pytest.raises(PipebotError, match="cannot reach") as exc:
        ex.connect()
    assert exc.value.exit_code == 2

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from pipebot.cli import app
from pipebot.io.campaign import TIMING_FIELDS, wilson_interval

from ..conftest import MISSIONS

runner = CliRunner()
LAB = str(MISSIONS / "lab-14in-pipe.yaml")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PIPEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def _runs(out):
    """{seed folder name: summary without its timing fields} of a campaign folder."""
    res = {}
    for d in sorted((out / "runs").iterdir()):
        s = json.loads((d / "summary.json").read_text())
        res[d.name] = {k: v for k, v in s.items() if k not in TIMING_FIELDS}
    return res


@pytest.mark.slow
def test_runs_do_not_depend_on_jobs(tmp_path):
    """--jobs 1 and --jobs 2: the same per-run summaries. Four lab runs are too short to pay for a
    worker process (the campaign's estimate): --jobs 2 runs them here, as --jobs 1 does (the worker
    path through the command line: the Ctrl-C test below)."""
    args = ["simulate", LAB, "--runs", "4", "--seed", "7", "--particles", "300"]
    one = runner.invoke(app, [*args, "--jobs", "1", "--out", str(tmp_path / "j1")])
    two = runner.invoke(app, [*args, "--jobs", "2", "--out", str(tmp_path / "j2")])
    assert one.exit_code == 0, one.output
    assert two.exit_code == 0, two.output
    a, b = _runs(tmp_path / "j1"), _runs(tmp_path / "j2")
    assert list(a) == ["seed-000007", "seed-000008", "seed-000009", "seed-000010"]
    assert a == b
    assert [s["seed"] for s in a.values()] == [7, 8, 9, 10]
    agg1 = json.loads((tmp_path / "j1" / "aggregate.json").read_text())
    agg2 = json.loads((tmp_path / "j2" / "aggregate.json").read_text())
    assert agg1["campaign"]["executor"] == "inline" and agg2["campaign"]["executor"] == "processes"
    assert agg2["campaign"]["workers"] == 2 and agg2["campaign"]["workers_started"] == 0
    agg1.pop("campaign"), agg2.pop("campaign")
    assert agg1 == agg2
    # what the aggregate says follows from the run summaries
    ok = sum(s["success"] for s in a.values())
    assert agg1["success"]["count"] == ok and agg1["runs_completed"] == 4
    assert agg1["success"]["ci95_low"] == pytest.approx(wilson_interval(ok, 4)[0], abs=1e-6)
    assert agg1["metrics"]["localization_rmse_m"]["max"] == max(s["localization_rmse_m"] for s in a.values())
    # light by default: a summary per run, the mission once
    assert (tmp_path / "j1" / "mission.yaml").read_text() == (MISSIONS / "lab-14in-pipe.yaml").read_text()
    assert [p.name for p in (tmp_path / "j1" / "runs" / "seed-000007").iterdir()] == ["summary.json"]
    assert f"{ok} / 4 runs succeeded" in one.stdout


def test_json_prints_the_aggregate_only_and_timeseries_is_a_flag(tmp_path):
    out = tmp_path / "c"
    res = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--particles", "300", "--json",
                              "--timeseries", "--out", str(out)])
    assert res.exit_code == 0, res.output
    agg = json.loads(res.stdout)
    assert agg == json.loads((out / "aggregate.json").read_text())
    assert agg["runs_requested"] == 2 and agg["first_seed"] == 0 and agg["mission"] == "lab-14in-pipe"
    run = out / "runs" / "seed-000001"
    assert {p.name for p in run.iterdir()} >= {"summary.json", "timeseries.parquet", "events.json", "mission.yaml"}
    # a run of a campaign is a run folder: `pipebot view` could read it; the same numbers as a single run
    single = runner.invoke(app, ["simulate", LAB, "--seed", "1", "--particles", "300", "--json", "--no-output"])
    s1 = {k: v for k, v in json.loads(single.stdout).items() if k not in TIMING_FIELDS}
    assert _runs(out)["seed-000001"] == s1
    # --force replaces the whole campaign (no stale runs); without it the folder is kept
    again = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--seed", "5", "--particles", "300",
                                "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    forced = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--seed", "5", "--particles", "300",
                                 "--out", str(out), "--force", "--json"])
    assert forced.exit_code == 0, forced.output
    assert list(_runs(out)) == ["seed-000005", "seed-000006"]
    assert json.loads((out / "aggregate.json").read_text())["first_seed"] == 5


def test_no_output_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--particles", "300", "--no-output", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["runs_completed"] == 2
    assert list(tmp_path.iterdir()) == []


def test_strict_and_failures_counted(tmp_path):
    mission = tmp_path / "short.yaml"
    mission.write_text((MISSIONS / "lab-14in-pipe.yaml").read_text().replace(
        "  initial_psi_deg: 10\n", "  initial_psi_deg: 10\n  duration_limit_s: 3\n"))
    args = ["simulate", str(mission), "--runs", "2", "--particles", "300", "--no-output", "--json"]
    loose = runner.invoke(app, args)
    assert loose.exit_code == 0, loose.output
    agg = json.loads(loose.stdout)
    assert agg["failures"] == {"time_limit": 2} and agg["success"]["rate"] == 0.0
    assert agg["metrics"]["mission_time_s"]["n"] == 0 and agg["metrics"]["sim_time_s"]["n"] == 2
    assert runner.invoke(app, [*args, "--strict"]).exit_code == 1


def test_campaign_refuses_bad_combinations(tmp_path, monkeypatch):
    rrd = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--rrd", str(tmp_path / "x.rrd"), "--no-output"])
    assert rrd.exit_code == 2 and "single run" in rrd.output and not (tmp_path / "x.rrd").exists()
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    busy = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--out", str(out)])
    assert busy.exit_code == 2 and "--force" in busy.output
    monkeypatch.setitem(sys.modules, "distributed", None)
    dask = runner.invoke(app, ["simulate", LAB, "--runs", "2", "--scheduler", "tcp://127.0.0.1:8786",
                               "--out", str(tmp_path / "d")])
    assert dask.exit_code == 2 and "pipebot[dask]" in dask.output and "Traceback" not in dask.output
    assert not (tmp_path / "d").exists()


def test_scheduler_runs_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=False, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        res = runner.invoke(app, ["simulate", LAB, "--runs", "3", "--particles", "300", "--json",
                                  "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    agg = json.loads(res.stdout)
    assert agg["campaign"]["executor"] == "dask" and agg["campaign"]["scheduler"] == cluster.scheduler_address
    local = runner.invoke(app, ["simulate", LAB, "--runs", "3", "--particles", "300", "--json",
                                "--out", str(tmp_path / "l")])
    assert local.exit_code == 0, local.output
    assert _runs(tmp_path / "d") == _runs(tmp_path / "l")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_writes_what_finished_and_exits_130(tmp_path, sig):
    """SIGINT to the whole process group, as a terminal's Ctrl-C sends it; SIGTERM, as systemd does."""
    out = tmp_path / "c"
    # 1000 runs: long enough (by the campaign's estimate) for --jobs 2 to start its worker process
    proc = subprocess.Popen([sys.executable, "-m", "pipebot", "simulate", LAB, "--runs", "1000", "--jobs", "2",
                             "--particles", "300", "--out", str(out)], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "runs").is_dir() or len(list((out / "runs").iterdir())) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        os.killpg(proc.pid, sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    agg = json.loads((out / "aggregate.json").read_text())
    written = sorted(d.name for d in (out / "runs").iterdir())
    assert agg["interrupted"] and 2 <= agg["runs_completed"] < 1000
    assert agg["campaign"]["workers_started"] == 1
    assert agg["runs_completed"] == len(written) == 1000 - len(agg["seeds_missing"])
    assert all((out / "runs" / d / "summary.json").is_file() for d in written)
    assert not (out / ".pipebot-claim").exists()

"""`pipebot tune lqr` / `pipebot tune pid`: JSON contracts, tables, gains files, exit codes."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

import pipebot.cli.tune  # noqa: F401  (registers the tune commands)
from pipebot.cli import app
from pipebot.io.gains import apply_gains_file
from pipebot.io.mission_file import load_mission

from ..conftest import MISSIONS

runner = CliRunner()
LAB = str(MISSIONS / "lab-14in-pipe.yaml")


@pytest.fixture(scope="module")
def lqr_json():
    res = runner.invoke(app, ["tune", "lqr", LAB, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_tune_lqr_json_contract(lqr_json):
    d = lqr_json
    assert {"mission", "feasible", "settling_time_s", "gain", "closed_loop_poles", "weights",
            "peak_wheel_force_n", "binding_limit", "operating_points", "gains"} <= set(d)
    assert d["mission"] == "lab-14in-pipe" and d["feasible"] is True and d["binding_limit"] is None
    assert 0 < d["settling_time_s"] <= 2.0
    assert d["target"]["initial_phi_deg"] == pytest.approx(10) and d["target"]["settling_time_s"] == 2.0
    assert len(d["gain"]) == 3 and all(len(row) == 4 for row in d["gain"])
    assert all(p["re"] < 0 for p in d["closed_loop_poles"])
    assert d["damping_ratio"] >= 0.7 - 1e-6
    assert d["gains"]["controller"]["lqr"] == d["weights"]
    # the lab mission's weights are what the tuner produces (re-running reproduces them)
    assert d["weights"] == load_mission(LAB).mission.controller.lqr.model_dump()


def test_tune_lqr_table():
    res = runner.invoke(app, ["tune", "lqr", LAB])
    assert res.exit_code == 0, res.output
    out = res.stdout
    for text in ("LQR tuning", "max_wheel_force_n", "Closed-loop poles", "settling time [s]",
                 "peak wheel force [N]", "meets the target"):
        assert text in out, text


def test_tune_lqr_infeasible_exits_1_naming_the_limit(tmp_path):
    out = tmp_path / "g.yaml"
    res = runner.invoke(app, ["tune", "lqr", LAB, "--settling-time-s", "0.05", "--json", "--out", str(out)])
    assert res.exit_code == 1
    d = json.loads(res.stdout)
    assert d["feasible"] is False and d["binding_limit"] == "lqr_force_limit"
    assert "lqr_force_limit_n" in d["message"]
    assert not out.exists()  # nothing is written for a target that is not met
    res = runner.invoke(app, ["tune", "lqr", LAB, "--settling-time-s", "0.05"])
    assert res.exit_code == 1 and "INFEASIBLE" in res.stdout
    assert "Traceback" not in res.output


def test_tune_pid_json_and_table():
    res = runner.invoke(app, ["tune", "pid", LAB, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    for key in ("phase_margin_deg", "gain_margin_db", "rise_time_s", "overshoot_pct", "pid", "gains"):
        assert key in d
    assert d["phase_margin_deg"] >= 45 and d["gain_margin_db"] >= 6
    assert d["bandwidth_hz"] == pytest.approx(10.0, rel=2e-3)
    assert d["anti_windup"]["passed"] is True
    assert d["pid"] == load_mission(LAB).mission.controller.pid.model_dump()
    res = runner.invoke(app, ["tune", "pid", LAB, "--rise-time-s", "0.05"])
    assert res.exit_code == 0, res.output
    assert "phase margin" in res.stdout and "Anti-windup" in res.stdout and "kp_v_per_rad_per_s" in res.stdout
    res = runner.invoke(app, ["tune", "pid", LAB, "--rise-time-s", "0.05", "--bandwidth-hz", "10"])
    assert res.exit_code == 2 and "not both" in res.output


def test_tune_out_writes_a_gains_file_and_never_overwrites_without_force(tmp_path):
    out = tmp_path / "pid.yaml"
    res = runner.invoke(app, ["tune", "pid", LAB, "--bandwidth-hz", "8", "--out", str(out)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert text.startswith("# pipebot gains (pid)") and "pipebot tune" in text.splitlines()[0]
    data = yaml.safe_load(text)
    assert set(data) == {"controller"} and set(data["controller"]) == {"pid"}
    tuned = apply_gains_file(load_mission(LAB), out)
    assert tuned.mission.controller.pid.kp_v_per_rad_per_s == data["controller"]["pid"]["kp_v_per_rad_per_s"]
    res = runner.invoke(app, ["tune", "pid", LAB, "--out", str(out)])
    assert res.exit_code == 2 and "exists; pass --force" in res.output
    assert out.read_text() == text
    # the LQR is tuned with that PID and writes both
    both = tmp_path / "gains.yaml"
    res = runner.invoke(app, ["tune", "lqr", LAB, "--gains", str(out), "--out", str(both), "--json"])
    assert res.exit_code == 0, res.output
    g = yaml.safe_load(both.read_text())["controller"]
    assert g["pid"] == data["controller"]["pid"] and set(g["lqr"]) == {"max_angle_deg", "max_rate_deg_per_s",
                                                                       "max_wheel_force_n"}
    res = runner.invoke(app, ["tune", "pid", LAB, "--out", str(out), "--force"])
    assert res.exit_code == 0


def test_bad_gains_file_is_a_located_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  pid: {kp_v_per_rad_per_s: -2}\n")
    res = runner.invoke(app, ["tune", "lqr", LAB, "--gains", str(bad)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert f"{bad}:2:29: error: controller.pid.kp_v_per_rad_per_s: must be >= 0 (got -2)" in res.output

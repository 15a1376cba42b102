from __future__ import annotations

import json

from typer.testing import CliRunner

from pipebot.cli import app

from ..conftest import MISSIONS

runner = CliRunner()


def test_plan_json_contract():
    res = runner.invoke(app, ["plan", str(MISSIONS / "bend-90.yaml"), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert {"mission", "route_length_m", "ct", "warnings"} <= set(d)
    assert d["mission"] == "bend-90"
    assert {"index", "type", "action", "angle_deg", "s_m"} <= set(d["ct"][0])
    assert d["ct"][0]["angle_deg"] == 90.0


def test_plan_table():
    res = runner.invoke(app, ["plan", str(MISSIONS / "tee-branch.yaml")])
    assert res.exit_code == 0
    assert "CT array" in res.stdout and "turn_right" in res.stdout


def test_bad_mission_exit_2_no_traceback(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("schema_version: 1\nname: x\nroute:\n  - {type: bend, angle_deg: -90, direction: left}\n")
    res = runner.invoke(app, ["plan", str(p)])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert f"{p}:4:29: error: route[0].angle_deg: must be > 0 (got -90)" in res.output


def test_missing_file_exit_2():
    res = runner.invoke(app, ["plan", "does-not-exist.yaml"])
    assert res.exit_code == 2 and "no such file" in res.output


def test_schema_is_json_schema():
    res = runner.invoke(app, ["schema"])
    assert res.exit_code == 0
    d = json.loads(res.stdout)
    assert d["title"] == "pipebot mission" and "route" in d["properties"]

"""`pipebot import-network`: files written, summaries, exit codes and messages."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import pipebot.cli.network  # noqa: F401  (registers the command)
from pipebot.cli.app import app
from pipebot.io.mission_file import load_mission, plan_loaded

DATA = Path(__file__).resolve().parents[1] / "data"
SMALL = str(DATA / "small-network.inp")
SCHEMATIC = str(DATA / "schematic-network.inp")
HAVE_WNTR = importlib.util.find_spec("wntr") is not None and importlib.util.find_spec("six") is not None
needs_wntr = pytest.mark.skipif(not HAVE_WNTR, reason="needs the wntr extra (pip install 'pipebot[networks]')")

runner = CliRunner()


def run(*args):
    return runner.invoke(app, ["import-network", *args])


@needs_wntr
def test_writes_a_mission_that_plans(tmp_path):
    out = tmp_path / "m.yaml"
    res = run(SMALL, "--from", "J1", "--to", "J6", "--output", str(out))
    assert res.exit_code == 0, res.output
    assert f"wrote {out}: J1 -> J6 through small-network, 5 pipes" in res.stdout
    assert "4 bends (1 x 22.5, 2 x 45, 1 x 90 deg), 2 tees (2 run, 0 branch), 1 cross (1 run, 0 branch), " \
           "1 reducer" in res.stdout
    plan = plan_loaded(load_mission(out))
    assert [e.type.value for e in plan.route.ct].count("bend") == 4
    assert out.read_text().startswith("# Imported by pipebot import-network on ")


@needs_wntr
def test_plan_takes_the_written_file_unchanged(tmp_path):
    out = tmp_path / "m.yaml"
    assert run(SMALL, "--from", "J1", "--to", "J6", "-o", str(out)).exit_code == 0
    res = runner.invoke(app, ["plan", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert [e["type"] for e in d["ct"]] == ["tee", "bend", "cross", "bend", "bend", "reducer", "tee", "bend", "end"]


@needs_wntr
def test_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "m.yaml"
    out.write_text("mine\n")
    res = run(SMALL, "--from", "J1", "--to", "J6", "-o", str(out))
    assert res.exit_code == 2
    assert "exists; pass --force to overwrite it" in res.output
    assert out.read_text() == "mine\n"
    assert run(SMALL, "--from", "J1", "--to", "J6", "-o", str(out), "--force").exit_code == 0
    assert out.read_text().startswith("# Imported")


@needs_wntr
def test_json_summary(tmp_path):
    out = tmp_path / "m.yaml"
    res = run(SMALL, "--from", "J1", "--to", "J6", "-o", str(out), "--json", "--flow-at", "0")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["output"] == str(out) and d["route_pipes"] == ["P1", "P2", "P3", "P4", "P5"]
    assert d["configurations"] == {"bend": 4, "cross": 1, "end": 1, "reducer": 1, "tee": 2}
    assert d["flow_at_h"] == 0 and d["coordinates"]["unit"] == "metres"


@needs_wntr
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--from", "J1", "--to", "J66"], "error: --to: no node 'J66' in small-network (did you mean 'J6'?)"),
        (["--from", "J1", "--to", "J10"], "needs pipe 'P10' (diameter 150 mm; the robot fits 229-559 mm)"),
        (["--from", "J1", "--to", "J1"], "the goal is the start node 'J1'"),
        (["--from", "J1", "--to", "J6", "--flow-at", "-3"], "--flow-at must be a time in hours"),
    ],
)
def test_bad_nodes_and_routes_exit_2(tmp_path, args, message):
    out = tmp_path / "m.yaml"
    res = run(SMALL, *args, "-o", str(out))
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert "Traceback" not in res.output
    assert not out.exists()


@needs_wntr
def test_schematic_needs_no_bends(tmp_path):
    out = tmp_path / "s.yaml"
    res = run(SCHEMATIC, "--from", "J1", "--to", "J4", "-o", str(out))
    assert res.exit_code == 2
    assert "not to scale" in res.output and "--no-bends" in res.output
    res = run(SCHEMATIC, "--from", "J1", "--to", "J4", "-o", str(out), "--no-bends")
    assert res.exit_code == 0, res.output
    assert "1 cross (1 run, 0 branch)" in res.stdout and "no bends derived" in res.stdout


@needs_wntr
def test_warnings_go_to_stderr(tmp_path):
    inp = tmp_path / "steep.inp"
    inp.write_text(Path(SMALL).read_text().replace(" J5    13     0", " J5    113    0"))
    res = run(str(inp), "--from", "J1", "--to", "J6", "-o", str(tmp_path / "m.yaml"), "--json")
    assert res.exit_code == 0, res.output
    assert "warning: pipe P4: its ends differ by 100.50 m in elevation" in res.stderr
    assert json.loads(res.stdout)["warnings"]


@needs_wntr
def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.inp"
    bad.write_text("[JUNCTIONS]\n J1 ten 0\n[OPTIONS]\n Units LPS\n")
    res = run(str(bad), "--from", "J1", "--to", "J2", "-o", str(tmp_path / "m.yaml"))
    assert res.exit_code == 2
    assert f"{bad}:2:5: error: [JUNCTIONS] J1: field 2 must be a number (got 'ten')" in res.output
    res = run(str(tmp_path / "nope.inp"), "--from", "J1", "--to", "J2", "-o", str(tmp_path / "m.yaml"))
    assert res.exit_code == 2 and "no such file, and not a network wntr ships" in res.output


def test_missing_wntr_exit_2_with_install_hint(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wntr", None)
    res = run("ky4", "--from", "J-1", "--to", "J-2", "-o", str(tmp_path / "m.yaml"))
    assert res.exit_code == 2
    assert "pip install 'pipebot[networks]'" in res.output
    assert "Traceback" not in res.output


@needs_wntr
@pytest.mark.networks
def test_ky4_by_name(tmp_path):
    out = tmp_path / "ky4.yaml"
    res = run("ky4", "--from", "J-246", "--to", "J-5", "-o", str(out), "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["route_length_m"] > 2000 and d["coordinates"]["unit"] == "US feet"
    assert {"bend", "tee", "cross"} <= set(d["configurations"])
    assert "the network shipped with wntr" in out.read_text()

"""Gains files: writing (never overwriting without force), reading, overlaying on a mission."""

from __future__ import annotations

import pytest
import yaml

from pipebot.errors import MissionError, PipebotError
from pipebot.io.gains import (
    apply_gains_file,
    gains_section,
    gains_text,
    read_gains_text,
    write_gains,
)
from pipebot.io.mission_file import load_mission, load_mission_text
from pipebot.mission.control import LqrWeights, Pid

from ..conftest import MISSIONS

MISSION = """\
# a mission with a controller section in the middle
schema_version: 1
name: g
route:
  - {type: straight, length_m: 3.0, diameter_in: 13.124}
  - {type: end, kind: cap}
controller:
  speed_m_per_s: 0.15
  pid: {kp_v_per_rad_per_s: 0.4, derivative_filter_hz: 30.0}

# the scenario follows
scenario:
  initial_phi_deg: 5
"""


def _errors(exc: MissionError) -> list[str]:
    return [i.format() for i in exc.issues]


def test_write_then_apply_round_trip(tmp_path):
    section = gains_section(lqr=LqrWeights(max_wheel_force_n=1.25),
                            pid=Pid(kp_v_per_rad_per_s=0.7583, ki_v_per_rad=16.5))
    path = write_gains(tmp_path / "g.yaml", section, header=["made by a test", "second line"])
    text = path.read_text()
    assert text.startswith("# made by a test\n# second line\ncontroller:\n")
    assert yaml.safe_load(text) == section
    loaded = load_mission_text(MISSION, "m.yaml")
    tuned = apply_gains_file(loaded, path)
    c = tuned.mission.controller
    assert c.lqr.max_wheel_force_n == 1.25
    assert (c.pid.kp_v_per_rad_per_s, c.pid.ki_v_per_rad) == (0.7583, 16.5)
    assert c.pid.derivative_filter_hz == 20.0  # the file gives every pid field
    assert c.speed_m_per_s == 0.15  # the mission's own controller settings stay
    assert tuned.mission.scenario.initial_phi_deg == 5
    assert (tuned.file, tuned.marks) == (loaded.file, loaded.marks)  # later issues point into the mission
    # the text is the mission's with the merged controller block, and reads back as the same mission
    again = load_mission_text(tuned.text, "again.yaml")
    assert again.mission == tuned.mission
    assert "# a mission with a controller section in the middle" in tuned.text
    assert "# the scenario follows" in tuned.text
    assert str(path) in tuned.text
    assert loaded.mission.controller.pid.kp_v_per_rad_per_s == 0.4  # the input is not modified


def test_never_overwrites_without_force(tmp_path):
    section = gains_section(pid=Pid())
    p = tmp_path / "g.yaml"
    p.write_text("keep me\n")
    with pytest.raises(PipebotError, match="exists; pass --force"):
        write_gains(p, section)
    assert p.read_text() == "keep me\n"
    write_gains(p, section, force=True)
    assert yaml.safe_load(p.read_text()) == section


def test_partial_gains_merge_field_by_field(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text("controller:\n  pid:\n    ki_v_per_rad: 9.0\n  lqr_force_limit_n: 10\n")
    tuned = apply_gains_file(load_mission_text(MISSION, "m.yaml"), p)
    pid = tuned.mission.controller.pid
    assert (pid.kp_v_per_rad_per_s, pid.ki_v_per_rad, pid.derivative_filter_hz) == (0.4, 9.0, 30.0)
    assert tuned.mission.controller.lqr_force_limit_n == 10


def test_a_mission_without_a_controller_section_gets_one(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text(gains_text(gains_section(lqr=LqrWeights(max_wheel_force_n=2.0))))
    bare = MISSION.split("controller:")[0] + "scenario: {initial_psi_deg: 3}"  # no final newline
    tuned = apply_gains_file(load_mission_text(bare, "n.yaml"), p)
    assert tuned.mission.controller.lqr.max_wheel_force_n == 2.0
    assert tuned.mission.scenario.initial_psi_deg == 3
    assert load_mission_text(tuned.text).mission == tuned.mission


def test_shipped_missions_take_a_gains_file(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text(gains_text(gains_section(pid=Pid(kp_v_per_rad_per_s=0.6, ki_v_per_rad=13.0))))
    for path in sorted(MISSIONS.glob("*.yaml")):
        loaded = load_mission(path)
        tuned = apply_gains_file(loaded, p)
        assert tuned.mission.controller.pid.kp_v_per_rad_per_s == 0.6
        assert tuned.mission.controller.lqr == loaded.mission.controller.lqr
        assert load_mission_text(tuned.text).mission == tuned.mission
        assert tuned.text.splitlines()[0] == loaded.text.splitlines()[0]  # the header comment is kept


@pytest.mark.parametrize("body, expected", [
    ("controller:\n  pid:\n    kp_v_per_rad_per_s: -1\n",
     "g.yaml:3:25: error: controller.pid.kp_v_per_rad_per_s: must be >= 0 (got -1)"),
    ("controller:\n  pid:\n    kp_v_per_rad_per_sec: 1\n",
     "g.yaml:3:5: error: controller.pid.kp_v_per_rad_per_sec: unknown field (did you mean "
     "'kp_v_per_rad_per_s'?)"),
    ("controller:\n  lqr: {max_wheel_force_n: yes}\n",
     "g.yaml:2:28: error: controller.lqr.max_wheel_force_n: must be a number, not true/false (got yes)"),
    ("controller:\n  speed_m_per_s: 0.3\n",
     "g.yaml:2:3: error: controller.speed_m_per_s: not a gain: a gains file sets only lqr, pid, "
     "lqr_force_limit_n, pid_rate_hz, lqr_rate_hz (set the rest in the mission)"),
    ("controler:\n  pid: {}\n",
     "g.yaml:1:1: error: controler: unknown key; a gains file holds only 'controller'"),
    ("controller:\n  lqr_rate_hz: 70\n",
     "g.yaml:2:3: error: controller: pid_rate_hz (200) must be a whole multiple of lqr_rate_hz (70)"),
    ("controller: [1, 2]\n", "g.yaml:1:13: error: controller: must be a mapping of lqr, pid, "
     "lqr_force_limit_n, pid_rate_hz, lqr_rate_hz"),
    ("controller:\n  pid: {kp_v_per_rad_per_s: 1\n", None),  # YAML syntax: located too
])
def test_bad_gains_files_are_located_in_the_gains_file(tmp_path, body, expected):
    p = tmp_path / "g.yaml"
    p.write_text(body)
    with pytest.raises(MissionError) as info:
        apply_gains_file(load_mission_text(MISSION, "m.yaml"), p)
    errors = _errors(info.value)
    assert all(e.startswith(f"{p}:") for e in errors), errors
    if expected is not None:
        assert str(tmp_path) + "/" + expected in errors


def test_missing_gains_file(tmp_path):
    with pytest.raises(MissionError, match="no such gains file"):
        apply_gains_file(load_mission_text(MISSION, "m.yaml"), tmp_path / "nope.yaml")


def test_sections_are_checked():
    with pytest.raises(ValueError, match="at least one"):
        gains_section()
    with pytest.raises(ValueError, match="sets only"):
        gains_text({"controller": {"speed_m_per_s": 1.0}})
    g = read_gains_text("# header\ncontroller:\n  pid: {ki_v_per_rad: 2}\n", "x.yaml")
    assert g.controller == {"pid": {"ki_v_per_rad": 2}} and g.file == "x.yaml"
